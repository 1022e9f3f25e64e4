#include "master/report.h"

#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <fmt/core.h>
#include <spdlog/spdlog.h>

#include "core/job/job.h"
#include "core/render/image.h"
#include "core/quadrature/quadrature.h"
#include "core/stop_signal.h"
#include "core/texture/figure1.h"
#include "core/texture/texture.h"
#include "master/outputs.h"

extern char** environ;

namespace solidfarm {
namespace {

namespace fs = std::filesystem;
using Json = ReportJson;

// ---------------------------------------------------------------------------------------------
// Reading report.json, which `report DIR` may have been given from another machine: every member
// is read through these, which give null, "", 0 or false for a member that is missing or of
// another type. (nlohmann's const operator[] on a missing key is undefined behaviour, and value()
// throws on a member of another type.)

const Json& at(const Json& j, const char* key) {
  static const Json kNull;
  if (!j.is_object()) return kNull;
  const auto it = j.find(key);
  return it == j.end() ? kNull : *it;
}

const Json& element(const Json& j, std::size_t index) {
  static const Json kNull;
  return j.is_array() && index < j.size() ? j[index] : kNull;
}

std::string text(const Json& j, const char* key, const std::string& otherwise = "") {
  const Json& member = at(j, key);
  return member.is_string() ? member.get<std::string>() : otherwise;
}

/// An integer member, clamped to +-2^53 (a double's exact integers); 0 when it is not one.
long integer(const Json& j, const char* key) {
  constexpr long kLargest = 1L << 53;
  const Json& member = at(j, key);
  if (member.is_number_unsigned())
    return static_cast<long>(std::min<std::uint64_t>(member.get<std::uint64_t>(), kLargest));
  if (member.is_number_integer()) return std::clamp(member.get<long>(), -kLargest, kLargest);
  return 0;
}

bool flag(const Json& j, const char* key) {
  const Json& member = at(j, key);
  return member.is_boolean() && member.get<bool>();
}

// ---------------------------------------------------------------------------------------------
// Per-pixel figures

bool in_far_half(const TileBuffer& frame, std::size_t pixel) {
  const long row = static_cast<long>(pixel) / std::max(1, frame.rect.width());
  return row < frame.rect.height() / 2;
}

struct ErrorSum {
  double squares = 0.0, max_abs = 0.0;
  long pixels = 0;
  Accuracy accuracy() const {
    Accuracy a;
    a.pixels = pixels;
    a.max_abs = max_abs;
    a.rmse = pixels > 0 ? std::sqrt(squares / (3.0 * static_cast<double>(pixels))) : 0.0;
    a.psnr = a.rmse > 0 ? -20.0 * std::log10(a.rmse) : std::numeric_limits<double>::infinity();
    return a;
  }
};

void require_same_size(const TileBuffer& a, const TileBuffer& b) {
  if (a.rect.width() != b.rect.width() || a.rect.height() != b.rect.height())
    throw std::invalid_argument(fmt::format("frames of {}x{} and {}x{} cannot be compared",
                                            a.rect.width(), a.rect.height(), b.rect.width(),
                                            b.rect.height()));
}

// JSON has no infinity: identical frames have no finite PSNR, and null says so.
Json finite_or_null(double x) {
  return std::isfinite(x) ? Json(x) : Json(nullptr);
}

Json accuracy_json(const Accuracy& a) {
  return {{"rmse", a.rmse},
          {"max_abs", a.max_abs},
          {"psnr", finite_or_null(a.psnr)},
          {"pixels", a.pixels}};
}

Json rgb_json(const Rgb& c) {
  return Json::array({c.r, c.g, c.b});
}

// ---------------------------------------------------------------------------------------------
// Numbers from the frames: what `run` and `report` both compute from the pixels.

Json counts_json(const FrameCounts& c) {
  const double pixels = static_cast<double>(std::max(1L, c.pixels));
  return {{"evaluations",
           {{"total", c.total},
            {"mean", static_cast<double>(c.total) / pixels},
            {"max", c.max},
            {"textured_pixels", c.textured},
            {"mean_textured", c.textured > 0 ? static_cast<double>(c.textured_total) /
                                                   static_cast<double>(c.textured)
                                             : 0.0}}},
          {"flags",
           {{"unresolved", c.unresolved},
            {"bounded", c.bounded},
            {"coarse", c.coarse},
            {"edges", c.edges}}},
          {"mean", rgb_json(c.mean)},
          {"far_mean", rgb_json(c.far_mean)},
          {"far_textured_pixels", c.far_textured}};
}

// A sample count of a frame's entry (`samples`, `edges`), squared: a report read back may lie, so a
// count past any job's (64) is cut before it can overflow.
long squared_count(const Json& entry, const char* key) {
  const long n = std::clamp(integer(entry, key), 0L, 1L << 16);
  return n * n;
}

// Fills the members of a frame's entry that come from its pixels and its comparison frame.
// What a frame's entry says of its own full coverage: samples^2 for a supersampled frame.
long full_evals(const Json& entry) {
  return text(entry, "mode") == "supersample" ? squared_count(entry, "samples") : 0;
}

void set_pixel_figures(Json& entry, const TileBuffer& frame, const TileBuffer* compared,
                       long compared_full) {
  const Json counts =
      counts_json(frame_counts(frame, full_evals(entry), squared_count(entry, "edges")));
  for (auto it = counts.begin(); it != counts.end(); ++it) entry[it.key()] = it.value();
  if (compared) {
    const FrameAccuracy a = frame_accuracy(frame, *compared, compared_full);
    entry["accuracy"] = {{"whole", accuracy_json(a.whole)},
                         {"far", accuracy_json(a.far)},
                         {"interior", accuracy_json(a.interior)}};
  } else {
    entry["accuracy"] = nullptr;
  }
}

// ---------------------------------------------------------------------------------------------
// The live run: timings from the dispatcher's attempts.

Json parameters(const VariantParams& v) {
  return {{"mode", to_string(v.mode)},
          {"kernel", to_string(v.kernel)},
          {"weight", to_string(v.weight)},
          {"depth", v.depth},
          {"spread", v.spread},
          {"order", v.gauss.order},
          {"split_kink", v.gauss.split_kink},
          {"tolerance", v.adaptive.tolerance},
          {"max_depth", v.adaptive.max_depth},
          {"budget", v.adaptive.budget},
          {"rule",
           v.mode == Mode::gauss ? to_string(v.gauss.cubature) : to_string(v.adaptive.rule)},
          {"samples", v.samples},
          {"edges", v.edges},
          {"fade", v.clamp.fade},
          {"compensation", to_string(v.clamp.compensation)}};
}

Json attempt_json(const Attempt& a, std::size_t sequence, const Dispatcher& dispatcher) {
  const Rect& r = dispatcher.tasks()[a.task].rect;
  const char* state = state_name(a.state);
  Json j = {{"tile", a.id.tile},
            {"attempt", a.id.attempt},
            {"rect", {r.x0, r.y0, r.x1, r.y1}},
            {"worker", dispatcher.workers()[a.worker].label},
            {"state", state},
            {"lease", a.lease},
            {"sequence", sequence},
            {"dispatch", a.dispatch}};
  if (a.state == AttemptState::done) {
    const double start = dispatcher.render_start(a);
    j["start"] = start;
    j["end"] = start + a.render_seconds;
    j["receive"] = a.receive;
    j["queue_seconds"] = a.wait_seconds;
    j["render_seconds"] = a.render_seconds;
    j["network_seconds"] = a.network_seconds();
    j["evaluations"] = a.evaluations;
    j["bytes_received"] = a.bytes_received;
    j["master_seconds"] = a.master_seconds;
  }
  j["bytes_sent"] = a.bytes_sent;
  return j;
}

double median(std::vector<double> x) {
  if (x.empty()) return 0.0;
  std::sort(x.begin(), x.end());
  const std::size_t n = x.size();
  return n % 2 ? x[n / 2] : 0.5 * (x[n / 2 - 1] + x[n / 2]);
}

// A frame's timing: the split per attempt summed, per-tile spread, per-worker throughput. CPU
// time is what the workers' threads were given: a tile's render time times its worker's threads
// (the protocol carries wall durations only; with one thread a worker, the two agree).
Json timing_json(std::size_t index, const FarmRun& run, const Dispatcher& dispatcher) {
  struct PerWorker {
    long tiles = 0, pixels = 0;
    double render = 0.0;
  };
  std::map<std::size_t, PerWorker> per_worker;
  std::vector<double> tile_seconds;
  double queue = 0.0, network = 0.0, render = 0.0, cpu = 0.0;
  long attempts = 0, lost = 0;
  for (const Attempt& a : dispatcher.attempts()) {
    if (a.id.variant != index) continue;
    ++attempts;
    if (a.state == AttemptState::lost) ++lost;
    if (a.state != AttemptState::done) continue;
    tile_seconds.push_back(a.render_seconds);
    queue += a.wait_seconds;
    network += a.network_seconds();
    render += a.render_seconds;
    cpu += a.cpu_seconds;  // measured on the worker's render threads, not wall times threads
    PerWorker& w = per_worker[a.worker];
    ++w.tiles;
    w.pixels += dispatcher.tasks()[a.task].rect.area();
    w.render += a.render_seconds;
  }
  Json workers = Json::array();
  for (const auto& [worker, w] : per_worker)
    workers.push_back(
        {{"id", dispatcher.workers()[worker].label},
         {"tiles", w.tiles},
         {"pixels", w.pixels},
         {"render_seconds", w.render},
         {"pixels_per_second", w.render > 0 ? static_cast<double>(w.pixels) / w.render : 0.0}});
  const auto [least, most] = std::minmax_element(tile_seconds.begin(), tile_seconds.end());
  return {{"wall_seconds", run.last_receive[index] - run.first_dispatch[index]},
          {"cpu_seconds", cpu},
          {"render_seconds", render},
          {"queue_seconds", queue},
          {"network_seconds", network},
          {"tiles", tile_seconds.size()},
          {"attempts", attempts},
          {"lost_attempts", lost},
          {"tile_seconds",
           {{"min", tile_seconds.empty() ? 0.0 : *least},
            {"median", median(tile_seconds)},
            {"max", tile_seconds.empty() ? 0.0 : *most}}},
          {"workers", std::move(workers)}};
}

// From the first tile sent to the last result in: the farm's rendering, without start-up.
double dispatch_wall_seconds(const FarmRun& run) {
  if (run.first_dispatch.empty()) return 0.0;
  const double first = *std::min_element(run.first_dispatch.begin(), run.first_dispatch.end());
  const double last = *std::max_element(run.last_receive.begin(), run.last_receive.end());
  return last - first;
}

// Which frame a variant is measured against: the job's [reference] when it sees the same view;
// otherwise (a variant with its own camera) the supersampled variant of that view with the most
// samples, when there is one finer than the variant itself.
std::optional<std::size_t> comparison_frame(const Job& job,
                                            const std::vector<const VariantParams*>& frames,
                                            std::size_t index) {
  const VariantParams& v = *frames[index];
  const CameraParams view = v.camera.value_or(job.camera);
  const bool is_reference = job.reference && index == job.variants.size();
  if (is_reference) return std::nullopt;
  if (job.reference && job.reference->camera.value_or(job.camera) == view)
    return job.variants.size();
  std::optional<std::size_t> best;
  int best_samples = v.mode == Mode::supersample ? v.samples : 0;
  for (std::size_t i = 0; i < job.variants.size(); ++i) {
    const VariantParams& c = job.variants[i];
    if (i == index || c.mode != Mode::supersample || c.samples <= best_samples) continue;
    if (c.camera.value_or(job.camera) != view) continue;
    best = i;
    best_samples = c.samples;
  }
  return best;
}

// The far field's target is known where the shading is one constant: what the job's camera sees
// is planes (a directional light shades a plane alike everywhere) of one texture and one normal.
// Any other object must lie wholly on the far side of the first plane from the eye, where the
// plane (infinite and opaque) hides it. The target is the mean of what the pixels see: the
// texture over the plane itself (Texture::plane_mean: one slice of the noise lattice when the
// plane lies along a lattice axis, whose mean is not the 3-d mean), and for a frame that filters
// over K_surf, the slab the boxes cover, |w| <= depth weighted by F across it. K_ray's boxes run
// into the body along the ray, depth cos(phi) below the surface: in the far field, at grazing phi,
// the plane itself. A frame with its own camera is compared with its comparison frame instead.
// The texture's mean over an object's own surface, in its object space (docs/render.md): a plane's
// by Texture::plane_mean; a sphere's and a box's by Monte Carlo, 2^18 points uniform by area
// (std::mt19937_64, seed 1991), with the standard error from their spread.
MeanEstimate surface_mean(const ObjectParams& object, const Texture& texture) {
  if (object.shape == Shape::plane) return texture.plane_mean(object.normal);
  constexpr int kPoints = 1 << 18;
  std::mt19937_64 random(1991);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const Vec3 h = object.size * 0.5;
  const double faces[3] = {h.y * h.z, h.x * h.z, h.x * h.y};  // area of a face across x, y, z
  // The points a batch at a time, in the generator's order, and summed in that order: the same
  // estimate as one batch of all 2^18 (a point's colour does not depend on its batch), without
  // 12 MB of points and colours faulted in page by page (about 27 ms of a run's CPU on the
  // project's VM, docs/report.md "energy").
  constexpr int kBatch = 4096;
  static_assert(kPoints % kBatch == 0);
  std::vector<Vec3> points(kBatch);
  std::vector<Rgb> colours(kBatch);
  Rgb sum, sum_sq;
  for (int done = 0; done < kPoints; done += kBatch) {
    for (Vec3& p : points) {
      if (object.shape == Shape::sphere) {
        const double z = 2.0 * unit(random) - 1.0, phi = 2.0 * std::acos(-1.0) * unit(random);
        const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
        p = Vec3{r * std::cos(phi), r * std::sin(phi), z} * object.radius;
        continue;
      }
      const double pick = unit(random) * (faces[0] + faces[1] + faces[2]);
      const int axis = pick < faces[0] ? 0 : pick < faces[0] + faces[1] ? 1 : 2;
      const double a = 2.0 * unit(random) - 1.0, b = 2.0 * unit(random) - 1.0;
      const double side = unit(random) < 0.5 ? -1.0 : 1.0;
      p = axis == 0   ? Vec3{side * h.x, a * h.y, b * h.z}
          : axis == 1 ? Vec3{a * h.x, side * h.y, b * h.z}
                      : Vec3{a * h.x, b * h.y, side * h.z};
    }
    texture.eval(points, colours);
    for (const Rgb& c : colours) {
      sum += c;
      sum_sq += c * c;
    }
  }
  const double n = kPoints;
  const Rgb mean = sum * (1.0 / n), variance = sum_sq * (1.0 / n) - mean * mean;
  auto root = [n](double v) { return std::sqrt(std::max(v, 0.0) / (n - 1.0)); };
  return {mean, {root(variance.r), root(variance.g), root(variance.b)}};
}

Json energy_json(const Job& job) {
  Json energy = {{"true_mean", nullptr}, {"standard_error", nullptr}, {"source", "none"}};
  if (job.objects.empty() || job.textures.empty()) return energy;
  // Every object's own surface mean, unshaded: what its pixels see of the texture, wherever the
  // shading is not one constant and the table has to fall back on the reference frame.
  Json surfaces = Json::array();
  for (std::size_t i = 0; i < job.objects.size(); ++i) {
    const ObjectParams& o = job.objects[i];
    const MeanEstimate m = surface_mean(o, Texture(job.textures[std::size_t(o.texture)].params));
    surfaces.push_back({{"object", i},
                        {"shape", to_string(o.shape)},
                        {"mean", rgb_json(m.mean)},
                        {"standard_error", rgb_json(m.standard_error)}});
  }
  energy["surfaces"] = std::move(surfaces);
  const ObjectParams& first = job.objects.front();
  if (first.shape != Shape::plane) return energy;
  const Vec3 n = normalize(first.normal);
  const double eye_side = dot(job.camera.eye - first.center, n);
  for (const ObjectParams& o : job.objects) {
    if (o.shape == Shape::plane) {
      if (o.texture != first.texture || !(normalize(o.normal) == n)) return energy;
      continue;
    }
    const double reach = o.shape == Shape::sphere ? o.radius : 0.5 * length(o.size);
    const double side = dot(o.center - first.center, n);
    const bool hidden = eye_side > 0 ? side + reach < 0 : side - reach > 0;
    if (!hidden) return energy;
  }
  const Texture texture(job.textures[std::size_t(first.texture)].params);
  const Vec3 to_light = -normalize(job.light.direction);
  const double diffuse = std::max(0.0, dot(eye_side >= 0 ? n : -n, to_light));
  const double shading = job.light.ambient + (1.0 - job.light.ambient) * diffuse;
  const MeanEstimate plane = texture.plane_mean(n);
  energy["true_mean"] = rgb_json(plane.mean * shading);
  energy["standard_error"] = rgb_json(plane.standard_error * shading);
  energy["space_mean"] = rgb_json(texture.mean() * shading);
  energy["source"] = fmt::format(
      "the texture's mean over the plane (Texture::plane_mean) x the plane's shading {:.4f}",
      shading);
  // The slab a K_surf frame's boxes cover: its mean by the F-weighted split 8-point Gauss rule
  // across it (16 planes), each plane by Monte Carlo; the errors add (the planes share their
  // in-plane points, so they are not independent).
  std::map<std::pair<double, int>, MeanEstimate> slabs;
  auto slab = [&](double depth, Weight weight) {
    const auto key = std::make_pair(depth, int(weight));
    if (auto found = slabs.find(key); found != slabs.end()) return found->second;
    const detail::AxisRule& rule = detail::gauss_axis(weight, GaussParams{8, true});
    MeanEstimate m;
    for (int k = 0; k < rule.count; ++k) {
      const MeanEstimate at = texture.plane_mean(n, depth * rule.t[std::size_t(k)]);
      const double a = rule.a[std::size_t(k)] / rule.sum;
      m.mean += at.mean * a;
      m.standard_error += at.standard_error * a;
    }
    return slabs[key] = m;
  };
  std::vector<const VariantParams*> frames;
  for (const VariantParams& v : job.variants) frames.push_back(&v);
  if (job.reference) frames.push_back(&*job.reference);
  Json targets = Json::object();
  for (const VariantParams* v : frames) {
    // The octave mode integrates its long octaves over the same boxes Gauss does.
    const bool filters_a_slab =
        (v->mode == Mode::gauss || v->mode == Mode::adaptive || v->mode == Mode::octave) &&
        v->kernel == KernelKind::surface && v->depth > 0.0;
    const MeanEstimate m = filters_a_slab ? slab(v->depth, v->weight) : plane;
    targets[v->name] = {
        {"mean", rgb_json(m.mean * shading)},
        {"standard_error", rgb_json(m.standard_error * shading)},
        {"surface", filters_a_slab ? fmt::format("the slab w in [-{0}, {0}] ({1} weight)",
                                                 v->depth, to_string(v->weight))
                                   : std::string("the plane")}};
  }
  energy["frames"] = std::move(targets);
  return energy;
}

// ---------------------------------------------------------------------------------------------
// Files

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Every file of the report is written whole under a temporary name and renamed (image.h), so a
// full disk or a kill leaves the previous file or none, never a truncated one.
void write_text(const std::string& path, const std::string& text) {
  write_file_atomically(path, text);
}

void write_floats(const std::string& path, const std::vector<float>& values) {
  write_file_atomically(path, std::string_view(reinterpret_cast<const char*>(values.data()),
                                               values.size() * sizeof(float)));
}

void stop_if_requested(const std::string& dir) {
  if (stop_requested)
    throw std::runtime_error("stopped by a signal while writing the report in " + dir +
                             ": the files written so far are whole, the rest are missing");
}

// The script sits in the source tree, which the build tree runs it from, as the README's commands
// do. Its absolute path comes from CMake, not __FILE__: a compiler launcher (ccache's base_dir)
// may compile the file by a relative path.
std::string charts_script() {
  if (const char* s = std::getenv("SOLIDFARM_CHARTS")) return s;
  return SOLIDFARM_CHARTS_SCRIPT;
}

// Debian's interpreter, which has python3-matplotlib; a `python3` first on PATH may not.
std::string python() {
  if (const char* p = std::getenv("SOLIDFARM_PYTHON")) return p;
  return "/usr/bin/python3";
}

// Draws charts with charts.py: false (and a warning) when the script fails, since a chart never
// costs the report; a SIGTERM or SIGINT to the master ends the script and stops the run.
bool run_charts(const std::vector<std::string>& arguments) {
  std::vector<std::string> args = {python(), charts_script()};
  args.insert(args.end(), arguments.begin(), arguments.end());
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) throw std::runtime_error("cannot start " + args[0] + " for the charts");
  if (pid == 0) {
    // Only async-signal-safe calls between fork and exec (the master has threads). The script
    // dies with the master, however the master dies (SIGKILL included).
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(127);
    ::execve(argv[0], argv.data(), environ);
    ::_exit(127);
  }
  int status = 0;
  for (;;) {
    const pid_t done = ::waitpid(pid, &status, WNOHANG);
    if (done == pid) break;
    if (done < 0 && errno != EINTR) throw std::runtime_error("lost the chart process");
    if (stop_requested) {
      ::kill(pid, SIGTERM);
      while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
      }
      throw std::runtime_error("stopped by a signal while drawing the charts (" + args[1] + " " +
                               arguments.front() + " " + arguments.back() +
                               "): the report's tables are written, the charts are not");
    }
    // Polled rather than blocking, so that a signal just before a blocking wait is not missed.
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) return true;
  spdlog::warn(
      "the charts: {} {} {} {} failed (status {}); the report's tables are written, and "
      "the charts it names above are missing",
      args[0], args[1], arguments.front(), arguments.back(), status);
  return false;
}

