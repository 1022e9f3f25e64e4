// The paper's integration volumes (section 2): the surface box K_surf (2.1) and the ray box K_ray
// (2.2), built from a Footprint. Departures from the paper (normal and grazing incidence) are each
// closed in one function here and documented in docs/kernels.md.
//
// CONTRACT: Box and the two builders are used by the renderer.
#pragma once

#include "core/footprint.h"
#include "core/quadrature/weight.h"
#include "core/vec.h"

namespace solidfarm {

/// An oriented box: centre, unit axes U V W and half sizes u_o v_o w_o.
struct Box {
  Vec3 center;
  Vec3 u, v, w;
  double half_u = 0.0, half_v = 0.0, half_w = 0.0;
  bool bounded =
      false;  ///< true when the grazing rule had to bound u_A (theta + phi near 90 degrees)

  /// World point of box coordinates (a, b, c) in [-1,1]^3.
  Vec3 point(double a, double b, double c) const {
    return center + u * (a * half_u) + v * (b * half_v) + w * (c * half_w);
  }
};

/// K_surf, section 2.1: aligned with the tangent plane, `depth` = w_o, `spread` scales u_o and v_o.
Box surface_box(const Footprint& footprint, double depth, double spread);
/// K_ray, section 2.2: aligned with the ray, from the entry point to entry + depth, cut at the
/// exit.
Box ray_box(const Footprint& footprint, double depth, double spread);

/// The pixel's own footprint (`kernel = "pixel"`, docs/kernels.md): the pixel filter's support in
/// image coordinates mapped onto the tangent plane at P_h through the camera, to first order (the
/// map's Jacobian at the pixel centre), so that the normalised integral over box coordinates
/// [-1, 1]^2 with the 1-d weight is the pixel filter's average of the texture over that footprint.
/// Its centre is the exact footprint's centroid on the tangent plane (the filter's mean of the
/// projective map), not P_h itself: to rounding while R |g_x| and R |g_y| (R the filter's radius
/// in pixels, g_x = (ray_dx . N) / (r . N)) are at most kCentroidSeriesCap; past it, near a
/// horizon, a continuous approximation of it (docs/kernels.md, "The pixel kernel").
/// `ray_dx`, `ray_dy`: the derivatives of the ray direction through image point (x, y) per pixel,
/// taken before normalising and divided by that direction's length (Camera::image_derivatives).
/// U and V are the unit images of the image's x and y axes: a parallelogram, not orthogonal in
/// general. W runs along the ray from P_h, as K_ray's does: min(depth, exit - entry) long.
/// `bounded`: the ray met the plane within kGrazingFloor of grazing, where the map was bounded.
Box pixel_box(const Footprint& footprint, const Vec3& ray_dx, const Vec3& ray_dy, Weight weight,
              double depth, double spread);
/// Eight pixels' footprints side by side for pixel_boxes, one array of eight a coordinate, as a
/// packet of rays and their hits hold them (RayPacket, HitPacket), each array 32-byte aligned
/// (they are read as vectors). The ray directions and normals are unit, as Footprint's; `dx`,
/// `dy` are each lane's ray_dx and ray_dy.
struct PixelFootprints {
  const double (*direction)[8];  ///< [3][8]
  const double (*normal)[8];     ///< [3][8]
  const double (*hit)[8];        ///< [3][8], P_h
  const double* distance;        ///< [8], d_h
  const double* entry;           ///< [8], where the ray enters the body (K_ray's third axis)
  const double* exit;            ///< [8], and where it leaves it
  const double (*dx)[8];         ///< [3][8]
  const double (*dy)[8];         ///< [3][8]
  Vec3 camera_right, camera_up;  ///< for a lane whose Jacobian has a zero axis (pixel_box)
};
/// Eight Boxes side by side: pixel_boxes' answer; box(k) gives lane k.
struct BoxLanes {
  alignas(32) double center[3][8];
  alignas(32) double u[3][8];
  alignas(32) double v[3][8];
  alignas(32) double w[3][8];
  alignas(32) double half_u[8];
  alignas(32) double half_v[8];
  alignas(32) double half_w[8];
  bool bounded[8];

