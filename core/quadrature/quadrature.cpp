// Gauss-Legendre rules and the tabulated axis rules of paper section 3 (docs/quadrature.md).
#include "core/quadrature/quadrature.h"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace solidfarm {

namespace {

// P_n(x) and P_n'(x) by the three-term recurrence.
void legendre(int n, double x, double& p, double& dp) {
  double p0 = 1.0, p1 = x;
  for (int k = 2; k <= n; ++k) {
    const double p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
    p0 = p1;
    p1 = p2;
  }
  p = n == 0 ? 1.0 : p1;
  dp = n == 0 ? 0.0 : n * (x * p1 - p0) / (x * x - 1.0);
}

GaussRule make_gauss_rule(int n) {
  GaussRule rule;
  rule.order = n;
  for (int i = 0; i < n; ++i) {
    // Tricomi's estimate of the i-th root from the top, then Newton to convergence.
    double x = std::cos(std::numbers::pi * (i + 0.75) / (n + 0.5));
    double p = 0.0, dp = 1.0;
    for (int iteration = 0; iteration < 100; ++iteration) {
      legendre(n, x, p, dp);
      const double step = p / dp;
      x -= step;
      if (std::abs(step) <= 1e-17) break;
    }
    legendre(n, x, p, dp);
    // Ascending order: the i-th root from the top goes to slot n-1-i.
    rule.nodes[n - 1 - i] = x;
    rule.weights[n - 1 - i] = 2.0 / ((1.0 - x * x) * dp * dp);
  }
  // The rule is symmetric: force it exactly, so odd integrands give exactly 0.
  for (int i = 0; i < n / 2; ++i) {
    const double node = 0.5 * (rule.nodes[n - 1 - i] - rule.nodes[i]);
    const double weight = 0.5 * (rule.weights[n - 1 - i] + rule.weights[i]);
    rule.nodes[i] = -node;
    rule.nodes[n - 1 - i] = node;
    rule.weights[i] = rule.weights[n - 1 - i] = weight;
  }
  if (n % 2 == 1) rule.nodes[n / 2] = 0.0;
  return rule;
}

void check_order(int order) {
  if (order < 1 || order > kMaxGaussOrder)
    throw std::invalid_argument("Gauss-Legendre order " + std::to_string(order) +
                                " is outside 1.." + std::to_string(kMaxGaussOrder));
}

// The integral of F(t) t^k over [-1, 1] by 8-point Gauss on 64 panels each side of 0: exact to
// rounding for the tent and far below it for the Gaussian.
double weight_moment(const GaussRule& rule, Weight weight, int k) {
  constexpr int kPanels = 64;
  double moment = 0.0;
  for (int p = -kPanels; p < kPanels; ++p) {
    const double a = double(p) / kPanels, h = 1.0 / kPanels;
    for (int i = 0; i < rule.order; ++i) {
      const double t = a + 0.5 * h * (rule.nodes[i] + 1.0);
      moment += 0.5 * h * rule.weights[i] * weight_1d(weight, t) * std::pow(t, k);
    }
  }
  return moment;
}

// The 3-point Gauss rule for the weight F itself: nodes 0 and +-x, exact for F times any quintic.
// F is even with unit mass, so the rule follows from its second and fourth moments alone.
detail::AxisRule weighted_gauss3(const GaussRule& eight, Weight weight) {
  const double m0 = weight_moment(eight, weight, 0), m2 = weight_moment(eight, weight, 2),
               m4 = weight_moment(eight, weight, 4);
  const double x = std::sqrt(m4 / m2), outer = m2 * m2 / (2.0 * m4);
  detail::AxisRule axis;
  axis.count = 3;
  axis.t = {-x, 0.0, x};
  axis.a = {outer, m0 - 2.0 * outer, outer};
  axis.sum = m0;
  return axis;
}

struct Tables {
  GaussRule rules[kMaxGaussOrder];
  detail::AxisRule axes[3][2][kMaxGaussOrder];  // [weight][split][order - 1]
  detail::AxisRule weighted3[3];

  Tables() {
    for (int n = 1; n <= kMaxGaussOrder; ++n) rules[n - 1] = make_gauss_rule(n);
    for (const Weight weight : {Weight::box, Weight::bartlett, Weight::gaussian})
      weighted3[int(weight)] = weighted_gauss3(rules[kMaxGaussOrder - 1], weight);
    for (const Weight weight : {Weight::box, Weight::bartlett, Weight::gaussian}) {
      for (int split = 0; split < 2; ++split) {
        for (int n = 1; n <= kMaxGaussOrder; ++n) {
          const GaussRule& rule = rules[n - 1];
          detail::AxisRule& axis = axes[int(weight)][split][n - 1];
          axis.count = split ? 2 * n : n;
          for (int i = 0; i < axis.count; ++i) {
            // Split: the rule mapped onto [-1, 0] and onto [0, 1], each at half the weight.
            const int k = split ? i % n : i;
            const double t = split ? 0.5 * (rule.nodes[k] + (i < n ? -1.0 : 1.0)) : rule.nodes[k];
            const double w = split ? 0.5 * rule.weights[k] : rule.weights[k];
            axis.t[i] = t;
            axis.a[i] = w * weight_1d(weight, t);
            axis.sum += axis.a[i];
          }
        }
      }
    }
  }
};

const Tables& tables() {
  static const Tables instance;
  return instance;
}

}  // namespace

const GaussRule& gauss_legendre(int order) {
  check_order(order);
  return tables().rules[order - 1];
}

long adaptive_minimum_evaluations(double w_aspect) {
  return w_aspect <= kThinRatio ? 75 : 125;
}

namespace detail {

const AxisRule& gauss_axis(Weight weight, const GaussParams& params) {
  check_order(params.order);
  return tables().axes[int(weight)][params.split_kink ? 1 : 0][params.order - 1];
}

const AxisRule& weighted_gauss3(Weight weight) {
  return tables().weighted3[int(weight)];
}

void product_sum(const AxisView& au, const AxisView& av, const AxisView& aw, int i0, int i1,
                 const Rgb* c, Rgb& sum) {
  for (int i = i0; i < i1; ++i) {
    Rgb plane_sum;
    for (int j = 0; j < av.count; ++j) {
      Rgb line;
      for (int k = 0; k < aw.count; ++k) line += *c++ * aw.a[k];
      plane_sum += line * av.a[j];
    }
    sum += plane_sum * au.a[i];
  }
}

Rgb product_normalised(const Rgb& sum, const AxisView& au, const AxisView& av, const AxisView& aw) {
  return sum * (1.0 / (au.sum * av.sum * aw.sum));
}

Rgb radon_sum(const Rgb* colour) {
  const RadonRule& rule = radon_rule();
  Rgb sum;
  for (int i = 0; i < kRadonPoints; ++i) sum += colour[i] * rule.weights[std::size_t(i)];
  return sum;
}

GaussScratch& gauss_scratch() {
  thread_local GaussScratch scratch;
  return scratch;
}

AdaptiveScratch& adaptive_scratch() {
  thread_local AdaptiveScratch scratch;
  return scratch;
}

}  // namespace detail

}  // namespace solidfarm
