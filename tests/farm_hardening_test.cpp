// Issue 12's farm half, with real processes and sockets on loopback: no peer may stall the job,
// forge an identity or evict a worker; results and checkpoints are checked before they are
// believed; the network's silence is not a fault of the tiles; every refusal says why. Each test
// failed on the farm before these fixes (the comment above it says how).
#include <signal.h>
#include <sys/stat.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <deque>
#include <map>
#include <cmath>
#include <functional>
#include <limits>
#include <thread>

#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "master/dispatcher.h"  // kInitialCredit, kMaxFailures
#include "tests/farm_harness.h"
#include "tests/tile_log.h"  // the test plants damaged records

namespace solidfarm {
namespace {

using namespace farm_harness;

// A peer that speaks the protocol and does what `on_tile` says with each tile it is sent; it
// heartbeats like a worker, so only what it does with tiles can tell it from one.
struct FakeWorker {
  zmq::context_t context;
  zmq::socket_t socket{context, zmq::socket_type::dealer};
  std::size_t tiles = 0;
  std::optional<Goodbye> goodbye;

  FakeWorker(const std::string& endpoint, const Ready& ready, const fs::path& keys = {},
             const std::string& key = {}) {
    // What it sent last (a failure report, a goodbye) must leave before the socket closes.
    socket.set(zmq::sockopt::linger, 1000);
    if (!keys.empty()) {
      socket.set(zmq::sockopt::curve_serverkey, read_text(keys / "master.public").substr(0, 40));
      socket.set(zmq::sockopt::curve_publickey, read_text(keys / (key + ".public")).substr(0, 40));
      socket.set(zmq::sockopt::curve_secretkey, read_text(keys / (key + ".secret")).substr(0, 40));
    }
    socket.connect(endpoint);
    socket.send(zmq::buffer(encode(ready)));
  }
  void send(const Message& m) { socket.send(zmq::buffer(encode(m)), zmq::send_flags::dontwait); }
  // Serves for `span` or until a goodbye.
  void serve(std::chrono::milliseconds span, const std::function<void(const TileRequest&)>& on_tile) {
    const auto until = Clock::now() + span;
    auto beat = Clock::now();
    while (Clock::now() < until && !goodbye) {
      zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
      zmq::poll(&item, 1, 50ms);
      zmq::message_t frame;
      while (socket.recv(frame, zmq::recv_flags::dontwait)) {
        for (const Message& m : messages_in(frame.to_string_view())) {
          if (const auto* bye = std::get_if<Goodbye>(&m)) goodbye = *bye;
          if (const auto* tile = std::get_if<TileRequest>(&m)) {
            ++tiles;
            if (on_tile) on_tile(*tile);
          }
        }
      }
      if (Clock::now() - beat > 500ms) {
        send(Heartbeat{});
        beat = Clock::now();
      }
    }
  }
};

std::size_t workers_in(const nlohmann::json& report) { return report["farm"]["workers"].size(); }

// The result a real worker would send for `tile`: its pixels as the renderer makes them.
TileResult rendered(const Renderer& renderer, const Job& job, const TileRequest& tile) {
  TileResult r;
  r.id = tile.id;
  r.tile = renderer.render(job.variants[tile.id.variant], tile.rect);
  return r;
}

// Before: the peer's credit was its claimed threads + 1, so it took all 24 of 24 tiles... here,
// every tile of the long job, and the master waited for it forever.
TEST(FarmHardening, APeerThatHeartbeatsButNeverAnswersStallsNothing) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  FakeWorker hoarder(farm.endpoint, Ready{"hoarder", "fake", kMaxWorkerThreads});
  hoarder.serve(300ms, nullptr);  // it joins first and takes what it is given
  Process& real = farm.add_worker(2);
  std::thread keep_beating([&] { hoarder.serve(40s, nullptr); });
  const int status = farm.master->wait(40s);
  keep_beating.join();
  ASSERT_EQ(status, 0) << farm.master->output();
  EXPECT_EQ(real.wait(10s), 0) << real.output();
  // Credit is the master's to give: two tiles before the peer has returned anything.
  EXPECT_LE(hoarder.tiles, kInitialCredit);
  EXPECT_NE(farm.master->output().find("passed its deadline"), std::string::npos);
  expect_single_process_pixels(farm.job, farm.out());
}

// Before: any result of the right rectangle was assembled, NaN and all (exit 0).
TEST(FarmHardening, ResultsWithImpossiblePixelsAreRejectedAndTheirSenderBlocklisted) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  FakeWorker liar(farm.endpoint, Ready{"liar", "fake", 1});
  std::size_t sent = 0;
  liar.serve(10s, [&](const TileRequest& tile) {
    TileResult r;
    r.id = tile.id;
    r.tile = TileBuffer(tile.rect);
    // One garbage value a result, each of another kind.
    if (sent % 3 == 0) r.tile.rgb[0] = std::numeric_limits<float>::quiet_NaN();
    if (sent % 3 == 1) r.tile.evals[0] = 5;  // neither point's 1 nor Gauss-3's 27
    if (sent % 3 == 2) r.tile.flags[0] = 0x80;
    ++sent;
    liar.send(r);
  });
  ASSERT_TRUE(liar.goodbye.has_value()) << farm.master->output();
  EXPECT_TRUE(liar.goodbye->refused);
  EXPECT_NE(liar.goodbye->reason.find("blocklisted"), std::string::npos) << liar.goodbye->reason;
  EXPECT_EQ(sent, static_cast<std::size_t>(kMaxFailures));
  // The job is not failed by a liar: a real worker finishes it, bit for bit.
  Process& real = farm.add_worker(2);
  ASSERT_EQ(farm.master->wait(60s), 0) << farm.master->output();
  EXPECT_EQ(real.wait(10s), 0) << real.output();
  expect_single_process_pixels(farm.job, farm.out());
  const nlohmann::json report = read_report(farm.out());
  std::size_t rejected = 0;
  for (const auto& v : report["variants"])
    for (const auto& a : v["attempts"]) rejected += a["state"] == "rejected";
  EXPECT_EQ(rejected, static_cast<std::size_t>(kMaxFailures));
}

