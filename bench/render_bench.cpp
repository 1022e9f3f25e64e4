// Whole-frame figures: figure 8 at 320 x 240 in one process, per mode (point, gauss-3, adaptive at
// tolerance 1e-3), on the machine's threads, with the evaluations spent and the frame's floor:
// evaluations x the cost of one, over the cores (issue 5). The supersampler, new and old (issue
// 14), against the same floor with its samples^2 rays a pixel. The floor is measured beside every
// frame: the job's own texture through its batched path on random points in the block (batches
// of 27, Gauss-3's call; 75, the adaptive rule's smallest; 1 for point sampling), as many
// evaluations as the frame spent, on the same threads. `vs_floor` is frame time over floor time.
// The rays' floor is raw Embree: the frame's pixel-centre rays, already in float, as rtcIntersect8
// packets on a bare Embree scene of the same triangles, with nothing before or after
// (`vs_floor_and_raw_rays`); `ray_path_one_thread` sets the project's ray path (camera ray in
// double, Scene::intersect8 and its refine) beside those raw packets on one thread.
#include <benchmark/benchmark.h>
#include <embree3/rtcore.h>
#include <immintrin.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <ctime>
#include <limits>
#include <random>
#include <stdexcept>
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

// The job's variant of that name; nothing, with the benchmark skipped, if it has none.
const VariantParams* find_variant(benchmark::State& state, const Job& job, const std::string& name) {
  for (const VariantParams& v : job.variants)
    if (v.name == name) return &v;
  state.SkipWithError(("no variant " + name).c_str());
  return nullptr;
}

