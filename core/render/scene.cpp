#include "core/render/scene.h"

#include <embree3/rtcore.h>
#include <immintrin.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

namespace solidfarm {
namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();
// Embree 3.13.5 silently misses every ray on user geometry whose bounds pass about 1.8e18; 1e18
// works, and reaches past any horizon a 32-bit float direction can resolve.
constexpr float kPlaneReach = 1e18f;

struct Interval {
  double entry = kInfinity, exit = -kInfinity;
  Vec3 entry_normal, exit_normal;
  bool valid() const { return entry <= exit && exit > 0.0; }
};

Interval sphere_interval(const Body& body, const Ray& ray) {
  const Vec3 o = ray.origin - body.center;
  const double b = dot(o, ray.direction);
  const double c = dot(o, o) - body.radius * body.radius;
  const double discriminant = b * b - c;
  Interval in;
  if (discriminant < 0.0) return in;
  const double s = std::sqrt(discriminant);
  // The root of larger magnitude first, then the other from the product: no cancellation.
  const double q = b > 0.0 ? -b - s : -b + s;
  double t0 = q, t1 = q != 0.0 ? c / q : 0.0;
  if (t0 > t1) std::swap(t0, t1);
  in.entry = t0;
  in.exit = t1;
  in.entry_normal = normalize(ray.origin + ray.direction * t0 - body.center);
  in.exit_normal = normalize(ray.origin + ray.direction * t1 - body.center);
  return in;
}

Interval box_interval(const Body& body, const Ray& ray) {
  const Vec3 o = body.to_object(ray.origin);
  const Vec3 d = body.rotation.apply_inverse(ray.direction);
  Interval in{-kInfinity, kInfinity, {}, {}};
  int entry_axis = 0, exit_axis = 0;
  double entry_sign = 0.0, exit_sign = 0.0;
  for (int axis = 0; axis < 3; ++axis) {
    const double h = body.half_size[axis];
    if (d[axis] == 0.0) {
      if (std::abs(o[axis]) > h) return Interval{};
      continue;
    }
    double near = (-h - o[axis]) / d[axis], far = (h - o[axis]) / d[axis];
    double near_sign = -1.0;
    if (near > far) {
      std::swap(near, far);
      near_sign = 1.0;
    }
    if (near > in.entry) {
      in.entry = near;
      entry_axis = axis;
      entry_sign = near_sign;
    }
    if (far < in.exit) {
      in.exit = far;
      exit_axis = axis;
      exit_sign = -near_sign;
    }
  }
  Vec3 n_entry{}, n_exit{};
  (entry_axis == 0 ? n_entry.x : entry_axis == 1 ? n_entry.y : n_entry.z) = entry_sign;
  (exit_axis == 0 ? n_exit.x : exit_axis == 1 ? n_exit.y : n_exit.z) = exit_sign;
  in.entry_normal = body.rotation.apply(n_entry);
  in.exit_normal = body.rotation.apply(n_exit);
  return in;
}

Interval plane_interval(const Body& body, const Ray& ray) {
  // The dot products' multiply-adds written out, as refine_plane_lanes repeats them.
  Interval in;
  const double denominator = fused_dot(ray.direction, body.normal);
  if (denominator == 0.0) return in;
  const double t = fused_dot(body.center - ray.origin, body.normal) / denominator;
  in.entry = t;
  in.exit = kInfinity;
  in.entry_normal = body.normal;
  return in;
}

Interval triangle_interval(const std::array<Vec3, 3>& tri, const Ray& ray) {
  Interval in;
  const Vec3 n = normalize(cross(tri[1] - tri[0], tri[2] - tri[0]));
  const double denominator = dot(ray.direction, n);
  if (denominator == 0.0) return in;
  in.entry = in.exit = dot(tri[0] - ray.origin, n) / denominator;
  in.entry_normal = in.exit_normal = n;
  return in;
}

// The infinite plane as an Embree user geometry with a closed-form hit.
void plane_bounds(const RTCBoundsFunctionArguments* args) {
  const auto& body = *static_cast<const Body*>(args->geometryUserPtr);
  RTCBounds& b = *args->bounds_o;
  b.lower_x = b.lower_y = b.lower_z = -kPlaneReach;
  b.upper_x = b.upper_y = b.upper_z = kPlaneReach;
  // An axis-aligned plane gets a thin slab, so the BVH can cull it.
  const Vec3& n = body.normal;
  const float pad = 1e-3f;
  if (std::abs(n.x) == 1.0)
    b.lower_x = float(body.center.x) - pad, b.upper_x = float(body.center.x) + pad;
  if (std::abs(n.y) == 1.0)
    b.lower_y = float(body.center.y) - pad, b.upper_y = float(body.center.y) + pad;
  if (std::abs(n.z) == 1.0)
    b.lower_z = float(body.center.z) - pad, b.upper_z = float(body.center.z) + pad;
}

// Embree hands user geometry one ray (rtcIntersect1) or a packet of N (rtcIntersect8, the
// renderer's rows of pixel centres); every valid lane is tested on its own.
void plane_intersect(const RTCIntersectFunctionNArguments* args) {
  const auto& body = *static_cast<const Body*>(args->geometryUserPtr);
  const unsigned n = args->N;
  RTCRayN* rays = RTCRayHitN_RayN(args->rayhit, n);
  RTCHitN* hits = RTCRayHitN_HitN(args->rayhit, n);
  for (unsigned i = 0; i < n; ++i) {
    if (args->valid[i] == 0) continue;
    const Ray ray{{RTCRayN_org_x(rays, n, i), RTCRayN_org_y(rays, n, i), RTCRayN_org_z(rays, n, i)},
                  {RTCRayN_dir_x(rays, n, i), RTCRayN_dir_y(rays, n, i), RTCRayN_dir_z(rays, n, i)}};
    const Interval in = plane_interval(body, ray);
    if (!(in.entry > RTCRayN_tnear(rays, n, i) && in.entry < RTCRayN_tfar(rays, n, i))) continue;
    RTCRayN_tfar(rays, n, i) = float(in.entry);
    RTCHitN_Ng_x(hits, n, i) = float(body.normal.x);
    RTCHitN_Ng_y(hits, n, i) = float(body.normal.y);
    RTCHitN_Ng_z(hits, n, i) = float(body.normal.z);
    RTCHitN_u(hits, n, i) = RTCHitN_v(hits, n, i) = 0.0f;
    RTCHitN_primID(hits, n, i) = args->primID;
    RTCHitN_geomID(hits, n, i) = args->geomID;
    RTCHitN_instID(hits, n, i, 0) = args->context->instID[0];
  }
}

void plane_occluded(const RTCOccludedFunctionNArguments* args) {
  const auto& body = *static_cast<const Body*>(args->geometryUserPtr);
  const unsigned n = args->N;
  for (unsigned i = 0; i < n; ++i) {
    if (args->valid[i] == 0) continue;
    RTCRayN* r = args->ray;
    const Ray ray{{RTCRayN_org_x(r, n, i), RTCRayN_org_y(r, n, i), RTCRayN_org_z(r, n, i)},
                  {RTCRayN_dir_x(r, n, i), RTCRayN_dir_y(r, n, i), RTCRayN_dir_z(r, n, i)}};
    const Interval in = plane_interval(body, ray);
    if (in.entry > RTCRayN_tnear(r, n, i) && in.entry < RTCRayN_tfar(r, n, i))
      RTCRayN_tfar(r, n, i) = -std::numeric_limits<float>::infinity();
  }
}

}  // namespace

