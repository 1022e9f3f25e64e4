// K_surf and K_ray (paper section 2): properties of the boxes built from a footprint.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <numbers>
#include <random>
#include <vector>

#include "core/footprint.h"
#include "core/quadrature/composite.h"
#include "core/quadrature/kernel.h"
#include "core/quadrature/quadrature.h"
#include "core/vec.h"
#include "tests/test_points.h"

namespace solidfarm {
namespace {

constexpr double kPi = std::numbers::pi;

Vec3 random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  return normalize(Vec3{normal(rng), normal(rng), normal(rng)});
}

Vec3 any_perpendicular(const Vec3& axis, std::mt19937_64& rng) {
  const Vec3 r = random_unit(rng);
  return normalize(r - axis * dot(axis, r));
}

// A hit at incidence angle phi (between E, hit to eye, and N) in a random orientation of space.
Footprint footprint_at(double phi, double theta, double distance, std::mt19937_64& rng) {
  Footprint f;
  const Vec3 e = random_unit(rng);
  const Vec3 tangent = any_perpendicular(e, rng);
  f.hit = Vec3{1.5, -2.0, 0.25} + random_unit(rng) * 3.0;
  f.eye = f.hit + e * distance;
  f.normal = normalize(e * std::cos(phi) + tangent * std::sin(phi));
  f.ray_direction = -e;
  f.camera_right = any_perpendicular(f.ray_direction, rng);
  f.camera_up = cross(f.camera_right, f.ray_direction);
  f.distance = distance;
  f.cone = pixel_cone(theta);
  f.entry = distance;
  return f;
}

// The extreme points along `axis` of the ellipse where the rim of the pixel cone meets the tangent
// plane, found independently of the kernel: rim rays are intersected with the plane and the
// derivative of the axis coordinate is bracketed over the rim angle and bisected to its roots.
struct Extremes {
  Vec3 far, near;
};
Extremes brute_force_extremes(const Footprint& f, const Vec3& axis) {
  const Vec3 d = normalize(f.hit - f.eye);
  const Vec3 a = f.camera_right, b = cross(d, a);
  const double ct = std::cos(f.cone.theta), st = std::sin(f.cone.theta);
  auto rim = [&](double psi) { return d * ct + (a * std::cos(psi) + b * std::sin(psi)) * st; };
  auto rim_derivative = [&](double psi) { return (a * -std::sin(psi) + b * std::cos(psi)) * st; };
  auto on_plane = [&](double psi) {
    const Vec3 r = rim(psi);
    return f.eye + r * (dot(f.normal, f.hit - f.eye) / dot(f.normal, r));
  };
  // d/dpsi of axis.(X(psi) - hit), up to a positive factor.
  auto slope = [&](double psi) {
    const Vec3 r = rim(psi), dr = rim_derivative(psi);
    return dot(axis, dr) * dot(f.normal, r) - dot(axis, r) * dot(f.normal, dr);
  };
  Extremes result{f.hit, f.hit};
  double best_far = -1e300, best_near = 1e300;
  constexpr int kSteps = 720;
  for (int k = 0; k < kSteps; ++k) {
    // Offset from 0 so that a root never sits on a grid point.
    double lo = 2.0 * kPi * (k + 0.37) / kSteps, hi = 2.0 * kPi * (k + 1.37) / kSteps;
    double s_lo = slope(lo);
    if ((s_lo > 0.0) == (slope(hi) > 0.0)) continue;
    for (int i = 0; i < 200 && hi - lo > 0.0; ++i) {
      const double mid = 0.5 * (lo + hi);
      if (mid <= lo || mid >= hi) break;
      if ((slope(mid) > 0.0) == (s_lo > 0.0)) {
        lo = mid;
      } else {
        hi = mid;
      }
    }
    const Vec3 x = on_plane(0.5 * (lo + hi));
    const double c = dot(axis, x - f.hit);
    if (c > best_far) best_far = c, result.far = x;
    if (c < best_near) best_near = c, result.near = x;
  }
  return result;
}

// at_least and at_most stand in for std::fmax and std::fmin in the pixel's path: the same bits
// for every x, NaN and infinities included, against the floors and caps the code uses.
TEST(Kernel, AtLeastAndAtMostAreFmaxAndFminForANumberFloor) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> xs = {nan,
                            -nan,
                            inf,
                            -inf,
                            0.0,
                            -0.0,
                            kGrazingFloor,
                            1.0,
                            32.0,
                            std::nextafter(kGrazingFloor, 0.0),
                            std::nextafter(1.0, 2.0),
                            -1.0};
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> any(-40.0, 40.0);
  for (int i = 0; i < 1000; ++i) xs.push_back(any(rng));
  for (const double bound : {kGrazingFloor, 1.0, 32.0}) {
    for (const double x : xs) {
      const double a = at_least(x, bound), b = std::fmax(x, bound);
      const double c = at_most(x, bound), d = std::fmin(x, bound);
      EXPECT_EQ(std::memcmp(&a, &b, sizeof a), 0) << x << " " << bound;
      EXPECT_EQ(std::memcmp(&c, &d, sizeof c), 0) << x << " " << bound;
    }
  }
}

