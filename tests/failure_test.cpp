// The farm under failure, with real processes and sockets: a worker killed mid-frame, a worker
// stopped and continued after its tiles were given away, a rogue peer on the master's port, a
// master killed mid-job and resumed, workers whose attempts keep failing; on loopback and across
// network namespaces. Every run that completes must match a single-process render bit for bit,
// with no tile lost and, after a resume, none rendered twice.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <set>
#include <thread>

#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "tests/farm_harness.h"
#include "tests/tile_log.h"

namespace solidfarm {
namespace {

using namespace farm_harness;

std::size_t total_tiles(const fs::path& job_path) {
  const Job job = load_job(job_path.string());
  return (job.variants.size() + (job.reference ? 1 : 0)) *
         split_into_tiles(job.width, job.height, job.tile).size();
}

// No tile lost and none done twice: each tile of each frame has exactly one done attempt.
void expect_each_tile_done_once(const nlohmann::json& report, std::size_t tiles) {
  const std::vector<std::string> done = done_tiles(report);
  const std::set<std::string> unique(done.begin(), done.end());
  EXPECT_EQ(unique.size(), done.size()) << "a tile was accepted twice";
  EXPECT_EQ(done.size(), tiles);
}

TEST(Failure, WorkerKilledMidFrameLosesNoTile) {
  LoopbackFarm farm(2);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  Process& victim = farm.add_worker();
  farm.add_worker();
  // Mid-frame: once the master has accepted a few tiles.
  ASSERT_TRUE(wait_for_log(*farm.master, "joined", 2, 10s)) << farm.master->output();
  while (tiles_in_log(farm.out() / "tiles").size() < 20 && farm.master->wait(0ms) < 0)
    std::this_thread::sleep_for(1ms);
  kill(victim.pid(), SIGKILL);
  const auto killed = Clock::now();
  ASSERT_TRUE(wait_for_log(*farm.master, "re-dispatched", 1, 10s)) << farm.master->output();
  const double seconds = std::chrono::duration<double>(Clock::now() - killed).count();
  // Paranoid Pirate's bound: dead after 3 s of silence (a refused send finds it sooner).
  EXPECT_LT(seconds, 3.5);
  RecordProperty("redispatch_seconds", std::to_string(seconds));
  ASSERT_EQ(farm.master->wait(60s), 0) << farm.master->output();
  expect_single_process_pixels(farm.job, farm.out());
  const nlohmann::json report = read_report(farm.out());
  expect_each_tile_done_once(report, total_tiles(farm.job));
  EXPECT_GE(attempts_in_state(report, "lost"), 1u);
}

TEST(Failure, StoppedWorkerContinuedAfterItsTilesWereGivenAway) {
  LoopbackFarm farm(2);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  Process& stopped = farm.add_worker();
  farm.add_worker();
  ASSERT_TRUE(wait_for_log(*farm.master, "joined", 2, 10s)) << farm.master->output();
  while (tiles_in_log(farm.out() / "tiles").size() < 20 && farm.master->wait(0ms) < 0)
    std::this_thread::sleep_for(1ms);
  kill(stopped.pid(), SIGSTOP);
  ASSERT_TRUE(wait_for_log(*farm.master, "silent for", 1, 10s)) << farm.master->output();
  // Its results of the tiles it held now come late, from a worker no longer on the farm.
  kill(stopped.pid(), SIGCONT);
  ASSERT_EQ(farm.master->wait(60s), 0) << farm.master->output();
  expect_single_process_pixels(farm.job, farm.out());
  const nlohmann::json report = read_report(farm.out());
  expect_each_tile_done_once(report, total_tiles(farm.job));
  EXPECT_GE(attempts_in_state(report, "lost"), 1u);
}

// A TCP connection that is no ZeroMQ peer at all.
int raw_connect(const std::string& endpoint) {
  const std::size_t colon = endpoint.rfind(':');
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(std::stoi(endpoint.substr(colon + 1))));
  inet_pton(AF_INET, "127.0.0.1", &address.sin_addr);
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0) {
    close(fd);
    return -1;
  }
  timeval timeout{5, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof timeout);
  setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &timeout, sizeof timeout);
  return fd;
}

