#include "master/farm.h"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iterator>
#include <stdexcept>

#include <spdlog/spdlog.h>
#include <zmq_addon.hpp>

#include "core/curve/curve.h"
#include "core/render/tile_check.h"
#include "master/checkpoint.h"
#include "master/local_workers.h"

namespace solidfarm {
namespace {

using Clock = std::chrono::steady_clock;

// The guide's Paranoid Pirate figures: a heartbeat a second, a peer dead after three missed.
constexpr double kHeartbeatSeconds = 1.0;
constexpr double kSilenceLimitSeconds = 3 * kHeartbeatSeconds;
// Per peer, messages queued on the master before ZeroMQ stops reading that peer's connection: with
// ZMQ_MAXMSGSIZE, what one peer can make the master hold. A worker's credit bounds what it sends.
constexpr int kReceiveHighWater = 64;
// The name prefix the ZAP handler gives the service's client keys (a worker key's name, a file
// name, cannot hold a '/').
constexpr std::string_view kClientPrefix = "client/";
// The job boundaries the farm remembers (status shows them).
constexpr std::size_t kMaxBoundaries = 1000;

// The job's own estimate of a pixel's render time, for deadlines before any tile has come back
// (docs/farm.md "Deadlines"): the most texture evaluations the variant's mode can spend on a
// pixel, at a pessimistic 1 us each (one thread; measured: 40 ns), plus 2 us for its rays.
constexpr double kEstimateSecondsPerEvaluation = 1e-6;
constexpr double kEstimateSecondsPerRay = 2e-6;

double estimate_one(const VariantParams& v) {
  const double rays = v.mode == Mode::supersample
                          ? static_cast<double>(v.samples) * v.samples
                          : std::max(1.0, static_cast<double>(v.edges) * v.edges);
  return worst_evaluations_a_pixel(v) * kEstimateSecondsPerEvaluation +
         rays * kEstimateSecondsPerRay;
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
  return encode(Goodbye{"blocklisted: its results failed the master's checks " +
                            std::to_string(kMaxFailures) + " times",
                        true});
}

// The identity, then `frame` (one or more messages back to back) as one ZeroMQ message, none of
// it waiting: false if the peer's pipe is full. A multipart message is queued whole once its
// first part is accepted. Throws zmq::error_t where ROUTER_MANDATORY finds the peer gone
// (EHOSTUNREACH).
bool send_message(zmq::socket_t& router, const std::string& identity, const std::string& frame) {
  if (!router.send(zmq::buffer(identity), zmq::send_flags::sndmore | zmq::send_flags::dontwait))
    return false;
  return router.send(zmq::buffer(frame), zmq::send_flags::dontwait).has_value();
}

bool is_control(const Message& m) {
  return std::holds_alternative<Submit>(m) || std::holds_alternative<Request>(m);
}

}  // namespace

std::vector<const VariantParams*> variants_to_render(const Job& job) {
  std::vector<const VariantParams*> v;
  for (const VariantParams& variant : job.variants) v.push_back(&variant);
  if (job.reference) v.push_back(&*job.reference);
  return v;
}

double worst_evaluations_a_pixel(const VariantParams& v) {
  // An edge pixel (docs/kernels.md "Edges") is supersampled instead of filtered: edges^2.
  const double edge = static_cast<double>(v.edges) * v.edges;
  return std::max(edge, worst_filter_evaluations(v));
}

double worst_filter_evaluations(const VariantParams& v) {
  switch (v.mode) {
    case Mode::gauss: {
      if (v.gauss.cubature == GaussCubature::radon) return kRadonPoints;
      const double points = v.gauss.order * (v.gauss.split_kink ? 2.0 : 1.0);
      // A flat pixel kernel spends n^2 (its w nodes would coincide); the check allows no more.
      if (v.kernel == KernelKind::pixel && v.depth == 0.0) return points * points;
      return points * points * points;
    }
    case Mode::octave: {
      // Its composite panels spend up to the budget where octaves are kept (docs/octave.md).
      const double points = v.gauss.order * (v.gauss.split_kink ? 2.0 : 1.0);
      return std::max(static_cast<double>(v.adaptive.budget), points * points * points);
    }
    case Mode::adaptive:
      return static_cast<double>(v.adaptive.budget);
    case Mode::supersample:
      return static_cast<double>(v.samples) * v.samples;
    case Mode::point:
    case Mode::clamp:
      break;
  }
  return 1.0;
}

std::vector<double> estimate_seconds_per_pixel(const std::vector<const VariantParams*>& variants) {
  std::vector<double> e;
  for (const VariantParams* v : variants) e.push_back(estimate_one(*v));
  return e;
}

std::vector<std::uint32_t> lease_families(const std::vector<const VariantParams*>& variants) {
  // The mode, for the modes whose estimate is an evaluation count (point, Gauss, clamping,
  // supersampling), so that one frame's measured cost scaled by the two estimates says the
  // other's. An adaptive or octave frame's estimate is its budget, and two of the same budget can
  // differ 500 times (jobs/stability.toml: inside-adaptive 1.5 ms a tile, horizon-spread8-adaptive
  // 0.3-0.8 s): each is a family of its own, and its first leases are a tile each until its own
  // tiles are back.
  std::vector<std::uint32_t> f;
  constexpr std::uint32_t kModes = 16;
  for (std::size_t i = 0; i < variants.size(); ++i) {
    const Mode mode = variants[i]->mode;
    f.push_back(mode == Mode::adaptive || mode == Mode::octave
                    ? kModes + static_cast<std::uint32_t>(i)
                    : static_cast<std::uint32_t>(mode));
  }
  return f;
}

std::vector<std::uint32_t> lease_views(const Job& job,
                                       const std::vector<const VariantParams*>& variants) {
  // Variants that render through the same camera (their own, or the job's) share a view.
  std::vector<CameraParams> seen;
  std::vector<std::uint32_t> views;
  for (const VariantParams* v : variants) {
    const CameraParams camera = v->camera.value_or(job.camera);
    const std::size_t i =
        static_cast<std::size_t>(std::find(seen.begin(), seen.end(), camera) - seen.begin());
    if (i == seen.size()) seen.push_back(camera);
    views.push_back(static_cast<std::uint32_t>(i));
  }
  return views;
}

std::size_t frame_memory_bytes(const Job& job) {
  const auto pixels =
      static_cast<std::size_t>(job.width) * static_cast<std::size_t>(job.height);
  return variants_to_render(job).size() * pixels *
         (3 * sizeof(float) + sizeof(std::uint32_t) + 1);
}

JobRun::JobRun(std::int64_t id_, Job job_, std::string out_, bool resume)
    : id(id_),
      job(std::move(job_)),
      variants(variants_to_render(job)),
      hash(job_hash(job.source)),
      job_frame(encode(JobText{hash, job.source})),
      dispatcher(hash, estimate_seconds_per_pixel(variants),
                 split_into_tiles(job.width, job.height, job.tile), lease_families(variants),
                 lease_views(job, variants)),
      out(std::move(out_)),
      start(Clock::now()) {
  run.frames.assign(variants.size(), TileBuffer(Rect{0, 0, job.width, job.height}));
  run.first_dispatch.assign(variants.size(), -1.0);
  run.last_receive.assign(variants.size(), 0.0);
  if (out.empty()) return;
  checkpoint = std::make_unique<Checkpoint>(out, resume);
  if (!resume) return;
  const std::vector<Rect> tiles = split_into_tiles(job.width, job.height, job.tile);
  std::size_t skipped = 0;
  const auto check = [&](const TileResult& r) {
    return check_tile(job, *variants[r.id.variant], r.tile);
  };
  for (const TileResult& r : checkpoint->load(hash, variants.size(), tiles, check, skipped)) {
    run.frames[r.id.variant].blit(r.tile);
    dispatcher.restore(r.id.variant, r.id.tile);
  }
  spdlog::info(
      "resume: kept {} finished tiles of {} from {} ({} records ignored); rendering the "
      "other {}",
      dispatcher.tiles_restored(), dispatcher.tile_count(), checkpoint->folder().string(), skipped,
      dispatcher.tile_count() - dispatcher.tiles_restored());
}

JobRun::~JobRun() = default;

bool JobRun::has_waiting() const {
  // A task once done stays done: the scan starts past the done ones at the front, which it skips
  // once, instead of passing every finished tile on each turn of the loop.
  const std::vector<Task>& tasks = dispatcher.tasks();
  while (done_before_ < tasks.size() && tasks[done_before_].done) ++done_before_;
  return std::any_of(tasks.begin() + static_cast<std::ptrdiff_t>(done_before_), tasks.end(),
                     [](const Task& t) { return !t.done && t.fresh == 0; });
}

double JobRun::now() const { return std::chrono::duration<double>(Clock::now() - start).count(); }

Farm::Farm(const FarmOptions& options)
    : options_(options), router_(context_, zmq::socket_type::router), start_(Clock::now()) {
  if (!is_endpoint(options.endpoint))
    throw std::runtime_error("'" + options.endpoint +
                             "' is not an endpoint: give tcp://HOST:PORT (tcp://*:5555, "
                             "tcp://10.0.0.1:5555, tcp://127.0.0.1:*) or ipc://PATH");
  if (!options.curve.empty()) {
    if (!curve_available())
      throw std::runtime_error("--curve: this libzmq was built without CURVE (zmq_has(\"curve\"))");
    const std::filesystem::path keys(options.curve);
    zap_ = std::make_unique<ZapHandler>(context_, keys / "allowed");
    // Clients' keys are listed apart: a worker's key cannot submit, a client's cannot take
    // tiles (docs/security.md "The service's clients").
    const std::size_t clients = zap_->allow_folder(keys / "clients", std::string(kClientPrefix));
    const KeyPair own = read_key_pair(keys, "master");
    const std::size_t listed = zap_->allowed_keys() - clients;
    // The workers this master starts itself hold a key of this run's, made for them alone.
    for (std::size_t i = 0; i < options.local_keys.size(); ++i)
      zap_->allow(options.local_keys[i], local_key_name(i));
    make_curve_server(router_, own);
    server_key_ = own.public_key;
    spdlog::info("CURVE on {}: {} worker keys and {} client keys allowed{}", options.endpoint,
                 listed, clients,
                 options.local_keys.empty() ? "" : ", and this run's own local workers");
  } else if (options.started_processes_only) {
    // No encryption: the kernel says which process is at the other end of a unix socket
    // (docs/security.md "The embedded default": what that holds against, and what not).
    if (!options.endpoint.starts_with("ipc://"))
      throw std::logic_error("only an ipc endpoint can admit processes: " + options.endpoint);
    zap_ = std::make_unique<ZapHandler>(context_);
    if (!make_process_server(router_))
      spdlog::warn(
          "this libzmq does not enforce the ZAP domain: the handler bound first is all "
          "that keeps other processes out");
    // Before the bind: a process admitted later could be given the pid of one that connected
    // before it and has gone, its connection still waiting for an answer.
    for (const auto& [pid, name] : options.started_processes)
      zap_->allow_process(pid, geteuid(), name);
    admits_processes_ = true;
    spdlog::info("{}: only the processes this master starts may join", options.endpoint);
  } else if (!is_loopback(options.endpoint)) {
    if (!options.insecure)
      throw std::runtime_error(options.endpoint +
                               " can be reached from other hosts: give --curve DIR (keys made by "
                               "`solidfarm-master keygen DIR`), or --insecure to serve it with "
                               "no keys at all");
    spdlog::warn(
        "--insecure: serving {} with no keys; any peer that reaches it can join, is sent "
        "the jobs, can send results{}",
        options.endpoint, options.accept_submits ? " and can submit jobs" : "");
  }
  router_.set(zmq::sockopt::router_mandatory, 1);
  router_.set(zmq::sockopt::linger, 0);
  std::size_t largest = max_batch_frame_bytes(options.max_tile_pixels);
  if (options.accept_submits) largest = std::max(largest, kMaxJobSourceBytes + 4096);
  router_.set(zmq::sockopt::maxmsgsize, static_cast<std::int64_t>(largest));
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
}

Farm::~Farm() = default;

std::size_t Farm::refused_peers() const { return zap_ ? zap_->refused() : 0; }

void Farm::revoke_process(pid_t pid) {
  if (admits_processes_) zap_->revoke_process(pid);
}

double Farm::now() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }

