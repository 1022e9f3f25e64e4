#include "core/texture/figure1.h"

#include <array>
#include <cmath>
#include <cstddef>

namespace solidfarm {
namespace {

// The integral of cos(k t) over [a, b].
double cos_integral(int k, double a, double b) {
  if (k == 0) return b - a;
  return (std::sin(k * b) - std::sin(k * a)) / k;
}

}  // namespace

double figure1_signal(int terms, double t) {
  double sum = 0.0;
  for (int n = 1; n <= terms; ++n) sum += std::sin(n * t);
  return sum;
}

double figure1_energy_exact(int terms, double a, double b) {
  double sum = 0.0;
  for (int n = 1; n <= terms; ++n) {
    for (int m = 1; m <= terms; ++m) sum += cos_integral(n - m, a, b) - cos_integral(n + m, a, b);
  }
  return 0.5 * sum;
}

double figure1_energy_numeric(int terms, double a, double b, int panels) {
  // 5-point Gauss-Legendre nodes and weights on [-1, 1].
  const double r = std::sqrt(10.0 / 7.0);
  const std::array<double, 5> node = {
      -std::sqrt(5.0 + 2.0 * r) / 3.0, -std::sqrt(5.0 - 2.0 * r) / 3.0, 0.0,
      std::sqrt(5.0 - 2.0 * r) / 3.0, std::sqrt(5.0 + 2.0 * r) / 3.0};
  const double s = 13.0 * std::sqrt(70.0);
  const std::array<double, 5> weight = {(322.0 - s) / 900.0, (322.0 + s) / 900.0, 128.0 / 225.0,
                                        (322.0 + s) / 900.0, (322.0 - s) / 900.0};
  const double h = (b - a) / panels;
  double sum = 0.0;
  for (int i = 0; i < panels; ++i) {
    const double centre = a + (i + 0.5) * h;
    for (std::size_t k = 0; k < node.size(); ++k) {
      const double f = figure1_signal(terms, centre + 0.5 * h * node[k]);
      sum += weight[k] * f * f;
    }
  }
  return 0.5 * h * sum;
}

}  // namespace solidfarm
