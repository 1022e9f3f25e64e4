// The tile renderer: the same bits however a frame is split or threaded; modes that differ only in
// how the texture is filtered; the paper's energy argument on the figure-4 plane, as numbers.
#include <gtest/gtest.h>

#include <tbb/task_arena.h>

#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>

#include "core/job/job.h"
#include "core/quadrature/composite.h"
#include "core/quadrature/cubature.h"
#include "core/quadrature/kernel.h"
#include "core/quadrature/quadrature.h"
#include "core/render/camera.h"
#include "core/render/render.h"
#include "core/render/scene.h"
#include "core/texture/noise.h"
#include "core/texture/texture.h"

namespace solidfarm {
namespace {

const char* kSmallJob = R"(
[job]
name = "small"
width = 43  # not a multiple of 8: the last packet of each row has lanes past the frame
height = 30
tile = 16

[camera]
eye = [3.0, 2.0, 4.0]
look_at = [0.0, 0.0, 0.0]

[texture.stone]
kind = "marble"
scale = 2.0

[texture.ground]
kind = "turbulence"
scale = 3.0

[[object]]
shape = "sphere"
center = [0.0, 0.3, 0.0]
radius = 1.0
texture = "stone"

[[object]]
shape = "plane"
center = [0.0, -0.7, 0.0]
normal = [0.0, 1.0, 0.0]
texture = "ground"

[[object]]
shape = "box"
center = [1.4, -0.2, -0.6]
size = [0.6, 1.0, 0.6]
rotation = [0.0, 30.0, 0.0]
texture = "stone"

[[variant]]
name = "point"
mode = "point"

[[variant]]
name = "clamp"
mode = "clamp"
compensation = "mean"

[[variant]]
name = "gauss"
mode = "gauss"
weight = "bartlett"

[[variant]]
name = "adaptive"
mode = "adaptive"
tolerance = 1e-2

[[variant]]
name = "adaptive-paper"
mode = "adaptive"
rule = "paper"
tolerance = 1e-2

[[variant]]
name = "ray"
mode = "gauss"
kernel = "ray"
depth = 0.3

[[variant]]
name = "pixel-gauss"
mode = "gauss"
kernel = "pixel"

[[variant]]
name = "pixel-adaptive-volume"
mode = "adaptive"
kernel = "pixel"
weight = "gaussian"
depth = 0.2
tolerance = 1e-2

[[variant]]
name = "pixel-adaptive-paper"
mode = "adaptive"
rule = "paper"
kernel = "pixel"
weight = "bartlett"
tolerance = 1e-2

[[variant]]
name = "supersample"
mode = "supersample"
samples = 3

# The supersampler's rays go to Embree in packets of eight of a pixel's samples: 16 fills two
# packets, 25 leaves a partial one.
[[variant]]
name = "supersample-4"
mode = "supersample"
samples = 4

[[variant]]
name = "supersample-5"
mode = "supersample"
samples = 5
)";

TileBuffer render_in_tiles(const Renderer& renderer, const VariantParams& v, int columns,
                           int rows) {
  const Job& job = renderer.job();
  TileBuffer frame(Rect{0, 0, job.width, job.height});
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < columns; ++c)
      frame.blit(
          renderer.render(v, Rect{c * job.width / columns, r * job.height / rows,
                                  (c + 1) * job.width / columns, (r + 1) * job.height / rows}));
  return frame;
}

// A box's faces are lattice slices of its texture, as a plane body along a lattice axis is
// (docs/octave.md, "Box faces"): a face takes its own slice's octave means. A face at world x = -1
// (texture x = -1.5, a lattice plane of every octave from the second on) and a plane body in the
// same place with the texture offset to the same slice: with every octave replaced (spread 1e6)
// the octave mode renders one constant, the same bits on both, and the compensated clamp the same
// pixels to rounding (the two bodies' hits differ in their last bits). Before, a face took the
// 3-d means: its constant was 1.3 % over the plane's.
TEST(Render, ABoxFaceTakesItsOwnSlicesOctaveMeansAsAPlaneBodyOnItDoes) {
  const auto job_with = [](const std::string& object, const std::string& offset) {
    return parse_job(R"([job]
name = "face"
width = 24
height = 16
tile = 8
[camera]
eye = [-60.0, 0.3, 0.2]
look_at = [0.0, 0.3, 0.2]
up = [0.0, 1.0, 0.0]
view = [0.3, 0.2]
[light]
direction = [1.0, 0.0, 0.0]
ambient = 1.0
[texture.t]
kind = "turbulence"
scale = 1.5
octaves = 8
offset = )" + offset + R"(
[[object]]
)" + object + R"(
texture = "t"
[[variant]]
name = "replaced"
mode = "octave"
kernel = "pixel"
depth = 0.0
spread = 1e6
[[variant]]
name = "clamp"
mode = "clamp"
compensation = "mean"
)",
                     "face.toml");
  };
  const Job box = job_with("shape = \"box\"\ncenter = [0.0, 0.0, 0.0]\nsize = [2.0, 40.0, 40.0]",
                           "[0.0, 0.0, 0.0]");
  const Job plane = job_with(
      "shape = \"plane\"\ncenter = [-1.0, 0.0, 0.0]\nnormal = [1.0, 0.0, 0.0]", "[1.0, 0.0, 0.0]");
  const Rect all{0, 0, box.width, box.height};
  const Renderer on_box(box), on_plane(plane);
  const TileBuffer face = on_box.render(box.variants[0], all);
  const TileBuffer slice = on_plane.render(plane.variants[0], all);
  const Texture texture(box.textures[0].params);
  const std::vector<double> means = texture.slice_octave_means({1.0, 0.0, 0.0}, -1.0);
  ASSERT_EQ(means.size(), 8u);
  double three_d = 0.0;  // the constant with the 3-d mean of every octave
  for (int n = 0; n < 8; ++n) three_d += std::ldexp(kMeanAbsNoise, -n);
  for (std::size_t i = 0; i < face.evals.size(); ++i) {
    ASSERT_EQ(face.evals[i], 1u) << i;  // every pixel on the face, one constant
    for (int c = 0; c < 3; ++c) {
      EXPECT_EQ(std::bit_cast<std::uint32_t>(face.rgb[3 * i + c]),
                std::bit_cast<std::uint32_t>(slice.rgb[3 * i + c]))
          << i;
      EXPECT_GT(std::abs(face.rgb[3 * i + c] - three_d), 3e-3) << i;
    }
  }
  const TileBuffer face_clamp = on_box.render(box.variants[1], all);
  const TileBuffer slice_clamp = on_plane.render(plane.variants[1], all);
  for (std::size_t i = 0; i < face_clamp.rgb.size(); ++i)
    EXPECT_NEAR(face_clamp.rgb[i], slice_clamp.rgb[i], 1e-5) << i;
}

