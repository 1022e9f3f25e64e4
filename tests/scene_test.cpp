// The scene and the camera: rays hit what they should, in double, out to the horizon.
#include <gtest/gtest.h>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <numbers>
#include <random>
#include <vector>

#include "core/render/camera.h"
#include "core/render/scene.h"

namespace solidfarm {
namespace {

Body sphere(Vec3 center, double radius) {
  Body b;
  b.shape = Shape::sphere;
  b.center = center;
  b.radius = radius;
  b.texture = 0;
  return b;
}

Body box(Vec3 center, Vec3 half, Vec3 rotation_degrees = {}) {
  Body b;
  b.shape = Shape::box;
  b.center = center;
  b.half_size = half;
  b.rotation = Rotation::from_degrees(rotation_degrees);
  b.texture = 0;
  return b;
}

Body plane(Vec3 point, Vec3 normal) {
  Body b;
  b.shape = Shape::plane;
  b.center = point;
  b.normal = normalize(normal);
  b.texture = 0;
  return b;
}

TEST(Scene, SphereHitHasRadialNormalFacingTheEye) {
  Scene scene({sphere({0, 0, 0}, 1.0)});
  for (double a : {0.0, 0.3, 0.7}) {
    const Vec3 origin{0.2, 0.1, 5.0};
    const Vec3 target{std::sin(a) * 0.6, 0.2, 0.0};
    const Ray ray{origin, normalize(target - origin)};
    const Hit hit = scene.intersect(ray);
    ASSERT_TRUE(hit.valid);
    EXPECT_NEAR(length(hit.point), 1.0, 1e-12);
    EXPECT_NEAR(length(hit.normal - normalize(hit.point)), 0.0, 1e-12);
    EXPECT_LT(dot(hit.normal, ray.direction), 0.0);
  }
}

TEST(Scene, SphereExitClosedFormAgreesWithEmbree) {
  Scene scene({sphere({0.5, -0.25, 0.0}, 1.0)});
  for (double dx : {-0.4, 0.0, 0.3, 0.6}) {
    const Ray ray{{0, 0, 6}, normalize(Vec3{dx, 0.1, -6})};
    const Hit hit = scene.intersect(ray);
    ASSERT_TRUE(hit.valid);
    const double embree = scene.exit_by_embree(ray, hit);
    EXPECT_GT(hit.exit, hit.t);
    // Embree works in float: agreement to float precision at this distance.
    EXPECT_NEAR(embree, hit.exit, 1e-5 * hit.exit);
  }
}

TEST(Scene, BoxFacesAndRotatedBoxNormals) {
  Scene scene({box({0, 0, 0}, {1, 1, 1})});
  const struct {
    Vec3 origin, normal;
  } cases[] = {{{0.2, 0.1, 5}, {0, 0, 1}}, {{0.2, 0.1, -5}, {0, 0, -1}},
               {{5, 0.3, 0.2}, {1, 0, 0}}, {{-5, 0.3, 0.2}, {-1, 0, 0}},
               {{0.1, 5, 0.2}, {0, 1, 0}}, {{0.1, -5, 0.2}, {0, -1, 0}}};
  for (const auto& c : cases) {
    const Ray ray{c.origin, normalize(Vec3{0, 0, 0} - c.origin)};
    const Hit hit = scene.intersect(ray);
    ASSERT_TRUE(hit.valid);
    EXPECT_NEAR(length(hit.normal - c.normal), 0.0, 1e-12);
    // Each ray passes through the opposite face: the chord is 2 / |cos| of the face's normal.
    EXPECT_NEAR(hit.exit - hit.t, 2.0 / std::abs(dot(c.normal, ray.direction)), 1e-12);
    EXPECT_NEAR(scene.exit_by_embree(ray, hit), hit.exit, 1e-5 * hit.exit);
  }
  // A box turned 45 degrees about y shows an edge to a ray along -z: normals lie in the xz plane
  // at 45.
  Scene turned({box({0, 0, 0}, {1, 1, 1}, {0, 45, 0})});
  const Ray ray{{0.3, 0.0, 5.0}, {0, 0, -1}};
  const Hit hit = turned.intersect(ray);
  ASSERT_TRUE(hit.valid);
  EXPECT_NEAR(std::abs(hit.normal.x), std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(hit.normal.z, std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(hit.point.z, std::sqrt(2.0) - 0.3, 1e-12);
}

TEST(Scene, PlaneReachesTheHorizonInDouble) {
  Scene scene({plane({0, 0, 0}, {0, 1, 0})});
  const Vec3 eye{0, 1, 0};
  // Rays ever closer to the horizon: the hit is 1/tan(angle) away, up to ~1e7 units.
  for (double angle : {0.3, 1e-2, 1e-4, 1e-7}) {
    const Ray ray{eye, normalize(Vec3{0.1, -std::tan(angle), 1.0})};
    const Hit hit = scene.intersect(ray);
    ASSERT_TRUE(hit.valid) << angle;
    EXPECT_NEAR(hit.point.y, 0.0, 1e-15);  // on the plane to double precision, however far
    EXPECT_NEAR(hit.t, 1.0 / -ray.direction.y, 1e-9 * hit.t);
    EXPECT_TRUE(std::isinf(hit.exit));
    EXPECT_NEAR(hit.normal.y, 1.0, 0.0);
  }
  // Above the horizon there is nothing.
  EXPECT_FALSE(scene.intersect({eye, normalize(Vec3{0, 0.01, 1})}).valid);
}

TEST(Scene, NearestBodyWins) {
  Scene scene({plane({0, -1, 0}, {0, 1, 0}), sphere({0, 0, 0}, 1.0)});
  const Hit hit = scene.intersect({{0, 0, 5}, {0, 0, -1}});
  ASSERT_TRUE(hit.valid);
  EXPECT_EQ(hit.body, 1);
  EXPECT_NEAR(hit.t, 4.0, 1e-12);
}

TEST(Scene, EyeInsideSphereSeesTheInsideSurface) {
  Scene scene({sphere({0, 0, 0}, 1.0)});
  const Hit hit = scene.intersect({{0, 0, 0.5}, {0, 0, -1}});
  ASSERT_TRUE(hit.valid);
  EXPECT_TRUE(hit.bounded_eye_inside);
  EXPECT_NEAR(hit.t, 1.5, 1e-12);
  EXPECT_NEAR(hit.normal.z, 1.0, 1e-12);  // turned to face the eye
}

bool same_hit(const Hit& a, const Hit& b) {
  return a.valid == b.valid && a.body == b.body && std::memcmp(&a.t, &b.t, sizeof a.t) == 0 &&
         std::memcmp(&a.exit, &b.exit, sizeof a.exit) == 0 &&
         std::memcmp(&a.point, &b.point, sizeof a.point) == 0 &&
         std::memcmp(&a.normal, &b.normal, sizeof a.normal) == 0;
}

TEST(Scene, PacketsOfEightAreRepeatableAndHitWhatSingleRaysHit) {
  // The renderer's packets: the pixel centres of columns 8k..8k+7 of a row, lanes past the frame
  // left out (157 columns: the last packet has three). What the renderer relies on is that the
  // same packet gives the same bits every time, on any thread, whatever was cast before it.
  Scene scene({sphere({0, 0.3, 0}, 1.0), box({1.4, -0.2, -0.6}, {0.3, 0.5, 0.3}, {10, 30, 0}),
               plane({0, -0.7, 0}, {0, 1, 0})});
  CameraParams params;
  params.eye = {3.0, 2.0, 4.0};
  params.look_at = {0.0, 0.6, 0.0};  // the horizon across the frame: misses above it
  params.view_x = 1.6;
  params.view_y = 1.2;
  const int width = 157, height = 120, packets_a_row = (width + 7) / 8;
  const Camera camera(params, width, height);
  struct Packet {
    Ray rays[8];
    bool active[8];
  };
  std::vector<Packet> packets;
  for (int y = 0; y < height; ++y) {
    for (int base = 0; base < width; base += 8) {
      Packet p{};
      camera.centre_packet(base, y, p.rays, p.active);
      packets.push_back(p);
    }
  }
  ASSERT_EQ(packets.size(), std::size_t(packets_a_row) * height);
  std::vector<std::array<Hit, 8>> first(packets.size());
  for (std::size_t i = 0; i < packets.size(); ++i) {
    Hit hits[8];
    scene.intersect8(packets[i].rays, packets[i].active, hits);
    std::copy(hits, hits + 8, first[i].begin());
  }
  // Again, backwards, on the TBB threads.
  std::vector<std::array<Hit, 8>> again(packets.size());
  tbb::parallel_for(std::size_t{0}, packets.size(), [&](std::size_t j) {
    const std::size_t i = packets.size() - 1 - j;
    Hit hits[8];
    scene.intersect8(packets[i].rays, packets[i].active, hits);
    std::copy(hits, hits + 8, again[i].begin());
  });
  int lanes = 0, hits = 0, unlike_single = 0;
  for (std::size_t i = 0; i < packets.size(); ++i) {
    for (int k = 0; k < 8; ++k) {
      if (!packets[i].active[k]) continue;
      ++lanes;
      ASSERT_TRUE(same_hit(first[i][k], again[i][k])) << "packet " << i << " lane " << k;
      const Hit single = scene.intersect(packets[i].rays[k]);
      hits += single.valid;
      // Embree's packet and single-ray edge tests may round differently for a ray grazing a
      // triangle's edge; the renderer never mixes the two for one pixel, so this is a bound on
      // how often, not a requirement.
      unlike_single += !same_hit(single, first[i][k]);
    }
  }
  EXPECT_EQ(lanes, width * height);
  EXPECT_GT(hits, lanes / 2);           // the bodies and the plane...
  EXPECT_LT(hits, lanes * 15 / 16);     // ...and the sky above the horizon
  EXPECT_LE(unlike_single, 4) << "lanes whose hit is not the single ray's";
}

// The packet path refines a box's hits four lanes at a time; the single ray's refine is the
// definition. Rays aimed well inside a face (or started inside the box) meet the box in Embree's
// packet and single-ray traversal alike and take the closed form, so every bit must agree.
TEST(Scene, ABoxsPacketHitIsTheSingleRaysAwayFromItsEdges) {
  std::mt19937_64 rng(15);
  std::uniform_real_distribution<double> unit(-1.0, 1.0), angle(-180.0, 180.0), half(0.2, 1.0);
  int compared = 0, inside = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const Vec3 centre{unit(rng), unit(rng), unit(rng)};
    const Vec3 half_size{half(rng), half(rng), half(rng)};
    const Vec3 degrees = trial % 8 == 0 ? Vec3{} : Vec3{angle(rng), angle(rng), angle(rng)};
    Body body = box(centre, half_size, degrees);
    const Rotation rotation = body.rotation;
    const Scene scene({body});
    // An eye outside, or (every fourth trial) inside near the centre.
    const bool from_inside = trial % 4 == 3;
    const Vec3 eye = from_inside ? centre + rotation.apply(half_size * 0.3)
                                 : centre + Vec3{unit(rng), unit(rng), unit(rng)} * 0.5 +
                                       normalize(Vec3{unit(rng), unit(rng), unit(rng)}) * 6.0;
    for (int packet_index = 0; packet_index < 200; ++packet_index) {
      Ray rays[8];
      bool active[8];
      for (int k = 0; k < 8; ++k) {
        // A point on a random face, within 80 % of its extent from the face's centre.
        const int axis = int(rng() % 3);
        Vec3 local{unit(rng) * 0.8, unit(rng) * 0.8, unit(rng) * 0.8};
        (axis == 0 ? local.x : axis == 1 ? local.y : local.z) = rng() % 2 ? 1.0 : -1.0;
        const Vec3 target =
            centre + rotation.apply(
                         Vec3{local.x * half_size.x, local.y * half_size.y, local.z * half_size.z});
        rays[k] = {eye, normalize(target - eye)};
        active[k] = k != packet_index % 9;  // now and then a lane left out
      }
      Hit hits[8];
      scene.intersect8(rays, active, hits);
      for (int k = 0; k < 8; ++k) {
        if (!active[k]) continue;
        const Hit single = scene.intersect(rays[k]);
        if (!single.valid) continue;  // the far face seen past the near one's edge: not aimed
        ASSERT_TRUE(same_hit(hits[k], single))
            << "trial " << trial << " packet " << packet_index << " lane " << k;
        ASSERT_EQ(hits[k].bounded_eye_inside, single.bounded_eye_inside);
        ++compared;
        inside += single.bounded_eye_inside;
      }
    }
  }
  EXPECT_GT(compared, 40 * 200 * 6);
  EXPECT_GT(inside, 10 * 200 * 6);
}

// Rotation::identity lets an unrotated body skip its products: it must hold for the zero angles
// only (a turn of 360 degrees leaves sin 2 pi = -2.4e-16 in the rows: not the unit matrix), and
// where it holds, apply and apply_inverse must be the point itself, which is what the products of
// the unit rows give for a finite point (held here against a matrix product of the rows written
// index by index, zero and negative-zero coordinates among the points), so an unrotated body's
// object space is what it was when the products were taken.
TEST(Scene, OnlyTheUnitRotationSkipsItsProducts) {
  EXPECT_TRUE(Rotation{}.identity);
  EXPECT_TRUE(Rotation::from_degrees({0, 0, 0}).identity);
  for (const Vec3 degrees : {Vec3{360, 0, 0}, Vec3{0, 1e-9, 0}, Vec3{0, 0, 90}, Vec3{10, 20, 30}})
    EXPECT_FALSE(Rotation::from_degrees(degrees).identity) << degrees.x << degrees.y << degrees.z;
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> unit(-1.0, 1.0), angle(-180.0, 180.0);
  const auto products = [](const Rotation& r, const Vec3& p, bool inverse) {
    double out[3] = {0.0, 0.0, 0.0};
    const double in[3] = {p.x, p.y, p.z};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        out[i] += (inverse ? r.rows[std::size_t(j)][i] : r.rows[std::size_t(i)][j]) * in[j];
    return Vec3{out[0], out[1], out[2]};
  };
  const auto near = [](const Vec3& a, const Vec3& b) {
    return std::abs(a.x - b.x) <= 1e-13 && std::abs(a.y - b.y) <= 1e-13 &&
           std::abs(a.z - b.z) <= 1e-13;
  };
  for (int trial = 0; trial < 1000; ++trial) {
    Vec3 p{unit(rng) * 100, unit(rng), unit(rng) * 1e-3};
    if (trial % 7 == 0) p.y = 0.0;
    if (trial % 11 == 0) p.z = -0.0;
    const bool unit_rows = trial % 2 == 0;
    const Rotation r =
        Rotation::from_degrees(unit_rows ? Vec3{} : Vec3{angle(rng), angle(rng), angle(rng)});
    ASSERT_EQ(r.identity, unit_rows);
    const Vec3 a = r.apply(p), b = r.apply_inverse(p);
    if (unit_rows) {  // the point itself, bit for bit, and the products' values (== ignores a
                      // zero's sign)
      ASSERT_TRUE(std::memcmp(&a, &p, sizeof a) == 0 && std::memcmp(&b, &p, sizeof b) == 0);
      const Vec3 forward = products(r, p, false), backward = products(r, p, true);
      ASSERT_TRUE(a.x == forward.x && a.y == forward.y && a.z == forward.z) << trial;
      ASSERT_TRUE(b.x == backward.x && b.y == backward.y && b.z == backward.z) << trial;
    } else {  // a real turn: the products, and not the point
      ASSERT_TRUE(near(a, products(r, p, false)) && near(b, products(r, p, true))) << trial;
      ASSERT_FALSE(near(a, p)) << trial;
      ASSERT_TRUE(near(r.apply_inverse(a), p)) << trial;
    }
  }
}

// The packet path refines a plane's hits eight lanes at a time (refine_plane_lanes): every lane
// whose ray meets the plane must have the single ray's bits, from eyes on either side of planes
// of any tilt, rays up to grazing it, packets from one eye (the renderer's) and from eight.
TEST(Scene, APlanesPacketHitIsTheSingleRaysBitForBit) {
  std::mt19937_64 rng(16);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  int compared = 0, grazing = 0, flipped = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const Vec3 point{unit(rng), unit(rng), unit(rng)};
    const Vec3 normal =
        trial % 5 == 0 ? Vec3{0, 1, 0} : normalize(Vec3{unit(rng), unit(rng), unit(rng)});
    const Body body = plane(point, normal);
    const Scene scene({body});
    for (int packet_index = 0; packet_index < 200; ++packet_index) {
      const bool one_eye = packet_index % 2 == 0;
      const double side = trial % 2 == 0 ? 1.0 : -1.0;  // the eye above or below the plane
      const Vec3 eye = point + body.normal * (side * (0.5 + 3.0 * std::abs(unit(rng)))) +
                       Vec3{unit(rng), unit(rng), unit(rng)};
      Ray rays[8];
      bool active[8];
      for (int k = 0; k < 8; ++k) {
        const Vec3 from = one_eye ? eye : eye + Vec3{unit(rng), unit(rng), unit(rng)} * 0.1;
        // Toward the plane, as steeply as straight down and as shallowly as 1e-6.
        const double steep = k == 7 ? 1e-6 : std::abs(unit(rng));
        const Vec3 along = normalize(cross(body.normal, Vec3{unit(rng), unit(rng), unit(rng)}));
        rays[k] = {from, normalize(along - body.normal * (side * steep))};
        active[k] = k != packet_index % 9;
      }
      Hit hits[8];
      scene.intersect8(rays, active, hits);
      for (int k = 0; k < 8; ++k) {
        if (!active[k]) continue;
        const Hit single = scene.intersect(rays[k]);
        ASSERT_EQ(hits[k].valid, single.valid) << trial << " " << packet_index << " " << k;
        if (!single.valid) continue;
        ASSERT_TRUE(same_hit(hits[k], single))
            << "trial " << trial << " packet " << packet_index << " lane " << k;
        ASSERT_EQ(hits[k].bounded_eye_inside, single.bounded_eye_inside);
        ++compared;
        grazing += k == 7;
        flipped += dot(single.normal, body.normal) < 0.0;
      }
    }
  }
  EXPECT_GT(compared, 40 * 200 * 6);
  EXPECT_GT(grazing, 40 * 200 / 2);
  EXPECT_GT(flipped, 40 * 200 * 2);  // eyes below the plane: the normal turned to face them
}

TEST(Camera, CentrePacketIsEachPixelCentresRayBitForBitAndSoAreItsDerivatives) {
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> unit(-1.0, 1.0), size(0.3, 2.0);
  for (int trial = 0; trial < 20; ++trial) {
    CameraParams params;
    params.eye = Vec3{unit(rng), unit(rng), unit(rng)} * 10.0;
    params.look_at = {unit(rng), unit(rng), unit(rng)};
    params.view_x = size(rng);
    params.view_y = size(rng);
    params.distance = size(rng);
    const int width = 37 + trial * 13, height = 11 + trial;
    const Camera camera(params, width, height);
    for (int y = 0; y < height; ++y) {
      for (int base = 0; base < width; base += 8) {
        RayPacket packet;
        camera.centre_packet(base, y, packet);
        for (int k = 0; k < 8; ++k) {
          ASSERT_EQ(packet.active[k], base + k < width);
          if (!packet.active[k]) continue;
          const Ray ray = camera.ray(base + k + 0.5, y + 0.5), lane = packet.ray(k);
          ASSERT_EQ(std::memcmp(&ray, &lane, sizeof ray), 0)
              << "trial " << trial << " row " << y << " column " << base + k;
        }
        // The pixel kernel's image derivatives for the packet at once: each lane's own.
        alignas(32) double dx[3][8], dy[3][8];
        camera.image_derivatives(packet, dx, dy);
        for (int k = 0; k < 8; ++k) {
          if (!packet.active[k]) continue;
          Vec3 one_dx, one_dy;
          camera.image_derivatives(packet.ray(k).direction, one_dx, one_dy);
          const Vec3 lane_dx{dx[0][k], dx[1][k], dx[2][k]}, lane_dy{dy[0][k], dy[1][k], dy[2][k]};
          ASSERT_EQ(std::memcmp(&one_dx, &lane_dx, sizeof one_dx), 0) << trial << " " << k;
          ASSERT_EQ(std::memcmp(&one_dy, &lane_dy, sizeof one_dy), 0) << trial << " " << k;
        }
      }
    }
  }
}

TEST(Camera, ThetaFollowsThePaper) {
  CameraParams params;
  params.view_x = 0.8;
  params.view_y = 0.6;
  params.distance = 1.0;
  const Camera camera(params, 320, 240);
  EXPECT_DOUBLE_EQ(camera.delta_x(), 0.8 / 320);
  EXPECT_DOUBLE_EQ(camera.delta_y(), 0.6 / 240);  // view_y / res_y, not the paper's misprint
  EXPECT_DOUBLE_EQ(camera.theta(), std::atan(std::max(0.8 / 320, 0.6 / 240) / 1.0));
  // A non-square pixel: the larger Delta wins.
  const Camera tall(params, 320, 120);
  EXPECT_DOUBLE_EQ(tall.theta(), std::atan(0.6 / 120));
}

TEST(Camera, CentreRayLooksAtTheTarget) {
  CameraParams params;
  params.eye = {4, 3, 5};
  params.look_at = {0, 0, 0};
  const Camera camera(params, 320, 240);
  const Ray centre = camera.ray(160, 120);
  EXPECT_NEAR(length(centre.direction - normalize(Vec3{-4, -3, -5})), 0.0, 1e-12);
  // The top-left corner is up and to the left.
  const Ray corner = camera.ray(0, 0);
  EXPECT_GT(dot(corner.direction, camera.up()), 0.0);
  EXPECT_LT(dot(corner.direction, camera.right()), 0.0);
  // Neighbouring pixel centres are Delta_x apart on the image plane.
  const Ray a = camera.ray(10.5, 20.5), b = camera.ray(11.5, 20.5);
  const Vec3 pa = a.direction / dot(a.direction, camera.forward());
  const Vec3 pb = b.direction / dot(b.direction, camera.forward());
  EXPECT_NEAR(length(pb - pa), camera.delta_x(), 1e-12);
}

}  // namespace
}  // namespace solidfarm
