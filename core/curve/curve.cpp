#include "core/curve/curve.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include <algorithm>
#include <charconv>
#include <fstream>
#include <iterator>
#include <sstream>
#include <stdexcept>

#include <spdlog/spdlog.h>
#include <zmq_addon.hpp>

namespace solidfarm {
namespace {

namespace fs = std::filesystem;

constexpr std::size_t kZ85KeyChars = 40;
constexpr std::size_t kBinaryKeyBytes = 32;
constexpr const char* kZapEndpoint = "inproc://zeromq.zap.01";
constexpr const char* kZapDomain = "solidfarm";

std::string decode_z85(const std::string& text, const fs::path& where) {
  std::string binary(kBinaryKeyBytes, '\0');
  if (text.size() != kZ85KeyChars ||
      !zmq_z85_decode(reinterpret_cast<std::uint8_t*>(binary.data()), text.c_str()))
    throw std::runtime_error(where.string() + " is not a CURVE key (40 characters of Z85)");
  return binary;
}

// The host part of tcp://HOST:PORT (brackets kept off an IPv6 address).
std::string tcp_host(const std::string& address) {
  std::string host = address.substr(0, address.rfind(':'));
  // tcp://SOURCE;HOST:PORT connects from SOURCE; a bind has no ';', but be exact either way.
  if (const auto semicolon = host.find(';'); semicolon != std::string::npos)
    host = host.substr(semicolon + 1);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']')
    host = host.substr(1, host.size() - 2);
  return host;
}

}  // namespace

void write_key_file(const fs::path& path, const std::string& key, mode_t mode) {
  // O_EXCL and O_NOFOLLOW: a file or symlink planted at the temporary name is refused, never
  // written through; the mode is the file's from its first byte (fchmod: whatever the umask).
  const fs::path partial = path.string() + ".partial";
  const int fd =
      ::open(partial.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, mode);
  if (fd < 0) {
    const int error = errno;
    throw std::runtime_error("cannot create " + partial.string() + ": " + std::strerror(error) +
                             (error == EEXIST ? " (an interrupted keygen, or a file planted there: "
                                                "remove it and run keygen again)"
                                              : ""));
  }
  const std::string text = key + '\n';
  bool ok = ::fchmod(fd, mode) == 0;
  for (std::size_t written = 0; ok && written < text.size();) {
    const ssize_t n = ::write(fd, text.data() + written, text.size() - written);
    if (n < 0 && errno == EINTR) continue;
    ok = n > 0;
    if (ok) written += static_cast<std::size_t>(n);
  }
  ok = ::fsync(fd) == 0 && ok;
  const int error = errno;
  ok = ::close(fd) == 0 && ok;
  if (!ok) {
    ::unlink(partial.c_str());
    throw std::runtime_error("cannot write " + partial.string() + ": " + std::strerror(error));
  }
  // rename replaces a symlink at `path` itself, never the file it points at.
  if (::rename(partial.c_str(), path.c_str()) != 0) {
    const int rename_error = errno;
    ::unlink(partial.c_str());
    throw std::runtime_error("cannot rename " + partial.string() + ": " +
                             std::strerror(rename_error));
  }
}

bool curve_available() {
  return zmq_has("curve") != 0;
}

bool is_loopback(const std::string& endpoint) {
  if (endpoint.starts_with("ipc://") || endpoint.starts_with("inproc://")) return true;
  if (!endpoint.starts_with("tcp://")) return false;
  const std::string host = tcp_host(endpoint.substr(6));
  if (host == "localhost" || host == "::1" || host == "lo") return true;
  // 127.0.0.0/8, as four decimal parts.
  unsigned a = 0, b = 0, c = 0, d = 0;
  char tail = 0;
  if (std::sscanf(host.c_str(), "%u.%u.%u.%u%c", &a, &b, &c, &d, &tail) == 4)
    return a == 127 && b < 256 && c < 256 && d < 256;
  return false;
}

KeyPair write_key_pair(const fs::path& dir, const std::string& name) {
  if (!curve_available()) throw std::runtime_error("this libzmq was built without CURVE");
  if (name.empty() || name.find('/') != std::string::npos || name.starts_with("."))
    throw std::runtime_error("'" + name + "' is not a key name");
  fs::create_directories(dir);
  const fs::path secret = dir / (name + ".secret");
  if (fs::exists(secret))
    throw std::runtime_error(secret.string() + " exists: remove it to make a new key pair");
  const KeyPair pair = make_key_pair();
  write_key_file(secret, pair.secret_key, 0600);
  write_key_file(dir / (name + ".public"), pair.public_key, 0644);
  return pair;
}