Rotation Rotation::from_degrees(const Vec3& degrees) {
  const double k = std::numbers::pi / 180.0;
  const double cx = std::cos(degrees.x * k), sx = std::sin(degrees.x * k);
  const double cy = std::cos(degrees.y * k), sy = std::sin(degrees.y * k);
  const double cz = std::cos(degrees.z * k), sz = std::sin(degrees.z * k);
  // R = Rz * Ry * Rx: about x first, then y, then z.
  Rotation r;
  r.rows[0] = {cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx};
  r.rows[1] = {sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx};
  r.rows[2] = {-sy, cy * sx, cy * cx};
  r.identity = true;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r.identity &= r.rows[std::size_t(i)][j] == (i == j ? 1.0 : 0.0);
  return r;
}

// Embree's device and scene; the error callback records the first error, which the constructor
// turns into an exception once Embree has returned (an exception must not cross Embree's C frames).
struct Scene::Embree {
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  std::string error;

  ~Embree() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

namespace {
void record_error(void* user, RTCError code, const char* message) {
  auto& error = *static_cast<std::string*>(user);
  if (error.empty()) error = "Embree error " + std::to_string(int(code)) + ": " + message;
}

void fill_triangles(RTCGeometry geometry, const std::vector<std::array<Vec3, 3>>& triangles) {
  auto* vertices = static_cast<float*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0,
                                                               RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                                                               3 * triangles.size()));
  auto* indices = static_cast<unsigned*>(
      rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                              3 * sizeof(unsigned), triangles.size()));
  if (!vertices || !indices) return;  // the error callback has the reason
  for (std::size_t i = 0; i < triangles.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      vertices[9 * i + 3 * k + 0] = float(triangles[i][k].x);
      vertices[9 * i + 3 * k + 1] = float(triangles[i][k].y);
      vertices[9 * i + 3 * k + 2] = float(triangles[i][k].z);
      indices[3 * i + k] = unsigned(3 * i + k);
    }
  }
}
}  // namespace

