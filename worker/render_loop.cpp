#include "worker/render_loop.h"

#include <pthread.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <optional>
#include <system_error>
#include <variant>

#include <time.h>

#include <algorithm>

#include <oneapi/tbb/global_control.h>
#include <oneapi/tbb/task_arena.h>
#include <oneapi/tbb/task_scheduler_observer.h>

#include "core/job/job.h"
#include "core/keep_memory.h"

namespace solidfarm {

using Clock = std::chrono::steady_clock;

const char kWarmUpJob[] = R"([job]
name = "warm-up"
width = 8
height = 8
tile = 8
[camera]
eye = [2.9, 2.3, 3.7]
look_at = [0.0, -0.5, 0.0]
view = [0.8, 0.8]
[texture.stone]
kind = "marble"
[texture.ground]
kind = "turbulence"
[[object]]
shape = "box"
size = [2.0, 2.0, 2.0]
texture = "stone"
[[object]]
shape = "plane"
center = [0.0, -1.0, 0.0]
normal = [0.0, 1.0, 0.0]
texture = "ground"
[[variant]]
name = "point"
mode = "point"
[[variant]]
name = "gauss"
mode = "gauss"
[[variant]]
name = "gauss-ray"
mode = "gauss"
kernel = "ray"
depth = 0.05
[[variant]]
name = "adaptive"
mode = "adaptive"
tolerance = 0.1
max_depth = 2
[[variant]]
name = "pixel"
mode = "gauss"
kernel = "pixel"
[[variant]]
name = "supersample"
mode = "supersample"
samples = 2
)";

struct RenderLoop::Item {
  std::uint64_t session = 0;
  std::variant<JobText, TileRequest> request;
  Clock::time_point arrived;
  bool ends_lease = true;  ///< the last tile of its message: its lease's results go back with it
};

struct RenderLoop::Held {
  RenderOutcome outcome;            ///< its message empty while `result` waits to be encoded
  std::optional<TileResult> result;  ///< a rendered tile, encoded when it is handed over
  Clock::time_point arrived;        ///< when its request arrived
};

struct RenderLoop::Loaded {
  std::uint64_t hash = 0;
  Job job;
  std::unique_ptr<Renderer> renderer;
};

// The CPU time of the threads that work in the render arena (report.json's cpu_seconds): a
// thread's own CPU clock is read when it enters the arena and when it leaves it, and the render
// thread reads the clocks of those still inside as a tile starts and as it ends
// (pthread_getcpuclockid). The render thread itself enters the arena once, for its whole loop, so
// a tile costs two clock reads for each thread inside (a system call each on the project's
// machine: CPU clocks have no vDSO), not four (the observer's on entering and leaving the arena
// for each tile), against two for each of its TBB tasks were the tasks timed.
class RenderLoop::ThreadClocks : public tbb::task_scheduler_observer {
 public:
  explicit ThreadClocks(tbb::task_arena& arena) : tbb::task_scheduler_observer(arena) {
    observe(true);
  }
  ~ThreadClocks() override { observe(false); }

  void on_scheduler_entry(bool) override {
    clockid_t clock;
    if (pthread_getcpuclockid(pthread_self(), &clock) != 0) return;
    std::lock_guard lock(mutex_);
    inside_.push_back({pthread_self(), clock, read(clock)});
  }
  void on_scheduler_exit(bool) override {
    std::lock_guard lock(mutex_);
    const auto self = std::find_if(inside_.begin(), inside_.end(), [](const Thread& t) {
      return pthread_equal(t.id, pthread_self());
    });
    if (self == inside_.end()) return;
    left_ += std::max(0.0, read(self->clock) - self->last);
    inside_.erase(self);
  }

  /// What the arena's threads spent since the last call, in seconds.
  double spent() {
    std::lock_guard lock(mutex_);
    double sum = std::exchange(left_, 0.0);
    for (Thread& t : inside_) {
      const double now = read(t.clock);
      sum += std::max(0.0, now - t.last);
      t.last = now;
    }
    return sum;
  }

