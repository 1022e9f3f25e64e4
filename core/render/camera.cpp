#include "core/render/camera.h"

#include <algorithm>
#include <cmath>

namespace solidfarm {

Camera::Camera(const CameraParams& params, int width, int height)
    : params_(params), width_(width), height_(height) {
  forward_ = normalize(params.look_at - params.eye);
  right_ = normalize(cross(forward_, params.up));
  up_ = cross(right_, forward_);
  cone_ = pixel_cone(std::atan(std::max(delta_x(), delta_y()) / params_.distance));
}

Ray Camera::ray(double x, double y) const {
  const double sx = (x / width_ - 0.5) * params_.view_x;
  const double sy = (0.5 - y / height_) * params_.view_y;
  const Vec3 on_plane = forward_ * params_.distance + right_ * sx + up_ * sy;
  return {params_.eye, unit(on_plane)};
}

void Camera::image_derivatives(const Vec3& direction, Vec3& dx, Vec3& dy) const {
  const double inverse_length = dot(direction, forward_) / params_.distance;  // 1 / |D|
  dx = right_ * (params_.view_x / width_ * inverse_length);
  dy = up_ * (-params_.view_y / height_ * inverse_length);
}

void Camera::centre_packet(int base, int y, Ray (&rays)[8], bool (&active)[8]) const {
  for (int k = 0; k < 8; ++k) {
    active[k] = base + k < width_;
    if (active[k]) rays[k] = ray(base + k + 0.5, y + 0.5);
  }
}

}  // namespace solidfarm
