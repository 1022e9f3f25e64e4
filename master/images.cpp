#include <cmath>
#include <stdexcept>

#include <fmt/core.h>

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

std::vector<std::string> write_images(const Job& job, const FarmRun& run,
                                      const Dispatcher& dispatcher, const std::string& dir) {
  const std::vector<const VariantParams*> variants = variants_to_render(job);
  std::vector<std::string> paths;
  std::vector<const TileBuffer*> sheet;
  for (std::size_t i = 0; i < variants.size(); ++i) {
    // A SIGTERM while the images are written stops the run; every file written is whole.
    if (stop_requested)
      throw std::runtime_error("stopped by a signal while writing the images in " + dir);
    const VariantParams& v = *variants[i];
    TileBuffer frame = run.frames[i];
    frame.seconds = dispatcher.render_seconds(i);
    const std::string base = dir + "/" + v.name;
    write_exr(base + ".exr", frame, attributes(job, v, frame.seconds));
    write_png(base + ".png", frame);
    paths.push_back(base + ".exr");
    paths.push_back(base + ".png");
    // The sheet is the variants' grid; the reference stands beside it as its own image.
    if (i < job.variants.size()) sheet.push_back(&run.frames[i]);
  }
  if (!sheet.empty()) {
    const std::string path = dir + "/contact_sheet.png";
    write_contact_sheet(path, sheet, contact_sheet_columns(sheet.size()));
    paths.push_back(path);
  }
  return paths;
}

}  // namespace solidfarm