// ---------------------------------------------------------------------------------------------
// Markdown and CSV

double number(const Json& j, double otherwise = std::numeric_limits<double>::quiet_NaN()) {
  return j.is_number() ? j.get<double>() : otherwise;
}

std::string fixed(double x, int digits) {
  if (!std::isfinite(x)) return "n/a";
  return fmt::format("{:.{}f}", x, digits);
}

std::string general(double x) {
  if (!std::isfinite(x)) return "n/a";
  return fmt::format("{:.4g}", x);
}

bool has(const Json& j, const char* key) {
  return j.is_object() && j.contains(key) && !j[key].is_null();
}

// The figures of a frame that tables show; missing members (an older report) read as n/a.
struct Row {
  std::string name, mode;
  bool reference = false;
  double wall = NAN, cpu = NAN, render = NAN, queue = NAN, network = NAN;
  double tile_min = NAN, tile_median = NAN, tile_max = NAN;
  long tiles = 0, attempts = 0, lost = 0;
  double evals_mean = NAN, evals_textured = NAN, evals_max = NAN;
  long unresolved = 0, bounded = 0, coarse = 0, edges = 0;
  double rmse = NAN, max_abs = NAN, psnr = NAN, far_rmse = NAN, far_max_abs = NAN, far_psnr = NAN;
  double interior_rmse = NAN;
  double far_mean = NAN;
  std::string compared_with;
};

