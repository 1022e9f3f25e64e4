// Edges (docs/kernels.md, "Edges"): a one-ray variant with `edges` supersamples the pixels whose
// square leaves the surface their centre hit. Which pixels those are is recomputed here by rays
// through a grid over each pixel's square, cast by Embree, independently of the closed form the
// renderer uses; what the edge pixels are worth is measured against a 32 x 32 supersample.
#include <gtest/gtest.h>

#include <tbb/task_arena.h>

#include <cmath>
#include <cstring>
#include <string>

#include "core/job/job.h"
#include "core/render/camera.h"
#include "core/render/render.h"
#include "core/render/scene.h"
#include "core/render/tile_check.h"

namespace solidfarm {
namespace {

// One body in view, lit from aside so that each face of the box has its own shade, textured flat
// (noise at scale 1e-6 is 0.5 to within 1e-9) so that only the geometry moves a pixel.
std::string one_body_job(const std::string& object) {
  return R"(
[job]
name = "edges"
width = 61
height = 45
tile = 16

[camera]
eye = [2.6, 1.9, 3.4]
look_at = [0.0, 0.0, 0.0]
view = [1.6, 1.2]

[light]
direction = [-0.3, -1.0, -0.55]
ambient = 0.2

[texture.flat]
kind = "noise"
scale = 1e-6

[texture.stone]
kind = "marble"
scale = 2.0

)" + object + R"(

[[variant]]
name = "point-edges"
mode = "point"
edges = 8

[[variant]]
name = "point"
mode = "point"

[[variant]]
name = "pixel-gauss-2-edges"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 2
edges = 4

[[variant]]
name = "pixel-gauss-2"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 2

[[variant]]
name = "gm-edges"
mode = "adaptive"
kernel = "pixel"
depth = 0.0
tolerance = 1e-1
edges = 4

[[variant]]
name = "supersample-32"
mode = "supersample"
samples = 32
)";
}

const char* kBox = R"([[object]]
shape = "box"
center = [0.0, 0.0, 0.0]
size = [2.4, 1.5, 1.8]
rotation = [10.0, 25.0, 5.0]
texture = "flat")";

const char* kSphere = R"([[object]]
shape = "sphere"
center = [0.1, 0.0, 0.0]
radius = 1.1
texture = "flat")";

// Seen from above at a slant, so that the horizon crosses the frame.
const char* kPlane = R"([[object]]
shape = "plane"
center = [0.0, -0.8, 0.0]
normal = [0.05, 1.0, 0.02]
texture = "flat")";

// The camera inside a box: its inner faces meet at edges too.
const char* kRoom = R"([[object]]
shape = "box"
center = [0.5, 0.8, 0.4]
size = [9.0, 6.0, 10.0]
rotation = [5.0, 20.0, 0.0]
texture = "flat")";

const VariantParams& variant(const Job& job, const std::string& name) {
  for (const VariantParams& v : job.variants)
    if (v.name == name) return v;
  throw std::runtime_error("no variant " + name);
}

TileBuffer render_frame(const Renderer& renderer, const std::string& name) {
  const Job& job = renderer.job();
  return renderer.render(variant(job, name), Rect{0, 0, job.width, job.height});
}

// Whether rays through a (g + 1) x (g + 1) grid over pixel (x, y)'s closed square, corners
// included, all meet the body and face that its centre ray meets: Embree's answer, one ray at a
// time. A face is told by its normal.
bool grid_stays_on_surface(const Scene& scene, const Camera& camera, int x, int y, int g) {
  const Hit centre = scene.intersect(camera.ray(x + 0.5, y + 0.5));
  if (!centre.valid) return true;  // a background pixel has no surface to leave
  for (int j = 0; j <= g; ++j)
    for (int i = 0; i <= g; ++i) {
      const Hit h = scene.intersect(camera.ray(x + double(i) / g, y + double(j) / g));
      if (!h.valid || h.body != centre.body) return false;
      if (scene.bodies()[std::size_t(h.body)].shape == Shape::box &&
          dot(h.normal, centre.normal) < 1.0 - 1e-9)
        return false;
    }
  return true;
}

class EdgesOn : public testing::TestWithParam<const char*> {};

