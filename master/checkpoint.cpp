#include "master/checkpoint.h"

#include <fcntl.h>
#include <pthread.h>
#include <sys/stat.h>
#include <sys/uio.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <exception>
#include <optional>
#include <set>
#include <stdexcept>
#include <system_error>
#include <utility>
#include <vector>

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

std::array<char, kTileRecordHeaderBytes> tile_log_header(std::string_view frame) {
  std::string header;
  put_le(header, frame.size(), 4);
  put_le(header, XXH32(header.data(), 4, 0), 4);
  put_le(header, XXH3_64bits(frame.data(), frame.size()), 8);
  std::array<char, kTileRecordHeaderBytes> out;
  std::memcpy(out.data(), header.data(), out.size());
  return out;
}

std::string tile_log_record(std::string_view frame) {
  const std::array<char, kTileRecordHeaderBytes> header = tile_log_header(frame);
  std::string record;
  record.reserve(kTileRecordHeaderBytes + frame.size());
  record.append(header.data(), header.size());
  record.append(frame);
  return record;
}

int write_pieces(int fd, std::span<iovec> pieces) {
  // At most IOV_MAX pieces a call (1024 on Linux).
  constexpr std::size_t kMaxPieces = 1024;
  std::size_t first = 0;
  for (;;) {
    while (first < pieces.size() && pieces[first].iov_len == 0) ++first;
    if (first == pieces.size()) return 0;
    const std::size_t count = std::min(kMaxPieces, pieces.size() - first);
    const ssize_t n = ::writev(fd, &pieces[first], static_cast<int>(count));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return errno;
    if (n == 0) return EIO;  // nothing taken of what is left, and no reason given
    // Past what was written: whole pieces emptied, then into the one a partial write ended in.
    for (std::size_t left = static_cast<std::size_t>(n); left > 0; ++first) {
      iovec& piece = pieces[first];
      const std::size_t step = std::min(left, piece.iov_len);
      piece.iov_base = static_cast<char*>(piece.iov_base) + step;
      piece.iov_len -= step;
      left -= step;
      if (piece.iov_len > 0) break;
    }
  }
}

namespace {

// A record's header, read: its frame's length and checksum, if the length's own checksum holds
// and no tile's frame is that long.
std::optional<std::pair<std::size_t, std::uint64_t>> header_of(std::string_view header) {
  if (header.size() < kTileRecordHeaderBytes) return std::nullopt;
  const std::uint64_t length = get_le(header.substr(0, 4), 4);
  if (get_le(header.substr(4, 4), 4) != XXH32(header.data(), 4, 0)) return std::nullopt;
  if (length > kMaxTileRecordFrame) return std::nullopt;
  return std::pair{static_cast<std::size_t>(length), get_le(header.substr(8, 8), 8)};
}

// The next whole record at or after `from`: a header that holds, and a frame that is all there
// and matches its checksum. Scans a window of 1 MiB at a time. Each candidate's frame is taken off
// `budget` (kMaxResyncFrameBytes for the whole log); none is found once it is spent.
std::optional<std::size_t> next_whole_record(const TileLogFetch& fetch, std::size_t from,
                                             std::size_t& budget) {
  constexpr std::size_t kWindow = std::size_t{1} << 20;
  for (std::size_t base = from;; base += kWindow) {
    const std::string window(fetch(base, kWindow + kTileRecordHeaderBytes - 1));
    for (std::size_t i = 0; i < kWindow && i + kTileRecordHeaderBytes <= window.size(); ++i) {
      const auto header = header_of(std::string_view(window).substr(i, kTileRecordHeaderBytes));
      if (!header) continue;
      if (header->first > budget) return std::nullopt;
      budget -= header->first;
      const std::string_view frame = fetch(base + i + kTileRecordHeaderBytes, header->first);
      if (frame.size() == header->first && XXH3_64bits(frame.data(), frame.size()) == header->second)
        return base + i;
    }
    if (window.size() < kWindow + kTileRecordHeaderBytes - 1) return std::nullopt;  // the end
  }
}

}  // namespace

std::size_t read_tile_log(const TileLogFetch& fetch,
                          const std::function<void(const TileLogEntry&)>& visit,
                          std::string& error) {
  error.clear();
  const std::string_view magic = fetch(0, kTileLogMagic.size());
  if (magic != kTileLogMagic) {
    error = magic.size() < kTileLogMagic.size() && kTileLogMagic.starts_with(magic)
                ? "torn before its first record"
                : "not a solidfarm tile log";
    return 0;
  }
  std::size_t at = kTileLogMagic.size();
  std::size_t resync_budget = kMaxResyncFrameBytes;
  for (;;) {
    const std::string_view bytes = fetch(at, kTileRecordHeaderBytes);
    if (bytes.empty()) return at;
    const auto header = header_of(bytes);
    if (!header) {
      // Less than a header at the end is a torn tail; a header that does not hold is damage,
      // unless nothing whole follows it (then it is a torn tail too).
      const std::optional<std::size_t> next =
          bytes.size() < kTileRecordHeaderBytes ? std::nullopt
                                                : next_whole_record(fetch, at + 1, resync_budget);
      if (!next) return at;
      TileLogEntry damaged;
      damaged.offset = at;
      damaged.error = std::to_string(*next - at) + " damaged bytes (a record's header does not hold)";
      visit(damaged);
      at = *next;
      continue;
    }
    TileLogEntry entry;
    entry.offset = at;
    entry.frame = fetch(at + kTileRecordHeaderBytes, header->first);
    if (entry.frame.size() < header->first) return at;  // past the end: torn
    if (XXH3_64bits(entry.frame.data(), entry.frame.size()) != header->second)
      entry.error = "its checksum does not match its content";
    visit(entry);
    at += kTileRecordHeaderBytes + header->first;
  }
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
  // O_NONBLOCK: a FIFO planted after the scan above must not block the open; the checks below
  // refuse it, and a hard link to someone else's file.
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_APPEND | O_CLOEXEC | O_NOFOLLOW | O_NONBLOCK,
               0644);
  if (fd_ < 0) fail("cannot write " + path.string());
  struct stat st {};
  try {
    if (::fstat(fd_, &st) != 0) fail("cannot read " + path.string());
    if (!S_ISREG(st.st_mode) || st.st_nlink != 1)
      throw std::runtime_error(path.string() + " is not a file of this program's (" +
                               (S_ISREG(st.st_mode) ? "it has other names" : "not a regular file") +
                               "): move it away or choose another --out");
    size_ = static_cast<std::size_t>(st.st_size);
    if (size_ == 0) append(kTileLogMagic);
  } catch (...) {
    ::close(fd_);
    throw;
  }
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
  std::lock_guard lock(mutex_);
  if (queue_.empty()) queued_since_ = std::chrono::steady_clock::now();
  queue_.emplace_back(id, std::string(frame));
}

