// Issue 12, files, jobs and reports: each promise of docs/security.md's "Hardening: files, jobs
// and reports" held by the real executables. The job's geometry and names are held by the corpus
// (tests/jobs/bad-*.toml, job_test and cli_test); the writers' full-disk checks by image_test.
//
// Each test failed on the code before issue 12 (measured against a build of commit 1b11672): the
// comment on each says how.
#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include "core/job/job.h"
#include "core/render/camera.h"
#include "core/render/image.h"
#include "core/render/render.h"
#include "tests/farm_harness.h"

namespace solidfarm {
namespace {

using namespace farm_harness;

// The executable under test: the build's, or another build's (to check a test against old code).
std::string master() {
  const char* other = std::getenv("SOLIDFARM_TEST_MASTER");
  return other ? other : kMaster;
}

Process start(const std::vector<std::string>& args, const fs::path& log) {
  std::vector<std::string> argv = {master()};
  argv.insert(argv.end(), args.begin(), args.end());
  return Process(argv, log);
}

// Runs the master to its end within `timeout`; -1 when it had to be killed.
int run_master(const std::vector<std::string>& args, const fs::path& log,
               std::chrono::milliseconds timeout = 60s) {
  Process p = start(args, log);
  return p.wait(timeout);
}

// A process is gone once it no longer exists or is a zombie nobody reaped yet.
bool gone(pid_t pid) {
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(stat)), std::istreambuf_iterator<char>());
  if (text.empty()) return true;
  const std::size_t close = text.rfind(')');
  return close != std::string::npos && close + 2 < text.size() && text[close + 2] == 'Z';
}

bool wait_until_gone(pid_t pid, std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  while (!gone(pid)) {
    if (Clock::now() > until) return false;
    std::this_thread::sleep_for(10ms);
  }
  return true;
}

// A stand-in for charts.py (SOLIDFARM_CHARTS): writes its pid where the test says, then sleeps,
// so that the master is held in its report stage.
fs::path write_sleeping_charts(const fs::path& dir) {
  const fs::path script = dir / "sleeping_charts.py";
  std::ofstream(script) << "import os, sys, time\n"
                           "open(os.environ['SLEEPING_CHARTS_PID'] + '.partial', 'w')"
                           ".write(str(os.getpid()))\n"
                           "os.rename(os.environ['SLEEPING_CHARTS_PID'] + '.partial', "
                           "os.environ['SLEEPING_CHARTS_PID'])\n"
                           "time.sleep(60)\n";
  return script;
}

pid_t wait_for_pid_file(const fs::path& file, std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  while (!fs::exists(file)) {
    if (Clock::now() > until) return -1;
    std::this_thread::sleep_for(10ms);
  }
  return static_cast<pid_t>(std::stol(read_text(file)));
}

// Environment for the processes a test starts, put back afterwards.
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const std::string& value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = old;
    ::setenv(name, value.c_str(), 1);
  }
  ~ScopedEnv() {
    if (old_)
      ::setenv(name_, old_->c_str(), 1);
    else
      ::unsetenv(name_);
  }

 private:
  const char* name_;
  std::optional<std::string> old_;
};

// ---------------------------------------------------------------------------------------------
// Item 1: every number of a job is hostile. Each geometric input in turn takes each of a list of
// extreme values; a job the parser accepts must render (point sampling and 3-point Gauss, 8 x 6)
// to finite pixels, with finite unit camera rays, and without Embree's assertions (which abort
// the process, and this test with it). Before: eye = [1e308, 0, 0], look_at = [5e-324, 0, 0],
// up = [1e-320, 0, 0] and their siblings were accepted, and Embree aborted every worker (measured
// with 1b11672's parser and renderer: "Assertion `all(valid, ray.valid())' failed"); a plane
// normal of [1e308, 1e308, 0] and distance = 1e200 rendered all-zero frames.

constexpr double kHostile[] = {1e308, -1e308, 1e200,  1e10,   1e9,     -1e9, 1e-9,
                               1e-10, 1e-200, 1e-320, 5e-324, -5e-324, 0.0,  1.0};

std::string toml_number(double x) {
  return fmt::format("{:.17g}", x) +
         (std::isfinite(x) && x == std::floor(x) && std::abs(x) < 1e15 ? ".0" : "");
}

