// The resolving adaptive rule, `mode = "adaptive"` with `rule = "genz-malik"` (the default): the
// box integral of paper section 3 by globally adaptive cubature, started from an a-priori
// resolution so that no cell is accepted before its nodes can see the texture's detail.
//
// Why a second rule (docs/quadrature.md, "The resolving rule"): the paper's adaptive Simpson starts
// from 5 points over the whole box; over a box many noise cells long its two estimates sample an
// aliased integrand and can agree by accident, and the interval is accepted with an error many
// times its tolerance. This rule
//  - starts from a grid of cells, ceil(length / (kPanelWavelengths x wavelength)) along each box
//    axis, the wavelength the texture's own (Texture::finest_wavelength at the tolerance);
//  - integrates each cell by the Genz-Malik degree-7 rule (33 nodes in 3-d; Genz and Malik 1980,
//    the rule of the `cubature`/`hcubature` codes) and estimates its error by the degree-5 rule
//    embedded in it: |R7 - R5| is the cruder rule's error, kept as a bound on the finer one's;
//  - halves the cell of largest estimated error across its longest edge in object space (the
//    texture is isotropic there), until the estimates sum to at most the tolerance;
//  - flags `coarse` (and `unresolved`) when the budget cannot afford the a-priori grid (it then
//    spends what it can on fewer cells, without refining), and `unresolved` when it stops on the
//    budget or a cell reaches the depth limit.
// A global rule spends its evaluations where the error is, where a nested one must meet a share of
// the tolerance at every inner integral (a nested 7-point Gauss-Kronrod version of this rule, tried
// first, spent 3 to 10 times as much on the test planes: docs/quadrature.md).
//
// The integrand and the normalisation are those of quadrature.h: sum(F f) / sum(F).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <span>
#include <vector>

#include "core/quadrature/quadrature.h"
#include "core/quadrature/weight.h"
#include "core/vec.h"

