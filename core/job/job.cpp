// The job file: TOML read with toml++, checked key by key against docs/jobs.md. Every error points
// at the offending key or value (file:line:col), names the table it sits in, and says what is
// allowed.
#include "core/job/job.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <initializer_list>
#include <limits>
#include <utility>

#include <toml++/toml.h>

namespace solidfarm {

namespace {

std::string format_position(const std::string& path, int line, int column,
                            const std::string& message) {
  if (line <= 0) return path + ": " + message;
  return path + ":" + std::to_string(line) + ":" + std::to_string(column) + ": " + message;
}

}  // namespace

JobError::JobError(const std::string& path, int line, int column, const std::string& message)
    : std::runtime_error(format_position(path, line, column, message)),
      line_(line),
      column_(column) {}

// ---------------------------------------------------------------------------------------------
// The name tables. One array per enum so that parsing, printing and the "one of ..." lists of the
// messages cannot disagree.

namespace {

template <class E>
struct Name {
  E value;
  std::string_view name;
};

constexpr std::array<Name<TextureKind>, 5> kTextureKinds{{{TextureKind::noise, "noise"},
                                                          {TextureKind::turbulence, "turbulence"},
                                                          {TextureKind::marble, "marble"},
                                                          {TextureKind::shells, "shells"},
                                                          {TextureKind::bands, "bands"}}};
constexpr std::array<Name<Compensation>, 3> kCompensations{
    {{Compensation::none, "none"}, {Compensation::mean, "mean"}, {Compensation::scale, "scale"}}};
constexpr std::array<Name<Weight>, 3> kWeights{
    {{Weight::box, "box"}, {Weight::bartlett, "bartlett"}, {Weight::gaussian, "gaussian"}}};
constexpr std::array<Name<Mode>, 6> kModes{{{Mode::point, "point"},
                                            {Mode::clamp, "clamp"},
                                            {Mode::gauss, "gauss"},
                                            {Mode::adaptive, "adaptive"},
                                            {Mode::supersample, "supersample"},
                                            {Mode::octave, "octave"}}};
constexpr std::array<Name<AdaptiveRule>, 2> kAdaptiveRules{
    {{AdaptiveRule::genz_malik, "genz-malik"}, {AdaptiveRule::paper, "paper"}}};
constexpr std::array<Name<GaussCubature>, 2> kGaussRules{
    {{GaussCubature::product, "product"}, {GaussCubature::radon, "radon"}}};
constexpr std::array<Name<KernelKind>, 3> kKernels{
    {{KernelKind::surface, "surface"}, {KernelKind::ray, "ray"}, {KernelKind::pixel, "pixel"}}};
constexpr std::array<Name<Shape>, 3> kShapes{
    {{Shape::plane, "plane"}, {Shape::sphere, "sphere"}, {Shape::box, "box"}}};

template <class E, std::size_t N>
bool lookup(const std::array<Name<E>, N>& table, std::string_view name, E& value) {
  for (const auto& entry : table) {
    if (entry.name == name) {
      value = entry.value;
      return true;
    }
  }
  return false;
}

template <class E, std::size_t N>
std::string_view name_of(const std::array<Name<E>, N>& table, E value) {
  for (const auto& entry : table) {
    if (entry.value == value) return entry.name;
  }
  return "?";
}

template <class E, std::size_t N>
std::string list_names(const std::array<Name<E>, N>& table) {
  std::string list;
  for (const auto& entry : table) {
    if (!list.empty()) list += " | ";
    list += entry.name;
  }
  return list;
}

}  // namespace

bool parse_texture_kind(std::string_view name, TextureKind& kind) {
  return lookup(kTextureKinds, name, kind);
}
bool parse_compensation(std::string_view name, Compensation& compensation) {
  return lookup(kCompensations, name, compensation);
}
bool parse_weight(std::string_view name, Weight& weight) {
  return lookup(kWeights, name, weight);
}
bool parse_mode(std::string_view name, Mode& mode) {
  return lookup(kModes, name, mode);
}
bool parse_adaptive_rule(std::string_view name, AdaptiveRule& rule) {
  return lookup(kAdaptiveRules, name, rule);
}
bool parse_kernel(std::string_view name, KernelKind& kernel) {
  return lookup(kKernels, name, kernel);
}
bool parse_shape(std::string_view name, Shape& shape) {
  return lookup(kShapes, name, shape);
}

std::string_view to_string(TextureKind kind) {
  return name_of(kTextureKinds, kind);
}
std::string_view to_string(Compensation compensation) {
  return name_of(kCompensations, compensation);
}
std::string_view to_string(Weight weight) {
  return name_of(kWeights, weight);
}
std::string_view to_string(Mode mode) {
  return name_of(kModes, mode);
}
std::string_view to_string(AdaptiveRule rule) {
  return name_of(kAdaptiveRules, rule);
}
std::string_view to_string(GaussCubature rule) {
  return name_of(kGaussRules, rule);
}
std::string_view to_string(KernelKind kernel) {
  return name_of(kKernels, kernel);
}
std::string_view to_string(Shape shape) {
  return name_of(kShapes, shape);
}

// ---------------------------------------------------------------------------------------------
// Names of files in a run's folder.

std::string file_name_problem(std::string_view name) {
  const bool portable = !name.empty() && name.size() <= kMaxFileNameLength && name.front() != '.' &&
                        std::all_of(name.begin(), name.end(), [](char c) {
                          return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                                 (c >= '0' && c <= '9') || c == '.' || c == '_' || c == '-';
                        });
  if (portable) return {};
  std::string shown;  // at most the first 80 bytes, for a name from an untrusted report
  for (char c : name.substr(0, 80)) shown += (c >= ' ' && c <= '~') ? c : '?';
  return "must be 1 to " + std::to_string(kMaxFileNameLength) +
         " letters, digits, '.', '_' or '-', not starting with '.' (it names a folder or file), "
         "got \"" +
         shown + (name.size() > 80 ? "...\"" : "\"");
}

std::string variant_name_problem(std::string_view name) {
  std::string problem = file_name_problem(name);
  if (!problem.empty()) return problem;
  // The run's own files in DIR (master/images.cpp, master/report.cpp, master/charts.py, whose
  // charts and map grids come in pages NAME_2, NAME_3, ...): a variant named like one of them
  // would have its PNG overwritten, or overwrite it.
  constexpr std::array<std::string_view, 5> kReservedPrefixes{
      "contact_sheet", "chart_", "comparison_", "evaluation_maps", "error_maps"};
  const bool reserved =
      std::any_of(kReservedPrefixes.begin(), kReservedPrefixes.end(),
                  [&](std::string_view prefix) { return name.starts_with(prefix); });
  if (!reserved) return {};
  return "\"" + std::string(name) +
         "\" is reserved: the run writes its own files under it (every name starting "
         "contact_sheet, chart_, comparison_, evaluation_maps or error_maps is reserved)";
}

// ---------------------------------------------------------------------------------------------
// Reading typed, checked values out of toml++ tables.

namespace {

// The limits of docs/jobs.md.
constexpr int kMaxResolution = 8192;
constexpr long kMaxPixels = 16L * 1024 * 1024;
constexpr int kMaxTile = 1024;
constexpr int kMaxOctaves = 24;
constexpr int kMaxGaussOrder = 8;
constexpr int kMaxAdaptiveDepth = 30;
// Section 4: the adaptive rule's first pass alone costs 5 x 5 x 3 evaluations.
constexpr long kMinBudget = 75;
constexpr int kMaxSamples = 64;
constexpr int kMaxKernelViewResolution = 256;
// Below this sine of the angle between `up` and the view direction the camera frame is undefined.
constexpr double kParallelSine = 1e-6;

// What the renderer can hold (docs/jobs.md, "Where the limits come from"). Embree is handed every
// coordinate, direction and radius as a float and squares them in its tests: with every point
// within 1e9 of the origin and every length in [1e-9, 1e9], the lengths and their squares (1e-18
// to 1e18) are normal floats, with 1e20 of headroom below FLT_MAX.
constexpr double kMaxCoordinate = 1e9;
constexpr double kMinLength = 1e-9;
// Neighbouring pixels' rays differ by about the pixel angle; below float's resolution of a unit
// direction (2^-24, 6e-8) they are the same ray, and the frame is one colour.
constexpr double kMinPixelAngle = 1e-6;
// A double sum of an integral normalised to [0, 1] cannot resolve its own error below about 1e-15:
// with a smaller tolerance every pixel runs to its budget or depth limit.
constexpr double kMinTolerance = 1e-12;
// 2^20 evaluations a pixel, 50 times the default: the most one adaptive pixel may cost, so that a
// tile of a frame has a bound a farm can plan for (1 Mi x docs/quadrature.md's 107 ns = 0.11 s).
constexpr std::int64_t kMaxBudget = std::int64_t{1} << 20;

std::string show(double value) {
  std::array<char, 64> buffer{};
  auto [end, error] = std::to_chars(buffer.data(), buffer.data() + buffer.size(), value);
  if (error != std::errc{}) return "?";
  return std::string(buffer.data(), end);
}

std::string quoted(std::string_view text) {
  std::string out = "\"";
  for (char c : text) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

// What a node is, as a message says it: "a string \"320\"", "a float 32.5", "a table".
std::string describe(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::string:
      return "a string " + quoted(*node.value<std::string>());
    case toml::node_type::integer:
      return "an integer " + std::to_string(*node.value<std::int64_t>());
    case toml::node_type::floating_point: {
      // "4.0", not "4": the type is the point of the message.
      std::string text = show(*node.value<double>());
      bool looks_integral = text.find_first_of(".eEnN") == std::string::npos;
      return "a float " + text + (looks_integral ? ".0" : "");
    }
    case toml::node_type::boolean:
      return std::string("a boolean ") + (*node.value<bool>() ? "true" : "false");
    case toml::node_type::array:
      return "an array";
    case toml::node_type::table:
      return "a table";
    case toml::node_type::date:
      return "a date";
    case toml::node_type::time:
      return "a time";
    case toml::node_type::date_time:
      return "a date-time";
    case toml::node_type::none:
      break;
  }
  return "nothing";
}

bool before(const toml::source_position& a, const toml::source_position& b) {
  return a.line != b.line ? a.line < b.line : a.column < b.column;
}

std::string join(std::initializer_list<std::string_view> words) {
  std::string list;
  for (auto word : words) {
    if (!list.empty()) list += ", ";
    list += word;
  }
  return list;
}

class Reader {
 public:
  explicit Reader(std::string_view path) : path_(path) {}