Row row_of(const Json& v) {
  Row r;
  r.name = text(v, "name");
  r.mode = text(v, "mode");
  r.reference = flag(v, "reference");
  r.wall = number(at(v, "wall_seconds"));
  r.render = number(at(v, "render_seconds"));
  if (has(v, "timing")) {
    const Json& t = at(v, "timing");
    r.cpu = number(at(t, "cpu_seconds"));
    r.queue = number(at(t, "queue_seconds"));
    r.network = number(at(t, "network_seconds"));
    r.tiles = integer(t, "tiles");
    r.attempts = integer(t, "attempts");
    r.lost = integer(t, "lost_attempts");
    r.tile_min = number(at(at(t, "tile_seconds"), "min"));
    r.tile_median = number(at(at(t, "tile_seconds"), "median"));
    r.tile_max = number(at(at(t, "tile_seconds"), "max"));
  }
  r.evals_mean = number(at(at(v, "evaluations"), "mean"));
  r.evals_textured = number(at(at(v, "evaluations"), "mean_textured"));
  r.evals_max = number(at(at(v, "evaluations"), "max"));
  r.unresolved = integer(at(v, "flags"), "unresolved");
  r.bounded = integer(at(v, "flags"), "bounded");
  r.coarse = integer(at(v, "flags"), "coarse");
  r.edges = integer(at(v, "flags"), "edges");
  if (has(v, "accuracy")) {
    const Json& a = at(v, "accuracy");
    r.rmse = number(at(at(a, "whole"), "rmse"));
    r.max_abs = number(at(at(a, "whole"), "max_abs"));
    r.psnr = number(at(at(a, "whole"), "psnr"), std::numeric_limits<double>::infinity());
    r.far_rmse = number(at(at(a, "far"), "rmse"));
    r.far_max_abs = number(at(at(a, "far"), "max_abs"));
    r.far_psnr = number(at(at(a, "far"), "psnr"), std::numeric_limits<double>::infinity());
    if (has(a, "interior")) r.interior_rmse = number(at(at(a, "interior"), "rmse"));
  }
  if (has(v, "far_mean")) {
    const Json& m = at(v, "far_mean");
    r.far_mean = (number(element(m, 0)) + number(element(m, 1)) + number(element(m, 2))) / 3.0;
  }
  r.compared_with = text(v, "compared_with");
  return r;
}

