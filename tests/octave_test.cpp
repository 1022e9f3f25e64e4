// The `octave` mode (issue 14 section 2, docs/octave.md): the octaves longer than the footprint
// integrated by Gauss over the kernel, the shorter ones replaced by their statistics, a colour map
// filtered through the replaced octaves' Gaussian. Each test names the property it can break.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numbers>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "core/job/job.h"
#include "core/lanes.h"
#include "core/quadrature/composite.h"
#include "core/quadrature/kernel.h"
#include "core/quadrature/quadrature.h"
#include "core/render/camera.h"
#include "core/render/render.h"
#include "core/render/tile_check.h"
#include "core/texture/noise.h"
#include "core/texture/texture.h"
#include "tests/test_points.h"

namespace solidfarm {
namespace {

Texture make(TextureKind kind, int octaves = 8) {
  TextureParams params;
  params.kind = kind;
  params.octaves = octaves;
  return Texture(params);
}

// A kernel frame: a box 0.1 wide at a point of no lattice symmetry, and 27 nodes in it.
const Vec3 kOrigin{3.217, 1.493, -7.771};
const Vec3 kA{0.05, 0.0, 0.0}, kB{0.0, 0.0, 0.05}, kC{0.0, 0.001, 0.0};

std::vector<Vec3> nodes() {
  std::vector<Vec3> n;
  for (double x : {-0.77, 0.0, 0.77})
    for (double y : {-0.77, 0.0, 0.77})
      for (double z : {-0.77, 0.0, 0.77}) n.push_back({x, y, z});
  return n;
}

// The footprint of that box scaled by `scale` (its lengths 0.1, 0.1, 0.002 world units).
OctaveFootprint footprint(double scale, double tolerance = 1e-3,
                          std::span<const double> means = {}) {
  return {{0.1 * scale, 0.1 * scale, 0.002 * scale}, 1.0, tolerance, means};
}

std::vector<Rgb> octave_values(const Texture& t, const OctavePlan& plan) {
  const std::vector<Vec3> uvw = nodes();
  std::vector<Rgb> out(uvw.size());
  t.eval_octave(kOrigin, kA, kB, kC, uvw, plan, out);
  return out;
}

// marble_spline(sin(theta + s z)) against the normal density, by the trapezoid rule on [-10, 10].
Rgb brute_filtered_map(double theta, double s, int steps = 200000) {
  Rgb sum;
  double total = 0.0;
  for (int i = 0; i <= steps; ++i) {
    const double z = -10.0 + 20.0 * i / steps;
    const double w = std::exp(-0.5 * z * z) * (i == 0 || i == steps ? 0.5 : 1.0);
    sum += marble_spline(std::sin(theta + s * z)) * w;
    total += w;
  }
  return sum * (1.0 / total);
}

TEST(Octave, AllOctavesFinerThanTheFootprintGiveExactlyTheMean) {
  for (const TextureKind kind : {TextureKind::noise, TextureKind::turbulence, TextureKind::bands}) {
    const Texture t = make(kind);
    const OctavePlan plan = t.octave_plan(footprint(1e7));
    EXPECT_TRUE(plan.constant);
    EXPECT_EQ(plan.resolve_frequency, 0.0);
    for (std::size_t n = 0; n < plan.count; ++n) EXPECT_EQ(plan.weight[n], 0.0);
    for (const Rgb& c : octave_values(t, plan)) EXPECT_NEAR(max_abs_diff(c, t.mean()), 0.0, 1e-12);
  }
  // On a lattice slice, the slice's own octave means (Texture::slice_octave_means).
  const Texture t = make(TextureKind::turbulence);
  const std::vector<double> means = t.slice_octave_means({0.0, 1.0, 0.0});
  ASSERT_EQ(means.size(), 8u);
  double expected = 0.0;
  for (int n = 0; n < 8; ++n) expected += std::ldexp(means[std::size_t(n)], -n);
  for (const Rgb& c : octave_values(t, t.octave_plan(footprint(1e7, 1e-3, means))))
    EXPECT_NEAR(c.r, expected, 1e-12);
  EXPECT_GT(std::abs(expected - turbulence_mean(8)), 1e-4);  // the slice is not the 3-d mean
}

TEST(Octave, MarbleWithEveryOctaveReplacedIsTheGaussianFilteredMap) {
  const Texture t = make(TextureKind::marble);
  const OctavePlan plan = t.octave_plan(footprint(1e7));
  EXPECT_FALSE(plan.constant);  // its stripe still varies over the kernel
  EXPECT_DOUBLE_EQ(plan.resolve_frequency, 1.0 / (2.0 * std::numbers::pi));  // the stripe's
  const double sigma = std::sqrt(abs_noise_variance() * (1.0 - std::pow(0.25, 8)) / 0.75);
  const std::vector<Vec3> uvw = nodes();
  const std::vector<Rgb> got = octave_values(t, plan);
  for (std::size_t i = 0; i < uvw.size(); ++i) {
    const Vec3 p = kOrigin + kA * uvw[i].x + kB * uvw[i].y + kC * uvw[i].z;
    const Rgb want = brute_filtered_map(p.x + turbulence_mean(8), sigma);
    EXPECT_LT(max_abs_diff(got[i], want), 2e-4) << i;
  }
}

TEST(Octave, TheFilteredMapIsTheMapAtZeroAndItsPeriodMeanFarOut) {
  for (double theta : {-2.0, 0.3, 1.2, 4.0}) {
    EXPECT_EQ(max_abs_diff(marble_map_filtered(theta, 0.0), marble_spline(std::sin(theta))), 0.0);
    for (double s : {0.05, 0.3, 1.0, 3.0})
      EXPECT_LT(max_abs_diff(marble_map_filtered(theta, s), brute_filtered_map(theta, s)), 2e-4)
          << theta << " " << s;
  }
  // Small spreads, where the expansion g + s^2/2 g'' serves away from the map's kinks (theta =
  // 0, pi/6, 5 pi/6, ... mod 2 pi, approached here within a hair) and the series near them.
  double worst = 0.0;
  for (double s : {0.001, 0.004, 0.0099})
    for (int i = 0; i < 400; ++i) {
      // 20000 steps of z: 1e-3 apart, 1e-5 of theta at these spreads, far finer than the map.
      const double theta = -7.0 + 14.0 * i / 400 + (i % 3 == 0 ? 1e-3 : 0.0);
      worst = std::max(worst, max_abs_diff(marble_map_filtered(theta, s),
                                           brute_filtered_map(theta, s, 20000)));
    }
  for (double kink : {0.0, std::numbers::pi / 6.0, 5.0 * std::numbers::pi / 6.0})
    for (double off : {-0.05, -0.01, 0.0, 0.01, 0.05})
      worst = std::max(worst, max_abs_diff(marble_map_filtered(kink + off, 0.008),
                                           brute_filtered_map(kink + off, 0.008, 20000)));
  std::printf("filtered map at spreads up to 0.01: within %.2e of the direct integral\n", worst);
  EXPECT_LT(worst, 5e-5);
  Rgb period;
  for (int i = 0; i < 100000; ++i)
    period += marble_spline(std::sin(2.0 * std::numbers::pi * i / 100000)) * 1e-5;
  EXPECT_LT(max_abs_diff(marble_map_filtered(0.7, 20.0), period), 1e-5);  // both numerical
}

// Every octave kept whole: a footprint far smaller than any wavelength. The faintest octaves
// would leave less than the tolerance if replaced (octave 7's a_n sd is 1.2e-3 against 1e-3), but
// one panel resolves them, so they are kept (octave_resolved_weight).
TEST(Octave, AllOctavesCoarserThanTheFootprintGiveGaussOverTheKernel) {
  for (const TextureKind kind :
       {TextureKind::noise, TextureKind::turbulence, TextureKind::marble, TextureKind::bands}) {
    const Texture t = make(kind);
    const OctavePlan plan = t.octave_plan(footprint(1e-9));
    for (std::size_t n = 0; n < plan.count; ++n) EXPECT_EQ(plan.weight[n], 1.0);
    const std::vector<Vec3> uvw = nodes();
    std::vector<Rgb> want(uvw.size());
    t.eval(kOrigin, kA, kB, kC, uvw, want);
    const std::vector<Rgb> got = octave_values(t, plan);
    // Not bit for bit everywhere, and why: eval sums turbulence's octaves in float (one rounding
    // of the running sum an octave, noise.cpp's turbulence_points), eval_octave sums the same float
    // noise values in double. Every term is positive, so each of the octaves - 1 roundings after
    // the first is at most 2^-24 of the total: for turbulence |got - want| <= 7 2^-24 want here
    // (measured 2.6 2^-24, 9e-8), for marble that error in T times |a| and the spline's steepest
    // slope (the map's slope in theta is at most the spline's in sin theta; marble's sine also
    // differs from libm's by a few double ulps). Noise is one signed octave, 0.5 + 0.5 v in both:
    // bit for bit. Bands are two products in double in both, summed in the same order: to a double
    // rounding.
    const double u = std::ldexp(1.0, -24), roundings = t.params().octaves - 1;
    double slope = 0.0;  // the spline's steepest, any channel
    for (int k = 0; k < 20000; ++k) {
      const double s0 = -1.0 + 2.0 * k / 20000, s1 = -1.0 + 2.0 * (k + 1) / 20000;
      slope = std::max(slope, max_abs_diff(marble_spline(s1), marble_spline(s0)) / (s1 - s0));
    }
    TextureParams turbulence_params = t.params();
    turbulence_params.kind = TextureKind::turbulence;
    std::vector<Rgb> turbulence(uvw.size());  // marble's T at the nodes, as eval sums it
    Texture(turbulence_params).eval(kOrigin, kA, kB, kC, uvw, turbulence);
    for (std::size_t i = 0; i < uvw.size(); ++i) {
      const double size = std::max({std::abs(want[i].r), std::abs(want[i].g), std::abs(want[i].b)});
      double bound = 4.0 * std::ldexp(1.0, -52) * size;
      if (kind == TextureKind::noise) bound = 0.0;
      if (kind == TextureKind::turbulence) bound += roundings * u * want[i].r;
      if (kind == TextureKind::marble)
        bound += std::abs(t.params().amplitude) * 1.01 * slope * roundings * u * turbulence[i].r;
      EXPECT_LE(max_abs_diff(got[i], want[i]), bound) << int(kind) << " node " << i;
    }
    // And the nodes are Gauss's over the kernel: one panel an axis, the rule bit for bit.
    const GaussParams gauss{3, false};
    bool capped = true;
    const OctaveFootprint fp = footprint(1e-9);
    const Panels3 panels = octave_panels(fp.extent, plan.resolve_frequency, gauss, 20000, capped);
    EXPECT_FALSE(capped);
    auto integrand = [&](std::span<const Vec3> x, std::span<Rgb> out) {
      t.eval_octave(kOrigin, kA, kB, kC, x, plan, out);
    };
    const QuadratureResult composite = integrate_composite(integrand, Weight::box, gauss, panels);
    const QuadratureResult plain = integrate_gauss(integrand, Weight::box, gauss);
    EXPECT_EQ(std::memcmp(&composite.value, &plain.value, sizeof(Rgb)), 0) << int(kind);
    EXPECT_EQ(composite.evaluations, 27);
  }
}

// The model of what replacing an octave leaves, octave_residual, against the measured spread of
// |noise| averaged over boxes of a x b wavelengths on random planes (32 x 32 points a box): the
// fit is 0.7 wavelengths of correlation (docs/octave.md), within a factor of 1.6 either way here.
TEST(Octave, TheReplacementModelFollowsTheMeasuredResidual) {
  std::mt19937_64 random(1991);
  std::uniform_real_distribution<double> u(0.0, 256.0), angle(0.0, 2.0 * std::numbers::pi);
  const double sd = std::sqrt(abs_noise_variance());
  std::vector<Vec3> points(32 * 32);
  std::vector<float> values(points.size());
  for (const auto& [a, b] : std::vector<std::pair<double, double>>{
           {0.25, 0.25}, {0.25, 4.0}, {0.5, 2.0}, {1.0, 1.0}, {1.0, 8.0}, {3.0, 3.0}, {6.0, 6.0}}) {
    double squares = 0.0;
    constexpr int kBoxes = 300;
    for (int box = 0; box < kBoxes; ++box) {
      // A random orthonormal frame: two of its axes span the box.
      const double t = angle(random), p = angle(random) * 0.5, r = angle(random);
      const Vec3 n{std::sin(p) * std::cos(t), std::sin(p) * std::sin(t), std::cos(p)};
      const Vec3 e1 = normalize(cross(n, std::abs(n.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0}));
      const Vec3 e2 = cross(n, e1);
      const Vec3 x = e1 * std::cos(r) + e2 * std::sin(r), y = cross(n, x);
      const Vec3 origin{u(random), u(random), u(random)};
      for (int i = 0; i < 32; ++i)
        for (int j = 0; j < 32; ++j)
          points[std::size_t(32 * i + j)] =
              origin + x * (a * ((i + 0.5) / 32 - 0.5)) + y * (b * ((j + 0.5) / 32 - 0.5));
      noise(points, values);
      double mean = 0.0;
      for (float v : values) mean += std::abs(double(v)) / double(values.size());
      squares += (mean - kMeanAbsNoise) * (mean - kMeanAbsNoise) / kBoxes;
    }
    const double measured = std::sqrt(squares) / sd, model = octave_residual({a, b, 0.0});
    std::printf("box %.2f x %.2f wavelengths: residual measured %.3f, model %.3f\n", a, b,
                measured, model);
    EXPECT_LT(model / measured, 1.6) << a << " x " << b;
    EXPECT_GT(model / measured, 1.0 / 1.6) << a << " x " << b;
  }
  EXPECT_EQ(octave_residual({0.0, 0.0, 0.0}), 1.0);
}

// The band: the weight is the larger of two smoothsteps over two octaves, of R (slope 0.75 in
// log2 R; R falls with the footprint's scale s at most as fast as s^(-d/2), d axes with extent) and
// of the wavelengths the box spans (slope 0.75 in log2 s), so at fixed nodes the colour moves with
// the footprint only through the weights:
//   |delta| <= 0.75 max(d / 2, 1) |delta log2 s| sum_n a_n c_n max(mu_n, kNoiseBound - mu_n)
// per channel (docs/octave.md). A hard switch (w = 1 iff R >= tolerance) jumps by a_n |v - mu|.
TEST(Octave, TheBandFadesContinuouslyWithTheFootprint) {
  for (double x = -3.0; x < 3.0; x += 1.0 / 64) {
    const double w0 = octave_kept_weight(std::exp2(x), 1.0);
    const double w1 = octave_kept_weight(std::exp2(x + 1.0 / 64), 1.0);
    EXPECT_LE(std::abs(w1 - w0), 0.75 / 64 + 1e-12) << x;
  }
  EXPECT_EQ(octave_kept_weight(0.5, 1.0), 0.0);
  EXPECT_EQ(octave_kept_weight(2.0, 1.0), 1.0);
  EXPECT_EQ(octave_kept_weight(1e-300, 0.0), 1.0);  // no tolerance: every octave kept
  for (double x = -3.0; x < 3.0; x += 1.0 / 64) {
    const double w0 = octave_resolved_weight(std::exp2(x), 2.0);
    const double w1 = octave_resolved_weight(std::exp2(x + 1.0 / 64), 2.0);
    EXPECT_LE(std::abs(w1 - w0), 0.75 / 64 + 1e-12) << x;
  }
  EXPECT_EQ(octave_resolved_weight(1.0, 2.0), 1.0);  // one panel of Gauss-2: 2 nodes a wavelength
  EXPECT_EQ(octave_resolved_weight(4.0, 2.0), 0.0);
  for (double x = -12.0; x < 8.0; x += 0.25) {
    const double r0 = octave_residual({std::exp2(x), std::exp2(x), 0.02 * std::exp2(x)});
    const double r1 = octave_residual({std::exp2(x + 0.25), std::exp2(x + 0.25), 0.02 * std::exp2(x + 0.25)});
    EXPECT_LE(std::log2(r0 / r1), 1.5 * 0.25 + 1e-12) << x;
    EXPECT_GE(std::log2(r0 / r1), 0.0) << x;
  }
  const double step = 1.0 / 16;
  for (const TextureKind kind : {TextureKind::turbulence, TextureKind::bands, TextureKind::noise}) {
    const Texture t = make(kind);
    double amplitude = 0.0;  // sum_n a_n max(mu, kNoiseBound - mu), per channel at most
    if (kind == TextureKind::turbulence) amplitude = 2.0 * (kNoiseBound - kMeanAbsNoise);
    if (kind == TextureKind::bands) amplitude = 2.0 * (kNoiseBound - kMeanAbsNoise);
    if (kind == TextureKind::noise) amplitude = 0.5 * kNoiseBound;
    const double bound = 0.75 * 1.5 * step * amplitude + 1e-9;
    std::vector<Rgb> previous = octave_values(t, t.octave_plan(footprint(std::exp2(-12.0))));
    double largest = 0.0;
    for (double x = -12.0 + step; x <= 16.0; x += step) {
      const std::vector<Rgb> current = octave_values(t, t.octave_plan(footprint(std::exp2(x))));
      for (std::size_t i = 0; i < current.size(); ++i)
        largest = std::max(largest, max_abs_diff(current[i], previous[i]));
      previous = current;
    }
    EXPECT_LE(largest, bound) << int(kind);
    EXPECT_GT(largest, 0.0) << int(kind);
  }
  // Node by node, for turbulence: with v_n the octave's value at the node, the same argument gives
  //   |delta f| <= sum_n a_n 0.75 |delta log2 R_n| |v_n - mu|  (0 for an octave outside the band)
  // which a hard switch (w = 1 iff R >= tolerance, jumping by a_n |v_n - mu|) exceeds.
  const Texture t = make(TextureKind::turbulence);
  const std::vector<Vec3> uvw = nodes();
  std::vector<std::vector<Rgb>> octave_at(8, std::vector<Rgb>(uvw.size()));
  for (int n = 0; n < 8; ++n) {
    TextureParams one;
    one.kind = TextureKind::turbulence;
    one.octaves = 1;
    one.scale = std::ldexp(1.0, n);
    Texture(one).eval(kOrigin, kA, kB, kC, uvw, octave_at[std::size_t(n)]);
  }
  const double sd = std::sqrt(abs_noise_variance()), tolerance = 1e-3;
  auto errors = [&](double x) {  // R_n from the model, for footprint(2^x)
    std::array<double, 8> r{};
    const OctaveFootprint fp = footprint(std::exp2(x), tolerance);
    for (std::size_t n = 0; n < 8; ++n) {
      std::array<double, 3> wavelengths{};
      for (std::size_t k = 0; k < 3; ++k) wavelengths[k] = fp.extent[k] * std::ldexp(1.0, int(n));
      r[n] = std::ldexp(sd, -int(n)) * octave_residual(wavelengths);
    }
    return r;
  };
  // The box's longest axis in octave n's wavelengths (the default order 3's one-panel band).
  auto spans = [&](double x) {
    std::array<double, 8> l{};
    for (std::size_t n = 0; n < 8; ++n) l[n] = 0.1 * std::exp2(x) * std::ldexp(1.0, int(n));
    return l;
  };
  auto hard_values = [&](double x) {
    const std::array<double, 8> r = errors(x), l = spans(x);
    std::vector<double> out(uvw.size(), 0.0);
    for (std::size_t i = 0; i < uvw.size(); ++i)
      for (std::size_t n = 0; n < 8; ++n)
        out[i] += std::ldexp(r[n] >= tolerance || l[n] <= 3.0 ? octave_at[n][i].r : kMeanAbsNoise,
                             -int(n));
    return out;
  };
  std::vector<Rgb> previous = octave_values(t, t.octave_plan(footprint(std::exp2(-12.0), tolerance)));
  std::vector<double> previous_hard = hard_values(-12.0);
  std::array<double, 8> previous_r = errors(-12.0), previous_l = spans(-12.0);
  long hard_breaks = 0, band_steps = 0;
  for (double x = -12.0 + step; x <= 16.0; x += step) {
    const std::vector<Rgb> current = octave_values(t, t.octave_plan(footprint(std::exp2(x), tolerance)));
    const std::vector<double> current_hard = hard_values(x);
    const std::array<double, 8> r = errors(x), l = spans(x);
    for (std::size_t i = 0; i < uvw.size(); ++i) {
      double node_bound = 0.0;
      for (std::size_t n = 0; n < 8; ++n) {
        // |delta max(a, b)| <= max(|delta a|, |delta b|), each 0 outside its band.
        double dw = 0.0;
        const double low = std::min(r[n], previous_r[n]), high = std::max(r[n], previous_r[n]);
        if (high > 0.5 * tolerance && low < 2.0 * tolerance)
          dw = 0.75 * std::abs(std::log2(r[n] / previous_r[n]));
        const double shortest = std::min(l[n], previous_l[n]), longest = std::max(l[n], previous_l[n]);
        if (longest > 1.5 && shortest < 6.0)
          dw = std::max(dw, 0.75 * std::abs(std::log2(l[n] / previous_l[n])));
        node_bound += std::ldexp(dw, -int(n)) * std::abs(octave_at[n][i].r - kMeanAbsNoise);
      }
      band_steps += node_bound > 0.0;
      EXPECT_LE(std::abs(current[i].r - previous[i].r), node_bound + 1e-6) << x << " node " << i;
      hard_breaks += std::abs(current_hard[i] - previous_hard[i]) > node_bound + 1e-6;
    }
    previous = current;
    previous_hard = current_hard;
    previous_r = r;
    previous_l = l;
  }
  std::printf("band at fixed nodes: %ld node-steps inside the band; a hard switch breaks the bound "
              "at %ld of them\n", band_steps, hard_breaks);
  EXPECT_GT(band_steps, 100);
  EXPECT_GT(hard_breaks, 20);
}

// octave_plan stops testing the octaves at the first one replaced on both counts when the
// octaves' error scales fall (OctaveStats::falling): every plan must be, bit for bit, the one
// that tests every octave, over footprints from far below to far above the octaves' wavelengths
// (2^-16 to 2^4), flat or deep, thin or square, at four tolerances (none included) and three
// orders, with and without a lattice slice's own means. A bands texture whose low octave is the
// finer one does not fall, and taking it as falling would change its plans: the guard matters.
TEST(Octave, StoppingAtTheFirstOctaveReplacedOnBothCountsChangesNoPlan) {
  std::vector<double> slice(8);
  for (std::size_t n = 0; n < slice.size(); ++n)
    slice[n] = kMeanAbsNoise * (0.93 + 0.02 * double(n));
  TextureParams reversed;  // bands with its first octave 16 times finer than its second
  reversed.kind = TextureKind::bands;
  reversed.frequency = 16.0;
  reversed.high_frequency = 1.0;
  struct Case {
    Texture texture;
    bool falls;
  };
  const std::vector<Case> cases = {{make(TextureKind::turbulence), true},
                                   {make(TextureKind::marble), true},
                                   {make(TextureKind::bands), true},
                                   {make(TextureKind::noise), true},
                                   {Texture(reversed), false}};
  int stopped = 0, changed = 0;
  for (const Case& c : cases) {
    const Texture& t = c.texture;
    for (const bool own_means : {false, true}) {
      const std::span<const double> means =
          own_means ? std::span<const double>(slice) : std::span<const double>();
      const OctaveStats stats = t.octave_stats(means);
      ASSERT_EQ(stats.falling, c.falls);
      OctaveStats tested = stats, forced = stats;
      tested.falling = false;  // every octave tested
      forced.falling = true;   // the exit taken whether or not the octaves fall
      for (double x = -16.0; x < 4.0; x += 0.125)
        for (const double tolerance : {0.0, 1e-3, 2e-2, 1e-1})
          for (const int order : {1, 2, 4})
            for (const std::array<double, 3>& shape :
                 {std::array<double, 3>{1.0, 1.0, 0.0}, {1.0, 0.05, 0.0}, {1.0, 1.0, 0.3}}) {
              const double e = std::exp2(x);
              const OctaveFootprint f{
                  {shape[0] * e, shape[1] * e, shape[2] * e}, 1.1547, tolerance, {}, order};
              OctavePlan fast, full, wrong;
              t.octave_plan(f, stats, fast);
              t.octave_plan(f, tested, full);
              ASSERT_EQ(fast.count, full.count);
              for (std::size_t n = 0; n < fast.count; ++n)
                ASSERT_TRUE(same_bits(fast.weight[n], full.weight[n])) << c.falls << " " << x;
              ASSERT_TRUE(same_bits(fast.replaced, full.replaced)) << c.falls << " " << x;
              ASSERT_TRUE(same_bits(fast.replaced_sum, full.replaced_sum));
              ASSERT_TRUE(same_bits(fast.spread, full.spread));
              ASSERT_TRUE(same_bits(fast.resolve_frequency, full.resolve_frequency));
              ASSERT_EQ(fast.constant, full.constant);
              // The kept list is the octaves of weight above 0, in order.
              std::vector<std::size_t> above;
              for (std::size_t n = 0; n < full.count; ++n)
                if (full.weight[n] > 0.0) above.push_back(n);
              ASSERT_EQ(fast.kept_count, above.size());
              ASSERT_EQ(full.kept_count, above.size());
              for (std::size_t k = 0; k < above.size(); ++k) {
                ASSERT_EQ(fast.kept[k], above[k]);
                ASSERT_EQ(full.kept[k], above[k]);
              }
              // A plan that stopped early: a zero weight before the last octave.
              stopped += stats.falling && fast.count > 1 && fast.weight[0] == 0.0;
              if (!c.falls) {
                t.octave_plan(f, forced, wrong);
                bool same = same_bits(wrong.replaced, full.replaced);
                for (std::size_t n = 0; n < full.count; ++n)
                  same &= same_bits(wrong.weight[n], full.weight[n]);
                changed += !same;
              }
            }
    }
  }
  EXPECT_GT(stopped, 100);
  EXPECT_GT(changed, 0);  // the reversed bands' plans, had its octaves been taken as falling
}

// The weights' logarithm (lanes::log2): its eight lanes give its one-lane bits, it is exact at
// powers of two (the bands' ends), within 1e-15 of libm's log2 over the normal doubles (or one
// unit in the last place of the result, where that is coarser), and it never falls as x rises
// across the seams of its mantissa (sqrt(2) times a power of two).
TEST(Octave, TheWeightsLogarithmIsOneSequenceInLanesAndCloseToLibms) {
  std::mt19937_64 random(15);
  std::uniform_real_distribution<double> exponent(-1020.0, 1020.0);
  double worst = 0.0;
  for (int round = 0; round < 20000; ++round) {
    alignas(32) double x[8], y[8];
    for (double& v : x) v = std::exp2(exponent(random));
    if (round % 4 == 0) x[round / 4 % 8] = std::exp2(double(round % 2000 - 1000));
    lanes::store(y, lanes::log2(lanes::load(x)));
    for (int k = 0; k < 8; ++k) {
      ASSERT_TRUE(same_bits(y[k], lanes::log2(x[k]))) << x[k];
      const double exact = std::log2(x[k]);
      const double ulp = std::nextafter(std::abs(exact), 1e300) - std::abs(exact);
      ASSERT_LE(std::abs(y[k] - exact), std::max(1e-15, ulp)) << x[k];
      worst = std::max(worst, std::abs(y[k] - exact));
    }
  }
  EXPECT_GT(worst, 0.0);  // a series, not libm's log2 called under another name
  for (int e = -1022; e <= 1023; ++e) ASSERT_EQ(lanes::log2(std::ldexp(1.0, e)), double(e)) << e;
  for (double x = 0.5; x < 2.0; x = std::nextafter(x, 3.0) + 1e-6 * x)
    ASSERT_LE(std::abs(lanes::log2(x) - std::log2(x)), 1e-15) << x;
  for (int e = -30; e <= 30; ++e) {
    double x = std::ldexp(std::numbers::sqrt2, e);
    for (int step = 0; step < 8; ++step) x = std::nextafter(x, 0.0);
    for (int step = 0; step < 16; ++step) {
      const double next = std::nextafter(x, 1e300);
      ASSERT_LE(lanes::log2(x), lanes::log2(next)) << x;
      x = next;
    }
  }
}

// Texture::octave_plans, the renderer's eight plans of a packet at once, is octave_plan lane by
// lane, bit for bit: every lane in its mask, whatever the other lanes hold (NaN among them), over
// the textures, means, tolerances, orders and shapes above, lanes of very different sizes side by
// side (so that lanes stop their tests at different octaves) and masks with lanes missing.
TEST(Octave, EightPlansAtOnceAreEachLanesOctavePlanBitForBit) {
  std::vector<double> slice(8);
  for (std::size_t n = 0; n < slice.size(); ++n)
    slice[n] = kMeanAbsNoise * (0.93 + 0.02 * double(n));
  TextureParams reversed;
  reversed.kind = TextureKind::bands;
  reversed.frequency = 16.0;
  reversed.high_frequency = 1.0;
  const std::vector<Texture> textures = {make(TextureKind::turbulence), make(TextureKind::marble),
                                         make(TextureKind::bands), make(TextureKind::noise),
                                         Texture(reversed)};
  const std::array<std::array<double, 3>, 4> shapes = {
      std::array<double, 3>{1.0, 1.0, 0.0}, {1.0, 0.05, 0.0}, {1.0, 1.0, 0.3}, {0.0, 0.0, 0.0}};
  std::mt19937_64 random(14);
  std::uniform_real_distribution<double> log_size(-16.0, 4.0);
  int compared = 0, in_band = 0, stopped_apart = 0;
  for (const Texture& t : textures)
    for (const bool own_means : {false, true}) {
      const OctaveStats stats =
          t.octave_stats(own_means ? std::span<const double>(slice) : std::span<const double>());
      for (int round = 0; round < 60; ++round)
        for (const double tolerance : {0.0, 1e-3, 2e-2, 1e-1, 3e-1})
          for (const int order : {1, 2, 4}) {
            alignas(32) double extent[3][8];
            for (int k = 0; k < 8; ++k) {
              const std::array<double, 3>& shape = shapes[std::size_t(random() % 4)];
              const double e = std::exp2(log_size(random));
              for (int a = 0; a < 3; ++a) extent[a][k] = shape[std::size_t(a)] * e;
            }
            const unsigned mask = round % 3 == 0 ? 0xffu : unsigned(random() % 256);
            for (int k = 0; k < 8; ++k)  // a lane outside the mask holds no number
              if ((mask >> k & 1) == 0) extent[k % 3][k] = std::nan("");
            const double averaging = round % 2 == 0 ? 1.0 : 1.1547;
            OctavePlanLanes lanes;
            t.octave_plans(extent, mask, averaging, tolerance, order, stats, lanes);
            std::size_t first_zero_min = 99, first_zero_max = 0;
            for (int k = 0; k < 8; ++k) {
              if ((mask >> k & 1) == 0) continue;
              const OctaveFootprint f{
                  {extent[0][k], extent[1][k], extent[2][k]}, averaging, tolerance, {}, order};
              OctavePlan one, many;
              t.octave_plan(f, stats, one);
              lanes.plan(k, many);
              ASSERT_EQ(many.count, one.count);
              for (std::size_t n = 0; n < one.count; ++n) {
                ASSERT_TRUE(same_bits(many.weight[n], one.weight[n]))
                    << n << " " << k << " " << extent[0][k] << " " << tolerance << " " << order;
                in_band += one.weight[n] > 0.0 && one.weight[n] < 1.0;
              }
              ASSERT_EQ(many.kept_count, one.kept_count);
              for (std::size_t n = 0; n < one.kept_count; ++n) ASSERT_EQ(many.kept[n], one.kept[n]);
              ASSERT_TRUE(same_bits(many.replaced, one.replaced));
              ASSERT_TRUE(same_bits(many.replaced_sum, one.replaced_sum));
              ASSERT_TRUE(same_bits(many.spread, one.spread));
              ASSERT_TRUE(same_bits(many.resolve_frequency, one.resolve_frequency));
              ASSERT_EQ(many.constant, one.constant);
              ++compared;
              std::size_t first_zero = one.count;
              for (std::size_t n = one.count; n-- > 0;)
                if (one.weight[n] == 0.0) first_zero = n;
              first_zero_min = std::min(first_zero_min, first_zero);
              first_zero_max = std::max(first_zero_max, first_zero);
            }
            stopped_apart += first_zero_max > first_zero_min + 1;
          }
    }
  EXPECT_GT(compared, 30000);
  EXPECT_GT(in_band, 1000);       // the smoothsteps' bands, where the lanes call them one by one
  EXPECT_GT(stopped_apart, 500);  // packets whose lanes' tests end octaves apart
}

// The footprint of image point (x, y) on the plane y = 0 as the renderer forms it for a hit there
// (figure 4's ground), with the ray's image derivatives; false for the sky.
bool ground_footprint(const Camera& camera, double x, double y, Footprint& f, Vec3& dx, Vec3& dy) {
  const Ray ray = camera.ray(x, y);
  if (!(ray.direction.y < 0.0)) return false;
  const double t = -ray.origin.y / ray.direction.y;
  f.hit = ray.origin + ray.direction * t;
  f.normal = {0.0, 1.0, 0.0};
  f.eye = ray.origin;
  f.ray_direction = ray.direction;
  f.camera_right = camera.right();
  f.camera_up = camera.up();
  f.distance = t;
  f.cone = camera.cone();
  f.entry = t;
  camera.image_derivatives(ray.direction, dx, dy);
  return true;
}

// Along the plane's distance, figure 4's view: pixel to pixel down a column, the real pixel and
// K_surf boxes, their own panels. The octave value is f = sum_n a_n (w_n Q_n + (1 - w_n) mu), Q_n
// octave n's composite average over the pixel's box with the pixel's panels; so
//   |f' - f| <= sum_n a_n w_n' |Q_n' - Q_n| (the texture's own change, as the nodes see it)
//             + sum_n a_n |w_n' - w_n| |Q_n - mu|,
// where |w' - w| <= 0.75 |log2(R_n' / R_n)| where [R_n, R_n'] meets the band (tolerance / 2,
// 2 tolerance) and 0 elsewhere (docs/octave.md): no band edge anywhere. The panels themselves are
// continuous in the footprint (Composite.TheIntegralIsContinuousInThePanels).
TEST(Octave, AdjacentPixelsAlongThePlanesDistanceChangeWithinTheBound) {
  CameraParams view;
  view.eye = {0.0, 1.0, 0.0};
  view.look_at = {0.0, 0.75, 4.0};
  const Camera camera(view, 320, 240);
  TextureParams params;
  params.kind = TextureKind::turbulence;
  params.scale = 4.0;
  params.offset = {0.0, -0.37, 0.0};
  const Texture texture(params);
  std::vector<Texture> octave;  // octave n alone: |noise(2^n q)|, q = (p - offset) 4
  for (int n = 0; n < 8; ++n) {
    TextureParams one = params;
    one.octaves = 1;
    one.scale = std::ldexp(4.0, n);
    octave.emplace_back(one);
  }
  const double tolerance = 1e-2, sd = std::sqrt(abs_noise_variance());
  for (const KernelKind kernel : {KernelKind::pixel, KernelKind::surface}) {
    const GaussParams gauss{2, false};
    const double reach = kNoiseBound - kMeanAbsNoise;  // >= mu: max(mu, bound - mu)
    double previous_f = 0.0;
    std::array<double, 8> previous_q{}, previous_r{}, previous_l{};
    int rows = 0, band_rows = 0;
    for (int y = 239; y >= 0; --y) {
      Footprint f;
      Vec3 dx, dy;
      if (!ground_footprint(camera, 160.5, y + 0.5, f, dx, dy)) continue;  // the sky
      const Box box = kernel == KernelKind::pixel ? pixel_box(f, dx, dy, Weight::box, 0.0, 1.0)
                                                  : surface_box(f, 0.01, 1.0);
      const Vec3 u = box.u * box.half_u, v = box.v * box.half_v, w = box.w * box.half_w;
      const std::array<double, 3> extent{2.0 * box.half_u, 2.0 * box.half_v, 2.0 * box.half_w};
      const OctavePlan plan = texture.octave_plan({extent, 1.0, tolerance, {}, gauss.order});
      bool capped = false;
      const Panels3 panels = octave_panels(extent, plan.resolve_frequency, gauss, 20000, capped);
      const double value =
          plan.constant
              ? plan.replaced.r
              : integrate_composite([&](std::span<const Vec3> uvw, std::span<Rgb> out) {
                  texture.eval_octave(box.center, u, v, w, uvw, plan, out);
                }, Weight::box, gauss, panels).value.r;
      std::array<double, 8> q{}, r{}, l{};
      const double longest = std::max({extent[0], extent[1], extent[2]}) * 4.0;
      for (std::size_t n = 0; n < 8; ++n) {
        l[n] = longest * std::ldexp(1.0, int(n));  // the box's longest axis in wavelengths
        q[n] = integrate_composite([&](std::span<const Vec3> uvw, std::span<Rgb> out) {
                 octave[n].eval(box.center, u, v, w, uvw, out);
               }, Weight::box, gauss, panels).value.r;
        // The replacement error, from the model itself (not from the plan).
        std::array<double, 3> wavelengths{};
        for (std::size_t k = 0; k < 3; ++k) wavelengths[k] = extent[k] * std::ldexp(4.0, int(n));
        r[n] = std::ldexp(sd, -int(n)) * octave_residual(wavelengths);
      }
      if (rows > 0) {
        double own = 0.0, band = 0.0;
        for (std::size_t n = 0; n < 8; ++n) {
          const double a = std::ldexp(1.0, -int(n));
          const double low = std::min(r[n], previous_r[n]), high = std::max(r[n], previous_r[n]);
          double dw = high > 0.5 * tolerance && low < 2.0 * tolerance
                          ? 0.75 * std::abs(std::log2(r[n] / previous_r[n]))
                          : 0.0;
          // and the one-panel band of order 2: longest axis between 1 and 4 wavelengths
          const double shortest = std::min(l[n], previous_l[n]), spanned = std::max(l[n], previous_l[n]);
          if (spanned > 1.0 && shortest < 4.0)
            dw = std::max(dw, 0.75 * std::abs(std::log2(l[n] / previous_l[n])));
          own += a * plan.weight[n] * std::abs(q[n] - previous_q[n]);
          const double off = std::abs(previous_q[n] - kMeanAbsNoise);
          EXPECT_LE(off, reach);
          band += a * dw * off;
        }
        band_rows += band > 0.0;
        EXPECT_LE(std::abs(value - previous_f), own + band + 1e-5) << "row " << y;
      }
      previous_f = value;
      previous_q = q;
      previous_r = r;
      previous_l = l;
      ++rows;
    }
    EXPECT_GT(rows, 100);
    EXPECT_GT(band_rows, 20) << int(kernel);  // octaves do cross the band down this column
  }
}

// marble_map_filtered's constants for the continuity bound (docs/octave.md, "Continuity"): per
// channel, the steepest slope of the map g(theta) = marble_spline(sin theta) (central differences
// over 2^16 angles, 1 % added: |dG/dtheta| <= max|g'| for the exact Gaussian-filtered map, whose
// derivative is g' averaged), the same times sqrt(2 / pi) for the spread (|dG/ds| = |E g'(theta +
// s Z) Z| <= max|g'| E|Z|), and the jump where the map switches between its small-spread expansion
// and its 64 harmonics (kMapSwitchJump, measured in
// TheFilteredMapsBranchesMeetWithinTheSwitchJump).
struct MapBounds {
  std::array<double, 3> theta{}, spread{};
};
constexpr double kMapSwitchJump = 1e-5;

MapBounds map_bounds() {
  MapBounds m;
  constexpr int kSteps = 1 << 16;
  const double h = 1e-5;
  for (int i = 0; i < kSteps; ++i) {
    const double t = 2.0 * std::numbers::pi * i / kSteps;
    const Rgb d = (marble_spline(std::sin(t + h)) - marble_spline(std::sin(t - h))) * (0.5 / h);
    m.theta[0] = std::max(m.theta[0], std::abs(d.r));
    m.theta[1] = std::max(m.theta[1], std::abs(d.g));
    m.theta[2] = std::max(m.theta[2], std::abs(d.b));
  }
  for (std::size_t c = 0; c < 3; ++c) {
    m.theta[c] *= 1.01;
    m.spread[c] = m.theta[c] * std::sqrt(2.0 / std::numbers::pi);
  }
  return m;
}

double channel(const Rgb& c, std::size_t k) {
  return k == 0 ? c.r : k == 1 ? c.g : c.b;
}

// Whether marble_map_filtered takes its expansion at (theta, s): s in (0, kMapTaylorSpread] and no
// kink of g'' (sin theta at the spline's inner knots: theta = 0, pi/6, 5 pi/6, ... mod 2 pi)
// within kMapTaylorReach s (texture.cpp's rule, written out again).
bool map_expansion(double theta, double s) {
  if (!(s > 0.0 && s <= kMapTaylorSpread)) return false;
  constexpr double pi = std::numbers::pi;
  double r = std::fmod(theta, 2.0 * pi);
  if (r < 0.0) r += 2.0 * pi;
  double nearest = 2.0 * pi;
  for (const double k :
       {0.0, pi / 6.0, 5.0 * pi / 6.0, pi, 7.0 * pi / 6.0, 11.0 * pi / 6.0, 2.0 * pi})
    nearest = std::min(nearest, std::abs(r - k));
  return nearest >= kMapTaylorReach * s;
}

// The filtered map's two branches meet with a jump, where the spread reaches kMapTaylorSpread and
// where a kink of g'' comes within kMapTaylorReach s: the difference between the expansion and the
// 64 harmonics there, at most the sum of their errors against the exact integral (at s = 0.01 the
// harmonics' is up to 1.8e-5, the expansion's 3e-8). Measured a hair either side of every
// boundary; and inside each branch the map's difference quotients stay within map_bounds()'s
// slopes, which the continuity bound below uses. Mutations that fail it: the expansion's s^2 / 2
// made 0.6 s^2 / 2, the harmonics' damping e^{-4 s^2}, the expansion never taken, a channel of
// the harmonics' sum scaled by 1.05.
TEST(Octave, TheFilteredMapsBranchesMeetWithinTheSwitchJump) {
  double jump = 0.0, jump_at_spread = 0.0, jump_at_kinks = 0.0;
  // s = kMapTaylorSpread: the expansion at s, the harmonics just above it.
  for (int i = 0; i < 200000; ++i) {
    const double theta = 2.0 * std::numbers::pi * (i + 0.5) / 200000;
    if (!map_expansion(theta, kMapTaylorSpread)) continue;
    const double above = std::nextafter(kMapTaylorSpread, 1.0);
    ASSERT_FALSE(map_expansion(theta, above));
    jump_at_spread =
        std::max(jump_at_spread, max_abs_diff(marble_map_filtered(theta, kMapTaylorSpread),
                                              marble_map_filtered(theta, above)));
  }
  // theta = kink +- kMapTaylorReach s, for s up to kMapTaylorSpread: a hair either side.
  constexpr double pi = std::numbers::pi;
  for (const double kink : {0.0, pi / 6.0, 5.0 * pi / 6.0, pi, 7.0 * pi / 6.0, 11.0 * pi / 6.0})
    for (int i = 1; i <= 4000; ++i) {
      const double s = kMapTaylorSpread * i / 4000;
      for (const double side : {-1.0, 1.0}) {
        const double edge = kink + side * kMapTaylorReach * s;
        const double in = edge + side * 1e-9, out = edge - side * 1e-9;
        ASSERT_TRUE(map_expansion(in, s)) << kink << " " << s;
        ASSERT_FALSE(map_expansion(out, s)) << kink << " " << s;
        jump_at_kinks = std::max(
            jump_at_kinks, max_abs_diff(marble_map_filtered(in, s), marble_map_filtered(out, s)));
      }
    }
  jump = std::max(jump_at_spread, jump_at_kinks);
  std::printf("filtered map's switch: jump %.3e at s = %.2f, %.3e at the kinks' reach\n",
              jump_at_spread, kMapTaylorSpread, jump_at_kinks);
  EXPECT_LE(jump, kMapSwitchJump);
  EXPECT_GT(jump, 0.2 * kMapSwitchJump);  // a real jump, which the bound must carry
  // Inside a branch the map moves no faster than the slopes map_bounds() gives it.
  const MapBounds bounds = map_bounds();
  double worst_theta = 0.0, worst_spread = 0.0;
  const double dt = 1e-4;
  for (const double s : {0.0, 0.002, 0.006, 0.0099, 0.0101, 0.03, 0.1, 0.3, 1.0, 3.0}) {
    const double ds = s < kMapTaylorSpread ? 1e-5 : 1e-4;
    for (int i = 0; i < 15708; ++i) {
      const double theta = 4.0 * i * dt;
      const Rgb g = marble_map_filtered(theta, s);
      const bool branch = map_expansion(theta, s);
      const Rgb along = marble_map_filtered(theta + dt, s),
                wider = marble_map_filtered(theta, s + ds);
      for (std::size_t c = 0; c < 3; ++c) {
        if (map_expansion(theta + dt, s) == branch)
          worst_theta = std::max(
              worst_theta, std::abs(channel(along, c) - channel(g, c)) / (dt * bounds.theta[c]));
        if (map_expansion(theta, s + ds) == branch)
          worst_spread = std::max(
              worst_spread, std::abs(channel(wider, c) - channel(g, c)) / (ds * bounds.spread[c]));
      }
    }
  }
  std::printf(
      "filtered map's slopes against the bound's: theta %.4f, spread %.4f (slopes %.3f %.3f "
      "%.3f)\n",
      worst_theta, worst_spread, bounds.theta[0], bounds.theta[1], bounds.theta[2]);
  EXPECT_LE(worst_theta, 1.0);
  EXPECT_LE(worst_spread, 1.0);
  EXPECT_GT(worst_theta, 0.9);  // the slope is the map's own, not a loose one
}

// The octave terms of a texture as docs/octave.md's table gives them: t = B + sum_n a_n c_n v_n,
// v_n = |noise(f_n q)|; the rebuilt pixels below reproduce the renderer's from them.
struct Term {
  double frequency, amplitude;
  Rgb colour;
};

std::vector<Term> terms_of(const TextureParams& p) {
  std::vector<Term> terms;
  if (p.kind == TextureKind::bands) {
    terms.push_back({p.frequency, 2.0, {1.0, 0.0, 0.0}});
    terms.push_back({p.high_frequency, 2.0, {0.0, 1.0, 0.0}});
  } else {  // turbulence, and marble's T
    for (int n = 0; n < p.octaves; ++n)
      terms.push_back({std::ldexp(1.0, n), std::ldexp(1.0, -n), {1.0, 1.0, 1.0}});
  }
  return terms;
}

// One pixel of a plane y = 0 in the octave mode, rebuilt from the library's functions: its box, its
// plan, its panels, the composite rule's nodes and normalised weights, each octave's |noise| there.
struct Rebuilt {
  bool textured = false;
  Rgb value;  // the integral of t_oct over the nodes, as the renderer forms it
  OctavePlan plan;
  std::vector<double> weight, qx;      // per node: its weight, its x in texture space
  std::vector<std::vector<double>> v;  // v[n][j]: |noise(f_n q_j)|
  std::vector<double> r, l;            // the model's R_n; the box's longest axis in wavelengths
};

// Marble's integral over `nodes` with `plan`: sum_j W_j G(k x_j + a (replaced + sum_n a_n w_n
// v_nj), s).
Rgb marble_over(const TextureParams& tp, const std::vector<Term>& terms, const Rebuilt& nodes,
                const OctavePlan& plan) {
  Rgb sum;
  for (std::size_t j = 0; j < nodes.weight.size(); ++j) {
    double t = 0.0;
    for (std::size_t n = 0; n < terms.size(); ++n)
      if (plan.weight[n] > 0.0) t += terms[n].amplitude * plan.weight[n] * nodes.v[n][j];
    sum += marble_map_filtered(tp.frequency * nodes.qx[j] + tp.amplitude * (plan.replaced_sum + t),
                               plan.spread) *
           nodes.weight[j];
  }
  return sum;
}

Rebuilt rebuild(const Texture& texture, const std::vector<Term>& terms, const OctaveStats& stats,
                const VariantParams& variant, const Camera& camera, int x, int y) {
  Rebuilt out;
  Footprint f;
  Vec3 dx, dy;
  if (!ground_footprint(camera, x + 0.5, y + 0.5, f, dx, dy)) return out;  // the sky
  out.textured = true;
  const Box box = variant.kernel == KernelKind::pixel
                      ? pixel_box(f, dx, dy, variant.weight, variant.depth, variant.spread)
                      : surface_box(f, variant.depth, variant.spread);
  const std::array<double, 3> extent{2.0 * box.half_u, 2.0 * box.half_v, 2.0 * box.half_w};
  const double averaging = equivalent_box_factor(pixel_filter_second_moment(variant.weight));
  texture.octave_plan({extent, averaging, variant.adaptive.tolerance, {}, variant.gauss.order},
                      stats, out.plan);
  bool capped = false;
  const Panels3 panels = octave_panels(extent, out.plan.resolve_frequency, variant.gauss,
                                       std::max(variant.adaptive.budget, 1L), capped);
  const TextureParams& tp = texture.params();
  const Vec3 a = box.u * box.half_u, b = box.v * box.half_v, c = box.w * box.half_w;
  std::array<CompositeAxis, 3> axes;
  for (std::size_t k = 0; k < 3; ++k)
    axes[k] = composite_axis(variant.weight, variant.gauss, panels.panels[k], panels.flat[k]);
  const double total = axes[0].sum * axes[1].sum * axes[2].sum;
  std::vector<Vec3> q;
  for (int i = 0; i < axes[0].count; ++i)
    for (int j = 0; j < axes[1].count; ++j)
      for (int k = 0; k < axes[2].count; ++k) {
        q.push_back((box.center + a * axes[0].t[std::size_t(i)] + b * axes[1].t[std::size_t(j)] +
                     c * axes[2].t[std::size_t(k)] - tp.offset) *
                    tp.scale);
        out.weight.push_back(axes[0].a[std::size_t(i)] * axes[1].a[std::size_t(j)] *
                             axes[2].a[std::size_t(k)] / total);
        out.qx.push_back(q.back().x);
      }
  std::vector<Vec3> points(q.size());
  std::vector<float> values(q.size());
  const double longest = std::max({extent[0], extent[1], extent[2]}) * tp.scale;
  for (std::size_t n = 0; n < terms.size(); ++n) {
    for (std::size_t j = 0; j < q.size(); ++j) points[j] = q[j] * terms[n].frequency;
    noise(points, values);
    out.v.emplace_back(q.size());
    for (std::size_t j = 0; j < q.size(); ++j) out.v[n][j] = std::abs(double(values[j]));
    std::array<double, 3> wavelengths{};
    for (std::size_t k = 0; k < 3; ++k)
      wavelengths[k] = extent[k] * averaging * tp.scale * terms[n].frequency;
    out.r.push_back(std::sqrt(stats.error_scale[n]) * octave_residual(wavelengths));
    out.l.push_back(longest * terms[n].frequency);
  }
  if (out.plan.constant) {
    out.value = texture.octave_constant(out.plan);
  } else if (tp.kind == TextureKind::marble) {
    out.value = marble_over(tp, terms, out, out.plan);
  } else {
    out.value = out.plan.replaced;
    for (std::size_t n = 0; n < terms.size(); ++n) {
      double average = 0.0;
      for (std::size_t j = 0; j < q.size(); ++j) average += out.weight[j] * out.v[n][j];
      out.value += terms[n].colour * (terms[n].amplitude * out.plan.weight[n] * average);
    }
  }
  return out;
}

// The most a weight can move between two footprints (docs/octave.md): 0.75 |delta log2| of R_n
// where [R_n, R_n'] meets the error band (tolerance / 2, 2 tolerance), of L_n where [L_n, L_n']
// meets the one-panel band (order / 2, 2 order), the larger of the two.
double weight_step(const Rebuilt& p, const Rebuilt& c, std::size_t n, double tolerance, int order) {
  double dw = 0.0;
  if (std::max(p.r[n], c.r[n]) > 0.5 * tolerance && std::min(p.r[n], c.r[n]) < 2.0 * tolerance)
    dw = 0.75 * std::abs(std::log2(c.r[n] / p.r[n]));
  if (std::max(p.l[n], c.l[n]) > 0.5 * order && std::min(p.l[n], c.l[n]) < 2.0 * order)
    dw = std::max(dw, 0.75 * std::abs(std::log2(c.l[n] / p.l[n])));
  return dw;
}

// Along the plane's distance in RENDERED pixels: the real Renderer draws 8 columns (one packet:
// plans in lanes over the pixel kernel, the gathered path, the slice's own octave means) of figure
// 4's view to the horizon, for turbulence, bands and marble, over the pixel kernel and K_surf, and
// every pixel-to-pixel step down a column, in every channel, stays within docs/octave.md's bound:
//   linear (turbulence, bands): |F' - F| <= sum_n a_n c_n (w_n' |Q_n' - Q_n| + dw_n |Q_n - mu_n|),
//   marble: |F' - F| <= |G(N', P') - G(N, P')| (the nodes moved, one plan)
//             + max|g'| |a| sum_n a_n dw_n E_N|v_n - mu_n| + sqrt(2/pi) max|g'| |a| |ds|
//             + 3 kMapSwitchJump where the spread is at most kMapTaylorSpread,
// with dw_n from the model (weight_step), not from the plans. The bound's per-pixel quantities are
// rebuilt here (rebuild), and the rebuilt pixel must be the rendered one, to float rounding.
TEST(Octave, RenderedPixelsAlongThePlanesDistanceChangeWithinTheBound) {
  const MapBounds map = map_bounds();
  const std::string header = R"([job]
name = "continuity"
width = 320
height = 240
tile = 16
[camera]
eye = [0.0, 1.0, 0.0]
look_at = [0.0, 0.75, 4.0]
[light]
direction = [0.0, -1.0, 0.0]
ambient = 1.0
[[object]]
shape = "plane"
center = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
texture = "t"
[[variant]]
name = "pixel"
mode = "octave"
kernel = "pixel"
weight = "gaussian"
depth = 0.0
order = 2
tolerance = 1e-2
[[variant]]
name = "surface"
mode = "octave"
order = 2
tolerance = 1e-2
[texture.t]
)";
  const Rect rect{160, 0, 168, 240};
  for (const char* texture_keys :
       {"kind = \"turbulence\"\nscale = 4.0\noffset = [0.0, -0.37, 0.0]\n",
        "kind = \"bands\"\nscale = 4.0\n",
        "kind = \"marble\"\nscale = 2.0\nfrequency = 6.0\namplitude = 1.0\n"}) {
    const Job job = parse_job(header + texture_keys, "continuity.toml");
    const Renderer renderer(job);
    const Camera camera(job.camera, job.width, job.height);
    const Texture texture(job.textures[0].params);
    const TextureParams& tp = texture.params();
    const bool marble = tp.kind == TextureKind::marble;
    const std::vector<Term> terms = terms_of(tp);
    const std::vector<double> means = texture.slice_octave_means({0.0, 1.0, 0.0});
    ASSERT_EQ(means.size(), terms.size());
    const OctaveStats stats = texture.octave_stats(means);
    for (const VariantParams& v : job.variants) {
      const TileBuffer tile = renderer.render(v, rect);
      ASSERT_EQ(check_tile(job, v, tile), "");
      const double tolerance = v.adaptive.tolerance;
      long steps = 0, band_steps = 0, jump_steps = 0, kept_rows = 0, band_needed = 0;
      double rebuilt_worst = 0.0;
      for (int x = rect.x0; x < rect.x1; ++x) {
        Rebuilt previous;
        std::array<double, 3> previous_f{};
        for (int y = job.height - 1; y >= 0; --y) {
          const std::size_t i = std::size_t(y * rect.width() + (x - rect.x0));
          const std::array<double, 3> f{tile.rgb[3 * i], tile.rgb[3 * i + 1], tile.rgb[3 * i + 2]};
          Rebuilt current = rebuild(texture, terms, stats, v, camera, x, y);
          if (!current.textured) {
            ASSERT_EQ(tile.evals[i], 0u);
            previous = Rebuilt{};
            continue;
          }
          for (std::size_t c = 0; c < 3; ++c) {
            const double d = std::abs(f[c] - double(float(channel(current.value, c))));
            rebuilt_worst = std::max(rebuilt_worst, d);
            ASSERT_LE(d, 3e-7 * std::max(1.0, f[c]))
                << tp.octaves << " " << v.name << " " << x << ", " << y << " channel " << c;
          }
          kept_rows += current.plan.kept_count > 0;
          if (previous.textured) {
            std::array<double, 3> bound{}, own{};
            double band_total = 0.0;
            if (marble) {
              const Rgb moved = marble_over(tp, terms, previous, current.plan);
              double theta = 0.0, spread2 = 0.0;
              std::vector<double> node_theta(previous.weight.size(),
                                             0.0);  // |a| sum a_n dw_n |v - mu|
              for (std::size_t n = 0; n < terms.size(); ++n) {
                const double dw = weight_step(previous, current, n, tolerance, v.gauss.order);
                double off = 0.0;  // E_N |v_n - mu_n| over the previous pixel's nodes
                for (std::size_t j = 0; j < previous.weight.size(); ++j) {
                  const double d = std::abs(previous.v[n][j] - stats.mean[n]);
                  off += previous.weight[j] * d;
                  node_theta[j] += std::abs(tp.amplitude) * terms[n].amplitude * dw * d;
                }
                theta += terms[n].amplitude * dw * off;
                spread2 += terms[n].amplitude * terms[n].amplitude * stats.variance[n] * dw * dw;
              }
              const bool may_switch =
                  std::min(previous.plan.spread, current.plan.spread) <= kMapTaylorSpread;
              jump_steps += may_switch;
              // Three crossings of the expansion's boundary at most: a node's theta moves less
              // than the gap between two kinks' excluded wedges (pi / 6 - 12 kMapTaylorSpread).
              if (may_switch) {
                for (const double d : node_theta)
                  ASSERT_LT(d, std::numbers::pi / 6.0 - 12.0 * kMapTaylorSpread) << x << ", " << y;
              }
              for (std::size_t c = 0; c < 3; ++c) {
                const double band = std::abs(tp.amplitude) *
                                    (map.theta[c] * theta + map.spread[c] * std::sqrt(spread2));
                band_total += band;
                own[c] = std::abs(channel(current.value, c) - channel(moved, c));
                bound[c] = own[c] + band + (may_switch ? 3.0 * kMapSwitchJump : 0.0);
              }
            } else {
              for (std::size_t n = 0; n < terms.size(); ++n) {
                const double dw = weight_step(previous, current, n, tolerance, v.gauss.order);
                double q = 0.0, q_previous = 0.0;
                for (std::size_t j = 0; j < current.weight.size(); ++j)
                  q += current.weight[j] * current.v[n][j];
                for (std::size_t j = 0; j < previous.weight.size(); ++j)
                  q_previous += previous.weight[j] * previous.v[n][j];
                const double mine = current.plan.weight[n] * std::abs(q - q_previous);
                const double band = dw * std::abs(q_previous - stats.mean[n]);
                band_total += band;
                for (std::size_t c = 0; c < 3; ++c) {
                  own[c] += terms[n].amplitude * channel(terms[n].colour, c) * mine;
                  bound[c] += terms[n].amplitude * channel(terms[n].colour, c) * (mine + band);
                }
              }
            }
            band_steps += band_total > 0.0;
            ++steps;
            bool needed = false;
            for (std::size_t c = 0; c < 3; ++c) {
              const double change = std::abs(f[c] - previous_f[c]);
              EXPECT_LE(change, bound[c] + 1e-6) << to_string(tp.kind) << " " << v.name << " " << x
                                                 << ", " << y << " channel " << c;
              needed |= change > own[c] + 1e-6;
            }
            band_needed += needed;
          }
          previous = std::move(current);
          previous_f = f;
        }
      }
      std::printf(
          "%s over %s: %ld steps, %ld with octaves in a band, %ld larger than the "
          "texture's own change, %ld where the map may switch; rebuilt within %.1e\n",
          std::string(to_string(tp.kind)).c_str(), v.name.c_str(), steps, band_steps, band_needed,
          jump_steps, rebuilt_worst);
      EXPECT_GT(steps, 8 * 100);
      EXPECT_GT(band_steps, 8 * 20) << v.name;  // octaves do cross the band down these columns
      EXPECT_GT(kept_rows, 8 * 20) << v.name;
      EXPECT_GT(band_needed, 0) << v.name;  // steps the band's term carries
      if (marble) {
        EXPECT_GT(jump_steps, 0) << v.name;
      }
    }
  }
}

// Assumption 1 (docs/octave.md): the octaves are independent. The octave mode adds the replaced
// octaves' errors in quadrature, and marble's map takes the replaced part's variance as the sum of
// the octaves' own, s_T^2 = sum_n a_n^2 var_n. Measured at random points: the correlation of
// adjacent octaves' v_n = |noise(2^n q)| and v_{n+1} (and of v_n and v_{n+2}), and the variance of
// sum_n a_n v_n (a_n = 2^-n) over the finest two, the finest five and all eight octaves against the
// sum of the octaves' measured variances and against the model's sum_n a_n^2 abs_noise_variance().
// It holds in the volume and on a plane off the lattice (2^18 points each). It fails, a little, on
// a lattice slice at an integer height (a plane of every octave's lattice at once: the stability
// job's plane) and most along a lattice line (2^16 points each); and on that slice the model's
// variance (the 3-d mean square less the slice's mean squared: assumption 5) is far off.
TEST(Octave, AdjacentOctavesAreNearlyIndependentOffTheLattice) {
  constexpr int kOctaves = 8;
  std::mt19937_64 random(14);
  std::uniform_real_distribution<double> u(0.0, 256.0);
  const Vec3 normal = normalize(Vec3{0.36, 0.8, 0.48});
  const Vec3 e1 = normalize(cross(normal, Vec3{1.0, 0.0, 0.0})), e2 = cross(normal, e1);
  struct Figures {
    std::array<double, kOctaves - 1> next{};     // corr(v_n, v_{n+1})
    std::array<double, kOctaves - 2> second{};   // corr(v_n, v_{n+2})
    std::array<double, 3> of_sum{}, of_model{};  // var(sum) / sum var, / model: finest 2, 5, 8
    std::array<double, kOctaves> mean{}, variance{};
  };
  const auto measure = [&](const char* name, int count, auto&& point) {
    std::vector<Vec3> points(static_cast<std::size_t>(count));
    std::vector<Vec3> scaled(points.size());
    for (Vec3& p : points) p = point();
    std::vector<std::vector<double>> v(kOctaves, std::vector<double>(points.size()));
    std::vector<float> values(points.size());
    Figures f;
    for (std::size_t n = 0; n < kOctaves; ++n) {
      for (std::size_t i = 0; i < points.size(); ++i)
        scaled[i] = points[i] * std::ldexp(1.0, int(n));
      noise(scaled, values);
      for (std::size_t i = 0; i < points.size(); ++i) {
        v[n][i] = std::abs(double(values[i]));
        f.mean[n] += v[n][i] / count;
      }
      for (const double x : v[n]) f.variance[n] += (x - f.mean[n]) * (x - f.mean[n]) / count;
    }
    const auto correlation = [&](std::size_t a, std::size_t b) {
      double c = 0.0;
      for (std::size_t i = 0; i < points.size(); ++i)
        c += (v[a][i] - f.mean[a]) * (v[b][i] - f.mean[b]) / count;
      return c / std::sqrt(f.variance[a] * f.variance[b]);
    };
    for (std::size_t n = 0; n + 1 < kOctaves; ++n) f.next[n] = correlation(n, n + 1);
    for (std::size_t n = 0; n + 2 < kOctaves; ++n) f.second[n] = correlation(n, n + 2);
    const std::array<std::size_t, 3> firsts{6, 3, 0};
    for (std::size_t k = 0; k < 3; ++k) {
      std::vector<double> sum(points.size(), 0.0);
      double own = 0.0, model = 0.0, mean = 0.0, variance = 0.0;
      for (std::size_t n = firsts[k]; n < kOctaves; ++n) {
        const double a = std::ldexp(1.0, -int(n));
        own += a * a * f.variance[n];
        model += a * a * abs_noise_variance();
        for (std::size_t i = 0; i < points.size(); ++i) sum[i] += a * v[n][i];
      }
      for (const double s : sum) mean += s / count;
      for (const double s : sum) variance += (s - mean) * (s - mean) / count;
      f.of_sum[k] = variance / own;
      f.of_model[k] = variance / model;
    }
    std::printf(
        "%s: corr(v_n, v_n+1) %.4f to %.4f (mean %.4f), corr(v_n, v_n+2) %.4f to %.4f; var(sum) / "
        "sum "
        "of variances %.4f %.4f %.4f, / model %.4f %.4f %.4f (finest 2, 5, 8)\n",
        name, *std::min_element(f.next.begin(), f.next.end()),
        *std::max_element(f.next.begin(), f.next.end()),
        std::accumulate(f.next.begin(), f.next.end(), 0.0) / double(f.next.size()),
        *std::min_element(f.second.begin(), f.second.end()),
        *std::max_element(f.second.begin(), f.second.end()), f.of_sum[0], f.of_sum[1], f.of_sum[2],
        f.of_model[0], f.of_model[1], f.of_model[2]);
    return f;
  };
  const Figures volume = measure("volume", 1 << 18, [&] {
    return Vec3{u(random), u(random), u(random)};
  });
  const Figures plane = measure("plane off the lattice", 1 << 18, [&] {
    return Vec3{17.3, 5.1, 40.7} + e1 * u(random) + e2 * u(random);
  });
  const Figures slice = measure("lattice slice q_y = 0", 1 << 16, [&] {
    return Vec3{u(random), 0.0, u(random)};
  });
  const Figures line = measure("lattice line q_y = q_z = 0", 1 << 16, [&] {
    return Vec3{u(random), 0.0, 0.0};
  });
  for (const Figures* f : {&volume, &plane}) {
    for (const double c : f->next) EXPECT_LT(std::abs(c), 0.012);
    for (const double c : f->second) EXPECT_LT(std::abs(c), 0.008);
    for (std::size_t k = 0; k < 3; ++k) {
      EXPECT_NEAR(f->of_sum[k], 1.0, 0.012) << k;
      EXPECT_NEAR(f->of_model[k], 1.0, 0.012) << k;
    }
  }
  // Where it fails: the lattice's planes and lines, shared by every octave, correlate them.
  // (Their adjacent correlations averaged over the seven pairs: 2^16 points leave 0.004 on each.)
  const auto average = [](const auto& c) {
    return std::accumulate(c.begin(), c.end(), 0.0) / double(c.size());
  };
  EXPECT_GT(average(slice.next), 0.01);
  EXPECT_LT(average(slice.next), 0.03);
  for (std::size_t k = 0; k < 3; ++k) EXPECT_LT(slice.of_sum[k], 1.03) << k;
  EXPECT_GT(average(line.next), 0.06);
  for (std::size_t k = 0; k < 3; ++k) EXPECT_GT(line.of_sum[k], 1.05) << k;
  // And on that slice the model's variance (OctaveStats: kMeanSquareNoise less the slice's own mean
  // squared, what marble's s_T^2 sums there) overstates the measured one by 70 %: assumption 5.
  TextureParams at_zero;
  at_zero.kind = TextureKind::turbulence;
  const Texture turbulence(at_zero);
  const std::vector<double> means = turbulence.slice_octave_means({0.0, 1.0, 0.0});
  ASSERT_EQ(means.size(), std::size_t(kOctaves));
  const OctaveStats stats = turbulence.octave_stats(means);
  double measured = 0.0, model = 0.0;
  for (std::size_t n = 0; n < kOctaves; ++n) {
    EXPECT_NEAR(means[n], slice.mean[n], 0.002) << n;
    measured += std::ldexp(slice.variance[n], -2 * int(n));
    model += std::ldexp(stats.variance[n], -2 * int(n));
  }
  std::printf(
      "lattice slice q_y = 0: octave means %.4f, the octaves' variance summed %.5f against "
      "the model's %.5f\n",
      means[0], measured, model);
  EXPECT_GT(model / measured, 1.5);
}

// Where the assumptions fail: a marble whose replaced part is one octave of |noise| (far from a
// Gaussian: it is folded at 0) against the same with six replaced. The true value is the map
// averaged over the replaced octaves' values at random points; the Gaussian's error is larger
// for one octave than for six, and both are reported in docs/octave.md.
TEST(Octave, TheGaussianApproximationErrsMostWithFewReplacedOctaves) {
  std::mt19937_64 random(1991);
  std::uniform_real_distribution<double> u(0.0, 256.0);
  constexpr int kPoints = 100000;
  std::vector<Vec3> points(kPoints);
  for (Vec3& p : points) p = {u(random), u(random), u(random)};
  auto error = [&](int first_replaced, double amplitude) {
    double mean = 0.0, variance = 0.0;
    std::vector<double> replaced(kPoints, 0.0);
    for (int n = first_replaced; n < 8; ++n) {
      mean += std::ldexp(kMeanAbsNoise, -n);
      variance += std::ldexp(abs_noise_variance(), -2 * n);
      for (int i = 0; i < kPoints; ++i)
        replaced[std::size_t(i)] +=
            std::ldexp(std::abs(noise_reference(points[std::size_t(i)] * std::ldexp(1.0, n))), -n);
    }
    double worst = 0.0;
    for (double theta : {0.0, 1.0, 2.0, 3.0, 4.0, 5.0}) {
      Rgb truth;
      for (const double t : replaced)
        truth += marble_spline(std::sin(theta + amplitude * t)) * (1.0 / kPoints);
      const Rgb gauss =
          marble_map_filtered(theta + amplitude * mean, amplitude * std::sqrt(variance));
      worst = std::max(worst, max_abs_diff(truth, gauss));
    }
    return worst;
  };
  const double all = error(0, 4.0), fine = error(3, 4.0);
  std::printf("Gaussian approximation, marble a = 4: 8 octaves replaced %.4f, the finest 5 %.4f\n",
              all, fine);
  EXPECT_GT(all, 2.0 * fine);
  EXPECT_LT(fine, 0.01);
}

// A small plane-and-sphere scene: the turbulence plane to the horizon, a shells sphere.
const char* kJob = R"(
[job]
name = "octave"
width = 40
height = 30
tile = 8
[camera]
eye = [0.0, 1.0, 0.0]
look_at = [0.0, 0.7, 4.0]
view = [0.8, 0.6]
[texture.ground]
kind = "turbulence"
scale = 4.0
[texture.shells]
kind = "shells"
[[object]]
shape = "plane"
center = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
texture = "ground"
[[object]]
shape = "sphere"
center = [0.6, 0.7, 3.0]
radius = 0.3
texture = "shells"
[[variant]]
name = "octave"
mode = "octave"
[[variant]]
name = "gauss"
mode = "gauss"
[[variant]]
name = "octave-pixel"
mode = "octave"
kernel = "pixel"
weight = "gaussian"
order = 2
[[variant]]
name = "octave-pixel-flat"
mode = "octave"
kernel = "pixel"
depth = 0.0
order = 2
tolerance = 1e-2
[[variant]]
name = "gauss-pixel-flat"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 3
)";