// The tiny job with one line of its text replaced (KEY = VALUE in TABLE, added if absent).
std::string hostile_job(const std::string& table, const std::string& line) {
  std::string camera = "eye = [0.0, 0.5, 4.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\n";
  std::string sphere = "shape = \"sphere\"\nradius = 1.0\ncenter = [0.0, 0.0, 0.0]\n";
  std::string plane = "shape = \"plane\"\nnormal = [0.0, 1.0, 0.0]\ncenter = [0.0, -1.0, 0.0]\n";
  std::string box = "shape = \"box\"\nsize = [0.5, 0.5, 0.5]\ncenter = [1.0, 0.0, 0.0]\n";
  std::string texture = "kind = \"marble\"\n";
  std::string light = "direction = [-1.0, -2.0, -1.5]\n";
  // Figure 6's boxes drawn over the plane, whose far footprints are the widest.
  std::string kernel_view = "width = 4\nheight = 3\nobject = 1\n";
  std::string* target = table == "camera"        ? &camera
                        : table == "kernel_view" ? &kernel_view
                        : table == "sphere"      ? &sphere
                        : table == "plane"       ? &plane
                        : table == "box"         ? &box
                        : table == "light"       ? &light
                                                 : &texture;
  const std::string key = line.substr(0, line.find(' '));
  const std::size_t at = target->find(key + " = ");
  if (at == std::string::npos)
    *target += line + "\n";
  else
    target->replace(at, target->find('\n', at) - at, line);
  return "[job]\nwidth = 8\nheight = 6\ntile = 8\n[camera]\n" + camera + "[light]\n" + light +
         "[texture.stone]\n" + texture + "[[object]]\ntexture = \"stone\"\n" + sphere +
         "[[object]]\ntexture = \"stone\"\n" + plane + "[[object]]\ntexture = \"stone\"\n" + box +
         "[[variant]]\nname = \"point\"\n[[variant]]\nname = \"gauss\"\nmode = \"gauss\"\n" +
         "[kernel_view]\n" + kernel_view;
}

TEST(HardeningGeometry, EveryAcceptedHostileJobRendersFinitePixels) {
  struct Slot {
    const char* table;
    const char* format;  // {} is the hostile number
  };
  const Slot slots[] = {{"camera", "eye = [{}, 0.0, 0.0]"},
                        {"camera", "look_at = [{}, 0.0, 0.0]"},
                        {"camera", "look_at = [0.0, 0.5, {}]"},
                        {"camera", "up = [{}, 0.0, 0.0]"},
                        {"camera", "up = [{0}, {0}, {0}]"},
                        {"camera", "view = [{}, 0.6]"},
                        {"camera", "view = [{0}, {0}]"},
                        {"camera", "distance = {}"},
                        {"sphere", "radius = {}"},
                        {"sphere", "center = [0.0, {}, 0.0]"},
                        {"sphere", "rotation = [{}, 0.0, 0.0]"},
                        {"plane", "normal = [{0}, {0}, 0.0]"},
                        {"plane", "normal = [0.0, {}, 0.0]"},
                        {"plane", "center = [0.0, {}, 0.0]"},
                        {"box", "size = [{}, 1.0, 1.0]"},
                        {"box", "center = [{}, 0.0, 0.0]"},
                        {"box", "rotation = [0.0, {}, 0.0]"},
                        {"light", "direction = [{}, 0.0, 0.0]"},
                        {"light", "direction = [{0}, {0}, {0}]"},
                        {"texture", "scale = {}"},
                        {"texture", "offset = [{}, 0.0, 0.0]"},
                        {"texture", "frequency = {}"},
                        {"texture", "amplitude = {}"},
                        {"kernel_view", "spread = {}"},
                        {"kernel_view", "depth = {}"},
                        {"kernel_view", "shrink = {}"}};
  int accepted = 0, refused = 0;
  for (const Slot& slot : slots) {
    for (const double x : kHostile) {
      const std::string line = fmt::format(fmt::runtime(slot.format), toml_number(x));
      const std::string text = hostile_job(slot.table, line);
      Job job;
      try {
        job = parse_job(text, "hostile.toml");
      } catch (const JobError&) {
        ++refused;
        continue;
      }
      ++accepted;
      SCOPED_TRACE(line);
      const Camera camera(job.camera, job.width, job.height);
      for (double y : {0.5, 5.5})
        for (double px : {0.5, 7.5}) {
          const Ray ray = camera.ray(px, y);
          ASSERT_TRUE(is_finite(ray.direction) && std::abs(length(ray.direction) - 1.0) < 1e-6);
        }
      const Renderer renderer(job);
      for (const VariantParams& v : job.variants) {
        const TileBuffer frame = renderer.render(v, Rect{0, 0, job.width, job.height});
        for (float c : frame.rgb) ASSERT_TRUE(std::isfinite(c)) << v.name;
      }
    }
  }
  // The list holds both: ordinary values the parser takes, extreme ones it refuses.
  EXPECT_GT(accepted, 100);
  EXPECT_GT(refused, 100);
}

