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

namespace solidfarm::farm_harness {

/// "v<variant>-t<tile>", built piece by piece: gcc 12 warns falsely (-Wrestrict) about
/// "v" + std::string.
inline std::string tile_name(const AttemptId& id) {
  return std::string(1, 'v')
      .append(std::to_string(id.variant))
      .append("-t")
      .append(std::to_string(id.tile));
}

/// The log's bytes, or empty when it cannot be read.
inline std::string tile_log_bytes(const std::filesystem::path& tiles_folder) {
  std::ifstream in(tiles_folder / std::string(kTileLogName), std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// "v<variant>-t<tile>" of each whole record of the log whose checksum matches and which decodes
/// to a tile result: what a resume would keep, its checks of the pixels aside. The master may be
/// appending meanwhile; a record it has not finished is not counted.
inline std::set<std::string> tiles_in_log(const std::filesystem::path& tiles_folder) {
  const std::string bytes = tile_log_bytes(tiles_folder);
  std::size_t end = 0;
  std::string error;
  std::set<std::string> names;
  for (const TileLogEntry& e : parse_tile_log(bytes, end, error)) {
    if (!e.error.empty()) continue;
    const std::optional<Message> m = decode(e.frame, error);
    if (!m || !std::holds_alternative<TileResult>(*m)) continue;
    names.insert(tile_name(std::get<TileResult>(*m).id));
  }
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
  for (const TileLogEntry& e : parse_tile_log(bytes, end, error)) {
    const std::string record =
        bytes.substr(e.offset, kTileRecordHeaderBytes + e.frame.size());
    std::string tile;
    if (const std::optional<Message> m = decode(e.frame, error);
        m && std::holds_alternative<TileResult>(*m)) {
      tile = tile_name(std::get<TileResult>(*m).id);
    }
    out += edit(tile, record);
  }
  std::ofstream(tiles_folder / std::string(kTileLogName), std::ios::binary | std::ios::trunc) << out;
}

}  // namespace solidfarm::farm_harness
