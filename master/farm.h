// The master's side of the farm (docs/farm.md): a ROUTER that takes READY from workers, sends each
// the job once and then tiles within its credit, assembles results into frames, heartbeats both
// ways and re-dispatches the tiles of a worker that dies or leaves. One thread, one poll loop.
#pragma once

#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include <zmq.hpp>

#include "core/job.h"
#include "core/render.h"
#include "master/dispatcher.h"

namespace solidfarm {

class LocalWorkers;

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

  /// The endpoint actually bound.
  const std::string& endpoint() const { return endpoint_; }

  /// Renders every tile of every variant, then says goodbye to every worker. `local`, when not
  /// null, are the embedded default's workers: if all of them end while no worker is alive, the
  /// run fails (std::runtime_error) rather than wait forever. So does `stop` becoming true.
  /// No tile goes out before `quorum` workers have joined (then the run goes on with any number).
  FarmRun run(LocalWorkers* local, const std::atomic<bool>& stop, std::size_t quorum = 0);

  const Dispatcher& dispatcher() const { return dispatcher_; }

 private:
  double now() const;
  void receive(FarmRun& run);
  void handle(const std::string& identity, const zmq::message_t& payload, FarmRun& run);
  void dispatch(FarmRun& run);
  void keep_alive();
  void say_goodbye(const std::string& reason);
  bool send(std::size_t worker, const std::string& frame);

  const Job& job_;
  std::vector<const VariantParams*> variants_;
  std::uint64_t hash_;
  std::string job_frame_;
  zmq::context_t context_{1};
  zmq::socket_t router_;
  std::string endpoint_;
  Dispatcher dispatcher_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace solidfarm
