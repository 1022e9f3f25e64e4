#include "master/service/service.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <future>
#include <stdexcept>
#include <thread>

#include <fmt/core.h>
#include <spdlog/spdlog.h>
#include <xmmintrin.h>
#include <nlohmann/json.hpp>

#include "core/stop_signal.h"
#include "master/checkpoint.h"
#include "master/local_workers.h"
#include "master/outputs.h"
#include "master/progress.h"

namespace solidfarm {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;

constexpr auto kPollSlice = std::chrono::milliseconds(100);
// A job's files go to a client in chunks of kTransferChunkBytes, at most kTransferBytesPerTurn a
// turn of the loop (5 ms while files are on their way) over every transfer, each no faster than
// its client reads: ZeroMQ then holds at most its high-water mark (1000 messages) of chunks for
// one client, 64 MiB, and at most kMaxTransfers clients' at once; no turn waits on a large file.
constexpr std::size_t kTransferChunkBytes = std::size_t{64} << 10;
constexpr std::size_t kTransferBytesPerTurn = std::size_t{4} << 20;
constexpr std::size_t kMaxTransfers = 8;
// A client whose queue stays full this long is given up. ZeroMQ makes room again only once half
// its high-water mark is read (500 chunks, 32 MiB): 120 s keeps a client that reads 0.3 MB/s.
constexpr double kTransferStallSeconds = 120.0;
// How often `serve` logs each running job's progress.
constexpr double kLogSeconds = 10.0;
// A status lists every queued and running job and at most this many finished ones, newest first.
constexpr std::size_t kStatusFinished = 100;
// The most jobs queued or running at once: a submit past it is refused. Each is read (its text
// checked against its hash) when the queue is ordered, and `status` lists them all.
constexpr std::size_t kMaxUnfinishedJobs = 1000;

double unix_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

}  // namespace

struct Service::Finishing {
  std::unique_ptr<JobRun> job;
  std::future<Finished> result;
};

Finished finish_job(JobRun& job, const std::string& endpoint, std::size_t workers, bool charts) {
  if (job.checkpoint) job.checkpoint->flush();
  Finished f;
  f.id = job.id;
  f.dir = job.out;
  f.frames = job.run.frames.size();
  f.workers = workers;
  f.wall_seconds = job.run.wall_seconds;
  // report.json's energy targets depend on the job alone (its textures' means by Monte Carlo:
  // about 40 ms of one core for figure 8), so they are computed on a thread of their own beside
  // the images, not after them; in the caller's floating-point state, which they were computed
  // in before (the bits of report.json stay the same).
  const unsigned fp_state = _mm_getcsr();
  std::future<ReportJson> energy = std::async(std::launch::async, [&job, fp_state] {
    _mm_setcsr(fp_state);
    return energy_targets(job.job);
  });
  // A SIGTERM from here on stops the images and the report too (images.cpp, report.cpp): the
  // files written so far are whole. (If the images throw, `energy`'s destructor waits for it.)
  f.images = write_images(job.job, job.run, job.dispatcher, job.out);
  f.report =
      write_report(job.job, job.run, job.dispatcher, endpoint, job.out, charts, energy.get());
  return f;
}

Service::Service(const ServiceOptions& options)
    : options_(options),
      queue_(options.state.empty() ? ":memory:" : (fs::path(options.state) / "state.sqlite").string()),
      farm_(options.farm) {
  farm_.on_control([this](const Peer& peer, const Message& m) { control(peer, m); });
  const std::vector<QueuedJob> waiting = queue_.runnable();
  if (!options.state.empty() && !waiting.empty())
    spdlog::info("recovering {}: {} jobs to resume or start", queue_.path(), waiting.size());
}

Service::~Service() {
  // Jobs still being finished (a stop): their threads end before their jobs are destroyed.
  for (auto& f : finishing_)
    if (f->result.valid()) f->result.wait();
}

