// check_tile (core/render/tile_check.h): the master's check of a worker's result. It must accept
// every tile the renderer really makes (every job in jobs/, every variant, rendered here) and
// refuse each kind of impossible pixel.
#include "core/render/tile_check.h"

#include <gtest/gtest.h>

#include <functional>

#include <cmath>
#include <limits>
#include <string>

#include "core/job/job.h"
#include "core/quadrature/cubature.h"
#include "core/render/render.h"

namespace solidfarm {
namespace {

// Every job file the project ships, rendered small: each variant's tile passes the check.
TEST(TileCheck, AcceptsEveryTileTheRendererMakes) {
  for (const char* name : {"figure4", "figure5", "figure6", "figure7", "figure8", "stability",
                           "tradeoff", "scaling"}) {
    Job job = load_job(std::string(SOLIDFARM_SOURCE_DIR) + "/jobs/" + name + ".toml");
    const Renderer renderer(job);
    // A band across the frame's middle, rows to the horizon included where the camera sees one.
    const Rect rect{0, job.height / 3, job.width, job.height / 3 + 3};
    std::vector<const VariantParams*> variants;
    for (const VariantParams& v : job.variants) variants.push_back(&v);
    if (job.reference) variants.push_back(&*job.reference);
    for (const VariantParams* v : variants) {
      const TileBuffer tile = renderer.render(*v, rect);
      EXPECT_EQ(check_tile(job, *v, tile), "") << name << " variant " << v->name;
    }
  }
}

struct Tiny {
  Job job = parse_job(R"([job]
name = "t"
width = 8
height = 8
tile = 8
[camera]
eye = [0.0, 0.5, 4.0]
look_at = [0.0, 0.0, 0.0]
[texture.stone]
kind = "marble"
[[object]]
shape = "sphere"
texture = "stone"
[[variant]]
name = "gauss"
mode = "gauss"
[[variant]]
name = "point"
mode = "point"
[[variant]]
name = "adaptive"
mode = "adaptive"
kernel = "ray"
rule = "paper"
[[variant]]
name = "resolving"
mode = "adaptive"
budget = 2000
[[variant]]
name = "pixel-gauss"   # a flat pixel kernel: n^2 nodes
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 2
[[variant]]
name = "pixel-gauss-solid"   # the pixel kernel with a slab: n^3
mode = "gauss"
kernel = "pixel"
depth = 0.05
order = 2
[[variant]]
name = "radon"
mode = "gauss"
kernel = "pixel"
depth = 0.0
rule = "radon"
)",
                      "tiny");
  Renderer renderer{job};
  TileBuffer render(std::size_t v) const { return renderer.render(job.variants[v], {0, 0, 8, 8}); }
};

TEST(TileCheck, RefusesEachKindOfImpossiblePixel) {
  const Tiny t;
  const VariantParams& gauss = t.job.variants[0];
  const TileBuffer good = t.render(0);
  ASSERT_EQ(check_tile(t.job, gauss, good), "");
  const std::size_t centre = 4 * 8 + 4;  // on the sphere
  ASSERT_EQ(good.evals[centre], 27u);
  const auto refused = [&](auto&& spoil) {
    TileBuffer bad = good;
    spoil(bad);
    return !check_tile(t.job, gauss, bad).empty();
  };
  EXPECT_TRUE(refused([](TileBuffer& b) { b.rgb[0] = std::numeric_limits<float>::quiet_NaN(); }));
  EXPECT_TRUE(refused([](TileBuffer& b) { b.rgb[5] = std::numeric_limits<float>::infinity(); }));
  EXPECT_TRUE(refused([](TileBuffer& b) { b.rgb[7] = -1e-3f; }));
  EXPECT_TRUE(refused([](TileBuffer& b) { b.rgb[9] = static_cast<float>(kMaxChannelValue) * 1.01f; }));
  EXPECT_TRUE(refused([&](TileBuffer& b) { b.evals[centre] = 26; }));
  EXPECT_TRUE(refused([&](TileBuffer& b) { b.evals[centre] = 28; }));
  EXPECT_TRUE(refused([&](TileBuffer& b) { b.flags[centre] = kUnresolved; }));  // not adaptive
  EXPECT_TRUE(refused([&](TileBuffer& b) { b.flags[centre] = 0x80; }));
  EXPECT_TRUE(refused([&](TileBuffer& b) { b.evals.pop_back(); }));
  // Point sampling spends one evaluation and sets no flag.
  const VariantParams& point = t.job.variants[1];
  TileBuffer p = t.render(1);
  ASSERT_EQ(check_tile(t.job, point, p), "");
  p.flags[centre] = kBounded;
  EXPECT_NE(check_tile(t.job, point, p), "");
  // K_ray boxes are never bounded; an adaptive pixel may be unresolved, and spends at most its
  // budget.
  const VariantParams& adaptive = t.job.variants[2];
  TileBuffer a = t.render(2);
  ASSERT_EQ(check_tile(t.job, adaptive, a), "");
  a.flags[centre] = kUnresolved;
  EXPECT_EQ(check_tile(t.job, adaptive, a), "");
  a.flags[centre] = kBounded;
  EXPECT_NE(check_tile(t.job, adaptive, a), "");
  a.flags[centre] = 0;
  a.evals[centre] = static_cast<std::uint32_t>(adaptive.adaptive.budget) + 1;
  EXPECT_NE(check_tile(t.job, adaptive, a), "");
  a.evals[centre] = 74;  // less than the paper's first pass
  EXPECT_NE(check_tile(t.job, adaptive, a), "");
  // The resolving rule spends whole Genz-Malik cells, at least one, and may flag coarse nodes.
  const VariantParams& resolving = t.job.variants[3];
  TileBuffer g = t.render(3);
  ASSERT_EQ(check_tile(t.job, resolving, g), "");
  g.flags[centre] = kCoarseNodes | kUnresolved | kBounded;
  EXPECT_EQ(check_tile(t.job, resolving, g), "");
  // Its centre weight is negative, so a value a little below 0 is its own (and not the paper's).
  g.rgb[3 * centre] = -0.25f;
  EXPECT_EQ(check_tile(t.job, resolving, g), "");
  TileBuffer paper = t.render(2);
  paper.rgb[3 * centre] = -0.25f;
  EXPECT_NE(check_tile(t.job, adaptive, paper), "");
  g.rgb[3 * centre] = -9.0f;
  EXPECT_NE(check_tile(t.job, resolving, g), "");
  g.rgb[3 * centre] = 0.5f;
  g.evals[centre] = 32;
  EXPECT_NE(check_tile(t.job, resolving, g), "");
  g.evals[centre] = 2001;
  EXPECT_NE(check_tile(t.job, resolving, g), "");
}

// The check takes a whole tile at once where it can (a pass without a branch a pixel) and goes
// pixel by pixel only to name what it refuses: spoiling any one pixel of any variant's tile, in
// any of these ways, is refused, and the message names that pixel.
TEST(TileCheck, EveryPixelOfATileIsChecked) {
  const Tiny t;
  for (std::size_t v = 0; v < t.job.variants.size(); ++v) {
    const VariantParams& variant = t.job.variants[v];
    SCOPED_TRACE(variant.name);
    const TileBuffer good = t.render(v);
    ASSERT_EQ(check_tile(t.job, variant, good), "");
    constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
    constexpr float kInfinity = std::numeric_limits<float>::infinity();
    const std::vector<std::function<void(TileBuffer&, std::size_t)>> spoils = {
        [](TileBuffer& b, std::size_t i) { b.rgb[3 * i + 1] = kNaN; },
        [](TileBuffer& b, std::size_t i) { b.rgb[3 * i + 2] = kInfinity; },
        [](TileBuffer& b, std::size_t i) { b.rgb[3 * i] = -kInfinity; },
        [](TileBuffer& b, std::size_t i) { b.rgb[3 * i] = 1e6f; },
        [](TileBuffer& b, std::size_t i) { b.evals[i] = UINT32_MAX; },
        [](TileBuffer& b, std::size_t i) { b.flags[i] = 0x80; },
    };
    for (std::size_t i = 0; i < good.evals.size(); ++i) {
      const std::string pixel =
          "pixel (" + std::to_string(i % 8) + ", " + std::to_string(i / 8) + ")";
      for (std::size_t k = 0; k < spoils.size(); ++k) {
        TileBuffer bad = good;
        spoils[k](bad, i);
        const std::string why = check_tile(t.job, variant, bad);
        EXPECT_EQ(why.rfind(pixel, 0), 0u) << "spoil " << k << " at " << pixel << ": " << why;
      }
      // A textured pixel's count one more than it spent is not one its rule spends (Gauss: no
      // other node count; the others: past their bound for point, within it for the rest).
      if (good.evals[i] > 0 && (variant.mode == Mode::gauss || variant.mode == Mode::point)) {
        TileBuffer bad = good;
        ++bad.evals[i];
        EXPECT_EQ(check_tile(t.job, variant, bad).rfind(pixel, 0), 0u) << pixel;
      }
    }
  }
}

// The whole-tile pass rounds the channel bounds to floats; a value one float past a bound is
// refused and one at it accepted, as the pixel loop (which compares in double) decides. The
// bounds recomputed here: [0, C] with C = kMaxChannelValue (the background is darker), and for
// the resolving rule C times its Genz-Malik weights' absolute sum either way, not a float.
TEST(TileCheck, AChannelBoundIsHeldToTheLastFloat) {
  const Tiny t;
  double spread = 0.0;
  for (const double w : detail::genz_malik().seventh) spread += std::abs(w);
  ASSERT_GT(spread, 1.0);
  struct Case {
    std::size_t variant;
    double low, high;
  };
  for (const Case& c : {Case{0, 0.0, kMaxChannelValue}, Case{3, -spread * kMaxChannelValue,
                                                               spread * kMaxChannelValue}}) {
    const VariantParams& variant = t.job.variants[c.variant];
    SCOPED_TRACE(variant.name);
    const TileBuffer good = t.render(c.variant);
    ASSERT_EQ(check_tile(t.job, variant, good), "");
    for (const double bound : {c.low, c.high}) {
      float f = static_cast<float>(bound);
      for (int k = 0; k < 2; ++k) f = std::nextafter(f, -std::numeric_limits<float>::infinity());
      for (int k = 0; k < 5; ++k, f = std::nextafter(f, std::numeric_limits<float>::infinity())) {
        TileBuffer b = good;
        b.rgb[3 * 9 + 1] = f;  // pixel (1, 1)
        const bool inside = double(f) >= c.low && double(f) <= c.high;
        EXPECT_EQ(check_tile(t.job, variant, b).empty(), inside)
            << "value " << double(f) << " against [" << c.low << ", " << c.high << "]";
      }
    }
  }
}

}  // namespace
}  // namespace solidfarm

