// The farm as a service (issue 13, docs/farm.md "The service"): a real `serve`, real workers and
// real clients over real sockets; the manager killed and started again; cancels; concurrent
// submitters; keys off loopback.
#include <gtest/gtest.h>

#include <atomic>
#include <csignal>
#include <regex>
#include <set>

#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "farm_harness.h"
#include "tile_log.h"

namespace solidfarm {
namespace {

using namespace farm_harness;

// A job of the tiny sphere under its own name (so that each has its own text and hash).
fs::path named_job(const fs::path& dir, const std::string& name, bool longer = false) {
  std::string text = read_text(longer ? write_long_job(dir) : write_job(dir, 8));
  set_key(text, "name", "\"" + name + "\"");
  const fs::path path = dir / (name + ".toml");
  std::ofstream(path) << text;
  return path;
}

// A `serve` on a loopback port of its own, with its state in dir/state.
struct Service {
  const fs::path& dir;
  std::string endpoint = free_loopback_endpoint();
  std::unique_ptr<Process> process;
  int starts = 0;

  std::vector<std::string> extra;  ///< more options for `serve`

  explicit Service(const fs::path& d, bool debug = false, std::vector<std::string> more = {})
      : dir(d), extra(std::move(more)) {
    start(debug);
  }
  void start(bool debug = false) {
    ++starts;
    std::vector<std::string> args = {"env", debug ? "SPDLOG_LEVEL=debug" : "SPDLOG_LEVEL=info",
                                     kMaster,  "serve", "--no-charts", "--state",
                                     state().string(), "--bind", endpoint};
    args.insert(args.end(), extra.begin(), extra.end());
    process = std::make_unique<Process>(
        args, dir / ("serve-" + std::to_string(starts) + ".log"));
  }
  fs::path state() const { return dir / "state"; }
  fs::path job_dir(long id) const { return state() / "jobs" / std::to_string(id); }
  std::vector<std::string> client(const std::string& verb) const {
    return {kMaster, verb, "--to", endpoint};
  }
};

// Runs a client command to its end; returns (status, output).
std::pair<int, std::string> run_client(std::vector<std::string> args, const fs::path& log,
                                       std::chrono::milliseconds timeout = 60s) {
  Process p(std::move(args), log);
  const int status = p.wait(timeout);
  return {status, p.output()};
}

long submit(const Service& s, const fs::path& job, int priority, const fs::path& log) {
  std::vector<std::string> args = s.client("submit");
  args.insert(args.end(), {job.string(), "--priority", std::to_string(priority)});
  // The service may still be binding: the client waits for its answer.
  const auto [status, out] = run_client(args, log);
  EXPECT_EQ(status, 0) << out;
  return status == 0 ? std::stol(out) : -1;
}

nlohmann::json status_of(const Service& s, const fs::path& log) {
  std::vector<std::string> args = s.client("status");
  args.push_back("--json");
  const auto [status, out] = run_client(args, log);
  EXPECT_EQ(status, 0) << out;
  return status == 0 ? nlohmann::json::parse(out) : nlohmann::json::object();
}

const nlohmann::json* job_in(const nlohmann::json& status, long id) {
  for (const auto& j : status["jobs"])
    if (j["id"] == id) return &j;
  return nullptr;
}

// The worker labels (host:pid) that rendered a job's tiles, from its report.
std::set<std::string> workers_of(const fs::path& out) {
  std::set<std::string> labels;
  const nlohmann::json report = read_report(out);
  for (const auto& frame : report["variants"])
    for (const auto& attempt : frame["attempts"])
      if (attempt["state"] == "done") labels.insert(attempt["worker"].get<std::string>());
  return labels;
}

Process start_worker(const Service& s, const fs::path& log) {
  return Process({kWorker, "--connect", s.endpoint, "--threads", "1"}, log);
}

TEST(Service, ThreeJobsInPriorityOrderOnTheSameTwoWorkers) {
  TempDir dir;
  Service service(dir.path());
  // Submitted before any worker is there, so that the priorities alone order them.
  const long low = submit(service, named_job(dir.path(), "low"), 0, dir.path() / "s1.log");
  const long high = submit(service, named_job(dir.path(), "high"), 5, dir.path() / "s2.log");
  const long middle = submit(service, named_job(dir.path(), "middle"), 1, dir.path() / "s3.log");
  ASSERT_EQ(std::set<long>({low, high, middle}).size(), 3u);
  Process w1 = start_worker(service, dir.path() / "w1.log");
  Process w2 = start_worker(service, dir.path() / "w2.log");
  for (long id : {low, high, middle}) {
    std::vector<std::string> args = service.client("wait");
    args.push_back(std::to_string(id));
    const auto [status, out] = run_client(args, dir.path() / "wait.log");
    ASSERT_EQ(status, 0) << out << service.process->output();
  }
  const nlohmann::json s = status_of(service, dir.path() / "status.log");
  const double t_high = (*job_in(s, high))["started"], t_middle = (*job_in(s, middle))["started"],
               t_low = (*job_in(s, low))["started"];
  EXPECT_LT(t_high, t_middle);
  EXPECT_LT(t_middle, t_low);
  std::set<std::string> pids = {std::to_string(w1.pid()), std::to_string(w2.pid())};
  for (const auto& [id, name] : {std::pair{low, "low"}, {high, "high"}, {middle, "middle"}}) {
    SCOPED_TRACE(name);
    expect_single_process_pixels(dir.path() / (std::string(name) + ".toml"), service.job_dir(id));
    // Every tile came from one of the same two worker processes, which stayed up throughout.
    for (const std::string& label : workers_of(service.job_dir(id))) {
      const std::string pid = label.substr(label.rfind(':') + 1);
      EXPECT_TRUE(pids.count(pid)) << label;
    }
  }
  EXPECT_EQ(w1.wait(0ms), -1) << "a worker exited between jobs: " << w1.output();
  EXPECT_EQ(w2.wait(0ms), -1) << w2.output();
  // Stopped by a signal, the service says goodbye and the workers end cleanly.
  kill(service.process->pid(), SIGTERM);
  EXPECT_EQ(service.process->wait(20s), 0) << service.process->output();
  EXPECT_EQ(w1.wait(10s), 0) << w1.output();
  EXPECT_EQ(w2.wait(10s), 0) << w2.output();
}

TEST(Service, KilledManagerResumesEveryJobAndRendersNoFinishedTileTwice) {
  TempDir dir;
  Service service(dir.path());
  const fs::path a = named_job(dir.path(), "a", /*longer=*/true);
  const long first = submit(service, a, 0, dir.path() / "s1.log");
  const long second = submit(service, named_job(dir.path(), "b"), 0, dir.path() / "s2.log");
  const long third = submit(service, named_job(dir.path(), "c"), 0, dir.path() / "s3.log");
  Process worker = start_worker(service, dir.path() / "w.log");
  // Until the first job is partly done.
  const auto until = Clock::now() + 60s;
  std::size_t on_disk = 0;
  while (Clock::now() < until) {
    on_disk = tiles_in_log(service.job_dir(first) / "tiles").size();
    if (on_disk >= 40) break;
    std::this_thread::sleep_for(5ms);
  }
  kill(service.process->pid(), SIGKILL);
  ASSERT_EQ(service.process->wait(10s), 128 + SIGKILL);
  const std::set<std::string> kept = tiles_in_log(service.job_dir(first) / "tiles");
  ASSERT_GE(kept.size(), 40u);
  ASSERT_LT(kept.size(), 768u * 3) << "the job ended before the kill: make it longer";

  service.start();
  for (long id : {first, second, third}) {
    std::vector<std::string> args = service.client("wait");
    args.push_back(std::to_string(id));
    const auto [status, out] = run_client(args, dir.path() / "wait.log", 120s);
    ASSERT_EQ(status, 0) << out << service.process->output();
  }
  // No tile whose file was on disk at the kill was dispatched by the second manager.
  const nlohmann::json report = read_report(service.job_dir(first));
  std::set<std::string> again;
  for (std::size_t v = 0; v < report["variants"].size(); ++v)
    for (const auto& attempt : report["variants"][v]["attempts"])
      again.insert(tile_name(v, attempt["tile"].get<std::size_t>()));
  std::size_t twice = 0;
  for (const std::string& name : kept) twice += again.count(name);
  EXPECT_EQ(twice, 0u) << "of " << kept.size() << " tiles kept";
  EXPECT_NE(service.process->output().find("resume: kept"), std::string::npos);
  expect_single_process_pixels(a, service.job_dir(first));
  expect_single_process_pixels(dir.path() / "b.toml", service.job_dir(second));
  expect_single_process_pixels(dir.path() / "c.toml", service.job_dir(third));
}

// A spdlog line's time of day in seconds.
double log_time(const std::string& line) {
  static const std::regex stamp(R"(\[\d{4}-\d\d-\d\d (\d\d):(\d\d):(\d\d)\.(\d{3})\])");
  std::smatch m;
  if (!std::regex_search(line, m, stamp)) return -1.0;
  return std::stoi(m[1]) * 3600.0 + std::stoi(m[2]) * 60.0 + std::stoi(m[3]) + std::stoi(m[4]) / 1e3;
}

TEST(Service, CancelStopsTheJobsTilesAtOnceAndTheNextJobStarts) {
  TempDir dir;
  Service service(dir.path(), /*debug=*/true);
  const long doomed = submit(service, named_job(dir.path(), "doomed", true), 0, dir.path() / "s1.log");
  const long next = submit(service, named_job(dir.path(), "next", true), 0, dir.path() / "s2.log");
  Process w1 = start_worker(service, dir.path() / "w1.log");
  Process w2 = start_worker(service, dir.path() / "w2.log");
  const auto until = Clock::now() + 60s;
  while (Clock::now() < until &&
         tiles_in_log(service.job_dir(doomed) / "tiles").size() < 20)
    std::this_thread::sleep_for(5ms);
  std::vector<std::string> args = service.client("cancel");
  args.push_back(std::to_string(doomed));
  const auto [status, out] = run_client(args, dir.path() / "cancel.log");
  ASSERT_EQ(status, 0) << out;
  // Cancelling it again, or an unknown job, is a clear refusal that changes nothing.
  const auto [again, again_out] = run_client(args, dir.path() / "cancel2.log");
  EXPECT_EQ(again, 1);
  EXPECT_NE(again_out.find("cancelled: nothing to cancel"), std::string::npos) << again_out;
  std::vector<std::string> wait = service.client("wait");
  wait.push_back(std::to_string(doomed));
  EXPECT_EQ(run_client(wait, dir.path() / "wait1.log").first, 1);
  wait.back() = std::to_string(next);
  ASSERT_EQ(run_client(wait, dir.path() / "wait2.log", 120s).first, 0);

  std::istringstream log(service.process->output());
  double cancelled_at = -1.0, next_first = -1.0;
  std::size_t after = 0;
  const std::string doomed_tile = "of job " + std::to_string(doomed) + " to ";
  const std::string next_tile = "of job " + std::to_string(next) + " to ";
  for (std::string line; std::getline(log, line);) {
    if (line.find("job " + std::to_string(doomed) + " (doomed) cancelled") != std::string::npos)
      cancelled_at = log_time(line);
    if (cancelled_at < 0.0) continue;
    if (line.find("dispatched tile") == std::string::npos) continue;
    if (line.find(doomed_tile) != std::string::npos) ++after;
    if (line.find(next_tile) != std::string::npos && next_first < 0.0) next_first = log_time(line);
  }
  ASSERT_GE(cancelled_at, 0.0) << service.process->output();
  EXPECT_EQ(after, 0u) << "tiles of the cancelled job went out after the cancel";
  ASSERT_GE(next_first, 0.0);
  EXPECT_LT(next_first - cancelled_at, 1.0);
  const nlohmann::json s = status_of(service, dir.path() / "status.log");
  EXPECT_EQ((*job_in(s, doomed))["state"], "cancelled");
  expect_single_process_pixels(dir.path() / "next.toml", service.job_dir(next));
}

TEST(Service, FourClientsSubmittingAtOnceLoseAndDuplicateNothing) {
  TempDir dir;
  Service service(dir.path());
  const fs::path job = named_job(dir.path(), "many");
  std::vector<std::unique_ptr<Process>> clients;
  for (int c = 0; c < 4; ++c) {
    std::string loop;
    for (int k = 0; k < 5; ++k)
      loop += kMaster + " submit " + job.string() + " --to " + service.endpoint + " && ";
    clients.push_back(std::make_unique<Process>(
        std::vector<std::string>{"sh", "-c", loop + "true"},
        dir.path() / ("client" + std::to_string(c) + ".log")));
  }
  std::multiset<long> ids;
  for (auto& c : clients) {
    ASSERT_EQ(c->wait(60s), 0) << c->output();
    std::istringstream lines(c->output());
    for (std::string line; std::getline(lines, line);) ids.insert(std::stol(line));
  }
  EXPECT_EQ(ids.size(), 20u);
  EXPECT_EQ(std::set<long>(ids.begin(), ids.end()).size(), 20u) << "an id was given twice";
  const nlohmann::json s = status_of(service, dir.path() / "status.log");
  std::set<long> listed;
  for (const auto& j : s["jobs"]) listed.insert(j["id"].get<long>());
  EXPECT_EQ(listed, std::set<long>(ids.begin(), ids.end()));
}

// What a raw peer gets for one frame it sends the service.
std::optional<Message> ask_raw(const std::string& endpoint, const std::string& frame) {
  zmq::context_t context;
  zmq::socket_t socket(context, zmq::socket_type::dealer);
  socket.set(zmq::sockopt::linger, 0);
  socket.set(zmq::sockopt::rcvtimeo, 3000);
  socket.connect(endpoint);
  socket.send(zmq::buffer(frame), zmq::send_flags::none);
  zmq::message_t reply;
  if (!socket.recv(reply)) return std::nullopt;
  std::string error;
  return decode(reply.to_string_view(), error);
}

TEST(Service, RefusesWhatItCannotRunAndChangesNothing) {
  TempDir dir;
  Service service(dir.path());
  const long kept = submit(service, named_job(dir.path(), "kept"), 0, dir.path() / "s.log");
  // A variant named to escape the job's folder: refused at parse time, by the client (exit 2,
  // with the file's line) and by the service (a client that skips its own check).
  std::string text = read_text(named_job(dir.path(), "escape"));
  text.replace(text.find("name = \"point\""), 14, "name = \"../../escape\"");
  std::ofstream(dir.path() / "escape.toml") << text;
  std::vector<std::string> args = service.client("submit");
  args.push_back((dir.path() / "escape.toml").string());
  const auto [status, out] = run_client(args, dir.path() / "escape.log");
  EXPECT_EQ(status, 2) << out;
  EXPECT_NE(out.find("escape.toml:"), std::string::npos) << out;
  const auto refused = ask_raw(service.endpoint, encode(Submit{0, text, "escape.toml"}));
  ASSERT_TRUE(refused && std::holds_alternative<Reply>(*refused));
  EXPECT_FALSE(std::get<Reply>(*refused).ok);
  EXPECT_NE(std::get<Reply>(*refused).text.find("must be"), std::string::npos)
      << std::get<Reply>(*refused).text;
  // An unknown id and an unknown verb get a clear answer.
  const auto unknown = ask_raw(service.endpoint, encode(Request{"status", 999}));
  ASSERT_TRUE(unknown && std::holds_alternative<Reply>(*unknown));
  EXPECT_EQ(std::get<Reply>(*unknown).text, "no job 999");
  const auto verb = ask_raw(service.endpoint, encode(Request{"delete", static_cast<std::uint64_t>(kept)}));
  ASSERT_TRUE(verb && std::holds_alternative<Reply>(*verb));
  EXPECT_FALSE(std::get<Reply>(*verb).ok);
  // A client given something that is not an endpoint says so.
  const auto [nowhere, nowhere_out] = run_client(
      {kMaster, "submit", (dir.path() / "kept.toml").string(), "--to", "nowhere"},
      dir.path() / "nowhere.log");
  EXPECT_EQ(nowhere, 1);
  EXPECT_NE(nowhere_out.find("cannot connect to 'nowhere'"), std::string::npos) << nowhere_out;
  // A garbled frame is dropped; the service goes on.
  EXPECT_FALSE(ask_raw(service.endpoint, "\xc1garbage"));
  // A peer of an older version (6: a READY, as such a worker says first) is told to update in a
  // goodbye of this version, which a worker since protocol 2 reads as another version's and
  // names both; before, only a version 1 peer was told.
  msgpack::sbuffer older;
  msgpack::packer<msgpack::sbuffer>(older).pack_array(5).pack(6).pack(1).pack("w").pack("h").pack(1);
  const auto told = ask_raw(service.endpoint, std::string(older.data(), older.size()));
  ASSERT_TRUE(told && std::holds_alternative<Goodbye>(*told));
  EXPECT_TRUE(std::get<Goodbye>(*told).refused);
  EXPECT_NE(std::get<Goodbye>(*told).reason.find("protocol version " +
                                                 std::to_string(kProtocolVersion)),
            std::string::npos)
      << std::get<Goodbye>(*told).reason;
  const nlohmann::json s = status_of(service, dir.path() / "status.log");
  ASSERT_EQ(s["jobs"].size(), 1u) << s.dump(1);
  EXPECT_EQ(s["jobs"][0]["id"], kept);
  EXPECT_FALSE(fs::exists(dir.path() / "escape"));
  EXPECT_FALSE(fs::exists(service.state() / "escape"));
}

// Before: a job whose frames need more of the master's memory than it has was queued, and the
// service was killed when it came on, and again at every start (an outside review: 69,360 MiB of
// frames from 8 KB of text). Now the service refuses it at submit, saying what it needs.
TEST(Service, RefusesAJobWhoseFramesPassItsMemoryBound) {
  TempDir dir;
  Service service(dir.path());
  std::string text = read_text(named_job(dir.path(), "huge"));
  set_key(text, "width", "4096");
  set_key(text, "height", "4096");
  set_key(text, "tile", "128");
  for (int i = 0; i < 20; ++i)  // 23 frames of 4096 x 4096: 6.5 GB at 17 bytes a pixel
    text += "\n[[variant]]\nname = \"p" + std::to_string(i) + "\"\nmode = \"point\"\n";
  std::ofstream(dir.path() / "huge.toml") << text;
  std::vector<std::string> args = service.client("submit");
  args.push_back((dir.path() / "huge.toml").string());
  const auto [status, out] = run_client(args, dir.path() / "huge.log");
  EXPECT_EQ(status, 1) << out;
  EXPECT_NE(out.find("MiB of the master's memory; this farm takes at most 4096 MiB"),
            std::string::npos)
      << out;
  const nlohmann::json s = status_of(service, dir.path() / "status.log");
  EXPECT_EQ(s["jobs"].size(), 0u) << s.dump(1);
}

// Before: the poll loop read messages until the socket was empty and answered every request in
// them: a client sending 32 `status` requests a message without pause kept the loop from its
// heartbeats, and the workers took the master for dead every 3 s (outside review). Now a turn
// reads at most 64 messages and answers at most 16 requests, telling the rest to ask again (the
// client does): the job goes on beside the flood, and a client's `status` still gets through.
TEST(Service, AFloodOfRequestsDoesNotStarveTheFarm) {
  TempDir dir;
  Service service(dir.path());
  const long id =
      submit(service, named_job(dir.path(), "flooded", /*longer=*/true), 0, dir.path() / "s.log");
  ASSERT_GT(id, 0);
  std::atomic<bool> stop{false};
  std::atomic<std::size_t> busy{0};
  std::thread flood([&] {
    zmq::context_t context;
    zmq::socket_t socket(context, zmq::socket_type::dealer);
    socket.set(zmq::sockopt::linger, 0);
    socket.connect(service.endpoint);
    // Each frame as many requests as a frame may hold.
    std::string frame;
    for (std::size_t n = 0; n < kMaxMessagesPerFrame; ++n) frame += encode(Request{"status", 0});
    while (!stop) {
      if (!socket.send(zmq::buffer(frame), zmq::send_flags::dontwait))
        std::this_thread::sleep_for(1ms);  // its pipe is full: the service is behind
      zmq::message_t reply;
      while (socket.recv(reply, zmq::recv_flags::dontwait)) {
        std::string error;
        const std::optional<Message> m = decode(reply.to_string_view(), error);
        if (m && std::holds_alternative<Reply>(*m) && std::get<Reply>(*m).text == kServiceBusy)
          ++busy;
      }
    }
  });
  std::this_thread::sleep_for(500ms);
  Process w1 = start_worker(service, dir.path() / "w1.log");
  Process w2 = start_worker(service, dir.path() / "w2.log");
  bool done = false;
  for (const auto until = Clock::now() + 60s; !done && Clock::now() < until;) {
    std::this_thread::sleep_for(500ms);
    const nlohmann::json s = status_of(service, dir.path() / "status.log");
    const nlohmann::json* j = job_in(s, id);
    done = j && (*j)["state"] == "done";
  }
  stop = true;
  flood.join();
  EXPECT_TRUE(done) << service.process->output();
  EXPECT_GT(busy.load(), 0u) << "the flood never reached the bound: the test measured nothing";
  EXPECT_EQ(service.process->output().find("silent for"), std::string::npos)
      << service.process->output();
  EXPECT_EQ(w1.output().find("reconnecting"), std::string::npos) << w1.output();
  EXPECT_EQ(w2.output().find("reconnecting"), std::string::npos) << w2.output();
  kill(service.process->pid(), SIGTERM);
  EXPECT_EQ(service.process->wait(20s), 0) << service.process->output();
}

// Two jobs whose frames fit --max-job-memory only one at a time: the second comes on the farm
// only when the first has written its outputs and let its frames go. Before: the bound counted
// the jobs on the farm alone, so the second came on as soon as the first's last tile was in,
// while the first's frames were still held for its images and report (a third review).
TEST(Service, AJobComesOnOnlyWhenTheFramesBeforeItAreGone) {
  TempDir dir;
  Service service(dir.path(), false, {"--max-job-memory", "2"});
  std::vector<long> ids;
  for (const std::string name : {"first", "second"}) {
    std::string text = read_text(named_job(dir.path(), name));
    set_key(text, "width", "256");  // 3 frames of 256 x 128: 1.6 MiB, two of them over 2 MiB
    set_key(text, "height", "128");
    std::ofstream(dir.path() / (name + ".toml")) << text;
    ids.push_back(submit(service, dir.path() / (name + ".toml"), 0, dir.path() / "s.log"));
  }
  Process worker = start_worker(service, dir.path() / "w.log");
  std::vector<std::string> wait = service.client("wait");
  wait.push_back(std::to_string(ids[1]));
  const auto [status, out] = run_client(wait, dir.path() / "wait.log");
  ASSERT_EQ(status, 0) << out << service.process->output();
  const std::string log = service.process->output();
  const std::size_t first_done = log.find("job " + std::to_string(ids[0]) + " (first) done:");
  const std::size_t second_on = log.find("job " + std::to_string(ids[1]) + " (second) on the farm");
  ASSERT_NE(first_done, std::string::npos) << log;
  ASSERT_NE(second_on, std::string::npos) << log;
  EXPECT_LT(first_done, second_on) << log;
  kill(service.process->pid(), SIGTERM);
  EXPECT_EQ(service.process->wait(20s), 0) << service.process->output();
}

// The master's resident memory, from /proc.
std::size_t resident_bytes(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line))
    if (line.starts_with("VmRSS:")) return std::stoul(line.substr(6)) * 1024;
  return 0;
}

