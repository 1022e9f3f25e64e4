// The farm's speed: figure 8's Gauss variants rendered by the embedded default (2 local workers of
// 1 thread) against one process with 2 TBB threads, in one run; and the master's own cost per tile
// (decode, check, assemble, record), with the bytes a tile moves.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

#include <signal.h>
#include <sys/eventfd.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <thread>
#include <map>
#include <vector>

#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/task_arena.h>
#include <nlohmann/json.hpp>

#include "core/job/job.h"
#include "core/keep_memory.h"
#include "core/protocol/protocol.h"
#include "core/render/render.h"
#include "core/render/tile_check.h"
#include "master/checkpoint.h"
#include "master/dispatcher.h"

#include <zmq.hpp>
#include <zmq_addon.hpp>

namespace solidfarm {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path.string());
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// jobs/figure8.toml with the variants of one mode only ("gauss", "point") and no reference; with
// an empty mode, the whole job (point, Gauss, adaptive and its reference).
std::string figure8_job(const std::string& mode) {
  const std::string text = read_text(fs::path(SOLIDFARM_SOURCE_DIR) / "jobs" / "figure8.toml");
  if (mode.empty()) return text;
  const std::string marker = "[[variant]]";
  std::size_t first = text.find(marker);
  std::string preamble = text.substr(0, first);
  const std::size_t reference = preamble.find("[reference]");
  if (reference != std::string::npos) {
    const std::size_t next = preamble.find("\n[", reference + 1);
    preamble.erase(reference, next == std::string::npos ? std::string::npos : next + 1 - reference);
  }
  std::string job = preamble;
  for (std::size_t at = first; at != std::string::npos;) {
    const std::size_t next = text.find(marker, at + marker.size());
    const std::string block = text.substr(at, next == std::string::npos ? next : next - at);
    if (block.find("mode = \"" + mode + "\"") != std::string::npos) job += block;
    at = next;
  }
  return job;
}
std::string figure8_gauss_job() { return figure8_job("gauss"); }

// The tail of each frame (issue 15): over the last 5% of the frame's wall time, the share during
// which both workers were rendering (any frame's tiles; from report.json's attempts, on the
// master's clock), averaged over the frames. The last frame's tail is the job's.
double tail_share(const nlohmann::json& report) {
  // Each worker's renders, of every frame: at a frame's end a worker may be on the next one.
  std::map<std::string, std::vector<std::pair<double, double>>> busy;
  for (const auto& v : report["variants"])
    for (const auto& a : v["attempts"])
      if (a["state"] == "done")
        busy[a["worker"].get<std::string>()].emplace_back(a["start"].get<double>(),
                                                          a["end"].get<double>());
  double sum = 0.0;
  int frames = 0;
  for (const auto& v : report["variants"]) {
    double first = 1e300, last = 0.0;
    for (const auto& a : v["attempts"]) {
      if (a["state"] != "done") continue;
      first = std::min(first, a["dispatch"].get<double>());
      last = std::max(last, a["end"].get<double>());
    }
    if (busy.size() < 2 || !(last > first)) continue;
    const double from = last - 0.05 * (last - first);
    // Sample the window finely: both busy at t when each worker has a render holding t.
    constexpr int kSamples = 2000;
    int both = 0;
    for (int i = 0; i < kSamples; ++i) {
      const double t = from + (last - from) * (i + 0.5) / kSamples;
      int working = 0;
      for (const auto& [worker, spans] : busy)
        working += std::any_of(spans.begin(), spans.end(),
                               [&](const auto& span) { return span.first <= t && t < span.second; });
      both += working >= 2;
    }
    sum += static_cast<double>(both) / kSamples;
    ++frames;
  }
  return frames > 0 ? sum / frames : 0.0;
}

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