TEST(Render, TilesAreBitIdenticalHoweverSplitOrThreaded) {
  const Job job = parse_job(kSmallJob, "small.toml");
  const Renderer renderer(job);
  const Rect all{0, 0, job.width, job.height};
  for (const VariantParams& v : job.variants) {
    const TileBuffer whole = renderer.render(v, all);
    EXPECT_TRUE(same_bits(whole, render_in_tiles(renderer, v, 7, 5))) << v.name;
    EXPECT_TRUE(same_bits(whole, render_in_tiles(renderer, v, job.width, job.height))) << v.name;
    tbb::task_arena one(1);
    TileBuffer single;
    one.execute([&] { single = render_in_tiles(renderer, v, 3, 2); });
    EXPECT_TRUE(same_bits(whole, single)) << v.name;
  }
}

// Point sampling without edges goes a packet at a time (Impl::point_lanes), and a hit on a body
// without a texture (figure 6's kernel boxes, drawn in a flat colour) is shaded and stored there
// at once while the textured pixels around it wait for their batch: the same bits as one pixel at
// a time.
TEST(Render, APointFramesFlatColouredPixelsAreTheSameGatheredOrNot) {
  const Job job = parse_job(R"([job]
name = "boxes"
width = 29
height = 21
[camera]
eye = [0.0, 0.4, 3.0]
look_at = [0.0, 0.0, 0.0]
[texture.stone]
kind = "marble"
[[object]]
shape = "sphere"
radius = 1.0
texture = "stone"
[kernel_view]
width = 6
height = 5
depth = 0.05
object = 0
shrink = 0.6
[[variant]]
name = "point"
mode = "point"
)",
                            "boxes.toml");
  const Renderer renderer(job);
  const VariantParams& v = job.variants.at(0);
  for (const Rect& r : {Rect{0, 0, job.width, job.height}, Rect{3, 2, 22, 17}}) {
    const TileBuffer rows = renderer.render(v, r);
    const TileBuffer pixels = renderer.render(v, r, Renderer::Batching::pixels);
    EXPECT_TRUE(same_bits(rows, pixels));
  }
  // Both kinds of hit are in the frame: flat-coloured (no evaluation, not the background) and
  // textured (one each).
  const TileBuffer frame = renderer.render(v, Rect{0, 0, job.width, job.height});
  const Rgb& sky = job.light.background;
  int flat = 0, textured = 0;
  for (std::size_t i = 0; i < frame.evals.size(); ++i) {
    textured += frame.evals[i] == 1;
    flat += frame.evals[i] == 0 &&
            (frame.rgb[3 * i] != float(sky.r) || frame.rgb[3 * i + 1] != float(sky.g) ||
             frame.rgb[3 * i + 2] != float(sky.b));
  }
  EXPECT_GT(flat, 0);
  EXPECT_GT(textured, 0);
}