// This thread's CPU time, and the whole process's, seconds: on a shared machine a figure's wall
// time also counts the moments its threads waited for a core.
double thread_seconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}
double process_seconds() {
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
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
// without filtering or shading. With `samples` > 1, samples x samples rays a pixel at the centres
// of its strata, in packets of eight of the pixel's samples as the supersampler casts them.
// Seconds.
double ray_seconds(const Job& job, const Scene& scene, const Camera& camera, int samples = 1) {
  const auto start = std::chrono::steady_clock::now();
  tbb::parallel_for(tbb::blocked_range<int>(0, job.height), [&](const tbb::blocked_range<int>& r) {
    set_rendering_fp_state();
    RayPacket centres;
    HitPacket centre_hits;
    for (int y = r.begin(); y < r.end(); ++y) {
      if (samples == 1) {
        for (int base = 0; base < job.width; base += 8) {
          camera.centre_packet(base, y, centres);
          scene.intersect8(centres, centre_hits);
          benchmark::DoNotOptimize(centre_hits);
        }
        continue;
      }
      const int count = samples * samples;
      for (int x = 0; x < job.width; ++x) {
        for (int j = 0; j < count; j += 8) {
          Ray rays[8];
          bool active[8];
          Hit hits[8];
          for (int lane = 0; lane < 8; ++lane) {
            const int k = j + lane;
            active[lane] = k < count;
            if (active[lane])
              rays[lane] = camera.ray(x + (k % samples + 0.5) / samples,
                                      y + (k / samples + 0.5) / samples);
          }
          scene.intersect8(rays, active, hits);
          benchmark::DoNotOptimize(hits);
        }
      }
    }
  });
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// The job's triangles (figure 8: one box) in a bare Embree scene, and the frame's pixel-centre
// rays as ready float packets: what Embree alone costs for the frame's rays, the floor of any ray
// path. The scene is built as Scene builds its own (default flags and quality).
class RawEmbreeRays {
 public:
  RawEmbreeRays(const Job& job, const Camera& camera) {
    device_ = rtcNewDevice(nullptr);
    if (!device_) throw std::runtime_error("cannot create an Embree device");
    rtcSetDeviceErrorFunction(device_, record_error, &error_);
    scene_ = rtcNewScene(device_);
    unsigned id = 0;
    for (const Body& body : bodies_of(job)) {
      if (body.shape != Shape::box) throw std::runtime_error("raw rays: boxes only");
      const auto triangles =
          box_triangles(body.center, body.half_size, body.rotation.apply({1, 0, 0}),
                        body.rotation.apply({0, 1, 0}), body.rotation.apply({0, 0, 1}));
      RTCGeometry geometry = rtcNewGeometry(device_, RTC_GEOMETRY_TYPE_TRIANGLE);
      auto* vertices = static_cast<float*>(
          rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                  3 * sizeof(float), 3 * triangles.size()));
      auto* indices = static_cast<unsigned*>(
          rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                  3 * sizeof(unsigned), triangles.size()));
      for (std::size_t i = 0; vertices && indices && i < triangles.size(); ++i) {
        for (std::size_t k = 0; k < 3; ++k) {
          vertices[9 * i + 3 * k + 0] = float(triangles[i][k].x);
          vertices[9 * i + 3 * k + 1] = float(triangles[i][k].y);
          vertices[9 * i + 3 * k + 2] = float(triangles[i][k].z);
          indices[3 * i + k] = unsigned(3 * i + k);
        }
      }
      rtcCommitGeometry(geometry);
      rtcAttachGeometryByID(scene_, geometry, id++);
      rtcReleaseGeometry(geometry);
    }
    rtcCommitScene(scene_);
    if (!error_.empty()) throw std::runtime_error(error_);

    // Packets of eight columns, as the renderer forms them; lanes past the width are invalid.
    width_ = job.width;
    for (int y = 0; y < job.height; ++y) {
      for (int base = 0; base < job.width; base += 8) {
        Packet p{};
        for (int k = 0; k < 8; ++k) {
          p.valid[k] = base + k < job.width ? -1 : 0;
          const Ray ray = camera.ray(base + k + 0.5, y + 0.5);
          p.rays.ray.org_x[k] = float(ray.origin.x);
          p.rays.ray.org_y[k] = float(ray.origin.y);
          p.rays.ray.org_z[k] = float(ray.origin.z);
          p.rays.ray.dir_x[k] = float(ray.direction.x);
          p.rays.ray.dir_y[k] = float(ray.direction.y);
          p.rays.ray.dir_z[k] = float(ray.direction.z);
          p.rays.ray.tnear[k] = 0.0f;
          p.rays.ray.tfar[k] = std::numeric_limits<float>::infinity();
          p.rays.ray.mask[k] = ~0u;
          p.rays.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
          p.rays.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
        }
        packets_.push_back(p);
      }
    }
  }
  ~RawEmbreeRays() {
    rtcReleaseScene(scene_);
    rtcReleaseDevice(device_);
  }
  RawEmbreeRays(const RawEmbreeRays&) = delete;
  RawEmbreeRays& operator=(const RawEmbreeRays&) = delete;

  /// Casts rows [y0, y1)'s packets. Each cast first resets what the last one wrote into its
  /// packet (tfar and the hit's IDs; Embree writes the rest of a hit only with them), three
  /// vector stores, so that every cast starts unhit at the least cost.
  void cast_rows(int y0, int y1) const {
    const std::size_t per_row = std::size_t(width_ + 7) / 8;
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    const __m256 far = _mm256_set1_ps(std::numeric_limits<float>::infinity());
    const __m256i invalid = _mm256_set1_epi32(int(RTC_INVALID_GEOMETRY_ID));
    for (std::size_t i = std::size_t(y0) * per_row; i < std::size_t(y1) * per_row; ++i) {
      Packet& p = packets_[i];
      _mm256_store_ps(p.rays.ray.tfar, far);
      _mm256_store_si256(reinterpret_cast<__m256i*>(p.rays.hit.geomID), invalid);
      _mm256_store_si256(reinterpret_cast<__m256i*>(p.rays.hit.instID[0]), invalid);
      rtcIntersect8(p.valid, scene_, &context, &p.rays);
      benchmark::DoNotOptimize(p.rays.hit.geomID);
    }
  }

 private:
  struct Packet {
    alignas(32) int valid[8];
    RTCRayHit8 rays;
  };
  static void record_error(void* user, RTCError code, const char* message) {
    auto& error = *static_cast<std::string*>(user);
    if (error.empty()) error = "Embree error " + std::to_string(int(code)) + ": " + message;
  }
  RTCDevice device_ = nullptr;
  RTCScene scene_ = nullptr;
  std::string error_;
  int width_ = 0;
  mutable std::vector<Packet> packets_;  // reset and cast in place; rows apart on each thread
};

