// Where filtering methods fail (docs/stability.md), on tiny versions of jobs/stability.toml's
// cases: the plane to the horizon, the shells' discontinuities, many octaves in large boxes, normal
// incidence, zero and huge depth, spread 8, the eye inside an object. Every mode stays finite and
// within its evaluation budget; the unresolved flag marks exactly the pixels whose quadrature did
// not meet its tolerance; on smooth textures the error falls as the tolerance tightens.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include <fmt/core.h>

#include "core/job/job.h"
#include "core/render/render.h"

namespace solidfarm {
namespace {

constexpr int kWidth = 48, kHeight = 36;

// A one-object scene at 48 x 36; `variants` are [[variant]] tables.
struct Scene {
  std::string camera = "eye = [0.0, 1.0, 0.0]\nlook_at = [0.0, 0.75, 4.0]";
  std::string texture = "kind = \"turbulence\"\nscale = 4.0\noctaves = 8";
  std::string object = "shape = \"plane\"\ncenter = [0.0, 0.0, 0.0]\nnormal = [0.0, 1.0, 0.0]";
};

Job make_job(const Scene& scene, const std::string& variants) {
  const std::string text = fmt::format(
      "[job]\nname = \"stability\"\nwidth = {}\nheight = {}\ntile = 16\n\n[camera]\n{}\n\n"
      "[light]\ndirection = [0.0, -1.0, -0.3]\nambient = 0.2\n\n[texture.t]\n{}\n\n[[object]]\n{}\n"
      "texture = \"t\"\n\n{}",
      kWidth, kHeight, scene.camera, scene.texture, scene.object, variants);
  return parse_job(text, "stability.toml");
}

TileBuffer render(const Renderer& renderer, const VariantParams& v) {
  return renderer.render(v, {0, 0, kWidth, kHeight});
}

// The most evaluations a pixel of this variant may spend: its mode's rule or its budget.
long evaluation_bound(const VariantParams& v) {
  const long n = v.gauss.order * (v.gauss.split_kink ? 2 : 1);
  switch (v.mode) {
    case Mode::point:
    case Mode::clamp:
      return 1;
    case Mode::gauss:
      return n * n * n;
    case Mode::octave:
      // Its composite panels stop at the budget, unless its one-panel rule is already larger.
      return std::max<long>(v.adaptive.budget, n * n * n);
    case Mode::supersample:
      return long(v.samples) * v.samples;
    case Mode::adaptive:
      return std::max<long>(v.adaptive.budget, 125);
  }
  return 0;
}

// No NaN or infinity anywhere, no pixel past its budget, flags only from filtering modes.
void expect_stable(const VariantParams& v, const TileBuffer& frame) {
  long non_finite = 0, over = 0, stray_flags = 0;
  for (float c : frame.rgb) non_finite += !std::isfinite(c);
  for (std::size_t p = 0; p < frame.evals.size(); ++p) {
    over += long(frame.evals[p]) > evaluation_bound(v);
    if (v.mode != Mode::adaptive && v.mode != Mode::octave)
      stray_flags += (frame.flags[p] & kUnresolved) != 0;
    if (v.mode == Mode::point || v.mode == Mode::supersample) stray_flags += frame.flags[p] != 0;
  }
  EXPECT_EQ(non_finite, 0) << v.name;
  EXPECT_EQ(over, 0) << v.name << ": pixels past " << evaluation_bound(v) << " evaluations";
  EXPECT_EQ(stray_flags, 0) << v.name;
}

// Every mode of the paper (and the baselines) on one view.
const char* kEveryMode = R"(
[[variant]]
name = "point"
mode = "point"
[[variant]]
name = "clamp"
mode = "clamp"
[[variant]]
name = "clamp-compensated"
mode = "clamp"
compensation = "mean"
[[variant]]
name = "gauss"
mode = "gauss"
[[variant]]
name = "gauss-volume"
mode = "gauss"
kernel = "ray"
depth = 0.1
[[variant]]
name = "adaptive"
mode = "adaptive"
tolerance = 1e-3
budget = 2000
[[variant]]
name = "adaptive-volume"
mode = "adaptive"
kernel = "ray"
depth = 0.1
tolerance = 1e-3
budget = 2000
[[variant]]
name = "supersample"
mode = "supersample"
samples = 3
[[variant]]
name = "octave"
mode = "octave"
[[variant]]
name = "octave-volume"
mode = "octave"
kernel = "ray"
depth = 0.1
[[variant]]
name = "octave-pixel"
mode = "octave"
kernel = "pixel"
weight = "gaussian"
order = 4
[[variant]]
name = "gauss-pixel-flat"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 3
[[variant]]
name = "octave-pixel-flat"
mode = "octave"
kernel = "pixel"
depth = 0.0
order = 2
tolerance = 1e-2
[[variant]]
name = "octave-pixel-fine"
mode = "octave"
kernel = "pixel"
depth = 0.0
order = 1
tolerance = 1e-5
budget = 500
[[variant]]
name = "octave-split"
mode = "octave"
weight = "bartlett"
split_kink = true
order = 2
tolerance = 1e-3
budget = 2000
[[variant]]
name = "point-pixel"
mode = "point"
kernel = "pixel"
[[variant]]
name = "adaptive-pixel"
mode = "adaptive"
kernel = "pixel"
depth = 0.0
tolerance = 1e-3
budget = 2000
[[variant]]
name = "adaptive-pixel-paper"
mode = "adaptive"
rule = "paper"
kernel = "pixel"
depth = 0.0
tolerance = 1e-3
budget = 2000
[[variant]]
name = "gauss-pixel-deep"
mode = "gauss"
kernel = "pixel"
depth = 0.1
)";

// `octave_budget` (0: theirs): the octave variants' budget at most this (marble's stripe keeps its
// nodes out to the horizon, where the default 20000 would cost seconds at this size).
void expect_every_mode_stable(const Scene& scene, long octave_budget = 0) {
  Job job = make_job(scene, kEveryMode);
  for (VariantParams& v : job.variants)
    if (v.mode == Mode::octave && octave_budget > 0)
      v.adaptive.budget = std::min(v.adaptive.budget, octave_budget);
  const Renderer renderer(job);
  for (const VariantParams& v : job.variants) expect_stable(v, render(renderer, v));
}

TEST(Stability, HorizonPlaneStaysFiniteInEveryMode) {
  expect_every_mode_stable(Scene{});
}

// The octave mode's colour map (marble) and coloured octaves (bands) at every distance to the
// horizon, as jobs/stability.toml's slabs show them, in every mode.
TEST(Stability, MarbleAndBandsToTheHorizonStayFiniteInEveryMode) {
  for (const char* texture : {"kind = \"marble\"\nscale = 1.5\nfrequency = 6.0\namplitude = 2.0",
                              "kind = \"bands\"\nscale = 4.0"}) {
    Scene scene;
    scene.texture = texture;
    expect_every_mode_stable(scene, 1000);
  }
}

TEST(Stability, GrazingBoxesAreBoundedOnlyTowardTheHorizon) {
  const Job job = make_job(Scene{}, kEveryMode);
  const Renderer renderer(job);
  const TileBuffer frame = render(renderer, job.variants[3]);
  long bounded_top = 0, bounded_bottom = 0;
  for (std::size_t p = 0; p < frame.flags.size(); ++p) {
    if (!(frame.flags[p] & kBounded)) continue;
    (long(p) / kWidth < kHeight / 2 ? bounded_top : bounded_bottom) += 1;
  }
  EXPECT_GT(bounded_top, 0) << "theta + phi reaches 90 degrees near the horizon";
  EXPECT_EQ(bounded_bottom, 0) << "the near half is seen far from grazing";
}

TEST(Stability, NormalIncidenceIsNeverBounded) {
  Scene scene;
  scene.camera = "eye = [0.0, 2.0, 0.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 0.0, 1.0]";
  expect_every_mode_stable(scene);
  const Job job = make_job(scene, kEveryMode);
  const Renderer renderer(job);
  const TileBuffer frame = render(renderer, job.variants[3]);
  for (std::uint8_t f : frame.flags) ASSERT_EQ(f & kBounded, 0);
}

TEST(Stability, EyeInsideASphereStaysFinite) {
  Scene scene;
  scene.camera = "eye = [0.1, 0.05, 0.0]\nlook_at = [0.0, 0.0, 3.0]";
  scene.object = "shape = \"sphere\"\ncenter = [0.0, 0.0, 0.0]\nradius = 1.0";
  expect_every_mode_stable(scene);
}

TEST(Stability, EyeInsideABoxStaysFinite) {
  Scene scene;
  scene.camera = "eye = [0.2, 0.1, 0.0]\nlook_at = [0.0, 0.0, 3.0]";
  scene.object = "shape = \"box\"\ncenter = [0.0, 0.0, 0.0]\nsize = [2.0, 2.0, 2.0]";
  scene.texture = "kind = \"marble\"\nscale = 1.5\nfrequency = 6.0\namplitude = 2.0";
  expect_every_mode_stable(scene);
}

TEST(Stability, ZeroAndHugeDepthStayFinite) {
  Scene scene;
  scene.camera = "eye = [2.5, 2.0, 3.0]\nlook_at = [0.0, 0.0, 0.0]";
  scene.object = "shape = \"sphere\"\ncenter = [0.0, 0.0, 0.0]\nradius = 1.0";
  std::string variants;
  for (const char* kernel : {"surface", "ray"})
    for (const double depth : {0.0, 1e6})
      for (const char* mode : {"clamp", "gauss", "adaptive"})
        variants += fmt::format(
            "[[variant]]\nname = \"{0}-{1}-{2}\"\nmode = \"{0}\"\nkernel = \"{1}\"\ndepth = {2}\n"
            "budget = 1500\n",
            mode, kernel, depth);
  const Job job = make_job(scene, variants);
  const Renderer renderer(job);
  for (const VariantParams& v : job.variants) expect_stable(v, render(renderer, v));
}

TEST(Stability, SpreadEightWithManyOctavesStaysWithinBudget) {
  Scene scene;
  scene.texture = "kind = \"turbulence\"\nscale = 4.0\noctaves = 20";
  std::string variants;
  for (const char* mode : {"clamp", "gauss", "adaptive", "octave"})
    variants += fmt::format(
        "[[variant]]\nname = \"{0}\"\nmode = \"{0}\"\nspread = 8.0\ntolerance = 1e-4\n"
        "budget = 1000\n",
        mode);
  const Job job = make_job(scene, variants);
  const Renderer renderer(job);
  for (const VariantParams& v : job.variants) {
    const TileBuffer frame = render(renderer, v);
    expect_stable(v, frame);
    if (v.mode != Mode::adaptive && v.mode != Mode::octave) continue;
    long unresolved = 0;
    for (std::uint8_t f : frame.flags) unresolved += (f & kUnresolved) != 0;
    EXPECT_GT(unresolved, 0) << v.name
                             << ": 20 octaves in boxes 8 pixels wide cannot meet 1e-4 in 1000";
  }
}

// The flag's meaning, checked without trusting it: a pixel that the budget never stopped computes
// exactly what it computes with no budget at all (the same intervals, the same bits), and is
// unflagged there too; a flagged pixel either spent less than it needed with a budget 2500 times
// larger, or still misses its tolerance with that budget (its depth limit acted, mostly).
// Returns the pixels still unresolved with an unlimited budget.
long expect_flags_exactly_where_budget_acted(const Scene& scene, const std::string& extra,
                                             long budget, bool budget_must_act) {
  // The paper's rule: these cases are about adaptive Simpson's budget and depth limit.
  const Job job = make_job(scene, fmt::format("[[variant]]\nname = \"tight\"\nmode = \"adaptive\"\n"
                                              "rule = \"paper\"\nbudget = {1}\n{0}\n"
                                              "[[variant]]\nname = \"free\"\nmode = \"adaptive\"\n"
                                              "rule = \"paper\"\nbudget = 1000000\n{0}\n",
                                              extra, budget));
  const Renderer renderer(job);
  const TileBuffer tight = render(renderer, job.variants[0]);
  const TileBuffer free = render(renderer, job.variants[1]);
  long stopped_by_budget = 0, resolved = 0;
  for (std::size_t p = 0; p < tight.evals.size(); ++p) {
    const bool free_flagged = free.flags[p] & kUnresolved;
    if (tight.flags[p] & kUnresolved) {
      EXPECT_TRUE(free_flagged || tight.evals[p] < free.evals[p]) << "pixel " << p;
      EXPECT_LE(long(tight.evals[p]), budget);
      stopped_by_budget += !free_flagged;
    } else {
      const bool same = std::memcmp(&tight.rgb[3 * p], &free.rgb[3 * p], 3 * sizeof(float)) == 0 &&
                        tight.evals[p] == free.evals[p];
      EXPECT_TRUE(same) << "pixel " << p << " met its tolerance in the budget but differs";
      EXPECT_FALSE(free_flagged) << "pixel " << p;
      resolved += tight.evals[p] > 0;
    }
  }
  if (budget_must_act) {
    EXPECT_GT(stopped_by_budget, 0) << "the case must make the budget act";
  }
  EXPECT_GT(resolved, 0) << "and leave some pixels resolved";
  long depth_limited = 0;
  for (std::uint8_t f : free.flags) depth_limited += (f & kUnresolved) != 0;
  return depth_limited;
}

TEST(Stability, UnresolvedFlagExactlyWhereTheBudgetStoppedTurbulence) {
  expect_flags_exactly_where_budget_acted(Scene{}, "tolerance = 1e-3", 400, true);
}

// A jump never passes adaptive Simpson's test: on the interval that holds it |S2 - S1| shrinks
// with the interval's length, and so does the tolerance it is given, halved with each split. The
// shells' pixels whose boxes cross |p| = 0.9 run to the depth limit whatever the budget, and a
// budget that stops them only stops pixels that were unresolvable anyway.
TEST(Stability, ShellsJumpRunsAdaptiveSimpsonToItsDepthLimit) {
  Scene scene;
  scene.camera = "eye = [0.0, 0.0, 2.6]\nlook_at = [0.0, 0.0, 0.0]";
  scene.object = "shape = \"sphere\"\ncenter = [0.0, 0.0, 0.0]\nradius = 1.0";
  scene.texture = "kind = \"shells\"\nscale = 1.0";
  const long depth_limited = expect_flags_exactly_where_budget_acted(
      scene, "kernel = \"ray\"\ndepth = 0.5\ntolerance = 1e-3\nmax_depth = 6", 200, false);
  EXPECT_GT(depth_limited, 0);
}

// A smooth texture (noise at a low frequency), seen obliquely but far from grazing: order-8 Gauss
// in every axis is exact here to about 5e-6 (it differs from order 6 by that), far below the
// tolerances tested, so it serves as the independent estimate of each pixel's true filtered value.
// Nearer the horizon the boxes grow long and order 8 no longer resolves them (docs/stability.md).
Scene smooth_scene() {
  Scene scene;
  scene.camera = "eye = [0.0, 2.0, -1.0]\nlook_at = [0.0, 0.0, 1.0]";
  scene.texture = "kind = \"noise\"\nscale = 1.5";
  return scene;
}

std::vector<double> pixel_errors(const TileBuffer& frame, const TileBuffer& exact) {
  std::vector<double> errors(frame.evals.size());
  for (std::size_t p = 0; p < errors.size(); ++p)
    for (int c = 0; c < 3; ++c)
      errors[p] =
          std::max(errors[p], std::abs(double(frame.rgb[3 * p + c]) - exact.rgb[3 * p + c]));
  return errors;
}

TEST(Stability, ResolvedPixelsMeetTheirToleranceOnASmoothTexture) {
  const Job job = make_job(smooth_scene(), R"(
[[variant]]
name = "exact"
mode = "gauss"
order = 8
[[variant]]
name = "adaptive"
mode = "adaptive"
tolerance = 1e-3
)");
  const Renderer renderer(job);
  const TileBuffer exact = render(renderer, job.variants[0]);
  const TileBuffer adaptive = render(renderer, job.variants[1]);
  const std::vector<double> errors = pixel_errors(adaptive, exact);
  long textured = 0;
  for (std::size_t p = 0; p < errors.size(); ++p) {
    if (adaptive.evals[p] == 0) continue;
    ++textured;
    ASSERT_EQ(adaptive.flags[p] & kUnresolved, 0) << "pixel " << p;
    // The shaded value is the texture's times a factor at most 1, plus float rounding.
    EXPECT_LE(errors[p], 1e-3 + 1e-6) << "pixel " << p;
  }
  EXPECT_GT(textured, kWidth * kHeight / 2);
}

TEST(Stability, ErrorFallsAsToleranceTightensOnSmoothTextures) {
  std::string variants =
      "[[variant]]\nname = \"exact\"\nmode = \"gauss\"\norder = 8\n"
      "[[variant]]\nname = \"coarser\"\nmode = \"gauss\"\norder = 6\n";
  const double tolerances[] = {1e-1, 1e-2, 1e-3, 1e-4};
  for (const double t : tolerances)
    variants +=
        fmt::format("[[variant]]\nname = \"t{0}\"\nmode = \"adaptive\"\ntolerance = {0}\n", t);
  for (const char* texture :
       {"kind = \"noise\"\nscale = 1.5", "kind = \"marble\"\nscale = 0.5\nfrequency = 2.0"}) {
    Scene scene = smooth_scene();
    scene.texture = texture;
    const Job job = make_job(scene, variants);
    const Renderer renderer(job);
    const TileBuffer exact = render(renderer, job.variants[0]);
    // How far the order-8 estimate itself can be trusted: no better than it agrees with order 6.
    double precision = 0;
    for (const double e : pixel_errors(render(renderer, job.variants[1]), exact))
      precision = std::max(precision, e);
    double previous_error = INFINITY, previous_evals = 0;
    for (std::size_t i = 2; i < job.variants.size(); ++i) {
      const TileBuffer frame = render(renderer, job.variants[i]);
      const std::vector<double> errors = pixel_errors(frame, exact);
      double sum = 0, evals = 0;
      for (std::size_t p = 0; p < errors.size(); ++p) {
        sum += errors[p] * errors[p];
        evals += frame.evals[p];
      }
      const double rms = std::sqrt(sum / double(errors.size()));
      const double tolerance = tolerances[i - 2];
      EXPECT_LE(rms, previous_error) << texture << ", tolerance " << tolerance;
      EXPECT_LE(rms, tolerance + precision) << texture << ", order 8 within " << precision;
      EXPECT_GE(evals, previous_evals) << "a tighter tolerance never spends less";
      previous_error = rms;
      previous_evals = evals;
    }
  }
}

}  // namespace
}  // namespace solidfarm
