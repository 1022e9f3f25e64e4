#include "master/farm.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <chrono>
#include <filesystem>
#include <iterator>
#include <stdexcept>

#include <spdlog/spdlog.h>
#include <zmq_addon.hpp>

#include "core/curve/curve.h"
#include "core/render/tile_check.h"
#include "master/checkpoint.h"
#include "master/local_workers.h"
#include "master/progress.h"

namespace solidfarm {
namespace {

using Clock = std::chrono::steady_clock;

// The guide's Paranoid Pirate figures: a heartbeat a second, a peer dead after three missed.
constexpr double kHeartbeatSeconds = 1.0;
constexpr double kSilenceLimitSeconds = 3 * kHeartbeatSeconds;
constexpr auto kPollSlice = std::chrono::milliseconds(100);
// Per peer, messages queued on the master before ZeroMQ stops reading that peer's connection: with
// ZMQ_MAXMSGSIZE, what one peer can make the master hold. A worker's credit bounds what it sends.
constexpr int kReceiveHighWater = 64;

// The job's own estimate of a pixel's render time, for deadlines before any tile has come back
// (docs/farm.md "Deadlines"): the most texture evaluations the variant's mode can spend on a
// pixel, at a pessimistic 1 us each (one thread; measured: 40 ns), plus 2 us for its rays.
constexpr double kEstimateSecondsPerEvaluation = 1e-6;
constexpr double kEstimateSecondsPerRay = 2e-6;

double estimate_seconds_per_pixel(const VariantParams& v) {
  double evaluations = 1.0, rays = 1.0;
  switch (v.mode) {
    case Mode::point:
    case Mode::clamp:
      break;
    case Mode::gauss:
    case Mode::octave:
      evaluations = std::pow(v.gauss.order * (v.gauss.split_kink ? 2.0 : 1.0), 3.0);
      break;
    case Mode::adaptive:
      evaluations = static_cast<double>(v.adaptive.budget);
      break;
    case Mode::supersample:
      evaluations = rays = static_cast<double>(v.samples) * v.samples;
      break;
  }
  return evaluations * kEstimateSecondsPerEvaluation + rays * kEstimateSecondsPerRay;
}

std::vector<double> estimates(const std::vector<const VariantParams*>& variants) {
  std::vector<double> e;
  for (const VariantParams* v : variants) e.push_back(estimate_seconds_per_pixel(*v));
  return e;
}

// A ZeroMQ message property (ZAP's User-Id, Peer-Address), or empty where the connection has none.
std::string property(const zmq::message_t& message, const char* name) {
  const char* value = zmq_msg_gets(message.handle(), name);
  return value ? std::string(value) : std::string();
}

// What `--bind` must look like before the loopback rule can judge it.
bool is_endpoint(const std::string& endpoint) {
  if (endpoint.starts_with("ipc://")) return endpoint.size() > 6;
  if (!endpoint.starts_with("tcp://")) return false;
  const std::size_t colon = endpoint.rfind(':');
  if (colon == std::string::npos || colon < 6 || colon + 1 >= endpoint.size()) return false;
  const std::string port = endpoint.substr(colon + 1);
  return port == "*" || (port.size() <= 5 && std::all_of(port.begin(), port.end(), [](char c) {
                           return c >= '0' && c <= '9';
                         }));
}

// What a blocklisted peer is told, at its last result and at every READY after it.
std::string blocklisted_goodbye() {
  return encode(Goodbye{"blocklisted for this job: its results failed the master's checks " +
                            std::to_string(kMaxFailures) + " times",
                        true});
}

}  // namespace

std::vector<const VariantParams*> variants_to_render(const Job& job) {
  std::vector<const VariantParams*> v;
  for (const VariantParams& variant : job.variants) v.push_back(&variant);
  if (job.reference) v.push_back(&*job.reference);
  return v;
}

namespace {
FarmOptions at(const std::string& endpoint) {
  FarmOptions options;
  options.endpoint = endpoint;
  return options;
}
}  // namespace

Farm::Farm(const Job& job, const std::string& endpoint) : Farm(job, at(endpoint)) {}

Farm::Farm(const Job& job, const FarmOptions& options)
    : job_(job),
      variants_(variants_to_render(job)),
      hash_(job_hash(job.source)),
      job_frame_(encode(JobText{hash_, job.source})),
      options_(options),
      router_(context_, zmq::socket_type::router),
      dispatcher_(hash_, estimates(variants_), split_into_tiles(job.width, job.height, job.tile)) {
  if (!is_endpoint(options.endpoint))
    throw std::runtime_error("'" + options.endpoint +
                             "' is not an endpoint: give tcp://HOST:PORT (tcp://*:5555, "
                             "tcp://10.0.0.1:5555, tcp://127.0.0.1:*) or ipc://PATH");
  if (!options.curve.empty() || options.run_keys) {
    if (!curve_available())
      throw std::runtime_error("--curve: this libzmq was built without CURVE (zmq_has(\"curve\"))");
    KeyPair own;
    if (!options.curve.empty()) {
      const std::filesystem::path keys(options.curve);
      zap_ = std::make_unique<ZapHandler>(context_, keys / "allowed");
      own = read_key_pair(keys, "master");
    } else {
      zap_ = std::make_unique<ZapHandler>(context_);
      own = *options.run_keys;
    }
    const std::size_t listed = zap_->allowed_keys();
    // The workers this master starts itself hold a key of this run's, made for them alone.
    for (std::size_t i = 0; i < options.local_keys.size(); ++i)
      zap_->allow(options.local_keys[i], local_key_name(i));
    make_curve_server(router_, own);
    server_key_ = own.public_key;
    spdlog::info("CURVE on {}: {} worker keys allowed{}", options.endpoint, listed,
                 options.local_keys.empty() ? "" : ", and this run's own local workers");
  } else if (!is_loopback(options.endpoint)) {
    if (!options.insecure)
      throw std::runtime_error(options.endpoint +
                               " can be reached from other hosts: give --curve DIR (keys made by "
                               "`solidfarm-master keygen DIR`), or --insecure to serve it with "
                               "no keys at all");
    spdlog::warn(
        "--insecure: serving {} with no keys; any peer that reaches it can join, is sent "
        "the job and can send results",
        options.endpoint);
  }
  router_.set(zmq::sockopt::router_mandatory, 1);
  router_.set(zmq::sockopt::linger, 0);
  const long tile_pixels = static_cast<long>(job.tile) * job.tile;
  router_.set(zmq::sockopt::maxmsgsize,
              static_cast<std::int64_t>(max_worker_frame_bytes(tile_pixels)));
  router_.set(zmq::sockopt::rcvhwm, kReceiveHighWater);
  try {
    router_.bind(options.endpoint);
  } catch (const zmq::error_t& e) {
    throw std::runtime_error(
        "cannot bind " + options.endpoint + ": " + e.what() +
        (e.num() == EADDRINUSE ? " (another program, perhaps another master, listens there: "
                                 "stop it or choose another port)"
                               : ""));
  }
  endpoint_ = router_.get(zmq::sockopt::last_endpoint);
  if (!options.out.empty()) checkpoint_ = std::make_unique<Checkpoint>(options.out, options.resume);
}

Farm::~Farm() = default;

std::size_t Farm::refused_peers() const {
  return zap_ ? zap_->refused() : 0;
}

void Farm::restore(FarmRun& run) {
  if (!checkpoint_ || !options_.resume) return;
  const std::vector<Rect> tiles = split_into_tiles(job_.width, job_.height, job_.tile);
  std::size_t skipped = 0;
  const auto check = [&](const TileResult& r) {
    return check_tile(job_, *variants_[r.id.variant], r.tile);
  };
  for (const TileResult& r : checkpoint_->load(hash_, variants_.size(), tiles, check, skipped)) {
    run.frames[r.id.variant].blit(r.tile);
    dispatcher_.restore(r.id.variant, r.id.tile);
  }
  spdlog::info(
      "resume: kept {} finished tiles of {} from {} ({} files ignored); rendering the "
      "other {}",
      dispatcher_.tiles_restored(), dispatcher_.tile_count(), checkpoint_->folder().string(),
      skipped, dispatcher_.tile_count() - dispatcher_.tiles_restored());
}

double Farm::now() const {
  return std::chrono::duration<double>(Clock::now() - start_).count();
}

FarmRun Farm::run(LocalWorkers* local, const std::atomic<bool>& stop, std::size_t quorum) {
  start_ = Clock::now();
  FarmRun run;
  run.frames.assign(variants_.size(), TileBuffer(Rect{0, 0, job_.width, job_.height}));
  run.first_dispatch.assign(variants_.size(), -1.0);
  run.last_receive.assign(variants_.size(), 0.0);
  restore(run);
  Progress progress(dispatcher_.tile_count());
  spdlog::info("job {} ({:016x}): {} tiles in {} frames, waiting for workers on {}", job_.name,
               hash_, dispatcher_.tile_count(), variants_.size(), endpoint_);

  while (!dispatcher_.finished()) {
    if (stop) {
      say_goodbye("the master was stopped");
      throw std::runtime_error("stopped by a signal before the job was done");
    }
    if (checkpoint_ && !checkpoint_->error().empty()) {
      say_goodbye("the master cannot keep its tiles");
      throw std::runtime_error(checkpoint_->error());
    }
    if (!dispatcher_.failure().empty()) {
      say_goodbye("the job failed");
      throw std::runtime_error("the job failed: " + dispatcher_.failure());
    }
    zmq::pollitem_t items[] = {{router_.handle(), 0, ZMQ_POLLIN, 0},
                               {zap_ ? zap_->socket().handle() : nullptr, 0, ZMQ_POLLIN, 0}};
    try {
      zmq::poll(items, zap_ ? 2 : 1, kPollSlice);
    } catch (const zmq::error_t& e) {
      if (e.num() != EINTR) throw;
    }
    if (zap_ && (items[1].revents & ZMQ_POLLIN)) zap_->answer();
    if (items[0].revents & ZMQ_POLLIN) receive(run);

    const double t = now();
    for (std::size_t i = 0; i < dispatcher_.workers().size(); ++i) {
      const WorkerRecord& w = dispatcher_.workers()[i];
      if (w.alive && t - w.heard > kSilenceLimitSeconds) {
        spdlog::warn("worker {} ({}) silent for {:.1f} s: its {} tiles go to others", w.label,
                     w.peer, t - w.heard, w.held.size());
        // Silence is the network's or the worker's going away, not a fault of its tiles.
        dispatcher_.lose(i, "silent");
      }
    }
    for (std::size_t a : dispatcher_.expire(t)) {
      const Attempt& attempt = dispatcher_.attempts()[a];
      const WorkerRecord& w = dispatcher_.workers()[attempt.worker];
      spdlog::warn(
          "tile {} of frame {} on {} ({}) passed its deadline of {:.1f} s: dispatched again "
          "elsewhere, the first result wins",
          attempt.id.tile, attempt.id.variant, w.label, w.peer, attempt.deadline - attempt.dispatch);
    }
    if (local && (quorum > 0 || dispatcher_.alive() == 0)) {
      const std::size_t running = local->running();
      if (running == 0 && dispatcher_.alive() == 0)
        throw std::runtime_error("every local worker has ended (the last with " +
                                 local->last_exit() + ") before the job was done");
      // A local worker that died before joining lowers the quorum rather than stall it.
      quorum = std::min(quorum, running);
    }
    if (dispatcher_.alive() >= quorum) {
      quorum = 0;
      dispatch(run);
    }
    keep_alive();
    progress.update(dispatcher_.tiles_done(), dispatcher_.alive(), now(), endpoint_);
  }
  run.wall_seconds = now();
  if (checkpoint_) checkpoint_->flush();
  // A frame an earlier run finished whole (--resume) was never dispatched in this one.
  for (std::size_t f = 0; f < variants_.size(); ++f)
    if (run.first_dispatch[f] < 0.0) run.first_dispatch[f] = run.last_receive[f] = 0.0;
  progress.finish(dispatcher_.alive(), run.wall_seconds);

  say_goodbye("the job is done");
  return run;
}

void Farm::say_goodbye(const std::string& reason) {
  // LINGER is 0 so that nothing stale outlives the run; goodbyes may take a moment to leave.
  router_.set(zmq::sockopt::linger, 1000);
  const std::string goodbye = encode(Goodbye{reason, false});
  for (std::size_t i = 0; i < dispatcher_.workers().size(); ++i)
    if (dispatcher_.workers()[i].alive) send(i, goodbye);
}

void Farm::receive(FarmRun& run) {
  for (;;) {
    std::vector<zmq::message_t> parts;
    if (!zmq::recv_multipart(router_, std::back_inserter(parts), zmq::recv_flags::dontwait)) return;
    // The identity and one message: a peer that sends more is not a solidfarm worker.
    if (parts.size() != 2) {
      spdlog::warn("dropped a message of {} frames, not one", parts.size() - 1);
      continue;
    }
    handle(peer_of(parts[0].to_string(), parts[1]), parts[1], run);
  }
}

Peer Farm::peer_of(const std::string& identity, const zmq::message_t& payload) {
  Peer peer;
  peer.identity = identity;
  peer.address = property(payload, "Peer-Address");
  if (zap_) {
    // Set by the ZAP handler from the key the connection proved it holds.
    peer.name = "key " + property(payload, "User-Id");
    return peer;
  }
  // Without CURVE, the master can check nothing but the connection itself; a connection is
  // named when its READY makes it a worker.
  for (const WorkerRecord& w : dispatcher_.workers())
    if (w.identity == identity) {
      peer.name = w.peer;
      return peer;
    }
  return peer;
}


void Farm::handle(const Peer& sender, const zmq::message_t& payload, FarmRun& run) {
  Peer peer = sender;
  const std::string& identity = peer.identity;
  const auto cost_start = Clock::now();
  std::string error;
  std::optional<Message> message = decode(payload.to_string_view(), error);
  if (!message) {
    const std::optional<std::uint32_t> version = message_version(payload.to_string_view());
    if (version && *version != kProtocolVersion && *version >= 1) {
      // A peer of another version cannot read this one's goodbye, but a version 1 worker can
      // read its own: tell it what is wrong instead of leaving it to wait.
      spdlog::warn("a peer ({}) speaks protocol version {}, this master {}: told it to update",
                   peer.address.empty() ? "local" : peer.address, *version, kProtocolVersion);
      if (*version == 1)
        send_to(identity, encode_version1_goodbye(
                              "this master speaks solidfarm protocol version " +
                              std::to_string(kProtocolVersion) + ": update solidfarm-worker"));
      return;
    }
    spdlog::warn("dropped a message of {} bytes: {}", payload.size(), error);
    return;
  }
  const double t = now();
  if (const auto* ready = std::get_if<Ready>(&*message)) {
    if (peer.name.empty()) peer.name = "connection " + std::to_string(++connections_);
    if (dispatcher_.blocked(peer.name)) {
      spdlog::warn("refused worker {} ({}): blocklisted for this job, its results failed {} times",
                   ready->worker, peer.name, kMaxFailures);
      send_to(identity, blocklisted_goodbye());
      return;
    }
    if (!dispatcher_.find(identity) && dispatcher_.alive() >= kMaxWorkers) {
      spdlog::warn("refused worker {} ({}): the farm already has {} workers", ready->worker,
                   peer.name, kMaxWorkers);
      send_to(identity, encode(Goodbye{"the farm is full", true}));
      return;
    }
    if (!dispatcher_.find(identity))
      spdlog::info("worker {} ({}) joined, saying it is {} on {} with {} threads", peer.name,
                   peer.address.empty() ? "local" : peer.address, ready->worker, ready->host,
                   ready->threads);
    dispatcher_.ready(peer, *ready, t);
    return;
  }
  const std::optional<std::size_t> worker = dispatcher_.find(identity);
  if (!worker) {
    // Not counted (never said READY, or declared dead): silence makes it reconnect and say READY.
    spdlog::debug("dropped a '{}' from a worker that is not on the farm", message_name(*message));
    return;
  }
  WorkerRecord& w = dispatcher_.workers()[*worker];
  w.heard = t;
  if (const auto* result = std::get_if<TileResult>(&*message)) {
    accept(*worker, *result, payload, run, cost_start);
  } else if (const auto* failed = std::get_if<TileFailed>(&*message)) {
    std::string why;
    if (dispatcher_.fail(*worker, *failed, why))
      spdlog::warn("worker {} ({}) could not render tile {} of frame {}: {}", w.label, w.peer,
                   failed->id.tile, failed->id.variant, failed->reason);
    else
      spdlog::warn("dropped a failure report for tile {} of frame {} from {}: {}",
                   failed->id.tile, failed->id.variant, w.label, why);
  } else if (const auto* bye = std::get_if<Goodbye>(&*message)) {
    spdlog::info("worker {} left ({}): its {} tiles go to others", w.label, bye->reason,
                 w.held.size());
    // Giving tiles back is no failure of the worker's.
    dispatcher_.lose(*worker, "said goodbye: " + bye->reason);
  } else if (!std::holds_alternative<Heartbeat>(*message)) {
    spdlog::warn("dropped a '{}' from {}: only a master sends those", message_name(*message),
                 w.label);
  }
}

void Farm::accept(std::size_t worker, const TileResult& result, const zmq::message_t& payload,
                  FarmRun& run, Clock::time_point cost_start) {
  // The pixels are checked before anything else believes them; a variant out of range is
  // complete()'s to refuse.
  const std::string problem =
      result.id.variant < variants_.size() && result.id.job == hash_
          ? check_tile(job_, *variants_[result.id.variant], result.tile)
          : std::string();
  std::string why;
  const double t = now();
  const std::optional<std::size_t> done = dispatcher_.complete(worker, result, problem, t, why);
  if (!done) {
    spdlog::warn("dropped a result for frame {} tile {} attempt {} from {} ({}): {}",
                 result.id.variant, result.id.tile, result.id.attempt,
                 dispatcher_.workers()[worker].label, dispatcher_.workers()[worker].peer, why);
    retire_if_blocked(worker);
    return;
  }
  if (checkpoint_) checkpoint_->write_later(result.id, payload.to_string_view());
  run.frames[result.id.variant].blit(result.tile);
  run.last_receive[result.id.variant] = t;
  Attempt& a = dispatcher_.attempts()[*done];
  a.bytes_received = payload.size();
  a.master_seconds = std::chrono::duration<double>(Clock::now() - cost_start).count();
}

void Farm::dispatch(FarmRun& run) {
  for (std::size_t i = 0; i < dispatcher_.workers().size(); ++i) {
    while (const auto attempt = dispatcher_.assign(i, now())) {
      std::size_t bytes = 0;
      if (!dispatcher_.workers()[i].has_job) {
        if (!send(i, job_frame_)) break;
        dispatcher_.workers()[i].has_job = true;
        bytes += job_frame_.size();
      }
      Attempt& a = dispatcher_.attempts()[*attempt];
      if (a.id.attempt > 0)
        spdlog::info("re-dispatched tile {} of frame {} (attempt {}) to {}", a.id.tile,
                     a.id.variant, a.id.attempt, dispatcher_.workers()[i].label);
      const std::string frame = encode(TileRequest{a.id, dispatcher_.tasks()[a.task].rect});
      if (!send(i, frame)) break;
      a.bytes_sent = bytes + frame.size();
      double& first = run.first_dispatch[a.id.variant];
      if (first < 0.0) first = a.dispatch;
    }
  }
}

void Farm::keep_alive() {
  const std::string heartbeat = encode(Heartbeat{});
  const double t = now();
  for (std::size_t i = 0; i < dispatcher_.workers().size(); ++i) {
    const WorkerRecord& w = dispatcher_.workers()[i];
    if (w.alive && t - w.sent >= kHeartbeatSeconds) send(i, heartbeat);
  }
}

void Farm::retire_if_blocked(std::size_t worker) {
  WorkerRecord& w = dispatcher_.workers()[worker];
  if (!w.alive || !dispatcher_.blocked(w.peer)) return;
  spdlog::warn("worker {} ({}) is blocklisted for this job: its results failed the checks {} times",
               w.label, w.peer, kMaxFailures);
  send(worker, blocklisted_goodbye());
  dispatcher_.lose(worker, "blocklisted");
}

void Farm::send_to(const std::string& identity, const std::string& frame) {
  try {
    if (router_.send(zmq::buffer(identity), zmq::send_flags::sndmore | zmq::send_flags::dontwait))
      router_.send(zmq::buffer(frame), zmq::send_flags::dontwait);
  } catch (const zmq::error_t&) {
    // A peer that is not on the farm and already gone: nothing to tell it.
  }
}

bool Farm::send(std::size_t worker, const std::string& frame) {
  WorkerRecord& w = dispatcher_.workers()[worker];
  try {
    // Credit keeps every pipe short, so a full one means the worker is not reading.
    if (router_.send(zmq::buffer(w.identity),
                     zmq::send_flags::sndmore | zmq::send_flags::dontwait) &&
        router_.send(zmq::buffer(frame), zmq::send_flags::dontwait)) {
      w.sent = now();
      return true;
    }
    spdlog::warn("worker {} is not reading: its tiles go to others", w.label);
  } catch (const zmq::error_t& e) {
    // ROUTER_MANDATORY: the connection is gone (EHOSTUNREACH).
    spdlog::warn("worker {} cannot be reached ({}): its tiles go to others", w.label, e.what());
  }
  dispatcher_.lose(worker, "unreachable");
  return false;
}

}  // namespace solidfarm
