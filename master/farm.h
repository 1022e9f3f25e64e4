// The master's side of the farm (docs/farm.md): a ROUTER that takes READY from workers, sends each
// a job's text once and then that job's tiles within its credit, assembles results into frames,
// heartbeats both ways and re-dispatches the tiles of a worker that dies or leaves. Several jobs
// may be on the farm at once (the service's queue puts them there, master/service/): a worker's
// credit counts what it holds of all of them, and the jobs are served in the order they were put
// on the farm, so a worker takes the next job's tiles as soon as the one before has none left to
// hand out. One thread, one poll loop; the bookkeeping of each job is its own Dispatcher.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <zmq.hpp>

#include "core/curve/curve.h"
#include "core/job/job.h"
#include "core/render/render.h"
#include "master/dispatcher.h"

namespace solidfarm {

class Checkpoint;
class ZapHandler;

/// How the master guards its endpoint (docs/security.md).
struct FarmOptions {
  std::string endpoint = "tcp://127.0.0.1:*";
  /// CURVE keys: DIR/master.{public,secret}, the workers' allow-list DIR/allowed/*.public and the
  /// clients' DIR/clients/*.public. Empty: none, allowed only on loopback or with `insecure`.
  std::string curve;
  /// Public keys admitted besides the allow-list, named local-1, local-2, ...: the per-run keys
  /// of the workers this master starts itself.
  std::vector<std::string> local_keys;
  /// Without `curve`, on an ipc endpoint: admit only the processes in `started_processes`, by the
  /// kernel's credentials for each connection (the embedded default, docs/security.md).
  bool started_processes_only = false;
  /// With `started_processes_only`: the processes (pid, name) admitted before the socket is bound,
  /// so that no connection can predate them (a connection's credentials are its connect's).
  std::vector<std::pair<pid_t, std::string>> started_processes;
  /// Serve a non-loopback endpoint without keys (warned about).
  bool insecure = false;
  /// The largest tile, in pixels, of any job this farm will serve: it bounds what a worker may
  /// send (ZMQ_MAXMSGSIZE).
  long max_tile_pixels = 64 * 64;
  /// Whether clients may send a job (a Submit is up to kMaxJobSourceBytes): the service's.
  bool accept_submits = false;
  /// The most tiles in one lease (1: a message a tile, as before leases).
  std::size_t max_lease_tiles = kMaxLeaseTiles;
};

/// The variants a job renders, in the order the protocol numbers them: the reference last.
std::vector<const VariantParams*> variants_to_render(const Job& job);

/// The most texture evaluations one pixel of the variant may cost (docs/jobs.md): `check`'s
/// estimate and the first deadlines both start from it. With `edges`, the larger of the filter's
/// and an edge pixel's edges^2.
double worst_evaluations_a_pixel(const VariantParams& v);
/// The same for the variant's filter alone, its edge pixels left out.
double worst_filter_evaluations(const VariantParams& v);

/// The job's own estimate of a pixel's render time per variant, for deadlines before any tile of
/// it has come back (docs/farm.md "Deadlines").
std::vector<double> estimate_seconds_per_pixel(const std::vector<const VariantParams*>& variants);
/// Per variant, its family for the first leases' sizes (Dispatcher::borrowed_seconds_per_pixel):
/// its mode, so that a frame's first leases borrow the cost of a measured frame of the same mode,
/// scaled by the ratio of their estimates. The estimates are evaluation counts for point, clamping,
/// Gauss (n^3, n^2 on a flat pixel kernel, 7 for Radon) and supersampling, so the ratio holds
/// there. For adaptive and octave they are budgets, an upper bound that two frames of one budget
/// can fall short of 500 times apart (jobs/stability.toml), so each adaptive or octave variant is a
/// family of its own: nothing is borrowed, and its first leases are a tile each until its own
/// tiles are back (docs/farm.md "Leases").
std::vector<std::uint32_t> lease_families(const std::vector<const VariantParams*>& variants);
/// Per variant, its view: variants that render through the same camera (their own
/// `[variant.camera]` or the job's) share one, and only frames of one view order each other's tiles
/// (Dispatcher::frames_before).
std::vector<std::uint32_t> lease_views(const Job& job,
                                       const std::vector<const VariantParams*>& variants);

/// What a finished job hands to the images and the report.
struct FarmRun {
  std::vector<TileBuffer> frames;                    ///< one per variants_to_render()
  std::vector<double> first_dispatch, last_receive;  ///< per frame, seconds since the job began
  double wall_seconds = 0.0;
  /// ZeroMQ messages and the protocol messages (frames) in them: leases sent (each with its
  /// tile requests, and the job text the first time), and messages received holding results.
  std::size_t messages_sent = 0, requests_sent = 0;
  std::size_t messages_received = 0, results_received = 0;
  std::uint64_t last_message = 0;  ///< the farm's serial of the last message a result came in
};

/// What a job's frames take of the master's memory while it runs: every frame whole, RGB floats, a
/// 32-bit evaluation count and a flag byte a pixel (17 bytes). `check` prints it; a service
/// admits a job only while its jobs on the farm together stay within --max-job-memory.
std::size_t frame_memory_bytes(const Job& job);

/// One job on the farm, from its first tile to its last: its tasks and attempts, its frames, its
/// checkpoint files. Times in its Dispatcher and FarmRun are seconds since `start`.
struct JobRun {
  /// Everything of the job but the farm's own state; `out` is its folder (checkpoints in
  /// out/tiles), and with `resume` the tiles found there are kept (checked) and not rendered.
  JobRun(std::int64_t id, Job job, std::string out, bool resume);
  ~JobRun();

