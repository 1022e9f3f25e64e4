// The farm with real processes and real sockets: solidfarm-master and solidfarm-worker as built,
// over tcp on loopback and across network namespaces, checked bit for bit against an in-process
// render of the same job.
#include <signal.h>
#include <sys/resource.h>

#include <gtest/gtest.h>

#include <deque>
#include <map>

#include <array>
#include <chrono>
#include <optional>
#include <thread>

#include <msgpack.hpp>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "tests/farm_harness.h"

namespace solidfarm {
namespace {

using namespace farm_harness;

TEST(Farm, EmbeddedDefaultMatchesSingleProcessRender) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16);
  Process master({kMaster, "run", "--no-charts", job.string(), "--out",
                  (dir.path() / "out").string(), "--local-workers", "2"},
                 dir.path() / "master.log");
  ASSERT_EQ(master.wait(60s), 0) << master.output();
  const std::string said = master.output();
  EXPECT_NE(said.find("report: "), std::string::npos) << said;
  expect_single_process_pixels(job, dir.path() / "out");
  const nlohmann::json report = read_report(dir.path() / "out");
  EXPECT_EQ(report["version"], 1);
  // 3 frames of 3 x 2 tiles, each done once.
  EXPECT_EQ(attempts_in_state(report, "done"), 18u) << report.dump(1);
  EXPECT_EQ(report["farm"]["workers"].size(), 2u);
}

// A variant with `edges` over the farm: its edge pixels' flag and counts pass the master's check
// (a tile the check refused would be re-dispatched and then fail the job), the images are one
// process's bit for bit, and the report counts the edge pixels.
TEST(Farm, EdgesVariantMatchesSingleProcessRenderAndIsCounted) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16);
  {
    std::string text = read_text(job);
    text += R"(
[[variant]]
name = "pixel-gauss-edges"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 2
edges = 5
)";
    std::ofstream(job) << text;
  }
  Process master({kMaster, "run", "--no-charts", job.string(), "--out",
                  (dir.path() / "out").string(), "--local-workers", "2"},
                 dir.path() / "master.log");
  ASSERT_EQ(master.wait(60s), 0) << master.output();
  expect_single_process_pixels(job, dir.path() / "out");
  const nlohmann::json report = read_report(dir.path() / "out");
  EXPECT_EQ(master.output().find("dropped a result"), std::string::npos) << master.output();
  EXPECT_NE(read_text(dir.path() / "out" / "report.md").find("order 2, edges 5x5"),
            std::string::npos);
  for (const auto& v : report["variants"]) {
    if (v["name"] == "pixel-gauss-edges") {
      EXPECT_EQ(v["edges"], 5);
      // The sphere's outline, one pixel wide, all round: dozens of pixels at 48 x 32.
      EXPECT_GT(v["flags"]["edges"].get<int>(), 20) << v["flags"].dump();
    } else {
      EXPECT_EQ(v["flags"]["edges"], 0) << v["name"];
    }
  }
}

struct TcpCase {
  int workers;
  bool workers_first;  ///< started before the master, on a port chosen in advance
  int tile;
};

class FarmOverTcp : public testing::TestWithParam<TcpCase> {};

// report.json's cpu_seconds is the CPU time the workers' render threads spent (issue 15), never
// more than every process of the run used (getrusage over the master and its workers). Before, it
// was each tile's wall time times its worker's threads: with more threads than cores (here 2
// workers of 4 threads on this 2-core machine) that claimed more CPU than the machine has.
TEST(Farm, CpuSecondsAreCpuTime) {
  TempDir dir;
  const fs::path job = write_long_job(dir.path());
  rusage before{};
  getrusage(RUSAGE_CHILDREN, &before);
  Process master({kMaster, "run", "--no-charts", job.string(), "--out", (dir.path() / "out").string(),
                  "--local-workers", "2", "--worker-threads", "4"},
                 dir.path() / "master.log");
  ASSERT_EQ(master.wait(120s), 0) << master.output();
  rusage after{};
  getrusage(RUSAGE_CHILDREN, &after);
  const auto seconds = [](const timeval& t) { return double(t.tv_sec) + 1e-6 * double(t.tv_usec); };
  const double used = seconds(after.ru_utime) - seconds(before.ru_utime) + seconds(after.ru_stime) -
                      seconds(before.ru_stime);
  const nlohmann::json report = read_report(dir.path() / "out");
  double cpu = 0.0;
  for (const auto& v : report["variants"]) cpu += v["timing"]["cpu_seconds"].get<double>();
  RecordProperty("cpu_seconds", std::to_string(cpu));
  RecordProperty("rusage_seconds", std::to_string(used));
  EXPECT_GT(cpu, 0.0);
  EXPECT_LE(cpu, used) << "the report claims more CPU than the run's processes used";
}

