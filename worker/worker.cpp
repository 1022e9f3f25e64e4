#include "worker/worker.h"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iterator>
#include <optional>
#include <stdexcept>
#include <thread>
#include <utility>

#include <spdlog/spdlog.h>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "core/curve/curve.h"
#include "core/keep_memory.h"
#include "core/protocol/protocol.h"
#include "worker/render_loop.h"

namespace solidfarm {
namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

// The guide's Paranoid Pirate figures: a heartbeat a second, the peer dead after three missed.
constexpr auto kHeartbeat = 1s;
constexpr auto kSilenceLimit = 3 * kHeartbeat;
constexpr auto kFirstBackoff = 1s;
constexpr auto kLastBackoff = 32s;
// LINGER is 0 so that nothing stale outlives a connection; a goodbye may take this long to leave.
constexpr auto kGoodbyeLinger = 1000ms;
// How often the loop looks at the stop flag when nothing else wakes it.
constexpr auto kPollSlice = 100ms;

std::string take_environment(const char* name) {
  const char* value = std::getenv(name);
  if (!value) throw std::runtime_error(std::string("--keys-from-environment: ") + name + " is not set");
  std::string text = value;
  unsetenv(name);  // not handed on to anything this process starts
  return text;
}

std::string host_name() {
  char name[256] = {};
  if (gethostname(name, sizeof name - 1) != 0) return "unknown";
  return name;
}

class Connection {
 public:
  Connection(zmq::context_t& context, const WorkerOptions& options)
      : context_(context), options_(options), label_(host_name() + ":" + std::to_string(getpid())) {
    if (!options.curve.empty()) {
      if (!curve_available()) throw std::runtime_error("--curve: this libzmq has no CURVE");
      keys_ = read_key_pair(options.curve, options.key);
      master_key_file_ = (std::filesystem::path(options.curve) / "master.public").string();
      master_key_ = read_key(master_key_file_);
      own_key_file_ =
          (std::filesystem::path(options.curve) / (options.key + ".public")).string();
    } else if (options.keys_from_environment) {
      master_key_ = take_environment(kKeyEnvironment[0]);
      keys_.public_key = take_environment(kKeyEnvironment[1]);
      keys_.secret_key = take_environment(kKeyEnvironment[2]);
      master_key_file_ = "the master's key from the environment";
      own_key_file_ = "this run's local key";
    }
  }

  void open() {
    socket_ = zmq::socket_t(context_, zmq::socket_type::dealer);
    socket_.set(zmq::sockopt::linger, 0);
    // Nothing a master legitimately sends is larger than the job.
    socket_.set(zmq::sockopt::maxmsgsize, static_cast<std::int64_t>(kMaxMasterFrameBytes));
    if (!master_key_.empty()) make_curve_client(socket_, keys_, master_key_);
    // The socket's own events tell a refused key and a failed handshake from a silent master.
    ++session_;
    const std::string monitor = "inproc://worker-monitor-" + std::to_string(session_);
    if (zmq_socket_monitor(socket_.handle(), monitor.c_str(),
                           ZMQ_EVENT_CONNECTED | ZMQ_EVENT_DISCONNECTED |
                               ZMQ_EVENT_HANDSHAKE_SUCCEEDED | ZMQ_EVENT_HANDSHAKE_FAILED_AUTH |
                               ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL |
                               ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL) != 0)
      throw zmq::error_t();
    monitor_ = zmq::socket_t(context_, zmq::socket_type::pair);
    monitor_.set(zmq::sockopt::linger, 0);
    monitor_.connect(monitor);
    socket_.connect(options_.connect);
    answered_ = false;
    handshaken_ = false;
    dropped_ = false;
    warned_handshake_ = false;
    say_ready();
    spdlog::info("connecting to {} as {} with {} threads (session {})", options_.connect, label_,
                 options_.threads, session_);
  }

