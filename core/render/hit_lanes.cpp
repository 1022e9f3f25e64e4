// Scene::refine_box_lanes and refine_plane_lanes: the hits of one box (or plane) refined for all
// eight lanes of a packet at once, the single ray's box_interval() (plane_interval()) and
// refine() lane by lane (scene.cpp has those). Split from scene.cpp because it is its own piece
// of arithmetic: the same operations in AVX2 double lanes, with the multiply-adds written out
// in both, so that every lane keeps the single ray's bits.
#include <embree3/rtcore.h>
#include <immintrin.h>

#include <bit>
#include <cmath>
#include <limits>

#include "core/lanes.h"
#include "core/render/scene.h"

namespace solidfarm {

namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();

using namespace lanes;  // core/lanes.h

// The end of refine() for a body's lanes in `mask`, whose closed form holds: the normal turned
// to face the ray's origin (refine()'s facing test, its multiply-adds in the order written out
// there) and the hit point t D + O, into `hits`: whole vectors where a half is all written,
// masked stores (the other lanes untouched) otherwise.
[[gnu::always_inline]] inline void close_hits(int body, unsigned mask, unsigned inside,
                                              const Lanes& t, const Lanes& exit, Lanes (&normal)[3],
                                              const Lanes* origin, const Lanes* direction,
                                              HitPacket& hits) {
  const Lanes facing =
      fma(normal[2], direction[2], fma(normal[0], direction[0], normal[1] * direction[1]));
  const Lanes flip = compare<_CMP_GT_OQ>(facing, lanes_of(0.0)) & lanes_of(-0.0);
  Lanes point[3];
  for (int c = 0; c < 3; ++c) {
    point[c] = fma(t, direction[c], origin[c]);
    normal[c] = normal[c] ^ flip;
  }
  for (int h = 0; h < 2; ++h) {
    const unsigned quad = mask >> (4 * h) & 15;
    if (quad == 0) continue;
    const __m256i write = _mm256_cmpeq_epi64(
        _mm256_and_si256(_mm256_set1_epi64x(quad), _mm256_setr_epi64x(1, 2, 4, 8)),
        _mm256_setr_epi64x(1, 2, 4, 8));
    const auto store = [&](double* lanes, __m256d v) {
      if (quad == 15)
        _mm256_store_pd(lanes, v);
      else
        _mm256_maskstore_pd(lanes, write, v);
    };
    const int at = 4 * h;
    store(&hits.t[at], t.half[h]);
    store(&hits.exit[at], exit.half[h]);
    for (int c = 0; c < 3; ++c) {
      store(&hits.point[c][at], point[c].half[h]);
      store(&hits.normal[c][at], normal[c].half[h]);
    }
  }
  for (unsigned m = mask; m != 0; m &= m - 1) {
    const int k = std::countr_zero(m);
    hits.valid[k] = true;
    hits.body[k] = body;
    hits.bounded_eye_inside[k] = (inside >> k & 1) != 0;
  }
}

}  // namespace

