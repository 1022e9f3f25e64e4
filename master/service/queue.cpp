#include "master/service/queue.h"

#include <sqlite3.h>

#include <cinttypes>
#include <cstdio>
#include <stdexcept>

#include "core/protocol/protocol.h"

namespace solidfarm {
namespace {

// The schema's version, kept in the database: a file of another version is refused, not guessed.
constexpr int kSchemaVersion = 1;

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS jobs (
  id        INTEGER PRIMARY KEY AUTOINCREMENT,
  name      TEXT NOT NULL,
  origin    TEXT NOT NULL,
  client    TEXT NOT NULL,
  source    TEXT NOT NULL,
  hash      TEXT NOT NULL,
  priority  INTEGER NOT NULL,
  state     TEXT NOT NULL CHECK (state IN ('queued','running','done','failed','cancelled')),
  submitted REAL NOT NULL,
  started   REAL NOT NULL DEFAULT 0,
  finished  REAL NOT NULL DEFAULT 0,
  error     TEXT NOT NULL DEFAULT '',
  tiles     INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS tiles (
  job     INTEGER NOT NULL REFERENCES jobs(id),
  variant INTEGER NOT NULL,
  tile    INTEGER NOT NULL,
  PRIMARY KEY (job, variant, tile)
) WITHOUT ROWID;
)sql";

constexpr const char* kColumns =
    "SELECT id, name, origin, client, source, hash, priority, state, submitted, started, "
    "finished, error, tiles, (SELECT count(*) FROM tiles WHERE tiles.job = jobs.id) FROM jobs ";
// The same without the job's text (status shows none): no text read, and a done job's tiles are
// all done, so only the others' are counted.
constexpr const char* kOverviewColumns =
    "SELECT id, name, origin, client, '', hash, priority, state, submitted, started, finished, "
    "error, tiles, CASE WHEN state = 'done' THEN tiles ELSE "
    "(SELECT count(*) FROM tiles WHERE tiles.job = jobs.id) END FROM jobs ";

// One prepared statement, finalized on every path out.
class Statement {
 public:
  Statement(sqlite3* db, const char* sql) : db_(db) {
    if (sqlite3_prepare_v2(db, sql, -1, &s_, nullptr) != SQLITE_OK)
      throw std::runtime_error(std::string("SQLite: ") + sqlite3_errmsg(db));
  }
  ~Statement() { sqlite3_finalize(s_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& bind(int i, std::int64_t v) {
    check(sqlite3_bind_int64(s_, i, v));
    return *this;
  }
  Statement& bind(int i, double v) {
    check(sqlite3_bind_double(s_, i, v));
    return *this;
  }
  Statement& bind(int i, const std::string& v) {
    check(sqlite3_bind_text(s_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
    return *this;
  }
  /// True while a row is ready; false when done.
  bool step() {
    const int rc = sqlite3_step(s_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    throw std::runtime_error(std::string("SQLite: ") + sqlite3_errmsg(db_));
  }
  void reset() {
    sqlite3_reset(s_);
    sqlite3_clear_bindings(s_);
  }
  sqlite3_stmt* get() { return s_; }

 private:
  void check(int rc) {
    if (rc != SQLITE_OK) throw std::runtime_error(std::string("SQLite: ") + sqlite3_errmsg(db_));
  }
  sqlite3* db_;
  sqlite3_stmt* s_ = nullptr;
};

std::string text(sqlite3_stmt* s, int column) {
  const auto* p = sqlite3_column_text(s, column);
  return p ? std::string(reinterpret_cast<const char*>(p),
                         static_cast<std::size_t>(sqlite3_column_bytes(s, column)))
           : std::string();
}

std::string hex(std::uint64_t h) {
  char buffer[17];
  std::snprintf(buffer, sizeof buffer, "%016" PRIx64, h);
  return buffer;
}

}  // namespace

const char* job_state_name(JobState state) {
  switch (state) {
    case JobState::queued:
      return "queued";
    case JobState::running:
      return "running";
    case JobState::done:
      return "done";
    case JobState::failed:
      return "failed";
    case JobState::cancelled:
      return "cancelled";
  }
  return "?";
}

std::optional<JobState> parse_job_state(std::string_view name) {
  for (JobState s : {JobState::queued, JobState::running, JobState::done, JobState::failed,
                     JobState::cancelled})
    if (name == job_state_name(s)) return s;
  return std::nullopt;
}

JobQueue::JobQueue(const std::string& path) : path_(path) {
  const int flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOFOLLOW;
  if (sqlite3_open_v2(path.c_str(), &db_, flags, nullptr) != SQLITE_OK) {
    const std::string why = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    throw std::runtime_error("cannot open the queue " + path + ": " + why);
  }
  try {
    sqlite3_busy_timeout(db_, 5000);
    // WAL with synchronous=NORMAL: a commit survives the process being killed at any moment
    // (SIGKILL), and the database is never corrupted; an operating-system crash may lose the
    // last commits (docs/farm.md "Recovery").
    exec("PRAGMA journal_mode=WAL");
    exec("PRAGMA synchronous=NORMAL");
    exec("PRAGMA foreign_keys=ON");
    Statement version(db_, "PRAGMA user_version");
    version.step();
    const int found = sqlite3_column_int(version.get(), 0);
    if (found != 0 && found != kSchemaVersion)
      throw std::runtime_error("its schema is version " + std::to_string(found) +
                               ", this solidfarm reads version " + std::to_string(kSchemaVersion));
    exec("BEGIN IMMEDIATE");
    exec(kSchema);
    exec(("PRAGMA user_version=" + std::to_string(kSchemaVersion)).c_str());
    exec("COMMIT");
    // A file that is not this schema's (another program's database) fails here, not later.
    select("WHERE 0");
  } catch (const std::exception& e) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw std::runtime_error("cannot use the queue " + path + ": " + e.what());
  }
}

JobQueue::~JobQueue() { sqlite3_close(db_); }

void JobQueue::exec(const char* sql) const {
  char* error = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &error) != SQLITE_OK) {
    const std::string why = error ? error : sqlite3_errmsg(db_);
    sqlite3_free(error);
    throw std::runtime_error("SQLite: " + why);
  }
}

std::int64_t JobQueue::add(const std::string& name, const std::string& origin,
                           const std::string& client, const std::string& source,
                           std::uint64_t hash, int priority, long tiles, double now) {
  Statement s(db_,
              "INSERT INTO jobs (name, origin, client, source, hash, priority, state, submitted, "
              "tiles) VALUES (?, ?, ?, ?, ?, ?, 'queued', ?, ?)");
  s.bind(1, name).bind(2, origin).bind(3, client).bind(4, source).bind(5, hex(hash));
  s.bind(6, std::int64_t{priority}).bind(7, now).bind(8, std::int64_t{tiles});
  s.step();
  return sqlite3_last_insert_rowid(db_);
}

QueuedJob JobQueue::row(void* statement, bool with_source) const {
  auto* s = static_cast<sqlite3_stmt*>(statement);
  QueuedJob j;
  j.id = sqlite3_column_int64(s, 0);
  j.name = text(s, 1);
  j.origin = text(s, 2);
  j.client = text(s, 3);
  j.source = text(s, 4);
  const std::string h = text(s, 5);
  j.priority = sqlite3_column_int(s, 6);
  const std::string state = text(s, 7);
  j.submitted = sqlite3_column_double(s, 8);
  j.started = sqlite3_column_double(s, 9);
  j.finished = sqlite3_column_double(s, 10);
  j.error = text(s, 11);
  j.tiles = static_cast<long>(sqlite3_column_int64(s, 12));
  j.tiles_done = static_cast<long>(sqlite3_column_int64(s, 13));
  // The file on disk is checked as a peer's message is: a row that was edited or damaged is
  // refused by name rather than believed.
  const auto bad = [&](const std::string& what) {
    return std::runtime_error(path_ + ": job " + std::to_string(j.id) + " " + what);
  };
  const std::optional<JobState> parsed = parse_job_state(state);
  if (!parsed) throw bad("has the unknown state '" + state + "'");
  j.state = *parsed;
  if (with_source) {
    if (h.size() != 16 || h != hex(job_hash(j.source)))
      throw bad("has a hash that does not match its text");
    j.hash = job_hash(j.source);
  } else {
    // Its text is checked when the job is read to run (runnable, get); here only the hash's form.
    if (h.size() != 16 || h.find_first_not_of("0123456789abcdef") != std::string::npos)
      throw bad("has a hash that is not 16 hex digits");
    j.hash = std::stoull(h, nullptr, 16);
  }
  if (j.priority < -kMaxPriority || j.priority > kMaxPriority) throw bad("has a priority out of range");
  if (j.tiles < 0 || j.tiles_done < 0 || j.tiles_done > j.tiles)
    throw bad("has tile counts out of range");
  return j;
}

std::vector<QueuedJob> JobQueue::select(const char* where) const {
  Statement s(db_, (std::string(kColumns) + where).c_str());
  std::vector<QueuedJob> jobs;
  while (s.step()) jobs.push_back(row(s.get(), true));
  return jobs;
}

std::vector<QueuedJob> JobQueue::overview(std::size_t finished) const {
  Statement s(db_, (std::string(kOverviewColumns) +
                    "WHERE state IN ('queued', 'running') OR id IN (SELECT id FROM jobs WHERE "
                    "state NOT IN ('queued', 'running') ORDER BY id DESC LIMIT ?) ORDER BY id")
                       .c_str());
  s.bind(1, static_cast<std::int64_t>(finished));
  std::vector<QueuedJob> jobs;
  while (s.step()) jobs.push_back(row(s.get(), false));
  return jobs;
}

std::size_t JobQueue::unfinished() const {
  Statement s(db_, "SELECT count(*) FROM jobs WHERE state IN ('queued', 'running')");
  return s.step() ? static_cast<std::size_t>(sqlite3_column_int64(s.get(), 0)) : 0;
}

std::optional<QueuedJob> JobQueue::get(std::int64_t id) const {
  Statement s(db_, (std::string(kColumns) + "WHERE id = ?").c_str());
  s.bind(1, id);
  if (!s.step()) return std::nullopt;
  return row(s.get(), true);
}

std::vector<QueuedJob> JobQueue::list() const { return select("ORDER BY id"); }

std::vector<QueuedJob> JobQueue::runnable() const {
  return select(
      "WHERE state IN ('queued', 'running') ORDER BY state = 'running' DESC, priority DESC, id");
}

void JobQueue::start(std::int64_t id, double now) {
  Statement s(db_, "UPDATE jobs SET state = 'running', started = ? WHERE id = ? AND state = 'queued'");
  s.bind(1, now).bind(2, id);
  s.step();
}

void JobQueue::finish(std::int64_t id, JobState state, const std::string& error, double now) {
  Statement s(db_, "UPDATE jobs SET state = ?, error = ?, finished = ? WHERE id = ?");
  s.bind(1, std::string(job_state_name(state))).bind(2, error).bind(3, now).bind(4, id);
  s.step();
}

void JobQueue::add_done_tiles(std::int64_t id, const std::vector<TileKey>& tiles) {
  if (tiles.empty()) return;
  exec("BEGIN IMMEDIATE");
  try {
    Statement s(db_, "INSERT OR IGNORE INTO tiles (job, variant, tile) VALUES (?, ?, ?)");
    for (const auto& [variant, tile] : tiles) {
      s.bind(1, id).bind(2, std::int64_t{variant}).bind(3, std::int64_t{tile});
      s.step();
      s.reset();
    }
    exec("COMMIT");
  } catch (...) {
    exec("ROLLBACK");
    throw;
  }
}

std::vector<TileKey> JobQueue::done_tiles(std::int64_t id) const {
  Statement s(db_, "SELECT variant, tile FROM tiles WHERE job = ? ORDER BY variant, tile");
  s.bind(1, id);
  std::vector<TileKey> tiles;
  while (s.step()) {
    const std::int64_t v = sqlite3_column_int64(s.get(), 0), t = sqlite3_column_int64(s.get(), 1);
    if (v < 0 || t < 0 || v > UINT32_MAX || t > UINT32_MAX)
      throw std::runtime_error(path_ + ": job " + std::to_string(id) + " has a tile out of range");
    tiles.emplace_back(static_cast<std::uint32_t>(v), static_cast<std::uint32_t>(t));
  }
  return tiles;
}

}  // namespace solidfarm
