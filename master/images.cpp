#include <cmath>
#include <stdexcept>

#include <fmt/core.h>
#include <spdlog/spdlog.h>
#include <tbb/parallel_for.h>

#include "core/render/image.h"
#include "core/stop_signal.h"
#include "master/outputs.h"

namespace solidfarm {
namespace {

ImageAttributes attributes(const Job& job, const VariantParams& v, double seconds) {
  return {{"job", job.name},
          {"variant", v.name},
          {"mode", std::string(to_string(v.mode))},
          {"kernel", std::string(to_string(v.kernel))},
          {"weight", std::string(to_string(v.weight))},
          {"depth", fmt::format("{}", v.depth)},
          {"spread", fmt::format("{}", v.spread)},
          {"order", fmt::format("{}", v.gauss.order)},
          {"tolerance", fmt::format("{}", v.adaptive.tolerance)},
          {"samples", fmt::format("{}", v.samples)},
          {"edges", fmt::format("{}", v.edges)},
          {"budget", fmt::format("{}", v.adaptive.budget)},
          {"compensation", std::string(to_string(v.clamp.compensation))},
          {"fade", v.clamp.fade ? "true" : "false"},
          {"render_seconds", fmt::format("{}", seconds)}};
}

}  // namespace

int contact_sheet_columns(std::size_t count) {
  if (count % 3 == 0) return 3;
  return static_cast<int>(std::ceil(std::sqrt(static_cast<double>(count))));
}

// The frames' files are independent (each written whole to a temporary and renamed), so they go
// out in parallel over the master's cores, the contact sheet beside them: zlib's deflate (in both
// the EXR's ZIP blocks and the PNG) was most of the master's time after the dispatch, while a
// run's workers sat idle (docs/farm.md, "The job's end"). Under `serve` the next job may already
// be rendering, and local workers then share the cores with these writes.
std::vector<std::string> write_images(const Job& job, const FarmRun& run,
                                      const Dispatcher& dispatcher, const std::string& dir) {
  const std::vector<const VariantParams*> variants = variants_to_render(job);
  std::vector<const TileBuffer*> sheet;
  std::vector<std::string> names;
  // The sheet is the variants' grid; the reference stands beside it as its own image.
  for (std::size_t i = 0; i < variants.size() && i < job.variants.size(); ++i) {
    sheet.push_back(&run.frames[i]);
    names.push_back(variants[i]->name);
  }
  const std::string sheet_path = dir + "/contact_sheet.png";
  // Task 0 writes the sheet, the largest file, first; task i > 0 frame i - 1.
  tbb::parallel_for(std::size_t{0}, variants.size() + 1, [&](std::size_t task) {
    // A SIGTERM while the images are written stops the run; every file written is whole.
    if (stop_requested)
      throw std::runtime_error("stopped by a signal while writing the images in " + dir);
    if (task == 0) {
      if (!sheet.empty() &&
          !write_contact_sheet(sheet_path, sheet, names, contact_sheet_columns(sheet.size())))
        spdlog::warn("{}: its panels are not named: the font {} could not be loaded", sheet_path,
                     contact_sheet_font());
      return;
    }
    const std::size_t i = task - 1;
    // The frame itself, not a copy: the tasks at once would otherwise hold a frame more each.
    const VariantParams& v = *variants[i];
    const std::string base = dir + "/" + v.name;
    write_exr(base + ".exr", run.frames[i], attributes(job, v, dispatcher.render_seconds(i)));
    write_png(base + ".png", run.frames[i]);
  });
  std::vector<std::string> paths;
  for (const VariantParams* v : variants) {
    paths.push_back(dir + "/" + v->name + ".exr");
    paths.push_back(dir + "/" + v->name + ".png");
  }
  if (!sheet.empty()) paths.push_back(sheet_path);
  return paths;
}

}  // namespace solidfarm