  [[noreturn]] void fail(const toml::source_region& where, const std::string& message) const {
    throw JobError(path_, static_cast<int>(where.begin.line), static_cast<int>(where.begin.column),
                   message);
  }

 private:
  std::string path_;
};

/// One table of the job file, named as messages name it ("[camera]", "[[object]] 1"), whose keys
/// have been checked against the ones it allows.
class Section {
 public:
  Section(const Reader& reader, const toml::table& table, std::string name,
          std::initializer_list<std::string_view> allowed)
      : reader_(&reader), table_(&table), name_(std::move(name)) {
    reject_keys_outside(allowed, "unknown key ", "; allowed: ");
  }

  const Reader& reader() const { return *reader_; }
  const toml::table& table() const { return *table_; }
  const std::string& name() const { return name_; }
  const toml::node* find(std::string_view key) const { return table_->get(key); }
  const toml::source_region& where(std::string_view key) const {
    const toml::node* node = find(key);
    return node ? node->source() : table_->source();
  }

  [[noreturn]] void fail(const toml::node& at, std::string_view key,
                         const std::string& what) const {
    reader_->fail(at.source(), name_ + " " + std::string(key) + " " + what);
  }
  [[noreturn]] void fail_table(const std::string& what) const {
    reader_->fail(table_->source(), name_ + " " + what);
  }