 private:
  struct Thread {
    pthread_t id;
    clockid_t clock;
    double last;  ///< its clock when last read
  };
  static double read(clockid_t clock) {
    timespec t{};
    if (clock_gettime(clock, &t) != 0) return 0.0;
    return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
  }
  std::mutex mutex_;
  std::vector<Thread> inside_;  ///< the threads in the arena now
  double left_ = 0.0;           ///< what threads that have left spent since the last call
};

namespace {

double seconds_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

// The variant a tile request names: Job::variants by index, then the reference.
const VariantParams* find_variant(const Job& job, std::uint32_t index) {
  if (index < job.variants.size()) return &job.variants[index];
  if (index == job.variants.size() && job.reference) return &*job.reference;
  return nullptr;
}

}  // namespace

std::string RenderLoop::warm_up() {
  try {
    const Job job = parse_job(kWarmUpJob, "the worker's warm-up job");
    const Renderer renderer(job);
    // A few pixels each: the box's corner and the plane beside it (an adaptive pixel there can
    // cost a millisecond, and the code is paged in by any of them).
    const Rect some{0, 3, 4, 5};
    for (const VariantParams& variant : job.variants) renderer.render(variant, some);
    prefault_heap(kPrefaultHeapBytes);
    return {};
  } catch (const std::exception& e) {
    return e.what();
  }
}

std::string RenderLoop::wait_until_warm() {
  std::unique_lock lock(mutex_);
  warmed_.wait(lock, [&] { return warm_; });
  return warm_up_error_;
}

RenderLoop::RenderLoop(int threads, double hold_seconds)
    : threads_(threads), hold_seconds_(hold_seconds) {
  wake_fd_ = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wake_fd_ < 0) throw std::system_error(errno, std::generic_category(), "eventfd");
  thread_ = std::thread([this] { run(); });
}

RenderLoop::~RenderLoop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    queue_.clear();
  }
  wanted_.notify_all();
  thread_.join();
  close(wake_fd_);
}

void RenderLoop::submit(std::uint64_t session, JobText job) {
  {
    std::lock_guard lock(mutex_);
    queue_.push_back(Item{session, std::move(job), Clock::now()});
  }
  wanted_.notify_one();
}

void RenderLoop::submit(std::uint64_t session, const TileRequest& request,
                        Clock::time_point arrived, bool ends_lease) {
  {
    std::lock_guard lock(mutex_);
    queue_.push_back(Item{session, request, arrived, ends_lease});
  }
  wanted_.notify_one();
}

void RenderLoop::forget_before(std::uint64_t session) {
  std::lock_guard lock(mutex_);
  // Jobs stay: the next session's tiles may name the same job, and the master sends it once.
  std::erase_if(queue_, [&](const Item& item) {
    return item.session < session && std::holds_alternative<TileRequest>(item.request);
  });
  std::erase_if(finished_, [&](const RenderOutcome& o) { return o.session < session; });
}

std::vector<RenderOutcome> RenderLoop::take_finished() {
  std::uint64_t count = 0;
  // Reading resets the eventfd; EAGAIN only means nothing was signalled.
  [[maybe_unused]] const ssize_t n = read(wake_fd_, &count, sizeof count);
  std::lock_guard lock(mutex_);
  return std::exchange(finished_, {});
}

void RenderLoop::run() {
  // Named so that top and perf tell the renders from the socket thread and ZeroMQ's.
  pthread_setname_np(pthread_self(), "render");
  // TBB's default pool is sized to the host; --threads may ask for more (or fewer) than that.
  tbb::global_control parallelism(tbb::global_control::max_allowed_parallelism,
                                  static_cast<std::size_t>(threads_));
  tbb::task_arena arena(threads_);
  ThreadClocks clocks(arena);
  clocks_ = &clocks;
  // The loop runs inside the arena, entered once: entering it for each tile cost two more clock
  // reads a tile (the observer's), system calls on the project's machine.
  arena.execute([&] { serve(); });
}