const std::string kSphere =
    "[[object]]\nshape = \"sphere\"\ncenter = [0.6, 0.7, 3.0]\nradius = 0.3\ntexture = \"shells\"\n";

// Every pixel spends what its rule says: 1 where every octave is replaced, else the composite
// rule's nodes for its panels, each found again here from the footprint alone (the pixel box,
// the plan, the panels); Gauss over a flat pixel kernel n x n. The check accepts exactly these.
TEST(Octave, EvaluationCountsAreExactAndTheCheckAcceptsOnlyThem) {
  std::string text = kJob;
  text.erase(text.find(kSphere), kSphere.size());  // the plane alone: every pixel predictable
  const Job job = parse_job(text, "octave.toml");
  const Renderer renderer(job);
  const Camera camera(job.camera, job.width, job.height);
  const Texture ground(job.textures[0].params);
  const std::vector<double> means = ground.slice_octave_means({0.0, 1.0, 0.0});
  for (const VariantParams* v : {&job.variants[0], &job.variants[2], &job.variants[3]}) {
    const TileBuffer f = renderer.render(*v, {0, 0, job.width, job.height});
    EXPECT_EQ(check_tile(job, *v, f), "") << v->name;
    long ones = 0, more = 0, predicted = 0;
    for (int y = 0; y < job.height; ++y)
      for (int x = 0; x < job.width; ++x) {
        const std::uint32_t e = f.evals[std::size_t(y * job.width + x)];
        const Ray ray = camera.ray(x + 0.5, y + 0.5);
        if (!(ray.direction.y < 0.0)) {
          EXPECT_EQ(e, 0u);
          continue;
        }
        Footprint fp;
        fp.hit = ray.origin + ray.direction * (-ray.origin.y / ray.direction.y);
        fp.normal = {0.0, 1.0, 0.0};
        fp.eye = ray.origin;
        fp.ray_direction = ray.direction;
        fp.camera_right = camera.right();
        fp.camera_up = camera.up();
        fp.distance = -ray.origin.y / ray.direction.y;
        fp.cone = camera.cone();
        fp.entry = fp.distance;
        Vec3 dx, dy;
        camera.image_derivatives(ray.direction, dx, dy);
        const Box box = v->kernel == KernelKind::pixel
                            ? pixel_box(fp, dx, dy, v->weight, v->depth, v->spread)
                            : surface_box(fp, v->depth, v->spread);
        const std::array<double, 3> extent{2.0 * box.half_u, 2.0 * box.half_v, 2.0 * box.half_w};
        const OctavePlan plan = ground.octave_plan(
            {extent, equivalent_box_factor(pixel_filter_second_moment(v->weight)),
             v->adaptive.tolerance, means, v->gauss.order});
        bool capped = false;
        const long want = plan.constant
                              ? 1
                              : composite_nodes(v->gauss, octave_panels(extent, plan.resolve_frequency,
                                                                        v->gauss, v->adaptive.budget,
                                                                        capped));
        EXPECT_EQ(long(e), want) << v->name << " pixel " << x << ", " << y;
        predicted += long(e) == want;
        ones += e == 1;
        more += e > std::uint32_t(std::pow(v->gauss.order, v->depth > 0.0 ? 3 : 2));
      }
    EXPECT_GT(ones, 0) << v->name;  // the far field: every octave replaced
    EXPECT_GT(more, 0) << v->name;  // and panels finer than the kernel where octaves are kept
    EXPECT_GT(predicted, 500) << v->name;
    // One more or one fewer node than the rule makes is refused, and so is a flag it cannot set.
    TileBuffer bad = f;
    for (std::uint32_t& e : bad.evals)
      if (e > 1) e += 1;
    EXPECT_NE(check_tile(job, *v, bad), "") << v->name;
    bad = f;
    for (std::uint8_t& flag : bad.flags) flag |= kCoarseNodes;
    EXPECT_NE(check_tile(job, *v, bad), "") << v->name;
    bad = f;
    for (std::uint8_t& flag : bad.flags) flag |= kUnresolved;
    EXPECT_EQ(check_tile(job, *v, bad), "") << v->name;  // the panels' cap may act
  }
  // Gauss over a flat pixel kernel: n x n nodes, nothing else.
  const VariantParams& flat = job.variants[4];
  const TileBuffer g = renderer.render(flat, {0, 0, job.width, job.height});
  EXPECT_EQ(check_tile(job, flat, g), "");
  for (std::uint32_t e : g.evals) EXPECT_TRUE(e == 0 || e == 9) << e;
  TileBuffer bad = g;
  for (std::uint32_t& e : bad.evals)
    if (e == 9) e = 27;
  EXPECT_NE(check_tile(job, flat, bad), "");
}