// ZMTP 3.0 as a DEALER with the NULL mechanism, then one frame announcing `announced` bytes.
// Returns whether the master closed the connection before taking `sent` bytes of it.
bool master_hangs_up_on_announced_frame(const std::string& endpoint, std::uint64_t announced,
                                        std::size_t sent) {
  const int fd = raw_connect(endpoint);
  if (fd < 0) return false;
  // Time enough for the master to read what arrived and hang up, if it is going to.
  timeval wait{0, 500000};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &wait, sizeof wait);
  std::string greeting(64, '\0');
  greeting[0] = '\xff';
  greeting[9] = '\x7f';
  greeting[10] = 3;
  greeting.replace(12, 4, "NULL");
  std::string ready =
      std::string("\x05READY") + '\x0b' + "Socket-Type" + std::string(3, '\0') + '\x06' + "DEALER";
  std::string handshake = greeting + '\x04' + static_cast<char>(ready.size()) + ready;
  std::string header(1, '\x02');
  for (int shift = 56; shift >= 0; shift -= 8)
    header += static_cast<char>((announced >> shift) & 0xff);
  // The handshake first, and the master's greeting back, so that what follows is judged as a
  // frame and not as part of a greeting.
  bool closed = send(fd, handshake.data(), handshake.size(), MSG_NOSIGNAL) < 0;
  char reply[64];
  for (std::size_t got = 0; !closed && got < sizeof reply;) {
    const ssize_t n = recv(fd, reply + got, sizeof reply - got, 0);
    if (n <= 0) closed = true;
    got += n > 0 ? static_cast<std::size_t>(n) : 0;
  }
  if (!closed) closed = send(fd, header.data(), header.size(), MSG_NOSIGNAL) < 0;
  const std::string chunk(64 * 1024, 'x');
  for (std::size_t n = 0; !closed && n < sent; n += chunk.size())
    closed = send(fd, chunk.data(), std::min(chunk.size(), sent - n), MSG_NOSIGNAL) < 0;
  // EOF or a reset means it hung up; a timeout, that it is still there.
  for (char byte[256]; !closed;) {
    const ssize_t got = recv(fd, byte, sizeof byte, 0);
    if (got > 0) continue;
    closed = got == 0 || (errno != EAGAIN && errno != EWOULDBLOCK);
    break;
  }
  close(fd);
  return closed;
}

TEST(Failure, RoguePeerOnTheMastersPortChangesNothing) {
  LoopbackFarm farm(1);
  ASSERT_FALSE(farm.endpoint.empty()) << farm.master->output();
  // Bytes that are not ZeroMQ at all.
  {
    const int fd = raw_connect(farm.endpoint);
    ASSERT_GE(fd, 0);
    const std::string junk =
        "GET / HTTP/1.1\r\nHost: solidfarm\r\n\r\n" + std::string(4096, '\x7f');
    send(fd, junk.data(), junk.size(), MSG_NOSIGNAL);
    close(fd);
  }
  // A frame announced at 1 GiB: the master hangs up long before 64 MiB of it arrive, so it never
  // holds more than its job's largest frame (ZMQ_MAXMSGSIZE).
  EXPECT_TRUE(master_hangs_up_on_announced_frame(farm.endpoint, std::uint64_t{1} << 30, 64 << 20));
  // The control: the same handshake with a frame it may take keeps the connection (the frame is
  // no message and is dropped), so the hang-up above is the size bound's doing.
  EXPECT_FALSE(master_hangs_up_on_announced_frame(farm.endpoint, 1000, 1000));
  // A ZeroMQ peer: garbage, truncated and oversized messages, many frames, messages before READY.
  zmq::context_t context;
  zmq::socket_t rogue(context, zmq::socket_type::dealer);
  rogue.set(zmq::sockopt::linger, 0);
  rogue.connect(farm.endpoint);
  const auto send_frame = [&](const std::string& bytes) {
    rogue.send(zmq::buffer(bytes), zmq::send_flags::dontwait);
  };
  send_frame("\x93\x01\x05garbage");
  send_frame(encode(Heartbeat{}));
  const std::string ready = encode(Ready{"rogue:1", "rogue", 1});
  for (std::size_t n = 1; n < ready.size(); n += 3) send_frame(ready.substr(0, n));
  std::vector<zmq::const_buffer> many(50, zmq::str_buffer("frame"));
  zmq::send_multipart(rogue, many, zmq::send_flags::dontwait);
  // One frame of more messages than a frame may hold, and one whose second message is cut short,
  // each opening with a whole READY: were either not dropped whole, the rogue would join the
  // farm, and the report below would list it.
  std::string crowded = ready;
  for (std::size_t n = 0; n < kMaxMessagesPerFrame; ++n) crowded += encode(Heartbeat{});
  send_frame(crowded);
  send_frame(ready + ready.substr(0, ready.size() - 2));
  TileResult forged;
  forged.id = AttemptId{job_hash(read_text(farm.job)), 0, 0, 0};
  forged.tile = TileBuffer(Rect{0, 0, 8, 8});
  send_frame(encode(forged));                // not on the farm: dropped
  send_frame(std::string(3 << 20, '\xc1'));  // over the master's bound: it drops the connection

  farm.add_worker(2);
  ASSERT_EQ(farm.master->wait(60s), 0) << farm.master->output();
  expect_single_process_pixels(farm.job, farm.out());
  const nlohmann::json report = read_report(farm.out());
  expect_each_tile_done_once(report, total_tiles(farm.job));
  EXPECT_EQ(report["farm"]["workers"].size(), 1u) << report["farm"].dump(1);
}

