// SIGTERM and SIGINT as a flag that a poll loop reads: the master and the worker stop the same way.
#pragma once

#include <signal.h>

#include <atomic>

namespace solidfarm {

/// Set by SIGTERM or SIGINT once install_stop_handlers() has run.
inline std::atomic<bool> stop_requested{false};
static_assert(std::atomic<bool>::is_always_lock_free, "the signal handler stores into it");

extern "C" inline void on_stop_signal(int) {
  stop_requested = true;
}

/// Without SA_RESTART, so that a blocking poll returns at once and the loop can say goodbye.
inline void install_stop_handlers() {
  struct sigaction action {};
  action.sa_handler = on_stop_signal;
  sigemptyset(&action.sa_mask);
  sigaction(SIGTERM, &action, nullptr);
  sigaction(SIGINT, &action, nullptr);
}

}  // namespace solidfarm
