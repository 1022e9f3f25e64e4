// The quadrature of paper section 3: the normalised integral of a weighted integrand over [-1,1]^3
// as nested 1-d rules (READING.md points 8-10).
//
// An integrand is any callable  void(std::span<const Vec3> uvw, std::span<Rgb> out)  that writes
// f(uvw[i]) into out[i] for every node of a batch (box coordinates in [-1,1]^3); the renderer's
// integrand maps the nodes into the box and evaluates the texture's batched path. The weight is
// applied here, not by the integrand. Every node passed to the integrand is one texture evaluation,
// counted in `evaluations`.
//
// CONTRACT: the names below are used by the renderer and the benchmarks.
#pragma once

#include <span>

#include "core/color.h"
#include "core/vec.h"
#include "core/weight.h"

namespace solidfarm {

struct QuadratureResult {
  Rgb value;              ///< the normalised weighted integral
  long evaluations = 0;   ///< integrand evaluations (nodes) spent
  bool unresolved = false;  ///< adaptive: stopped on the depth limit or the budget, not the tolerance
};

struct GaussParams {
  int order = 3;            ///< points per axis, 1..8
  bool split_kink = false;  ///< split each axis at 0 (Bartlett's kink): 2 x order points per axis
};

struct AdaptiveParams {
  double tolerance = 1e-3;  ///< bound on the error of the normalised integral, max over channels
  int max_depth = 10;       ///< recursion depth limit of each 1-d adaptive Simpson
  long budget = 20000;      ///< evaluations per pixel
};

// Implemented in this header (templates over the integrand):
//
// template <class F> QuadratureResult integrate_gauss(F&& f, Weight weight, const GaussParams&);
// template <class F> QuadratureResult integrate_adaptive(F&& f, Weight weight,
//                                                        const AdaptiveParams&, double w_aspect);
//   w_aspect = half_w / min(half_u, half_v) of the box: below a stated ratio the w axis is "thin"
//   and gets 3-point Gauss, otherwise adaptive Simpson.

}  // namespace solidfarm