std::string Service::job_dir(std::int64_t id) const {
  if (single_ && !options_.run_out.empty()) return options_.run_out;
  // Only the queue's own integer names a job's folder: nothing a client sends becomes a path
  // here (variant names become file names inside it, checked by the job's parser).
  return (fs::path(options_.state) / "jobs" / std::to_string(id)).string();
}

std::int64_t Service::submit(const std::string& source, const std::string& origin,
                             const std::string& client, int priority) {
  if (source.size() > kMaxJobSourceBytes)
    throw std::runtime_error(fmt::format("{}: the job is {} bytes; the farm takes at most {}",
                                         origin, source.size(), kMaxJobSourceBytes));
  if (priority < -kMaxPriority || priority > kMaxPriority)
    throw std::runtime_error(fmt::format("the priority {} is outside -{}..{}", priority,
                                         kMaxPriority, kMaxPriority));
  if (!single_ && queue_.unfinished() >= kMaxUnfinishedJobs)
    throw std::runtime_error(fmt::format(
        "the queue holds {} jobs still to render, as many as it takes: submit again when some "
        "have run", kMaxUnfinishedJobs));
  const Job job = parse_job(source, origin);
  if (static_cast<long>(job.tile) * job.tile > options_.farm.max_tile_pixels)
    throw JobError(origin, 0, 0,
                   fmt::format("tile {} is larger than this farm's tiles may be ({} pixels)",
                               job.tile, options_.farm.max_tile_pixels));
  if (!single_) {
    if (const std::string why = too_large(job); !why.empty())
      throw std::runtime_error(origin + ": the job's " + why);
  }
  const long tiles = static_cast<long>(variants_to_render(job).size() *
                                       split_into_tiles(job.width, job.height, job.tile).size());
  const std::int64_t id =
      queue_.add(job.name, origin, client, source, job_hash(source), priority, tiles, unix_now());
  maybe_runnable_ = true;
  spdlog::info("job {} ({}, from {}) queued by {} at priority {}: {} tiles", id, job.name, origin,
               client.empty() ? "this process" : client, priority, tiles);
  return id;
}

void Service::commit_written(JobRun& job) {
  if (!job.checkpoint) return;
  const std::vector<AttemptId> written = job.checkpoint->take_written();
  if (written.empty()) return;
  std::vector<TileKey> keys;
  keys.reserve(written.size());
  for (const AttemptId& id : written) keys.emplace_back(id.variant, id.tile);
  queue_.add_done_tiles(job.id, keys);
}

std::string Service::too_large(const Job& job) const {
  const std::size_t needs = frame_memory_bytes(job);
  if (needs <= options_.max_job_memory) return {};
  return fmt::format("frames take {} MiB of the master's memory; this farm takes at most {} MiB "
                     "(serve --max-job-memory)",
                     needs >> 20, options_.max_job_memory >> 20);
}

