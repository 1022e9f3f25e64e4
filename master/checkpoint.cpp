#include "master/checkpoint.h"

#include <fcntl.h>
#include <pthread.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <exception>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <system_error>

#include <spdlog/spdlog.h>

namespace solidfarm {
namespace {

namespace fs = std::filesystem;

constexpr std::string_view kSuffix = ".result";
constexpr std::string_view kPartial = ".partial";

std::string tile_name(const AttemptId& id) {
  return "v" + std::to_string(id.variant) + "-t" + std::to_string(id.tile) + std::string(kSuffix);
}

[[noreturn]] void fail(const std::string& what) {
  throw std::system_error(errno, std::generic_category(), what);
}

constexpr std::size_t kHeaderBytes = kTileFileMagic.size() + 8;

// The header before a frame: the magic and the frame's checksum (FNV-1a 64, as job_hash).
std::string header_of(std::string_view frame) {
  std::string header(kTileFileMagic);
  const std::uint64_t sum = job_hash(frame);
  for (int byte = 0; byte < 8; ++byte) header.push_back(static_cast<char>((sum >> (8 * byte)) & 0xff));
  return header;
}

// The frame inside a tile file's bytes, or nothing with `error` saying why not.
std::optional<std::string_view> frame_of(std::string_view bytes, std::string& error) {
  if (bytes.size() < kHeaderBytes || !bytes.starts_with(kTileFileMagic)) {
    error = "not a solidfarm tile file";
    return std::nullopt;
  }
  const std::string_view frame = bytes.substr(kHeaderBytes);
  if (bytes.substr(0, kHeaderBytes) != header_of(frame)) {
    error = "its checksum does not match its content";
    return std::nullopt;
  }
  return frame;
}

}  // namespace

Checkpoint::Checkpoint(const fs::path& dir, bool resume) : folder_(dir / "tiles") {
  if (!resume) fs::remove_all(folder_);
  fs::create_directories(folder_);
  // A .partial is a write a crash interrupted: never a tile.
  for (const fs::directory_entry& e : fs::directory_iterator(folder_))
    if (e.path().extension() == kPartial) fs::remove(e.path());
  writer_ = std::thread([this] { write_queued(); });
}

Checkpoint::~Checkpoint() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  changed_.notify_all();
  writer_.join();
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
    auto [id, frame] = std::move(queue_.front());
    queue_.pop_front();
    writing_ = true;
    lock.unlock();
    std::string failure;
    try {
      write(id, frame);
    } catch (const std::exception& e) {
      failure = e.what();
    }
    lock.lock();
    writing_ = false;
    if (!failure.empty() && error_.empty()) error_ = "the checkpoint: " + failure;
    changed_.notify_all();
  }
}

void Checkpoint::write(const AttemptId& id, std::string_view frame) const {
  // No fsync: the rename is atomic against a crash of the master, which is what --resume is for;
  // after a power loss a torn file fails the decoder on resume and its tile is rendered again.
  const fs::path path = folder_ / tile_name(id);
  const std::string partial = path.string() + std::string(kPartial);
  const int fd = ::open(partial.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail("cannot write " + partial);
  std::string bytes = header_of(frame);
  bytes.append(frame);
  for (std::size_t written = 0; written < bytes.size();) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int error = errno;
      ::close(fd);
      errno = error;
      fail("cannot write " + partial);
    }
    written += static_cast<std::size_t>(n);
  }
  if (::close(fd) != 0) fail("cannot write " + partial);
  if (std::rename(partial.c_str(), path.c_str()) != 0) fail("cannot rename " + partial);
}

std::vector<TileResult> Checkpoint::load(
    std::uint64_t job, std::size_t frames, const std::vector<Rect>& tiles,
    const std::function<std::string(const TileResult&)>& check, std::size_t& skipped) const {
  std::vector<TileResult> found;
  skipped = 0;
  std::size_t largest = 0;
  for (const Rect& r : tiles)
    largest = std::max(largest, kHeaderBytes + max_worker_frame_bytes(r.area()));
  for (const fs::directory_entry& e : fs::directory_iterator(folder_)) {
    if (e.path().extension() != kSuffix) continue;
    std::error_code size_error;
    const auto size = fs::file_size(e.path(), size_error);
    std::string error;
    std::optional<Message> message;
    if (size_error)
      error = size_error.message();
    else if (size > largest)
      error = "larger than any tile of the job";
    else {
      std::ifstream in(e.path(), std::ios::binary);
      std::stringstream bytes;
      bytes << in.rdbuf();
      if (const std::optional<std::string_view> frame = frame_of(bytes.view(), error))
        message = decode(*frame, error);
    }
    const TileResult* result = message ? std::get_if<TileResult>(&*message) : nullptr;
    if (message && !result) error = "not a tile result";
    if (result && result->id.job != job) error = "a tile of another job";
    if (result && error.empty() &&
        (result->id.variant >= frames || result->id.tile >= tiles.size() ||
         result->tile.rect != tiles[result->id.tile]))
      error = "not a tile of this job's frames";
    if (result && error.empty()) error = check(*result);
    if (!error.empty()) {
      spdlog::warn("resume: ignored {}: {}", e.path().string(), error);
      ++skipped;
      continue;
    }
    found.push_back(std::move(*std::get_if<TileResult>(&*message)));
  }
  return found;
}

}  // namespace solidfarm
