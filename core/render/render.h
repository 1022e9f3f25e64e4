// The tile renderer: any rectangle of pixels of any variant, bit-identical however the frame is
// split into tiles, however many threads render them and in whatever order.
//
// CONTRACT: Renderer, Rect and TileBuffer are used by the master, the worker and the tests.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/color.h"
#include "core/job/job.h"

namespace solidfarm {

/// Pixels [x0, x1) x [y0, y1); y grows downwards, row 0 is the top of the image.
struct Rect {
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  int width() const { return x1 - x0; }
  int height() const { return y1 - y0; }
  long area() const { return static_cast<long>(width()) * height(); }
  friend bool operator==(const Rect&, const Rect&) = default;
};

/// Per-pixel flags, a bit set.
enum PixelFlag : std::uint8_t {
  /// adaptive quadrature stopped on its depth limit or budget; octave mode: its panels met their
  /// cap or the budget (nothing more: its tolerance bounds no pixel's error, docs/octave.md)
  kUnresolved = 1,
  kBounded = 2,  ///< the K_surf (or pixel) kernel was bounded by the grazing-incidence rule
  /// adaptive: the rule's nodes could not see the texture's detail (Texture::finest_wavelength at
  /// the tolerance): the paper's 5-point start was coarser than it, or the resolving rule's budget
  /// could not afford its a-priori panels (it then carries kUnresolved too). docs/quadrature.md.
  kCoarseNodes = 4,
  /// The pixel's square left the surface its centre hit, and the variant's `edges` supersampled
  /// it (edges x edges rays, point sampled, shaded each) instead of filtering one ray's texture.
  kEdgeSampled = 8,
};
/// Every bit a pixel's flags may carry: a reader of tiles can reject any other.
inline constexpr std::uint8_t kAllPixelFlags = kUnresolved | kBounded | kCoarseNodes | kEdgeSampled;

/// One rendered rectangle: RGB (float, row-major, 3 per pixel), texture evaluations and flags.
struct TileBuffer {
  Rect rect;
  std::vector<float> rgb;
  std::vector<std::uint32_t> evals;
  std::vector<std::uint8_t> flags;
  double seconds = 0.0;      ///< wall time spent rendering it
  double cpu_seconds = 0.0;  ///< CPU time its rendering threads spent (the worker measures it)

  explicit TileBuffer(const Rect& r = {});
  /// Copies `tile` into this buffer at the tile's place (this covers the whole frame).
  void blit(const TileBuffer& tile);
};

/// The frame's tiles, row by row, each `edge` pixels square (smaller at the right and bottom).
std::vector<Rect> split_into_tiles(int width, int height, int edge);

/// Flush denormals (FTZ and DAZ), as Embree asks of every rendering thread. The renderer sets it
/// on every task, so each pixel is computed under the same floating-point state whichever thread
/// runs it; a benchmark that times the texture or the rays beside a frame sets it the same way.
void set_rendering_fp_state();

/// The supersample jitter of sample `k` of pixel (x, y), in [0, 1): a stateless generator seeded
/// from the pixel's coordinates, so a sample depends on neither the tile nor the thread
/// (SplitMix64's finaliser).
double supersample_jitter(std::uint64_t x, std::uint64_t y, std::uint64_t k);

/// True when the two hold the same floats bit for bit (+0 is not -0), which == does not tell.
bool same_floats(const std::vector<float>& a, const std::vector<float>& b);
/// True when the two tiles cover the same rectangle with the same bits: RGB, counts and flags.
bool same_bits(const TileBuffer& a, const TileBuffer& b);

/// A job's scene, built once (Embree), ready to render any variant's pixels on any thread.
class Renderer {
 public:
  explicit Renderer(const Job& job);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /// How the one-ray modes hand a row's nodes to the texture (render's last argument).
  enum class Batching {
    /// Point and Gauss pixels, and octave pixels whose composite rule is one panel an axis, are
    /// gathered over a render task's rows, and their nodes go to each texture in one call a rule
    /// (FixedRule); an octave variant's plans are made a packet at a time
    /// (Texture::octave_plans): the default, and the fast way.
    rows,
    /// Every pixel's nodes in a call of their own, as filter() integrates any other pixel, and
    /// each octave pixel planned alone (Texture::octave_plan): the same bits, slower; for the
    /// tests and benchmarks that prove the two the same.
    pixels,
  };
  /// Renders `rect` of `variant` with TBB on the calling arena's threads.
  TileBuffer render(const VariantParams& variant, const Rect& rect,
                    Batching batching = Batching::rows) const;
  const Job& job() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace solidfarm
