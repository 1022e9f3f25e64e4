// Reading and editing a run's tile log (master/checkpoint.h) from a test: which tiles it holds,
// and damage planted record by record, as a failing disk or an attacker could.
#pragma once

#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <optional>
#include <set>
#include <string>
#include <variant>
#include <vector>

#include "core/protocol/protocol.h"
#include "master/checkpoint.h"
#include "tests/farm_harness.h"

namespace solidfarm::farm_harness {

/// The records of a tile log's `bytes` (read_tile_log over them): their frames are views into
/// `bytes`; `end` is where the last whole record ends.
inline std::vector<TileLogEntry> parse_tile_log(std::string_view bytes, std::size_t& end,
                                                std::string& error) {
  std::vector<TileLogEntry> entries;
  const auto fetch = [&](std::size_t offset, std::size_t n) {
    return offset >= bytes.size() ? std::string_view() : bytes.substr(offset, n);
  };
  end = read_tile_log(fetch, [&](const TileLogEntry& e) { entries.push_back(e); }, error);
  return entries;
}

/// The log's bytes, or empty when it cannot be read.
inline std::string tile_log_bytes(const std::filesystem::path& tiles_folder) {
  std::ifstream in(tiles_folder / std::string(kTileLogName), std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// The tile a record's frame holds ("v0-t3"), or empty when it does not decode to a result.
inline std::string tile_of(std::string_view frame) {
  std::string error;
  const std::optional<Message> m = decode(frame, error);
  if (!m || !std::holds_alternative<TileResult>(*m)) return {};
  const AttemptId& id = std::get<TileResult>(*m).id;
  return tile_name(id.variant, id.tile);
}

/// The tiles of each whole record of the log whose checksum matches and which decodes to a tile
/// result: what a resume would keep, its checks of the pixels aside. The master may be appending
/// meanwhile; a record it has not finished is not counted.
inline std::set<std::string> tiles_in_log(const std::filesystem::path& tiles_folder) {
  const std::string bytes = tile_log_bytes(tiles_folder);
  std::size_t end = 0;
  std::string error;
  std::set<std::string> names;
  for (const TileLogEntry& e : parse_tile_log(bytes, end, error))
    if (e.error.empty())
      if (std::string tile = tile_of(e.frame); !tile.empty()) names.insert(std::move(tile));
  return names;
}

/// Rewrites the log record by record: `edit` gets each record's tile ("v0-t3") and whole record
/// bytes and returns what goes in its place (the same bytes to keep it).
inline void edit_tile_log(
    const std::filesystem::path& tiles_folder,
    const std::function<std::string(const std::string& tile, const std::string& record)>& edit) {
  const std::string bytes = tile_log_bytes(tiles_folder);
  std::size_t end = 0;
  std::string error;
  std::string out(kTileLogMagic);
  for (const TileLogEntry& e : parse_tile_log(bytes, end, error))
    out += edit(tile_of(e.frame), bytes.substr(e.offset, kTileRecordHeaderBytes + e.frame.size()));
  std::ofstream(tiles_folder / std::string(kTileLogName), std::ios::binary | std::ios::trunc) << out;
}

}  // namespace solidfarm::farm_harness
