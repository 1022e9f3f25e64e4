// Every finished tile goes to one append-only log, DIR/tiles/tiles.log, as it arrives, so that a
// master killed mid-job and started again with --resume keeps every finished tile and renders
// only the rest. The log is kTileLogMagic, then one record a tile: the frame's length (uint32),
// the XXH32 of those four bytes (so a damaged length is told from a torn tail), the frame's XXH3
// 64 (uint64), all little-endian, then the result frame exactly as the worker sent it
// (protocol.h's schema). The writer thread appends what has queued in one writev, once a batch has
// queued or its oldest tile has waited (kWriteBatchTiles, kMaxWriteDelay): a file a tile cost
// 70-100 us of CPU (open, write, close, rename), a record a few. A crash can
// leave only the last record torn; a resume cuts a torn tail off (so that what is appended next
// stays readable), steps over damaged bytes to the next whole record, and reads every whole
// record through its checksum, the same checking decoder as the wire, and the same check of its
// pixels as a worker's result: a file from disk is no more trusted than a peer (docs/farm.md
// "Checkpoints").
#pragma once

#include <sys/uio.h>

#include <array>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <mutex>
#include <span>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "core/protocol/protocol.h"

namespace solidfarm {

/// The first bytes of a tile log: its format and version.
inline constexpr std::string_view kTileLogMagic = "SFTLOG1\n";
/// The log's name in DIR/tiles.
inline constexpr std::string_view kTileLogName = "tiles.log";
/// A record's header: the frame's length (4 bytes), the length's checksum (4) and the frame's (8).
inline constexpr std::size_t kTileRecordHeaderBytes = 16;
/// The longest frame a record may hold: a result of the largest tile the protocol allows.
inline constexpr std::size_t kMaxTileRecordFrame = max_worker_frame_bytes(kMaxTilePixels);

/// The most frame bytes read_tile_log hashes while stepping over damage, in one read of a log.
/// Honest damage costs the next whole record's frame (a header that holds by chance, one offset
/// in 2^32, at most a frame more); a file crafted with a header that holds every 8 bytes would
/// otherwise have every offset hash up to kMaxTileRecordFrame.
inline constexpr std::size_t kMaxResyncFrameBytes = 4 * kMaxTileRecordFrame;

/// A record's header for `frame`: what the log holds before the frame's bytes.
std::array<char, kTileRecordHeaderBytes> tile_log_header(std::string_view frame);
/// The writer is woken for this many queued tiles, or for fewer once the oldest has waited
/// kMaxWriteDelay (checked at each turn of the poll loop): one wake-up for several of the poll
/// loop's turns instead of one a turn. A crash loses what waits (a resume renders it again).
inline constexpr std::size_t kWriteBatchTiles = 32;
inline constexpr std::chrono::milliseconds kMaxWriteDelay{20};

/// One record of a tile log, as appended: its header and `frame`.
std::string tile_log_record(std::string_view frame);
/// Writes every byte of `pieces` to `fd`, in order, in as few writev calls as the system takes
/// (IOV_MAX pieces each). Returns 0 once all is written, else the errno of the call that failed,
/// with `pieces` advanced past what was written (emptied pieces, and the one a partial write ended
/// in begun later), so that a call with the same pieces goes on where this one stopped.
int write_pieces(int fd, std::span<iovec> pieces);

/// A record read back from a log's bytes.
struct TileLogEntry {
  std::size_t offset = 0;  ///< where the record starts in the log
  std::string_view frame;  ///< its frame (a view into the bytes read)
  std::string error;       ///< empty, or why the frame cannot be trusted (its checksum; or
                           ///< damaged bytes stepped over, then `frame` is empty)
};

/// Up to `n` bytes of a log at `offset` (fewer at its end); the view stays valid until the next
/// call.
using TileLogFetch = std::function<std::string_view(std::size_t offset, std::size_t n)>;

/// Reads a tile log record by record through `fetch`, and gives each whole record to `visit`, in
/// order. A header whose length fails its checksum or exceeds kMaxTileRecordFrame is damage:
/// the reader steps to the next whole record (a valid header whose frame's checksum matches)
/// and visits the damaged span as an entry with an error; a record that runs past the end, or
/// damage with no whole record after it, is a torn tail and ends the log. Returns where the last
/// whole record ends; `error` says why the bytes are no log at all (then nothing is visited and 0
/// is returned). Memory: a record, or a window of 1 MiB while stepping over damage. Work: while
/// stepping over damage it hashes at most kMaxResyncFrameBytes of candidate frames in all; past
/// that, the rest of the log is treated as a torn tail (its tiles are rendered again).
std::size_t read_tile_log(const TileLogFetch& fetch,
                          const std::function<void(const TileLogEntry&)>& visit,
                          std::string& error);


class Checkpoint {
 public:
  /// Keeps DIR/tiles/tiles.log when `resume` (load() reads it), else starts it empty for a fresh
  /// run. Starts the writer thread.
  Checkpoint(const std::filesystem::path& dir, bool resume);
  /// Writes what is queued, then stops the writer.
  ~Checkpoint();
  Checkpoint(const Checkpoint&) = delete;
  Checkpoint& operator=(const Checkpoint&) = delete;

