// The farm as a service (docs/farm.md "The service"): the queue (queue.h) beside the farm's poll
// loop (master/farm.h). Jobs are submitted, wait in the queue by priority and submission order,
// come on the farm one after another (the next as soon as the one before has no tile left to hand
// out), and are finished off the poll loop's thread: their images and report written into the
// job's folder exactly as `run` writes them. `serve` runs it until a signal; `run` is the same
// service with an in-memory queue, its own local workers and one job.
#pragma once

#include <atomic>
#include <cstdint>
#include <future>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "master/farm.h"
#include "master/service/queue.h"

namespace solidfarm {

class LocalWorkers;

/// The most jobs on the farm at once: the next comes on only while fewer are.
inline constexpr std::size_t kMaxActiveJobs = 8;

/// serve's --max-job-memory by default: 4 GiB of frames (figure 8 at 1280 x 960 takes 209 MB).
inline constexpr std::size_t kDefaultMaxJobMemory = std::size_t{4} << 30;

struct ServiceOptions {
  FarmOptions farm;
  /// The service's folder: DIR/state.sqlite and DIR/jobs/ID/. Empty: an in-memory queue (run).
  std::string state;
  /// Draw the report's charts (seconds of matplotlib a job).
  bool charts = true;
  /// The embedded run: the one job's folder instead of DIR/jobs/ID, and whether the tiles an
  /// earlier run left there are kept.
  std::string run_out;
  bool run_resume = false;
  /// The most memory the frames of the jobs on the farm take together (frame_memory_bytes): a job
  /// waits in the queue while it would pass it, and one that alone would is refused (serve only).
  std::size_t max_job_memory = kDefaultMaxJobMemory;
};

/// What a finished job left: where, and the figures `run` prints.
struct Finished {
  std::int64_t id = 0;
  std::string dir;
  std::vector<std::string> images;
  std::string report;
  std::size_t frames = 0, workers = 0;
  double wall_seconds = 0.0;
};

class Service {
 public:
  explicit Service(const ServiceOptions& options);
  ~Service();
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;

  const std::string& endpoint() const { return farm_.endpoint(); }
  const std::string& server_key() const { return farm_.server_key(); }
  Farm& farm() { return farm_; }
  JobQueue& queue() { return queue_; }

  /// Queues a job file's text after checking it as `check` does and as the farm must (its size,
  /// its tile). Returns the id, or throws JobError / std::runtime_error with the reason.
  std::int64_t submit(const std::string& source, const std::string& origin,
                      const std::string& client, int priority);

  /// `serve`: runs until `stop`; then hands out no more tiles, keeps every finished one, waits
  /// for the jobs being finished, says goodbye to the workers.
  void serve(const std::atomic<bool>& stop);

  /// `run`: renders job `id` alone, on `local` workers (the embedded default; null with --bind),
  /// sending no tile before `quorum` have joined. Says goodbye to the workers when its tiles are
  /// done, then writes its images and report. Throws when it fails, is stopped or every local
  /// worker ends first. Returns the job, for finish_job() once the workers are reaped.
  std::unique_ptr<JobRun> run(std::int64_t id, LocalWorkers* local, const std::atomic<bool>& stop,
                              std::size_t quorum);

  /// The folder of job `id`'s outputs.
  std::string job_dir(std::int64_t id) const;

 private:
  struct Finishing;
  /// One turn of the farm (no tile out while fewer than `quorum` workers are alive) and of the
  /// service's own work: transfers, commits, ended jobs, the next job. Returns whether the
  /// quorum was met in the farm's turn (Farm::turn).
  bool step(std::size_t quorum);
  void activate();
  /// Why a job's frames alone pass max_job_memory, or empty when they fit.
  std::string too_large(const Job& job) const;
  void commit_written(JobRun& job);
  void end(std::unique_ptr<JobRun> job);
  void collect_finished(bool wait);
  void control(const Peer& peer, const Message& message);
  std::string status_json(std::int64_t id) const;
  /// Starts sending job `id`'s files to a client: checked and listed here, sent by
  /// pump_transfers a few chunks a turn.
  void send_files(const std::string& identity, std::int64_t id);
  /// Sends the transfers' next chunks, at most kTransferBytesPerTurn a turn in all, each only as
  /// fast as its client reads (a full queue waits for the next turn); a transfer whose client
  /// took nothing for kTransferStallSeconds, or went away, ends.
  void pump_transfers();
  struct Transfer;
  std::deque<std::unique_ptr<Transfer>> transfers_;
  void log_progress();

  ServiceOptions options_;
  JobQueue queue_;
  Farm farm_;
  bool single_ = false;  ///< run(): ended jobs are handed back, not finished here
  std::vector<std::unique_ptr<JobRun>> ended_;
  std::vector<std::unique_ptr<Finishing>> finishing_;
  double logged_ = 0.0;
  /// Whether the queue may hold a job that could come on the farm: set by whatever could make
  /// one (a submit, a job ending or cancelled, a worker joining, a start), cleared when the queue
  /// was asked and had none, so that a long queue is not read every turn of the loop.
  bool maybe_runnable_ = true;
  std::size_t workers_seen_ = 0;
};

/// Writes a finished job's images and report into its folder (the same for run and serve).
Finished finish_job(JobRun& job, const std::string& endpoint, std::size_t workers, bool charts);

}  // namespace solidfarm