std::vector<std::array<Vec3, 3>> box_triangles(const Vec3& center, const Vec3& half_size,
                                               const Vec3& axis_u, const Vec3& axis_v,
                                               const Vec3& axis_w) {
  auto corner = [&](int i) {
    return center + axis_u * ((i & 1 ? 1 : -1) * half_size.x) +
           axis_v * ((i & 2 ? 1 : -1) * half_size.y) + axis_w * ((i & 4 ? 1 : -1) * half_size.z);
  };
  // Two triangles for each face, the face given by its four corners in order around it.
  static constexpr int kFaces[6][4] = {{0, 2, 6, 4}, {1, 5, 7, 3}, {0, 4, 5, 1},
                                       {2, 3, 7, 6}, {0, 1, 3, 2}, {4, 6, 7, 5}};
  std::vector<std::array<Vec3, 3>> out;
  out.reserve(12);
  for (const auto& f : kFaces) {
    out.push_back({corner(f[0]), corner(f[1]), corner(f[2])});
    out.push_back({corner(f[0]), corner(f[2]), corner(f[3])});
  }
  return out;
}

Scene::Scene(std::vector<Body> bodies) : bodies_(std::move(bodies)), embree_(new Embree) {
  embree_->device = rtcNewDevice(nullptr);
  if (!embree_->device) throw std::runtime_error("cannot create an Embree device");
  rtcSetDeviceErrorFunction(embree_->device, record_error, &embree_->error);
  embree_->scene = rtcNewScene(embree_->device);

  for (std::size_t i = 0; i < bodies_.size(); ++i) {
    Body& body = bodies_[i];
    RTCGeometry geometry = nullptr;
    if (body.shape == Shape::plane) {
      geometry = rtcNewGeometry(embree_->device, RTC_GEOMETRY_TYPE_USER);
      rtcSetGeometryUserPrimitiveCount(geometry, 1);
      rtcSetGeometryUserData(geometry, &body);
      rtcSetGeometryBoundsFunction(geometry, plane_bounds, nullptr);
      rtcSetGeometryIntersectFunction(geometry, plane_intersect);
      rtcSetGeometryOccludedFunction(geometry, plane_occluded);
    } else if (body.shape == Shape::sphere) {
      geometry = rtcNewGeometry(embree_->device, RTC_GEOMETRY_TYPE_SPHERE_POINT);
      auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(
          geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4, 4 * sizeof(float), 1));
      if (v) {
        v[0] = float(body.center.x);
        v[1] = float(body.center.y);
        v[2] = float(body.center.z);
        v[3] = float(body.radius);
      }
    } else {
      if (body.triangles.empty()) {
        body.triangles =
            box_triangles(body.center, body.half_size, body.rotation.apply({1, 0, 0}),
                          body.rotation.apply({0, 1, 0}), body.rotation.apply({0, 0, 1}));
      }
      geometry = rtcNewGeometry(embree_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
      fill_triangles(geometry, body.triangles);
    }
    if (!geometry) break;
    rtcCommitGeometry(geometry);
    // Geometry ID = index into bodies_, so a hit names its body directly.
    rtcAttachGeometryByID(embree_->scene, geometry, unsigned(i));
    rtcReleaseGeometry(geometry);
  }
  rtcCommitScene(embree_->scene);
  if (!embree_->error.empty()) throw std::runtime_error(embree_->error);
}

