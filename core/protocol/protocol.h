// The farm's wire messages (docs/farm.md): one versioned schema, one encoder, one decoder that
// checks every field and length. Each message is one msgpack array [version, type, fields...];
// a ZeroMQ message is one frame holding 1 to kMaxMessagesPerFrame such messages back to back
// (since version 7); the ROUTER's identity frame in front of it is the socket's business.
//
// CONTRACT: used by the master, the worker and the tests.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "core/render/render.h"
#include "core/utf8.h"

namespace solidfarm {

/// Bumped on any change of the schema; a message of another version is dropped.
/// 2: Goodbye says whether the peer is refused; TileFailed; every string must be UTF-8; a result
///    carries the CPU time its render threads spent.
/// 3: the service's control messages: Submit, Request, Reply, FilePart (docs/farm.md "The
///    service"); a ZeroMQ message may hold up to 32 frames, each one message
///    of this schema (a lease's tile requests, a batch of results: docs/farm.md "Leases").
/// 4: a result's evaluation counts in the narrowest of 1, 2 or 4 bytes a pixel that holds the
///    tile's largest (the width told by the field's length), and its flags as an empty field when
///    every pixel's are 0: 13 bytes a pixel for point and Gauss tiles instead of 17.
/// 5: a result's `repeats`, a bit a pixel (the tile's raster order, least significant bit first)
///    set where the pixel's colour has the bits of the pixel before it, whose colour `rgb` then
///    leaves out; empty when that would save nothing. A background tile is 1/8 byte a pixel of
///    colour instead of 12 (docs/farm.md "Leases").
/// 6: a result's `evals_repeats`, the same bits for its evaluation counts (a point or Gauss tile
///    has one or two counts): 1/8 byte a pixel of counts instead of 1; figure 8's 32 x 32 tiles
///    7,189 to 6,362 bytes on average (docs/farm.md "Leases").
/// 7: a ZeroMQ message is one frame, and a lease (its job text and tile requests) or a batch of
///    results is 1 to kMaxMessagesPerFrame messages back to back in it, instead of a frame each:
///    libzmq spends about 25 us of CPU across both ends on each 6 KB frame, most of it gone when
///    the frames are one (docs/farm.md "Leases"). A ZeroMQ message of more than one frame is
///    dropped.
/// 8: a result carries `started`, its render's start on the worker's own steady clock, so that the
///    master places a worker's renders on its clock by one offset for all of them, bounded by
///    every dispatch and receive (Dispatcher::render_start), instead of each by half its round
///    trip (which put one thread's renders on top of each other by up to 0.9 ms).
inline constexpr std::uint32_t kProtocolVersion = 8;

/// The most protocol messages in one frame: a lease's job text and tile requests, or a worker's
/// batch of results. A frame with more is dropped whole.
inline constexpr std::size_t kMaxMessagesPerFrame = 32;
/// A worker's batch of results stops growing at this many bytes (unless one result alone is
/// larger): the master's bound on a worker's frame is then at most this for tiles whose 32
/// results would pass it.
inline constexpr std::size_t kMaxBatchBytes = std::size_t{4} << 20;

/// ZMQ_MAXMSGSIZE on both ends, and the decoder's own bound: nothing larger is even read.
inline constexpr std::size_t kMaxMessageBytes = std::size_t{32} << 20;
/// A job file larger than this cannot travel (job files are a few kilobytes).
inline constexpr std::size_t kMaxJobSourceBytes = std::size_t{4} << 20;
/// The largest tile, in pixels: its result (17 bytes a pixel) stays well under kMaxMessageBytes.
inline constexpr long kMaxTilePixels = long{1} << 20;
/// Worker ids, host names and goodbye reasons are bounded strings.
inline constexpr std::size_t kMaxLabelBytes = 1024;
/// A worker offers at most this many threads; the master's credit for it is threads + 1.
inline constexpr int kMaxWorkerThreads = 4096;

/// The largest frame a worker can need to send for a tile of `pixels` pixels (a result: 17 bytes a
/// pixel and a header), and never less than a READY or GOODBYE with labels at their bound: one
/// message of a worker's frame (the frame's bound is max_batch_frame_bytes).
constexpr std::size_t max_worker_frame_bytes(long pixels) {
  const std::size_t result = static_cast<std::size_t>(pixels) * 17 + 256;
  const std::size_t labels = 2 * kMaxLabelBytes + 256;
  return result > labels ? result : labels;
}
/// The largest frame of a worker's for tiles of `pixels` pixels: one message as above, or a batch
/// of up to kMaxMessagesPerFrame of them, at most kMaxBatchBytes unless it is one message
/// (pack_frames). The master sets ZMQ_MAXMSGSIZE to this for its job's tile, so no peer can make
/// it take more.
constexpr std::size_t max_batch_frame_bytes(long pixels) {
  const std::size_t one = max_worker_frame_bytes(pixels);
  const std::size_t many = kMaxMessagesPerFrame * one;
  const std::size_t batch = many < kMaxBatchBytes ? many : kMaxBatchBytes;
  return one > batch ? one : batch;
}
/// The largest tile request (header, attempt, rectangle), every integer at its widest.
inline constexpr std::size_t kMaxTileRequestBytes = 64;
/// The largest frame a master sends (a lease: the job text and its header, then at most
/// kMaxMessagesPerFrame - 1 tile requests): the worker's ZMQ_MAXMSGSIZE.
inline constexpr std::size_t kMaxMasterFrameBytes =
    kMaxJobSourceBytes + 256 + (kMaxMessagesPerFrame - 1) * kMaxTileRequestBytes;

/// Identifies one try at one tile: late or repeated results are recognised by it (issue 7).
struct AttemptId {
  std::uint64_t job = 0;      ///< content hash of the job's source text
  std::uint32_t variant = 0;  ///< index into Job::variants; variants.size() is the reference
  std::uint32_t tile = 0;     ///< index into split_into_tiles(width, height, tile)
  std::uint32_t attempt = 0;  ///< 0 for the first dispatch of the tile, then 1, 2, ...
  friend bool operator==(const AttemptId&, const AttemptId&) = default;
};

/// worker -> master, first thing after connecting: who it is and how many tiles it can take.
struct Ready {
  std::string worker;  ///< a label unique per worker process (host:pid:session)
  std::string host;
  std::uint32_t threads = 1;
};

/// master -> worker, once per worker before its first tile of the job.
struct JobText {
  std::uint64_t hash = 0;  ///< job_hash(source); the decoder checks that it matches
  std::string source;      ///< the job file's TOML text (Job::source)
};

/// master -> worker: render this rectangle of this variant.
struct TileRequest {
  AttemptId id;
  Rect rect;
};

/// worker -> master: the rendered tile and where its time went, on the worker's clock.
struct TileResult {
  AttemptId id;
  TileBuffer tile{Rect{}};    ///< rect, rgb, evals, flags; tile.seconds is the render's wall
                              ///< time, tile.cpu_seconds its render threads' CPU time
  double wait_seconds = 0.0;  ///< from the request's arrival to the start of its render
  double hold_seconds = 0.0;  ///< from the request's arrival to the result's departure
  /// The render's start on the worker's steady clock (seconds from its epoch, which is the
  /// worker's own: only differences between one worker's values mean anything).
  double started = 0.0;
};

/// Both ways, once a second when nothing else was sent: "still here".
struct Heartbeat {};

/// Both ways: the master is done with the worker, or the worker is leaving (SIGTERM, a bad job).
struct Goodbye {
  std::string reason;
  /// master -> worker: the master will not take this worker's work (blocklisted, refused); the
  /// worker says why and exits non-zero instead of coming back.
  bool refused = false;
};

/// worker -> master: this attempt could not be rendered (the renderer threw); the worker goes on.
/// It counts against the tile, not the worker: a tile that fails on kMaxFailures workers fails
/// the job.
struct TileFailed {
  AttemptId id;
  std::string reason;
};

/// A job's priority in the service's queue: higher goes first.
inline constexpr int kMaxPriority = 1000;
/// The most bytes of one FilePart's data: a file larger than this travels in several.
inline constexpr std::size_t kMaxFilePartBytes = std::size_t{4} << 20;
/// A Reply's text (a status, which lists the queue) is at most this long.
inline constexpr std::size_t kMaxReplyBytes = std::size_t{8} << 20;

/// client -> master service: queue this job (its TOML text) at this priority.
struct Submit {
  std::int32_t priority = 0;  ///< -kMaxPriority..kMaxPriority
  std::string source;         ///< the job file's text, at most kMaxJobSourceBytes
  std::string origin;         ///< the file it came from, for messages: shown, never a path
};

/// client -> master service: a question about the queue or one job.
struct Request {
  /// "status" (job 0: the whole queue), "cancel", "files" (a finished job's images and report,
  /// answered with FileParts and a closing Reply).
  std::string verb;
  std::uint64_t job = 0;
};

/// master service -> client: the answer to a Submit or Request. `text` is JSON for a status and a
/// submit (docs/farm.md), a sentence otherwise.
/// What a service under a flood of requests answers past the few it takes a turn; a client asks
/// again after a pause (master/farm.h kMaxRequestsPerTurn).
inline constexpr std::string_view kServiceBusy = "the service is busy: ask again";

struct Reply {
  bool ok = false;
  std::string text;
};

/// master service -> client: part of one file of a finished job, in order; `last` ends the file.
struct FilePart {
  std::string name;  ///< a plain file name, or maps/NAME: the client checks it before writing
  std::string data;
  bool last = false;
};

using Message = std::variant<Ready, JobText, TileRequest, TileResult, Heartbeat, Goodbye,
                             TileFailed, Submit, Request, Reply, FilePart>;

/// The message's type as logs and docs/farm.md name it ("ready", "job", "tile", ...).
std::string_view message_name(const Message& message);

/// FNV-1a, 64 bits, of the job's source text: the same on every host and build.
std::uint64_t job_hash(std::string_view source);

/// The one encoder: the bytes of one ZeroMQ frame.
std::string encode(const Message& message);

/// The protocol version a frame says it is in, if it starts like a solidfarm message (a msgpack
/// array whose first element is an unsigned integer): what a peer of another version is told.
std::optional<std::uint32_t> message_version(std::string_view bytes);
/// A goodbye in version 1's schema ([1, 6, reason]), the one message an old peer can read.
std::string encode_version1_goodbye(std::string_view reason);

/// is_utf8 (core/utf8.h): whether a string is well-formed UTF-8, as every string of a message
/// must be.

/// The one decoder. Returns the message, or nothing with `error` saying what was wrong: a garbled,
/// truncated, oversized, trailing-byte or wrong-version message, a field of the wrong type, a
/// length that disagrees with the rectangle, a value out of range, a string that is not UTF-8. It
/// never throws.
std::optional<Message> decode(std::string_view bytes, std::string& error);

/// Splits a frame into its messages, back to back, without decoding them: each is then read by
/// decode() on its own, so that no more than one decoded message need be held at a time. False,
/// with `error`, when the frame is not 1 to kMaxMessagesPerFrame whole msgpack values within the
/// decoder's bounds (garbled, cut short, too deep or too many): such a frame is dropped whole,
/// since no boundary after the damage can be trusted. A value that is whole but fails the schema
/// is one message, which decode() refuses on its own. It never throws, and allocates nothing but
/// `messages`.
bool split_frame(std::string_view frame, std::vector<std::string_view>& messages,
                 std::string& error);

/// The frames a batch of encoded messages goes in, in order (a worker's results): at most
/// kMaxMessagesPerFrame a frame, and a new frame where the next message would take one past
/// kMaxBatchBytes (a message larger than that is a frame alone). Each frame of results for tiles
/// of at most P pixels is then within max_batch_frame_bytes(P).
std::vector<std::string> pack_frames(std::vector<std::string> messages);

}  // namespace solidfarm