// A one-thread worker renders one tile at a time, and report.json's timeline must say so: each
// worker's render spans (start, end) on the master's clock never overlap, and each lies within its
// attempt's dispatch and receive. Placed each by half its own round trip (protocol 7), figure 8's
// Gauss frames showed 22 overlaps of up to 0.9 ms on two workers.
TEST(Farm, AOneThreadWorkersRendersNeverOverlapInTheReport) {
  TempDir dir;
  const fs::path job = write_long_job(dir.path());
  Process master({kMaster, "run", "--no-charts", job.string(), "--out",
                  (dir.path() / "out").string(), "--local-workers", "2", "--worker-threads", "1"},
                 dir.path() / "master.log");
  ASSERT_EQ(master.wait(120s), 0) << master.output();
  const nlohmann::json report = read_report(dir.path() / "out");
  std::map<std::string, std::vector<std::pair<double, double>>> spans;
  for (const auto& v : report["variants"])
    for (const auto& a : v["attempts"]) {
      if (a["state"] != "done") continue;
      const double start = a["start"].get<double>(), end = a["end"].get<double>();
      EXPECT_GE(start, a["dispatch"].get<double>()) << a.dump();
      EXPECT_LE(end, a["receive"].get<double>() + 1e-9) << a.dump();
      spans[a["worker"].get<std::string>()].emplace_back(start, end);
    }
  ASSERT_EQ(spans.size(), 2u);
  for (auto& [worker, s] : spans) {
    std::sort(s.begin(), s.end());
    std::size_t overlaps = 0;
    double worst = 0.0;
    for (std::size_t i = 1; i < s.size(); ++i)
      if (s[i - 1].second - s[i].first > 1e-9) {
        ++overlaps;
        worst = std::max(worst, s[i - 1].second - s[i].first);
      }
    EXPECT_EQ(overlaps, 0u) << worker << ": " << s.size() << " renders, the worst overlap "
                            << worst * 1e3 << " ms";
  }
}