TEST(Octave, ShellsAreGaussOverTheKernel) {
  std::string text = kJob;
  // The sphere alone, filling the view.
  text.replace(text.find("[[object]]\nshape = \"plane\""), std::string("[[object]]\nshape = \"plane\"\ncenter = [0.0, 0.0, 0.0]\nnormal = [0.0, 1.0, 0.0]\ntexture = \"ground\"\n").size(), "");
  const Job job = parse_job(text, "octave.toml");
  ASSERT_EQ(job.objects.size(), 1u);
  const Renderer renderer(job);
  const TileBuffer octave = renderer.render(job.variants[0], {0, 0, job.width, job.height});
  const TileBuffer gauss = renderer.render(job.variants[1], {0, 0, job.width, job.height});
  EXPECT_EQ(octave.rgb, gauss.rgb);
  EXPECT_EQ(octave.evals, gauss.evals);
  EXPECT_EQ(octave.flags, gauss.flags);
  long textured = 0;
  for (std::uint32_t e : octave.evals) textured += e == 27;
  EXPECT_GT(textured, 0);
}

// Marble through the renderer, near and far to the horizon, K_surf and K_ray (its stripe keeps the
// nodes): every pixel finite, at least Gauss's node count, the tile check passes.
TEST(Octave, MarbleRendersFiniteWithGaussNodesAtEveryDistance) {
  const Job job = parse_job(R"([job]
name = "m"
width = 32
height = 24
tile = 8
[camera]
eye = [0.0, 1.0, 0.0]
look_at = [0.0, 0.7, 4.0]
[texture.stone]
kind = "marble"
scale = 2.0
frequency = 6.0
amplitude = 2.0
[[object]]
shape = "plane"
normal = [0.0, 1.0, 0.0]
texture = "stone"
[[variant]]
name = "octave"
mode = "octave"
[[variant]]
name = "octave-ray"
mode = "octave"
kernel = "ray"
depth = 0.2
)", "m.toml");
  const Renderer renderer(job);
  for (const VariantParams& v : job.variants) {
    const TileBuffer f = renderer.render(v, {0, 0, job.width, job.height});
    EXPECT_EQ(check_tile(job, v, f), "") << v.name;
    long textured = 0;
    for (std::uint32_t e : f.evals) {
      EXPECT_TRUE(e == 0 || e >= 27) << e;  // never one evaluation: the stripe varies
      textured += e >= 27;
    }
    EXPECT_GT(textured, 0);
    for (float c : f.rgb) EXPECT_TRUE(std::isfinite(c));
  }
}

}  // namespace
}  // namespace solidfarm