  /// The first key in file order that is not among `allowed` is an error at that key, worded
  /// "<lead>"key"<tail><allowed keys>".
  void reject_keys_outside(std::initializer_list<std::string_view> allowed, std::string_view lead,
                           std::string_view tail) const {
    const toml::key* first = nullptr;
    for (auto&& [key, node] : *table_) {
      if (std::find(allowed.begin(), allowed.end(), key.str()) != allowed.end()) continue;
      if (!first || before(key.source().begin, first->source().begin)) first = &key;
    }
    if (!first) return;
    reader_->fail(first->source(), name_ + " " + std::string(lead) + quoted(first->str()) +
                                       std::string(tail) + join(allowed));
  }

 private:
  const Reader* reader_;
  const toml::table* table_;
  std::string name_;
};

/// An interval of the real line with open or closed ends, as the messages state it.
struct Bound {
  double low = -std::numeric_limits<double>::infinity();
  double high = std::numeric_limits<double>::infinity();
  bool low_open = true;
  bool high_open = true;

  bool contains(double value) const {
    if (!std::isfinite(value)) return false;
    bool above = low_open ? value > low : value >= low;
    bool below = high_open ? value < high : value <= high;
    return above && below;
  }
  std::string describe() const {
    bool has_low = std::isfinite(low), has_high = std::isfinite(high);
    if (!has_low && !has_high) return "must be finite";
    if (!has_high) return std::string("must be ") + (low_open ? "> " : ">= ") + show(low);
    if (!has_low) return std::string("must be ") + (high_open ? "< " : "<= ") + show(high);
    return std::string("must be in ") + (low_open ? "(" : "[") + show(low) + ", " + show(high) +
           (high_open ? ")" : "]");
  }
};

constexpr Bound kFinite{};
constexpr Bound kPositive{0.0, std::numeric_limits<double>::infinity(), true, true};
constexpr Bound kNonNegative{0.0, std::numeric_limits<double>::infinity(), false, true};
constexpr Bound kUnitClosed{0.0, 1.0, false, false};
constexpr Bound kUnitOpenLow{0.0, 1.0, true, false};

/// How large a number may be, beyond its Bound: what the renderer's float geometry can hold.
enum class Scale {
  any,         ///< no limit beyond the Bound
  coordinate,  ///< |x| <= kMaxCoordinate: a point, an offset, an angle, an amplitude
  length,      ///< kMinLength <= x <= kMaxCoordinate: a size, a radius, a window, a scale
  extent,      ///< x <= kMaxCoordinate, 0 allowed: a depth, a colour
};

void check_scale(const Section& section, const toml::node& node, std::string_view label,
                 double value, Scale scale) {
  const std::string why =
      ": the renderer holds geometry as floats, and their squares must stay "
      "finite (docs/jobs.md)";
  switch (scale) {
    case Scale::any:
      return;
    case Scale::coordinate:
      if (std::abs(value) > kMaxCoordinate)
        section.fail(
            node, label,
            "must be at most " + show(kMaxCoordinate) + " in magnitude, got " + show(value) + why);
      return;
    case Scale::length:
      if (value < kMinLength)
        section.fail(node, label,
                     "must be at least " + show(kMinLength) + ", got " + show(value) + why);
      [[fallthrough]];
    case Scale::extent:
      if (value > kMaxCoordinate)
        section.fail(node, label,
                     "must be at most " + show(kMaxCoordinate) + ", got " + show(value) + why);
      return;
  }
}

/// A number where a number is wanted: an integer is fine where a float is wanted.
double to_number(const Section& section, const toml::node& node, std::string_view label) {
  if (auto value = node.value_exact<double>()) return *value;
  if (auto value = node.value_exact<std::int64_t>()) return static_cast<double>(*value);
  section.fail(node, label, "must be a number, got " + describe(node));
}

bool read(const Section& section, std::string_view key, double& out, Bound bound,
          Scale scale = Scale::any) {
  const toml::node* node = section.find(key);
  if (!node) return false;
  double value = to_number(section, *node, key);
  if (!bound.contains(value)) section.fail(*node, key, bound.describe() + ", got " + show(value));
  check_scale(section, *node, key, value, scale);
  out = value;
  return true;
}

template <class Int>
bool read(const Section& section, std::string_view key, Int& out, std::int64_t low,
          std::int64_t high) {
  const toml::node* node = section.find(key);
  if (!node) return false;
  auto value = node->value_exact<std::int64_t>();
  std::string range = high == std::numeric_limits<std::int64_t>::max()
                          ? "an integer >= " + std::to_string(low)
                          : "an integer in " + std::to_string(low) + ".." + std::to_string(high);
  if (!value) section.fail(*node, key, "must be " + range + ", got " + describe(*node));
  if (*value < low || *value > high) {
    section.fail(*node, key, "must be " + range + ", got " + std::to_string(*value));
  }
  out = static_cast<Int>(*value);
  return true;
}

bool read(const Section& section, std::string_view key, bool& out) {
  const toml::node* node = section.find(key);
  if (!node) return false;
  auto value = node->value_exact<bool>();
  if (!value) section.fail(*node, key, "must be true or false, got " + describe(*node));
  out = *value;
  return true;
}

bool read(const Section& section, std::string_view key, std::string& out) {
  const toml::node* node = section.find(key);
  if (!node) return false;
  auto value = node->value_exact<std::string>();
  if (!value) section.fail(*node, key, "must be a string, got " + describe(*node));
  out = *value;
  return true;
}

template <class E, std::size_t N>
bool read(const Section& section, std::string_view key, E& out,
          const std::array<Name<E>, N>& names) {
  std::string text;
  if (!read(section, key, text)) return false;
  if (!lookup(names, text, out)) {
    section.fail(*section.find(key), key,
                 "must be one of " + list_names(names) + ", got " + quoted(text));
  }
  return true;
}

/// The numbers of an array of exactly `count` finite numbers, each checked against `bound`.
template <std::size_t count>
bool read_numbers(const Section& section, std::string_view key, std::array<double, count>& out,
                  Bound bound, Scale scale) {
  const toml::node* node = section.find(key);
  if (!node) return false;
  const toml::array* array = node->as_array();
  std::string shape = "an array of " + std::to_string(count) + " numbers";
  if (!array) section.fail(*node, key, "must be " + shape + ", got " + describe(*node));
  if (array->size() != count) {
    section.fail(*node, key,
                 "must be " + shape + ", got " + std::to_string(array->size()) + " elements");
  }
  for (std::size_t i = 0; i < count; ++i) {
    const toml::node& element = (*array)[i];
    std::string label = std::string(key) + "[" + std::to_string(i) + "]";
    double value = to_number(section, element, label);
    if (!bound.contains(value)) {
      section.fail(element, label, bound.describe() + ", got " + show(value));
    }
    check_scale(section, element, label, value, scale);
    out[i] = value;
  }
  return true;
}

/// What a vector of the job is: a point (eye, centre, offset, or the angles of a rotation), the
/// positive edge lengths of a box, or a direction (up, a normal, the light's), whose length does
/// not matter but which must survive normalisation.
enum class VecRule { any, non_zero, positive };

std::string show(const Vec3& v) {
  std::string text = "[";
  text += show(v.x);
  text += ", ";
  text += show(v.y);
  text += ", ";
  text += show(v.z);
  text += "]";
  return text;
}

}  // namespace

bool has_direction(const Vec3& v) {
  const Vec3 u = normalize(v);
  if (!is_finite(u) || std::abs(length(u) - 1.0) > 1e-9) return false;
  // What Embree is handed: the float of each component.
  const double x = static_cast<float>(u.x), y = static_cast<float>(u.y),
               z = static_cast<float>(u.z);
  return std::abs(std::sqrt(x * x + y * y + z * z) - 1.0) < 1e-6;
}

namespace {

bool read(const Section& section, std::string_view key, Vec3& out, VecRule rule) {
  std::array<double, 3> numbers{};
  const Bound bound = rule == VecRule::positive ? kPositive : kFinite;
  const Scale scale = rule == VecRule::positive ? Scale::length
                      : rule == VecRule::any    ? Scale::coordinate
                                                : Scale::any;
  if (!read_numbers(section, key, numbers, bound, scale)) return false;
  Vec3 value{numbers[0], numbers[1], numbers[2]};
  if (rule == VecRule::non_zero && value == Vec3{}) {
    section.fail(*section.find(key), key, "must not be the zero vector");
  }
  // 1e-320 or 1e308 is finite and not zero, but its square under- or overflows: normalised, it is
  // NaN or zero, and the renderer's rays or shading with it.
  if (rule == VecRule::non_zero && !has_direction(value)) {
    section.fail(*section.find(key), key,
                 "= " + show(value) +
                     " has no direction: normalised in double it is not a finite unit vector "
                     "(scale it towards 1)");
  }
  out = value;
  return true;
}

bool read(const Section& section, std::string_view key, Rgb& out) {
  std::array<double, 3> numbers{};
  if (!read_numbers(section, key, numbers, kNonNegative, Scale::extent)) return false;
  out = Rgb{numbers[0], numbers[1], numbers[2]};
  return true;
}

/// Names become folder and file names of the output: checked by the functions the report checks
/// an untrusted report.json's names with (file_name_problem, variant_name_problem).
bool read_file_name(const Section& section, std::string_view key, std::string& out,
                    bool names_a_frame) {
  std::string text;
  if (!read(section, key, text)) return false;
  const std::string problem = names_a_frame ? variant_name_problem(text) : file_name_problem(text);
  if (!problem.empty()) section.fail(*section.find(key), key, problem);
  out = text;
  return true;
}
/// A sub-table such as [variant.camera]: absent, or a table.
const toml::table* sub_table(const Section& section, std::string_view key) {
  const toml::node* node = section.find(key);
  if (!node) return nullptr;
  if (const toml::table* table = node->as_table()) return table;
  section.fail(*node, key, "must be a table, got " + describe(*node));
}

// ---------------------------------------------------------------------------------------------
// The tables of the job file.

void read_job_table(const Reader& reader, const toml::table* table, Job& job) {
  if (!table) return;
  Section section(reader, *table, "[job]", {"name", "width", "height", "tile"});
  read_file_name(section, "name", job.name, false);
  read(section, "width", job.width, 1, kMaxResolution);
  read(section, "height", job.height, 1, kMaxResolution);
  read(section, "tile", job.tile, 1, kMaxTile);
  long pixels = static_cast<long>(job.width) * job.height;
  if (pixels > kMaxPixels) {
    section.reader().fail(section.where(section.find("height") ? "height" : "width"),
                          "[job] width x height = " + std::to_string(job.width) + " x " +
                              std::to_string(job.height) + " = " + std::to_string(pixels) +
                              " pixels; at most " + std::to_string(kMaxPixels) + " are allowed");
  }
  const long tiles = tiles_per_frame(job);
  if (tiles > kMaxTilesPerFrame) {
    section.reader().fail(section.where("tile"),
                          "[job] tile " + std::to_string(job.tile) + " cuts the frame into " +
                              std::to_string(tiles) + " tiles; at most " +
                              std::to_string(kMaxTilesPerFrame) +
                              " a frame: the master keeps a record, a result and a checkpoint "
                              "file for each (docs/jobs.md); use a larger tile");
  }
}

/// A camera table; keys it does not give keep the values of `camera` (the defaults, or the job's
/// camera for a variant's own view).
CameraParams read_camera(const Section& section, CameraParams camera, int width, int height) {
  read(section, "eye", camera.eye, VecRule::any);
  read(section, "look_at", camera.look_at, VecRule::any);
  read(section, "up", camera.up, VecRule::non_zero);
  std::array<double, 2> view{camera.view_x, camera.view_y};
  if (read_numbers(section, "view", view, kPositive, Scale::length)) {
    camera.view_x = view[0];
    camera.view_y = view[1];
  }
  read(section, "distance", camera.distance, kPositive, Scale::length);

  // The frame needs a view direction and an up that is not along it; blame whichever key this
  // table gave, the table itself when it inherited both.
  auto blame = [&](std::initializer_list<std::string_view> keys) -> const toml::source_region& {
    for (auto key : keys) {
      if (section.find(key)) return section.where(key);
    }
    return section.table().source();
  };
  Vec3 direction = camera.look_at - camera.eye;
  if (direction == Vec3{}) {
    section.reader().fail(
        blame({"look_at", "eye"}),
        section.name() + " eye and look_at must differ, both are " + show(camera.eye));
  }
  if (!has_direction(direction)) {
    section.reader().fail(blame({"look_at", "eye"}),
                          section.name() + " look_at - eye = " + show(direction) +
                              " has no direction: normalised in double it is not a finite unit "
                              "vector");
  }
  if (length(cross(normalize(direction), normalize(camera.up))) < kParallelSine) {
    section.reader().fail(
        blame({"up", "look_at", "eye"}),
        section.name() + " up must not be parallel to the view direction look_at - eye");
  }
  // The frame as the renderer builds it (Camera's constructor, core/render/camera.cpp): an up that
  // is a direction and not along the view can still give a `right` whose square underflows.
  if (!has_direction(cross(normalize(direction), camera.up))) {
    section.reader().fail(blame({"up", "look_at", "eye"}),
                          section.name() + " up = " + show(camera.up) +
                              " and look_at - eye = " + show(direction) +
                              " give no camera frame: their cross product " + "has no direction");
  }
  const double theta =
      std::atan(std::max(camera.view_x / width, camera.view_y / height) / camera.distance);
  if (!(theta >= kMinPixelAngle)) {
    section.reader().fail(
        blame({"distance", "view"}),
        section.name() + " the pixel angle theta = atan(max(view_x / width, view_y / height) / " +
            "distance) = " + show(theta) + " rad is below " + show(kMinPixelAngle) +
            ": neighbouring pixels would cast the same float ray");
  }
  return camera;
}

const std::initializer_list<std::string_view> kCameraKeys = {"eye", "look_at", "up", "view",
                                                             "distance"};

LightParams read_light(const Reader& reader, const toml::table* table) {
  LightParams light;
  if (!table) return light;
  Section section(reader, *table, "[light]", {"direction", "ambient", "background"});
  read(section, "direction", light.direction, VecRule::non_zero);
  read(section, "ambient", light.ambient, kUnitClosed);
  read(section, "background", light.background);
  return light;
}

std::vector<NamedTexture> read_textures(const Reader& reader, const toml::node* node) {
  std::vector<NamedTexture> textures;
  if (!node) return textures;
  const toml::table* table = node->as_table();
  if (!table)
    reader.fail(node->source(),
                "texture must be a table of [texture.NAME] tables, got " + describe(*node));

  // In file order, so that indices follow the file rather than toml++'s key order.
  std::vector<std::pair<const toml::key*, const toml::node*>> entries;
  for (auto&& [key, value] : *table) entries.emplace_back(&key, &value);
  std::sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) {
    return before(a.first->source().begin, b.first->source().begin);
  });

