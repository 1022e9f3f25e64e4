// solidfarm-master: validates a job, or renders every variant of it on a farm of workers and
// writes the images and the timing report. Exit status: 0 done, 2 a bad or unreadable job, 1 any
// other failure.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <chrono>
#include <thread>

#include <fmt/core.h>
#include <spdlog/cfg/env.h>
#include <nlohmann/json.hpp>
#include <spdlog/sinks/rotating_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include "core/curve/curve.h"
#include "core/job/job.h"
#include "core/keep_memory.h"
#include "core/protocol/protocol.h"
#include "core/render/image.h"
#include "core/stop_signal.h"
#include "master/dispatcher.h"
#include "master/farm.h"
#include "master/local_workers.h"
#include "master/outputs.h"
#include "master/progress.h"
#include "master/service/client.h"
#include "master/service/service.h"

namespace {

using namespace solidfarm;

// `check` warns of a job whose worst case is longer than this (docs/jobs.md).
constexpr double kWarnCoreHours = 24.0;

struct RunOptions {
  std::string job;
  std::string out;
  std::string bind;
  std::string endpoint_file;
  int local_workers = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  int worker_threads = 1;
  int quorum = 0;
  std::string curve;  // CURVE keys and allow-list (docs/security.md)
  bool insecure = false;
  bool resume = false;
  bool charts = true;  // draw the report's charts (matplotlib) at the end of the run
  std::size_t lease_tiles = kMaxLeaseTiles;
};

static_assert(kMaxJobFileBytes == kMaxJobSourceBytes, "a job file the parser takes fits the wire");

// One run a folder: an exclusive flock on DIR/.lock, held until the run ends (the kernel drops it
// when the process dies, however it dies). The holder writes its pid into the file, so a refused
// run can name it. The file stays: removing it would race with the next run's lock.
class FolderLock {
 public:
  explicit FolderLock(const std::string& dir) {
    const std::string path = dir + "/.lock";
    fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0644);
    if (fd_ < 0) throw std::runtime_error("cannot open " + path + ": " + std::strerror(errno));
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      const int error = errno;
      std::string holder(32, '\0');
      const ssize_t n = ::pread(fd_, holder.data(), holder.size() - 1, 0);
      holder.resize(n > 0 ? static_cast<std::size_t>(n) : 0);
      while (!holder.empty() && (holder.back() == '\n' || holder.back() == '\0')) holder.pop_back();
      ::close(fd_);
      if (error != EWOULDBLOCK)
        throw std::runtime_error("cannot lock " + path + ": " + std::strerror(error));
      throw std::runtime_error(fmt::format(
          "{} is in use by another run (pid {}, which holds {}): wait for it to end, or choose "
          "another --out",
          dir, holder.empty() ? "unknown" : holder, path));
    }
    const std::string pid = std::to_string(::getpid()) + "\n";
    if (::ftruncate(fd_, 0) != 0 ||
        ::pwrite(fd_, pid.data(), pid.size(), 0) != static_cast<ssize_t>(pid.size()))
      spdlog::warn("cannot write the pid into {}: {}", path, std::strerror(errno));
  }
  ~FolderLock() { ::close(fd_); }
  FolderLock(const FolderLock&) = delete;
  FolderLock& operator=(const FolderLock&) = delete;

 private:
  int fd_ = -1;
};

// What the farm adds to the job file's own rules: the job must fit the wire.
Job load_farm_job(const std::string& path) {
  Job job = load_job(path);
  if (job.source.size() > kMaxJobSourceBytes)
    throw JobError(path, 0, 0,
                   fmt::format("the job file is {} bytes; the farm sends at most {}",
                               job.source.size(), kMaxJobSourceBytes));
  if (static_cast<long>(job.tile) * job.tile > kMaxTilePixels)
    throw JobError(path, 0, 0, fmt::format("tile {} is larger than a farm tile may be", job.tile));
  return job;
}

// Local workers cannot connect to a wildcard: they reach a master bound to all interfaces on
// loopback.
std::string connectable(std::string endpoint) {
  const std::string wildcard = "tcp://0.0.0.0:";
  if (endpoint.starts_with(wildcard))
    endpoint = "tcp://127.0.0.1:" + endpoint.substr(wildcard.size());
  return endpoint;
}

