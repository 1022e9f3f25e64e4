// The job file (TOML): what a user submits. Parsed and validated in one place into plain values;
// every key is documented in docs/jobs.md. A bad file is a JobError naming file:line:col.
//
// CONTRACT: the structs below are read by the renderer, the master and the worker.
#pragma once

#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "core/color.h"
#include "core/quadrature/quadrature.h"
#include "core/texture/texture.h"
#include "core/vec.h"
#include "core/quadrature/weight.h"

namespace solidfarm {

struct CameraParams {
  Vec3 eye{4.0, 3.0, 5.0};
  Vec3 look_at{0.0, 0.0, 0.0};
  Vec3 up{0.0, 1.0, 0.0};
  double view_x = 0.8;    ///< width of the window on the image plane
  double view_y = 0.6;    ///< its height
  double distance = 1.0;  ///< d, eye to image plane
  /// The same view: every field equal (the report's comparisons, the dispatcher's views).
  friend bool operator==(const CameraParams&, const CameraParams&) = default;
};

struct LightParams {
  Vec3 direction{-1.0, -2.0, -1.5};  ///< the direction the light travels
  double ambient = 0.25;
  Rgb background{0.0, 0.0, 0.0};  ///< colour of a ray that hits nothing
};

enum class Shape { plane, sphere, box };

struct ObjectParams {
  Shape shape = Shape::sphere;
  Vec3 center{};               ///< plane: a point on it
  Vec3 size{2.0, 2.0, 2.0};    ///< box: full edge lengths
  double radius = 1.0;         ///< sphere
  Vec3 normal{0.0, 1.0, 0.0};  ///< plane
  Vec3 rotation{};             ///< degrees about x, then y, then z (box and sphere)
  int texture = 0;             ///< index into Job::textures
  int line = 0;                ///< where the object's table starts in the job file
};

struct NamedTexture {
  std::string name;
  TextureParams params;
};

/// octave: the constant-cost octave filter (issue 14, docs/octave.md), not in the paper: Gauss of
/// `order` over the kernel for the octaves longer than the footprint, their statistics for the rest.
enum class Mode { point, clamp, gauss, adaptive, supersample, octave };
/// surface: K_surf (paper 2.1); ray: K_ray (2.2); pixel: the pixel filter's own footprint on the
/// tangent plane (issue 14, docs/kernels.md), not in the paper.
enum class KernelKind { surface, ray, pixel };

struct VariantParams {
  std::string name;
  Mode mode = Mode::point;
  KernelKind kernel = KernelKind::surface;
  Weight weight = Weight::box;
  double depth = 0.01;      ///< K_surf: half-height w_o; K_ray: penetration depth
  double spread = 1.0;      ///< scales u_o and v_o
  GaussParams gauss;        ///< order (key `order`), split_kink (key `split_kink`)
  AdaptiveParams adaptive;  ///< tolerance, max_depth, budget, rule (`genz-malik` or `paper`)
  int samples = 4;          ///< supersample: samples x samples a pixel
  /// The one-ray modes: a pixel whose square leaves the surface its centre hit (a face edge, an
  /// outline, the horizon) is supersampled edges x edges instead (0: never; docs/kernels.md,
  /// "Edges"). Not in the paper.
  int edges = 0;
  ClampParams
      clamp;  ///< fade (key `fade`), compensation (key `compensation`); width from the pixel
  std::optional<CameraParams> camera;  ///< `[variant.camera]`: this variant's own view (figure 6)
  int line = 0;                        ///< where the variant's table starts in the job file
};

/// Figure 6 (`[kernel_view]`): the K_surf boxes of a small image of the job's camera, added to the
/// scene as geometry so that the variants draw them.
struct KernelView {
  bool enabled = false;         ///< true when the table is present
  int width = 30, height = 30;  ///< the image whose pixels' boxes are drawn
  double depth = 0.01;          ///< the boxes' w_o
  double spread = 1.0;
  int object = 0;       ///< index of the object whose boxes are drawn (key: `object`, 0-based)
  double shrink = 0.9;  ///< each box drawn at this fraction of its size, so neighbours part
};

struct Job {
  std::string name = "job";
  int width = 320, height = 240;
  int tile = 32;
  CameraParams camera;
  LightParams light;
  std::vector<NamedTexture> textures;      ///< in file order; ObjectParams::texture indexes it
  std::vector<ObjectParams> objects;       ///< at least one, in file order
  std::vector<VariantParams> variants;     ///< at least one, names unique
  std::optional<VariantParams> reference;  ///< `[reference]`; its name defaults to "reference"
  KernelView kernel_view;
  std::string source;  ///< the file's text, as sent to workers and hashed
  std::string path;    ///< where it was read from, for messages
};

/// A job file that cannot be used: the message is "file:line:col: what", or "file: what" when
/// there is no position (line 0: the file could not be read).
class JobError : public std::runtime_error {
 public:
  JobError(const std::string& path, int line, int column, const std::string& message);
  int line() const { return line_; }
  int column() const { return column_; }