void Service::activate() {
  if (farm_.alive() != workers_seen_) {
    workers_seen_ = farm_.alive();
    maybe_runnable_ = true;
  }
  if (!maybe_runnable_) return;
  for (;;) {
    if (farm_.jobs().size() >= kMaxActiveJobs) return;
    // A job starts when a worker can take its first tile: until then the queue, not the farm,
    // orders it (and a job submitted to an empty farm does not jump a higher priority's place).
    if (!single_ && farm_.alive() == 0) return;
    for (const auto& j : farm_.jobs())
      if (j->has_waiting()) return;
    const auto busy = [&](const QueuedJob& q) {
      for (const auto& j : farm_.jobs())
        if (j->id == q.id || j->hash == q.hash) return true;  // one job of a text at a time
      for (const auto& f : finishing_)
        if (f->job->id == q.id) return true;
      for (const auto& e : ended_)
        if (e->id == q.id) return true;
      return false;
    };
    std::optional<QueuedJob> next;
    for (QueuedJob& q : queue_.runnable())
      if (!busy(q)) {
        next = std::move(q);
        break;
      }
    if (!next) {
      maybe_runnable_ = false;
      return;
    }
    // A restarted service resumes what it was running: its tiles on disk are kept.
    const bool resume = next->state == JobState::running || (single_ && options_.run_resume);
    std::unique_ptr<JobRun> run;
    try {
      Job job = parse_job(next->source, next->origin);
      if (!single_) {
        // Its frames are allocated whole when it comes on: it waits while the farm's jobs would
        // pass the bound together, and one that alone would (queued under a larger bound) fails
        // here rather than take the service down at every start.
        std::size_t on_farm = 0;  // the jobs on the farm, and those whose outputs are written
        for (const auto& j : farm_.jobs()) on_farm += frame_memory_bytes(j->job);
        for (const auto& f : finishing_) on_farm += frame_memory_bytes(f->job->job);
        if (const std::string why = too_large(job); !why.empty())
          throw std::runtime_error("its " + why);
        if (on_farm + frame_memory_bytes(job) > options_.max_job_memory) {
          maybe_runnable_ = false;  // looked at again when a job on the farm ends (end())
          return;
        }
      }
      run = std::make_unique<JobRun>(next->id, std::move(job), job_dir(next->id), resume);
    } catch (const std::exception& e) {
      spdlog::error("job {} ({}) cannot start: {}", next->id, next->name, e.what());
      if (single_) throw;
      queue_.finish(next->id, JobState::failed, e.what(), unix_now());
      continue;
    }
    if (resume) {
      // Tiles the queue says were done whose files are not whole on disk are rendered again.
      std::size_t lost = 0;
      const std::size_t tiles_a_frame = run->dispatcher.tile_count() / run->variants.size();
      for (const auto& [variant, tile] : queue_.done_tiles(next->id)) {
        const std::size_t task = static_cast<std::size_t>(variant) * tiles_a_frame + tile;
        if (tile >= tiles_a_frame || task >= run->dispatcher.tasks().size() ||
            !run->dispatcher.tasks()[task].restored)
          ++lost;
      }
      if (lost > 0)
        spdlog::warn("job {}: {} tiles the queue records as done are not whole on disk: "
                     "rendering them again", next->id, lost);
    }
    queue_.start(next->id, unix_now());
    spdlog::info("job {} ({}) on the farm{}: {} tiles, {} to render, {} workers", next->id,
                 next->name, resume ? " again" : "", run->dispatcher.tile_count(),
                 run->dispatcher.tile_count() - run->dispatcher.tiles_restored(), farm_.alive());
    JobRun& added = farm_.add(std::move(run));
    commit_written(added);
  }
}

void Service::end(std::unique_ptr<JobRun> job) {
  commit_written(*job);
  maybe_runnable_ = true;
  if (single_) {
    ended_.push_back(std::move(job));
    return;
  }
  if (!job->failure.empty()) {
    spdlog::error("job {} ({}) failed: {}", job->id, job->job.name, job->failure);
    queue_.finish(job->id, JobState::failed, job->failure, unix_now());
    return;
  }
  spdlog::info("job {} ({}): every tile done in {:.2f} s; writing its images and report",
               job->id, job->job.name, job->run.wall_seconds);
  auto f = std::make_unique<Finishing>();
  f->job = std::move(job);
  JobRun* run = f->job.get();
  const std::string endpoint = farm_.endpoint();
  const std::size_t workers = run->dispatcher.workers().size();
  const bool charts = options_.charts;
  // Off the poll loop's thread: a report's charts take seconds, and the workers' heartbeats
  // must be answered meanwhile.
  f->result = std::async(std::launch::async, [run, endpoint, workers, charts] {
    return finish_job(*run, endpoint, workers, charts);
  });
  finishing_.push_back(std::move(f));
}