std::size_t Farm::alive() const {
  return static_cast<std::size_t>(
      std::count_if(workers_.begin(), workers_.end(), [](const FarmWorker& w) { return w.alive; }));
}

std::optional<std::size_t> Farm::find(const std::string& identity) const {
  for (std::size_t i = 0; i < workers_.size(); ++i)
    if (workers_[i].alive && workers_[i].peer.identity == identity) return i;
  return std::nullopt;
}

JobRun* Farm::job_of(std::uint64_t hash) {
  for (const auto& j : jobs_)
    if (j->hash == hash) return j.get();
  return nullptr;
}

void Farm::join(JobRun& job, const FarmWorker& worker) {
  const std::size_t k = job.dispatcher.ready(worker.peer, worker.ready, job.now());
  // The master's trust in the worker's throughput goes with it from job to job.
  job.dispatcher.workers()[k].credit = worker.credit;
}

JobRun& Farm::add(std::unique_ptr<JobRun> job) {
  for (const FarmWorker& w : workers_)
    if (w.alive) join(*job, w);
  jobs_.push_back(std::move(job));
  return *jobs_.back();
}

std::unique_ptr<JobRun> Farm::remove(std::int64_t id) {
  const auto it = std::find_if(jobs_.begin(), jobs_.end(), [&](const auto& j) { return j->id == id; });
  if (it == jobs_.end()) return nullptr;
  std::unique_ptr<JobRun> job = std::move(*it);
  jobs_.erase(it);
  return job;
}

