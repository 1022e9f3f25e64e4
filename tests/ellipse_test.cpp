// A property of the paper's K_surf (docs/kernels.md): v_o = d_h sin(theta) is a little under the
// semi-minor axis of the ellipse the pixel cone cuts from the tangent plane, by
// cos(phi) / sqrt(cos^2 phi - sin^2 theta) - 1: 2.0% at 86.4 degrees, 0.13% at 75.8, for
// theta = 0.0125. The ellipse is found here from the cone's rim rays, independently of the kernel.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "core/footprint.h"
#include "core/quadrature/kernel.h"

namespace solidfarm {
namespace {

TEST(Ellipse, PapersVoIsUnderTheFootprintsSemiMinorAxis) {
  const double theta = 0.0125, pi = std::acos(-1.0);
  for (const auto& [degrees, expected] : {std::pair{86.4, 0.0204234}, std::pair{75.8, 0.0013007}}) {
    const double phi = degrees * pi / 180.0;
    // The eye at the origin looking down +z; the plane through (0, 0, 1) tilted by phi about y.
    const Vec3 n{std::sin(phi), 0.0, -std::cos(phi)};  // faces the eye
    Footprint f;
    f.eye = {0, 0, 0};
    f.hit = {0, 0, 1};
    f.ray_direction = {0, 0, 1};
    f.normal = n;
    f.distance = 1.0;
    f.cone = pixel_cone(theta);
    f.camera_right = {1, 0, 0};
    f.camera_up = {0, 1, 0};
    const Box box = surface_box(f, 0.01, 1.0);
    // The rim rays meet the plane; the ellipse's semi-minor axis is half its extent along y
    // (the plane's direction perpendicular to the tilt), as the box's V is.
    double low = 0.0, high = 0.0;
    constexpr int kRim = 200000;
    for (int k = 0; k < kRim; ++k) {
      const double a = 2.0 * pi * k / kRim;
      const Vec3 d{std::sin(theta) * std::cos(a), std::sin(theta) * std::sin(a), std::cos(theta)};
      const double t = dot(f.hit, n) / dot(d, n);
      low = std::min(low, d.y * t);
      high = std::max(high, d.y * t);
    }
    const double semi_minor = 0.5 * (high - low);
    const double formula = std::cos(phi) / std::sqrt(std::cos(phi) * std::cos(phi) -
                                                     std::sin(theta) * std::sin(theta));
    EXPECT_NEAR(semi_minor / box.half_v - 1.0, formula - 1.0, 1e-7) << degrees;
    EXPECT_NEAR(semi_minor / box.half_v - 1.0, expected, 1e-6) << degrees;
    EXPECT_DOUBLE_EQ(box.half_v, std::sin(theta));
  }
}

}  // namespace
}  // namespace solidfarm
