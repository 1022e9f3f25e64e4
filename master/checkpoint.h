// Each finished tile as its own file in DIR/tiles, written as it arrives, so that a master killed
// mid-job and started again with --resume keeps every finished tile and renders only the rest. A
// tile file is a header (kTileFileMagic, then the XXH3 64 of the frame, little-endian) and the
// result frame exactly as the worker sent it (protocol.h's schema), written under a temporary name
// and renamed: a crash leaves either the whole tile or none of it. A resume reads it back through
// the checksum, the same checking decoder as the wire, and the same check of its pixels as a
// worker's result: a file from disk is no more trusted than a peer.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "core/protocol/protocol.h"

namespace solidfarm {

/// The first bytes of a tile file: its format and version.
/// SFTILE3: the checksum is XXH3 64 (SFTILE2's FNV-1a 64 cost 30 us of a tile file's 100; a
/// file of the older format fails the magic and its tile is rendered again).
inline constexpr std::string_view kTileFileMagic = "SFTILE3\n";

/// The header a tile file puts before `frame`: kTileFileMagic and the frame's checksum.
std::string tile_file_header(std::string_view frame);

class Checkpoint {
 public:
  /// Keeps the tiles of DIR/tiles when `resume`, else empties it for a fresh run. Starts the
  /// writer thread.
  Checkpoint(const std::filesystem::path& dir, bool resume);
  /// Writes what is queued, then stops the writer.
  ~Checkpoint();
  Checkpoint(const Checkpoint&) = delete;
  Checkpoint& operator=(const Checkpoint&) = delete;

  /// Writes one accepted result (its encoded frame) atomically, now, on the calling thread.
  void write(const AttemptId& id, std::string_view frame) const;
  /// Queues it for the writer thread instead: a file costs 0.1-0.3 ms, 100 times the master's
  /// own cost for a tile, and the poll loop must not wait for the disk. A tile still queued
  /// when the master dies is not on disk, so a resume renders it (once: it was never kept).
  void write_later(const AttemptId& id, std::string_view frame);
  /// Waits until every queued tile is on disk; throws what a write failed with.
  void flush();
  /// Why a queued write failed, or empty: the run must stop, its tiles are no longer kept.
  std::string error() const;
  /// The tiles whose files the writer thread has put on disk since the last call: the service
  /// records them as done in its queue (master/service/queue.h) only once they are.
  std::vector<AttemptId> take_written();

  /// The tiles of job `job` an earlier run left, decoded and checked against `frames` frames of
  /// `tiles` (their rectangles) and by `check` (empty, or what is wrong with its pixels); files
  /// whose checksum fails, that do not decode, name another job or another rectangle, or fail
  /// `check` are skipped (rendered again) and counted in `skipped`.
  std::vector<TileResult> load(std::uint64_t job, std::size_t frames,
                               const std::vector<Rect>& tiles,
                               const std::function<std::string(const TileResult&)>& check,
                               std::size_t& skipped) const;

  const std::filesystem::path& folder() const { return folder_; }

 private:
  void write_queued();

  std::filesystem::path folder_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<std::pair<AttemptId, std::string>> queue_;
  bool writing_ = false;
  bool stopping_ = false;
  std::string error_;
  std::vector<AttemptId> written_;
  std::thread writer_;
};

}  // namespace solidfarm