void Service::collect_finished(bool wait) {
  for (auto it = finishing_.begin(); it != finishing_.end();) {
    Finishing& f = **it;
    if (!wait && f.result.wait_for(std::chrono::seconds(0)) != std::future_status::ready) {
      ++it;
      continue;
    }
    commit_written(*f.job);
    try {
      const Finished done = f.result.get();
      commit_written(*f.job);
      queue_.finish(f.job->id, JobState::done, "", unix_now());
      spdlog::info("job {} ({}) done: {}/ ({} images, report {})", f.job->id, f.job->job.name,
                   done.dir, done.images.size(), done.report);
    } catch (const std::exception& e) {
      if (stop_requested) {
        // Stopped while its report was written: it stays running, and a restart finishes it
        // from its tiles on disk.
        spdlog::warn("job {} ({}): stopped while its report was written; a restart finishes it",
                     f.job->id, f.job->job.name);
      } else {
        spdlog::error("job {} ({}) failed writing its outputs: {}", f.job->id, f.job->job.name,
                      e.what());
        queue_.finish(f.job->id, JobState::failed, std::string("writing its outputs: ") + e.what(),
                      unix_now());
      }
    }
    it = finishing_.erase(it);
    maybe_runnable_ = true;
  }
}

bool Service::step(std::size_t quorum) {
  // Files on their way are sent a few chunks a turn: the turn then waits little for messages.
  const bool met =
      farm_.turn(transfers_.empty() ? kPollSlice : std::chrono::milliseconds(5), quorum);
  pump_transfers();
  for (const auto& j : farm_.jobs()) commit_written(*j);
  for (auto& ended : farm_.take_ended()) end(std::move(ended));
  collect_finished(false);
  activate();
  return met;
}

void Service::log_progress() {
  const double t = farm_.now();
  if (t - logged_ < kLogSeconds) return;
  logged_ = t;
  for (const auto& j : farm_.jobs())
    spdlog::info("job {} ({}): {}/{} tiles, {} workers alive", j->id, j->job.name,
                 j->dispatcher.tiles_done(), j->dispatcher.tile_count(), farm_.alive());
}

void Service::serve(const std::atomic<bool>& stop) {
  activate();
  spdlog::info("serving on {}: {} workers may connect; `solidfarm-master submit JOB --to {}`",
               farm_.endpoint(), farm_.alive(), farm_.endpoint());
  while (!stop) {
    step(0);
    log_progress();
  }
  spdlog::info("stopping: no more tiles go out; keeping every finished tile");
  for (const auto& j : farm_.jobs()) {
    if (j->checkpoint) j->checkpoint->flush();
    commit_written(*j);
  }
  collect_finished(true);
  farm_.say_goodbye("the service is stopping");
}

std::unique_ptr<JobRun> Service::run(std::int64_t id, LocalWorkers* local,
                                     const std::atomic<bool>& stop, std::size_t quorum) {
  single_ = true;
  const std::optional<QueuedJob> queued = queue_.get(id);
  if (!queued) throw std::runtime_error("no job " + std::to_string(id));
  activate();
  if (farm_.jobs().empty()) throw std::runtime_error("job " + std::to_string(id) + " did not start");
  const JobRun& job = *farm_.jobs().front();
  Progress progress(job.dispatcher.tile_count());
  spdlog::info("job {} ({:016x}): {} tiles in {} frames, waiting for workers on {}", job.job.name,
               job.hash, job.dispatcher.tile_count(), job.variants.size(), farm_.endpoint());
  while (ended_.empty()) {
    if (stop) {
      farm_.say_goodbye("the master was stopped");
      throw std::runtime_error("stopped by a signal before the job was done");
    }
    if (local && (quorum > 0 || farm_.alive() == 0)) {
      const std::size_t running = local->running();
      if (running == 0 && farm_.alive() == 0)
        throw std::runtime_error("every local worker has ended (the last with " +
                                 local->last_exit() + ") before the job was done");
      // A local worker that died before joining lowers the quorum rather than stall it.
      quorum = std::min(quorum, running);
    }
    const std::size_t done = farm_.jobs().empty() ? 0 : farm_.jobs().front()->dispatcher.tiles_done();
    const double t = farm_.jobs().empty() ? 0.0 : farm_.jobs().front()->now();
    // The quorum is counted inside the turn, after its READYs: counted before it, the READY
    // that met it waited a whole poll slice (100 ms) for its first tiles.
    // Met once, it stays met: a worker lost later (even in the same turn, after the tiles went
    // out) does not hold the others' tiles back.
    if (step(quorum)) quorum = 0;
    progress.update(done, farm_.alive(), t, farm_.endpoint());
  }
  std::unique_ptr<JobRun> ended = std::move(ended_.front());
  ended_.clear();
  if (!ended->failure.empty()) {
    farm_.say_goodbye(ended->checkpoint && !ended->checkpoint->error().empty()
                          ? "the master cannot keep its tiles"
                          : "the job failed");
    throw std::runtime_error(ended->failure);
  }
  if (ended->checkpoint) ended->checkpoint->flush();
  progress.finish(farm_.alive(), ended->run.wall_seconds);
  farm_.say_goodbye("the job is done");
  queue_.finish(id, JobState::done, "", unix_now());
  return ended;
}