TEST(SurfaceBox, MajorAxisEndsMatchTheBruteForceCone) {
  std::mt19937_64 rng(7);
  for (const double theta : {0.0025, 0.02, 0.1}) {
    for (const double distance : {1.0, 4.0}) {
      const double phi_max = kPi / 2 - theta - 1e-3;
      constexpr int kAngles = 64;
      for (int i = 0; i <= kAngles; ++i) {
        const double phi = phi_max * i / kAngles;
        const Footprint f = footprint_at(phi, theta, distance, rng);
        const Box box = surface_box(f, 0.01, 1.0);
        // Away from normal incidence the major axis is the tangential part of the ray direction.
        const Vec3 d = normalize(f.hit - f.eye);
        const Vec3 axis = i == 0 ? box.u : normalize(d - f.normal * dot(f.normal, d));
        const Extremes e = brute_force_extremes(f, axis);
        const Vec3 far = box.center + box.u * box.half_u;
        const Vec3 near = box.center - box.u * box.half_u;
        const double size = length(e.far - e.near);
        EXPECT_LE(length(far - e.far), 1e-9)
            << "theta " << theta << " phi " << phi << " size " << size;
        EXPECT_LE(length(near - e.near), 1e-9) << "theta " << theta << " phi " << phi;
        EXPECT_FALSE(box.bounded) << "phi " << phi;
      }
    }
  }
}

TEST(SurfaceBox, MinorAxisIsTheConeRadiusAtTheHit) {
  std::mt19937_64 rng(11);
  const double theta = 0.01, distance = 3.0;
  const Box box = surface_box(footprint_at(0.7, theta, distance, rng), 0.01, 1.0);
  EXPECT_DOUBLE_EQ(box.half_v, distance * std::sin(theta));
  EXPECT_DOUBLE_EQ(box.half_w, 0.01);
}

TEST(SurfaceBox, FrameIsOrthonormalWithUAwayFromTheEye) {
  std::mt19937_64 rng(3);
  for (int i = 1; i < 50; ++i) {
    const Footprint f = footprint_at(1.5 * i / 50.0, 0.005, 2.0, rng);
    const Box box = surface_box(f, 0.02, 1.0);
    EXPECT_NEAR(length(box.u), 1.0, 1e-12);
    EXPECT_NEAR(length(box.v), 1.0, 1e-12);
    EXPECT_NEAR(length(box.w), 1.0, 1e-12);
    EXPECT_NEAR(dot(box.u, box.v), 0.0, 1e-12);
    EXPECT_NEAR(dot(box.u, box.w), 0.0, 1e-12);
    EXPECT_NEAR(dot(box.v, box.w), 0.0, 1e-12);
    EXPECT_NEAR(length(box.w - f.normal), 0.0, 1e-12);
    EXPECT_LT(dot(box.u, f.eye - f.hit), 0.0);
  }
}

TEST(SurfaceBox, CentreMovesAwayFromTheEyeAsIncidenceGrows) {
  std::mt19937_64 rng(5);
  double previous = 0.0;
  for (int i = 1; i <= 40; ++i) {
    const double phi = 1.5 * i / 40.0;
    const Footprint f = footprint_at(phi, 0.01, 2.0, rng);
    const Box box = surface_box(f, 0.01, 1.0);
    const Vec3 offset = box.center - f.hit;
    EXPECT_LT(dot(offset, f.eye - f.hit), 0.0) << "phi " << phi;
    EXPECT_GT(length(offset), previous) << "phi " << phi;
    previous = length(offset);
  }
}

TEST(SurfaceBox, NormalIncidenceIsSymmetricAndAlignedWithThePixel) {
  std::mt19937_64 rng(9);
  for (const double theta : {0.0025, 0.05}) {
    const Footprint f = footprint_at(0.0, theta, 2.5, rng);
    const SurfaceFrame frame = surface_frame(f);
    EXPECT_TRUE(frame.normal_incidence);
    const MajorAxis axis = major_axis(f.distance, f.cone.theta, frame.cos_phi, frame.sin_phi);
    EXPECT_EQ(axis.u_a, axis.u_b);
    const Box box = surface_box(f, 0.01, 1.0);
    EXPECT_EQ(box.center, f.hit);
    EXPECT_NEAR(length(box.u - f.camera_right), 0.0, 1e-12);
    EXPECT_NEAR(std::abs(dot(box.v, f.camera_up)), 1.0, 1e-12);
    // Square up to the paper's own formulas: u_o = d_h tan(theta) from u_A, v_o = d_h sin(theta),
    // so the sides differ by exactly 1/cos(theta) (docs/kernels.md).
    EXPECT_NEAR(box.half_u, box.half_v / std::cos(theta), 1e-15);
    EXPECT_LE(box.half_u / box.half_v - 1.0, theta * theta);
  }
}

TEST(SurfaceBox, NormalIncidenceRuleFollowsTheCameraForOffAxisPixels) {
  // A pixel off the image centre: its ray is not the camera's forward axis, so camera_right is not
  // in the tangent plane and must be projected onto it.
  Footprint f;
  f.hit = {0.0, 0.0, 0.0};
  f.normal = normalize(Vec3{0.3, 0.0, 1.0});
  f.eye = f.normal * 5.0;
  f.ray_direction = -f.normal;
  f.camera_right = {1.0, 0.0, 0.0};
  f.camera_up = {0.0, 1.0, 0.0};
  f.distance = 5.0;
  f.cone = pixel_cone(0.003);
  const Box box = surface_box(f, 0.01, 1.0);
  EXPECT_NEAR(dot(box.u, box.w), 0.0, 1e-15);
  EXPECT_GT(dot(box.u, f.camera_right), 0.95);
  EXPECT_TRUE(is_finite(box.center) && is_finite(box.u) && is_finite(box.v));
}