// `wait --out` fetches a done job's files (the `files` request) byte for byte, a large one among
// them; and a client that asks for them and never reads makes the master hold at most its
// socket's high-water mark of chunks (64 MiB), not the files. Before: every file was read and
// queued in one turn of the loop (an outside review: a 1.5 GB file took the master from 15 to
// 830 MB and held the loop 3.5 s, long enough for its workers to take it for dead).
TEST(Service, FilesGoOutNoFasterThanTheClientReads) {
  TempDir dir;
  Service service(dir.path());
  const long id = submit(service, named_job(dir.path(), "fetched"), 0, dir.path() / "s.log");
  ASSERT_GT(id, 0);
  Process worker = start_worker(service, dir.path() / "w.log");
  std::vector<std::string> wait = service.client("wait");
  wait.push_back(std::to_string(id));
  const auto [waited, waited_out] = run_client(wait, dir.path() / "wait.log");
  ASSERT_EQ(waited, 0) << waited_out;
  // A large file beside the outputs, as a large job's EXR images would be.
  std::string big(std::size_t{300} << 20, '\0');
  for (std::size_t i = 0; i < big.size(); i += 4096) big[i] = static_cast<char>(i / 4096);
  std::ofstream(service.job_dir(id) / "big.bin", std::ios::binary) << big;
  const std::size_t before = resident_bytes(service.process->pid());
  {
    // It asks and reads nothing: its own queue holds one message, its socket's buffer 4 KiB.
    zmq::context_t context;
    zmq::socket_t idle(context, zmq::socket_type::dealer);
    idle.set(zmq::sockopt::linger, 0);
    idle.set(zmq::sockopt::rcvhwm, 1);
    idle.set(zmq::sockopt::rcvbuf, 4096);
    idle.connect(service.endpoint);
    idle.send(zmq::buffer(encode(Request{"files", static_cast<std::uint64_t>(id)})));
    std::this_thread::sleep_for(3s);
    const std::size_t during = resident_bytes(service.process->pid());
    EXPECT_LT(during, before + (std::size_t{120} << 20))
        << "before " << before << ", with a client that does not read " << during;
    // The loop goes on meanwhile: a status request is answered.
    const nlohmann::json s = status_of(service, dir.path() / "status.log");
    EXPECT_NE(job_in(s, id), nullptr);
  }
  // A client that reads gets every file whole.
  wait.insert(wait.end(), {"--out", (dir.path() / "fetched").string()});
  const auto [fetched, fetched_out] = run_client(wait, dir.path() / "fetch.log");
  ASSERT_EQ(fetched, 0) << fetched_out << service.process->output();
  EXPECT_EQ(read_text(dir.path() / "fetched" / "big.bin") == big, true);
  EXPECT_TRUE(fs::exists(dir.path() / "fetched" / "report.json"));
  kill(service.process->pid(), SIGTERM);
  EXPECT_EQ(service.process->wait(20s), 0) << service.process->output();
}