// ---------------------------------------------------------------------------------------------
// The control connection: submit, status, cancel, files.

namespace {

Json job_json(const QueuedJob& q, const JobRun* live) {
  Json j;
  j["id"] = q.id;
  j["name"] = q.name;
  j["origin"] = q.origin;
  j["client"] = q.client;
  j["state"] = job_state_name(q.state);
  j["priority"] = q.priority;
  j["tiles"] = q.tiles;
  long done = q.tiles_done;
  std::size_t on = 0;
  double eta = -1.0;
  if (live) {
    done = static_cast<long>(live->dispatcher.tiles_done());
    for (const WorkerRecord& w : live->dispatcher.workers())
      if (w.alive && !w.held.empty()) ++on;
    const double t = live->now();
    const long rendered = done - static_cast<long>(live->dispatcher.tiles_restored());
    if (rendered > 0 && t > 0.0)
      eta = static_cast<double>(q.tiles - done) * t / static_cast<double>(rendered);
  }
  if (q.state == JobState::done) done = q.tiles;
  j["tiles_done"] = done;
  j["workers"] = on;
  j["submitted"] = q.submitted;
  j["started"] = q.started;
  j["finished"] = q.finished;
  j["eta_seconds"] = eta;
  j["error"] = q.error;
  return j;
}

}  // namespace

std::string Service::status_json(std::int64_t id) const {
  const auto live = [&](std::int64_t job) -> const JobRun* {
    for (const auto& j : farm_.jobs())
      if (j->id == job) return j.get();
    return nullptr;
  };
  if (id != 0) {
    const std::optional<QueuedJob> q = queue_.get(id);
    if (!q) return {};
    Json j = job_json(*q, live(id));
    j["dir"] = job_dir(id);
    return j.dump();
  }
  Json s;
  s["endpoint"] = farm_.endpoint();
  s["now"] = unix_now();
  Json workers = Json::array();
  for (const FarmWorker& w : farm_.workers()) {
    if (!w.alive) continue;
    workers.push_back({{"name", w.peer.name},
                       {"says", w.ready.worker},
                       {"threads", w.ready.threads},
                       {"jobs_served", w.jobs_served}});
  }
  s["workers"] = workers;
  Json jobs = Json::array();
  // Every job still to render (at most kMaxUnfinishedJobs) and the last kStatusFinished others,
  // read without their texts: a status costs what it shows, not the queue's whole history.
  for (const QueuedJob& q : queue_.overview(kStatusFinished))
    jobs.push_back(job_json(q, live(q.id)));
  s["jobs"] = jobs;
  Json gaps = Json::array();
  for (const Boundary& b : farm_.boundaries())
    gaps.push_back({{"worker", b.worker}, {"from", b.from}, {"to", b.to}, {"gap_seconds", b.gap_seconds}});
  s["boundaries"] = gaps;
  return s.dump();
}