TEST(SurfaceBox, SpreadScalesTheHalfSizesExactly) {
  std::mt19937_64 rng(13);
  for (const double phi : {0.0, 0.4, 1.2}) {
    const Footprint f = footprint_at(phi, 0.004, 3.0, rng);
    const Box one = surface_box(f, 0.01, 1.0);
    for (const double spread : {0.5, 2.0, 4.0}) {
      const Box scaled = surface_box(f, 0.01, spread);
      EXPECT_EQ(scaled.half_u, one.half_u * spread);
      EXPECT_EQ(scaled.half_v, one.half_v * spread);
      EXPECT_EQ(scaled.half_w, one.half_w);
      EXPECT_EQ(scaled.center, one.center);
      EXPECT_EQ(scaled.u, one.u);
    }
  }
}

TEST(SurfaceBox, GrazingAnglesGiveFiniteBoundedBoxes) {
  std::mt19937_64 rng(17);
  const double theta = 0.0025;
  // From just inside the exact range, past 90 degrees, to the eye behind the surface.
  for (double phi = kPi / 2 - theta - 2e-3; phi <= kPi; phi += 1e-4) {
    const Footprint f = footprint_at(phi, theta, 2.0, rng);
    const Box box = surface_box(f, 0.01, 1.0);
    ASSERT_TRUE(is_finite(box.center) && is_finite(box.u) && is_finite(box.v) && is_finite(box.w))
        << "phi " << phi;
    ASSERT_TRUE(std::isfinite(box.half_u) && box.half_u > 0.0) << "phi " << phi;
    ASSERT_LE(box.half_u, f.distance * std::sin(theta) / kGrazingFloor * (1 + 1e-12));
    EXPECT_EQ(box.bounded, std::cos(theta + phi) < kGrazingFloor) << "phi " << phi;
  }
}

TEST(SurfaceBox, GrazingRuleIsContinuousAndMonotoneInIncidence) {
  const double theta = 0.0025, distance = 2.0;
  auto far_half = [&](double phi) {
    return major_axis(distance, theta, std::cos(phi), std::sin(phi)).u_a;
  };
  // Where the floor takes over: cos(theta + phi) = kGrazingFloor.
  const double onset = std::acos(kGrazingFloor) - theta;
  for (const double delta : {1e-6, 1e-8, 1e-10}) {
    const double before = far_half(onset - delta), after = far_half(onset + delta);
    EXPECT_LE(std::abs(after - before),
              2.0 * delta * distance * theta / (kGrazingFloor * kGrazingFloor))
        << "delta " << delta;
  }
  double previous = 0.0;
  for (double phi = 0.0; phi < kPi; phi += 1e-3) {
    const MajorAxis axis = major_axis(distance, theta, std::cos(phi), std::sin(phi));
    EXPECT_GE(axis.u_a, previous) << "phi " << phi;
    EXPECT_TRUE(std::isfinite(axis.u_b) && axis.u_b > 0.0) << "phi " << phi;
    previous = axis.u_a;
  }
}

TEST(SurfaceBox, NoNaNLeavesTheGrazingRule) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const MajorAxis axis = major_axis(2.0, 0.01, nan, nan);
  EXPECT_TRUE(std::isfinite(axis.u_a) && std::isfinite(axis.u_b));
  EXPECT_TRUE(axis.bounded);
}

TEST(RayBox, LengthFollowsDepthAndStopsAtTheExit) {
  std::mt19937_64 rng(19);
  Footprint f = footprint_at(0.3, 0.004, 3.0, rng);
  const Vec3 d = f.ray_direction;
  for (const double depth : {0.025, 0.1, 0.2, 0.9}) {
    f.exit = std::numeric_limits<double>::infinity();
    Box box = ray_box(f, depth, 1.0);
    EXPECT_DOUBLE_EQ(box.half_w, depth / 2);
    EXPECT_NEAR(length(box.point(0, 0, -1) - f.hit), 0.0, 1e-12);
    EXPECT_NEAR(length(box.point(0, 0, 1) - (f.hit + d * depth)), 0.0, 1e-12);
    // The ray leaves the object 0.15 past the entry: the box ends there.
    f.exit = f.entry + 0.15;
    box = ray_box(f, depth, 1.0);
    EXPECT_DOUBLE_EQ(box.half_w, std::min(depth, 0.15) / 2) << "depth " << depth;
    EXPECT_NEAR(length(box.point(0, 0, 1) - (f.hit + d * std::min(depth, 0.15))), 0.0, 1e-12);
  }
}

