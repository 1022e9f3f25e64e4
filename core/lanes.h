// Eight lanes of doubles as two AVX2 vectors, for the arithmetic that the renderer does for all
// eight lanes of a packet at once (Scene::refine_box_lanes and refine_plane_lanes, pixel_boxes,
// Texture::octave_plans). Each operation is the IEEE operation lane by lane. GCC may still fuse a
// multiply and an add written apart (its -ffp-contract=fast covers vector code too), so lanes
// agree with scalar code that computes the same thing only where the scalar code writes its
// multiply-adds out and a test holds the two to each other (refine_box_lanes, refine_plane_lanes,
// octave_plans, log2), or where the scalar version is the lanes code itself (pixel_box, one lane
// of pixel_boxes).
#pragma once

#include <immintrin.h>

#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <numbers>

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

/// log2 by one sequence of IEEE operations that the one-lane log2(double) below repeats, so that
/// the two agree bit for bit (libm's log2 has no vector twin that does): x = m 2^e with m in
/// [sqrt(1/2), sqrt(2)), log2 m = (2 / ln 2) atanh(s), s = (m - 1) / (m + 1), its odd series to
/// s^17 (|s| <= 0.1716: the first term left out is below 5e-16). Exact at powers of two (s = 0);
/// within 1e-15 of libm's log2 for every positive normal x, or one unit in the last place of the
/// result where that is coarser (|log2 x| >= 8; a test holds both). A subnormal, zero,
/// negative, infinite or NaN x gives a number of no meaning: the callers test their band first.
namespace detail {
inline constexpr double kLog2Series[9] = {
    2.0 / std::numbers::ln2 / 1.0,  2.0 / std::numbers::ln2 / 3.0,  2.0 / std::numbers::ln2 / 5.0,
    2.0 / std::numbers::ln2 / 7.0,  2.0 / std::numbers::ln2 / 9.0,  2.0 / std::numbers::ln2 / 11.0,
    2.0 / std::numbers::ln2 / 13.0, 2.0 / std::numbers::ln2 / 15.0, 2.0 / std::numbers::ln2 / 17.0};
}  // namespace detail

inline double log2(double x) {
  const auto bits = std::bit_cast<std::uint64_t>(x);
  double e = double(bits >> 52) - 1023.0;
  double m = std::bit_cast<double>((bits & 0x000fffffffffffffull) | 0x3ff0000000000000ull);
  if (m > std::numbers::sqrt2) {
    m *= 0.5;
    e += 1.0;
  }
  const double s = (m - 1.0) / (m + 1.0), z = s * s;
  double p = detail::kLog2Series[8];
  for (int k = 7; k >= 0; --k) p = std::fma(p, z, detail::kLog2Series[k]);
  return std::fma(s, p, e);
}

inline Lanes log2(Lanes x) {
  Lanes e, m;
  const __m256i mantissa = _mm256_set1_epi64x(0x000fffffffffffffll),
                one = _mm256_set1_epi64x(0x3ff0000000000000ll),
                magic = _mm256_set1_epi64x(0x4330000000000000ll);  // 2^52: its low bits an integer
  for (int h = 0; h < 2; ++h) {
    const __m256i bits = _mm256_castpd_si256(x.half[h]);
    const __m256d field = _mm256_castsi256_pd(_mm256_or_si256(_mm256_srli_epi64(bits, 52), magic));
    e.half[h] = _mm256_sub_pd(_mm256_sub_pd(field, _mm256_set1_pd(0x1p52)), _mm256_set1_pd(1023.0));
    m.half[h] = _mm256_castsi256_pd(_mm256_or_si256(_mm256_and_si256(bits, mantissa), one));
  }
  const Lanes big = compare<_CMP_GT_OQ>(m, lanes_of(std::numbers::sqrt2));
  m = select(m, m * lanes_of(0.5), big);
  e = select(e, e + lanes_of(1.0), big);
  const Lanes s = (m - lanes_of(1.0)) / (m + lanes_of(1.0)), z = s * s;
  Lanes p = lanes_of(detail::kLog2Series[8]);
  for (int k = 7; k >= 0; --k) p = fma(p, z, lanes_of(detail::kLog2Series[k]));
  return fma(s, p, e);
}

/// Both halves into `lanes` (eight doubles, 32-byte aligned).
inline void store(double* lanes, const Lanes& v) {
  _mm256_store_pd(lanes, v.half[0]);
  _mm256_store_pd(lanes + 4, v.half[1]);
}

}  // namespace solidfarm::lanes
