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
#include "core/render/render.h"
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
// gathered ones, a pixel kernel with depth flat only on the plane (two rules in one frame), K_surf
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

// The pixel kernel is the pixel's own footprint: on a plane, Gauss-8 over it must find what a
// 32 x 32 supersample of the same pixels finds (a smooth texture, ambient 1 so the image is in the
// texture's units). A 20 x 15 window of a 320 x 240 frame, every pixel on the plane, none near its
// horizon.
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
)",
                            "pixel.toml");
  const Renderer renderer(job);
  const Rect all{150, 150, 170, 165};
  const TileBuffer reference = renderer.render(job.variants[3], all);
  auto largest_difference = [&](const VariantParams& v) {
    const TileBuffer f = renderer.render(v, all);
    double most = 0.0;
    for (std::size_t i = 0; i < f.evals.size(); ++i) {
      EXPECT_EQ(reference.evals[i], 1024u) << "pixel " << i << " is not the plane's";
      for (std::size_t c = 3 * i; c < 3 * i + 3; ++c)
        most = std::max(most, std::abs(double(f.rgb[c]) - double(reference.rgb[c])));
    }
    return most;
  };
  const double gauss8 = largest_difference(job.variants[0]);
  const double gauss2 = largest_difference(job.variants[1]);
  const double surface = largest_difference(job.variants[2]);
  std::printf("pixel Gauss-8 %.3g, pixel Gauss-2 %.3g, K_surf Gauss-8 %.3g against 32 x 32\n",
              gauss8, gauss2, surface);
  EXPECT_LT(gauss8, 1e-4);
  // K_surf's box is a wider filter than the pixel: it cannot meet the supersample (the test can
  // tell a footprint that is not the pixel's).
  EXPECT_GT(surface, 10 * gauss8);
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