TEST(RayBox, AlignedWithTheRayAndSquareAcrossIt) {
  std::mt19937_64 rng(23);
  const Footprint f = footprint_at(1.0, 0.006, 2.0, rng);
  const Box box = ray_box(f, 0.1, 2.0);
  EXPECT_NEAR(length(box.w - f.ray_direction), 0.0, 1e-12);
  EXPECT_NEAR(dot(box.u, box.w), 0.0, 1e-12);
  EXPECT_NEAR(dot(box.v, box.w), 0.0, 1e-12);
  EXPECT_NEAR(dot(box.u, box.v), 0.0, 1e-12);
  EXPECT_NEAR(length(box.u - f.camera_right), 0.0, 1e-12);
  EXPECT_EQ(box.half_u, box.half_v);
  EXPECT_DOUBLE_EQ(box.half_u, 2.0 * f.distance * std::sin(f.cone.theta));
  EXPECT_FALSE(box.bounded);
}

TEST(Box, BoxCoordinatesInvertPoint) {
  std::mt19937_64 rng(29);
  const Box box = surface_box(footprint_at(0.9, 0.01, 2.0, rng), 0.05, 1.5);
  for (const Vec3 abc : {Vec3{0.1, -0.7, 0.3}, Vec3{-1, 1, -1}, Vec3{0, 0, 0}}) {
    const Vec3 back = box_coordinates(box, box.point(abc.x, abc.y, abc.z));
    EXPECT_NEAR(length(back - abc), 0.0, 1e-12);
  }
}

TEST(Box, HitPointLiesOnTheMajorAxisInsideTheBox) {
  std::mt19937_64 rng(31);
  for (const double phi : {0.2, 0.8, 1.3}) {
    const Footprint f = footprint_at(phi, 0.01, 2.0, rng);
    const Box box = surface_box(f, 0.01, 1.0);
    const Vec3 abc = box_coordinates(box, f.hit);
    EXPECT_LT(abc.x, 0.0);  // nearer the eye than the centre
    EXPECT_GT(abc.x, -1.0);
    EXPECT_NEAR(abc.y, 0.0, 1e-9);
    EXPECT_NEAR(abc.z, 0.0, 1e-9);
  }
}

TEST(Box, ClampWidthIsTheLongerSideAcrossTheSurface) {
  std::mt19937_64 rng(37);
  const Box oblique = surface_box(footprint_at(1.2, 0.01, 2.0, rng), 0.5, 1.0);
  EXPECT_DOUBLE_EQ(clamp_width(oblique), 2.0 * oblique.half_u);
  EXPECT_GT(oblique.half_u, oblique.half_v);
  const Box ray = ray_box(footprint_at(0.3, 0.01, 2.0, rng), 0.5, 1.0);
  EXPECT_DOUBLE_EQ(clamp_width(ray), 2.0 * ray.half_v);
  EXPECT_DOUBLE_EQ(w_aspect(oblique), 0.5 / oblique.half_v);
}

// A pinhole camera written out from docs/render.md (no Camera: this test links the kernels only):
// image point (x, y) in pixels looks along D(x, y) = F d + R sx + U sy, sx = (x / W - 1/2) view_x,
// sy = (1/2 - y / H) view_y, F, R, U in a random orientation of space.
struct Pinhole {
  Vec3 eye, forward, right, up;
  double distance = 1.0, view_x = 0.8, view_y = 0.6;
  int width = 320, height = 240;

  Vec3 direction(double x, double y) const {
    return forward * distance + right * ((x / width - 0.5) * view_x) +
           up * ((0.5 - y / height) * view_y);
  }
  // Where the ray through (x, y) meets the plane through p with normal n: the exact map.
  Vec3 on_plane(double x, double y, const Vec3& p, const Vec3& n) const {
    const Vec3 d = direction(x, y);
    return eye + d * (dot(p - eye, n) / dot(d, n));
  }
};

Pinhole random_pinhole(std::mt19937_64& rng) {
  Pinhole c;
  c.eye = random_unit(rng) * 2.0;
  c.forward = random_unit(rng);
  c.right = any_perpendicular(c.forward, rng);
  c.up = cross(c.right, c.forward);
  return c;
}

// The pixel (x, y)'s footprint on a plane seen at incidence phi, `s` from the eye.
struct PixelScene {
  Pinhole camera;
  Footprint f;
  Vec3 ray_dx, ray_dy;
};
PixelScene pixel_scene(double x, double y, double phi, double s, std::mt19937_64& rng) {
  PixelScene p;
  p.camera = random_pinhole(rng);
  const Vec3 d = p.camera.direction(x, y);
  const Vec3 r = normalize(d);
  const Vec3 tangent = any_perpendicular(r, rng);
  Footprint& f = p.f;
  f.eye = p.camera.eye;
  f.ray_direction = r;
  f.distance = s;
  f.hit = f.eye + r * s;
  f.normal = normalize(-r * std::cos(phi) + tangent * std::sin(phi));
  f.camera_right = p.camera.right;
  f.camera_up = p.camera.up;
  f.cone = pixel_cone(0.0025);
  f.entry = s;
  f.exit = s + 0.5;
  p.ray_dx = p.camera.right * (p.camera.view_x / p.camera.width / length(d));
  p.ray_dy = p.camera.up * (-p.camera.view_y / p.camera.height / length(d));
  return p;
}

