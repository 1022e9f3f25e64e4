// The dispatcher on its own (master/dispatcher.h: no sockets): how big a lease is and which tiles
// it holds, from the costs the worker has returned. The farm's tests run real processes; these
// pin the rules down tile by tile.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "core/render/render.h"
#include "core/job/job.h"
#include "master/dispatcher.h"
#include "master/farm.h"

namespace solidfarm {
namespace {

constexpr std::uint64_t kJob = 7;

// Two frames of 16 tiles of 10 x 10 pixels, and one worker of one thread (credit 2).
struct OneWorker {
  std::vector<Rect> tiles = split_into_tiles(40, 40, 10);
  Dispatcher d{kJob, {1e-6, 1e-6}, tiles};
  std::size_t w = d.ready(Peer{"id", "worker", ""}, Ready{"host:1", "host", 1}, 0.0);

  // Completes `attempt` as a render of `seconds`.
  void finish(std::size_t attempt, double seconds) {
    const Attempt& a = d.attempts()[attempt];
    TileResult r;
    r.id = a.id;
    r.tile = TileBuffer(tiles[a.id.tile]);
    r.tile.seconds = seconds;
    std::string why;
    ASSERT_TRUE(d.complete(w, r, "", 1.0, why)) << why;
  }
};

TEST(Leases, BeforeAnyTileIsMeasuredALeaseIsOneTile) {
  OneWorker f;
  EXPECT_EQ(f.d.assign_lease(f.w, 0.0).size(), 1u);
  EXPECT_EQ(f.d.assign_lease(f.w, 0.0).size(), 1u);
  EXPECT_TRUE(f.d.assign_lease(f.w, 0.0).empty()) << "credit 2 for one thread";
}

TEST(Leases, ALeaseIsSizedByTheMeanCostNotTheSlowestTile) {
  OneWorker f;
  // Two tiles back: one dear (2 ms), one cheap (0.2 ms): a mean of 1.1 ms a tile.
  const std::vector<std::size_t> first = f.d.assign_lease(f.w, 0.0);
  const std::vector<std::size_t> second = f.d.assign_lease(f.w, 0.0);
  f.finish(first[0], 2e-3);
  f.finish(second[0], 2e-4);
  // kLeaseSeconds (4 ms) at 1.1 ms a tile: the fourth tile reaches it (4.4 ms). By the slowest
  // tile (2 ms) it would be two.
  EXPECT_EQ(f.d.assign_lease(f.w, 0.0).size(), 4u);
}

TEST(Leases, ALeaseNeverExceedsItsBoundNorLeavesItsFrame) {
  OneWorker f;
  const std::vector<std::size_t> first = f.d.assign_lease(f.w, 0.0);
  f.finish(first[0], 1e-6);  // nearly free tiles: the bound decides
  const std::vector<std::size_t> lease = f.d.assign_lease(f.w, 0.0, 0, 0, 5);
  ASSERT_EQ(lease.size(), 5u);
  const std::vector<std::size_t> rest = f.d.assign_lease(f.w, 0.0);
  // The frame had 16 tiles: 1 + 5 went, so the rest of it is 10, the bound 16.
  ASSERT_EQ(rest.size(), 10u);
  for (std::size_t a : rest) EXPECT_EQ(f.d.attempts()[a].id.variant, 0u);
}

TEST(Leases, ATilesCostRelativeToItsFrameSizesTheNextFramesLeases) {
  OneWorker f;
  // Frame 0: tile 5 costs 3 ms, the other fifteen 0.1 ms each (mean 0.28 ms a tile).
  const auto cost = [](const Attempt& a) { return a.id.tile == 5 ? 3e-3 : 1e-4; };
  std::vector<std::size_t> lease;
  for (;;) {
    lease = f.d.assign_lease(f.w, 0.0);
    ASSERT_FALSE(lease.empty());
    if (f.d.attempts()[lease.front()].id.variant == 1) break;
    for (std::size_t a : lease) f.finish(a, cost(f.d.attempts()[a]));
  }
  // Frame 1 opens dearest first: tile 5, alone (nothing of frame 1 is measured yet).
  ASSERT_EQ(lease.size(), 1u);
  EXPECT_EQ(f.d.attempts()[lease.front()].id.tile, 5u);
  f.finish(lease.front(), 3e-3);
  // Frame 1's one measured tile is its dearest: weighted by its relative cost (3 / 0.28), it says
  // the cheap tiles cost 0.1 ms each, so the next lease takes the other fifteen (1.5 ms). By the
  // plain mean (3 ms a tile, times their relative cost 0.36: 1.07 ms each) it would take four.
  EXPECT_EQ(f.d.assign_lease(f.w, 0.0).size(), 15u);
}

}  // namespace
}  // namespace solidfarm

namespace solidfarm {
namespace {

// `check`'s estimate and the first deadlines start from a pixel's worst case: with `edges`, an
// edge pixel's edges^2 samples when they are more than the filter's own.
TEST(Estimate, EdgesRaiseAPixelsWorstCaseToEdgesSquared) {
  const Job job = parse_job(R"(
[texture.stone]
kind = "marble"
[[object]]
shape = "box"
texture = "stone"
[[variant]]
name = "point"
mode = "point"
[[variant]]
name = "point-edges"
mode = "point"
edges = 8
[[variant]]
name = "gauss"
mode = "gauss"
order = 3
[[variant]]
name = "gauss-edges"
mode = "gauss"
order = 3
edges = 4
)",
                            "estimate.toml");
  EXPECT_EQ(worst_evaluations_a_pixel(job.variants[0]), 1.0);
  EXPECT_EQ(worst_evaluations_a_pixel(job.variants[1]), 64.0);
  EXPECT_EQ(worst_evaluations_a_pixel(job.variants[2]), 27.0);
  EXPECT_EQ(worst_evaluations_a_pixel(job.variants[3]), 27.0);  // 16 samples < 27 nodes
  EXPECT_EQ(worst_filter_evaluations(job.variants[1]), 1.0);
}

}  // namespace
}  // namespace solidfarm
