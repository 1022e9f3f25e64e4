// Helpers the texture tests share: reproducible random points, and bit-for-bit comparison.
#pragma once

#include <cstdint>
#include <cstring>
#include <random>
#include <type_traits>
#include <vector>

#include "core/vec.h"

namespace solidfarm {

/// `count` points uniform in [-extent, extent]^3, the same for the same seed.
inline std::vector<Vec3> random_points(std::size_t count, double extent, std::uint32_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-extent, extent);
  std::vector<Vec3> points(count);
  for (Vec3& p : points) p = {u(rng), u(rng), u(rng)};
  return points;
}

/// True when a and b hold the same bits (a NaN equals itself, +0 differs from -0).
template <class T>
bool same_bits(const T& a, const T& b) {
  static_assert(std::is_trivially_copyable_v<T>);
  return std::memcmp(&a, &b, sizeof a) == 0;
}

}  // namespace solidfarm