// Gauss, octave and point variants gather a task's nodes into one texture call a rule
// (Renderer::Batching::rows, the default): every bit must be what the pixel-by-pixel path gives,
// with the textures of three bodies interleaved along a row, edge pixels supersampled between
// gathered ones, a pixel kernel with depth (the full product rule, also on the plane), K_surf
// split at the kink (512 nodes a pixel, past one flush's bound), and tiles cut through packets.
// The octave variants mix, in one frame, pixels gathered (one panel an axis, flat or not) with
// pixels finished at once (every octave replaced, or several panels), on marble's colour map and
// on turbulence; the rows plan a one-body packet's pixels at once (Texture::octave_plans), the
// pixels each alone (octave_plan), and packets across two bodies alone in both.
TEST(Render, GatheredRowsAreBitIdenticalToOnePixelAtATime) {
  std::string text = kSmallJob;
  text += R"(
[[variant]]
name = "point-edges-2"
mode = "point"
edges = 2

[[variant]]
name = "pixel-gauss-2-edges-3"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 2
edges = 3

[[variant]]
name = "pixel-gauss-4-bartlett-split"
mode = "gauss"
kernel = "pixel"
weight = "bartlett"
split_kink = true
depth = 0.0
order = 4

[[variant]]
name = "pixel-gauss-gaussian-deep"
mode = "gauss"
kernel = "pixel"
weight = "gaussian"
depth = 0.2
order = 2

[[variant]]
name = "gauss-4-split"
mode = "gauss"
weight = "bartlett"
split_kink = true
order = 4

[[variant]]
name = "pixel-radon-edges-2"
mode = "gauss"
kernel = "pixel"
rule = "radon"
depth = 0.0
edges = 2

[[variant]]
name = "pixel-octave-1-1e-1"
mode = "octave"
kernel = "pixel"
depth = 0.0
order = 1
tolerance = 1e-1

[[variant]]
name = "pixel-octave-2-1e-2-edges-3"
mode = "octave"
kernel = "pixel"
depth = 0.0
order = 2
tolerance = 1e-2
edges = 3

[[variant]]
name = "octave-3-2e-2-split"
mode = "octave"
weight = "bartlett"
split_kink = true
order = 3
tolerance = 2e-2

[[variant]]
name = "pixel-octave-2-5e-2-deep"
mode = "octave"
kernel = "pixel"
weight = "gaussian"
depth = 0.2
order = 2
tolerance = 5e-2
)";
  const Job job = parse_job(text, "small.toml");
  const Renderer renderer(job);
  int gathered = 0;
  for (const VariantParams& v : job.variants) {
    TileBuffer frame;  // the whole frame, gathered
    for (const Rect& r : {Rect{0, 0, job.width, job.height}, Rect{3, 2, 29, 17}}) {
      TileBuffer rows = renderer.render(v, r);
      const TileBuffer pixels = renderer.render(v, r, Renderer::Batching::pixels);
      EXPECT_TRUE(same_bits(rows, pixels)) << v.name;
      if (frame.rgb.empty()) frame = std::move(rows);
    }
    gathered += v.mode == Mode::gauss || v.mode == Mode::point || v.mode == Mode::octave;
    if (v.mode != Mode::octave) continue;
    // Each octave variant mixes, in one frame, pixels of one panel an axis (gathered: the flat
    // or the full rule's nodes) and pixels of more panels (finished at once); the deep one also
    // pixels whose every octave is replaced (one evaluation). The evaluation counts tell them.
    const long per_axis = v.gauss.order * (v.gauss.split_kink ? 2 : 1);
    int one_panel = 0, more = 0, constant = 0;
    for (std::size_t i = 0; i < frame.evals.size(); ++i) {
      if (frame.flags[i] & kEdgeSampled || frame.evals[i] == 0) continue;
      const long e = frame.evals[i];
      one_panel += e == per_axis * per_axis || e == per_axis * per_axis * per_axis;
      more += e > per_axis * per_axis && e != per_axis * per_axis * per_axis;
      constant += e == 1 && per_axis > 1;
    }
    EXPECT_GT(one_panel, 0) << v.name;
    EXPECT_GT(more, 0) << v.name;
    if (v.name == "pixel-octave-2-5e-2-deep") {
      EXPECT_GT(constant, 0);
    }
  }
  // The small job's point, gauss, ray and pixel-gauss; above, point with edges (gathered a pixel
  // at a time, where point without them goes a packet at a time), five Gauss and four octave.
  EXPECT_EQ(gathered, 14);
}

TEST(Render, EveryPixelIsFiniteAndEvaluationsMatchTheMode) {
  const Job job = parse_job(kSmallJob, "small.toml");
  const Renderer renderer(job);
  for (const VariantParams& v : job.variants) {
    const TileBuffer f = renderer.render(v, Rect{0, 0, job.width, job.height});
    for (float c : f.rgb) ASSERT_TRUE(std::isfinite(c)) << v.name;
    std::uint32_t max_evals = 0;
    for (std::uint32_t e : f.evals) max_evals = std::max(max_evals, e);
    switch (v.mode) {
      case Mode::point:
      case Mode::clamp:
        EXPECT_EQ(max_evals, 1u) << v.name;
        break;
      case Mode::gauss:
      case Mode::octave:
        EXPECT_EQ(max_evals, 27u) << v.name;
        break;
      case Mode::adaptive:
        EXPECT_GE(max_evals, 75u) << v.name;
        break;
      case Mode::supersample:
        EXPECT_EQ(max_evals, std::uint32_t(v.samples * v.samples)) << v.name;
        break;
    }
  }
}

