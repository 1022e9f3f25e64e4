// Who may join the farm (docs/security.md): CURVE key pairs as Z85 text files, the master's
// allow-list of worker public keys, the ZAP handler that admits only those keys (or, on the
// embedded default's ipc socket, only the processes the master started), and the rule that a
// master reachable from other hosts needs keys.
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <zmq.hpp>

namespace solidfarm {

/// A CURVE key pair, each key 40 characters of Z85 (32 bytes).
struct KeyPair {
  std::string public_key;
  std::string secret_key;
};

/// The environment variables that hand a master's local workers their keys (the master's public
/// key, the worker's public and secret key): an environment is readable only by its own user and
/// root, unlike argv.
inline constexpr const char* kKeyEnvironment[3] = {
    "SOLIDFARM_CURVE_SERVER_KEY", "SOLIDFARM_CURVE_PUBLIC_KEY", "SOLIDFARM_CURVE_SECRET_KEY"};

/// Whether libzmq was built with CURVE (libsodium): zmq_has("curve").
bool curve_available();

/// Whether an endpoint can be reached from this host only: tcp on 127.0.0.0/8, ::1, localhost or
/// the loopback interface, or ipc and inproc. tcp://*, 0.0.0.0 and any other address are not.
bool is_loopback(const std::string& endpoint);

/// Writes `key` and a newline to `path` with `mode` from the first byte: created under
/// path.partial with O_CREAT | O_EXCL | O_NOFOLLOW (a planted file or symlink there is refused),
/// every write checked, then renamed over `path`.
void write_key_file(const std::filesystem::path& path, const std::string& key, mode_t mode);
/// Writes DIR/NAME.public (0644) and DIR/NAME.secret (0600), refusing to overwrite a secret.
KeyPair write_key_pair(const std::filesystem::path& dir, const std::string& name);
/// Reads one Z85 key file (40 characters, a trailing newline allowed), checking that it decodes.
std::string read_key(const std::filesystem::path& file);
/// DIR/NAME.public and DIR/NAME.secret.
KeyPair read_key_pair(const std::filesystem::path& dir, const std::string& name);

/// Sets a client socket up for CURVE against a server whose public key is `server_key`.
void make_curve_client(zmq::socket_t& socket, const KeyPair& own, const std::string& server_key);
/// Sets a server socket up for CURVE with `own` keys; ZAP decides whom it admits.
void make_curve_server(zmq::socket_t& socket, const KeyPair& own);
/// Sets a NULL-mechanism server socket up so that ZAP decides whom it admits (a ZapHandler's
/// allow_process: the embedded default), refusing everyone if no handler answers. False when this
/// libzmq cannot enforce that (then only a handler bound first keeps others out).
bool make_process_server(zmq::socket_t& socket);

/// A fresh key pair, made in memory (zmq_curve_keypair): the per-run keys of the workers a master
/// under --curve starts itself.
KeyPair make_key_pair();

/// The credentials the kernel gives for the peer of a unix-domain (ipc) connection, as taken at
/// its connect (SO_PEERCRED), not anything the peer says.
struct PeerProcess {
  uid_t uid = 0;
  pid_t pid = 0;
};

/// The credentials in the address libzmq gives ZAP and the Peer-Address property for an ipc
/// connection: "HOST:UID:GID:PID" (libzmq appends SO_PEERCRED's fields to a unix socket's peer
/// address). Exactly four colon-separated fields, the last three decimal: a tcp peer's address (an
/// IPv4 one has no colon, an IPv6 one either fewer than four fields or an empty one) never parses.
std::optional<PeerProcess> ipc_peer_process(std::string_view address);

/// The ZAP handler (RFC 27) on inproc://zeromq.zap.01 of a context: admits a CURVE client only if
/// its public key is in the allow-list, and a NULL-mechanism client only if the kernel's
/// credentials for its ipc connection are those of a process admitted with allow_process();
/// everything else is refused before it can send a message. An admitted connection's User-Id
/// (ZeroMQ's message property) is its key's or its process's name: the only identity the master
/// trusts. Polled by its owner's loop; it must exist before a server socket binds.
class ZapHandler {
 public:
  /// An empty allow-list: keys are admitted with allow().
  explicit ZapHandler(zmq::context_t& context);
  /// Reads the allow-list, every *.public file in `allowed` (none is an error); a key's name is
  /// its file's name without .public.
  ZapHandler(zmq::context_t& context, const std::filesystem::path& allowed);

  /// Admits one more key (Z85) under `name`.
  void allow(const std::string& z85, const std::string& name);
  /// Admits every *.public key in `folder` (if it exists) as `prefix` + its file's name: the
  /// service's clients are "client/NAME", a name no worker key's file can have. Returns how many.
  std::size_t allow_folder(const std::filesystem::path& folder, const std::string& prefix);
  /// Admits NULL-mechanism connections from process `pid` of user `uid` under `name`. Only for a
  /// socket bound to ipc alone, only before that socket is bound (a connection's credentials are
  /// its connect's, so a pid admitted later could match a connection made by an earlier process of
  /// that pid), and only for a child of the caller, revoked before it is reaped (a reaped pid may
  /// be reused by any process).
  void allow_process(pid_t pid, uid_t uid, const std::string& name);
  /// Admits process `pid` no more (its existing connections stay until they close).
  void revoke_process(pid_t pid);

  zmq::socket_t& socket() { return socket_; }
  /// Answers every request waiting on the socket.
  void answer();
  std::size_t admitted() const { return admitted_; }
  std::size_t refused() const { return refused_; }
  std::size_t allowed_keys() const { return allowed_.size(); }

 private:
  zmq::socket_t socket_;
  std::vector<std::string> allowed_;       ///< 32-byte binary keys
  std::vector<std::string> names_;         ///< each allowed key's name, its User-Id
  struct AllowedProcess {
    PeerProcess process;
    std::string name;  ///< its User-Id
  };
  std::vector<AllowedProcess> processes_;
  /// Logged once each, then quietly refused; at most kMaxLoggedRefusals.
  std::vector<std::string> refused_keys_;
  static constexpr std::size_t kMaxLoggedRefusals = 1024;
  std::size_t admitted_ = 0;
  std::size_t refused_ = 0;
};

}  // namespace solidfarm