std::string psnr_text(double psnr) {
  if (std::isinf(psnr)) return "identical";
  return fixed(psnr, 2);
}

// A filtered mode's parameters (parameters_text without its edges).
std::string parameters_of_filter(const Json& v, const std::string& mode) {
  if (mode == "point") return mode;
  if (mode == "clamp")
    return fmt::format("clamp, compensation {}{}", text(v, "compensation", "none"),
                       flag(v, "fade") ? ", fade" : "");
  std::string s = mode;
  s += fmt::format(", {} {}, depth {}, spread {}", text(v, "kernel"), text(v, "weight"),
                   general(number(at(v, "depth"))), general(number(at(v, "spread"))));
  if (mode == "gauss" && text(v, "rule", "product") == "radon")
    s += ", Radon's 7 points";
  else if (mode == "gauss")
    s += fmt::format(", order {}{}", integer(v, "order"), flag(v, "split_kink") ? " split" : "");
  if (mode == "adaptive")
    s += fmt::format(", tolerance {}, budget {}", general(number(at(v, "tolerance"))),
                     integer(v, "budget"));
  return s;
}

std::string parameters_text(const Json& v) {
  const std::string mode = text(v, "mode");
  if (mode == "supersample") return fmt::format("supersample {0}x{0}", integer(v, "samples"));
  const long edges = integer(v, "edges");
  return parameters_of_filter(v, mode) +
         (edges > 0 ? fmt::format(", edges {0}x{0}", edges) : std::string());
}

// The paper's section 4: figure 8 at 320 x 240 on 17 workstations.
struct PaperTime {
  const char* mode;
  double seconds;
  const char* printed;  ///< as the paper gives it
  const char* evaluations;
};
constexpr PaperTime kPaperFigure8[] = {{"point", 45.0, "45 s", "1"},
                                       {"gauss", 120.0, "2 min", "27"},
                                       {"adaptive", 360.0, "6 min", "at least 75"}};

std::string mode_table(const Json& report) {
  struct Sum {
    int frames = 0;
    double wall = 0, cpu = 0, evals = 0;
  };
  std::map<std::string, Sum> modes;
  std::vector<std::string> order;
  for (const Json& v : at(report, "variants")) {
    if (flag(v, "reference")) continue;
    const Row r = row_of(v);
    if (!modes.count(r.mode)) order.push_back(r.mode);
    Sum& s = modes[r.mode];
    ++s.frames;
    s.wall += r.wall;
    s.cpu += std::isfinite(r.cpu) ? r.cpu : r.render;
    s.evals += r.evals_textured;
  }
  const bool figure8 = text(at(report, "job"), "name") == "figure8";
  std::string out;
  if (figure8) {
    out +=
        "## The paper's table (section 4, figure 8)\n\n"
        "The paper timed one 320 x 240 frame per mode on 17 workstations (4 IBM RS/6000 and 13 SGI "
        "Iris). Here: the mean over this mode's frames of the frame's wall time on this farm, and "
        "of "
        "its CPU time summed over the workers; ratios to point sampling for both. Evaluations are "
        "texture evaluations per textured pixel.\n\n"
        "| mode | frames | paper | paper / point | wall s | wall / point | CPU s | CPU / point | "
        "evaluations a pixel (paper) | evaluations a pixel |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n";
  } else {
    out +=
        "## By mode\n\n"
        "Means over each mode's frames: wall time, CPU time summed over workers, ratios to point "
        "sampling, texture evaluations per textured pixel.\n\n"
        "| mode | frames | wall s | wall / point | CPU s | CPU / point | evaluations a pixel |\n"
        "|---|---|---|---|---|---|---|\n";
  }
  const bool with_point = modes.count("point") > 0;
  const double point_wall = with_point ? modes["point"].wall / modes["point"].frames : NAN;
  const double point_cpu = with_point ? modes["point"].cpu / modes["point"].frames : NAN;
  for (const std::string& mode : order) {
    const Sum& s = modes[mode];
    const double wall = s.wall / s.frames, cpu = s.cpu / s.frames, evals = s.evals / s.frames;
    if (figure8) {
      const PaperTime* paper = nullptr;
      for (const PaperTime& p : kPaperFigure8)
        if (mode == p.mode) paper = &p;
      out +=
          fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n", mode, s.frames,
                      paper ? paper->printed : "",
                      paper ? fixed(paper->seconds / kPaperFigure8[0].seconds, 2) : "",
                      fixed(wall, 3), fixed(wall / point_wall, 2), fixed(cpu, 3),
                      fixed(cpu / point_cpu, 2), paper ? paper->evaluations : "", fixed(evals, 1));
    } else {
      out += fmt::format("| {} | {} | {} | {} | {} | {} | {} |\n", mode, s.frames, fixed(wall, 3),
                         fixed(wall / point_wall, 2), fixed(cpu, 3), fixed(cpu / point_cpu, 2),
                         fixed(evals, 1));
    }
  }
  return out + "\n";
}

std::string energy_table(const Json& report) {
  const Json& energy = at(report, "energy");
  // Every member through the checked accessors: a report.json may come from another machine.
  const auto grey = [](const Json& m) {
    return (number(element(m, 0)) + number(element(m, 1)) + number(element(m, 2))) / 3.0;
  };
  double truth = NAN, space = NAN;
  std::string source = "the reference frame's far-field mean";
  if (has(energy, "true_mean")) {
    truth = grey(at(energy, "true_mean"));
    source = text(energy, "source");
    if (has(energy, "space_mean")) space = grey(at(energy, "space_mean"));
  } else {
    for (const Json& v : at(report, "variants"))
      if (flag(v, "reference")) truth = row_of(v).far_mean;
  }
  std::map<std::string, double> far_means;
  for (const Json& v : at(report, "variants")) far_means[text(v, "name")] = row_of(v).far_mean;
  std::string out = fmt::format(
      "## Energy\n\n"
      "The far field's mean colour (the mean of the three channels over the textured pixels of the "
      "top half) against the mean of what its pixels see ({}: {}; over the slab a K_surf frame's "
      "boxes cover, for that frame; the texture's 3-d mean would be {}); a frame with its own view "
      "against the far-field mean of the frame it is compared with. Clamping without compensation "
      "loses energy there (figure 5); the paper's figure 1 shows the same loss for a sum of sines "
      "cut to fewer terms.\n\n"
      "| frame | mode | far-field mean | target | standard error | surface | ratio |\n"
      "|---|---|---|---|---|---|---|\n",
      source, fixed(truth, 4), fixed(space, 4));
  const Json& frames = at(energy, "frames");
  const bool targets = frames.is_object() && !frames.empty();
  for (const Json& v : at(report, "variants")) {
    const Row r = row_of(v);
    double row_truth = truth, row_error = NAN;
    std::string surface = targets ? "the plane" : "";
    if (const Json& target = at(frames, r.name.c_str()); target.is_object()) {
      row_truth = grey(at(target, "mean"));
      row_error = grey(at(target, "standard_error"));
      surface = text(target, "surface");
    }
    if (flag(v, "own_camera")) {
      row_truth = far_means.count(r.compared_with) ? far_means[r.compared_with] : NAN;
      row_error = NAN;
      surface = "frame " + r.compared_with;
    }
    out += fmt::format("| {} | {} | {} | {} | {} | {} | {} |\n", r.name, parameters_text(v),
                       fixed(r.far_mean, 4), fixed(row_truth, 4), fixed(row_error, 4), surface,
                       fixed(r.far_mean / row_truth, 3));
  }
  const Json& surfaces = at(energy, "surfaces");
  if (surfaces.is_array() && !surfaces.empty()) {
    out += "\nEach object's texture over its own surface, unshaded (what its pixels see of it):\n\n"
           "| object | shape | mean (r, g, b) | standard error |\n|---|---|---|---|\n";
    for (const Json& o : surfaces) {
      const Json& m = at(o, "mean");
      out += fmt::format("| {} | {} | {}, {}, {} | {} |\n", integer(o, "object"), text(o, "shape"),
                         fixed(number(element(m, 0)), 4), fixed(number(element(m, 1)), 4),
                         fixed(number(element(m, 2)), 4), fixed(grey(at(o, "standard_error")), 4));
    }
  }
  out +=
      "\nFigure 1: f(t) = sum of sin(n t), n = 1..N, on [-10, 10]; I = integral of f^2 "
      "(closed form, core/texture/figure1.h).\n\n| N | I | I / I(20) |\n|---|---|---|\n";
  const double full = figure1_energy_exact(20, -10.0, 10.0);
  for (const int n : {20, 15, 10}) {
    const double energy_n = figure1_energy_exact(n, -10.0, 10.0);
    out += fmt::format("| {} | {:.4f} | {:.4f} |\n", n, energy_n, energy_n / full);
  }
  return out + "\n";
}