// Every mode, kernel, weight and rule the job format offers, on a frame with sky, a plane to the
// horizon, a sphere and a rotated box: each pixel's evaluation count against one found again here
// without the renderer's counter. The hits come from the scene's own packets (the renderer's
// packets of absolute columns 8k..8k+7, so the same hits); a miss spends 0. Fixed rules: 1 for
// point and clamp, n^3 for Gauss over K_surf and K_ray (whatever the depth; 2n a side split), n^2
// over a flat pixel kernel (depth 0, or a ray that leaves the body at once: exit <= entry), n^3
// with depth, 7 for Radon. Supersampling and edge pixels: the sample rays recomputed from the
// documented jitter (docs/render.md: sample k = s_y n + s_x of pixel (x, y) at (x + (s_x + j_x) /
// n, y + (s_y
// + j_y) / n), j from supersample_jitter(x, y, 2 i) and (.., 2 i + 1), i = k plus 2^40 for edge
// samples), cast in the renderer's packets of eight samples, the textured hits counted; the edge
// pixels from pixel_leaves_surface. Adaptive, both rules: the library's integrator called again on
// the pixel's box, in its object frame, with the texture, through an integrand that counts the
// nodes it is handed (the renderer's own count is the integrator's QuadratureResult). Octave: the
// plan and panels from the footprint (as
// Octave.EvaluationCountsAreExactAndTheCheckAcceptsOnlyThem), 1 where the plan is constant; shells,
// which the mode cannot split, Gauss's n^3.
TEST(Render, EvaluationCountsAreExactInEveryMode) {
  const Job job = parse_job(R"(
[job]
name = "counts"
width = 32
height = 24
tile = 8
[camera]
eye = [0.0, 1.1, -3.0]
look_at = [0.0, 0.6, 0.0]
[texture.ground]
kind = "turbulence"
scale = 3.0
[texture.stone]
kind = "marble"
scale = 2.0
[texture.shells]
kind = "shells"
scale = 1.5
[[object]]
shape = "plane"
center = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
texture = "ground"
[[object]]
shape = "sphere"
center = [-0.75, 0.8, 0.6]
radius = 0.5
texture = "stone"
[[object]]
shape = "box"
center = [0.75, 0.45, 0.4]
size = [0.6, 0.9, 0.6]
rotation = [0.0, 30.0, 0.0]
texture = "shells"
[[variant]]
name = "point"
mode = "point"
[[variant]]
name = "point-edges-3"
mode = "point"
edges = 3
[[variant]]
name = "clamp"
mode = "clamp"
compensation = "mean"
[[variant]]
name = "clamp-pixel-edges-2"
mode = "clamp"
kernel = "pixel"
edges = 2
[[variant]]
name = "gauss-surface-box-3"
mode = "gauss"
depth = 0.05
[[variant]]
name = "gauss-surface-bartlett-2"
mode = "gauss"
weight = "bartlett"
order = 2
depth = 0.05
[[variant]]
name = "gauss-surface-bartlett-2-split"
mode = "gauss"
weight = "bartlett"
order = 2
split_kink = true
[[variant]]
name = "gauss-surface-gaussian-2-flat"
mode = "gauss"
weight = "gaussian"
order = 2
depth = 0.0
[[variant]]
name = "gauss-ray-3"
mode = "gauss"
kernel = "ray"
depth = 0.3
[[variant]]
name = "gauss-pixel-3"
mode = "gauss"
kernel = "pixel"
depth = 0.0
[[variant]]
name = "gauss-pixel-bartlett-2-split"
mode = "gauss"
kernel = "pixel"
weight = "bartlett"
order = 2
split_kink = true
depth = 0.0
[[variant]]
name = "gauss-pixel-gaussian-2-deep"
mode = "gauss"
kernel = "pixel"
weight = "gaussian"
order = 2
depth = 0.2
[[variant]]
name = "gauss-pixel-radon"
mode = "gauss"
kernel = "pixel"
rule = "radon"
depth = 0.0
[[variant]]
name = "gauss-pixel-2-edges-3"
mode = "gauss"
kernel = "pixel"
order = 2
depth = 0.0
edges = 3
[[variant]]
name = "adaptive-surface"
mode = "adaptive"
tolerance = 1e-2
budget = 3000
[[variant]]
name = "adaptive-surface-paper"
mode = "adaptive"
rule = "paper"
weight = "bartlett"
tolerance = 1e-2
budget = 3000
[[variant]]
name = "adaptive-ray-paper"
mode = "adaptive"
rule = "paper"
kernel = "ray"
depth = 0.2
tolerance = 1e-2
budget = 3000
[[variant]]
name = "adaptive-pixel"
mode = "adaptive"
kernel = "pixel"
depth = 0.0
tolerance = 1e-2
budget = 3000
[[variant]]
name = "adaptive-pixel-gaussian-deep"
mode = "adaptive"
kernel = "pixel"
weight = "gaussian"
depth = 0.2
tolerance = 1e-2
budget = 3000
[[variant]]
name = "adaptive-pixel-paper-edges-2"
mode = "adaptive"
rule = "paper"
kernel = "pixel"
weight = "bartlett"
depth = 0.0
tolerance = 1e-2
budget = 3000
edges = 2
[[variant]]
name = "supersample-3"
mode = "supersample"
samples = 3
[[variant]]
name = "supersample-4"
mode = "supersample"
samples = 4
[[variant]]
name = "octave-surface"
mode = "octave"
order = 2
tolerance = 1e-2
[[variant]]
name = "octave-ray-split"
mode = "octave"
kernel = "ray"
weight = "bartlett"
split_kink = true
depth = 0.2
order = 2
tolerance = 2e-2
[[variant]]
name = "octave-pixel-flat"
mode = "octave"
kernel = "pixel"
depth = 0.0
order = 2
tolerance = 1e-2
[[variant]]
name = "octave-pixel-gaussian-deep-edges-3"
mode = "octave"
kernel = "pixel"
weight = "gaussian"
depth = 0.2
order = 2
tolerance = 5e-2
edges = 3
)",
                            "counts.toml");
  const Renderer renderer(job);
  const Camera camera(job.camera, job.width, job.height);
  const Scene scene(bodies_of(job));
  const std::vector<Body>& bodies = scene.bodies();
  std::vector<Texture> textures;
  for (const NamedTexture& t : job.textures) textures.emplace_back(t.params);

  // Every pixel centre's ray and hit, cast as the renderer casts them.
  std::vector<Ray> rays(std::size_t(job.width) * job.height);
  std::vector<Hit> hits(rays.size());
  for (int y = 0; y < job.height; ++y)
    for (int base = 0; base < job.width; base += 8) {
      RayPacket packet;
      HitPacket answer;
      camera.centre_packet(base, y, packet);
      scene.intersect8(packet, answer);
      for (int k = 0; k < 8 && base + k < job.width; ++k) {
        rays[std::size_t(y * job.width + base + k)] = packet.ray(k);
        hits[std::size_t(y * job.width + base + k)] = answer.hit(k);
      }
    }
  // The textured hits of a pixel's n x n jittered samples from sequence `stream`.
  const auto textured_samples = [&](int x, int y, int n, std::uint64_t stream) {
    const int count = n * n;
    long textured = 0;
    for (int first = 0; first < count; first += 8) {
      RayPacket packet;
      HitPacket answer;
      for (int lane = 0; lane < 8; ++lane) {
        const int k = std::min(first + lane, count - 1);
        const std::uint64_t i = stream + std::uint64_t(k);
        const double jx = supersample_jitter(std::uint64_t(x), std::uint64_t(y), 2 * i);
        const double jy = supersample_jitter(std::uint64_t(x), std::uint64_t(y), 2 * i + 1);
        packet.set(lane, camera.ray(x + (k % n + jx) / n, y + (k / n + jy) / n));
        packet.active[lane] = first + lane < count;
      }
      scene.intersect8(packet, answer);
      for (int lane = 0; lane < 8 && first + lane < count; ++lane)
        textured += answer.valid[lane] && bodies[std::size_t(answer.body[lane])].texture >= 0;
    }
    return textured;
  };
  // The slice means of the plane, as the renderer gives its octave plans.
  const std::vector<double> plane_means = textures[0].slice_octave_means({0.0, 1.0, 0.0});

  std::map<Mode, int> modes;
  std::map<KernelKind, int> kernels;
  std::map<Weight, int> weights;
  int paper = 0, resolving = 0, radon = 0, split = 0, with_edges = 0;
  for (const VariantParams& v : job.variants) {
    const TileBuffer f = renderer.render(v, Rect{0, 0, job.width, job.height});
    ++modes[v.mode];
    ++kernels[v.kernel];
    ++weights[v.weight];
    paper += v.mode == Mode::adaptive && v.adaptive.rule == AdaptiveRule::paper;
    resolving += v.mode == Mode::adaptive && v.adaptive.rule == AdaptiveRule::genz_malik;
    radon += v.mode == Mode::gauss && v.gauss.cubature == GaussCubature::radon;
    split += v.gauss.split_kink;
    with_edges += v.edges > 0;
    const long side = v.gauss.order * (v.gauss.split_kink ? 2 : 1);
    long misses = 0, edge_pixels = 0, partial = 0, flat = 0, deep = 0, constant = 0;
    for (int y = 0; y < job.height; ++y)
      for (int x = 0; x < job.width; ++x) {
        const std::size_t i = std::size_t(y * job.width + x);
        const Ray& ray = rays[i];
        const Hit& hit = hits[i];
        long want = 0;
        bool edge = false;
        if (v.mode == Mode::supersample) {
          want = textured_samples(x, y, v.samples, 0);
          partial += want > 0 && want < v.samples * v.samples;
        } else if (hit.valid) {
          const Body& body = bodies[std::size_t(hit.body)];
          Vec3 dx, dy;
          camera.image_derivatives(ray.direction, dx, dy);
          edge = v.edges > 0 && pixel_leaves_surface(body, hit, ray, dx, dy);
          ASSERT_GE(body.texture, 0);
          const Texture& texture = textures[std::size_t(body.texture)];
          Footprint fp;
          fp.hit = hit.point;
          fp.normal = hit.normal;
          fp.eye = ray.origin;
          fp.ray_direction = ray.direction;
          fp.camera_right = camera.right();
          fp.camera_up = camera.up();
          fp.distance = hit.t;
          fp.cone = camera.cone();
          fp.entry = hit.t;
          fp.exit = hit.exit;
          const Box box = v.kernel == KernelKind::pixel
                              ? pixel_box(fp, dx, dy, v.weight, v.depth, v.spread)
                          : v.kernel == KernelKind::ray ? ray_box(fp, v.depth, v.spread)
                                                        : surface_box(fp, v.depth, v.spread);
          // A pixel kernel is flat where it has no depth or the ray leaves the body at once.
          const bool flat_pixel =
              v.kernel == KernelKind::pixel && !(v.depth > 0.0 && hit.exit > hit.t);
          if (edge) {
            want = textured_samples(x, y, v.edges, std::uint64_t{1} << 40);
            ++edge_pixels;
          } else if (v.mode == Mode::point || v.mode == Mode::clamp) {
            want = 1;
          } else if (v.mode == Mode::gauss) {
            want = v.gauss.cubature == GaussCubature::radon ? 7
                   : flat_pixel                             ? side * side
                                                            : side * side * side;
            flat += flat_pixel;
            deep += v.kernel == KernelKind::pixel && !flat_pixel;
          } else if (v.mode == Mode::octave && !texture.octave_filters()) {
            want = side * side * side;  // shells: Gauss over the kernel
          } else if (v.mode == Mode::octave) {
            const std::array<double, 3> extent{2.0 * box.half_u, 2.0 * box.half_v,
                                               2.0 * box.half_w};
            const OctavePlan plan = texture.octave_plan(
                {extent, equivalent_box_factor(pixel_filter_second_moment(v.weight)),
                 v.adaptive.tolerance,
                 body.shape == Shape::plane ? std::span<const double>(plane_means)
                                            : std::span<const double>(),
                 v.gauss.order});
            bool capped = false;
            want = plan.constant ? 1
                                 : composite_nodes(
                                       v.gauss, octave_panels(extent, plan.resolve_frequency,
                                                              v.gauss, v.adaptive.budget, capped));
            constant += plan.constant;
          } else {
            ASSERT_EQ(v.mode, Mode::adaptive);
            // The box in the body's object space, as the renderer's integrand reads it.
            const Vec3 origin = body.to_object(box.center);
            const Vec3 a = body.rotation.apply_inverse(box.u) * box.half_u;
            const Vec3 b = body.rotation.apply_inverse(box.v) * box.half_v;
            const Vec3 c = body.rotation.apply_inverse(box.w) * box.half_w;
            long nodes = 0;
            auto counting = [&](std::span<const Vec3> uvw, std::span<Rgb> out) {
              nodes += long(uvw.size());
              texture.eval(origin, a, b, c, uvw, out);
            };
            const Vec3 lengths{2.0 * box.half_u, 2.0 * box.half_v, 2.0 * box.half_w};
            if (v.adaptive.rule == AdaptiveRule::paper) {
              integrate_adaptive(counting, v.weight, v.adaptive, w_aspect(box));
            } else {
              const Panels panels =
                  resolving_panels(lengths, texture.finest_wavelength(v.adaptive.tolerance),
                                   v.weight, std::max(v.adaptive.budget, 1L));
              integrate_cubature(counting, v.weight, v.adaptive, lengths, panels);
            }
            want = nodes;
          }
        }
        misses += !hit.valid;
        EXPECT_EQ(long(f.evals[i]), want) << v.name << " pixel " << x << ", " << y;
        EXPECT_EQ((f.flags[i] & kEdgeSampled) != 0, edge) << v.name << " pixel " << x << ", " << y;
      }
    // The frame holds what the counts must tell apart.
    EXPECT_GT(misses, 0) << v.name;
    if (v.mode == Mode::supersample) {
      EXPECT_GT(partial, 0) << v.name;
    }
    if (v.edges > 0) {
      EXPECT_GT(edge_pixels, 0) << v.name;
    }
    if (v.mode == Mode::gauss && v.kernel == KernelKind::pixel && v.depth > 0.0) {
      EXPECT_GT(deep, 0) << v.name;
    }
    if (v.mode == Mode::gauss && v.kernel == KernelKind::pixel && v.depth == 0.0) {
      EXPECT_GT(flat, 0) << v.name;
    }
    if (v.mode == Mode::octave && v.kernel == KernelKind::pixel) {
      EXPECT_GT(constant, 0) << v.name;
    }
  }
  // Every mode, kernel, weight and rule of the job format (core/job/job.h) is here.
  EXPECT_EQ(modes.size(), 6u);
  EXPECT_EQ(kernels.size(), 3u);
  EXPECT_EQ(weights.size(), 3u);
  EXPECT_GT(paper, 0);
  EXPECT_GT(resolving, 0);
  EXPECT_GT(radon, 0);
  EXPECT_GT(split, 0);
  EXPECT_GT(with_edges, 0);
}