  /// Queues one accepted result (its encoded frame) for the writer thread: the poll loop must not
  /// wait for the disk. A tile still queued when the master dies is not on disk, so a resume
  /// renders it (once: it was never kept). The writer writes what is queued when wake_writer()
  /// finds a batch due (or at flush()), so that several messages' results go in one append.
  void write_later(const AttemptId& id, std::string_view frame);
  /// Wakes the writer for what write_later queued, once kWriteBatchTiles have queued or the
  /// oldest has waited kMaxWriteDelay: the poll loop calls it once a turn.
  void wake_writer();
  /// Waits until every queued tile is on disk; throws what a write failed with.
  void flush();
  /// Why a queued write failed, or empty: the run must stop, its tiles are no longer kept.
  std::string error() const;
  /// The tiles the writer thread has put on disk since the last call: the service records them
  /// as done in its queue (master/service/queue.h) only once they are.
  std::vector<AttemptId> take_written();

  /// The tiles of job `job` an earlier run left, decoded and checked against `frames` frames of
  /// `tiles` (their rectangles) and by `check` (empty, or what is wrong with its pixels); records
  /// whose checksum fails, that do not decode, name another job or another rectangle, repeat a
  /// tile, or fail `check` are skipped (rendered again) and counted in `skipped`. A torn tail is
  /// cut off the log before anything is appended. A file that is no tile log (another magic) is
  /// refused (throws), like any foreign file in DIR/tiles. Call it once, before the first
  /// write_later.
  std::vector<TileResult> load(std::uint64_t job, std::size_t frames,
                               const std::vector<Rect>& tiles,
                               const std::function<std::string(const TileResult&)>& check,
                               std::size_t& skipped);

  const std::filesystem::path& folder() const { return folder_; }
  std::filesystem::path log() const { return folder_ / kTileLogName; }

 private:
  void write_queued();
  /// Appends `bytes` to the log; throws on failure, having cut the log back to its size before.
  void append(std::string_view bytes);
  /// Appends the pieces in order, in as few writes as the system takes (writev); the same on
  /// failure. The pieces may be advanced over (a partial write).
  void append(std::span<iovec> pieces);

  std::filesystem::path folder_;
  int fd_ = -1;           ///< the log, opened for reading and appending
  std::size_t size_ = 0;  ///< the log's size after the last whole append
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<std::pair<AttemptId, std::string>> queue_;
  std::chrono::steady_clock::time_point queued_since_;  ///< when queue_ last became non-empty
  bool writing_ = false;
  /// The writer is to write what is queued (wake_writer, flush); set only with queue_ non-empty,
  /// cleared when the writer takes it, so that it never stands for an empty queue.
  bool due_ = false;
  bool stopping_ = false;
  std::string error_;
  std::vector<AttemptId> written_;
  std::thread writer_;
};

}  // namespace solidfarm