// `drawn`: the charts were drawn just now. A chart of many frames comes in pages (charts.py):
// NAME.png, NAME_2.png, ...
std::string files_section(const std::string& dir, bool drawn) {
  std::string out = "## Charts and maps\n\n";
  bool any = false;
  // Charts come as PNG and SVG; the maps, pictures, as PNG only; the labelled contact sheet as both
  // (its SVG keeps the names as text). The C++ sheet, contact_sheet.png, is written with the images.
  for (const auto& [chart, svg] : {std::pair{"chart_time", true},
                                   {"chart_tradeoff", true},
                                   {"chart_tiles", true},
                                   {"chart_tolerance", true},
                                   {"evaluation_maps", false},
                                   {"error_maps", false},
                                   {"contact_sheet_labelled", true}}) {
    for (int page = 1; drawn; ++page) {
      const std::string name = page == 1 ? chart : fmt::format("{}_{}", chart, page);
      if (!fs::exists(fs::path(dir) / (name + ".png"))) break;
      any = true;
      out += fmt::format("- `{0}.png`{1}\n\n  ![{0}]({0}.png)\n\n", name,
                         svg ? fmt::format(" (`{}.svg`)", name) : "");
    }
  }
  if (!any)
    out += fmt::format("No charts were drawn (`solidfarm-master report {}` draws them).\n\n", dir);
  return out;
}

}  // namespace

ReportJson energy_targets(const Job& job) {
  return energy_json(job);
}

// ---------------------------------------------------------------------------------------------

FrameAccuracy frame_accuracy(const TileBuffer& frame, const TileBuffer& reference,
                             long reference_full_evals) {
  require_same_size(frame, reference);
  ErrorSum whole, far, interior;
  const std::size_t pixels = frame.evals.size();
  for (std::size_t p = 0; p < pixels; ++p) {
    double squares = 0.0, most = 0.0;
    for (int c = 0; c < 3; ++c) {
      const double d = double(frame.rgb[3 * p + c]) - double(reference.rgb[3 * p + c]);
      squares += d * d;
      most = std::max(most, std::abs(d));
    }
    const bool inside = frame.evals[p] > 0 && reference.evals[p] > 0 &&
                        long(reference.evals[p]) >= reference_full_evals;
    for (ErrorSum* s :
         {&whole, in_far_half(frame, p) ? &far : nullptr, inside ? &interior : nullptr}) {
      if (!s) continue;
      s->squares += squares;
      s->max_abs = std::max(s->max_abs, most);
      ++s->pixels;
    }
  }
  return {whole.accuracy(), far.accuracy(), interior.accuracy()};
}

FrameCounts frame_counts(const TileBuffer& frame, long full_evals, long edge_evals) {
  FrameCounts c;
  c.pixels = static_cast<long>(frame.evals.size());
  Rgb sum, far_sum;
  for (std::size_t p = 0; p < frame.evals.size(); ++p) {
    c.total += frame.evals[p];
    c.max = std::max(c.max, static_cast<long>(frame.evals[p]));
    c.unresolved += (frame.flags[p] & kUnresolved) != 0;
    c.bounded += (frame.flags[p] & kBounded) != 0;
    c.coarse += (frame.flags[p] & kCoarseNodes) != 0;
    c.edges += (frame.flags[p] & kEdgeSampled) != 0;
    const long full = (frame.flags[p] & kEdgeSampled) ? edge_evals : full_evals;
    if (frame.evals[p] == 0 || (full > 0 && frame.evals[p] < full)) continue;
    const Rgb colour{frame.rgb[3 * p], frame.rgb[3 * p + 1], frame.rgb[3 * p + 2]};
    ++c.textured;
    c.textured_total += frame.evals[p];
    sum += colour;
    if (in_far_half(frame, p)) {
      ++c.far_textured;
      far_sum += colour;
    }
  }
  if (c.textured > 0) c.mean = sum * (1.0 / static_cast<double>(c.textured));
  if (c.far_textured > 0) c.far_mean = far_sum * (1.0 / static_cast<double>(c.far_textured));
  return c;
}

std::vector<float> error_map(const TileBuffer& frame, const TileBuffer& reference) {
  require_same_size(frame, reference);
  std::vector<float> map(frame.evals.size());
  for (std::size_t p = 0; p < map.size(); ++p) {
    float most = 0.0f;
    for (int c = 0; c < 3; ++c)
      most = std::max(most, std::abs(frame.rgb[3 * p + c] - reference.rgb[3 * p + c]));
    map[p] = most;
  }
  return map;
}

double fitted_exponent(const std::vector<double>& x, const std::vector<double>& y) {
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  int n = 0;
  std::set<double> distinct;
  for (std::size_t i = 0; i < std::min(x.size(), y.size()); ++i) {
    if (!(x[i] > 0) || !(y[i] > 0)) continue;
    const double lx = std::log(x[i]), ly = std::log(y[i]);
    sx += lx;
    sy += ly;
    sxx += lx * lx;
    sxy += lx * ly;
    ++n;
    distinct.insert(x[i]);
  }
  if (distinct.size() < 2) return std::numeric_limits<double>::quiet_NaN();
  return (n * sxy - sx * sy) / (n * sxx - sx * sx);
}