  void close() {
    zmq_socket_monitor(socket_.handle(), nullptr, 0);
    monitor_.close();
    socket_.close();
  }

  /// Reads the socket's events. Returns why the worker must stop (the master refused its key), or
  /// empty; a handshake that failed otherwise is said once per connection, and ZeroMQ retries.
  std::string read_events() {
    for (;;) {
      std::vector<zmq::message_t> event;
      if (!zmq::recv_multipart(monitor_, std::back_inserter(event), zmq::recv_flags::dontwait))
        return {};
      if (event.empty() || event[0].size() < 6) continue;
      std::uint16_t type = 0;
      std::uint32_t value = 0;
      std::memcpy(&type, event[0].data(), 2);
      std::memcpy(&value, static_cast<const char*>(event[0].data()) + 2, 4);
      if (type == ZMQ_EVENT_HANDSHAKE_SUCCEEDED) {
        handshaken_ = true;
        // A handshake after the connection dropped is a master that may not know this worker
        // (a restarted service): say READY at once instead of waiting out the silence limit.
        if (dropped_) {
          dropped_ = false;
          // Logged before the send, so that whoever reads READY can also read this line.
          spdlog::info("reconnected to {}: saying READY again", options_.connect);
          say_ready();
        }
      } else if (type == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH) {
        if (own_key_file_.empty())
          return "the master at " + options_.connect + " refused this worker (status " +
                 std::to_string(value) +
                 "): it admits only keys in its allow-list (give --curve DIR --key NAME), or on "
                 "an embedded master's socket only the workers it started itself";
        return "the master at " + options_.connect + " refused this worker's key (" +
               own_key_file_ + ", status " + std::to_string(value) +
               "): ask the master's operator to copy it into the master's allowed/ folder";
      } else if ((type == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL ||
                  type == ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL ||
                  (type == ZMQ_EVENT_DISCONNECTED && !handshaken_)) &&
                 !warned_handshake_) {
        warned_handshake_ = true;
        spdlog::error(
            "reached {} but the {} handshake did not complete: {}; retrying", options_.connect,
            master_key_.empty() ? "ZeroMQ" : "CURVE",
            master_key_.empty() ? "the master may require CURVE keys (--curve DIR --key NAME)"
                                : "is " + master_key_file_ +
                                      " that master's public key? A master started with "
                                      "other keys cannot read this worker's hello");
      }
      // ZeroMQ reconnects by itself; until the next handshake there is no pipe to the master.
      if (type == ZMQ_EVENT_DISCONNECTED) {
        dropped_ = handshaken_ || dropped_;
        handshaken_ = false;
      }
    }
  }
  zmq::socket_t& monitor() { return monitor_; }

  /// The last message: unlike every other, worth waiting a moment for on the way out.
  void say_goodbye(const std::string& reason) {
    socket_.set(zmq::sockopt::linger, static_cast<int>(kGoodbyeLinger.count()));
    send(Goodbye{reason});
  }

  void say_ready() {
    send(Ready{label_, host_name(), static_cast<std::uint32_t>(options_.threads)});
    heard_ = Clock::now();
  }

  // dontwait: with credit-based dispatch the pipe never fills; if it did, the master would
  // re-dispatch what was lost, which is better than a worker stuck in send.
  void send(const Message& message) { send_frame(encode(message)); }
  /// One frame of one message, or of a batch of results back to back.
  void send_frame(const std::string& frame) {
    // Before the handshake there is no pipe to the master yet: ZeroMQ has nowhere to queue.
    if (!socket_.send(zmq::buffer(frame), zmq::send_flags::dontwait) && handshaken_)
      spdlog::warn("the master's pipe is full, a message was dropped");
    sent_ = Clock::now();
  }

  zmq::socket_t& socket() { return socket_; }
  std::uint64_t session() const { return session_; }
  Clock::time_point heard() const { return heard_; }
  Clock::time_point sent() const { return sent_; }
  void mark_heard() {
    heard_ = Clock::now();
    answered_ = true;
  }
  /// Whether any master has spoken on this connection yet.
  bool answered() const { return answered_; }

