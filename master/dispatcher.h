// The master's bookkeeping, without sockets: which tiles wait, which attempt of which tile each
// worker holds, the credit that bounds it, and each attempt's deadline. Every try at a tile is an
// Attempt with its own state and times, so a lost worker's tiles go back to the queue, a tile whose
// deadline passed is tried again elsewhere (the first result to arrive wins), and a late or
// duplicate result is recognised and dropped. docs/farm.md "Deadlines, credit and identities".
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/protocol/protocol.h"

namespace solidfarm {

/// One tile of one variant: what has to be rendered once.
struct Task {
  std::uint32_t variant = 0;
  std::uint32_t tile = 0;
  Rect rect;
  std::uint32_t attempts = 0;   ///< attempts dispatched so far
  /// Attempts in flight whose deadline has not passed: a task with one waits for it. Expired
  /// attempts stay in flight (their result still counts) but do not hold the tile back.
  std::uint32_t fresh = 0;
  bool done = false;
  bool restored = false;               ///< done by an earlier run (--resume): never dispatched
  /// Its seconds a pixel relative to its frame's mean, by the frames before it (1 unmeasured):
  /// set when its frame is ordered (order_by_estimate), used to size leases.
  double relative_cost = 1.0;
  std::vector<std::string> failed_on;  ///< peers that said they could not render it
  std::string last_failure;            ///< what the last of them said
  /// Since when every live worker is one of failed_on (the tile can go to none), or negative.
  double unplaceable_since = -1.0;
  std::vector<std::size_t> tries;      ///< its attempts (indices into the dispatcher's), in order
};

enum class AttemptState {
  in_flight,   ///< dispatched, no result yet
  done,        ///< its result was assembled into the frame
  lost,        ///< its worker died, left or could not be reached: the tile went back to the queue
  superseded,  ///< another attempt at the tile finished first; its result, if any, is dropped
  rejected,    ///< its result failed the checks, or the worker could not render it
};

/// The name report.json and the logs give a state.
const char* state_name(AttemptState state);

/// One try at one tile. Times are seconds since the run began, on the master's clock, except the
/// three durations the worker measured on its own clock.
struct Attempt {
  AttemptId id;
  std::size_t task = 0;
  std::size_t worker = 0;
  std::uint64_t lease = 0;  ///< the lease it went out in (1, 2, ...): one message, one unit of credit
  AttemptState state = AttemptState::in_flight;
  double dispatch = 0.0;        ///< the request left the master
  double deadline = 0.0;        ///< past it, the tile is dispatched again elsewhere
  bool expired = false;         ///< the deadline passed while it was in flight
  double receive = 0.0;         ///< the result arrived at the master
  double wait_seconds = 0.0;    ///< worker: queued before its render began
  double render_seconds = 0.0;  ///< worker: rendering, wall time
  double cpu_seconds = 0.0;     ///< worker: its render threads' CPU time for the tile
  double hold_seconds = 0.0;    ///< worker: from the request's arrival to the result's departure
  double started = 0.0;         ///< worker: its render's start on the worker's own steady clock
  long evaluations = 0;
  std::size_t bytes_sent = 0;      ///< request frames (and the job text, when it went with it)
  std::size_t bytes_received = 0;  ///< the result frame
  double master_seconds = 0.0;     ///< the master's own cost: decode, check, assemble, record