 private:
  int line_, column_;
};

/// The largest job file: what the farm sends a worker (core/protocol's kMaxJobSourceBytes).
inline constexpr std::size_t kMaxJobFileBytes = std::size_t{4} << 20;
/// Tiles a frame, and tiles a run (frames x tiles a frame): the master keeps a task, attempts, a
/// result and a checkpoint file for each (docs/jobs.md, "Where the limits come from").
inline constexpr long kMaxTilesPerFrame = long{1} << 16;
inline constexpr long kMaxTilesPerRun = long{1} << 18;
/// Names of files in a run's folder: the job's and the variants'.
inline constexpr std::size_t kMaxFileNameLength = 64;

/// Parses and validates a job from its text; `path` is only used in messages.
Job parse_job(std::string_view text, std::string_view path);
/// Reads and parses a job file; a file that cannot be read is a JobError too (line 0).
Job load_job(const std::string& path);

/// The tiles of a frame: ceil(width / tile) x ceil(height / tile).
long tiles_per_frame(const Job& job);

/// Whether the renderer can normalise `v`: normalize(v) is a finite unit vector in double and in
/// float. False for a zero vector and for one whose square under- or overflows (1e-320, 1e308).
bool has_direction(const Vec3& v);

/// Why `name` cannot name a file or folder in a run's folder, or empty when it can: 1 to 64
/// letters, digits, '.', '_' or '-', not starting with '.'. The job parser and the report (which
/// reads report.json files from other machines) check names with it. The text follows the key in
/// a message: "name <problem>".
std::string file_name_problem(std::string_view name);
/// The same for a frame's name (a variant's or the reference's): it names DIR/<name>.exr, .png and
/// maps/<name>.*, so it must not be one of the run's own files either (contact_sheet,
/// evaluation_maps, error_maps, chart_*, comparison_*: docs/jobs.md).
std::string variant_name_problem(std::string_view name);

// The names the job file uses, and back. parse_* return false for an unknown name.
bool parse_texture_kind(std::string_view name, TextureKind& kind);
bool parse_compensation(std::string_view name, Compensation& compensation);
bool parse_weight(std::string_view name, Weight& weight);
bool parse_mode(std::string_view name, Mode& mode);
bool parse_adaptive_rule(std::string_view name, AdaptiveRule& rule);
bool parse_kernel(std::string_view name, KernelKind& kernel);
bool parse_shape(std::string_view name, Shape& shape);
std::string_view to_string(TextureKind kind);
std::string_view to_string(Compensation compensation);
std::string_view to_string(Weight weight);
std::string_view to_string(Mode mode);
std::string_view to_string(AdaptiveRule rule);
std::string_view to_string(GaussCubature rule);
std::string_view to_string(KernelKind kernel);
std::string_view to_string(Shape shape);

}  // namespace solidfarm
