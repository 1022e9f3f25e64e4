#include "master/dispatcher.h"

#include <algorithm>

namespace solidfarm {

Dispatcher::Dispatcher(std::uint64_t job, std::size_t variants, const std::vector<Rect>& tiles)
    : job_(job), tiles_per_variant_(tiles.size()) {
  tasks_.reserve(variants * tiles.size());
  for (std::size_t v = 0; v < variants; ++v)
    for (std::size_t t = 0; t < tiles.size(); ++t) {
      queue_.push_back(tasks_.size());
      Task task;
      task.variant = static_cast<std::uint32_t>(v);
      task.tile = static_cast<std::uint32_t>(t);
      task.rect = tiles[t];
      tasks_.push_back(std::move(task));
    }
}

std::size_t Dispatcher::ready(const std::string& identity, const Ready& ready, double now) {
  if (const auto known = find(identity)) {
    WorkerRecord& w = workers_[*known];
    w.threads = ready.threads;
    w.heard = now;
    return *known;
  }
  for (std::size_t i = 0; i < workers_.size(); ++i)
    if (workers_[i].alive && workers_[i].label == ready.worker)
      lose(i, "reconnected as a new connection");
  WorkerRecord w;
  w.identity = identity;
  w.label = ready.worker;
  w.host = ready.host;
  w.threads = ready.threads;
  w.heard = now;
  w.sent = now;
  workers_.push_back(std::move(w));
  return workers_.size() - 1;
}

std::optional<std::size_t> Dispatcher::find(const std::string& identity) const {
  for (std::size_t i = 0; i < workers_.size(); ++i)
    if (workers_[i].alive && workers_[i].identity == identity) return i;
  return std::nullopt;
}

std::optional<std::size_t> Dispatcher::assign(std::size_t worker, double now) {
  WorkerRecord& w = workers_[worker];
  if (!w.alive || w.held.size() >= w.capacity() || queue_.empty()) return std::nullopt;
  const std::size_t task = queue_.front();
  queue_.pop_front();
  Task& t = tasks_[task];
  Attempt a;
  a.id = AttemptId{job_, t.variant, t.tile, t.attempts++};
  a.task = task;
  a.worker = worker;
  a.dispatch = now;
  attempts_.push_back(a);
  w.held.push_back(attempts_.size() - 1);
  return attempts_.size() - 1;
}

std::optional<std::size_t> Dispatcher::complete(std::size_t worker, const TileResult& result,
                                                double now, std::string& why) {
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
  w.held.erase(held);
  Attempt& a = attempts_[index];
  if (result.tile.rect != tasks_[task].rect) {
    // A result for the right attempt with the wrong pixels cannot be assembled: try again.
    a.state = AttemptState::lost;
    queue_.push_front(task);
    why = "its rectangle is not the tile's";
    count_worker_failure(worker);
    count_tile_failure(worker, task, why);
    return std::nullopt;
  }
  a.state = AttemptState::done;
  a.receive = now;
  a.wait_seconds = result.wait_seconds;
  a.render_seconds = result.tile.seconds;
  a.hold_seconds = result.hold_seconds;
  long evaluations = 0;
  for (std::uint32_t e : result.tile.evals) evaluations += e;
  a.evaluations = evaluations;
  tasks_[task].done = true;
  ++w.tiles_done;
  ++done_;
  return index;
}

void Dispatcher::lose(std::size_t worker, const std::string& farewell, bool failed) {
  WorkerRecord& w = workers_[worker];
  if (!w.alive) return;
  w.alive = false;
  w.farewell = farewell;
  // Back to the front, in their original order, so the frame in progress finishes first.
  for (auto a = w.held.rbegin(); a != w.held.rend(); ++a) {
    attempts_[*a].state = AttemptState::lost;
    queue_.push_front(attempts_[*a].task);
  }
  if (failed && !w.held.empty()) {
    // One incident is one failure of the worker, however many tiles it held; each of those
    // tiles failed on it once.
    count_worker_failure(worker);
    for (std::size_t a : w.held) count_tile_failure(worker, attempts_[a].task, farewell);
  }
  w.held.clear();
}

void Dispatcher::restore(std::size_t variant, std::size_t tile) {
  const std::size_t task = variant * tiles_per_variant_ + tile;
  Task& t = tasks_.at(task);
  if (t.done) return;
  t.done = t.restored = true;
  std::erase(queue_, task);
  ++done_;
  ++restored_;
}

bool Dispatcher::blocked(const std::string& label) const {
  return std::any_of(failures_.begin(), failures_.end(),
                     [&](const auto& f) { return f.first == label && f.second >= kMaxFailures; });
}

void Dispatcher::count_worker_failure(std::size_t worker) {
  const std::string& label = workers_[worker].label;
  auto entry = std::find_if(failures_.begin(), failures_.end(),
                            [&](const auto& f) { return f.first == label; });
  if (entry == failures_.end()) entry = failures_.insert(failures_.end(), {label, 0});
  ++entry->second;
}

void Dispatcher::count_tile_failure(std::size_t worker, std::size_t task, const std::string& why) {
  const std::string& label = workers_[worker].label;
  Task& t = tasks_[task];
  if (std::find(t.failed_on.begin(), t.failed_on.end(), label) != t.failed_on.end()) return;
  t.failed_on.push_back(label);
  if (t.failed_on.size() < static_cast<std::size_t>(kMaxFailures) || !failure_.empty()) return;
  failure_ = "tile " + std::to_string(t.tile) + " of frame " + std::to_string(t.variant) +
             " failed on " + std::to_string(t.failed_on.size()) + " workers (";
  for (std::size_t i = 0; i < t.failed_on.size(); ++i) failure_ += (i ? ", " : "") + t.failed_on[i];
  failure_ += "), the last time: " + why;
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