// Issue 15, dearest first: a frame's tiles go out by their estimated cost, which the frames before
// it measured. Here only the middle tile of 3 x 3 holds the sphere (512 evaluations a pixel), so
// the second frame sends it first; in tile order it would go fifth.
TEST(Farm, TilesGoOutDearestFirst) {
  TempDir dir;
  const fs::path job = dir.path() / "dear.toml";
  std::ofstream(job) << R"([job]
name = "dear"
width = 48
height = 48
tile = 16
[camera]
eye = [0.0, 0.0, 5.0]
look_at = [0.0, 0.0, 0.0]
view = [0.8, 0.8]
[texture.stone]
kind = "marble"
[[object]]
shape = "sphere"
radius = 0.5
texture = "stone"
[[variant]]
name = "first"
mode = "gauss"
order = 8
[[variant]]
name = "second"
mode = "gauss"
order = 8
)";
  // With a tile a message (--lease-tiles 1), and with leases: a lease may take the rest of the
  // first frame at once, and the next frame's first lease may then go out before the dear tile's
  // cost has come back; from the moment it has, the dear tile goes first.
  for (const char* lease : {"1", "16"}) {
    SCOPED_TRACE(std::string("--lease-tiles ") + lease);
    const fs::path out = dir.path() / (std::string("out-") + lease);
    Process master({kMaster, "run", "--no-charts", job.string(), "--out", out.string(),
                    "--local-workers", "1", "--lease-tiles", lease},
                   dir.path() / "master.log");
    ASSERT_EQ(master.wait(60s), 0) << master.output();
    const nlohmann::json report = read_report(out);
    // The first to go out after `after` (seconds since the run began): a lease's tiles share a
    // dispatch time, so the master's dispatch order (the attempt's "sequence") tells them apart.
    const auto first_dispatched = [&](std::size_t frame, double after) {
      int tile = -1;
      long earliest = -1;
      for (const auto& a : report["variants"][frame]["attempts"])
        if (a["dispatch"].get<double>() >= after &&
            (earliest < 0 || a["sequence"].get<long>() < earliest)) {
          earliest = a["sequence"].get<long>();
          tile = a["tile"].get<int>();
        }
      return tile;
    };
    // The first frame knows nothing yet: tile order. The dear tile is the middle one.
    EXPECT_EQ(first_dispatched(0, 0.0), 0);
    const nlohmann::json& dear = report["variants"][0]["attempts"][4];
    ASSERT_EQ(dear["tile"], 4);
    EXPECT_GT(dear["evaluations"].get<long>(), 0);
    if (std::string(lease) == "1") {
      EXPECT_EQ(first_dispatched(1, 0.0), 4);
    }
    EXPECT_EQ(first_dispatched(1, dear["receive"].get<double>()), 4);
    // No lease is larger than its bound.
    std::map<long, int> sizes;
    for (const auto& frame : report["variants"])
      for (const auto& a : frame["attempts"]) ++sizes[a["lease"].get<long>()];
    for (const auto& [id, size] : sizes) EXPECT_LE(size, std::stoi(lease)) << "lease " << id;
    expect_single_process_pixels(job, out);
  }
}


TEST_P(FarmOverTcp, RemoteWorkersMatchSingleProcessRender) {
  const TcpCase c = GetParam();
  TempDir dir;
  const fs::path job = write_job(dir.path(), c.tile);
  const fs::path endpoint_file = dir.path() / "endpoint";
  std::vector<std::unique_ptr<Process>> workers;
  const auto start_workers = [&](const std::string& endpoint) {
    for (int i = 0; i < c.workers; ++i)
      workers.push_back(
          std::make_unique<Process>(std::vector<std::string>{kWorker, "--connect", endpoint,
                                                             "--threads", std::to_string(1 + i)},
                                    dir.path() / ("worker" + std::to_string(i) + ".log")));
  };
  std::string bind = "tcp://127.0.0.1:*";
  if (c.workers_first) {
    bind = free_loopback_endpoint();
    start_workers(bind);
    std::this_thread::sleep_for(200ms);  // let them be up and knocking before the master is
  }
  Process master(
      {kMaster, "run", "--no-charts", job.string(), "--out", (dir.path() / "out").string(),
       "--bind", bind, "--local-workers", "0", "--endpoint-file", endpoint_file.string(),
       "--wait-for-workers", std::to_string(c.workers)},
      dir.path() / "master.log");
  const std::string endpoint = wait_for_endpoint(endpoint_file, master);
  ASSERT_FALSE(endpoint.empty()) << master.output();
  EXPECT_TRUE(endpoint.starts_with("tcp://127.0.0.1:")) << endpoint;
  if (!c.workers_first) start_workers(endpoint);

  ASSERT_EQ(master.wait(60s), 0) << master.output();
  for (auto& w : workers) {
    EXPECT_EQ(w->wait(10s), 0) << w->output();
    EXPECT_NE(w->output().find("the master said goodbye"), std::string::npos) << w->output();
  }
  expect_single_process_pixels(job, dir.path() / "out");
  // Every worker rendered a share: none of them is listed with no tiles.
  const nlohmann::json report = read_report(dir.path() / "out");
  EXPECT_EQ(report["farm"]["workers"].size(), static_cast<std::size_t>(c.workers));
  EXPECT_EQ(idle_workers(report), 0u) << report["farm"].dump(1);
}

