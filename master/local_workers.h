// The embedded default's workers: real solidfarm-worker processes beside the master's own
// executable, connected to it over ZeroMQ exactly as remote ones are, and reaped at the end.
#pragma once

#include <sys/types.h>
#include <functional>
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

/// The name the master's allow-list gives local worker `i`'s key or process (0-based):
/// "local-1", ...
std::string local_key_name(std::size_t i);

/// What the master does as each local worker starts, and before its pid is reaped (after which
/// any process may be given that pid): the embedded default admits the worker's process by its
/// pid (Farm::allow_process) and revokes it (docs/security.md "The embedded default").
struct ProcessGate {
  std::function<void(pid_t, const std::string& name)> admit;
  std::function<void(pid_t)> revoke;
};

class LocalWorkers {
 public:
  /// Starts `count` workers of `threads` threads each, connecting to `endpoint`; with `keys`
  /// (`count` pairs), over CURVE with them; with a `gate`, each admitted as it starts (named
  /// local_key_name(i)) and revoked before it is reaped.
  LocalWorkers(int count, int threads, const std::string& endpoint,
               const std::optional<LocalKeys>& keys = std::nullopt, ProcessGate gate = {});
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
  /// Revokes `pid` and reaps it (blocking unless `nohang`); true when it was reaped.
  bool collect(pid_t pid, bool nohang, int& status);

  ProcessGate gate_;
  std::vector<pid_t> running_;
  std::string last_exit_;
};

/// The embedded default's endpoint: a unix socket in a directory made for this run (mkdtemp,
/// mode 0700) under the first of $XDG_RUNTIME_DIR, $TMPDIR and /tmp that no other user can change
/// (this user's or root's, sticky if others may write it) and that keeps the socket's path within
/// the 107 characters a unix socket's name may have; removed with its contents at the end.
class PrivateSocket {
 public:
  PrivateSocket();
  ~PrivateSocket();
  PrivateSocket(const PrivateSocket&) = delete;
  PrivateSocket& operator=(const PrivateSocket&) = delete;
  /// ipc://DIR/master
  std::string endpoint() const { return "ipc://" + socket_; }

 private:
  std::string dir_, socket_;
};

/// The solidfarm-worker executable beside the running one (/proc/self/exe).
std::string worker_executable();

}  // namespace solidfarm
