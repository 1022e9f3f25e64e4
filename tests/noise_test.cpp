// Properties of Perlin's improved noise and of turbulence: the reference against Perlin's
// algorithm, the fast path against the reference, and the statistics the clamping compensation
// relies on.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "core/texture/noise.h"
#include "tests/test_points.h"

namespace solidfarm {
namespace {

struct Moments {
  double mean, variance;
};
template <class F>
Moments moments(const std::vector<float>& values, F&& f) {
  double sum = 0.0, sum_sq = 0.0;
  for (float v : values) {
    const double x = f(v);
    sum += x;
    sum_sq += x * x;
  }
  const double n = static_cast<double>(values.size());
  return {sum / n, sum_sq / n - (sum / n) * (sum / n)};
}

TEST(Noise, PermutationHoldsEveryByteOnce) {
  std::vector<int> seen(256, 0);
  for (std::uint8_t v : kPerlinPermutation) ++seen[v];
  EXPECT_TRUE(std::all_of(seen.begin(), seen.end(), [](int n) { return n == 1; }));
  // Spot checks against Perlin's published table (start, middle, end).
  EXPECT_EQ(kPerlinPermutation[0], 151);
  EXPECT_EQ(kPerlinPermutation[1], 160);
  EXPECT_EQ(kPerlinPermutation[128], 52);
  EXPECT_EQ(kPerlinPermutation[255], 180);
}

// Test vectors from a separate transcription of Perlin's ImprovedNoise.java into Python (double
// arithmetic, Math.floor, `& 255` on the int), not from this code. Hand check of the first: at a
// cell centre every fade weight is 1/2, so the value is the mean of the eight corner dot products,
// each in {-1, 0, 1}; here they sum to -2.
TEST(Noise, ReferenceMatchesPerlinsAlgorithmAtTestVectors) {
  struct Vector {
    Vec3 p;
    double value;
  };
  const Vector vectors[] = {
      {{0.5, 0.5, 0.5}, -0.25},
      {{3.7, 1.2, -4.9}, -0.199461577932595},
      {{-0.25, 12.5, 100.75}, -0.44020557403564453},
      {{123.456, -78.9, 0.001}, 0.09044436761007818},
      {{-1000.125, 0.5, -0.5}, 0.082714080810546875},
      {{0.1, 0.2, 0.3}, 0.35122924878110723},
      {{255.9, 255.9, 255.9}, -0.21356523651961504},
      {{10000000.3, -2599999.29, 5.5}, -0.25152380462417434},
      {{-7654321.123, 4321.987, -0.0625}, -0.057724703364210095},
  };
  for (const Vector& v : vectors) {
    EXPECT_NEAR(noise_reference(v.p), v.value, 1e-12) << v.p.x << " " << v.p.y << " " << v.p.z;
  }
}

TEST(Noise, GradientSelectionFollowsPerlinsCodes) {
  // grad(h, x, y, z) for the 16 codes at the offset (1, 2, 4): each code's two components.
  const double x = 1.0, y = 2.0, z = 4.0;
  const double expected[16] = {x + y, -x + y, x - y, -x - y, x + z, -x + z, x - z, -x - z,
                               y + z, -y + z, y - z, -y - z, y + x, -y + z, y - x, -y - z};
  for (int h = 0; h < 16; ++h) {
    EXPECT_EQ(noise_gradient(h, x, y, z), expected[h]) << "code " << h;
    // Only the low four bits of the hash choose.
    EXPECT_EQ(noise_gradient(h + 16 * 7, x, y, z), expected[h]) << "code " << h;
  }
}

TEST(Noise, GradientIsAntisymmetric) {
  for (int h = 0; h < 16; ++h) {
    for (const Vec3& d : random_points(16, 1.0, 7u + static_cast<std::uint32_t>(h))) {
      EXPECT_EQ(noise_gradient(h, -d.x, -d.y, -d.z), -noise_gradient(h, d.x, d.y, d.z));
      // Among the twelve distinct gradients (codes 0-11), flipping both sign bits of a code gives
      // the opposite gradient; the four repeats (12-15) are not closed under it.
      if (h < 12) {
        EXPECT_EQ(noise_gradient(h ^ 3, d.x, d.y, d.z), -noise_gradient(h, d.x, d.y, d.z));
      }
    }
  }
}

TEST(Noise, ZeroAtLatticePoints) {
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> cell(-100000, 100000);
  std::vector<Vec3> lattice;
  for (int i = 0; i < 500; ++i) {
    lattice.push_back({double(cell(rng)), double(cell(rng)), double(cell(rng))});
  }
  lattice.push_back({1e7, -1e7, 0.0});
  lattice.push_back({-3.0, 0.0, 255.0});
  std::vector<float> fast(lattice.size());
  noise(lattice, fast);
  for (std::size_t i = 0; i < lattice.size(); ++i) {
    EXPECT_EQ(noise_reference(lattice[i]), 0.0);
    EXPECT_EQ(fast[i], 0.0f);
  }
}

TEST(Noise, PeriodIs256) {
  for (const Vec3& p : random_points(200, 50.0, 11)) {
    // Dyadic points, so that p + 256 is exact.
    const Vec3 q{std::ldexp(std::round(std::ldexp(p.x, 20)), -20),
                 std::ldexp(std::round(std::ldexp(p.y, 20)), -20),
                 std::ldexp(std::round(std::ldexp(p.z, 20)), -20)};
    for (const Vec3& shift : {Vec3{256, 0, 0}, Vec3{0, -256, 0}, Vec3{0, 0, 512}}) {
      EXPECT_EQ(noise_reference(q + shift), noise_reference(q));
      EXPECT_TRUE(same_bits(noise(q + shift), noise(q)));
    }
  }
}

TEST(Noise, RangeIsBoundedAndCovered) {
  const auto points = random_points(200000, 300.0, 5);
  std::vector<float> values(points.size());
  noise(points, values);
  const auto [lo, hi] = std::minmax_element(values.begin(), values.end());
  // The improved noise's extremes are about +-1.04; random points come near +-0.9.
  EXPECT_GT(*lo, -1.05f);
  EXPECT_LT(*hi, 1.05f);
  EXPECT_LT(*lo, -0.8f);
  EXPECT_GT(*hi, 0.8f);
}

TEST(Noise, FastPathMatchesReferenceEverywhere) {
  double worst = 0.0;
  for (double extent : {1.0, 300.0, 1e5, 1.2e7}) {
    const auto points = random_points(20000, extent, static_cast<std::uint32_t>(extent));
    std::vector<float> fast(points.size());
    noise(points, fast);
    for (std::size_t i = 0; i < points.size(); ++i) {
      worst = std::max(worst, std::abs(double(fast[i]) - noise_reference(points[i])));
    }
  }
  EXPECT_LE(worst, 1e-6);
}

TEST(Noise, FastPathIsBitIdenticalWhateverTheBatch) {
  const auto points = random_points(203, 1e4, 17);
  std::vector<float> whole(points.size());
  noise(points, whole);
  for (std::size_t size = 1; size <= 19; ++size) {
    for (std::size_t begin = 0; begin + size <= points.size(); begin += 7) {
      std::vector<float> part(size);
      noise(std::span(points).subspan(begin, size), part);
      for (std::size_t i = 0; i < size; ++i) {
        ASSERT_TRUE(same_bits(part[i], whole[begin + i])) << "batch " << size << " at " << begin;
      }
    }
  }
  for (std::size_t i = 0; i < points.size(); ++i)
    ASSERT_TRUE(same_bits(noise(points[i]), whole[i]));
}

TEST(Noise, NonFiniteInputGivesNaN) {
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<Vec3> points = {{inf, 0.5, 0.5}, {0.5, -inf, 0.5}, {0.5, 0.5, nan}};
  std::vector<float> values(points.size());
  noise(points, values);
  for (float v : values) EXPECT_TRUE(std::isnan(v));
}

TEST(Noise, MeanIsZero) {
  const auto points = random_points(1 << 20, 256.0, 23);
  std::vector<float> values(points.size());
  noise(points, values);
  const Moments m = moments(values, [](float v) { return double(v); });
  EXPECT_NEAR(m.mean, 0.0, 5.0 * std::sqrt(m.variance / double(points.size())));
}

TEST(Noise, MeanAbsAndMeanSquareMatchMeasuredFigures) {
  const auto points = random_points(1 << 20, 256.0, 29);
  std::vector<float> values(points.size());
  noise(points, values);
  const double n = double(points.size());
  const Moments abs = moments(values, [](float v) { return std::abs(double(v)); });
  const Moments sq = moments(values, [](float v) { return double(v) * v; });
  EXPECT_NEAR(abs.mean, kMeanAbsNoise, 5.0 * std::sqrt(abs.variance / n));
  EXPECT_NEAR(sq.mean, kMeanSquareNoise, 5.0 * std::sqrt(sq.variance / n));
  // pbrt-v4's 0.2 is far outside this estimate's error.
  EXPECT_GT(std::abs(abs.mean - 0.2), 50.0 * std::sqrt(abs.variance / n));
}

TEST(Turbulence, ReferenceIsTheOctaveSum) {
  for (const Vec3& p : random_points(100, 40.0, 31)) {
    double sum = 0.0;
    for (int n = 0; n < 5; ++n) sum += std::abs(noise_reference(p * std::ldexp(1.0, n))) / (1 << n);
    EXPECT_DOUBLE_EQ(turbulence_reference(p, 5), sum);
  }
}

TEST(Turbulence, OneOctaveIsAbsoluteNoise) {
  for (const Vec3& p : random_points(100, 40.0, 37)) {
    EXPECT_TRUE(same_bits(turbulence(p, 1), std::abs(noise(p))));
  }
}

TEST(Turbulence, FastPathMatchesReferenceEverywhere) {
  double worst = 0.0;
  for (double extent : {1.0, 300.0, 1.2e7}) {
    const auto points = random_points(3000, extent, 41u + static_cast<std::uint32_t>(extent));
    for (int octaves : {1, 4, 8, 12}) {
      std::vector<double> x, y, z;
      for (const Vec3& p : points) {
        x.push_back(p.x);
        y.push_back(p.y);
        z.push_back(p.z);
      }
      std::vector<float> fast(points.size());
      turbulence(x, y, z, octaves, fast);
      for (std::size_t i = 0; i < points.size(); ++i) {
        worst =
            std::max(worst, std::abs(double(fast[i]) - turbulence_reference(points[i], octaves)));
      }
    }
  }
  EXPECT_LE(worst, 1e-6);
}

TEST(Turbulence, FastPathIsBitIdenticalWhateverTheBatch) {
  const auto points = random_points(75, 1e3, 43);
  std::vector<double> x, y, z;
  for (const Vec3& p : points) {
    x.push_back(p.x);
    y.push_back(p.y);
    z.push_back(p.z);
  }
  std::vector<float> whole(points.size());
  turbulence(x, y, z, 8, whole);
  for (std::size_t i = 0; i < points.size(); ++i) {
    ASSERT_TRUE(same_bits(turbulence(points[i], 8), whole[i])) << i;
  }
  for (std::size_t begin = 0; begin < 27; ++begin) {
    std::vector<float> part(27);
    turbulence(std::span(x).subspan(begin, 27), std::span(y).subspan(begin, 27),
               std::span(z).subspan(begin, 27), 8, part);
    for (std::size_t i = 0; i < 27; ++i) ASSERT_TRUE(same_bits(part[i], whole[begin + i]));
  }
}

TEST(Turbulence, MeanAndVarianceMatchMeasuredFigures) {
  const auto points = random_points(1 << 20, 256.0, 47);
  std::vector<double> x, y, z;
  for (const Vec3& p : points) {
    x.push_back(p.x);
    y.push_back(p.y);
    z.push_back(p.z);
  }
  std::vector<float> values(points.size());
  turbulence(x, y, z, 8, values);
  const double n = double(points.size());
  const Moments t = moments(values, [](float v) { return double(v); });
  const Moments t2 = moments(values, [](float v) { return double(v) * v; });
  EXPECT_NEAR(t.mean, turbulence_mean(8), 5.0 * std::sqrt(t.variance / n));
  // The standard error of a sample variance is about sqrt(var(t^2) / n).
  EXPECT_NEAR(t.variance, kTurbulence8Variance, 5.0 * std::sqrt(t2.variance / n));
}

TEST(Turbulence, MeanIsMeanAbsNoiseTimesAmplitudes) {
  EXPECT_DOUBLE_EQ(turbulence_mean(1), kMeanAbsNoise);
  EXPECT_DOUBLE_EQ(turbulence_mean(8), kMeanAbsNoise * (2.0 - 1.0 / 128.0));
}

}  // namespace
}  // namespace solidfarm
