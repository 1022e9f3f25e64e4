// Small value types of 3-d geometry: a double-precision vector and its free functions.
// Double throughout: near the horizon hit points lie millions of units away, where a float
// would have lost the fraction that the texture needs.
#pragma once

#include <cmath>

namespace solidfarm {

struct Vec3 {
  double x = 0.0, y = 0.0, z = 0.0;

  constexpr double operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
  constexpr Vec3& operator+=(const Vec3& o) {
    x += o.x;
    y += o.y;
    z += o.z;
    return *this;
  }
  constexpr Vec3& operator-=(const Vec3& o) {
    x -= o.x;
    y -= o.y;
    z -= o.z;
    return *this;
  }
  constexpr Vec3& operator*=(double s) {
    x *= s;
    y *= s;
    z *= s;
    return *this;
  }
  friend constexpr bool operator==(const Vec3&, const Vec3&) = default;
};

constexpr Vec3 operator+(Vec3 a, const Vec3& b) { return a += b; }
constexpr Vec3 operator-(Vec3 a, const Vec3& b) { return a -= b; }
constexpr Vec3 operator-(const Vec3& a) { return {-a.x, -a.y, -a.z}; }
constexpr Vec3 operator*(Vec3 a, double s) { return a *= s; }
constexpr Vec3 operator*(double s, Vec3 a) { return a *= s; }
constexpr Vec3 operator/(const Vec3& a, double s) { return {a.x / s, a.y / s, a.z / s}; }

constexpr double dot(const Vec3& a, const Vec3& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
/// a . b as z z' + (y y' + x x'), its two multiply-adds written out: the order lanes::dot writes,
/// for scalar code that lanes must repeat bit for bit (dot leaves the fusing to the compiler).
inline double fused_dot(const Vec3& a, const Vec3& b) {
  return std::fma(a.z, b.z, std::fma(a.y, b.y, a.x * b.x));
}
constexpr Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
/// std::fmax(x, floor) and std::fmin(x, cap) for a floor or cap that is a number (not NaN, not a
/// zero whose sign could tie): the same values, a NaN x giving the floor or the cap, but inline.
/// GCC calls libm's fmax and fmin (maxsd treats a NaN otherwise), and in a pixel's path the call
/// spilled every vector register its caller held (pixel_box, surface_box, octave_panels).
constexpr double at_least(double x, double floor) {
  return x > floor ? x : floor;
}
constexpr double at_most(double x, double cap) {
  return x < cap ? x : cap;
}

inline double length(const Vec3& a) { return std::sqrt(dot(a, a)); }
inline Vec3 normalize(const Vec3& a) { return a / length(a); }
/// a / |a| with one division instead of three (the per-pixel paths: camera rays, K_surf's frame);
/// it may differ from normalize() in the last bit.
inline Vec3 unit(const Vec3& a) { return a * (1.0 / length(a)); }
inline bool is_finite(const Vec3& a) {
  return std::isfinite(a.x) && std::isfinite(a.y) && std::isfinite(a.z);
}

}  // namespace solidfarm