// ---------------------------------------------------------------------------------------------
// Item 3: the job file is read as a bounded regular file.

// Before: ifstream opened the folder and read nothing: "the job has no [[object]]".
TEST(HardeningJobFile, ADirectoryIsSaidToBeOne) {
  TempDir tmp;
  const int status = run_master({"check", tmp.path().string()}, tmp.path() / "log");
  EXPECT_EQ(status, 2);
  EXPECT_NE(read_text(tmp.path() / "log").find(tmp.path().string() + ": is a directory"),
            std::string::npos)
      << read_text(tmp.path() / "log");
}

// Before: ifstream's open blocked for ever on a FIFO without a writer.
TEST(HardeningJobFile, AFifoIsRefusedWithoutWaitingForAWriter) {
  TempDir tmp;
  const fs::path fifo = tmp.path() / "job.toml";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const int status = run_master({"check", fifo.string()}, tmp.path() / "log", 10s);
  EXPECT_EQ(status, 2);
  EXPECT_NE(read_text(tmp.path() / "log").find("is a FIFO"), std::string::npos);
}

// Before: `check /dev/zero` read until its 4 MiB check could look, 2.1 GB later.
TEST(HardeningJobFile, ADeviceIsRefusedUnread) {
  TempDir tmp;
  const int status = run_master({"check", "/dev/zero"}, tmp.path() / "log", 10s);
  EXPECT_EQ(status, 2);
  EXPECT_NE(read_text(tmp.path() / "log").find("/dev/zero: is a character device"),
            std::string::npos);
}

// A 1 GiB (sparse) job file: at most the limit and one byte are read, so the process stays small.
// Before: the whole file was read into memory twice (a stringstream and its copy), 2 GiB.
TEST(HardeningJobFile, AnOversizedFileIsReadOnlyToTheLimit) {
  TempDir tmp;
  const fs::path job = tmp.path() / "huge.toml";
  { std::ofstream(job) << "# a comment, then a gigabyte of it\n"; }
  fs::resize_file(job, std::uintmax_t{1} << 30);
  const fs::path log = tmp.path() / "log";
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, STDOUT_FILENO);
    ::dup2(fd, STDERR_FILENO);
    const std::string binary = master();
    ::execl(binary.c_str(), binary.c_str(), "check", job.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  int status = 0;
  rusage usage{};
  ASSERT_EQ(::wait4(pid, &status, 0, &usage), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 2);
  EXPECT_NE(read_text(log).find("larger than " + std::to_string(kMaxJobFileBytes) + " bytes"),
            std::string::npos)
      << read_text(log);
  // ru_maxrss is in KiB: far below the file's 1 GiB.
  EXPECT_LT(usage.ru_maxrss, 128 * 1024);
}

// Not a regression (toml++ already said so, and this passes on the old code): a job file that is
// not UTF-8 is an error at its position, exit 2.
TEST(HardeningJobFile, NonUtf8IsAnErrorAtItsPosition) {
  TempDir tmp;
  const fs::path job = tmp.path() / "latin1.toml";
  std::ofstream(job) << "[texture.stone]\nkind = \"marbl\xe9\"\n";
  EXPECT_EQ(run_master({"check", job.string()}, tmp.path() / "log"), 2);
  EXPECT_NE(read_text(tmp.path() / "log").find(job.string() + ":2:"), std::string::npos)
      << read_text(tmp.path() / "log");
}

// ---------------------------------------------------------------------------------------------
// Item 2: `check` states what a run will cost.

