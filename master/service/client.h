// The service's clients (`submit`, `status`, `cancel`, `wait`): one DEALER connection to a
// `serve`, authenticated with a client's CURVE key when the service has keys (docs/farm.md "The
// service", docs/security.md). What the service answers is checked as any peer's message is:
// file names before they are written, sizes before they are kept.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "core/protocol/protocol.h"

namespace solidfarm {

/// Where a client connects when no --to is given, and where `serve` binds when no --bind is.
inline constexpr const char* kDefaultServiceEndpoint = "tcp://127.0.0.1:5555";
/// The most bytes `wait --out` takes from a service for one job's files.
inline constexpr std::size_t kMaxFetchBytes = std::size_t{4} << 30;

struct ClientOptions {
  std::string endpoint = kDefaultServiceEndpoint;
  /// CURVE: DIR/master.public and DIR/KEY.{public,secret} (see `keygen --client`). Empty: none.
  std::string curve;
  std::string key = "client";
  double timeout_seconds = 10.0;
};

class Client {
 public:
  explicit Client(const ClientOptions& options);
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  /// Sends one Submit or Request and returns the service's Reply. Throws std::runtime_error when
  /// none comes within the timeout, the handshake fails, or the answer is not a Reply.
  Reply ask(const Message& message);
  /// Asks for job `id`'s files and writes them into `dir` (each whole, under a temporary name and
  /// renamed); returns the closing Reply. A name that is not a plain file name (or maps/NAME) is
  /// refused, and nothing of it is written.
  Reply fetch(std::uint64_t id, const std::string& dir);

 private:
  /// A Reply as it is; a Goodbye or any other message as the error it means.
  Reply handle_answer(Message answer);
  /// One `files` request and its answer (fetch asks again while the service is busy).
  Reply fetch_once(std::uint64_t id, const std::string& dir);
  struct Connection;
  Message receive(double timeout_seconds);
  std::unique_ptr<Connection> connection_;
  ClientOptions options_;
};

}  // namespace solidfarm
