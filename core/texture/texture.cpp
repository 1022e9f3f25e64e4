#include "core/texture/texture.h"

#include <immintrin.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cassert>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <mutex>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/lanes.h"
#include "core/texture/noise.h"

namespace solidfarm {
namespace {

// Points go through the fast path in chunks of this many: enough for whole vectors, small enough
// for the stack.
constexpr std::size_t kChunk = 64;

// bands: each channel is kBandGain |noise(f p)|, so that a channel's mean is 2 kMeanAbsNoise
// (0.44).
constexpr double kBandGain = 2.0;
constexpr Rgb kBandLowColour{1.0, 0.0, 0.0};
constexpr Rgb kBandHighColour{0.0, 1.0, 0.0};

// shells (figure 7): the radii and the frequency of the core's turbulence.
constexpr double kShellOuter = 0.9, kShellInner = 0.7, kShellCoreFrequency = 10.0;
constexpr Rgb kWhite{1.0, 1.0, 1.0}, kGreen{0.0, 1.0, 0.0};

// mean(): the Monte Carlo estimates' sample count and seed.
constexpr int kMeanSamples = 1 << 18;
constexpr std::uint64_t kMeanSeed = 1991;

// The marble spline's knots, evenly spaced over s' = (1 + s) / 2; the first and the last only steer
// the end tangents (RenderMan's spline()). Dark grey-blue veins at s = -1, white at s = 1.
constexpr std::array<Rgb, 7> kMarbleKnots = {{{0.22, 0.21, 0.25},
                                              {0.22, 0.21, 0.25},
                                              {0.55, 0.54, 0.58},
                                              {0.85, 0.84, 0.84},
                                              {0.95, 0.94, 0.92},
                                              {0.95, 0.94, 0.92},
                                              {0.95, 0.94, 0.92}}};

std::uint64_t splitmix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}
double uniform01(std::uint64_t& state) {
  return static_cast<double>(splitmix64(state) >> 11) * 0x1.0p-53;
}

Rgb grey(double v) {
  return {v, v, v};
}

// Coordinates of a chunk of points in texture space, as separate arrays for the fast path.
struct Chunk {
  alignas(32) double x[kChunk], y[kChunk], z[kChunk];
  std::size_t count = 0;

  std::span<const double> xs() const { return {x, count}; }
  std::span<const double> ys() const { return {y, count}; }
  std::span<const double> zs() const { return {z, count}; }
  Vec3 point(std::size_t i) const { return {x[i], y[i], z[i]}; }
  Chunk scaled(double s) const {
    Chunk c;
    c.count = count;
    for (std::size_t i = 0; i < count; ++i) {
      c.x[i] = x[i] * s;
      c.y[i] = y[i] * s;
      c.z[i] = z[i] * s;
    }
    return c;
  }
};

// The octave sum under clamping: sum over octaves of amplitude * |noise(frequency q)| * colour,
// with the weights and the compensation of ClampParams. `width` is in the octaves' own space.
struct Octave {
  double frequency, amplitude;
  Rgb colour;
};

Rgb clamped_octave_sum(std::span<const Octave> octaves, const Vec3& q, double width,
                       const ClampParams& clamp, std::span<const double> octave_means) {
  std::array<double, kMaxOctaves> weight{}, value{};
  double all = 0.0, kept = 0.0;
  for (std::size_t n = 0; n < octaves.size(); ++n) {
    weight[n] = clamp_octave_weight(1.0 / octaves[n].frequency, width, clamp.fade);
    if (weight[n] > 0.0) value[n] = std::abs(static_cast<double>(noise(q * octaves[n].frequency)));
    all += octaves[n].amplitude;
    kept += octaves[n].amplitude * weight[n];
  }
  // Scaling needs something left to scale: with every octave dropped, keep the expected value.
  const Compensation compensation = clamp.compensation == Compensation::scale && kept == 0.0
                                        ? Compensation::mean
                                        : clamp.compensation;
  Rgb sum;
  for (std::size_t n = 0; n < octaves.size(); ++n) {
    const double a = octaves[n].amplitude, w = weight[n], v = value[n];
    // A dropped octave's mean where the pixels are: on a lattice slice its own (ClampParams).
    const double mean = n < octave_means.size() ? octave_means[n] : kMeanAbsNoise;
    double contribution = a * w * v;
    if (compensation == Compensation::mean) contribution += a * (1.0 - w) * mean;
    if (compensation == Compensation::scale) contribution *= all / kept;
    sum += octaves[n].colour * contribution;
  }
  return sum;
}

double clamped_turbulence(const Vec3& q, int octaves, double width, const ClampParams& clamp,
                          std::span<const double> octave_means) {
  std::array<Octave, kMaxOctaves> list;
  for (int n = 0; n < octaves; ++n) {
    list[static_cast<std::size_t>(n)] = {std::ldexp(1.0, n), std::ldexp(1.0, -n), kWhite};
  }
  return clamped_octave_sum(std::span(list.data(), static_cast<std::size_t>(octaves)), q, width,
                            clamp, octave_means)
      .r;
}

Rgb marble_colour(const TextureParams& params, double x, double turbulence) {
  return marble_spline(std::sin(params.frequency * x + params.amplitude * turbulence));
}

// The batched marble, four lanes of double at a time: glibc's sin and the scalar spline cost 25 ns
// a point, as much as the 8-octave turbulence under them; these, with their loads and stores,
// about 5 ns. Every lane runs the same instructions, so a point's colour does not depend on its
// batch.

// sin(v) for |v| <= kSineLimit: v = n pi + r with n the nearest integer to v / pi and
// |r| <= pi/2 (a hair more where v / pi rounds), sin v = (-1)^n sin r. pi is split in two doubles
// (Cody and Waite) and each product is taken with one rounding (FMA), so r is within about 1e-16 of
// the true remainder up to the limit. sin r is its Taylor polynomial to r^17, whose truncation
// error is below (pi/2)^19 / 19! = 4.4e-14; the result is within 1e-13 of the true sine.
constexpr double kSineLimit = 0x1.0p30;
constexpr double kPiHigh = 3.141592653589793116, kPiLow = 1.2246467991473532e-16;

inline __m256d sin4(__m256d v) {
  // Adding 1.5 * 2^52 rounds v / pi to an integer and leaves that integer in the low mantissa bits.
  const __m256d shifter = _mm256_set1_pd(0x1.8p52);
  const __m256d shifted = _mm256_fmadd_pd(v, _mm256_set1_pd(1.0 / kPiHigh), shifter);
  const __m256d n = _mm256_sub_pd(shifted, shifter);
  const __m256d r =
      _mm256_fnmadd_pd(n, _mm256_set1_pd(kPiLow), _mm256_fnmadd_pd(n, _mm256_set1_pd(kPiHigh), v));
  const __m256d r2 = _mm256_mul_pd(r, r);
  // 1/3!, 1/5!, ... with alternating signs, Horner in r^2 from the highest term.
  constexpr double c[8] = {
      -1.0 / 6.0,        1.0 / 120.0,        -1.0 / 5040.0,          1.0 / 362880.0,
      -1.0 / 39916800.0, 1.0 / 6227020800.0, -1.0 / 1307674368000.0, 1.0 / 355687428096000.0};
  __m256d poly = _mm256_set1_pd(c[7]);
  for (int i = 6; i >= 0; --i) poly = _mm256_fmadd_pd(poly, r2, _mm256_set1_pd(c[i]));
  const __m256d sine = _mm256_fmadd_pd(_mm256_mul_pd(r, r2), poly, r);
  // n's parity, moved to the sign bit.
  const __m256d odd = _mm256_castsi256_pd(_mm256_slli_epi64(_mm256_castpd_si256(shifted), 63));
  return _mm256_xor_pd(sine, odd);
}

// The spline's cubic on each of its four segments, per channel, as coefficients of f^0 .. f^3:
// marble_spline's Catmull-Rom basis multiplied out.
struct SplineCubics {
  alignas(32) double coefficient[3][4][4];  // [channel][power][segment]
};

constexpr SplineCubics make_spline_cubics() {
  SplineCubics s{};
  constexpr double Rgb::*channels[3] = {&Rgb::r, &Rgb::g, &Rgb::b};
  for (int c = 0; c < 3; ++c) {
    for (std::size_t j = 0; j + 3 < kMarbleKnots.size(); ++j) {
      const double p0 = kMarbleKnots[j].*channels[c], p1 = kMarbleKnots[j + 1].*channels[c];
      const double p2 = kMarbleKnots[j + 2].*channels[c], p3 = kMarbleKnots[j + 3].*channels[c];
      s.coefficient[c][0][j] = p1;
      s.coefficient[c][1][j] = 0.5 * (-p0 + p2);
      s.coefficient[c][2][j] = 0.5 * (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3);
      s.coefficient[c][3][j] = 0.5 * (-p0 + 3.0 * p1 - 3.0 * p2 + p3);
    }
  }
  return s;
}

constexpr SplineCubics kSplineCubics = make_spline_cubics();
static_assert(kMarbleKnots.size() == 7, "the vector spline reads four segments");

// One coefficient per lane: entry `segment` of a four-entry table, by a permute of 32-bit halves.
inline __m256d select_segment(const double* table, __m256i halves) {
  return _mm256_castps_pd(
      _mm256_permutevar8x32_ps(_mm256_castpd_ps(_mm256_load_pd(table)), halves));
}

// marble_spline(s) on four lanes: the same segment and fraction, the cubic in Horner form.
inline void marble_spline4(__m256d s, __m256d out[3]) {
  const __m256d zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1.0);
  const __m256d t = _mm256_mul_pd(
      _mm256_min_pd(_mm256_max_pd(_mm256_mul_pd(_mm256_add_pd(s, one), _mm256_set1_pd(0.5)), zero),
                    one),
      _mm256_set1_pd(4.0));
  const __m256d segment = _mm256_min_pd(_mm256_floor_pd(t), _mm256_set1_pd(3.0));
  const __m256d f = _mm256_sub_pd(t, segment);
  // Segment i of a lane reads 32-bit halves 2i and 2i + 1 of a table.
  const __m256i twice = _mm256_slli_epi64(_mm256_cvtepu32_epi64(_mm256_cvttpd_epi32(segment)), 1);
  const __m256i halves =
      _mm256_or_si256(twice, _mm256_slli_epi64(_mm256_add_epi64(twice, _mm256_set1_epi64x(1)), 32));
  for (int c = 0; c < 3; ++c) {
    const auto& k = kSplineCubics.coefficient[c];
    __m256d v = select_segment(k[3], halves);
    v = _mm256_fmadd_pd(v, f, select_segment(k[2], halves));
    v = _mm256_fmadd_pd(v, f, select_segment(k[1], halves));
    v = _mm256_fmadd_pd(v, f, select_segment(k[0], halves));
    out[c] = _mm256_min_pd(_mm256_max_pd(v, zero), one);
  }
}

