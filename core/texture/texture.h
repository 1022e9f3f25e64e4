// The paper's solid textures as pure functions from a point of space to an RGB colour
// (section 1.1 and section 5; READING.md points 11-13), chosen and parameterised by name in a job.
//
// CONTRACT (shared by the renderer, the job parser and the quadrature): the names and signatures
// below are used elsewhere; extend, do not rename. Names as the job file spells them: core/job/job.h.
#pragma once

#include <array>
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

/// The most octaves an OctavePlan holds: kMaxOctaves (below).
inline constexpr std::size_t kMaxOctavesInPlan = 30;

/// The `octave` mode's footprint (docs/octave.md): the kernel box's full lengths along its three
/// axes in world units (0 for a flat axis), each times `averaging` (the weight's equivalent box:
/// equivalent_box_factor), the error a replaced octave may leave (`tolerance`, a colour channel),
/// and `octave_means` as for eval_clamped.
struct OctaveFootprint {
  std::array<double, 3> extent{};
  double averaging = 1.0;
  double tolerance = 1e-3;
  std::span<const double> octave_means = {};
  int order = 3;  ///< the Gauss points of a panel: an octave one panel resolves is kept
};

/// What the `octave` mode does with each of a texture's octaves for one footprint: integrated by
/// the nodes with the weight w_n, replaced by its statistics for the rest (docs/octave.md).
struct OctavePlan {
  std::array<double, kMaxOctavesInPlan> weight{};  ///< w_n, in the order the texture sums them
  std::size_t count = 0;                           ///< the texture's octaves
  /// The octaves with a weight above 0, in order: the first `kept_count` (eval_octave's noise).
  std::array<std::uint8_t, kMaxOctavesInPlan> kept{};
  std::size_t kept_count = 0;
  Rgb replaced;               ///< the base plus the replaced shares' means, a colour
  double replaced_sum = 0.0;  ///< marble: the replaced shares' mean, in turbulence
  double spread = 0.0;        ///< marble: |a| times the replaced shares' standard deviation
  /// The finest frequency the nodes must resolve, per world unit: max_n w_n f_n over the weights
  /// kept for their error (marble: and its stripe's) times the texture's scale; 0 when one panel
  /// will do (octave_resolved_weight's octaves need no more).
  double resolve_frequency = 0.0;
  bool constant = false;  ///< every octave replaced and no colour map: one evaluation is exact
};
/// The `octave` mode's plans of a packet's eight footprints, computed at once
/// (Texture::octave_plans), four lanes to a vector: each field as OctavePlan's, lane by lane.
struct OctavePlanLanes {
  alignas(32) double weight[kMaxOctavesInPlan][8];  ///< every octave's, up to `count`
  alignas(32) double replaced[3][8];
  alignas(32) double replaced_sum[8];
  alignas(32) double spread[8];
  alignas(32) double resolve_frequency[8];
  std::size_t count = 0;
  bool colour_map = false;  ///< marble: no plan is constant
  /// Lane k's plan into `plan`, which is then what octave_plan gives for lane k's footprint, bit
  /// for bit; its kept list is formed here from the weights, branch-free, as octave_plan forms it.
  void plan(int k, OctavePlan& plan) const;
};
/// A texture's octave statistics where one body's pixels are (Texture::octave_stats), taken once
/// a body: per octave, in the order the texture sums them, the mean that replaces it, its
/// variance, and its replacement error's scale: R_n^2 times the cells its box averages
/// (octave_plan), the square of the most a unit of the octave moves a colour channel times the
/// variance.
struct OctaveStats {
  std::array<double, kMaxOctavesInPlan> mean{}, variance{}, error_scale{};
  /// Octaves n and finer, all replaced whole: their amplitude x mean (x colour) and amplitude^2 x
  /// variance summed from the finest octave up, entry n (0 at the texture's octave count): a
  /// plan adds the whole tail of octaves with weight 0 at once.
  std::array<Rgb, kMaxOctavesInPlan + 1> rest_colour{};
  std::array<double, kMaxOctavesInPlan + 1> rest_sum{}, rest_variance{};
  /// Whether error_scale never rises and the octaves' frequencies never fall from one octave to
  /// the next (octave_plan then stops testing at the first octave that is replaced on both counts).
  bool falling = true;
};

/// A mean colour estimated over a surface, with its standard error per channel (zero if exact).
struct MeanEstimate {
  Rgb mean;
  Rgb standard_error;
};