TEST(Service, OffLoopbackOnlyClientKeysMaySubmit) {
  Hosts hosts;
  if (!hosts.refusal().empty())
    GTEST_SKIP() << "the kernel refuses network namespaces: " << hosts.refusal();
  ASSERT_TRUE(hosts.failure().empty()) << hosts.failure();
  TempDir dir;
  const std::string endpoint = "tcp://" + Hosts::address(0) + ":5555";
  const fs::path keys = make_keys(dir.path(), {"master", "worker1"});
  Process clients({kMaster, "keygen", keys.string(), "alice", "--client"}, dir.path() / "kg.log");
  ASSERT_EQ(clients.wait(20s), 0) << clients.output();
  Process serve({"ip", "netns", "exec", hosts.ns("master"), kMaster, "serve", "--no-charts",
                 "--state", (dir.path() / "state").string(), "--bind", endpoint, "--curve",
                 keys.string()},
                dir.path() / "serve.log");
  const fs::path job = named_job(dir.path(), "remote");
  const auto from_host = [&](const std::vector<std::string>& extra, const std::string& log) {
    std::vector<std::string> args = {"ip",    "netns", "exec", hosts.ns("worker1"), kMaster,
                                     "submit", job.string(), "--to", endpoint, "--timeout", "5"};
    args.insert(args.end(), extra.begin(), extra.end());
    return run_client(args, dir.path() / log);
  };
  // Without a key: the CURVE handshake fails.
  const auto [none, none_out] = from_host({}, "none.log");
  EXPECT_EQ(none, 1) << none_out;
  // With a worker's key: admitted to the socket, refused as a client.
  const auto [worker, worker_out] =
      from_host({"--curve", keys.string(), "--key", "worker1"}, "worker.log");
  EXPECT_EQ(worker, 1) << worker_out;
  EXPECT_NE(worker_out.find("is a worker's key"), std::string::npos) << worker_out;
  // With a client's key: queued (the refusals above are the keys', not the network's).
  const auto [alice, alice_out] =
      from_host({"--curve", keys.string(), "--key", "alice"}, "alice.log");
  EXPECT_EQ(alice, 0) << alice_out << serve.output();
  // And a client's key cannot take tiles.
  Process thief({"ip", "netns", "exec", hosts.ns("worker2"), kWorker, "--connect", endpoint,
                 "--threads", "1", "--curve", keys.string(), "--key", "alice"},
                dir.path() / "thief.log");
  EXPECT_EQ(thief.wait(20s), 1) << thief.output();
  EXPECT_NE(thief.output().find("a client may not take tiles"), std::string::npos)
      << thief.output();
  kill(serve.pid(), SIGTERM);
  EXPECT_EQ(serve.wait(20s), 0) << serve.output();
}

}  // namespace
}  // namespace solidfarm