Scene::~Scene() = default;

namespace {
RTCRayHit embree_ray(const Ray& ray, double tnear) {
  RTCRayHit rh{};
  rh.ray.org_x = float(ray.origin.x);
  rh.ray.org_y = float(ray.origin.y);
  rh.ray.org_z = float(ray.origin.z);
  rh.ray.dir_x = float(ray.direction.x);
  rh.ray.dir_y = float(ray.direction.y);
  rh.ray.dir_z = float(ray.direction.z);
  rh.ray.tnear = float(tnear);
  rh.ray.tfar = std::numeric_limits<float>::infinity();
  rh.ray.mask = ~0u;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  return rh;
}
}  // namespace

Hit Scene::intersect(const Ray& ray) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit rh = embree_ray(ray, 0.0);
  rtcIntersect1(embree_->scene, &context, &rh);
  return refine(ray, rh);
}

void Scene::intersect8(const Ray (&rays)[8], const bool (&active)[8], Hit (&hits)[8]) const {
  RayPacket packet;
  for (int k = 0; k < 8; ++k) {
    packet.active[k] = active[k];
    packet.set(k, rays[k]);
  }
  HitPacket answer;
  intersect8(packet, answer);
  for (int k = 0; k < 8; ++k)
    if (active[k]) answer.write(k, hits[k]);
}

void Scene::intersect8(const RayPacket& rays, HitPacket& hits) const {
  alignas(32) int valid[8];
  RTCRayHit8 packet;
  const auto to_float = [](const double* v) {
    return _mm256_set_m128(_mm256_cvtpd_ps(_mm256_load_pd(v + 4)),
                           _mm256_cvtpd_ps(_mm256_load_pd(v)));
  };
  const auto fill = [](float* lanes, float value) {
    _mm256_store_ps(lanes, _mm256_set1_ps(value));
  };
  const auto fill_int = [](unsigned* lanes, unsigned value) {
    _mm256_store_si256(reinterpret_cast<__m256i*>(lanes), _mm256_set1_epi32(int(value)));
  };
  _mm256_store_ps(packet.ray.org_x, to_float(rays.origin[0]));
  _mm256_store_ps(packet.ray.org_y, to_float(rays.origin[1]));
  _mm256_store_ps(packet.ray.org_z, to_float(rays.origin[2]));
  _mm256_store_ps(packet.ray.dir_x, to_float(rays.direction[0]));
  _mm256_store_ps(packet.ray.dir_y, to_float(rays.direction[1]));
  _mm256_store_ps(packet.ray.dir_z, to_float(rays.direction[2]));
  fill(packet.ray.tnear, 0.0f);
  fill(packet.ray.time, 0.0f);
  fill(packet.ray.tfar, std::numeric_limits<float>::infinity());
  fill_int(packet.ray.mask, ~0u);
  fill_int(packet.ray.id, 0);
  fill_int(packet.ray.flags, 0);
  fill(packet.hit.Ng_x, 0.0f);
  fill(packet.hit.Ng_y, 0.0f);
  fill(packet.hit.Ng_z, 0.0f);
  fill(packet.hit.u, 0.0f);
  fill(packet.hit.v, 0.0f);
  fill_int(packet.hit.primID, 0);
  fill_int(packet.hit.geomID, RTC_INVALID_GEOMETRY_ID);
  fill_int(packet.hit.instID[0], RTC_INVALID_GEOMETRY_ID);
  // The lanes' activity as one vector store: Embree reads valid[] as one vector, which eight
  // narrow stores just before would stall (store forwarding).
  std::uint64_t active_bytes;
  std::memcpy(&active_bytes, rays.active, sizeof active_bytes);
  const __m256i lane_active = _mm256_cmpgt_epi32(
      _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(std::int64_t(active_bytes))), _mm256_setzero_si256());
  _mm256_store_si256(reinterpret_cast<__m256i*>(valid), lane_active);
  const unsigned active = unsigned(_mm256_movemask_ps(_mm256_castsi256_ps(lane_active)));
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  rtcIntersect8(valid, embree_->scene, &context, &packet);

  // The hits, a body at a time: a box's lanes together, any other body's one by one.
  const __m256i geometry = _mm256_load_si256(reinterpret_cast<const __m256i*>(packet.hit.geomID));
  const auto lanes_of = [&](unsigned id) {
    return unsigned(_mm256_movemask_ps(
        _mm256_castsi256_ps(_mm256_cmpeq_epi32(geometry, _mm256_set1_epi32(int(id))))));
  };
  const unsigned missed = active & lanes_of(RTC_INVALID_GEOMETRY_ID);
  for (unsigned m = missed; m != 0; m &= m - 1) hits.valid[std::countr_zero(m)] = false;
  unsigned todo = active & ~missed;
  while (todo != 0) {
    const unsigned body = packet.hit.geomID[std::countr_zero(todo)];
    const unsigned same = todo & lanes_of(body);
    todo &= ~same;
    if (bodies_[body].shape == Shape::box && !bodies_[body].soup) {
      refine_box_lanes(int(body), rays, packet, same, hits);
      continue;
    }
    if (bodies_[body].shape == Shape::plane) {
      refine_plane_lanes(int(body), rays, packet, same, hits);
      continue;
    }
    refine_one_by_one(rays, packet, same, hits);
  }
}