std::string report_markdown(const ReportJson& report) {
  const Json& job = at(report, "job");
  const Json& farm = at(report, "farm");
  std::string out = fmt::format(
      "# Report: {}\n\n"
      "Job `{}` ({} x {} pixels, tiles of {}), {} frames on {} workers; the run took {} s, {} s of "
      "it rendering (first tile sent to last result in). Schema: docs/report.md, version {}.\n\n",
      text(job, "name"), text(job, "path"), integer(job, "width"), integer(job, "height"),
      integer(job, "tile"), at(report, "variants").size(), at(farm, "workers").size(),
      fixed(number(at(farm, "wall_seconds")), 2),
      fixed(number(at(farm, "dispatch_wall_seconds")), 2), integer(report, "version"));

  out += mode_table(report);

  out +=
      "## Frames\n\n"
      "Wall: the frame's first tile sent to its last result in. CPU: the CPU time of the workers' "
      "render threads, summed. Tile times are render times (ms). Evaluations: texture evaluations "
      "a textured pixel (mean) and the most in one pixel; unresolved: pixels whose quadrature "
      "stopped on its depth limit or budget before its tolerance; bounded: K_surf boxes bounded "
      "at grazing incidence; coarse: adaptive pixels whose nodes could not see the texture's "
      "finest detail (docs/quadrature.md); edges: pixels whose square left the surface their "
      "centre hit, supersampled by the variant's `edges` (docs/kernels.md).\n\n"
      "| frame | parameters | wall s | CPU s | tiles | tile min / median / max ms | evaluations "
      "mean | max | unresolved | bounded | coarse | edges |\n"
      "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const Json& v : at(report, "variants")) {
    const Row r = row_of(v);
    out += fmt::format("| {}{} | {} | {} | {} | {} | {} / {} / {} | {} | {} | {} | {} | {} | {} |\n",
                       r.name, r.reference ? " (reference)" : "", parameters_text(v),
                       fixed(r.wall, 3), fixed(r.cpu, 3), r.tiles, fixed(1e3 * r.tile_min, 2),
                       fixed(1e3 * r.tile_median, 2), fixed(1e3 * r.tile_max, 2),
                       fixed(r.evals_textured, 1), fixed(r.evals_max, 0), r.unresolved, r.bounded,
                       r.coarse, r.edges);
  }

  out +=
      "\n## Accuracy\n\n"
      "Against the frame each is compared with (the job's [reference], or for a variant with its "
      "own "
      "view the finest supersampled frame of that view): RMSE and largest absolute error over the "
      "RGB channels, PSNR with peak 1; the same over the far (top) half; RMSE over the interior "
      "(pixels wholly inside the object in the reference: no silhouettes).\n\n"
      "| frame | against | RMSE | max abs | PSNR dB | far RMSE | far max abs | far PSNR dB | "
      "interior RMSE |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const Json& v : at(report, "variants")) {
    const Row r = row_of(v);
    if (r.compared_with.empty()) continue;
    out += fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} | {} |\n", r.name, r.compared_with,
                       general(r.rmse), general(r.max_abs), psnr_text(r.psnr), general(r.far_rmse),
                       general(r.far_max_abs), psnr_text(r.far_psnr), general(r.interior_rmse));
  }

  out +=
      "\n## Where the time went\n\n"
      "Summed over each frame's attempts (lost ones included in the count): waiting in the "
      "worker's "
      "queue, on the network both ways, rendering.\n\n"
      "| frame | attempts | lost | queue s | network s | render s |\n|---|---|---|---|---|---|\n";
  for (const Json& v : at(report, "variants")) {
    const Row r = row_of(v);
    out += fmt::format("| {} | {} | {} | {} | {} | {} |\n", r.name, r.attempts, r.lost,
                       fixed(r.queue, 4), fixed(r.network, 4), fixed(r.render, 4));
  }

  out +=
      "\n## Workers\n\n| worker | host | threads | tiles | render s | Mpixels/s | farewell |\n"
      "|---|---|---|---|---|---|---|\n";
  for (const Json& w : at(farm, "workers")) {
    out += fmt::format("| {} | {} | {} | {} | {} | {} | {} |\n", text(w, "id"), text(w, "host"),
                       integer(w, "threads"), integer(w, "tiles"),
                       fixed(number(at(w, "render_seconds")), 3),
                       fixed(1e-6 * number(at(w, "pixels_per_second")), 3), text(w, "farewell"));
  }
  out +=
      "\nPer frame, each worker's tiles and throughput (Mpixels a second of its render time):\n\n"
      "| frame | workers |\n|---|---|\n";
  for (const Json& v : at(report, "variants")) {
    if (!has(v, "timing")) continue;
    std::string cells;
    for (const Json& w : at(at(v, "timing"), "workers"))
      cells +=
          fmt::format("{}{}: {} tiles, {}", cells.empty() ? "" : "; ", text(w, "id"),
                      integer(w, "tiles"), fixed(1e-6 * number(at(w, "pixels_per_second")), 3));
    out += fmt::format("| {} | {} |\n", text(v, "name"), cells);
  }
  out += '\n';
  out += energy_table(report);
  return out;
}

std::string report_csv(const ReportJson& report) {
  std::string out =
      "name,reference,mode,kernel,weight,depth,spread,order,split_kink,tolerance,budget,samples,"
      "compensation,wall_seconds,cpu_seconds,render_seconds,queue_seconds,network_seconds,tiles,"
      "attempts,lost_attempts,tile_min_seconds,tile_median_seconds,tile_max_seconds,"
      "evaluations_total,evaluations_mean,evaluations_mean_textured,evaluations_max,unresolved,"
      "bounded,coarse,compared_with,rmse,max_abs,psnr,far_rmse,far_max_abs,far_psnr,interior_rmse,"
      "far_mean,edges,edge_pixels\n";
  auto g = [](double x) { return std::isfinite(x) ? fmt::format("{:.9g}", x) : std::string(); };
  for (const Json& v : at(report, "variants")) {
    const Row r = row_of(v);
    out += fmt::format(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},"
        "{},{},{},{},{},{},{},{},{},{},{},{}\n",
        r.name, r.reference ? 1 : 0, r.mode, text(v, "kernel"), text(v, "weight"),
        g(number(at(v, "depth"))), g(number(at(v, "spread"))), integer(v, "order"),
        flag(v, "split_kink") ? 1 : 0, g(number(at(v, "tolerance"))), integer(v, "budget"),
        integer(v, "samples"), text(v, "compensation", "none"), g(r.wall), g(r.cpu), g(r.render),
        g(r.queue), g(r.network), r.tiles, r.attempts, r.lost, g(r.tile_min), g(r.tile_median),
        g(r.tile_max), integer(at(v, "evaluations"), "total"), g(r.evals_mean), g(r.evals_textured),
        g(r.evals_max), r.unresolved, r.bounded, r.coarse, r.compared_with, g(r.rmse), g(r.max_abs),
        std::isinf(r.psnr) ? "inf" : g(r.psnr), g(r.far_rmse), g(r.far_max_abs),
        std::isinf(r.far_psnr) ? "inf" : g(r.far_psnr), g(r.interior_rmse), g(r.far_mean),
        integer(v, "edges"), r.edges);
  }
  return out;
}

void write_derived_outputs(const ReportJson& report, const std::vector<TileBuffer>& frames,
                           const std::string& dir, bool charts) {
  const Json& variants = at(report, "variants");
  if (frames.size() != variants.size())
    throw std::invalid_argument("one frame per variant of the report is needed");
  // The per-pixel maps the charts draw, as raw little-endian float32 (row-major, report["maps"]
  // gives the size): numpy reads them with fromfile, and nothing is encoded twice.
  const fs::path maps = fs::path(dir) / "maps";
  fs::create_directories(maps);
  std::map<std::string, std::size_t> index;
  for (std::size_t i = 0; i < variants.size(); ++i) index[text(element(variants, i), "name")] = i;
  for (std::size_t i = 0; i < variants.size(); ++i) {
    const std::string name = text(element(variants, i), "name");
    std::vector<float> evals(frames[i].evals.begin(), frames[i].evals.end());
    write_floats((maps / (name + ".evaluations.f32")).string(), evals);
    const std::string against = text(element(variants, i), "compared_with");
    if (!against.empty() && index.count(against))
      write_floats((maps / (name + ".error.f32")).string(),
                   error_map(frames[i], frames[index[against]]));
  }
  // The tables first: a chart that fails, or a run stopped while drawing, never costs them.
  stop_if_requested(dir);
  const std::string markdown = report_markdown(report);
  write_text(dir + "/report.md", markdown + files_section(dir, false));
  write_text(dir + "/report.csv", report_csv(report));
  if (!charts) return;
  stop_if_requested(dir);
  run_charts({"run", dir});
  write_text(dir + "/report.md", markdown + files_section(dir, true));
}

std::string write_report(const Job& job, const FarmRun& run, const Dispatcher& dispatcher,
                         const std::string& endpoint, const std::string& dir) {
  return write_report(job, run, dispatcher, endpoint, dir, true);
}

std::string write_report(const Job& job, const FarmRun& run, const Dispatcher& dispatcher,
                         const std::string& endpoint, const std::string& dir, bool charts) {
  return write_report(job, run, dispatcher, endpoint, dir, charts, energy_json(job));
}

