// What the farm's process tests share: child processes with their logs, temporary folders, a
// small job, the bit-for-bit check against an in-process render, report readers, and network
// namespaces standing in for hosts.
#pragma once

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <msgpack.hpp>
#include <nlohmann/json.hpp>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "core/render/image.h"
#include "core/job/job.h"
#include "core/protocol/protocol.h"
#include "core/render/render.h"

namespace solidfarm::farm_harness {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

inline const std::string kMaster = std::string(SOLIDFARM_BIN_DIR) + "/solidfarm-master";
inline const std::string kWorker = std::string(SOLIDFARM_BIN_DIR) + "/solidfarm-worker";

inline std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A child process with its output in a file; killed and reaped if the test leaves it running.
class Process {
 public:
  Process(std::vector<std::string> args, fs::path log) : log_(std::move(log)) {
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_ = fork();
    if (pid_ == 0) {
      FILE* out = std::fopen(log_.c_str(), "w");
      if (out) {
        dup2(fileno(out), STDOUT_FILENO);
        dup2(fileno(out), STDERR_FILENO);
      }
      execvp(argv[0], argv.data());
      _exit(127);
    }
  }
  ~Process() {
    if (pid_ > 0 && !status_) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;

  pid_t pid() const { return pid_; }
  /// The exit status, or -1 if it is still running after `timeout`.
  int wait(std::chrono::milliseconds timeout) {
    const auto until = Clock::now() + timeout;
    while (!status_) {
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
        break;
      }
      if (Clock::now() > until) return -1;
      std::this_thread::sleep_for(5ms);
    }
    return *status_;
  }
  std::string output() const { return read_text(log_); }

 private:
  fs::path log_;
  pid_t pid_ = -1;
  std::optional<int> status_;
};

// A fresh folder per test, removed afterwards.
class TempDir {
 public:
  TempDir() {
    const auto* info = testing::UnitTest::GetInstance()->current_test_info();
    std::string name = std::string("solidfarm-") + info->test_suite_name() + "-" + info->name() +
                       "-" + std::to_string(getpid());
    for (char& c : name)
      if (c == '/') c = '_';
    path_ = fs::temp_directory_path() / name;
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// A small job: one marble sphere, point sampling and 3-point Gauss over K_surf, and a
// supersampled reference; `tile` varies the split.
inline fs::path write_job(const fs::path& dir, int tile, bool reference = true) {
  std::string text = R"([job]
name = "tiny"
width = 48
height = 32
tile = )" + std::to_string(tile) +
                     R"(

[camera]
eye = [0.0, 0.5, 4.0]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
view = [0.8, 0.6]
distance = 1.0

[texture.stone]
kind = "marble"
scale = 3.0
octaves = 6

[[object]]
shape = "sphere"
center = [0.0, 0.0, 0.0]
radius = 1.0
texture = "stone"

[[variant]]
name = "point"
mode = "point"

[[variant]]
name = "gauss"
mode = "gauss"
kernel = "surface"
weight = "box"
depth = 0.01
spread = 1.0
)";
  if (reference) text += "\n[reference]\nmode = \"supersample\"\nsamples = 2\n";
  const fs::path path = dir / "tiny.toml";
  std::ofstream(path) << text;
  return path;
}

// Every frame the farm wrote equals, bit for bit, one in-process render of the whole frame.
inline void expect_single_process_pixels(const fs::path& job_path, const fs::path& out) {
  const Job job = load_job(job_path.string());
  const Renderer renderer(job);
  std::vector<const VariantParams*> frames;
  for (const VariantParams& v : job.variants) frames.push_back(&v);
  if (job.reference) frames.push_back(&*job.reference);
  const Rect whole{0, 0, job.width, job.height};
  for (const VariantParams* v : frames) {
    SCOPED_TRACE(v->name);
    const TileBuffer expected = renderer.render(*v, whole);
    const fs::path exr = out / (v->name + ".exr");
    ASSERT_TRUE(fs::exists(exr)) << exr;
    EXPECT_TRUE(fs::exists(out / (v->name + ".png")));
    const TileBuffer got = read_exr(exr.string());
    ASSERT_EQ(got.rect, whole);
    ASSERT_EQ(got.rgb.size(), expected.rgb.size());
    EXPECT_EQ(std::memcmp(got.rgb.data(), expected.rgb.data(), expected.rgb.size() * sizeof(float)),
              0);
    EXPECT_EQ(got.evals, expected.evals);
    EXPECT_EQ(got.flags, expected.flags);
  }
  EXPECT_TRUE(fs::exists(out / "contact_sheet.png"));
  EXPECT_TRUE(fs::exists(out / "report.json"));
}

inline std::string wait_for_endpoint(const fs::path& file, Process& master) {
  const auto until = Clock::now() + 10s;
  while (!fs::exists(file)) {
    if (Clock::now() > until || master.wait(0ms) >= 0) return "";
    std::this_thread::sleep_for(5ms);
  }
  std::string endpoint = read_text(file);
  while (!endpoint.empty() && std::isspace(static_cast<unsigned char>(endpoint.back())))
    endpoint.pop_back();
  return endpoint;
}

/// The messages of a frame (a lease from the master: its job text and tile requests; a worker's
/// batch of results) that decode; none when the frame does not split into whole messages.
inline std::vector<Message> messages_in(std::string_view frame) {
  std::vector<std::string_view> parts;
  std::string error;
  std::vector<Message> messages;
  if (split_frame(frame, parts, error))
    for (const std::string_view part : parts)
      if (std::optional<Message> m = decode(part, error)) messages.push_back(std::move(*m));
  return messages;
}

// A loopback port nobody listens on, for workers that start before their master.
inline std::string free_loopback_endpoint() {
  zmq::context_t context;
  zmq::socket_t probe(context, zmq::socket_type::router);
  probe.bind("tcp://127.0.0.1:*");
  return probe.get(zmq::sockopt::last_endpoint);
}

inline nlohmann::json read_report(const fs::path& out) {
  return nlohmann::json::parse(read_text(out / "report.json"));
}

// Attempts of every frame in the report that ended in `state`.
inline std::size_t attempts_in_state(const nlohmann::json& report, const std::string& state) {
  std::size_t n = 0;
  for (const auto& frame : report["variants"])
    for (const auto& attempt : frame["attempts"]) n += attempt["state"] == state;
  return n;
}

// Workers the report lists with no tile done.
inline std::size_t idle_workers(const nlohmann::json& report) {
  std::size_t n = 0;
  for (const auto& worker : report["farm"]["workers"]) n += worker["tiles"] == 0;
  return n;
}

inline std::size_t count(const std::string& text, const std::string& word) {
  std::size_t n = 0;
  for (auto at = text.find(word); at != std::string::npos; at = text.find(word, at + 1)) ++n;
  return n;
}

// --- several hosts: network namespaces joined by a bridge ---------------------------------------

struct Shell {
  int status;
  std::string output;
};

inline Shell shell(const std::string& command) {
  Shell s{-1, ""};
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (!pipe) return s;
  char buffer[512];
  while (std::fgets(buffer, sizeof buffer, pipe)) s.output += buffer;
  const int status = pclose(pipe);
  s.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return s;
}

// One master host and two worker hosts, each a namespace with a veth to a bridge that lives in
// a namespace of its own, addresses in 198.18.0.0/15 (RFC 2544's benchmarking range). Unique names
// carry the test's pid; the destructor deletes every namespace, which takes the links with it.
class Hosts {
 public:
  static constexpr const char* kPrefix = "sfarm-";