  /// Transit time both ways: what the worker did not account for.
  double network_seconds() const { return std::max(0.0, receive - dispatch - hold_seconds); }
  /// The render's start on the master's clock by this attempt alone, assuming its transit took
  /// as long each way; Dispatcher::render_start does better with the worker's clock.
  double symmetric_start() const { return dispatch + network_seconds() / 2 + wait_seconds; }
};

/// What the master knows of a connection, and what the connection merely says of itself.
struct Peer {
  std::string identity;  ///< the ROUTER's routing id: one connection, chosen by ZeroMQ
  /// Who it is, as far as the master can check: under CURVE the key's name in the allow-list (the
  /// ZAP User-Id); without CURVE, the connection itself. Blocklists and failures count by it.
  std::string name;
  std::string address;  ///< the connection's remote address (ZeroMQ's Peer-Address), or empty
};

struct WorkerRecord {
  std::string identity;  ///< the ROUTER's routing id
  std::string peer;      ///< Peer::name: the checked identity
  std::string address;
  std::string label;  ///< what the worker calls itself (host:pid): shown, never trusted
  std::string host;   ///< likewise
  std::uint32_t threads = 1;  ///< what it claims; its credit never exceeds threads + 1
  std::size_t credit = 2;     ///< what the master lets it hold (docs/farm.md)
  bool alive = true;
  bool has_job = false;           ///< the job text was sent on this connection
  double heard = 0.0;             ///< the last message from it
  double sent = 0.0;              ///< the last message to it
  std::vector<std::size_t> held;  ///< attempts dispatched to it and not yet answered
  std::size_t dispatched = 0;     ///< attempts ever dispatched to it (0: no attempt names it)
  long tiles_done = 0;
  std::vector<double> seconds_per_pixel;  ///< per variant, the slowest of its accepted tiles
  /// Per variant, the render seconds of its accepted tiles and their pixels weighted by each
  /// tile's relative cost (Task::relative_cost): their ratio is the variant's seconds a pixel of
  /// relative cost 1, which sizes its leases (the slowest tile sets deadlines).
  std::vector<double> rendered_seconds, rendered_pixels;
  std::string farewell;                   ///< why it is no longer alive
  /// Bounds on the offset of its steady clock from the master's (worker time minus master time),
  /// from every accepted result: no request arrived before it was sent (the offset is at most
  /// arrival - dispatch) and no result left after it was received (at least departure - receive).
  double clock_low = -std::numeric_limits<double>::infinity();
  double clock_high = std::numeric_limits<double>::infinity();

  /// Credit-based flow control: the most attempts it may hold.
  std::size_t capacity() const { return credit; }
};

/// A peer is blocklisted for the job after this many failed results; a tile that this many peers
/// could not render fails the job.
inline constexpr int kMaxFailures = 3;
/// A peer that said it cannot render a tile is not handed that tile again. A tile that every live
/// worker has said it cannot render, with none other joining for this long (longer than the
/// farm's silence limit, so that a worker that dropped out and comes back is waited for), fails
/// the job: with fewer than kMaxFailures workers there may be no third peer to ask.
inline constexpr double kUnplaceableSeconds = 5.0;
/// The most workers alive at once: a READY past it is refused, so that a flood of connections
/// cannot grow the master's records without bound.
inline constexpr std::size_t kMaxWorkers = 4096;
/// A worker's credit before it has returned anything: one lease rendering, one waiting.
inline constexpr std::size_t kInitialCredit = 2;
/// A lease (issue 15, docs/farm.md "Leases"): the tiles one message hands a worker, as many as
/// the best estimate says take about this long on it (each tile's cost: the variant's mean
/// seconds a pixel measured in this job, times the tile's pixels and its cost relative to its
/// frame in the frames before; before the variant has a measured tile, one tile), and never more
/// than kMaxLeaseTiles. Credit counts leases. 8 ms since the eighth session (4 ms before):
/// figure 8's Gauss frames then go in 0.21 messages a tile instead of 0.28, and the message path's
/// threads spend several ms less of the two cores. A bound of 31 tiles (what a frame of
/// kMaxMessagesPerFrame holds with the job text) was slower in an alternated A/B than 16: point
/// 35.1 against 33.2 ms, Gauss 176.6 against 174.8 (docs/farm.md "The eighth session").
inline constexpr double kLeaseSeconds = 0.008;
inline constexpr std::size_t kMaxLeaseTiles = 16;
/// The least a lease counts against credit (held_units): a worker of t threads holds at most
/// (t + 1) / kMinLeaseUnits leases. A half since leases became 8 ms (a quarter before): with a
/// quarter, a worker of one thread held 8 leases of figure 8's cheap point tiles, and the point
/// frames were slower (docs/farm.md "The eighth session").
inline constexpr double kMinLeaseUnits = 0.5;
/// A short lease's units are whole 64ths (held_units sums them exactly).
inline constexpr double kLeaseUnitSteps = 64.0;
/// An attempt's deadline: kDeadlineSlack times its expected time, and never less than this.
inline constexpr double kMinDeadlineSeconds = 5.0;
inline constexpr double kDeadlineSlack = 4.0;
/// Before any tile of a variant has come back, the job's own estimate stands in, and a deadline
/// from it is never more than this.
inline constexpr double kMaxFirstDeadlineSeconds = 120.0;
/// Once measured, a deadline is never more than this many times what the job's estimate gives
/// (nor less than kMaxFirstDeadlineSeconds): the estimate may be off by 10x (assign_lease), and a
/// peer's claimed times cannot grow deadlines past a hundred times it.
inline constexpr double kMaxDeadlineOverEstimate = 100.0;

class Dispatcher {
 public:
  /// The tasks of every variant (variants.size() of them, the reference last when present),
  /// `tiles` each, in dispatch order: variant by variant, row by row. `estimate_seconds_per_pixel`
  /// holds, per variant, the job's own estimate of a pixel's render time (before any is measured).
  /// `families` (empty, or one per variant) says which variants are alike enough (the same mode)
  /// that one's measured cost, scaled by the ratio of their estimates, sizes the other's first
  /// leases (borrowed_seconds_per_pixel); `views` (empty, or one per variant) which render through
  /// the same camera, so that one's tile costs order and weigh the other's (frames_before).
  Dispatcher(std::uint64_t job, const std::vector<double>& estimate_seconds_per_pixel,
             const std::vector<Rect>& tiles, std::vector<std::uint32_t> families = {},
             std::vector<std::uint32_t> views = {});

