// The paper's solid textures as pure functions from a point of space to an RGB colour
// (section 1.1 and section 5; READING.md points 11-13), chosen and parameterised by name in a job.
//
// CONTRACT (shared by the renderer, the job parser and the quadrature): the names and signatures
// below are used elsewhere; extend, do not rename. Names as the job file spells them: core/job/job.h.
#pragma once

#include <memory>
#include <span>
#include <vector>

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
  int octaves = 8;         ///< octave count of turbulence (turbulence, marble, shells' core)
  double frequency = 1.0;  ///< marble: k in sin(k x + a t(p)); bands: the low channel's frequency
  double amplitude = 1.0;  ///< marble: a in sin(k x + a t(p))
  double high_frequency = 16.0;  ///< bands: the high channel's frequency
};

/// Clamping as the `clamp` mode asks for it: `width` is the footprint's width in world units.
struct ClampParams {
  double width = 0.0;
  bool fade = false;  ///< fade the last kept octave in smoothly instead of a hard cut
  Compensation compensation = Compensation::none;
};

/// The `octave` mode's footprint (docs/octave.md): `width` is the footprint's width in world units
/// (clamp_width of the pixel's kernel box), `octave_means` as for eval_clamped.
struct OctaveFootprint {
  double width = 0.0;
  std::span<const double> octave_means = {};
};

/// A mean colour estimated over a surface, with its standard error per channel (zero if exact).
struct MeanEstimate {
  Rgb mean;
  Rgb standard_error;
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
  /// The same at points given in a frame, the quadrature's nodes in a kernel box:
  /// out[i] = eval(origin + a * uvw[i].x + b * uvw[i].y + c * uvw[i].z), each point formed as
  /// written, as it is read (no array of points in between). uvw.size() == out.size().
  void eval(const Vec3& origin, const Vec3& a, const Vec3& b, const Vec3& c,
            std::span<const Vec3> uvw, std::span<Rgb> out) const;
  /// The texture with its octave sum clamped to the footprint width (the `clamp` mode).
  /// `octave_means`: the mean of each octave's |noise| where the pixels are (slice_octave_means),
  /// in the order the texture sums its octaves, for the `mean` compensation (and `scale`'s fallback);
  /// empty: the 3-d mean kMeanAbsNoise for every octave.
  Rgb eval_clamped(const Vec3& p, const ClampParams& clamp,
                   std::span<const double> octave_means = {}) const;

  /// The `octave` mode's integrand (docs/octave.md) at nodes given in a frame, as the frame eval
  /// above: each octave of wavelength lambda (texture space) is kept with the weight
  /// octave_resolved_weight(lambda, width) and replaced by its mean for the rest; a colour map
  /// (marble's spline of sin(k x + a T)) is convolved with a Gaussian of the replaced part's
  /// variance. With every weight 1 it is eval (to float rounding); with every weight 0 a linear
  /// texture gives its mean at every node. Shells have no octave statistics of their own here:
  /// the renderer runs plain Gauss for them (octave_filters()).
  void eval_octave(const Vec3& origin, const Vec3& a, const Vec3& b, const Vec3& c,
                   std::span<const Vec3> uvw, const OctaveFootprint& footprint,
                   std::span<Rgb> out) const;
  /// Whether the octave mode splits this texture's octaves: false for shells (steps in radius,
  /// whose core is ten times finer than its own octave list says), which it integrates by Gauss.
  bool octave_filters() const { return params_.kind != TextureKind::shells; }
  /// Whether eval_octave is the same at every node for this footprint (every octave replaced and
  /// no colour map varying in space): one evaluation then gives the pixel's value exactly.
  bool octave_constant(const OctaveFootprint& footprint) const;

  /// The texture's true spatial mean colour: exact from kMeanAbsNoise for noise, turbulence and
  /// bands; a deterministic Monte Carlo estimate for marble (over the noise's period) and shells
  /// (over the unit ball of texture space, the sphere it is made for). Computed once, on first use.
  Rgb mean() const;
  /// The standard error of mean(), per channel: zero where mean() is exact.
  Rgb mean_standard_error() const;