namespace solidfarm {

/// An a-priori cell edge is at most this many of the texture's wavelengths long: the rule's seven
/// node positions per axis (0, +-0.36, +-0.69, +-0.95 of the half edge) then lie at most a third of
/// a wavelength apart.
inline constexpr double kPanelWavelengths = 2.0;
/// The paper's start "sees" a wavelength when its nodes are at most half a wavelength apart
/// (two a wavelength, Nyquist): 5 Simpson nodes over an axis, or the thin w's 3 Gauss nodes.
inline constexpr double kNodesPerWavelength = 2.0;

/// The a-priori cells along each box axis.
struct Panels {
  long u = 1, v = 1, w = 1;
};

/// The cells per axis for axis lengths `lengths` (object space, the box's full edges) and the
/// texture's `wavelength`: ceil(length / (kPanelWavelengths x wavelength)), at least 1, and even
/// for a weight with a kink at 0 (Bartlett), so that no cell straddles it. Each count is capped
/// at `cap` (a count past the budget's reach is as good as infinite).
Panels resolving_panels(const Vec3& lengths, double wavelength, Weight weight, long cap);
/// What the a-priori grid costs at least: kCellNodes evaluations a cell (as a double: it may be
/// astronomically large at the horizon).
double cubature_minimum_evaluations(const Panels& panels);
/// Whether the paper's adaptive Simpson start sees `wavelength` on a box of these lengths: 5 nodes
/// on u and v (and on w when it is thick), 3 on a thin w (w_aspect <= kThinRatio), each axis's
/// nodes at most wavelength / kNodesPerWavelength apart. Used only to flag the paper's rule.
bool paper_start_sees(const Vec3& lengths, double w_aspect, double wavelength);

namespace detail {

/// Genz-Malik in 3-d on [-1,1]^3: the centre; +-l2 and +-l4 on each axis; (+-l4, +-l4) in each
/// coordinate plane; the 8 corners (+-l5, +-l5, +-l5). Weights of the degree-7 rule and of the
/// embedded degree-5 rule, for the mean over the cell (they sum to 1).
inline constexpr long kCellNodes = 33;
struct GenzMalik {
  std::array<Vec3, kCellNodes> nodes;
  std::array<double, kCellNodes> seventh, fifth;
};
/// Built at first use (the square roots are not constexpr).
const GenzMalik& genz_malik();

/// One cell of the box, [lo, hi] in box coordinates, with its rule's value and error estimate.
struct Cell {
  std::array<double, 3> lo, hi;
  Weighted value;
  double error = 0.0;
  int depth = 0;   ///< halvings since the a-priori grid
  long order = 0;  ///< creation order: ties in the error break on it, so the result is determined
};

struct CubatureScratch {
  std::vector<Cell> heap, done;
  std::vector<Vec3> nodes;
  std::vector<Rgb> colours;
};
CubatureScratch& cubature_scratch();

/// The heap's order: largest error on top, the older cell first among equals.
inline bool smaller_error(const Cell& a, const Cell& b) {
  return a.error < b.error || (a.error == b.error && a.order > b.order);
}

}  // namespace detail

/// The resolving rule over [-1,1]^3 from the a-priori `panels`; `lengths` are the box's edges in
/// object space (which edge of a cell is longest). When the grid's minimum cost passes the budget,
/// the longest axis's count is cut until it fits, the grid is spent without refinement, and
/// `coarse` is set. Each call to the integrand holds whole cells (the grid at once, then the two
/// halves of each split).
template <class F>
QuadratureResult integrate_cubature(F&& f, Weight weight, const AdaptiveParams& params,
                                    const Vec3& lengths, Panels panels) {
  using detail::Cell;
  using detail::Weighted;
  const detail::GenzMalik& rule = detail::genz_malik();
  detail::CubatureScratch& s = detail::cubature_scratch();
  const long budget = std::max(params.budget, detail::kCellNodes);
  bool coarse = false, unresolved = false;
  while (cubature_minimum_evaluations(panels) > double(budget)) {
    coarse = true;
    long& largest = panels.u >= panels.v && panels.u >= panels.w
                        ? panels.u
                        : (panels.v >= panels.w ? panels.v : panels.w);
    largest = std::max(1L, largest * 3 / 4);
  }
  const std::array<double, 3> edge = {lengths.x, lengths.y, lengths.z};
  long used = 0, order = 0;

  // The rule on cells [first, last), in one call to the integrand.
  auto evaluate = [&](Cell* first, Cell* last) {
    const std::size_t count = std::size_t(last - first) * std::size_t(detail::kCellNodes);
    s.nodes.resize(count);
    s.colours.resize(count);
    std::size_t n = 0;
    for (Cell* c = first; c != last; ++c) {
      const Vec3 mid{0.5 * (c->lo[0] + c->hi[0]), 0.5 * (c->lo[1] + c->hi[1]),
                     0.5 * (c->lo[2] + c->hi[2])};
      const Vec3 half{0.5 * (c->hi[0] - c->lo[0]), 0.5 * (c->hi[1] - c->lo[1]),
                      0.5 * (c->hi[2] - c->lo[2])};
      for (const Vec3& t : rule.nodes)
        s.nodes[n++] = {mid.x + half.x * t.x, mid.y + half.y * t.y, mid.z + half.z * t.z};
    }
    f(std::span<const Vec3>(s.nodes.data(), count), std::span<Rgb>(s.colours.data(), count));
    used += long(count);
    for (Cell* c = first; c != last; ++c) {
      const std::size_t base = std::size_t(c - first) * std::size_t(detail::kCellNodes);
      const double volume = 0.125 * (c->hi[0] - c->lo[0]) * (c->hi[1] - c->lo[1]) *
                            (c->hi[2] - c->lo[2]);  // the cell's share of [-1,1]^3, times 1
      Weighted seventh, fifth;
      for (std::size_t i = 0; i < std::size_t(detail::kCellNodes); ++i) {
        const Vec3& p = s.nodes[base + i];
        const Weighted y = detail::weighted(
            weight_1d(weight, p.x) * weight_1d(weight, p.y) * weight_1d(weight, p.z),
            s.colours[base + i]);
        seventh += rule.seventh[i] * y;
        fifth += rule.fifth[i] * y;
      }
      // weight_1d integrates to 1 over [-1, 1], so F's mean over the whole box is 1/8.
      c->value = (8.0 * volume) * seventh;
      c->error = detail::colour_error((8.0 * volume) * (seventh - fifth));
    }
  };

  // The a-priori grid.
  s.heap.clear();
  s.done.clear();
  const std::array<long, 3> counts = {panels.u, panels.v, panels.w};
  for (long i = 0; i < counts[0]; ++i)
    for (long j = 0; j < counts[1]; ++j)
      for (long k = 0; k < counts[2]; ++k) {
        Cell c;
        const std::array<long, 3> index = {i, j, k};
        for (std::size_t axis = 0; axis < 3; ++axis) {
          const double h = 2.0 / double(counts[axis]);
          c.lo[axis] = -1.0 + h * double(index[axis]);
          c.hi[axis] =
              index[axis] + 1 == counts[axis] ? 1.0 : -1.0 + h * double(index[axis] + 1);
        }
        c.order = order++;
        s.heap.push_back(c);
      }
  evaluate(s.heap.data(), s.heap.data() + s.heap.size());
  double error = 0.0;
  for (const Cell& c : s.heap) error += c.error;
  std::make_heap(s.heap.begin(), s.heap.end(), detail::smaller_error);
  // Two halves of the worst cell at a time, while the estimates sum past the tolerance.
  const int depth_limit = 3 * params.max_depth;
  while (!coarse && error > params.tolerance && !s.heap.empty()) {
    std::pop_heap(s.heap.begin(), s.heap.end(), detail::smaller_error);
    const Cell worst = s.heap.back();
    s.heap.pop_back();
    if (worst.depth >= depth_limit) {
      unresolved = true;
      error -= worst.error;  // it stays as it is; the others may still refine
      s.done.push_back(worst);
      continue;
    }
    if (used + 2 * detail::kCellNodes > budget) {
      unresolved = true;
      s.heap.push_back(worst);
      break;
    }
    std::size_t axis = 0;  // the longest edge in object space
    for (std::size_t a = 1; a < 3; ++a)
      if ((worst.hi[a] - worst.lo[a]) * edge[a] > (worst.hi[axis] - worst.lo[axis]) * edge[axis])
        axis = a;
    Cell halves[2] = {worst, worst};
    const double mid = 0.5 * (worst.lo[axis] + worst.hi[axis]);
    halves[0].hi[axis] = mid;
    halves[1].lo[axis] = mid;
    for (Cell& h : halves) {
      h.depth = worst.depth + 1;
      h.order = order++;
    }
    evaluate(halves, halves + 2);
    error += halves[0].error + halves[1].error - worst.error;
    for (const Cell& h : halves) {
      s.heap.push_back(h);
      std::push_heap(s.heap.begin(), s.heap.end(), detail::smaller_error);
    }
  }
  // Summed in creation order, so the bits do not depend on the heap's layout.
  s.done.insert(s.done.end(), s.heap.begin(), s.heap.end());
  std::sort(s.done.begin(), s.done.end(),
            [](const Cell& a, const Cell& b) { return a.order < b.order; });
  Weighted total;
  for (const Cell& c : s.done) total += c.value;
  // A coarse pixel is not resolved either: both flags, the second saying why.
  return {detail::normalised(total), used, unresolved || coarse, coarse};
}

}  // namespace solidfarm