  /// A READY on a connection: a new worker, or the same connection again (its record is
  /// refreshed, or revived after a goodbye). Nothing the READY says identifies it: `peer` is what
  /// the master checked. A new worker takes the place of a gone one that never held a tile, so
  /// that connections coming and going (or READY and GOODBYE in turn) grow no list.
  std::size_t ready(const Peer& peer, const Ready& ready, double now);
  /// The live worker on this connection.
  std::optional<std::size_t> find(const std::string& identity) const;

  /// The next attempt for `worker` if it has credit and a tile waits; the attempt is in flight
  /// (a lease of one tile).
  std::optional<std::size_t> assign(std::size_t worker, double now);
  /// The next lease for `worker` if it has credit and a tile waits: up to `max_tiles` attempts,
  /// sized by kLeaseSeconds, all in flight. `units_elsewhere` and `tiles_elsewhere` are the units
  /// (held_units) and tiles the worker holds of other jobs on the farm: its credit bounds its
  /// leases of all jobs, and its tiles ahead of a new one set that one's deadline.
  std::vector<std::size_t> assign_lease(std::size_t worker, double now,
                                        double units_elsewhere = 0.0,
                                        std::size_t tiles_elsewhere = 0,
                                        std::size_t max_tiles = kMaxLeaseTiles);
  /// The credit `worker` uses: the leases it holds (at least one of whose tiles is unanswered),
  /// each one unit, except a lease planned short of kLeaseSeconds because its frame ran out of
  /// tiles or because it reached its tile bound, by a worker that has returned results, which
  /// counts its planned seconds over kLeaseSeconds, at least kMinLeaseUnits. So a frame's small
  /// last lease, or a lease of cheap tiles, does not stand for a whole unit of work, and the
  /// worker's next lease goes out before it runs dry. With `bound_leases_whole`, a lease short at
  /// its tile bound counts a whole unit: the credit a lease that opens a frame not yet ordered by
  /// its costs is held to (assign_lease).
  double held_units(std::size_t worker, bool bound_leases_whole = false) const;
  /// The units lease `lease` counts (held_units).
  double lease_units(std::uint64_t lease) const { return lease_units_.at(lease - 1); }
  /// Checks a result against the attempt it names. Returns the attempt, now done, or nothing with
  /// `why` saying why it is dropped (unknown, late, from another worker, wrong rectangle, or the
  /// `problem` the master's checks of its pixels found). A wrong rectangle or a problem rejects
  /// the attempt: the tile waits again, and the failure counts against the worker, not the job.
  std::optional<std::size_t> complete(std::size_t worker, const TileResult& result,
                                      std::string_view problem, double now, std::string& why);
  /// A done attempt's render start on the master's clock. Its worker's renders are placed by one
  /// offset between the two clocks, the middle of the bounds all its results set
  /// (WorkerRecord::clock_low, clock_high), so that they keep their order and spacing as the
  /// worker measured them; where the bounds contradict each other (a clock that drifts, or a
  /// worker that misreports), by the attempt's own symmetric_start(). Either way within what the
  /// attempt's own dispatch and receive allow.
  double render_start(const Attempt& attempt) const;
  /// The worker says it could not render the attempt: the tile waits again and the failure counts
  /// against the tile (kMaxFailures peers fail the job). False if it names no attempt it holds.
  bool fail(std::size_t worker, const TileFailed& failed, std::string& why);
  /// The worker is gone (silent, unreachable, said goodbye): every attempt it held is lost and its
  /// tile waits again, first in line. Going away is no failure of the worker's or the tiles'.
  void lose(std::size_t worker, const std::string& farewell);
  /// Attempts in flight past their deadline: each is marked expired, its worker's credit halves,
  /// and its tile waits again (for a worker that does not hold it). Returns them. Also fails the
  /// job when a tile has waited kUnplaceableSeconds for a worker that has not failed it.
  std::vector<std::size_t> expire(double now);
  /// Marks a tile done by an earlier run of the same job (--resume): it is never dispatched.
  void restore(std::size_t variant, std::size_t tile);