std::string read_key(const fs::path& file) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error("cannot read the key file " + file.string());
  std::string text;
  std::getline(in, text);
  if (!text.empty() && text.back() == '\r') text.pop_back();
  decode_z85(text, file);
  return text;
}

KeyPair read_key_pair(const fs::path& dir, const std::string& name) {
  return KeyPair{read_key(dir / (name + ".public")), read_key(dir / (name + ".secret"))};
}

void make_curve_client(zmq::socket_t& socket, const KeyPair& own, const std::string& server_key) {
  socket.set(zmq::sockopt::curve_serverkey, server_key);
  socket.set(zmq::sockopt::curve_publickey, own.public_key);
  socket.set(zmq::sockopt::curve_secretkey, own.secret_key);
}

void make_curve_server(zmq::socket_t& socket, const KeyPair& own) {
  socket.set(zmq::sockopt::curve_server, 1);
  socket.set(zmq::sockopt::curve_secretkey, own.secret_key);
  // With a domain set, libzmq asks ZAP about every connection, whatever the mechanism.
  socket.set(zmq::sockopt::zap_domain, kZapDomain);
}

bool make_process_server(zmq::socket_t& socket) {
  socket.set(zmq::sockopt::zap_domain, kZapDomain);
  // Without a handler on the ZAP endpoint, libzmq would let a NULL peer in unasked; with the
  // domain enforced it refuses it. (ZMQ_ZAP_ENFORCE_DOMAIN is a draft option in libzmq 4.3's
  // header, honoured by its builds.)
  constexpr int kZapEnforceDomain = 93;
  const int enforce = 1;
  return zmq_setsockopt(socket.handle(), kZapEnforceDomain, &enforce, sizeof enforce) == 0;
}

KeyPair make_key_pair() {
  if (!curve_available()) throw std::runtime_error("this libzmq was built without CURVE");
  char public_text[kZ85KeyChars + 1] = {};
  char secret_text[kZ85KeyChars + 1] = {};
  if (zmq_curve_keypair(public_text, secret_text) != 0) throw zmq::error_t();
  return KeyPair{public_text, secret_text};
}

ZapHandler::ZapHandler(zmq::context_t& context) : socket_(context, zmq::socket_type::rep) {
  socket_.set(zmq::sockopt::linger, 0);
  socket_.bind(kZapEndpoint);
}

ZapHandler::ZapHandler(zmq::context_t& context, const fs::path& allowed) : ZapHandler(context) {
  if (fs::is_directory(allowed))
    for (const fs::directory_entry& e : fs::directory_iterator(allowed))
      if (e.path().extension() == ".public") allow(read_key(e.path()), e.path().stem().string());
  if (allowed_.empty())
    throw std::runtime_error("no worker may join: " + allowed.string() +
                             " holds no *.public key files");
}

std::size_t ZapHandler::allow_folder(const fs::path& folder, const std::string& prefix) {
  std::size_t n = 0;
  if (fs::is_directory(folder))
    for (const fs::directory_entry& e : fs::directory_iterator(folder))
      if (e.path().extension() == ".public") {
        allow(read_key(e.path()), prefix + e.path().stem().string());
        ++n;
      }
  return n;
}

void ZapHandler::allow(const std::string& z85, const std::string& name) {
  allowed_.push_back(decode_z85(z85, "an allowed key"));
  names_.push_back(name);
}

std::optional<PeerProcess> ipc_peer_process(std::string_view address) {
  std::vector<std::string_view> fields;
  for (std::size_t start = 0;;) {
    const std::size_t colon = address.find(':', start);
    fields.push_back(
        address.substr(start, colon == std::string_view::npos ? colon : colon - start));
    if (colon == std::string_view::npos) break;
    start = colon + 1;
  }
  if (fields.size() != 4) return std::nullopt;
  std::uint64_t numbers[3] = {};
  for (int i = 0; i < 3; ++i) {
    // Decimal digits only, all of the field, at most 10 of them (from_chars takes no sign or
    // space for an unsigned type).
    const std::string_view text = fields[static_cast<std::size_t>(i) + 1];
    if (text.empty() || text.size() > 10) return std::nullopt;
    const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), numbers[i]);
    if (error != std::errc() || end != text.data() + text.size()) return std::nullopt;
  }
  // uid_t is 32 bits; a pid is positive and at most 2^22 on Linux.
  if (numbers[0] > 0xffffffffull || numbers[2] == 0 || numbers[2] > 0x7fffffffull)
    return std::nullopt;
  return PeerProcess{static_cast<uid_t>(numbers[0]), static_cast<pid_t>(numbers[2])};
}

