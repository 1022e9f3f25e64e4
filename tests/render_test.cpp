// The tile renderer: the same bits however a frame is split or threaded; modes that differ only in
// how the texture is filtered; the paper's energy argument on the figure-4 plane, as numbers.
#include <gtest/gtest.h>

#include <tbb/task_arena.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>

#include "core/job/job.h"
#include "core/render/render.h"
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
name = "ray"
mode = "gauss"
kernel = "ray"
depth = 0.3

[[variant]]
name = "supersample"
mode = "supersample"
samples = 3
)";

bool same_bits(const TileBuffer& a, const TileBuffer& b) {
  return a.rect == b.rect && a.rgb.size() == b.rgb.size() &&
         std::memcmp(a.rgb.data(), b.rgb.data(), a.rgb.size() * sizeof(float)) == 0 &&
         a.evals == b.evals && a.flags == b.flags;
}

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
        EXPECT_EQ(max_evals, 27u) << v.name;
        break;
      case Mode::adaptive:
        EXPECT_GE(max_evals, 75u) << v.name;
        break;
      case Mode::supersample:
        EXPECT_EQ(max_evals, 9u) << v.name;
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
