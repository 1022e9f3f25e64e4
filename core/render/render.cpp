#include "core/render/render.h"

#include <pmmintrin.h>
#include <tbb/blocked_range2d.h>
#include <tbb/parallel_for.h>
#include <xmmintrin.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cassert>
#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <new>
#include <optional>
#include <tuple>
#include <type_traits>

#include "core/render/camera.h"
#include "core/quadrature/kernel.h"
#include "core/quadrature/composite.h"
#include "core/quadrature/cubature.h"
#include "core/quadrature/quadrature.h"
#include "core/render/scene.h"
#include "core/texture/texture.h"

namespace solidfarm {

TileBuffer::TileBuffer(const Rect& r)
    : rect(r),
      rgb(3 * std::size_t(std::max(0L, r.area()))),
      evals(std::size_t(std::max(0L, r.area()))),
      flags(std::size_t(std::max(0L, r.area()))) {}

void TileBuffer::blit(const TileBuffer& tile) {
  const int w = rect.width();
  for (int y = tile.rect.y0; y < tile.rect.y1; ++y) {
    const std::size_t src = std::size_t(y - tile.rect.y0) * tile.rect.width();
    const std::size_t dst = std::size_t(y - rect.y0) * w + (tile.rect.x0 - rect.x0);
    const std::size_t n = tile.rect.width();
    std::copy_n(tile.rgb.begin() + 3 * src, 3 * n, rgb.begin() + 3 * dst);
    std::copy_n(tile.evals.begin() + src, n, evals.begin() + dst);
    std::copy_n(tile.flags.begin() + src, n, flags.begin() + dst);
  }
}

bool same_floats(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

bool same_bits(const TileBuffer& a, const TileBuffer& b) {
  return a.rect == b.rect && same_floats(a.rgb, b.rgb) && a.evals == b.evals && a.flags == b.flags;
}

void set_rendering_fp_state() {
  _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
  _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
}

std::vector<Rect> split_into_tiles(int width, int height, int edge) {
  std::vector<Rect> tiles;
  for (int y = 0; y < height; y += edge)
    for (int x = 0; x < width; x += edge)
      tiles.push_back({x, y, std::min(x + edge, width), std::min(y + edge, height)});
  return tiles;
}

namespace {

/// What one pixel's texture filtering produced, before shading.
struct Filtered {
  Rgb colour;
  long evaluations = 0;
  std::uint8_t flags = 0;
};


}  // namespace

struct Renderer::Impl {
  Job job;
  std::vector<Texture> textures;
  std::unique_ptr<Scene> scene;
  Vec3 to_light;  // unit, towards the light
  /// Where a body's pixels are, for the octave mode and the compensated clamp: each octave's mean
  /// there (a lattice slice's own, docs/textures.md; empty where the 3-d means serve) and the
  /// statistics of the octave mode's plans over them.
  struct Slice {
    std::vector<double> means;
    OctaveStats stats;
  };
  /// Per body: one Slice, a plane along a lattice axis of its texture having its slice's means;
  /// or, when a variant needs them, six for a box, whose faces are lattice slices too (object
  /// space -x, +x, -y, +y, -z, +z: box_face; docs/octave.md, "Box faces").
  std::vector<std::vector<Slice>> slices;

  explicit Impl(const Job& j) : job(j), to_light(-normalize(j.light.direction)) {
    for (const NamedTexture& t : job.textures) textures.emplace_back(t.params);
    std::vector<Body> bodies = bodies_of(job);
    if (job.kernel_view.enabled) bodies.push_back(kernel_boxes(bodies));
    bool compensated = false;
    for (const VariantParams& v : job.variants)
      compensated |= (v.mode == Mode::clamp && v.clamp.compensation != Compensation::none) ||
                     v.mode == Mode::octave;
    if (job.reference)
      compensated |= (job.reference->mode == Mode::clamp &&
                      job.reference->clamp.compensation != Compensation::none) ||
                     job.reference->mode == Mode::octave;
    slices.resize(bodies.size());
    // A box face's slice depends on its texture, its axis and where it crosses it in object space
    // (the box's centre is the object-space origin): boxes of one texture and size share theirs,
    // taken once (about 3 ms an 8-octave slice).
    std::map<std::tuple<int, int, double>, Slice> faces;
    for (std::size_t i = 0; i < bodies.size(); ++i) {
      const Body& b = bodies[i];
      if (b.texture < 0) {
        slices[i].resize(1);
        continue;
      }
      const Texture& t = textures[std::size_t(b.texture)];
      if (compensated && b.shape == Shape::box && !b.soup) {
        for (int face = 0; face < 6; ++face) {
          // The slice's axis as a plane body along it takes it (+e_k, whichever side), so a face
          // and a plane on the same slice have the same means bit for bit.
          const int k = face / 2;
          Vec3 axis{};
          (k == 0 ? axis.x : k == 1 ? axis.y : axis.z) = 1.0;
          const double along = face % 2 == 1 ? b.half_size[k] : -b.half_size[k];
          const auto [at, fresh] = faces.try_emplace({b.texture, k, along});
          if (fresh) {
            at->second.means = t.slice_octave_means(axis, along);
            at->second.stats = t.octave_stats(at->second.means);
          }
          slices[i].push_back(at->second);
        }
        continue;
      }
      Slice slice;
      if (compensated && b.shape == Shape::plane && !b.soup)
        slice.means = t.slice_octave_means(b.rotation.apply_inverse(b.normal));
      slice.stats = t.octave_stats(slice.means);
      slices[i].push_back(std::move(slice));
    }
    scene = std::make_unique<Scene>(std::move(bodies));
  }

  Footprint footprint(const Camera& camera, const Ray& ray, const Hit& hit) const {
    Footprint f;
    f.hit = hit.point;
    f.normal = hit.normal;
    f.eye = ray.origin;
    f.ray_direction = ray.direction;
    f.camera_right = camera.right();
    f.camera_up = camera.up();
    f.distance = hit.t;
    f.cone = camera.cone();
    f.entry = hit.t;
    f.exit = hit.exit;
    return f;
  }

  // Figure 6: the K_surf boxes of a small image of the job's camera, as one triangle soup.
  Body kernel_boxes(const std::vector<Body>& bodies) const {
    const KernelView& view = job.kernel_view;
    const Scene probe(bodies);
    const Camera camera(job.camera, view.width, view.height);
    Body soup;
    soup.shape = Shape::box;
    soup.soup = true;
    soup.colour = {0.95, 0.55, 0.15};
    for (int y = 0; y < view.height; ++y) {
      for (int x = 0; x < view.width; ++x) {
        const Ray ray = camera.ray(x + 0.5, y + 0.5);
        const Hit hit = probe.intersect(ray);
        if (!hit.valid || hit.body != view.object) continue;
        const Box box = surface_box(footprint(camera, ray, hit), view.depth, view.spread);
        const Vec3 half = Vec3{box.half_u, box.half_v, box.half_w} * view.shrink;
        for (const auto& tri : box_triangles(box.center, half, box.u, box.v, box.w))
          soup.triangles.push_back(tri);
      }
    }
    return soup;
  }

  /// The face of a box body a point is on (object space -x, +x, -y, +y, -z, +z): its coordinate
  /// nearest its face, the first axis on a tie.
  static int box_face(const Body& b, const Vec3& world_point) {
    const Vec3 p = b.to_object(world_point);
    const double rx = std::abs(p.x) / b.half_size.x, ry = std::abs(p.y) / b.half_size.y,
                 rz = std::abs(p.z) / b.half_size.z;
    if (rx >= ry && rx >= rz) return p.x >= 0.0 ? 1 : 0;
    if (ry >= rz) return p.y >= 0.0 ? 3 : 2;
    return p.z >= 0.0 ? 5 : 4;
  }
  /// The Slice where a hit on `body` at `point` is: its face's on a box that has them, else the
  /// body's one.
  const Slice& slice_at(int body, const Vec3& point) const {
    const std::vector<Slice>& on = slices[std::size_t(body)];
    if (on.size() == 1) return on[0];
    return on[std::size_t(box_face(scene->bodies()[std::size_t(body)], point))];
  }

  /// The statistics of the face every hit lane of a packet on box `body` is on, or none when they
  /// are on two faces (out of line: a plane's packets, the octave frames' most, never come here).
  [[gnu::noinline]] const OctaveStats* packet_face_stats(int body, const HitPacket& hits,
                                                         unsigned hit_lanes) const {
    const Body& on = scene->bodies()[std::size_t(body)];
    const auto face_of = [&](unsigned lane) {
      return box_face(on, {hits.point[0][lane], hits.point[1][lane], hits.point[2][lane]});
    };
    const int face = face_of(unsigned(std::countr_zero(hit_lanes)));
    for (unsigned b = hit_lanes; b != 0; b &= b - 1)
      if (face_of(unsigned(std::countr_zero(b))) != face) return nullptr;
    return &slices[std::size_t(body)][std::size_t(face)].stats;
  }

  Rgb shade(const Hit& hit, const Rgb& colour) const { return shade(hit.normal, colour); }
  Rgb shade(const Vec3& normal, const Rgb& colour) const { return colour * shade_factor(normal); }
  /// Ambient plus diffuse: what shade() multiplies a colour by (point_lanes takes it ahead).
  double shade_factor(const Vec3& normal) const {
    const double diffuse = std::max(0.0, dot(normal, to_light));
    return job.light.ambient + (1.0 - job.light.ambient) * diffuse;
  }

  // `dx`, `dy`: the centre ray's image derivatives (Camera::image_derivatives), which only the
  // pixel kernel reads.
  Box kernel_box(const VariantParams& variant, const Footprint& f, const Vec3& dx,
                 const Vec3& dy) const {
    switch (variant.kernel) {
      case KernelKind::surface:
        return surface_box(f, variant.depth, variant.spread);
      case KernelKind::ray:
        return ray_box(f, variant.depth, variant.spread);
      case KernelKind::pixel:
        return pixel_box(f, dx, dy, variant.weight, variant.depth, variant.spread);
    }
    return {};
  }

  // The weight's equivalent box (docs/octave.md), taken once: the Gaussian's needs exp and erf.
  static double averaging(Weight weight) {
    static const std::array<double, 3> factor = {
        equivalent_box_factor(pixel_filter_second_moment(Weight::box)),
        equivalent_box_factor(pixel_filter_second_moment(Weight::bartlett)),
        equivalent_box_factor(pixel_filter_second_moment(Weight::gaussian))};
    return factor[std::size_t(weight)];
  }

  /// The pixels of a Gauss, octave or point variant, gathered (Batching::rows) over a task's rows
  /// by filter() (`pending`), or by gather_point() (`point_pending`: a point variant's hit
  /// points): their nodes go to each texture in one call a rule (flush), which finishes and
  /// stores them. One per render task.
  struct RowBatch {
    const std::vector<FixedRule>* rules = nullptr;  ///< fixed_rules(variant); none for point
    std::size_t textures = 0;
    struct Pending {
      std::size_t group, first;  ///< its rule and texture (group_of), its first node's value
      Vec3 normal;               ///< the hit's, for shading
      std::uint8_t flags;
      float* rgb;
      std::uint32_t* evals;
      std::uint8_t* pixel_flags;
    };
    std::vector<Pending> pending;
    std::size_t nodes = 0;                       ///< the pending pixels' nodes
    std::vector<std::vector<NodeFrame>> frames;  ///< per group, in the order of `pending`
    /// The octave mode: per group, each frame's plan; a group's first frames[group].size() are
    /// its pending pixels', and the one after them is where filter() plans the next pixel (kept
    /// from flush to flush, so that no plan is copied or cleared).
    std::vector<std::vector<OctavePlan>> plans;
    /// The octave mode: each frame has its plan (eval_octave); plans is empty for any other.
    bool octave() const { return !plans.empty(); }
    std::vector<std::vector<Vec3>> points;       ///< point mode: per texture, the hit points
    /// Point mode: a gathered pixel (gather_point), 16 bytes where `pending`'s records are 64 (a
    /// point pixel's whole cost is a few nanoseconds more than its evaluation).
    struct PointPending {
      double shading;       ///< shade_factor of its hit's normal
      std::uint32_t pixel;  ///< its index in `tile`
      std::uint32_t value;  ///< its point's index in points[texture]; its colour is then at
                            ///< values[start[texture] + value] (flush_points)
    };
    std::vector<PointPending> point_pending;
    std::vector<std::uint32_t> point_texture;    ///< each point_pending's texture
    TileBuffer* tile = nullptr;  ///< the task's tile: where point_pending's pixels go
    std::vector<std::size_t> start;              ///< per group, its first value in `values`
    std::vector<Rgb> values;

    std::size_t group_of(std::size_t rule, std::size_t texture) const {
      return rule * textures + texture;
    }

    /// Ready for a task of a render with these rules. Whatever an earlier task left (one that
    /// threw before its flush) is dropped: its pixels' pointers are into a tile that is gone.
    void reset(const std::vector<FixedRule>& variant_rules, bool octave_mode,
               std::size_t texture_count) {
      rules = &variant_rules;
      textures = texture_count;
      pending.clear();
      nodes = 0;
      frames.resize(rules->size() * textures);
      for (auto& f : frames) f.clear();
      plans.resize(octave_mode ? frames.size() : 0);
      points.resize(rules->empty() ? textures : 0);
      for (auto& p : points) p.clear();
      point_pending.clear();
      point_texture.clear();
      tile = nullptr;
      start.resize(std::max(frames.size(), points.size()));
    }
  };

  /// A task's gathered nodes are evaluated after the first packet of pixels that brings them to
  /// this many (and at the task's end): a few of the texture's 64-point chunks, and never more
  /// than a packet's pixels past it.
  static constexpr std::size_t kRowBatchNodes = 256;

  /// The rules of a Gauss variant's pixels, one for each of filter()'s Gauss branches it can
  /// take: Radon's; Gauss over a flat pixel kernel, then the full product for a pixel kernel with
  /// depth (flat where the ray leaves the body at once; a plane's exit is at infinity, so it gets
  /// the full product); the full product for the others.
  /// An octave variant's: the composite rule where it is Gauss over a flat box, then where it is
  /// the full product (kOctaveFlat, kOctaveFull; other pixels are finished one at a time).
  /// Empty for every other mode.
  static std::vector<FixedRule> fixed_rules(const VariantParams& variant) {
    if (variant.mode == Mode::octave)
      return {FixedRule::gauss_flat(variant.weight, variant.gauss),
              FixedRule::gauss(variant.weight, variant.gauss)};
    if (variant.mode != Mode::gauss) return {};
    if (variant.gauss.cubature == GaussCubature::radon) return {FixedRule::radon()};
    if (variant.kernel == KernelKind::pixel)
      return {FixedRule::gauss_flat(variant.weight, variant.gauss),
              FixedRule::gauss(variant.weight, variant.gauss)};
    return {FixedRule::gauss(variant.weight, variant.gauss)};
  }

  static constexpr std::size_t kOctaveFlat = 0, kOctaveFull = 1;

  /// Which of fixed_rules(variant) filter() integrates this box by: its branches for Gauss in
  /// their order (Radon's rule, a flat pixel kernel, the product rule).
  static std::size_t fixed_rule_of(const VariantParams& variant, const Box& box) {
    if (variant.gauss.cubature == GaussCubature::radon) return 0;
    if (variant.kernel == KernelKind::pixel) return box.half_w == 0.0 ? 0 : 1;
    return 0;
  }

  /// The finished colours of the gathered pixels: each group's nodes in one call to its
  /// texture, then each pixel's integral, shaded and stored, in the order they were gathered.
  void flush(RowBatch& batch) const {
    if (batch.rules->empty()) return flush_points(batch);
    if (batch.pending.empty()) return;
    const std::vector<FixedRule>& rules = *batch.rules;
    std::size_t total = 0;
    for (std::size_t g = 0; g < batch.frames.size(); ++g) {
      batch.start[g] = total;
      total += batch.frames[g].size() * rules[g / batch.textures].nodes().size();
    }
    batch.values.resize(total);
    for (std::size_t g = 0; g < batch.frames.size(); ++g) {
      if (batch.frames[g].empty()) continue;
      const std::span<const Vec3> nodes = rules[g / batch.textures].nodes();
      const std::span<Rgb> out(batch.values.data() + batch.start[g],
                               batch.frames[g].size() * nodes.size());
      const Texture& texture = textures[g % batch.textures];
      if (batch.octave()) {
        texture.eval_octave(
            batch.frames[g],
            std::span<const OctavePlan>(batch.plans[g].data(), batch.frames[g].size()), nodes, out);
      } else {
        texture.eval(batch.frames[g], nodes, out);
      }
      batch.frames[g].clear();
    }
    for (const RowBatch::Pending& p : batch.pending) {
      const FixedRule& rule = rules[p.group / batch.textures];
      const Rgb colour = rule.integral(batch.values.data() + batch.start[p.group] + p.first);
      store(shade(p.normal, colour), long(rule.nodes().size()), p.flags, p.rgb, *p.evals,
            *p.pixel_flags);
    }
    batch.pending.clear();
    batch.nodes = 0;
  }

  /// flush() for point sampling: each texture's points in one call, as filter() gives them one
  /// at a time (one evaluation, no flag), each pixel's colour times its shading factor.
  void flush_points(RowBatch& batch) const {
    if (batch.point_pending.empty()) return;
    std::size_t total = 0;
    for (std::size_t t = 0; t < batch.points.size(); ++t) {
      batch.start[t] = total;
      total += batch.points[t].size();
    }
    batch.values.resize(total);
    for (std::size_t t = 0; t < batch.points.size(); ++t) {
      textures[t].eval(batch.points[t], std::span<Rgb>(batch.values.data() + batch.start[t],
                                                       batch.points[t].size()));
      batch.points[t].clear();
    }
    TileBuffer& tile = *batch.tile;
    for (std::size_t n = 0; n < batch.point_pending.size(); ++n) {
      const RowBatch::PointPending& p = batch.point_pending[n];
      const std::size_t value = batch.start[batch.point_texture[n]] + p.value;
      store(batch.values[value] * p.shading, 1, 0, &tile.rgb[3 * std::size_t(p.pixel)],
            tile.evals[p.pixel], tile.flags[p.pixel]);
    }
    batch.point_pending.clear();
    batch.point_texture.clear();
    batch.nodes = 0;
  }

  /// A point-sampled pixel of a textured body into `batch`: its hit point in the body's object
  /// space and its shading factor (flush_points finishes it: the colour times the factor, which
  /// is what shade() computes). Apart from filter(), whose prologue every point pixel would
  /// otherwise pay.
  static void gather_point(RowBatch& batch, const Body& body, const Vec3& point, double shading,
                           std::size_t pixel) {
    const std::size_t t = std::size_t(body.texture);
    std::vector<Vec3>& points = batch.points[t];
    batch.point_pending.push_back({shading, std::uint32_t(pixel), std::uint32_t(points.size())});
    batch.point_texture.push_back(std::uint32_t(t));
    points.push_back(body.to_object(point));
    ++batch.nodes;
  }

  /// Point sampling without edges: lanes [k0, k1) of a packet, whose pixels are tile pixels
  /// first, first + 1, ... . What pixel_at does for them, the same bits, without copying each
  /// lane's ray and hit out of the packet or filling a 64-byte record a pixel: a point pixel's
  /// own work is a few nanoseconds beside its evaluation (docs/render.md, "Point frames").
  void point_lanes(const HitPacket& hits, int k0, int k1, std::size_t first, TileBuffer& tile,
                   RowBatch& batch) const {
    const std::vector<Body>& bodies = scene->bodies();
    for (int k = k0; k < k1; ++k) {
      const std::size_t i = first + std::size_t(k - k0);
      float* rgb = &tile.rgb[3 * i];
      if (!hits.valid[k]) {
        store(job.light.background, 0, 0, rgb, tile.evals[i], tile.flags[i]);
        continue;
      }
      const Body& body = bodies[std::size_t(hits.body[k])];
      const double shading =
          shade_factor({hits.normal[0][k], hits.normal[1][k], hits.normal[2][k]});
      if (body.texture < 0) {
        store(body.colour * shading, 0, 0, rgb, tile.evals[i], tile.flags[i]);
        continue;
      }
      gather_point(batch, body, {hits.point[0][k], hits.point[1][k], hits.point[2][k]}, shading, i);
    }
  }

  /// A kernel box in a body's texture space: a rigid map, so the normalised integral is the same.
  static NodeFrame object_frame(const Body& body, const Box& box) {
    return {body.to_object(box.center), body.rotation.apply_inverse(box.u) * box.half_u,
            body.rotation.apply_inverse(box.v) * box.half_v,
            body.rotation.apply_inverse(box.w) * box.half_w};
  }

  /// Where a pixel's image derivatives and pixel kernel box are, computed with its packet's
  /// (render()): lane `lane` of the packet's arrays, read in place (a Vec3 or Box copied whole
  /// from a lane's narrow stores would stall on store forwarding).
  struct PixelAhead {
    const double (*dx)[8];
    const double (*dy)[8];
    const BoxLanes* boxes;
    int lane;
    /// The octave mode: the packet's plans (plan_packet), for the lanes in `planned`.
    const OctavePlanLanes* plans = nullptr;
    unsigned planned = 0;
  };

  /// The octave mode's plans of a packet's hit lanes at once (Texture::octave_plans, the same
  /// bits as filter()'s octave_plan of each), when every one of them is on one body whose
  /// texture the mode splits; the lanes planned (none otherwise: filter() plans each pixel).
  unsigned plan_packet(const VariantParams& variant, const HitPacket& hits, unsigned hit_lanes,
                       const BoxLanes& boxes, OctavePlanLanes& out) const {
    if (hit_lanes == 0) return 0;
    const int body = hits.body[std::countr_zero(hit_lanes)];
    for (unsigned b = hit_lanes; b != 0; b &= b - 1)
      if (hits.body[std::countr_zero(b)] != body) return 0;
    const Body& on = scene->bodies()[std::size_t(body)];
    if (on.texture < 0 || !textures[std::size_t(on.texture)].octave_filters()) return 0;
    // On a box with faces' statistics, every lane on one face too.
    const OctaveStats* stats = &slices[std::size_t(body)][0].stats;
    if (slices[std::size_t(body)].size() > 1) {
      stats = packet_face_stats(body, hits, hit_lanes);
      if (stats == nullptr) return 0;
    }
    // The extents as filter() forms them: twice each half length.
    alignas(32) double extent[3][8];
    for (int k = 0; k < 8; ++k) {
      extent[0][k] = 2.0 * boxes.half_u[k];
      extent[1][k] = 2.0 * boxes.half_v[k];
      extent[2][k] = 2.0 * boxes.half_w[k];
    }
    textures[std::size_t(on.texture)].octave_plans(extent, hit_lanes, averaging(variant.weight),
                                                   variant.adaptive.tolerance, variant.gauss.order,
                                                   *stats, out);
    return hit_lanes;
  }

  // With `batch`, a pixel whose integral is the batch's FixedRule is gathered into it, to be
  // finished by flush(), and filter() returns nothing; any other pixel is finished here.
  std::optional<Filtered> filter(const VariantParams& variant, const Camera& camera, const Ray& ray,
                                 const Hit& hit, const Vec3& dx, const Vec3& dy,
                                 RowBatch* batch = nullptr, float* rgb = nullptr,
                                 std::uint32_t* evals = nullptr,
                                 std::uint8_t* pixel_flags = nullptr,
                                 const PixelAhead* ahead = nullptr) const {
    const Body& body = scene->bodies()[hit.body];
    if (body.texture < 0) return Filtered{body.colour, 0, 0};
    const Texture& texture = textures[body.texture];
    const Vec3 p_object = body.to_object(hit.point);
    assert(!(variant.mode == Mode::point && batch != nullptr));  // pixel_at gathered it
    if (variant.mode == Mode::point || variant.mode == Mode::supersample)
      return Filtered{texture.eval(p_object), 1, 0};

    // A pixel kernel's box comes with the packet's (render(): pixel_boxes, the same bits).
    const Box box = ahead != nullptr ? ahead->boxes->box(ahead->lane)
                                     : kernel_box(variant, footprint(camera, ray, hit), dx, dy);
    const std::uint8_t bounded = box.bounded ? kBounded : 0;
    if (variant.mode == Mode::clamp) {
      // The footprint's width on the surface, from the same pixel cone (docs/kernels.md).
      ClampParams clamp = variant.clamp;
      clamp.width = clamp_width(box);
      return Filtered{texture.eval_clamped(p_object, clamp, slice_at(hit.body, hit.point).means), 1,
                      bounded};
    }

    const NodeFrame frame = object_frame(body, box);
    // Gathers the pixel into `batch` for fixed_rules(variant)[rule] (flush finishes it).
    const auto gather = [&](std::size_t rule, std::uint8_t flags) {
      const std::size_t group = batch->group_of(rule, std::size_t(body.texture));
      const std::size_t nodes = (*batch->rules)[rule].nodes().size();
      batch->pending.push_back(
          {group, batch->frames[group].size() * nodes, hit.normal, flags, rgb, evals, pixel_flags});
      batch->frames[group].push_back(frame);
      batch->nodes += nodes;
    };
    if (batch != nullptr && variant.mode == Mode::gauss) {
      // Gauss, whichever of its rules: filter()'s branches below, in a batch (flush).
      gather(fixed_rule_of(variant, box), bounded);
      return std::nullopt;
    }
    const Vec3 &c = frame.origin, &u = frame.a, &v = frame.b, &w = frame.c;
    auto integrand = [&](std::span<const Vec3> uvw, std::span<Rgb> out) {
      texture.eval(c, u, v, w, uvw, out);
    };
    QuadratureResult result;
    if (variant.mode == Mode::octave && texture.octave_filters()) {
      // docs/octave.md: each octave kept or replaced by the error its replacement would leave,
      // the kept ones integrated by composite Gauss panels as fine as the finest of them; one
      // evaluation when nothing is left to integrate.
      const std::array<double, 3> extent{2.0 * box.half_u, 2.0 * box.half_v, 2.0 * box.half_w};
      // Gathered, the pixel is planned in its place in the batch: its group is its rule's
      // (flat on w or not, as is_flat_gauss and is_gauss ask) and its texture's.
      const std::size_t octave_rule = extent[2] > 0.0 ? kOctaveFull : kOctaveFlat;
      // A plan for a pixel finished here is built in `local` only then: a plan is 344 bytes, which
      // GCC cleared for every octave pixel even as an empty std::optional.
      static_assert(std::is_trivially_destructible_v<OctavePlan>);
      alignas(OctavePlan) unsigned char local[sizeof(OctavePlan)];
      OctavePlan* slot = nullptr;
      if (batch != nullptr) {
        const std::size_t group = batch->group_of(octave_rule, std::size_t(body.texture));
        std::vector<OctavePlan>& plans = batch->plans[group];
        const std::size_t next = batch->frames[group].size();
        if (plans.size() <= next) plans.resize(next + 1);
        slot = &plans[next];
      } else {
        slot = new (local) OctavePlan;
      }
      OctavePlan& plan = *slot;
      if (ahead != nullptr && (ahead->planned >> ahead->lane & 1) != 0)
        ahead->plans->plan(ahead->lane, plan);  // planned with its packet (plan_packet)
      else
        texture.octave_plan({extent,
                             averaging(variant.weight),
                             variant.adaptive.tolerance,
                             {},
                             variant.gauss.order},
                            slice_at(hit.body, hit.point).stats, plan);
      // Every octave replaced: the plan's constant (Texture::octave_constant), which needs no
      // node; counted as the one evaluation the mode has always counted for it.
      if (plan.constant) return Filtered{texture.octave_constant(plan), 1, bounded};
      bool capped = false;
      const Panels3 panels = octave_panels(extent, plan.resolve_frequency, variant.gauss,
                                           std::max(variant.adaptive.budget, 1L), capped);
      // Where the composite rule is a FixedRule (one panel an axis), the pixel is gathered.
      const bool flat = is_flat_gauss(variant.gauss, panels);
      if (batch != nullptr && (flat || is_gauss(variant.gauss, panels))) {
        assert(octave_rule == (flat ? kOctaveFlat : kOctaveFull));  // w is flat in both or none
        gather(octave_rule, std::uint8_t(bounded | (capped ? kUnresolved : 0)));
        return std::nullopt;
      }
      auto octave_integrand = [&](std::span<const Vec3> uvw, std::span<Rgb> out) {
        texture.eval_octave(c, u, v, w, uvw, plan, out);
      };
      result = flat ? integrate_gauss_flat(octave_integrand, variant.weight, variant.gauss)
                    : integrate_composite(octave_integrand, variant.weight, variant.gauss, panels);
      result.unresolved = capped;
    } else if (variant.mode == Mode::gauss && variant.gauss.cubature == GaussCubature::radon) {
      // Radon's 7 points over the flat pixel kernel (the job admits it there only).
      result = integrate_radon(integrand);
    } else if (variant.mode == Mode::gauss && variant.kernel == KernelKind::pixel &&
               box.half_w == 0.0) {
      // A flat pixel kernel: its n nodes along w would be one point, so n x n of them (issue 14).
      result = integrate_gauss_flat(integrand, variant.weight, variant.gauss);
    } else if (variant.mode == Mode::octave) {
      // Shells: no octave list to split (docs/octave.md): plain Gauss over the kernel.
      result = integrate_gauss(integrand, variant.weight, variant.gauss);
    } else if (variant.mode == Mode::gauss) {
      result = integrate_gauss(integrand, variant.weight, variant.gauss);
    } else {
      // What the nodes must see: the texture's finest octave that can move the colour by more
      // than the tolerance, against the box's edges (object space: the map is rigid).
      const AdaptiveParams& params = variant.adaptive;
      const double wavelength = texture.finest_wavelength(params.tolerance);
      const Vec3 lengths{2.0 * box.half_u, 2.0 * box.half_v, 2.0 * box.half_w};
      if (params.rule == AdaptiveRule::paper) {
        result = integrate_adaptive(integrand, variant.weight, params, w_aspect(box));
        result.coarse = !paper_start_sees(lengths, w_aspect(box), wavelength);
      } else {
        const Panels panels =
            resolving_panels(lengths, wavelength, variant.weight, std::max(params.budget, 1L));
        result = integrate_cubature(integrand, variant.weight, params, lengths, panels);
      }
    }
    return Filtered{result.value, result.evaluations,
                    std::uint8_t(bounded | (result.unresolved ? kUnresolved : 0) |
                                 (result.coarse ? kCoarseNodes : 0))};
  }

  /// What one pixel's supersamples need, reused from pixel to pixel by a task (its thread).
  struct SampleScratch {
    std::vector<Ray> rays;
    std::vector<Hit> hits;
    std::vector<Rgb> colours;  ///< texture colour of each sample (unshaded)
    std::vector<Vec3> points;  ///< one body's hit points in its texture's object space
    std::vector<Rgb> values;   ///< their colours, from the texture's batched path
    std::vector<int> which;    ///< the samples those points belong to
  };

  // samples x samples stratified jittered rays, point sampled, box filtered. The samples go to
  // Embree eight at a time as the packet of the pixel's sample indices 8j..8j+7 (the pixel and the
  // index choose it, never the tile: a lane's hit may depend on its packet, Scene::intersect8).
  // Their texture evaluations go through the batched path, one call per body the pixel sees; each
  // sample is shaded with its own hit's normal (its factor taken again only where the normal
  // changes), and the sum runs in sample order.
  // `stream` picks the jitter's sequence: 0 for mode supersample (the reference's), another for
  // the edge samples of the one-ray modes, so that those never reuse a reference's own samples.
  void supersample(int n, std::uint64_t stream, const Camera& camera, int x, int y,
                   SampleScratch& s, float* rgb, std::uint32_t& evals, std::uint8_t& flags,
                   std::uint8_t pixel_flags = 0) const {
    const int count = n * n;
    const int packets = (count + 7) / 8;
    s.rays.resize(std::size_t(packets) * 8);
    s.hits.resize(std::size_t(count));
    s.colours.resize(std::size_t(count));
    for (int k = 0; k < count; ++k) {
      const int sx = k % n, sy = k / n;
      const std::uint64_t index = stream + std::uint64_t(k);
      const double jx = supersample_jitter(x, y, 2 * index), jy = supersample_jitter(x, y, 2 * index + 1);
      s.rays[std::size_t(k)] = camera.ray(x + (sx + jx) / n, y + (sy + jy) / n);
    }
    for (int j = 0; j < packets; ++j) {
      RayPacket rays;
      HitPacket hits;
      for (int lane = 0; lane < 8; ++lane) {
        rays.active[lane] = 8 * j + lane < count;
        rays.set(lane, s.rays[std::size_t(8 * j + lane)]);
      }
      scene->intersect8(rays, hits);
      for (int lane = 0; lane < 8 && rays.active[lane]; ++lane)
        hits.write(lane, s.hits[std::size_t(8 * j + lane)]);
    }

    // The texture colours, one batched call per textured body the samples hit.
    long evaluations = 0;
    const std::vector<Body>& bodies = scene->bodies();
    for (std::size_t b = 0; b < bodies.size(); ++b) {
      s.points.clear();
      s.which.clear();
      for (int k = 0; k < count; ++k) {
        const Hit& hit = s.hits[std::size_t(k)];
        if (!hit.valid || std::size_t(hit.body) != b) continue;
        if (bodies[b].texture < 0) {
          s.colours[std::size_t(k)] = bodies[b].colour;
          continue;
        }
        s.points.push_back(bodies[b].to_object(hit.point));
        s.which.push_back(k);
      }
      if (s.points.empty()) continue;
      s.values.resize(s.points.size());
      textures[std::size_t(bodies[b].texture)].eval(s.points, s.values);
      for (std::size_t i = 0; i < s.which.size(); ++i)
        s.colours[std::size_t(s.which[i])] = s.values[i];
      evaluations += long(s.points.size());
    }

    // Shading only where it varies: a sample whose normal is the previous hit's (every sample of a
    // pixel on one face of a plane or a box) reuses that hit's factor, the same double, so the
    // colours and their sum in sample order are what shading each sample gave.
    Rgb colour;
    Vec3 shaded_normal{};
    double factor = 0.0;
    bool have_factor = false;
    for (int k = 0; k < count; ++k) {
      const Hit& hit = s.hits[std::size_t(k)];
      if (!hit.valid) {
        colour += job.light.background;
        continue;
      }
      if (!have_factor || hit.normal != shaded_normal) {
        shaded_normal = hit.normal;
        factor = shade_factor(hit.normal);
        have_factor = true;
      }
      colour += s.colours[std::size_t(k)] * factor;
    }
    colour *= 1.0 / (double(n) * n);
    store(colour, evaluations, pixel_flags, rgb, evals, flags);
  }

  /// The jitter sequence of the edge samples: far past any supersample's (at most 64 x 64).
  static constexpr std::uint64_t kEdgeStream = std::uint64_t{1} << 40;

  // Whether a variant's pixels read the pixel kernel's box: render() then builds the boxes of a
  // packet's eight pixels at once (pixel_boxes).
  static bool boxes_ahead(const VariantParams& variant) {
    return variant.kernel == KernelKind::pixel && variant.mode != Mode::point &&
           variant.mode != Mode::supersample;
  }

  // One ray a pixel, through its centre (x, y), already cast; with `edges`, a pixel whose square
  // leaves the surface the centre hit is supersampled instead (docs/kernels.md, "Edges").
  // With `batch`, a pixel integrated by its FixedRule is finished by flush() (filter()).
  void pixel_at(const VariantParams& variant, const Camera& camera, int x, int y, const Ray& ray,
                const Hit& hit, SampleScratch& scratch, RowBatch* batch, float* rgb,
                std::uint32_t& evals, std::uint8_t& flags,
                const PixelAhead* ahead = nullptr) const {
    if (!hit.valid) {
      store(job.light.background, 0, 0, rgb, evals, flags);
      return;
    }
    // The image derivatives, for the edge test: a pixel kernel's box, which reads them too,
    // comes built with its packet (render(), `ahead`: filter() reads the box, not these), so
    // they are needed here only with `edges`, from the packet's lanes where it has them.
    assert((ahead != nullptr) == boxes_ahead(variant));
    Vec3 dx, dy;
    if (variant.edges > 0 && ahead != nullptr) {
      const int k = ahead->lane;
      dx = {ahead->dx[0][k], ahead->dx[1][k], ahead->dx[2][k]};
      dy = {ahead->dy[0][k], ahead->dy[1][k], ahead->dy[2][k]};
    } else if (variant.edges > 0) {
      camera.image_derivatives(ray.direction, dx, dy);
    }
    const Body& body = scene->bodies()[std::size_t(hit.body)];
    if (variant.edges > 0 && pixel_leaves_surface(body, hit, ray, dx, dy)) {
      supersample(variant.edges, kEdgeStream, camera, x, y, scratch, rgb, evals, flags,
                  kEdgeSampled);
      return;
    }
    if (variant.mode == Mode::point && batch != nullptr && body.texture >= 0) {
      // A body without a texture is filter()'s to colour. `rgb` is the pixel's in the task's tile.
      gather_point(*batch, body, hit.point, shade_factor(hit.normal),
                   std::size_t(rgb - batch->tile->rgb.data()) / 3);
      return;
    }
    const std::optional<Filtered> f =
        filter(variant, camera, ray, hit, dx, dy, batch, rgb, &evals, &flags, ahead);
    if (f) store(shade(hit, f->colour), f->evaluations, f->flags, rgb, evals, flags);
  }

  static void store(const Rgb& colour, long evaluations, std::uint8_t pixel_flags, float* rgb,
                    std::uint32_t& evals, std::uint8_t& flags) {
    rgb[0] = float(colour.r);
    rgb[1] = float(colour.g);
    rgb[2] = float(colour.b);
    evals = std::uint32_t(std::min<long>(evaluations, UINT32_MAX));
    flags = pixel_flags;
  }
};

double supersample_jitter(std::uint64_t x, std::uint64_t y, std::uint64_t k) {
  std::uint64_t z = x * 0x9E3779B97F4A7C15ull ^
                    (y + 0x632BE59BD9B4E019ull) * 0xBF58476D1CE4E5B9ull ^
                    (k + 1) * 0x94D049BB133111EBull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return double(z >> 11) * 0x1.0p-53;
}

Renderer::Renderer(const Job& job) : impl_(std::make_unique<Impl>(job)) {}
Renderer::~Renderer() = default;
const Job& Renderer::job() const {
  return impl_->job;
}

TileBuffer Renderer::render(const VariantParams& variant, const Rect& rect,
                            Batching batching) const {
  const auto start = std::chrono::steady_clock::now();
  TileBuffer tile(rect);
  const Camera camera(variant.camera.value_or(impl_->job.camera), impl_->job.width,
                      impl_->job.height);
  assert(rect.x0 >= 0 && rect.y0 >= 0 && rect.x1 <= impl_->job.width &&
         rect.y1 <= impl_->job.height);
  const auto index = [&](int x, int y) {
    return std::size_t(y - rect.y0) * std::size_t(rect.width()) + std::size_t(x - rect.x0);
  };
  // The pixel centres go to Embree eight at a time, as the packet of absolute columns 8k..8k+7
  // however the tile or the task cuts the row: a lane's hit may depend on its packet
  // (Scene::intersect8), so every pixel meets Embree in the same packet every time. The tasks
  // split the rect's rows and its packets, so only a tile's edge casts rays outside it.
  const int first_packet = rect.x0 / 8, end_packet = (rect.x1 + 7) / 8;
  // A Gauss, octave or point variant's pixels go to the texture a few rows at a time
  // (Impl::RowBatch): the same bits as one pixel at a time, with the fixed cost of a texture call
  // spread over many nodes.
  const bool gather =
      batching == Batching::rows && !impl_->textures.empty() &&
      (variant.mode == Mode::gauss || variant.mode == Mode::point || variant.mode == Mode::octave);
  const std::vector<FixedRule> rules =
      gather ? Impl::fixed_rules(variant) : std::vector<FixedRule>{};
  // Point sampling without edges takes Impl::point_lanes, a packet at a time.
  const bool point_rows = gather && variant.mode == Mode::point && variant.edges == 0;
  tbb::parallel_for(
      tbb::blocked_range2d<int>(rect.y0, rect.y1, 4, first_packet, end_packet, 1),
      [&](const tbb::blocked_range2d<int>& r) {
        set_rendering_fp_state();
        Impl::SampleScratch scratch;
        // One packet's rays and hits, reused: intersect8 writes every active lane's hit.
        RayPacket rays;
        // The packet's hits, and a pixel kernel's lanes: each lane's image derivatives, then its
        // boxes, at once.
        HitPacket hits;
        const bool ahead = Impl::boxes_ahead(variant);
        alignas(32) double dx[3][8], dy[3][8];
        BoxLanes boxes;
        // The octave mode's plans, a packet's at once (Impl::plan_packet); Batching::pixels plans
        // each pixel alone, the reference the tests hold these to.
        const bool plans_ahead =
            ahead && variant.mode == Mode::octave && batching == Batching::rows;
        OctavePlanLanes plans;
        unsigned planned = 0;
        // Zeros, so that a missed lane's inputs to pixel_boxes are numbers (the derivatives are
        // written for every lane).
        if (ahead) hits = HitPacket{};
        // Reused from task to task on this thread: a tile-sized task would otherwise allocate its
        // lists afresh (the farm renders one tile a call).
        thread_local Impl::RowBatch row_batch;
        Impl::RowBatch* batch = nullptr;
        if (gather) {
          row_batch.reset(rules, variant.mode == Mode::octave, impl_->textures.size());
          row_batch.tile = &tile;
          batch = &row_batch;
        }
        for (int y = r.rows().begin(); y < r.rows().end(); ++y) {
          for (int packet = r.cols().begin(); packet < r.cols().end(); ++packet) {
            const int base = 8 * packet;
            const int x0 = std::max(base, rect.x0), x1 = std::min(base + 8, rect.x1);
            if (variant.mode == Mode::supersample) {
              for (int x = x0; x < x1; ++x) {
                const std::size_t i = index(x, y);
                impl_->supersample(variant.samples, 0, camera, x, y, scratch, &tile.rgb[3 * i],
                                   tile.evals[i], tile.flags[i]);
              }
              continue;
            }
            camera.centre_packet(base, y, rays);
            impl_->scene->intersect8(rays, hits);
            if (point_rows) {
              impl_->point_lanes(hits, x0 - base, x1 - base, index(x0, y), tile, *batch);
              if (batch->nodes >= Impl::kRowBatchNodes) impl_->flush(*batch);
              continue;
            }
            if (ahead) {
              unsigned hit_lanes = 0;
              for (int k = x0 - base; k < x1 - base; ++k) hit_lanes |= unsigned(hits.valid[k]) << k;
              camera.image_derivatives(rays, dx, dy);
              pixel_boxes({rays.direction, hits.normal, hits.point, hits.t, hits.t, hits.exit, dx,
                           dy, camera.right(), camera.up()},
                          hit_lanes, variant.weight, variant.depth, variant.spread, boxes);
              if (plans_ahead) planned = impl_->plan_packet(variant, hits, hit_lanes, boxes, plans);
            }
            for (int x = x0; x < x1; ++x) {
              const std::size_t i = index(x, y);
              const int k = x - base;
              const Impl::PixelAhead lane{dx, dy, &boxes, k, &plans, planned};
              impl_->pixel_at(variant, camera, x, y, rays.ray(k), hits.hit(k), scratch, batch,
                              &tile.rgb[3 * i], tile.evals[i], tile.flags[i],
                              ahead ? &lane : nullptr);
            }
            if (batch && batch->nodes >= Impl::kRowBatchNodes) impl_->flush(*batch);
          }
        }
        if (batch) impl_->flush(*batch);
      });
  tile.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return tile;
}

}  // namespace solidfarm