Hit Scene::refine(const Ray& ray, const RTCRayHit& rh) const {
  Hit hit;
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return hit;

  const Body& body = bodies_[rh.hit.geomID];
  Interval in;
  switch (body.shape) {
    case Shape::plane:
      in = plane_interval(body, ray);
      break;
    case Shape::sphere:
      in = sphere_interval(body, ray);
      break;
    case Shape::box:
      in = body.soup ? triangle_interval(body.triangles[rh.hit.primID], ray)
                     : box_interval(body, ray);
      break;
  }
  hit.valid = true;
  hit.body = int(rh.hit.geomID);
  if (in.exit >= in.entry && in.exit > 0.0) {
    // The closed form, in double. A ray from inside a closed body meets it on the way out.
    hit.bounded_eye_inside = in.entry <= 0.0;
    hit.t = hit.bounded_eye_inside ? in.exit : in.entry;
    hit.normal = hit.bounded_eye_inside ? in.exit_normal : in.entry_normal;
    hit.exit = in.exit;
  } else {
    // Embree and the closed form disagree at a silhouette edge: keep Embree's float answer.
    hit.t = rh.ray.tfar;
    hit.exit = rh.ray.tfar;
    hit.normal = normalize(Vec3{rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z});
  }
  // The hit point and the facing test with their multiply-adds written out, in the orders the
  // lanes (hit_lanes.cpp) repeat.
  const Vec3 &o = ray.origin, &d = ray.direction;
  hit.point = {std::fma(hit.t, d.x, o.x), std::fma(hit.t, d.y, o.y), std::fma(hit.t, d.z, o.z)};
  const Vec3& n = hit.normal;
  if (std::fma(n.z, d.z, std::fma(n.x, d.x, n.y * d.y)) > 0.0) hit.normal = -hit.normal;
  return hit;
}

double Scene::exit_by_embree(const Ray& ray, const Hit& hit) const {
  // Start just inside the entry point; the first surface met is then the way out.
  const double step = 1e-4 * std::max(1.0, hit.t);
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit rh = embree_ray(ray, hit.t + step);
  rtcIntersect1(embree_->scene, &context, &rh);
  if (rh.hit.geomID != unsigned(hit.body)) return kInfinity;
  return rh.ray.tfar;
}

