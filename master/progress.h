// Progress on stderr: tiles done of total, tiles a second, workers alive, ETA. A live line that
// rewrites itself on a terminal; a log line every few seconds otherwise (logs, CI, tests).
#pragma once

#include <cstddef>
#include <string>

namespace solidfarm {

/// How long the master may be without any worker before the progress line says so.
inline constexpr double kNoWorkerSeconds = 5.0;

class Progress {
 public:
  explicit Progress(std::size_t total);
  /// Shows the state at `now` (seconds since the run began) if it is time to. With no worker
  /// alive for kNoWorkerSeconds, it says so, and where workers should connect, instead of an ETA.
  void update(std::size_t done, std::size_t alive, double now, const std::string& endpoint = {});
  /// The last line, and a newline after the live one.
  void finish(std::size_t alive, double now);

 private:
  void show(std::size_t done, std::size_t alive, double now);

  std::size_t total_;
  std::string endpoint_;
  double alone_since_ = 0.0;  ///< when the last worker went, while none is alive
  bool terminal_;
  double shown_ = -1.0;
};

}  // namespace solidfarm
