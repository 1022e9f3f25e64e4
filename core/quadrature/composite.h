// A composite Gauss rule whose panel width varies continuously: the nodes of the octave mode
// (docs/octave.md, "The nodes") and of Gauss over a flat pixel kernel. Not in the paper.
//
// Each axis of [-1, 1]^3 is cut into panels of width h = 2 / panels in box coordinates, tiled from
// the centre: a centre panel [-h/2, h/2] and pairs of panels beside it, the outermost pair clipped
// at +-1 (with `split_kink`, panels [0, h], [h, 2h], ... and their mirror images, so no panel
// straddles Bartlett's kink). Each piece gets the Gauss-`order` rule. When `panels` grows, a new
// outer pair appears with zero width: the nodes and weights, and so the integral of any bounded
// integrand, are continuous in `panels`. At panels <= 1 (<= 2 with split_kink) an axis is the
// variant's Gauss rule over the whole axis, so a box whose every axis has one panel is integrated
// exactly as integrate_gauss integrates it. An axis of zero extent (a flat box) gets one node at 0:
// its n nodes would all be the same point.
//
// Like quadrature.h, the weight is applied here and the result is sum(F f) / sum(F); every node
// handed to the integrand is one evaluation, counted.
#pragma once

#include <array>
#include <cstddef>
#include <span>
#include <vector>

#include "core/color.h"
#include "core/vec.h"
#include "core/quadrature/quadrature.h"
#include "core/quadrature/weight.h"