TEST_P(EdgesOn, FlaggedPixelsAreThoseWhoseSquareRaysLeaveTheSurface) {
  const Job job = parse_job(one_body_job(GetParam()), "edges.toml");
  const Renderer renderer(job);
  const Scene scene(bodies_of(job));
  const Camera camera(job.camera, job.width, job.height);
  const TileBuffer f = render_frame(renderer, "point-edges");
  int flagged = 0, on_surface = 0, wrong = 0;
  for (int y = 0; y < job.height; ++y)
    for (int x = 0; x < job.width; ++x) {
      const std::size_t i = std::size_t(y) * std::size_t(job.width) + std::size_t(x);
      const bool edge = (f.flags[i] & kEdgeSampled) != 0;
      const bool stays = grid_stays_on_surface(scene, camera, x, y, 16);
      flagged += edge;
      on_surface += !edge && f.evals[i] > 0;
      if (edge == stays) {
        ++wrong;
        ADD_FAILURE() << "pixel (" << x << ", " << y << ") is " << (edge ? "" : "not ")
                      << "flagged, but its grid's rays " << (stays ? "stay on" : "leave")
                      << " the surface";
      }
    }
  EXPECT_EQ(wrong, 0);
  RecordProperty("flagged", flagged);
  RecordProperty("on_surface", on_surface);
  // Both kinds are there, so the comparison could fail either way.
  EXPECT_GT(flagged, 20);
  EXPECT_GT(on_surface, 200);
}

TEST_P(EdgesOn, EdgePixelsComeCloseToTheSupersampleAndTheRestAreUntouched) {
  const Job job = parse_job(one_body_job(GetParam()), "edges.toml");
  const Renderer renderer(job);
  const TileBuffer truth = render_frame(renderer, "supersample-32");
  const TileBuffer point = render_frame(renderer, "point");
  const TileBuffer point_edges = render_frame(renderer, "point-edges");
  const TileBuffer gauss = render_frame(renderer, "pixel-gauss-2");
  const TileBuffer gauss_edges = render_frame(renderer, "pixel-gauss-2-edges");
  double point_error = 0.0, edges_error = 0.0;
  int edge_pixels = 0;
  for (std::size_t i = 0; i < point.evals.size(); ++i) {
    if (!(point_edges.flags[i] & kEdgeSampled)) {
      // Not an edge pixel: the same bits as without `edges`.
      EXPECT_EQ(std::memcmp(&point.rgb[3 * i], &point_edges.rgb[3 * i], 3 * sizeof(float)), 0);
      EXPECT_EQ(point.evals[i], point_edges.evals[i]);
      EXPECT_EQ(point.flags[i], point_edges.flags[i]);
      if (!(gauss_edges.flags[i] & kEdgeSampled)) {
        EXPECT_EQ(std::memcmp(&gauss.rgb[3 * i], &gauss_edges.rgb[3 * i], 3 * sizeof(float)), 0);
        EXPECT_EQ(gauss.evals[i], gauss_edges.evals[i]);
      }
      continue;
    }
    // The same test decides for both variants: it is of the pixel, not of the filter.
    EXPECT_TRUE(gauss_edges.flags[i] & kEdgeSampled) << i;
    EXPECT_LE(point_edges.evals[i], 64u);
    EXPECT_LE(gauss_edges.evals[i], 16u);
    ++edge_pixels;
    for (int c = 0; c < 3; ++c) {
      const double t = truth.rgb[3 * i + std::size_t(c)];
      point_error += std::pow(point.rgb[3 * i + std::size_t(c)] - t, 2);
      edges_error += std::pow(point_edges.rgb[3 * i + std::size_t(c)] - t, 2);
    }
  }
  ASSERT_GT(edge_pixels, 20);
  const double point_rmse = std::sqrt(point_error / (3.0 * edge_pixels));
  const double edges_rmse = std::sqrt(edges_error / (3.0 * edge_pixels));
  // 64 stratified samples against one: an edge's error falls by far more than 4x.
  EXPECT_LT(edges_rmse, 0.25 * point_rmse) << "point " << point_rmse << ", edges " << edges_rmse;
  // And the master's check takes every tile of them.
  for (const char* name : {"point-edges", "pixel-gauss-2-edges"})
    EXPECT_EQ(check_tile(job, variant(job, name), render_frame(renderer, name)), "") << name;
}

const char* const kBodyNames[] = {"Box", "Sphere", "Plane", "InsideABox"};

INSTANTIATE_TEST_SUITE_P(Bodies, EdgesOn, testing::Values(kBox, kSphere, kPlane, kRoom),
                         [](const auto& param_info) {
                           return std::string(kBodyNames[param_info.index]);
                         });