  Box box(int k) const {
    return Box{{center[0][k], center[1][k], center[2][k]},
               {u[0][k], u[1][k], u[2][k]},
               {v[0][k], v[1][k], v[2][k]},
               {w[0][k], w[1][k], w[2][k]},
               half_u[k],
               half_v[k],
               half_w[k],
               bounded[k]};
  }
};
/// pixel_box for the lanes of `in` in the mask `lanes` (bit k for lane k), four to a vector (the
/// renderer's packets): lane k of `out` is pixel_box of lane k's footprint, bit for bit (pixel_box
/// is this with one lane). The other lanes are computed too, from whatever numbers they hold,
/// and give boxes of no meaning.
void pixel_boxes(const PixelFootprints& in, unsigned lanes, Weight weight, double depth,
                 double spread, BoxLanes& out);
/// The pixel kernel's centroid series (pixel_boxes): its terms up to degree
/// 2 kCentroidSeriesTerms - 1 = 11 in R g_x and R g_y, exact to rounding while each is at most
/// kCentroidSeriesCap: the remainder is below E|a| (2 cap)^(2 terms + 1) / (1 - (2 cap)^2), at
/// most 6e-13 of the footprint's half extents R (|q_x| + |q_y|). The cap is passed (at 320
/// pixels across a 0.8 window) only past 88.8 degrees of incidence for the box filter, 87.6 for
/// the others, next to a horizon; there the higher terms are held at the cap.
inline constexpr int kCentroidSeriesTerms = 6;
inline constexpr double kCentroidSeriesCap = 0.06;
/// Half the pixel filter's support, in pixels: box 1/2 (the pixel itself), Bartlett 1 (a tent one
/// pixel in radius), Gaussian 1 (sigma = kGaussianSigma = 1/2 pixel, truncated at 2 sigma).
double pixel_filter_radius(Weight weight);
/// The 1-d weight's second moment over box coordinates [-1, 1]: box 1/3, Bartlett 1/6, the
/// truncated Gaussian's variance (0.1934...).
double pixel_filter_second_moment(Weight weight);

/// Below this |N x E| (= sin phi) the eye is taken to look straight down the normal: the paper's
/// cross-product frame has no direction left and the box is aligned with the pixel instead.
inline constexpr double kNormalIncidence = 1e-8;
/// The grazing rule's floor on cos(theta +- phi): u_A and u_B never exceed 1024 d_h sin(theta).
inline constexpr double kGrazingFloor = 1.0 / 1024.0;

/// K_surf's frame U, V, W = N with the incidence angle phi between E (hit to eye) and N.
struct SurfaceFrame {
  Vec3 u, v, w;
  double cos_phi = 1.0, sin_phi = 0.0;
  bool normal_incidence = false;  ///< the pixel-aligned rule chose U and V
};

/// The paper's frame V = N x E / |N x E|, U = N x V / |N x V| (U points away from the eye), or, at
/// normal incidence, U and V from the camera's right and up axes projected onto the tangent plane.
SurfaceFrame surface_frame(const Footprint& footprint);

/// The two halves of the footprint ellipse's major axis, measured from P_h along U.
struct MajorAxis {
  double u_a = 0.0;  ///< far half, d_h sin(theta) / cos(theta + phi)
  double u_b = 0.0;  ///< near half, d_h sin(theta) / cos(theta - phi)
  bool bounded = false;
};

/// u_A and u_B as the paper gives them while theta + phi stays below 90 degrees; the grazing rule
/// floors each cosine at kGrazingFloor, so the result is finite, positive and continuous in phi.
MajorAxis major_axis(double distance, const PixelCone& cone, double cos_phi, double sin_phi);
/// The same for a bare theta (its sine and cosine taken here).
MajorAxis major_axis(double distance, double theta, double cos_phi, double sin_phi);

/// The footprint width the clamp mode uses: the box's longer side across the surface, 2 max(u_o,
/// v_o).
double clamp_width(const Box& box);

/// half_w / min(half_u, half_v): how thin the box is, for integrate_adaptive's choice of w rule.
double w_aspect(const Box& box);

/// Box coordinates (a, b, c) of a world point, the inverse of Box::point (for P_h in point mode).
Vec3 box_coordinates(const Box& box, const Vec3& p);

}  // namespace solidfarm
