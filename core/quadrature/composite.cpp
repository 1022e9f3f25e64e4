// The composite Gauss rule of continuous panel width (composite.h; docs/octave.md, "The nodes").
#include "core/quadrature/composite.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace solidfarm {

namespace {

double checked_panels(double panels) {
  if (!(panels <= kMaxPanels))
    throw std::invalid_argument("composite rule: panels must be at most " +
                                std::to_string(kMaxPanels) + ", got " + std::to_string(panels));
  return std::max(panels, 1.0);
}

// Whether `panels` (checked) are the variant's own tabulated Gauss axis: one panel, two with
// split_kink (composite_axis; is_flat_gauss asks the same).
bool is_tabulated_axis(const GaussParams& params, double panels) {
  return panels <= (params.split_kink ? 2.0 : 1.0);
}

}  // namespace

int composite_pieces(double panels, bool split_kink) {
  const double p = checked_panels(panels);
  return split_kink ? 2 * int(std::ceil(0.5 * p)) : 1 + 2 * int(std::ceil(0.5 * (p - 1.0)));
}

int composite_axis_nodes(const GaussParams& params, double panels, bool flat) {
  if (flat) return 1;
  return params.order * composite_pieces(panels, params.split_kink);
}

bool is_flat_gauss(const GaussParams& params, const Panels3& p) {
  return !p.flat[0] && !p.flat[1] && p.flat[2] &&
         is_tabulated_axis(params, checked_panels(p.panels[0])) &&
         is_tabulated_axis(params, checked_panels(p.panels[1]));
}

bool is_gauss(const GaussParams& params, const Panels3& p) {
  return !p.flat[0] && !p.flat[1] && !p.flat[2] &&
         is_tabulated_axis(params, checked_panels(p.panels[0])) &&
         is_tabulated_axis(params, checked_panels(p.panels[1])) &&
         is_tabulated_axis(params, checked_panels(p.panels[2]));
}

long composite_nodes(const GaussParams& params, const Panels3& p) {
  long n = 1;
  for (int k = 0; k < 3; ++k) n *= composite_axis_nodes(params, p.panels[k], p.flat[k]);
  return n;
}

CompositeAxis composite_axis(Weight weight, const GaussParams& params, double panels, bool flat) {
  const GaussRule& rule = gauss_legendre(params.order);
  const double p = checked_panels(panels);
  CompositeAxis axis;
  if (flat) {
    axis.count = 1;
    axis.t[0] = 0.0;
    axis.a[0] = axis.sum = 1.0;
    return axis;
  }
  // One panel (two with split_kink): the variant's own Gauss axis, tabulated (quadrature.h).
  if (is_tabulated_axis(params, p)) {
    const detail::AxisRule& gauss = detail::gauss_axis(weight, params);
    axis.count = gauss.count;
    std::copy_n(gauss.t.begin(), gauss.count, axis.t.begin());
    std::copy_n(gauss.a.begin(), gauss.count, axis.a.begin());
    axis.sum = gauss.sum;
    return axis;
  }
  // One piece [lo, hi]: the Gauss rule mapped onto it, each weight times half its width, and F.
  auto piece = [&](double lo, double hi) {
    const double half = 0.5 * (hi - lo), middle = 0.5 * (hi + lo);
    for (int i = 0; i < rule.order; ++i) {
      const double t = middle + half * rule.nodes[i];
      axis.t[axis.count] = t;
      axis.a[axis.count] = half * rule.weights[i] * weight_1d(weight, t);
      ++axis.count;
    }
  };
  const double h = 2.0 / p;
  // Ascending order: the negative side's pieces from -1 inwards, then the positive side's.
  std::array<double, kMaxPieces + 1> edges{};
  int n = 0;
  if (params.split_kink) {
    const int per_side = composite_pieces(p, true) / 2;
    for (int k = per_side; k >= 0; --k) edges[n++] = -std::min(k * h, 1.0);
    for (int k = 1; k <= per_side; ++k) edges[n++] = std::min(k * h, 1.0);
  } else {
    const int pairs = (composite_pieces(p, false) - 1) / 2;
    // With one piece the rule is Gauss over [-1, 1] itself, bit for bit the variant's.
    if (pairs == 0) {
      edges[n++] = -1.0;
      edges[n++] = 1.0;
    } else {
      for (int k = pairs; k >= 0; --k) edges[n++] = -std::min(0.5 * h + k * h, 1.0);
      for (int k = 0; k <= pairs; ++k) edges[n++] = std::min(0.5 * h + k * h, 1.0);
    }
  }
  for (int e = 0; e + 1 < n; ++e) piece(edges[e], edges[e + 1]);
  for (int i = 0; i < axis.count; ++i) axis.sum += axis.a[i];
  return axis;
}

Panels3 octave_panels(const std::array<double, 3>& extent, double frequency,
                      const GaussParams& params, long budget, bool& capped) {
  Panels3 p;
  capped = false;
  for (int k = 0; k < 3; ++k) {
    p.flat[k] = !(extent[k] > 0.0);
    // at_least and at_most, as fmax and fmin: a NaN product (an infinite extent times 0)
    // becomes one panel, never NaN.
    const double wanted =
        at_least(extent[k] * frequency * kOctaveNodesPerWavelength / params.order, 1.0);
    if (!p.flat[k] && wanted > kMaxPanels) capped = true;
    p.panels[k] = p.flat[k] ? 1.0 : at_most(wanted, kMaxPanels);
  }
  // The budget: shrink every axis by the same factor (deterministic steps) until the nodes fit.
  for (int step = 0; composite_nodes(params, p) > budget && step < 64; ++step) {
    bool any = false;
    for (double& panels : p.panels) {
      any |= panels > 1.0;
      panels = std::max(1.0, panels * 0.9);
    }
    capped = true;
    if (!any) break;
  }
  return p;
}

FixedRule FixedRule::product(Weight weight, const GaussParams& params, bool flat) {
  const detail::AxisRule& g = detail::gauss_axis(weight, params);
  FixedRule rule;
  rule.u_ = rule.v_ = rule.w_ = {g.t.data(), g.a.data(), g.count, g.sum};
  if (flat) rule.w_ = detail::kFlatAxis;
  rule.nodes_.resize(std::size_t(rule.u_.count) * std::size_t(rule.v_.count) *
                     std::size_t(rule.w_.count));
  detail::product_nodes(rule.u_, rule.v_, rule.w_, 0, rule.u_.count, rule.nodes_.data());
  return rule;
}

FixedRule FixedRule::gauss(Weight weight, const GaussParams& params) {
  return product(weight, params, false);
}

FixedRule FixedRule::gauss_flat(Weight weight, const GaussParams& params) {
  return product(weight, params, true);
}

FixedRule FixedRule::radon() {
  const detail::RadonRule& radon = detail::radon_rule();
  FixedRule rule;
  rule.radon_ = true;
  rule.nodes_.assign(radon.nodes.begin(), radon.nodes.end());
  return rule;
}

Rgb FixedRule::integral(const Rgb* values) const {
  if (radon_) return detail::radon_sum(values);
  Rgb sum;
  detail::product_sum(u_, v_, w_, 0, u_.count, values, sum);
  return detail::product_normalised(sum, u_, v_, w_);
}

}  // namespace solidfarm