// Figure 4's camera puts the horizon exactly on the top edge of row 95 (of 240): the top corners
// of that row's pixels are a tie, a ray parallel to the plane to within rounding (1e-17), and the
// pixels' squares do not leave the plane. None may be sent to supersampling for it.
TEST(Edges, AHorizonAlongAPixelBoundaryIsNoEdge) {
  std::string text = one_body_job(R"([[object]]
shape = "plane"
center = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
texture = "flat")");
  text.replace(text.find("width = 61"), 10, "width = 320");
  text.replace(text.find("height = 45"), 11, "height = 240");
  text.replace(text.find("eye = [2.6, 1.9, 3.4]"), 21, "eye = [0.0, 1.0, 0.0]");
  text.replace(text.find("look_at = [0.0, 0.0, 0.0]"), 25, "look_at = [0.0, 0.75, 4.0]");
  text.replace(text.find("view = [1.6, 1.2]"), 17, "view = [0.8, 0.6]");
  const Job job = parse_job(text, "horizon.toml");
  const Renderer renderer(job);
  const TileBuffer f = render_frame(renderer, "point-edges");
  int flagged = 0, first_row = job.height;
  for (int y = 0; y < job.height; ++y)
    for (int x = 0; x < job.width; ++x) {
      const std::size_t i = std::size_t(y) * std::size_t(job.width) + std::size_t(x);
      flagged += (f.flags[i] & kEdgeSampled) != 0;
      if (f.evals[i] > 0) first_row = std::min(first_row, y);
    }
  EXPECT_EQ(first_row, 95);  // the tie is where the test says it is
  EXPECT_EQ(flagged, 0);
}

TEST(Edges, TilesAreBitIdenticalHoweverSplitOrThreaded) {
  // All three bodies at once, marble on the box, so that edge pixels sit next to filtered ones.
  std::string scene = std::string(kBox) + "\n\n" + kSphere + "\n\n" + kPlane;
  scene.replace(scene.find("texture = \"flat\""), 16, "texture = \"stone\"");
  scene.replace(scene.find("center = [0.1, 0.0, 0.0]"), 24, "center = [-1.4, 0.3, -1.5]");
  const Job job = parse_job(one_body_job(scene), "edges.toml");
  const Renderer renderer(job);
  for (const char* name : {"point-edges", "pixel-gauss-2-edges"}) {
    const VariantParams& v = variant(job, name);
    const TileBuffer whole = render_frame(renderer, name);
    TileBuffer pieces(Rect{0, 0, job.width, job.height});
    tbb::task_arena one(1);
    one.execute([&] {
      for (int y = 0; y < job.height; y += 7)
        for (int x = 0; x < job.width; x += 5)
          pieces.blit(renderer.render(
              v, Rect{x, y, std::min(x + 5, job.width), std::min(y + 7, job.height)}));
    });
    EXPECT_TRUE(same_bits(whole, pieces)) << name;
    int edges = 0;
    for (std::uint8_t flag : whole.flags) edges += (flag & kEdgeSampled) != 0;
    EXPECT_GT(edges, 20) << name;
  }
}

TEST(Edges, ACheckedTileMayNotClaimWhatItsVariantCannotDo) {
  const Job job = parse_job(one_body_job(kBox), "edges.toml");
  const Renderer renderer(job);
  TileBuffer f = render_frame(renderer, "point-edges");
  std::size_t edge = 0;
  while (edge < f.flags.size() && !(f.flags[edge] & kEdgeSampled)) ++edge;
  ASSERT_LT(edge, f.flags.size());
  // The variant without edges cannot have made it.
  EXPECT_NE(check_tile(job, variant(job, "point"), f).find("it has no edges"), std::string::npos);
  // More samples than 8 x 8.
  TileBuffer more = f;
  more.evals[edge] = 65;
  EXPECT_NE(check_tile(job, variant(job, "point-edges"), more).find("spends 0 to 64"),
            std::string::npos);
  // An edge pixel with a flag of the filter it replaced.
  TileBuffer mixed = f;
  mixed.flags[edge] |= kBounded;
  EXPECT_NE(check_tile(job, variant(job, "point-edges"), mixed).find("only its own"),
            std::string::npos);
  // The resolving rule's weights are not all positive, so its pixels may leave [0, brightest];
  // an edge pixel is a mean of shaded samples and may not.
  TileBuffer one(Rect{0, 0, 1, 1});
  one.rgb = {-0.05f, 0.2f, 0.2f};
  one.evals = {16};
  one.flags = {kEdgeSampled};
  EXPECT_NE(check_tile(job, variant(job, "gm-edges"), one).find("is an edge pixel with the"),
            std::string::npos);
  one.rgb[0] = 0.05f;
  EXPECT_EQ(check_tile(job, variant(job, "gm-edges"), one), "");
  one.flags = {0};  // the same value as the rule's own pixel: its range is wider
  one.rgb[0] = -0.05f;
  one.evals = {33};
  EXPECT_EQ(check_tile(job, variant(job, "gm-edges"), one), "");
}

}  // namespace
}  // namespace solidfarm