  std::int64_t id = 0;  ///< the queue's id
  Job job;
  std::vector<const VariantParams*> variants;
  std::uint64_t hash = 0;
  std::string job_frame;  ///< the encoded JobText
  Dispatcher dispatcher;
  FarmRun run;
  std::string out;
  std::unique_ptr<Checkpoint> checkpoint;
  std::chrono::steady_clock::time_point start;  ///< when it came on the farm
  std::string failure;  ///< why it cannot finish; empty while it can

  bool finished() const { return dispatcher.finished(); }
  /// Whether a tile of it waits for a worker (none in flight that is fresh).
  bool has_waiting() const;
  mutable std::size_t done_before_ = 0;  ///< has_waiting: every task before it is done
  double now() const;
};

/// What the farm knows of one connected worker, across jobs.
struct FarmWorker {
  Peer peer;
  Ready ready;
  bool alive = true;
  /// False once a send to it failed (gone, or not reading): nothing more is sent to it, and it is
  /// lost at the next turn, after the messages it sent before it went are read (ZeroMQ delivers a
  /// gone peer's queued messages): a worker that dies right after sending results keeps them.
  bool reachable = true;
  double heard = 0.0, sent = 0.0;  ///< the farm's clock
  std::size_t credit = kInitialCredit;  ///< carried into each job it joins
  std::int64_t last_job = 0;            ///< the job of its last dispatched tile
  double last_result = 0.0;             ///< when its last result arrived
  std::uint64_t jobs_served = 0;        ///< jobs it has been sent tiles of
};

/// A job's boundary on a worker: from its last result of one job to its first tile of the next
/// (0 when the next job's tile went out while it was still busy): the "idle gap".
struct Boundary {
  std::string worker;
  std::int64_t from = 0, to = 0;
  double gap_seconds = 0.0;
};

class Farm {
 public:
  /// Binds the ROUTER. Throws std::runtime_error for a non-loopback endpoint with neither
  /// `curve` nor `insecure`, or an endpoint that cannot be bound.
  explicit Farm(const FarmOptions& options);
  ~Farm();

  /// The endpoint actually bound.
  const std::string& endpoint() const { return endpoint_; }
  /// The public key the master serves CURVE with (empty without CURVE): local workers need it.
  const std::string& server_key() const { return server_key_; }
  /// Peers the ZAP handler refused (0 without CURVE).
  std::size_t refused_peers() const;
  /// With `started_processes_only`: admits process `pid` (one of FarmOptions::started_processes)
  /// no more; call it before the child is reaped, after which its pid may be any process's.
  void revoke_process(pid_t pid);

  /// Puts a job on the farm, after those already on it; every live worker joins it.
  JobRun& add(std::unique_ptr<JobRun> job);
  /// Takes a job off the farm at once (cancelled): no tile of it goes out any more, and its late
  /// results are dropped. Returns it, or nothing if it is not on the farm.
  std::unique_ptr<JobRun> remove(std::int64_t id);
  /// The jobs whose tiles are all assembled, or that failed: taken off the farm.
  std::vector<std::unique_ptr<JobRun>> take_ended();
  const std::vector<std::unique_ptr<JobRun>>& jobs() const { return jobs_; }