std::vector<std::unique_ptr<JobRun>> Farm::take_ended() {
  std::vector<std::unique_ptr<JobRun>> ended;
  for (auto it = jobs_.begin(); it != jobs_.end();) {
    JobRun& j = **it;
    if (j.failure.empty() && !j.dispatcher.failure().empty())
      j.failure = "the job failed: " + j.dispatcher.failure();
    if (j.failure.empty() && j.checkpoint && !j.checkpoint->error().empty())
      j.failure = j.checkpoint->error();
    if (j.finished() || !j.failure.empty()) {
      if (j.finished()) j.run.wall_seconds = j.now();
      // A frame an earlier run finished whole (a resume) was never dispatched in this one.
      for (std::size_t f = 0; f < j.variants.size(); ++f)
        if (j.run.first_dispatch[f] < 0.0) j.run.first_dispatch[f] = j.run.last_receive[f] = 0.0;
      ended.push_back(std::move(*it));
      it = jobs_.erase(it);
    } else {
      ++it;
    }
  }
  return ended;
}

bool Farm::turn(std::chrono::milliseconds slice, std::size_t quorum) {
  zmq::pollitem_t items[] = {{router_.handle(), 0, ZMQ_POLLIN, 0},
                             {zap_ ? zap_->socket().handle() : nullptr, 0, ZMQ_POLLIN, 0}};
  try {
    zmq::poll(items, zap_ ? 2 : 1, slice);
  } catch (const zmq::error_t& e) {
    if (e.num() != EINTR) throw;
  }
  if (zap_ && (items[1].revents & ZMQ_POLLIN)) zap_->answer();
  if (items[0].revents & ZMQ_POLLIN) receive();
  // What this turn accepted goes to disk as one append a job, not a wake-up of the writer a tile.
  for (const auto& job : jobs_)
    if (job->checkpoint) job->checkpoint->wake_writer();

  // Workers that could not be sent to in the turn before: what they had sent is read now.
  for (std::size_t i = 0; i < workers_.size(); ++i)
    if (workers_[i].alive && !workers_[i].reachable) lose(i, "unreachable");
  const double t = now();
  for (std::size_t i = 0; i < workers_.size(); ++i) {
    const FarmWorker& w = workers_[i];
    if (w.alive && t - w.heard > kSilenceLimitSeconds) {
      spdlog::warn("worker {} ({}) silent for {:.1f} s: its tiles go to others", w.ready.worker,
                   w.peer.name, t - w.heard);
      // Silence is the network's or the worker's going away, not a fault of its tiles.
      lose(i, "silent");
    }
  }
  for (const auto& job : jobs_) {
    for (std::size_t a : job->dispatcher.expire(job->now())) {
      const Attempt& attempt = job->dispatcher.attempts()[a];
      const WorkerRecord& w = job->dispatcher.workers()[attempt.worker];
      spdlog::warn(
          "tile {} of frame {} of job {} on {} ({}) passed its deadline of {:.1f} s: dispatched "
          "again elsewhere, the first result wins",
          attempt.id.tile, attempt.id.variant, job->job.name, w.label, w.peer,
          attempt.deadline - attempt.dispatch);
      if (const auto f = find(w.identity)) workers_[*f].credit = w.credit;
    }
  }
  const bool met = alive() >= quorum;
  if (met) dispatch();
  keep_alive();
  // A service runs for weeks and workers come and go: the records of those gone are dropped (each
  // job's Dispatcher keeps its own for its report), and the boundaries kept are the latest.
  std::erase_if(workers_, [](const FarmWorker& w) { return !w.alive; });
  if (boundaries_.size() > kMaxBoundaries)
    boundaries_.erase(boundaries_.begin(),
                      boundaries_.begin() + static_cast<std::ptrdiff_t>(boundaries_.size() - kMaxBoundaries));
  return met;
}

