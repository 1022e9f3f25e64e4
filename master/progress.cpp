#include "master/progress.h"

#include <unistd.h>

#include <cstdio>

#include <fmt/core.h>
#include <spdlog/spdlog.h>

namespace solidfarm {
namespace {

// A terminal can take a redraw a few times a second; a log file wants a line every few seconds.
constexpr double kTerminalInterval = 0.25;
constexpr double kLogInterval = 5.0;

}  // namespace

Progress::Progress(std::size_t total) : total_(total), terminal_(isatty(STDERR_FILENO) != 0) {}

void Progress::update(std::size_t done, std::size_t alive, double now,
                      const std::string& endpoint) {
  endpoint_ = endpoint;
  if (alive > 0) alone_since_ = now;
  const double interval = terminal_ ? kTerminalInterval : kLogInterval;
  if (shown_ >= 0.0 && now - shown_ < interval) return;
  show(done, alive, now);
}

void Progress::finish(std::size_t alive, double now) {
  show(total_, alive, now);
  if (terminal_) std::fputc('\n', stderr);
}

void Progress::show(std::size_t done, std::size_t alive, double now) {
  shown_ = now;
  const double rate = now > 0.0 ? static_cast<double>(done) / now : 0.0;
  const double alone = alive == 0 ? now - alone_since_ : 0.0;
  // An ETA with no worker to meet it would be a promise nobody keeps.
  const std::string eta =
      done == total_ ? "done"
      : alone >= kNoWorkerSeconds
          ? fmt::format("no worker for {:.0f} s: waiting for workers to connect{}", alone,
                        endpoint_.empty() ? std::string() : " to " + endpoint_)
      : rate > 0.0 ? fmt::format("ETA {:.0f} s", static_cast<double>(total_ - done) / rate)
                   : "ETA unknown";
  const std::string line = fmt::format("{}/{} tiles, {:.1f} tiles/s, {} workers alive, {}", done,
                                       total_, rate, alive, eta);
  if (terminal_) {
    // \x1b[K clears what a longer previous line left behind.
    std::fprintf(stderr, "\r%s\x1b[K", line.c_str());
    std::fflush(stderr);
  } else {
    spdlog::info("{}", line);
  }
}

}  // namespace solidfarm
