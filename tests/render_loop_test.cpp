// The worker's render thread on its own (worker/render_loop.h): when it hands finished tiles to
// the socket thread. The farm's tests see only the messages that result; this one sees the
// hand-overs.
#include <gtest/gtest.h>
#include <poll.h>

#include <algorithm>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include "core/job/job.h"
#include "core/protocol/protocol.h"
#include "worker/render_loop.h"

namespace solidfarm {
namespace {

// A sphere filling most of a 64 x 64 frame: a cheap point variant and a dear Gauss-8 one.
const std::string kJob = R"([job]
name = "lease"
width = 64
height = 64
tile = 32
[camera]
eye = [0.0, 0.0, 5.0]
look_at = [0.0, 0.0, 0.0]
view = [0.8, 0.8]
[texture.stone]
kind = "marble"
[[object]]
shape = "sphere"
radius = 1.5
texture = "stone"
[[variant]]
name = "cheap"
mode = "point"
[[variant]]
name = "dear"
mode = "gauss"
order = 8
)";

// What the render thread has handed over, once it says so (at most 30 s).
std::vector<RenderOutcome> next_hand_over(RenderLoop& loop) {
  pollfd p{loop.wake_fd(), POLLIN, 0};
  if (poll(&p, 1, 30000) != 1) return {};
  return loop.take_finished();
}

TEST(RenderLoop, ALeasesResultsAreHandedOverAtItsLastTileNotHeldForTheNext) {
  RenderLoop loop(1);
  const std::uint64_t hash = job_hash(kJob);
  loop.submit(1, JobText{hash, kJob});
  const auto now = std::chrono::steady_clock::now();
  // Lease A: three cheap 8 x 8 tiles; lease B: three dear 48 x 48 ones (tens of ms each), queued
  // behind it. A's results must go when A is done, not wait out the hold bound behind B. (B's
  // first tile is the test's margin: this thread must take A's results before it is done.)
  for (std::uint32_t t = 0; t < 3; ++t)
    loop.submit(1, TileRequest{{hash, 0, t, 0}, Rect{8 * static_cast<int>(t), 24, 8 * static_cast<int>(t) + 8, 32}},
                now, /*ends_lease=*/t == 2);
  for (std::uint32_t t = 0; t < 3; ++t)
    loop.submit(1, TileRequest{{hash, 1, t, 0}, Rect{8, 8, 56, 56}}, now, /*ends_lease=*/t == 2);
  const std::vector<RenderOutcome> first = next_hand_over(loop);
  ASSERT_EQ(first.size(), 3u) << "lease A's results, alone";
  for (const RenderOutcome& o : first) {
    std::string error;
    const std::optional<Message> m = decode(o.message, error);
    ASSERT_TRUE(m && std::holds_alternative<TileResult>(*m)) << error;
    const TileResult& r = std::get<TileResult>(*m);
    EXPECT_EQ(r.id.variant, 0u);
    // The hold runs to the hand-over: at least the wait and the render.
    EXPECT_GE(r.hold_seconds, r.wait_seconds + r.tile.seconds);
  }
  // B's follow, every one of them.
  std::size_t rest = 0;
  while (rest < 3) {
    const std::vector<RenderOutcome> more = next_hand_over(loop);
    ASSERT_FALSE(more.empty()) << "lease B's results never came";
    rest += more.size();
  }
  EXPECT_EQ(rest, 3u);
}

// The socket thread queues a lease frame by frame; a tile that renders before the next frame is
// queued must not send the lease in pieces: the render thread waits for the rest of the lease
// (within kMaxResultHoldSeconds, 10 ms) before it hands over. Here the lease's first tile is queued
// 0.2 ms before the other two, time enough to render it (an 8 x 8 point tile); the render loop
// before this rule handed it over alone every time (50 of 50 runs with a 1 ms gap). The hold
// bound is a second here, so that a loaded machine's late wake-up cannot decide the test.
TEST(RenderLoop, ALeaseQueuedSlowerThanItRendersStillGoesBackWhole) {
  RenderLoop loop(1, /*hold_seconds=*/1.0);
  const std::uint64_t hash = job_hash(kJob);
  loop.submit(1, JobText{hash, kJob});
  loop.submit(1, TileRequest{{hash, 0, 9, 0}, Rect{0, 0, 8, 8}}, std::chrono::steady_clock::now(),
              /*ends_lease=*/true);
  ASSERT_EQ(next_hand_over(loop).size(), 1u) << "the job is loaded, its first lease back";
  for (std::uint32_t t = 0; t < 3; ++t) {
    const int x = 8 * static_cast<int>(t);
    loop.submit(1, TileRequest{{hash, 0, t, 0}, Rect{x, 24, x + 8, 32}},
                std::chrono::steady_clock::now(), /*ends_lease=*/t == 2);
    if (t == 0) std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  EXPECT_EQ(next_hand_over(loop).size(), 3u) << "the lease's three results, in one hand-over";
}

// The warm-up (kWarmUpJob) renders every variant of its job without an error: one that no longer
// parses (a renamed key), or a variant the renderer refuses, would leave every worker paying its
// first job's set-up with nothing but a warning to say so.
TEST(RenderLoop, TheWarmUpJobParsesAndRendersEveryVariant) {
  RenderLoop loop(1);
  EXPECT_EQ(loop.wait_until_warm(), "");
  const Job job = parse_job(kWarmUpJob, "the warm-up job");
  std::vector<Mode> modes;
  for (const VariantParams& v : job.variants) modes.push_back(v.mode);
  for (const Mode mode : {Mode::point, Mode::gauss, Mode::adaptive, Mode::supersample})
    EXPECT_NE(std::find(modes.begin(), modes.end(), mode), modes.end());
}

}  // namespace
}  // namespace solidfarm
