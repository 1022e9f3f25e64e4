#include "master/checkpoint.h"

#include <fcntl.h>
#include <pthread.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <exception>
#include <set>
#include <stdexcept>
#include <system_error>
#include <utility>

#include <spdlog/spdlog.h>
#include <xxhash.h>

namespace solidfarm {
namespace {

namespace fs = std::filesystem;

// The per-tile files of builds before the log (v<digits>-t<digits>.result, and .partial for one
// a crash interrupted): this program's own, in a format it no longer reads.
bool is_old_tile_file_name(std::string_view name) {
  constexpr std::string_view kSuffix = ".result", kPartial = ".partial";
  if (name.ends_with(kPartial)) name.remove_suffix(kPartial.size());
  if (!name.ends_with(kSuffix)) return false;
  name.remove_suffix(kSuffix.size());
  const auto digits = [&](char lead) {
    if (name.empty() || name.front() != lead) return false;
    name.remove_prefix(1);
    std::size_t n = 0;
    while (n < name.size() && name[n] >= '0' && name[n] <= '9') ++n;
    if (n == 0 || n > 10) return false;
    name.remove_prefix(n);
    return true;
  };
  if (!digits('v') || name.empty() || name.front() != '-') return false;
  name.remove_prefix(1);
  return digits('t') && name.empty();
}

// A file name from the folder, shown safely in a message.
std::string quote(const std::string& name) {
  std::string shown = "\"";
  for (char c : name.substr(0, 80)) shown += (c >= ' ' && c <= '~') ? c : '?';
  return shown + (name.size() > 80 ? "...\"" : "\"");
}

[[noreturn]] void fail(const std::string& what) {
  throw std::system_error(errno, std::generic_category(), what);
}

void put_le(std::string& out, std::uint64_t value, int bytes) {
  for (int byte = 0; byte < bytes; ++byte) out.push_back(static_cast<char>((value >> (8 * byte)) & 0xff));
}

std::uint64_t get_le(std::string_view in, int bytes) {
  std::uint64_t value = 0;
  for (int byte = 0; byte < bytes; ++byte)
    value |= static_cast<std::uint64_t>(static_cast<unsigned char>(in[byte])) << (8 * byte);
  return value;
}

}  // namespace

std::string tile_log_record(std::string_view frame) {
  std::string record;
  record.reserve(kTileRecordHeaderBytes + frame.size());
  put_le(record, frame.size(), 4);
  put_le(record, XXH3_64bits(frame.data(), frame.size()), 8);
  record.append(frame);
  return record;
}

std::size_t read_tile_log(const TileLogFetch& fetch, std::size_t max_frame,
                          const std::function<void(const TileLogEntry&)>& visit,
                          std::string& error) {
  const std::string_view magic = fetch(0, kTileLogMagic.size());
  if (magic != kTileLogMagic) {
    error = magic.size() < kTileLogMagic.size() && kTileLogMagic.starts_with(magic)
                ? "torn before its first record"
                : "not a solidfarm tile log";
    return 0;
  }
  std::size_t at = kTileLogMagic.size();
  for (;;) {
    const std::string_view header = fetch(at, kTileRecordHeaderBytes);
    if (header.size() < kTileRecordHeaderBytes) return at;
    const std::uint64_t length = get_le(header.substr(0, 4), 4);
    const std::uint64_t sum = get_le(header.substr(4, 8), 8);
    // A length no tile can have: the record was being appended at a crash (or is no record).
    if (length > max_frame) return at;
    TileLogEntry entry;
    entry.offset = at;
    entry.frame = fetch(at + kTileRecordHeaderBytes, length);
    if (entry.frame.size() < length) return at;  // past the end: torn
    if (XXH3_64bits(entry.frame.data(), entry.frame.size()) != sum)
      entry.error = "its checksum does not match its content";
    visit(entry);
    at += kTileRecordHeaderBytes + length;
  }
}

std::vector<TileLogEntry> parse_tile_log(std::string_view bytes, std::size_t max_frame,
                                         std::size_t& end, std::string& error) {
  std::vector<TileLogEntry> entries;
  const auto fetch = [&](std::size_t offset, std::size_t n) {
    return offset >= bytes.size() ? std::string_view() : bytes.substr(offset, n);
  };
  end = read_tile_log(fetch, max_frame, [&](const TileLogEntry& e) { entries.push_back(e); }, error);
  return entries;
}

Checkpoint::Checkpoint(const fs::path& dir, bool resume) : folder_(dir / "tiles") {
  // DIR/tiles holds this program's checkpoints and nothing else: a run removes only files it
  // recognises by name as its own (a fresh run its log, any run the tile files of older builds),
  // and refuses a folder that holds anything else before it removes anything.
  std::error_code error;
  const fs::file_status status = fs::symlink_status(folder_, error);
  if (fs::exists(status) && !fs::is_directory(status))
    throw std::runtime_error(folder_.string() +
                             " is not a folder: the run keeps its checkpoints there; move it "
                             "away or choose another --out");
  fs::create_directories(folder_);
  std::vector<fs::path> remove;
  std::size_t older = 0;
  for (const fs::directory_entry& e : fs::directory_iterator(folder_)) {
    const std::string name = e.path().filename().string();
    const bool regular = e.is_regular_file() && !e.is_symlink();
    const bool log = regular && name == kTileLogName;
    const bool old = regular && is_old_tile_file_name(name);
    if (!log && !old)
      throw std::runtime_error(
          folder_.string() + " holds " + quote(name) + ", which is not a checkpoint of this " +
          "program (" + std::string(kTileLogName) + ", or an older build's vN-tM.result): a run " +
          "removes its own checkpoints there, so it keeps nothing else; move it away or choose " +
          "another --out");
    if (old || !resume) remove.push_back(e.path());
    older += old;
  }
  if (older > 0 && resume)
    spdlog::warn("resume: {} holds {} tile files of an older build, which this one does not "
                 "read: their tiles are rendered again",
                 folder_.string(), older);
  for (const fs::path& path : remove) fs::remove(path);
  const fs::path path = log();
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC | O_NOFOLLOW, 0644);
  if (fd_ < 0) fail("cannot write " + path.string());
  struct stat st {};
  if (::fstat(fd_, &st) != 0) fail("cannot read " + path.string());
  if (st.st_size == 0) append(kTileLogMagic);
  writer_ = std::thread([this] { write_queued(); });
}