void Farm::say_goodbye(const std::string& reason) {
  // LINGER is 0 so that nothing stale outlives the farm; goodbyes may take a moment to leave.
  router_.set(zmq::sockopt::linger, 1000);
  const std::string goodbye = encode(Goodbye{reason, false});
  for (std::size_t i = 0; i < workers_.size(); ++i)
    if (workers_[i].alive) send(i, goodbye);
}

void Farm::receive() {
  // At most kMaxMessagesPerTurn messages a turn, so that a flood from one peer cannot keep the
  // loop from its silence checks, deadlines, dispatch and heartbeats; the rest wait for the next
  // turn (ZeroMQ queues each peer fairly).
  requests_this_turn_ = 0;
  requests_by_peer_.clear();
  std::vector<std::string_view> messages;
  for (std::size_t taken = 0; taken < kMaxMessagesPerTurn; ++taken) {
    std::vector<zmq::message_t> parts;
    if (!zmq::recv_multipart(router_, std::back_inserter(parts), zmq::recv_flags::dontwait)) return;
    // The identity and one frame of 1 to kMaxMessagesPerFrame messages of the protocol (a
    // worker's batch of results): a peer that sends more frames is not a solidfarm peer.
    if (parts.size() != 2) {
      spdlog::warn("dropped a message of {} frames (one allowed)", parts.size() - 1);
      continue;
    }
    ++messages_;
    const Peer peer = peer_of(parts[0].to_string(), parts[1]);
    std::string error;
    if (!split_frame(parts[1].to_string_view(), messages, error)) {
      // A peer of another version may still be told so: its first message says which it is.
      if (!warn_other_version(peer, parts[1].to_string_view()))
        spdlog::warn("dropped a frame of {} bytes: {}", parts[1].size(), error);
      continue;
    }
    // One message decoded and handled at a time: a frame's results are never all held decoded.
    for (const std::string_view m : messages) handle(peer, m);
  }
}