  Hosts() : tag_(kPrefix + std::to_string(getpid()) + "-") {
    remove_stale();
    for (const char* role : {"bridge", "master", "worker1", "worker2"}) {
      const Shell s = shell("ip netns add " + tag_ + role);
      if (s.status != 0) {
        refusal_ = s.output;
        return;
      }
      made_.push_back(tag_ + role);
    }
    run("ip -n " + ns("bridge") + " link add br0 type bridge");
    run("ip -n " + ns("bridge") + " link set br0 up");
    const char* hosts[] = {"master", "worker1", "worker2"};
    const char* ports[] = {"p0", "p1", "p2"};  // the bridge's side of each host's link
    for (int i = 0; i < 3; ++i) {
      const std::string host = ns(hosts[i]);
      const std::string port = ports[i];
      run("ip -n " + host + " link add eth0 type veth peer name " + port + " netns " +
          ns("bridge"));
      run("ip -n " + ns("bridge") + " link set " + port + " master br0");
      run("ip -n " + ns("bridge") + " link set " + port + " up");
      run("ip -n " + host + " addr add " + address(i) + "/24 dev eth0");
      run("ip -n " + host + " link set eth0 up");
      run("ip -n " + host + " link set lo up");
    }
  }
  ~Hosts() {
    for (const std::string& name : made_) shell("ip netns del " + name);
  }
  Hosts(const Hosts&) = delete;
  Hosts& operator=(const Hosts&) = delete;

  /// Why the kernel refused namespaces; empty when they were made.
  const std::string& refusal() const { return refusal_; }
  /// What went wrong building the network, if anything.
  const std::string& failure() const { return failure_; }
  std::string ns(const std::string& role) const { return tag_ + role; }
  static std::string address(int host) { return "198.18.0." + std::to_string(host + 1); }

 private:
  void run(const std::string& command) {
    const Shell s = shell(command);
    if (s.status != 0 && failure_.empty()) failure_ = command + ": " + s.output;
  }
  // Namespaces left by a run that was killed before its destructor could run.
  static void remove_stale() {
    std::istringstream list(shell("ip netns list").output);
    for (std::string line; std::getline(list, line);) {
      if (!line.starts_with(kPrefix)) continue;
      const std::string name = line.substr(0, line.find(' '));
      const pid_t owner = std::atoi(name.c_str() + std::strlen(kPrefix));
      if (owner > 0 && kill(owner, 0) != 0 && errno == ESRCH) shell("ip netns del " + name);
    }
  }