// Kills the master once `at` tiles are in its log; returns the tiles the log kept.
std::set<std::string> kill_master_midway(Process& master, const fs::path& tiles, std::size_t at) {
  while (tiles_in_log(tiles).size() < at && master.wait(0ms) < 0)
    std::this_thread::sleep_for(1ms);
  kill(master.pid(), SIGKILL);
  master.wait(10s);
  return tiles_in_log(tiles);
}

TEST(Failure, MasterKilledMidJobResumesWithoutRenderingAFinishedTileAgain) {
  TempDir dir;
  const fs::path job = write_long_job(dir.path());
  const fs::path out = dir.path() / "out";
  const std::size_t tiles = total_tiles(job);
  const std::vector<std::string> run = {kMaster, "run",        "--no-charts",     job.string(),
                                        "--out", out.string(), "--local-workers", "2"};
  Process first(run, dir.path() / "first.log");
  std::set<std::string> kept = kill_master_midway(first, out / "tiles", tiles / 4);
  ASSERT_GE(kept.size(), tiles / 4) << first.output();
  ASSERT_LT(kept.size(), tiles) << "the job finished before the kill";
  // What a crash can leave besides whole tiles: a record it interrupted, at the log's end; and a
  // torn record inside (a crash cannot make one, a failing disk can). Both are rendered again,
  // and the records after the torn one are kept.
  const std::string torn = *kept.begin();
  edit_tile_log(out / "tiles", [&](const std::string& tile, const std::string& record) {
    if (tile != torn) return record;
    std::string damaged = record;
    damaged[damaged.size() - 1] = static_cast<char>(damaged[damaged.size() - 1] ^ 0x01);
    return damaged;
  });
  kept.erase(torn);
  const std::uintmax_t whole = fs::file_size(out / "tiles" / "tiles.log");
  {
    std::ofstream tail(out / "tiles" / "tiles.log", std::ios::binary | std::ios::app);
    tail << std::string(1, '\x40') << std::string(5, '\0') << "half a tile";
  }

  std::vector<std::string> resume = run;
  resume.push_back("--resume");
  Process second(resume, dir.path() / "second.log");
  ASSERT_EQ(second.wait(60s), 0) << second.output();
  EXPECT_NE(second.output().find("resume: kept " + std::to_string(kept.size())), std::string::npos)
      << second.output();
  expect_single_process_pixels(job, out);
  const std::vector<std::string> rendered = done_tiles(read_report(out));
  std::size_t twice = 0;
  for (const std::string& t : rendered) twice += kept.count(t);
  EXPECT_EQ(twice, 0u) << "tiles rendered twice after the resume";
  RecordProperty("tiles_rendered_twice", std::to_string(twice));
  EXPECT_EQ(kept.size() + rendered.size(), tiles);
  // The torn tail was cut off before the second run appended: the log reads back with no damage
  // to step over (an uncut tail would sit between the two runs' records), the one planted
  // record aside, and ends whole.
  const std::string bytes = tile_log_bytes(out / "tiles");
  std::size_t end = 0, damaged = 0, bad_checksums = 0;
  std::string error;
  for (const TileLogEntry& e : parse_tile_log(bytes, end, error)) {
    damaged += e.error.find("damaged bytes") != std::string::npos;
    bad_checksums += e.error.find("checksum") != std::string::npos;
  }
  EXPECT_TRUE(error.empty()) << error;
  EXPECT_EQ(damaged, 0u);
  EXPECT_EQ(bad_checksums, 1u);  // the torn record planted inside, kept in place
  EXPECT_EQ(end, bytes.size());
  EXPECT_GT(bytes.size(), whole);
  EXPECT_EQ(tiles_in_log(out / "tiles").size(), tiles);
  EXPECT_NE(second.output().find("a crash interrupted"), std::string::npos) << second.output();
}