  for (const auto& [key, value] : entries) {
    std::string name(key->str());
    const toml::table* texture_table = value->as_table();
    if (!texture_table) {
      reader.fail(value->source(), "texture." + name + " must be a table [texture." + name +
                                       "], got " + describe(*value));
    }
    Section section(
        reader, *texture_table, "[texture." + name + "]",
        {"kind", "scale", "offset", "octaves", "frequency", "amplitude", "high_frequency"});
    NamedTexture texture{name, {}};
    TextureParams& params = texture.params;
    read(section, "kind", params.kind, kTextureKinds);
    read(section, "scale", params.scale, kPositive, Scale::length);
    read(section, "offset", params.offset, VecRule::any);
    read(section, "octaves", params.octaves, 1, kMaxOctaves);
    read(section, "frequency", params.frequency, kPositive, Scale::length);
    read(section, "amplitude", params.amplitude, kFinite, Scale::coordinate);
    read(section, "high_frequency", params.high_frequency, kPositive, Scale::length);
    textures.push_back(std::move(texture));
  }
  return textures;
}

std::string texture_names(const std::vector<NamedTexture>& textures) {
  if (textures.empty()) return "none: the job has no [texture.NAME] table";
  std::string list;
  for (const auto& texture : textures) {
    if (!list.empty()) list += ", ";
    list += quoted(texture.name);
  }
  return list;
}