// Written whole under a temporary name and renamed, so that a reader never sees half of it.
void write_endpoint(const std::string& path, const std::string& endpoint) {
  write_file_atomically(path, endpoint + '\n');
}

int run(const RunOptions& options) {
  const Job job = load_farm_job(options.job);
  const bool embedded = options.bind.empty();
  if (embedded && options.local_workers < 1)
    throw std::runtime_error(
        "with no --bind there are no remote workers: --local-workers must be "
        "at least 1");
  const std::string dir = options.out.empty() ? "out/" + job.name : options.out;
  std::filesystem::create_directories(dir);
  const FolderLock lock(dir);

  // `run` is the service in one process: an in-memory queue, this one job, its own workers.
  ServiceOptions service_options;
  FarmOptions& farm_options = service_options.farm;
  // The embedded default serves a unix socket in a directory made for this run and admits only
  // the processes it starts, by the kernel's credentials for each connection: no keys and no
  // encryption (docs/security.md "The embedded default").
  std::optional<PrivateSocket> private_socket;
  if (embedded) private_socket.emplace();
  farm_options.endpoint = embedded ? private_socket->endpoint() : options.bind;
  farm_options.curve = options.curve;
  farm_options.started_processes_only = embedded && options.curve.empty();
  farm_options.insecure = options.insecure;
  farm_options.max_tile_pixels = static_cast<long>(job.tile) * job.tile;
  farm_options.max_lease_tiles = options.lease_tiles;
  service_options.run_out = dir;
  service_options.run_resume = options.resume;
  service_options.charts = options.charts;
  // With --curve, the workers this master starts get keys made for this run, handed to them in
  // their environment.
  std::optional<LocalKeys> local_keys;
  if (!options.curve.empty()) {
    local_keys.emplace();
    for (int i = 0; i < options.local_workers; ++i) {
      local_keys->workers.push_back(make_key_pair());
      farm_options.local_keys.push_back(local_keys->workers.back().public_key);
    }
  }
  // The embedded default's workers start before the master binds, each admitted as it is
  // forked: a connection's credentials are those of the process that made it, so none may
  // predate them (docs/security.md "The embedded default"). Declared before them, the service
  // outlives the workers, whose reaping revokes their pids on it.
  std::optional<Service> service;
  std::unique_ptr<LocalWorkers> local;
  if (farm_options.started_processes_only)
    local = std::make_unique<LocalWorkers>(
        options.local_workers, options.worker_threads, farm_options.endpoint, std::nullopt,
        ProcessGate{[&](pid_t pid, const std::string& name) {
                      farm_options.started_processes.emplace_back(pid, name);
                    },
                    [&](pid_t pid) {
                      if (service) service->farm().revoke_process(pid);
                    }});
  service.emplace(service_options);
  const std::int64_t id = service->submit(job.source, job.path, "this run", 0);
  if (!options.endpoint_file.empty()) write_endpoint(options.endpoint_file, service->endpoint());
  if (local_keys) local_keys->server_key = service->server_key();
  if (!local && options.local_workers > 0)
    local = std::make_unique<LocalWorkers>(options.local_workers, options.worker_threads,
                                           connectable(service->endpoint()), local_keys);
  // In the embedded default the run depends on the local workers alone; with --bind, remote
  // workers may still come.
  // The embedded default waits for its own workers: they start in milliseconds, and each then
  // gets a share and a goodbye instead of being found idle and ended at the reaping.
  const int quorum = options.quorum > 0 ? options.quorum : (embedded ? options.local_workers : 0);
  std::unique_ptr<JobRun> done = service->run(id, embedded ? local.get() : nullptr, stop_requested,
                                              static_cast<std::size_t>(quorum));
  if (local) local->reap(2.0);
  const Finished f =
      finish_job(*done, service->endpoint(), done->dispatcher.workers().size(), options.charts);
  fmt::print("rendered {} frames of {} in {:.2f} s on {} workers\n", f.frames, job.name,
             f.wall_seconds, f.workers);
  fmt::print("images: {}/ ({} files, contact sheet {}/contact_sheet.png)\n", dir, f.images.size(),
             dir);
  fmt::print("report: {}/report.md (tables), {} (schema: docs/report.md), {}/report.csv{}\n", dir,
             f.report, dir, options.charts ? fmt::format(", charts {}/chart_*.png", dir) : "");
  return 0;
}