// The pixel kernel's axes are the camera map's derivatives on the plane at the pixel centre, times
// the filter's radius: checked against central differences of the exact map (ray meets plane).
TEST(PixelBox, AxesAreTheDerivativesOfTheCameraMapOntoTheTangentPlane) {
  std::mt19937_64 rng(41);
  for (const double phi : {0.0, 0.4, 1.0, 1.45}) {
    for (const Weight weight : {Weight::box, Weight::bartlett, Weight::gaussian}) {
      const double x = 123.5, y = 57.5;
      const PixelScene p = pixel_scene(x, y, phi, 3.0, rng);
      const Box box = pixel_box(p.f, p.ray_dx, p.ray_dy, weight, 0.0, 1.0);
      const double h = 1e-3, radius = pixel_filter_radius(weight);
      const Vec3 qx = (p.camera.on_plane(x + h, y, p.f.hit, p.f.normal) -
                       p.camera.on_plane(x - h, y, p.f.hit, p.f.normal)) /
                      (2 * h);
      const Vec3 qy = (p.camera.on_plane(x, y + h, p.f.hit, p.f.normal) -
                       p.camera.on_plane(x, y - h, p.f.hit, p.f.normal)) /
                      (2 * h);
      const double scale = length(qx) + length(qy);
      EXPECT_LT(length(box.u * box.half_u - qx * radius), 1e-7 * scale) << phi;
      EXPECT_LT(length(box.v * box.half_v - qy * radius), 1e-7 * scale) << phi;
      EXPECT_NEAR(dot(box.u, p.f.normal), 0.0, 1e-12);
      EXPECT_NEAR(dot(box.v, p.f.normal), 0.0, 1e-12);
      EXPECT_NEAR(dot(box.center - p.f.hit, p.f.normal), 0.0, 1e-12);  // depth 0: the surface
      EXPECT_EQ(box.half_w, 0.0);
      EXPECT_FALSE(box.bounded);
    }
  }
}

// The renderer builds a packet's eight pixel kernels at once (pixel_boxes): each lane in the mask
// must be pixel_box of its own footprint, bit for bit, whatever the other lanes hold (here NaN
// outside the mask), at any incidence up to grazing, with depth cut at the exit, and where an
// axis of the Jacobian has no length (its direction then comes from the camera, lane by lane).
TEST(PixelBox, EightLanesAtOnceAreEachLanesPixelBox) {
  std::mt19937_64 rng(47);
  std::uniform_real_distribution<double> incidence(0.0, 1.57), distance(0.5, 50.0);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  int fallbacks = 0, grazing = 0;
  for (int round = 0; round < 40; ++round) {
    const Weight weight = round % 3 == 0 ? Weight::box : round % 3 == 1 ? Weight::bartlett
                                                                          : Weight::gaussian;
    const double depth = round % 2 == 0 ? 0.0 : 0.3;
    const unsigned mask = round % 4 == 3 ? 0b10111011u : 0xffu;
    alignas(32) double direction[3][8], normal[3][8], hit[3][8], dx[3][8], dy[3][8];
    alignas(32) double dist[8], entry[8], exit[8];
    std::vector<PixelScene> scenes;
    for (int k = 0; k < 8; ++k) {
      // Lane 7 of every other round within the grazing floor (cos phi < 1/1024).
      const double phi = k == 7 && round % 2 == 0 ? 1.5705 : incidence(rng);
      PixelScene p = pixel_scene(10.5 + 37 * k, 20.5 + 23 * k, phi, distance(rng), rng);
      p.f.exit = p.f.entry + (k % 3 == 0 ? 0.1 : 2.0);  // the depth cut at the exit, or not
      if (round % 5 == 1 && k == 2) p.ray_dx = Vec3{};   // no x axis: U from the camera
      if (round % 5 == 1 && k == 5) p.ray_dy = Vec3{};   // no y axis: V across U
      scenes.push_back(p);
      const bool in = (mask >> k & 1) != 0;
      const auto put = [&](double (&lanes)[3][8], const Vec3& a) {
        lanes[0][k] = in ? a.x : nan, lanes[1][k] = in ? a.y : nan, lanes[2][k] = in ? a.z : nan;
      };
      put(direction, p.f.ray_direction);
      put(normal, p.f.normal);
      put(hit, p.f.hit);
      put(dx, p.ray_dx);
      put(dy, p.ray_dy);
      dist[k] = in ? p.f.distance : nan;
      entry[k] = in ? p.f.entry : nan;
      exit[k] = in ? p.f.exit : nan;
    }
    BoxLanes out;
    pixel_boxes({direction, normal, hit, dist, entry, exit, dx, dy, scenes[0].f.camera_right,
                 scenes[0].f.camera_up},
                mask, weight, depth, 1.0, out);
    for (int k = 0; k < 8; ++k) {
      if ((mask >> k & 1) == 0) continue;
      PixelScene p = scenes[std::size_t(k)];
      p.f.camera_right = scenes[0].f.camera_right;
      p.f.camera_up = scenes[0].f.camera_up;
      const Box one = pixel_box(p.f, p.ray_dx, p.ray_dy, weight, depth, 1.0);
      const Box lane = out.box(k);
      ASSERT_TRUE(same_bits(lane.center, one.center)) << round << " lane " << k;
      ASSERT_TRUE(same_bits(lane.u, one.u)) << round << " lane " << k;
      ASSERT_TRUE(same_bits(lane.v, one.v)) << round << " lane " << k;
      ASSERT_TRUE(same_bits(lane.w, one.w)) << round << " lane " << k;
      ASSERT_TRUE(same_bits(lane.half_u, one.half_u)) << round << " lane " << k;
      ASSERT_TRUE(same_bits(lane.half_v, one.half_v)) << round << " lane " << k;
      ASSERT_TRUE(same_bits(lane.half_w, one.half_w)) << round << " lane " << k;
      ASSERT_EQ(lane.bounded, one.bounded) << round << " lane " << k;
      EXPECT_NEAR(length(lane.u), 1.0, 1e-12);
      EXPECT_NEAR(length(lane.v), 1.0, 1e-12);
      if (!lane.bounded) {  // a floored cosine leaves the tangent plane (docs/kernels.md)
        EXPECT_NEAR(dot(lane.u, p.f.normal), 0.0, 1e-12);
        EXPECT_NEAR(dot(lane.v, p.f.normal), 0.0, 1e-12);
      }
      EXPECT_DOUBLE_EQ(lane.half_w, 0.5 * std::min(depth, p.f.exit - p.f.entry));
      fallbacks += p.ray_dx == Vec3{} || p.ray_dy == Vec3{};
      grazing += lane.bounded;
    }
  }
  EXPECT_GT(fallbacks, 0);
  EXPECT_GT(grazing, 0);
}

