// Whole-frame figures: figure 8 at 320 x 240 in one process, per mode (point, gauss-3, adaptive at
// tolerance 1e-3), on the machine's threads, with the evaluations spent, so that the frame time can
// be set against its floor (evaluations x the benchmarked cost of one, over the cores).
#include <benchmark/benchmark.h>

#include <string>

#include "core/job.h"
#include "core/render.h"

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

void frame(benchmark::State& state, const std::string& variant_name) {
  const Job& job = figure8();
  const VariantParams* variant = nullptr;
  for (const VariantParams& v : job.variants)
    if (v.name == variant_name) variant = &v;
  if (!variant) {
    state.SkipWithError(("no variant " + variant_name).c_str());
    return;
  }
  double evaluations = 0.0;
  for (auto _ : state) {
    const TileBuffer f = renderer().render(*variant, Rect{0, 0, job.width, job.height});
    evaluations = 0.0;
    for (auto e : f.evals) evaluations += e;
    benchmark::DoNotOptimize(f.rgb.data());
  }
  state.counters["evals_per_pixel"] = evaluations / (double(job.width) * job.height);
  state.counters["evals_per_s"] =
      benchmark::Counter(evaluations, benchmark::Counter::kIsIterationInvariantRate);
}

BENCHMARK_CAPTURE(frame, point, std::string("point-box-s1"))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(frame, gauss3_box, std::string("gauss-box-s1"))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(frame, gauss3_volume, std::string("gauss-volume-d0.1"))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(frame, adaptive_box, std::string("adaptive-box-s1"))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(frame, adaptive_volume, std::string("adaptive-volume-d0.1"))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace solidfarm