/// A frame of quadrature nodes in the texture's object space: node (x, y, z) is the point
/// origin + a x + b y + c z (a kernel box's centre and half axes).
struct NodeFrame {
  Vec3 origin, a, b, c;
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
  /// The same nodes `uvw` in many frames in one call: out[f * uvw.size() + i] is what the frame
  /// eval above gives for frames[f] at uvw[i], bit for bit (a point's bits never depend on its
  /// batch). out.size() == frames.size() * uvw.size().
  void eval(std::span<const NodeFrame> frames, std::span<const Vec3> uvw, std::span<Rgb> out) const;
  /// The texture with its octave sum clamped to the footprint width (the `clamp` mode).
  /// `octave_means`: the mean of each octave's |noise| where the pixels are (slice_octave_means),
  /// in the order the texture sums its octaves, for the `mean` compensation (and `scale`'s fallback);
  /// empty: the 3-d mean kMeanAbsNoise for every octave.
  Rgb eval_clamped(const Vec3& p, const ClampParams& clamp,
                   std::span<const double> octave_means = {}) const;

  /// The `octave` mode's split of this texture's octaves for one footprint (docs/octave.md): octave
  /// n of wavelength lambda_n is kept with the larger of octave_kept_weight(R_n, tolerance), R_n
  /// its replacement error (its colour's share times octave_residual of the box in lambda_n), and
  /// octave_resolved_weight(the box's longest axis in lambda_n, order).
  OctavePlan octave_plan(const OctaveFootprint& footprint) const;
  /// The same with the octaves' statistics taken already (octave_stats of the footprint's
  /// octave_means, which this one does not read), written into `plan`: the renderer's way, one
  /// plan a pixel with no copy.
  void octave_plan(const OctaveFootprint& footprint, const OctaveStats& stats,
                   OctavePlan& plan) const;
  /// octave_plan for the footprints of up to eight lanes at once (the renderer's packets):
  /// lane k's extent is (extent[0][k], extent[1][k], extent[2][k]), the rest as OctaveFootprint's,
  /// the same for every lane; the lanes in `mask` (bit k for lane k) get lane k of `out`
  /// as octave_plan gives it, bit for bit (a test holds them to it), the other lanes of no
  /// meaning. The tests stop at the octave where every lane in the mask has stopped.
  void octave_plans(const double (*extent)[8], unsigned mask, double averaging, double tolerance,
                    int order, const OctaveStats& stats, OctavePlanLanes& out) const;
  /// What octave_plan needs of `octave_means` (as OctaveFootprint's), once for a body.
  OctaveStats octave_stats(std::span<const double> octave_means) const;
  /// The `octave` mode's integrand at nodes given in a frame, as the frame eval above: each octave
  /// kept with its plan's weight and replaced by its mean for the rest; a colour map (marble's
  /// spline of sin(k x + a T)) is convolved with a Gaussian of the replaced part's variance. With
  /// every weight 1 it is eval (to float rounding); with every weight 0 a linear texture gives its
  /// mean at every node. Shells have no octave statistics of their own here: the renderer runs
  /// plain Gauss for them (octave_filters()).
  void eval_octave(const Vec3& origin, const Vec3& a, const Vec3& b, const Vec3& c,
                   std::span<const Vec3> uvw, const OctavePlan& plan, std::span<Rgb> out) const;
  /// The same nodes `uvw` in many frames, each with its own plan, in one call (the renderer
  /// gathers a few rows of pixels into it): out[f * uvw.size() + i] is what the frame eval_octave
  /// above gives for frames[f] and plans[f] at uvw[i], bit for bit (it is this call with one
  /// frame). plans.size() == frames.size(), out.size() == frames.size() * uvw.size().
  void eval_octave(std::span<const NodeFrame> frames, std::span<const OctavePlan> plans,
                   std::span<const Vec3> uvw, std::span<Rgb> out) const;
  /// What eval_octave gives at every node for a plan that replaces every octave (plan.constant:
  /// no colour map, so the value does not depend on the node), without forming a node. Only
  /// where octave_filters() (shells' eval_octave is eval).
  Rgb octave_constant(const OctavePlan& plan) const;
  /// Whether the octave mode splits this texture's octaves: false for shells (steps in radius,
  /// whose core is ten times finer than its own octave list says), which it integrates by Gauss.
  bool octave_filters() const { return params_.kind != TextureKind::shells; }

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
  /// order clamping sums them (turbulence's octave n at frequency 2^n, the shells' core at 10 x
  /// 2^n, bands' low then high channel; none for noise). Empty for any other plane. One octave of
  /// |noise| on a slice has a mean that depends on the slice's fractional height in the lattice,
  /// on a y slice 0.1969 at an integer height to 0.237 near a half-integer, on x and z slices
  /// 0.206-0.208 to 0.226-0.235 (docs/textures.md), against the 3-d kMeanAbsNoise = 0.2204.
  /// Measured as plane_mean is, 2^16 points an octave. `along`: where the plane crosses that axis
  /// in object space (0: through the origin, as a plane body; a box's face at +-half its size).
  std::vector<double> slice_octave_means(const Vec3& normal, double along = 0.0) const;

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
  struct OctaveTable;
  static std::shared_ptr<const OctaveTable> make_octave_table(const TextureParams& params);
  TextureParams params_;
  std::shared_ptr<MeanCache> mean_;  // shared by copies: a texture's parameters never change
  std::shared_ptr<const OctaveTable> octaves_;  // the octave mode's split of its octaves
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

/// The `octave` mode's model of what replacing an octave by its mean leaves (docs/octave.md, "Which
/// octaves"): the rms over the texture of (the octave's average over a box) - (its mean), per unit
/// of the octave's standard deviation, prod_k (1 + x_k / kOctaveCorrelation)^(-1/2), x_k the box's
/// (equivalent) length along axis k in the octave's wavelengths. 1 for a point, falling as the box
/// covers more of the octave's cells; a box thin along one axis keeps that axis' factor near 1.
double octave_residual(const std::array<double, 3>& wavelengths);
/// The lengths, in an octave's wavelengths, over which its values decorrelate: fitted to |noise|
/// averaged over the pixels of figure 4's plane (docs/octave.md).
inline constexpr double kOctaveCorrelation = 0.7;

/// How much of an octave the `octave` mode integrates by its nodes, from the error R that replacing
/// it would leave against the tolerance: smoothstep((log2(R / tolerance) + 1) / 2) clamped to
/// [0, 1]: 0 (replaced whole, no noise evaluated) up to R = tolerance / 2, 1 from R = 2 tolerance,
/// and at most 0.75 per unit of log2 R between. A tolerance <= 0 (or NaN) keeps every octave.
double octave_kept_weight(double replacement_error, double tolerance);

/// How much of an octave the `octave` mode keeps because its nodes resolve it anyway, from the box's
/// longest axis in the octave's wavelengths against the Gauss points of a panel: 1 while one panel
/// holds two nodes a wavelength (wavelengths <= order / 2), 0 from four times that, smoothstep in
/// log2 between (at most 0.75 per unit of log2 wavelengths). The kept weight is the larger of this
/// and octave_kept_weight: such an octave costs a noise a node, and no panel.
double octave_resolved_weight(double wavelengths, double order);

/// The factor that turns a weight's support into the length of the box filter with its variance
/// (sqrt(3 m2), m2 its second moment over [-1, 1]): 1 for the box, 0.707 for Bartlett, 0.762 for
/// the truncated Gaussian.
double equivalent_box_factor(double second_moment);

/// The variance of |noise| (3-d): kMeanSquareNoise - kMeanAbsNoise^2.
double abs_noise_variance();

/// marble_spline(sin(theta + s Z)) averaged over Z ~ N(0, 1): the colour map convolved with a
/// Gaussian of standard deviation s in its argument, from the map's Fourier series tabulated once
/// (docs/octave.md); for s up to kMapTaylorSpread, where no kink of the map's second derivative
/// lies within kMapTaylorReach s of theta, from its expansion g + (s^2 / 2) g''. Exact
/// (marble_spline(sin theta)) at s = 0.
Rgb marble_map_filtered(double theta, double s);
/// The small-spread expansion's range (docs/octave.md: within 2e-5 of the exact integral there).
inline constexpr double kMapTaylorSpread = 0.01;
inline constexpr double kMapTaylorReach = 6.0;

/// Marble's colour spline: a Catmull-Rom spline through the knots listed in docs/textures.md, at
/// s in [-1, 1] (the value of sin(k x + a t(p))), clamped to [0, 1] per channel.
Rgb marble_spline(double s);

}  // namespace solidfarm