// Before: a READY bearing a live worker's label replaced it ("reconnected as a new connection"):
// its tiles were taken from it and its results dropped. Two workers that call themselves the same
// (containers both named vm:1) knocked each other off the same way.
TEST(FarmHardening, ALabelIsNotAnIdentity) {
  LoopbackFarm farm(2);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  Process& real = farm.add_worker(1);
  ASSERT_TRUE(wait_for_log(*farm.master, "joined", 1, 10s)) << farm.master->output();
  char host[256] = {};
  gethostname(host, sizeof host - 1);
  const std::string label = std::string(host) + ":" + std::to_string(real.pid());
  FakeWorker impostor(farm.endpoint, Ready{label, host, 1});
  // It answers nothing, until the master's goodbye: its tiles pass their deadline and go to the
  // real worker, which keeps its place throughout.
  impostor.serve(40s, nullptr);
  ASSERT_EQ(farm.master->wait(30s), 0) << farm.master->output();
  EXPECT_EQ(real.wait(10s), 0) << real.output();
  EXPECT_EQ(farm.master->output().find("reconnected"), std::string::npos) << farm.master->output();
  const nlohmann::json report = read_report(farm.out());
  ASSERT_EQ(workers_in(report), 2u);
  // Both call themselves the same; the master names them by their connections.
  EXPECT_EQ(report["farm"]["workers"][0]["id"], report["farm"]["workers"][1]["id"]);
  EXPECT_NE(report["farm"]["workers"][0]["peer"], report["farm"]["workers"][1]["peer"]);
  for (const auto& w : report["farm"]["workers"])
    if (w["peer"] == "connection 1") {
      EXPECT_EQ(w["farewell"], "") << w.dump();
      EXPECT_GT(w["tiles"].get<int>(), 0) << w.dump();
    }
  expect_single_process_pixels(farm.job, farm.out());
}