// ---------------------------------------------------------------------------------------------
// The service: serve, and its clients submit, status, cancel, wait (docs/farm.md "The service").

struct ServeOptions {
  std::string bind = kDefaultServiceEndpoint;
  std::string state;
  std::string curve;
  bool insecure = false;
  bool charts = true;
  long max_tile = 128;
  std::size_t lease_tiles = kMaxLeaseTiles;
  std::size_t max_job_memory_mib = kDefaultMaxJobMemory >> 20;
};

int serve(const ServeOptions& options) {
  std::filesystem::create_directories(options.state);
  // One service a folder: its queue and every job's outputs are its own.
  const FolderLock lock(options.state);
  // The service's log: what it did, beside what it printed (spdlog, both sinks). It runs for weeks
  // and peers can make it write: at most kLogFiles files of kLogBytes, the oldest dropped.
  constexpr std::size_t kLogBytes = std::size_t{64} << 20, kLogFiles = 4;
  auto file = std::make_shared<spdlog::sinks::rotating_file_sink_mt>(
      (std::filesystem::path(options.state) / "service.log").string(), kLogBytes, kLogFiles);
  spdlog::default_logger()->sinks().push_back(file);
  ServiceOptions service_options;
  service_options.state = options.state;
  service_options.charts = options.charts;
  service_options.farm.endpoint = options.bind;
  service_options.farm.curve = options.curve;
  service_options.farm.insecure = options.insecure;
  service_options.farm.max_tile_pixels = options.max_tile * options.max_tile;
  service_options.farm.accept_submits = true;
  service_options.farm.max_lease_tiles = options.lease_tiles;
  service_options.max_job_memory = options.max_job_memory_mib << 20;
  Service service(service_options);
  fmt::print("serving {} on {}\n", options.state, service.endpoint());
  std::fflush(stdout);
  service.serve(stop_requested);
  spdlog::info("stopped: every finished tile is kept in {}", options.state);
  return 0;
}

struct ClientCommand {
  ClientOptions client;
  std::uint64_t id = 0;
  std::string job;
  int priority = 0;
  bool json = false;
  std::string out;
};

int submit(const ClientCommand& c) {
  // Checked here first, as `check` does (exit 2 with file:line:col); the service checks again.
  const Job job = load_farm_job(c.job);
  Client client(c.client);
  const Reply reply = client.ask(Submit{c.priority, job.source, c.job});
  if (!reply.ok) {
    fmt::print(stderr, "solidfarm-master: the service refused {}: {}\n", c.job, reply.text);
    return 1;
  }
  const auto answer = nlohmann::json::parse(reply.text, nullptr, false);
  if (!answer.is_object() || !answer.contains("id") || !answer["id"].is_number_integer())
    throw std::runtime_error("the service's answer has no job id");
  fmt::print("{}\n", answer["id"].get<long long>());
  return 0;
}

// A time as the status table shows it: how long ago.
std::string ago(double then, double now) {
  if (then <= 0.0) return "-";
  const double s = std::max(0.0, now - then);
  if (s < 120) return fmt::format("{:.0f}s ago", s);
  if (s < 7200) return fmt::format("{:.0f}m ago", s / 60);
  return fmt::format("{:.1f}h ago", s / 3600);
}

nlohmann::json ask_status(Client& client, std::uint64_t id) {
  const Reply reply = client.ask(Request{"status", id});
  if (!reply.ok) throw std::runtime_error(reply.text);
  auto j = nlohmann::json::parse(reply.text, nullptr, false);
  if (!j.is_object()) throw std::runtime_error("the service's status is not a JSON object");
  return j;
}

std::string text_of(const nlohmann::json& j, const char* key) {
  return j.contains(key) && j[key].is_string() ? j[key].get<std::string>() : std::string("?");
}
double number_of(const nlohmann::json& j, const char* key) {
  return j.contains(key) && j[key].is_number() ? j[key].get<double>() : 0.0;
}

