// The worker's side of the farm (docs/farm.md): a DEALER that says READY, takes the job and tiles,
// hands them to the render thread, sends results and heartbeats, and reconnects with back-off when
// the master falls silent (the guide's Paranoid Pirate worker).
#pragma once

#include <atomic>
#include <string>

namespace solidfarm {

struct WorkerOptions {
  std::string connect;  ///< the master's endpoint, e.g. tcp://10.0.0.1:5555
  int threads = 1;      ///< the TBB arena's size, and the credit the worker asks for (+1)
  /// CURVE key folder: DIR/master.public (the master's key) and DIR/<key>.{public,secret} (this
  /// worker's pair, whose public key must be in the master's allow-list). Empty: no CURVE.
  std::string curve;
  std::string key = "worker";
  /// CURVE keys from the environment (the master's embedded local workers: kKeyEnvironment in
  /// master/local_workers.h) instead of a folder.
  bool keys_from_environment = false;
  /// The master is this process's parent (a master's local worker on a unix socket): every frame
  /// must come from the parent's pid under this user, by the kernel's credentials for the
  /// connection (libzmq's Peer-Address), or the worker leaves: a process that took the socket's
  /// place gets no render.
  bool master_is_parent = false;
};

/// Serves the master until it says goodbye (returns 0), `stop` becomes true (says goodbye itself,
/// returns 0), or it cannot serve: the job cannot be used, the master refused its key or
/// blocklisted it (returns 1, with the reason logged).
int run_worker(const WorkerOptions& options, const std::atomic<bool>& stop);

}  // namespace solidfarm
