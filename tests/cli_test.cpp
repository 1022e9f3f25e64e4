// The command lines as a user meets them: every malformed job file in the corpus makes
// `solidfarm-master check` exit with status 2 and print file:line:col; help works for both
// programs.
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <string>

namespace {

namespace fs = std::filesystem;

struct Outcome {
  int status = -1;
  std::string output;  // stdout and stderr together
};

Outcome run(const std::string& command) {
  Outcome r;
  FILE* pipe = ::popen((command + " 2>&1").c_str(), "r");
  if (!pipe) return r;
  std::array<char, 4096> buffer;
  while (std::fgets(buffer.data(), buffer.size(), pipe)) r.output += buffer.data();
  const int raw = ::pclose(pipe);
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  return r;
}

const std::string kMaster = std::string(SOLIDFARM_BIN_DIR) + "/solidfarm-master";
const std::string kWorker = std::string(SOLIDFARM_BIN_DIR) + "/solidfarm-worker";

TEST(Cli, EveryMalformedJobExitsTwoWithFileLineColumn) {
  int files = 0;
  for (const auto& entry : fs::directory_iterator(fs::path(SOLIDFARM_SOURCE_DIR) / "tests/jobs")) {
    const std::string name = entry.path().filename().string();
    if (name.rfind("bad-", 0) != 0) continue;
    std::ifstream in(entry.path());
    std::string first;
    std::getline(in, first);
    std::smatch m;
    ASSERT_TRUE(std::regex_search(first, m, std::regex(R"(# expect: (\d+):(\d+))"))) << name;
    const std::string where = entry.path().string() + ":" + m[1].str() + ":" + m[2].str() + ":";
    const Outcome r = run("'" + kMaster + "' check '" + entry.path().string() + "'");
    EXPECT_EQ(r.status, 2) << name << "\n" << r.output;
    EXPECT_NE(r.output.find(where), std::string::npos) << name << ": wanted " << where << "\n"
                                                       << r.output;
    ++files;
  }
  EXPECT_GE(files, 30);
}

TEST(Cli, MissingJobFileExitsTwo) {
  const Outcome r = run("'" + kMaster + "' check /nonexistent/job.toml");
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.output.find("/nonexistent/job.toml"), std::string::npos) << r.output;
}

TEST(Cli, EveryShippedJobChecks) {
  for (const auto& entry : fs::directory_iterator(fs::path(SOLIDFARM_SOURCE_DIR) / "jobs")) {
    if (entry.path().extension() != ".toml") continue;
    const Outcome r = run("'" + kMaster + "' check '" + entry.path().string() + "'");
    EXPECT_EQ(r.status, 0) << entry.path() << "\n" << r.output;
  }
}

TEST(Cli, HelpNamesTheCommands) {
  const Outcome master = run("'" + kMaster + "' --help");
  EXPECT_EQ(master.status, 0);
  EXPECT_NE(master.output.find("run"), std::string::npos);
  EXPECT_NE(master.output.find("check"), std::string::npos);
  const Outcome worker = run("'" + kWorker + "' --help");
  EXPECT_EQ(worker.status, 0);
  EXPECT_NE(worker.output.find("--connect"), std::string::npos);
}

}  // namespace
