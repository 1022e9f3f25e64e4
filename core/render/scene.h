// The scene: exactly what the paper's figures need, a plane, a sphere and a box (each with an
// optional rotation), ray cast with Embree 3. Embree finds which surface a ray meets; the hit is
// then refined in double in closed form, because near the horizon a plane's hits lie millions of
// units away, where a float hit point has lost the fraction the texture needs.
#pragma once

#include <array>
#include <memory>
#include <vector>

#include "core/render/camera.h"
#include "core/color.h"
#include "core/job/job.h"
#include "core/vec.h"

struct RTCRayHit;   // Embree's ray and hit, for Scene::refine
struct RTCRayHit8;  // and its packet of eight

namespace solidfarm {

/// A rotation, object space to world space, from angles in degrees about x, then y, then z.
struct Rotation {
  std::array<Vec3, 3> rows{Vec3{1, 0, 0}, Vec3{0, 1, 0}, Vec3{0, 0, 1}};
  /// The rows are the unit matrix (a zero's sign aside): apply and apply_inverse give p itself,
  /// which the products give too for a finite p (but for the sign of a zero; an infinite
  /// coordinate stays infinite where the products would give NaN), without the 15 operations
  /// every pixel's kernel frame would otherwise pay four times (an unrotated body). Set with the
  /// rows by from_degrees: code that writes `rows` itself must set it too.
  bool identity = true;

  static Rotation from_degrees(const Vec3& degrees);
  Vec3 apply(const Vec3& p) const {
    if (identity) return p;
    return {dot(rows[0], p), dot(rows[1], p), dot(rows[2], p)};
  }
  Vec3 apply_inverse(const Vec3& p) const {
    if (identity) return p;
    return rows[0] * p.x + rows[1] * p.y + rows[2] * p.z;
  }
};

/// One surface of the scene. Textured bodies carry a texture index; the kernel boxes of figure 6
/// are drawn in a flat colour.
struct Body {
  Shape shape = Shape::sphere;
  Vec3 center;
  Vec3 half_size{1, 1, 1};  ///< box
  double radius = 1.0;      ///< sphere
  Vec3 normal{0, 1, 0};     ///< plane, unit
  Rotation rotation;
  int texture = -1;  ///< index into the job's textures, or -1 for `colour`
  Rgb colour{1, 1, 1};
  /// Box: its 12 triangles (made by Scene) or, with `soup`, many boxes' (figure 6), world space.
  std::vector<std::array<Vec3, 3>> triangles;
  bool soup = false;

  /// Object space of the texture: the body's centre at the origin, its rotation undone.
  Vec3 to_object(const Vec3& world) const { return rotation.apply_inverse(world - center); }
};

struct Hit {
  bool valid = false;
  int body = -1;
  double t = 0.0;     ///< distance along the unit ray: the entry
  double exit = 0.0;  ///< where the ray leaves the body (closed form; infinity for a plane)
  Vec3 point;
  Vec3 normal;                      ///< unit, turned to face the ray's origin
  bool bounded_eye_inside = false;  ///< the ray started inside the body
};

/// Eight hits side by side: Scene::intersect8's answer for a RayPacket. A lane that is not
/// `valid` (a miss) holds nothing else; hit(k) gives lane k as a Hit, a miss as Hit{}.
struct HitPacket {
  alignas(32) double t[8];
  alignas(32) double exit[8];
  alignas(32) double point[3][8];
  alignas(32) double normal[3][8];
  int body[8];
  bool valid[8];
  bool bounded_eye_inside[8];

  Hit hit(int k) const {
    Hit h;
    if (valid[k]) write(k, h);
    return h;
  }
  /// Lane k into `h` in place, field by field (a miss as Hit{}'s values). For a loop that fills
  /// an array of hits: `hits[i] = hit(k)` builds the Hit on the stack with narrow stores and
  /// copies it with wide loads, which the CPU cannot forward from those stores; in the
  /// supersampler's loop that stall cost a fifth of its time (docs/render.md, "The supersampler").
  void write(int k, Hit& h) const {
    if (!valid[k]) {
      h.valid = false;
      h.body = -1;
      h.t = h.exit = 0.0;
      h.point = h.normal = Vec3{};
      h.bounded_eye_inside = false;
      return;
    }
    h.valid = true;
    h.body = body[k];
    h.t = t[k];
    h.exit = exit[k];
    h.point = {point[0][k], point[1][k], point[2][k]};
    h.normal = {normal[0][k], normal[1][k], normal[2][k]};
    h.bounded_eye_inside = bounded_eye_inside[k];
  }
  void set(int k, const Hit& h) {
    valid[k] = h.valid;
    body[k] = h.body;
    t[k] = h.t;
    exit[k] = h.exit;
    point[0][k] = h.point.x, point[1][k] = h.point.y, point[2][k] = h.point.z;
    normal[0][k] = h.normal.x, normal[1][k] = h.normal.y, normal[2][k] = h.normal.z;
    bounded_eye_inside[k] = h.bounded_eye_inside;
  }
};

class Scene {
 public:
  explicit Scene(std::vector<Body> bodies);
  ~Scene();
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;

