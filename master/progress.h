// Progress on stderr: tiles done of total, tiles a second, workers alive, ETA. A live line that
// rewrites itself on a terminal; a log line every few seconds otherwise (logs, CI, tests).
#pragma once

#include <cstddef>

namespace solidfarm {

class Progress {
 public:
  explicit Progress(std::size_t total);
  /// Shows the state at `now` (seconds since the run began) if it is time to.
  void update(std::size_t done, std::size_t alive, double now);
  /// The last line, and a newline after the live one.
  void finish(std::size_t alive, double now);

 private:
  void show(std::size_t done, std::size_t alive, double now);

  std::size_t total_;
  bool terminal_;
  double shown_ = -1.0;
};

}  // namespace solidfarm
