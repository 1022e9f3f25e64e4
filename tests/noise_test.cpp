// Properties of Perlin's improved noise and of turbulence: the reference against Perlin's
// algorithm, the fast path against the reference, and the statistics the clamping compensation
// relies on.
#include <gtest/gtest.h>
#include <xmmintrin.h>

#include <algorithm>
#include <climits>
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
  // A long batch whose last chunk is short enough to go point by point (197 = 3 x 64 + 5).
  std::vector<float> tail_short(197);
  noise(std::span(points).first(197), tail_short);
  for (std::size_t i = 0; i < tail_short.size(); ++i)
    ASSERT_TRUE(same_bits(tail_short[i], whole[i])) << i;
}

// The single-point noise as it was before it was made branch-free (commit 139668d's
// noise_of_one), kept here as the formulation the new one must match bit for bit: each coordinate
// split on its own, with a jump for a non-finite cell; each corner's gradient a scalar dot product
// negated by a jump on the code's sign bit. The gradient codes come straight from Perlin's hash
// chain instead of the fast path's tables, which only memoise it.
namespace branching {

constexpr int kHalfGradients[6][3] = {{1, 1, 0},  {1, -1, 0}, {1, 0, 1},
                                      {1, 0, -1}, {0, 1, 1},  {0, 1, -1}};

int perm(int i) {
  return kPerlinPermutation[static_cast<std::size_t>(i & 255)];
}

// Perlin's code, as the index of its gradient among kHalfGradients (bits 0-2) and a sign (bit 3).
int gradient_code(int hash) {
  const int h = hash & 15;
  int g[3] = {0, 0, 0};
  g[h < 8 ? 0 : 1] += (h & 1) ? -1 : 1;
  g[h < 4 ? 1 : (h == 12 || h == 14 ? 0 : 2)] += (h & 2) ? -1 : 1;
  for (int i = 0; i < 6; ++i) {
    const int* e = kHalfGradients[i];
    if (g[0] == e[0] && g[1] == e[1] && g[2] == e[2]) return i;
    if (g[0] == -e[0] && g[1] == -e[1] && g[2] == -e[2]) return i | 8;
  }
  return -1;
}

struct Axis {
  int cell;
  float fraction;
};

Axis split(double v) {
  const double floor_v = std::floor(v);
  const double cell = std::fma(-std::floor(floor_v * (1.0 / 256.0)), 256.0, floor_v);
  const int truncated = std::isfinite(cell) ? static_cast<int>(cell) : INT_MIN;
  return {truncated & 255, static_cast<float>(v - floor_v)};
}

float gradient(int code, float x, float y, float z) {
  const int* g = kHalfGradients[code & 7];
  const float gx = float(g[0]), gy = float(g[1]), gz = float(g[2]);
  const float dot = std::fma(gz, z, std::fma(gy, y, gx * x));
  return (code & 8) != 0 ? -dot : dot;
}

float fade(float t) {
  return t * t * t * std::fma(t, std::fma(t, 6.0f, -15.0f), 10.0f);
}

float lerp(float t, float a, float b) {
  return std::fma(t, b - a, a);
}

float noise_of_one(const Vec3& p) {
  const Axis ax = split(p.x), ay = split(p.y), az = split(p.z);
  const int A = perm(ax.cell) + ay.cell, B = perm(ax.cell + 1) + ay.cell;
  const int AA = perm(A) + az.cell, AB = perm(A + 1) + az.cell;
  const int BA = perm(B) + az.cell, BB = perm(B + 1) + az.cell;
  const auto code = [](int hash) { return gradient_code(perm(hash)); };
  const float x = ax.fraction, y = ay.fraction, z = az.fraction;
  const float x1 = x - 1.0f, y1 = y - 1.0f, z1 = z - 1.0f;
  const float u = fade(x), v = fade(y), w = fade(z);
  const float near_z = lerp(v, lerp(u, gradient(code(AA), x, y, z), gradient(code(BA), x1, y, z)),
                            lerp(u, gradient(code(AB), x, y1, z), gradient(code(BB), x1, y1, z)));
  const float far_z =
      lerp(v, lerp(u, gradient(code(AA + 1), x, y, z1), gradient(code(BA + 1), x1, y, z1)),
           lerp(u, gradient(code(AB + 1), x, y1, z1), gradient(code(BB + 1), x1, y1, z1)));
  return lerp(w, near_z, far_z);
}

}  // namespace branching

// A million points, each coordinate drawn from one of: uniform in [-300, 300] (negative cells and
// the 256 period), a lattice point (an integer, +-0 among them), a lattice point's neighbours one
// ulp away, a half-integer, a magnitude from 1 to 1e300 (past 2^31, 2^53 and 2^63, where the cell
// arithmetic changes), a tiny one down to subnormals, or now and then NaN or an infinity; under
// the default floating-point state and under the renderer's (flush-to-zero, denormals-are-zero).
TEST(Noise, OnePointMatchesTheBranchingFormulationOnAMillionPoints) {
  std::mt19937_64 rng(2002);
  std::uniform_real_distribution<double> uniform(-300.0, 300.0), unit(0.0, 1.0);
  std::uniform_int_distribution<int> kind(0, 99), lattice(-1000, 1000);
  const double inf = std::numeric_limits<double>::infinity();
  const auto coordinate = [&]() -> double {
    const int k = kind(rng);
    const double sign = unit(rng) < 0.5 ? -1.0 : 1.0;
    if (k < 40) return uniform(rng);
    if (k < 60) return double(lattice(rng));
    if (k < 62) return k == 60 ? 0.0 : -0.0;
    if (k < 72) return std::nextafter(double(lattice(rng)), k < 67 ? -inf : inf);
    if (k < 78) return double(lattice(rng)) + 0.5;
    if (k < 92) return sign * std::pow(10.0, 300.0 * unit(rng));
    if (k < 96) return sign * std::ldexp(1.0 + unit(rng), 28 + lattice(rng) % 40);
    if (k < 99) return sign * std::pow(10.0, -320.0 * unit(rng));
    const int special = lattice(rng) & 3;
    return special == 0 ? std::numeric_limits<double>::quiet_NaN() : special == 1 ? inf : -inf;
  };
  const unsigned int default_state = _mm_getcsr();
  for (const bool flush : {false, true}) {
    _mm_setcsr(flush ? default_state | _MM_FLUSH_ZERO_ON | _MM_DENORMALS_ZERO_ON : default_state);
    long mismatches = 0, lattice_points = 0, negative = 0, not_finite = 0;
    for (int i = 0; i < 500000; ++i) {
      const Vec3 p{coordinate(), coordinate(), coordinate()};
      const float now = noise(p), before = branching::noise_of_one(p);
      lattice_points += p.x == std::floor(p.x) && p.y == std::floor(p.y) && p.z == std::floor(p.z);
      negative += p.x < 0.0 || p.y < 0.0 || p.z < 0.0;
      not_finite += !is_finite(p);
      if (!same_bits(now, before) && mismatches++ < 5) {
        ADD_FAILURE() << std::hexfloat << "at (" << p.x << ", " << p.y << ", " << p.z << ") flush "
                      << flush << ": " << now << " against " << before;
      }
    }
    EXPECT_EQ(mismatches, 0) << "flush " << flush;
    // The draws did reach the cases they are for.
    EXPECT_GT(lattice_points, 5000);
    EXPECT_GT(negative, 250000);
    EXPECT_GT(not_finite, 5000);
  }
  _mm_setcsr(default_state);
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