// Before: check printed only the tiles a frame.
TEST(HardeningCheck, PrintsTheRunsTilesCheckpointsAndMemory) {
  TempDir tmp;
  const fs::path job = write_job(tmp.path(), 16);
  ASSERT_EQ(run_master({"check", job.string()}, tmp.path() / "log"), 0);
  const std::string out = read_text(tmp.path() / "log");
  // 48 x 32 in tiles of 16: 3 x 2 = 6 tiles, and three frames (two variants and the reference).
  EXPECT_NE(out.find("3 frames x 6 tiles = 18 tiles"), std::string::npos) << out;
  EXPECT_NE(out.find("tiles.log: 18 records"), std::string::npos) << out;
  EXPECT_NE(out.find("master memory"), std::string::npos) << out;
}

// A whole 16 Mi-pixel frame of adaptive pixels at the largest budget: valid, but days of work.
// Before: no estimate and no warning (and a budget of 2^63-1 was accepted).
TEST(HardeningCheck, WarnsOfARunThatMayTakeDays) {
  TempDir tmp;
  const fs::path job = tmp.path() / "days.toml";
  std::ofstream(job) << "[job]\nwidth = 4096\nheight = 4096\ntile = 64\n"
                        "[texture.stone]\nkind = \"marble\"\n"
                        "[[object]]\ntexture = \"stone\"\n"
                        "[[variant]]\nname = \"a\"\nmode = \"adaptive\"\nbudget = 1048576\n";
  ASSERT_EQ(run_master({"check", job.string()}, tmp.path() / "log"), 0);
  const std::string out = read_text(tmp.path() / "log");
  EXPECT_NE(out.find("warning: the run may take up to"), std::string::npos) << out;
  EXPECT_NE(out.find("core-hours"), std::string::npos) << out;
}

// ---------------------------------------------------------------------------------------------
// Item 4: DIR/tiles holds checkpoints only, and one run a folder.

// Before: a fresh run removed DIR/tiles recursively, the user's file with it.
TEST(HardeningOut, ATilesFolderHoldingOtherFilesIsRefusedAndKept) {
  TempDir tmp;
  const fs::path out = tmp.path() / "out";
  fs::create_directories(out / "tiles");
  std::ofstream(out / "tiles" / "notes.txt") << "mine\n";
  const int status = run_master({"run", write_job(tmp.path(), 16).string(), "--out", out.string(),
                                 "--local-workers", "1", "--no-charts"},
                                tmp.path() / "log");
  EXPECT_EQ(status, 1);
  const std::string log = read_text(tmp.path() / "log");
  EXPECT_NE(log.find("\"notes.txt\", which is not a checkpoint"), std::string::npos) << log;
  EXPECT_EQ(read_text(out / "tiles" / "notes.txt"), "mine\n");
}

// A checkpoint-named leftover is the run's own: a fresh run replaces it and succeeds (the log, and
// the tile files of builds before it). (Kept behaviour, not a regression: the old code removed
// everything, these files with the rest.)
TEST(HardeningOut, ItsOwnCheckpointsAreRemovedByAFreshRun) {
  TempDir tmp;
  const fs::path out = tmp.path() / "out";
  fs::create_directories(out / "tiles");
  std::ofstream(out / "tiles" / "v0-t999.result") << "stale";
  std::ofstream(out / "tiles" / "v1-t0.result.partial") << "torn";
  std::ofstream(out / "tiles" / "tiles.log") << "a stale log of another run";
  ASSERT_EQ(run_master({"run", write_job(tmp.path(), 16).string(), "--out", out.string(),
                        "--local-workers", "1", "--no-charts"},
                       tmp.path() / "log"),
            0)
      << read_text(tmp.path() / "log");
  EXPECT_FALSE(fs::exists(out / "tiles" / "v0-t999.result"));
  EXPECT_FALSE(fs::exists(out / "tiles" / "v1-t0.result.partial"));
  // The log was started afresh: its format's magic, then this run's records.
  EXPECT_TRUE(read_text(out / "tiles" / "tiles.log").starts_with("SFTLOG1\n"));
}

