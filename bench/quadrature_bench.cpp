// Per-pixel cost of the filtering modes on the marble texture over a thin surface box (paper
// section 4), and the share of a pixel spent outside texture evaluation. Figures:
// docs/quadrature.md.
#include <benchmark/benchmark.h>

#include <cmath>
#include <span>
#include <vector>

#include "core/footprint.h"
#include "core/quadrature/kernel.h"
#include "core/quadrature/quadrature.h"
#include "core/texture/texture.h"

namespace solidfarm {
namespace {

// A row of 64 pixels across a marble floor seen at 20 to 80 degrees of incidence, as the paper's
// 320 x 240 camera sees it (view 0.8 x 0.6 at d = 1).
struct Row {
  Texture texture{[] {
    TextureParams p;
    p.kind = TextureKind::marble;
    p.scale = 4.0;
    return p;
  }()};
  std::vector<Footprint> footprints;

  Row() {
    const double theta = std::atan(0.8 / 320.0);
    const Vec3 eye{0.0, 1.0, 0.0};
    for (int i = 0; i < 64; ++i) {
      const double phi = (20.0 + 60.0 * i / 63.0) * 3.141592653589793 / 180.0;
      Footprint f;
      f.hit = {0.1 * i, 0.0, -std::tan(phi)};
      f.normal = {0.0, 1.0, 0.0};
      f.eye = eye;
      f.ray_direction = normalize(f.hit - eye);
      f.camera_right = {1.0, 0.0, 0.0};
      f.camera_up = normalize(cross(f.camera_right, f.ray_direction));
      f.distance = length(f.hit - eye);
      f.cone = pixel_cone(theta);
      f.entry = f.distance;
      footprints.push_back(f);
    }
  }
};

const Row& row() {
  static const Row instance;
  return instance;
}

constexpr double kDepth = 0.01;  // figure 8's surface box

// The renderer's integrand: box coordinates to world points, then the texture's batched path.
struct BoxIntegrand {
  const Texture& texture;
  const Box& box;
  void operator()(std::span<const Vec3> uvw, std::span<Rgb> out) const {
    thread_local std::vector<Vec3> points;
    points.resize(uvw.size());
    for (std::size_t i = 0; i < uvw.size(); ++i)
      points[i] = box.point(uvw[i].x, uvw[i].y, uvw[i].z);
    texture.eval(std::span<const Vec3>(points), out);
  }
};

void BM_KernelSurfaceBox(benchmark::State& state) {
  const Row& r = row();
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(surface_box(r.footprints[i++ & 63], kDepth, 1.0));
  }
}
BENCHMARK(BM_KernelSurfaceBox);

void BM_PixelPoint(benchmark::State& state) {
  const Row& r = row();
  std::size_t i = 0;
  for (auto _ : state) benchmark::DoNotOptimize(r.texture.eval(r.footprints[i++ & 63].hit));
  state.counters["evals_per_pixel"] = 1;
}
BENCHMARK(BM_PixelPoint);

void BM_PixelGauss(benchmark::State& state) {
  const Row& r = row();
  const GaussParams params{int(state.range(0)), state.range(1) != 0};
  const Weight weight = Weight(state.range(2));
  std::size_t i = 0;
  long evaluations = 0, pixels = 0;
  for (auto _ : state) {
    const Box box = surface_box(r.footprints[i++ & 63], kDepth, 1.0);
    const QuadratureResult q = integrate_gauss(BoxIntegrand{r.texture, box}, weight, params);
    benchmark::DoNotOptimize(q);
    evaluations += q.evaluations;
    ++pixels;
  }
  state.counters["evals_per_pixel"] = double(evaluations) / double(pixels);
}
BENCHMARK(BM_PixelGauss)
    ->ArgNames({"order", "split", "weight"})
    ->Args({3, 0, 0})
    ->Args({3, 0, 1})
    ->Args({3, 1, 1})
    ->Args({6, 0, 1});

// The texture alone on the same 27 nodes per pixel: what a Gauss-3 pixel cannot avoid.
void BM_TextureOnlyGauss3Nodes(benchmark::State& state) {
  const Row& r = row();
  const detail::AxisRule& axis = detail::gauss_axis(Weight::box, GaussParams{});
  std::vector<std::vector<Vec3>> nodes;
  for (const Footprint& f : r.footprints) {
    const Box box = surface_box(f, kDepth, 1.0);
    std::vector<Vec3> pixel;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        for (int c = 0; c < 3; ++c) pixel.push_back(box.point(axis.t[a], axis.t[b], axis.t[c]));
    nodes.push_back(pixel);
  }
  std::vector<Rgb> out(27);
  std::size_t i = 0;
  for (auto _ : state) {
    r.texture.eval(std::span<const Vec3>(nodes[i++ & 63]), std::span<Rgb>(out));
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(BM_TextureOnlyGauss3Nodes);

void BM_PixelAdaptive(benchmark::State& state) {
  const Row& r = row();
  const AdaptiveParams params{std::pow(10.0, -double(state.range(0))), 10, 20000};
  std::size_t i = 0;
  long evaluations = 0, pixels = 0, unresolved = 0;
  for (auto _ : state) {
    const Box box = surface_box(r.footprints[i++ & 63], kDepth, 1.0);
    const QuadratureResult q =
        integrate_adaptive(BoxIntegrand{r.texture, box}, Weight::box, params, w_aspect(box));
    benchmark::DoNotOptimize(q);
    evaluations += q.evaluations;
    unresolved += q.unresolved;
    ++pixels;
  }
  state.counters["evals_per_pixel"] = double(evaluations) / double(pixels);
  state.counters["unresolved"] = double(unresolved) / double(pixels);
}
BENCHMARK(BM_PixelAdaptive)->ArgName("tolerance_exp")->Arg(3);

// Accuracy, not speed: the largest error over the row of each Gauss rule on a Bartlett-weighted
// pixel against split 8-point Gauss, and its evaluations. Run once.
void BM_BartlettAccuracy(benchmark::State& state) {
  const Row& r = row();
  const GaussParams params{int(state.range(0)), state.range(1) != 0};
  double worst = 0.0, mean = 0.0;
  long evaluations = 0;
  for (auto _ : state) {
    worst = mean = 0.0;
    for (const Footprint& f : r.footprints) {
      const Box box = surface_box(f, kDepth, 1.0);
      const BoxIntegrand integrand{r.texture, box};
      const Rgb exact = integrate_gauss(integrand, Weight::bartlett, GaussParams{8, true}).value;
      const QuadratureResult q = integrate_gauss(integrand, Weight::bartlett, params);
      const double error = max_abs_diff(q.value, exact);
      worst = std::max(worst, error);
      mean += error / 64.0;
      evaluations = q.evaluations;
    }
  }
  state.counters["max_error"] = worst;
  state.counters["mean_error"] = mean;
  state.counters["evals_per_pixel"] = double(evaluations);
}
BENCHMARK(BM_BartlettAccuracy)
    ->ArgNames({"order", "split"})
    ->Args({1, 1})
    ->Args({3, 0})
    ->Args({2, 1})
    ->Args({4, 0})
    ->Args({3, 1})
    ->Args({6, 0})
    ->Args({4, 1})
    ->Args({8, 0})
    ->Iterations(1);

}  // namespace
}  // namespace solidfarm
