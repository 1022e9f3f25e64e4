// solidfarm-worker: renders tiles for a solidfarm-master until it says done or SIGTERM arrives.
#include <csignal>
#include <cstdlib>
#include <exception>
#include <thread>

#include <spdlog/cfg/env.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include "core/keep_memory.h"
#include "core/stop_signal.h"
#include "worker/worker.h"

int main(int argc, char** argv) {
  solidfarm::keep_freed_memory();
  CLI::App app{
      "solidfarm-worker: renders tiles of solidfarm jobs for a master over ZeroMQ, with TBB on\n"
      "--threads threads, until the master says it is done or SIGTERM arrives. It may be started\n"
      "before or after the master; log levels come from SPDLOG_LEVEL."};
  solidfarm::WorkerOptions options;
  options.threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  app.add_option("--connect", options.connect, "the master's endpoint, e.g. tcp://HOST:5555")
      ->required();
  app.add_option("--threads", options.threads, "render threads (default: the hardware threads)")
      ->check(CLI::Range(1, 4096))
      ->capture_default_str();
  app.add_option("--curve", options.curve,
                 "CURVE key folder: DIR/master.public and this worker's DIR/KEY.public and "
                 "DIR/KEY.secret (made by solidfarm-master keygen)");
  app.add_option("--key", options.key, "the name of this worker's key pair in the --curve folder")
      ->capture_default_str();
  app.add_flag("--master-is-parent", options.master_is_parent,
               "the master is the process that started this worker (how a master starts its "
               "local workers on a unix socket): messages from any other process, by the "
               "kernel's credentials for the connection, make the worker leave");
  app.add_flag("--keys-from-environment", options.keys_from_environment,
               "take the CURVE keys from SOLIDFARM_CURVE_{SERVER,PUBLIC,SECRET}_KEY (how a "
               "master under --curve hands this run's keys to the local workers it starts)")
      ->excludes("--curve");
  CLI11_PARSE(app, argc, argv);

  auto logger = spdlog::stderr_color_mt("worker");
  spdlog::set_default_logger(logger);
  spdlog::cfg::load_env_levels();
  solidfarm::install_stop_handlers();
  try {
    return solidfarm::run_worker(options, solidfarm::stop_requested);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
}
