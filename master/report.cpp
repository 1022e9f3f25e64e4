#include <algorithm>
#include <fstream>
#include <stdexcept>

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include "master/outputs.h"

namespace solidfarm {
namespace {

// Members in the order docs/farm.md lists them: a reader diffing two reports sees them aligned.
using Json = nlohmann::ordered_json;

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
          {"samples", v.samples}};
}

Json attempt_json(const Attempt& a, const Dispatcher& dispatcher) {
  const Rect& r = dispatcher.tasks()[a.task].rect;
  const char* state = a.state == AttemptState::done   ? "done"
                      : a.state == AttemptState::lost ? "lost"
                                                      : "in_flight";
  Json j = {{"tile", a.id.tile},
            {"attempt", a.id.attempt},
            {"rect", {r.x0, r.y0, r.x1, r.y1}},
            {"worker", dispatcher.workers()[a.worker].label},
            {"state", state},
            {"dispatch", a.dispatch}};
  if (a.state == AttemptState::done) {
    j["start"] = a.start();
    j["end"] = a.end();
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

Json frame_json(const VariantParams& v, bool reference, const TileBuffer& frame, std::size_t index,
                const FarmRun& run, const Dispatcher& dispatcher) {
  long total = 0, most = 0, unresolved = 0, bounded = 0;
  for (std::size_t p = 0; p < frame.evals.size(); ++p) {
    total += frame.evals[p];
    most = std::max(most, static_cast<long>(frame.evals[p]));
    unresolved += (frame.flags[p] & kUnresolved) != 0;
    bounded += (frame.flags[p] & kBounded) != 0;
  }
  const double pixels = static_cast<double>(frame.evals.size());
  Json j = {{"name", v.name}, {"reference", reference}};
  j.update(parameters(v));
  j["image"] = v.name + ".exr";
  j["preview"] = v.name + ".png";
  j["wall_seconds"] = run.last_receive[index] - run.first_dispatch[index];
  j["render_seconds"] = dispatcher.render_seconds(index);
  j["evaluations"] = {{"total", total},
                      {"mean", pixels > 0 ? static_cast<double>(total) / pixels : 0.0},
                      {"max", most}};
  j["flags"] = {{"unresolved", unresolved}, {"bounded", bounded}};
  Json attempts = Json::array();
  for (const Attempt& a : dispatcher.attempts())
    if (a.id.variant == index) attempts.push_back(attempt_json(a, dispatcher));
  j["attempts"] = std::move(attempts);
  return j;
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
  const double tiles = static_cast<double>(std::max<std::size_t>(done, 1));

  Json workers = Json::array();
  for (const WorkerRecord& w : dispatcher.workers())
    workers.push_back({{"id", w.label},
                       {"host", w.host},
                       {"threads", w.threads},
                       {"tiles", w.tiles_done},
                       {"farewell", w.farewell}});
  Json frames = Json::array();
  const std::vector<const VariantParams*> variants = variants_to_render(job);
  for (std::size_t i = 0; i < variants.size(); ++i)
    frames.push_back(
        frame_json(*variants[i], i >= job.variants.size(), run.frames[i], i, run, dispatcher));

  Json report = {{"version", kReportVersion},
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
                   {"master_seconds_per_tile", master_total / tiles},
                   {"master_seconds_per_tile_max", master_max},
                   {"workers", std::move(workers)}}},
                 {"variants", std::move(frames)}};

  const std::string path = dir + "/report.json";
  std::ofstream out(path, std::ios::binary);
  out << report.dump(2) << '\n';
  if (!out.flush()) throw std::runtime_error("cannot write " + path);
  return path;
}

}  // namespace solidfarm