/// An array of tables ([[object]], [[variant]]): absent, or an array whose every element is a
/// table.
std::vector<const toml::table*> table_array(const Reader& reader, const toml::node* node,
                                            std::string_view key) {
  std::vector<const toml::table*> tables;
  if (!node) return tables;
  const toml::array* array = node->as_array();
  std::string wanted =
      std::string(key) + " must be an array of tables [[" + std::string(key) + "]]";
  if (!array) reader.fail(node->source(), wanted + ", got " + describe(*node));
  for (const toml::node& element : *array) {
    const toml::table* table = element.as_table();
    if (!table)
      reader.fail(element.source(), wanted + ", got an element that is " + describe(element));
    tables.push_back(table);
  }
  return tables;
}

ObjectParams read_object(const Reader& reader, const toml::table& table, std::size_t index,
                         const std::vector<NamedTexture>& textures) {
  Section section(reader, table, "[[object]] " + std::to_string(index),
                  {"shape", "center", "size", "radius", "normal", "rotation", "texture"});
  ObjectParams object;
  object.line = static_cast<int>(table.source().begin.line);
  read(section, "shape", object.shape, kShapes);

  // A key that belongs to another shape would be silently ignored: say so instead.
  switch (object.shape) {
    case Shape::plane:
      section.reject_keys_outside({"shape", "center", "normal", "texture"}, "",
                                  " does not apply to a plane, which takes: ");
      break;
    case Shape::sphere:
      section.reject_keys_outside({"shape", "center", "radius", "rotation", "texture"}, "",
                                  " does not apply to a sphere, which takes: ");
      break;
    case Shape::box:
      section.reject_keys_outside({"shape", "center", "size", "rotation", "texture"}, "",
                                  " does not apply to a box, which takes: ");
      break;
  }

  read(section, "center", object.center, VecRule::any);
  read(section, "size", object.size, VecRule::positive);
  read(section, "radius", object.radius, kPositive, Scale::length);
  read(section, "normal", object.normal, VecRule::non_zero);
  read(section, "rotation", object.rotation, VecRule::any);

  std::string texture;
  if (!read(section, "texture", texture)) {
    section.fail_table("needs a texture; the job's textures are " + texture_names(textures));
  }
  auto found = std::find_if(textures.begin(), textures.end(),
                            [&](const NamedTexture& t) { return t.name == texture; });
  if (found == textures.end()) {
    section.fail(
        *section.find("texture"), "texture",
        quoted(texture) + " does not exist; the job's textures are " + texture_names(textures));
  }
  object.texture = static_cast<int>(found - textures.begin());
  return object;
}