bool Farm::warn_other_version(const Peer& peer, std::string_view bytes) {
  const std::optional<std::uint32_t> version = message_version(bytes);
  if (!version || *version == kProtocolVersion || *version < 1) return false;
  // A peer of another version cannot read this one's messages, but a worker built since 786d520
  // (protocol 2) that hears another version exits saying both, and a version 1 worker can read a
  // goodbye in its own schema: either way it is told instead of being left to wait.
  spdlog::warn("a peer ({}) speaks protocol version {}, this master {}: told it to update",
               peer.address.empty() ? "local" : peer.address, *version, kProtocolVersion);
  const std::string reason = "this master speaks solidfarm protocol version " +
                             std::to_string(kProtocolVersion) + ": update solidfarm-worker";
  send_to(peer.identity,
          *version == 1 ? encode_version1_goodbye(reason) : encode(Goodbye{reason, true}));
  return true;
}

Peer Farm::peer_of(const std::string& identity, const zmq::message_t& payload) {
  Peer peer;
  peer.identity = identity;
  peer.address = property(payload, "Peer-Address");
  if (zap_) {
    // Set by the ZAP handler from the key the connection proved it holds, or from the process
    // the kernel says is at its other end.
    peer.name = (admits_processes_ ? "process " : "key ") + property(payload, "User-Id");
    return peer;
  }
  // Without CURVE, the master can check nothing but the connection itself; a connection is
  // named when its READY makes it a worker.
  if (const auto w = find(identity)) peer.name = workers_[*w].peer.name;
  return peer;
}

bool Farm::is_client(const Peer& peer) const {
  return zap_ && peer.name.starts_with("key " + std::string(kClientPrefix));
}

