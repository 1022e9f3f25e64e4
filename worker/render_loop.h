// The worker's render thread: takes jobs and tile requests from the socket thread, renders tiles
// on its own TBB arena, and hands encoded results back. Neither it nor any TBB thread touches a
// socket: the hand-off is two mutex-guarded queues and an eventfd that wakes the socket's poll.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/protocol/protocol.h"

namespace solidfarm {

/// What the render thread hands back: an encoded message for the master, or why it cannot go on.
struct RenderOutcome {
  std::uint64_t session = 0;  ///< the connection the request came on; stale ones are dropped
  /// An encoded TileResult, or a TileFailed when the renderer threw on the tile (the worker goes
  /// on: one tile it cannot render is the tile's problem, not the worker's).
  std::string message;
  std::string error;  ///< the worker cannot go on: a job that does not parse
};

/// A worker of a service renders job after job, and the tiles of two or three may interleave at a
/// job boundary: it keeps this many prepared scenes (by job hash) so that they are not rebuilt,
/// and the texts of kMaxKeptJobTexts jobs (more than the service has on the farm at once).
inline constexpr std::size_t kMaxPreparedJobs = 4;
inline constexpr std::size_t kMaxKeptJobTexts = 32;
/// What the worker's socket and render threads each touch of their heaps before READY
/// (prefault_heap): about what figure 8's frames fault in otherwise (370 pages in each thread, at
/// tile 32, measured with two leases of 16 tiles and their encodings; not measured again since
/// a worker may hold four such leases of point tiles), with room. A page fault costs this VM
/// several microseconds: 8 MB (with an octave variant then in the warm-up) cost figure 8's whole
/// run 44 ms more of start-up for the same dispatch (docs/farm.md "Speed").
inline constexpr std::size_t kPrefaultHeapBytes = std::size_t(2) << 20;
/// A finished tile waits at most this long for the tiles after it, so that a lease's results go
/// back in few messages (one wake-up of the socket thread and one send for several): the render
/// thread wakes the socket thread when a lease's last tile is done (the master then has the
/// lease's credit back while the next lease renders), or when the oldest result waiting would pass
/// this bound before the next tile could finish (judged by the last tile's time). With nothing
/// queued in the middle of a lease (the socket thread still queueing its messages) it waits for the
/// rest up to this bound; with nothing queued otherwise (a reconnect dropped the queue) it hands
/// over at once. 10 ms since leases became 8 ms (docs/farm.md "The eighth session"), so that a
/// lease's results still go back in one message.
inline constexpr double kMaxResultHoldSeconds = 0.010;

/// The job the render thread renders once at its start (RenderLoop::wait_until_warm): a marble box
/// on a turbulent plane, 8 x 8 pixels of which it renders 8, a variant of each kind of path the
/// renderer has (point, Gauss on K_surf and on K_ray, adaptive, the pixel kernel, supersampling),
/// so that the code of each is paged in and Embree's and TBB's one-time set-up is done: about 4 ms.
/// Not the octave mode: its colour map's series (built once a process, 8 ms) would cost every
/// worker three times the rest at its start, for jobs that mostly have no octave variant; the
/// first octave tile a worker renders pays it.
extern const char kWarmUpJob[];

class RenderLoop {
 public:
  /// Starts the render thread with an arena of `threads` threads, holding finished tiles back at
  /// most `hold_seconds` (kMaxResultHoldSeconds; a test may lengthen it so that its timing cannot
  /// decide what it checks).
  explicit RenderLoop(int threads, double hold_seconds = kMaxResultHoldSeconds);
  /// Stops after the tile in progress and joins the thread; queued requests are dropped.
  ~RenderLoop();
  /// Waits until the render thread has warmed up (kWarmUpJob), and returns what went wrong there,
  /// or empty. A worker says READY only after it: the one-time costs of a process's first render
  /// (Embree's and TBB's set-up, the renderer's code and tables paged in: 3-5 ms on the project's
  /// machine, against 0.2 ms for a job's scene once warm) are then paid before any lease waits on
  /// them, not by the first job's first tiles.
  std::string wait_until_warm();
  RenderLoop(const RenderLoop&) = delete;
  RenderLoop& operator=(const RenderLoop&) = delete;

  /// Queues a job; the tiles after it are rendered with its Renderer (one per job hash).
  void submit(std::uint64_t session, JobText job);
  /// Queues a tile request that arrived at `arrived`; `ends_lease` when it was the last tile
  /// request of its frame (a lease's last tile): its result goes back at once with the lease's
  /// others.
  void submit(std::uint64_t session, const TileRequest& request,
              std::chrono::steady_clock::time_point arrived, bool ends_lease = true);
  /// Drops every queued request of sessions before `session` (the connection was replaced).
  void forget_before(std::uint64_t session);
  /// The outcomes finished since the last call, oldest first; clears the wake-up.
  std::vector<RenderOutcome> take_finished();
  /// Readable while outcomes wait to be taken: poll it beside the socket.
  int wake_fd() const { return wake_fd_; }

 private:
  struct Item;
  struct Loaded;
  struct Held;
  class ThreadClocks;
  void run();
  /// The loop itself: the warm-up, then request after request (render thread, in its arena).
  void serve();
  /// Renders every variant of kWarmUpJob once and forgets it (render thread, in its arena).
  static std::string warm_up();
  Held process(Item& item);
  /// Encodes the held results, each with its hold until now, hands them to the socket thread
  /// and wakes it (render thread).
  void release_held();

  int threads_;
  double hold_seconds_;
  int wake_fd_ = -1;
  mutable std::mutex mutex_;
  std::condition_variable wanted_;
  std::deque<Item> queue_;
  std::vector<RenderOutcome> finished_;  ///< encoded, for the socket thread to send
  bool stopping_ = false;
  bool warm_ = false;
  std::string warm_up_error_;
  std::condition_variable warmed_;
  /// Finished tiles the render thread holds back for the tiles after them (kMaxResultHoldSeconds),
  /// not yet encoded: a result's hold_seconds is its wait up to the hand-over, which is when it
  /// leaves (render thread only).
  std::vector<Held> held_;
  std::chrono::steady_clock::time_point oldest_;  ///< when the oldest of held_ finished
  /// The prepared jobs (parsed, scene built), most recently used first, at most
  /// kMaxPreparedJobs; and the texts of more, to prepare again after an eviction. Both are
  /// touched by the render thread only.
  std::deque<std::unique_ptr<Loaded>> loaded_;
  std::deque<JobText> texts_;
  const Loaded* prepared(std::uint64_t hash, std::string& error);
  ThreadClocks* clocks_ = nullptr;  ///< the render arena's threads' CPU clocks (render thread)
  /// When the last tile's render ended (its clocks were read just after), and whether the loop
  /// has done nothing since but take the next request from the queue: then the next tile's span,
  /// wall and CPU, starts there, without reading the clocks again (render thread; process()).
  std::chrono::steady_clock::time_point last_end_;
  bool back_to_back_ = false;
  std::thread thread_;
};

}  // namespace solidfarm