// One client's files on their way: the list checked when it asked, the chunk waiting for room in
// its queue, and how far it has got.
struct Service::Transfer {
  std::string identity;
  std::int64_t id = 0;
  std::vector<std::pair<fs::path, std::string>> files;  // (path, name the client is told)
  std::size_t next_file = 0;  // the file being read is files[next_file - 1]
  std::ifstream in;
  std::string pending;  // an encoded FilePart the client's queue had no room for yet
  bool opened = false;  // files[next_file - 1] is open in `in`
  bool closing = false;  // `pending` is the closing Reply
  std::size_t bytes = 0;
  double progress = 0.0;  // the farm's clock when the client's queue last took a chunk
};

void Service::send_files(const std::string& identity, std::int64_t id) {
  const std::optional<QueuedJob> q = queue_.get(id);
  if (!q) {
    farm_.answer(identity, encode(Reply{false, "no job " + std::to_string(id)}));
    return;
  }
  if (q->state != JobState::done) {
    farm_.answer(identity, encode(Reply{false, fmt::format("job {} is {}, not done: it has no "
                                                           "images yet", id,
                                                           job_state_name(q->state))}));
    return;
  }
  if (std::any_of(transfers_.begin(), transfers_.end(),
                  [&](const auto& t) { return t->identity == identity; })) {
    farm_.answer(identity, encode(Reply{false, "files are already on their way to this connection"}));
    return;
  }
  if (transfers_.size() >= kMaxTransfers) {
    farm_.answer(identity, encode(Reply{false, std::string(kServiceBusy)}));
    return;
  }
  auto t = std::make_unique<Transfer>();
  t->identity = identity;
  t->id = id;
  t->progress = farm_.now();
  const fs::path dir = job_dir(id);
  for (const std::string sub : {"", "maps"}) {
    const fs::path folder = sub.empty() ? dir : dir / sub;
    std::error_code error;
    if (!fs::is_directory(folder, error)) continue;
    for (const fs::directory_entry& e : fs::directory_iterator(folder)) {
      const std::string name = e.path().filename().string();
      if (!e.is_regular_file() || e.is_symlink() || !file_name_problem(name).empty()) continue;
      t->files.emplace_back(e.path(), sub.empty() ? name : sub + "/" + name);
    }
  }
  std::sort(t->files.begin(), t->files.end());
  transfers_.push_back(std::move(t));
}

void Service::pump_transfers() {
  // Each transfer its share of the turn's bytes (at least a chunk), so that a fast client does
  // not take every turn's and leave another looking stalled.
  const std::size_t share =
      transfers_.empty() ? 0
                         : std::max(kTransferChunkBytes, kTransferBytesPerTurn / transfers_.size());
  for (auto it = transfers_.begin(); it != transfers_.end();) {
    Transfer& t = **it;
    bool finished = false, gone = false, full = false;
    std::size_t budget = share;
    while (budget > 0) {
      if (t.pending.empty() && !t.opened && t.next_file == t.files.size()) {
        // Every file sent: the closing Reply, which waits for room like the chunks.
        t.pending =
            encode(Reply{true, fmt::format("{} files, {} bytes", t.files.size(), t.bytes)});
        t.closing = true;
      }
      if (t.pending.empty()) {
        // The next chunk: of the open file, or the next file's first (an empty file is one chunk).
        if (!t.opened) {
          t.in = std::ifstream(t.files[t.next_file++].first, std::ios::binary);
          t.opened = true;
        }
        std::string chunk(kTransferChunkBytes, '\0');
        t.in.read(chunk.data(), static_cast<std::streamsize>(chunk.size()));
        chunk.resize(static_cast<std::size_t>(t.in.gcount()));
        const bool last = !t.in || t.in.peek() == std::char_traits<char>::eof();
        if (last) t.opened = false;
        t.bytes += chunk.size();
        t.pending = encode(FilePart{t.files[t.next_file - 1].second, std::move(chunk), last});
      }
      const Farm::Offer offered = farm_.offer(t.identity, t.pending);
      if (offered == Farm::Offer::full) {  // it reads slower than this: the next turn
        full = true;
        break;
      }
      if (offered == Farm::Offer::gone) {
        gone = true;
        break;
      }
      budget -= std::min(budget, t.pending.size());
      t.pending.clear();
      t.progress = farm_.now();
      if (t.closing) {
        finished = true;
        break;
      }
    }
    if (finished) {
      it = transfers_.erase(it);
      continue;
    }
    // Stalled only while its queue stays full: a turn that had room for it is progress.
    if (!full) t.progress = farm_.now();
    if (gone || farm_.now() - t.progress > kTransferStallSeconds) {
      spdlog::warn("job {}: the client {} while its files were sent", t.id,
                   gone ? "went away" : "stopped reading");
      it = transfers_.erase(it);
      continue;
    }
    ++it;
  }
}