std::string write_report(const Job& job, const FarmRun& run, const Dispatcher& dispatcher,
                         const std::string& endpoint, const std::string& dir, bool charts,
                         ReportJson energy) {
  std::size_t sent = 0, received = 0, done = 0;
  double master_total = 0.0, master_max = 0.0;
  struct PerWorker {
    long pixels = 0;
    double render = 0.0;
  };
  std::vector<PerWorker> per_worker(dispatcher.workers().size());
  for (const Attempt& a : dispatcher.attempts()) {
    sent += a.bytes_sent;
    received += a.bytes_received;
    if (a.state != AttemptState::done) continue;
    ++done;
    master_total += a.master_seconds;
    master_max = std::max(master_max, a.master_seconds);
    per_worker[a.worker].pixels += dispatcher.tasks()[a.task].rect.area();
    per_worker[a.worker].render += a.render_seconds;
  }
  const double tiles = static_cast<double>(std::max<std::size_t>(done, 1));

  Json workers = Json::array();
  for (std::size_t i = 0; i < dispatcher.workers().size(); ++i) {
    const WorkerRecord& w = dispatcher.workers()[i];
    const PerWorker& p = per_worker[i];
    workers.push_back(
        {{"id", w.label},
         {"peer", w.peer},
         {"address", w.address},
         {"host", w.host},
         {"threads", w.threads},
         {"tiles", w.tiles_done},
         {"farewell", w.farewell},
         {"pixels", p.pixels},
         {"render_seconds", p.render},
         {"pixels_per_second", p.render > 0 ? static_cast<double>(p.pixels) / p.render : 0.0}});
  }
  const std::vector<const VariantParams*> variants = variants_to_render(job);
  Json frames = Json::array();
  for (std::size_t i = 0; i < variants.size(); ++i) {
    const VariantParams& v = *variants[i];
    const bool reference = job.reference && i == job.variants.size();
    const std::optional<std::size_t> against = comparison_frame(job, variants, i);
    Json j = {{"name", v.name}, {"reference", reference}};
    j.update(parameters(v));
    j["own_camera"] = v.camera.has_value();
    j["image"] = v.name + ".exr";
    j["preview"] = v.name + ".png";
    j["wall_seconds"] = run.last_receive[i] - run.first_dispatch[i];
    j["render_seconds"] = dispatcher.render_seconds(i);
    j["compared_with"] = against ? variants[*against]->name : "";
    const long against_full = against && variants[*against]->mode == Mode::supersample
                                  ? long(variants[*against]->samples) * variants[*against]->samples
                                  : 0;
    set_pixel_figures(j, run.frames[i], against ? &run.frames[*against] : nullptr, against_full);
    j["timing"] = timing_json(i, run, dispatcher);
    Json attempts = Json::array();
    for (std::size_t n = 0; n < dispatcher.attempts().size(); ++n) {
      const Attempt& a = dispatcher.attempts()[n];
      if (a.id.variant == i) attempts.push_back(attempt_json(a, n, dispatcher));
    }
    j["attempts"] = std::move(attempts);
    frames.push_back(std::move(j));
  }

  Json report = {
      {"version", kReportVersion},
      {"job",
       {{"name", job.name},
        {"path", job.path},
        {"hash", fmt::format("{:016x}", job_hash(job.source))},
        {"width", job.width},
        {"height", job.height},
        {"tile", job.tile}}},
      {"farm",
       {{"endpoint", endpoint},
        {"protocol", kProtocolVersion},
        {"wall_seconds", run.wall_seconds},
        {"dispatch_wall_seconds", dispatch_wall_seconds(run)},
        {"tiles", dispatcher.tile_count()},
        {"attempts", dispatcher.attempts().size()},
        {"bytes_sent", sent},
        {"bytes_received", received},
        {"bytes_per_tile", static_cast<double>(sent + received) / tiles},
        // Leases: ZeroMQ messages a tile each way (docs/farm.md "Leases").
        {"messages_sent", run.messages_sent},
        {"messages_received", run.messages_received},
        {"messages_per_tile", static_cast<double>(run.messages_sent + run.messages_received) /
                                  static_cast<double>(std::max<std::size_t>(1, run.requests_sent))},
        {"master_seconds_per_tile", master_total / tiles},
        {"master_seconds_per_tile_max", master_max},
        {"workers", std::move(workers)}}},
      {"energy", std::move(energy)},
      {"maps",
       {{"folder", "maps"},
        {"width", job.width},
        {"height", job.height},
        {"format", "float32 little-endian, row-major, top row first"}}},
      {"variants", std::move(frames)}};

  const std::string path = dir + "/report.json";
  write_text(path, report.dump(2).append("\n"));
  write_derived_outputs(report, run.frames, dir, charts);
  return path;
}

void check_report(const ReportJson& report, const std::string& where) {
  const auto fail = [&](const std::string& what) {
    throw std::runtime_error(where + " is not a solidfarm report: " + what);
  };
  if (!report.is_object()) fail("it is not a JSON object");
  const Json& variants = at(report, "variants");
  if (!variants.is_array()) fail("it has no array \"variants\"");
  for (std::size_t i = 0; i < variants.size(); ++i) {
    const Json& v = variants[i];
    const std::string frame = fmt::format("variants[{}]", i);
    if (!v.is_object()) fail(frame + " is not an object");
    const Json& name = at(v, "name");
    if (!name.is_string()) fail(frame + " has no name");
    // The job parser's own rule: the name becomes DIR/<name>.exr, .png and maps/<name>.*.
    if (const std::string problem = variant_name_problem(name.get<std::string>()); !problem.empty())
      fail(frame + " name " + problem);
    for (const char* key : {"image", "preview"}) {
      const Json& file = at(v, key);
      if (file.is_null()) continue;
      if (!file.is_string()) fail(frame + " " + key + " is not a string");
      if (const std::string problem = file_name_problem(file.get<std::string>()); !problem.empty())
        fail(frame + " " + key + " " + problem);
    }
    const Json& against = at(v, "compared_with");
    if (!against.is_null() && !against.is_string()) fail(frame + " compared_with is not a string");
  }
}

ReportJson rebuild_report(const std::string& dir) {
  const std::string path = dir + "/report.json";
  Json report = Json::parse(read_text(path));
  check_report(report, path);
  Json& variants = report["variants"];
  std::vector<TileBuffer> frames;
  std::map<std::string, std::size_t> index;
  for (std::size_t i = 0; i < variants.size(); ++i) {
    const std::string name = text(variants[i], "name");
    const std::string image = text(variants[i], "image", name + ".exr");
    frames.push_back(read_exr((fs::path(dir) / image).string()));
    index[name] = i;
  }
  // A version-1 report names no comparison: every frame then goes against the reference.
  std::string reference;
  for (const Json& v : variants)
    if (flag(v, "reference")) reference = text(v, "name");
  for (std::size_t i = 0; i < variants.size(); ++i) {
    Json& v = variants[i];
    if (!v.contains("compared_with")) v["compared_with"] = flag(v, "reference") ? "" : reference;
    const std::string against = text(v, "compared_with");
    const bool known = !against.empty() && index.count(against);
    if (!known) v["compared_with"] = "";
    set_pixel_figures(v, frames[i], known ? &frames[index[against]] : nullptr,
                      known ? full_evals(variants[index[against]]) : 0);
  }
  report["version"] = kReportVersion;
  // What the charts read the maps by comes from the frames, never from the file: the maps are
  // always written to DIR/maps.
  report["maps"] = {{"folder", "maps"},
                    {"width", frames.empty() ? 0 : frames[0].rect.width()},
                    {"height", frames.empty() ? 0 : frames[0].rect.height()},
                    {"format", "float32 little-endian, row-major, top row first"}};
  write_text(path, report.dump(2).append("\n"));
  write_derived_outputs(report, frames, dir);
  return report;
}

