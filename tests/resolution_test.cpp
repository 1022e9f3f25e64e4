// Issue 16: an adaptive rule whose "resolved" means resolved. A noise plane and a turbulence plane
// to the horizon, every pixel of incidence up to 89 degrees, against a converged reference
// (composite 6-point Gauss-Legendre over K_surf at two panel sizes, which must agree): at least
// 99% of the pixels the resolving rule leaves unflagged are within its tolerance, for tolerances
// 1e-2 to 1e-4. The paper's rule is measured beside it (its figures are printed, not asserted: it
// is kept bit for bit) and its new flag must mark pixels whose start could not see the texture.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "core/job/job.h"
#include "core/quadrature/kernel.h"
#include "core/quadrature/quadrature.h"
#include "core/render/camera.h"
#include "core/render/render.h"
#include "core/texture/texture.h"

namespace solidfarm {
namespace {

// The figure-5 camera over the plane y = 0, small: theta = atan(0.8 / 48) = 16.7 mrad, so the boxes
// are six to seven times the figure's and the far rows reach past 89 degrees.
Job plane_job(const std::string& texture) {
  Job job = parse_job(R"(
[job]
name = "resolution"
width = 48
height = 36
[camera]
eye = [0.0, 1.0, 0.0]
look_at = [0.0, 0.75, 4.0]
view = [0.8, 0.6]
[light]
direction = [0.0, -1.0, 0.0]
ambient = 0.0
[texture.noise]
kind = "noise"
scale = 3.0
[texture.turbulence]
kind = "turbulence"
scale = 3.0
octaves = 4
offset = [0.0, 0.1, 0.0]
[[object]]
shape = "plane"
center = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
texture = ")" + texture + R"("
[[variant]]
name = "adaptive"
mode = "adaptive"
)",
                      "resolution.toml");
  return job;
}

// The box's integral by composite 6-point Gauss-Legendre, `panels` per axis, box weight.
double composite_gauss(const Texture& texture, const Box& box, const long panels[3]) {
  const GaussRule& rule = gauss_legendre(6);
  std::vector<double> t[3], a[3];
  for (int axis = 0; axis < 3; ++axis) {
    const double h = 2.0 / double(panels[axis]);
    for (long p = 0; p < panels[axis]; ++p)
      for (int i = 0; i < 6; ++i) {
        t[axis].push_back(-1.0 + h * (double(p) + 0.5 * (rule.nodes[i] + 1.0)));
        a[axis].push_back(0.25 * h * rule.weights[i]);  // sums to 1 over the axis
      }
  }
  const Vec3 u = box.u * box.half_u, v = box.v * box.half_v, w = box.w * box.half_w;
  std::vector<Vec3> nodes(t[2].size());
  std::vector<Rgb> colours(nodes.size());
  double sum = 0.0;
  for (std::size_t i = 0; i < t[0].size(); ++i) {
    for (std::size_t j = 0; j < t[1].size(); ++j) {
      for (std::size_t k = 0; k < t[2].size(); ++k) nodes[k] = {t[0][i], t[1][j], t[2][k]};
      texture.eval(box.center, u, v, w, nodes, colours);
      double line = 0.0;
      for (std::size_t k = 0; k < t[2].size(); ++k) line += a[2][k] * colours[k].r;
      sum += a[0][i] * a[1][j] * line;
    }
  }
  return sum;
}

struct Pixel {
  int index;
  double reference;
};

// The pixels of incidence up to 89 degrees and their converged reference: panels of a half and of a
// quarter of the finest octave's wavelength (at least 2 and 4 per axis), which must agree to 1e-5.
std::vector<Pixel> reference_pixels(const Job& job, int& unconverged) {
  const Texture texture(job.textures[std::size_t(job.objects[0].texture)].params);
  const double wavelength = texture.finest_wavelength(0.0);
  const Camera camera(job.camera, job.width, job.height);
  const VariantParams& variant = job.variants[0];
  std::vector<Pixel> pixels;
  unconverged = 0;
  for (int y = 0; y < job.height; ++y) {
    for (int x = 0; x < job.width; ++x) {
      const Ray ray = camera.ray(x + 0.5, y + 0.5);
      if (!(ray.direction.y < 0.0)) continue;
      if (-ray.direction.y < std::cos(89.0 * std::acos(-1.0) / 180.0)) continue;
      Footprint f;
      f.distance = -ray.origin.y / ray.direction.y;
      f.hit = ray.origin + ray.direction * f.distance;
      f.normal = {0.0, 1.0, 0.0};
      f.eye = ray.origin;
      f.ray_direction = ray.direction;
      f.camera_right = camera.right();
      f.camera_up = camera.up();
      f.cone = camera.cone();
      f.entry = f.distance;
      const Box box = surface_box(f, variant.depth, variant.spread);
      const double lengths[3] = {2 * box.half_u, 2 * box.half_v, 2 * box.half_w};
      long coarse[3], fine[3];
      double cells = 1.0;
      for (int axis = 0; axis < 3; ++axis) {
        coarse[axis] = std::max(2L, long(std::ceil(2.0 * lengths[axis] / wavelength)));
        fine[axis] = 2 * coarse[axis];
        cells *= double(fine[axis]);
      }
      if (cells > 20000.0) continue;  // a box too long for a test's reference
      const double a = composite_gauss(texture, box, coarse), b = composite_gauss(texture, box, fine);
      if (std::abs(a - b) > 1e-5) {
        ++unconverged;
        continue;
      }
      pixels.push_back({y * job.width + x, b});
    }
  }
  return pixels;
}

struct Count {
  long pixels = 0, unflagged = 0, within = 0, coarse = 0, evaluations = 0;
  double worst = 0.0;
};

Count count(const TileBuffer& frame, const std::vector<Pixel>& pixels, double tolerance,
            std::uint8_t flagged = kUnresolved | kCoarseNodes) {
  Count c;
  for (const Pixel& p : pixels) {
    ++c.pixels;
    c.evaluations += frame.evals[std::size_t(p.index)];
    const std::uint8_t flags = frame.flags[std::size_t(p.index)];
    if (flags & kCoarseNodes) ++c.coarse;
    if (flags & flagged) continue;
    ++c.unflagged;
    const double error = std::abs(double(frame.rgb[3 * std::size_t(p.index)]) - p.reference);
    c.worst = std::max(c.worst, error / tolerance);
    if (error <= tolerance) ++c.within;
  }
  return c;
}

void resolving_rule_keeps_its_word(const std::string& texture_name) {
  Job job = plane_job(texture_name);
  int unconverged = 0;
  const std::vector<Pixel> pixels = reference_pixels(job, unconverged);
  ASSERT_GT(pixels.size(), 400u) << "the reference must cover most of the plane";
  for (const double tolerance : {1e-2, 1e-3, 1e-4}) {
    Count rule[2], paper_old_flags;
    for (const AdaptiveRule r : {AdaptiveRule::genz_malik, AdaptiveRule::paper}) {
      VariantParams v = job.variants[0];
      v.adaptive.tolerance = tolerance;
      v.adaptive.rule = r;
      // Turbulence's |noise| has a kink on every zero of the noise, where a polynomial rule
      // converges slowly: 1e-4 needs more than the default budget of 20000 a pixel.
      if (tolerance < 1e-3) v.adaptive.budget = 200000;
      const Renderer renderer(job);
      const TileBuffer frame = renderer.render(v, Rect{0, 0, job.width, job.height});
      rule[int(r)] = count(frame, pixels, tolerance);
      if (r == AdaptiveRule::paper) paper_old_flags = count(frame, pixels, tolerance, kUnresolved);
    }
    const Count& k = rule[int(AdaptiveRule::genz_malik)];
    const Count& p = rule[int(AdaptiveRule::paper)];
    std::printf(
        "%s tol %.0e: %ld pixels (%d unconverged references left out). genz-malik: %ld unflagged, "
        "%ld within (%.1f%%), worst %.2f x tol, %.0f evals a pixel. paper: %ld unflagged, %ld "
        "within (%.1f%%), worst %.2f x tol, %ld coarse-flagged, %.0f evals a pixel\n",
        texture_name.c_str(), tolerance, k.pixels, unconverged, k.unflagged, k.within,
        100.0 * double(k.within) / double(std::max(1L, k.unflagged)), k.worst,
        double(k.evaluations) / double(k.pixels), p.unflagged, p.within,
        100.0 * double(p.within) / double(std::max(1L, p.unflagged)), p.worst, p.coarse,
        double(p.evaluations) / double(p.pixels));
    std::printf("  paper, counting only the old flag (1): %ld unflagged, %ld within (%.1f%%)\n",
                paper_old_flags.unflagged, paper_old_flags.within,
                100.0 * double(paper_old_flags.within) /
                    double(std::max(1L, paper_old_flags.unflagged)));
    EXPECT_GE(double(k.within), 0.99 * double(k.unflagged)) << texture_name << " " << tolerance;
    // The count can fail: the paper's rule, whose only flag was the budget's, misses it here.
    EXPECT_LT(double(paper_old_flags.within), 0.99 * double(paper_old_flags.unflagged))
        << texture_name << " " << tolerance;
    // Not vacuous: the rule resolves a good part of the plane within its budget.
    EXPECT_GE(double(k.unflagged), 0.2 * double(k.pixels)) << texture_name << " " << tolerance;
  }
}

TEST(Resolution, NoisePlaneUnflaggedPixelsAreWithinTheTolerance) {
  resolving_rule_keeps_its_word("noise");
}

TEST(Resolution, TurbulencePlaneUnflaggedPixelsAreWithinTheTolerance) {
  resolving_rule_keeps_its_word("turbulence");
}

}  // namespace
}  // namespace solidfarm
