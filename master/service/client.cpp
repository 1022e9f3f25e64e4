#include "master/service/client.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <iterator>
#include <map>
#include <stdexcept>
#include <thread>

#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "core/curve/curve.h"
#include "core/job/job.h"
#include "core/render/image.h"

namespace solidfarm {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

struct Client::Connection {
  zmq::context_t context{1};
  zmq::socket_t socket{context, zmq::socket_type::dealer};
  zmq::socket_t monitor{context, zmq::socket_type::pair};
  bool curve = false;
};

Client::Client(const ClientOptions& options)
    : connection_(std::make_unique<Connection>()), options_(options) {
  zmq::socket_t& s = connection_->socket;
  s.set(zmq::sockopt::linger, 0);
  s.set(zmq::sockopt::maxmsgsize, static_cast<std::int64_t>(kMaxMessageBytes));
  if (!options.curve.empty()) {
    if (!curve_available()) throw std::runtime_error("--curve: this libzmq has no CURVE");
    const KeyPair own = read_key_pair(options.curve, options.key);
    make_curve_client(s, own, read_key((fs::path(options.curve) / "master.public").string()));
    connection_->curve = true;
  }
  // The socket's events tell a refused key or a failed handshake from a service that is not up.
  if (zmq_socket_monitor(s.handle(), "inproc://client-monitor",
                         ZMQ_EVENT_HANDSHAKE_SUCCEEDED | ZMQ_EVENT_HANDSHAKE_FAILED_AUTH |
                             ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL |
                             ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL) != 0)
    throw zmq::error_t();
  connection_->monitor.set(zmq::sockopt::linger, 0);
  connection_->monitor.connect("inproc://client-monitor");
  try {
    s.connect(options.endpoint);
  } catch (const zmq::error_t& e) {
    throw std::runtime_error("cannot connect to '" + options.endpoint + "': " + e.what() +
                             " (give --to tcp://HOST:PORT, as the service's --bind)");
  }
}

Client::~Client() {
  zmq_socket_monitor(connection_->socket.handle(), nullptr, 0);
}

Message Client::receive(double timeout_seconds) {
  const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                        std::chrono::duration<double>(timeout_seconds));
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now());
    if (left.count() <= 0)
      throw std::runtime_error(
          "no answer from " + options_.endpoint + " in " +
          std::to_string(static_cast<int>(timeout_seconds)) +
          " s: is `solidfarm-master serve` running there" +
          (connection_->curve ? ", and is this key in its clients/ folder?" : "?"));
    zmq::pollitem_t items[] = {{connection_->socket.handle(), 0, ZMQ_POLLIN, 0},
                               {connection_->monitor.handle(), 0, ZMQ_POLLIN, 0}};
    zmq::poll(items, 2, left);
    if (items[1].revents & ZMQ_POLLIN) {
      std::vector<zmq::message_t> event;
      if (zmq::recv_multipart(connection_->monitor, std::back_inserter(event),
                              zmq::recv_flags::dontwait) &&
          !event.empty() && event[0].size() >= 6) {
        std::uint16_t type = 0;
        std::memcpy(&type, event[0].data(), 2);
        if (type == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH)
          throw std::runtime_error("the service at " + options_.endpoint +
                                   " refused this client's key: ask its operator to copy "
                                   "KEY.public into the service's clients/ folder");
        if (type == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL ||
            type == ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL)
          throw std::runtime_error(
              "the handshake with " + options_.endpoint + " failed: " +
              (connection_->curve ? "is the master.public given that service's key?"
                                  : "the service requires CURVE keys (--curve KEYS --key NAME)"));
      }
    }
    if (items[0].revents & ZMQ_POLLIN) {
      zmq::message_t frame;
      if (!connection_->socket.recv(frame, zmq::recv_flags::dontwait)) continue;
      std::string error;
      std::optional<Message> m = decode(frame.to_string_view(), error);
      if (!m) throw std::runtime_error("the service's answer is not readable: " + error);
      return std::move(*m);
    }
  }
}

namespace {

// Asks by `once` again, after `pause`, while the answer says the service is busy (kServiceBusy:
// a service under a flood answers a few requests a turn, master/farm.h kMaxRequestsPerTurn, and
// sends at most a few clients their files at once), for at most `seconds`.
template <class Once>
Reply again_while_busy(double seconds, std::chrono::milliseconds pause, Once once) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  for (;;) {
    Reply reply = once();
    if (reply.ok || reply.text != kServiceBusy || std::chrono::steady_clock::now() + pause >= until)
      return reply;
    std::this_thread::sleep_for(pause);
  }
}

}  // namespace

Reply Client::ask(const Message& message) {
  return again_while_busy(options_.timeout_seconds, std::chrono::milliseconds(50), [&] {
    connection_->socket.send(zmq::buffer(encode(message)), zmq::send_flags::none);
    return handle_answer(receive(options_.timeout_seconds));
  });
}

Reply Client::handle_answer(Message answer) {
  if (auto* reply = std::get_if<Reply>(&answer)) return std::move(*reply);
  if (auto* bye = std::get_if<Goodbye>(&answer))
    throw std::runtime_error("the service refused this connection: " + bye->reason);
  throw std::runtime_error(std::string("the service answered with a '") +
                           std::string(message_name(answer)) + "', not a reply");
}

namespace {

// A name the service may give a file: a plain file name, or maps/ and one.
std::string file_problem(const std::string& name) {
  const std::string leaf = name.starts_with("maps/") ? name.substr(5) : name;
  return file_name_problem(leaf);
}

}  // namespace

Reply Client::fetch(std::uint64_t id, const std::string& dir) {
  // Busy while it sends as many clients their files as it will: asked again for as long as other
  // clients' files may take (kBusyFetchSeconds), or the client's timeout if longer.
  constexpr double kBusyFetchSeconds = 600.0;
  return again_while_busy(std::max(options_.timeout_seconds, kBusyFetchSeconds),
                          std::chrono::milliseconds(200), [&] { return fetch_once(id, dir); });
}

Reply Client::fetch_once(std::uint64_t id, const std::string& dir) {
  connection_->socket.send(zmq::buffer(encode(Request{"files", id})), zmq::send_flags::none);
  std::map<std::string, std::string> files;  // name -> bytes so far
  std::string current;
  std::size_t total = 0;
  for (;;) {
    Message m = receive(options_.timeout_seconds);
    if (auto* reply = std::get_if<Reply>(&m)) {
      if (!reply->ok) return *reply;
      if (!current.empty()) throw std::runtime_error("the service ended in the middle of " + current);
      fs::create_directories(dir);
      for (const auto& [name, bytes] : files) {
        if (name.starts_with("maps/")) fs::create_directories(fs::path(dir) / "maps");
        write_file_atomically((fs::path(dir) / name).string(), bytes);
      }
      return *reply;
    }
    auto* part = std::get_if<FilePart>(&m);
    if (!part) throw std::runtime_error("the service sent a '" + std::string(message_name(m)) + "'");
    if (const std::string problem = file_problem(part->name); !problem.empty())
      throw std::runtime_error("the service sent a file whose name " + problem +
                               ": nothing was written");
    if (current.empty()) {
      if (files.count(part->name))
        throw std::runtime_error("the service sent " + part->name + " twice");
      current = part->name;
    } else if (part->name != current) {
      throw std::runtime_error("the service interleaved " + part->name + " with " + current);
    }
    total += part->data.size();
    if (total > kMaxFetchBytes)
      throw std::runtime_error("the service sent more than the job's files can be");
    files[current] += part->data;
    if (part->last) current.clear();
  }
}

}  // namespace solidfarm
