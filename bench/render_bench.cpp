// Whole-frame figures: figure 8 at 320 x 240 in one process, per mode (point, gauss-3, adaptive at
// tolerance 1e-3), on the machine's threads, with the evaluations spent and the frame's floor:
// evaluations x the cost of one, over the cores (issue 5). The floor is measured beside every
// frame: the job's own texture through its batched path on random points in the block (batches
// of 27, Gauss-3's call; 75, the adaptive rule's smallest; 1 for point sampling), as many
// evaluations as the frame spent, on the same threads. `vs_floor` is frame time over floor time.
#include <benchmark/benchmark.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <random>
#include <string>
#include <vector>

#include "core/render/camera.h"
#include "core/job/job.h"
#include "core/render/render.h"
#include "core/render/scene.h"
#include "core/texture/texture.h"

namespace solidfarm {
namespace {

const Job& figure8() {
  static const Job job = load_job(std::string(SOLIDFARM_SOURCE_DIR) + "/jobs/figure8.toml");
  return job;
}

const Renderer& renderer() {
  static const Renderer r(figure8());
  return r;
}

// Points uniform in the block the frame shows (figure 8's one object), where its nodes lie.
std::vector<Vec3> block_points(const Job& job) {
  const ObjectParams& block = job.objects.at(0);
  std::mt19937_64 rng(1991);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  std::vector<Vec3> pool(1 << 14);
  for (Vec3& p : pool)
    p = block.center + Vec3{u(rng) * block.size.x, u(rng) * block.size.y, u(rng) * block.size.z};
  return pool;
}

// The floor, measured: as many evaluations of the job's texture as the frame spent, in batches
// of `batch` random points of the block, spread over the same TBB threads. Seconds.
double floor_seconds(const Texture& texture, const std::vector<Vec3>& pool, long evaluations,
                     std::size_t batch) {
  const long calls = evaluations / long(batch);
  const auto start = std::chrono::steady_clock::now();
  tbb::parallel_for(tbb::blocked_range<long>(0, calls, 16), [&](const tbb::blocked_range<long>& r) {
    set_rendering_fp_state();
    std::vector<Rgb> out(batch);
    for (long c = r.begin(); c < r.end(); ++c) {
      const std::size_t at = std::size_t(c) * batch % (pool.size() - batch);
      texture.eval(std::span(pool).subspan(at, batch), out);
      benchmark::DoNotOptimize(out.data());
    }
  });
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// The frame's rays alone: every pixel centre's camera ray cast into the job's scene as the
// renderer casts them (packets of eight columns, Scene::intersect8), over the same TBB threads,
// without filtering or shading. Seconds.
double ray_seconds(const Job& job, const Scene& scene, const Camera& camera) {
  const auto start = std::chrono::steady_clock::now();
  tbb::parallel_for(tbb::blocked_range<int>(0, job.height), [&](const tbb::blocked_range<int>& r) {
    set_rendering_fp_state();
    for (int y = r.begin(); y < r.end(); ++y) {
      for (int base = 0; base < job.width; base += 8) {
        Ray rays[8];
        bool active[8];
        Hit hits[8];
        camera.centre_packet(base, y, rays, active);
        scene.intersect8(rays, active, hits);
        benchmark::DoNotOptimize(hits);
      }
    }
  });
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Each iteration renders the frame, then spends its evaluations again as the floor, so the two
// meet the same load on this shared machine; vs_floor is the ratio of their sums.
// vs_floor_and_rays adds the frame's ray casts to the floor: the whole of point sampling's work
// is one evaluation and one ray a pixel, so its evaluations alone are no floor for it.
void frame(benchmark::State& state, const std::string& variant_name, std::size_t batch) {
  const Job& job = figure8();
  const VariantParams* variant = nullptr;
  for (const VariantParams& v : job.variants)
    if (v.name == variant_name) variant = &v;
  if (!variant) {
    state.SkipWithError(("no variant " + variant_name).c_str());
    return;
  }
  const Texture texture(job.textures.at(0).params);
  const std::vector<Vec3> pool = block_points(job);

  const Scene scene(bodies_of(job));
  const Camera camera(job.camera, job.width, job.height);

  long evaluations = 0;
  double frame_s = 0.0, floor_s = 0.0, rays_s = 0.0;
  for (auto _ : state) {
    const auto start = std::chrono::steady_clock::now();
    const TileBuffer f = renderer().render(*variant, Rect{0, 0, job.width, job.height});
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    benchmark::DoNotOptimize(f.rgb.data());
    state.SetIterationTime(seconds);
    frame_s += seconds;
    evaluations = 0;
    for (auto e : f.evals) evaluations += long(e);
    floor_s += floor_seconds(texture, pool, evaluations, batch);
    rays_s += ray_seconds(job, scene, camera);
  }
  const double cores = tbb::this_task_arena::max_concurrency();
  const double n = double(state.iterations());
  state.counters["evals_per_pixel"] = double(evaluations) / (double(job.width) * job.height);
  state.counters["floor_ms"] = floor_s / n * 1e3;
  state.counters["eval_ns"] = floor_s / n * cores / double(evaluations) * 1e9;
  state.counters["vs_floor"] = frame_s / floor_s;
  state.counters["rays_ms"] = rays_s / n * 1e3;
  state.counters["vs_floor_and_rays"] = frame_s / (floor_s + rays_s);
}

// One evaluation on one thread with the other core idle, as the texture benchmarks measure it: the
// issue's floor takes this cost times the evaluations over the cores, which assumes two busy cores
// evaluate as fast as one alone (docs/render.md, "Speed", sets both floors side by side).
void evaluation_one_thread(benchmark::State& state) {
  const std::size_t batch = std::size_t(state.range(0));
  const Texture texture(figure8().textures.at(0).params);
  const std::vector<Vec3> pool = block_points(figure8());
  std::vector<Rgb> out(batch);
  set_rendering_fp_state();
  std::size_t at = 0;
  for (auto _ : state) {
    texture.eval(std::span(pool).subspan(at, batch), out);
    benchmark::DoNotOptimize(out.data());
    at = (at + batch) % (pool.size() - batch);
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
  // Time per evaluation (Google Benchmark prints it scaled, e.g. "35.0ns"; JSON holds seconds).
  state.counters["per_evaluation"] = benchmark::Counter(
      double(state.iterations() * state.range(0)),
      benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}
BENCHMARK(evaluation_one_thread)->Arg(1)->Arg(27)->Arg(75);

BENCHMARK_CAPTURE(frame, point, std::string("point-box-s1"), std::size_t{1})
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();
BENCHMARK_CAPTURE(frame, gauss3_box, std::string("gauss-box-s1"), std::size_t{27})
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();
BENCHMARK_CAPTURE(frame, gauss3_volume, std::string("gauss-volume-d0.1"), std::size_t{27})
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();
BENCHMARK_CAPTURE(frame, adaptive_box, std::string("adaptive-box-s1"), std::size_t{75})
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();
BENCHMARK_CAPTURE(frame, adaptive_volume, std::string("adaptive-volume-d0.1"), std::size_t{75})
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();

}  // namespace
}  // namespace solidfarm