INSTANTIATE_TEST_SUITE_P(WorkerCounts, FarmOverTcp,
                         testing::Values(TcpCase{1, false, 16}, TcpCase{2, false, 8},
                                         TcpCase{3, false, 13}, TcpCase{1, true, 16},
                                         TcpCase{2, true, 13}, TcpCase{3, true, 8}),
                         [](const testing::TestParamInfo<TcpCase>& param_info) {
                           return std::to_string(param_info.param.workers) + "Workers" +
                                  (param_info.param.workers_first ? "BeforeMaster"
                                                                  : "AfterMaster") +
                                  "Tile" + std::to_string(param_info.param.tile);
                         });

// The test plays a worker by hand: it sends the master garbage, takes tiles up to its credit and
// then goes silent; a real worker must end up with those tiles and the image must be whole.
TEST(Farm, MasterDropsGarbageAndRedispatchesASilentWorkersTiles) {
  TempDir dir;
  const fs::path job_path = write_job(dir.path(), 16, /*reference=*/false);
  const fs::path endpoint_file = dir.path() / "endpoint";
  Process master({kMaster, "run", "--no-charts", job_path.string(), "--out",
                  (dir.path() / "out").string(), "--bind", "tcp://127.0.0.1:*", "--local-workers",
                  "0", "--endpoint-file", endpoint_file.string()},
                 dir.path() / "master.log");
  const std::string endpoint = wait_for_endpoint(endpoint_file, master);
  ASSERT_FALSE(endpoint.empty()) << master.output();

  zmq::context_t context;
  zmq::socket_t fake(context, zmq::socket_type::dealer);
  fake.set(zmq::sockopt::linger, 0);
  fake.connect(endpoint);
  const auto send = [&](const std::string& bytes) { fake.send(zmq::buffer(bytes)); };
  send("not msgpack at all");
  msgpack::sbuffer other_version;
  msgpack::packer<msgpack::sbuffer>(other_version).pack_array(2).pack(kProtocolVersion + 1).pack(5);
  send(std::string(other_version.data(), other_version.size()));
  std::array<zmq::const_buffer, 2> two = {zmq::str_buffer("a"), zmq::str_buffer("b")};
  zmq::send_multipart(fake, two);
  const std::string ready = encode(Ready{"fake:1", "fake", 1});
  send(encode(Heartbeat{}));  // before READY: not on the farm, dropped
  send(ready.substr(0, ready.size() - 1));
  send(ready);

  // Credit: a worker of one thread holds at most two tiles, however long it keeps them.
  int tiles = 0;
  bool job_seen = false;
  std::optional<AttemptId> held;
  const auto until = Clock::now() + 1500ms;
  while (Clock::now() < until) {
    zmq::pollitem_t item{fake.handle(), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, 100ms);
    zmq::message_t frame;
    while (fake.recv(frame, zmq::recv_flags::dontwait)) {
      std::vector<std::string_view> parts;
      std::string error;
      ASSERT_TRUE(split_frame(frame.to_string_view(), parts, error)) << error;
      for (const std::string_view part : parts) {
        const std::optional<Message> m = decode(part, error);
        ASSERT_TRUE(m.has_value()) << error;
        if (std::holds_alternative<JobText>(*m)) job_seen = true;
        if (const auto* t = std::get_if<TileRequest>(&*m)) {
          EXPECT_TRUE(job_seen) << "a tile before the job";
          ++tiles;
          held = t->id;
        }
      }
    }
    send(encode(Heartbeat{}));
  }
  EXPECT_TRUE(job_seen);
  EXPECT_EQ(tiles, 2);
  ASSERT_TRUE(held);
  // A result for a tile it does not hold, and one whose pixels do not fit its rectangle.
  TileResult wrong;
  wrong.id = *held;
  wrong.id.attempt += 7;
  wrong.tile = TileBuffer(Rect{0, 0, 16, 16});
  send(encode(wrong));
  std::string garbled = encode(wrong);
  garbled.resize(garbled.size() / 2);
  send(garbled);

  // Silence from here on; a real worker joins and gets every tile, the two held ones included.
  Process worker({kWorker, "--connect", endpoint, "--threads", "2"}, dir.path() / "worker.log");
  ASSERT_EQ(master.wait(60s), 0) << master.output();
  EXPECT_EQ(worker.wait(10s), 0) << worker.output();
  expect_single_process_pixels(job_path, dir.path() / "out");
  const nlohmann::json report = read_report(dir.path() / "out");
  EXPECT_EQ(attempts_in_state(report, "lost"), 2u) << report.dump(1);
  EXPECT_EQ(attempts_in_state(report, "done"), 12u) << report.dump(1);
  for (const auto& frame : report["variants"])
    for (const auto& attempt : frame["attempts"])
      EXPECT_EQ(attempt["state"] == "lost", attempt["worker"] == "fake:1") << attempt.dump();
  const std::string log = master.output();
  EXPECT_NE(log.find("silent"), std::string::npos) << log;
  EXPECT_GE(count(log, "dropped"), 5u) << log;
}