// Before: the embedded default listened on loopback for anyone; a local process supplied 133 of
// 160 tiles, NaN ones too. Then it served CURVE with this run's keys; now it serves a unix socket
// in a directory of its own and admits only the processes it started, by the kernel's
// credentials for each connection: a local process, root's too, is refused.
TEST(FarmHardening, TheEmbeddedDefaultAdmitsOnlyTheWorkersItStarted) {
  TempDir dir;
  const fs::path job = write_long_job(dir.path());
  Process master({kMaster, "run", "--no-charts", job.string(), "--out", (dir.path() / "out").string(),
                  "--local-workers", "1", "--endpoint-file", (dir.path() / "endpoint").string()},
                 dir.path() / "master.log");
  const std::string endpoint = wait_for_endpoint(dir.path() / "endpoint", master);
  ASSERT_FALSE(endpoint.empty()) << master.output();
  ASSERT_TRUE(endpoint.starts_with("ipc://")) << endpoint;
  const fs::path socket_dir = fs::path(endpoint.substr(6)).parent_path();
  struct stat info {};
  ASSERT_EQ(stat(socket_dir.c_str(), &info), 0) << socket_dir;
  EXPECT_EQ(info.st_mode & 0777, 0700u) << socket_dir;
  FakeWorker plain(endpoint, Ready{"rogue", "rogue", 1});
  std::size_t forged = 0;
  plain.serve(2s, [&](const TileRequest&) { ++forged; });
  EXPECT_EQ(plain.tiles, 0u);
  EXPECT_EQ(forged, 0u);
  ASSERT_EQ(master.wait(60s), 0) << master.output();
  EXPECT_NE(master.output().find("it is not a process this master started"), std::string::npos)
      << master.output();
  const nlohmann::json report = read_report(dir.path() / "out");
  ASSERT_EQ(workers_in(report), 1u) << report["farm"].dump(1);
  EXPECT_EQ(report["farm"]["workers"][0]["peer"], "process local-1");
  expect_single_process_pixels(job, dir.path() / "out");
  EXPECT_FALSE(fs::exists(socket_dir)) << socket_dir;
}

// A job that outlasts the test's three stops: the long job's sphere at 768 x 512 (4608 tiles of
// 16 x 16), about 1 s of rendering on one thread since leases (0.55 s at 576 x 384 was over
// before a third stop 200 ms after a join, and CI failed).
fs::path write_longer_job(const fs::path& dir) {
  std::string text = read_text(write_long_job(dir));
  set_key(text, "width", "768");
  set_key(text, "height", "512");
  set_key(text, "tile", "16");
  const fs::path path = dir / "longer.toml";
  std::ofstream(path) << text;
  return path;
}

// Before: a worker that fell silent while holding tiles counted a failure each time; three link
// drops blocklisted the only worker, which exited 0, and the master waited forever.
TEST(FarmHardening, SilenceIsNotAFailure) {
  LoopbackFarm farm(1, {}, write_longer_job);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  Process& worker = farm.add_worker(1);
  for (int drop = 0; drop < 3; ++drop) {
    ASSERT_TRUE(wait_for_log(*farm.master, "joined", static_cast<std::size_t>(drop + 1), 20s))
        << farm.master->output();
    // The master leases tiles in the turn it logs the join: 20 ms has them in the worker's
    // hands, and spends little of the job.
    std::this_thread::sleep_for(20ms);
    kill(worker.pid(), SIGSTOP);
    ASSERT_TRUE(wait_for_log(*farm.master, "silent for", static_cast<std::size_t>(drop + 1), 10s))
        << farm.master->output();
    kill(worker.pid(), SIGCONT);
  }
  ASSERT_EQ(farm.master->wait(60s), 0) << farm.master->output();
  EXPECT_EQ(worker.wait(10s), 0) << worker.output();
  EXPECT_EQ(farm.master->output().find("blocklisted"), std::string::npos);
  expect_single_process_pixels(farm.job, farm.out());
}

// Before: a tile lost on three workers that died (SIGKILL churn) failed the whole job. Each
// "worker" here takes the first tiles and vanishes without a word, as a killed one does, so the
// same tiles are lost on all three.
TEST(FarmHardening, WorkersThatDieFailNoTile) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  for (int death = 0; death < kMaxFailures; ++death) {
    {
      FakeWorker doomed(farm.endpoint, Ready{"doomed", "fake", 1});
      doomed.serve(300ms, nullptr);
      ASSERT_EQ(doomed.tiles, kInitialCredit) << farm.master->output();
    }
    // Found gone by its silence, or by the heartbeat that cannot reach it.
    ASSERT_TRUE(wait_for_log(*farm.master, "its tiles go to others",
                             static_cast<std::size_t>(death + 1), 10s))
        << farm.master->output();
  }
  Process& survivor = farm.add_worker(2);
  ASSERT_EQ(farm.master->wait(60s), 0) << farm.master->output();
  EXPECT_EQ(survivor.wait(10s), 0) << survivor.output();
  expect_single_process_pixels(farm.job, farm.out());
}