  /// Whether this peer (a checked name) is refused: its results failed kMaxFailures times.
  bool blocked(const std::string& peer) const;
  /// Why the job cannot finish (a tile failed on kMaxFailures peers); empty while it can.
  const std::string& failure() const { return failure_; }
  std::size_t tiles_restored() const { return restored_; }

  bool finished() const { return done_ == tasks_.size(); }
  /// Tiles that wait for a first dispatch, and those waiting to go out again.
  std::size_t undispatched() const {
    return tasks_.size() - restored_ - first_dispatches_ + retry_.size();
  }
  std::size_t tiles_done() const { return done_; }
  std::size_t tile_count() const { return tasks_.size(); }
  std::size_t alive() const;
  /// A frame's render time: what its accepted attempts spent rendering, summed over workers.
  double render_seconds(std::size_t variant) const;
  /// The seconds a pixel of `variant` is expected to take on `worker`: its own slowest tile of
  /// the variant, else the slowest any worker returned, else the job's estimate.
  double expected_seconds_per_pixel(std::size_t worker, std::size_t variant) const;
  /// The seconds a pixel of relative cost 1 of `variant`, by its accepted tiles on `worker`
  /// (their render seconds over their pixels weighted by their relative costs), else by every
  /// worker's; 0 while those weigh less than one whole tile of relative cost 1. So a frame whose
  /// first tile back is its dearest does not take every other tile for as dear, nor one whose
  /// first is a background tile every other for as cheap.
  double mean_seconds_per_pixel(std::size_t worker, std::size_t variant) const;
  /// For a variant with no measured tile: the nearest earlier variant of its family with one (else
  /// the nearest later), its mean_seconds_per_pixel scaled by the ratio of the two variants' job
  /// estimates; 0 when no variant of the family is measured. Figure 8's nine point frames are one
  /// family: without it, each frame's first leases were one tile each, and a worker went dry
  /// waiting for their round trips (docs/farm.md "Leases").
  double borrowed_seconds_per_pixel(std::size_t worker, std::size_t variant) const;
  /// The (at most 3) nearest frames before `frame` with its view: their measured tiles order its
  /// pending ones and weigh their costs (order_by_estimate). A frame of another camera shows
  /// other things in each tile: the stability job's horizon frame, ordered and weighted by the
  /// three frames before it (two inside the block), took a background tile for an average one and
  /// leased eight dear tiles by its 0.1 ms (docs/farm.md "What is left").
  std::vector<std::size_t> frames_before(std::size_t frame) const;
  /// Whether one of the (at most 3) frames before `frame` has every tile measured in this run (a
  /// restored tile has no cost), so that the order of its
  /// pending tiles (order_by_estimate) stands on a whole frame's costs. Only then may its first
  /// leases borrow a cost: a lease sized before that could take the frame's dear tiles in tile
  /// order (Farm.TilesGoOutDearestFirst).
  bool informed(std::size_t frame) const;
  /// A tile's relative cost as leases weigh it (never below 1e-3).
  static double relative_weight(const Task& t);

  const std::vector<Task>& tasks() const { return tasks_; }
  const std::vector<Attempt>& attempts() const { return attempts_; }
  std::vector<Attempt>& attempts() { return attempts_; }
  const std::vector<WorkerRecord>& workers() const { return workers_; }
  std::vector<WorkerRecord>& workers() { return workers_; }

