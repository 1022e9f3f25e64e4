// The quadrature of paper section 3: the normalised integral of a weighted integrand over [-1,1]^3
// as nested 1-d rules (READING.md points 8-10).
//
// An integrand is any callable  void(std::span<const Vec3> uvw, std::span<Rgb> out)  that writes
// f(uvw[i]) into out[i] for every node of a batch (box coordinates in [-1,1]^3); the renderer's
// integrand maps the nodes into the box and evaluates the texture's batched path. The weight is
// applied here, not by the integrand. Every node passed to the integrand is one texture evaluation,
// counted in `evaluations`.
//
// Every rule returns sum(F f) / sum(F) over its own nodes, so a constant integrates to itself
// exactly whatever the weight; docs/quadrature.md explains the choices and the measurements.
// Results depend only on the integrand's values: the same integrand gives the same bits every call.
// The scratch memory is per thread, so an integrand must not itself call these functions.
//
// CONTRACT: the names below are used by the renderer and the benchmarks.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <span>
#include <vector>

#include "core/color.h"
#include "core/vec.h"
#include "core/quadrature/weight.h"

namespace solidfarm {

struct QuadratureResult {
  Rgb value;             ///< the normalised weighted integral
  long evaluations = 0;  ///< integrand evaluations (nodes) spent
  bool unresolved =
      false;  ///< adaptive: stopped on the depth limit or the budget, not the tolerance
  bool coarse = false;  ///< the rule's nodes could not see the texture's detail (cubature.h)
};

/// Which rule `mode = "gauss"` integrates with (job key `rule`).
enum class GaussCubature {
  product,  ///< Gauss-Legendre on each axis: order^3 nodes (order^2 on a flat pixel kernel)
  /// Radon's 7 points of degree 5 on the square (integrate_radon): between Gauss-2 (4 nodes,
  /// degree 3) and Gauss-3 (9 nodes, degree 5); for the flat pixel kernel with the box weight only.
  radon,
};

struct GaussParams {
  int order = 3;            ///< points per axis, 1..8
  bool split_kink = false;  ///< split each axis at 0 (Bartlett's kink): 2 x order points per axis
  GaussCubature cubature = GaussCubature::product;
};

/// The nodes of Radon's rule (integrate_radon).
inline constexpr int kRadonPoints = 7;

/// Which adaptive rule `mode = "adaptive"` runs (job key `rule`).
enum class AdaptiveRule {
  genz_malik,  ///< the resolving rule (core/quadrature/cubature.h): a-priori cells, Genz-Malik
  paper,       ///< the paper's nested adaptive Simpson (integrate_adaptive), kept bit for bit
};

struct AdaptiveParams {
  double tolerance = 1e-3;  ///< bound on the error of the normalised integral, max over channels
  int max_depth = 10;       ///< recursion depth limit of each 1-d adaptive rule
  long budget = 20000;      ///< evaluations per pixel
  AdaptiveRule rule = AdaptiveRule::genz_malik;
};

inline constexpr int kMaxGaussOrder = 8;
/// The w axis is thin, and gets 3-point Gauss, when half_w <= kThinRatio x min(half_u, half_v).
inline constexpr double kThinRatio = 0.5;

/// The n-point Gauss-Legendre rule on [-1, 1], n = 1..8: nodes ascending, computed to double
/// precision by Newton's method on the Legendre polynomial at first use.
struct GaussRule {
  int order = 0;
  std::array<double, kMaxGaussOrder> nodes{}, weights{};
};
/// Throws std::invalid_argument outside 1..8.
const GaussRule& gauss_legendre(int order);

/// The fewest evaluations integrate_adaptive spends: 5 x 5 x 3 = 75 on a thin box, 5^3 otherwise.
long adaptive_minimum_evaluations(double w_aspect);

struct Simpson1dResult {
  double value = 0.0;
  long evaluations = 0;
  bool unresolved = false;  ///< some interval reached max_depth without meeting its tolerance
};

// Implemented in this header (templates over the integrand):
//
// template <class F> QuadratureResult integrate_point(F&& f, const Vec3& uvw);
//   one evaluation at uvw (for point mode: box_coordinates(box, P_h), not the box centre).
// template <class F> QuadratureResult integrate_gauss(F&& f, Weight weight, const GaussParams&);
// template <class F> QuadratureResult integrate_adaptive(F&& f, Weight weight,
//                                                        const AdaptiveParams&, double w_aspect);
//   w_aspect = half_w / min(half_u, half_v) of the box: at or below kThinRatio the w axis is "thin"
//   and gets 3-point Gauss, otherwise adaptive Simpson.
// template <class F> Simpson1dResult adaptive_simpson_1d(F&& f, double a, double b,
//                                                        double tolerance, int max_depth);
//   the 1-d rule that integrate_adaptive nests, for a scalar double(double) f: the integral of f
//   over [a, b] (not normalised) with an absolute `tolerance`.

namespace detail {

/// One axis of a Gauss product rule with the weight folded in: a[i] = w_i F(t[i]).
struct AxisRule {
  int count = 0;
  std::array<double, 2 * kMaxGaussOrder> t{}, a{};
  double sum = 0.0;  ///< sum of a, the rule's own integral of F
};
/// Tabulated at first use for every weight, order and split; throws for an order outside 1..8.
const AxisRule& gauss_axis(Weight weight, const GaussParams& params);
/// The 3-point Gauss rule whose weight function is F: for the box weight it is 3-point
/// Gauss-Legendre; for the others it integrates F times a quintic exactly, kink or not.
const AxisRule& weighted_gauss3(Weight weight);

/// A colour weighted by F, and F itself: an inner integral is normalised by its own sum of F.
struct Weighted {
  double r = 0.0, g = 0.0, b = 0.0, w = 0.0;
};
inline Weighted operator+(const Weighted& x, const Weighted& y) {
  return {x.r + y.r, x.g + y.g, x.b + y.b, x.w + y.w};
}
inline Weighted operator-(const Weighted& x, const Weighted& y) {
  return {x.r - y.r, x.g - y.g, x.b - y.b, x.w - y.w};
}
inline Weighted operator*(double s, const Weighted& x) {
  return {s * x.r, s * x.g, s * x.b, s * x.w};
}
inline Weighted& operator+=(Weighted& x, const Weighted& y) {
  return x = x + y;
}
inline Weighted weighted(double weight, const Rgb& c) {
  return {weight * c.r, weight * c.g, weight * c.b, weight};
}
inline Rgb normalised(const Weighted& x) {
  const double inverse = 1.0 / x.w;
  return {x.r * inverse, x.g * inverse, x.b * inverse};
}
/// The error measure: the largest colour channel; F's own integral is not the tolerance's business.
inline double colour_error(const Weighted& x) {
  return std::max({std::abs(x.r), std::abs(x.g), std::abs(x.b)});
}

/// Abscissa t of the integral with index `integral` in a batch of independent 1-d integrals.
struct Abscissa {
  int integral = 0;
  double t = 0.0;
};

template <class Value>
struct SimpsonWorkspace {
  struct Interval {
    int integral;
    double a, b;
    Value fa, fm, fb, whole;  ///< f at a, (a+b)/2, b; Simpson's rule over [a, b]
    double tolerance;
    int depth;
  };
  std::vector<Interval> pending, next;
  std::vector<Abscissa> abscissae;
  std::vector<Value> values;
};

/// Adaptive Simpson over `count` independent integrals on [a, b], refined level by level: every
/// interval of one depth that misses its tolerance is split, and the new abscissae of all of them
/// go to `eval(std::span<const Abscissa>, std::span<Value>)` in one batch. Each interval is
/// accepted on exactly the test recursive adaptive Simpson applies (|S2 - S1| <= 15 tolerance, the
/// tolerance halved with each split), with Richardson's correction. `can_refine(n)` says whether n
/// new abscissae may still be spent; when it says no, or an interval at max_depth misses its
/// tolerance, the finer estimate is kept and the function returns true (unresolved).
/// results[i] += the integral i.
template <class Value, class Eval, class Error, class CanRefine>
bool adaptive_simpson_multi(SimpsonWorkspace<Value>& ws, int count, double a, double b,
                            double tolerance, int max_depth, Eval&& eval, Error&& error,
                            CanRefine&& can_refine, Value* results) {
  using Interval = typename SimpsonWorkspace<Value>::Interval;
  bool unresolved = false;
  const double m = 0.5 * (a + b);
  ws.abscissae.clear();
  for (int i = 0; i < count; ++i) {
    for (const double t : {a, 0.5 * (a + m), m, 0.5 * (m + b), b}) ws.abscissae.push_back({i, t});
  }
  ws.values.resize(ws.abscissae.size());
  eval(std::span<const Abscissa>(ws.abscissae), std::span<Value>(ws.values));

  // The interval's fields one by one rather than an Interval: a temporary of 168 bytes, written
  // field by field and copied on in vector-wide loads, stalls on every store it reads back.
  auto process = [&](int integral, double ia, double ib, const Value& fa, const Value& fm,
                     const Value& fb, const Value& whole, double tol, int depth,
                     const Value& f_left, const Value& f_right) {
    const double h = ib - ia, mid = 0.5 * (ia + ib);
    const Value left = (h / 12.0) * (fa + 4.0 * f_left + fm);
    const Value right = (h / 12.0) * (fm + 4.0 * f_right + fb);
    const Value halves = left + right;
    const Value difference = halves - whole;
    if (error(difference) <= 15.0 * tol) {
      results[integral] += halves + (1.0 / 15.0) * difference;
    } else if (depth >= max_depth) {
      results[integral] += halves;
      unresolved = true;
    } else {
      ws.next.emplace_back(integral, ia, mid, fa, f_left, fm, left, 0.5 * tol, depth + 1);
      ws.next.emplace_back(integral, mid, ib, fm, f_right, fb, right, 0.5 * tol, depth + 1);
    }
  };

  ws.next.clear();
  for (int i = 0; i < count; ++i) {
    const Value* v = ws.values.data() + 5 * i;
    const Value whole = ((b - a) / 6.0) * (v[0] + 4.0 * v[2] + v[4]);
    process(i, a, b, v[0], v[2], v[4], whole, tolerance, 0, v[1], v[3]);
  }
  while (!ws.next.empty()) {
    std::swap(ws.pending, ws.next);
    ws.next.clear();
    if (!can_refine(2 * ws.pending.size())) {
      for (const Interval& s : ws.pending) results[s.integral] += s.whole;
      return true;
    }
    ws.abscissae.clear();
    for (const Interval& s : ws.pending) {
      const double mid = 0.5 * (s.a + s.b);
      ws.abscissae.push_back({s.integral, 0.5 * (s.a + mid)});
      ws.abscissae.push_back({s.integral, 0.5 * (mid + s.b)});
    }
    ws.values.resize(ws.abscissae.size());
    eval(std::span<const Abscissa>(ws.abscissae), std::span<Value>(ws.values));
    for (std::size_t j = 0; j < ws.pending.size(); ++j) {
      const Interval& s = ws.pending[j];
      process(s.integral, s.a, s.b, s.fa, s.fm, s.fb, s.whole, s.tolerance, s.depth,
              ws.values[2 * j], ws.values[2 * j + 1]);
    }
  }
  return unresolved;
}

/// Per-thread buffers, reused from pixel to pixel so that no pixel allocates.
struct GaussScratch {
  std::vector<Vec3> nodes;
  std::vector<Rgb> colours;
};
GaussScratch& gauss_scratch();

struct AdaptiveScratch {
  struct UV {
    double u, v;
  };
  SimpsonWorkspace<Weighted> u_level, v_level, w_level;
  std::vector<double> us;  ///< abscissae handed from the u level to the v level
  std::vector<UV> uvs;     ///< ... from the v level to the w level
  std::vector<Rgb> h, g;   ///< their normalised inner integrals
  std::vector<Weighted> v_sums, w_sums;
  std::vector<Vec3> nodes;
  std::vector<Rgb> colours;
};
AdaptiveScratch& adaptive_scratch();

/// Largest batch integrate_gauss hands over in one call (whole u-planes of nodes).
inline constexpr std::size_t kGaussBatch = 512;

}  // namespace detail

namespace detail {

/// Radon's nodes and weights (integrate_radon's, and FixedRule's).
struct RadonRule {
  std::array<Vec3, kRadonPoints> nodes;
  std::array<double, kRadonPoints> weights;
};
inline const RadonRule& radon_rule() {
  static const RadonRule rule = [] {
    const double a = std::sqrt(14.0 / 15.0), b = std::sqrt(3.0 / 5.0), c = std::sqrt(1.0 / 3.0);
    return RadonRule{
        {Vec3{0.0, 0.0, 0.0}, Vec3{0.0, -a, 0.0}, Vec3{0.0, a, 0.0}, Vec3{-b, -c, 0.0},
         Vec3{b, -c, 0.0}, Vec3{-b, c, 0.0}, Vec3{b, c, 0.0}},
        {2.0 / 7.0, 5.0 / 63.0, 5.0 / 63.0, 5.0 / 36.0, 5.0 / 36.0, 5.0 / 36.0, 5.0 / 36.0}};
  }();
  return rule;
}
/// The rule's sum over its nodes' values, in node order (out of line: see product_sum).
Rgb radon_sum(const Rgb* colour);

}  // namespace detail

/// Radon's 7-point rule (Radon 1948; Stroud's C2 5-1) for the mean over the square [-1, 1]^2 at
/// w = 0 with a constant weight: the centre (weight 2/7), (0, +-sqrt(14/15)) (5/63 each) and
/// (+-sqrt(3/5), +-sqrt(1/3)) (5/36 each). Exact for every polynomial of degree 5 or less, as the
/// 3 x 3 Gauss product is, with 7 nodes instead of 9 (tests/quadrature_test.cpp).
template <class F>
QuadratureResult integrate_radon(F&& f) {
  const detail::RadonRule& rule = detail::radon_rule();
  Rgb colour[kRadonPoints];
  f(std::span<const Vec3>(rule.nodes.data(), kRadonPoints), std::span<Rgb>(colour, kRadonPoints));
  return {detail::radon_sum(colour), kRadonPoints, false};
}

template <class F>
QuadratureResult integrate_point(F&& f, const Vec3& uvw) {
  const Vec3 node[1] = {uvw};
  Rgb colour[1];
  f(std::span<const Vec3>(node, 1), std::span<Rgb>(colour, 1));
  return {colour[0], 1, false};
}

namespace detail {

/// One axis of a tensor-product rule as the product loop reads it: nodes, weights, their count
/// and the weights' sum (an AxisRule's, or a composite axis's).
struct AxisView {
  const double* t;
  const double* a;
  int count;
  double sum;
};

/// The nodes of u-planes i0..i1-1 of the product of three axis rules, in the order (u, v, w),
/// written to `out`; returns how many.
inline std::size_t product_nodes(const AxisView& au, const AxisView& av, const AxisView& aw, int i0,
                                 int i1, Vec3* out) {
  std::size_t count = 0;
  for (int i = i0; i < i1; ++i)
    for (int j = 0; j < av.count; ++j)
      for (int k = 0; k < aw.count; ++k) out[count++] = {au.t[i], av.t[j], aw.t[k]};
  return count;
}

/// Adds to `sum` the weighted values `c` of u-planes i0..i1-1's nodes (product_nodes' order):
/// lines along w, then planes along v, then the planes along u. Out of line on purpose, as are
/// product_normalised and radon_sum: the compiler fuses multiplies and adds (FMA) as the context
/// of each inlined copy lets it, and one copy for every caller is what makes the rules that share
/// these sums (Gauss, the composite rule, FixedRule) agree bit for bit.
void product_sum(const AxisView& au, const AxisView& av, const AxisView& aw, int i0, int i1,
                 const Rgb* c, Rgb& sum);

/// The product rule's sum normalised by the weights' own integral.
Rgb product_normalised(const Rgb& sum, const AxisView& au, const AxisView& av, const AxisView& aw);

/// The normalised weighted integral over [-1, 1]^3 by the product of three axis rules. Nodes go
/// to the integrand in batches of whole (u) planes; the sum runs in node order (u, v, w). Gauss
/// (three equal axes), the composite rule (core/quadrature/composite.h) and FixedRule share it,
/// so one panel of the composite rule is Gauss bit for bit.
template <class F>
QuadratureResult integrate_product(F&& f, const AxisView& au, const AxisView& av,
                                   const AxisView& aw) {
  GaussScratch& scratch = gauss_scratch();
  const std::size_t plane = std::size_t(av.count) * std::size_t(aw.count);
  const int planes_per_call = int(std::max<std::size_t>(1, kGaussBatch / plane));
  scratch.nodes.resize(plane * std::size_t(std::min(au.count, planes_per_call)));
  scratch.colours.resize(scratch.nodes.size());

  Rgb sum;
  long evaluations = 0;
  for (int i0 = 0; i0 < au.count; i0 += planes_per_call) {
    const int i1 = std::min(au.count, i0 + planes_per_call);
    const std::size_t count = product_nodes(au, av, aw, i0, i1, scratch.nodes.data());
    f(std::span<const Vec3>(scratch.nodes.data(), count),
      std::span<Rgb>(scratch.colours.data(), count));
    evaluations += long(count);
    product_sum(au, av, aw, i0, i1, scratch.colours.data(), sum);
  }
  return {product_normalised(sum, au, av, aw), evaluations, false};
}

}  // namespace detail

template <class F>
QuadratureResult integrate_gauss(F&& f, Weight weight, const GaussParams& params) {
  const detail::AxisRule& axis = detail::gauss_axis(weight, params);
  const detail::AxisView view{axis.t.data(), axis.a.data(), axis.count, axis.sum};
  return detail::integrate_product(f, view, view, view);
}

template <class F>
QuadratureResult integrate_adaptive(F&& f, Weight weight, const AdaptiveParams& params,
                                    double w_aspect) {
  using detail::Abscissa;
  using detail::Weighted;
  detail::AdaptiveScratch& s = detail::adaptive_scratch();
  const bool thin = w_aspect <= kThinRatio;
  const detail::AxisRule& w_rule = detail::weighted_gauss3(weight);
  // The least a new abscissa of each level commits to, so a refinement that fits the budget can
  // always be finished: a w line, then a v integral of five such lines.
  const long w_cost = thin ? 3 : 5, v_cost = 5 * w_cost;
  const long budget = std::max(params.budget, adaptive_minimum_evaluations(w_aspect));
  // Half the tolerance to the outer integral, a quarter to each inner one (docs/quadrature.md).
  const double tolerance_u = 0.5 * params.tolerance, tolerance_v = 0.25 * params.tolerance,
               tolerance_w = 0.25 * params.tolerance;
  long used = 0;
  bool unresolved = false;

  auto evaluate = [&](std::size_t count) {
    f(std::span<const Vec3>(s.nodes.data(), count), std::span<Rgb>(s.colours.data(), count));
    used += long(count);
  };

  // The w integrals at the (u, v) pairs s.uvs[0, pairs), normalised, into s.g.
  auto w_integrals = [&](std::size_t pairs) {
    s.g.resize(pairs);
    if (thin) {
      s.nodes.resize(3 * pairs);
      s.colours.resize(3 * pairs);
      for (std::size_t p = 0; p < pairs; ++p)
        for (int k = 0; k < 3; ++k) s.nodes[3 * p + k] = {s.uvs[p].u, s.uvs[p].v, w_rule.t[k]};
      evaluate(3 * pairs);
      const double inverse = 1.0 / w_rule.sum;
      for (std::size_t p = 0; p < pairs; ++p) {
        const Rgb* c = s.colours.data() + 3 * p;
        s.g[p] = (c[0] * w_rule.a[0] + c[1] * w_rule.a[1] + c[2] * w_rule.a[2]) * inverse;
      }
      return;
    }
    s.w_sums.assign(pairs, Weighted{});
    auto eval = [&](std::span<const Abscissa> xs, std::span<Weighted> ys) {
      s.nodes.resize(xs.size());
      s.colours.resize(xs.size());
      for (std::size_t i = 0; i < xs.size(); ++i)
        s.nodes[i] = {s.uvs[xs[i].integral].u, s.uvs[xs[i].integral].v, xs[i].t};
      evaluate(xs.size());
      for (std::size_t i = 0; i < xs.size(); ++i)
        ys[i] = detail::weighted(weight_1d(weight, xs[i].t), s.colours[i]);
    };
    auto can_refine = [&](std::size_t n) { return used + long(n) <= budget; };
    unresolved |= detail::adaptive_simpson_multi(s.w_level, int(pairs), -1.0, 1.0, tolerance_w,
                                                 params.max_depth, eval, detail::colour_error,
                                                 can_refine, s.w_sums.data());
    for (std::size_t p = 0; p < pairs; ++p) s.g[p] = detail::normalised(s.w_sums[p]);
  };

  // The v integrals at the abscissae s.us[0, count), normalised, into s.h.
  auto v_integrals = [&](std::size_t count) {
    s.v_sums.assign(count, Weighted{});
    auto eval = [&](std::span<const Abscissa> xs, std::span<Weighted> ys) {
      s.uvs.resize(xs.size());
      for (std::size_t i = 0; i < xs.size(); ++i) s.uvs[i] = {s.us[xs[i].integral], xs[i].t};
      w_integrals(xs.size());
      for (std::size_t i = 0; i < xs.size(); ++i)
        ys[i] = detail::weighted(weight_1d(weight, xs[i].t), s.g[i]);
    };
    auto can_refine = [&](std::size_t n) { return used + long(n) * w_cost <= budget; };
    unresolved |= detail::adaptive_simpson_multi(s.v_level, int(count), -1.0, 1.0, tolerance_v,
                                                 params.max_depth, eval, detail::colour_error,
                                                 can_refine, s.v_sums.data());
    s.h.resize(count);
    for (std::size_t i = 0; i < count; ++i) s.h[i] = detail::normalised(s.v_sums[i]);
  };

  Weighted total;
  auto eval = [&](std::span<const Abscissa> xs, std::span<Weighted> ys) {
    s.us.resize(xs.size());
    for (std::size_t i = 0; i < xs.size(); ++i) s.us[i] = xs[i].t;
    v_integrals(xs.size());
    for (std::size_t i = 0; i < xs.size(); ++i)
      ys[i] = detail::weighted(weight_1d(weight, xs[i].t), s.h[i]);
  };
  auto can_refine = [&](std::size_t n) { return used + long(n) * v_cost <= budget; };
  unresolved |=
      detail::adaptive_simpson_multi(s.u_level, 1, -1.0, 1.0, tolerance_u, params.max_depth, eval,
                                     detail::colour_error, can_refine, &total);
  return {detail::normalised(total), used, unresolved};
}

template <class F>
Simpson1dResult adaptive_simpson_1d(F&& f, double a, double b, double tolerance, int max_depth) {
  detail::SimpsonWorkspace<double> ws;
  Simpson1dResult result;
  auto eval = [&](std::span<const detail::Abscissa> xs, std::span<double> ys) {
    for (std::size_t i = 0; i < xs.size(); ++i) ys[i] = f(xs[i].t);
    result.evaluations += long(xs.size());
  };
  result.unresolved = detail::adaptive_simpson_multi(
      ws, 1, a, b, tolerance, max_depth, eval, [](double d) { return std::abs(d); },
      [](std::size_t) { return true; }, &result.value);
  return result;
}

}  // namespace solidfarm
