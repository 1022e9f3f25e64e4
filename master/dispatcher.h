// The master's bookkeeping, without sockets: which tiles wait, which attempt of which tile each
// worker holds, and the credit that bounds it (a worker holds at most threads + 1 tiles). Every
// try at a tile is an Attempt with its own state and times, so a lost worker's tiles go back to
// the queue and a late result is recognised and dropped.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/protocol/protocol.h"

namespace solidfarm {

/// One tile of one variant: what has to be rendered once.
struct Task {
  std::uint32_t variant = 0;
  std::uint32_t tile = 0;
  Rect rect;
  std::uint32_t attempts = 0;  ///< attempts dispatched so far
  bool done = false;
  bool restored = false;               ///< done by an earlier run (--resume): never dispatched
  std::vector<std::string> failed_on;  ///< labels of the workers whose attempts at it failed
};

enum class AttemptState {
  in_flight,  ///< dispatched, no result yet
  done,       ///< its result was assembled into the frame
  lost,       ///< its worker died, left or could not be reached: the tile went back to the queue
};

/// One try at one tile. Times are seconds since the run began, on the master's clock, except the
/// three durations the worker measured on its own clock.
struct Attempt {
  AttemptId id;
  std::size_t task = 0;
  std::size_t worker = 0;
  AttemptState state = AttemptState::in_flight;
  double dispatch = 0.0;        ///< the request left the master
  double receive = 0.0;         ///< the result arrived at the master
  double wait_seconds = 0.0;    ///< worker: queued before its render began
  double render_seconds = 0.0;  ///< worker: rendering
  double hold_seconds = 0.0;    ///< worker: from the request's arrival to the result's departure
  long evaluations = 0;
  std::size_t bytes_sent = 0;      ///< request frames (and the job text, when it went with it)
  std::size_t bytes_received = 0;  ///< the result frame
  double master_seconds = 0.0;     ///< the master's own cost: decode, check, assemble, record

  /// Transit time both ways: what the worker did not account for.
  double network_seconds() const { return std::max(0.0, receive - dispatch - hold_seconds); }
  /// The render's start and end on the master's clock, assuming symmetric transit.
  double start() const { return dispatch + network_seconds() / 2 + wait_seconds; }
  double end() const { return start() + render_seconds; }
};

struct WorkerRecord {
  std::string identity;  ///< the ROUTER's routing id
  std::string label;     ///< what the worker calls itself (host:pid)
  std::string host;
  std::uint32_t threads = 1;
  bool alive = true;
  bool has_job = false;           ///< the job text was sent on this connection
  double heard = 0.0;             ///< the last message from it
  double sent = 0.0;              ///< the last message to it
  std::vector<std::size_t> held;  ///< attempts in flight on it
  long tiles_done = 0;
  std::string farewell;  ///< why it is no longer alive

  /// Credit-based flow control: the most tiles it may hold.
  std::size_t capacity() const { return static_cast<std::size_t>(threads) + 1; }
};

/// A worker is blocklisted for the job after this many failures; a tile that failed on this many
/// workers fails the job.
inline constexpr int kMaxFailures = 3;

class Dispatcher {
 public:
  /// The tasks of every variant (variants.size() of them, the reference last when present),
  /// `tiles` each, in dispatch order: variant by variant, row by row.
  Dispatcher(std::uint64_t job, std::size_t variants, const std::vector<Rect>& tiles);

  /// A READY from `identity`: a new worker, or the same one again (its record is refreshed).
  /// A new identity with the label of a live worker replaces it: that worker reconnected.
  std::size_t ready(const std::string& identity, const Ready& ready, double now);
  /// The live worker with this routing id.
  std::optional<std::size_t> find(const std::string& identity) const;

  /// The next attempt for `worker` if it has credit and a tile waits; the attempt is in flight.
  std::optional<std::size_t> assign(std::size_t worker, double now);
  /// Checks a result against the attempt it names. Returns the attempt, now done, or nothing with
  /// `why` saying why it is dropped (unknown, late, from another worker, wrong rectangle).
  std::optional<std::size_t> complete(std::size_t worker, const TileResult& result, double now,
                                      std::string& why);
  /// The worker is gone: every attempt it held is lost and its tile waits again, first in line.
  /// `failed` counts it against the worker and its tiles (silence, unreachable); a goodbye, which
  /// gives the tiles back on purpose, does not.
  void lose(std::size_t worker, const std::string& farewell, bool failed = true);
  /// Marks a tile done by an earlier run of the same job (--resume): it is never dispatched.
  void restore(std::size_t variant, std::size_t tile);

  /// Whether workers with this label are refused: their attempts failed kMaxFailures times.
  bool blocked(const std::string& label) const;
  /// Why the job cannot finish (a tile failed on kMaxFailures workers); empty while it can.
  const std::string& failure() const { return failure_; }
  std::size_t tiles_restored() const { return restored_; }

  bool finished() const { return done_ == tasks_.size(); }
  std::size_t tiles_done() const { return done_; }
  std::size_t tile_count() const { return tasks_.size(); }
  std::size_t alive() const;
  /// A frame's render time: what its accepted attempts spent rendering, summed over workers.
  double render_seconds(std::size_t variant) const;

  const std::vector<Task>& tasks() const { return tasks_; }
  const std::vector<Attempt>& attempts() const { return attempts_; }
  std::vector<Attempt>& attempts() { return attempts_; }
  const std::vector<WorkerRecord>& workers() const { return workers_; }
  std::vector<WorkerRecord>& workers() { return workers_; }

 private:
  std::uint64_t job_;
  std::vector<Task> tasks_;
  std::vector<Attempt> attempts_;
  std::vector<WorkerRecord> workers_;
  void count_worker_failure(std::size_t worker);
  void count_tile_failure(std::size_t worker, std::size_t task, const std::string& why);

  std::deque<std::size_t> queue_;  ///< tasks waiting for a worker
  std::size_t tiles_per_variant_;
  std::size_t done_ = 0;
  std::size_t restored_ = 0;
  std::vector<std::pair<std::string, int>> failures_;  ///< per worker label; few workers fail
  std::string failure_;
};

}  // namespace solidfarm
