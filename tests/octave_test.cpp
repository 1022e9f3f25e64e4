// The `octave` mode (issue 14 section 2, docs/octave.md): the octaves longer than the footprint
// integrated by Gauss over the kernel, the shorter ones replaced by their statistics, a colour map
// filtered through the replaced octaves' Gaussian. Each test names the property it can break.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "core/job/job.h"
#include "core/quadrature/kernel.h"
#include "core/quadrature/quadrature.h"
#include "core/render/camera.h"
#include "core/render/render.h"
#include "core/render/tile_check.h"
#include "core/texture/noise.h"
#include "core/texture/texture.h"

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

std::vector<Rgb> octave_values(const Texture& t, double width, std::span<const double> means = {}) {
  const std::vector<Vec3> uvw = nodes();
  std::vector<Rgb> out(uvw.size());
  t.eval_octave(kOrigin, kA, kB, kC, uvw, {width, means}, out);
  return out;
}

// marble_spline(sin(theta + s z)) against the normal density, by the trapezoid rule on [-10, 10].
Rgb brute_filtered_map(double theta, double s) {
  constexpr int kSteps = 200000;
  Rgb sum;
  double total = 0.0;
  for (int i = 0; i <= kSteps; ++i) {
    const double z = -10.0 + 20.0 * i / kSteps;
    const double w = std::exp(-0.5 * z * z) * (i == 0 || i == kSteps ? 0.5 : 1.0);
    sum += marble_spline(std::sin(theta + s * z)) * w;
    total += w;
  }
  return sum * (1.0 / total);
}

TEST(Octave, AllOctavesFinerThanTheFootprintGiveExactlyTheMean) {
  for (const TextureKind kind : {TextureKind::noise, TextureKind::turbulence, TextureKind::bands}) {
    const Texture t = make(kind);
    EXPECT_TRUE(t.octave_constant({1e6, {}}));
    for (const Rgb& c : octave_values(t, 1e6)) EXPECT_NEAR(max_abs_diff(c, t.mean()), 0.0, 1e-12);
  }
  // On a lattice slice, the slice's own octave means (Texture::slice_octave_means).
  const Texture t = make(TextureKind::turbulence);
  const std::vector<double> means = t.slice_octave_means({0.0, 1.0, 0.0});
  ASSERT_EQ(means.size(), 8u);
  double expected = 0.0;
  for (int n = 0; n < 8; ++n) expected += std::ldexp(means[std::size_t(n)], -n);
  for (const Rgb& c : octave_values(t, 1e6, means)) EXPECT_NEAR(c.r, expected, 1e-12);
  EXPECT_GT(std::abs(expected - turbulence_mean(8)), 1e-4);  // the slice is not the 3-d mean
}

TEST(Octave, MarbleWithEveryOctaveReplacedIsTheGaussianFilteredMap) {
  const Texture t = make(TextureKind::marble);
  EXPECT_FALSE(t.octave_constant({1e6, {}}));  // its stripe still varies over the kernel
  const double sigma = std::sqrt(abs_noise_variance() * (1.0 - std::pow(0.25, 8)) / 0.75);
  const std::vector<Vec3> uvw = nodes();
  const std::vector<Rgb> got = octave_values(t, 1e6);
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
  Rgb period;
  for (int i = 0; i < 100000; ++i)
    period += marble_spline(std::sin(2.0 * std::numbers::pi * i / 100000)) * 1e-5;
  EXPECT_LT(max_abs_diff(marble_map_filtered(0.7, 20.0), period), 1e-5);  // both numerical
}

TEST(Octave, AllOctavesCoarserThanTheFootprintGiveTheTextureAtEveryNode) {
  for (const TextureKind kind :
       {TextureKind::noise, TextureKind::turbulence, TextureKind::marble, TextureKind::bands}) {
    const Texture t = make(kind);
    const std::vector<Vec3> uvw = nodes();
    std::vector<Rgb> want(uvw.size());
    t.eval(kOrigin, kA, kB, kC, uvw, want);
    const std::vector<Rgb> got = octave_values(t, 1e-9);
    for (std::size_t i = 0; i < uvw.size(); ++i)
      EXPECT_LT(max_abs_diff(got[i], want[i]), 2e-6) << int(kind) << " node " << i;
  }
}