// A tile that workers say they cannot render fails the job once kMaxFailures peers said so, with
// a message naming them; the refusal goodbye makes a real worker exit non-zero and say why.
TEST(FarmHardening, ATileNoWorkerCanRenderFailsTheJobByName) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  const Job job = load_job(farm.job.string());
  const Renderer renderer(job);
  for (int peer = 0; peer < kMaxFailures; ++peer) {
    FakeWorker failing(farm.endpoint, Ready{"failing", "fake", 1});
    bool reported = false;
    // Every other tile it renders for real: the tiles a peer that left held go out again before
    // the failed one, so a peer reaches it after those.
    failing.serve(3s, [&](const TileRequest& tile) {
      if (reported) return;
      if (tile.id.tile == 0 && tile.id.variant == 0) {
        failing.send(TileFailed{tile.id, "the renderer failed: test"});
        reported = true;
        failing.goodbye = Goodbye{"stop serving", false};
        return;
      }
      failing.send(rendered(renderer, job, tile));
    });
    ASSERT_TRUE(reported) << farm.master->output();
    failing.send(Goodbye{"leaving", false});
  }
  ASSERT_EQ(farm.master->wait(20s), 1) << farm.master->output();
  const std::string log = farm.master->output();
  EXPECT_NE(log.find("could not be rendered by 3 workers (connection 1"), std::string::npos) << log;
  EXPECT_NE(log.find("the renderer failed: test"), std::string::npos) << log;
}

TEST(FarmHardening, ARefusedWorkerExitsNonZeroAndSaysWhy) {
  zmq::context_t context;
  zmq::socket_t master(context, zmq::socket_type::router);
  master.set(zmq::sockopt::linger, 0);
  master.bind("tcp://127.0.0.1:*");
  const std::string endpoint = master.get(zmq::sockopt::last_endpoint);
  TempDir dir;
  Process worker({kWorker, "--connect", endpoint, "--threads", "1"}, dir.path() / "worker.log");
  std::vector<zmq::message_t> ready;
  zmq::pollitem_t item{master.handle(), 0, ZMQ_POLLIN, 0};
  ASSERT_EQ(zmq::poll(&item, 1, 10s), 1);
  ASSERT_TRUE(zmq::recv_multipart(master, std::back_inserter(ready)));
  const std::string bye = encode(Goodbye{"blocklisted for this job: test", true});
  std::array<zmq::const_buffer, 2> reply = {zmq::buffer(ready[0].data(), ready[0].size()),
                                            zmq::buffer(bye)};
  zmq::send_multipart(master, reply);
  EXPECT_EQ(worker.wait(10s), 1) << worker.output();
  EXPECT_NE(worker.output().find("the master refused this worker: blocklisted for this job: test"),
            std::string::npos)
      << worker.output();
}

// Before: --resume kept whatever decoded, 384 planted NaN pixels too (exit 0).
TEST(FarmHardening, ResumeChecksEveryTileRecordAndRendersAgainWhatFails) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16);
  const fs::path out = dir.path() / "out";
  const std::vector<std::string> run = {kMaster, "run", "--no-charts", job.string(), "--out",
                                        out.string(), "--local-workers", "1"};
  {
    Process first(run, dir.path() / "first.log");
    ASSERT_EQ(first.wait(60s), 0) << first.output();
  }
  const fs::path tiles = out / "tiles";
  // One record torn by a flipped byte; one whose pixels are NaN under a checksum made to match.
  bool flipped = false, planted = false;
  edit_tile_log(tiles, [&](const std::string& tile, const std::string& record) {
    if (tile == "v0-t0") {
      std::string torn = record;
      torn[torn.size() / 2] = static_cast<char>(torn[torn.size() / 2] ^ 0x5a);
      flipped = true;
      return torn;
    }
    if (tile != "v1-t1") return record;
    std::string error;
    std::optional<Message> m =
        decode(std::string_view(record).substr(kTileRecordHeaderBytes), error);
    if (!m) return record;  // then `planted` stays false and the test fails below
    TileResult r = std::get<TileResult>(*m);
    for (float& value : r.tile.rgb) value = std::numeric_limits<float>::quiet_NaN();
    planted = true;
    return tile_log_record(encode(r));
  });
  ASSERT_TRUE(flipped && planted);
  std::vector<std::string> resume = run;
  resume.push_back("--resume");
  Process second(resume, dir.path() / "second.log");
  ASSERT_EQ(second.wait(60s), 0) << second.output();
  const std::string log = second.output();
  EXPECT_NE(log.find("tiles.log: its checksum does not match"), std::string::npos) << log;
  EXPECT_NE(log.find("tiles.log (v1-t1): pixel"), std::string::npos) << log;
  EXPECT_NE(log.find("(2 records ignored)"), std::string::npos) << log;
  EXPECT_EQ(done_tiles(read_report(out)).size(), 2u);
  expect_single_process_pixels(job, out);
}

