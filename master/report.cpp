#include <algorithm>
#include <fstream>
#include <stdexcept>

#include <fmt/core.h>

#include "master/json.h"
#include "master/outputs.h"

namespace solidfarm {
namespace {

void write_parameters(JsonWriter& json, const VariantParams& v) {
  json.member("mode", to_string(v.mode))
      .member("kernel", to_string(v.kernel))
      .member("weight", to_string(v.weight))
      .member("depth", v.depth)
      .member("spread", v.spread)
      .member("order", v.gauss.order)
      .member("split_kink", v.gauss.split_kink)
      .member("tolerance", v.adaptive.tolerance)
      .member("max_depth", v.adaptive.max_depth)
      .member("budget", v.adaptive.budget)
      .member("samples", v.samples);
}

void write_attempt(JsonWriter& json, const Attempt& a, const Dispatcher& dispatcher) {
  const Rect& r = dispatcher.tasks()[a.task].rect;
  const char* state = a.state == AttemptState::done   ? "done"
                      : a.state == AttemptState::lost ? "lost"
                                                      : "in_flight";
  json.begin_object()
      .member("tile", static_cast<long>(a.id.tile))
      .member("attempt", static_cast<long>(a.id.attempt))
      .key("rect")
      .begin_array()
      .value(r.x0)
      .value(r.y0)
      .value(r.x1)
      .value(r.y1)
      .end_array()
      .member("worker", dispatcher.workers()[a.worker].label)
      .member("state", state)
      .member("dispatch", a.dispatch);
  if (a.state == AttemptState::done) {
    json.member("start", a.start())
        .member("end", a.end())
        .member("receive", a.receive)
        .member("queue_seconds", a.wait_seconds)
        .member("render_seconds", a.render_seconds)
        .member("network_seconds", a.network_seconds())
        .member("evaluations", a.evaluations)
        .member("bytes_received", a.bytes_received)
        .member("master_seconds", a.master_seconds);
  }
  json.member("bytes_sent", a.bytes_sent).end_object();
}

void write_frame(JsonWriter& json, const VariantParams& v, bool reference, const TileBuffer& frame,
                 std::size_t index, const FarmRun& run, const Dispatcher& dispatcher) {
  long total = 0, most = 0, unresolved = 0, bounded = 0;
  for (std::size_t p = 0; p < frame.evals.size(); ++p) {
    total += frame.evals[p];
    most = std::max(most, static_cast<long>(frame.evals[p]));
    unresolved += (frame.flags[p] & kUnresolved) != 0;
    bounded += (frame.flags[p] & kBounded) != 0;
  }
  json.begin_object().member("name", v.name).member("reference", reference);
  write_parameters(json, v);
  json.member("image", v.name + ".exr")
      .member("preview", v.name + ".png")
      .member("wall_seconds", run.last_receive[index] - run.first_dispatch[index])
      .member("render_seconds", dispatcher.render_seconds(index))
      .key("evaluations")
      .begin_object()
      .member("total", total)
      .member("mean", frame.evals.empty()
                          ? 0.0
                          : static_cast<double>(total) / static_cast<double>(frame.evals.size()))
      .member("max", most)
      .end_object()
      .key("flags")
      .begin_object()
      .member("unresolved", unresolved)
      .member("bounded", bounded)
      .end_object()
      .key("attempts")
      .begin_array();
  for (const Attempt& a : dispatcher.attempts())
    if (a.id.variant == index) write_attempt(json, a, dispatcher);
  json.end_array().end_object();
}

// From the first tile sent to the last result in: the farm's rendering, without start-up.
double dispatch_wall_seconds(const FarmRun& run) {
  if (run.first_dispatch.empty()) return 0.0;
  const double first = *std::min_element(run.first_dispatch.begin(), run.first_dispatch.end());
  const double last = *std::max_element(run.last_receive.begin(), run.last_receive.end());
  return last - first;
}

}  // namespace

std::string write_report(const Job& job, const FarmRun& run, const Dispatcher& dispatcher,
                         const std::string& endpoint, const std::string& dir) {
  std::size_t sent = 0, received = 0, done = 0;
  double master_total = 0.0, master_max = 0.0;
  for (const Attempt& a : dispatcher.attempts()) {
    sent += a.bytes_sent;
    received += a.bytes_received;
    if (a.state != AttemptState::done) continue;
    ++done;
    master_total += a.master_seconds;
    master_max = std::max(master_max, a.master_seconds);
  }

  JsonWriter json;
  json.begin_object()
      .member("version", kReportVersion)
      .key("job")
      .begin_object()
      .member("name", job.name)
      .member("path", job.path)
      .member("hash", fmt::format("{:016x}", job_hash(job.source)))
      .member("width", job.width)
      .member("height", job.height)
      .member("tile", job.tile)
      .end_object()
      .key("farm")
      .begin_object()
      .member("endpoint", endpoint)
      .member("protocol", static_cast<long>(kProtocolVersion))
      .member("wall_seconds", run.wall_seconds)
      .member("dispatch_wall_seconds", dispatch_wall_seconds(run))
      .member("tiles", dispatcher.tile_count())
      .member("attempts", dispatcher.attempts().size())
      .member("bytes_sent", sent)
      .member("bytes_received", received)
      .member("bytes_per_tile",
              done ? static_cast<double>(sent + received) / static_cast<double>(done) : 0.0)
      .member("master_seconds_per_tile", done ? master_total / static_cast<double>(done) : 0.0)
      .member("master_seconds_per_tile_max", master_max)
      .key("workers")
      .begin_array();
  for (const WorkerRecord& w : dispatcher.workers())
    json.begin_object()
        .member("id", w.label)
        .member("host", w.host)
        .member("threads", static_cast<long>(w.threads))
        .member("tiles", w.tiles_done)
        .member("farewell", w.farewell)
        .end_object();
  json.end_array().end_object().key("variants").begin_array();
  const std::vector<const VariantParams*> variants = variants_to_render(job);
  for (std::size_t i = 0; i < variants.size(); ++i)
    write_frame(json, *variants[i], i >= job.variants.size(), run.frames[i], i, run, dispatcher);
  json.end_array().end_object();

  const std::string path = dir + "/report.json";
  std::ofstream out(path, std::ios::binary);
  out << json.text();
  if (!out.flush()) throw std::runtime_error("cannot write " + path);
  return path;
}

}  // namespace solidfarm