TEST(Octave, TheBandFadesContinuouslyWithTheFootprint) {
  // The weight's slope in log2 width is at most 0.75 (smoothstep over two octaves of width).
  for (double x = -3.0; x < 3.0; x += 1.0 / 64) {
    const double w0 = octave_resolved_weight(1.0, std::exp2(x));
    const double w1 = octave_resolved_weight(1.0, std::exp2(x + 1.0 / 64));
    EXPECT_LE(std::abs(w1 - w0), 0.75 / 64 + 1e-12) << x;
  }
  EXPECT_EQ(octave_resolved_weight(1.0, 0.5), 1.0);
  EXPECT_EQ(octave_resolved_weight(1.0, 2.0), 0.0);
  // At fixed nodes (the texture's own change is nil) the colour moves with the width only through
  // the weights: |delta| <= 0.75 |delta log2 W| sum_n a_n max(mu_n, kNoiseBound - mu_n) per
  // channel (docs/octave.md). A hard switch between the two would jump by a_n |noise - mu_n|.
  const double step = 1.0 / 16;
  for (const TextureKind kind : {TextureKind::turbulence, TextureKind::bands, TextureKind::noise}) {
    const Texture t = make(kind);
    double amplitude = 0.0;  // sum_n a_n max(mu, kNoiseBound - mu), per channel at most
    if (kind == TextureKind::turbulence) amplitude = 2.0 * (kNoiseBound - kMeanAbsNoise);
    if (kind == TextureKind::bands) amplitude = 2.0 * (kNoiseBound - kMeanAbsNoise);
    if (kind == TextureKind::noise) amplitude = 0.5 * kNoiseBound;
    const double bound = 0.75 * step * amplitude + 1e-9;
    std::vector<Rgb> previous = octave_values(t, std::exp2(-12.0));
    double largest = 0.0;
    for (double x = -12.0 + step; x <= 6.0; x += step) {
      const std::vector<Rgb> current = octave_values(t, std::exp2(x));
      for (std::size_t i = 0; i < current.size(); ++i)
        largest = std::max(largest, max_abs_diff(current[i], previous[i]));
      previous = current;
    }
    EXPECT_LE(largest, bound) << int(kind);
    EXPECT_GT(largest, 0.0) << int(kind);
  }
}

