// The quadrature of paper section 3 and the weights of section 2: exactness, normalisation, the
// adaptive rule's tolerance, budget and depth limit, and figure 1 by adaptive Simpson.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <span>
#include <stdexcept>
#include <vector>

#include "core/color.h"
#include "core/quadrature/composite.h"
#include "core/quadrature/cubature.h"
#include "core/quadrature/kernel.h"
#include "core/quadrature/quadrature.h"
#include "core/quadrature/weight.h"
#include "core/texture/figure1.h"
#include "core/texture/texture.h"
#include "core/vec.h"

namespace solidfarm {
namespace {

constexpr Weight kWeights[] = {Weight::box, Weight::bartlett, Weight::gaussian};

// An integrand from a function of box coordinates, counting its evaluations and calls.
struct Integrand {
  std::function<Rgb(const Vec3&)> f;
  long evaluations = 0;
  long calls = 0;
  std::size_t largest_batch = 0, first_batch = 0;

  void operator()(std::span<const Vec3> uvw, std::span<Rgb> out) {
    for (std::size_t i = 0; i < uvw.size(); ++i) out[i] = f(uvw[i]);
    evaluations += long(uvw.size());
    if (calls++ == 0) first_batch = uvw.size();
    largest_batch = std::max(largest_batch, uvw.size());
  }
};

Integrand grey(std::function<double(const Vec3&)> g) {
  return {[g](const Vec3& p) {
    const double x = g(p);
    return Rgb{x, x, x};
  }};
}

// A smooth, high-order reference: 8-point Gauss on each half of every axis (4096 nodes).
Rgb reference(Integrand integrand, Weight weight) {
  return integrate_gauss(integrand, weight, GaussParams{8, true}).value;
}

// A polynomial of degree `degree` with fixed, unequal coefficients, and its integral over [-1,1].
double polynomial(int degree, double t) {
  double value = 0.0, power = 1.0;
  for (int k = 0; k <= degree; ++k, power *= t) value += (1.0 + 0.37 * k) * power;
  return value;
}
double polynomial_mean(int degree) {  // (1/2) integral over [-1, 1]
  double mean = 0.0;
  for (int k = 0; k <= degree; k += 2) mean += (1.0 + 0.37 * k) / (k + 1.0);
  return mean;
}

TEST(GaussLegendre, NodesAreRootsAndWeightsAreTheClassicalOnes) {
  for (int n = 1; n <= kMaxGaussOrder; ++n) {
    const GaussRule& rule = gauss_legendre(n);
    ASSERT_EQ(rule.order, n);
    double sum = 0.0;
    for (int i = 0; i < n; ++i) {
      const double x = rule.nodes[i];
      EXPECT_NEAR(std::legendre(unsigned(n), x), 0.0, 1e-14) << "n " << n << " i " << i;
      if (i > 0) {
        EXPECT_LT(rule.nodes[i - 1], x);
      }
      EXPECT_EQ(rule.nodes[i], -rule.nodes[n - 1 - i]);
      // w = 2 (1 - x^2) / (n P_{n-1}(x))^2, the classical weight written without P_n'.
      const double p = n * std::legendre(unsigned(n - 1), x);
      EXPECT_NEAR(rule.weights[i], 2.0 * (1.0 - x * x) / (p * p), 1e-15) << "n " << n;
      sum += rule.weights[i];
    }
    EXPECT_NEAR(sum, 2.0, 1e-14);
  }
  EXPECT_NEAR(gauss_legendre(2).nodes[1], 1.0 / std::sqrt(3.0), 3e-16);
  EXPECT_NEAR(gauss_legendre(3).nodes[2], std::sqrt(0.6), 3e-16);
  EXPECT_NEAR(gauss_legendre(3).weights[1], 8.0 / 9.0, 3e-16);
  EXPECT_NEAR(gauss_legendre(3).weights[0], 5.0 / 9.0, 3e-16);
}

TEST(GaussLegendre, RejectsOrdersOutsideOneToEight) {
  EXPECT_THROW(gauss_legendre(0), std::invalid_argument);
  EXPECT_THROW(gauss_legendre(9), std::invalid_argument);
  Integrand one = grey([](const Vec3&) { return 1.0; });
  EXPECT_THROW(integrate_gauss(one, Weight::box, GaussParams{9, false}), std::invalid_argument);
}

TEST(Weight, EachIntegratesToOneAndVanishesOutsideTheBox) {
  for (const Weight weight : kWeights) {
    // Composite Simpson on panels that meet at the kink at 0, fine enough for 1e-12.
    constexpr int kPanels = 2000;
    double integral = 0.0;
    for (int i = -kPanels; i < kPanels; ++i) {
      const double t0 = double(i) / kPanels, h = 1.0 / kPanels;
      integral +=
          h / 6.0 *
          (weight_1d(weight, t0) + 4.0 * weight_1d(weight, t0 + h / 2) + weight_1d(weight, t0 + h));
    }
    EXPECT_NEAR(integral, 1.0, 1e-12) << int(weight);
    EXPECT_EQ(weight_1d(weight, 1.0001), 0.0);
    EXPECT_EQ(weight_1d(weight, -1.5), 0.0);
    EXPECT_GT(weight_1d(weight, 0.0), 0.0);
  }
}

TEST(Weight, SplitGaussIntegratesBartlettExactly) {
  for (int n = 1; n <= kMaxGaussOrder; ++n) {
    EXPECT_NEAR(detail::gauss_axis(Weight::bartlett, GaussParams{n, true}).sum, 1.0, 1e-15);
    EXPECT_NEAR(detail::gauss_axis(Weight::box, GaussParams{n, false}).sum, 1.0, 1e-15);
  }
  // Across the kink, 3-point Gauss overestimates the tent's integral by 14%.
  EXPECT_GT(detail::gauss_axis(Weight::bartlett, GaussParams{3, false}).sum, 1.1);
}

TEST(Weight, ThinAxisRuleIsGaussForTheWeightItself) {
  const detail::AxisRule& box = detail::weighted_gauss3(Weight::box);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(box.t[i], gauss_legendre(3).nodes[i], 1e-15);
    EXPECT_NEAR(box.a[i], 0.5 * gauss_legendre(3).weights[i], 4e-15);
  }
  for (const Weight weight : kWeights) {
    const detail::AxisRule& rule = detail::weighted_gauss3(weight);
    // F times a quintic, against the split 8-point rule (exact for the tent, to 1e-11 for the
    // Gaussian).
    const detail::AxisRule& fine = detail::gauss_axis(weight, GaussParams{8, true});
    double exact = 0.0, value = 0.0;
    for (int i = 0; i < fine.count; ++i) exact += fine.a[i] * polynomial(5, fine.t[i]);
    for (int i = 0; i < 3; ++i) value += rule.a[i] * polynomial(5, rule.t[i]);
    EXPECT_NEAR(value, exact, 1e-10) << int(weight);
    EXPECT_NEAR(rule.sum, 1.0, 1e-14);
    double sextic_rule = 0.0, sextic = 0.0;
    for (int i = 0; i < fine.count; ++i) sextic += fine.a[i] * std::pow(fine.t[i], 6);
    for (int i = 0; i < 3; ++i) sextic_rule += rule.a[i] * std::pow(rule.t[i], 6);
    EXPECT_GT(std::abs(sextic_rule - sextic), 1e-4) << int(weight);
  }
}

TEST(Quadrature, ConstantIntegratesToItselfWithEveryRuleAndWeight) {
  const Rgb c{0.25, 0.5, 0.75};
  Integrand constant{[c](const Vec3&) { return c; }};
  for (const Weight weight : kWeights) {
    for (int n = 1; n <= kMaxGaussOrder; ++n) {
      for (const bool split : {false, true}) {
        const Rgb v = integrate_gauss(constant, weight, GaussParams{n, split}).value;
        EXPECT_LE(max_abs_diff(v, c), 1e-15) << int(weight) << " n " << n << " split " << split;
      }
    }
    for (const double w_aspect : {0.1, 2.0}) {
      const QuadratureResult r = integrate_adaptive(constant, weight, AdaptiveParams{}, w_aspect);
      EXPECT_LE(max_abs_diff(r.value, c), 1e-15) << int(weight) << " w_aspect " << w_aspect;
      EXPECT_FALSE(r.unresolved);
    }
  }
  EXPECT_EQ(integrate_point(constant, Vec3{0.3, -0.2, 0.0}).value, c);
}

TEST(Gauss, ExactForDegreeTwoNMinusOnePerAxis) {
  for (int n = 1; n <= kMaxGaussOrder; ++n) {
    const int degree = 2 * n - 1;
    Integrand f = grey([degree](const Vec3& p) {
      return polynomial(degree, p.x) * polynomial(degree, p.y) * polynomial(degree, p.z);
    });
    const double exact = std::pow(polynomial_mean(degree), 3);
    const double value = integrate_gauss(f, Weight::box, GaussParams{n, false}).value.r;
    EXPECT_NEAR(value, exact, 1e-13 * exact) << "n " << n;
  }
}

TEST(Gauss, NotExactForDegreeTwoN) {
  for (int n = 1; n <= kMaxGaussOrder; ++n) {
    // P_n(u)^2 has degree 2n and vanishes at every node of the n-point rule.
    for (int axis = 0; axis < 3; ++axis) {
      Integrand f = grey([n, axis](const Vec3& p) {
        const double l = std::legendre(unsigned(n), p[axis]);
        return l * l;
      });
      const double exact = 1.0 / (2.0 * n + 1.0);
      const double value = integrate_gauss(f, Weight::box, GaussParams{n, false}).value.r;
      EXPECT_GT(std::abs(value - exact), 0.5 * exact) << "n " << n << " axis " << axis;
    }
  }
}

// Radon's 7 points: the mean over the square of every monomial u^i v^j of degree i + j <= 5 (0
// for an odd power, 1 / ((i + 1)(j + 1)) otherwise), with 7 evaluations at w = 0; and not of
// degree 6: u^6's mean is 1/7, the rule gives 4 (5/36) (3/5)^3 = 0.12; v^6 0.1496; u^2 v^4 1/27
// against 1/15.
TEST(Radon, ExactForEveryMonomialOfDegreeFiveOrLessInSevenNodes) {
  const auto mean = [](int i, int j) {
    return (i % 2 || j % 2) ? 0.0 : 1.0 / ((i + 1.0) * (j + 1.0));
  };
  for (int i = 0; i <= 5; ++i)
    for (int j = 0; i + j <= 5; ++j) {
      Integrand f = grey([i, j](const Vec3& p) { return std::pow(p.x, i) * std::pow(p.y, j); });
      const QuadratureResult r = integrate_radon(f);
      EXPECT_NEAR(r.value.r, mean(i, j), 1e-15) << "u^" << i << " v^" << j;
      EXPECT_EQ(r.evaluations, kRadonPoints);
      EXPECT_EQ(f.evaluations, kRadonPoints);
    }
  Integrand w = grey([](const Vec3& p) { return p.z == 0.0 ? 1.0 : 0.0; });
  EXPECT_NEAR(integrate_radon(w).value.r, 1.0, 1e-15) << "every node at w = 0";
  for (const auto& [i, j] : {std::pair{6, 0}, std::pair{0, 6}, std::pair{2, 4}}) {
    Integrand f = grey([i = i, j = j](const Vec3& p) { return std::pow(p.x, i) * std::pow(p.y, j); });
    EXPECT_GT(std::abs(integrate_radon(f).value.r - mean(i, j)), 1e-3) << "u^" << i << " v^" << j;
  }
}

TEST(Gauss, SplitRuleIsExactForBartlettTimesDegreeTwoNMinusTwo) {
  for (int n = 2; n <= kMaxGaussOrder; ++n) {
    const int degree = 2 * n - 2;
    Integrand f = grey([degree](const Vec3& p) { return polynomial(degree, p.x); });
    // Exact: (integral of (1 - |t|) t^k) = 2 / ((k + 1)(k + 2)) for even k.
    double exact = 0.0;
    for (int k = 0; k <= degree; k += 2) exact += (1.0 + 0.37 * k) * 2.0 / ((k + 1.0) * (k + 2.0));
    const double split = integrate_gauss(f, Weight::bartlett, GaussParams{n, true}).value.r;
    const double whole = integrate_gauss(f, Weight::bartlett, GaussParams{n, false}).value.r;
    EXPECT_NEAR(split, exact, 1e-13 * exact) << "n " << n;
    EXPECT_GT(std::abs(whole - exact), 1e-6 * exact) << "n " << n;
  }
}

TEST(Quadrature, MinimumEvaluationCountsAreOneTwentySevenAndSeventyFive) {
  Integrand constant = grey([](const Vec3&) { return 0.5; });
  EXPECT_EQ(integrate_point(constant, Vec3{}).evaluations, 1);
  EXPECT_EQ(integrate_gauss(constant, Weight::box, GaussParams{}).evaluations, 27);
  EXPECT_EQ(integrate_adaptive(constant, Weight::box, AdaptiveParams{}, 0.1).evaluations, 75);
  EXPECT_EQ(adaptive_minimum_evaluations(0.1), 75);
  EXPECT_EQ(integrate_adaptive(constant, Weight::box, AdaptiveParams{}, 1.0).evaluations, 125);
}

TEST(Quadrature, EveryEvaluationIsCountedAndBatched) {
  Integrand f = grey([](const Vec3& p) { return std::sin(5 * p.x) * std::cos(4 * p.y) + p.z; });
  const QuadratureResult gauss = integrate_gauss(f, Weight::box, GaussParams{});
  EXPECT_EQ(f.calls, 1);  // all 27 nodes in one batch
  EXPECT_EQ(f.evaluations, gauss.evaluations);
  f.evaluations = f.calls = 0;
  const QuadratureResult adaptive =
      integrate_adaptive(f, Weight::bartlett, AdaptiveParams{1e-5, 10, 100000}, 0.2);
  EXPECT_EQ(f.evaluations, adaptive.evaluations);
  EXPECT_GT(adaptive.evaluations, 75);
  EXPECT_EQ(f.first_batch, 75u);  // the first 5 x 5 x 3 nodes go together
  EXPECT_GT(f.largest_batch, 75u);
  f.evaluations = f.calls = 0;
  const QuadratureResult thick = integrate_adaptive(f, Weight::box, AdaptiveParams{1e-5}, 3.0);
  EXPECT_EQ(f.evaluations, thick.evaluations);
}

// Smooth integrands with different behaviour in each colour channel.
std::vector<Integrand> smooth_integrands() {
  return {
      {[](const Vec3& p) {
        return Rgb{std::exp(p.x) * std::cos(2 * p.y) * (1 + 0.3 * p.z + 0.1 * p.z * p.z),
                   std::sin(3 * p.x + p.y) + 0.2 * p.z, 1.0 / (1.5 + p.x * p.y)};
      }},
      {[](const Vec3& p) {
        const double bump = std::exp(-4 * ((p.x - 0.3) * (p.x - 0.3) + (p.y + 0.2) * (p.y + 0.2)));
        return Rgb{bump * (1 + 0.2 * p.z), 0.5 * bump, std::cos(p.x - p.y)};
      }},
      {[](const Vec3& p) {
        return Rgb{0.5 + 0.5 * std::cos(6 * p.x) * std::cos(5 * p.y), 0.3 * std::sin(4 * p.x * p.y),
                   std::exp(0.3 * p.z) * std::sin(2 * p.y + 0.5)};
      }},
  };
}

TEST(Adaptive, MeetsItsToleranceOnSmoothIntegrands) {
  for (Integrand f : smooth_integrands()) {
    for (const Weight weight : kWeights) {
      const Rgb exact = reference(f, weight);
      for (const double w_aspect : {0.25, 2.0}) {
        for (const double tolerance : {1e-2, 1e-3, 1e-4, 1e-5, 1e-6}) {
          const QuadratureResult r =
              integrate_adaptive(f, weight, AdaptiveParams{tolerance, 20, 10000000}, w_aspect);
          EXPECT_LE(max_abs_diff(r.value, exact), tolerance)
              << "weight " << int(weight) << " w_aspect " << w_aspect << " tolerance " << tolerance;
          EXPECT_FALSE(r.unresolved);
        }
      }
    }
  }
}

TEST(Adaptive, SpendsMoreEvaluationsForTighterTolerances) {
  for (Integrand f : smooth_integrands()) {
    for (const double w_aspect : {0.25, 2.0}) {
      long previous = 0;
      for (const double tolerance : {1e-2, 1e-3, 1e-4, 1e-5, 1e-6}) {
        const long evaluations =
            integrate_adaptive(f, Weight::box, AdaptiveParams{tolerance, 20, 10000000}, w_aspect)
                .evaluations;
        EXPECT_GE(evaluations, previous) << "tolerance " << tolerance;
        previous = evaluations;
      }
      const long loose =
          integrate_adaptive(f, Weight::box, AdaptiveParams{1e-2, 20, 10000000}, w_aspect)
              .evaluations;
      EXPECT_GT(previous, 2 * loose);
    }
  }
}

// The shells texture of figure 7 over a box straddling its outer shell |p| = 0.9.
Integrand shells_across_the_outer_shell(double half_w) {
  TextureParams params;
  params.kind = TextureKind::shells;
  const Texture texture(params);
  Box box;
  box.center = {0.9, 0.01, -0.02};
  box.u = {1, 0, 0};
  box.v = {0, 1, 0};
  box.w = {0, 0, 1};
  box.half_u = box.half_v = 0.05;
  box.half_w = half_w;
  return {[texture, box](const Vec3& p) { return texture.eval(box.point(p.x, p.y, p.z)); }};
}

TEST(Adaptive, StopsWithinItsBudgetOnADiscontinuity) {
  for (const double half_w : {0.01, 0.05}) {
    Integrand f = shells_across_the_outer_shell(half_w);
    const double w_aspect = half_w / 0.05;
    for (const long budget : {500L, 3000L, 20000L}) {
      f.evaluations = 0;
      const QuadratureResult r =
          integrate_adaptive(f, Weight::box, AdaptiveParams{1e-6, 40, budget}, w_aspect);
      EXPECT_TRUE(r.unresolved) << "budget " << budget;
      EXPECT_LE(r.evaluations, budget);
      EXPECT_GT(r.evaluations, budget / 2) << "the budget should be used, not abandoned";
      EXPECT_EQ(f.evaluations, r.evaluations);
      EXPECT_TRUE(is_finite(r.value));
    }
  }
}

TEST(Adaptive, StopsOnItsDepthLimit) {
  Integrand f = shells_across_the_outer_shell(0.01);
  const QuadratureResult r =
      integrate_adaptive(f, Weight::box, AdaptiveParams{1e-6, 3, 100000000}, 0.2);
  EXPECT_TRUE(r.unresolved);
  EXPECT_LT(r.evaluations, 100000000);
  // Depth 3 per axis: at most 2^3 intervals of 2 new points each beyond the first 5.
  EXPECT_LE(r.evaluations, (5 + 2 * 14) * (5 + 2 * 14) * 3);
}

TEST(Adaptive, SameIntegrandGivesTheSameBits) {
  Integrand f = shells_across_the_outer_shell(0.01);
  const QuadratureResult a = integrate_adaptive(f, Weight::gaussian, AdaptiveParams{1e-4}, 0.2);
  const QuadratureResult b = integrate_adaptive(f, Weight::gaussian, AdaptiveParams{1e-4}, 0.2);
  EXPECT_EQ(a.value, b.value);
  EXPECT_EQ(a.evaluations, b.evaluations);
  const QuadratureResult c = integrate_gauss(f, Weight::bartlett, GaussParams{5, true});
  const QuadratureResult d = integrate_gauss(f, Weight::bartlett, GaussParams{5, true});
  EXPECT_EQ(c.value, d.value);
}

TEST(AdaptiveSimpson1d, Figure1EnergyAgreesWithTheClosedForm) {
  for (const int terms : {20, 15, 10}) {
    auto energy = [terms](double t) {
      const double f = figure1_signal(terms, t);
      return f * f;
    };
    const Simpson1dResult r = adaptive_simpson_1d(energy, -10.0, 10.0, 1e-10, 40);
    EXPECT_NEAR(r.value, figure1_energy_exact(terms, -10.0, 10.0), 1e-9) << "N " << terms;
    EXPECT_FALSE(r.unresolved);
  }
}

TEST(AdaptiveSimpson1d, CubicsNeedOnlyTheFirstFivePoints) {
  const Simpson1dResult r = adaptive_simpson_1d(
      [](double t) { return 1 + t - 2 * t * t + 3 * t * t * t; }, -1.0, 2.0, 1e-12, 20);
  EXPECT_EQ(r.evaluations, 5);
  EXPECT_NEAR(r.value, 3.0 + 1.5 - 6.0 + 11.25, 1e-13);
}

// ---------------------------------------------------------------------------------------------
// The resolving rule (core/quadrature/cubature.h).

// The mean of x^a y^b z^c over [-1,1]^3.
double monomial_mean(int a, int b, int c) {
  auto axis = [](int k) { return k % 2 ? 0.0 : 1.0 / (k + 1.0); };
  return axis(a) * axis(b) * axis(c);
}

TEST(Cubature, GenzMalikIsExactForDegreeSevenAndNotEight) {
  const AdaptiveParams loose{1.0, 10, 20000};  // no refinement: one cell, 33 nodes
  for (int a = 0; a <= 8; ++a) {
    for (int b = 0; a + b <= 8; ++b) {
      for (int c = 0; a + b + c <= 8; ++c) {
        Integrand f = grey([=](const Vec3& p) {
          return std::pow(p.x, a) * std::pow(p.y, b) * std::pow(p.z, c);
        });
        const QuadratureResult r =
            integrate_cubature(f, Weight::box, loose, Vec3{1, 1, 1}, Panels{});
        ASSERT_EQ(r.evaluations, 33);
        if (a + b + c <= 7) {
          EXPECT_NEAR(r.value.r, monomial_mean(a, b, c), 1e-14) << a << b << c;
        }
      }
    }
  }
  // Degree 8 is where the rule stops being exact: x^8 and x^4 y^4 both miss.
  for (const auto& [a, b] : {std::pair{8, 0}, std::pair{4, 4}}) {
    Integrand f = grey([=](const Vec3& p) { return std::pow(p.x, a) * std::pow(p.y, b); });
    const QuadratureResult r = integrate_cubature(f, Weight::box, loose, Vec3{1, 1, 1}, Panels{});
    EXPECT_GT(std::abs(r.value.r - monomial_mean(a, b, 0)), 1e-4) << a << b;
  }
}

TEST(Cubature, MeetsItsToleranceOnSmoothIntegrands) {
  for (Integrand f : smooth_integrands()) {
    for (const Weight weight : kWeights) {
      const Rgb exact = reference(f, weight);
      for (const double tolerance : {1e-2, 1e-3, 1e-4, 1e-5, 1e-6}) {
        const Panels panels = resolving_panels(Vec3{1, 1, 0.2}, 1.0, weight, 1000);
        const QuadratureResult r = integrate_cubature(
            f, weight, AdaptiveParams{tolerance, 20, 10000000}, Vec3{1, 1, 0.2}, panels);
        EXPECT_LE(max_abs_diff(r.value, exact), tolerance)
            << "weight " << int(weight) << " tolerance " << tolerance;
        EXPECT_FALSE(r.unresolved);
        EXPECT_FALSE(r.coarse);
      }
    }
  }
}

TEST(Cubature, APrioriCellsFollowTheWavelengthAndStayEvenForBartlett) {
  const Panels box = resolving_panels(Vec3{1.0, 0.3, 0.01}, 0.1, Weight::box, 1000);
  EXPECT_EQ(box.u, 5);  // 1.0 / (2 x 0.1)
  EXPECT_EQ(box.v, 2);
  EXPECT_EQ(box.w, 1);
  const Panels tent = resolving_panels(Vec3{1.0, 0.3, 0.01}, 0.1, Weight::bartlett, 1000);
  EXPECT_EQ(tent.u, 6);
  EXPECT_EQ(tent.v, 2);
  EXPECT_EQ(tent.w, 2);
  const Panels none = resolving_panels(Vec3{1e6, 1.0, 1.0}, INFINITY, Weight::box, 1000);
  EXPECT_EQ(none.u, 1);
  const Panels capped = resolving_panels(Vec3{1e6, 1.0, 1.0}, 1e-3, Weight::box, 1000);
  EXPECT_EQ(capped.u, 1000);
  EXPECT_DOUBLE_EQ(cubature_minimum_evaluations(box), 33.0 * 10);
}

TEST(Cubature, FlagsCoarseWhenTheBudgetCannotAffordTheGrid) {
  Integrand f = smooth_integrands()[2];
  const Panels grid{20, 10, 5};  // 1000 cells, 33,000 evaluations
  const QuadratureResult r =
      integrate_cubature(f, Weight::box, AdaptiveParams{1e-3, 10, 20000}, Vec3{2, 1, 0.5}, grid);
  EXPECT_TRUE(r.coarse);
  EXPECT_TRUE(r.unresolved);
  EXPECT_LE(r.evaluations, 20000);
  EXPECT_EQ(f.evaluations, r.evaluations);
  const QuadratureResult fits =
      integrate_cubature(f, Weight::box, AdaptiveParams{1e-3, 10, 40000}, Vec3{2, 1, 0.5}, grid);
  EXPECT_FALSE(fits.coarse);
}

TEST(Cubature, StopsWithinItsBudgetOnADiscontinuity) {
  Integrand f = shells_across_the_outer_shell(0.01);
  for (const long budget : {500L, 3000L, 20000L}) {
    f.evaluations = 0;
    const QuadratureResult r = integrate_cubature(f, Weight::box, AdaptiveParams{1e-6, 40, budget},
                                                  Vec3{0.1, 0.1, 0.02}, Panels{});
    EXPECT_TRUE(r.unresolved) << "budget " << budget;
    EXPECT_FALSE(r.coarse);
    EXPECT_LE(r.evaluations, budget);
    EXPECT_GT(r.evaluations, budget - 66) << "the budget should be used, not abandoned";
    EXPECT_EQ(f.evaluations, r.evaluations);
  }
}

TEST(Cubature, SameIntegrandGivesTheSameBits) {
  Integrand f = shells_across_the_outer_shell(0.01);
  const AdaptiveParams params{1e-4, 10, 5000};
  const QuadratureResult a =
      integrate_cubature(f, Weight::gaussian, params, Vec3{0.1, 0.1, 0.02}, Panels{2, 2, 1});
  const QuadratureResult b =
      integrate_cubature(f, Weight::gaussian, params, Vec3{0.1, 0.1, 0.02}, Panels{2, 2, 1});
  EXPECT_EQ(a.value, b.value);
  EXPECT_EQ(a.evaluations, b.evaluations);
}

TEST(Cubature, PaperStartSeesAWavelengthOnlyWithTwoNodesToIt) {
  // 5 nodes over u and v: spacing length / 4 against half the wavelength.
  EXPECT_TRUE(paper_start_sees(Vec3{0.2, 0.2, 0.01}, 0.05, 0.1));
  EXPECT_FALSE(paper_start_sees(Vec3{0.21, 0.2, 0.01}, 0.05, 0.1));
  // A thin w has 3 nodes: spacing length / 2.
  EXPECT_TRUE(paper_start_sees(Vec3{0.2, 0.2, 0.2}, 0.5, 0.2));
  EXPECT_FALSE(paper_start_sees(Vec3{0.2, 0.2, 0.21}, 0.5, 0.2));
  EXPECT_TRUE(paper_start_sees(Vec3{1e9, 1e9, 1e9}, 1.0, INFINITY));
}

}  // namespace
}  // namespace solidfarm