  /// The texture's mean over the plane of object space {p : p . n = height}, n = the unit
  /// `normal` (a plane object's own frame puts it through the origin: docs/render.md): what the
  /// pixels of a plane see, where the 3-d mean() is the mean over all of space. Monte Carlo,
  /// one jittered point in each of 512 x 512 strata of a 256 x 256 square of texture space on the
  /// plane (the noise's period, so unbiased for a plane along a lattice axis), splitmix64 seed
  /// 1991; the standard error from the samples' spread (an upper bound under stratification).
  MeanEstimate plane_mean(const Vec3& normal, double height = 0.0) const;
  /// Where a plane of object space through the origin with `normal` lies along a lattice axis of
  /// texture space (its normal is an axis there, so it is one slice q_axis = const of the noise
  /// lattice): the mean of |noise| of each of the texture's clamped octaves on that slice, in the
  /// order clamping sums them (turbulence's octave n at frequency 2^n, the shells' core at 10 x 2^n,
  /// bands' low then high channel; none for noise). Empty for any other plane. One octave of
  /// |noise| on a slice has a mean that depends on the slice's fractional height in the lattice,
  /// 0.2158 to 0.2375 (docs/textures.md), against the 3-d kMeanAbsNoise = 0.2204. Measured as
  /// plane_mean is, 2^16 points an octave.
  std::vector<double> slice_octave_means(const Vec3& normal) const;

  /// What the texture knows of its own detail, for a rule that must resolve it: the shortest
  /// wavelength, in object space (the texture's scale undone), among its octaves whose values can
  /// move a colour channel by more than `swing` (the octave's range: amplitude x kNoiseBound for
  /// an octave of |noise|). An octave whose range is at most `swing` moves the normalised integral
  /// of any positive rule by at most its range, so a rule may leave it unresolved at a tolerance of
  /// that size. swing = 0 gives the finest octave's wavelength; +infinity when no octave is left.
  /// The shells' boundaries are steps, not octaves: they are not in it (docs/textures.md).
  double finest_wavelength(double swing = 0.0) const;

  const TextureParams& params() const { return params_; }

 private:
  struct MeanCache;
  TextureParams params_;
  std::shared_ptr<MeanCache> mean_;  // shared by copies: a texture's parameters never change
};

/// A bound on |noise(p)|: gradient noise in N dimensions with gradients of length g stays within
/// g sqrt(N) / 2; Perlin's improved noise has N = 3 and g = sqrt(2). Tested against the noise's
/// largest value found on lattice-cell centres and random points (texture_test).
inline constexpr double kNoiseBound = 1.2247448713915890;  // sqrt(3/2)

/// The most octaves a texture may sum: 2^30 p still has a fraction for the hit points of a scene.
inline constexpr int kMaxOctaves = 30;

/// How much of an octave of wavelength `wavelength` (texture space) clamping keeps under a
/// footprint `width` wide: 1 while wavelength >= width, else 0 (Perlin 1985). With `fade` the
/// octave ramps in over one octave instead, smoothstep(log2(wavelength / width)) clamped to [0, 1]:
/// 0 where the wavelength equals the width, 1 from twice the width. A width <= 0 (or NaN) keeps
/// every octave.
double clamp_octave_weight(double wavelength, double width, bool fade);

/// How much of an octave of wavelength `wavelength` the `octave` mode integrates by quadrature
/// under a footprint `width` wide (the rest is replaced by the octave's statistics):
/// smoothstep((log2(wavelength / width) + 1) / 2) clamped to [0, 1]: 0 up to half the width,
/// 1 from twice the width, continuous (and at most 0.75 per unit of log2 width) between.
/// A width <= 0 (or NaN) keeps every octave.
double octave_resolved_weight(double wavelength, double width);

/// The variance of |noise| (3-d): kMeanSquareNoise - kMeanAbsNoise^2.
double abs_noise_variance();

/// marble_spline(sin(theta + s Z)) averaged over Z ~ N(0, 1): the colour map convolved with a
/// Gaussian of standard deviation s in its argument, from the map's Fourier series tabulated once
/// (docs/octave.md). Exact (marble_spline(sin theta)) at s = 0.
Rgb marble_map_filtered(double theta, double s);

/// Marble's colour spline: a Catmull-Rom spline through the knots listed in docs/textures.md, at
/// s in [-1, 1] (the value of sin(k x + a t(p))), clamped to [0, 1] per channel.
Rgb marble_spline(double s);

}  // namespace solidfarm