  /// The nearest hit of a ray from its origin; refined in double.
  Hit intersect(const Ray& ray) const;
  /// Eight rays as one Embree packet (rtcIntersect8); lanes not `active` are left out and their
  /// hits untouched. A lane's hit may depend on the packet it is in (Embree's packet traversal
  /// tests triangle edges otherwise than rtcIntersect1, and its order follows the packet), so a
  /// caller that needs the same bits every time must form each packet the same way every time:
  /// the renderer's are the pixel centres at absolute columns 8k..8k+7 of a row.
  void intersect8(const Ray (&rays)[8], const bool (&active)[8], Hit (&hits)[8]) const;
  /// The same side by side (the renderer's packets): the hits of boxes are refined four lanes at
  /// a time, with the single ray's arithmetic, so each lane's bits are the same as the single-ray
  /// refine of Embree's answer for it. Lanes not active are left as they were.
  void intersect8(const RayPacket& rays, HitPacket& hits) const;
  /// The ray's exit from a closed body as Embree reports it for a ray started just inside: the
  /// cross-check of the closed form in Hit::exit (tests).
  double exit_by_embree(const Ray& ray, const Hit& hit) const;

  const std::vector<Body>& bodies() const { return bodies_; }

 private:
  struct Embree;
  Hit refine(const Ray& ray, const ::RTCRayHit& rh) const;
  /// refine() for the lanes in `lanes` (a bit each) of `packet`, all of them hits on the box
  /// `body`; ::RTCRayHit8 is Embree's packet after the cast.
  void refine_box_lanes(int body, const RayPacket& rays, const ::RTCRayHit8& packet, unsigned lanes,
                        HitPacket& hits) const;
  /// The same for hits on the plane `body`.
  void refine_plane_lanes(int body, const RayPacket& rays, const ::RTCRayHit8& packet,
                          unsigned lanes, HitPacket& hits) const;
  /// refine() of the lanes in `lanes` of `packet`, one at a time (any body; the lanes' fallback).
  void refine_one_by_one(const RayPacket& rays, const ::RTCRayHit8& packet, unsigned lanes,
                         HitPacket& hits) const;
  std::vector<Body> bodies_;
  std::unique_ptr<Embree> embree_;
};

/// Whether the pixel whose centre ray `ray` met `hit` covers more than the surface its centre
/// sees: whether a ray through a corner of the pixel's square (the centre's direction plus or
/// minus half of `ray_dx` and of `ray_dy`, Camera::image_derivatives) misses the hit's face of a
/// box, its sphere, or its plane (beyond the horizon). In closed form, without a ray cast, so the
/// answer is the pixel's alone whatever the tile or packet. Exact for one convex body: the pixel's
/// preimage is convex, so it lies on the face (or the body) when its corners do. It sees the hit
/// body's own edges and outline, not another body passing in front (docs/kernels.md, "Edges").
/// Seen from inside, a box's inner faces meet at edges too; a sphere has none, and neither has a
/// soup of boxes (figure 6), which is not tested (false). A corner on the boundary to within
/// rounding counts as on the surface.
bool pixel_leaves_surface(const Body& body, const Hit& hit, const Ray& ray, const Vec3& ray_dx,
                          const Vec3& ray_dy);

/// The bodies of a job's objects (the job's [[object]] tables, in order).
std::vector<Body> bodies_of(const Job& job);
/// The 12 triangles of a box, world space.
std::vector<std::array<Vec3, 3>> box_triangles(const Vec3& center, const Vec3& half_size,
                                               const Vec3& axis_u, const Vec3& axis_v,
                                               const Vec3& axis_w);

}  // namespace solidfarm