/// A [[variant]] or the [reference]; `job_camera` is what a [variant.camera] table starts from.
VariantParams read_variant(const Section& section, const CameraParams& job_camera,
                           const std::string& camera_name, int width, int height) {
  VariantParams variant;
  variant.line = static_cast<int>(section.table().source().begin.line);
  read_file_name(section, "name", variant.name, true);
  read(section, "mode", variant.mode, kModes);
  read(section, "kernel", variant.kernel, kKernels);
  read(section, "weight", variant.weight, kWeights);
  read(section, "depth", variant.depth, kNonNegative, Scale::extent);
  read(section, "spread", variant.spread, kPositive, Scale::length);
  read(section, "order", variant.gauss.order, 1, kMaxGaussOrder);
  read(section, "split_kink", variant.gauss.split_kink);
  if (read(section, "tolerance", variant.adaptive.tolerance, kUnitOpenLow) &&
      variant.adaptive.tolerance < kMinTolerance) {
    section.fail(*section.find("tolerance"), "tolerance",
                 "must be at least " + show(kMinTolerance) + ", got " +
                     show(variant.adaptive.tolerance) +
                     ": below it no double-precision sum resolves its own error, and every "
                     "pixel would run to its budget");
  }
  read(section, "max_depth", variant.adaptive.max_depth, 1, kMaxAdaptiveDepth);
  if (read(section, "budget", variant.adaptive.budget, kMinBudget,
           std::numeric_limits<std::int64_t>::max()) &&
      variant.adaptive.budget > kMaxBudget) {
    section.fail(*section.find("budget"), "budget",
                 "must be at most " + std::to_string(kMaxBudget) +
                     " evaluations a pixel (docs/jobs.md), got " +
                     std::to_string(variant.adaptive.budget));
  }
  // `rule` is Gauss's (product or radon) in Gauss mode, the adaptive rule's elsewhere.
  if (variant.mode == Mode::gauss) {
    if (read(section, "rule", variant.gauss.cubature, kGaussRules) &&
        variant.gauss.cubature == GaussCubature::radon &&
        (variant.kernel != KernelKind::pixel || variant.depth != 0.0 ||
         variant.weight != Weight::box || variant.gauss.split_kink))
      section.fail(*section.find("rule"), "rule",
                   "\"radon\" is a rule for the square: it needs kernel = \"pixel\", depth = 0 and "
                   "weight = \"box\" (and no split_kink), got kernel " +
                       quoted(std::string(to_string(variant.kernel))) + ", depth " +
                       show(variant.depth) + ", weight " +
                       quoted(std::string(to_string(variant.weight))));
  } else {
    read(section, "rule", variant.adaptive.rule, kAdaptiveRules);
  }
  read(section, "samples", variant.samples, 1, kMaxSamples);
  if (read(section, "edges", variant.edges, 0, kMaxSamples)) {
    if (variant.mode == Mode::supersample && variant.edges > 0)
      section.fail(*section.find("edges"), "edges",
                   "applies to the one-ray modes: a supersample already samples every pixel " +
                       std::to_string(variant.samples) + " x " + std::to_string(variant.samples));
    if (variant.edges == 1)
      section.fail(*section.find("edges"), "edges",
                   "must be 0 (off) or at least 2: one sample is the centre ray the pixel has");
  }
  read(section, "fade", variant.clamp.fade);
  read(section, "compensation", variant.clamp.compensation, kCompensations);
  if (const toml::table* camera = sub_table(section, "camera")) {
    Section camera_section(section.reader(), *camera, camera_name, kCameraKeys);
    variant.camera = read_camera(camera_section, job_camera, width, height);
  }
  return variant;
}

