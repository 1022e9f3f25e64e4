// The resolving rule's a-priori cells, the Genz-Malik rule and the paper's start test
// (core/quadrature/cubature.h).
#include "core/quadrature/cubature.h"

#include <cmath>

namespace solidfarm {

namespace {

long panels_for(double length, double wavelength, bool even, long cap) {
  double n = std::ceil(length / (kPanelWavelengths * wavelength));
  if (!(n >= 1.0)) n = 1.0;  // also a NaN or an infinite wavelength (nothing to resolve)
  long count = n >= double(cap) ? cap : long(n);
  if (even && count % 2 == 1) ++count;
  return count;
}

// Genz and Malik (1980), "An adaptive algorithm for numerical integration over an n-dimensional
// rectangular region", J. Comput. Appl. Math. 6: the degree-7 rule and its embedded degree-5 rule
// for n = 3, as weights of the mean over the cell.
detail::GenzMalik make_genz_malik() {
  constexpr double n = 3.0;
  const double l2 = std::sqrt(9.0 / 70.0), l4 = std::sqrt(9.0 / 10.0), l5 = std::sqrt(9.0 / 19.0);
  const double w1 = (12824.0 - 9120.0 * n + 400.0 * n * n) / 19683.0, w2 = 980.0 / 6561.0,
               w3 = (1820.0 - 400.0 * n) / 19683.0, w4 = 200.0 / 19683.0,
               w5 = 6859.0 / 19683.0 / 8.0;
  const double e1 = (729.0 - 950.0 * n + 50.0 * n * n) / 729.0, e2 = 245.0 / 486.0,
               e3 = (265.0 - 100.0 * n) / 1458.0, e4 = 25.0 / 729.0;
  detail::GenzMalik rule;
  std::size_t i = 0;
  auto add = [&](const Vec3& p, double seventh, double fifth) {
    rule.nodes[i] = p;
    rule.seventh[i] = seventh;
    rule.fifth[i] = fifth;
    ++i;
  };
  add({0, 0, 0}, w1, e1);
  for (int axis = 0; axis < 3; ++axis) {
    for (const double sign : {-1.0, 1.0}) {
      Vec3 p{}, q{};
      (axis == 0 ? p.x : axis == 1 ? p.y : p.z) = sign * l2;
      (axis == 0 ? q.x : axis == 1 ? q.y : q.z) = sign * l4;
      add(p, w2, e2);
      add(q, w3, e3);
    }
  }
  for (int a = 0; a < 3; ++a) {
    for (int b = a + 1; b < 3; ++b) {
      for (const double sa : {-1.0, 1.0}) {
        for (const double sb : {-1.0, 1.0}) {
          double c[3] = {0.0, 0.0, 0.0};
          c[a] = sa * l4;
          c[b] = sb * l4;
          add({c[0], c[1], c[2]}, w4, e4);
        }
      }
    }
  }
  for (const double x : {-l5, l5})
    for (const double y : {-l5, l5})
      for (const double z : {-l5, l5}) add({x, y, z}, w5, 0.0);
  return rule;
}

}  // namespace

Panels resolving_panels(const Vec3& lengths, double wavelength, Weight weight, long cap) {
  const bool even = has_kink(weight);
  return {panels_for(lengths.x, wavelength, even, cap), panels_for(lengths.y, wavelength, even, cap),
          panels_for(lengths.z, wavelength, even, cap)};
}

double cubature_minimum_evaluations(const Panels& panels) {
  return double(detail::kCellNodes) * double(panels.u) * double(panels.v) * double(panels.w);
}

bool paper_start_sees(const Vec3& lengths, double w_aspect, double wavelength) {
  const double spacing = wavelength / kNodesPerWavelength;
  const double w_intervals = w_aspect <= kThinRatio ? 2.0 : 4.0;
  return lengths.x / 4.0 <= spacing && lengths.y / 4.0 <= spacing &&
         lengths.z / w_intervals <= spacing;
}

namespace detail {

const GenzMalik& genz_malik() {
  static const GenzMalik rule = make_genz_malik();
  return rule;
}

CubatureScratch& cubature_scratch() {
  thread_local CubatureScratch scratch;
  return scratch;
}

}  // namespace detail

}  // namespace solidfarm
