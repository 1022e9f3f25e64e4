// The paper's solid textures as pure functions from a point of space to an RGB colour
// (section 1.1 and section 5; READING.md points 11-13), chosen and parameterised by name in a job.
//
// CONTRACT (shared by the renderer, the job parser and the quadrature): the names and signatures
// below are used elsewhere; extend, do not rename. Names as the job file spells them: core/job.h.
#pragma once

#include <span>

#include "core/color.h"
#include "core/vec.h"

namespace solidfarm {

enum class TextureKind { noise, turbulence, marble, shells, bands };

/// How clamping (Norton et al. 1982, Perlin 1985) makes up for the octaves it drops.
enum class Compensation {
  none,   ///< drop them: the energy is lost (the paper's figure 5)
  mean,   ///< replace each dropped octave by its true mean
  scale,  ///< scale the kept octaves up so the expected sum is unchanged
};

/// A texture's parameters as the job file gives them. Texture space is (p - offset) * scale.
struct TextureParams {
  TextureKind kind = TextureKind::noise;
  double scale = 1.0;
  Vec3 offset{};
  int octaves = 8;           ///< octave count of turbulence (turbulence, marble, shells' core)
  double frequency = 1.0;    ///< marble: k in sin(k x + a t(p)); bands: the low channel's frequency
  double amplitude = 1.0;    ///< marble: a in sin(k x + a t(p))
  double high_frequency = 16.0;  ///< bands: the high channel's frequency
};

/// Clamping as the `clamp` mode asks for it: `width` is the footprint's width in world units.
struct ClampParams {
  double width = 0.0;
  bool fade = false;  ///< fade the last kept octave in smoothly instead of a hard cut
  Compensation compensation = Compensation::none;
};

/// A texture ready to evaluate. Immutable after construction, so any thread may use it.
class Texture {
 public:
  explicit Texture(const TextureParams& params);

  /// The texture at one point with the fixed octave count: point sampling, the aliased baseline.
  Rgb eval(const Vec3& p) const;
  /// The same for many points in one call, through the fast (vectorised) path:
  /// out[i] = eval(points[i]) to within 1e-6. points.size() == out.size().
  void eval(std::span<const Vec3> points, std::span<Rgb> out) const;
  /// The texture with its octave sum clamped to the footprint width (the `clamp` mode).
  Rgb eval_clamped(const Vec3& p, const ClampParams& clamp) const;

  const TextureParams& params() const { return params_; }

 private:
  TextureParams params_;
};

}  // namespace solidfarm
