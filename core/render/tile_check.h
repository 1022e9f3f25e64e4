// What a rendered tile of a variant can hold, checked by the master before it accepts a result
// from a worker and before --resume keeps a tile from disk (docs/security.md "Results"). A peer
// that sends something else is wrong or hostile, whatever it says of itself.
#pragma once

#include <string>

#include "core/job/job.h"
#include "core/render/render.h"

namespace solidfarm {

/// The largest value a channel of a rendered pixel can take: twice the brightest texture (bands
/// and turbulence reach 2 max|noise|, about 2.1; every colour map is within [0, 1]), times shading
/// (ambient + diffuse <= 1). The job's background may be brighter; it is allowed too.
inline constexpr double kMaxChannelValue = 4.0;

/// Empty if every pixel of `tile` is something the renderer can produce for `variant` of `job`:
/// finite channels within [0, C], C = max(kMaxChannelValue, background) (the resolving adaptive
/// rule, whose weights are not all positive: [-L C, L C], L = 2.111 its weights' absolute sum),
/// evaluation counts that the variant's mode can spend (point and clamp 0 or 1; Gauss 0 or its node
/// count, n^3, or n^2 on a flat pixel kernel; adaptive 0 or from its rule's first pass to its
/// budget; supersample at most samples^2; octave 0, 1, n^3 or a count its composite rule makes, up
/// to its budget), and only the flags its mode and kernel set (`bounded` with K_surf or the pixel
/// kernel; `unresolved` in adaptive and octave mode, `coarse` in adaptive mode). Otherwise, what
/// the first offending pixel holds.
std::string check_tile(const Job& job, const VariantParams& variant, const TileBuffer& tile);

}  // namespace solidfarm