int status(const ClientCommand& c) {
  Client client(c.client);
  const nlohmann::json s = ask_status(client, c.id);
  if (c.json) {
    fmt::print("{}\n", s.dump(2));
    return 0;
  }
  const double now = std::chrono::duration<double>(
                         std::chrono::system_clock::now().time_since_epoch()).count();
  const auto row = [&](const nlohmann::json& j) {
    const double eta = number_of(j, "eta_seconds");
    fmt::print("{:>5}  {:<24.24}  {:<9}  {:>4}  {:>15}  {:>3}  {:>10}  {:>10}  {:>10}  {}\n",
               static_cast<long long>(number_of(j, "id")), text_of(j, "name"), text_of(j, "state"),
               static_cast<int>(number_of(j, "priority")),
               fmt::format("{}/{}", static_cast<long long>(number_of(j, "tiles_done")),
                           static_cast<long long>(number_of(j, "tiles"))),
               static_cast<int>(number_of(j, "workers")), ago(number_of(j, "submitted"), now),
               ago(number_of(j, "started"), now), ago(number_of(j, "finished"), now),
               text_of(j, "state") == "running" && eta >= 0 ? fmt::format("ETA {:.0f} s", eta)
                                                             : text_of(j, "error"));
  };
  fmt::print("{:>5}  {:<24}  {:<9}  {:>4}  {:>15}  {:>3}  {:>10}  {:>10}  {:>10}  {}\n", "id",
             "name", "state", "prio", "tiles", "wkr", "submitted", "started", "finished",
             "ETA / error");
  if (c.id != 0) {
    row(s);
    fmt::print("folder on the service's host: {}\n", text_of(s, "dir"));
    return 0;
  }
  if (s.contains("jobs") && s["jobs"].is_array())
    for (const auto& j : s["jobs"]) row(j);
  const std::size_t workers = s.contains("workers") && s["workers"].is_array() ? s["workers"].size() : 0;
  fmt::print("{} workers connected to {}\n", workers, text_of(s, "endpoint"));
  return 0;
}

int cancel(const ClientCommand& c) {
  Client client(c.client);
  const Reply reply = client.ask(Request{"cancel", c.id});
  fmt::print("{}{}\n", reply.ok ? "" : "solidfarm-master: ", reply.text);
  return reply.ok ? 0 : 1;
}

int wait(const ClientCommand& c) {
  Client client(c.client);
  nlohmann::json j = ask_status(client, c.id);
  Progress progress(static_cast<std::size_t>(number_of(j, "tiles")));
  const auto start = std::chrono::steady_clock::now();
  for (;;) {
    const std::string state = text_of(j, "state");
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (state == "done" || state == "failed" || state == "cancelled") {
      // The rate and time of the job itself, not of this wait.
      const double took = number_of(j, "finished") - number_of(j, "started");
      if (state == "done") progress.finish(0, took > 0.0 ? took : t);
      if (state != "done") {
        fmt::print(stderr, "solidfarm-master: job {} {}: {}\n", c.id, state, text_of(j, "error"));
        return 1;
      }
      break;
    }
    if (stop_requested) throw std::runtime_error("stopped by a signal; the job goes on");
    progress.update(static_cast<std::size_t>(number_of(j, "tiles_done")),
                    std::max<std::size_t>(1, static_cast<std::size_t>(number_of(j, "workers"))),
                    t);
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
    j = ask_status(client, c.id);
  }
  fmt::print("job {} ({}) done\n", c.id, text_of(j, "name"));
  if (!c.out.empty()) {
    const Reply files = client.fetch(c.id, c.out);
    if (!files.ok) throw std::runtime_error(files.text);
    fmt::print("copied {} into {}/\n", files.text, c.out);
  }
  return 0;
}

