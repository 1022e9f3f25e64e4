// CURVE on the farm: keys made by keygen, a ZAP allow-list that admits only known workers, and a
// master that will not serve other hosts without keys.
#include <sys/stat.h>

#include <gtest/gtest.h>

#include "core/curve/curve.h"
#include "tests/farm_harness.h"

namespace solidfarm {
namespace {

using namespace farm_harness;

TEST(Security, LibzmqHasCurve) {
  // Everything else here depends on it; Debian's libzmq5 is built with libsodium.
  EXPECT_TRUE(curve_available());
}

TEST(Security, LoopbackEndpointsAreTheOnlyOnesWithoutKeys) {
  for (const char* local :
       {"tcp://127.0.0.1:*", "tcp://127.0.0.1:5555", "tcp://127.8.9.10:1", "tcp://localhost:5555",
        "tcp://[::1]:5555", "tcp://lo:5555", "ipc:///tmp/solidfarm", "inproc://farm"})
    EXPECT_TRUE(is_loopback(local)) << local;
  for (const char* remote :
       {"tcp://*:5555", "tcp://0.0.0.0:5555", "tcp://198.18.0.1:5555", "tcp://128.0.0.1:5555",
        "tcp://eth0:5555", "tcp://[::]:5555", "tcp://127.0.0.1.example.com:5555",
        "tcp://127.0.0.256:5555", "tcp://farm.example.com:5555", "udp://127.0.0.1:5555"})
    EXPECT_FALSE(is_loopback(remote)) << remote;
}

TEST(Security, KeygenWritesKeyPairsWithPrivateSecretsAndAllowsWorkers) {
  TempDir dir;
  const fs::path keys = make_keys(dir.path(), {"master", "w1"});
  const KeyPair master = read_key_pair(keys, "master");
  const KeyPair worker = read_key_pair(keys, "w1");
  EXPECT_EQ(master.public_key.size(), 40u);
  EXPECT_NE(master.public_key, worker.public_key);
  EXPECT_EQ(read_key(keys / "allowed" / "w1.public"), worker.public_key);
  EXPECT_FALSE(fs::exists(keys / "allowed" / "master.public"));
  struct stat info {};
  ASSERT_EQ(stat((keys / "w1.secret").c_str(), &info), 0);
  EXPECT_EQ(info.st_mode & 0777, 0600u);
  // A secret is never overwritten.
  Process again({kMaster, "keygen", keys.string(), "w1"}, dir.path() / "again.log");
  EXPECT_EQ(again.wait(20s), 1) << again.output();
  EXPECT_EQ(read_key_pair(keys, "w1").secret_key, worker.secret_key);
}

TEST(Security, NonLoopbackMasterWithoutKeysRefusesToStart) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16);
  // Refused before it binds: nothing listens beyond loopback even for a moment.
  for (const char* endpoint : {"tcp://*:0", "tcp://0.0.0.0:0"}) {
    Process master({kMaster, "run", "--no-charts", job.string(), "--out",
                    (dir.path() / "out").string(), "--bind", endpoint, "--local-workers", "0"},
                   dir.path() / "master.log");
    EXPECT_EQ(master.wait(20s), 1) << master.output();
    EXPECT_NE(master.output().find("--curve"), std::string::npos) << master.output();
  }
}

TEST(Security, OnlyWorkersWithAllowedKeysGetTiles) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16);
  const fs::path keys = make_keys(dir.path(), {"master", "worker", "stranger"});
  fs::remove(keys / "allowed" / "stranger.public");
  const fs::path endpoint_file = dir.path() / "endpoint";
  Process master({kMaster, "run", "--no-charts", job.string(), "--out",
                  (dir.path() / "out").string(), "--bind", "tcp://127.0.0.1:*", "--local-workers",
                  "0", "--curve", keys.string(), "--endpoint-file", endpoint_file.string()},
                 dir.path() / "master.log");
  const std::string endpoint = wait_for_endpoint(endpoint_file, master);
  ASSERT_FALSE(endpoint.empty()) << master.output();
  // The refused come first, so that they would get the first tiles if they got any.
  Process stranger({kWorker, "--connect", endpoint, "--threads", "1", "--curve", keys.string(),
                    "--key", "stranger"},
                   dir.path() / "stranger.log");
  Process plain({kWorker, "--connect", endpoint, "--threads", "1"}, dir.path() / "plain.log");
  // A CURVE client with an unknown key reaches ZAP; one without CURVE fails the handshake first.
  ASSERT_TRUE(wait_for_log(master, "ZAP: refused", 1, 10s)) << master.output();
  std::this_thread::sleep_for(200ms);
  Process allowed({kWorker, "--connect", endpoint, "--threads", "2", "--curve", keys.string()},
                  dir.path() / "allowed.log");
  ASSERT_EQ(master.wait(60s), 0) << master.output();
  EXPECT_EQ(allowed.wait(10s), 0) << allowed.output();
  expect_single_process_pixels(job, dir.path() / "out");
  const nlohmann::json report = read_report(dir.path() / "out");
  ASSERT_EQ(report["farm"]["workers"].size(), 1u) << report["farm"].dump(1);
  EXPECT_EQ(idle_workers(report), 0u);
  // The refused never heard the master: no job, no tile, no goodbye. The one with a key that is
  // not allowed says so, naming the key to add, and exits; the one without CURVE says the
  // handshake failed and what the master may want, once, and keeps trying.
  EXPECT_EQ(stranger.wait(10s), 1) << stranger.output();
  EXPECT_EQ(stranger.output().find("goodbye"), std::string::npos) << stranger.output();
  EXPECT_NE(stranger.output().find("refused this worker's key (" +
                                   (keys / "stranger.public").string()),
            std::string::npos)
      << stranger.output();
  EXPECT_EQ(stranger.output().find("pipe is full"), std::string::npos) << stranger.output();
  EXPECT_EQ(plain.output().find("goodbye"), std::string::npos) << plain.output();
  EXPECT_EQ(count(plain.output(), "handshake did not complete"), 1u) << plain.output();
}

TEST(Security, EmbeddedWorkersJoinACurveMasterWithItsOwnKeys) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16, /*reference=*/false);
  const fs::path keys = make_keys(dir.path(), {"master", "worker"});
  Process master({kMaster, "run", "--no-charts", job.string(), "--out",
                  (dir.path() / "out").string(), "--local-workers", "2", "--curve", keys.string()},
                 dir.path() / "master.log");
  ASSERT_EQ(master.wait(60s), 0) << master.output();
  expect_single_process_pixels(job, dir.path() / "out");
  EXPECT_EQ(master.output().find("ZAP: refused"), std::string::npos) << master.output();
}

}  // namespace
}  // namespace solidfarm