void Farm::handle(const Peer& sender, std::string_view bytes) {
  Peer peer = sender;
  const std::string& identity = peer.identity;
  const auto cost_start = Clock::now();
  std::string error;
  std::optional<Message> message = decode(bytes, error);
  if (!message) {
    if (!warn_other_version(peer, bytes))
      spdlog::warn("dropped a message of {} bytes: {}", bytes.size(), error);
    return;
  }
  if (is_control(*message)) {
    // A client's question. Under CURVE only a client key may ask; without CURVE the endpoint is
    // loopback (or --insecure) and anyone who reaches it may.
    if (zap_ && !is_client(peer)) {
      spdlog::warn("refused a '{}' from {}: not a client's key", message_name(*message), peer.name);
      send_to(identity,
              encode(Reply{false, admits_processes_
                                      ? peer.name + " is a worker: this master takes requests "
                                                    "from no one"
                                      : peer.name.substr(4) +
                                            " is a worker's key: a worker's key may not "
                                            "submit or query; use a key from the "
                                            "master's clients/ folder"}));
      return;
    }
    if (!control_) {
      send_to(identity, encode(Reply{false, "this master takes no requests"}));
      return;
    }
    // A request may read the whole queue (status): a few a turn and a few of each connection,
    // the others told to ask again; so one client's flood leaves room for the others' requests.
    auto& mine = requests_by_peer_[identity];
    if (++requests_this_turn_ > kMaxRequestsPerTurn || ++mine > kMaxRequestsPerPeerPerTurn) {
      send_to(identity, encode(Reply{false, std::string(kServiceBusy)}));
      return;
    }
    control_(peer, *message);
    return;
  }
  const double t = now();
  if (const auto* ready = std::get_if<Ready>(&*message)) {
    if (is_client(peer)) {
      spdlog::warn("refused a READY from {}: a client's key may not take tiles", peer.name);
      send_to(identity, encode(Goodbye{"this is a client's key: a client may not take tiles", true}));
      return;
    }
    if (peer.name.empty()) {
      // A connection back after its goodbye keeps its name (its failures, its record in each
      // job); a new one gets the next. The names of the last kMaxWorkers connections are kept.
      const auto named = std::find_if(connection_names_.begin(), connection_names_.end(),
                                      [&](const auto& n) { return n.first == identity; });
      if (named != connection_names_.end()) {
        peer.name = named->second;
      } else {
        peer.name = "connection " + std::to_string(++connections_);
        connection_names_.emplace_back(identity, peer.name);
        if (connection_names_.size() > kMaxWorkers) connection_names_.pop_front();
      }
    }
    const bool blocked =
        std::find(refused_.begin(), refused_.end(), peer.name) != refused_.end() ||
        std::any_of(jobs_.begin(), jobs_.end(),
                    [&](const auto& j) { return j->dispatcher.blocked(peer.name); });
    if (blocked) {
      spdlog::warn("refused worker {} ({}): blocklisted, its results failed {} times",
                   ready->worker, peer.name, kMaxFailures);
      send_to(identity, blocklisted_goodbye());
      return;
    }
    std::optional<std::size_t> known = find(identity);
    if (!known && alive() >= kMaxWorkers) {
      spdlog::warn("refused worker {} ({}): the farm already has {} workers", ready->worker,
                   peer.name, kMaxWorkers);
      send_to(identity, encode(Goodbye{"the farm is full", true}));
      return;
    }
    if (!known) {
      spdlog::info("worker {} ({}) joined, saying it is {} on {} with {} threads", peer.name,
                   peer.address.empty() ? "local" : peer.address, ready->worker, ready->host,
                   ready->threads);
      FarmWorker w;
      w.peer = peer;
      w.ready = *ready;
      w.heard = w.sent = t;
      workers_.push_back(w);
      known = workers_.size() - 1;
    } else {
      workers_[*known].ready = *ready;
      workers_[*known].heard = t;
    }
    for (const auto& job : jobs_) join(*job, workers_[*known]);
    return;
  }
  const std::optional<std::size_t> worker = find(identity);
  if (!worker) {
    // Not counted (never said READY, or declared dead): silence makes it reconnect and say READY.
    spdlog::debug("dropped a '{}' from a worker that is not on the farm", message_name(*message));
    return;
  }
  FarmWorker& w = workers_[*worker];
  w.heard = t;
  if (const auto* result = std::get_if<TileResult>(&*message)) {
    w.last_result = t;
    JobRun* job = job_of(result->id.job);
    const auto k = job ? job->dispatcher.find(identity) : std::nullopt;
    if (!job || !k) {
      // A cancelled or finished job's late result: nothing to assemble it into.
      spdlog::debug("dropped a result of job {:016x}, which is no longer on the farm",
                    result->id.job);
      return;
    }
    accept(*job, *k, *result, bytes, cost_start);
  } else if (const auto* failed = std::get_if<TileFailed>(&*message)) {
    JobRun* job = job_of(failed->id.job);
    const auto k = job ? job->dispatcher.find(identity) : std::nullopt;
    std::string why = "its job is no longer on the farm";
    if (job && k && job->dispatcher.fail(*k, *failed, why))
      spdlog::warn("worker {} ({}) could not render tile {} of frame {} of job {}: {}",
                   w.ready.worker, w.peer.name, failed->id.tile, failed->id.variant,
                   job->job.name, failed->reason);
    else
      spdlog::warn("dropped a failure report for tile {} of frame {} from {}: {}",
                   failed->id.tile, failed->id.variant, w.ready.worker, why);
  } else if (const auto* bye = std::get_if<Goodbye>(&*message)) {
    spdlog::info("worker {} left ({}): its tiles go to others", w.ready.worker, bye->reason);
    // Giving tiles back is no failure of the worker's.
    lose(*worker, "said goodbye: " + bye->reason);
  } else if (!std::holds_alternative<Heartbeat>(*message)) {
    spdlog::warn("dropped a '{}' from {}: only a master sends those", message_name(*message),
                 w.ready.worker);
  }
}

