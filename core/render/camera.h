// The pinhole camera in the paper's terms (section 2.1; READING.md points 2-3): an eye, a window
// view_x x view_y on an image plane at distance d, res_x x res_y pixels, and the half-angle theta
// of the circular cone that each pixel's footprint is built from.
#pragma once

#include <vector>

#include "core/footprint.h"
#include "core/job/job.h"
#include "core/vec.h"

namespace solidfarm {

struct Ray {
  Vec3 origin;
  Vec3 direction;  ///< unit
};

/// Eight rays side by side, one array a coordinate (x, y, z), as a vector register holds them:
/// what the renderer casts as one Embree packet (Scene::intersect8). Lanes not `active` are left
/// out of the cast.
struct RayPacket {
  alignas(32) double origin[3][8];
  alignas(32) double direction[3][8];
  bool active[8] = {};

  Ray ray(int k) const {
    return {{origin[0][k], origin[1][k], origin[2][k]},
            {direction[0][k], direction[1][k], direction[2][k]}};
  }
  void set(int k, const Ray& ray) {
    origin[0][k] = ray.origin.x, origin[1][k] = ray.origin.y, origin[2][k] = ray.origin.z;
    direction[0][k] = ray.direction.x, direction[1][k] = ray.direction.y;
    direction[2][k] = ray.direction.z;
  }
};

class Camera {
 public:
  Camera(const CameraParams& params, int width, int height);

  /// The ray from the eye through image point (x, y) in pixel units: (0, 0) is the top-left corner
  /// of the image, (width, height) the bottom-right; a pixel's centre is (i + 0.5, j + 0.5).
  Ray ray(double x, double y) const;
  /// The rays through the centres of pixels base..base+7 of row y (0 <= base < width), as the
  /// renderer hands them to Embree (Scene::intersect8): lane k is ray(base + k + 0.5, y + 0.5),
  /// bit for bit, computed four lanes at a time; active[k] is false for a column past the width.
  void centre_packet(int base, int y, RayPacket& packet) const;
  /// The same as arrays of rays: rays[k] is left as it was for a column past the width.
  void centre_packet(int base, int y, Ray (&rays)[8], bool (&active)[8]) const;

  /// The derivatives per pixel of the ray direction D(x, y) (the point on the image plane, before
  /// normalising) divided by |D|, for the unit ray `direction`: D_x = right view_x / res_x and
  /// D_y = -up view_y / res_y are the same everywhere, and |D| = d / (direction . forward).
  /// The pixel kernel's Jacobian is built from them (pixel_box).
  void image_derivatives(const Vec3& direction, Vec3& dx, Vec3& dy) const;
  /// The same for the eight lanes of a packet at once, bit for bit: dx[c][k] is lane k's dx
  /// coordinate c (32-byte aligned arrays).
  void image_derivatives(const RayPacket& rays, double (&dx)[3][8], double (&dy)[3][8]) const;

  /// Delta_x = view_x / res_x and Delta_y = view_y / res_y (the paper prints view_x / res_y).
  double delta_x() const { return params_.view_x / width_; }
  double delta_y() const { return params_.view_y / height_; }
  /// theta = atan(max(Delta_x, Delta_y) / d): the pixel cone's half-angle, one pixel wide in
  /// radius.
  double theta() const { return cone_.theta; }
  /// theta with its sine and cosine, taken once for the frame.
  const PixelCone& cone() const { return cone_; }

  const Vec3& eye() const { return params_.eye; }
  const Vec3& right() const { return right_; }
  const Vec3& up() const { return up_; }
  const Vec3& forward() const { return forward_; }
  int width() const { return width_; }
  int height() const { return height_; }

 private:
  CameraParams params_;
  int width_, height_;
  Vec3 forward_, right_, up_;
  PixelCone cone_;  // one number for the whole frame, as in the paper
  /// s_x of each column's centre, (x / width - 0.5) view_x with x = i + 0.5, for whole packets
  /// (the columns past the width too): the packets' one division a lane, taken once a camera.
  std::vector<double> centre_s_x_;
};

}  // namespace solidfarm