TEST(Render, ConstantTextureRendersTheSameColourInEveryMode) {
  Job job = parse_job(kSmallJob, "small.toml");
  // Marble with k = a = 0 is its spline at sin(0) everywhere: a constant texture. (The job file
  // rejects frequency 0; a test may build it directly.)
  for (NamedTexture& t : job.textures) {
    t.params.kind = TextureKind::marble;
    t.params.frequency = 0.0;
    t.params.amplitude = 0.0;
  }
  const Renderer renderer(job);
  const Rect all{0, 0, job.width, job.height};
  const TileBuffer reference = renderer.render(job.variants[0], all);
  for (const VariantParams& v : job.variants) {
    if (v.mode == Mode::supersample) continue;  // its edge pixels mix in the background
    const TileBuffer f = renderer.render(v, all);
    for (std::size_t i = 0; i < f.rgb.size(); ++i)
      ASSERT_NEAR(f.rgb[i], reference.rgb[i], 1e-6) << v.name << " at " << i / 3;
  }
}

// The far field of the figure-4 plane: statistics of the rows just under the horizon.
struct FarField {
  double mean = 0.0, spread = 0.0;  // mean grey and its standard deviation over the region
};

FarField far_field(const TileBuffer& f, int y0, int y1) {
  double sum = 0.0, sum2 = 0.0;
  long n = 0;
  for (int y = y0; y < y1; ++y)
    for (int x = 0; x < f.rect.width(); ++x) {
      const double g = f.rgb[3 * (std::size_t(y) * f.rect.width() + x)];
      sum += g;
      sum2 += g * g;
      ++n;
    }
  const double mean = sum / double(n);
  return {mean, std::sqrt(std::max(0.0, sum2 / double(n) - mean * mean))};
}