// The same failures across hosts: a worker host's worker killed, the master killed and resumed
// with the workers reconnecting to it, a worker stopped and continued; the master on a
// non-loopback address with --insecure.
TEST(Failure, AcrossHostsKilledWorkerKilledMasterAndStoppedWorker) {
  Hosts hosts;
  if (!hosts.refusal().empty())
    GTEST_SKIP() << "the kernel refuses network namespaces: " << hosts.refusal();
  ASSERT_TRUE(hosts.failure().empty()) << hosts.failure();
  TempDir dir;
  const fs::path job = write_long_job(dir.path());
  const fs::path out = dir.path() / "out";
  const std::size_t tiles = total_tiles(job);
  const std::string endpoint = "tcp://" + Hosts::address(0) + ":5555";
  const auto worker = [&](const std::string& host, const std::string& name) {
    return std::make_unique<Process>(
        std::vector<std::string>{"ip", "netns", "exec", hosts.ns(host), kWorker, "--connect",
                                 endpoint, "--threads", "1"},
        dir.path() / (name + ".log"));
  };
  std::vector<std::string> run = {"ip",
                                  "netns",
                                  "exec",
                                  hosts.ns("master"),
                                  kMaster,
                                  "run",
                                  "--no-charts",
                                  job.string(),
                                  "--out",
                                  out.string(),
                                  "--bind",
                                  endpoint,
                                  "--local-workers",
                                  "0",
                                  "--insecure",
                                  "--wait-for-workers",
                                  "3"};
  auto victim = worker("worker1", "victim");
  auto steady = worker("worker1", "steady");
  auto sleeper = worker("worker2", "sleeper");
  auto victim2 = worker("worker2", "victim2");
  run.back() = "4";
  Process first(run, dir.path() / "first.log");
  ASSERT_TRUE(wait_for_log(first, "joined", 4, 15s)) << first.output();
  EXPECT_NE(first.output().find("--insecure"), std::string::npos) << first.output();
  while (tiles_in_log(out / "tiles").size() < tiles / 8 && first.wait(0ms) < 0)
    std::this_thread::sleep_for(1ms);
  // The tiles the victim held die with it and with the master: the resumed run renders them.
  kill(victim->pid(), SIGKILL);
  const std::set<std::string> kept = kill_master_midway(first, out / "tiles", tiles / 4);
  ASSERT_LT(kept.size(), tiles) << "the job finished before the kill";

  std::vector<std::string> resume = run;
  resume.back() = "3";  // the victim is gone
  resume.push_back("--resume");
  Process second(resume, dir.path() / "second.log");
  // The workers hear nothing for 3 s, reconnect and say READY to the new master.
  ASSERT_TRUE(wait_for_log(second, "joined", 3, 20s)) << second.output();
  while (tiles_in_log(out / "tiles").size() < kept.size() + 10 && second.wait(0ms) < 0)
    std::this_thread::sleep_for(1ms);
  // Both hold tiles the job cannot finish without, so both failures must be noticed.
  kill(victim2->pid(), SIGKILL);
  kill(sleeper->pid(), SIGSTOP);
  ASSERT_TRUE(wait_for_log(second, "re-dispatched", 1, 20s)) << second.output();
  ASSERT_TRUE(wait_for_log(second, "silent for", 1, 20s)) << second.output();
  kill(sleeper->pid(), SIGCONT);
  ASSERT_EQ(second.wait(60s), 0) << second.output();
  expect_single_process_pixels(job, out);
  const std::vector<std::string> rendered = done_tiles(read_report(out));
  std::size_t twice = 0;
  for (const std::string& t : rendered) twice += kept.count(t);
  EXPECT_EQ(twice, 0u);
  EXPECT_EQ(kept.size() + rendered.size(), tiles);
}

}  // namespace
}  // namespace solidfarm