Checkpoint::~Checkpoint() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  changed_.notify_all();
  writer_.join();
  ::close(fd_);
}

void Checkpoint::write_later(const AttemptId& id, std::string_view frame) {
  {
    std::lock_guard lock(mutex_);
    queue_.emplace_back(id, std::string(frame));
  }
  changed_.notify_all();
}

void Checkpoint::flush() {
  std::unique_lock lock(mutex_);
  changed_.wait(lock, [&] { return (queue_.empty() && !writing_) || !error_.empty(); });
  if (!error_.empty()) throw std::runtime_error(error_);
}

std::vector<AttemptId> Checkpoint::take_written() {
  std::lock_guard lock(mutex_);
  return std::exchange(written_, {});
}

std::string Checkpoint::error() const {
  std::lock_guard lock(mutex_);
  return error_;
}

void Checkpoint::write_queued() {
  // Named so that top and perf tell the disk's cost from the poll loop's.
  pthread_setname_np(pthread_self(), "checkpoint");
  std::unique_lock lock(mutex_);
  for (;;) {
    changed_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
    if (queue_.empty()) return;  // stopping, and everything is written
    // Whatever queued while the last write went on, as one append.
    std::deque<std::pair<AttemptId, std::string>> batch = std::exchange(queue_, {});
    writing_ = true;
    lock.unlock();
    std::string bytes, failure;
    for (const auto& [id, frame] : batch) bytes += tile_log_record(frame);
    try {
      append(bytes);
    } catch (const std::exception& e) {
      failure = e.what();
    }
    lock.lock();
    writing_ = false;
    if (failure.empty())
      for (const auto& [id, frame] : batch) written_.push_back(id);
    if (!failure.empty() && error_.empty()) error_ = "the checkpoint: " + failure;
    changed_.notify_all();
  }
}