// Under CURVE the identity is the key: a blocklisted key is refused on every new connection.
TEST(FarmHardening, ABlocklistedKeyIsRefusedOnEveryConnection) {
  TempDir dir;
  const fs::path job = write_long_job(dir.path());
  const fs::path keys = make_keys(dir.path(), {"master", "liar", "worker"});
  Process master({kMaster, "run", "--no-charts", job.string(), "--out", (dir.path() / "out").string(),
                  "--bind", "tcp://127.0.0.1:*", "--local-workers", "0", "--curve", keys.string(),
                  "--endpoint-file", (dir.path() / "endpoint").string()},
                 dir.path() / "master.log");
  const std::string endpoint = wait_for_endpoint(dir.path() / "endpoint", master);
  ASSERT_FALSE(endpoint.empty()) << master.output();
  const auto lie = [&](const std::string& label) {
    FakeWorker liar(endpoint, Ready{label, "fake", 1}, keys, "liar");
    liar.serve(10s, [&](const TileRequest& tile) {
      TileResult r;
      r.id = tile.id;
      r.tile = TileBuffer(tile.rect);
      r.tile.rgb[0] = -1.0f;
      liar.send(r);
    });
    return liar.goodbye;
  };
  const std::optional<Goodbye> first = lie("liar:1");
  ASSERT_TRUE(first && first->refused) << master.output();
  // Another connection, another label, the same key: refused at READY.
  const std::optional<Goodbye> again = lie("somebody-else:2");
  ASSERT_TRUE(again && again->refused) << master.output();
  EXPECT_NE(master.output().find("refused worker somebody-else:2 (key liar)"), std::string::npos)
      << master.output();
  Process real({kWorker, "--connect", endpoint, "--threads", "2", "--curve", keys.string()},
               dir.path() / "worker.log");
  ASSERT_EQ(master.wait(60s), 0) << master.output();
  expect_single_process_pixels(job, dir.path() / "out");
}

// Before: "the job has no [[object]]"-grade messages for a port in use and an endpoint that is no
// endpoint ("garbage can be reached from other hosts").
TEST(FarmHardening, BindProblemsNameTheEndpoint) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16);
  zmq::context_t context;
  zmq::socket_t squatter(context, zmq::socket_type::router);
  squatter.bind("tcp://127.0.0.1:*");
  const std::string taken = squatter.get(zmq::sockopt::last_endpoint);
  Process in_use({kMaster, "run", "--no-charts", job.string(), "--out", (dir.path() / "a").string(),
                  "--bind", taken, "--local-workers", "0"},
                 dir.path() / "in_use.log");
  EXPECT_EQ(in_use.wait(10s), 1);
  EXPECT_NE(in_use.output().find("cannot bind " + taken), std::string::npos) << in_use.output();
  EXPECT_NE(in_use.output().find("choose another port"), std::string::npos) << in_use.output();
  Process garbage({kMaster, "run", "--no-charts", job.string(), "--out", (dir.path() / "b").string(),
                   "--bind", "garbage", "--local-workers", "0"},
                  dir.path() / "garbage.log");
  EXPECT_EQ(garbage.wait(10s), 1);
  EXPECT_NE(garbage.output().find("'garbage' is not an endpoint"), std::string::npos)
      << garbage.output();
  EXPECT_EQ(garbage.output().find("other hosts"), std::string::npos) << garbage.output();
}

