// Who may join the farm: CURVE keys made by keygen, a ZAP allow-list that admits only known
// workers, the embedded default's admission of its own processes by the kernel's credentials, and
// a master that will not serve other hosts without keys.
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <iterator>
#include <vector>

#include <gtest/gtest.h>
#include <zmq_addon.hpp>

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

TEST(Security, AnIpcPeersProcessIsReadOnlyFromTheFourFieldsLibzmqWrites) {
  // libzmq's address for a unix socket's peer: HOST and SO_PEERCRED's uid, gid and pid.
  const auto peer = ipc_peer_process("localhost:1000:100:4242");
  ASSERT_TRUE(peer);
  EXPECT_EQ(peer->uid, 1000u);
  EXPECT_EQ(peer->pid, 4242);
  EXPECT_TRUE(ipc_peer_process(":0:0:7"));
  // No tcp peer's address parses: IPv4, IPv6 (never four non-empty fields), mapped, scoped.
  for (const char* other :
       {"127.0.0.1", "::1", "2001:db8:1::1234", "2001:db8:0:0:0:0:0:1234", "a::1:2", "1::2:3",
        "::ffff:127.0.0.1", "fe80::1:0:5%eth0", "", "?",
        // nor anything out of range or not decimal
        "h:0:0:0", "h:0:0:-1", "h:0:0:12a", "h:4294967296:0:1", "h:0:0:2147483648",
        "h:0:0:99999999999", "h:0::1", "h:0:0:", "h:1:2:3:4"})
    EXPECT_FALSE(ipc_peer_process(other)) << other;
}

// The embedded default's admission, on real sockets: a NULL-mechanism connection is admitted only
// when the kernel's credentials for it (this very process) are a process the handler was told of,
// under that process's user, and only over ipc.
TEST(Security, TheZapHandlerAdmitsOnlyAProcessItWasToldOfAndOnlyOverIpc) {
  TempDir dir;
  zmq::context_t context;
  ZapHandler zap(context);
  zmq::socket_t ipc(context, zmq::socket_type::router);
  zmq::socket_t tcp(context, zmq::socket_type::router);
  for (zmq::socket_t* s : {&ipc, &tcp}) {
    s->set(zmq::sockopt::zap_domain, "solidfarm");
    s->set(zmq::sockopt::linger, 0);
  }
  ipc.bind("ipc://" + (dir.path() / "master").string());
  tcp.bind("tcp://127.0.0.1:*");
  // The User-Id of the first message through `router` from a fresh connection, or "" once the
  // handler has refused that connection.
  const auto join = [&](zmq::socket_t& router) -> std::string {
    zmq::socket_t dealer(context, zmq::socket_type::dealer);
    dealer.set(zmq::sockopt::linger, 0);
    dealer.connect(router.get(zmq::sockopt::last_endpoint));
    dealer.send(zmq::str_buffer("hello"), zmq::send_flags::none);
    const std::size_t refused = zap.refused();
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (std::chrono::steady_clock::now() < until) {
      zmq::pollitem_t items[] = {{router.handle(), 0, ZMQ_POLLIN, 0},
                                 {zap.socket().handle(), 0, ZMQ_POLLIN, 0}};
      zmq::poll(items, 2, std::chrono::milliseconds(50));
      if (items[1].revents & ZMQ_POLLIN) zap.answer();
      if (items[0].revents & ZMQ_POLLIN) {
        std::vector<zmq::message_t> message;
        EXPECT_TRUE(zmq::recv_multipart(router, std::back_inserter(message)));
        return message.size() == 2 ? std::string(message[1].gets("User-Id")) : "?";
      }
      if (zap.refused() > refused) return "";
    }
    ADD_FAILURE() << "neither admitted nor refused";
    return "?";
  };
  EXPECT_EQ(join(ipc), "");  // told of no process
  zap.allow_process(getpid() + 1, geteuid(), "another");
  EXPECT_EQ(join(ipc), "");  // another pid
  zap.allow_process(getpid(), geteuid() + 1, "another user");
  EXPECT_EQ(join(ipc), "");  // this pid under another user
  zap.allow_process(getpid(), geteuid(), "local-1");
  EXPECT_EQ(join(ipc), "local-1");
  EXPECT_EQ(join(tcp), "");  // the same process over tcp: no credentials to read
  zap.revoke_process(getpid());
  EXPECT_EQ(join(ipc), "");
  EXPECT_EQ(zap.admitted(), 1u);
  EXPECT_EQ(zap.refused(), 5u);
}

