#include "worker/worker.h"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <filesystem>
#include <stdexcept>
#include <thread>

#include <spdlog/spdlog.h>
#include <zmq.hpp>

#include "core/protocol/protocol.h"
#include "core/curve/curve.h"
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
      master_key_ = read_key(std::filesystem::path(options.curve) / "master.public");
    }
  }

  void open() {
    socket_ = zmq::socket_t(context_, zmq::socket_type::dealer);
    socket_.set(zmq::sockopt::linger, 0);
    // Nothing a master legitimately sends is larger than the job.
    socket_.set(zmq::sockopt::maxmsgsize, static_cast<std::int64_t>(kMaxMasterFrameBytes));
    if (!master_key_.empty()) make_curve_client(socket_, keys_, master_key_);
    socket_.connect(options_.connect);
    ++session_;
    answered_ = false;
    say_ready();
    spdlog::info("connecting to {} as {} with {} threads (session {})", options_.connect, label_,
                 options_.threads, session_);
  }

  void close() { socket_.close(); }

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
  void send(const Message& message) {
    const std::string frame = encode(message);
    send_frame(frame);
  }
  void send_frame(const std::string& frame) {
    if (!socket_.send(zmq::buffer(frame), zmq::send_flags::dontwait))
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
  zmq::socket_t socket_;
  std::uint64_t session_ = 0;
  Clock::time_point heard_, sent_;
  bool answered_ = false;
};

// Sleeps for `span` unless `stop` is raised first.
void sleep_unless_stopped(Clock::duration span, const std::atomic<bool>& stop) {
  const auto until = Clock::now() + span;
  while (!stop && Clock::now() < until) std::this_thread::sleep_for(kPollSlice);
}

}  // namespace

int run_worker(const WorkerOptions& options, const std::atomic<bool>& stop) {
  zmq::context_t context(1);
  RenderLoop renderer(options.threads);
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
                               {nullptr, renderer.wake_fd(), ZMQ_POLLIN, 0}};
    try {
      zmq::poll(items, 2, std::chrono::milliseconds(kPollSlice));
    } catch (const zmq::error_t& e) {
      if (e.num() != EINTR) throw;
      continue;  // a signal: the loop's top looks at `stop`
    }

    if (items[0].revents & ZMQ_POLLIN) {
      zmq::message_t frame;
      while (connection.socket().recv(frame, zmq::recv_flags::dontwait)) {
        connection.mark_heard();
        backoff = kFirstBackoff;
        std::string error;
        std::optional<Message> message = decode(frame.to_string_view(), error);
        if (!message) {
          spdlog::warn("dropped a message from the master: {}", error);
          continue;
        }
        if (auto* job = std::get_if<JobText>(&*message)) {
          spdlog::debug("job {:016x}, {} bytes", job->hash, job->source.size());
          renderer.submit(connection.session(), std::move(*job));
        } else if (auto* tile = std::get_if<TileRequest>(&*message)) {
          renderer.submit(connection.session(), *tile, Clock::now());
        } else if (auto* bye = std::get_if<Goodbye>(&*message)) {
          spdlog::info("the master said goodbye: {}", bye->reason);
          return 0;
        } else if (!std::holds_alternative<Heartbeat>(*message)) {
          spdlog::warn("dropped a '{}' message: only a master sends those to a worker",
                       message_name(*message));
        }
      }
    }

    if (items[1].revents & ZMQ_POLLIN) {
      for (RenderOutcome& outcome : renderer.take_finished()) {
        if (outcome.session != connection.session()) continue;  // the master has re-dispatched it
        if (!outcome.error.empty()) {
          spdlog::error("{}", outcome.error);
          connection.say_goodbye(outcome.error);
          return 1;
        }
        connection.send_frame(outcome.frame);
      }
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