TEST(Render, FarFieldOfTheFigure4PlaneConvergesToTheMeanOnlyWhenFiltered) {
  Job job = load_job(std::string(SOLIDFARM_SOURCE_DIR) + "/jobs/figure5.toml");
  job.width = 96;
  job.height = 72;
  const Renderer renderer(job);
  const Rect all{0, 0, job.width, job.height};
  // Find the horizon: the first row whose pixels all hit the plane.
  const TileBuffer point = renderer.render(job.variants[0], all);
  int horizon = 0;
  while (horizon < job.height && point.evals[std::size_t(horizon) * job.width] == 0) ++horizon;
  ASSERT_LT(horizon + 6, job.height);
  const int y0 = horizon + 1, y1 = horizon + 6;  // hits 30 to 200 plane units away

  const double truth = Texture(job.textures[0].params).mean().r;
  std::map<std::string, FarField> field;
  for (const VariantParams& v : job.variants)
    field[v.name] = far_field(renderer.render(v, all), y0, y1);

  const FarField& p = field["point"];
  const FarField& clamp = field["clamp"];
  const FarField& compensated = field["clamp-compensated"];
  const FarField& gauss = field["gauss"];
  // Filtering averages the far field down to the texture's mean, with little left of the noise.
  EXPECT_NEAR(gauss.mean, truth, 0.1 * truth);
  EXPECT_LT(gauss.spread, 0.5 * p.spread);
  // Point sampling keeps the full, aliased variation of the texture there.
  EXPECT_GT(p.spread, 0.1 * truth);
  // Plain clamping drops the octaves and their energy: the far field falls below the mean.
  EXPECT_LT(clamp.mean, 0.8 * truth);
  // Compensated clamping puts the mean back.
  EXPECT_NEAR(compensated.mean, truth, 0.1 * truth);
}

