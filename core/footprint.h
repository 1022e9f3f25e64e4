// The footprint: what the renderer knows about one pixel's hit, handed down to the kernels
// (paper section 2; READING.md points 3-7). A plain value; the kernel is built from it in one place.
//
// CONTRACT: used by the renderer (which fills it) and the kernels (which read it).
#pragma once

#include <cmath>
#include <limits>

#include "core/vec.h"

namespace solidfarm {

/// The pixel cone's half-angle theta with its sine and cosine: one value for the whole frame, so
/// the camera takes the trigonometry once and every pixel's kernel reads it (paper 2.1).
struct PixelCone {
  double theta = 0.0;
  double sin_theta = 0.0;
  double cos_theta = 1.0;
};
inline PixelCone pixel_cone(double theta) {
  return {theta, std::sin(theta), std::cos(theta)};
}

struct Footprint {
  Vec3 hit;                 ///< P_h, the pixel centre's ray meets the surface
  Vec3 normal;              ///< N, unit, on the eye's side of the surface
  Vec3 eye;                 ///< the eye position
  Vec3 ray_direction;       ///< unit direction from the eye through the pixel centre
  Vec3 camera_right;        ///< unit camera axes: the pixel's alignment at normal incidence
  Vec3 camera_up;
  double distance = 0.0;    ///< d_h = |P_h - eye|
  PixelCone cone;           ///< pixel cone half-angle theta = atan(max(Delta_x, Delta_y) / d)
  double entry = 0.0;       ///< K_ray: ray parameter (distance from the eye) where it enters the object
  double exit = std::numeric_limits<double>::infinity();  ///< ... and where it leaves it
};

}  // namespace solidfarm