// Along the plane's distance, figure 4's view: pixel to pixel down a column, the real K_surf boxes.
// The octave value is f = sum_n a_n (w_n G_n + (1 - w_n) mu), G_n octave n's Gauss-3 average over
// the box; so |f' - f| <= sum_n a_n |G_n' - G_n| (the texture's own change, octave by octave) +
// sum_n a_n |w_n' - w_n| |G_n - mu| (docs/octave.md; |G_n - mu| <= max(mu, kNoiseBound - mu)),
// where |w' - w| <= 0.75 |log2(W' / W)| inside the band and 0 outside: no band edge anywhere.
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
  const GaussParams gauss{3, false};
  const double reach = kNoiseBound - kMeanAbsNoise;  // >= mu: max(mu, bound - mu)
  double previous_f = 0.0, previous_width = 0.0;
  std::array<double, 8> previous_g{};
  int rows = 0, band_rows = 0;
  for (int y = 239; y >= 0; --y) {
    const Ray ray = camera.ray(160.5, y + 0.5);
    if (!(ray.direction.y < 0.0)) continue;  // the sky
    const double t = -ray.origin.y / ray.direction.y;
    Footprint f;
    f.hit = ray.origin + ray.direction * t;
    f.normal = {0.0, 1.0, 0.0};
    f.eye = ray.origin;
    f.ray_direction = ray.direction;
    f.camera_right = camera.right();
    f.camera_up = camera.up();
    f.distance = t;
    f.cone = camera.cone();
    f.entry = t;
    const Box box = surface_box(f, 0.01, 1.0);
    const Vec3 u = box.u * box.half_u, v = box.v * box.half_v, w = box.w * box.half_w;
    const double width = clamp_width(box);
    const double value =
        integrate_gauss([&](std::span<const Vec3> uvw, std::span<Rgb> out) {
          texture.eval_octave(box.center, u, v, w, uvw, {width, {}}, out);
        }, Weight::box, gauss).value.r;
    std::array<double, 8> g{};
    for (std::size_t n = 0; n < 8; ++n)
      g[n] = integrate_gauss([&](std::span<const Vec3> uvw, std::span<Rgb> out) {
               octave[n].eval(box.center, u, v, w, uvw, out);
             }, Weight::box, gauss).value.r;
    if (rows > 0) {
      double own = 0.0, band = 0.0;
      for (std::size_t n = 0; n < 8; ++n) {
        const double lambda = std::ldexp(1.0, -int(n)) / 4.0;  // object space
        // The derived bound on the weight's change, not the weight itself: 0.75 per unit of
        // log2 width where [W, W'] meets the band (lambda/2, 2 lambda), else 0.
        const double low = std::min(width, previous_width), high = std::max(width, previous_width);
        const double dw = high > 0.5 * lambda && low < 2.0 * lambda
                              ? 0.75 * std::abs(std::log2(width / previous_width))
                              : 0.0;
        // An octave shorter than half of both widths is replaced whole: its own change is not seen.
        if (low < 2.0 * lambda) own += std::ldexp(1.0, -int(n)) * std::abs(g[n] - previous_g[n]);
        const double off = std::max(std::abs(g[n] - kMeanAbsNoise),
                                    std::abs(previous_g[n] - kMeanAbsNoise));
        EXPECT_LE(off, reach);
        band += std::ldexp(1.0, -int(n)) * dw * off;
      }
      band_rows += band > 0.0;
      EXPECT_LE(std::abs(value - previous_f), own + band + 1e-5) << "row " << y;
    }
    previous_f = value;
    previous_g = g;
    previous_width = width;
    ++rows;
  }
  EXPECT_GT(rows, 100);
  EXPECT_GT(band_rows, 20);  // octaves do cross the band down this column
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
)";

TEST(Octave, EvaluationCountsAreOneOrGaussNodesAndTheCheckIsExact) {
  const Job job = parse_job(kJob, "octave.toml");
  const Renderer renderer(job);
  for (const VariantParams* v : {&job.variants[0], &job.variants[2]}) {
    const TileBuffer f = renderer.render(*v, {0, 0, job.width, job.height});
    EXPECT_EQ(check_tile(job, *v, f), "") << v->name;
    const std::uint32_t nodes = std::uint32_t(std::pow(v->gauss.order, 3));
    long ones = 0, full = 0;
    for (std::uint32_t e : f.evals) {
      EXPECT_TRUE(e == 0 || e == 1 || e == nodes) << e;
      ones += e == 1;
      full += e == nodes;
    }
    EXPECT_GT(ones, 0) << v->name;  // the far field: every octave replaced
    EXPECT_GT(full, 0) << v->name;
    TileBuffer bad = f;
    for (std::uint32_t& e : bad.evals)
      if (e == nodes) e = nodes - 1;
    EXPECT_NE(check_tile(job, *v, bad), "") << v->name;
    bad = f;
    for (std::uint8_t& flag : bad.flags) flag |= kUnresolved;
    EXPECT_NE(check_tile(job, *v, bad), "") << v->name;
  }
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
// nodes): every pixel finite, Gauss's node count, the tile check passes.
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
      EXPECT_TRUE(e == 0 || e == 27) << e;
      textured += e == 27;
    }
    EXPECT_GT(textured, 0);
    for (float c : f.rgb) EXPECT_TRUE(std::isfinite(c));
  }
}

}  // namespace
}  // namespace solidfarm