 private:
  /// Starts an attempt at `task` on `worker` in lease `lease`, with its deadline.
  std::size_t start(std::size_t worker, std::size_t task, double now, std::size_t tiles_elsewhere,
                    std::uint64_t lease);
  /// The next task `worker` may take (a retry first, then the frames in order), taken off its
  /// queue; with `variant`, only one of that frame (a lease stays in its frame, so that the next
  /// frame is ordered by the measured costs of this one, and frames keep their own timings).
  std::optional<std::size_t> next_task(const WorkerRecord& w,
                                       std::optional<std::uint32_t> variant = std::nullopt);
  /// Takes the attempt off its worker's list, and off its task's fresh count if it was fresh.
  void release(std::size_t attempt);
  void reject(std::size_t attempt);
  /// The task waits again, first in line, unless it is done or a fresh attempt is in flight.
  void requeue(std::size_t task);
  /// Orders frame `frame`'s pending tiles by their estimated cost, dearest first: each tile's
  /// pixels times its seconds a pixel relative to its frame's mean, averaged over the tiles of the
  /// same index accepted in the (at most 3) frames before it; 1 where none was measured. Ties keep
  /// tile order. So no worker idles behind one dear tile at a frame's end.
  void order_by_estimate(std::size_t frame);
  /// The first task in `queue` that `worker` may take (dropping done and taken ones).
  /// The first task of `queue` the worker may take (of frame `variant` only, if given).
  std::optional<std::size_t> take(std::deque<std::size_t>& queue, const WorkerRecord& worker,
                                  std::optional<std::uint32_t> variant = std::nullopt);
  void count_worker_failure(std::size_t worker);
  void count_tile_failure(std::size_t worker, std::size_t task, const std::string& why);
  /// Whether `peer` said it cannot render the task.
  static bool has_failed(const Task& t, const std::string& peer);
  /// Fails the job on a tile no live worker will take for kUnplaceableSeconds (expire()).
  void fail_unplaceable(double now);

  std::uint64_t job_;
  std::vector<double> estimate_;  ///< per variant, the job's estimate of a pixel's seconds
  std::vector<double> slowest_;   ///< per variant, the slowest pixel any worker returned
  std::vector<std::uint32_t> family_;  ///< per variant, its family (borrowed_seconds_per_pixel)
  /// Per variant, its view (the camera it renders with): only frames of the same view order a
  /// frame's tiles and weigh their costs (frames_before). No views given: one for all.
  std::vector<std::uint32_t> view_;
  /// Per variant, the render seconds and pixels of every accepted tile (the farm's mean).
  std::vector<double> rendered_seconds_, rendered_pixels_;
  std::vector<Task> tasks_;
  std::vector<Attempt> attempts_;
  std::vector<WorkerRecord> workers_;

  /// Tiles that go out again (lost, expired, rejected, failed), first in line; done ones and
  /// ones with a fresh attempt are skipped.
  std::deque<std::size_t> retry_;
  double next_placement_check_ = 0.0;  ///< fail_unplaceable's next look, on the run's clock
  /// Per frame, its tiles not yet dispatched: in tile order until the frame opens (its first tile
  /// goes out), then dearest first (order_by_estimate). Done ones (--resume) are skipped.
  std::vector<std::deque<std::size_t>> pending_;
  std::vector<bool> opened_;
  /// Per frame, how many tiles of the frames before it had been measured when its pending tiles
  /// were last ordered: a frame opened before its predecessor's tiles came back (a lease can
  /// empty a frame at once) is ordered again as their costs arrive.
  std::vector<std::size_t> ordered_with_;
  std::size_t current_ = 0;  ///< the first frame with tiles not yet dispatched
  std::uint64_t leases_ = 0;  ///< leases handed out so far
  std::size_t first_dispatches_ = 0;  ///< tasks dispatched at least once
  std::vector<double> lease_units_;  ///< per lease (id - 1), the units it counts (held_units)
  std::vector<bool> lease_at_bound_;  ///< per lease (id - 1): short at its tile bound
  std::vector<std::vector<std::size_t>> done_in_frame_;  ///< accepted attempts, per frame
  std::size_t tiles_per_variant_;
  double tile_pixels_ = 0.0;  ///< the largest tile's pixels (mean_seconds_per_pixel's least sample)
  std::size_t done_ = 0;
  std::size_t restored_ = 0;
  std::vector<std::pair<std::string, int>> failures_;  ///< per peer; few peers fail
  std::string failure_;
};

}  // namespace solidfarm