// The first master waits for remote workers that never come, holding DIR; a second run into the
// same DIR is refused and names the first's pid. Before: the second ran, and the two mixed their
// tiles in DIR/tiles.
TEST(HardeningOut, ASecondRunIntoOneFolderIsRefusedNamingTheHolder) {
  TempDir tmp;
  const fs::path out = tmp.path() / "out";
  const fs::path job = write_job(tmp.path(), 16);
  Process first = start({"run", job.string(), "--out", out.string(), "--bind",
                         free_loopback_endpoint(), "--local-workers", "0", "--no-charts"},
                        tmp.path() / "first.log");
  // The folder is locked before the farm binds; wait for the farm's first line.
  const auto until = Clock::now() + 20s;
  while (!fs::exists(out / "tiles") && Clock::now() < until && first.wait(0ms) < 0)
    std::this_thread::sleep_for(10ms);
  ASSERT_TRUE(fs::exists(out / "tiles")) << first.output();
  const int status = run_master(
      {"run", job.string(), "--out", out.string(), "--local-workers", "1", "--no-charts"},
      tmp.path() / "second.log", 30s);
  const std::string log = read_text(tmp.path() / "second.log");
  EXPECT_EQ(status, 1) << log;
  EXPECT_NE(log.find("is in use by another run (pid " + std::to_string(first.pid())),
            std::string::npos)
      << log;
  // `report DIR` rewrites DIR's report: refused too while the run holds it.
  EXPECT_EQ(run_master({"report", out.string()}, tmp.path() / "report.log", 30s), 1);
  EXPECT_NE(read_text(tmp.path() / "report.log")
                .find("is in use by another run (pid " + std::to_string(first.pid())),
            std::string::npos)
      << read_text(tmp.path() / "report.log");
  ::kill(first.pid(), SIGTERM);
  EXPECT_GE(first.wait(20s), 0);
}

// ---------------------------------------------------------------------------------------------
// Item 5: a report.json from elsewhere is untrusted.

// A finished run of the tiny job without charts, for the report tests to edit.
fs::path finished_run(const TempDir& tmp) {
  const fs::path out = tmp.path() / "deep" / "er" / "run";
  const int status = run_master({"run", write_job(tmp.path(), 16).string(), "--out", out.string(),
                                 "--local-workers", "1", "--no-charts"},
                                tmp.path() / "run.log");
  EXPECT_EQ(status, 0) << read_text(tmp.path() / "run.log");
  return out;
}