void Service::control(const Peer& peer, const Message& message) {
  const std::string& to = peer.identity;
  const std::string client = peer.name.empty() ? "loopback " + peer.address : peer.name;
  if (const auto* s = std::get_if<Submit>(&message)) {
    if (single_) {
      farm_.answer(to, encode(Reply{false, "this master runs one job (`run`): submit to a "
                                          "`solidfarm-master serve`"}));
      return;
    }
    try {
      const std::int64_t id = submit(s->source, s->origin, client, s->priority);
      farm_.answer(to, encode(Reply{true, Json{{"id", id}}.dump()}));
    } catch (const std::exception& e) {
      spdlog::warn("refused a job from {}: {}", client, e.what());
      farm_.answer(to, encode(Reply{false, e.what()}));
    }
    return;
  }
  const auto& r = std::get<Request>(message);
  if (r.verb == "status") {
    const std::string text = status_json(static_cast<std::int64_t>(r.job));
    farm_.answer(to, encode(text.empty() ? Reply{false, "no job " + std::to_string(r.job)}
                                         : Reply{true, text}));
  } else if (r.verb == "cancel" && single_) {
    // `run` ends when its one job does: a job taken off its farm would leave it waiting forever.
    farm_.answer(to, encode(Reply{false, "this master runs one job (`run`): stop it with Ctrl-C "
                                         "or SIGTERM where it runs"}));
  } else if (r.verb == "cancel") {
    const auto id = static_cast<std::int64_t>(r.job);
    const std::optional<QueuedJob> q = queue_.get(id);
    if (!q) {
      farm_.answer(to, encode(Reply{false, "no job " + std::to_string(r.job)}));
    } else if (is_final(q->state) ||
               std::any_of(finishing_.begin(), finishing_.end(),
                           [&](const auto& f) { return f->job->id == id; })) {
      farm_.answer(to, encode(Reply{false, fmt::format("job {} is {}: nothing to cancel", id,
                                                       is_final(q->state)
                                                           ? job_state_name(q->state)
                                                           : "writing its report")}));
    } else {
      // Off the farm at once: no tile of it goes out after this answer, its late results are
      // dropped, and the next job comes on in this same turn of the loop.
      maybe_runnable_ = true;
      std::unique_ptr<JobRun> removed = farm_.remove(id);
      if (removed) commit_written(*removed);
      removed.reset();  // its frames go before the next job's come
      queue_.finish(id, JobState::cancelled, "cancelled by " + client, unix_now());
      spdlog::info("job {} ({}) cancelled by {}", id, q->name, client);
      activate();
      farm_.answer(to, encode(Reply{true, fmt::format("job {} cancelled", id)}));
    }
  } else if (r.verb == "files") {
    send_files(to, static_cast<std::int64_t>(r.job));
  } else {
    farm_.answer(to, encode(Reply{false, "unknown request '" + r.verb +
                                             "': status, cancel or files"}));
  }
}

}  // namespace solidfarm