// A local worker on a unix socket checks that the process it reached is the master that started
// it: a master that is not its parent (here a sibling, both started by this test) gets a worker
// that leaves at its first message, saying why, and renders nothing for it.
TEST(Security, ALocalWorkerLeavesAMasterThatIsNotItsParent) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16, /*reference=*/false);
  const std::string endpoint = "ipc://" + (dir.path() / "m").string();
  Process master({kMaster, "run", "--no-charts", job.string(), "--out",
                  (dir.path() / "out").string(), "--bind", endpoint, "--local-workers", "0"},
                 dir.path() / "master.log");
  Process worker({kWorker, "--connect", endpoint, "--master-is-parent"}, dir.path() / "worker.log");
  EXPECT_EQ(worker.wait(30s), 1) << worker.output();
  EXPECT_NE(worker.output().find("not the master that started this worker"), std::string::npos)
      << worker.output();
}

// The embedded default's socket directory is made only where no other user can rename it away:
// a TMPDIR that others may write and that is not sticky is passed over for /tmp, and so is a
// directory of this user's beneath one; XDG_RUNTIME_DIR, this user's own, comes first.
TEST(Security, TheEmbeddedDefaultsSocketIsNeverWhereOthersCanReplaceIt) {
  TempDir dir;
  const fs::path job = write_job(dir.path(), 16, /*reference=*/false);
  // Short paths of their own, so that only their modes can pass them over (a unix socket's path
  // is at most 107 characters, and the test's folder is long).
  std::string open_name = "/tmp/sf-open-XXXXXX", own_name = "/tmp/sf-own-XXXXXX";
  ASSERT_NE(mkdtemp(open_name.data()), nullptr);
  ASSERT_NE(mkdtemp(own_name.data()), nullptr);
  const fs::path open_dir = open_name, own = own_name;
  struct Remove {
    fs::path a, b;
    ~Remove() {
      fs::remove_all(a);
      fs::remove_all(b);
    }
  } remove{open_dir, own};
  ASSERT_EQ(chmod(open_dir.c_str(), 0777), 0);  // no sticky bit
  ASSERT_EQ(chmod(own.c_str(), 0700), 0);
  const auto endpoint_of = [&](const std::vector<std::string>& env, const std::string& name) {
    std::vector<std::string> args = {"env"};
    args.insert(args.end(), env.begin(), env.end());
    for (const std::string& a :
         {kMaster, std::string("run"), std::string("--no-charts"), job.string(),
          std::string("--out"), (dir.path() / name).string(), std::string("--local-workers"),
          std::string("1"), std::string("--endpoint-file"),
          (dir.path() / (name + ".endpoint")).string()})
      args.push_back(a);
    Process master(args, dir.path() / (name + ".log"));
    EXPECT_EQ(master.wait(60s), 0) << master.output();
    return read_text(dir.path() / (name + ".endpoint"));
  };
  const std::string passed_over =
      endpoint_of({"-u", "XDG_RUNTIME_DIR", "TMPDIR=" + open_dir.string()}, "a");
  EXPECT_TRUE(passed_over.starts_with("ipc:///tmp/solidfarm-")) << passed_over;
  const std::string runtime =
      endpoint_of({"XDG_RUNTIME_DIR=" + own.string(), "TMPDIR=" + open_dir.string()}, "b");
  EXPECT_TRUE(runtime.starts_with("ipc://" + own.string() + "/solidfarm-")) << runtime;
  // A directory of this user's inside one that others may rename entries of is passed over too.
  const fs::path inside = open_dir / "me";
  fs::create_directories(inside);
  ASSERT_EQ(chmod(inside.c_str(), 0700), 0);
  const std::string beneath =
      endpoint_of({"XDG_RUNTIME_DIR=" + inside.string(), "TMPDIR=" + open_dir.string()}, "c");
  EXPECT_TRUE(beneath.starts_with("ipc:///tmp/solidfarm-")) << beneath;
  EXPECT_TRUE(fs::is_empty(inside));
  fs::remove(inside);
  EXPECT_TRUE(fs::is_empty(open_dir));
  EXPECT_TRUE(fs::is_empty(own)) << "the socket's directory is removed at the end";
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