const std::initializer_list<std::string_view> kVariantKeys = {
    "name",      "mode",      "kernel", "weight",  "depth", "spread",       "order", "split_kink",
    "tolerance", "max_depth", "budget", "rule",    "samples", "edges", "fade", "compensation",
    "camera"};

KernelView read_kernel_view(const Reader& reader, const toml::table* table, std::size_t objects) {
  KernelView view;
  if (!table) return view;
  Section section(reader, *table, "[kernel_view]",
                  {"width", "height", "depth", "spread", "object", "shrink"});
  view.enabled = true;
  read(section, "width", view.width, 1, kMaxKernelViewResolution);
  read(section, "height", view.height, 1, kMaxKernelViewResolution);
  read(section, "depth", view.depth, kNonNegative, Scale::extent);
  read(section, "spread", view.spread, kPositive, Scale::length);
  read(section, "object", view.object, 0, std::numeric_limits<int>::max());
  read(section, "shrink", view.shrink, kUnitOpenLow);
  if (static_cast<std::size_t>(view.object) >= objects) {
    section.fail(*section.find("object"), "object",
                 std::to_string(view.object) + " does not exist: the job's objects are 0.." +
                     std::to_string(objects - 1) + " in file order");
  }
  return view;
}

/// The run's frames (variants and reference) times the tiles of a frame, against kMaxTilesPerRun:
/// `section` is the table of the frame that would go past it.
void require_tiles_for(const Section& section, std::size_t frames, long tiles) {
  const long total = static_cast<long>(frames) * tiles;
  if (total <= kMaxTilesPerRun) return;
  section.fail_table("is frame " + std::to_string(frames) + " of " + std::to_string(tiles) +
                     " tiles: " + std::to_string(total) +
                     " tiles in all, and a run may have at most " +
                     std::to_string(kMaxTilesPerRun) +
                     " (the master keeps a record, a result and a checkpoint file for each; "
                     "docs/jobs.md): use a larger [job] tile or fewer variants");
}

const toml::table* top_table(const Reader& reader, const toml::table& root, std::string_view key) {
  const toml::node* node = root.get(key);
  if (!node) return nullptr;
  if (const toml::table* table = node->as_table()) return table;
  reader.fail(node->source(), "[" + std::string(key) + "] must be a table, got " + describe(*node));
}

}  // namespace