void write_comparison(const std::vector<ReportJson>& reports, const std::vector<std::string>& dirs,
                      const std::string& out) {
  fs::create_directories(out);
  // One column per run, labelled by its folder, size and workers; one row per frame name.
  Json runs = Json::array();
  std::vector<std::string> names;
  std::set<std::string> seen;
  for (std::size_t r = 0; r < reports.size(); ++r) {
    const Json& report = reports[r];
    long threads = 0;
    std::set<std::string> hosts;
    for (const Json& w : at(at(report, "farm"), "workers")) {
      threads += std::clamp(integer(w, "threads"), 0L, 1L << 20);
      hosts.insert(text(w, "host"));
    }
    Json frames = Json::array();
    for (const Json& v : at(report, "variants")) {
      const Row row = row_of(v);
      if (seen.insert(row.name).second) names.push_back(row.name);
      frames.push_back({{"name", row.name},
                        {"mode", row.mode},
                        {"tolerance", at(v, "tolerance")},
                        {"wall_seconds", row.wall},
                        {"cpu_seconds", finite_or_null(row.cpu)},
                        {"evaluations_mean_textured", finite_or_null(row.evals_textured)},
                        {"rmse", finite_or_null(row.rmse)},
                        {"far_rmse", finite_or_null(row.far_rmse)}});
    }
    // Clamped: a report from elsewhere may hold any integer, and the product must not overflow.
    const long pixels = std::clamp(integer(at(report, "job"), "width"), 0L, 1L << 20) *
                        std::clamp(integer(at(report, "job"), "height"), 0L, 1L << 20);
    runs.push_back({{"dir", dirs[r]},
                    {"job", text(at(report, "job"), "name")},
                    {"width", integer(at(report, "job"), "width")},
                    {"height", integer(at(report, "job"), "height")},
                    {"pixels", pixels},
                    {"workers", at(at(report, "farm"), "workers").size()},
                    {"threads", threads},
                    {"hosts", hosts.size()},
                    {"wall_seconds", at(at(report, "farm"), "wall_seconds")},
                    {"dispatch_wall_seconds", at(at(report, "farm"), "dispatch_wall_seconds")},
                    {"frames", std::move(frames)}});
  }

  // Scaling: each frame's time against pixels among runs of one thread count, and against threads
  // among runs of one pixel count (the group with the most runs), so that one fit never mixes the
  // two.
  struct Point {
    double pixels, threads, wall, cpu;
  };
  auto fit = [](const std::vector<Point>& points, bool by_pixels, bool wall) {
    std::map<double, std::vector<const Point*>> groups;
    for (const Point& p : points) groups[by_pixels ? p.threads : p.pixels].push_back(&p);
    double best = std::numeric_limits<double>::quiet_NaN();
    std::size_t most = 0;
    for (const auto& [key, group] : groups) {
      std::vector<double> x, y;
      for (const Point* p : group) {
        x.push_back(by_pixels ? p->pixels : p->threads);
        y.push_back(wall ? p->wall : p->cpu);
      }
      const double k = fitted_exponent(x, y);
      if (std::isfinite(k) && group.size() > most) {
        best = k;
        most = group.size();
      }
    }
    return best;
  };
  Json scaling = Json::array();
  for (const std::string& name : names) {
    std::vector<Point> points;
    for (const Json& run : runs)
      for (const Json& f : run["frames"])
        if (f["name"] == name)
          points.push_back({run["pixels"].get<double>(), run["threads"].get<double>(),
                            number(f["wall_seconds"]), number(f["cpu_seconds"])});
    scaling.push_back({{"name", name},
                       {"wall_against_pixels", finite_or_null(fit(points, true, true))},
                       {"cpu_against_pixels", finite_or_null(fit(points, true, false))},
                       {"wall_against_workers", finite_or_null(fit(points, false, true))}});
  }
  const Json comparison = {{"version", kReportVersion}, {"runs", runs}, {"scaling", scaling}};
  write_text(out + "/comparison.json", comparison.dump(2).append("\n"));

  std::string md =
      "# Runs side by side\n\n| run | job | pixels | workers (threads, hosts) | run s | "
      "rendering s |\n|---|---|---|---|---|---|\n";
  for (const Json& run : runs)
    md += fmt::format("| {} | {} | {} x {} | {} ({}, {}) | {} | {} |\n", run.value("dir", ""),
                      run.value("job", ""), run.value("width", 0), run.value("height", 0),
                      run["workers"].get<long>(), run["threads"].get<long>(),
                      run["hosts"].get<long>(), fixed(number(run["wall_seconds"]), 2),
                      fixed(number(run["dispatch_wall_seconds"]), 2));
  auto table = [&](const char* title, const char* key, int digits) {
    std::string t = fmt::format("\n## {}\n\n| frame |", title);
    for (std::size_t r = 0; r < runs.size(); ++r) t += fmt::format(" run {} |", r + 1);
    t += "\n|---|";
    for (std::size_t r = 0; r < runs.size(); ++r) t += "---|";
    t += "\n";
    for (const std::string& name : names) {
      t += fmt::format("| {} |", name);
      for (const Json& run : runs) {
        std::string cell = " |";
        for (const Json& f : run["frames"])
          if (f["name"] == name)
            cell = fmt::format(
                " {} |", digits < 0 ? general(number(f[key])) : fixed(number(f[key]), digits));
        t += cell;
      }
      t += "\n";
    }
    return t;
  };
  md += table("Frame wall time, s", "wall_seconds", 3);
  md += table("CPU time summed over workers, s", "cpu_seconds", 3);
  md += table("Evaluations a textured pixel", "evaluations_mean_textured", 1);
  md += table("RMSE against the reference", "rmse", -1);
  md +=
      "\n## Fitted exponents\n\nThe least-squares slope of log time against log pixels (1: time "
      "linear in pixels) over the runs of one thread count, and against log worker threads (-1: "
      "perfect speed-up) over the runs of one pixel count (of the runs that hold the frame, the "
      "largest such group); n/a where no two such runs differ.\n\n| frame | wall ~ pixels^k | CPU "
      "~ pixels^k | wall ~ threads^k |\n|---|---|---|---|\n";
  for (const Json& s : scaling)
    md += fmt::format(
        "| {} | {} | {} | {} |\n", s.value("name", ""), fixed(number(s["wall_against_pixels"]), 3),
        fixed(number(s["cpu_against_pixels"]), 3), fixed(number(s["wall_against_workers"]), 3));
  // The tables first: a chart that fails never costs them.
  write_text(out + "/comparison.md", md);

  std::string csv =
      "run,dir,pixels,workers,threads,frame,mode,wall_seconds,cpu_seconds,"
      "evaluations_mean_textured,rmse,far_rmse\n";
  auto g = [](const Json& x) {
    return x.is_number() ? fmt::format("{:.9g}", x.get<double>()) : std::string();
  };
  for (std::size_t r = 0; r < runs.size(); ++r)
    for (const Json& f : runs[r]["frames"])
      csv += fmt::format("{},{},{},{},{},{},{},{},{},{},{},{}\n", r + 1, runs[r].value("dir", ""),
                         runs[r]["pixels"].get<long>(), runs[r]["workers"].get<long>(),
                         runs[r]["threads"].get<long>(), f.value("name", ""), f.value("mode", ""),
                         g(f["wall_seconds"]), g(f["cpu_seconds"]),
                         g(f["evaluations_mean_textured"]), g(f["rmse"]), g(f["far_rmse"]));
  write_text(out + "/comparison.csv", csv);
  stop_if_requested(out);
  if (!run_charts({"compare", out})) return;
  md += "\n## Charts\n\n";
  for (const char* chart : {"comparison_time", "comparison_scaling"})
    for (int page = 1;; ++page) {
      const std::string name = page == 1 ? chart : fmt::format("{}_{}", chart, page);
      if (!fs::exists(fs::path(out) / (name + ".png"))) break;
      md += fmt::format("- `{0}.png` (`{0}.svg`)\n\n  ![{0}]({0}.png)\n\n", name);
    }
  write_text(out + "/comparison.md", md);
}

std::vector<std::string> report_runs(const std::vector<std::string>& dirs, const std::string& out) {
  std::vector<std::string> written;
  std::vector<ReportJson> reports;
  for (const std::string& dir : dirs) {
    reports.push_back(rebuild_report(dir));
    written.push_back(dir + "/report.md");
  }
  if (dirs.size() > 1) {
    write_comparison(reports, dirs, out);
    written.push_back(out + "/comparison.md");
  }
  return written;
}

}  // namespace solidfarm