void Checkpoint::wake_writer() {
  {
    std::lock_guard lock(mutex_);
    if (queue_.empty()) return;
    if (queue_.size() < kWriteBatchTiles &&
        std::chrono::steady_clock::now() - queued_since_ < kMaxWriteDelay)
      return;
    due_ = true;
  }
  changed_.notify_all();
}

void Checkpoint::flush() {
  {
    std::lock_guard lock(mutex_);
    if (!queue_.empty()) due_ = true;  // what is queued goes now
  }
  changed_.notify_all();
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
    // Only when told (wake_writer: a batch, or its oldest tile's delay; flush; the end), so that
    // what queues during a write waits for its own batch instead of going at once.
    changed_.wait(lock, [&] { return stopping_ || (due_ && !queue_.empty()); });
    due_ = false;
    if (queue_.empty()) return;  // stopping, and everything is written
    // Everything queued, as one append.
    std::deque<std::pair<AttemptId, std::string>> batch = std::exchange(queue_, {});
    // After a failed write nothing more is appended: the run stops, and a tile reported written
    // must be readable by a resume.
    const bool failed_before = !error_.empty();
    writing_ = true;
    lock.unlock();
    std::string failure = failed_before ? "an earlier write failed" : "";
    // Each record's header beside its frame, written from where they lie (write_pieces): no copy
    // of the frames into one buffer, which cost each frame twice over and the buffer's growth.
    std::vector<std::array<char, kTileRecordHeaderBytes>> headers;
    std::vector<iovec> pieces;
    headers.reserve(batch.size());
    pieces.reserve(2 * batch.size());
    for (const auto& [id, frame] : batch) {
      headers.push_back(tile_log_header(frame));
      pieces.push_back({headers.back().data(), headers.back().size()});
      pieces.push_back({const_cast<char*>(frame.data()), frame.size()});
    }
    try {
      if (!failed_before) append(pieces);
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

void Checkpoint::append(std::string_view bytes) {
  iovec piece{const_cast<char*>(bytes.data()), bytes.size()};
  append(std::span<iovec>(&piece, 1));
}

void Checkpoint::append(std::span<iovec> pieces) {
  // No fsync: a record is whole once write() returns, against a crash of the master, which is
  // what --resume is for; after a power loss a torn record fails its checksums or ends the log on
  // resume, and its tile is rendered again.
  std::size_t total = 0;
  for (const iovec& piece : pieces) total += piece.iov_len;
  if (const int error = write_pieces(fd_, pieces); error != 0) {
    // What a part of this append left is cut off (best effort), so that the log ends whole.
    [[maybe_unused]] const int cut = ::ftruncate(fd_, static_cast<off_t>(size_));
    errno = error;
    fail("cannot write " + log().string());
  }
  size_ += total;
}

std::vector<TileResult> Checkpoint::load(
    std::uint64_t job, std::size_t frames, const std::vector<Rect>& tiles,
    const std::function<std::string(const TileResult&)>& check, std::size_t& skipped) {
  std::vector<TileResult> found;
  skipped = 0;
  const fs::path path = log();
  // Read through the descriptor it appends to (the same file, whatever happens to the name), a
  // record at a time: the log may be larger than memory would like, and nothing in it is
  // trusted before its checksums and checks.
  const std::size_t size = size_;
  std::string buffer;
  const TileLogFetch fetch = [&](std::size_t offset, std::size_t n) -> std::string_view {
    if (offset >= size) return {};
    buffer.resize(std::min(n, size - offset));
    std::size_t got = 0;
    while (got < buffer.size()) {
      const ssize_t r = ::pread(fd_, buffer.data() + got, buffer.size() - got,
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
  const std::size_t end = read_tile_log(fetch, visit, error);
  if (error == "not a solidfarm tile log")
    throw std::runtime_error(path.string() + " is not a tile log of this program (" +
                             "another format, or not ours): move it away or choose another --out");
  if (!error.empty())
    spdlog::warn("resume: {} is {}; every tile is rendered again", path.string(), error);
  if (end < size) {
    // A torn tail (or a log torn before its first record): cut it off, so that what is appended
    // next stays readable.
    if (end > 0)
      spdlog::warn("resume: {} ends in {} bytes of a record a crash interrupted; its tile is "
                   "rendered again",
                   path.string(), size - end);
    if (::ftruncate(fd_, static_cast<off_t>(end)) != 0) fail("cannot cut " + path.string());
    size_ = end;
    if (end == 0) append(kTileLogMagic);
  }
  return found;
}

}  // namespace solidfarm