// refine() of a box's hits, all eight lanes at once: box_interval() and the rest of refine(),
// each lane's operations the single ray's, with its multiply-adds fused as the compiler fuses
// them there (the rotations R^T p = fma(p_z, R_2, fma(p_y, R_1, p_x R_0)), the normal's rotation
// fma(R_z, n_z, fma(R_x, n_x, R_y n_y)), the hit point fma(t, D, O), the facing test
// fma(n_z, D_z, fma(n_x, D_x, n_y D_y))), so a lane's bits are the single ray's. Which slab a
// lane enters and leaves by is kept as one number, (axis + 1) times the normal's sign (0 for
// none, the single ray's zero normal). A lane where Embree and the closed form disagree (its
// silhouette) goes to refine() itself; lanes outside `lanes` are computed and dropped.
void Scene::refine_box_lanes(int index, const RayPacket& rays, const RTCRayHit8& packet,
                             unsigned lanes, HitPacket& hits) const {
  const Body& body = bodies_[std::size_t(index)];
  const auto& rows = body.rotation.rows;
  const auto rotate_inverse = [&](const Lanes(&p)[3], int c) {
    return fma(p[2], lanes_of(rows[2][c]),
               fma(p[1], lanes_of(rows[1][c]), p[0] * lanes_of(rows[0][c])));
  };
  const auto rotate = [&](const Lanes(&n)[3], int i) {
    return fma(lanes_of(rows[i].z), n[2],
               fma(lanes_of(rows[i].x), n[0], lanes_of(rows[i].y) * n[1]));
  };
  const Lanes zero = lanes_of(0.0), one = lanes_of(1.0), sign_bit = lanes_of(-0.0);
  const Lanes infinity = lanes_of(kInfinity), minus_infinity = lanes_of(-kInfinity);

  Lanes origin[3], direction[3];
  for (int c = 0; c < 3; ++c) {
    origin[c] = load(rays.origin[c]);
    direction[c] = load(rays.direction[c]);
  }
  // The origin in the box's frame, o = R^T (origin - centre), and the slabs' numerators -h - o
  // and h - o: once for the packet when its lanes start at one point (the renderer's start at
  // the eye), the same operations on one lane's values.
  const int first = std::countr_zero(lanes);
  unsigned shared = lanes;
  for (int c = 0; c < 3; ++c) {
    const __m256i at = _mm256_set1_epi64x(std::bit_cast<long long>(rays.origin[c][first]));
    for (int h = 0; h < 2; ++h) {
      const int equal = _mm256_movemask_pd(
          _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_castpd_si256(origin[c].half[h]), at)));
      shared &= ~((~unsigned(equal) & 15u) << (4 * h));
    }
  }
  Lanes o[3], near_numerator[3], far_numerator[3];
  if (shared == lanes) {
    const double q[3] = {rays.origin[0][first] - body.center.x,
                         rays.origin[1][first] - body.center.y,
                         rays.origin[2][first] - body.center.z};
    for (int c = 0; c < 3; ++c) {
      const double oc = std::fma(q[2], rows[2][c], std::fma(q[1], rows[1][c], q[0] * rows[0][c]));
      o[c] = lanes_of(oc);
      near_numerator[c] = lanes_of(-body.half_size[c] - oc);
      far_numerator[c] = lanes_of(body.half_size[c] - oc);
    }
  } else {
    Lanes p[3];
    for (int c = 0; c < 3; ++c) p[c] = origin[c] - lanes_of(body.center[c]);
    for (int c = 0; c < 3; ++c) {
      const Lanes h = lanes_of(body.half_size[c]);
      o[c] = rotate_inverse(p, c);
      near_numerator[c] = (h ^ sign_bit) - o[c];
      far_numerator[c] = h - o[c];
    }
  }
  const Lanes d[3] = {rotate_inverse(direction, 0), rotate_inverse(direction, 1),
                      rotate_inverse(direction, 2)};

  // The slabs, as box_interval(): a lane parallel to a slab and outside it has no interval, one
  // parallel and inside it takes nothing from it (rare: only then are the lanes masked).
  const Lanes flat[3] = {compare<_CMP_EQ_OQ>(d[0], zero), compare<_CMP_EQ_OQ>(d[1], zero),
                         compare<_CMP_EQ_OQ>(d[2], zero)};
  const bool any_flat = (bits(flat[0] | flat[1] | flat[2]) & lanes) != 0;
  Lanes near[3], far[3], swap[3], outside = zero;
  for (int axis = 0; axis < 3; ++axis) {
    const Lanes near0 = near_numerator[axis] / d[axis], far0 = far_numerator[axis] / d[axis];
    swap[axis] = compare<_CMP_GT_OQ>(near0, far0);
    near[axis] = select(near0, far0, swap[axis]);
    far[axis] = select(far0, near0, swap[axis]);
    if (any_flat) {
      const Lanes beyond =
          compare<_CMP_GT_OQ>(and_not(sign_bit, o[axis]), lanes_of(body.half_size[axis]));
      outside = outside | (flat[axis] & beyond);
      near[axis] = select(near[axis], minus_infinity, flat[axis]);
      far[axis] = select(far[axis], infinity, flat[axis]);
    }
  }
  // The entry's normal is -axis, or +axis where the slab is crossed backwards; the exit's the
  // opposite. Stored as (axis + 1) times the sign.
  const auto near_code = [&](int axis) {
    return lanes_of(axis + 1.0) ^ and_not(swap[axis], sign_bit);
  };
  const auto far_code = [&](int axis) { return lanes_of(axis + 1.0) ^ (swap[axis] & sign_bit); };
  // box_interval() takes a slab's near when it is strictly past the entry so far (its far when
  // strictly short of the exit), so the entry is the largest near and its slab the first to
  // reach it: larger(later, earlier) keeps the earlier on a tie, as the loop does.
  const Lanes entry01 = larger(near[1], near[0]);
  Lanes entry = larger(near[2], entry01);
  const Lanes entry_code =
      select(select(compare<_CMP_GT_OQ>(near[0], minus_infinity) & near_code(0), near_code(1),
                    compare<_CMP_GT_OQ>(near[1], near[0])),
             near_code(2), compare<_CMP_GT_OQ>(near[2], entry01));
  const Lanes exit01 = smaller(far[1], far[0]);
  Lanes exit = smaller(far[2], exit01);
  const Lanes exit_code = select(select(compare<_CMP_LT_OQ>(far[0], infinity) & far_code(0),
                                        far_code(1), compare<_CMP_LT_OQ>(far[1], far[0])),
                                 far_code(2), compare<_CMP_LT_OQ>(far[2], exit01));
  entry = select(entry, infinity, outside);
  exit = select(exit, minus_infinity, outside);

  // refine(): the closed form where it agrees with Embree; from inside the body, its way out.
  const Lanes closed = compare<_CMP_GE_OQ>(exit, entry) & compare<_CMP_GT_OQ>(exit, zero);
  const Lanes inside = compare<_CMP_LE_OQ>(entry, zero);
  const Lanes t = select(entry, exit, inside);
  const Lanes surface = select(entry_code, exit_code, inside);
  const Lanes sign = (surface & sign_bit) | one;
  const Lanes axis_plus_one = and_not(sign_bit, surface);
  Lanes n[3];
  for (int c = 0; c < 3; ++c) n[c] = compare<_CMP_EQ_OQ>(axis_plus_one, lanes_of(c + 1.0)) & sign;
  Lanes normal[3] = {rotate(n, 0), rotate(n, 1), rotate(n, 2)};
  const unsigned closed_lanes = bits(closed) & lanes;
  close_hits(index, closed_lanes, bits(inside), t, exit, normal, origin, direction, hits);
  refine_one_by_one(rays, packet, lanes & ~closed_lanes, hits);
}