Job parse_job(std::string_view text, std::string_view path) {
  Reader reader(path);
  toml::table root;
  try {
    root = toml::parse(text, path);
  } catch (const toml::parse_error& error) {
    reader.fail(error.source(), std::string(error.description()));
  }

  const toml::key* unknown = nullptr;
  constexpr std::array<std::string_view, 8> kTables{
      "job", "camera", "light", "texture", "object", "variant", "reference", "kernel_view"};
  for (auto&& [key, node] : root) {
    if (std::find(kTables.begin(), kTables.end(), key.str()) != kTables.end()) continue;
    if (!unknown || before(key.source().begin, unknown->source().begin)) unknown = &key;
  }
  if (unknown) {
    std::string name(unknown->str());
    std::string what = root.get(name)->is_table() ? "unknown table [" + name + "]"
                                                  : "unknown top-level key " + quoted(name);
    reader.fail(unknown->source(), what +
                                       "; allowed: [job], [camera], [light], [texture.NAME], "
                                       "[[object]], [[variant]], [reference], [kernel_view]");
  }

  Job job;
  job.source = std::string(text);
  job.path = std::string(path);
  read_job_table(reader, top_table(reader, root, "job"), job);

  if (const toml::table* camera = top_table(reader, root, "camera")) {
    job.camera = read_camera(Section(reader, *camera, "[camera]", kCameraKeys), CameraParams{},
                             job.width, job.height);
  }
  job.light = read_light(reader, top_table(reader, root, "light"));
  job.textures = read_textures(reader, root.get("texture"));

  auto objects = table_array(reader, root.get("object"), "object");
  if (objects.empty()) {
    reader.fail(root.source(), "the job has no [[object]]; it needs at least one");
  }
  for (std::size_t i = 0; i < objects.size(); ++i) {
    job.objects.push_back(read_object(reader, *objects[i], i, job.textures));
  }

  auto variants = table_array(reader, root.get("variant"), "variant");
  if (variants.empty()) {
    reader.fail(root.source(), "the job has no [[variant]]; it needs at least one");
  }
  for (std::size_t i = 0; i < variants.size(); ++i) {
    Section section(reader, *variants[i], "[[variant]] " + std::to_string(i), kVariantKeys);
    VariantParams variant =
        read_variant(section, job.camera, "[variant.camera]", job.width, job.height);
    if (variant.name.empty()) section.fail_table("needs a name (its image's file name)");
    for (const VariantParams& earlier : job.variants) {
      if (earlier.name == variant.name) {
        section.fail(*section.find("name"), "name",
                     quoted(variant.name) + " is already the name of the [[variant]] at line " +
                         std::to_string(earlier.line));
      }
    }
    require_tiles_for(section, job.variants.size() + 1, tiles_per_frame(job));
    job.variants.push_back(std::move(variant));
  }

  if (const toml::table* reference = top_table(reader, root, "reference")) {
    Section section(reader, *reference, "[reference]", kVariantKeys);
    VariantParams variant =
        read_variant(section, job.camera, "[reference.camera]", job.width, job.height);
    if (variant.name.empty()) variant.name = "reference";
    for (const VariantParams& other : job.variants) {
      if (other.name == variant.name) {
        reader.fail(section.where("name"), "[reference] name " + quoted(variant.name) +
                                               " is already the name of the [[variant]] at line " +
                                               std::to_string(other.line) +
                                               "; the reference needs its own");
      }
    }
    require_tiles_for(section, job.variants.size() + 1, tiles_per_frame(job));
    job.reference = std::move(variant);
  }

  job.kernel_view =
      read_kernel_view(reader, top_table(reader, root, "kernel_view"), job.objects.size());
  return job;
}

long tiles_per_frame(const Job& job) {
  const long across = (job.width + job.tile - 1) / job.tile;
  const long down = (job.height + job.tile - 1) / job.tile;
  return across * down;
}

Job load_job(const std::string& path) {
  auto cannot = [&](const std::string& why) { return JobError(path, 0, 0, why); };
  // O_NONBLOCK: opening a FIFO without a writer must not hang; only a regular file is read.
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK | O_NOCTTY);
  if (fd < 0) throw cannot("cannot read the job file: " + std::string(std::strerror(errno)));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat status {};
  if (::fstat(fd, &status) != 0)
    throw cannot("cannot read the job file: " + std::string(std::strerror(errno)));
  if (S_ISDIR(status.st_mode)) throw cannot("is a directory, not a job file");
  if (!S_ISREG(status.st_mode)) {
    const char* what = S_ISFIFO(status.st_mode)   ? "a FIFO"
                       : S_ISCHR(status.st_mode)  ? "a character device"
                       : S_ISBLK(status.st_mode)  ? "a block device"
                       : S_ISSOCK(status.st_mode) ? "a socket"
                                                  : "not a regular file";
    throw cannot(std::string("is ") + what + ", not a job file: a job is a regular TOML file");
  }
  // Read a chunk at a time until the end, or until past the limit: enough to tell a file that is
  // too large, whatever its size (a file may grow after fstat, and /proc's files say they are
  // empty). Not into a buffer of the limit's size: zeroing 4 MB for a job of a few kilobytes was
  // a thousand page faults, most of what loading a job cost on the project's VM.
  std::string text;
  char chunk[16384];
  while (text.size() <= kMaxJobFileBytes) {
    const ssize_t n = ::read(fd, chunk, sizeof chunk);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw cannot("cannot read the job file: " + std::string(std::strerror(errno)));
    if (n == 0) break;
    text.append(chunk, static_cast<std::size_t>(n));
  }
  if (text.size() > kMaxJobFileBytes)
    throw cannot("the job file is larger than " + std::to_string(kMaxJobFileBytes) +
                 " bytes, the most a job may be (the farm sends it to every worker)");
  return parse_job(text, path);
}

}  // namespace solidfarm
