#include "master/dispatcher.h"

#include <algorithm>
#include <cmath>

namespace solidfarm {

namespace {

// How many frames before a frame order its pending tiles (Dispatcher::frames_before).
constexpr std::size_t kFramesBefore = 3;

}  // namespace

const char* state_name(AttemptState state) {
  switch (state) {
    case AttemptState::in_flight:
      return "in_flight";
    case AttemptState::done:
      return "done";
    case AttemptState::lost:
      return "lost";
    case AttemptState::superseded:
      return "superseded";
    case AttemptState::rejected:
      return "rejected";
  }
  return "?";
}

Dispatcher::Dispatcher(std::uint64_t job, const std::vector<double>& estimate_seconds_per_pixel,
                       const std::vector<Rect>& tiles, std::vector<std::uint32_t> families,
                       std::vector<std::uint32_t> views)
    : job_(job),
      estimate_(estimate_seconds_per_pixel),
      slowest_(estimate_seconds_per_pixel.size(), 0.0),
      family_(std::move(families)),
      view_(std::move(views)),
      rendered_seconds_(estimate_seconds_per_pixel.size(), 0.0),
      rendered_pixels_(estimate_seconds_per_pixel.size(), 0.0),
      tiles_per_variant_(tiles.size()) {
  for (const Rect& r : tiles) tile_pixels_ = std::max(tile_pixels_, static_cast<double>(r.area()));
  if (family_.size() != estimate_.size()) {  // no families given: every variant its own
    family_.resize(estimate_.size());
    for (std::size_t v = 0; v < family_.size(); ++v) family_[v] = static_cast<std::uint32_t>(v);
  }
  if (view_.size() != estimate_.size()) view_.assign(estimate_.size(), 0);  // one view for all
  tasks_.reserve(estimate_.size() * tiles.size());
  pending_.resize(estimate_.size());
  opened_.assign(estimate_.size(), false);
  ordered_with_.assign(estimate_.size(), 0);
  done_in_frame_.resize(estimate_.size());
  for (std::size_t v = 0; v < estimate_.size(); ++v)
    for (std::size_t t = 0; t < tiles.size(); ++t) {
      pending_[v].push_back(tasks_.size());
      Task task;
      task.variant = static_cast<std::uint32_t>(v);
      task.tile = static_cast<std::uint32_t>(t);
      task.rect = tiles[t];
      tasks_.push_back(std::move(task));
    }
}

std::size_t Dispatcher::ready(const Peer& peer, const Ready& ready, double now) {
  if (const auto known = find(peer.identity)) {
    WorkerRecord& w = workers_[*known];
    w.threads = ready.threads;
    w.credit = std::min<std::size_t>(w.credit, w.threads + 1);
    w.heard = now;
    return *known;
  }
  // The same connection back after its goodbye: the same record, alive again.
  for (std::size_t i = 0; i < workers_.size(); ++i) {
    WorkerRecord& gone = workers_[i];
    if (gone.alive || gone.identity != peer.identity || gone.peer != peer.name) continue;
    gone.alive = true;
    gone.farewell.clear();
    gone.has_job = false;
    gone.label = ready.worker;
    gone.host = ready.host;
    gone.threads = ready.threads;
    gone.credit = std::min<std::size_t>(kInitialCredit, gone.threads + 1);
    gone.heard = gone.sent = now;
    return i;
  }
  WorkerRecord w;
  w.identity = peer.identity;
  w.peer = peer.name;
  w.address = peer.address;
  w.label = ready.worker;
  w.host = ready.host;
  w.threads = ready.threads;
  w.credit = std::min<std::size_t>(kInitialCredit, w.threads + 1);
  w.heard = now;
  w.sent = now;
  w.seconds_per_pixel.assign(estimate_.size(), 0.0);
  w.rendered_seconds.assign(estimate_.size(), 0.0);
  w.rendered_pixels.assign(estimate_.size(), 0.0);
  for (std::size_t i = 0; i < workers_.size(); ++i)
    if (!workers_[i].alive && workers_[i].dispatched == 0) {
      workers_[i] = std::move(w);  // no attempt names the one it replaces
      return i;
    }
  workers_.push_back(std::move(w));
  return workers_.size() - 1;
}

std::optional<std::size_t> Dispatcher::find(const std::string& identity) const {
  for (std::size_t i = 0; i < workers_.size(); ++i)
    if (workers_[i].alive && workers_[i].identity == identity) return i;
  return std::nullopt;
}

double Dispatcher::expected_seconds_per_pixel(std::size_t worker, std::size_t variant) const {
  const double own = workers_[worker].seconds_per_pixel[variant];
  if (own > 0.0) return own;
  if (slowest_[variant] > 0.0) return slowest_[variant];
  return estimate_[variant];
}

double Dispatcher::relative_weight(const Task& t) {
  // A tile measured at no cost (the sky) still weighs something: its lease stays bounded by
  // kLeaseSeconds, and its pixels count in its variant's cost a pixel.
  return std::max(t.relative_cost, 1e-3);
}

double Dispatcher::mean_seconds_per_pixel(std::size_t worker, std::size_t variant) const {
  // Only over at least a whole tile's pixels of relative cost 1: a frame's first tile back may be
  // a background tile weighted by the relative costs of frames of another scene, and its few
  // microseconds once sized a lease of a stability frame's twelve dearest tiles, 5 s of work
  // (docs/farm.md "What is left").
  const WorkerRecord& w = workers_[worker];
  if (w.rendered_pixels[variant] >= tile_pixels_ && w.rendered_seconds[variant] > 0.0)
    return w.rendered_seconds[variant] / w.rendered_pixels[variant];
  if (rendered_pixels_[variant] >= tile_pixels_ && rendered_seconds_[variant] > 0.0)
    return rendered_seconds_[variant] / rendered_pixels_[variant];
  return 0.0;
}

std::vector<std::size_t> Dispatcher::frames_before(std::size_t frame) const {
  std::vector<std::size_t> before;
  for (std::size_t g = frame; g-- > 0 && before.size() < kFramesBefore;)
    if (view_[g] == view_[frame]) before.push_back(g);
  return before;
}

bool Dispatcher::informed(std::size_t frame) const {
  // Measured in this run, every tile: a frame restored from a checkpoint, wholly or in part, has
  // no costs to order by (order_by_estimate reads done_in_frame_ only).
  for (const std::size_t g : frames_before(frame))
    if (done_in_frame_[g].size() == tiles_per_variant_) return true;
  return false;
}

double Dispatcher::borrowed_seconds_per_pixel(std::size_t worker, std::size_t variant) const {
  const std::size_t n = estimate_.size();
  for (std::size_t step = 1; step < n; ++step)
    for (const std::size_t u : {variant - step, variant + step}) {  // earlier first; wraps past n
      if (u >= n || family_[u] != family_[variant] || !(estimate_[u] > 0.0)) continue;
      const double mean = mean_seconds_per_pixel(worker, u);
      if (mean > 0.0) return mean * estimate_[variant] / estimate_[u];
    }
  return 0.0;
}

std::optional<std::size_t> Dispatcher::take(std::deque<std::size_t>& queue,
                                            const WorkerRecord& w,
                                            std::optional<std::uint32_t> variant) {
  const auto holds = [&](std::size_t task) {
    const bool held = std::any_of(w.held.begin(), w.held.end(),
                                  [&](std::size_t a) { return attempts_[a].task == task; });
    return held || has_failed(tasks_[task], w.peer);
  };
  for (auto it = queue.begin(); it != queue.end();) {
    const Task& t = tasks_[*it];
    if (t.done || t.fresh > 0) {
      it = queue.erase(it);  // finished meanwhile, or another worker took it meanwhile
      continue;
    }
    // A retry for another worker: one that does not hold it, nor said it cannot render it.
    if (holds(*it) || (variant && t.variant != *variant)) {
      ++it;
      continue;
    }
    const std::size_t chosen = *it;
    queue.erase(it);
    return chosen;
  }
  return std::nullopt;
}

void Dispatcher::order_by_estimate(std::size_t frame) {
  std::vector<double> relative(tiles_per_variant_, 0.0), measured(tiles_per_variant_, 0.0);
  // A tile's cost is its render threads' CPU time over the worker's threads, not its wall time:
  // a render preempted by another process is no dearer for it. By wall time, on a loaded machine,
  // a background tile that waited for a core 10 ms was taken for dearer than the one dear tile of
  // its frame, and the next frame sent that tile first (Farm.TilesGoOutDearestFirst failed about
  // 1 run in 20 beside two busy loops). Over the threads, so that workers of different sizes
  // compare (a tile's CPU time grows with the threads that spin for it), and so that a peer's
  // claim stays within its attempt's time out (complete() bounds the CPU time by that times the
  // threads it claims), as a wall time does: one claiming 4096 threads cannot make a tile 4096
  // times dearer than its answer took. These relative costs weigh the tiles in the leases' sizes
  // too; the seconds they scale are wall time (mean_seconds_per_pixel).
  const auto per_pixel = [&](std::size_t a) {
    const Attempt& at = attempts_[a];
    const double threads = std::max<double>(1.0, workers_[at.worker].threads);
    return at.cpu_seconds / threads / static_cast<double>(tasks_[at.task].rect.area());
  };
  for (const std::size_t g : frames_before(frame)) {
    const std::vector<std::size_t>& done = done_in_frame_[g];
    if (done.empty()) continue;
    double mean = 0.0;
    for (std::size_t a : done) mean += per_pixel(a);
    mean /= static_cast<double>(done.size());
    if (!(mean > 0.0)) continue;
    for (std::size_t a : done) {
      relative[attempts_[a].id.tile] += per_pixel(a) / mean;
      measured[attempts_[a].id.tile] += 1.0;
    }
  }
  const auto cost = [&](std::size_t task) {
    const Task& t = tasks_[task];
    const double r = measured[t.tile] > 0.0 ? relative[t.tile] / measured[t.tile] : 1.0;
    return r * static_cast<double>(t.rect.area());
  };
  // Every tile of the frame, pending or not: one in flight is weighted by it when it comes back.
  for (std::size_t t = 0; t < tiles_per_variant_; ++t)
    tasks_[frame * tiles_per_variant_ + t].relative_cost =
        measured[t] > 0.0 ? relative[t] / measured[t] : 1.0;
  std::stable_sort(pending_[frame].begin(), pending_[frame].end(),
                   [&](std::size_t a, std::size_t b) { return cost(a) > cost(b); });
}

std::optional<std::size_t> Dispatcher::next_task(const WorkerRecord& w,
                                                std::optional<std::uint32_t> variant) {
  std::optional<std::size_t> chosen = take(retry_, w, variant);
  if (variant) {
    if (!chosen && current_ == *variant && current_ < pending_.size())
      chosen = take(pending_[current_], w);
    return chosen;
  }
  for (; !chosen && current_ < pending_.size(); ++current_) {
    std::size_t measured = 0;
    for (const std::size_t g : frames_before(current_)) measured += done_in_frame_[g].size();
    if (!opened_[current_] || measured != ordered_with_[current_]) {
      order_by_estimate(current_);
      opened_[current_] = true;
      ordered_with_[current_] = measured;
    }
    chosen = take(pending_[current_], w);
    if (chosen) break;  // the frame may have more
  }
  return chosen;
}

std::size_t Dispatcher::start(std::size_t worker, std::size_t task, double now,
                              std::size_t tiles_elsewhere, std::uint64_t lease) {
  WorkerRecord& w = workers_[worker];
  Task& t = tasks_[task];
  Attempt a;
  a.id = AttemptId{job_, t.variant, t.tile, t.attempts++};
  a.task = task;
  a.worker = worker;
  a.lease = lease;
  a.dispatch = now;
  ++w.dispatched;
  if (a.id.attempt == 0) ++first_dispatches_;
  // The worker renders its tiles one after another: this one waits for those it already holds.
  const double expected = expected_seconds_per_pixel(worker, t.variant) *
                          static_cast<double>(t.rect.area()) *
                          static_cast<double>(w.held.size() + tiles_elsewhere + 1);
  const bool measured = w.seconds_per_pixel[t.variant] > 0.0 || slowest_[t.variant] > 0.0;
  double budget = std::max(kMinDeadlineSeconds, kDeadlineSlack * expected);
  if (!measured) budget = std::min(budget, kMaxFirstDeadlineSeconds);
  // Measured times are what workers say (bounded by each attempt's time out: complete()); what
  // rounds of such claims can grow a deadline to is bounded by the job's own estimate.
  const double by_estimate = kDeadlineSlack * estimate_[t.variant] *
                             static_cast<double>(t.rect.area()) *
                             static_cast<double>(w.held.size() + tiles_elsewhere + 1);
  budget = std::min(budget,
                    std::max(kMaxFirstDeadlineSeconds, kMaxDeadlineOverEstimate * by_estimate));
  a.deadline = now + budget;
  ++t.fresh;
  t.unplaceable_since = -1.0;  // taken: a wait for a worker starts afresh if it comes back
  t.tries.push_back(attempts_.size());
  attempts_.push_back(a);
  w.held.push_back(attempts_.size() - 1);
  return attempts_.size() - 1;
}

double Dispatcher::held_units(std::size_t worker, bool bound_leases_whole) const {
  // A lease's attempts sit side by side in `held` (assign_lease starts them one after another, and
  // answered ones are erased in place), so a lease begins wherever the lease id changes: one pass,
  // not a search of the earlier ones for each (a peer claiming 4096 threads may hold thousands).
  const std::vector<std::size_t>& held = workers_[worker].held;
  double units = 0.0;
  for (std::size_t i = 0; i < held.size(); ++i)
    if (i == 0 || attempts_[held[i]].lease != attempts_[held[i - 1]].lease)
      units += bound_leases_whole && lease_at_bound_[attempts_[held[i]].lease - 1]
                   ? 1.0
                   : lease_units(attempts_[held[i]].lease);
  return units;
}

std::optional<std::size_t> Dispatcher::assign(std::size_t worker, double now) {
  const std::vector<std::size_t> lease = assign_lease(worker, now, 0, 0, 1);
  if (lease.empty()) return std::nullopt;
  return lease.front();
}

std::vector<std::size_t> Dispatcher::assign_lease(std::size_t worker, double now,
                                                  double units_elsewhere,
                                                  std::size_t tiles_elsewhere,
                                                  std::size_t max_tiles) {
  std::vector<std::size_t> lease;
  WorkerRecord& w = workers_[worker];
  if (!w.alive || held_units(worker) + units_elsewhere >= static_cast<double>(w.capacity()))
    return lease;
  // A lease that opens the next frame before that frame's order stands on the costs of the
  // frames before it (informed) counts the leases short at their tile bound as whole units: their
  // shares let a worker hold more of them, and it must not take a frame's tiles in the order
  // that the costs coming back would change (Farm.TilesGoOutDearestFirst).
  const bool opens_unordered = retry_.empty() && current_ + 1 < pending_.size() &&
                               pending_[current_].empty() && !informed(current_ + 1);
  if (opens_unordered &&
      held_units(worker, true) + units_elsewhere >= static_cast<double>(w.capacity()))
    return lease;
  const std::optional<std::size_t> first = next_task(w);
  if (!first) return lease;
  const std::uint64_t id = ++leases_;
  lease_units_.push_back(1.0);  // a whole unit, unless it is planned short below
  lease_at_bound_.push_back(false);
  lease.push_back(start(worker, *first, now, tiles_elsewhere, id));
  // Tiles until their estimated cost makes kLeaseSeconds of work: each tile's pixels times its
  // cost relative to its frame times the variant's seconds a pixel of relative cost 1
  // (mean_seconds_per_pixel). A mean, not the slowest tile: by the slowest, a frame of cheap tiles and one dear one goes out in leases of
  // a millisecond and the worker runs dry between them. Before the variant has a measured tile,
  // what a measured variant of its family costs, scaled by their estimates; before any of its
  // family has one, one tile (an estimate from the job alone can be off by 10x).
  const std::uint32_t variant = tasks_[*first].variant;
  double mean = mean_seconds_per_pixel(worker, variant);
  if (!(mean > 0.0) && informed(variant)) mean = borrowed_seconds_per_pixel(worker, variant);
  if (!(mean > 0.0)) return lease;
  const auto seconds = [&](std::size_t task) {
    const Task& t = tasks_[task];
    return mean * relative_weight(t) * static_cast<double>(t.rect.area());
  };
  // Near the job's end, leases shrink with what is left (guided self-scheduling): at most the
  // undispatched tiles over the credit of every live worker, so that the last tiles spread over
  // the workers instead of one worker's lease holding the job's tail.
  std::size_t credit = 0;
  for (const WorkerRecord& r : workers_)
    if (r.alive) credit += r.capacity();
  const std::size_t left = undispatched() + lease.size();
  const std::size_t bound = max_tiles;  // the lease's own bound, before the job's end shrinks it
  max_tiles = std::min(max_tiles, std::max<std::size_t>(1, (left + credit - 1) / credit));
  double planned = seconds(*first);
  bool frame_ran_out = false;
  while (lease.size() < max_tiles && planned < kLeaseSeconds) {
    const std::optional<std::size_t> next = next_task(w, variant);
    if (!next) {
      // The frame being dispatched has no tile left; a lease of an earlier frame's retries is
      // short for another reason, and counts whole.
      frame_ran_out = variant == current_;
      break;
    }
    planned += seconds(*next);
    lease.push_back(start(worker, *next, now, tiles_elsewhere, id));
  }
  // A frame's last lease, planned short because the frame ran out, and a lease planned short
  // because it reached its tile bound (figure 8's point leases: 16 tiles, about 0.9 ms), count
  // their share of a unit, for a worker that has shown it returns results; every other lease a
  // whole unit (a peer that takes and never answers holds kInitialCredit leases, however they are
  // sized). Not a lease the job's end shrank: those spread the last tiles over the workers.
  // In 64ths of a unit, rounded up: sums of such are exact in double, so held_units compares with
  // the capacity without rounding error whatever the order it adds them in.
  const bool at_bound = !frame_ran_out && lease.size() == bound && max_tiles == bound &&
                        planned < kLeaseSeconds && w.tiles_done > 0;
  lease_at_bound_.back() = at_bound;
  if ((frame_ran_out || at_bound) && w.tiles_done > 0)
    lease_units_.back() =
        std::clamp(std::ceil(planned / kLeaseSeconds * kLeaseUnitSteps) / kLeaseUnitSteps,
                   kMinLeaseUnits, 1.0);
  return lease;
}

void Dispatcher::release(std::size_t attempt) {
  Attempt& a = attempts_[attempt];
  std::erase(workers_[a.worker].held, attempt);
  if (!a.expired && a.state == AttemptState::in_flight) --tasks_[a.task].fresh;
}

void Dispatcher::requeue(std::size_t task) {
  const Task& t = tasks_[task];
  if (t.done || t.fresh > 0) return;
  if (std::find(retry_.begin(), retry_.end(), task) != retry_.end()) return;
  retry_.push_front(task);
}

std::optional<std::size_t> Dispatcher::complete(std::size_t worker, const TileResult& result,
                                                std::string_view problem, double now,
                                                std::string& why) {
  const AttemptId& id = result.id;
  const std::size_t task = static_cast<std::size_t>(id.variant) * tiles_per_variant_ + id.tile;
  if (id.job != job_ || id.tile >= tiles_per_variant_ || task >= tasks_.size()) {
    why = "it names no tile of this job";
    return std::nullopt;
  }
  WorkerRecord& w = workers_[worker];
  const auto held = std::find_if(w.held.begin(), w.held.end(),
                                 [&](std::size_t a) { return attempts_[a].id == id; });
  if (held == w.held.end()) {
    why = tasks_[task].done ? "late: the tile is already done" : "the worker does not hold it";
    return std::nullopt;
  }
  const std::size_t index = *held;
  Attempt& a = attempts_[index];
  a.receive = now;
  release(index);
  if (tasks_[task].done) {
    // Another attempt finished first (this one had passed its deadline): the first result wins.
    a.state = AttemptState::superseded;
    why = "late: another attempt at the tile finished first";
    return std::nullopt;
  }
  if (result.tile.rect != tasks_[task].rect) {
    // A result for the right attempt with the wrong pixels cannot be assembled: try again.
    reject(index);
    why = "its rectangle is not the tile's";
    return std::nullopt;
  }
  if (!problem.empty()) {
    reject(index);
    why = std::string(problem);
    return std::nullopt;
  }
  a.state = AttemptState::done;
  // The worker's durations, each on its own clock, lie within the time the attempt was out on
  // the master's (0.1% and 1 ms allowed for two clocks): a claim past that is clamped to it, so
  // that no peer stretches deadlines (start()) or lease sizes with a word. Its CPU time is at most
  // that times the threads it claims.
  const double out = std::max(0.0, now - a.dispatch) * 1.001 + 1e-3;
  a.wait_seconds = std::clamp(result.wait_seconds, 0.0, out);
  a.render_seconds = std::clamp(result.tile.seconds, 0.0, out);
  a.cpu_seconds = std::clamp(result.tile.cpu_seconds, 0.0, out * static_cast<double>(w.threads));
  a.hold_seconds = std::clamp(result.hold_seconds, 0.0, out);
  a.started = result.started;
  // What this result says of the offset between the worker's clock and this one's: its request
  // arrived (started - wait) after it was sent, and its result left (arrival + hold) before it
  // was received.
  const double arrived = a.started - a.wait_seconds;
  w.clock_high = std::min(w.clock_high, arrived - a.dispatch);
  w.clock_low = std::max(w.clock_low, arrived + a.hold_seconds - now);
  long evaluations = 0;
  for (std::uint32_t e : result.tile.evals) evaluations += e;
  a.evaluations = evaluations;
  tasks_[task].done = true;
  std::erase(retry_, task);  // a late result for a tile waiting to go out again: it waits no more
  done_in_frame_[id.variant].push_back(index);
  ++w.tiles_done;
  ++done_;
  // Credit grows with what the worker has shown it returns, up to what it says it can hold.
  w.credit = std::min<std::size_t>(w.credit + 1, static_cast<std::size_t>(w.threads) + 1);
  const double per_pixel = a.render_seconds / static_cast<double>(tasks_[task].rect.area());
  const double weighted =
      static_cast<double>(tasks_[task].rect.area()) * relative_weight(tasks_[task]);
  w.rendered_seconds[id.variant] += a.render_seconds;
  w.rendered_pixels[id.variant] += weighted;
  rendered_seconds_[id.variant] += a.render_seconds;
  rendered_pixels_[id.variant] += weighted;
  double& own = w.seconds_per_pixel[id.variant];
  own = std::max(own, per_pixel);
  slowest_[id.variant] = std::max(slowest_[id.variant], per_pixel);
  // Any other attempt at the tile still out there is now only late.
  for (std::size_t other : tasks_[task].tries)
    if (attempts_[other].state == AttemptState::in_flight && other != index)
      attempts_[other].state = AttemptState::superseded;
  return index;
}

void Dispatcher::reject(std::size_t attempt) {
  // The result has arrived, so complete() has already released the attempt.
  Attempt& a = attempts_[attempt];
  a.state = AttemptState::rejected;
  WorkerRecord& w = workers_[a.worker];
  w.credit = std::max<std::size_t>(1, w.credit / 2);
  requeue(a.task);
  count_worker_failure(a.worker);
}

double Dispatcher::render_start(const Attempt& a) const {
  const WorkerRecord& w = workers_.at(a.worker);
  // The window the attempt itself allows: its request arrived after dispatch, its result left
  // before receive.
  const double earliest = a.dispatch + a.wait_seconds;
  const double latest = std::max(earliest, a.receive - a.hold_seconds + a.wait_seconds);
  if (!(w.clock_low <= w.clock_high)) return std::clamp(a.symmetric_start(), earliest, latest);
  const double offset = 0.5 * (w.clock_low + w.clock_high);
  return std::clamp(a.started - offset, earliest, latest);
}

bool Dispatcher::fail(std::size_t worker, const TileFailed& failed, std::string& why) {
  WorkerRecord& w = workers_[worker];
  const auto held = std::find_if(w.held.begin(), w.held.end(),
                                 [&](std::size_t a) { return attempts_[a].id == failed.id; });
  if (held == w.held.end()) {
    why = "the worker does not hold it";
    return false;
  }
  const std::size_t index = *held;
  Attempt& a = attempts_[index];
  release(index);
  const bool superseded = a.state == AttemptState::superseded;
  a.state = AttemptState::rejected;
  if (superseded) return true;  // the tile is done: nothing to retry, nothing to count
  requeue(a.task);
  count_tile_failure(worker, a.task, failed.reason);
  return true;
}

void Dispatcher::lose(std::size_t worker, const std::string& farewell) {
  WorkerRecord& w = workers_[worker];
  if (!w.alive) return;
  w.alive = false;
  w.farewell = farewell;
  // Back to the front, in their original order, so the frame in progress finishes first.
  const std::vector<std::size_t> held = std::exchange(w.held, {});
  for (auto a = held.rbegin(); a != held.rend(); ++a) {
    Attempt& attempt = attempts_[*a];
    if (attempt.state == AttemptState::in_flight) {
      if (!attempt.expired) --tasks_[attempt.task].fresh;
      attempt.state = AttemptState::lost;
    }
    requeue(attempt.task);
  }
}

bool Dispatcher::has_failed(const Task& t, const std::string& peer) {
  return std::find(t.failed_on.begin(), t.failed_on.end(), peer) != t.failed_on.end();
}

void Dispatcher::fail_unplaceable(double now) {
  // At most a few times a second: a turn of the loop may come every millisecond.
  if (now < next_placement_check_) return;
  next_placement_check_ = now + 0.25;
  for (const std::size_t task : retry_) {
    Task& t = tasks_[task];
    if (t.done || t.fresh > 0 || t.failed_on.empty()) continue;  // done, or being rendered
    bool anyone = false, placeable = false;
    for (std::size_t i = 0; !placeable && i < workers_.size(); ++i) {
      if (!workers_[i].alive) continue;
      anyone = true;
      placeable = !has_failed(t, workers_[i].peer);
    }
    if (placeable || !anyone) {  // with no worker at all the job waits for one, as ever
      t.unplaceable_since = -1.0;
      continue;
    }
    if (t.unplaceable_since < 0.0) t.unplaceable_since = now;
    if (now - t.unplaceable_since < kUnplaceableSeconds || !failure_.empty()) continue;
    failure_ = "tile " + std::to_string(t.tile) + " of frame " + std::to_string(t.variant) +
               " could not be rendered by any worker on the farm: ";
    for (std::size_t i = 0; i < t.failed_on.size(); ++i)
      failure_ += (i ? ", " : "") + t.failed_on[i];
    failure_ += " said so, and no other joined for " +
                std::to_string(static_cast<int>(kUnplaceableSeconds)) +
                " s; the last saying: " + t.last_failure;
  }
}

std::vector<std::size_t> Dispatcher::expire(double now) {
  fail_unplaceable(now);
  std::vector<std::size_t> expired;
  for (WorkerRecord& w : workers_) {
    if (!w.alive) continue;
    for (std::size_t index : w.held) {
      Attempt& a = attempts_[index];
      if (a.expired || a.state != AttemptState::in_flight || now < a.deadline) continue;
      a.expired = true;
      --tasks_[a.task].fresh;
      w.credit = std::max<std::size_t>(1, w.credit / 2);
      requeue(a.task);
      expired.push_back(index);
    }
  }
  return expired;
}

void Dispatcher::restore(std::size_t variant, std::size_t tile) {
  const std::size_t task = variant * tiles_per_variant_ + tile;
  Task& t = tasks_.at(task);
  if (t.done) return;
  t.done = t.restored = true;  // assign() drops it from its frame's pending tiles
  ++done_;
  ++restored_;
}

bool Dispatcher::blocked(const std::string& peer) const {
  return std::any_of(failures_.begin(), failures_.end(),
                     [&](const auto& f) { return f.first == peer && f.second >= kMaxFailures; });
}

void Dispatcher::count_worker_failure(std::size_t worker) {
  const std::string& peer = workers_[worker].peer;
  auto entry = std::find_if(failures_.begin(), failures_.end(),
                            [&](const auto& f) { return f.first == peer; });
  if (entry == failures_.end()) entry = failures_.insert(failures_.end(), {peer, 0});
  ++entry->second;
}

void Dispatcher::count_tile_failure(std::size_t worker, std::size_t task, const std::string& why) {
  const std::string& peer = workers_[worker].peer;
  Task& t = tasks_[task];
  t.last_failure = why;
  if (has_failed(t, peer)) return;
  t.failed_on.push_back(peer);
  if (t.failed_on.size() < static_cast<std::size_t>(kMaxFailures) || !failure_.empty()) return;
  failure_ = "tile " + std::to_string(t.tile) + " of frame " + std::to_string(t.variant) +
             " could not be rendered by " + std::to_string(t.failed_on.size()) + " workers (";
  for (std::size_t i = 0; i < t.failed_on.size(); ++i) failure_ += (i ? ", " : "") + t.failed_on[i];
  failure_ += "), the last saying: " + why;
}

std::size_t Dispatcher::alive() const {
  return static_cast<std::size_t>(std::count_if(workers_.begin(), workers_.end(),
                                                [](const WorkerRecord& w) { return w.alive; }));
}

double Dispatcher::render_seconds(std::size_t variant) const {
  double sum = 0.0;
  for (const Attempt& a : attempts_)
    if (a.state == AttemptState::done && a.id.variant == variant) sum += a.render_seconds;
  return sum;
}

}  // namespace solidfarm