// refine() of a plane's hits, all eight lanes at once: plane_interval()'s two dot products
// (fused_dot's order) and its quotient, then refine()'s hit point and facing test in the orders
// written out there. A lane whose ray runs along the plane, or whose closed-form t is not past
// the eye (refine() would take the way out or Embree's float answer), goes to refine() itself.
void Scene::refine_plane_lanes(int index, const RayPacket& rays, const RTCRayHit8& packet,
                               unsigned lanes, HitPacket& hits) const {
  const Body& body = bodies_[std::size_t(index)];
  const Lanes zero = lanes_of(0.0);
  const Lanes3 origin = load3(rays.origin), direction = load3(rays.direction);
  const Lanes3 n = {lanes_of(body.normal.x), lanes_of(body.normal.y), lanes_of(body.normal.z)};
  const Lanes3 q = {lanes_of(body.center.x) - origin[0], lanes_of(body.center.y) - origin[1],
                    lanes_of(body.center.z) - origin[2]};
  const Lanes denominator = dot(direction, n);
  const Lanes t = dot(q, n) / denominator;
  const Lanes closed =
      and_not(compare<_CMP_EQ_OQ>(denominator, zero), compare<_CMP_GT_OQ>(t, zero));
  Lanes normal[3] = {n[0], n[1], n[2]};
  const unsigned closed_lanes = bits(closed) & lanes;
  close_hits(index, closed_lanes, 0u, t, lanes_of(kInfinity), normal, origin.data(),
             direction.data(), hits);
  refine_one_by_one(rays, packet, lanes & ~closed_lanes, hits);
}

void Scene::refine_one_by_one(const RayPacket& rays, const RTCRayHit8& packet, unsigned lanes,
                              HitPacket& hits) const {
  for (unsigned m = lanes; m != 0; m &= m - 1) {
    const int k = std::countr_zero(m);
    const RTCRayHit one = rtcGetRayHitFromRayHitN(
        reinterpret_cast<RTCRayHitN*>(const_cast<RTCRayHit8*>(&packet)), 8, unsigned(k));
    hits.set(k, refine(rays.ray(k), one));
  }
}

}  // namespace solidfarm