TEST(PixelBox, TheFilterRadiusIsHalfAPixelForTheBoxAndOneForBartlettAndGaussian) {
  EXPECT_EQ(pixel_filter_radius(Weight::box), 0.5);
  EXPECT_EQ(pixel_filter_radius(Weight::bartlett), 1.0);
  EXPECT_EQ(pixel_filter_radius(Weight::gaussian), 1.0);
}

// The third axis runs along the ray from P_h, min(depth, exit - entry) long, as K_ray's.
TEST(PixelBox, DepthRunsAlongTheRayAndStopsAtTheExit) {
  std::mt19937_64 rng(43);
  const PixelScene p = pixel_scene(10.5, 200.5, 0.7, 2.0, rng);
  const Box inside = pixel_box(p.f, p.ray_dx, p.ray_dy, Weight::box, 0.2, 1.0);
  EXPECT_NEAR(length(inside.w - p.f.ray_direction), 0.0, 1e-12);
  EXPECT_DOUBLE_EQ(inside.half_w, 0.1);
  const Box surface = pixel_box(p.f, p.ray_dx, p.ray_dy, Weight::box, 0.0, 1.0);
  EXPECT_NEAR(length(inside.center - (surface.center + p.f.ray_direction * 0.1)), 0.0, 1e-12);
  const Box cut = pixel_box(p.f, p.ray_dx, p.ray_dy, Weight::box, 2.0, 1.0);
  EXPECT_DOUBLE_EQ(cut.half_w, 0.25);  // the exit is 0.5 past the entry
  // `spread` scales the footprint across the surface, not along the ray.
  const Box spread = pixel_box(p.f, p.ray_dx, p.ray_dy, Weight::box, 0.2, 2.0);
  EXPECT_DOUBLE_EQ(spread.half_u, 2.0 * inside.half_u);
  EXPECT_DOUBLE_EQ(spread.half_w, inside.half_w);
}

// Near grazing the map's factor 1 / cos(phi) is floored as K_surf's grazing rule floors its
// cosines: finite, flagged.
TEST(PixelBox, GrazingIsBoundedAndFinite) {
  std::mt19937_64 rng(47);
  for (const double phi : {kPi / 2 - 1e-4, kPi / 2, kPi / 2 + 1e-3}) {
    const PixelScene p = pixel_scene(160.5, 120.5, phi, 5.0, rng);
    const Box box = pixel_box(p.f, p.ray_dx, p.ray_dy, Weight::gaussian, 0.1, 1.0);
    EXPECT_TRUE(box.bounded) << phi;
    EXPECT_TRUE(std::isfinite(box.half_u) && std::isfinite(box.half_v)) << phi;
    EXPECT_TRUE(std::isfinite(box.center.x + box.u.x + box.v.x + box.w.x)) << phi;
  }
}

// The centroid of the pixel's exact footprint on the plane: the filter's weighted mean of the
// camera map (ray meets plane) over the filter's support, by 8-point Gauss per axis (the map is
// smooth over a pixel: converged far below the figures tested).
Vec3 exact_centroid(const PixelScene& p, double x, double y, Weight weight) {
  const double radius = pixel_filter_radius(weight);
  auto integrand = [&](std::span<const Vec3> uvw, std::span<Rgb> out) {
    for (std::size_t i = 0; i < uvw.size(); ++i) {
      const Vec3 q = p.camera.on_plane(x + radius * uvw[i].x, y + radius * uvw[i].y, p.f.hit,
                                       p.f.normal);
      out[i] = Rgb{q.x, q.y, q.z};
    }
  };
  // Bartlett: split at its kink, so each half is a polynomial weight the rule integrates exactly.
  const Rgb c = integrate_gauss(integrand, weight, GaussParams{8, has_kink(weight)}).value;
  return {c.r, c.g, c.b};
}

