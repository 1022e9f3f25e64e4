// K_surf and K_ray (paper section 2; READING.md points 3-7; docs/kernels.md).
#include "core/quadrature/kernel.h"

#include "core/lanes.h"
#include "core/quadrature/quadrature.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

namespace solidfarm {

namespace {

// A unit vector perpendicular to `axis` (unit), taken from the camera's right axis, else its up
// axis, else any axis: the candidate that keeps most of its length after the projection wins, so a
// camera axis nearly parallel to `axis` never decides the direction.
Vec3 perpendicular_from_camera(const Vec3& axis, const Footprint& footprint) {
  const Vec3 candidates[] = {footprint.camera_right,
                             footprint.camera_up,
                             {1.0, 0.0, 0.0},
                             {0.0, 1.0, 0.0},
                             {0.0, 0.0, 1.0}};
  for (const Vec3& c : candidates) {
    const Vec3 projected = c - axis * dot(axis, c);
    const double len = length(projected);
    // sqrt(1/2): of the three world axes at least one keeps this much, so the loop always returns.
    if (std::isfinite(len) && len > 0.7071 * length(c)) return projected / len;
  }
  const Vec3 projected = Vec3{0.0, 0.0, 1.0} - axis * axis.z;
  return normalize(projected);
}

// The pixel kernel's centre (pixel_boxes): the exact footprint's centroid on a plane is P_h plus
//   R (q_x C_x + q_y C_y),  C_x = E[a / (1 + p a + q b)],  C_y = E[b / (1 + p a + q b)],
// a, b independent with the 1-d weight F over [-1, 1] (the filter in units of its radius R),
// p = R g_x, q = R g_y, and q_x, q_y the map's Jacobian per pixel. The geometric series in
// z = p a + q b with the weight's moments M_m = E[a^m] (odd moments 0) gives
//   C_x = -p S(p^2, q^2),  C_y = -q S(q^2, p^2),
//   S(P, Q) = sum over u, v >= 0 of binomial(2u + 2v + 1, 2u + 1) M_{2u+2} M_{2v} P^u Q^v,
// the terms of z^k for odd k <= 2 kCentroidSeriesTerms - 1 kept (u + v < kCentroidSeriesTerms).
// The first, M_2, is the second-order centroid the kernel had before.
constexpr int kCentroidCoefficients = kCentroidSeriesTerms * (kCentroidSeriesTerms + 1) / 2;
constexpr int centroid_index(int u, int v) {
  // Row u holds v = 0 .. kCentroidSeriesTerms - 1 - u.
  return u * kCentroidSeriesTerms - u * (u - 1) / 2 + v;
}

// E[a^m] under the weight (m even): composite 8-point Gauss-Legendre over 32 panels of [-1, 1]
// (0 among their ends: Bartlett's kink), exact for the polynomial weights and converged far
// below rounding for the truncated Gaussian (t^m e^{-2 t^2} over panels 1/16 wide).
double weight_moment(Weight weight, int m) {
  const GaussRule& rule = gauss_legendre(8);
  constexpr int kPanels = 32;
  double sum = 0.0;
  for (int panel = 0; panel < kPanels; ++panel) {
    const double mid = -1.0 + (panel + 0.5) * (2.0 / kPanels), half = 1.0 / kPanels;
    for (int i = 0; i < rule.order; ++i) {
      const double t = mid + half * rule.nodes[std::size_t(i)];
      sum += half * rule.weights[std::size_t(i)] * std::pow(t, m) * weight_1d(weight, t);
    }
  }
  return sum;
}

// S's coefficients for each weight, taken once.
const std::array<double, kCentroidCoefficients>& centroid_series(Weight weight) {
  static const std::array<std::array<double, kCentroidCoefficients>, 3> table = [] {
    std::array<std::array<double, kCentroidCoefficients>, 3> t{};
    for (const Weight w : {Weight::box, Weight::bartlett, Weight::gaussian}) {
      std::array<double, 2 * kCentroidSeriesTerms + 1> moment{};
      moment[0] = 1.0;
      moment[2] = pixel_filter_second_moment(w);  // the closed form, as the first term had it
      for (int m = 4; m <= 2 * kCentroidSeriesTerms; m += 2)
        moment[std::size_t(m)] = weight_moment(w, m);
      for (int u = 0; u < kCentroidSeriesTerms; ++u)
        for (int v = 0; u + v < kCentroidSeriesTerms; ++v) {
          // binomial(2u + 2v + 1, 2u + 1)
          const int n = 2 * u + 2 * v + 1, k = 2 * u + 1;
          double binomial = 1.0;
          for (int j = 1; j <= n - k; ++j) binomial = binomial * (k + j) / j;
          t[std::size_t(w)][std::size_t(centroid_index(u, v))] =
              binomial * moment[std::size_t(2 * u + 2)] * moment[std::size_t(2 * v)];
        }
    }
    return t;
  }();
  return table[std::size_t(weight)];
}

// S(P, Q) by Horner's rule in P over Horner's rules in Q.
lanes::Lanes centroid_sum(const std::array<double, kCentroidCoefficients>& c, lanes::Lanes p,
                          lanes::Lanes q) {
  using namespace lanes;
  constexpr int n = kCentroidSeriesTerms;
  Lanes s = lanes_of(c[std::size_t(centroid_index(n - 1, 0))]);
  for (int u = n - 2; u >= 0; --u) {
    Lanes row = lanes_of(c[std::size_t(centroid_index(u, n - 1 - u))]);
    for (int v = n - 2 - u; v >= 0; --v)
      row = fma(row, q, lanes_of(c[std::size_t(centroid_index(u, v))]));
    s = fma(s, p, row);
  }
  return s;
}

}  // namespace

SurfaceFrame surface_frame(const Footprint& footprint) {
  const Vec3 n = unit(footprint.normal);
  const Vec3 e = unit(footprint.eye - footprint.hit);
  const Vec3 n_cross_e = cross(n, e);
  const double sin_phi = length(n_cross_e);
  const double cos_phi = dot(n, e);
  if (sin_phi > kNormalIncidence) {
    const Vec3 v = n_cross_e * (1.0 / sin_phi);
    // N x V = N (N.E)/|..| - E/|..|: the tangential part of -E, so U already points away from the
    // eye. N and V are unit and perpendicular, so |N x V| = 1 to rounding and U needs no
    // normalising (one square root and division fewer on every pixel's path).
    const Vec3 u = cross(n, v);
    return {u, v, n, cos_phi, sin_phi, false};
  }
  // Normal incidence (paper 2.1: "aligned with the pixel"). V = U x N keeps the handedness of the
  // paper's frame, where U x V = -N.
  const Vec3 u = perpendicular_from_camera(n, footprint);
  return {u, cross(u, n), n, std::copysign(1.0, cos_phi), 0.0, true};
}

MajorAxis major_axis(double distance, const PixelCone& cone, double cos_phi, double sin_phi) {
  const double radius = distance * cone.sin_theta;
  const double cos_theta = cone.cos_theta, sin_theta = cone.sin_theta;
  // cos(theta +- phi) expanded, so phi itself (and acos near 0 or 90 degrees) is never needed.
  const double cos_far = cos_theta * cos_phi - sin_theta * sin_phi;
  const double cos_near = cos_theta * cos_phi + sin_theta * sin_phi;
  MajorAxis axis;
  axis.bounded = !(cos_far >= kGrazingFloor && cos_near >= kGrazingFloor);
  // at_least, as fmax, also maps a NaN cosine to the floor, so no NaN leaves through the division.
  axis.u_a = radius / at_least(cos_far, kGrazingFloor);
  axis.u_b = radius / at_least(cos_near, kGrazingFloor);
  return axis;
}

MajorAxis major_axis(double distance, double theta, double cos_phi, double sin_phi) {
  return major_axis(distance, pixel_cone(theta), cos_phi, sin_phi);
}

Box surface_box(const Footprint& footprint, double depth, double spread) {
  const SurfaceFrame frame = surface_frame(footprint);
  const MajorAxis axis =
      major_axis(footprint.distance, footprint.cone, frame.cos_phi, frame.sin_phi);
  Box box;
  box.center = footprint.hit + frame.u * (0.5 * (axis.u_a - axis.u_b));
  box.u = frame.u;
  box.v = frame.v;
  box.w = frame.w;
  box.half_u = 0.5 * (axis.u_a + axis.u_b) * spread;
  box.half_v = footprint.distance * footprint.cone.sin_theta * spread;
  box.half_w = depth;
  box.bounded = axis.bounded;
  return box;
}

Box ray_box(const Footprint& footprint, double depth, double spread) {
  const Vec3 d = normalize(footprint.ray_direction);
  // |r(s1) - r(s0)| with s1 = min(s0 + depth, exit), written so that depth is not rounded by s0.
  const double extent = std::min(depth, footprint.exit - footprint.entry);
  Box box;
  box.half_w = 0.5 * std::max(extent, 0.0);
  // r(s0) is the hit point itself: the box runs from P_h into the object along the ray.
  box.center = footprint.hit + d * box.half_w;
  box.u = perpendicular_from_camera(d, footprint);
  box.v = cross(d, box.u);
  box.w = d;
  box.half_u = box.half_v = footprint.distance * footprint.cone.sin_theta * spread;
  return box;
}

double pixel_filter_radius(Weight weight) {
  return weight == Weight::box ? 0.5 : 1.0;
}

double pixel_filter_second_moment(Weight weight) {
  switch (weight) {
    case Weight::box:
      return 1.0 / 3.0;
    case Weight::bartlett:
      return 1.0 / 6.0;
    case Weight::gaussian: {
      // The normal truncated at +-a (a = 1 / sigma sigmas): sigma^2 (1 - 2 a phi(a) / erf(a / sqrt 2)).
      const double sigma = kGaussianSigma, a = 1.0 / sigma;
      const double phi = std::exp(-0.5 * a * a) / std::sqrt(2.0 * std::numbers::pi);
      return sigma * sigma * (1.0 - 2.0 * a * phi / std::erf(a / std::sqrt(2.0)));
    }
  }
  return 0.0;
}

void pixel_boxes(const PixelFootprints& in, unsigned lanes, Weight weight, double depth,
                 double spread, BoxLanes& out) {
  using namespace lanes;
  // The footprint's ray direction and normal are unit (Footprint), so they are used as given.
  const Lanes3 r = load3(in.direction), n = load3(in.normal), hit = load3(in.hit);
  const Lanes3 ray_dx = load3(in.dx), ray_dy = load3(in.dy);
  const Lanes distance = load(in.distance);
  // The ray through image point x meets the tangent plane at q(x) = eye + D(x) tau(x), tau =
  // ((P_h - eye) . N) / (D . N); its derivative at the centre is
  //   dq/dx = d_h D_x / |D| - (P_h - eye) g_x,  g_x = (D_x . N) / (D . N),
  // D_x / |D| = ray_dx and D . N = |D| (r . N). N faces the eye, so r . N = -cos(phi) < 0; near
  // grazing the cosine is floored as K_surf's grazing rule floors cos(theta + phi) (the vector
  // max gives the floor for a NaN cosine, as at_least does). One division, its reciprocal, serves
  // both axes.
  const Lanes zero = lanes_of(0.0), floor = lanes_of(kGrazingFloor);
  const Lanes cos_phi = zero - dot(r, n);
  const Lanes bounded = compare<_CMP_NGE_UQ>(cos_phi, floor);  // !(cos_phi >= floor)
  const Lanes inverse_r_dot_n = lanes_of(-1.0) / larger(cos_phi, floor);
  const Lanes gx = dot(ray_dx, n) * inverse_r_dot_n, gy = dot(ray_dy, n) * inverse_r_dot_n;
  Lanes3 jx, jy;
  for (int c = 0; c < 3; ++c) {
    const Lanes to_hit = r[c] * distance;  // P_h - eye
    jx[c] = fnma(to_hit, gx, ray_dx[c] * distance);
    jy[c] = fnma(to_hit, gy, ray_dy[c] * distance);
  }
  const double radius = pixel_filter_radius(weight) * spread;
  // The map is not affine on a plane: q(x) - P_h = (a q_x + b q_y) / (1 + a g_x + b g_y) for the
  // image offset (a, b) in pixels, so the exact footprint's centroid lies off P_h by
  // R (q_x C_x + q_y C_y) (centroid_series above): -R^2 (g_x S_x q_x + g_y S_y q_y), whose first
  // term, S = m2 the filter's second moment, is the second-order centroid. The kernel is centred
  // there, so a texture linear in space gets a plane's pixel value exactly (to rounding) while
  // R |g_x| and R |g_y| are at most kCentroidSeriesCap, and its nodes stay an affine image of the
  // filter's (docs/kernels.md, "The pixel kernel"). Past the cap (the rows next to a horizon) the
  // series' higher terms are taken at the cap: continuous and bounded, where the series would
  // converge ever more slowly and, once the square reaches the horizon, not at all.
  const Lanes r2 = lanes_of(radius * radius);
  const Lanes cap = lanes_of(kCentroidSeriesCap * kCentroidSeriesCap);
  const Lanes p2 = smaller(r2 * (gx * gx), cap), q2 = smaller(r2 * (gy * gy), cap);
  const std::array<double, kCentroidCoefficients>& series = centroid_series(weight);
  const Lanes ax = gx * centroid_sum(series, p2, q2), ay = gy * centroid_sum(series, q2, p2);
  // Both axes' lengths; U and V the unit images of the image's axes.
  const Lanes lx = sqrt(dot(jx, jx)), ly = sqrt(dot(jy, jy));
  const Lanes inverse_x = lanes_of(1.0) / lx, inverse_y = lanes_of(1.0) / ly;
  // The third axis as K_ray's: from P_h into the object along the ray, cut at the exit (the
  // vector min and max give std::min's depth for a NaN length, and 0 for a negative one).
  const Lanes extent = smaller(load(in.exit) - load(in.entry), lanes_of(depth));
  const Lanes half_w = lanes_of(0.5) * larger(extent, zero);
  for (int c = 0; c < 3; ++c) {
    const Lanes centroid = fnma(fma(jy[c], ay, jx[c] * ax), r2, hit[c]);
    store(out.center[c], fma(r[c], half_w, centroid));
    store(out.u[c], jx[c] * inverse_x);
    store(out.v[c], jy[c] * inverse_y);
    store(out.w[c], r[c]);
  }
  const Lanes half = lanes_of(radius);
  store(out.half_u, lx * half);
  store(out.half_v, ly * half);
  store(out.half_w, half_w);
  const unsigned grazing = bits(bounded);
  // A Jacobian axis of no length (or none at all): U from the camera, as K_surf's frame at normal
  // incidence, and V across it; lane by lane, as rare as it is.
  const unsigned no_u = lanes & bits(compare<_CMP_NGT_UQ>(lx, zero)),
                 no_v = lanes & bits(compare<_CMP_NGT_UQ>(ly, zero));
  for (int k = 0; k < 8; ++k) {
    out.bounded[k] = (grazing >> k & 1) != 0;
    if (((no_u | no_v) >> k & 1) == 0) continue;
    const Vec3 normal{in.normal[0][k], in.normal[1][k], in.normal[2][k]};
    Vec3 u{out.u[0][k], out.u[1][k], out.u[2][k]};
    if (no_u >> k & 1) {
      Footprint axes;
      axes.camera_right = in.camera_right;
      axes.camera_up = in.camera_up;
      u = perpendicular_from_camera(normal, axes);
      out.u[0][k] = u.x, out.u[1][k] = u.y, out.u[2][k] = u.z;
    }
    if (no_v >> k & 1) {
      const Vec3 v = cross(u, normal);
      out.v[0][k] = v.x, out.v[1][k] = v.y, out.v[2][k] = v.z;
    }
  }
}

Box pixel_box(const Footprint& footprint, const Vec3& ray_dx, const Vec3& ray_dy, Weight weight,
              double depth, double spread) {
  // One implementation: the footprint in every lane of pixel_boxes (so a box has the same bits
  // however the renderer reaches it).
  alignas(32) double direction[3][8], normal[3][8], hit[3][8], dx[3][8], dy[3][8];
  alignas(32) double distance[8], entry[8], exit[8];
  const auto fill = [](double (&lanes)[3][8], const Vec3& a) {
    for (int k = 0; k < 8; ++k) lanes[0][k] = a.x, lanes[1][k] = a.y, lanes[2][k] = a.z;
  };
  fill(direction, footprint.ray_direction);
  fill(normal, footprint.normal);
  fill(hit, footprint.hit);
  fill(dx, ray_dx);
  fill(dy, ray_dy);
  for (int k = 0; k < 8; ++k) {
    distance[k] = footprint.distance;
    entry[k] = footprint.entry;
    exit[k] = footprint.exit;
  }
  BoxLanes out;
  pixel_boxes({direction, normal, hit, distance, entry, exit, dx, dy, footprint.camera_right,
               footprint.camera_up},
              1u, weight, depth, spread, out);
  return out.box(0);
}

double clamp_width(const Box& box) {
  return 2.0 * std::max(box.half_u, box.half_v);
}

double w_aspect(const Box& box) {
  const double across = std::min(box.half_u, box.half_v);
  return across > 0.0 ? box.half_w / across : 0.0;
}

Vec3 box_coordinates(const Box& box, const Vec3& p) {
  const Vec3 q = p - box.center;
  auto coordinate = [](const Vec3& axis, double half, const Vec3& x) {
    return half > 0.0 ? dot(axis, x) / half : 0.0;
  };
  return {coordinate(box.u, box.half_u, q), coordinate(box.v, box.half_v, q),
          coordinate(box.w, box.half_w, q)};
}

}  // namespace solidfarm