// Peers of another protocol version are told so instead of being left to wait: a version 1 worker
// gets a goodbye it can read, and a worker that hears another version exits 1 saying so.
TEST(FarmHardening, PeersOfAnotherVersionAreToldSo) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  zmq::context_t context;
  zmq::socket_t old(context, zmq::socket_type::dealer);
  old.set(zmq::sockopt::linger, 0);
  old.connect(farm.endpoint);
  msgpack::sbuffer ready;
  msgpack::packer<msgpack::sbuffer> pk(ready);
  pk.pack_array(5);
  pk.pack(1);
  pk.pack(1);
  pk.pack(std::string("old:1"));
  pk.pack(std::string("old"));
  pk.pack(1);
  old.send(zmq::buffer(ready.data(), ready.size()));
  zmq::pollitem_t item{old.handle(), 0, ZMQ_POLLIN, 0};
  ASSERT_EQ(zmq::poll(&item, 1, 10s), 1) << farm.master->output();
  zmq::message_t reply;
  ASSERT_TRUE(old.recv(reply));
  const msgpack::object_handle h = msgpack::unpack(static_cast<const char*>(reply.data()), reply.size());
  ASSERT_EQ(h.get().via.array.size, 3u);
  EXPECT_EQ(h.get().via.array.ptr[0].as<int>(), 1);
  EXPECT_EQ(h.get().via.array.ptr[1].as<int>(), 6);
  EXPECT_NE(h.get().via.array.ptr[2].as<std::string>().find("update solidfarm-worker"),
            std::string::npos);

  zmq::socket_t newer(context, zmq::socket_type::router);
  newer.set(zmq::sockopt::linger, 0);
  newer.bind("tcp://127.0.0.1:*");
  Process worker({kWorker, "--connect", newer.get(zmq::sockopt::last_endpoint), "--threads", "1"},
                 farm.dir.path() / "newer-worker.log");
  std::vector<zmq::message_t> hello;
  zmq::pollitem_t from_worker{newer.handle(), 0, ZMQ_POLLIN, 0};
  ASSERT_EQ(zmq::poll(&from_worker, 1, 10s), 1);
  ASSERT_TRUE(zmq::recv_multipart(newer, std::back_inserter(hello)));
  msgpack::sbuffer future;
  msgpack::packer<msgpack::sbuffer> fk(future);
  fk.pack_array(2);
  fk.pack(kProtocolVersion + 1);
  fk.pack(5);
  std::array<zmq::const_buffer, 2> parts = {zmq::buffer(hello[0].data(), hello[0].size()),
                                            zmq::buffer(future.data(), future.size())};
  zmq::send_multipart(newer, parts);
  EXPECT_EQ(worker.wait(10s), 1) << worker.output();
  EXPECT_NE(worker.output().find("the master speaks solidfarm protocol version " +
                                 std::to_string(kProtocolVersion + 1)),
            std::string::npos)
      << worker.output();
}

// Before: a worker given the wrong master.public waited silently forever.
TEST(FarmHardening, AWorkerWithTheWrongMasterKeySaysWhatToCheck) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16);
  const fs::path keys = make_keys(dir.path(), {"master", "worker"});
  fs::create_directories(dir.path() / "other");
  const fs::path other = make_keys(dir.path() / "other", {"master"});
  // The worker's own key is allowed, but the master key it was given is another master's.
  fs::create_directories(dir.path() / "worker-keys");
  for (const char* f : {"worker.public", "worker.secret"})
    fs::copy_file(keys / f, dir.path() / "worker-keys" / f);
  fs::copy_file(other / "master.public", dir.path() / "worker-keys" / "master.public");
  Process master({kMaster, "run", "--no-charts", job.string(), "--out", (dir.path() / "out").string(),
                  "--bind", "tcp://127.0.0.1:*", "--local-workers", "0", "--curve", keys.string(),
                  "--endpoint-file", (dir.path() / "endpoint").string()},
                 dir.path() / "master.log");
  const std::string endpoint = wait_for_endpoint(dir.path() / "endpoint", master);
  ASSERT_FALSE(endpoint.empty()) << master.output();
  Process worker({kWorker, "--connect", endpoint, "--threads", "1", "--curve",
                  (dir.path() / "worker-keys").string()},
                 dir.path() / "worker.log");
  EXPECT_TRUE(wait_for_log(worker, "handshake did not complete", 1, 10s)) << worker.output();
  EXPECT_NE(worker.output().find("is " + (dir.path() / "worker-keys" / "master.public").string() +
                                 " that master's public key?"),
            std::string::npos)
      << worker.output();
}

// Before: "ETA 20 s" with no worker at all, for ever.
TEST(FarmHardening, AMasterWithNoWorkerSaysSo) {
  LoopbackFarm farm(0);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  EXPECT_TRUE(wait_for_log(*farm.master, "no worker for", 1, 15s)) << farm.master->output();
  EXPECT_NE(farm.master->output().find("waiting for workers to connect to " + farm.endpoint),
            std::string::npos)
      << farm.master->output();
}

}  // namespace
}  // namespace solidfarm