namespace solidfarm {
namespace {

// A FixedRule is integrate_gauss, integrate_gauss_flat or integrate_radon split in two (the
// renderer evaluates many pixels' nodes at once): the same nodes in the same order, and the same
// integral bit for bit.
TEST(Quadrature, AFixedRuleIsItsIntegratorBitForBit) {
  auto f = [](const Vec3& p) {
    return Rgb{std::sin(3.1 * p.x + 0.7) * std::cos(2.3 * p.y), 0.4 + p.x * p.y * p.y,
               std::exp(0.5 * p.x - 0.25 * p.y)};
  };
  auto check = [&](const FixedRule& rule, auto&& integrate, const char* what) {
    std::vector<Vec3> seen;
    const QuadratureResult direct = integrate([&](std::span<const Vec3> uvw, std::span<Rgb> out) {
      for (std::size_t i = 0; i < uvw.size(); ++i) {
        seen.push_back(uvw[i]);
        out[i] = f(uvw[i]);
      }
    });
    ASSERT_EQ(rule.nodes().size(), seen.size()) << what;
    std::vector<Rgb> values;
    for (std::size_t i = 0; i < seen.size(); ++i) {
      EXPECT_EQ(std::memcmp(&rule.nodes()[i], &seen[i], sizeof(Vec3)), 0) << what << " node " << i;
      values.push_back(f(rule.nodes()[i]));
    }
    const Rgb split = rule.integral(values.data());
    EXPECT_EQ(std::memcmp(&split, &direct.value, sizeof(Rgb)), 0) << what;
    EXPECT_EQ(long(seen.size()), direct.evaluations) << what;
  };
  for (const Weight weight : {Weight::box, Weight::bartlett, Weight::gaussian}) {
    for (int order = 1; order <= kMaxGaussOrder; ++order) {
      for (const bool split : {false, true}) {
        const GaussParams params{order, split};
        check(
            FixedRule::gauss_flat(weight, params),
            [&](auto&& g) { return integrate_gauss_flat(g, weight, params); }, "gauss flat");
        // Up to (2 x 8)^3 = 4096 nodes, which integrate_gauss hands over in several calls.
        check(
            FixedRule::gauss(weight, params),
            [&](auto&& g) { return integrate_gauss(g, weight, params); }, "gauss");
      }
    }
  }
  check(
      FixedRule::radon(), [&](auto&& g) { return integrate_radon(g); }, "radon");
}

}  // namespace
}  // namespace solidfarm
