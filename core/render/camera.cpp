#include "core/render/camera.h"

#include "core/lanes.h"

#include <immintrin.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <cstring>

namespace solidfarm {

Camera::Camera(const CameraParams& params, int width, int height)
    : params_(params), width_(width), height_(height) {
  forward_ = normalize(params.look_at - params.eye);
  right_ = normalize(cross(forward_, params.up));
  up_ = cross(right_, forward_);
  cone_ = pixel_cone(std::atan(std::max(delta_x(), delta_y()) / params_.distance));
  centre_s_x_.resize(std::size_t(std::max(width, 0) + 7) / 8 * 8 + 8);
  for (std::size_t i = 0; i < centre_s_x_.size(); ++i)
    centre_s_x_[i] = ((double(i) + 0.5) / width_ - 0.5) * params_.view_x;
}

// The point on the image plane, D = d forward + sx right + sy up, and its length are written out
// with the fused multiply-adds the compiler formed from `forward * d + right * sx + up * sy` and
// `unit(D)` before the packets were written (so the frames kept their bits): D = sy up + (sx right
// + d forward) and |D|^2 = z z + (x x + y y). The packet computes the same four lanes at a time.
Ray Camera::ray(double x, double y) const {
  const double sx = (x / width_ - 0.5) * params_.view_x;
  const double sy = (0.5 - y / height_) * params_.view_y;
  const auto on_plane = [&](double forward, double right, double up) {
    return std::fma(sy, up, std::fma(sx, right, params_.distance * forward));
  };
  const Vec3 a{on_plane(forward_.x, right_.x, up_.x), on_plane(forward_.y, right_.y, up_.y),
               on_plane(forward_.z, right_.z, up_.z)};
  const double inverse_length = 1.0 / std::sqrt(std::fma(a.z, a.z, std::fma(a.x, a.x, a.y * a.y)));
  return {params_.eye, a * inverse_length};
}

// Its dot product's multiply-adds written out (fused_dot, lanes::dot's order), so that the
// packet's version below has its bits lane by lane.
void Camera::image_derivatives(const Vec3& direction, Vec3& dx, Vec3& dy) const {
  const double inverse_length = fused_dot(direction, forward_) / params_.distance;  // 1 / |D|
  dx = right_ * (params_.view_x / width_ * inverse_length);
  dy = up_ * (-params_.view_y / height_ * inverse_length);
}

void Camera::image_derivatives(const RayPacket& rays, double (&dx)[3][8],
                               double (&dy)[3][8]) const {
  using namespace lanes;
  const Lanes3 forward{lanes_of(forward_.x), lanes_of(forward_.y), lanes_of(forward_.z)};
  const Lanes inverse_length = dot(load3(rays.direction), forward) / lanes_of(params_.distance);
  const Lanes sx = lanes_of(params_.view_x / width_) * inverse_length;
  const Lanes sy = lanes_of(-params_.view_y / height_) * inverse_length;
  const double right[3] = {right_.x, right_.y, right_.z}, up[3] = {up_.x, up_.y, up_.z};
  for (int c = 0; c < 3; ++c) {
    store(dx[c], lanes_of(right[c]) * sx);
    store(dy[c], lanes_of(up[c]) * sy);
  }
}

void Camera::centre_packet(int base, int y, RayPacket& packet) const {
  assert(base >= 0 && base < width_);
  const double sy = (0.5 - (y + 0.5) / height_) * params_.view_y;
  const __m256d sy4 = _mm256_set1_pd(sy);
  const double forward[3] = {forward_.x, forward_.y, forward_.z};
  const double right[3] = {right_.x, right_.y, right_.z}, up[3] = {up_.x, up_.y, up_.z};
  const double eye[3] = {params_.eye.x, params_.eye.y, params_.eye.z};
  for (int lane = 0; lane < 8; lane += 4) {
    const __m256d sx = _mm256_loadu_pd(&centre_s_x_[std::size_t(base + lane)]);
    __m256d a[3];
    for (int c = 0; c < 3; ++c) {
      a[c] = _mm256_fmadd_pd(sy4, _mm256_set1_pd(up[c]),
                             _mm256_fmadd_pd(sx, _mm256_set1_pd(right[c]),
                                             _mm256_set1_pd(params_.distance * forward[c])));
    }
    const __m256d length = _mm256_sqrt_pd(
        _mm256_fmadd_pd(a[2], a[2], _mm256_fmadd_pd(a[0], a[0], _mm256_mul_pd(a[1], a[1]))));
    const __m256d inverse_length = _mm256_div_pd(_mm256_set1_pd(1.0), length);
    for (int c = 0; c < 3; ++c) {
      _mm256_store_pd(&packet.origin[c][lane], _mm256_set1_pd(eye[c]));
      _mm256_store_pd(&packet.direction[c][lane], _mm256_mul_pd(a[c], inverse_length));
    }
  }
  // The lanes' activity as one 8-byte store: intersect8 reads the eight flags as one word, which
  // eight narrow stores just before would stall (store forwarding). Lane k is byte k of the word
  // (x86-64 is little-endian). A lane past the width is the zero ray the renderer's packets have
  // always held there.
  static_assert(sizeof(bool) == 1 && sizeof packet.active == 8);
  const int count = std::min(width_ - base, 8);
  const std::uint64_t active =
      count >= 8 ? 0x0101010101010101ull : 0x0101010101010101ull & ((1ull << (8 * count)) - 1);
  std::memcpy(packet.active, &active, sizeof active);
  for (int k = count; k < 8; ++k) packet.set(k, Ray{});
}

void Camera::centre_packet(int base, int y, Ray (&rays)[8], bool (&active)[8]) const {
  RayPacket packet;
  centre_packet(base, y, packet);
  for (int k = 0; k < 8; ++k) {
    active[k] = packet.active[k];
    if (active[k]) rays[k] = packet.ray(k);
  }
}

}  // namespace solidfarm
