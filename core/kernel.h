// The paper's integration volumes (section 2): the surface box K_surf (2.1) and the ray box K_ray
// (2.2), built from a Footprint. Departures from the paper (normal and grazing incidence) are each
// closed in one function here and documented in docs/kernels.md.
//
// CONTRACT: Box and the two builders are used by the renderer.
#pragma once

#include "core/footprint.h"
#include "core/vec.h"

namespace solidfarm {

/// An oriented box: centre, unit axes U V W and half sizes u_o v_o w_o.
struct Box {
  Vec3 center;
  Vec3 u, v, w;
  double half_u = 0.0, half_v = 0.0, half_w = 0.0;
  bool bounded = false;  ///< true when the grazing rule had to bound u_A (theta + phi near 90 degrees)

  /// World point of box coordinates (a, b, c) in [-1,1]^3.
  Vec3 point(double a, double b, double c) const {
    return center + u * (a * half_u) + v * (b * half_v) + w * (c * half_w);
  }
};

/// K_surf, section 2.1: aligned with the tangent plane, `depth` = w_o, `spread` scales u_o and v_o.
Box surface_box(const Footprint& footprint, double depth, double spread);
/// K_ray, section 2.2: aligned with the ray, from the entry point to entry + depth, cut at the exit.
Box ray_box(const Footprint& footprint, double depth, double spread);

}  // namespace solidfarm
