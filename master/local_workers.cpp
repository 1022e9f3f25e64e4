#include "master/local_workers.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iterator>
#include <stdexcept>
#include <string_view>
#include <thread>
#include <utility>

#include <spdlog/spdlog.h>

namespace solidfarm {
namespace {

std::string describe(int status) {
  if (WIFEXITED(status)) return "exit status " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return std::string("signal ") + strsignal(WTERMSIG(status));
  return "status " + std::to_string(status);
}

}  // namespace

std::string local_key_name(std::size_t i) {
  return "local-" + std::to_string(i + 1);
}

std::string worker_executable() {
  std::error_code error;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", error);
  if (error)
    throw std::runtime_error("cannot find the master's own executable: " + error.message());
  return (self.parent_path() / "solidfarm-worker").string();
}

LocalWorkers::LocalWorkers(int count, int threads, const std::string& endpoint,
                           const std::optional<LocalKeys>& keys, ProcessGate gate)
    : gate_(std::move(gate)) {
  const std::string program = worker_executable();
  if (access(program.c_str(), X_OK) != 0)
    throw std::runtime_error("no worker executable at " + program);
  const std::string threads_text = std::to_string(threads);
  if (keys && keys->workers.size() != static_cast<std::size_t>(count))
    throw std::logic_error("LocalWorkers: one key pair per worker");
  // The environment is built before fork: between fork and exec only async-signal-safe calls.
  std::vector<std::string> inherited;
  for (char** e = environ; *e; ++e) {
    const std::string_view entry(*e);
    if (std::none_of(std::begin(kKeyEnvironment), std::end(kKeyEnvironment),
                     [&](const char* name) { return entry.starts_with(std::string(name) + "="); }))
      inherited.emplace_back(entry);
  }
  // A constructor that throws has no destructor to end the workers it started: any failure
  // after the first fork (memory, the gate) ends them here.
  running_.reserve(static_cast<std::size_t>(count));
  try {
    for (int i = 0; i < count; ++i) {
      std::vector<std::string> environment = inherited;
      if (keys) {
        const KeyPair& own = keys->workers[static_cast<std::size_t>(i)];
        environment.push_back(std::string(kKeyEnvironment[0]) + "=" + keys->server_key);
        environment.push_back(std::string(kKeyEnvironment[1]) + "=" + own.public_key);
        environment.push_back(std::string(kKeyEnvironment[2]) + "=" + own.secret_key);
      }
      std::vector<char*> envp;
      for (std::string& e : environment) envp.push_back(e.data());
      envp.push_back(nullptr);
      std::vector<std::string> args = {program, "--connect", endpoint, "--threads", threads_text};
      if (keys) args.push_back("--keys-from-environment");
      // Over a unix socket the worker can check, by the kernel's word, that the process it reached
      // is this one, its parent, and no other that took the socket's place.
      if (endpoint.starts_with("ipc://")) args.push_back("--master-is-parent");
      std::vector<char*> argv;
      for (std::string& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      const pid_t parent = getpid();
      const pid_t pid = fork();
      if (pid < 0)
        throw std::runtime_error("cannot start " + program + ": " + std::strerror(errno));
      if (pid == 0) {
        // Only async-signal-safe calls between fork and exec. A local worker must not outlive a
        // master that is killed outright: it would look for it forever.
        prctl(PR_SET_PDEATHSIG, SIGTERM);
        if (getppid() != parent) _exit(127);
        execve(program.c_str(), argv.data(), envp.data());
        _exit(127);
      }
      running_.push_back(pid);
      // Before the next fork, and before the master binds (the embedded default).
      if (gate_.admit) gate_.admit(pid, local_key_name(static_cast<std::size_t>(i)));
    }
  } catch (...) {
    reap(0.0);
    throw;
  }
  spdlog::info("started {} local workers of {} threads each", count, threads);
}

namespace {

// Whether `dir` may hold the embedded default's socket directory: a directory (not a link to one)
// of this user's or root's that no one else can rename entries in (group or others may write it
// only with the sticky bit, as /tmp). Else another user could put a directory of their own, and a
// master socket of their own, where the workers look. Empty when it may; else why not.
std::string unsafe_parent(const std::string& dir) {
  // The directory and each directory above it: another user who could rename any of them could
  // move the run's directory away.
  for (std::filesystem::path at = std::filesystem::path(dir).lexically_normal();;
       at = at.parent_path()) {
    struct stat info {};
    if (lstat(at.c_str(), &info) != 0) return at.string() + ": " + std::strerror(errno);
    if (!S_ISDIR(info.st_mode)) return at.string() + " is not a directory";
    if (info.st_uid != geteuid() && info.st_uid != 0)
      return at.string() + " belongs to another user";
    if ((info.st_mode & (S_IWGRP | S_IWOTH)) != 0 && (info.st_mode & S_ISVTX) == 0)
      return at.string() + " may be written by others and is not sticky";
    if (at == at.parent_path() || at.parent_path().empty()) return {};
  }
}

}  // namespace

PrivateSocket::PrivateSocket() {
  constexpr std::size_t kMaxSocketPath = sizeof(sockaddr_un::sun_path) - 1;
  const std::string leaf = "/master";
  std::vector<std::string> parents;
  for (const char* name : {"XDG_RUNTIME_DIR", "TMPDIR"})
    if (const char* value = std::getenv(name); value && *value) parents.emplace_back(value);
  parents.emplace_back("/tmp");
  std::string why;
  for (std::string parent : parents) {
    while (parent.size() > 1 && parent.back() == '/') parent.pop_back();
    std::string dir = parent + "/solidfarm-XXXXXX";
    if (dir.size() + leaf.size() > kMaxSocketPath) {
      why = parent + " is too long a path for a unix socket";
      continue;
    }
    if (std::string unsafe = unsafe_parent(parent); !unsafe.empty()) {
      why = std::move(unsafe);
      continue;
    }
    // mkdtemp makes the directory with mode 0700, under a name no one else has; checked again
    // through a descriptor that follows no link.
    if (mkdtemp(dir.data()) == nullptr) {
      why = "cannot make a directory in " + parent + ": " + std::strerror(errno);
      continue;
    }
    struct stat info {};
    const int fd = open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
    const bool own = fd >= 0 && fstat(fd, &info) == 0 && info.st_uid == geteuid() &&
                     (info.st_mode & 0777) == 0700;
    if (fd >= 0) close(fd);
    if (!own) {
      rmdir(dir.c_str());
      why = dir + " is not the private directory this master made";
      continue;
    }
    dir_ = dir;
    socket_ = dir + leaf;
    return;
  }
  throw std::runtime_error("no private directory for the local workers' socket: " + why);
}

PrivateSocket::~PrivateSocket() {
  unlink(socket_.c_str());
  rmdir(dir_.c_str());
}

LocalWorkers::~LocalWorkers() {
  reap(2.0);
}

bool LocalWorkers::collect(pid_t pid, bool nohang, int& status) {
  // An exited child keeps its pid until it is reaped: it is looked at without reaping (WNOWAIT),
  // revoked, and only then reaped, so that no other process can be admitted under its pid.
  siginfo_t info{};
  if (waitid(P_PID, static_cast<id_t>(pid), &info, WEXITED | WNOWAIT | (nohang ? WNOHANG : 0)) !=
          0 ||
      info.si_pid != pid)
    return false;
  if (gate_.revoke) gate_.revoke(pid);
  return waitpid(pid, &status, 0) == pid;
}

std::size_t LocalWorkers::running() {
  std::erase_if(running_, [&](pid_t pid) {
    int status = 0;
    if (!collect(pid, true, status)) return false;
    last_exit_ = describe(status);
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
      spdlog::warn("local worker {} ended with {}", pid, last_exit_);
    return true;
  });
  return running_.size();
}

void LocalWorkers::reap(double seconds) {
  using Clock = std::chrono::steady_clock;
  const auto wait_for_exit = [&](double span) {
    const auto until = Clock::now() + std::chrono::duration<double>(span);
    while (!all_exited() && Clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
  };
  wait_for_exit(seconds);
  for (pid_t pid : running_) kill(pid, SIGTERM);
  wait_for_exit(1.0);
  for (pid_t pid : running_) kill(pid, SIGKILL);
  for (pid_t pid : running_) {
    int status = 0;
    collect(pid, false, status);
  }
  running_.clear();
}

}  // namespace solidfarm