// The kernel's centre is the exact footprint's centroid to fourth order: the perspective moves the
// centroid off P_h by a second-order term, which the kernel puts back.
TEST(PixelBox, CentreIsTheExactFootprintsCentroid) {
  std::mt19937_64 rng(59);
  for (const double phi : {0.3, 0.9, 1.3}) {
    for (const Weight weight : {Weight::box, Weight::bartlett, Weight::gaussian}) {
      const double x = 301.5, y = 12.5;  // off-centre, where the perspective bends the footprint
      const PixelScene p = pixel_scene(x, y, phi, 3.0, rng);
      const Box box = pixel_box(p.f, p.ray_dx, p.ray_dy, weight, 0.0, 1.0);
      const Vec3 exact = exact_centroid(p, x, y, weight);
      const double off = length(p.f.hit - exact), error = length(box.center - exact);
      EXPECT_GT(off, 1e-9) << phi;  // the second-order term the kernel must correct is there
      EXPECT_LT(error, 1e-3 * off) << phi << " off " << off << " error " << error;
    }
  }
}

// The n-point Gauss-Legendre rule on [-1, 1] in double, for any n (the library's stops at 8):
// Newton's method on the Legendre polynomial from the usual first guesses.
struct Legendre {
  std::vector<double> nodes, weights;
};
Legendre legendre(int n) {
  Legendre rule;
  for (int i = 0; i < n; ++i) {
    double z = std::cos(kPi * (i + 0.75) / (n + 0.5)), derivative = 0.0;
    for (int step = 0; step < 100; ++step) {
      double p1 = 1.0, p2 = 0.0;
      for (int j = 1; j <= n; ++j) {
        const double p3 = p2;
        p2 = p1;
        p1 = ((2.0 * j - 1.0) * z * p2 - (j - 1.0) * p3) / j;
      }
      derivative = n * (z * p1 - p2) / (z * z - 1.0);
      const double previous = z;
      z = previous - p1 / derivative;
      if (std::abs(z - previous) <= 1e-16) break;
    }
    rule.nodes.push_back(-z);
    rule.weights.push_back(2.0 / ((1.0 - z * z) * derivative * derivative));
  }
  return rule;
}

// What a supersample with the pixel filter converges to, for a texture linear in space, on a
// plane: the filter's weighted mean, over its support in image coordinates, of the texture at the
// exact hit of each image point's ray, here of the hit's offset from P_h (the texture is linear,
// so its mean is its value there). In double by an `n` x `n` product Gauss-Legendre rule of the
// exact projective map: n points an axis over [-1, 1] box coordinates (the box filter, the
// pixel's square, uniform: supersampling's), the weight folded in; Bartlett's tent in two halves
// of n / 2 points, so that no panel straddles its kink. The integrand is analytic over the
// pixel, so the rule is converged to rounding (the test checks n = 64 against n = 48).
Vec3 exact_mean_offset(const PixelScene& p, double x, double y, Weight weight, int n) {
  std::vector<double> t, a;
  if (weight == Weight::bartlett) {
    const Legendre half = legendre(n / 2);
    for (int side : {-1, 1})
      for (std::size_t i = 0; i < half.nodes.size(); ++i) {
        const double ti = 0.5 * (half.nodes[i] + 1.0) * side;
        t.push_back(ti);
        a.push_back(0.5 * half.weights[i] * weight_1d(weight, ti));
      }
  } else {
    const Legendre rule = legendre(n);
    for (std::size_t i = 0; i < rule.nodes.size(); ++i) {
      t.push_back(rule.nodes[i]);
      a.push_back(rule.weights[i] * weight_1d(weight, rule.nodes[i]));
    }
  }
  const double radius = pixel_filter_radius(weight);
  double total = 0.0;
  Vec3 sum{};
  for (std::size_t i = 0; i < t.size(); ++i)
    for (std::size_t j = 0; j < t.size(); ++j) {
      const Vec3 q = p.camera.on_plane(x + radius * t[i], y + radius * t[j], p.f.hit, p.f.normal);
      sum += (q - p.f.hit) * (a[i] * a[j]);
      total += a[i] * a[j];
    }
  return sum / total;
}