 private:
  zmq::context_t& context_;
  const WorkerOptions& options_;
  std::string label_;
  KeyPair keys_;
  std::string master_key_;
  std::string master_key_file_, own_key_file_;  ///< for messages
  zmq::socket_t socket_;
  zmq::socket_t monitor_;
  bool handshaken_ = false;
  bool dropped_ = false;  ///< the connection dropped after a handshake; the next one says READY
  bool warned_handshake_ = false;
  std::uint64_t session_ = 0;
  Clock::time_point heard_, sent_;
  bool answered_ = false;
};

// Whether `bytes` start a message of another protocol version than this worker's, which it then
// says: the worker cannot work for that master.
bool other_version(std::string_view bytes) {
  const std::optional<std::uint32_t> version = message_version(bytes);
  if (!version || *version == kProtocolVersion) return false;
  spdlog::error(
      "the master speaks solidfarm protocol version {}, this worker {}: run the same solidfarm "
      "build on both",
      *version, kProtocolVersion);
  return true;
}

// Sleeps for `span` unless `stop` is raised first.
void sleep_unless_stopped(Clock::duration span, const std::atomic<bool>& stop) {
  const auto until = Clock::now() + span;
  while (!stop && Clock::now() < until) std::this_thread::sleep_for(kPollSlice);
}

}  // namespace

namespace {

// Why `frame` did not come from this process's parent under this user, by the credentials the
// kernel gave for its unix socket's other end (libzmq's Peer-Address: HOST:UID:GID:PID); empty
// when it did.
std::string not_from_parent(const zmq::message_t& frame) {
  const char* address = zmq_msg_gets(frame.handle(), "Peer-Address");
  const std::optional<PeerProcess> peer =
      address ? ipc_peer_process(address) : std::optional<PeerProcess>();
  if (!peer) return "its connection carries no process credentials (is it a unix socket?)";
  if (peer->pid != getppid() || peer->uid != geteuid())
    return "it is process " + std::to_string(peer->pid) + " of user " + std::to_string(peer->uid) +
           ", not the master that started this worker (process " + std::to_string(getppid()) +
           " of user " + std::to_string(geteuid()) + ")";
  return {};
}

}  // namespace