static_assert(sizeof(Rgb) == 3 * sizeof(double), "colours are written as packed doubles");

// Four colours, one vector a channel, written as four packed Rgbs: the blends and lane swaps turn
// r | g | b into r0 g0 b0 r1 | g1 b1 r2 g2 | b2 r3 g3 b3.
inline void store_colours4(const __m256d colour[3], Rgb* out) {
  const __m256d r = colour[0], g = colour[1], b = colour[2];
  const __m256d rg_even = _mm256_unpacklo_pd(r, g);         // r0 g0 | r2 g2
  const __m256d rg_odd = _mm256_unpackhi_pd(r, g);          // r1 g1 | r3 g3
  const __m256d br = _mm256_shuffle_pd(b, rg_odd, 0b0000);  // b0 r1 | b2 r3
  const __m256d gb = _mm256_shuffle_pd(rg_odd, b, 0b1111);  // g1 b1 | g3 b3
  double* d = &out->r;
  _mm256_storeu_pd(d, _mm256_permute2f128_pd(rg_even, br, 0x20));
  _mm256_storeu_pd(d + 4, _mm256_blend_pd(gb, rg_even, 0b1100));
  _mm256_storeu_pd(d + 8, _mm256_permute2f128_pd(br, gb, 0x31));
}

// Marble at `count` points of texture space (x: their first coordinates, turbulence: t at them).
void marble_colours(const TextureParams& tp, const double* x, const float* turbulence,
                    std::size_t count, Rgb* out) {
  const __m256d k = _mm256_set1_pd(tp.frequency), a = _mm256_set1_pd(tp.amplitude);
  const __m256d limit = _mm256_set1_pd(kSineLimit);
  const __m256d magnitude = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffff));
  for (std::size_t i = 0; i < count; i += 4) {
    const bool whole = i + 4 <= count;
    __m256d lane_x;
    __m128 lane_t;
    if (whole) {
      lane_x = _mm256_loadu_pd(x + i);
      lane_t = _mm_loadu_ps(turbulence + i);
    } else {
      // Lanes past `count` repeat the last point.
      alignas(32) double tail_x[4];
      alignas(16) float tail_t[4];
      for (std::size_t j = 0; j < 4; ++j) {
        tail_x[j] = x[std::min(i + j, count - 1)];
        tail_t[j] = turbulence[std::min(i + j, count - 1)];
      }
      lane_x = _mm256_load_pd(tail_x);
      lane_t = _mm_load_ps(tail_t);
    }
    const __m256d argument = _mm256_fmadd_pd(k, lane_x, _mm256_mul_pd(a, _mm256_cvtps_pd(lane_t)));
    __m256d sine = sin4(argument);
    // Past the limit the reduction loses digits: those lanes take the library's sine.
    const int far =
        _mm256_movemask_pd(_mm256_cmp_pd(_mm256_and_pd(argument, magnitude), limit, _CMP_GT_OQ));
    if (far != 0) {
      alignas(32) double lane_argument[4], lane_sine[4];
      _mm256_store_pd(lane_argument, argument);
      _mm256_store_pd(lane_sine, sine);
      for (int j = 0; j < 4; ++j) {
        if (far & (1 << j)) lane_sine[j] = std::sin(lane_argument[j]);
      }
      sine = _mm256_load_pd(lane_sine);
    }
    __m256d colour[3];
    marble_spline4(sine, colour);
    if (whole) {
      store_colours4(colour, out + i);
    } else {
      alignas(32) Rgb lanes[4];
      store_colours4(colour, lanes);
      std::copy(lanes, lanes + (count - i), out + i);
    }
  }
}

Rgb shells_colour(double radius, double core_turbulence) {
  if (radius > kShellOuter) return kWhite;
  if (radius > kShellInner) return kGreen;
  return {core_turbulence, 0.0, 0.0};
}

double radius(const Chunk& c, std::size_t i) {
  return std::sqrt(c.x[i] * c.x[i] + c.y[i] * c.y[i] + c.z[i] * c.z[i]);
}

void validate(const TextureParams& p) {
  auto fail = [](const std::string& what) { throw std::invalid_argument("texture: " + what); };
  if (!(std::isfinite(p.scale) && p.scale > 0.0)) fail("scale must be finite and positive");
  if (!is_finite(p.offset)) fail("offset must be finite");
  if (p.octaves < 1 || p.octaves > kMaxOctaves) {
    fail("octaves must be 1.." + std::to_string(kMaxOctaves));
  }
  if (!std::isfinite(p.frequency)) fail("frequency must be finite");
  if (!std::isfinite(p.amplitude)) fail("amplitude must be finite");
  if (p.kind == TextureKind::bands &&
      !(p.frequency > 0.0 && std::isfinite(p.high_frequency) && p.high_frequency > 0.0)) {
    fail("bands needs positive frequency and high_frequency");
  }
}

}  // namespace

struct Texture::MeanCache {
  std::once_flag once;
  Rgb mean, standard_error;
};

double clamp_octave_weight(double wavelength, double width, bool fade) {
  if (!(width > 0.0)) return 1.0;
  if (!fade) return wavelength >= width ? 1.0 : 0.0;
  const double x = std::clamp(std::log2(wavelength / width), 0.0, 1.0);
  return x * x * (3.0 - 2.0 * x);
}