// The test plays the master: the worker must render what it is sent, drop garbage, keep its
// credit's worth of tiles, and say goodbye on SIGTERM.
TEST(Farm, WorkerRendersForAnyMasterAndSaysGoodbyeOnSigterm) {
  TempDir dir;
  const fs::path job_path = write_job(dir.path(), 16, /*reference=*/false);
  const Job job = load_job(job_path.string());
  zmq::context_t context;
  zmq::socket_t router(context, zmq::socket_type::router);
  router.set(zmq::sockopt::linger, 0);
  router.bind("tcp://127.0.0.1:*");
  Process worker({kWorker, "--connect", router.get(zmq::sockopt::last_endpoint), "--threads", "2"},
                 dir.path() / "worker.log");

  // One ZeroMQ message may carry several protocol messages (a batch of results): the one frame
  // after the identity holds them back to back.
  std::deque<Message> received;
  const auto receive = [&](std::chrono::milliseconds timeout) -> std::optional<Message> {
    zmq::pollitem_t item{router.handle(), 0, ZMQ_POLLIN, 0};
    const auto until = Clock::now() + timeout;
    while (Clock::now() < until) {
      while (!received.empty()) {
        Message m = std::move(received.front());
        received.pop_front();
        if (!std::holds_alternative<Heartbeat>(m)) return m;
      }
      zmq::poll(&item, 1, 50ms);
      std::vector<zmq::message_t> parts;
      if (!zmq::recv_multipart(router, std::back_inserter(parts), zmq::recv_flags::dontwait))
        continue;
      EXPECT_EQ(parts.size(), 2u);
      std::vector<std::string_view> messages;
      std::string error;
      EXPECT_TRUE(split_frame(parts.back().to_string_view(), messages, error)) << error;
      EXPECT_LE(messages.size(), kMaxMessagesPerFrame);
      for (const std::string_view bytes : messages) {
        std::optional<Message> m = decode(bytes, error);
        EXPECT_TRUE(m.has_value()) << error;
        if (m) received.push_back(std::move(*m));
      }
    }
    return std::nullopt;
  };

  std::string identity;
  {
    zmq::pollitem_t item{router.handle(), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, 10s);
    std::vector<zmq::message_t> parts;
    ASSERT_TRUE(zmq::recv_multipart(router, std::back_inserter(parts)));
    ASSERT_EQ(parts.size(), 2u);
    identity = parts[0].to_string();
    std::string error;
    const std::optional<Message> m = decode(parts[1].to_string_view(), error);
    ASSERT_TRUE(m && std::holds_alternative<Ready>(*m)) << error;
    EXPECT_EQ(std::get<Ready>(*m).threads, 2u);
  }
  const auto send = [&](const std::string& bytes) {
    std::array<zmq::const_buffer, 2> parts = {zmq::buffer(identity), zmq::buffer(bytes)};
    zmq::send_multipart(router, parts);
  };
  send("garbage the worker must drop");
  send(encode(JobText{job_hash(job.source), job.source}));
  const std::vector<Rect> tiles = split_into_tiles(job.width, job.height, job.tile);
  const Renderer renderer(job);
  for (std::uint32_t t = 0; t < 3; ++t)
    send(encode(TileRequest{{job_hash(job.source), 1, t, 0}, tiles[t]}));
  for (int n = 0; n < 3; ++n) {
    const std::optional<Message> m = receive(10s);
    ASSERT_TRUE(m && std::holds_alternative<TileResult>(*m));
    const TileResult& r = std::get<TileResult>(*m);
    ASSERT_LT(r.id.tile, 3u);
    EXPECT_EQ(r.id.variant, 1u);
    const TileBuffer expected = renderer.render(job.variants[1], tiles[r.id.tile]);
    ASSERT_EQ(r.tile.rect, expected.rect);
    EXPECT_EQ(std::memcmp(r.tile.rgb.data(), expected.rgb.data(), expected.rgb.size() * 4), 0);
    EXPECT_EQ(r.tile.evals, expected.evals);
    EXPECT_GE(r.hold_seconds, r.wait_seconds + r.tile.seconds);
  }
  kill(worker.pid(), SIGTERM);
  const std::optional<Message> bye = receive(5s);
  ASSERT_TRUE(bye && std::holds_alternative<Goodbye>(*bye));
  EXPECT_EQ(worker.wait(5s), 0) << worker.output();
}