void RenderLoop::serve() {
  // Before any request: the process's one-time costs (kWarmUpJob), none of them a tile's.
  std::string warm_up_error = warm_up();
  {
    std::lock_guard lock(mutex_);
    warm_ = true;
    warm_up_error_ = std::move(warm_up_error);
  }
  warmed_.notify_all();
  // Whether the last tile rendered was not its lease's last: the socket thread is still queueing
  // the rest of its frame, message by message.
  bool mid_lease = false;
  for (;;) {
    Item item;
    {
      std::unique_lock lock(mutex_);
      // A wait, or a hand-over, comes between the last tile and the next: its span starts afresh.
      if (queue_.empty()) back_to_back_ = false;
      if (queue_.empty() && !held_.empty() && mid_lease) {
        // The lease's other tiles are on their way: wait for them up to the hold bound, so that a
        // render faster than the socket thread's queueing does not send the lease in pieces.
        const auto bound = oldest_ + std::chrono::duration_cast<Clock::duration>(
                                         std::chrono::duration<double>(hold_seconds_));
        wanted_.wait_until(lock, bound, [&] { return stopping_ || !queue_.empty(); });
      }
      if (queue_.empty() && !held_.empty()) {
        // Nothing left to wait for (the lease ended, or a reconnect dropped the queue): what is
        // held goes now.
        lock.unlock();
        release_held();
        lock.lock();
      }
      wanted_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (stopping_) return;
      item = std::move(queue_.front());
      queue_.pop_front();
    }
    const Clock::time_point began = Clock::now();
    Held done = process(item);
    if (!done.result && done.outcome.message.empty() && done.outcome.error.empty())
      continue;  // a job, loaded quietly
    const Clock::time_point now = Clock::now();
    if (held_.empty()) oldest_ = now;
    const bool urgent = !done.outcome.error.empty();
    held_.push_back(std::move(done));
    // Hand over when a lease is done, or when the oldest result would wait past the hold bound
    // (kMaxResultHoldSeconds) for another tile as long as this one; with nothing queued mid-lease,
    // the top of the loop waits for the rest of the lease within the same bound.
    const double held = seconds_between(oldest_, now) + seconds_between(began, now);
    mid_lease = std::holds_alternative<TileRequest>(item.request) && !item.ends_lease;
    if (urgent || !mid_lease || held >= hold_seconds_) release_held();
  }
}

void RenderLoop::release_held() {
  back_to_back_ = false;  // the encoding is no tile's
  const Clock::time_point now = Clock::now();
  std::vector<RenderOutcome> outcomes;
  outcomes.reserve(held_.size());
  for (Held& h : held_) {
    if (h.result) {
      h.result->hold_seconds = seconds_between(h.arrived, now);
      h.outcome.message = encode(*h.result);
    }
    outcomes.push_back(std::move(h.outcome));
  }
  held_.clear();
  {
    std::lock_guard lock(mutex_);
    for (RenderOutcome& o : outcomes) finished_.push_back(std::move(o));
  }
  const std::uint64_t one = 1;
  [[maybe_unused]] const ssize_t n = write(wake_fd_, &one, sizeof one);
}

const RenderLoop::Loaded* RenderLoop::prepared(std::uint64_t hash, std::string& error) {
  const auto at = std::find_if(loaded_.begin(), loaded_.end(),
                               [&](const auto& l) { return l->hash == hash; });
  if (at != loaded_.end()) {
    std::rotate(loaded_.begin(), at, at + 1);  // most recently used first
    return loaded_.front().get();
  }
  const auto text = std::find_if(texts_.begin(), texts_.end(),
                                 [&](const JobText& t) { return t.hash == hash; });
  if (text == texts_.end()) return nullptr;
  try {
    auto loaded = std::make_unique<Loaded>();
    loaded->hash = hash;
    loaded->job = parse_job(text->source, "job from the master");
    loaded->renderer = std::make_unique<Renderer>(loaded->job);
    loaded_.push_front(std::move(loaded));
    if (loaded_.size() > kMaxPreparedJobs) loaded_.pop_back();
    return loaded_.front().get();
  } catch (const std::exception& e) {
    error = e.what();
    return nullptr;
  }
}