// docs/render.md's pixel-to-ray mapping, object frames and shading, written out here from the docs
// alone (no Camera, no Scene): every point pixel of a rotated sphere and a plane recomputed to 1e-6.
TEST(Render, APointPixelIsRecomputedFromTheDocsAlone) {
  const Job job = parse_job(R"(
[job]
name = "docs"
width = 37
height = 23
[camera]
eye = [0.3, 1.2, 4.0]
look_at = [0.1, -0.2, 0.0]
up = [0.2, 1.0, 0.1]
view = [0.9, 0.5]
distance = 1.3
[light]
direction = [-1.0, -2.0, -0.5]
ambient = 0.3
[texture.stone]
kind = "marble"
scale = 2.5
offset = [0.3, -0.2, 0.1]
[texture.ground]
kind = "turbulence"
scale = 3.0
offset = [0.1, 0.2, 0.3]
[[object]]
shape = "sphere"
center = [0.2, 0.1, 0.3]
radius = 0.8
rotation = [20.0, 35.0, -50.0]
texture = "stone"
[[object]]
shape = "plane"
center = [0.5, -0.6, 0.2]
normal = [0.0, 1.0, 0.0]
texture = "ground"
[[variant]]
name = "point"
mode = "point"
)",
                            "docs.toml");
  const Renderer renderer(job);
  const TileBuffer f = renderer.render(job.variants[0], Rect{0, 0, job.width, job.height});
  const CameraParams& c = job.camera;
  const Vec3 forward = normalize(c.look_at - c.eye);
  const Vec3 right = normalize(cross(forward, c.up));
  const Vec3 up = cross(right, forward);
  const Vec3 to_light = -normalize(job.light.direction);
  // R = Rz Ry Rx, extrinsic about x, then y, then z; world to object is R^T (p - centre).
  const double k = std::acos(-1.0) / 180.0;
  const Vec3 a = job.objects[0].rotation * k;
  auto rx = [&](const Vec3& p) {
    return Vec3{p.x, std::cos(a.x) * p.y - std::sin(a.x) * p.z,
                std::sin(a.x) * p.y + std::cos(a.x) * p.z};
  };
  auto ry = [&](const Vec3& p) {
    return Vec3{std::cos(a.y) * p.x + std::sin(a.y) * p.z, p.y,
                -std::sin(a.y) * p.x + std::cos(a.y) * p.z};
  };
  auto rz = [&](const Vec3& p) {
    return Vec3{std::cos(a.z) * p.x - std::sin(a.z) * p.y,
                std::sin(a.z) * p.x + std::cos(a.z) * p.y, p.z};
  };
  const Vec3 columns[3] = {rz(ry(rx({1, 0, 0}))), rz(ry(rx({0, 1, 0}))), rz(ry(rx({0, 0, 1})))};
  const Texture stone(job.textures[0].params), ground(job.textures[1].params);
  int compared = 0;
  for (int j = 0; j < job.height; ++j) {
    for (int i = 0; i < job.width; ++i) {
      const double sx = ((i + 0.5) / job.width - 0.5) * c.view_x;
      const double sy = (0.5 - (j + 0.5) / job.height) * c.view_y;
      const Vec3 d = normalize(forward * c.distance + right * sx + up * sy);
      // The sphere's near root, the plane's t; the nearer positive one is seen.
      const ObjectParams& sphere = job.objects[0];
      const ObjectParams& plane = job.objects[1];
      const Vec3 oc = c.eye - sphere.center;
      const double b = dot(oc, d), disc = b * b - (dot(oc, oc) - sphere.radius * sphere.radius);
      const double t_sphere = disc > 0 ? -b - std::sqrt(disc) : INFINITY;
      const Vec3 n_plane = normalize(plane.normal);
      const double t_plane = dot(plane.center - c.eye, n_plane) / dot(d, n_plane);
      const bool sees_sphere = t_sphere > 0 && (t_plane <= 0 || t_sphere < t_plane);
      const bool sees_plane = !sees_sphere && t_plane > 0;
      const std::size_t index = std::size_t(j) * job.width + i;
      if (!sees_sphere && !sees_plane) continue;
      // Pixels too close to the silhouette to call which body Embree's float test found.
      if (disc > 0 && std::abs(std::sqrt(disc)) < 1e-3) continue;
      const Vec3 p = c.eye + d * (sees_sphere ? t_sphere : t_plane);
      Rgb colour;
      Vec3 n;
      if (sees_sphere) {
        const Vec3 q = p - sphere.center;
        colour = stone.eval(Vec3{dot(columns[0], q), dot(columns[1], q), dot(columns[2], q)});
        n = normalize(q);
      } else {
        colour = ground.eval(p - plane.center);  // a plane's frame: a translation only
        n = dot(d, n_plane) < 0 ? n_plane : -n_plane;
      }
      const double shading =
          job.light.ambient + (1.0 - job.light.ambient) * std::max(0.0, dot(n, to_light));
      EXPECT_NEAR(f.rgb[3 * index], colour.r * shading, 1e-6) << i << "," << j;
      EXPECT_NEAR(f.rgb[3 * index + 1], colour.g * shading, 1e-6) << i << "," << j;
      EXPECT_NEAR(f.rgb[3 * index + 2], colour.b * shading, 1e-6) << i << "," << j;
      ++compared;
    }
  }
  EXPECT_GT(compared, job.width * job.height / 2);
}

