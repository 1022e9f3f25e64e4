// Bit-for-bit comparison of rendered tiles and their colours, which the tests share.
#pragma once

#include <cstring>
#include <vector>

#include "core/render/render.h"

namespace solidfarm {

/// True when the two hold the same floats bit for bit (+0 is not -0), which == does not tell.
inline bool same_floats(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

/// True when the two tiles cover the same rectangle with the same bits: RGB, counts and flags.
inline bool same_bits(const TileBuffer& a, const TileBuffer& b) {
  return a.rect == b.rect && same_floats(a.rgb, b.rgb) && a.evals == b.evals && a.flags == b.flags;
}

}  // namespace solidfarm