void ZapHandler::allow_process(pid_t pid, uid_t uid, const std::string& name) {
  revoke_process(pid);
  processes_.push_back({PeerProcess{uid, pid}, name});
}

void ZapHandler::revoke_process(pid_t pid) {
  std::erase_if(processes_, [&](const AllowedProcess& p) { return p.process.pid == pid; });
}

void ZapHandler::answer() {
  for (;;) {
    std::vector<zmq::message_t> request;
    if (!zmq::recv_multipart(socket_, std::back_inserter(request), zmq::recv_flags::dontwait))
      return;
    // RFC 27: version, request id, domain, address, identity, mechanism, credentials...
    const bool well_formed = request.size() >= 6 && request[0].to_string_view() == "1.0";
    const bool curve = well_formed && request[5].to_string_view() == "CURVE" &&
                       request.size() == 7 && request[6].size() == kBinaryKeyBytes;
    const bool null = well_formed && request[5].to_string_view() == "NULL" && request.size() == 6;
    const std::string key = curve ? request[6].to_string() : std::string();
    const std::string address = well_formed ? request[3].to_string() : "?";
    std::string user;
    if (curve) {
      const auto found = std::find(allowed_.begin(), allowed_.end(), key);
      if (found != allowed_.end())
        user = names_[static_cast<std::size_t>(found - allowed_.begin())];
    } else if (null) {
      // The address's credentials are the kernel's for the connecting process (SO_PEERCRED,
      // taken by libzmq at accept), not anything the peer sent.
      if (const std::optional<PeerProcess> peer = ipc_peer_process(address)) {
        const auto found = std::find_if(processes_.begin(), processes_.end(), [&](const auto& p) {
          return p.process.pid == peer->pid && p.process.uid == peer->uid;
        });
        if (found != processes_.end()) user = found->name;
      }
    }
    const bool admit = !user.empty();
    // A refused peer is logged once: by its key, or without one by its address.
    const std::string refused_as = curve ? key : address;
    if (admit) {
      ++admitted_;
      spdlog::debug("ZAP: admitted a worker from {}", address);
    } else {
      ++refused_;
      // A refused peer retries every reconnect interval: one warning per key, not per try, for
      // the first kMaxLoggedRefusals keys (anyone with the master's public key can make new ones;
      // past that bound, refusals are counted and not logged).
      if (refused_keys_.size() < kMaxLoggedRefusals &&
          std::find(refused_keys_.begin(), refused_keys_.end(), refused_as) ==
              refused_keys_.end()) {
        refused_keys_.push_back(refused_as);
        if (refused_keys_.size() == kMaxLoggedRefusals)
          spdlog::warn("ZAP: {} keys refused: further refusals are counted, not logged",
                       kMaxLoggedRefusals);
        char z85[kZ85KeyChars + 1] = {};
        if (curve)
          zmq_z85_encode(z85, reinterpret_cast<const std::uint8_t*>(key.data()), key.size());
        spdlog::warn(
            "ZAP: refused a peer from {}: {}", address,
            curve  ? "its key " + std::string(z85) + " is not in the allow-list"
            : null ? (processes_.empty() ? std::string("it does not use CURVE")
                                         : std::string("it is not a process this master started"))
                   : std::string("its request is not one this master answers"));
      }
    }
    const std::string status = admit ? "200" : "400";
    const std::string text = admit ? "OK" : "not in the allow-list";
    std::array<zmq::const_buffer, 6> reply = {
        zmq::str_buffer("1.0"),
        zmq::buffer(well_formed ? request[1].data() : nullptr, well_formed ? request[1].size() : 0),
        zmq::buffer(status),
        zmq::buffer(text),
        zmq::buffer(user),  // the User-Id every message of the connection carries
        zmq::str_buffer("")};
    zmq::send_multipart(socket_, reply);
  }
}

}  // namespace solidfarm
