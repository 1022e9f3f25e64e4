// The filter weights of paper section 2 (READING.md point 8; docs/quadrature.md).
#include "core/quadrature/weight.h"

#include <cmath>
#include <numbers>

namespace solidfarm {

namespace {

// 1 / integral of exp(-t^2 / (2 sigma^2)) over [-1, 1].
double gaussian_normalisation() {
  const double sigma = kGaussianSigma;
  return 1.0 /
         (sigma * std::sqrt(2.0 * std::numbers::pi) * std::erf(1.0 / (sigma * std::sqrt(2.0))));
}

}  // namespace

double gaussian_weight_1d(double t) {
  static const double normalisation = gaussian_normalisation();
  return normalisation * std::exp(-t * t / (2.0 * kGaussianSigma * kGaussianSigma));
}

bool has_kink(Weight weight) {
  return weight == Weight::bartlett;
}

}  // namespace solidfarm
