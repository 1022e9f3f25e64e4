// Each finished tile as its own file in DIR/tiles, written as it arrives, so that a master killed
// mid-job and started again with --resume keeps every finished tile and renders only the rest. A
// tile file is the result frame exactly as the worker sent it (protocol.h's schema), written under
// a temporary name and renamed: a crash leaves either the whole tile or none of it, and a resume
// reads it back through the same checking decoder as the wire.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "core/protocol.h"

namespace solidfarm {

class Checkpoint {
 public:
  /// Keeps the tiles of DIR/tiles when `resume`, else empties it for a fresh run.
  Checkpoint(const std::filesystem::path& dir, bool resume);

  /// Writes one accepted result (its encoded frame) atomically.
  void write(const AttemptId& id, std::string_view frame) const;

  /// The tiles of job `job` an earlier run left, decoded and checked against `frames` frames of
  /// `tiles` (their rectangles); files that do not decode, name another job or another
  /// rectangle are skipped and counted in `skipped`.
  std::vector<TileResult> load(std::uint64_t job, std::size_t frames,
                               const std::vector<Rect>& tiles, std::size_t& skipped) const;

  const std::filesystem::path& folder() const { return folder_; }

 private:
  std::filesystem::path folder_;
};

}  // namespace solidfarm