namespace solidfarm {
namespace {

// The pixel kernel bounds its map near grazing as K_surf does (flag 2), and spends Gauss's n^3:
// a plane to its horizon has such pixels, and the check must accept them (and nothing else).
TEST(TileCheck, ThePixelKernelMayBeBoundedNearGrazing) {
  const Job job = parse_job(R"([job]
name = "p"
width = 64
height = 48
[camera]
eye = [0.0, 1.0, 0.0]
# Tilted up so that row 24's centres look 0.0005 rad under the horizon: cos(phi) < kGrazingFloor.
look_at = [0.0, 1.0575, -10.0]
[texture.ground]
kind = "turbulence"
[[object]]
shape = "plane"
center = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
texture = "ground"
[[variant]]
name = "pixel"
mode = "gauss"
kernel = "pixel"
order = 2
)",
                            "p");
  const Renderer renderer(job);
  const VariantParams& v = job.variants[0];
  const TileBuffer tile = renderer.render(v, {0, 0, job.width, job.height});
  EXPECT_EQ(check_tile(job, v, tile), "");
  long bounded = 0;
  for (std::size_t i = 0; i < tile.flags.size(); ++i) {
    bounded += (tile.flags[i] & kBounded) ? 1 : 0;
    if (tile.evals[i] != 0) {
      EXPECT_EQ(tile.evals[i], 8u);
    }
  }
  EXPECT_GT(bounded, 0);
  TileBuffer bad = tile;
  bad.flags[bad.flags.size() - 1] = kUnresolved;  // Gauss never stops early
  EXPECT_NE(check_tile(job, v, bad), "");
}

}  // namespace
}  // namespace solidfarm
