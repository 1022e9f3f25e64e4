#include "master/farm.h"

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <iterator>
#include <stdexcept>

#include <spdlog/spdlog.h>
#include <zmq_addon.hpp>

#include "master/local_workers.h"
#include "master/progress.h"

namespace solidfarm {
namespace {

using Clock = std::chrono::steady_clock;

// The guide's Paranoid Pirate figures: a heartbeat a second, a peer dead after three missed.
constexpr double kHeartbeatSeconds = 1.0;
constexpr double kSilenceLimitSeconds = 3 * kHeartbeatSeconds;
constexpr auto kPollSlice = std::chrono::milliseconds(100);

}  // namespace

std::vector<const VariantParams*> variants_to_render(const Job& job) {
  std::vector<const VariantParams*> v;
  for (const VariantParams& variant : job.variants) v.push_back(&variant);
  if (job.reference) v.push_back(&*job.reference);
  return v;
}

Farm::Farm(const Job& job, const std::string& endpoint)
    : job_(job),
      variants_(variants_to_render(job)),
      hash_(job_hash(job.source)),
      job_frame_(encode(JobText{hash_, job.source})),
      router_(context_, zmq::socket_type::router),
      dispatcher_(hash_, variants_.size(), split_into_tiles(job.width, job.height, job.tile)) {
  router_.set(zmq::sockopt::router_mandatory, 1);
  router_.set(zmq::sockopt::linger, 0);
  router_.set(zmq::sockopt::maxmsgsize, static_cast<std::int64_t>(kMaxMessageBytes));
  router_.bind(endpoint);
  endpoint_ = router_.get(zmq::sockopt::last_endpoint);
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
  Progress progress(dispatcher_.tile_count());
  spdlog::info("job {} ({:016x}): {} tiles in {} frames, waiting for workers on {}", job_.name,
               hash_, dispatcher_.tile_count(), variants_.size(), endpoint_);

  while (!dispatcher_.finished()) {
    if (stop) {
      say_goodbye("the master was stopped");
      throw std::runtime_error("stopped by a signal before the job was done");
    }
    zmq::pollitem_t items[] = {{router_.handle(), 0, ZMQ_POLLIN, 0}};
    try {
      zmq::poll(items, 1, kPollSlice);
    } catch (const zmq::error_t& e) {
      if (e.num() != EINTR) throw;
    }
    if (items[0].revents & ZMQ_POLLIN) receive(run);

    const double t = now();
    for (std::size_t i = 0; i < dispatcher_.workers().size(); ++i) {
      const WorkerRecord& w = dispatcher_.workers()[i];
      if (w.alive && t - w.heard > kSilenceLimitSeconds) {
        spdlog::warn("worker {} silent for {:.1f} s: its {} tiles go to others", w.label,
                     t - w.heard, w.held.size());
        dispatcher_.lose(i, "silent");
      }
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
    progress.update(dispatcher_.tiles_done(), dispatcher_.alive(), now());
  }
  run.wall_seconds = now();
  progress.finish(dispatcher_.alive(), run.wall_seconds);

  say_goodbye("the job is done");
  return run;
}

void Farm::say_goodbye(const std::string& reason) {
  // LINGER is 0 so that nothing stale outlives the run; goodbyes may take a moment to leave.
  router_.set(zmq::sockopt::linger, 1000);
  const std::string goodbye = encode(Goodbye{reason});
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
    handle(parts[0].to_string(), parts[1], run);
  }
}

void Farm::handle(const std::string& identity, const zmq::message_t& payload, FarmRun& run) {
  const auto cost_start = Clock::now();
  std::string error;
  std::optional<Message> message = decode(payload.to_string_view(), error);
  if (!message) {
    spdlog::warn("dropped a message of {} bytes: {}", payload.size(), error);
    return;
  }
  const double t = now();
  if (const auto* ready = std::get_if<Ready>(&*message)) {
    if (!dispatcher_.find(identity))
      spdlog::info("worker {} joined from {} with {} threads", ready->worker, ready->host,
                   ready->threads);
    dispatcher_.ready(identity, *ready, t);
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
    std::string why;
    const std::optional<std::size_t> done = dispatcher_.complete(*worker, *result, t, why);
    if (!done) {
      spdlog::warn("dropped a result for variant {} tile {} attempt {} from {}: {}",
                   result->id.variant, result->id.tile, result->id.attempt, w.label, why);
      return;
    }
    run.frames[result->id.variant].blit(result->tile);
    run.last_receive[result->id.variant] = t;
    Attempt& a = dispatcher_.attempts()[*done];
    a.bytes_received = payload.size();
    a.master_seconds = std::chrono::duration<double>(Clock::now() - cost_start).count();
  } else if (const auto* bye = std::get_if<Goodbye>(&*message)) {
    spdlog::info("worker {} left ({}): its {} tiles go to others", w.label, bye->reason,
                 w.held.size());
    dispatcher_.lose(*worker, "said goodbye: " + bye->reason);
  } else if (!std::holds_alternative<Heartbeat>(*message)) {
    spdlog::warn("dropped a '{}' from {}: only a master sends those", message_name(*message),
                 w.label);
  }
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
