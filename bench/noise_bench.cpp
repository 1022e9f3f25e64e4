// Speed of the textures' building blocks, single-threaded, in ns per evaluated point
// (items_per_second inverted). Batches of 27 and 75 are the quadrature's sizes (Gauss 3x3x3 and
// the adaptive rule's minimum 5x5x3); one point is what point sampling and clamping ask for.
// Issue 3's targets on this machine: batched noise <= 4 ns, 8-octave turbulence <= 35 ns a point;
// issue 15's: one point on fresh points (BM_NoiseOnePointFresh) <= 15 ns.
// The machine is shared: compare medians of --benchmark_repetitions=5.
#include <benchmark/benchmark.h>

#include <cstdint>
#include <random>
#include <vector>

#include "core/texture/noise.h"
#include "core/texture/texture.h"

namespace solidfarm {
namespace {

std::vector<Vec3> random_points(std::size_t count) {
  std::mt19937_64 rng(1991);
  std::uniform_real_distribution<double> u(-100.0, 100.0);
  std::vector<Vec3> points(count);
  for (Vec3& p : points) p = {u(rng), u(rng), u(rng)};
  return points;
}

// The points are cycled through so that each call sees new cells, as a quadrature does.
constexpr std::size_t kPool = 4096;

void BM_NoiseReference(benchmark::State& state) {
  const auto points = random_points(kPool);
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(noise_reference(points[i]));
    i = (i + 1) % kPool;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_NoiseReference);

void BM_NoiseOnePoint(benchmark::State& state) {
  const auto points = random_points(kPool);
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(noise(points[i]));
    i = (i + 1) % kPool;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_NoiseOnePoint);

// Fresh points: every call a point never seen before, from a counter through SplitMix64's
// finaliser, uniform in [-100, 100)^3 (negative coordinates included). A repeated pool lets the
// branch predictor learn each point's outcomes; a renderer's hit points never repeat. The
// generator's own cost is BM_FreshPointGenerator, and is included in BM_NoiseOnePointFresh.
class FreshPoints {
 public:
  Vec3 next() { return {coordinate(), coordinate(), coordinate()}; }

 private:
  double coordinate() {
    std::uint64_t z = (counter_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return double(z >> 11) * 0x1.0p-53 * 200.0 - 100.0;
  }
  std::uint64_t counter_ = 1991;
};

void BM_FreshPointGenerator(benchmark::State& state) {
  FreshPoints fresh;
  for (auto _ : state) {
    const Vec3 p = fresh.next();
    benchmark::DoNotOptimize(p);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_FreshPointGenerator);

void BM_NoiseOnePointFresh(benchmark::State& state) {
  FreshPoints fresh;
  for (auto _ : state) benchmark::DoNotOptimize(noise(fresh.next()));
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_NoiseOnePointFresh);

void BM_NoiseBatch(benchmark::State& state) {
  const std::size_t batch = static_cast<std::size_t>(state.range(0));
  const auto points = random_points(kPool);
  std::vector<float> out(batch);
  std::size_t i = 0;
  for (auto _ : state) {
    noise(std::span(points).subspan(i, batch), out);
    benchmark::DoNotOptimize(out.data());
    i = (i + batch) % (kPool - batch);
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_NoiseBatch)->Arg(27)->Arg(75)->Arg(256);

// A few fresh points in one call, as the octave mode's one node hands over its kept octaves (a
// pixel's 1 to 8 (node, octave) pairs): the cost of a small batch, a point.
void BM_NoiseSmallBatchFresh(benchmark::State& state) {
  const std::size_t batch = static_cast<std::size_t>(state.range(0));
  FreshPoints fresh;
  std::vector<double> x(batch), y(batch), z(batch);
  std::vector<float> out(batch);
  for (auto _ : state) {
    for (std::size_t i = 0; i < batch; ++i) {
      const Vec3 p = fresh.next();
      x[i] = p.x;
      y[i] = p.y;
      z[i] = p.z;
    }
    noise(x, y, z, out);
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_NoiseSmallBatchFresh)->DenseRange(1, 8)->Arg(12)->Arg(16)->Arg(32);

void BM_TurbulenceReference8(benchmark::State& state) {
  const auto points = random_points(kPool);
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(turbulence_reference(points[i], 8));
    i = (i + 1) % kPool;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_TurbulenceReference8);

void BM_TurbulenceOnePoint8(benchmark::State& state) {
  const auto points = random_points(kPool);
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(turbulence(points[i], 8));
    i = (i + 1) % kPool;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_TurbulenceOnePoint8);

// Turbulence itself, without a texture's transform and colour: coordinate arrays, as the textures
// hand them over.
void BM_TurbulenceBatch8(benchmark::State& state) {
  const std::size_t batch = static_cast<std::size_t>(state.range(0));
  const auto points = random_points(kPool);
  std::vector<double> x, y, z;
  for (const Vec3& p : points) {
    x.push_back(p.x);
    y.push_back(p.y);
    z.push_back(p.z);
  }
  std::vector<float> out(batch);
  std::size_t i = 0;
  for (auto _ : state) {
    turbulence(std::span(x).subspan(i, batch), std::span(y).subspan(i, batch),
               std::span(z).subspan(i, batch), 8, out);
    benchmark::DoNotOptimize(out.data());
    i = (i + batch) % (kPool - batch);
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_TurbulenceBatch8)->Arg(27)->Arg(75)->Arg(256);

// A texture through its batched eval (the quadrature's call), 8 octaves.
void texture_batch(benchmark::State& state, TextureKind kind, double scale) {
  const std::size_t batch = static_cast<std::size_t>(state.range(0));
  TextureParams params;
  params.kind = kind;
  params.scale = scale;
  const Texture texture(params);
  const auto points = random_points(kPool);
  std::vector<Rgb> out(batch);
  std::size_t i = 0;
  for (auto _ : state) {
    texture.eval(std::span(points).subspan(i, batch), out);
    benchmark::DoNotOptimize(out.data());
    i = (i + batch) % (kPool - batch);
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
void BM_Turbulence8(benchmark::State& state) {
  texture_batch(state, TextureKind::turbulence, 1.0);
}
BENCHMARK(BM_Turbulence8)->Arg(27)->Arg(75);
void BM_Marble8(benchmark::State& state) {
  texture_batch(state, TextureKind::marble, 1.0);
}
BENCHMARK(BM_Marble8)->Arg(27)->Arg(75);
// Shells on the unit ball: the points scaled to |p| < ~1.7, so all three shells occur.
void BM_Shells8(benchmark::State& state) {
  texture_batch(state, TextureKind::shells, 0.01);
}
BENCHMARK(BM_Shells8)->Arg(27)->Arg(75);
void BM_Bands(benchmark::State& state) {
  texture_batch(state, TextureKind::bands, 1.0);
}
BENCHMARK(BM_Bands)->Arg(75);

// Marble at one point: point sampling's call.
void BM_MarbleOnePoint8(benchmark::State& state) {
  TextureParams params;
  params.kind = TextureKind::marble;
  const Texture texture(params);
  const auto points = random_points(kPool);
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(texture.eval(points[i]));
    i = (i + 1) % kPool;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_MarbleOnePoint8);

void BM_TurbulenceClamped8(benchmark::State& state) {
  TextureParams params;
  params.kind = TextureKind::turbulence;
  const Texture texture(params);
  const auto points = random_points(kPool);
  const ClampParams clamp{1e-4, true, Compensation::mean};
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(texture.eval_clamped(points[i], clamp));
    i = (i + 1) % kPool;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_TurbulenceClamped8);

}  // namespace
}  // namespace solidfarm
