#include "core/render/tile_check.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "core/quadrature/cubature.h"
#include "core/quadrature/quadrature.h"

namespace solidfarm {
namespace {

struct Allowed {
  std::uint32_t fewest = 0;  ///< of a textured pixel (a background or flat pixel spends 0)
  std::uint32_t most = 0;
  std::uint8_t flags = 0;  ///< the bits the variant can set
  /// Gauss: only the node counts of its rule (n^3, or n^2 on a flat pixel kernel); octave: 1, n^3
  /// (shells) or a count the composite rule makes (composite_count).
  enum class Counts { range, gauss, octave } counts = Counts::range;
  std::uint32_t points = 0;  ///< Gauss points per axis (order, x 2 split)
  bool flat = false;         ///< a pixel may have a flat box (2 axes of nodes)
  bool solid = false;        ///< a pixel may have a box of 3 axes of nodes
};

// Whether `count` is one the composite rule can spend (composite.h): per non-flat axis the order
// times the pieces, an odd number of them (a centre piece and pairs) or, split at the kink, pairs
// of the doubled rule; `axes` is how many axes are not flat.
bool composite_count(std::uint64_t count, const GaussParams& gauss, int axes) {
  std::uint64_t unit = 1;
  for (int k = 0; k < axes; ++k) unit *= std::uint64_t(gauss.order) * (gauss.split_kink ? 2 : 1);
  if (count % unit != 0) return false;
  return gauss.split_kink || (count / unit) % 2 == 1;
}

bool count_allowed(const Allowed& a, const VariantParams& v, std::uint32_t e) {
  if (e < a.fewest || e > a.most) return false;
  const std::uint64_t n = a.points;
  switch (a.counts) {
    case Allowed::Counts::range:
      return true;
    case Allowed::Counts::gauss:
      return (a.solid && e == n * n * n) || (a.flat && e == n * n);
    case Allowed::Counts::octave:
      return e == 1 || e == n * n * n || (a.flat && composite_count(e, v.gauss, 2)) ||
             (a.solid && composite_count(e, v.gauss, 3));
  }
  return false;
}

Allowed allowed(const VariantParams& v) {
  // K_surf and the pixel kernel bound their extent near grazing; K_ray never does.
  const std::uint8_t bounded = v.kernel != KernelKind::ray ? kBounded : 0;
  const auto points = static_cast<std::uint32_t>(v.gauss.order * (v.gauss.split_kink ? 2 : 1));
  // Which boxes a pixel can have: K_surf's w_o is the depth itself; K_ray's and the pixel kernel's
  // third axis is min(depth, exit - entry), zero where a ray leaves at once.
  const bool flat = v.depth == 0.0 || v.kernel != KernelKind::surface;
  const bool solid = v.depth > 0.0;
  switch (v.mode) {
    case Mode::point:
      return {1, 1, 0};
    case Mode::clamp:
      return {1, 1, bounded};
    case Mode::gauss: {
      if (v.gauss.cubature == GaussCubature::radon) return {kRadonPoints, kRadonPoints, bounded};
      // The paper's kernels always spend n^3; a flat pixel kernel n^2 (its w nodes would coincide).
      const bool pixel = v.kernel == KernelKind::pixel;
      Allowed a{pixel && flat ? points * points : points * points * points,
                points * points * points, bounded};
      a.counts = Allowed::Counts::gauss;
      a.points = points;
      a.flat = pixel && flat;
      a.solid = !pixel || solid;
      if (!a.solid) a.most = points * points;
      return a;
    }
    case Mode::adaptive: {
      // The paper's rule starts with 5 x 5 x 3 (75) or 5^3 nodes; the resolving rule with one
      // Genz-Malik cell. Neither spends past its budget, or past its first pass when the budget
      // is smaller.
      const bool paper = v.adaptive.rule == AdaptiveRule::paper;
      const long fewest = paper ? adaptive_minimum_evaluations(0.0) : detail::kCellNodes;
      const long first = paper ? adaptive_minimum_evaluations(1.0) : detail::kCellNodes;
      const long most = std::max(v.adaptive.budget, first);
      return {static_cast<std::uint32_t>(fewest),
              static_cast<std::uint32_t>(std::min<long>(most, UINT32_MAX)),
              static_cast<std::uint8_t>(bounded | kUnresolved | kCoarseNodes)};
    }
    case Mode::octave: {
      // One evaluation where every octave is replaced by its statistics; the composite rule's
      // counts up to the budget (or the fewest its rule spends, if more) where some are kept;
      // shells, Gauss's n^3. `unresolved` where the panels met their cap or the budget.
      const long cube = long(points) * points * points;
      const long most = std::max(v.adaptive.budget, cube);
      Allowed a{1, static_cast<std::uint32_t>(std::min<long>(most, UINT32_MAX)),
                static_cast<std::uint8_t>(bounded | kUnresolved)};
      a.counts = Allowed::Counts::octave;
      a.points = points;
      a.flat = flat;
      a.solid = solid;
      return a;
    }
    case Mode::supersample: {
      // Each sample spends 0 (background) or 1.
      const auto samples = static_cast<std::uint32_t>(v.samples) * static_cast<std::uint32_t>(v.samples);
      return {1, samples, 0};
    }
  }
  return {};
}

// The resolving rule's degree-7 Genz-Malik weights are not all positive (its centre weight is
// -0.556), so its value can leave the range of what it integrates: by at most its weights'
// absolute sum L = 2.111 times the largest value, either way. The other rules' weights (Gauss-
// Legendre, Boole's rule that Richardson's correction makes of Simpson's, the supersample's mean)
// are positive, so their values stay within the integrand's range.
double negative_weight_factor(const VariantParams& v) {
  if (v.mode != Mode::adaptive || v.adaptive.rule == AdaptiveRule::paper) return 0.0;
  double sum = 0.0;
  for (const double w : detail::genz_malik().seventh) sum += std::abs(w);
  return sum;
}

std::string at(const TileBuffer& tile, std::size_t i) {
  const int width = tile.rect.width();
  return "pixel (" + std::to_string(tile.rect.x0 + static_cast<int>(i) % width) + ", " +
         std::to_string(tile.rect.y0 + static_cast<int>(i) / width) + ")";
}

}  // namespace

// The whole tile at once, without a branch a pixel: true only if check_tile's loop below would
// accept every pixel, for a tile without edge pixels and with counts that a range or Gauss's node
// counts bound (the octave mode's composite counts go to the loop). Comparisons that a NaN fails
// reject it, as do infinities, since the bounds are finite floats. False says nothing: the loop
// decides and names the pixel. `TileCheck.EveryPixelOfATileIsChecked` holds it to that.
bool tile_plainly_fine(const TileBuffer& tile, const Allowed& a, double low, double high) {
  if (a.counts == Allowed::Counts::octave) return false;
  std::uint8_t flags = 0;
  for (const std::uint8_t f : tile.flags) flags |= f;
  if (flags & (kEdgeSampled | ~a.flags)) return false;
  // A float is at least `low` exactly when it is at least the least float not below it (and at
  // most `high` when at most the greatest float not above it): the same test, in float lanes.
  constexpr float kInfinity = std::numeric_limits<float>::infinity();
  // A bound past the float range (a job's background may be any non-negative number) goes to the
  // loop: converting it to float would be undefined, not infinity.
  constexpr double kFloatMax = std::numeric_limits<float>::max();
  if (!(low >= -kFloatMax && low <= kFloatMax && high >= -kFloatMax && high <= kFloatMax))
    return false;
  float lowf = static_cast<float>(low), highf = static_cast<float>(high);
  if (static_cast<double>(lowf) < low) lowf = std::nextafter(lowf, kInfinity);
  if (static_cast<double>(highf) > high) highf = std::nextafter(highf, -kInfinity);
  unsigned outside = 0;
  for (const float value : tile.rgb) outside |= !((value >= lowf) & (value <= highf));
  if (outside) return false;
  const std::uint32_t n = a.points;
  const std::uint32_t square = a.flat ? n * n : 0, cube = a.solid ? n * n * n : 0;
  unsigned wrong = 0;
  if (a.counts == Allowed::Counts::range)
    for (const std::uint32_t e : tile.evals) wrong |= (e != 0) & ((e < a.fewest) | (e > a.most));
  else
    for (const std::uint32_t e : tile.evals)
      wrong |= (e != 0) & (((e != cube) & (e != square)) | (e < a.fewest) | (e > a.most));
  return wrong == 0;
}

std::string check_tile(const Job& job, const VariantParams& variant, const TileBuffer& tile) {
  const std::size_t pixels = static_cast<std::size_t>(std::max(0L, tile.rect.area()));
  if (tile.rgb.size() != 3 * pixels || tile.evals.size() != pixels || tile.flags.size() != pixels)
    return "its buffers do not match its rectangle";
  const Rgb& b = job.light.background;
  const double brightest = std::max({kMaxChannelValue, b.r, b.g, b.b});
  const double spread = negative_weight_factor(variant);
  const double least_value = -spread * brightest;
  const double most_value = std::max(1.0, spread) * brightest;
  const Allowed a = allowed(variant);
  if (tile_plainly_fine(tile, a, least_value, most_value)) return {};
  for (std::size_t i = 0; i < pixels; ++i) {
    // An edge pixel is a mean of shaded samples, whatever the variant's rule: within [0, the
    // brightest].
    const bool edge = (tile.flags[i] & kEdgeSampled) != 0;
    const double low = edge ? 0.0 : least_value, high = edge ? brightest : most_value;
    for (int c = 0; c < 3; ++c) {
      const float value = tile.rgb[3 * i + static_cast<std::size_t>(c)];
      if (!std::isfinite(value) || value < low || value > high)
        return at(tile, i) + (edge ? " is an edge pixel with" : " has") + " the channel value " +
               std::to_string(value) + ", outside [" + std::to_string(low) + ", " +
               std::to_string(high) + "]";
    }
    const std::uint32_t e = tile.evals[i];
    if (edge) {
      // Supersampled for its edge (the variant's `edges`): up to edges^2 samples, 0 or 1 each,
      // and no flag of the filter it replaced.
      const auto edges = static_cast<std::uint32_t>(variant.edges);
      const std::uint32_t most = edges * edges;
      if (edges == 0 || tile.flags[i] != kEdgeSampled)
        return at(tile, i) + " carries flags " + std::to_string(tile.flags[i]) +
               " that variant '" + variant.name + "' cannot set" +
               (edges == 0 ? " (it has no edges)" : " (an edge pixel carries only its own)");
      if (e > most)
        return at(tile, i) + " spent " + std::to_string(e) + " evaluations; an edge pixel of '" +
               variant.name + "' spends 0 to " + std::to_string(most);
      continue;
    }
    if (e != 0 && !count_allowed(a, variant, e))
      return at(tile, i) + " spent " + std::to_string(e) + " evaluations; a '" + variant.name +
             "' pixel spends 0 or " + std::to_string(a.fewest) +
             (a.most != a.fewest ? " to " + std::to_string(a.most) : std::string()) +
             (a.counts != Allowed::Counts::range ? ", only what its rule spends" : std::string());
    if (tile.flags[i] & ~a.flags)
      return at(tile, i) + " carries flags " + std::to_string(tile.flags[i]) +
             " that variant '" + variant.name + "' cannot set";
  }
  return {};
}

}  // namespace solidfarm