int keygen(const std::string& dir, const std::vector<std::string>& names, bool clients) {
  // A worker's key goes to allowed/, a client's to clients/: the service keeps the two apart.
  const char* list = clients ? "clients" : "allowed";
  for (const std::string& name : names) {
    const KeyPair pair = write_key_pair(dir, name);
    if (name != "master") {
      std::filesystem::create_directories(std::filesystem::path(dir) / list);
      write_key_file(std::filesystem::path(dir) / list / (name + ".public"), pair.public_key,
                     0644);
    }
    fmt::print("{}/{}.public {}\n", dir, name, pair.public_key);
  }
  return 0;
}

// What a run of the job will cost the master and the disk, from the job alone.
void print_estimate(const Job& job) {
  const std::vector<const VariantParams*> frames = variants_to_render(job);
  const std::vector<Rect> tiles = split_into_tiles(job.width, job.height, job.tile);
  const double pixels = static_cast<double>(job.width) * job.height;
  std::size_t checkpoint_bytes = 0;
  for (const Rect& r : tiles) checkpoint_bytes += max_worker_frame_bytes(r.area());
  checkpoint_bytes *= frames.size();
  const std::size_t all_tiles = tiles.size() * frames.size();
  // The frames' buffers (frame_memory_bytes); a tile's record: its Task and (at least) one
  // Attempt, and its attempt's entry in report.json.
  const double record_bytes = static_cast<double>(sizeof(Task) + sizeof(Attempt));
  constexpr double kMiB = 1024.0 * 1024.0;
  // report.json holds each attempt: about 480 bytes of text (a tiny run's report, issue 12).
  constexpr double kReportBytesPerAttempt = 480.0;
  const double tile_count = static_cast<double>(all_tiles);
  fmt::print(
      "estimate: {} frames x {} tiles = {} tiles; DIR/tiles/tiles.log: {} records, at most {:.1f} "
      "MiB; master memory: {:.1f} MiB of frames and {:.1f} MiB of tile records; report.json: "
      "about {:.1f} MiB\n",
      frames.size(), tiles.size(), all_tiles, all_tiles,
      static_cast<double>(checkpoint_bytes) / kMiB,
      static_cast<double>(frame_memory_bytes(job)) / kMiB, record_bytes * tile_count / kMiB,
      kReportBytesPerAttempt * tile_count / kMiB);
  double evaluations = 0.0;
  for (const VariantParams* v : frames) evaluations += pixels * worst_evaluations_a_pixel(*v);
  // docs/quadrature.md measures about 107 ns a texture evaluation on one core.
  const double core_hours = evaluations * 107e-9 / 3600.0;
  fmt::print(
      "estimate: at most {:.3g} texture evaluations, about {:.3g} core-hours at 107 ns each\n",
      evaluations, core_hours);
  if (core_hours > kWarnCoreHours)
    fmt::print(stderr,
               "{}: warning: the run may take up to {:.3g} core-hours (more than {}): the "
               "adaptive budgets, Gauss orders and supersampling of its frames bound each pixel's "
               "cost, and every pixel may reach its bound\n",
               job.path, core_hours, kWarnCoreHours);
}