RenderLoop::Held RenderLoop::process(Item& item) {
  Held held;
  held.arrived = item.arrived;
  RenderOutcome& outcome = held.outcome;
  outcome.session = item.session;
  if (auto* job = std::get_if<JobText>(&item.request)) {
    back_to_back_ = false;  // a job's parse and scene are no tile's
    const std::uint64_t hash = job->hash;
    const auto known = std::find_if(texts_.begin(), texts_.end(),
                                    [&](const JobText& t) { return t.hash == job->hash; });
    if (known == texts_.end()) {
      texts_.push_front(std::move(*job));
      if (texts_.size() > kMaxKeptJobTexts) texts_.pop_back();
    }
    // Prepared now, while the first tile is on its way.
    prepared(hash, outcome.error);
    if (!outcome.error.empty()) outcome.error = "cannot use the master's job: " + outcome.error;
    return held;
  }
  const auto& request = std::get<TileRequest>(item.request);
  // See the clocks' reads below: a request that arrived after the last tile ended is no
  // continuation of it, nor is one whose job had to be prepared again (evicted: a parse and a
  // scene).
  bool continues = std::exchange(back_to_back_, false) && item.arrived <= last_end_;
  std::string error;
  const bool was_prepared = std::any_of(loaded_.begin(), loaded_.end(),
                                        [&](const auto& l) { return l->hash == request.id.job; });
  const Loaded* loaded = prepared(request.id.job, error);
  continues = continues && was_prepared;
  if (!loaded) {
    outcome.error = error.empty() ? "a tile of a job the master never sent"
                                  : "cannot use the master's job: " + error;
    return held;
  }
  const Job& job = loaded->job;
  const VariantParams* variant = find_variant(job, request.id.variant);
  const Rect& r = request.rect;
  if (!variant || r.x1 > job.width || r.y1 > job.height) {
    outcome.error = "a tile outside the job's variants or frame";
    return held;
  }
  // The clocks are read just before and just after the render, so that a tile's CPU time is its
  // render's, never more than its wall time times the arena's threads (report_test holds it to
  // that): what the render thread did since the last tile (the warm-up, a job's scene, a lease's
  // encoding, a wait) is dropped here. A tile that follows the last one back to back (the loop
  // only took it from the queue) starts where that one ended instead: its wall and CPU time both
  // span those few microseconds of the loop's, and the clocks are read once a tile, not twice (a
  // system call each on the project's machine; docs/report.md, "cpu_seconds").
  if (!continues) clocks_->spent();
  const Clock::time_point start = continues ? last_end_ : Clock::now();
  TileResult result;
  result.id = request.id;
  try {
    result.tile = loaded->renderer->render(*variant, r);
  } catch (const std::exception& e) {
    std::string reason = std::string("the renderer failed: ") + e.what();
    if (reason.size() > kMaxLabelBytes || !is_utf8(reason)) reason = "the renderer failed";
    outcome.message = encode(TileFailed{request.id, reason});
    return held;
  }
  const Clock::time_point end = Clock::now();
  result.tile.seconds = seconds_between(start, end);
  result.tile.cpu_seconds = clocks_->spent();
  last_end_ = end;
  back_to_back_ = true;
  result.wait_seconds = seconds_between(item.arrived, start);
  result.started = std::chrono::duration<double>(start.time_since_epoch()).count();
  held.result = std::move(result);  // encoded, with its hold, when it is handed over
  return held;
}

}  // namespace solidfarm