// The worker's Paranoid Pirate side: its master falls silent, so it reconnects (after its back-off)
// and says READY again to whatever master now holds the endpoint.
TEST(Farm, WorkerReconnectsToARestartedMaster) {
  TempDir dir;
  const std::string endpoint = free_loopback_endpoint();
  zmq::context_t context;
  const auto wait_for_ready = [&](zmq::socket_t& router) -> std::pair<std::string, Ready> {
    const auto until = Clock::now() + 15s;
    while (Clock::now() < until) {
      zmq::pollitem_t item{router.handle(), 0, ZMQ_POLLIN, 0};
      zmq::poll(&item, 1, 100ms);
      std::vector<zmq::message_t> parts;
      while (zmq::recv_multipart(router, std::back_inserter(parts), zmq::recv_flags::dontwait)) {
        std::string error;
        const std::optional<Message> m = decode(parts.back().to_string_view(), error);
        if (m && std::holds_alternative<Ready>(*m))
          return {parts.front().to_string(), std::get<Ready>(*m)};
        parts.clear();
      }
    }
    return {};
  };
  const auto send = [](zmq::socket_t& router, const std::string& identity, const Message& m) {
    const std::string bytes = encode(m);
    std::array<zmq::const_buffer, 2> parts = {zmq::buffer(identity), zmq::buffer(bytes)};
    zmq::send_multipart(router, parts);
  };

  std::string label;
  Process worker({kWorker, "--connect", endpoint, "--threads", "1"}, dir.path() / "worker.log");
  {
    zmq::socket_t first(context, zmq::socket_type::router);
    first.set(zmq::sockopt::linger, 0);
    first.bind(endpoint);
    const auto [identity, ready] = wait_for_ready(first);
    ASSERT_FALSE(identity.empty()) << worker.output();
    label = ready.worker;
    send(first, identity, Heartbeat{});  // the worker has now heard a master
    // A master that stays connected but falls silent: past the silence limit the worker closes
    // the connection and opens a new one (after its back-off), saying READY on it.
    const auto [again, ready_again] = wait_for_ready(first);
    ASSERT_FALSE(again.empty()) << worker.output();
    EXPECT_NE(again, identity);
    EXPECT_EQ(ready_again.worker, label);
    EXPECT_NE(worker.output().find("reconnecting"), std::string::npos) << worker.output();
    send(first, again, Heartbeat{});
  }
  // The first master is gone; a second one takes its endpoint.
  zmq::socket_t second(context, zmq::socket_type::router);
  second.set(zmq::sockopt::linger, 0);
  // ZeroMQ closes the first listener on its I/O thread, a moment later.
  for (int tries = 0;; ++tries) {
    try {
      second.bind(endpoint);
      break;
    } catch (const zmq::error_t& e) {
      ASSERT_TRUE(e.num() == EADDRINUSE && tries < 200) << e.what();
      std::this_thread::sleep_for(10ms);
    }
  }
  // A master that went away (its connection dropped) and a new one on the same endpoint: the
  // worker says READY as soon as the new connection's handshake is done, well inside the
  // silence limit (a restarted service resumes in a fraction of a second).
  const auto bound = Clock::now();
  const auto [identity, ready] = wait_for_ready(second);
  ASSERT_FALSE(identity.empty()) << worker.output();
  EXPECT_EQ(ready.worker, label);
  EXPECT_LT(Clock::now() - bound, 2s);
  EXPECT_NE(worker.output().find("saying READY again"), std::string::npos) << worker.output();
  send(second, identity, Goodbye{"test done"});
  EXPECT_EQ(worker.wait(5s), 0) << worker.output();
}

