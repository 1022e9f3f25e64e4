// The embedded default's workers: real solidfarm-worker processes beside the master's own
// executable, connected to it over ZeroMQ exactly as remote ones are, and reaped at the end.
#pragma once

#include <sys/types.h>
#include <optional>
#include <string>
#include <vector>

#include "core/curve/curve.h"

namespace solidfarm {

/// The CURVE keys the local workers connect with: the master's public key and, per worker, a
/// pair made for it alone in this run (so that each has an identity of its own). They reach the
/// workers through their environment (kKeyEnvironment), which only the same user and root can
/// read, never through argv.
struct LocalKeys {
  std::string server_key;
  std::vector<KeyPair> workers;  ///< one per local worker
};

/// The name the master's allow-list gives local worker `i`'s key (0-based): "local-1", ...
std::string local_key_name(std::size_t i);

class LocalWorkers {
 public:
  /// Starts `count` workers of `threads` threads each, connecting to `endpoint`; with `keys`
  /// (`count` pairs), over CURVE with them.
  LocalWorkers(int count, int threads, const std::string& endpoint,
               const std::optional<LocalKeys>& keys = std::nullopt);
  /// Reaps them: waits briefly for those told goodbye, then SIGTERM, then SIGKILL.
  ~LocalWorkers();
  LocalWorkers(const LocalWorkers&) = delete;
  LocalWorkers& operator=(const LocalWorkers&) = delete;

  /// Collects the workers that have exited; returns how many still run.
  std::size_t running();
  /// Collects the workers that have exited; true when none is running any more.
  bool all_exited() { return running() == 0; }
  /// How the last worker to exit ended, for the message when all of them did.
  const std::string& last_exit() const { return last_exit_; }
  /// Waits up to `seconds` for every worker to exit by itself, then ends the rest.
  void reap(double seconds);

 private:
  std::vector<pid_t> running_;
  std::string last_exit_;
};

/// The solidfarm-worker executable beside the running one (/proc/self/exe).
std::string worker_executable();

}  // namespace solidfarm
