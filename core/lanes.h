// Eight lanes of doubles as two AVX2 vectors, for the arithmetic that the renderer does for all
// eight lanes of a packet at once (Scene::refine_box_lanes, pixel_boxes). Each operation is the
// IEEE operation lane by lane. GCC may still fuse a multiply and an add written apart (its
// -ffp-contract=fast covers vector code too), so lanes agree with scalar code that computes the
// same thing only where a test holds them to it (refine_box_lanes), or where the scalar version
// is the lanes code itself (pixel_box, one lane of pixel_boxes).
#pragma once

#include <immintrin.h>

#include <array>

namespace solidfarm::lanes {

// Eight lanes of doubles as two AVX2 vectors, each operation applied to both halves side by
// side, so that the halves' dependency chains overlap. Comparisons give all-ones lanes.
struct Lanes {
  __m256d half[2];
};

inline Lanes lanes_of(double v) {
  return {_mm256_set1_pd(v), _mm256_set1_pd(v)};
}
inline Lanes load(const double* lanes) {
  return {_mm256_load_pd(lanes), _mm256_load_pd(lanes + 4)};
}
template <class Op>
inline Lanes apply(Lanes a, Lanes b, Op op) {
  return {op(a.half[0], b.half[0]), op(a.half[1], b.half[1])};
}
inline Lanes operator+(Lanes a, Lanes b) {
  return apply(a, b, _mm256_add_pd);
}
inline Lanes operator-(Lanes a, Lanes b) {
  return apply(a, b, _mm256_sub_pd);
}
inline Lanes operator*(Lanes a, Lanes b) {
  return apply(a, b, _mm256_mul_pd);
}
inline Lanes operator/(Lanes a, Lanes b) {
  return apply(a, b, _mm256_div_pd);
}
inline Lanes operator&(Lanes a, Lanes b) {
  return apply(a, b, _mm256_and_pd);
}
inline Lanes operator|(Lanes a, Lanes b) {
  return apply(a, b, _mm256_or_pd);
}
inline Lanes operator^(Lanes a, Lanes b) {
  return apply(a, b, _mm256_xor_pd);
}
/// ~a & b
inline Lanes and_not(Lanes a, Lanes b) {
  return apply(a, b, _mm256_andnot_pd);
}
/// a * b + c, rounded once
inline Lanes fma(Lanes a, Lanes b, Lanes c) {
  return {_mm256_fmadd_pd(a.half[0], b.half[0], c.half[0]),
          _mm256_fmadd_pd(a.half[1], b.half[1], c.half[1])};
}
/// where `mask`, b, else a
inline Lanes select(Lanes a, Lanes b, Lanes mask) {
  return {_mm256_blendv_pd(a.half[0], b.half[0], mask.half[0]),
          _mm256_blendv_pd(a.half[1], b.half[1], mask.half[1])};
}
/// a > b ? a : b and a < b ? a : b, lane by lane (b on a tie)
inline Lanes larger(Lanes a, Lanes b) {
  return apply(a, b, _mm256_max_pd);
}
inline Lanes smaller(Lanes a, Lanes b) {
  return apply(a, b, _mm256_min_pd);
}
template <int kPredicate>
inline Lanes compare(Lanes a, Lanes b) {
  return {_mm256_cmp_pd(a.half[0], b.half[0], kPredicate),
          _mm256_cmp_pd(a.half[1], b.half[1], kPredicate)};
}
inline unsigned bits(Lanes mask) {
  return unsigned(_mm256_movemask_pd(mask.half[0]) | _mm256_movemask_pd(mask.half[1]) << 4);
}

/// c - a * b, rounded once
inline Lanes fnma(Lanes a, Lanes b, Lanes c) {
  return {_mm256_fnmadd_pd(a.half[0], b.half[0], c.half[0]),
          _mm256_fnmadd_pd(a.half[1], b.half[1], c.half[1])};
}
inline Lanes sqrt(Lanes a) {
  return {_mm256_sqrt_pd(a.half[0]), _mm256_sqrt_pd(a.half[1])};
}

/// A vector of three coordinates, eight lanes each.
using Lanes3 = std::array<Lanes, 3>;
/// The three coordinates' arrays of a packet ([3][8], 32-byte aligned).
inline Lanes3 load3(const double (*lanes)[8]) {
  return {load(lanes[0]), load(lanes[1]), load(lanes[2])};
}
/// a . b as z z' + (y y' + x x'), two multiply-adds (as the one-ray image derivatives write it).
inline Lanes dot(const Lanes3& a, const Lanes3& b) {
  return fma(a[2], b[2], fma(a[1], b[1], a[0] * b[0]));
}

/// Both halves into `lanes` (eight doubles, 32-byte aligned).
inline void store(double* lanes, const Lanes& v) {
  _mm256_store_pd(lanes, v.half[0]);
  _mm256_store_pd(lanes + 4, v.half[1]);
}

}  // namespace solidfarm::lanes