TEST(Farm, CheckValidatesAndBadJobsExitWithTwo) {
  TempDir dir;
  const fs::path good = write_job(dir.path(), 16);
  Process ok({kMaster, "check", good.string()}, dir.path() / "ok.log");
  EXPECT_EQ(ok.wait(20s), 0) << ok.output();
  EXPECT_NE(ok.output().find("valid"), std::string::npos) << ok.output();

  const fs::path bad = dir.path() / "bad.toml";
  std::ofstream(bad) << "[job]\nname = \"bad\"\nwidth = -3\n";
  Process refused({kMaster, "check", bad.string()}, dir.path() / "bad.log");
  EXPECT_EQ(refused.wait(20s), 2);
  EXPECT_NE(refused.output().find("bad.toml"), std::string::npos) << refused.output();

  Process missing({kMaster, "run", "--no-charts", (dir.path() / "absent.toml").string(), "--out",
                   (dir.path() / "out").string()},
                  dir.path() / "missing.log");
  EXPECT_EQ(missing.wait(20s), 2) << missing.output();
  EXPECT_FALSE(fs::exists(dir.path() / "out"));
}

TEST(Farm, HostsOnTheirOwnNetworksMatchSingleProcessRender) {
  Hosts hosts;
  if (!hosts.refusal().empty())
    GTEST_SKIP() << "the kernel refuses network namespaces: " << hosts.refusal();
  ASSERT_TRUE(hosts.failure().empty()) << hosts.failure();
  TempDir dir;
  const fs::path job = write_job(dir.path(), 8);
  const std::string endpoint = "tcp://" + Hosts::address(0) + ":5555";
  // Beyond loopback the master wants keys.
  const std::string keys = make_keys(dir.path(), {"master", "worker1", "worker2"}).string();
  // One worker host starts before the master, the other after it.
  Process first({"ip", "netns", "exec", hosts.ns("worker1"), kWorker, "--connect", endpoint,
                 "--threads", "1", "--curve", keys, "--key", "worker1"},
                dir.path() / "worker1.log");
  Process master({"ip", "netns", "exec", hosts.ns("master"), kMaster, "run", "--no-charts",
                  job.string(), "--out", (dir.path() / "out").string(), "--bind", endpoint,
                  "--local-workers", "0", "--wait-for-workers", "2", "--curve", keys},
                 dir.path() / "master.log");
  std::this_thread::sleep_for(300ms);
  Process second({"ip", "netns", "exec", hosts.ns("worker2"), kWorker, "--connect", endpoint,
                  "--threads", "2", "--curve", keys, "--key", "worker2"},
                 dir.path() / "worker2.log");
  ASSERT_EQ(master.wait(60s), 0) << master.output();
  EXPECT_EQ(first.wait(10s), 0) << first.output();
  EXPECT_EQ(second.wait(10s), 0) << second.output();
  expect_single_process_pixels(job, dir.path() / "out");
  const nlohmann::json report = read_report(dir.path() / "out");
  EXPECT_EQ(report["farm"]["endpoint"], endpoint);
  EXPECT_EQ(report["farm"]["workers"].size(), 2u);
  EXPECT_EQ(idle_workers(report), 0u) << "a host rendered nothing: " << report["farm"].dump(1);
}

}  // namespace
}  // namespace solidfarm