// Before: `report DIR` wrote DIR/maps/../../../X.evaluations.f32, outside DIR.
TEST(HardeningReport, AVariantNameThatLeavesTheFolderIsRefused) {
  TempDir tmp;
  const fs::path out = finished_run(tmp);
  nlohmann::json report = read_report(out);
  report["variants"][0]["name"] = "../../../X";
  std::ofstream(out / "report.json") << report.dump(2);
  const int status = run_master({"report", out.string()}, tmp.path() / "log");
  EXPECT_EQ(status, 1);
  const std::string log = read_text(tmp.path() / "log");
  EXPECT_NE(log.find("variants[0] name must be 1 to 64 letters"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(out / "maps" / "../../../X.evaluations.f32"));
  EXPECT_FALSE(fs::exists(tmp.path() / "X.evaluations.f32"));
}

// The same rule as the job parser's: a reserved name, and an image outside DIR.
TEST(HardeningReport, ReservedNamesAndImagePathsAreRefused) {
  TempDir tmp;
  const fs::path out = finished_run(tmp);
  const nlohmann::json full = read_report(out);
  nlohmann::json report = full;
  report["variants"][0]["name"] = "contact_sheet";
  std::ofstream(out / "report.json") << report.dump(2);
  EXPECT_EQ(run_master({"report", out.string()}, tmp.path() / "log"), 1);
  EXPECT_NE(read_text(tmp.path() / "log").find("\"contact_sheet\" is reserved"), std::string::npos)
      << read_text(tmp.path() / "log");
  report = full;
  report["variants"][1]["image"] = "/etc/passwd";
  std::ofstream(out / "report.json") << report.dump(2);
  EXPECT_EQ(run_master({"report", out.string()}, tmp.path() / "log2"), 1);
  EXPECT_NE(read_text(tmp.path() / "log2").find("variants[1] image must be"), std::string::npos)
      << read_text(tmp.path() / "log2");
}

// A report.json that holds only what a frame needs (its name and mode): every other figure reads
// as n/a, and the charts draw what they can. Before: charts.py's KeyError on the missing "job"
// cost the whole report (exit 1), and nlohmann's const operator[] on the missing members (farm,
// timing, wall_seconds, ...) was undefined behaviour, which valgrind saw read out of bounds;
// report_fuzz holds that promise on any input.
TEST(HardeningReport, MissingMembersReadAsNa) {
  TempDir tmp;
  const fs::path out = finished_run(tmp);
  const nlohmann::json full = read_report(out);
  nlohmann::json bare = {{"variants", nlohmann::json::array()}};
  for (const auto& v : full["variants"])
    bare["variants"].push_back({{"name", v["name"]}, {"mode", v["mode"]}});
  std::ofstream(out / "report.json") << bare.dump(2);
  ASSERT_EQ(run_master({"report", out.string()}, tmp.path() / "log"), 0)
      << read_text(tmp.path() / "log");
  const std::string md = read_text(out / "report.md");
  EXPECT_NE(md.find("| point | point | n/a | n/a |"), std::string::npos) << md;
  EXPECT_TRUE(fs::exists(out / "report.csv"));
}

// ---------------------------------------------------------------------------------------------
// Item 7: keygen writes through no planted file.

// Before: keygen opened NAME.secret.partial with ofstream, following the symlink, and wrote the
// secret into the file it pointed at.
TEST(HardeningKeygen, APlantedSymlinkIsRefusedAndNotWrittenThrough) {
  TempDir tmp;
  const fs::path keys = tmp.path() / "keys";
  fs::create_directories(keys);
  const fs::path victim = tmp.path() / "victim";
  std::ofstream(victim) << "untouched\n";
  fs::create_symlink(victim, keys / "worker.secret.partial");
  const int status = run_master({"keygen", keys.string(), "worker"}, tmp.path() / "log");
  EXPECT_EQ(status, 1);
  EXPECT_NE(read_text(tmp.path() / "log").find("worker.secret.partial"), std::string::npos);
  EXPECT_EQ(read_text(victim), "untouched\n");
  EXPECT_FALSE(fs::exists(keys / "worker.secret"));
}

// Every key file has its mode: 0600 for a secret, 0644 for a public key and the allow-list's
// copy; no temporary file is left. (Kept behaviour, which passes on the old code too: it set the
// modes with fs::permissions after creating the file; now open() creates it with them.)
TEST(HardeningKeygen, KeyFilesHaveTheirModes) {
  TempDir tmp;
  const fs::path keys = tmp.path() / "keys";
  ASSERT_EQ(run_master({"keygen", keys.string(), "master", "worker"}, tmp.path() / "log"), 0)
      << read_text(tmp.path() / "log");
  const auto mode = [](const fs::path& p) {
    struct stat s {};
    ::lstat(p.c_str(), &s);
    return s.st_mode & 0777;
  };
  EXPECT_EQ(mode(keys / "master.secret"), 0600u);
  EXPECT_EQ(mode(keys / "worker.secret"), 0600u);
  EXPECT_EQ(mode(keys / "worker.public"), 0644u);
  EXPECT_EQ(mode(keys / "allowed" / "worker.public"), 0644u);
  EXPECT_EQ(read_text(keys / "allowed" / "worker.public"), read_text(keys / "worker.public"));
  EXPECT_TRUE(files_ending(keys, ".partial").empty());
  EXPECT_TRUE(files_ending(keys / "allowed", ".partial").empty());
}

// ---------------------------------------------------------------------------------------------
// Item 8: many variants, and charts that fail.

// 2800 frames, far past the 2703 rows at which chart_time's single figure (0.22 inch a row at 110
// dpi) passed matplotlib's 2^16 pixels: a synthetic report.json over 4 x 4 frames, rebuilt by
// `report DIR`. Before: matplotlib refused the figure, and the run exited 1 with no report.md.
TEST(HardeningCharts, AReportOfManyVariantsHasItsTablesAndPagedCharts) {
  TempDir tmp;
  const fs::path dir = tmp.path() / "many";
  fs::create_directories(dir);
  constexpr int kFrames = 2800;
  TileBuffer frame(Rect{0, 0, 4, 4});
  std::fill(frame.rgb.begin(), frame.rgb.end(), 0.5f);
  std::fill(frame.evals.begin(), frame.evals.end(), 1u);
  nlohmann::json report = {{"version", 1},
                           {"job", {{"name", "many"}, {"width", 4}, {"height", 4}, {"tile", 4}}},
                           {"farm", {{"wall_seconds", 1.0}, {"workers", nlohmann::json::array()}}},
                           {"variants", nlohmann::json::array()}};
  for (int i = 0; i < kFrames; ++i) {
    const std::string name = fmt::format("v{}", i);
    write_exr((dir / (name + ".exr")).string(), frame, {});
    report["variants"].push_back({{"name", name},
                                  {"mode", "point"},
                                  {"wall_seconds", 0.01},
                                  {"render_seconds", 0.01},
                                  {"timing", {{"cpu_seconds", 0.01}}}});
  }
  std::ofstream(dir / "report.json") << report.dump();
  ASSERT_EQ(run_master({"report", dir.string()}, tmp.path() / "log", 300s), 0)
      << read_text(tmp.path() / "log");
  EXPECT_TRUE(fs::exists(dir / "report.md"));
  EXPECT_TRUE(fs::exists(dir / "report.csv"));
  // 200 frames a page (charts.py): 14 pages.
  EXPECT_TRUE(fs::exists(dir / "chart_time.png"));
  EXPECT_TRUE(fs::exists(dir / "chart_time_14.png"));
  EXPECT_FALSE(fs::exists(dir / "chart_time_15.png"));
  EXPECT_NE(read_text(dir / "report.md").find("chart_time_14.png"), std::string::npos);
}

// A chart script that fails costs no table: report.md, .csv and .json are written and the run
// exits 0 with a warning. Before: "... failed: the charts are missing", exit 1, no report.md.
TEST(HardeningCharts, AFailedChartIsAWarning) {
  TempDir tmp;
  const fs::path script = tmp.path() / "failing_charts.py";
  std::ofstream(script) << "import sys\nsys.exit('no charts today')\n";
  const ScopedEnv charts("SOLIDFARM_CHARTS", script.string());
  const fs::path out = tmp.path() / "out";
  ASSERT_EQ(run_master({"run", write_job(tmp.path(), 16).string(), "--out", out.string(),
                        "--local-workers", "1"},
                       tmp.path() / "log"),
            0)
      << read_text(tmp.path() / "log");
  const std::string log = read_text(tmp.path() / "log");
  EXPECT_NE(log.find("the charts:"), std::string::npos) << log;
  EXPECT_NE(log.find("failed"), std::string::npos) << log;
  for (const char* file : {"report.md", "report.csv", "report.json"})
    EXPECT_TRUE(fs::exists(out / file)) << file;
  EXPECT_NE(read_text(out / "report.md").find("No charts were drawn"), std::string::npos);
}

// ---------------------------------------------------------------------------------------------
// Item 9: the report stage stops on SIGTERM, and its chart process ends with the master.

// Before: the master waited for the chart process whatever the signal (60 s here).
TEST(HardeningSignals, SigtermDuringTheReportStopsTheRun) {
  TempDir tmp;
  const fs::path pid_file = tmp.path() / "charts.pid";
  const ScopedEnv charts("SOLIDFARM_CHARTS", write_sleeping_charts(tmp.path()).string());
  const ScopedEnv where("SLEEPING_CHARTS_PID", pid_file.string());
  const fs::path out = tmp.path() / "out";
  Process run = start(
      {"run", write_job(tmp.path(), 16).string(), "--out", out.string(), "--local-workers", "1"},
      tmp.path() / "log");
  const pid_t chart = wait_for_pid_file(pid_file, 60s);
  ASSERT_GT(chart, 0) << run.output();
  ::kill(run.pid(), SIGTERM);
  const int status = run.wait(10s);
  EXPECT_EQ(status, 1) << run.output();
  EXPECT_NE(run.output().find("stopped by a signal while drawing the charts"), std::string::npos)
      << run.output();
  EXPECT_TRUE(wait_until_gone(chart, 5s));
  // The tables were written before the charts began.
  EXPECT_TRUE(fs::exists(out / "report.md"));
}

// Before: posix_spawn gave the chart process no tie to the master, and it outlived a SIGKILL.
TEST(HardeningSignals, TheChartProcessEndsWithAKilledMaster) {
  TempDir tmp;
  const fs::path pid_file = tmp.path() / "charts.pid";
  const ScopedEnv charts("SOLIDFARM_CHARTS", write_sleeping_charts(tmp.path()).string());
  const ScopedEnv where("SLEEPING_CHARTS_PID", pid_file.string());
  Process run = start({"run", write_job(tmp.path(), 16).string(), "--out",
                       (tmp.path() / "out").string(), "--local-workers", "1"},
                      tmp.path() / "log");
  const pid_t chart = wait_for_pid_file(pid_file, 60s);
  ASSERT_GT(chart, 0) << run.output();
  ::kill(run.pid(), SIGKILL);
  run.wait(10s);
  EXPECT_TRUE(wait_until_gone(chart, 5s));
  if (!gone(chart)) ::kill(chart, SIGKILL);
}

}  // namespace
}  // namespace solidfarm