bool pixel_leaves_surface(const Body& body, const Hit& hit, const Ray& ray, const Vec3& ray_dx,
                          const Vec3& ray_dy) {
  if (!hit.valid || body.soup) return false;
  // The corners' directions, unnormalised: the camera's ray direction is linear in the image
  // point before it is normalised, and ray_dx, ray_dy are its derivatives over that same length.
  const double offsets[4][2] = {{-0.5, -0.5}, {0.5, -0.5}, {-0.5, 0.5}, {0.5, 0.5}};
  Vec3 corners[4];
  for (int c = 0; c < 4; ++c)
    corners[c] = ray.direction + ray_dx * offsets[c][0] + ray_dy * offsets[c][1];
  // A corner on the boundary to within rounding counts as on the surface: the square's samples
  // never fall on its closed edge, and a horizon or face edge that runs exactly along a pixel
  // boundary (figure 4's horizon is the top of row 95) must not send a whole row of pixels that
  // do not cross it to supersampling.
  constexpr double kSlack = 1e-12;
  switch (body.shape) {
    case Shape::plane:
      // hit.normal faces the eye: a corner ray meets the plane in front iff it heads against it.
      for (const Vec3& d : corners)
        if (!(dot(d, hit.normal) < kSlack * length(d))) return true;
      return false;
    case Shape::sphere: {
      // Seen from inside, a sphere is all there is: no edge.
      if (hit.bounded_eye_inside) return false;
      const Vec3 to_centre = body.center - ray.origin;
      const double r2 = body.radius * body.radius;
      for (const Vec3& d : corners) {
        const double along = dot(to_centre, d), dd = dot(d, d);
        // The line misses the ball, or meets it behind the eye (the eye is outside).
        if (!(along > 0.0) ||
            !(dot(to_centre, to_centre) * dd - along * along <= r2 * dd * (1.0 + kSlack)))
          return true;
      }
      return false;
    }
    case Shape::box: {
      // Object space: the face is x_k = f h_k, k the axis of the hit's normal n. n faces the eye,
      // so the face is on n's side seen from outside (f = sign n_k) and on the other seen from
      // inside (f = -sign n_k); either way a corner ray in direction D meets the face's plane
      // ahead iff it heads against n, sign(n_k) D_k < 0, at tau = (f h_k - e_k) / D_k, and inside
      // the face iff |e_i + tau D_i| <= h_i for the other two axes: multiplied through by |D_k|,
      // no division.
      const Vec3 e = body.to_object(ray.origin);
      const Vec3 n = body.rotation.apply_inverse(hit.normal);
      int k = 0;
      for (int i = 1; i < 3; ++i)
        if (std::abs(n[i]) > std::abs(n[k])) k = i;
      const double s = n[k] > 0.0 ? 1.0 : -1.0;
      const double f = hit.bounded_eye_inside ? -s : s;
      const double h[3] = {body.half_size.x, body.half_size.y, body.half_size.z};
      const double across = f * h[k] - e[k];
      for (const Vec3& corner : corners) {
        const Vec3 d = body.rotation.apply_inverse(corner);
        if (!(s * d[k] < 0.0)) return true;
        const double dk = std::abs(d[k]);
        for (int i = 0; i < 3; ++i) {
          if (i == k) continue;
          if (!(std::abs(e[i] * d[k] + across * d[i]) <= h[i] * dk * (1.0 + kSlack))) return true;
        }
      }
      return false;
    }
  }
  return false;
}

std::vector<Body> bodies_of(const Job& job) {
  std::vector<Body> bodies;
  for (const ObjectParams& object : job.objects) {
    Body body;
    body.shape = object.shape;
    body.center = object.center;
    body.half_size = object.size * 0.5;
    body.radius = object.radius;
    body.normal = normalize(object.normal);
    body.rotation = Rotation::from_degrees(object.rotation);
    body.texture = object.texture;
    bodies.push_back(std::move(body));
  }
  return bodies;
}

}  // namespace solidfarm