  std::string tag_;
  std::vector<std::string> made_;
  std::string refusal_, failure_;
};

/// A job long enough (about half a second of rendering, 768 tiles of 8) for a failure to land
/// mid-frame: the tiny job's sphere at 192 x 128, 3-point Gauss and adaptive Simpson.
/// Sets the first `key = ...` line of a job's text to `key = value`.
inline void set_key(std::string& text, const std::string& key, const std::string& value) {
  const std::size_t at = text.find("\n" + key + " = ");
  text.replace(at, text.find('\n', at + 1) - at, "\n" + key + " = " + value);
}

inline fs::path write_long_job(const fs::path& dir) {
  std::string text = read_text(write_job(dir, 8, /*reference=*/false));
  set_key(text, "name", "\"long\"");
  set_key(text, "width", "192");
  set_key(text, "height", "128");
  text += R"(
[[variant]]
name = "adaptive"
mode = "adaptive"
kernel = "surface"
weight = "box"
depth = 0.01
spread = 1.0
)";
  const fs::path path = dir / "long.toml";
  std::ofstream(path) << text;
  return path;
}

/// A master on loopback with remote workers only (no keys), its endpoint read back; the job is
/// made in its folder by `make_job`.
struct LoopbackFarm {
  TempDir dir;
  fs::path job;
  std::unique_ptr<Process> master;
  std::string endpoint;
  std::vector<std::unique_ptr<Process>> workers;

  explicit LoopbackFarm(int quorum, const std::vector<std::string>& extra = {},
                        const std::function<fs::path(const fs::path&)>& make_job = write_long_job) {
    job = make_job(dir.path());
    std::vector<std::string> args = {kMaster,
                                     "run",
                                     "--no-charts",
                                     job.string(),
                                     "--out",
                                     out().string(),
                                     "--bind",
                                     "tcp://127.0.0.1:*",
                                     "--local-workers",
                                     "0",
                                     "--endpoint-file",
                                     (dir.path() / "endpoint").string(),
                                     "--wait-for-workers",
                                     std::to_string(quorum)};
    args.insert(args.end(), extra.begin(), extra.end());
    master = std::make_unique<Process>(args, dir.path() / "master.log");
    endpoint = wait_for_endpoint(dir.path() / "endpoint", *master);
  }
  fs::path out() const { return dir.path() / "out"; }
  Process& add_worker(int threads = 1) {
    const std::string name = "worker" + std::to_string(workers.size());
    workers.push_back(
        std::make_unique<Process>(std::vector<std::string>{kWorker, "--connect", endpoint,
                                                           "--threads", std::to_string(threads)},
                                  dir.path() / (name + ".log")));
    return *workers.back();
  }
};

/// Waits until `process`'s log holds `text` `times` times; false on timeout or if it ended.
inline bool wait_for_log(const Process& process, const std::string& text, std::size_t times,
                         std::chrono::milliseconds timeout) {
  const auto until = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < until) {
    if (count(process.output(), text) >= times) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return false;
}

/// Files in `dir` whose names end with `suffix`.
inline std::vector<std::string> files_ending(const fs::path& dir, const std::string& suffix) {
  std::vector<std::string> names;
  std::error_code error;
  for (fs::directory_iterator it(dir, error), end; !error && it != end; it.increment(error))
    if (it->path().filename().string().ends_with(suffix))
      names.push_back(it->path().filename().string());
  return names;
}

/// A tile's name in the tests, "v<variant>-t<tile>", built piece by piece: gcc 12 warns falsely
/// (-Wrestrict) about "v" + std::string.
inline std::string tile_name(std::size_t variant, std::size_t tile) {
  return std::string(1, 'v').append(std::to_string(variant)).append("-t").append(std::to_string(tile));
}

/// Every tile of every frame in the report is done exactly once; returns the done attempts'
/// "v<variant>-t<tile>" names.
inline std::vector<std::string> done_tiles(const nlohmann::json& report) {
  std::vector<std::string> names;
  for (std::size_t v = 0; v < report["variants"].size(); ++v)
    for (const auto& attempt : report["variants"][v]["attempts"])
      if (attempt["state"] == "done") names.push_back(tile_name(v, attempt["tile"].get<std::size_t>()));
  return names;
}

/// CURVE key pairs made by `solidfarm-master keygen DIR NAMES...`: every name but master is
/// allowed.
inline fs::path make_keys(const fs::path& dir, const std::vector<std::string>& names) {
  const fs::path keys = dir / "keys";
  std::vector<std::string> args = {kMaster, "keygen", keys.string()};
  args.insert(args.end(), names.begin(), names.end());
  Process keygen(args, dir / "keygen.log");
  EXPECT_EQ(keygen.wait(std::chrono::seconds(20)), 0) << keygen.output();
  return keys;
}

}  // namespace solidfarm::farm_harness