void Farm::accept(JobRun& job, std::size_t worker, const TileResult& result,
                  std::string_view bytes, Clock::time_point cost_start) {
  // The pixels are checked before anything else believes them; a variant out of range is
  // complete()'s to refuse.
  const std::string problem =
      result.id.variant < job.variants.size()
          ? check_tile(job.job, *job.variants[result.id.variant], result.tile)
          : std::string();
  std::string why;
  const double t = job.now();
  Dispatcher& d = job.dispatcher;
  const std::optional<std::size_t> done = d.complete(worker, result, problem, t, why);
  if (const auto f = find(d.workers()[worker].identity)) workers_[*f].credit = d.workers()[worker].credit;
  if (!done) {
    spdlog::warn("dropped a result for frame {} tile {} attempt {} of job {} from {} ({}): {}",
                 result.id.variant, result.id.tile, result.id.attempt, job.job.name,
                 d.workers()[worker].label, d.workers()[worker].peer, why);
    retire_if_blocked(job, worker);
    return;
  }
  if (job.checkpoint) job.checkpoint->write_later(result.id, bytes);
  ++job.run.results_received;
  if (job.run.last_message != messages_) {
    job.run.last_message = messages_;
    ++job.run.messages_received;
  }
  job.run.frames[result.id.variant].blit(result.tile);
  job.run.last_receive[result.id.variant] = t;
  Attempt& a = d.attempts()[*done];
  a.bytes_received = bytes.size();
  a.master_seconds = std::chrono::duration<double>(Clock::now() - cost_start).count();
}

void Farm::dispatch() {
  for (std::size_t i = 0; i < workers_.size(); ++i) {
    if (!workers_[i].alive || !workers_[i].reachable) continue;
    // What the worker holds of every job counts against its one credit (in leases).
    std::vector<std::optional<std::size_t>> in_job(jobs_.size());
    double units = 0.0;
    std::size_t tiles = 0;
    for (std::size_t j = 0; j < jobs_.size(); ++j) {
      in_job[j] = jobs_[j]->dispatcher.find(workers_[i].peer.identity);
      if (!in_job[j]) continue;
      units += jobs_[j]->dispatcher.held_units(*in_job[j]);
      tiles += jobs_[j]->dispatcher.workers()[*in_job[j]].held.size();
    }
    for (std::size_t j = 0; j < jobs_.size() && workers_[i].alive && workers_[i].reachable; ++j) {
      if (!in_job[j]) continue;
      JobRun& job = *jobs_[j];
      Dispatcher& d = job.dispatcher;
      const std::size_t k = *in_job[j];
      for (;;) {
        const double mine_units = d.held_units(k);
        const std::size_t mine_tiles = d.workers()[k].held.size();
        const std::vector<std::size_t> lease = d.assign_lease(
            k, job.now(), units - mine_units, tiles - mine_tiles, options_.max_lease_tiles);
        if (lease.empty()) break;
        FarmWorker& w = workers_[i];
        // One frame: the job text the first time, then the lease's tile requests.
        static_assert(kMaxLeaseTiles + 1 <= kMaxMessagesPerFrame,
                      "a lease and its job text must fit one frame");
        std::string frame;
        const bool with_job = !d.workers()[k].has_job;
        if (with_job) frame = job.job_frame;
        const std::size_t job_bytes = frame.size();
        std::vector<std::size_t> request_bytes;
        for (std::size_t attempt : lease) {
          const Attempt& a = d.attempts()[attempt];
          if (a.id.attempt > 0)
            spdlog::info("re-dispatched tile {} of frame {} of job {} (attempt {}) to {}",
                         a.id.tile, a.id.variant, job.job.name, a.id.attempt, d.workers()[k].label);
          const std::size_t before = frame.size();
          frame += encode(TileRequest{a.id, d.tasks()[a.task].rect});
          request_bytes.push_back(frame.size() - before);
        }
        if (w.last_job != job.id) {
          // A job boundary on this worker: how long it went without work, if it did.
          if (w.last_job != 0)
            boundaries_.push_back(Boundary{w.ready.worker, w.last_job, job.id,
                                           tiles == 0 ? std::max(0.0, now() - w.last_result)
                                                      : 0.0});
          w.last_job = job.id;
          ++w.jobs_served;
        }
        if (!send(i, frame)) break;
        if (with_job) d.workers()[k].has_job = true;
        ++job.run.messages_sent;
        job.run.requests_sent += lease.size();
        units += d.lease_units(d.attempts()[lease.front()].lease);
        tiles += lease.size();
        for (std::size_t n = 0; n < lease.size(); ++n) {
          Attempt& a = d.attempts()[lease[n]];
          // Each tile its request's bytes; the job text, when it went along, on the first.
          a.bytes_sent = request_bytes[n] + (n == 0 ? job_bytes : 0);
          spdlog::debug("dispatched tile {} of frame {} of job {} to {} (lease {}, {} tiles)",
                        a.id.tile, a.id.variant, job.id, w.ready.worker, a.lease, lease.size());
          double& first = job.run.first_dispatch[a.id.variant];
          if (first < 0.0) first = a.dispatch;
        }
      }
    }
  }
}