Rgb marble_spline(double s) {
  constexpr int segments = static_cast<int>(kMarbleKnots.size()) - 3;
  const double t = std::clamp(0.5 * (s + 1.0), 0.0, 1.0) * segments;
  const int i = std::min(static_cast<int>(t), segments - 1);
  const double f = t - i;
  const auto& k = kMarbleKnots;
  const std::size_t j = static_cast<std::size_t>(i);
  // Catmull-Rom between k[j+1] and k[j+2], written as RenderMan's basis.
  auto channel = [&](double Rgb::*c) {
    const double p0 = k[j].*c, p1 = k[j + 1].*c, p2 = k[j + 2].*c, p3 = k[j + 3].*c;
    const double v =
        0.5 * ((2.0 * p1) + (-p0 + p2) * f + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * f * f +
               (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * f * f * f);
    return std::clamp(v, 0.0, 1.0);
  };
  return {channel(&Rgb::r), channel(&Rgb::g), channel(&Rgb::b)};
}

Texture::Texture(const TextureParams& params)
    : params_(params), mean_(std::make_shared<MeanCache>()) {
  validate(params_);
  octaves_ = make_octave_table(params_);
}

Rgb Texture::eval(const Vec3& p) const {
  Rgb out;
  eval(std::span<const Vec3>(&p, 1), std::span<Rgb>(&out, 1));
  return out;
}

namespace {

// The batched path over `count` points, point_at(i) giving the i-th in object space: chunks of
// texture-space coordinates through the fast path, so no point's colour depends on its batch.
// point_at is called exactly once for each i, in increasing order: Texture::eval over many
// frames relies on it (it walks its frames and nodes alongside), so keep it so.
template <class PointAt>
void eval_batch(const TextureParams& tp, std::size_t count, PointAt&& point_at, Rgb* out) {
  for (std::size_t begin = 0; begin < count; begin += kChunk) {
    Chunk q;
    q.count = std::min(kChunk, count - begin);
    for (std::size_t i = 0; i < q.count; ++i) {
      const Vec3 p = point_at(begin + i);
      q.x[i] = (p.x - tp.offset.x) * tp.scale;
      q.y[i] = (p.y - tp.offset.y) * tp.scale;
      q.z[i] = (p.z - tp.offset.z) * tp.scale;
    }
    Rgb* o = out + begin;
    alignas(32) float a[kChunk], b[kChunk];
    switch (tp.kind) {
      case TextureKind::noise:
        noise(q.xs(), q.ys(), q.zs(), {a, q.count});
        for (std::size_t i = 0; i < q.count; ++i) o[i] = grey(0.5 + 0.5 * a[i]);
        break;
      case TextureKind::turbulence:
        turbulence(q.xs(), q.ys(), q.zs(), tp.octaves, {a, q.count});
        for (std::size_t i = 0; i < q.count; ++i) o[i] = grey(a[i]);
        break;
      case TextureKind::marble:
        turbulence(q.xs(), q.ys(), q.zs(), tp.octaves, {a, q.count});
        marble_colours(tp, q.x, a, q.count, o);
        break;
      case TextureKind::shells: {
        // Only the core needs turbulence; lanes are independent, so gathering the core's points
        // into one batch does not change their bits.
        Chunk core;
        std::array<std::size_t, kChunk> index;
        for (std::size_t i = 0; i < q.count; ++i) {
          if (radius(q, i) > kShellInner) continue;
          index[core.count] = i;
          core.x[core.count] = q.x[i] * kShellCoreFrequency;
          core.y[core.count] = q.y[i] * kShellCoreFrequency;
          core.z[core.count] = q.z[i] * kShellCoreFrequency;
          ++core.count;
        }
        turbulence(core.xs(), core.ys(), core.zs(), tp.octaves, {a, core.count});
        for (std::size_t i = 0; i < q.count; ++i) o[i] = shells_colour(radius(q, i), 0.0);
        for (std::size_t c = 0; c < core.count; ++c) o[index[c]] = shells_colour(0.0, a[c]);
        break;
      }
      case TextureKind::bands: {
        const Chunk low = q.scaled(tp.frequency), high = q.scaled(tp.high_frequency);
        noise(low.xs(), low.ys(), low.zs(), {a, q.count});
        noise(high.xs(), high.ys(), high.zs(), {b, q.count});
        for (std::size_t i = 0; i < q.count; ++i) {
          o[i] = kBandLowColour * (kBandGain * std::abs(a[i])) +
                 kBandHighColour * (kBandGain * std::abs(b[i]));
        }
        break;
      }
    }
  }
}

}  // namespace

void Texture::eval(std::span<const Vec3> points, std::span<Rgb> out) const {
  eval_batch(params_, points.size(), [&](std::size_t i) { return points[i]; }, out.data());
}

namespace {
// A node of a frame, formed as written: both frame evals below go through it, so the points (and
// so the colours) of the two are the same bits.
inline Vec3 frame_point(const Vec3& origin, const Vec3& a, const Vec3& b, const Vec3& c,
                        const Vec3& uvw) {
  return origin + a * uvw.x + b * uvw.y + c * uvw.z;
}
}  // namespace

void Texture::eval(const Vec3& origin, const Vec3& a, const Vec3& b, const Vec3& c,
                   std::span<const Vec3> uvw, std::span<Rgb> out) const {
  eval_batch(
      params_, uvw.size(), [&](std::size_t i) { return frame_point(origin, a, b, c, uvw[i]); },
      out.data());
}

void Texture::eval(std::span<const NodeFrame> frames, std::span<const Vec3> uvw,
                   std::span<Rgb> out) const {
  // eval_batch asks for the points in order, 0, 1, 2, ...: walk the frames and their nodes
  // alongside instead of dividing each index by the node count.
  const std::size_t n = uvw.size();
  std::size_t frame = 0, node = 0;
  eval_batch(
      params_, frames.size() * n,
      [&](std::size_t i) {
        assert(i == frame * n + node);
        (void)i;
        const NodeFrame& f = frames[frame];
        const Vec3 p = frame_point(f.origin, f.a, f.b, f.c, uvw[node]);
        if (++node == n) node = 0, ++frame;
        return p;
      },
      out.data());
}

namespace {

// One octave as the `octave` mode splits it: value amplitude * colour * (|noise| or noise)(f q),
// whose mean and variance replace it where the footprint covers many of its wavelengths.
struct OctaveTerm {
  double frequency = 1.0, amplitude = 1.0;
  Rgb colour;
  double mean = 0.0, variance = 0.0;
  bool is_signed = false;  ///< the noise texture's one octave: noise itself, mean 0
  double channel = 1.0;    ///< the colour's largest channel
};

struct OctaveTerms {
  std::array<OctaveTerm, kMaxOctaves> term;
  std::size_t count = 0;
  Rgb base;  ///< what the texture adds to its octaves (the noise texture's grey 0.5)
  bool grey = true;  ///< every octave white and the base grey: one channel carries the sum
};

// A replaced octave's statistics where the pixels are: on a lattice slice its own mean (and the
// variance of |noise| about it, the 3-d mean square kept: docs/octave.md), else the 3-d ones.
OctaveTerm abs_octave(double frequency, double amplitude, Rgb colour, std::size_t n,
                      std::span<const double> means) {
  const double mean = n < means.size() ? means[n] : kMeanAbsNoise;
  return {frequency, amplitude, colour, mean, std::max(kMeanSquareNoise - mean * mean, 0.0), false};
}

OctaveTerms octave_terms(const TextureParams& tp, std::span<const double> means) {
  OctaveTerms t;
  switch (tp.kind) {
    case TextureKind::noise:
      t.base = grey(0.5);
      t.term[0] = {1.0, 0.5, kWhite, 0.0, kMeanSquareNoise, true};
      t.count = 1;
      break;
    case TextureKind::turbulence:
    case TextureKind::marble:
      for (int n = 0; n < tp.octaves; ++n)
        t.term[std::size_t(n)] = abs_octave(std::ldexp(1.0, n), std::ldexp(1.0, -n), kWhite,
                                            std::size_t(n), means);
      t.count = std::size_t(tp.octaves);
      break;
    case TextureKind::bands:
      t.term[0] = abs_octave(tp.frequency, kBandGain, kBandLowColour, 0, means);
      t.term[1] = abs_octave(tp.high_frequency, kBandGain, kBandHighColour, 1, means);
      t.count = 2;
      break;
    case TextureKind::shells:
      break;  // integrated by plain Gauss (Texture::octave_filters)
  }
  for (std::size_t n = 0; n < t.count; ++n) {
    OctaveTerm& o = t.term[n];
    o.channel = std::max({o.colour.r, o.colour.g, o.colour.b});
    t.grey &= o.colour.r == 1.0 && o.colour.g == 1.0 && o.colour.b == 1.0;
  }
  t.grey &= t.base.r == t.base.g && t.base.g == t.base.b;
  return t;
}

}  // namespace

struct Texture::OctaveTable {
  OctaveTerms terms;  // with the 3-d statistics; a lattice slice's means replace them per pixel
};

std::shared_ptr<const Texture::OctaveTable> Texture::make_octave_table(const TextureParams& params) {
  return std::make_shared<const Texture::OctaveTable>(Texture::OctaveTable{octave_terms(params, {})});
}

namespace {

// The Fourier series of marble's map g(theta) = marble_spline(sin theta), per channel: c_k for
// k = 0..kMapHarmonics, from kMapSamples points of one period (the trapezoid rule, exact for the
// series' own harmonics). Tabulated once, as Heitz et al. (I3D 2013) tabulate a colour map.
constexpr int kMapHarmonics = 64;
constexpr int kMapSamples = 8192;

struct MapSeries {
  std::array<std::array<double, kMapHarmonics + 1>, 3> cosine{}, sine{};  // Re c_k, -Im c_k
};

const MapSeries& map_series() {
  static const MapSeries series = [] {
    MapSeries m;
    for (int j = 0; j < kMapSamples; ++j) {
      const double theta = 2.0 * std::numbers::pi * j / kMapSamples;
      const Rgb g = marble_spline(std::sin(theta));
      const double channel[3] = {g.r, g.g, g.b};
      for (int k = 0; k <= kMapHarmonics; ++k) {
        const double c = std::cos(k * theta) / kMapSamples, s = std::sin(k * theta) / kMapSamples;
        for (int ch = 0; ch < 3; ++ch) {
          m.cosine[std::size_t(ch)][std::size_t(k)] += channel[ch] * c;
          m.sine[std::size_t(ch)][std::size_t(k)] += channel[ch] * s;
        }
      }
    }
    return m;
  }();
  return series;
}

// Marble's spline with its first two derivatives in s (Catmull-Rom: piecewise cubic, C1), for
// the small-spread expansion of the filtered map. Unclamped: the knots lie inside [0, 1].
struct SplineJet {
  Rgb value, first, second;
};
SplineJet marble_spline_jet(double s) {
  constexpr int segments = static_cast<int>(kMarbleKnots.size()) - 3;
  const double t = std::clamp(0.5 * (s + 1.0), 0.0, 1.0) * segments;
  const int i = std::min(static_cast<int>(t), segments - 1);
  const double f = t - i, dt = 0.5 * segments;  // dt / ds
  const auto& k = kMarbleKnots;
  const std::size_t j = static_cast<std::size_t>(i);
  SplineJet jet;
  auto channel = [&](double Rgb::*c) {
    const double p0 = k[j].*c, p1 = k[j + 1].*c, p2 = k[j + 2].*c, p3 = k[j + 3].*c;
    const double a = -p0 + p2, b = 2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3,
                 d = -p0 + 3.0 * p1 - 3.0 * p2 + p3;
    jet.value.*c = 0.5 * (2.0 * p1 + a * f + b * f * f + d * f * f * f);
    jet.first.*c = 0.5 * (a + 2.0 * b * f + 3.0 * d * f * f) * dt;
    jet.second.*c = 0.5 * (2.0 * b + 6.0 * d * f) * dt * dt;
  };
  channel(&Rgb::r);
  channel(&Rgb::g);
  channel(&Rgb::b);
  return jet;
}

// How far theta is from the nearest angle where g = S(sin theta) has a kink in g'': the spline's
// inner knots s = -1/2, 0, 1/2 (the ends s = +-1 are where sin turns, and g is smooth there).
double map_kink_distance(double theta) {
  constexpr double pi = std::numbers::pi;
  constexpr std::array<double, 7> kinks = {0.0,          pi / 6.0,       5.0 * pi / 6.0, pi,
                                           7.0 * pi / 6.0, 11.0 * pi / 6.0, 2.0 * pi};
  double r = std::fmod(theta, 2.0 * pi);
  if (r < 0.0) r += 2.0 * pi;
  double nearest = 2.0 * pi;
  for (const double k : kinks) nearest = std::min(nearest, std::abs(r - k));
  return nearest;
}

}  // namespace

double octave_residual(const std::array<double, 3>& wavelengths) {
  double cells = 1.0;
  for (const double x : wavelengths) cells *= 1.0 + std::max(x, 0.0) / kOctaveCorrelation;
  return 1.0 / std::sqrt(cells);
}

// The two weights' smoothstep of a logarithm: lanes::log2, whose one-lane and eight-lane forms
// agree bit for bit, so that octave_plans can take the weights of a packet's lanes at once and
// give octave_plan's bits (the multiply-add of the smoothstep written out for the same reason).
double octave_kept_weight(double replacement_error, double tolerance) {
  if (!(tolerance > 0.0)) return 1.0;
  if (!(replacement_error > 0.0)) return 0.0;
  const double x = std::clamp(0.5 * (lanes::log2(replacement_error / tolerance) + 1.0), 0.0, 1.0);
  return x * x * std::fma(-2.0, x, 3.0);
}

double octave_resolved_weight(double wavelengths, double order) {
  if (!(wavelengths > 0.0)) return 1.0;
  // Outside the band the smoothstep is flat: the logarithm only inside it (log2 is exact at the
  // band's ends, 1/2 and 2, so the values are the same).
  const double ratio = wavelengths / order;
  if (ratio >= 2.0) return 0.0;
  if (ratio <= 0.5) return 1.0;
  const double x = std::clamp(0.5 * (1.0 - lanes::log2(ratio)), 0.0, 1.0);
  return x * x * std::fma(-2.0, x, 3.0);
}

namespace {

// std::clamp(x, 0, 1) lane by lane (x < 0 ? 0 : 1 < x ? 1 : x; a NaN stays), then the smoothstep.
lanes::Lanes smoothstep_lanes(lanes::Lanes x) {
  using lanes::compare;
  const lanes::Lanes zero = lanes::lanes_of(0.0), one = lanes::lanes_of(1.0);
  x = lanes::select(lanes::select(x, one, compare<_CMP_LT_OQ>(one, x)), zero,
                    compare<_CMP_LT_OQ>(x, zero));
  return x * x * lanes::fnma(lanes::lanes_of(2.0), x, lanes::lanes_of(3.0));
}

}  // namespace

double equivalent_box_factor(double second_moment) {
  return std::sqrt(3.0 * second_moment);
}

double abs_noise_variance() {
  return kMeanSquareNoise - kMeanAbsNoise * kMeanAbsNoise;
}

Rgb marble_map_filtered(double theta, double s) {
  if (s > 0.0 && s <= kMapTaylorSpread && map_kink_distance(theta) >= kMapTaylorReach * s) {
    // A small spread with no kink of g'' within reach: E g(theta + s Z) = g + (s^2 / 2) g'' to
    // 0.266 max|g'''| s^3 (docs/octave.md), g'' = S''(sin) cos^2 - S'(sin) sin for g = S(sin).
    const double u = std::sin(theta), c = std::cos(theta);
    const SplineJet jet = marble_spline_jet(u);
    const Rgb second = jet.second * (c * c) - jet.first * u;
    const Rgb v = jet.value + second * (0.5 * s * s);
    auto unit = [](double x) { return std::clamp(x, 0.0, 1.0); };
    return {unit(v.r), unit(v.g), unit(v.b)};
  }
  const Rgb exact = marble_spline(std::sin(theta));
  if (!(s > 0.0)) return exact;
  // E g(theta + s Z) = sum_k c_k e^{ik theta} e^{-k^2 s^2 / 2}. Written as g(theta) plus the
  // series of the difference, it is exact at s = 0 and its truncation past kMapHarmonics errs by
  // at most sum_{k > K} 2 |c_k| (docs/octave.md). e^{-k^2 s^2/2} by recurrence: the ratio of
  // consecutive terms is e^{-(2k-1) s^2 / 2}.
  const MapSeries& m = map_series();
  const double q = std::exp(-s * s);
  double ratio = std::exp(-0.5 * s * s), damping = 1.0;
  const double c1 = std::cos(theta), s1 = std::sin(theta);
  double ck = 1.0, sk = 0.0;  // cos k theta, sin k theta
  double sum[3] = {0.0, 0.0, 0.0};
  for (std::size_t k = 1; k <= kMapHarmonics; ++k) {
    const double c = ck * c1 - sk * s1, sn = sk * c1 + ck * s1;
    ck = c;
    sk = sn;
    damping *= ratio;
    ratio *= q;
    const double factor = 2.0 * (damping - 1.0);
    for (std::size_t ch = 0; ch < 3; ++ch)
      sum[ch] += factor * (m.cosine[ch][k] * ck + m.sine[ch][k] * sk);
  }
  auto unit = [](double v) { return std::clamp(v, 0.0, 1.0); };
  return {unit(exact.r + sum[0]), unit(exact.g + sum[1]), unit(exact.b + sum[2])};
}

namespace {
double marble_spline_slope();  // below, beside finest_wavelength
}  // namespace

OctaveStats Texture::octave_stats(std::span<const double> octave_means) const {
  const TextureParams& tp = params_;
  const OctaveTerms& t = octaves_->terms;
  // How far a unit of an octave's value moves a colour channel: its colour's largest channel, and
  // for marble the turbulence's amplitude in the sine times the spline's steepest slope.
  const double gain =
      tp.kind == TextureKind::marble ? std::abs(tp.amplitude) * marble_spline_slope() : 1.0;
  OctaveStats stats;
  for (std::size_t n = 0; n < t.count; ++n) {
    const OctaveTerm& o = t.term[n];
    // A lattice slice's own mean, the 3-d mean square kept (docs/octave.md).
    const double mean = !o.is_signed && n < octave_means.size() ? octave_means[n] : o.mean;
    const double variance =
        o.is_signed ? o.variance : std::max(kMeanSquareNoise - mean * mean, 0.0);
    const double scale = o.amplitude * o.channel * gain;
    stats.mean[n] = mean;
    stats.variance[n] = variance;
    stats.error_scale[n] = scale * scale * variance;
    if (n > 0)
      stats.falling &= stats.error_scale[n] <= stats.error_scale[n - 1] &&
                       o.frequency >= t.term[n - 1].frequency;
  }
  for (std::size_t n = t.count; n-- > 0;) {
    const OctaveTerm& o = t.term[n];
    const double share = o.amplitude * stats.mean[n];
    stats.rest_colour[n] = stats.rest_colour[n + 1] + o.colour * share;
    stats.rest_sum[n] = stats.rest_sum[n + 1] + share;
    stats.rest_variance[n] =
        stats.rest_variance[n + 1] + o.amplitude * o.amplitude * stats.variance[n];
  }
  return stats;
}

OctavePlan Texture::octave_plan(const OctaveFootprint& footprint) const {
  OctavePlan plan;
  octave_plan(footprint, octave_stats(footprint.octave_means), plan);
  return plan;
}

void Texture::octave_plan(const OctaveFootprint& footprint, const OctaveStats& stats,
                          OctavePlan& plan) const {
  static_assert(kMaxOctavesInPlan == std::size_t(kMaxOctaves));
  const TextureParams& tp = params_;
  const OctaveTerms& t = octaves_->terms;
  const bool marble = tp.kind == TextureKind::marble;
  plan.count = t.count;
  Rgb replaced = t.base;  // accumulated here, stored once
  double replaced_sum = 0.0, variance_sum = 0.0, finest = 0.0;
  // R_n^2 = error_scale_n / cells_n against the band's ends (tolerance / 2 and 2 tolerance) as
  // products, error_scale_n against their squares times cells_n: the quotient, its square root and
  // the logarithm are taken only inside the band.
  const double low2 = 0.25 * footprint.tolerance * footprint.tolerance,
               high2 = 4.0 * footprint.tolerance * footprint.tolerance;
  // The box's lengths in texture units over kOctaveCorrelation: times f_n, x_k / kOctaveCorrelation
  // (a NaN length counts as 0, a point's).
  const double to_cells = footprint.averaging * tp.scale / kOctaveCorrelation;
  std::array<double, 3> per_wavelength{};
  for (int k = 0; k < 3; ++k)
    per_wavelength[std::size_t(k)] = at_least(footprint.extent[std::size_t(k)] * to_cells, 0.0);
  const bool keep_all = !(footprint.tolerance > 0.0);
  // The box's longest axis in texture units (the nodes cover the box itself, not its equivalent).
  const double longest =
      std::max({footprint.extent[0], footprint.extent[1], footprint.extent[2], 0.0}) * tp.scale;
  // The octaves up to the last kept one (`head`) are summed one by one, with their weights; the
  // rest are all replaced whole and come summed (OctaveStats::rest_*), so the sums do not wait
  // on a chain as long as the texture's octaves. The split depends on the weights alone, so a plan
  // whose tests stopped early has the same sums as one that tested every octave.
  std::size_t n = 0, kept = 0, head = 0;
  for (; n < t.count; ++n) {
    const OctaveTerm& o = t.term[n];
    double cells = 1.0;  // prod_k (1 + x_k / kOctaveCorrelation), as octave_residual
    for (const double e : per_wavelength) cells *= std::fma(e, o.frequency, 1.0);
    const double scale = stats.error_scale[n];  // R_n^2 = scale / cells
    double w = 1.0;
    if (!keep_all) {
      if (!(scale > low2 * cells))
        w = 0.0;
      else if (scale < high2 * cells)
        w = octave_kept_weight(std::sqrt(scale / cells), footprint.tolerance);
    }
    // The panels resolve the octaves kept for their error; an octave that one panel resolves
    // anyway is kept too, at a noise a node and without finer panels (docs/octave.md, "Which
    // octaves").
    finest = std::max(finest, w * o.frequency);
    if (!keep_all && w < 1.0) {
      const double wavelengths = longest * o.frequency;
      const double resolved = octave_resolved_weight(wavelengths, footprint.order);
      // The first octave replaced for its error and too fine for one panel (weight 0 on both
      // counts), where the octaves' error scales fall and their frequencies rise (stats.falling):
      // every finer octave is replaced too, R_n^2 no larger and its wavelengths in the box no
      // fewer (rounding is monotone), so the tests stop here and their weights are the 0 they
      // would give. The 0 of octave_resolved_weight's ratio >= 2, which a finer octave's ratio is
      // too (not a smoothstep that rounds to 0 just inside the band, whose logarithm might not be
      // monotone; nor a negative ratio's 1, which the API, not a job, could ask for).
      if (stats.falling && w == 0.0 && resolved == 0.0 && wavelengths / footprint.order >= 2.0)
        break;
      w = std::max(w, resolved);
    }
    plan.weight[n] = w;
    plan.kept[kept] = std::uint8_t(n);  // kept only if counted: no branch
    kept += w > 0.0;
    head = w > 0.0 ? n + 1 : head;
  }
  plan.kept_count = kept;
  // The octaves the tests stopped at and past: replaced whole.
  for (; n < t.count; ++n) plan.weight[n] = 0.0;
  for (std::size_t m = 0; m < head; ++m) {
    const OctaveTerm& o = t.term[m];
    const double mean = stats.mean[m];
    const double share = o.amplitude * (1.0 - plan.weight[m]);
    // The multiply-adds written out, as octave_plans writes them (GCC would fuse them as it saw
    // fit).
    const double part = share * mean;
    replaced = {std::fma(o.colour.r, part, replaced.r), std::fma(o.colour.g, part, replaced.g),
                std::fma(o.colour.b, part, replaced.b)};
    replaced_sum = std::fma(share, mean, replaced_sum);
    variance_sum = std::fma(share * share, stats.variance[m], variance_sum);
  }
  replaced += stats.rest_colour[head];
  replaced_sum += stats.rest_sum[head];
  variance_sum += stats.rest_variance[head];
  const bool constant = !marble && kept == 0;
  plan.replaced = replaced;
  plan.replaced_sum = replaced_sum;
  plan.spread = 0.0;
  if (marble) {
    plan.spread = std::abs(tp.amplitude) * std::sqrt(variance_sum);
    finest = std::max(finest, std::abs(tp.frequency) / (2.0 * std::numbers::pi));
  }
  plan.resolve_frequency = finest * tp.scale;
  plan.constant = constant;
}

void Texture::octave_plans(const double (*extent)[8], unsigned mask, double averaging,
                           double tolerance, int order, const OctaveStats& stats,
                           OctavePlanLanes& out) const {
  // octave_plan, line for line, for eight lanes at once, with octave_kept_weight and
  // octave_resolved_weight in lanes (their logarithm is lanes::log2 in both). No multiply here
  // feeds an add except as an explicit multiply-add that octave_plan writes too.
  using lanes::compare;
  using lanes::Lanes;
  using lanes::lanes_of;
  using lanes::select;
  const TextureParams& tp = params_;
  const OctaveTerms& t = octaves_->terms;
  const bool marble = tp.kind == TextureKind::marble;
  out.count = t.count;
  out.colour_map = marble;
  const unsigned live = mask & 0xffu;
  const double low2 = 0.25 * tolerance * tolerance, high2 = 4.0 * tolerance * tolerance;
  const double to_cells = averaging * tp.scale / kOctaveCorrelation;
  const Lanes zero = lanes_of(0.0), one = lanes_of(1.0), two = lanes_of(2.0);
  std::array<Lanes, 3> per_wavelength;
  Lanes largest{};  // std::max({x, y, z, 0}): the first of the largest, as max_element keeps it
  for (std::size_t k = 0; k < 3; ++k) {
    const Lanes e = lanes::load(extent[k]);
    const Lanes x = e * lanes_of(to_cells);
    per_wavelength[k] = select(zero, x, compare<_CMP_GT_OQ>(x, zero));  // at_least(x, 0)
    largest = k == 0 ? e : select(largest, e, compare<_CMP_LT_OQ>(largest, e));
  }
  largest = select(largest, zero, compare<_CMP_LT_OQ>(largest, zero));
  const Lanes longest = largest * lanes_of(tp.scale);
  const bool keep_all = !(tolerance > 0.0);
  const Lanes order_lanes = lanes_of(double(order));
  alignas(32) double scratch[8];
  Lanes finest = zero, head = zero, stopped_lanes = zero;
  unsigned stopped = 0;
  std::size_t n = 0;
  for (; n < t.count && (stopped & live) != live; ++n) {
    const OctaveTerm& o = t.term[n];
    const Lanes f = lanes_of(o.frequency);
    Lanes cells = one;
    for (const Lanes& e : per_wavelength) cells = cells * lanes::fma(e, f, one);
    const Lanes scale = lanes_of(stats.error_scale[n]);
    const Lanes was_stopped = stopped_lanes;
    Lanes w = one;
    if (!keep_all) {
      const Lanes above = compare<_CMP_GT_OQ>(scale, lanes_of(low2) * cells);
      w = above & one;
      const Lanes band = above & compare<_CMP_LT_OQ>(scale, lanes_of(high2) * cells);
      if ((lanes::bits(band) & live & ~stopped) != 0) {
        // octave_kept_weight(R, tolerance) with R = sqrt(scale / cells) (0 where R is).
        const Lanes r = lanes::sqrt(scale / cells);
        const Lanes x = lanes_of(0.5) * (lanes::log2(r / lanes_of(tolerance)) + one);
        const Lanes kept = compare<_CMP_GT_OQ>(r, zero) & smoothstep_lanes(x);
        w = select(w, kept, band);
      }
    }
    w = lanes::and_not(was_stopped, w);
    const Lanes wf = w * f;
    finest = select(finest, wf, compare<_CMP_LT_OQ>(finest, wf));  // std::max(finest, w f)
    Lanes stop = zero;
    if (!keep_all) {
      const Lanes partial = compare<_CMP_LT_OQ>(w, one);
      const Lanes wavelengths = longest * f;
      const Lanes ratio = wavelengths / order_lanes;
      // octave_resolved_weight: 1 without a length, 0 from two wavelengths a Gauss point up.
      const Lanes positive = compare<_CMP_GT_OQ>(wavelengths, zero);
      const Lanes beyond = compare<_CMP_GE_OQ>(ratio, two);
      Lanes resolved = select(one, lanes::and_not(beyond, one), positive);
      const Lanes band =
          positive & compare<_CMP_GT_OQ>(ratio, lanes_of(0.5)) & compare<_CMP_LT_OQ>(ratio, two);
      if ((lanes::bits(band & partial) & live & ~stopped) != 0) {
        const Lanes x = lanes_of(0.5) * (one - lanes::log2(ratio));
        resolved = select(resolved, smoothstep_lanes(x), band);
      }
      if (stats.falling)
        stop = compare<_CMP_EQ_OQ>(w, zero) & compare<_CMP_EQ_OQ>(resolved, zero) & beyond;
      // std::max(w, resolved) where the octave is not kept whole for its error.
      w = select(w, select(w, resolved, compare<_CMP_LT_OQ>(w, resolved)), partial);
    }
    // A lane whose tests stopped here or before: this octave and every finer one replaced.
    stopped_lanes = stopped_lanes | stop;
    stopped |= lanes::bits(stop);
    w = lanes::and_not(stopped_lanes, w);
    lanes::store(out.weight[n], w);
    head = select(head, lanes_of(double(n + 1)), compare<_CMP_GT_OQ>(w, zero));
  }
  for (; n < t.count; ++n) lanes::store(out.weight[n], zero);

  // The head's octaves one by one, with their weights (a lane past its head adds a share of 0),
  // then each lane's replaced tail from OctaveStats' suffix sums.
  lanes::store(scratch, head);
  std::array<std::size_t, 8> heads{};
  std::size_t most = 0;
  for (unsigned b = live; b != 0; b &= b - 1) {
    const int k = std::countr_zero(b);
    heads[std::size_t(k)] = std::size_t(scratch[k]);
    most = std::max(most, heads[std::size_t(k)]);
  }
  Lanes red = lanes_of(t.base.r), green = lanes_of(t.base.g), blue = lanes_of(t.base.b);
  Lanes replaced_sum = zero, variance_sum = zero;
  for (std::size_t m = 0; m < most; ++m) {
    const OctaveTerm& o = t.term[m];
    const Lanes in_head = compare<_CMP_LT_OQ>(lanes_of(double(m)), head);
    const Lanes share = in_head & (lanes_of(o.amplitude) * (one - lanes::load(out.weight[m])));
    const Lanes mean = lanes_of(stats.mean[m]);
    const Lanes part = share * mean;
    red = lanes::fma(lanes_of(o.colour.r), part, red);
    green = lanes::fma(lanes_of(o.colour.g), part, green);
    blue = lanes::fma(lanes_of(o.colour.b), part, blue);
    replaced_sum = lanes::fma(share, mean, replaced_sum);
    variance_sum = lanes::fma(share * share, lanes_of(stats.variance[m]), variance_sum);
  }
  alignas(32) double rest[5][8];
  for (std::size_t k = 0; k < 8; ++k) {
    const std::size_t h = heads[k];
    rest[0][k] = stats.rest_colour[h].r;
    rest[1][k] = stats.rest_colour[h].g;
    rest[2][k] = stats.rest_colour[h].b;
    rest[3][k] = stats.rest_sum[h];
    rest[4][k] = stats.rest_variance[h];
  }
  lanes::store(out.replaced[0], red + lanes::load(rest[0]));
  lanes::store(out.replaced[1], green + lanes::load(rest[1]));
  lanes::store(out.replaced[2], blue + lanes::load(rest[2]));
  lanes::store(out.replaced_sum, replaced_sum + lanes::load(rest[3]));
  variance_sum = variance_sum + lanes::load(rest[4]);
  Lanes spread = zero;
  if (marble) {
    spread = lanes_of(std::abs(tp.amplitude)) * lanes::sqrt(variance_sum);
    const Lanes stripe = lanes_of(std::abs(tp.frequency) / (2.0 * std::numbers::pi));
    finest = select(finest, stripe, compare<_CMP_LT_OQ>(finest, stripe));
  }
  lanes::store(out.spread, spread);
  lanes::store(out.resolve_frequency, finest * lanes_of(tp.scale));
}

void OctavePlanLanes::plan(int k, OctavePlan& plan) const {
  plan.count = count;
  std::size_t kept = 0;
  for (std::size_t n = 0; n < count; ++n) {
    const double w = weight[n][k];
    plan.weight[n] = w;
    plan.kept[kept] = std::uint8_t(n);  // kept only if counted: no branch
    kept += w > 0.0;
  }
  plan.kept_count = kept;
  plan.replaced = {replaced[0][k], replaced[1][k], replaced[2][k]};
  plan.replaced_sum = replaced_sum[k];
  plan.spread = spread[k];
  plan.resolve_frequency = resolve_frequency[k];
  plan.constant = !colour_map && kept == 0;
}

namespace {

// A node's colour in the `octave` mode from its frame's plan and kept octaves (their shares, terms
// and noise values), `qx` its x in texture space (marble's stripe).
Rgb octave_colour(const TextureParams& tp, const OctaveTerms& t, const OctavePlan& plan,
                  const double* share, const OctaveTerm* const* term, std::size_t count,
                  const float* values, double qx) {
  if (t.grey) {
    // One channel carries it (turbulence, marble's T, noise): no colour sums.
    double sum = 0.0;
    for (std::size_t k = 0; k < count; ++k) {
      const double value = double(values[k]);
      sum += share[k] * (term[k]->is_signed ? value : std::abs(value));
    }
    return tp.kind == TextureKind::marble
               ? marble_map_filtered(tp.frequency * qx + tp.amplitude * (plan.replaced_sum + sum),
                                     plan.spread)
               : grey(plan.replaced.r + sum);
  }
  Rgb colour = plan.replaced;
  for (std::size_t k = 0; k < count; ++k)
    colour += term[k]->colour * (share[k] * std::abs(double(values[k])));
  return colour;
}

}  // namespace

Rgb Texture::octave_constant(const OctavePlan& plan) const {
  assert(plan.constant && octave_filters());
  return octave_colour(params_, octaves_->terms, plan, nullptr, nullptr, 0, nullptr, 0.0);
}

void Texture::eval_octave(const Vec3& origin, const Vec3& a, const Vec3& b, const Vec3& c,
                          std::span<const Vec3> uvw, const OctavePlan& plan,
                          std::span<Rgb> out) const {
  // One frame of the many-frame call: one body of code, so that the two give the same bits.
  const NodeFrame frame{origin, a, b, c};
  eval_octave(std::span<const NodeFrame>(&frame, 1), std::span<const OctavePlan>(&plan, 1), uvw,
              out);
}

void Texture::eval_octave(std::span<const NodeFrame> frames, std::span<const OctavePlan> plans,
                          std::span<const Vec3> uvw, std::span<Rgb> out) const {
  assert(plans.size() == frames.size() && out.size() == frames.size() * uvw.size());
  const TextureParams& tp = params_;
  if (!octave_filters()) {
    eval(frames, uvw, out);
    return;
  }
  const OctaveTerms& t = octaves_->terms;
  // Every (node, kept octave) pair goes to the fast path, many nodes' (and frames') pairs in one
  // call, so that a few nodes with a few octaves each still fill its vectors; a replaced octave
  // costs nothing, its noise is not evaluated. A point's noise never depends on its call.
  constexpr std::size_t kPairs = 4 * kChunk;
  static_assert(std::size_t(kMaxOctaves) <= kPairs);
  alignas(32) double x[kPairs], y[kPairs], z[kPairs];
  alignas(32) float v[kPairs];
  alignas(32) double qx[kPairs];  // the waiting nodes' x in texture space, for marble's stripe
  // The waiting nodes as runs of one frame's consecutive nodes, and those frames' kept octaves
  // back to back. A run has a node, whose pairs are as many as its frame keeps: the runs and the
  // kept octaves fit in kPairs as the pairs do.
  // A run's nodes run up to the next run's first (the last run's, to `waiting`): the record keeps
  // no node count, whose increment each node would otherwise wait on.
  struct Run {
    Rgb* out;  ///< its first node's colour
    const OctavePlan* plan;
    std::uint32_t pair;   ///< its first node's first pair in x, y, z and v
    std::uint32_t kept;   ///< its frame's first kept octave in kept_share and kept_term
    std::uint32_t count;  ///< the octaves its frame keeps: each node's pairs
    std::uint32_t first;  ///< its first node in qx
  };
  std::array<Run, kPairs> runs;
  std::array<double, kPairs> kept_share;
  std::array<const OctaveTerm*, kPairs> kept_term;
  std::size_t pairs = 0, kept_used = 0, run_count = 0, waiting = 0;
  const auto call = [&] {
    if (pairs > 0) noise({x, pairs}, {y, pairs}, {z, pairs}, {v, pairs});
    for (std::size_t r = 0; r < run_count; ++r) {
      const Run& run = runs[r];
      const std::size_t nodes = (r + 1 < run_count ? runs[r + 1].first : waiting) - run.first;
      const double* share = &kept_share[run.kept];
      const OctaveTerm* const* term = &kept_term[run.kept];
      const float* values = v + run.pair;
      for (std::size_t j = 0; j < nodes; ++j, values += run.count)
        run.out[j] =
            octave_colour(tp, t, *run.plan, share, term, run.count, values, qx[run.first + j]);
    }
    pairs = kept_used = run_count = waiting = 0;
  };

  const std::size_t n = uvw.size();
  for (std::size_t f = 0; f < frames.size(); ++f) {
    const OctavePlan& plan = plans[f];
    // The kept octaves, as the plan lists them.
    const std::size_t count = plan.kept_count;
    const std::uint8_t* index = plan.kept.data();
    std::array<double, kMaxOctaves> frequency;
    for (std::size_t k = 0; k < count; ++k) frequency[k] = t.term[index[k]].frequency;
    const NodeFrame& fr = frames[f];
    if (count == 0) {
      // Every octave replaced: nothing to wait for.
      for (std::size_t i = 0; i < n; ++i) {
        const Vec3 q = (frame_point(fr.origin, fr.a, fr.b, fr.c, uvw[i]) - tp.offset) * tp.scale;
        out[f * n + i] = octave_colour(tp, t, plan, nullptr, nullptr, 0, nullptr, q.x);
      }
      continue;
    }
    for (std::size_t i = 0; i < n;) {
      if (pairs + count > kPairs) call();
      // A run of as many of the frame's nodes as the call has room for. Its record is written
      // field by field in its place: one built on the stack and copied in is read back across
      // its narrow stores (a store-forwarding stall).
      Run& run = runs[run_count++];
      run.out = &out[f * n + i];
      run.plan = &plan;
      run.pair = std::uint32_t(pairs);
      run.kept = std::uint32_t(kept_used);
      run.count = std::uint32_t(count);
      run.first = std::uint32_t(waiting);
      for (std::size_t k = 0; k < count; ++k) {
        const OctaveTerm& term = t.term[index[k]];
        kept_term[kept_used + k] = &term;
        kept_share[kept_used + k] = term.amplitude * plan.weight[index[k]];
      }
      kept_used += count;
      const std::size_t end = i + std::min(n - i, (kPairs - pairs) / count);
      for (; i < end; ++i) {
        const Vec3 q = (frame_point(fr.origin, fr.a, fr.b, fr.c, uvw[i]) - tp.offset) * tp.scale;
        qx[waiting++] = q.x;
        for (std::size_t k = 0; k < count; ++k) {
          x[pairs] = q.x * frequency[k];
          y[pairs] = q.y * frequency[k];
          z[pairs] = q.z * frequency[k];
          ++pairs;
        }
      }
    }
  }
  call();
}

Rgb Texture::eval_clamped(const Vec3& p, const ClampParams& clamp,
                          std::span<const double> octave_means) const {
  const TextureParams& tp = params_;
  const Vec3 q = (p - tp.offset) * tp.scale;
  const double width = clamp.width * tp.scale;
  switch (tp.kind) {
    case TextureKind::noise:
      // One signed octave of mean zero: its mean adds nothing and there is nothing to scale, so
      // every compensation keeps the grey base and the kept part of the octave.
      return grey(0.5 + 0.5 * clamp_octave_weight(1.0, width, clamp.fade) * noise(q));
    case TextureKind::turbulence:
      return grey(clamped_turbulence(q, tp.octaves, width, clamp, octave_means));
    case TextureKind::marble:
      return marble_colour(tp, q.x, clamped_turbulence(q, tp.octaves, width, clamp, octave_means));
    case TextureKind::shells: {
      const double r = length(q);
      if (r > kShellInner) return shells_colour(r, 0.0);
      return shells_colour(r, clamped_turbulence(q * kShellCoreFrequency, tp.octaves,
                                                 width * kShellCoreFrequency, clamp, octave_means));
    }
    case TextureKind::bands: {
      const std::array<Octave, 2> bands = {{{tp.frequency, 1.0, kBandLowColour * kBandGain},
                                            {tp.high_frequency, 1.0, kBandHighColour * kBandGain}}};
      return clamped_octave_sum(bands, q, width, clamp, octave_means);
    }
  }
  return {};
}

namespace {

// The steepest slope of marble's colour spline in s, any channel, over s in [-1, 1]: how far a change
// of its sine's argument can move the colour. Taken once from the spline's cubics.
double marble_spline_slope() {
  static const double slope = [] {
    double steepest = 0.0;
    constexpr int kSteps = 4096;
    for (int i = 0; i < kSteps; ++i) {
      const double s0 = -1.0 + 2.0 * i / kSteps, s1 = -1.0 + 2.0 * (i + 1) / kSteps;
      const Rgb d = (marble_spline(s1) - marble_spline(s0)) * (1.0 / (s1 - s0));
      steepest = std::max({steepest, std::abs(d.r), std::abs(d.g), std::abs(d.b)});
    }
    return 1.01 * steepest;  // a hair over the sampled steepest, for the cubics between samples
  }();
  return slope;
}

}  // namespace

double Texture::finest_wavelength(double swing) const {
  const TextureParams& tp = params_;
  double finest = std::numeric_limits<double>::infinity();
  // An octave of texture-space wavelength `wavelength` whose values span `range`.
  auto octave = [&](double wavelength, double range) {
    if (range > swing) finest = std::min(finest, wavelength / tp.scale);
  };
  // Turbulence's octave n: |noise(2^n q)| / 2^n, wavelength 2^-n, range 2^-n kNoiseBound, times
  // `gain` (the colour's slope in t) and at `frequency` times texture space.
  auto turbulence_octaves = [&](double gain, double frequency) {
    for (int n = 0; n < tp.octaves; ++n)
      octave(std::ldexp(1.0, -n) / frequency, gain * std::ldexp(kNoiseBound, -n));
  };
  switch (tp.kind) {
    case TextureKind::noise:
      octave(1.0, kNoiseBound);  // 0.5 + 0.5 noise spans kNoiseBound
      break;
    case TextureKind::turbulence:
      turbulence_octaves(1.0, 1.0);
      break;
    case TextureKind::marble: {
      // sin(k x + a t): the stripe has wavelength 2 pi / k and can span the whole spline; the
      // turbulence moves the sine's argument by a t, the colour by at most the spline's slope.
      const double slope = marble_spline_slope();
      if (tp.frequency != 0.0) octave(2.0 * std::numbers::pi / std::abs(tp.frequency), 2.0 * slope);
      turbulence_octaves(slope * std::abs(tp.amplitude), 1.0);
      break;
    }
    case TextureKind::shells:
      turbulence_octaves(1.0, kShellCoreFrequency);
      break;
    case TextureKind::bands:
      octave(1.0 / tp.frequency, kBandGain * kNoiseBound);
      octave(1.0 / tp.high_frequency, kBandGain * kNoiseBound);
      break;
  }
  return finest;
}

namespace {

// Two unit vectors spanning the plane with unit normal n: the lattice axes when n is one, so that
// a square of the plane is a whole number of the noise's periods.
void plane_axes(const Vec3& n, Vec3& a, Vec3& b, int& lattice_axis) {
  lattice_axis = -1;
  for (int k = 0; k < 3; ++k)
    if (n[(k + 1) % 3] == 0.0 && n[(k + 2) % 3] == 0.0) lattice_axis = k;
  const Vec3 axes[3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  if (lattice_axis >= 0) {
    a = axes[(lattice_axis + 1) % 3];
    b = axes[(lattice_axis + 2) % 3];
    return;
  }
  int least = 0;  // the axis most nearly in the plane
  for (int k = 1; k < 3; ++k)
    if (std::abs(n[k]) < std::abs(n[least])) least = k;
  a = normalize(cross(n, axes[least]));
  b = cross(n, a);
}

// The mean and standard error of f over one jittered point in each of strata x strata cells of
// the square origin + [0, side)^2 spanned by a and b, evaluated in batches by `batch`.
template <class Batch>
MeanEstimate stratified_square_mean(const Vec3& origin, const Vec3& a, const Vec3& b, double side,
                                    int strata, Batch&& batch) {
  std::uint64_t state = kMeanSeed;
  std::vector<Vec3> points;
  std::vector<Rgb> colours;
  points.reserve(std::size_t(strata) * 4);
  Rgb sum, sum_sq;
  const double cell = side / strata;
  for (int i = 0; i < strata; ++i) {
    points.clear();
    for (int j = 0; j < strata; ++j) {
      const double s = (i + uniform01(state)) * cell, t = (j + uniform01(state)) * cell;
      points.push_back(origin + a * s + b * t);
    }
    colours.resize(points.size());
    batch(points, colours);
    for (const Rgb& c : colours) {
      sum += c;
      sum_sq += c * c;
    }
  }
  const double n = double(strata) * strata;
  const Rgb mean = sum * (1.0 / n);
  const Rgb variance = sum_sq * (1.0 / n) - mean * mean;
  auto root = [n](double v) { return std::sqrt(std::max(v, 0.0) / (n - 1.0)); };
  return {mean, {root(variance.r), root(variance.g), root(variance.b)}};
}

constexpr int kPlaneStrata = 512;  // 2^18 points on a plane
constexpr int kSliceStrata = 256;  // 2^16 points on an octave's slice

}  // namespace

MeanEstimate Texture::plane_mean(const Vec3& normal, double height) const {
  const Vec3 n = normalize(normal);
  Vec3 a, b;
  int lattice_axis;
  plane_axes(n, a, b, lattice_axis);
  // 256 texture-space units a side: the noise's period along the lattice axes.
  const double side = 256.0 / params_.scale;
  return stratified_square_mean(n * height, a, b, side, kPlaneStrata,
                                [&](std::span<const Vec3> p, std::span<Rgb> out) { eval(p, out); });
}

std::vector<double> Texture::slice_octave_means(const Vec3& normal, double along) const {
  const TextureParams& tp = params_;
  const Vec3 n = normalize(normal);
  Vec3 a, b;
  int axis;
  plane_axes(n, a, b, axis);
  std::vector<double> frequencies;
  switch (tp.kind) {
    case TextureKind::noise:
      return {};  // one signed octave: its compensation adds nothing (eval_clamped)
    case TextureKind::turbulence:
    case TextureKind::marble:
    case TextureKind::shells:
      for (int k = 0; k < tp.octaves; ++k)
        frequencies.push_back(std::ldexp(tp.kind == TextureKind::shells ? kShellCoreFrequency : 1.0, k));
      break;
    case TextureKind::bands:
      frequencies = {tp.frequency, tp.high_frequency};
      break;
  }
  if (axis < 0) return {};
  // The plane q_axis = along in object space is q_axis = (along - offset_axis) x scale in texture
  // space (through the origin: -offset_axis x scale).
  const double height = (along - tp.offset[axis]) * tp.scale;
  std::vector<double> means;
  for (const double f : frequencies) {
    // |noise| on the slice f q_axis = f height, over one period of the other two axes.
    Vec3 origin{};
    (axis == 0 ? origin.x : axis == 1 ? origin.y : origin.z) = f * height;
    const MeanEstimate m = stratified_square_mean(
        origin, a, b, 256.0, kSliceStrata, [](std::span<const Vec3> p, std::span<Rgb> out) {
          std::vector<float> v(p.size());
          noise(p, v);
          for (std::size_t i = 0; i < p.size(); ++i) {
            const double x = std::abs(double(v[i]));
            out[i] = {x, x, x};
          }
        });
    means.push_back(m.mean.r);
  }
  return means;
}

Rgb Texture::mean() const {
  std::call_once(mean_->once, [this] {
    const TextureParams& tp = params_;
    Rgb& m = mean_->mean;
    Rgb& se = mean_->standard_error;
    switch (tp.kind) {
      case TextureKind::noise:
        m = grey(0.5);
        return;
      case TextureKind::turbulence:
        m = grey(turbulence_mean(tp.octaves));
        return;
      case TextureKind::bands:
        m = (kBandLowColour + kBandHighColour) * (kBandGain * kMeanAbsNoise);
        return;
      case TextureKind::marble:
      case TextureKind::shells:
        break;
    }
    // Monte Carlo: marble over its points in the noise's period (texture space [0, 256)^3), the
    // shells' core over the ball of radius 0.7 (the two outer shells are exact volume fractions).
    std::uint64_t state = kMeanSeed;
    Rgb sum, sum_sq;
    std::array<Vec3, kChunk> points;
    std::array<Rgb, kChunk> colours;
    for (int done = 0; done < kMeanSamples; done += static_cast<int>(kChunk)) {
      for (Vec3& p : points) {
        if (tp.kind == TextureKind::marble) {
          p = {256.0 * uniform01(state), 256.0 * uniform01(state), 256.0 * uniform01(state)};
        } else {
          do {
            p = Vec3{2.0 * uniform01(state) - 1.0, 2.0 * uniform01(state) - 1.0,
                     2.0 * uniform01(state) - 1.0} *
                kShellInner;
          } while (length(p) > kShellInner);
        }
        // Sampled in texture space, evaluated through the texture's own transform.
        p = p / tp.scale + tp.offset;
      }
      eval(points, colours);
      for (const Rgb& c : colours) {
        sum += c;
        sum_sq += c * c;
      }
    }
    const double n = kMeanSamples;
    const Rgb sample_mean = sum * (1.0 / n);
    const Rgb variance = sum_sq * (1.0 / n) - sample_mean * sample_mean;
    auto root = [](Rgb v) {
      return Rgb{std::sqrt(std::max(v.r, 0.0)), std::sqrt(std::max(v.g, 0.0)),
                 std::sqrt(std::max(v.b, 0.0))};
    };
    const Rgb sample_se = root(variance * (1.0 / (n - 1.0)));
    if (tp.kind == TextureKind::marble) {
      m = sample_mean;
      se = sample_se;
      return;
    }
    const double outer = 1.0 - std::pow(kShellOuter, 3.0);
    const double middle = std::pow(kShellOuter, 3.0) - std::pow(kShellInner, 3.0);
    const double core = std::pow(kShellInner, 3.0);
    m = kWhite * outer + kGreen * middle + sample_mean * core;
    se = sample_se * core;
  });
  return mean_->mean;
}

Rgb Texture::mean_standard_error() const {
  mean();
  return mean_->standard_error;
}

}  // namespace solidfarm
