// The service's queue (docs/farm.md "The service"): every job submitted to a `serve`, its TOML
// text, priority, state and times, and which of its tiles are done, in one SQLite database
// (DIR/state.sqlite; WAL, every change one transaction). The tiles' pixels stay in their
// checkpoint files (master/checkpoint.h); this file says which tiles a restart may trust.
// Read back, the database is no more trusted than a peer: every row is checked.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

struct sqlite3;

namespace solidfarm {

enum class JobState { queued, running, done, failed, cancelled };

/// "queued", "running", ...: the names status, the database and docs/farm.md use.
const char* job_state_name(JobState state);
std::optional<JobState> parse_job_state(std::string_view name);
/// Done, failed or cancelled: the job will not change again.
inline bool is_final(JobState s) { return s != JobState::queued && s != JobState::running; }

struct QueuedJob {
  std::int64_t id = 0;
  std::string name;    ///< the job file's own name
  std::string origin;  ///< the file the client submitted, as it said: shown only
  std::string client;  ///< who submitted it (the checked identity)
  std::string source;  ///< the TOML text
  std::uint64_t hash = 0;
  int priority = 0;
  JobState state = JobState::queued;
  double submitted = 0.0, started = 0.0, finished = 0.0;  ///< Unix seconds; 0 if not yet
  std::string error;
  long tiles = 0;       ///< every tile of every frame
  long tiles_done = 0;  ///< those the database records as done
};

using TileKey = std::pair<std::uint32_t, std::uint32_t>;  ///< (variant, tile)

class JobQueue {
 public:
  /// Opens (creating) the database at `path`; ":memory:" keeps it in this process only (the
  /// embedded `run`). Throws std::runtime_error with the path and SQLite's reason.
  explicit JobQueue(const std::string& path);
  ~JobQueue();
  JobQueue(const JobQueue&) = delete;
  JobQueue& operator=(const JobQueue&) = delete;

  /// Queues a job; returns its id (1, 2, ...; never reused).
  std::int64_t add(const std::string& name, const std::string& origin, const std::string& client,
                   const std::string& source, std::uint64_t hash, int priority, long tiles,
                   double now);
  std::optional<QueuedJob> get(std::int64_t id) const;
  /// Every job, newest last.
  std::vector<QueuedJob> list() const;
  /// What `status` shows: every job still to render and the last `finished` of the others,
  /// newest last, without their texts (`source` empty; the hash is the column's).
  std::vector<QueuedJob> overview(std::size_t finished) const;
  /// How many jobs are queued or running.
  std::size_t unfinished() const;
  /// The jobs still to render, in the order they are served: running before queued (a restarted
  /// service resumes what it was doing), then higher priority, then submission order.
  std::vector<QueuedJob> runnable() const;

  void start(std::int64_t id, double now);
  /// Marks a job done, failed or cancelled (with `error`, the reason, for the last two).
  void finish(std::int64_t id, JobState state, const std::string& error, double now);
  /// Records tiles as done (their checkpoint files are on disk), in one transaction.
  void add_done_tiles(std::int64_t id, const std::vector<TileKey>& tiles);
  std::vector<TileKey> done_tiles(std::int64_t id) const;

  const std::string& path() const { return path_; }

 private:
  void exec(const char* sql) const;
  /// A row read and checked; with `with_source`, its text read and checked against its hash.
  QueuedJob row(void* statement, bool with_source) const;
  std::vector<QueuedJob> select(const char* sql) const;

  std::string path_;
  sqlite3* db_ = nullptr;
};

}  // namespace solidfarm