  /// A client's message (Submit or Request) and who sent it, for the service to answer with
  /// answer(); without a handler, clients are told this master takes none.
  using ControlHandler = std::function<void(const Peer&, const Message&)>;
  void on_control(ControlHandler handler) { control_ = std::move(handler); }
  /// Sends a frame to a client (the identity of a Peer given to the handler).
  bool answer(const std::string& identity, const std::string& frame);
  /// The same, telling a full queue to the client (it reads slower than we send: try again
  /// later) from a client that is gone.
  enum class Offer { sent, full, gone };
  Offer offer(const std::string& identity, const std::string& frame);

  /// One turn of the loop: waits up to `slice` for messages, answers them, finds the silent
  /// workers and the expired attempts, dispatches within credit, heartbeats. No tile goes out
  /// while fewer than `quorum` workers are alive, counted after this turn's messages, so that the
  /// READY that meets a quorum gets its tiles in the same turn. Returns whether the quorum was
  /// met (and so tiles may have gone out), whatever workers the turn lost afterwards.
  bool turn(std::chrono::milliseconds slice, std::size_t quorum = 0);
  /// Goodbye to every live worker (LINGER raised so that it leaves).
  void say_goodbye(const std::string& reason);

  std::size_t alive() const;
  const std::vector<FarmWorker>& workers() const { return workers_; }
  /// The job boundaries seen so far on each worker.
  const std::vector<Boundary>& boundaries() const { return boundaries_; }
  /// Seconds since the farm was made.
  double now() const;

 private:
  void receive();
  /// One message of a frame, decoded here.
  void handle(const Peer& sender, std::string_view bytes);
  void accept(JobRun& job, std::size_t worker, const TileResult& result, std::string_view bytes,
              std::chrono::steady_clock::time_point cost_start);
  Peer peer_of(const std::string& identity, const zmq::message_t& payload);
  /// Whether `bytes` start a message of another protocol version; if so the peer is told with a
  /// refusing goodbye (a version 1 peer in its own schema), and it is logged.
  bool warn_other_version(const Peer& peer, std::string_view bytes);
  std::optional<std::size_t> find(const std::string& identity) const;
  JobRun* job_of(std::uint64_t hash);
  void join(JobRun& job, const FarmWorker& worker);
  void dispatch();
  void keep_alive();
  /// The worker is gone from every job: its tiles wait again.
  void lose(std::size_t worker, const std::string& farewell);
  void retire_if_blocked(JobRun& job, std::size_t job_worker);
  /// One frame of one or more messages (a lease) to a worker; false, and the worker lost, if it
  /// cannot take it.
  bool send(std::size_t worker, const std::string& frame);
  void send_to(const std::string& identity, const std::string& frame);
  bool is_client(const Peer& peer) const;

  FarmOptions options_;
  std::size_t connections_ = 0;  ///< connections seen, to name peers without CURVE
  /// A turn of the loop reads at most this many messages, and answers at most this many control
  /// requests, at most kMaxRequestsPerPeerPerTurn of one connection (the others: kServiceBusy).
  static constexpr std::size_t kMaxMessagesPerTurn = 64, kMaxRequestsPerTurn = 64,
                               kMaxRequestsPerPeerPerTurn = 2;
  std::size_t requests_this_turn_ = 0;
  std::map<std::string, std::size_t> requests_by_peer_;  ///< this turn's, by routing id
  /// Without CURVE, the names given to the last kMaxWorkers connections (routing id, name).
  std::deque<std::pair<std::string, std::string>> connection_names_;
  std::uint64_t messages_ = 0;   ///< ZeroMQ messages received, a serial for FarmRun's counts
  zmq::context_t context_{1};
  std::unique_ptr<ZapHandler> zap_;  ///< before the router: it must answer the router's first peer
  bool admits_processes_ = false;    ///< zap_ admits started processes, not keys
  zmq::socket_t router_;
  std::string endpoint_;
  std::string server_key_;
  std::vector<std::unique_ptr<JobRun>> jobs_;
  std::vector<FarmWorker> workers_;
  std::vector<std::string> refused_;  ///< peers blocklisted by a job: refused by the farm
  std::vector<Boundary> boundaries_;
  ControlHandler control_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace solidfarm
