// The master's side of the farm (docs/farm.md): a ROUTER that takes READY from workers, sends each
// the job once and then tiles within its credit, assembles results into frames, heartbeats both
// ways and re-dispatches the tiles of a worker that dies or leaves. One thread, one poll loop.
#pragma once

#include <atomic>
#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <zmq.hpp>

#include "core/curve/curve.h"
#include "core/job/job.h"
#include "core/render/render.h"
#include "master/dispatcher.h"

namespace solidfarm {

class LocalWorkers;
class Checkpoint;
class ZapHandler;

/// How the master guards its endpoint and keeps its tiles (docs/security.md, docs/farm.md).
struct FarmOptions {
  std::string endpoint = "tcp://127.0.0.1:*";
  /// CURVE keys: DIR/master.{public,secret} and the allow-list DIR/allowed/*.public. Empty: none,
  /// allowed only on loopback or with `insecure`, or `run_keys`.
  std::string curve;
  /// Without `curve`: serve CURVE with this per-run key pair (the embedded default).
  std::optional<KeyPair> run_keys;
  /// Public keys admitted besides the allow-list, named local-1, local-2, ...: the per-run keys
  /// of the workers this master starts itself.
  std::vector<std::string> local_keys;
  /// Serve a non-loopback endpoint without keys (warned about).
  bool insecure = false;
  /// The output folder: each finished tile goes to DIR/tiles as it arrives. Empty: no checkpoint.
  std::string out;
  /// Keep the tiles an earlier run of the same job left in DIR/tiles and render only the rest.
  bool resume = false;
};

/// The variants a job renders, in the order the protocol numbers them: the reference last.
std::vector<const VariantParams*> variants_to_render(const Job& job);

/// What a finished run hands to the images and the report.
struct FarmRun {
  std::vector<TileBuffer> frames;                    ///< one per variants_to_render()
  std::vector<double> first_dispatch, last_receive;  ///< per frame, seconds since the run began
  double wall_seconds = 0.0;
};

class Farm {
 public:
  /// Binds the ROUTER to `endpoint` (tcp://127.0.0.1:* picks a port; endpoint() says which).
  Farm(const Job& job, const std::string& endpoint);
  /// The same, with `options` for security and checkpoints. Throws std::runtime_error for a
  /// non-loopback endpoint with neither `curve` nor `insecure`.
  Farm(const Job& job, const FarmOptions& options);
  ~Farm();

  /// The endpoint actually bound.
  const std::string& endpoint() const { return endpoint_; }

  /// Renders every tile of every variant, then says goodbye to every worker. `local`, when not
  /// null, are the embedded default's workers: if all of them end while no worker is alive, the
  /// run fails (std::runtime_error) rather than wait forever. So does `stop` becoming true.
  /// No tile goes out before `quorum` workers have joined (then the run goes on with any number).
  FarmRun run(LocalWorkers* local, const std::atomic<bool>& stop, std::size_t quorum = 0);

  const Dispatcher& dispatcher() const { return dispatcher_; }
  /// The public key the master serves CURVE with (empty without CURVE): local workers need it.
  const std::string& server_key() const { return server_key_; }
  /// Peers the ZAP handler refused (0 without CURVE).
  std::size_t refused_peers() const;

 private:
  void restore(FarmRun& run);
  void retire_if_blocked(std::size_t worker);
  double now() const;
  void receive(FarmRun& run);
  void handle(const Peer& sender, const zmq::message_t& payload, FarmRun& run);
  void accept(std::size_t worker, const TileResult& result, const zmq::message_t& payload,
              FarmRun& run, std::chrono::steady_clock::time_point cost_start);
  /// What the master can check of the sender of `payload` on connection `identity` (without
  /// CURVE, a connection that has not said READY has no name yet).
  Peer peer_of(const std::string& identity, const zmq::message_t& payload);
  void dispatch(FarmRun& run);
  void keep_alive();
  void say_goodbye(const std::string& reason);
  bool send(std::size_t worker, const std::string& frame);
  /// To a peer that is not on the farm (a refused READY); failures are ignored.
  void send_to(const std::string& identity, const std::string& frame);

  const Job& job_;
  std::vector<const VariantParams*> variants_;
  std::size_t connections_ = 0;  ///< connections seen, to name peers without CURVE
  std::uint64_t hash_;
  std::string job_frame_;
  FarmOptions options_;
  zmq::context_t context_{1};
  std::unique_ptr<ZapHandler> zap_;  ///< before the router: it must answer the router's first peer
  zmq::socket_t router_;
  std::unique_ptr<Checkpoint> checkpoint_;
  std::string endpoint_;
  std::string server_key_;
  Dispatcher dispatcher_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace solidfarm