void BM_FarmAgainstSingleProcess(benchmark::State& state) {
  const fs::path dir =
      fs::temp_directory_path() / ("solidfarm-farm-bench-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path job_path = dir / "figure8-gauss.toml";
  // Argument 0 keeps the job's own tile size (32); others show how the round trip's share falls.
  // Argument 3: 0 figure 8's Gauss variants, 1 its point variants, 2 the whole job.
  const char* kModes[] = {"gauss", "point", ""};
  std::string text = figure8_job(kModes[state.range(3)]);
  if (state.range(0) > 0) {
    const std::size_t at = text.find("\ntile = ");
    const std::size_t end = text.find('\n', at + 1);
    text.replace(at, end - at, "\ntile = " + std::to_string(state.range(0)));
  }
  std::ofstream(job_path) << text;
  // Argument 1, the transport: 0 the embedded default (a unix socket, its own processes admitted
  // by their credentials, no encryption); 1 a loopback tcp port without keys; 2 the same port
  // under CURVE (keys made here, the local workers given per-run ones), what the embedded default
  // served before: 2 against 1 is what the encryption costs.
  std::string plain;
  if (state.range(1) >= 1) plain = " --bind tcp://127.0.0.1:*";
  if (state.range(1) == 2) {
    const std::string keygen = std::string(SOLIDFARM_BIN_DIR) + "/solidfarm-master keygen " +
                               (dir / "keys").string() + " > /dev/null 2>&1";
    if (std::system(keygen.c_str()) != 0) {
      state.SkipWithError("keygen failed");
      return;
    }
    plain += " --curve " + (dir / "keys").string();
  }
  const std::string command = std::string(SOLIDFARM_BIN_DIR) + "/solidfarm-master run " +
                              job_path.string() + " --out " + (dir / "out").string() + plain +
                              " --local-workers 2 --worker-threads 1 --wait-for-workers 2" +
                              " --no-charts --lease-tiles " + std::to_string(state.range(2)) + " > " +
                              (dir / "master.log").string() + " 2>&1";
  double single = 0.0, farm = 0.0, process = 0.0, bytes = 0.0, master = 0.0, busy = 0.0;
  double messages = 0.0, tail = 0.0;
  long frames = 0;
  for (auto _ : state) {
    auto start = Clock::now();
    {
      const Job job = parse_job(read_text(job_path), job_path.string());
      const Renderer renderer(job);
      tbb::task_arena arena(2);
      arena.execute([&] {
        for (const VariantParams& v : job.variants)
          benchmark::DoNotOptimize(renderer.render(v, Rect{0, 0, job.width, job.height}));
        if (job.reference)
          benchmark::DoNotOptimize(renderer.render(*job.reference, Rect{0, 0, job.width, job.height}));
      });
      frames = static_cast<long>(job.variants.size() + (job.reference ? 1 : 0));
    }
    single += seconds_since(start);

    start = Clock::now();
    if (std::system(command.c_str()) != 0) {
      state.SkipWithError(("the master failed: " + read_text(dir / "master.log")).c_str());
      break;
    }
    process += seconds_since(start);
    const auto report = nlohmann::json::parse(read_text(dir / "out" / "report.json"));
    const double dispatched = report["farm"]["dispatch_wall_seconds"].get<double>();
    farm += dispatched;
    bytes += report["farm"]["bytes_per_tile"].get<double>();
    master += report["farm"]["master_seconds_per_tile"].get<double>();
    messages += report["farm"]["messages_per_tile"].get<double>();
    tail += tail_share(report);
    // The share of the two workers' dispatch time spent rendering: what the farm's own threads
    // (sockets, ZeroMQ's I/O, the checkpoint) and the waits for a tile leave to the renders.
    double rendered = 0.0;
    for (const auto& v : report["variants"]) rendered += v["render_seconds"].get<double>();
    busy += rendered / (2.0 * dispatched);
    state.SetIterationTime(dispatched);
  }
  const double n = static_cast<double>(state.iterations());
  if (n > 0) {
    state.counters["frames"] = static_cast<double>(frames);
    state.counters["single_s"] = single / n;
    state.counters["farm_s"] = farm / n;
    state.counters["farm_process_s"] = process / n;
    state.counters["ratio"] = farm / single;
    state.counters["process_ratio"] = process / single;
    state.counters["bytes_per_tile"] = bytes / n;
    state.counters["master_us_per_tile"] = 1e6 * master / n;
    state.counters["render_share"] = busy / n;
    state.counters["messages_per_tile"] = messages / n;
    state.counters["tail_both_busy"] = tail / n;
  }
  fs::remove_all(dir);
}
// The default lease bound (16), so the targets' runs are
// BM_FarmAgainstSingleProcess/(0/0/16/[012]|64/0/16/0).
constexpr std::int64_t kLeases = static_cast<std::int64_t>(solidfarm::kMaxLeaseTiles);
BENCHMARK(BM_FarmAgainstSingleProcess)
    // {tile (0: the job's 32), transport (0 embedded, 1 tcp, 2 tcp + CURVE), most tiles a lease,
    //  0 Gauss / 1 point / 2 whole job}
    ->Args({0, 0, kLeases, 0})
    ->Args({0, 0, 1, 0})
    ->Args({0, 1, kLeases, 0})
    ->Args({0, 2, kLeases, 0})
    ->Args({64, 0, kLeases, 0})
    ->Args({64, 0, 1, 0})
    ->Args({0, 0, kLeases, 1})
    ->Args({0, 0, 1, 1})
    ->Args({0, 1, kLeases, 1})
    ->Args({0, 2, kLeases, 1})
    ->Args({0, 0, kLeases, 2})
    ->Args({0, 0, 1, 2})
    ->UseManualTime()
    ->Unit(benchmark::kMillisecond);

// The same frames in one process, tile by tile, each tile rendered on one thread with 2 threads
// taking tiles: the farm's schedule without the farm, to tell tiling cost from transport cost.
void BM_SingleProcessByTiles(benchmark::State& state) {
  const Job job = parse_job(figure8_gauss_job(), "figure8-gauss");
  const std::vector<Rect> tiles = split_into_tiles(job.width, job.height, job.tile);
  for (auto _ : state) {
    const Renderer renderer(job);
    tbb::task_arena arena(2);
    arena.execute([&] {
      for (const VariantParams& v : job.variants)
        tbb::parallel_for(std::size_t{0}, tiles.size(), [&](std::size_t t) {
          tbb::task_arena one(1);
          one.execute([&] { benchmark::DoNotOptimize(renderer.render(v, tiles[t])); });
        });
    });
  }
}
BENCHMARK(BM_SingleProcessByTiles)->Unit(benchmark::kMillisecond);

// One tile at a time through a real worker process: the round trip a tile costs beyond its
// render, measured on the cheapest tile there is (the top-left corner, background in figure 8).
// Argument 0: over tcp on loopback, as the farm runs; 1: over a Unix socket (ipc), to tell the
// TCP stack's share of the round trip from the threads'.
void BM_TileRoundTrip(benchmark::State& state) {
  const std::string text = figure8_gauss_job();
  const Job job = parse_job(text, "figure8-gauss");
  zmq::context_t context(1);
  zmq::socket_t router(context, zmq::socket_type::router);
  router.set(zmq::sockopt::linger, 0);
  const fs::path socket_path =
      fs::temp_directory_path() / ("solidfarm-roundtrip-" + std::to_string(getpid()));
  router.bind(state.range(0) == 0 ? std::string("tcp://127.0.0.1:*")
                                  : "ipc://" + socket_path.string());
  const std::string command = std::string(SOLIDFARM_BIN_DIR) + "/solidfarm-worker --threads 1 " +
                              "--connect " + router.get(zmq::sockopt::last_endpoint) +
                              " 2>/dev/null &";
  if (std::system(command.c_str()) != 0) state.SkipWithError("cannot start a worker");
  std::vector<zmq::message_t> parts;
  (void)zmq::recv_multipart(router, std::back_inserter(parts));  // READY
  const std::string identity = parts.at(0).to_string();
  const auto send = [&](const std::string& frame) {
    std::array<zmq::const_buffer, 2> out = {zmq::buffer(identity), zmq::buffer(frame)};
    zmq::send_multipart(router, out);
  };
  const auto receive_result = [&] {
    for (;;) {
      parts.clear();
      (void)zmq::recv_multipart(router, std::back_inserter(parts));
      std::string error;
      const std::optional<Message> m = decode(parts.at(1).to_string_view(), error);
      if (m && std::holds_alternative<TileResult>(*m)) return std::get<TileResult>(*m);
    }
  };
  const std::uint64_t hash = job_hash(text);
  send(encode(JobText{hash, text}));
  const Rect corner = split_into_tiles(job.width, job.height, job.tile).front();
  double render = 0.0;
  std::uint32_t attempt = 0;
  for (auto _ : state) {
    send(encode(TileRequest{{hash, 0, 0, attempt++}, corner}));
    render += receive_result().tile.seconds;
  }
  state.counters["render_us"] = 1e6 * render / static_cast<double>(state.iterations());
  send(encode(Goodbye{"benchmark done"}));
  fs::remove(socket_path);
}
BENCHMARK(BM_TileRoundTrip)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

// What the worker spends on a rendered tile besides rendering it: encoding the result (protocol
// 7's repeats and narrow counts), for every 32 x 32 tile of figure 8's first point (0) or Gauss
// (1) frame in turn.
void BM_WorkerEncodePerTile(benchmark::State& state) {
  const std::string text = figure8_job(state.range(0) == 0 ? "point" : "gauss");
  const Job job = parse_job(text, "figure8");
  const Renderer renderer(job);
  std::vector<TileResult> results;
  for (const Rect& r : split_into_tiles(job.width, job.height, job.tile)) {
    TileResult result;
    result.id = {job_hash(text), 0, static_cast<std::uint32_t>(results.size()), 0};
    result.tile = renderer.render(job.variants.front(), r);
    results.push_back(std::move(result));
  }
  std::size_t next = 0, bytes = 0;
  for (auto _ : state) {
    const std::string frame = encode(results[next]);
    bytes += frame.size();
    benchmark::DoNotOptimize(frame.data());
    next = (next + 1) % results.size();
  }
  state.counters["bytes_per_tile"] =
      static_cast<double>(bytes) / static_cast<double>(state.iterations());
}
BENCHMARK(BM_WorkerEncodePerTile)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

// What a worker spends on a job before its first tile: parsing figure 8's point (0) or Gauss (1)
// variants and building their renderer (scene, camera, textures), as the render thread does.
void BM_WorkerJobLoad(benchmark::State& state) {
  const std::string text = figure8_job(state.range(0) == 0 ? "point" : "gauss");
  for (auto _ : state) {
    const Job job = parse_job(text, "figure8");
    const Renderer renderer(job);
    benchmark::DoNotOptimize(&renderer);
  }
}
BENCHMARK(BM_WorkerJobLoad)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

// What the master does with one result: decode and check it, match it to its attempt, copy its
// pixels into the frame and record it. Tiles of edge state.range(0) over a 320 x 240 frame.
void BM_MasterCostPerTile(benchmark::State& state) {
  const int edge = static_cast<int>(state.range(0));
  const std::uint64_t hash = job_hash("benchmark");
  const std::vector<Rect> tiles = split_into_tiles(320, 240, edge);
  std::vector<std::string> frames;
  for (std::uint32_t t = 0; t < tiles.size(); ++t) {
    TileResult r;
    r.id = {hash, 0, t, 0};
    r.tile = TileBuffer(tiles[t]);
    for (std::size_t i = 0; i < r.tile.rgb.size(); ++i)
      r.tile.rgb[i] = static_cast<float>(i % 1000) * 1e-3f;
    for (std::size_t i = 0; i < r.tile.evals.size(); ++i) r.tile.evals[i] = 27;
    frames.push_back(encode(r));
  }
  TileBuffer frame(Rect{0, 0, 320, 240});
  // The results are checked as the master checks them: a Gauss-3 variant's (27 evaluations).
  const Job job;
  VariantParams variant;
  variant.mode = Mode::gauss;
  const Peer peer{"w", "connection 1", ""};
  auto dispatcher = std::make_unique<Dispatcher>(hash, std::vector<double>{1e-6}, tiles);
  std::size_t worker = dispatcher->ready(peer, Ready{"w", "h", 1}, 0.0);
  std::size_t bytes = 0;
  for (auto _ : state) {
    if (dispatcher->finished()) {
      state.PauseTiming();
      dispatcher = std::make_unique<Dispatcher>(hash, std::vector<double>{1e-6}, tiles);
      worker = dispatcher->ready(peer, Ready{"w", "h", 1}, 0.0);
      state.ResumeTiming();
    }
    const std::size_t attempt = *dispatcher->assign(worker, 0.0);
    const std::string& bytes_in = frames[dispatcher->attempts()[attempt].id.tile];
    std::string error;
    std::optional<Message> message = decode(bytes_in, error);
    if (!message) {
      state.SkipWithError(error.c_str());
      break;
    }
    const auto& result = std::get<TileResult>(*message);
    std::string why;
    const std::string problem = check_tile(job, variant, result.tile);
    if (!dispatcher->complete(worker, result, problem, 1.0, why)) state.SkipWithError(why.c_str());
    frame.blit(result.tile);
    bytes += bytes_in.size();
    benchmark::DoNotOptimize(frame.rgb.data());
  }
  state.counters["bytes_per_tile"] =
      static_cast<double>(bytes) /
      static_cast<double>(std::max<std::int64_t>(1, state.iterations()));
}
BENCHMARK(BM_MasterCostPerTile)->Arg(16)->Arg(32)->Arg(64)->Unit(benchmark::kMicrosecond);

// A child process with its output in a file, killed when it goes out of scope.
class Child {
 public:
  Child(std::vector<std::string> args, const fs::path& log) {
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_ = fork();
    if (pid_ == 0) {
      FILE* out = std::fopen(log.c_str(), "w");
      if (out) {
        dup2(fileno(out), STDOUT_FILENO);
        dup2(fileno(out), STDERR_FILENO);
      }
      execv(argv[0], argv.data());
      _exit(127);
    }
  }
  ~Child() {
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
  }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;
  pid_t pid() const { return pid_; }

 private:
  pid_t pid_ = -1;
};

std::size_t occurrences(const std::string& text, const std::string& word) {
  std::size_t n = 0;
  for (auto at = text.find(word); at != std::string::npos; at = text.find(word, at + 1)) ++n;
  return n;
}

// From a worker's SIGKILL mid-frame to the first of its tiles going out again, seen in the
// master's log: figure 8's Gauss variants on 2 workers over loopback, each iteration a fresh run
// killed once 20 tiles are done. Reports the median, fastest and slowest of the iterations.
void BM_RedispatchAfterWorkerKill(benchmark::State& state) {
  const fs::path dir =
      fs::temp_directory_path() / ("solidfarm-kill-bench-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path job_path = dir / "figure8-gauss.toml";
  std::ofstream(job_path) << figure8_gauss_job();
  const std::string bin = SOLIDFARM_BIN_DIR;
  std::vector<double> samples;
  for (auto _ : state) {
    fs::remove_all(dir / "out");
    fs::remove(dir / "endpoint");
    Child master({bin + "/solidfarm-master", "run", job_path.string(), "--out",
                  (dir / "out").string(), "--bind", "tcp://127.0.0.1:*", "--local-workers", "0",
                  "--endpoint-file", (dir / "endpoint").string(), "--wait-for-workers", "2"},
                 dir / "master.log");
    const auto until = Clock::now() + std::chrono::seconds(10);
    while (!fs::exists(dir / "endpoint") && Clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    std::string endpoint = read_text(dir / "endpoint");
    endpoint.erase(endpoint.find_last_not_of(" \n") + 1);
    Child victim({bin + "/solidfarm-worker", "--connect", endpoint, "--threads", "1"},
                 dir / "victim.log");
    Child other({bin + "/solidfarm-worker", "--connect", endpoint, "--threads", "1"},
                dir / "other.log");
    std::size_t tiles = 0;
    while (tiles < 20 && Clock::now() < until + std::chrono::seconds(10)) {
      std::error_code error;
      tiles = 0;
      for (fs::directory_iterator it(dir / "out" / "tiles", error), end; !error && it != end;
           it.increment(error))
        ++tiles;
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    kill(victim.pid(), SIGKILL);
    const auto killed = Clock::now();
    while (occurrences(read_text(dir / "master.log"), "re-dispatched") == 0 &&
           Clock::now() < killed + std::chrono::seconds(10))
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    const double seconds = seconds_since(killed);
    samples.push_back(seconds);
    state.SetIterationTime(seconds);
  }
  std::sort(samples.begin(), samples.end());
  if (!samples.empty()) {
    const std::size_t n = samples.size();
    state.counters["median_s"] = n % 2 ? samples[n / 2] : (samples[n / 2 - 1] + samples[n / 2]) / 2;
    state.counters["min_s"] = samples.front();
    state.counters["max_s"] = samples.back();
  }
  fs::remove_all(dir);
}
BENCHMARK(BM_RedispatchAfterWorkerKill)
    ->Iterations(10)
    ->UseManualTime()
    ->Unit(benchmark::kMillisecond);

// The checkpoint's share of the master's cost per tile: accepted results appended to
// DIR/tiles/tiles.log by its writer thread, `state.range(1)` at a time (a lease's results arrive
// together); the CPU time is the process's, the writer thread's included.
void BM_CheckpointWrite(benchmark::State& state) {
  const int edge = static_cast<int>(state.range(0));
  const auto batch = static_cast<std::uint32_t>(state.range(1));
  const fs::path dir =
      fs::temp_directory_path() / ("solidfarm-checkpoint-bench-" + std::to_string(getpid()));
  {
    Checkpoint checkpoint(dir, /*resume=*/false);
    TileResult r;
    r.id = {1, 0, 0, 0};
    r.tile = TileBuffer(Rect{0, 0, edge, edge});
    const std::string frame = encode(r);
    std::uint32_t tile = 0;
    for (auto _ : state) {
      for (std::uint32_t n = 0; n < batch; ++n) {
        r.id.tile = tile++ % 720;
        checkpoint.write_later(r.id, frame);
      }
      checkpoint.flush();
    }
    state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * batch);
    state.counters["bytes"] = static_cast<double>(frame.size());
  }
  fs::remove_all(dir);
}
BENCHMARK(BM_CheckpointWrite)
    ->Args({16, 1})
    ->Args({32, 1})
    ->Args({64, 1})
    ->Args({32, 4})
    ->Args({32, 16})
    ->MeasureProcessCPUTime()
    ->Unit(benchmark::kMicrosecond);

// What the machine charges for the two things every message is made of, whatever the transport:
// a system call (getpid, which does nothing in the kernel) and a thread's wake-up (two threads
// passing a token through two eventfds: one iteration is two wake-ups). A tile costs the farm
// about ten wake-ups and several tens of system calls across the master's and the workers' threads
// (ZeroMQ's I/O threads, the sockets' threads, the render thread's hand-over), so these two
// figures set the farm's cost per tile on a given machine (docs/farm.md, "Speed").
void BM_SystemCall(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(syscall(SYS_getpid));
}
BENCHMARK(BM_SystemCall)->Unit(benchmark::kNanosecond);

double process_cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// What libzmq costs a result by how it travels (protocol 7): 7200 results of 6,362 bytes (figure
// 8's mean 32 x 32 tile) from a child process's DEALER to this one's ROUTER over CURVE on
// loopback, 16 a message, either a frame each (state.range(0) == 0, protocol 6) or back to back in
// one frame (1, protocol 7). Both processes keep freed memory as the master and the worker do.
// The counters are each side's CPU (getrusage: every thread of the process, ZeroMQ's I/O thread
// included) a result.
void BM_ResultFrames(benchmark::State& state) {
  keep_freed_memory();
  const bool one_frame = state.range(0) != 0;
  constexpr int kResults = 7200, kPerMessage = 16;
  constexpr std::size_t kBytes = 6362;
  char server_public[41], server_secret[41], client_public[41], client_secret[41];
  if (zmq_curve_keypair(server_public, server_secret) != 0 ||
      zmq_curve_keypair(client_public, client_secret) != 0) {
    state.SkipWithError("this libzmq has no CURVE");
    return;
  }
  double sender = 0.0, receiver = 0.0;
  for (auto _ : state) {
    zmq::context_t context(1);
    zmq::socket_t router(context, zmq::socket_type::router);
    router.set(zmq::sockopt::curve_server, 1);
    router.set(zmq::sockopt::curve_secretkey, std::string(server_secret));
    router.bind("tcp://127.0.0.1:*");
    const std::string endpoint = router.get(zmq::sockopt::last_endpoint);
    const pid_t child = fork();
    if (child == 0) {
      zmq::context_t own(1);
      zmq::socket_t dealer(own, zmq::socket_type::dealer);
      dealer.set(zmq::sockopt::curve_serverkey, std::string(server_public));
      dealer.set(zmq::sockopt::curve_publickey, std::string(client_public));
      dealer.set(zmq::sockopt::curve_secretkey, std::string(client_secret));
      dealer.connect(endpoint);
      std::string result(kBytes, '\0');
      for (std::size_t i = 0; i < kBytes; ++i) result[i] = static_cast<char>((i * 2654435761u) >> 13);
      dealer.send(zmq::str_buffer("ready"));
      zmq::message_t go;
      (void)dealer.recv(go);
      const double start = process_cpu_seconds();
      for (int sent = 0; sent < kResults; sent += kPerMessage) {
        if (one_frame) {
          std::string frame;
          for (int k = 0; k < kPerMessage; ++k) frame += result;
          dealer.send(zmq::buffer(frame));
        } else {
          for (int k = 0; k < kPerMessage; ++k)
            dealer.send(zmq::buffer(result),
                        k + 1 < kPerMessage ? zmq::send_flags::sndmore : zmq::send_flags::none);
        }
      }
      zmq::message_t done;
      (void)dealer.recv(done);
      const std::string spent = std::to_string(process_cpu_seconds() - start);
      dealer.send(zmq::buffer(spent));
      zmq::message_t bye;
      (void)dealer.recv(bye);
      _exit(0);
    }
    std::vector<zmq::message_t> parts;
    (void)zmq::recv_multipart(router, std::back_inserter(parts));
    const std::string identity = parts.at(0).to_string();
    const auto reply = [&](std::string_view text) {
      std::array<zmq::const_buffer, 2> out = {zmq::buffer(identity), zmq::buffer(text)};
      zmq::send_multipart(router, out);
    };
    const double start = process_cpu_seconds();
    reply("go");
    std::size_t bytes = 0;
    while (bytes < kResults * kBytes) {
      parts.clear();
      (void)zmq::recv_multipart(router, std::back_inserter(parts));
      for (std::size_t i = 1; i < parts.size(); ++i) bytes += parts[i].size();
    }
    receiver += process_cpu_seconds() - start;
    reply("done");
    parts.clear();
    (void)zmq::recv_multipart(router, std::back_inserter(parts));
    sender += std::stod(parts.at(1).to_string());
    reply("bye");
    int status = 0;
    waitpid(child, &status, 0);
  }
  const double n = static_cast<double>(state.iterations()) * kResults;
  if (n > 0) {
    state.counters["sender_us_per_result"] = 1e6 * sender / n;
    state.counters["receiver_us_per_result"] = 1e6 * receiver / n;
  }
}
BENCHMARK(BM_ResultFrames)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ThreadWakeUpPair(benchmark::State& state) {
  const int ping = eventfd(0, EFD_CLOEXEC), pong = eventfd(0, EFD_CLOEXEC);
  std::atomic<bool> done{false};
  std::thread echo([&] {
    std::uint64_t v = 0;
    while (read(ping, &v, sizeof v) == sizeof v && !done) {
      v = 1;
      if (write(pong, &v, sizeof v) != sizeof v) break;
    }
  });
  for (auto _ : state) {
    std::uint64_t v = 1;
    if (write(ping, &v, sizeof v) != sizeof v || read(pong, &v, sizeof v) != sizeof v) {
      state.SkipWithError("eventfd failed");
      break;
    }
  }
  done = true;
  const std::uint64_t v = 1;
  [[maybe_unused]] const ssize_t n = write(ping, &v, sizeof v);
  echo.join();
  close(ping);
  close(pong);
}
BENCHMARK(BM_ThreadWakeUpPair)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace
}  // namespace solidfarm