void Checkpoint::append(std::string_view bytes) const {
  // No fsync: a record is whole once write() returns, against a crash of the master, which is
  // what --resume is for; after a power loss a torn record fails its checksum or ends the log on
  // resume, and its tile is rendered again.
  for (std::size_t written = 0; written < bytes.size();) {
    const ssize_t n = ::write(fd_, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) fail("cannot write " + log().string());
    written += static_cast<std::size_t>(n);
  }
}

std::vector<TileResult> Checkpoint::load(
    std::uint64_t job, std::size_t frames, const std::vector<Rect>& tiles,
    const std::function<std::string(const TileResult&)>& check, std::size_t& skipped) {
  std::vector<TileResult> found;
  skipped = 0;
  std::size_t largest = 0;
  for (const Rect& r : tiles) largest = std::max(largest, max_worker_frame_bytes(r.area()));
  const fs::path path = log();
  // Read through its own descriptor, a record at a time: the log may be larger than memory
  // would like, and nothing in it is trusted before its checksum and checks.
  const int in = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW);
  if (in < 0) fail("cannot read " + path.string());
  struct stat st {};
  if (::fstat(in, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(in);
    throw std::runtime_error(path.string() + " is not a regular file");
  }
  const auto size = static_cast<std::size_t>(st.st_size);
  std::string buffer;
  const TileLogFetch fetch = [&](std::size_t offset, std::size_t n) -> std::string_view {
    if (offset >= size) return {};
    buffer.resize(std::min(n, size - offset));
    std::size_t got = 0;
    while (got < buffer.size()) {
      const ssize_t r = ::pread(in, buffer.data() + got, buffer.size() - got,
                                static_cast<off_t>(offset + got));
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) break;  // shorter than it was: what there is
      got += static_cast<std::size_t>(r);
    }
    buffer.resize(got);
    return buffer;
  };
  std::set<std::pair<std::uint32_t, std::uint32_t>> seen;
  std::size_t n = 0;
  const auto visit = [&](const TileLogEntry& entry) {
    const std::size_t record = n++;
    std::string why = entry.error;
    std::optional<Message> message;
    if (why.empty()) message = decode(entry.frame, why);
    TileResult* result = message ? std::get_if<TileResult>(&*message) : nullptr;
    if (message && !result) why = "not a tile result";
    if (result && result->id.job != job) why = "a tile of another job";
    if (result && why.empty() &&
        (result->id.variant >= frames || result->id.tile >= tiles.size() ||
         result->tile.rect != tiles[result->id.tile]))
      why = "not a tile of this job's frames";
    if (result && why.empty() && seen.count({result->id.variant, result->id.tile}) > 0)
      why = "a tile the log already holds";
    if (result && why.empty()) why = check(*result);
    if (!why.empty()) {
      // Name the tile where the record says which it is (its bytes may be what is wrong).
      const std::string tile = result ? " (v" + std::to_string(result->id.variant) + "-t" +
                                            std::to_string(result->id.tile) + ")"
                                      : "";
      spdlog::warn("resume: ignored record {} at byte {} of {}{}: {}", record, entry.offset,
                   path.string(), tile, why);
      ++skipped;
      return;
    }
    seen.emplace(result->id.variant, result->id.tile);
    found.push_back(std::move(*result));
  };
  std::string error;
  std::size_t end = read_tile_log(fetch, largest, visit, error);
  ::close(in);
  if (!error.empty())
    spdlog::warn("resume: ignored {}: {}; every tile is rendered again", path.string(), error);
  if (end < size) {
    // A torn tail (or no log at all): cut it off, so that what is appended next stays readable.
    if (end > 0)
      spdlog::warn("resume: {} ends in {} bytes of a record a crash interrupted; its tile is "
                   "rendered again",
                   path.string(), size - end);
    if (::ftruncate(fd_, static_cast<off_t>(end)) != 0) fail("cannot cut " + path.string());
    if (end == 0) append(kTileLogMagic);
  }
  return found;
}

}  // namespace solidfarm