int run_worker(const WorkerOptions& options, const std::atomic<bool>& stop) {
  zmq::context_t context(1);
  RenderLoop renderer(options.threads);
  prefault_heap(kPrefaultHeapBytes);  // the socket thread's, beside the render thread's warm-up
  // READY only once a lease would render at once (RenderLoop::wait_until_warm).
  if (const std::string error = renderer.wait_until_warm(); !error.empty())
    spdlog::warn("the warm-up render failed ({}): the first job pays its set-up", error);
  Connection connection(context, options);
  connection.open();
  auto backoff = kFirstBackoff;

  for (;;) {
    if (stop) {
      connection.say_goodbye("stopped by signal");
      spdlog::info("stopping: said goodbye, the master takes the held tiles back");
      return 0;
    }
    zmq::pollitem_t items[] = {{connection.socket().handle(), 0, ZMQ_POLLIN, 0},
                               {nullptr, renderer.wake_fd(), ZMQ_POLLIN, 0},
                               {connection.monitor().handle(), 0, ZMQ_POLLIN, 0}};
    try {
      zmq::poll(items, 3, std::chrono::milliseconds(kPollSlice));
    } catch (const zmq::error_t& e) {
      if (e.num() != EINTR) throw;
      continue;  // a signal: the loop's top looks at `stop`
    }
    if (items[2].revents & ZMQ_POLLIN) {
      if (const std::string refused = connection.read_events(); !refused.empty()) {
        spdlog::error("{}", refused);
        return 1;
      }
    }

    if (items[0].revents & ZMQ_POLLIN) {
      zmq::message_t frame;
      std::vector<std::string_view> parts;
      while (connection.socket().recv(frame, zmq::recv_flags::dontwait)) {
        if (options.master_is_parent) {
          if (const std::string wrong = not_from_parent(frame); !wrong.empty()) {
            spdlog::error("{} sent this worker a message but {}: leaving", options.connect, wrong);
            return 1;
          }
        }
        connection.mark_heard();
        backoff = kFirstBackoff;
        std::string error;
        if (!split_frame(frame.to_string_view(), parts, error)) {
          if (other_version(frame.to_string_view())) return 1;
          spdlog::warn("dropped a frame from the master: {}", error);
          continue;
        }
        std::vector<std::optional<Message>> messages;
        for (const std::string_view part : parts) {
          messages.push_back(decode(part, error));
          if (messages.back()) continue;
          if (other_version(part)) return 1;
          spdlog::warn("dropped a message from the master: {}", error);
        }
        // A lease is one frame: its last tile request is its last tile.
        std::size_t last_tile = messages.size();
        for (std::size_t n = 0; n < messages.size(); ++n)
          if (messages[n] && std::holds_alternative<TileRequest>(*messages[n])) last_tile = n;
        for (std::size_t n = 0; n < messages.size(); ++n) {
          std::optional<Message>& message = messages[n];
          if (!message) continue;
          if (auto* job = std::get_if<JobText>(&*message)) {
            spdlog::debug("job {:016x}, {} bytes", job->hash, job->source.size());
            renderer.submit(connection.session(), std::move(*job));
          } else if (auto* tile = std::get_if<TileRequest>(&*message)) {
            renderer.submit(connection.session(), *tile, Clock::now(), n == last_tile);
          } else if (auto* bye = std::get_if<Goodbye>(&*message)) {
            if (bye->refused) {
              spdlog::error("the master refused this worker: {}", bye->reason);
              return 1;
            }
            spdlog::info("the master said goodbye: {}", bye->reason);
            return 0;
          } else if (!std::holds_alternative<Heartbeat>(*message)) {
            spdlog::warn("dropped a '{}' message: only a master sends those to a worker",
                         message_name(*message));
          }
        }
      }
    }

    if (items[1].revents & ZMQ_POLLIN) {
      // What finished since the last wake-up goes back as one frame (docs/farm.md "Leases"), or
      // several where one would pass its bounds (pack_frames).
      std::vector<std::string> batch;
      for (RenderOutcome& outcome : renderer.take_finished()) {
        if (outcome.session != connection.session()) continue;  // the master has re-dispatched it
        if (!outcome.error.empty()) {
          spdlog::error("{}", outcome.error);
          connection.say_goodbye(outcome.error);
          return 1;
        }
        batch.push_back(std::move(outcome.message));
      }
      for (const std::string& frame : pack_frames(std::move(batch))) connection.send_frame(frame);
    }

    const auto now = Clock::now();
    if (now - connection.sent() >= kHeartbeat) connection.send(Heartbeat{});
    if (now - connection.heard() > kSilenceLimit && !connection.answered()) {
      // No master yet: ZeroMQ delivers the queued READY when one binds, so the socket stays; a
      // fresh READY covers a master that was restarting when the first one arrived.
      connection.say_ready();
    } else if (now - connection.heard() > kSilenceLimit) {
      spdlog::warn("the master has been silent for {} s; reconnecting in {} s",
                   std::chrono::duration_cast<std::chrono::seconds>(kSilenceLimit).count(),
                   std::chrono::duration_cast<std::chrono::seconds>(backoff).count());
      connection.close();
      sleep_unless_stopped(backoff, stop);
      backoff = std::min(2 * backoff, std::chrono::duration_cast<decltype(backoff)>(kLastBackoff));
      connection.open();
      renderer.forget_before(connection.session());
    }
  }
}

}  // namespace solidfarm