namespace solidfarm {
namespace {

using namespace farm_harness;

// Issue 15: a worker that dies in the middle of a lease (some of its tiles answered, the rest
// not) loses only the rest, which go to another worker; every tile is assembled exactly once.
TEST(FarmLeases, AWorkerThatDiesMidLeaseLosesOnlyItsUnansweredTiles) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  const Job job = load_job(farm.job.string());
  const Renderer renderer(job);
  const auto answer = [&](FakeWorker& w, const TileRequest& tile) {
    TileResult r = rendered(renderer, job, tile);
    r.tile.seconds = 1e-5;  // what it says its render took: the master sizes leases by it
    w.send(r);
  };
  std::size_t answered = 0, dropped = 0;
  {
    FakeWorker dying(farm.endpoint, Ready{"dying", "fake", 1});
    // A real worker's loop, by hand: every message's tiles are one lease. The first leases are
    // answered whole; the first of several tiles is answered in half, and the peer vanishes
    // (no goodbye: the master finds it silent).
    const auto until = Clock::now() + 30s;
    bool died = false;
    while (!died && Clock::now() < until) {
      zmq::pollitem_t item{dying.socket.handle(), 0, ZMQ_POLLIN, 0};
      zmq::poll(&item, 1, 50ms);
      std::vector<TileRequest> lease;
      zmq::message_t frame;
      if (dying.socket.recv(frame, zmq::recv_flags::dontwait))  // one frame: one lease
        for (const Message& m : messages_in(frame.to_string_view()))
          if (const auto* t = std::get_if<TileRequest>(&m)) lease.push_back(*t);
      if (lease.size() >= 4) {
        for (std::size_t i = 0; i < lease.size() / 2; ++i) answer(dying, lease[i]);
        answered += lease.size() / 2;
        dropped = lease.size() - lease.size() / 2;
        died = true;
      } else {
        for (const TileRequest& t : lease) answer(dying, t);
        answered += lease.size();
      }
      dying.send(Heartbeat{});
    }
    ASSERT_TRUE(died) << "no lease of 4 or more tiles came: " << farm.master->output();
  }
  Process& rescuer = farm.add_worker();
  ASSERT_EQ(farm.master->wait(60s), 0) << farm.master->output();
  EXPECT_EQ(rescuer.wait(10s), 0) << rescuer.output();
  expect_single_process_pixels(farm.job, farm.out());
  const nlohmann::json report = read_report(farm.out());
  std::vector<std::string> done = done_tiles(report);
  std::sort(done.begin(), done.end());
  EXPECT_EQ(std::adjacent_find(done.begin(), done.end()), done.end()) << "a tile assembled twice";
  EXPECT_EQ(done.size(), report["farm"]["tiles"].get<std::size_t>());
  // The dying peer's half-answered lease: its answered tiles done, the others lost.
  std::map<long, std::pair<int, int>> leases;  // lease -> (done, lost) of the dying peer
  for (const auto& frame : report["variants"])
    for (const auto& a : frame["attempts"]) {
      if (a["worker"] != "dying") continue;
      auto& [d, l] = leases[a["lease"].get<long>()];
      d += a["state"] == "done";
      l += a["state"] == "lost";
    }
  int partial = 0;
  for (const auto& [id, counts] : leases)
    if (counts.first > 0 && counts.second > 0) {
      ++partial;
      EXPECT_EQ(static_cast<std::size_t>(counts.second), dropped) << "lease " << id;
    }
  EXPECT_EQ(partial, 1) << report["farm"].dump(1);
  EXPECT_GT(answered, 0u);
}

// Before: a peer that said it could not render a tile was handed it straight back, round after
// round (an outside review counted 29,037 attempts in 3 s from one such peer), and with fewer than
// kMaxFailures peers on the farm the job never failed: `run` with its two local workers hung on a
// tile whose render always throws. Now the tile is not offered to that peer again, and once every
// live worker has failed it and no other joins for kUnplaceableSeconds, the job fails naming it.
TEST(FarmHardening, ATileItsOnlyWorkerCannotRenderIsNotOfferedAgainAndFailsTheJob) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  const Job job = load_job(farm.job.string());
  const Renderer renderer(job);
  FakeWorker failing(farm.endpoint, Ready{"failing", "fake", 1});
  std::size_t offered = 0;
  failing.serve(std::chrono::milliseconds(static_cast<int>(1000 * kUnplaceableSeconds)) + 8s,
                [&](const TileRequest& tile) {
                  if (tile.id.variant == 0 && tile.id.tile == 0) {
                    ++offered;
                    failing.send(TileFailed{tile.id, "the renderer failed: test"});
                    return;
                  }
                  failing.send(rendered(renderer, job, tile));  // every other tile for real
                });
  ASSERT_EQ(farm.master->wait(20s), 1) << farm.master->output();
  EXPECT_EQ(offered, 1u) << "the tile went back to the peer that failed it";
  const std::string log = farm.master->output();
  EXPECT_NE(log.find("tile 0 of frame 0 could not be rendered by any worker on the farm: "
                     "connection 1 said so"),
            std::string::npos)
      << log;
  EXPECT_NE(log.find("the renderer failed: test"), std::string::npos) << log;
}