// The frame's rays through raw Embree over the same TBB threads as the frame. Seconds.
double raw_ray_seconds(const Job& job, const RawEmbreeRays& raw) {
  const auto start = std::chrono::steady_clock::now();
  tbb::parallel_for(tbb::blocked_range<int>(0, job.height), [&](const tbb::blocked_range<int>& r) {
    set_rendering_fp_state();
    raw.cast_rows(r.begin(), r.end());
  });
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// The project's ray path against raw Embree on one thread (this one), interleaved in every
// iteration so both meet the same load: each iteration casts the whole frame's pixel centres
// raw, then generates them (Camera::centre_packet, double) alone, then generates and casts them
// through Scene::intersect8 (with its refine in double), each timed by the thread's CPU clock.
// ns a ray; `vs_raw` is project over raw.
void ray_path_one_thread(benchmark::State& state) {
  const Job& job = figure8();
  const Scene scene(bodies_of(job));
  const Camera camera(job.camera, job.width, job.height);
  const RawEmbreeRays raw(job, camera);
  set_rendering_fp_state();
  double raw_s = 0.0, camera_s = 0.0, project_s = 0.0;
  for (auto _ : state) {
    const double t0 = thread_seconds();
    raw.cast_rows(0, job.height);
    const double t1 = thread_seconds();
    RayPacket camera_rays;
    for (int y = 0; y < job.height; ++y) {
      for (int base = 0; base < job.width; base += 8) {
        camera.centre_packet(base, y, camera_rays);
        benchmark::DoNotOptimize(camera_rays);
      }
    }
    const double t2 = thread_seconds();
    RayPacket rays;
    HitPacket hits;
    for (int y = 0; y < job.height; ++y) {
      for (int base = 0; base < job.width; base += 8) {
        camera.centre_packet(base, y, rays);
        scene.intersect8(rays, hits);
        benchmark::DoNotOptimize(hits);
      }
    }
    const double t3 = thread_seconds();
    raw_s += t1 - t0;
    camera_s += t2 - t1;
    project_s += t3 - t2;
    state.SetIterationTime(t3 - t2);
  }
  const double rays = double(state.iterations()) * job.width * job.height;
  state.counters["raw_ns"] = raw_s / rays * 1e9;
  state.counters["camera_ns"] = camera_s / rays * 1e9;
  state.counters["project_ns"] = project_s / rays * 1e9;
  state.counters["vs_raw"] = project_s / raw_s;
}
BENCHMARK(ray_path_one_thread)->Unit(benchmark::kMillisecond)->UseManualTime();

// The supersampler as it was before its rays went to Embree in packets and its evaluations through
// the batched path (issue 14, section 3): one rtcIntersect1 ray and one scalar evaluation a
// sample, copied from the old renderer (its shading; the jitter is the renderer's own), so one run
// can time both and count the pixels whose bits the new path changed.
TileBuffer old_supersample_frame(const Job& job, const Scene& scene,
                                 const std::vector<Texture>& textures, const VariantParams& v) {
  const Camera camera(v.camera.value_or(job.camera), job.width, job.height);
  const Vec3 to_light = -normalize(job.light.direction);
  TileBuffer frame(Rect{0, 0, job.width, job.height});
  tbb::parallel_for(tbb::blocked_range<int>(0, job.height), [&](const tbb::blocked_range<int>& r) {
    set_rendering_fp_state();
    for (int y = r.begin(); y < r.end(); ++y) {
      for (int x = 0; x < job.width; ++x) {
        Rgb colour;
        long evaluations = 0;
        const int n = v.samples;
        for (int sy = 0; sy < n; ++sy) {
          for (int sx = 0; sx < n; ++sx) {
            const std::uint64_t k = std::uint64_t(sy) * n + sx;
            const double jx = supersample_jitter(x, y, 2 * k), jy = supersample_jitter(x, y, 2 * k + 1);
            const Ray ray = camera.ray(x + (sx + jx) / n, y + (sy + jy) / n);
            const Hit hit = scene.intersect(ray);
            if (!hit.valid) {
              colour += job.light.background;
              continue;
            }
            const Body& body = scene.bodies()[hit.body];
            Rgb c = body.colour;
            if (body.texture >= 0) {
              c = textures[std::size_t(body.texture)].eval(body.to_object(hit.point));
              ++evaluations;
            }
            const double diffuse = std::max(0.0, dot(hit.normal, to_light));
            colour += c * (job.light.ambient + (1.0 - job.light.ambient) * diffuse);
          }
        }
        colour *= 1.0 / (double(n) * n);
        const std::size_t i = std::size_t(y) * std::size_t(job.width) + std::size_t(x);
        frame.rgb[3 * i] = float(colour.r);
        frame.rgb[3 * i + 1] = float(colour.g);
        frame.rgb[3 * i + 2] = float(colour.b);
        frame.evals[i] = std::uint32_t(evaluations);
      }
    }
  });
  return frame;
}

// Figure 8's reference with `samples` x `samples` a pixel (16 is the job's own reference).
VariantParams supersample_variant(int samples) {
  VariantParams v = *figure8().reference;
  v.samples = samples;
  v.name = "supersample-" + std::to_string(samples);
  return v;
}

// The supersampler, new (the renderer) and old (old_supersample_frame) on the same frame in the
// same iteration, each against the floor: its evaluations in batches of samples^2 (new) or 1
// (old) plus samples^2 rays a pixel in packets. `changed_pixels`: pixels whose RGB bits differ
// between the two; `max_change` the largest channel difference.
void supersample(benchmark::State& state, int samples, bool old_path) {
  const Job& job = figure8();
  const VariantParams variant = supersample_variant(samples);
  const Texture texture(job.textures.at(0).params);
  std::vector<Texture> textures;
  for (const NamedTexture& t : job.textures) textures.emplace_back(t.params);
  const std::vector<Vec3> pool = block_points(job);
  const Scene scene(bodies_of(job));
  const Camera camera(job.camera, job.width, job.height);
  const std::size_t batch = old_path ? 1 : std::size_t(samples) * std::size_t(samples);

  long evaluations = 0, changed = 0;
  double frame_s = 0.0, floor_s = 0.0, rays_s = 0.0, max_change = 0.0;
  for (auto _ : state) {
    const auto start = std::chrono::steady_clock::now();
    const TileBuffer f = old_path ? old_supersample_frame(job, scene, textures, variant)
                                  : renderer().render(variant, Rect{0, 0, job.width, job.height});
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    benchmark::DoNotOptimize(f.rgb.data());
    state.SetIterationTime(seconds);
    frame_s += seconds;
    evaluations = 0;
    for (auto e : f.evals) evaluations += long(e);
    floor_s += floor_seconds(texture, pool, evaluations, batch);
    rays_s += ray_seconds(job, scene, camera, samples);
    if (old_path) {
      const TileBuffer now = renderer().render(variant, Rect{0, 0, job.width, job.height});
      changed = 0;
      for (std::size_t i = 0; i < f.evals.size(); ++i) {
        bool differs = false;
        for (std::size_t c = 3 * i; c < 3 * i + 3; ++c) {
          differs |= std::memcmp(&f.rgb[c], &now.rgb[c], sizeof(float)) != 0;
          max_change = std::max(max_change, double(std::abs(f.rgb[c] - now.rgb[c])));
        }
        changed += differs ? 1 : 0;
      }
    }
  }
  const double cores = tbb::this_task_arena::max_concurrency();
  const double n = double(state.iterations());
  const double samples_total = double(job.width) * job.height * samples * samples;
  state.counters["evals_per_pixel"] = double(evaluations) / (double(job.width) * job.height);
  state.counters["ns_per_sample"] = frame_s / n * cores / samples_total * 1e9;
  state.counters["floor_ms"] = floor_s / n * 1e3;
  state.counters["rays_ms"] = rays_s / n * 1e3;
  state.counters["vs_floor_and_rays"] = frame_s / (floor_s + rays_s);
  if (old_path) {
    state.counters["changed_pixels"] = double(changed);
    state.counters["max_change"] = max_change;
  }
}

// A frame rendered both ways, gathered (Renderer::Batching::rows, the default) and one pixel's
// nodes at a time (Batching::pixels), in alternating order from call to call so that neither
// always meets the machine first; each way's CPU (the process's, every render thread) summed.
struct GatheredAgainstPixels {
  double rows_cpu = 0.0, pixels_cpu = 0.0;
  bool odd = false;

  /// The gathered frame in `rows`, and its wall seconds in `rows_wall`; false when the two
  /// frames' bits differ.
  bool render(const VariantParams& v, const Rect& all, TileBuffer& rows, double& rows_wall) {
    TileBuffer pixels(all);
    auto by_pixels = [&] {
      const double cpu = process_seconds();
      pixels = renderer().render(v, all, Renderer::Batching::pixels);
      pixels_cpu += process_seconds() - cpu;
    };
    if (odd) by_pixels();
    const double cpu = process_seconds();
    const auto start = std::chrono::steady_clock::now();
    rows = renderer().render(v, all);
    rows_wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    rows_cpu += process_seconds() - cpu;
    if (!odd) by_pixels();
    odd = !odd;
    return same_bits(rows, pixels);
  }
};

// Issue 14's pixel kernel on figure 8's frame, Gauss of `order` (n x n nodes: depth 0) with
// `edges` (0: none) or, with order 0, supersampling `edges` x `edges`: what a frame costs in
// CPU (the process's, both render threads) beside the others in one run, and how many pixels the
// edge test sends to supersampling. docs/tradeoff.md's study measures the same frames on the farm.
// Each iteration also renders the frame one pixel's nodes at a time (Renderer::Batching::pixels,
// the two in alternating order): `pixels_cpu_ms` and `rows_vs_pixels` (CPU) say what gathering a
// row's nodes into one texture call gains, and the run stops with an error if the two images'
// bits differ.
void pixel_filter(benchmark::State& state) {
  const int order = int(state.range(0)), edges = int(state.range(1));
  VariantParams v;
  if (order == 0) {
    v = supersample_variant(edges);
  } else {
    v.name = "pixel-gauss-" + std::to_string(order) + "-edges-" + std::to_string(edges);
    v.mode = Mode::gauss;
    v.kernel = KernelKind::pixel;
    v.depth = 0.0;
    v.gauss.order = order;
    v.edges = edges;
  }
  const Job& job = figure8();
  const Rect all{0, 0, job.width, job.height};
  GatheredAgainstPixels both;
  long edge_pixels = 0;
  for (auto _ : state) {
    TileBuffer f(all);
    double wall = 0.0;
    const bool same = both.render(v, all, f, wall);
    state.SetIterationTime(wall);
    benchmark::DoNotOptimize(f.rgb.data());
    if (!same) {
      state.SkipWithError("the frame's bits depend on how its nodes are batched");
      break;
    }
    edge_pixels = 0;
    for (const std::uint8_t flag : f.flags) edge_pixels += (flag & kEdgeSampled) != 0;
  }
  state.counters["cpu_ms"] = both.rows_cpu / double(state.iterations()) * 1e3;
  state.counters["pixels_cpu_ms"] = both.pixels_cpu / double(state.iterations()) * 1e3;
  state.counters["rows_vs_pixels"] = both.rows_cpu / both.pixels_cpu;
  state.counters["edge_pixels"] = double(edge_pixels);
}
BENCHMARK(pixel_filter)
    ->Args({2, 0})
    ->Args({2, 4})
    ->Args({2, 5})
    ->Args({2, 8})
    ->Args({3, 0})
    ->Args({4, 16})
    ->Args({0, 4})
    ->Args({0, 8})
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();

// Each iteration renders the frame, then spends its evaluations again as the floor, so the two
// meet the same load on this shared machine; vs_floor is the ratio of their sums.
// vs_floor_and_rays adds the frame's ray casts to the floor: the whole of point sampling's work
// is one evaluation and one ray a pixel, so its evaluations alone are no floor for it.
// vs_floor_and_raw_rays takes raw Embree's packets for the rays instead (issue 15's floor for
// point frames): the project's own ray path is part of what is measured, not of the floor.
// `batch`: the floor's evaluations a call, as the frame's own reach the texture. Point and Gauss
// frames gather a few rows' nodes into each call (Renderer::Batching::rows: 256 and more, 270 for
// Gauss-3's 27 a pixel), so their floors take batches that large; the adaptive rules hand over
// one pixel's nodes at a time (75 for the paper's thin start).
void frame(benchmark::State& state, const std::string& variant_name, std::size_t batch) {
  const Job& job = figure8();
  const VariantParams* variant = find_variant(state, job, variant_name);
  if (!variant) return;
  const Texture texture(job.textures.at(0).params);
  const std::vector<Vec3> pool = block_points(job);

  const Scene scene(bodies_of(job));
  const Camera camera(job.camera, job.width, job.height);
  const RawEmbreeRays raw(job, camera);

  long evaluations = 0;
  double frame_s = 0.0, floor_s = 0.0, rays_s = 0.0, raw_rays_s = 0.0;
  double frame_cpu = 0.0, floor_cpu = 0.0, raw_rays_cpu = 0.0;
  for (auto _ : state) {
    double cpu = process_seconds();
    const auto start = std::chrono::steady_clock::now();
    const TileBuffer f = renderer().render(*variant, Rect{0, 0, job.width, job.height});
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    frame_cpu += process_seconds() - cpu;
    benchmark::DoNotOptimize(f.rgb.data());
    state.SetIterationTime(seconds);
    frame_s += seconds;
    evaluations = 0;
    for (auto e : f.evals) evaluations += long(e);
    cpu = process_seconds();
    floor_s += floor_seconds(texture, pool, evaluations, batch);
    floor_cpu += process_seconds() - cpu;
    rays_s += ray_seconds(job, scene, camera);
    cpu = process_seconds();
    raw_rays_s += raw_ray_seconds(job, raw);
    raw_rays_cpu += process_seconds() - cpu;
  }
  const double cores = tbb::this_task_arena::max_concurrency();
  const double n = double(state.iterations());
  state.counters["evals_per_pixel"] = double(evaluations) / (double(job.width) * job.height);
  state.counters["floor_ms"] = floor_s / n * 1e3;
  state.counters["eval_ns"] = floor_s / n * cores / double(evaluations) * 1e9;
  state.counters["vs_floor"] = frame_s / floor_s;
  state.counters["rays_ms"] = rays_s / n * 1e3;
  state.counters["vs_floor_and_rays"] = frame_s / (floor_s + rays_s);
  state.counters["raw_rays_ms"] = raw_rays_s / n * 1e3;
  state.counters["vs_floor_and_raw_rays"] = frame_s / (floor_s + raw_rays_s);
  // The same ratio in CPU time (all the process's threads): on a shared machine the wall time of
  // two threads also counts the moments they waited for a core.
  state.counters["cpu_vs_floor_and_raw_rays"] = frame_cpu / (floor_cpu + raw_rays_cpu);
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

// Issue 14's octave target on the trade-off job's plane: the cheapest octave frame within
// Gauss-3-with-K_surf's error (plane-pixel-octave-1-3e-1 since runs AA-AC, docs/tradeoff.md)
// against Gauss-3 (at most 1/5 of its CPU), beside point sampling and
// the floor (every octave replaced). Each frame on one thread (an arena of one: the calling thread
// renders it, so its CPU clock is the frame's CPU), the four frames in turn every iteration, so
// that the ratios come from one run on the same machine state.
void octave_cost(benchmark::State& state) {
  static const Job job = load_job(std::string(SOLIDFARM_SOURCE_DIR) + "/jobs/tradeoff.toml");
  static const Renderer r(job);
  const std::vector<std::string> names = {"plane-gauss-3", "plane-point", "plane-octave-floor",
                                          "plane-pixel-octave-1-3e-1"};
  std::vector<const VariantParams*> variants;
  for (const std::string& name : names) {
    variants.push_back(find_variant(state, job, name));
    if (!variants.back()) return;
  }
  tbb::task_arena one(1);
  std::vector<double> cpu(variants.size(), 0.0);
  for (auto _ : state) {
    double total = 0.0;
    for (std::size_t i = 0; i < variants.size(); ++i) {
      one.execute([&] {
        const double t0 = thread_seconds();
        const TileBuffer f = r.render(*variants[i], Rect{0, 0, job.width, job.height});
        benchmark::DoNotOptimize(f.rgb.data());
        const double t = thread_seconds() - t0;
        cpu[i] += t;
        total += t;
      });
    }
    state.SetIterationTime(total);
  }
  const double n = double(state.iterations());
  state.counters["gauss3_ms"] = cpu[0] / n * 1e3;
  state.counters["point_ms"] = cpu[1] / n * 1e3;
  state.counters["floor_ms"] = cpu[2] / n * 1e3;
  state.counters["octave_ms"] = cpu[3] / n * 1e3;
  state.counters["octave_vs_gauss3"] = cpu[3] / cpu[0];
  state.counters["octave_vs_point"] = cpu[3] / cpu[1];
  state.counters["floor_vs_gauss3"] = cpu[2] / cpu[0];
}
BENCHMARK(octave_cost)->Unit(benchmark::kMillisecond)->UseManualTime()->MinTime(3.0);

BENCHMARK_CAPTURE(supersample, new_4x4, 4, false)->Unit(benchmark::kMillisecond)->UseManualTime();
BENCHMARK_CAPTURE(supersample, old_4x4, 4, true)->Unit(benchmark::kMillisecond)->UseManualTime();
BENCHMARK_CAPTURE(supersample, new_8x8, 8, false)->Unit(benchmark::kMillisecond)->UseManualTime();
BENCHMARK_CAPTURE(supersample, old_8x8, 8, true)->Unit(benchmark::kMillisecond)->UseManualTime();
// The job's reference, 16 x 16: `changed_pixels` is the count the report gives (one iteration).
BENCHMARK_CAPTURE(supersample, new_16x16, 16, false)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(1);
BENCHMARK_CAPTURE(supersample, old_16x16, 16, true)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(1);

// A point or Gauss frame of figure 8 with its pixels' nodes gathered a few rows at a time into each
// texture call (the renderer's default) and one pixel at a time (Renderer::Batching::pixels), the
// two in alternating order every iteration: each one's CPU (the process's, both render threads) and
// `rows_vs_pixels`. The run stops with an error if the two images' bits differ.
void gathered_rows(benchmark::State& state, const std::string& variant_name) {
  const Job& job = figure8();
  const VariantParams* variant = find_variant(state, job, variant_name);
  if (!variant) return;
  const Rect all{0, 0, job.width, job.height};
  GatheredAgainstPixels both;
  for (auto _ : state) {
    TileBuffer rows(all);
    double wall = 0.0;
    const auto start = std::chrono::steady_clock::now();
    const bool same = both.render(*variant, all, rows, wall);
    state.SetIterationTime(
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    if (!same) {
      state.SkipWithError("the frame's bits depend on how its nodes are batched");
      break;
    }
  }
  const double n = double(state.iterations());
  state.counters["rows_cpu_ms"] = both.rows_cpu / n * 1e3;
  state.counters["pixels_cpu_ms"] = both.pixels_cpu / n * 1e3;
  state.counters["rows_vs_pixels"] = both.rows_cpu / both.pixels_cpu;
}
BENCHMARK_CAPTURE(gathered_rows, point, std::string("point-box-s1"))
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();
BENCHMARK_CAPTURE(gathered_rows, gauss3_box, std::string("gauss-box-s1"))
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();
BENCHMARK_CAPTURE(gathered_rows, gauss3_bartlett, std::string("gauss-bartlett-s1"))
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();
BENCHMARK_CAPTURE(gathered_rows, gauss3_volume, std::string("gauss-volume-d0.1"))
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();

BENCHMARK_CAPTURE(frame, point, std::string("point-box-s1"), std::size_t{256})
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();
BENCHMARK_CAPTURE(frame, gauss3_box, std::string("gauss-box-s1"), std::size_t{270})
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime();
BENCHMARK_CAPTURE(frame, gauss3_volume, std::string("gauss-volume-d0.1"), std::size_t{270})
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
