// The composite Gauss rule of continuous panel width (core/quadrature/composite.h): the octave
// mode's nodes and Gauss over a flat pixel kernel. Each test names the property it can break.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <random>
#include <span>
#include <vector>

#include "core/color.h"
#include "core/quadrature/composite.h"
#include "core/quadrature/quadrature.h"
#include "core/quadrature/weight.h"
#include "core/vec.h"
#include "tests/test_points.h"

namespace solidfarm {
namespace {

constexpr Weight kWeights[] = {Weight::box, Weight::bartlett, Weight::gaussian};

// An integrand from a function of box coordinates, counting the nodes it is handed.
struct Integrand {
  std::function<double(const Vec3&)> f;
  long evaluations = 0;

  void operator()(std::span<const Vec3> uvw, std::span<Rgb> out) {
    for (std::size_t i = 0; i < uvw.size(); ++i) {
      const double v = f(uvw[i]);
      out[i] = {v, 0.5 * v, -v};
    }
    evaluations += long(uvw.size());
  }
};

double wavy(const Vec3& p) {
  return std::abs(std::sin(7.0 * p.x + 1.0)) + std::cos(3.0 * p.y - 0.4) * (1.0 + 0.3 * p.z);
}

// One panel on every axis (two with split_kink) is the variant's Gauss rule itself: the octave
// mode with every octave long is Gauss over the kernel, bit for bit.
TEST(Composite, OnePanelIsTheGaussRuleBitForBit) {
  for (const Weight weight : kWeights)
    for (const bool split : {false, true})
      for (int order = 1; order <= kMaxGaussOrder; ++order) {
        const GaussParams params{order, split};
        Integrand a{wavy}, b{wavy};
        const QuadratureResult gauss = integrate_gauss(a, weight, params);
        const QuadratureResult composite = integrate_composite(b, weight, params, Panels3{});
        EXPECT_TRUE(same_bits(gauss.value, composite.value)) << order << " " << split;
        EXPECT_EQ(gauss.evaluations, composite.evaluations);
        EXPECT_EQ(a.evaluations, b.evaluations);
      }
}

// The renderer's flat pixel kernel goes through integrate_gauss_flat, which skips building the
// axes: it must be the composite rule with w flat, bit for bit, nodes handed over included.
TEST(Composite, GaussOverAFlatBoxIsTheCompositeRuleBitForBit) {
  for (const Weight weight : kWeights)
    for (const bool split : {false, true})
      for (int order = 1; order <= kMaxGaussOrder; ++order) {
        const GaussParams params{order, split};
        std::vector<Vec3> seen_a, seen_b;
        Integrand a{[&](const Vec3& p) { seen_a.push_back(p); return wavy(p); }};
        Integrand b{[&](const Vec3& p) { seen_b.push_back(p); return wavy(p); }};
        Panels3 flat;
        flat.flat[2] = true;
        const QuadratureResult composite = integrate_composite(a, weight, params, flat);
        const QuadratureResult direct = integrate_gauss_flat(b, weight, params);
        EXPECT_TRUE(same_bits(composite.value, direct.value)) << order << " " << split;
        EXPECT_EQ(composite.evaluations, direct.evaluations);
        ASSERT_EQ(seen_a.size(), seen_b.size());
        EXPECT_EQ(std::memcmp(seen_a.data(), seen_b.data(), seen_a.size() * sizeof(Vec3)), 0);
      }
}

// The octave mode takes integrate_gauss_flat where is_flat_gauss says the composite rule is it:
// for every panel count that composite_axis turns into the tabulated axis, the same bits and
// nodes; and the predicate says no for more panels, or a w that is not flat.
TEST(Composite, IsFlatGaussExactlyWhereTheCompositeRuleIsGaussFlat) {
  for (const Weight weight : kWeights)
    for (const bool split : {false, true})
      for (int order = 1; order <= kMaxGaussOrder; ++order) {
        const GaussParams params{order, split};
        for (const double panels : {0.25, 1.0, 1.5, 2.0, 2.5}) {
          Panels3 p;
          p.panels = {panels, split ? 2.0 : 1.0, 1.0};
          p.flat[2] = true;
          const bool one = panels <= (split ? 2.0 : 1.0);
          ASSERT_EQ(is_flat_gauss(params, p), one) << panels << " " << split;
          if (!one) continue;
          std::vector<Vec3> seen_a, seen_b;
          Integrand a{[&](const Vec3& q) { seen_a.push_back(q); return wavy(q); }};
          Integrand b{[&](const Vec3& q) { seen_b.push_back(q); return wavy(q); }};
          const QuadratureResult composite = integrate_composite(a, weight, params, p);
          const QuadratureResult direct = integrate_gauss_flat(b, weight, params);
          EXPECT_TRUE(same_bits(composite.value, direct.value)) << order << " " << panels;
          ASSERT_EQ(seen_a.size(), seen_b.size());
          EXPECT_EQ(std::memcmp(seen_a.data(), seen_b.data(), seen_a.size() * sizeof(Vec3)), 0);
        }
        Panels3 solid;  // w not flat: never
        EXPECT_FALSE(is_flat_gauss(params, solid));
      }
}

// The renderer gathers an octave pixel into FixedRule::gauss where is_gauss says the composite
// rule is it: the same nodes in the same order and the same bits, for every panel count that
// composite_axis turns into the tabulated axis on all three axes; no for more panels on any axis,
// or for a flat one.
TEST(Composite, IsGaussExactlyWhereTheCompositeRuleIsGauss) {
  for (const Weight weight : kWeights)
    for (const bool split : {false, true})
      for (int order = 1; order <= kMaxGaussOrder; ++order) {
        const GaussParams params{order, split};
        const FixedRule rule = FixedRule::gauss(weight, params);
        const double one = split ? 2.0 : 1.0;
        for (int axis = 0; axis < 3; ++axis)
          for (const double panels : {0.25, 1.0, 1.5, 2.0, 2.5}) {
            Panels3 p;
            p.panels = {one, one, one};
            p.panels[std::size_t(axis)] = panels;
            const bool is = panels <= one;
            ASSERT_EQ(is_gauss(params, p), is) << panels << " " << split << " axis " << axis;
            Panels3 flat = p;
            flat.flat[std::size_t(axis)] = true;
            EXPECT_FALSE(is_gauss(params, flat));
            if (!is) continue;
            std::vector<Vec3> seen;
            Integrand a{[&](const Vec3& q) {
              seen.push_back(q);
              return wavy(q);
            }};
            const QuadratureResult composite = integrate_composite(a, weight, params, p);
            ASSERT_EQ(seen.size(), rule.nodes().size());
            EXPECT_EQ(std::memcmp(seen.data(), rule.nodes().data(), seen.size() * sizeof(Vec3)), 0);
            std::vector<Rgb> values;
            for (const Vec3& q : rule.nodes()) {
              const double v = wavy(q);
              values.push_back({v, 0.5 * v, -v});  // as Integrand gives it
            }
            EXPECT_TRUE(same_bits(composite.value, rule.integral(values.data())))
                << order << " " << panels << " axis " << axis;
          }
      }
}

// A flat axis gets one node: for a box of zero depth, whose w nodes would all be one point, the
// n x n rule gives what the n x n x n rule gives, to rounding, with n times fewer nodes.
TEST(Composite, AFlatAxisIsOneNodeAndChangesNothingButTheCount) {
  auto flat_integrand = [](const Vec3& p) { return wavy({p.x, p.y, 0.0}); };
  for (const Weight weight : kWeights)
    for (int order = 1; order <= kMaxGaussOrder; ++order) {
      const GaussParams params{order, false};
      Integrand solid{flat_integrand}, flat{flat_integrand};
      const QuadratureResult three = integrate_gauss(solid, weight, params);
      Panels3 p;
      p.flat[2] = true;
      const QuadratureResult two = integrate_composite(flat, weight, params, p);
      EXPECT_NEAR(three.value.r, two.value.r, 1e-14);
      EXPECT_EQ(two.evaluations, long(order) * order);
      EXPECT_EQ(three.evaluations, long(order) * order * order);
    }
}

// On every piece the rule is Gauss-n, exact for polynomials of degree 2n - 1, so the normalised
// integral of u^i v^j (box weight) is exact whatever the panels, whole or not.
TEST(Composite, ExactForPolynomialsOnAnyPanels) {
  auto moment = [](int k) { return k % 2 ? 0.0 : 1.0 / (k + 1); };  // (1/2) int_{-1}^{1} t^k
  for (int order = 1; order <= 4; ++order)
    for (const double panels : {1.0, 1.3, 2.0, 2.5, 3.0, 7.9, 16.0, 31.2, 32.0})
      for (const bool split : {false, true})
        for (int i = 0; i <= 2 * order - 1; ++i)
          for (int j = 0; j <= 2 * order - 1; j += 2 * order - 1) {
            Integrand f{[&](const Vec3& p) { return std::pow(p.x, i) * std::pow(p.y, j); }};
            Panels3 p;
            p.panels = {panels, 2.0 * panels / 3.0 + 1.0, 1.0};
            const QuadratureResult r =
                integrate_composite(f, Weight::box, GaussParams{order, split}, p);
            EXPECT_NEAR(r.value.r, moment(i) * moment(j), 1e-13)
                << order << " " << panels << " " << i << " " << j;
          }
}

// Split at 0, every piece lies on one side of Bartlett's kink, where the weight is linear: the
// rule is exact for polynomials of degree 2n - 2 under the tent.
TEST(Composite, SplitPiecesKeepBartlettExact) {
  auto moment = [](int k) { return k % 2 ? 0.0 : 2.0 / ((k + 1.0) * (k + 2.0)); };  // tent
  for (int order = 1; order <= 4; ++order)
    for (const double panels : {1.0, 2.0, 3.7, 9.0, 32.0})
      for (int i = 0; i <= 2 * order - 2; ++i) {
        Integrand f{[&](const Vec3& p) { return std::pow(p.x, i); }};
        Panels3 p;
        p.panels = {panels, 1.0, 1.0};
        const QuadratureResult r =
            integrate_composite(f, Weight::bartlett, GaussParams{order, true}, p);
        EXPECT_NEAR(r.value.r, moment(i), 1e-13) << order << " " << panels << " " << i;
      }
}

// 1-d rule's integral of a non-polynomial function against the panels.
double one_axis(double panels, int order, bool split) {
  Integrand f{[](const Vec3& p) { return std::abs(std::sin(7.0 * p.x + 1.0)) + p.x * p.x * p.x; }};
  Panels3 p;
  p.panels[0] = panels;
  p.flat[1] = p.flat[2] = true;
  return integrate_composite(f, Weight::box, GaussParams{order, split}, p).value.r;
}

// Where a new pair of pieces appears (panels crossing an odd integer, or an even one split at the
// kink) it has zero width: the integral does not jump. A rule of ceil(panels) equal panels, the
// usual composite rule, jumps there by the difference of two rules.
TEST(Composite, TheIntegralIsContinuousInThePanels) {
  double largest = 0.0, rounded_largest = 0.0;
  for (const bool split : {false, true})
    for (int order = 1; order <= 3; ++order)
      for (int k = 1; k < 32; ++k) {
        const double at = double(k);
        const double step = std::abs(one_axis(std::min(at + 1e-9, kMaxPanels), order, split) -
                                     one_axis(at - 1e-9, order, split));
        largest = std::max(largest, step);
        // The usual rule: ceil(panels) equal panels over [-1, 1].
        auto equal_panels = [&](int m) {
          const GaussRule& g = gauss_legendre(order);
          double sum = 0.0;
          for (int q = 0; q < m; ++q)
            for (int i = 0; i < order; ++i) {
              const double t = -1.0 + (2.0 * q + 1.0 + g.nodes[i]) / m;
              sum += g.weights[i] / (2.0 * m) * (std::abs(std::sin(7.0 * t + 1.0)) + t * t * t);
            }
          return sum;
        };
        rounded_largest = std::max(rounded_largest, std::abs(equal_panels(k + 1) - equal_panels(k)));
      }
  EXPECT_LT(largest, 1e-7);
  EXPECT_GT(rounded_largest, 1e-3);
  // And between the appearances it is continuous too: small steps make small changes.
  double drift = 0.0;
  for (double panels = 1.0; panels + 1e-4 <= kMaxPanels; panels += 0.01)
    drift = std::max(drift, std::abs(one_axis(panels + 1e-4, 2, false) - one_axis(panels, 2, false)));
  EXPECT_LT(drift, 1e-3);
  std::printf("composite: largest step where pieces appear %.2e (equal panels: %.2e), "
              "largest change per 1e-4 of panels %.2e\n",
              largest, rounded_largest, drift);
}

// Every node the rule hands over is counted once, and the count is composite_nodes' prediction.
TEST(Composite, EvaluationCountsAreExact) {
  std::mt19937_64 random(1991);
  std::uniform_real_distribution<double> panels(0.0, kMaxPanels);
  std::uniform_int_distribution<int> order(1, kMaxGaussOrder);
  for (int trial = 0; trial < 200; ++trial) {
    const GaussParams params{order(random), trial % 3 == 0};
    Panels3 p;
    for (int k = 0; k < 3; ++k) {
      p.panels[k] = panels(random) * (k == 2 ? 0.2 : 1.0);
      p.flat[k] = (trial + k) % 5 == 0;
    }
    Integrand f{wavy};
    const QuadratureResult r = integrate_composite(f, Weight::bartlett, params, p);
    EXPECT_EQ(r.evaluations, f.evaluations);
    EXPECT_EQ(r.evaluations, composite_nodes(params, p));
    long product = 1;
    for (int k = 0; k < 3; ++k)
      product *= p.flat[k] ? 1 : params.order * composite_pieces(p.panels[k], params.split_kink);
    EXPECT_EQ(r.evaluations, product);
  }
  EXPECT_EQ(composite_pieces(1.0, false), 1);
  EXPECT_EQ(composite_pieces(1.0 + 1e-12, false), 3);
  EXPECT_EQ(composite_pieces(3.0, false), 3);
  EXPECT_EQ(composite_pieces(2.0, true), 2);
  EXPECT_EQ(composite_pieces(2.5, true), 4);
  EXPECT_EQ(composite_pieces(kMaxPanels, false), kMaxPieces);
  EXPECT_THROW(composite_pieces(kMaxPanels + 1.0, false), std::invalid_argument);
  EXPECT_THROW(composite_pieces(std::nan(""), false), std::invalid_argument);
}

// The octave mode's panels: two nodes per wavelength of the finest kept octave, one panel at
// least, flat where the box has no extent, capped and budgeted with the flag raised.
TEST(Composite, OctavePanelsFollowTheWavelengthTheCapAndTheBudget) {
  bool capped = true;
  Panels3 p = octave_panels({0.1, 0.3, 0.0}, 20.0, GaussParams{2, false}, 20000, capped);
  EXPECT_FALSE(capped);
  EXPECT_DOUBLE_EQ(p.panels[0], 2.0);  // 0.1 x 20 = 2 wavelengths, 4 nodes: 2 panels of Gauss-2
  EXPECT_DOUBLE_EQ(p.panels[1], 6.0);
  EXPECT_TRUE(p.flat[2]);
  EXPECT_FALSE(p.flat[0] || p.flat[1]);
  p = octave_panels({1e-6, 1e-6, 1e-6}, 20.0, GaussParams{3, false}, 20000, capped);
  EXPECT_EQ(composite_nodes(GaussParams{3, false}, p), 27);  // Gauss over the kernel
  EXPECT_FALSE(capped);
  p = octave_panels({100.0, 0.01, 0.0}, 20.0, GaussParams{1, false}, 20000, capped);
  EXPECT_TRUE(capped);
  EXPECT_DOUBLE_EQ(p.panels[0], kMaxPanels);
  p = octave_panels({10.0, 10.0, 10.0}, 1.0, GaussParams{2, false}, 1000, capped);
  EXPECT_TRUE(capped);
  EXPECT_LE(composite_nodes(GaussParams{2, false}, p), 1000);
  p = octave_panels({INFINITY, 0.0, 1.0}, 0.0, GaussParams{2, false}, 1000, capped);
  EXPECT_DOUBLE_EQ(p.panels[0], 1.0);  // an infinite extent times nothing to resolve: one panel
}

}  // namespace
}  // namespace solidfarm
