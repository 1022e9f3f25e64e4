// The service's queue in SQLite (master/service/queue.h): order, durability across reopening, and
// a database file that was edited or damaged is refused by name, not believed.
#include <gtest/gtest.h>

#include <sqlite3.h>

#include <filesystem>
#include <fstream>

#include "core/protocol/protocol.h"
#include "master/service/queue.h"

namespace solidfarm {
namespace {

namespace fs = std::filesystem;

struct Folder {
  fs::path path = fs::temp_directory_path() /
                  ("solidfarm-queue-" + std::to_string(::getpid()) + "-" +
                   testing::UnitTest::GetInstance()->current_test_info()->name());
  Folder() {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~Folder() { fs::remove_all(path); }
  std::string db() const { return (path / "state.sqlite").string(); }
};

std::int64_t add(JobQueue& q, const std::string& text, int priority) {
  return q.add("n", "o.toml", "c", text, job_hash(text), priority, 10, 100.0);
}

void sql(const std::string& path, const std::string& statement) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  char* error = nullptr;
  EXPECT_EQ(sqlite3_exec(db, statement.c_str(), nullptr, nullptr, &error), SQLITE_OK)
      << (error ? error : "");
  sqlite3_free(error);
  sqlite3_close(db);
}

TEST(Queue, ServesRunningFirstThenPriorityThenSubmissionOrder) {
  JobQueue q(":memory:");
  const auto a = add(q, "a", 0), b = add(q, "b", 5), c = add(q, "c", 5), d = add(q, "d", 1);
  q.start(d, 101.0);
  std::vector<std::int64_t> order;
  for (const QueuedJob& j : q.runnable()) order.push_back(j.id);
  EXPECT_EQ(order, (std::vector<std::int64_t>{d, b, c, a}));
  q.finish(b, JobState::cancelled, "by x", 102.0);
  order.clear();
  for (const QueuedJob& j : q.runnable()) order.push_back(j.id);
  EXPECT_EQ(order, (std::vector<std::int64_t>{d, c, a}));
  EXPECT_EQ(q.get(b)->state, JobState::cancelled);
  EXPECT_EQ(q.get(b)->error, "by x");
  EXPECT_FALSE(q.get(99));
}

// What `status` reads: every job still to render and the last few others, without their texts,
// a done job's tiles all done without counting them, the others' counted; and how many are left.
TEST(Queue, AnOverviewListsTheUnfinishedAndTheLastFinishedWithoutTheirTexts) {
  JobQueue q(":memory:");
  const auto a = add(q, "a", 0), b = add(q, "b", 0), c = add(q, "c", 0), d = add(q, "d", 0);
  q.start(a, 101.0);
  q.add_done_tiles(a, {{0, 1}, {0, 2}});
  q.finish(a, JobState::done, "", 102.0);
  q.start(b, 103.0);
  q.add_done_tiles(b, {{0, 3}});
  q.finish(b, JobState::failed, "a tile", 104.0);
  q.start(c, 105.0);
  q.add_done_tiles(c, {{0, 4}});
  EXPECT_EQ(q.unfinished(), 2u);  // c running, d queued
  std::vector<std::int64_t> ids;
  for (const QueuedJob& j : q.overview(1)) {
    ids.push_back(j.id);
    EXPECT_TRUE(j.source.empty());
    EXPECT_EQ(j.hash, q.get(j.id)->hash);
  }
  EXPECT_EQ(ids, (std::vector<std::int64_t>{b, c, d}));  // a is older than the last finished
  const std::vector<QueuedJob> all = q.overview(10);
  ASSERT_EQ(all.size(), 4u);
  EXPECT_EQ(all[0].tiles_done, all[0].tiles);  // done: its tiles, uncounted
  EXPECT_EQ(all[1].tiles_done, 1);             // failed: counted
  EXPECT_EQ(all[2].tiles_done, 1);
  EXPECT_EQ(all[3].tiles_done, 0);
}

TEST(Queue, KeepsJobsAndDoneTilesAcrossReopening) {
  Folder f;
  std::int64_t id = 0;
  {
    JobQueue q(f.db());
    id = add(q, "[job]\nname = \"x\"\n", 3);
    q.start(id, 5.0);
    q.add_done_tiles(id, {{0, 1}, {2, 7}, {0, 1}});
  }
  JobQueue q(f.db());
  const std::optional<QueuedJob> j = q.get(id);
  ASSERT_TRUE(j);
  EXPECT_EQ(j->state, JobState::running);
  EXPECT_EQ(j->priority, 3);
  EXPECT_EQ(j->source, "[job]\nname = \"x\"\n");
  EXPECT_EQ(j->tiles_done, 2);
  EXPECT_EQ(q.done_tiles(id), (std::vector<TileKey>{{0, 1}, {2, 7}}));
  // Ids are never reused, even after the newest job is gone.
  EXPECT_GT(add(q, "y", 0), id);
}

TEST(Queue, RefusesAnEditedOrDamagedDatabase) {
  Folder f;
  {
    JobQueue q(f.db());
    add(q, "text", 0);
  }
  sql(f.db(), "UPDATE jobs SET source = 'other text'");
  EXPECT_THROW(JobQueue(f.db()).list(), std::runtime_error);
  sql(f.db(), "UPDATE jobs SET source = 'text', tiles = -1");
  EXPECT_THROW(JobQueue(f.db()).list(), std::runtime_error);
  sql(f.db(), "UPDATE jobs SET tiles = 10, priority = 100000");
  EXPECT_THROW(JobQueue(f.db()).list(), std::runtime_error);
  sql(f.db(), "UPDATE jobs SET priority = 0");
  EXPECT_EQ(JobQueue(f.db()).list().size(), 1u);
  sql(f.db(), "PRAGMA user_version = 99");
  EXPECT_THROW(JobQueue q(f.db()), std::runtime_error);
  // Not a database at all.
  std::ofstream(f.path / "junk.sqlite") << "this is not SQLite, it is a text file of some length";
  EXPECT_THROW(JobQueue q((f.path / "junk.sqlite").string()), std::runtime_error);
}

}  // namespace
}  // namespace solidfarm