void Farm::keep_alive() {
  const std::string heartbeat = encode(Heartbeat{});
  const double t = now();
  for (std::size_t i = 0; i < workers_.size(); ++i)
    if (workers_[i].alive && workers_[i].reachable && t - workers_[i].sent >= kHeartbeatSeconds)
      send(i, heartbeat);
}

void Farm::lose(std::size_t worker, const std::string& farewell) {
  FarmWorker& w = workers_[worker];
  if (!w.alive) return;
  w.alive = false;
  for (const auto& job : jobs_)
    if (const auto k = job->dispatcher.find(w.peer.identity)) job->dispatcher.lose(*k, farewell);
}

void Farm::retire_if_blocked(JobRun& job, std::size_t job_worker) {
  const WorkerRecord& r = job.dispatcher.workers()[job_worker];
  if (!r.alive || !job.dispatcher.blocked(r.peer)) return;
  spdlog::warn("worker {} ({}) is blocklisted: its results failed the checks {} times", r.label,
               r.peer, kMaxFailures);
  // A peer whose results fail the checks is refused by the whole farm, not one job.
  if (std::find(refused_.begin(), refused_.end(), r.peer) == refused_.end()) {
    refused_.push_back(r.peer);
    // Bounded for a service that runs for weeks: a connection's name is dropped first (it is
    // refused again only while its name is remembered, connection_names_), then the oldest.
    if (refused_.size() > kMaxWorkers) {
      const auto plain = std::find_if(refused_.begin(), refused_.end(), [](const std::string& n) {
        return n.starts_with("connection ");
      });
      refused_.erase(plain != refused_.end() ? plain : refused_.begin());
    }
  }
  if (const auto f = find(r.identity)) {
    send(*f, blocklisted_goodbye());
    lose(*f, "blocklisted");
  }
}

void Farm::send_to(const std::string& identity, const std::string& frame) {
  // A peer that is not on the farm and may be gone already: nothing to do if it cannot be told.
  answer(identity, frame);
}

Farm::Offer Farm::offer(const std::string& identity, const std::string& frame) {
  try {
    return send_message(router_, identity, frame) ? Offer::sent : Offer::full;
  } catch (const zmq::error_t&) {
    return Offer::gone;  // ROUTER_MANDATORY: no such connection any more
  }
}

bool Farm::answer(const std::string& identity, const std::string& frame) {
  return offer(identity, frame) == Offer::sent;  // the client has gone, or reads nothing
}

bool Farm::send(std::size_t worker, const std::string& frame) {
  FarmWorker& w = workers_[worker];
  if (!w.reachable) return false;
  try {
    // Credit keeps every pipe short, so a full one means the worker is not reading.
    if (send_message(router_, w.peer.identity, frame)) {
      w.sent = now();
      return true;
    }
    spdlog::warn("worker {} is not reading: its tiles go to others", w.ready.worker);
  } catch (const zmq::error_t& e) {
    // ROUTER_MANDATORY: the connection is gone (EHOSTUNREACH).
    spdlog::warn("worker {} cannot be reached ({}): its tiles go to others", w.ready.worker,
                 e.what());
  }
  w.reachable = false;  // lost at the next turn, once what it sent before it went is read
  return false;
}

}  // namespace solidfarm