namespace solidfarm {

/// The most panels an axis gets (the octave mode's cap; beyond it the pixel is `unresolved`).
inline constexpr double kMaxPanels = 32.0;
/// The most pieces an axis of kMaxPanels panels is cut into: a centre piece and 16 pairs (33), or
/// 16 pairs of halves with split_kink (32).
inline constexpr int kMaxPieces = 33;
inline constexpr int kMaxCompositeNodes = kMaxPieces * kMaxGaussOrder;

/// One axis of a composite rule with the weight folded in: a[i] = w_i F(t[i]). Only the first
/// `count` entries are set: the arrays are left uninitialised, built for every pixel.
struct CompositeAxis {
  int count = 0;
  std::array<double, kMaxCompositeNodes> t, a;
  double sum = 0.0;  ///< sum of a
};

/// The axis rule for `panels` (>= 1; values below 1 are taken as 1) panels; `flat`: one node at 0.
/// Throws std::invalid_argument for an order outside 1..8 or panels above kMaxPanels or NaN.
CompositeAxis composite_axis(Weight weight, const GaussParams& params, double panels, bool flat);
/// How many pieces an axis of `panels` panels is cut into: 1 + 2 ceil((panels - 1) / 2), or
/// 2 ceil(panels / 2) with split_kink (panels below 1 taken as 1).
int composite_pieces(double panels, bool split_kink);
/// The nodes composite_axis gives an axis: order x pieces (x 2 split), or 1 when flat.
int composite_axis_nodes(const GaussParams& params, double panels, bool flat);

/// Panels per axis of a box; an axis with flat[k] gets one node whatever its panels.
struct Panels3 {
  std::array<double, 3> panels{1.0, 1.0, 1.0};
  std::array<bool, 3> flat{false, false, false};
};
/// The nodes integrate_composite spends on `p`: the product of the axes' nodes.
long composite_nodes(const GaussParams& params, const Panels3& p);
/// Whether integrate_composite over `p` is integrate_gauss_flat: u and v one panel (two with
/// split_kink: the variant's own tabulated Gauss axis, composite_axis) and w flat. The octave mode
/// then skips building three axes a pixel (the same nodes, weights and bits).
bool is_flat_gauss(const GaussParams& params, const Panels3& p);
/// Whether integrate_composite over `p` is integrate_gauss: every axis one panel (two with
/// split_kink) and none flat. The renderer then gathers the pixel's nodes (FixedRule::gauss).
bool is_gauss(const GaussParams& params, const Panels3& p);

/// The octave mode's nodes per wavelength of the finest octave it keeps, along each axis.
inline constexpr double kOctaveNodesPerWavelength = 2.0;

/// The octave mode's panels (docs/octave.md, "The nodes"): on axis k, extent[k] x frequency x
/// kOctaveNodesPerWavelength / order panels of `order` Gauss points (two nodes per wavelength of
/// the finest kept octave, whatever the order), at least 1 and at most kMaxPanels; an axis of zero
/// extent is flat. If their nodes exceed `budget`, every axis' panels shrink by one factor until
/// they fit or are all 1. `capped` is set when the cap or the budget acted (the pixel is
/// `unresolved`).
Panels3 octave_panels(const std::array<double, 3>& extent, double frequency,
                      const GaussParams& params, long budget, bool& capped);

/// The normalised weighted integral over [-1, 1]^3 by the product of the three composite axes
/// (quadrature.h's product loop, which Gauss uses too).
template <class F>
QuadratureResult integrate_composite(F&& f, Weight weight, const GaussParams& params,
                                     const Panels3& p) {
  const CompositeAxis axes[3] = {composite_axis(weight, params, p.panels[0], p.flat[0]),
                                 composite_axis(weight, params, p.panels[1], p.flat[1]),
                                 composite_axis(weight, params, p.panels[2], p.flat[2])};
  const auto view = [](const CompositeAxis& a) {
    return detail::AxisView{a.t.data(), a.a.data(), a.count, a.sum};
  };
  return detail::integrate_product(f, view(axes[0]), view(axes[1]), view(axes[2]));
}

namespace detail {
/// The flat axis of integrate_gauss_flat and FixedRule: one node at 0 of weight 1.
inline constexpr double kFlatCentre = 0.0, kFlatWhole = 1.0;
inline constexpr AxisView kFlatAxis{&kFlatCentre, &kFlatWhole, 1, 1.0};
}  // namespace detail

/// Gauss over a flat box (the pixel kernel at depth 0, issue 14): the variant's own Gauss axis on
/// u and v and one node on w. The same numbers as integrate_composite over one panel with w flat,
/// so the same bits, without building three axes a pixel.
template <class F>
QuadratureResult integrate_gauss_flat(F&& f, Weight weight, const GaussParams& params) {
  const detail::AxisRule& g = detail::gauss_axis(weight, params);
  const detail::AxisView uv{g.t.data(), g.a.data(), g.count, g.sum};
  return detail::integrate_product(f, uv, uv, detail::kFlatAxis);
}

/// A rule whose nodes are the same for every box: Gauss (integrate_gauss), Gauss over a flat box
/// (integrate_gauss_flat) or Radon's 7 points (integrate_radon). It is split into its nodes and
/// the sum of the integrand's values at them, so that a caller can evaluate the nodes of many
/// boxes in one batch (the renderer does, a few rows of pixels at a time). integral() of the
/// values at nodes() is what its integrator returns, bit for bit: the same nodes in the same order,
/// summed by the same out-of-line functions (detail::product_sum, detail::radon_sum), in one pass
/// where the integrator may take several batches of u-planes (the sum runs in the same order).
class FixedRule {
 public:
  /// integrate_gauss's rule (order^3 nodes, (2 order)^3 split); throws std::invalid_argument for
  /// an order outside 1..8.
  static FixedRule gauss(Weight weight, const GaussParams& params);
  /// integrate_gauss_flat's rule; throws as gauss() does.
  static FixedRule gauss_flat(Weight weight, const GaussParams& params);
  /// integrate_radon's rule.
  static FixedRule radon();

  std::span<const Vec3> nodes() const { return nodes_; }
  /// The normalised integral from the values at nodes(), in their order: nodes().size() of them.
  Rgb integral(const Rgb* values) const;

 private:
  /// The Gauss axis on u and v, and on w too unless `flat` (one node at 0).
  static FixedRule product(Weight weight, const GaussParams& params, bool flat);

  bool radon_ = false;
  detail::AxisView u_{nullptr, nullptr, 0, 0.0}, v_ = u_, w_ = u_;
  std::vector<Vec3> nodes_;
};

}  // namespace solidfarm