// Before: one result whose render_seconds said 4e9 s set its variant's slowest pixel, every later
// deadline was ~1e10 s, and a peer that then kept its tiles (heartbeating, never answering) held
// them for good. Now a worker's durations are clamped to the attempt's time out on the master's
// clock, and deadlines stay bounded: the hoarded tiles pass their deadline and go to a real worker.
TEST(FarmHardening, APeerLyingAboutItsRenderTimeStretchesNoDeadline) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  const Job job = load_job(farm.job.string());
  const Renderer renderer(job);
  FakeWorker liar(farm.endpoint, Ready{"liar", "fake", 1});
  bool lied = false;
  const auto on_tile = [&](const TileRequest& tile) {
    if (lied) return;  // after one lie, it keeps every tile it is given
    TileResult r = rendered(renderer, job, tile);
    r.tile.seconds = 4e9;
    r.hold_seconds = 4e9;
    liar.send(r);
    lied = true;
  };
  liar.serve(500ms, on_tile);
  ASSERT_TRUE(lied) << farm.master->output();
  std::thread keep_beating([&] { liar.serve(50s, on_tile); });
  Process& real = farm.add_worker(2);
  const int status = farm.master->wait(50s);
  keep_beating.join();
  ASSERT_EQ(status, 0) << farm.master->output();
  EXPECT_EQ(real.wait(10s), 0) << real.output();
  EXPECT_NE(farm.master->output().find("passed its deadline"), std::string::npos);
  expect_single_process_pixels(farm.job, farm.out());
  const nlohmann::json report = read_report(farm.out());
  for (const auto& frame : report["variants"])
    for (const auto& a : frame["attempts"])
      if (a["worker"] == "liar" && a["state"] == "done") {
        EXPECT_LT(a.at("render_seconds").get<double>(), 60.0) << a.dump();
        EXPECT_LT(a.at("queue_seconds").get<double>(), 60.0) << a.dump();
      }
}

// Before: each READY after a GOODBYE on the same connection added a worker record to every job's
// dispatcher, never removed (an outside review grew a master from 17 to 143 MB in 2 s). Now the
// same connection's record comes back to life, and a new worker takes the place of a gone one
// that never held a tile: the job's report lists the peer once.
TEST(FarmHardening, ReadyAndGoodbyeInTurnGrowNoWorkerList) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  {
    FakeWorker churn(farm.endpoint, Ready{"churn", "fake", 1});
    for (int i = 0; i < 300; ++i) {
      churn.send(Goodbye{"leaving", false});
      churn.send(Ready{"churn", "fake", 1});
    }
    churn.send(Goodbye{"leaving", false});
    churn.serve(300ms, nullptr);
  }
  Process& worker = farm.add_worker(2);
  ASSERT_EQ(farm.master->wait(60s), 0) << farm.master->output();
  EXPECT_EQ(worker.wait(10s), 0) << worker.output();
  expect_single_process_pixels(farm.job, farm.out());
  EXPECT_LE(workers_in(read_report(farm.out())), 2u) << read_report(farm.out())["farm"].dump(1);
}

// Before: `cancel` reached a `run`'s one job, took it off the farm, and the run waited forever for
// a job it no longer had. A run refuses cancels and submissions alike and renders its job.
TEST(FarmHardening, ARunRefusesCancelAndSubmitAndStillFinishes) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  Process cancel({kMaster, "cancel", "1", "--to", farm.endpoint}, farm.dir.path() / "cancel.log");
  EXPECT_EQ(cancel.wait(20s), 1) << cancel.output();
  EXPECT_NE(cancel.output().find("runs one job"), std::string::npos) << cancel.output();
  Process submit({kMaster, "submit", farm.job.string(), "--to", farm.endpoint},
                 farm.dir.path() / "submit.log");
  EXPECT_EQ(submit.wait(20s), 1) << submit.output();
  EXPECT_NE(submit.output().find("runs one job"), std::string::npos) << submit.output();
  Process& worker = farm.add_worker(2);
  ASSERT_EQ(farm.master->wait(60s), 0) << farm.master->output();
  EXPECT_EQ(worker.wait(10s), 0) << worker.output();
  expect_single_process_pixels(farm.job, farm.out());
}

}  // namespace
}  // namespace solidfarm