int check(const std::string& path) {
  const Job job = load_farm_job(path);
  const std::size_t tiles = split_into_tiles(job.width, job.height, job.tile).size();
  fmt::print("{}: job {} is valid: {} variants{}, {}x{} pixels, {} tiles a frame\n", path, job.name,
             job.variants.size(), job.reference ? " and a reference" : "", job.width, job.height,
             tiles);
  print_estimate(job);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  solidfarm::keep_freed_memory();
  CLI::App app{
      "solidfarm-master: renders solidfarm jobs (paper: Buchanan, \"The Filtering of 3d "
      "Textures\") on a farm of workers over ZeroMQ. Log levels come from SPDLOG_LEVEL."};
  app.require_subcommand(1);

  RunOptions options;
  CLI::App* run_command = app.add_subcommand(
      "run",
      "render every variant of JOB (and its [reference]) and write DIR/<variant>.exr and .png, "
      "DIR/contact_sheet.png and DIR/report.json. With no --bind, the embedded default: the "
      "master starts --local-workers workers on this machine that talk to it over ZeroMQ on a "
      "private unix socket, and admits no other process.");
  run_command->add_option("job", options.job, "the job file (TOML)")->required();
  run_command->add_option("--out", options.out, "output folder (default: out/<job name>)");
  run_command->add_option("--bind", options.bind,
                          "serve remote workers on this endpoint, e.g. tcp://*:5555 or "
                          "tcp://10.0.0.1:5555 (use --local-workers 0 for remote ones only)");
  run_command->add_option("--endpoint-file", options.endpoint_file,
                          "write the endpoint actually bound (say, for tcp://127.0.0.1:*) here");
  run_command
      ->add_option("--local-workers", options.local_workers,
                   "worker processes to start on this machine (default: the hardware threads)")
      ->check(CLI::Range(0, 4096))
      ->capture_default_str();
  run_command
      ->add_option("--worker-threads", options.worker_threads, "threads of each local worker")
      ->check(CLI::Range(1, 4096))
      ->capture_default_str();

  run_command
      ->add_option("--wait-for-workers", options.quorum,
                   "send no tile before this many workers have joined (default: the local "
                   "workers in the embedded default, else 0)")
      ->check(CLI::Range(0, 4096));
  run_command->add_option("--curve", options.curve,
                          "CURVE keys: DIR/master.{public,secret}, and DIR/allowed/*.public, the "
                          "only workers admitted (see keygen); needed to bind beyond loopback");
  run_command->add_flag("--insecure", options.insecure,
                        "bind beyond loopback without keys: any peer that reaches it may join");
  run_command->add_flag("--resume", options.resume,
                        "keep the finished tiles an earlier run of this job left in DIR/tiles "
                        "and render only the rest");
  run_command
      ->add_option("--lease-tiles", options.lease_tiles,
                   "the most tiles one message hands a worker (a lease, sized to a few ms of "
                   "work; 1: one tile a message)")
      ->check(CLI::Range(std::size_t{1}, kMaxLeaseTiles))
      ->capture_default_str();
  run_command->add_flag("!--no-charts", options.charts,
                        "write the report's tables and maps but draw no charts (seconds of "
                        "matplotlib a run); `report DIR` draws them later");

  std::string keygen_dir;
  std::vector<std::string> keygen_names = {"master", "worker"};
  CLI::App* keygen_command = app.add_subcommand(
      "keygen",
      "write CURVE key pairs DIR/NAME.public and DIR/NAME.secret (Z85 text); each NAME but "
      "master is also allowed in: its public key is copied to DIR/allowed/");
  keygen_command->add_option("dir", keygen_dir, "the key folder")->required();
  keygen_command->add_option("names", keygen_names, "key pair names")->capture_default_str();
  bool keygen_clients = false;
  keygen_command->add_flag("--client", keygen_clients,
                           "the keys are the service's clients' (submit, status, cancel, wait): "
                           "their public keys go to DIR/clients/, not DIR/allowed/");

  ServeOptions serve_options;
  CLI::App* serve_command = app.add_subcommand(
      "serve",
      "run the farm as a service until SIGTERM/SIGINT: keep a queue of submitted jobs in "
      "STATE/state.sqlite, render them on the workers that connect, write each job's images and "
      "report into STATE/jobs/ID/; started again on the same STATE it resumes every job");
  serve_command->add_option("--bind", serve_options.bind, "the endpoint workers and clients use")
      ->capture_default_str();
  serve_command->add_option("--state", serve_options.state, "the service's folder")->required();
  serve_command->add_option("--curve", serve_options.curve,
                            "CURVE keys: DIR/master.{public,secret}, workers' DIR/allowed/*.public "
                            "and clients' DIR/clients/*.public; needed to bind beyond loopback");
  serve_command->add_flag("--insecure", serve_options.insecure,
                          "bind beyond loopback without keys: any peer may work and submit");
  serve_command->add_flag("!--no-charts", serve_options.charts, "draw no charts in the reports");
  serve_command
      ->add_option("--lease-tiles", serve_options.lease_tiles,
                   "the most tiles one message hands a worker (1: one tile a message)")
      ->check(CLI::Range(std::size_t{1}, kMaxLeaseTiles))
      ->capture_default_str();
  serve_command->add_option("--max-tile", serve_options.max_tile,
                            "the largest tile (pixels a side) a submitted job may use")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  serve_command
      ->add_option("--max-job-memory", serve_options.max_job_memory_mib,
                   "MiB of the master's memory the frames of the jobs on the farm may take "
                   "together (17 bytes a pixel a frame, `check` prints a job's); a job that "
                   "alone needs more is refused")
      ->check(CLI::Range(std::size_t{1}, std::size_t{1} << 30))
      ->capture_default_str();

  ClientCommand client;
  const auto client_options = [&](CLI::App* command) {
    command->add_option("--to", client.client.endpoint, "the service's endpoint")
        ->capture_default_str();
    command->add_option("--curve", client.client.curve,
                        "CURVE keys: DIR/master.public and DIR/KEY.{public,secret} (keygen --client)");
    command->add_option("--key", client.client.key, "the client key's name in --curve")
        ->capture_default_str();
    command->add_option("--timeout", client.client.timeout_seconds,
                        "seconds to wait for each answer")
        ->check(CLI::Range(0.1, 3600.0))
        ->capture_default_str();
  };
  CLI::App* submit_command = app.add_subcommand(
      "submit", "check JOB as `check` does, queue it on a service and print its id");
  submit_command->add_option("job", client.job, "the job file (TOML)")->required();
  submit_command->add_option("--priority", client.priority, "higher goes first")
      ->check(CLI::Range(-kMaxPriority, kMaxPriority))
      ->capture_default_str();
  client_options(submit_command);
  CLI::App* status_command = app.add_subcommand(
      "status", "the service's queue (id, name, state, priority, tiles, workers, times, ETA), "
                "or one job");
  status_command->add_option("id", client.id, "one job's id (default: the whole queue)");
  status_command->add_flag("--json", client.json, "print the service's JSON answer");
  client_options(status_command);
  CLI::App* cancel_command =
      app.add_subcommand("cancel", "cancel a queued or running job: no tile of it goes out after");
  cancel_command->add_option("id", client.id, "the job's id")->required();
  client_options(cancel_command);
  CLI::App* wait_command = app.add_subcommand(
      "wait", "show a job's progress until it ends; exit 0 done, 1 failed or cancelled");
  wait_command->add_option("id", client.id, "the job's id")->required();
  wait_command->add_option("--out", client.out,
                           "copy the job's images and report here from the service");
  client_options(wait_command);

  std::string check_job;
  CLI::App* check_command = app.add_subcommand("check", "validate JOB and exit");
  check_command->add_option("job", check_job, "the job file (TOML)")->required();

  std::vector<std::string> report_dirs;
  std::string report_out = "out/comparison";
  CLI::App* report_command = app.add_subcommand(
      "report",
      "rebuild report.json, report.md, report.csv, maps and charts of finished runs from their "
      "folders; with several, also put them side by side in --out");
  report_command->add_option("dirs", report_dirs, "output folders of finished runs")->required();
  report_command->add_option("--out", report_out, "folder of the side-by-side comparison")
      ->capture_default_str();

  CLI11_PARSE(app, argc, argv);

  auto logger = spdlog::stderr_color_mt("master");
  spdlog::set_default_logger(logger);
  spdlog::cfg::load_env_levels();
  install_stop_handlers();
  try {
    if (*check_command) return check(check_job);
    if (*keygen_command) return keygen(keygen_dir, keygen_names, keygen_clients);
    if (*serve_command) return serve(serve_options);
    if (*submit_command) return submit(client);
    if (*status_command) return status(client);
    if (*cancel_command) return cancel(client);
    if (*wait_command) return wait(client);
    if (*report_command) {
      // `report` rewrites each folder's report: not while a run writes it.
      std::vector<std::unique_ptr<FolderLock>> locks;
      for (const std::string& dir : report_dirs)
        if (std::filesystem::is_directory(dir)) locks.push_back(std::make_unique<FolderLock>(dir));
      for (const std::string& file : report_runs(report_dirs, report_out))
        fmt::print("report: {}\n", file);
      return 0;
    }
    return run(options);
  } catch (const JobError& e) {
    fmt::print(stderr, "{}\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    fmt::print(stderr, "solidfarm-master: {}\n", e.what());
    return 1;
  }
}
