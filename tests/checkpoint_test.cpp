// The tile log (master/checkpoint.h) on its own: what a crash, a failing disk or a planted file
// can leave in it, and what a resume keeps of each. The farm's tests kill real masters; these
// take the log apart byte by byte.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstring>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <vector>

#include "core/protocol/protocol.h"
#include "master/checkpoint.h"
#include "tests/farm_harness.h"
#include "tests/tile_log.h"

namespace solidfarm {
namespace {

using namespace farm_harness;

constexpr std::uint64_t kJob = 0x5eed;

// Four 8 x 8 tiles of a 16 x 16 frame, and a result for tile `t` of frame `v`.
const std::vector<Rect> kTiles = {{0, 0, 8, 8}, {8, 0, 16, 8}, {0, 8, 8, 16}, {8, 8, 16, 16}};

std::string result_frame(std::uint32_t v, std::uint32_t t, float value = 0.25f) {
  TileResult r;
  r.id = {kJob, v, t, 0};
  r.tile = TileBuffer(kTiles[t]);
  for (float& c : r.tile.rgb) c = value;
  for (std::uint32_t& e : r.tile.evals) e = 1;
  return encode(r);
}

std::vector<TileResult> resume(const fs::path& dir, std::size_t& skipped) {
  Checkpoint checkpoint(dir, /*resume=*/true);
  return checkpoint.load(kJob, 2, kTiles, [](const TileResult&) { return std::string(); }, skipped);
}

void write_tiles(const fs::path& dir, bool resume_it, std::vector<std::pair<int, int>> tiles) {
  Checkpoint checkpoint(dir, resume_it);
  if (resume_it) {
    std::size_t skipped = 0;
    checkpoint.load(kJob, 2, kTiles, [](const TileResult&) { return std::string(); }, skipped);
  }
  for (const auto& [v, t] : tiles)
    checkpoint.write_later(AttemptId{kJob, static_cast<std::uint32_t>(v), static_cast<std::uint32_t>(t), 0},
                           result_frame(v, t));
  checkpoint.flush();
}

TEST(TileLog, RecordsReadBackInOrderAndTheWrittenAreReported) {
  TempDir dir;
  {
    Checkpoint checkpoint(dir.path(), false);
    checkpoint.write_later({kJob, 0, 1, 0}, result_frame(0, 1));
    checkpoint.write_later({kJob, 1, 3, 0}, result_frame(1, 3));
    checkpoint.flush();
    const std::vector<AttemptId> written = checkpoint.take_written();
    ASSERT_EQ(written.size(), 2u);
    EXPECT_EQ(written[0].tile, 1u);
    EXPECT_EQ(written[1].tile, 3u);
    EXPECT_TRUE(checkpoint.take_written().empty());
  }
  EXPECT_EQ(tiles_in_log(dir.path() / "tiles"), (std::set<std::string>{"v0-t1", "v1-t3"}));
  std::size_t skipped = 9;
  const std::vector<TileResult> kept = resume(dir.path(), skipped);
  EXPECT_EQ(kept.size(), 2u);
  EXPECT_EQ(skipped, 0u);
}

TEST(TileLog, ATornTailIsCutOffAndWhatFollowsStaysReadable) {
  TempDir dir;
  write_tiles(dir.path(), false, {{0, 0}, {0, 1}});
  const fs::path log = dir.path() / "tiles" / "tiles.log";
  const auto whole = fs::file_size(log);
  // Half of a third record, as a SIGKILL mid-append leaves it.
  const std::string third = tile_log_record(result_frame(0, 2));
  {
    std::ofstream out(log, std::ios::binary | std::ios::app);
    out << third.substr(0, third.size() / 2);
  }
  // The resume cuts the tail and appends after the last whole record.
  write_tiles(dir.path(), true, {{0, 2}, {1, 0}});
  EXPECT_EQ(fs::file_size(log), whole + third.size() + tile_log_record(result_frame(1, 0)).size());
  std::size_t skipped = 0;
  EXPECT_EQ(resume(dir.path(), skipped).size(), 4u);
  EXPECT_EQ(skipped, 0u);
}

// write_pieces goes on where a partial write stopped: a non-blocking pipe takes part of 300 KB of
// pieces (its 64 KB), the call says EAGAIN, and the next call with the same pieces, once the pipe
// is drained, writes on from there. The bytes read out are the pieces' in order, each once.
TEST(TileLog, WritePiecesGoesOnWhereAPartialWriteStopped) {
  int fds[2];
  ASSERT_EQ(::pipe2(fds, O_NONBLOCK), 0);
  std::vector<std::string> parts;
  std::string expected;
  for (int n = 0; n < 30; ++n) {
    parts.push_back(std::string(std::size_t(7000 + 131 * n), char('a' + n % 26)));
    parts.back()[0] = char('A' + n % 26);  // each part's first byte tells it from its neighbour
    expected += parts.back();
  }
  std::vector<iovec> pieces;
  for (std::string& p : parts) pieces.push_back({p.data(), p.size()});
  std::string read_back;
  int calls = 0;
  for (int error = EAGAIN; error == EAGAIN; ++calls) {
    error = write_pieces(fds[1], pieces);
    ASSERT_TRUE(error == 0 || error == EAGAIN) << std::strerror(error);
    char buffer[1 << 16];
    for (ssize_t n; (n = ::read(fds[0], buffer, sizeof buffer)) > 0;) read_back.append(buffer, n);
    ASSERT_LT(calls, 1000);
  }
  ::close(fds[0]);
  ::close(fds[1]);
  EXPECT_GT(calls, 1) << "no write was partial: the test proves nothing";
  EXPECT_EQ(read_back.size(), expected.size());
  EXPECT_TRUE(read_back == expected) << "the pieces did not arrive whole and in order";
}

// The poll loop calls wake_writer() every turn; the writer wakes only for kWriteBatchTiles queued
// tiles, or once the oldest has waited kMaxWriteDelay: a wake-up for several turns, not one each.
// A flush of nothing first: a version that marked a write due for an empty queue then ignored the
// batch's wake_writer() (it thought the writer already told) and wrote nothing until the next
// flush.
TEST(TileLog, TheWriterWakesForABatchOrOnceItsOldestTileHasWaited) {
  TempDir dir;
  Checkpoint checkpoint(dir.path(), false);
  checkpoint.flush();  // with nothing queued: it must leave no write due for later tiles
  const auto written_within = [&](std::size_t n) {
    std::size_t seen = 0;
    for (int i = 0; i < 5000 && seen < n; ++i) {
      seen += checkpoint.take_written().size();
      if (seen < n) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    return seen;
  };
  const auto queued = std::chrono::steady_clock::now();
  checkpoint.write_later({kJob, 0, 0, 0}, result_frame(0, 0));
  checkpoint.wake_writer();
  const bool early = std::chrono::steady_clock::now() - queued < kMaxWriteDelay;
  std::this_thread::sleep_for(kMaxWriteDelay / 2);
  if (early) {  // woken before the delay had passed (a loaded machine may not get here in time)
    EXPECT_TRUE(checkpoint.take_written().empty()) << "one tile woke the writer at once";
  }
  for (std::uint32_t n = 1; n < kWriteBatchTiles; ++n)
    checkpoint.write_later({kJob, 1, n % 4, 0}, result_frame(1, n % 4));
  checkpoint.wake_writer();  // a batch: now
  EXPECT_EQ(written_within(kWriteBatchTiles), kWriteBatchTiles);
  checkpoint.write_later({kJob, 0, 1, 0}, result_frame(0, 1));
  std::this_thread::sleep_for(kMaxWriteDelay);
  checkpoint.wake_writer();  // one tile, but it has waited its delay
  EXPECT_EQ(written_within(1), 1u);
}

// One batch of more records than a writev takes pieces (two a record: IOV_MAX is 1024) goes to
// the log whole and in order, each record as tile_log_record writes it.
TEST(TileLog, ABatchOfMoreRecordsThanOneWriteTakesIsAppendedWholeInOrder) {
  TempDir dir;
  std::string expected(kTileLogMagic);
  {
    Checkpoint checkpoint(dir.path(), false);
    for (int n = 0; n < 700; ++n) {
      const std::string frame = result_frame(n % 2, n % 4, 0.001f * float(n));
      expected += tile_log_record(frame);
      checkpoint.write_later({kJob, std::uint32_t(n % 2), std::uint32_t(n % 4), 0}, frame);
    }
    checkpoint.flush();
    EXPECT_EQ(checkpoint.take_written().size(), 700u);
  }
  std::ifstream in(dir.path() / "tiles" / "tiles.log", std::ios::binary);
  const std::string log((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(log.size(), expected.size());
  EXPECT_TRUE(log == expected) << "the log is not its records in order";
}

// A batch that meets a full disk part way (RLIMIT_FSIZE: the first writev writes up to the limit,
// inside a record, and the next fails with EFBIG) is cut back to the log before it: the run is
// told, and a resume finds the records before the batch and no torn one.
TEST(TileLog, AnAppendThatMeetsAFullDiskPartWayIsCutBackWhole) {
  TempDir dir;
  write_tiles(dir.path(), false, {{0, 0}, {0, 1}});
  const fs::path log = dir.path() / "tiles" / "tiles.log";
  const auto whole = fs::file_size(log);
  const std::size_t record = tile_log_record(result_frame(1, 0)).size();
  const pid_t pid = fork();
  if (pid == 0) {
    ::signal(SIGXFSZ, SIG_IGN);
    int code = 0;
    {
      Checkpoint checkpoint(dir.path(), /*resume=*/true);
      std::size_t skipped = 0;
      checkpoint.load(
          kJob, 2, kTiles, [](const TileResult&) { return std::string(); }, skipped);
      const rlim_t limit = whole + record + record / 2;  // a record and a half of the three
      const rlimit small{limit, limit};
      ::setrlimit(RLIMIT_FSIZE, &small);
      for (std::uint32_t t = 0; t < 3; ++t)
        checkpoint.write_later({kJob, 1, t, 0}, result_frame(1, t));
      try {
        checkpoint.flush();
        code = 1;  // the write did not fail
      } catch (const std::runtime_error&) {
        code = checkpoint.take_written().empty() ? 0 : 3;
      }
    }
    ::_exit(code != 0 ? code : (fs::file_size(log) == whole ? 0 : 2));
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_NE(WEXITSTATUS(status), 1) << "the append on a full disk did not fail";
  EXPECT_NE(WEXITSTATUS(status), 2) << "the failed append was not cut back";
  EXPECT_NE(WEXITSTATUS(status), 3) << "a tile of the failed append was reported written";
  EXPECT_EQ(WEXITSTATUS(status), 0);
  std::size_t skipped = 9;
  EXPECT_EQ(resume(dir.path(), skipped).size(), 2u);
  EXPECT_EQ(skipped, 0u);
}

TEST(TileLog, ADamagedRecordIsSkippedAndTheRecordsAfterItAreKept) {
  TempDir dir;
  write_tiles(dir.path(), false, {{0, 0}, {0, 1}, {0, 2}});
  edit_tile_log(dir.path() / "tiles", [](const std::string& tile, const std::string& record) {
    if (tile != "v0-t1") return record;
    std::string damaged = record;
    damaged[kTileRecordHeaderBytes + 5] = static_cast<char>(damaged[kTileRecordHeaderBytes + 5] ^ 0x10);
    return damaged;
  });
  std::size_t skipped = 0;
  const std::vector<TileResult> kept = resume(dir.path(), skipped);
  ASSERT_EQ(kept.size(), 2u);
  EXPECT_EQ(kept[0].id.tile, 0u);
  EXPECT_EQ(kept[1].id.tile, 2u);
  EXPECT_EQ(skipped, 1u);
}

TEST(TileLog, ARepeatedTileAnotherJobsTileAndAWrongRectangleAreNotKept) {
  TempDir dir;
  write_tiles(dir.path(), false, {{0, 0}});
  {
    std::ofstream out(dir.path() / "tiles" / "tiles.log", std::ios::binary | std::ios::app);
    out << tile_log_record(result_frame(0, 0, 0.75f));  // the same tile again: the first wins
    TileResult other;
    other.id = {kJob + 1, 0, 1, 0};
    other.tile = TileBuffer(kTiles[1]);
    out << tile_log_record(encode(other));
    TileResult moved;
    moved.id = {kJob, 0, 2, 0};
    moved.tile = TileBuffer(kTiles[3]);  // tile 2's id, tile 3's rectangle
    out << tile_log_record(encode(moved));
  }
  std::size_t skipped = 0;
  const std::vector<TileResult> kept = resume(dir.path(), skipped);
  ASSERT_EQ(kept.size(), 1u);
  EXPECT_EQ(kept[0].tile.rgb[0], 0.25f);
  EXPECT_EQ(skipped, 3u);
}

TEST(TileLog, ADamagedLengthIsSteppedOverToTheNextWholeRecord) {
  TempDir dir;
  write_tiles(dir.path(), false, {{0, 0}, {0, 1}, {0, 2}});
  // The first record's length with a bit flipped (its own checksum no longer holds), and a header
  // announcing 1 GiB between the second and third: both damage, not a torn tail; the records
  // after each are kept.
  edit_tile_log(dir.path() / "tiles", [](const std::string& tile, const std::string& record) {
    if (tile == "v0-t0") {
      std::string damaged = record;
      damaged[1] = static_cast<char>(damaged[1] ^ 0x04);
      return damaged;
    }
    if (tile == "v0-t1") return record + std::string("\x00\x00\x00\x40", 4) + std::string(12, '\x11');
    return record;
  });
  std::size_t skipped = 0;
  const std::vector<TileResult> kept = resume(dir.path(), skipped);
  ASSERT_EQ(kept.size(), 2u);
  EXPECT_EQ(kept[0].id.tile, 1u);
  EXPECT_EQ(kept[1].id.tile, 2u);
  EXPECT_EQ(skipped, 2u);  // the two damaged spans
  // Nothing was cut: the log still ends with the third record.
  std::size_t end = 0;
  std::string error;
  const std::string bytes = tile_log_bytes(dir.path() / "tiles");
  parse_tile_log(bytes, end, error);
  EXPECT_EQ(end, bytes.size());
}

// Before: after one damaged header, every later offset whose 4-byte length matched its own
// checksum had its frame (up to kMaxTileRecordFrame) fetched and hashed; an outside review found
// that a log of such headers every 8 bytes costs tens of terabytes for 40 MB. Now stepping over
// damage hashes at most kMaxResyncFrameBytes in all, and the rest is a torn tail.
TEST(TileLog, AFileOfHeadersThatHoldCostsABoundedScan) {
  // A header that holds, for a frame of 1 MiB: its length and the length's checksum, 8 bytes.
  const std::string pattern = tile_log_record(std::string(std::size_t{1} << 20, 'x')).substr(0, 8);
  std::string bytes(kTileLogMagic);
  bytes += '\x5a';  // one stray byte: the first header does not hold
  for (std::size_t i = 0; i < (std::size_t{4} << 20) / pattern.size(); ++i) bytes += pattern;
  std::size_t fetched = 0;
  const auto fetch = [&](std::size_t offset, std::size_t n) {
    fetched += n;
    if (fetched > (std::size_t{1} << 30)) throw std::runtime_error("an unbounded scan");
    return offset >= bytes.size() ? std::string_view() : std::string_view(bytes).substr(offset, n);
  };
  std::string error;
  std::size_t visited = 0;
  const std::size_t end = read_tile_log(fetch, [&](const TileLogEntry&) { ++visited; }, error);
  EXPECT_TRUE(error.empty()) << error;
  EXPECT_EQ(end, kTileLogMagic.size());  // a torn tail from the damage on
  EXPECT_EQ(visited, 0u);
  EXPECT_LE(fetched, kMaxResyncFrameBytes + (std::size_t{8} << 20));
}

TEST(TileLog, AFileThatIsNoLogIsRefusedAndKept) {
  TempDir dir;
  fs::create_directories(dir.path() / "tiles");
  const std::string theirs = "SFTILE2\nsomething else";
  std::ofstream(dir.path() / "tiles" / "tiles.log") << theirs;
  std::size_t skipped = 0;
  EXPECT_THROW(resume(dir.path(), skipped), std::runtime_error);
  EXPECT_EQ(tile_log_bytes(dir.path() / "tiles"), theirs);
  // A log torn before its first record is this program's, from a crash at its start: begun again.
  std::ofstream(dir.path() / "tiles" / "tiles.log", std::ios::trunc) << "SFTL";
  EXPECT_TRUE(resume(dir.path(), skipped).empty());
  EXPECT_EQ(tile_log_bytes(dir.path() / "tiles"), std::string(kTileLogMagic));
  std::string error;
  std::size_t end = 0;
  parse_tile_log("", end, error);
  EXPECT_EQ(error, "torn before its first record");
  parse_tile_log("<html>", end, error);
  EXPECT_EQ(error, "not a solidfarm tile log");
}

TEST(TileLog, AHardLinkOrAFifoIsRefused) {
  TempDir dir;
  fs::create_directories(dir.path() / "tiles");
  std::ofstream(dir.path() / "mine.txt") << "mine\n";
  fs::create_hard_link(dir.path() / "mine.txt", dir.path() / "tiles" / "tiles.log");
  EXPECT_THROW(Checkpoint(dir.path(), true), std::runtime_error);
  EXPECT_EQ(read_text(dir.path() / "mine.txt"), "mine\n");
  // A FIFO in its place would block an open for writing until someone reads it: refused first.
  fs::remove(dir.path() / "tiles" / "tiles.log");
  ASSERT_EQ(mkfifo((dir.path() / "tiles" / "tiles.log").c_str(), 0644), 0);
  EXPECT_THROW(Checkpoint(dir.path(), true), std::runtime_error);
}

}  // namespace
}  // namespace solidfarm
