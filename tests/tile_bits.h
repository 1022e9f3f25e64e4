// Bit-for-bit comparison of rendered tiles, which the render tests share.
#pragma once

#include <cstring>

#include "core/render/render.h"

namespace solidfarm {

/// True when the two tiles cover the same rectangle with the same bits: RGB, counts and flags.
inline bool same_bits(const TileBuffer& a, const TileBuffer& b) {
  return a.rect == b.rect && a.rgb.size() == b.rgb.size() &&
         std::memcmp(a.rgb.data(), b.rgb.data(), a.rgb.size() * sizeof(float)) == 0 &&
         a.evals == b.evals && a.flags == b.flags;
}

}  // namespace solidfarm