// The pixel kernel is the pixel's own footprint: on a plane, Gauss-n over it must converge with n
// to what a supersample of the same pixels converges to (a smooth texture, ambient 1 so the image
// is in the texture's units). Two 20 x 15 windows of a 320 x 240 frame, every pixel on the plane,
// none near a horizon (there is none in view):
// - near the eye (rows 150-164), Gauss-8 within 1e-4 of a 32 x 32 supersample (measured 4.1e-5,
//   the supersample's own jitter noise: Gauss-2 is 4.5e-5 off it, and 9e-6 off Gauss-8);
// - far from it (rows 20-34), where a pixel covers more of the texture and Gauss-2 errs
//   visibly: against a 64 x 64 supersample (a 32 x 32 one is itself 1e-4 off there), Gauss-2
//   5.6e-4, Gauss-3 1.4e-4, Gauss-8 3.5e-5, the error falling with n.
// K_surf's box is a wider filter than the pixel: Gauss-8 over it cannot meet the supersample in
// either window (the test can tell a footprint that is not the pixel's).
TEST(Render, PixelKernelGaussMatchesTheSupersampleOnAPlane) {
  const Job job = parse_job(R"(
[job]
name = "pixel"
width = 320
height = 240
[camera]
eye = [0.3, 2.0, 3.0]
look_at = [0.0, 0.0, 0.0]
view = [0.8, 0.6]
[light]
ambient = 1.0
[texture.smooth]
kind = "noise"
scale = 8.0
[[object]]
shape = "plane"
center = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
texture = "smooth"
[[variant]]
name = "pixel-gauss-8"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 8
[[variant]]
name = "pixel-gauss-2"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 2
[[variant]]
name = "surface-gauss-8"
mode = "gauss"
kernel = "surface"
depth = 0.0
order = 8
[[variant]]
name = "supersample-32"
mode = "supersample"
samples = 32
[[variant]]
name = "pixel-gauss-3"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 3
[[variant]]
name = "supersample-64"
mode = "supersample"
samples = 64
)",
                            "pixel.toml");
  const Renderer renderer(job);
  const auto largest_difference = [&](const VariantParams& v, const TileBuffer& reference) {
    const TileBuffer f = renderer.render(v, reference.rect);
    const std::uint32_t samples = reference.evals[0];
    double most = 0.0;
    for (std::size_t i = 0; i < f.evals.size(); ++i) {
      EXPECT_EQ(reference.evals[i], samples) << "pixel " << i << " is not the plane's";
      for (std::size_t c = 3 * i; c < 3 * i + 3; ++c)
        most = std::max(most, std::abs(double(f.rgb[c]) - double(reference.rgb[c])));
    }
    return most;
  };
  const VariantParams &gauss8 = job.variants[0], &gauss2 = job.variants[1],
                      &surface = job.variants[2], &gauss3 = job.variants[4];

  const TileBuffer near = renderer.render(job.variants[3], Rect{150, 150, 170, 165});
  ASSERT_EQ(near.evals[0], 1024u);
  const double near8 = largest_difference(gauss8, near), near2 = largest_difference(gauss2, near);
  const double near_surface = largest_difference(surface, near);
  std::printf("near: pixel Gauss-8 %.3g, Gauss-2 %.3g, K_surf Gauss-8 %.3g against 32 x 32\n",
              near8, near2, near_surface);
  EXPECT_LT(near8, 1e-4);
  EXPECT_LT(near2, 1e-4);
  EXPECT_GT(near_surface, 10 * near8);

  const TileBuffer far = renderer.render(job.variants[5], Rect{150, 20, 170, 35});
  ASSERT_EQ(far.evals[0], 4096u);
  const double far8 = largest_difference(gauss8, far), far3 = largest_difference(gauss3, far),
               far2 = largest_difference(gauss2, far);
  const double far_surface = largest_difference(surface, far);
  std::printf(
      "far: pixel Gauss-8 %.3g, Gauss-3 %.3g, Gauss-2 %.3g, K_surf Gauss-8 %.3g against "
      "64 x 64\n",
      far8, far3, far2, far_surface);
  EXPECT_LT(far8, 1e-4);
  // Convergence with n: each order's error a fraction of the one before.
  EXPECT_GT(far2, 2 * far3);
  EXPECT_GT(far3, 2 * far8);
  EXPECT_GT(far_surface, 10 * far8);
}

TEST(Render, NoNanOrInfinityInAnyFigureJob) {
  int jobs = 0;
  for (const auto& entry :
       std::filesystem::directory_iterator(std::string(SOLIDFARM_SOURCE_DIR) + "/jobs")) {
    if (entry.path().extension() != ".toml") continue;
    Job job = load_job(entry.path().string());
    job.width = 32;
    job.height = 24;
    if (job.reference) job.variants.push_back(*job.reference);
    const Renderer renderer(job);
    for (VariantParams v : job.variants) {
      v.samples = std::min(v.samples, 2);
      const TileBuffer f = renderer.render(v, Rect{0, 0, job.width, job.height});
      for (float c : f.rgb) ASSERT_TRUE(std::isfinite(c)) << entry.path() << " " << v.name;
    }
    ++jobs;
  }
  EXPECT_GE(jobs, 5);
}

}  // namespace
}  // namespace solidfarm