// A texture linear in space (issue 14): on a plane, Gauss-2 over the pixel kernel must be what
// supersampling converges to, exactly (to rounding: 1e-12 of the texture's change across the
// footprint), for every weight, at incidences from normal to 86 degrees and off-axis pixels up to
// the frame's corners. The reference is the exact projective map's filter mean in double
// (exact_mean_offset), not the kernel's own centre: a symmetric box centred anywhere passes
// against texture(box.center). Gauss over the kernel is evaluated as the renderer evaluates a
// flat pixel kernel: pixel_box, the box as a NodeFrame (its centre and half axes, the node
// formed as origin + a u + b v + c w), FixedRule::gauss_flat's nodes and integral, and
// integrate_gauss_flat; with depth, along the ray too (FixedRule::gauss, integrate_gauss), the
// pixel's mean moved half_w along the ray. Measured: within 1e-13 of the change; the kernel centred
// on the second-order centroid alone (what the code had before; kCentroidSeriesTerms = 1) erred by
// up to 4e-11 of it at normal incidence (off-axis pixels), 1.2e-8 at 69 degrees and 2.7e-6 at 86,
// and fails here; one centred at P_h by 3e-10 to 5e-3.
TEST(PixelBox, GaussTwoIsExactForATextureLinearInSpace) {
  std::mt19937_64 rng(53);
  const Vec3 gr{0.3, -1.1, 0.7}, gg{-0.2, 0.4, 0.9}, gb{1.3, 0.05, -0.6};
  auto texture = [&](const Vec3& p) {
    return Rgb{0.5 + dot(gr, p), 0.25 + dot(gg, p), -0.1 + dot(gb, p)};
  };
  auto channels = [](const Rgb& c) { return std::array<double, 3>{c.r, c.g, c.b}; };
  const std::array<double, 3> gradient{length(gr), length(gg), length(gb)};
  const GaussParams two{2, false};
  double worst = 0.0, worst_first_order = 1e300;
  int cases = 0;
  for (const Weight weight : {Weight::box, Weight::bartlett, Weight::gaussian}) {
    const FixedRule flat = FixedRule::gauss_flat(weight, two), full = FixedRule::gauss(weight, two);
    EXPECT_EQ(flat.nodes().size(), 4u);
    EXPECT_EQ(full.nodes().size(), 8u);
    for (const double phi : {0.0, 0.6, 1.2, 1.45, 1.5}) {
      for (const auto& [x, y] : std::vector<std::pair<double, double>>{
               {160.5, 120.5}, {77.5, 33.5}, {3.5, 4.5}, {316.5, 236.5}}) {
        for (const double depth : {0.0, 0.3}) {
          const PixelScene p = pixel_scene(x, y, phi, 4.0, rng);
          // The series behind the kernel's centre is exact while R |g_x| and R |g_y| are at
          // most kCentroidSeriesCap (kernel.h): g = (D_x . N) / (D . N) from the camera itself.
          const Vec3 d = p.camera.direction(x, y);
          const double radius = pixel_filter_radius(weight);
          const double gx = dot(p.camera.right * (p.camera.view_x / p.camera.width), p.f.normal) /
                            dot(d, p.f.normal);
          const double gy = dot(p.camera.up * (-p.camera.view_y / p.camera.height), p.f.normal) /
                            dot(d, p.f.normal);
          ASSERT_LE(radius * std::max(std::abs(gx), std::abs(gy)), kCentroidSeriesCap) << phi;
          const Box box = pixel_box(p.f, p.ray_dx, p.ray_dy, weight, depth, 1.0);
          // The renderer's NodeFrame (object_frame: an unrotated body) and frame_point.
          const Vec3 origin = box.center, fa = box.u * box.half_u, fb = box.v * box.half_v,
                     fc = box.w * box.half_w;
          const auto at = [&](const Vec3& uvw) {
            return texture(origin + fa * uvw.x + fb * uvw.y + fc * uvw.z);
          };
          auto integrand = [&](std::span<const Vec3> uvw, std::span<Rgb> out) {
            for (std::size_t i = 0; i < uvw.size(); ++i) out[i] = at(uvw[i]);
          };
          const FixedRule& rule = depth == 0.0 ? flat : full;
          std::vector<Rgb> values;
          for (const Vec3& node : rule.nodes()) values.push_back(at(node));
          const Rgb gathered = rule.integral(values.data());
          const QuadratureResult one = depth == 0.0 ? integrate_gauss_flat(integrand, weight, two)
                                                    : integrate_gauss(integrand, weight, two);
          EXPECT_EQ(one.evaluations, depth == 0.0 ? 4 : 8);
          // The pixel's value: the exact mean, and with depth its footprint moved half_w =
          // min(depth, exit - entry) / 2 along the ray (the kernel's third axis).
          const double half_w = 0.5 * std::min(depth, p.f.exit - p.f.entry);
          const Vec3 offset = exact_mean_offset(p, x, y, weight, 64);
          EXPECT_LT(length(offset - exact_mean_offset(p, x, y, weight, 48)),
                    1e-13 * (box.half_u + box.half_v))
              << "the reference is not converged";
          const Rgb pixel = texture(p.f.hit + offset + p.f.ray_direction * half_w);
          const Rgb first_order = texture(p.f.hit + p.f.ray_direction * half_w);
          const auto want = channels(pixel), got = channels(gathered), alone = channels(one.value),
                     centre = channels(texture(box.center)), p_h = channels(first_order);
          for (std::size_t c = 0; c < 3; ++c) {
            // The texture's change across the footprint: its gradient times the half extents.
            const double scale = gradient[c] * (box.half_u + box.half_v + half_w);
            EXPECT_LE(std::abs(got[c] - want[c]), 1e-12 * scale)
                << phi << " " << x << "," << y << " weight " << int(weight) << " depth " << depth;
            EXPECT_LE(std::abs(alone[c] - want[c]), 1e-12 * scale) << phi << " " << depth;
            EXPECT_NEAR(alone[c], centre[c], 1e-12) << phi << " " << depth;
            worst = std::max(worst, std::abs(got[c] - want[c]) / scale);
            if (phi > 0.0)
              worst_first_order = std::min(worst_first_order, std::abs(p_h[c] - want[c]) / scale);
          }
          ++cases;
        }
      }
    }
  }
  std::printf(
      "linear texture, Gauss-2 over the pixel kernel: within %.2g of the change across the "
      "footprint (a kernel centred at P_h: at least %.2g)\n",
      worst, worst_first_order);
  EXPECT_EQ(cases, 120);
}

}  // namespace
}  // namespace solidfarm
