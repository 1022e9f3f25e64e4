#include "core/render/tile_check.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "core/quadrature/cubature.h"
#include "core/quadrature/quadrature.h"

namespace solidfarm {
namespace {

struct Allowed {
  std::uint32_t fewest = 0;  ///< of a textured pixel (a background or flat pixel spends 0)
  std::uint32_t most = 0;
  std::uint8_t flags = 0;  ///< the bits the variant can set
  bool ends_only = false;  ///< only `fewest` or `most`, never a count between (octave mode)
};

Allowed allowed(const VariantParams& v) {
  // K_surf and the pixel kernel bound their extent near grazing; K_ray never does.
  const std::uint8_t bounded = v.kernel != KernelKind::ray ? kBounded : 0;
  switch (v.mode) {
    case Mode::point:
      return {1, 1, 0};
    case Mode::clamp:
      return {1, 1, bounded};
    case Mode::gauss: {
      const auto points = static_cast<std::uint32_t>(v.gauss.order * (v.gauss.split_kink ? 2 : 1));
      return {points * points * points, points * points * points, bounded};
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
      // Gauss's node count where some octave is integrated (or a colour map varies), one
      // evaluation where every octave is replaced by its statistics: nothing in between.
      const auto points = static_cast<std::uint32_t>(v.gauss.order * (v.gauss.split_kink ? 2 : 1));
      return {1, points * points * points, bounded, true};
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
  for (std::size_t i = 0; i < pixels; ++i) {
    for (int c = 0; c < 3; ++c) {
      const float value = tile.rgb[3 * i + static_cast<std::size_t>(c)];
      if (!std::isfinite(value) || value < least_value || value > most_value)
        return at(tile, i) + " has the channel value " + std::to_string(value) + ", outside [" +
               std::to_string(least_value) + ", " + std::to_string(most_value) + "]";
    }
    const std::uint32_t e = tile.evals[i];
    if (e != 0 && (e < a.fewest || e > a.most || (a.ends_only && e != a.fewest && e != a.most)))
      return at(tile, i) + " spent " + std::to_string(e) + " evaluations; a '" + variant.name +
             "' pixel spends 0 or " + std::to_string(a.fewest) +
             (a.most != a.fewest ? (a.ends_only ? " or " : " to ") + std::to_string(a.most)
                                 : std::string());
    if (tile.flags[i] & ~a.flags)
      return at(tile, i) + " carries flags " + std::to_string(tile.flags[i]) +
             " that variant '" + variant.name + "' cannot set";
  }
  return {};
}

}  // namespace solidfarm
