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
// The tests' unit of time, a quarter of kLeaseSeconds: a test's "1 ms" tile is kMs, so that four
// of them make a lease whatever kLeaseSeconds is (4 ms until the eighth session, 8 ms since).
constexpr double kMs = kLeaseSeconds / 4.0;

// A result for `attempt`: an empty tile of its rectangle, every duration 0.
TileResult result_for(const Dispatcher& d, const std::vector<Rect>& tiles, std::size_t attempt) {
  const Attempt& a = d.attempts()[attempt];
  TileResult r;
  r.id = a.id;
  r.tile = TileBuffer(tiles[a.id.tile]);
  return r;
}

// Completes `attempt` of `worker` as a render of `seconds`, wall and CPU (one thread, never
// preempted).
void finish_attempt(Dispatcher& d, std::size_t worker, const std::vector<Rect>& tiles,
                    std::size_t attempt, double seconds) {
  TileResult r = result_for(d, tiles, attempt);
  r.tile.seconds = seconds;
  r.tile.cpu_seconds = seconds;
  std::string why;
  ASSERT_TRUE(d.complete(worker, r, "", 1.0, why)) << why;
}

// Three frames of 16 tiles of 10 x 10 pixels, and one worker of one thread (credit 2). (Three, so
// that the first two end well before the job: near its end, leases shrink with what is left.)
struct OneWorker {
  std::vector<Rect> tiles = split_into_tiles(40, 40, 10);
  Dispatcher d{kJob, {1e-6, 1e-6, 1e-6}, tiles};
  std::size_t w = d.ready(Peer{"id", "worker", ""}, Ready{"host:1", "host", 1}, 0.0);

  void finish(std::size_t attempt, double seconds) { finish_attempt(d, w, tiles, attempt, seconds); }
};

TEST(Leases, BeforeAnyTileIsMeasuredALeaseIsOneTile) {
  OneWorker f;
  EXPECT_EQ(f.d.assign_lease(f.w, 0.0).size(), 1u);
  EXPECT_EQ(f.d.assign_lease(f.w, 0.0).size(), 1u);
  EXPECT_TRUE(f.d.assign_lease(f.w, 0.0).empty()) << "credit 2 for one thread";
}

TEST(Leases, ALeaseIsSizedByTheMeanCostNotTheSlowestTile) {
  OneWorker f;
  // Two tiles back: one dear (2 ms), one cheap (0.2 ms): a mean of 1.1 ms a tile (ms: kMs).
  const std::vector<std::size_t> first = f.d.assign_lease(f.w, 0.0);
  const std::vector<std::size_t> second = f.d.assign_lease(f.w, 0.0);
  f.finish(first[0], 2 * kMs);
  f.finish(second[0], 0.2 * kMs);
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
  // The frame had 16 tiles: 1 + 5 went, so the rest of it is 10, the bound kMaxLeaseTiles.
  ASSERT_EQ(rest.size(), 10u);
  for (std::size_t a : rest) EXPECT_EQ(f.d.attempts()[a].id.variant, 0u);
}

TEST(Leases, ATilesCostRelativeToItsFrameSizesTheNextFramesLeases) {
  OneWorker f;
  // Frame 0: tile 5 costs 3 ms, the other fifteen 0.1 ms each (mean 0.28 ms a tile; ms: kMs).
  const auto cost = [](const Attempt& a) { return a.id.tile == 5 ? 3 * kMs : 0.1 * kMs; };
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
  f.finish(lease.front(), 3 * kMs);
  // Frame 1's one measured tile is its dearest: weighted by its relative cost (3 / 0.28), it says
  // the cheap tiles cost 0.1 ms each, so the next lease takes the other fifteen (1.5 ms). By the
  // plain mean (3 ms a tile, times their relative cost 0.36: 1.07 ms each) it would take four.
  EXPECT_EQ(f.d.assign_lease(f.w, 0.0).size(), 15u);
}

// The order within a frame goes by each tile's CPU time: a cheap tile that waited for a core
// while it rendered (a long wall time, little CPU) is not taken for the frame's dear one.
TEST(Leases, TilesAreOrderedByTheirCpuTimeNotTheirWallTime) {
  OneWorker f;
  // Frame 0: tile 5 costs 3 ms; tile 7 0.1 ms of CPU over 10 ms of wall (preempted); the others
  // 0.1 ms. By wall time tile 7 would go first in frame 1.
  std::vector<std::size_t> lease;
  for (;;) {
    lease = f.d.assign_lease(f.w, 0.0);
    ASSERT_FALSE(lease.empty());
    if (f.d.attempts()[lease.front()].id.variant == 1) break;
    for (const std::size_t a : lease) {
      const std::uint32_t tile = f.d.attempts()[a].id.tile;
      TileResult r = result_for(f.d, f.tiles, a);
      r.tile.cpu_seconds = tile == 5 ? 3 * kMs : 0.1 * kMs;
      r.tile.seconds = tile == 5 ? 3 * kMs : tile == 7 ? 10 * kMs : 0.1 * kMs;
      std::string why;
      ASSERT_TRUE(f.d.complete(f.w, r, "", 1.0, why)) << why;
    }
  }
  EXPECT_EQ(f.d.attempts()[lease.front()].id.tile, 5u);
}

// Frames of one family (the same mode): a frame with nothing measured yet borrows a finished
// frame's cost for its first leases, scaled by their estimates; without a family, or before a
// frame before it is finished, its first lease is one tile.
TEST(Leases, AFrameBorrowsTheCostOfAFinishedFrameOfItsFamily) {
  // 64 tiles a frame, so that neither the lease bound (kMaxLeaseTiles) nor the job's end
  // (ceil(64 / 2) = 32) sets the size below: the borrowed cost does.
  const std::vector<Rect> tiles = split_into_tiles(40, 40, 5);
  for (const bool family : {true, false}) {
    SCOPED_TRACE(family ? "one family" : "no families");
    // Frame 1's estimate is three times frame 0's: it borrows 0.3 ms x 3 a tile, so 5 tiles make
    // 4 ms (without the estimates' ratio it would be 14; ms: kMs).
    Dispatcher d{kJob, {1e-6, 3e-6}, tiles,
                 family ? std::vector<std::uint32_t>{0, 0} : std::vector<std::uint32_t>{}};
    const std::size_t w = d.ready(Peer{"id", "worker", ""}, Ready{"host:1", "host", 1}, 0.0);
    const auto finish = [&](std::size_t attempt) {
      finish_attempt(d, w, tiles, attempt, 0.3 * kMs);
    };
    // All of frame 0 but its last tile, lease by lease.
    std::vector<std::size_t> frame0;
    while (frame0.size() < tiles.size() - 1) {
      const std::vector<std::size_t> lease = d.assign_lease(w, 0.0, 0.0, 0, 1);
      ASSERT_EQ(lease.size(), 1u);
      finish(lease.front());
      frame0.push_back(lease.front());
    }
    const std::vector<std::size_t> last = d.assign_lease(w, 0.0, 0.0, 0, 1);
    ASSERT_EQ(d.attempts()[last.front()].id.variant, 0u);
    // Frame 0 is not finished: frame 1's first lease is one tile whatever the family.
    const std::vector<std::size_t> early = d.assign_lease(w, 0.0);
    ASSERT_EQ(early.size(), 1u);
    EXPECT_EQ(d.attempts()[early.front()].id.variant, 1u);
    finish(last.front());
    EXPECT_NEAR(d.borrowed_seconds_per_pixel(w, 1), family ? 0.3 * kMs / 25 * 3 : 0.0, 1e-15);
    EXPECT_EQ(d.assign_lease(w, 0.0).size(), family ? 5u : 1u);
  }
}

// Near the job's end a lease takes at most the tiles left over the live workers' credit, so that
// the last tiles spread over the workers (guided self-scheduling).
TEST(Leases, NearTheJobsEndLeasesShrinkWithWhatIsLeft) {
  const std::vector<Rect> tiles = split_into_tiles(40, 40, 10);
  Dispatcher d{kJob, {1e-6}, tiles};  // one frame of 16 tiles
  const std::size_t a = d.ready(Peer{"a", "a", ""}, Ready{"a:1", "a", 1}, 0.0);
  const std::size_t b = d.ready(Peer{"b", "b", ""}, Ready{"b:1", "b", 1}, 0.0);
  const auto finish = [&](std::size_t worker, const std::vector<std::size_t>& lease) {
    // Nearly free: by cost alone a lease would take every tile left.
    for (std::size_t attempt : lease) finish_attempt(d, worker, tiles, attempt, 1e-6);
  };
  finish(a, d.assign_lease(a, 0.0));  // one tile: nothing measured yet
  // From here every lease is sized by the measured (tiny) cost, so the rule alone bounds it, with
  // the credit of both workers 2 + 2: 15 left, ceil(15 / 4) = 4; then 11: 3; 8: 2; 6: 2; 4: 1.
  const std::vector<std::size_t> b0 = d.assign_lease(b, 0.0);
  EXPECT_EQ(b0.size(), 4u);
  finish(b, b0);
  const std::vector<std::size_t> a1 = d.assign_lease(a, 0.0), b1 = d.assign_lease(b, 0.0);
  const std::vector<std::size_t> a2 = d.assign_lease(a, 0.0), b2 = d.assign_lease(b, 0.0);
  EXPECT_EQ(a1.size(), 3u);
  EXPECT_EQ(b1.size(), 2u);
  EXPECT_EQ(a2.size(), 2u);
  EXPECT_EQ(b2.size(), 1u);
  EXPECT_EQ(d.undispatched(), 3u);
  finish(a, a1);
  EXPECT_EQ(d.assign_lease(a, 0.0).size(), 1u);  // 3 left: one tile a lease
  EXPECT_EQ(d.undispatched(), 2u);
}

// A frame's last lease, cut short because the frame ran out of tiles, counts its planned share of
// a unit of credit, so that the next frame's first lease goes out beside it.
TEST(Leases, AFramesShortLastLeaseCountsItsShareOfCredit) {
  OneWorker f;
  f.finish(f.d.assign_lease(f.w, 0.0).front(), kMs);  // 1 ms a tile: leases of 4 tiles
  std::vector<std::vector<std::size_t>> leases;
  leases.push_back(f.d.assign_lease(f.w, 0.0));
  leases.push_back(f.d.assign_lease(f.w, 0.0));
  ASSERT_EQ(leases[0].size(), 4u);
  ASSERT_EQ(leases[1].size(), 4u);
  EXPECT_TRUE(f.d.assign_lease(f.w, 0.0).empty()) << "two whole units held";
  for (std::size_t a : leases[0]) f.finish(a, kMs);
  leases.push_back(f.d.assign_lease(f.w, 0.0));  // tiles 9-12
  ASSERT_EQ(leases[2].size(), 4u);
  for (std::size_t a : leases[1]) f.finish(a, kMs);
  const std::vector<std::size_t> short_last = f.d.assign_lease(f.w, 0.0);  // tiles 13-15
  ASSERT_EQ(short_last.size(), 3u);
  EXPECT_DOUBLE_EQ(f.d.lease_units(f.d.attempts()[short_last.front()].lease), 0.75);
  EXPECT_DOUBLE_EQ(f.d.held_units(f.w), 1.75);
  // Room for one more: the next frame's first tile (nothing of frame 1 measured: one tile).
  const std::vector<std::size_t> next = f.d.assign_lease(f.w, 0.0);
  ASSERT_EQ(next.size(), 1u);
  EXPECT_EQ(f.d.attempts()[next.front()].id.variant, 1u);
  EXPECT_DOUBLE_EQ(f.d.lease_units(f.d.attempts()[next.front()].lease), 1.0);
  EXPECT_TRUE(f.d.assign_lease(f.w, 0.0).empty()) << "2.75 units held";
}

// A lease planned short because it reached its tile bound (cheap tiles: figure 8's point frames)
// counts its share of a unit too, so that a worker holds enough of them not to run dry; but a
// lease that would open the next frame before that frame's order stands on the costs before it
// counts them whole, so that the extra leases never take a frame's tiles in an order the costs
// would change (Farm.TilesGoOutDearestFirst holds the order itself).
TEST(Leases, ALeaseShortAtItsBoundCountsItsShareButOpensNoUnorderedFrame) {
  static_assert(kMinLeaseUnits == 0.5, "the leases below are counted for a floor of half a unit");
  OneWorker f;
  f.finish(f.d.assign_lease(f.w, 0.0).front(), 1e-5);  // 10 us a tile: hundreds make a lease
  // Frame 0's other 15 tiles in three leases at the bound, 5 tiles: each counts its share, its
  // 0.05 ms over kLeaseSeconds, raised to the floor kMinLeaseUnits.
  std::vector<std::vector<std::size_t>> leases;
  for (int k = 0; k < 3; ++k) {
    leases.push_back(f.d.assign_lease(f.w, 0.0, 0.0, 0, 5));
    ASSERT_EQ(leases.back().size(), 5u);
    EXPECT_EQ(f.d.attempts()[leases.back().front()].id.variant, 0u);
    EXPECT_DOUBLE_EQ(f.d.lease_units(f.d.attempts()[leases.back().front()].lease), 0.5);
  }
  EXPECT_DOUBLE_EQ(f.d.held_units(f.w), 1.5);  // three leases held, short of the credit of 2
  EXPECT_DOUBLE_EQ(f.d.held_units(f.w, true), 3.0);
  // Frame 1 would open with frame 0 unmeasured (one tile of 16 back): the whole count, 3 of 2.
  EXPECT_TRUE(f.d.assign_lease(f.w, 0.0, 0.0, 0, 5).empty());
  for (std::size_t a : leases[0]) f.finish(a, 1e-5);
  for (std::size_t a : leases[1]) f.finish(a, 1e-5);
  EXPECT_DOUBLE_EQ(f.d.held_units(f.w, true), 1.0);
  const std::vector<std::size_t> opening = f.d.assign_lease(f.w, 0.0, 0.0, 0, 5);
  ASSERT_FALSE(opening.empty());
  EXPECT_EQ(f.d.attempts()[opening.front()].id.variant, 1u);
  // A peer that has returned nothing holds every lease whole, however short.
  OneWorker g;
  const std::vector<std::size_t> one = g.d.assign_lease(g.w, 0.0, 0.0, 0, 1);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_DOUBLE_EQ(g.d.lease_units(g.d.attempts()[one.front()].lease), 1.0);
}

// A lease short because its first tile is an earlier frame's retry (nothing else of that frame is
// left to add) is not a frame's last lease: it counts a whole unit.
TEST(Leases, ALeaseOfAnEarlierFramesRetryCountsWhole) {
  OneWorker f;
  const std::size_t other = f.d.ready(Peer{"b", "b", ""}, Ready{"b:1", "b", 1}, 0.0);
  const std::vector<std::size_t> lost = f.d.assign_lease(other, 0.0);  // frame 0's first tile
  ASSERT_EQ(lost.size(), 1u);
  f.finish(f.d.assign_lease(f.w, 0.0).front(), kMs);  // 1 ms a tile: leases of 4 tiles
  // The rest of frame 0, then frame 1's first lease, all returned.
  for (;;) {
    const std::vector<std::size_t> lease = f.d.assign_lease(f.w, 0.0);
    ASSERT_FALSE(lease.empty());
    for (std::size_t a : lease) f.finish(a, kMs);
    if (f.d.attempts()[lease.front()].id.variant == 1) break;
  }
  // The other worker's tile of frame 0 passes its deadline and waits to go out again.
  ASSERT_EQ(f.d.expire(1e6).size(), 1u);
  const std::vector<std::size_t> retry = f.d.assign_lease(f.w, 1e6);
  ASSERT_EQ(retry.size(), 1u);
  EXPECT_EQ(f.d.attempts()[retry.front()].id.variant, 0u);
  EXPECT_DOUBLE_EQ(f.d.lease_units(f.d.attempts()[retry.front()].lease), 1.0);
}

// A frame restored from a checkpoint has no measured costs to order the next frame by, so the
// next frame may not borrow on its account; a frame measured in this run informs the one after.
TEST(Leases, ARestoredFrameInformsNoBorrowing) {
  OneWorker f;
  for (std::size_t t = 0; t < f.tiles.size(); ++t) f.d.restore(0, t);
  EXPECT_FALSE(f.d.informed(1));
  // Frame 1 rendered and returned whole.
  while (!f.d.informed(2)) {
    const std::vector<std::size_t> lease = f.d.assign_lease(f.w, 0.0);
    ASSERT_FALSE(lease.empty());
    ASSERT_EQ(f.d.attempts()[lease.front()].id.variant, 1u);
    for (std::size_t a : lease) f.finish(a, 1e-3);
  }
  EXPECT_EQ(f.d.tiles_done(), 2 * f.tiles.size());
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

// A flat pixel kernel's Gauss spends n^2, a pixel kernel with a slab n^3, Radon 7: the estimate
// counts what the tile check allows, so that a frame borrowing another's cost scales it by the
// true ratio of their nodes.
TEST(Estimate, APixelKernelsGaussCountsItsOwnNodes) {
  const Job job = parse_job(R"(
[texture.stone]
kind = "marble"
[[object]]
shape = "box"
texture = "stone"
[[variant]]
name = "flat"
mode = "gauss"
kernel = "pixel"
depth = 0.0
order = 3
[[variant]]
name = "slab"
mode = "gauss"
kernel = "pixel"
depth = 0.1
order = 3
[[variant]]
name = "radon"
mode = "gauss"
kernel = "pixel"
depth = 0.0
rule = "radon"
)",
                            "estimate.toml");
  EXPECT_EQ(worst_filter_evaluations(job.variants[0]), 9.0);
  EXPECT_EQ(worst_filter_evaluations(job.variants[1]), 27.0);
  EXPECT_EQ(worst_filter_evaluations(job.variants[2]), 7.0);
  const std::vector<double> e = estimate_seconds_per_pixel(variants_to_render(job));
  EXPECT_LT(e[2], e[0]);
  EXPECT_LT(e[0], e[1]);
}

// A frame's measured cost sizes its leases only once its tiles back weigh a whole tile of relative
// cost 1. Here the first tile back is a narrow one (50 pixels, against the frame's whole tile of
// 100) that cost next to nothing, and by it alone the next lease would take sixteen tiles (the
// stability job's horizon frame: a background tile's microseconds once sized a lease of its
// twelve dearest tiles, 5 s of work, whose last tiles then passed their deadline). Once the whole
// tile is back too, leases are sized by both.
TEST(Leases, AFramesCostSizesLeasesOnlyOnceAWholeTilesPixelsAreBack) {
  std::vector<Rect> tiles = {{0, 0, 10, 10}};
  for (int x = 10; x < 85; x += 5) tiles.push_back({x, 0, x + 5, 10});  // 15 narrow ones
  Dispatcher d{kJob, {1e-6, 1e-6, 1e-6}, tiles};  // three frames: the job's end is far
  const std::size_t w = d.ready(Peer{"id", "worker", ""}, Ready{"host:1", "host", 1}, 0.0);
  const std::vector<std::size_t> whole = d.assign_lease(w, 0.0);   // the largest first
  const std::vector<std::size_t> narrow = d.assign_lease(w, 0.0);  // then a narrow one
  ASSERT_EQ(whole.size(), 1u);
  ASSERT_EQ(narrow.size(), 1u);
  ASSERT_EQ(d.attempts()[whole[0]].id.tile, 0u);
  ASSERT_NE(d.attempts()[narrow[0]].id.tile, 0u);
  finish_attempt(d, w, tiles, narrow[0], 1e-6);  // back first
  const std::vector<std::size_t> next = d.assign_lease(w, 0.0);
  EXPECT_EQ(next.size(), 1u) << "50 pixels at 1 us sized a lease of the frame's other tiles";
  finish_attempt(d, w, tiles, whole[0], kMs);
  // Now 150 pixels for 1.001 ms: a narrow tile 0.334 ms, and twelve make 4 ms (ms: kMs).
  EXPECT_EQ(d.assign_lease(w, 0.0).size(), 12u);
}

// Only frames of the same view (camera) order a frame's tiles: a frame of another view starts in
// raster order, and the next frame of the first view is ordered by that view's frames alone. Here
// frame 0 (view 0) has its dear tile at 5, frame 1 (view 1) at 9, much dearer; frame 2 (view 0)
// sends tile 5 first, where frames 0 and 1 together would send tile 9.
TEST(Leases, OnlyFramesOfTheSameViewOrderAFramesTiles) {
  const std::vector<Rect> tiles = split_into_tiles(40, 40, 10);
  Dispatcher d{kJob, {1e-6, 1e-6, 1e-6}, tiles, {}, {0, 1, 0}};
  const std::size_t w = d.ready(Peer{"id", "worker", ""}, Ready{"host:1", "host", 1}, 0.0);
  std::vector<std::uint32_t> first_tile(3, 99);
  const auto cost = [](std::uint32_t frame, std::uint32_t tile) {
    if (frame == 0 && tile == 5) return 1e-3;
    if (frame == 1 && tile == 9) return 1e-1;
    return 1e-5;
  };
  while (!d.finished()) {
    const std::vector<std::size_t> lease = d.assign_lease(w, 0.0);
    ASSERT_FALSE(lease.empty());
    for (const std::size_t a : lease) {
      const AttemptId id = d.attempts()[a].id;
      if (first_tile[id.variant] == 99) first_tile[id.variant] = id.tile;
      finish_attempt(d, w, tiles, a, cost(id.variant, id.tile));
    }
  }
  EXPECT_EQ(first_tile[0], 0u) << "nothing measured: raster order";
  EXPECT_EQ(first_tile[1], 0u) << "ordered by a frame of another view";
  EXPECT_EQ(first_tile[2], 5u) << "not ordered by its own view's frame alone";
}

// An adaptive or octave frame's estimate is its budget, which says little of its cost: each such
// variant is a family of its own, so that none borrows another's cost; point and Gauss frames
// borrow within their mode (figure 8's nine point frames are one family).
TEST(Leases, OnlyFramesWhoseEstimateIsACountShareAFamily) {
  const Job job = parse_job(R"([job]
name = "families"
width = 16
height = 16
tile = 8
[camera]
eye = [0.0, 0.0, 5.0]
look_at = [0.0, 0.0, 0.0]
[texture.stone]
kind = "marble"
[[object]]
shape = "sphere"
radius = 1.0
texture = "stone"
[[variant]]
name = "point-a"
mode = "point"
[[variant]]
name = "adaptive-a"
mode = "adaptive"
[[variant]]
name = "point-b"
mode = "point"
[[variant]]
name = "adaptive-b"
mode = "adaptive"
[[variant]]
name = "gauss-a"
mode = "gauss"
[[variant]]
name = "octave-a"
mode = "octave"
[[variant]]
name = "octave-b"
mode = "octave"
[[variant]]
name = "gauss-b"
mode = "gauss"
order = 5
)",
                            "families.toml");
  const std::vector<std::uint32_t> f = lease_families(variants_to_render(job));
  ASSERT_EQ(f.size(), 8u);
  EXPECT_EQ(f[0], f[2]) << "two point frames";
  EXPECT_EQ(f[4], f[7]) << "two Gauss frames";
  EXPECT_NE(f[0], f[4]);
  for (const std::size_t budgeted : {1u, 3u, 5u, 6u})
    for (std::size_t other = 0; other < f.size(); ++other) {
      if (other == budgeted) continue;
      EXPECT_NE(f[budgeted], f[other]) << budgeted << " and " << other;
    }
}

// A tile that every live worker has failed fails the job once it has waited kUnplaceableSeconds
// for another; a worker that takes it in the meantime starts that wait afresh. Before: the wait's
// start stayed on the tile when a worker took it between two checks, so when that worker was lost
// the job failed at once.
// A worker's renders are placed on the master's clock by one offset between the two clocks, so
// they keep the order and spacing the worker measured. Here a worker whose clock runs 1000 s
// ahead holds two tiles sent at once: the first renders 10 ms and its result comes back slowly
// (2 ms), the second renders next, 1 ms, and comes back at once. Placed each by half its own
// round trip, the first render was put 0.95 ms late, over the second.
TEST(Timeline, AWorkersRendersArePlacedByItsOwnClockAndNeverOverlap) {
  OneWorker f;
  const std::size_t first = f.d.assign_lease(f.w, 0.0).at(0);
  const std::size_t second = f.d.assign_lease(f.w, 0.0).at(0);
  constexpr double kAhead = 1000.0;
  // On the master's clock: both arrive at 0.1 ms; the first renders 0.2-10.2 ms and is received
  // at 12.2 ms, the second renders 10.2-11.2 ms and is received at 11.3 ms.
  const auto result = [&](std::size_t attempt, double start, double render, double release) {
    TileResult r = result_for(f.d, f.tiles, attempt);
    r.tile.seconds = render;
    r.wait_seconds = start - 1e-4;
    r.hold_seconds = release - 1e-4;
    r.started = kAhead + start;
    return r;
  };
  std::string why;
  ASSERT_TRUE(f.d.complete(f.w, result(second, 10.2e-3, 1e-3, 11.2e-3), "", 11.3e-3, why)) << why;
  ASSERT_TRUE(f.d.complete(f.w, result(first, 0.2e-3, 10e-3, 10.2e-3), "", 12.2e-3, why)) << why;
  const Attempt& a = f.d.attempts()[first];
  const Attempt& b = f.d.attempts()[second];
  EXPECT_NEAR(a.symmetric_start(), 1.15e-3, 1e-9) << "the old placement, over the second render";
  EXPECT_NEAR(f.d.render_start(a), 0.2e-3, 1e-9);
  EXPECT_NEAR(f.d.render_start(b), 10.2e-3, 1e-9);
  EXPECT_LE(f.d.render_start(a) + a.render_seconds, f.d.render_start(b) + 1e-12);
}

// A worker whose starts contradict each other (a drifting clock, or a lie) is placed attempt by
// attempt, as before, and never outside what an attempt's own dispatch and receive allow.
TEST(Timeline, ContradictoryStartsFallBackToEachAttemptsOwnRoundTrip) {
  OneWorker f;
  const std::size_t first = f.d.assign_lease(f.w, 0.0).at(0);
  const std::size_t second = f.d.assign_lease(f.w, 0.0).at(0);
  const auto result = [&](std::size_t attempt, double started) {
    TileResult r = result_for(f.d, f.tiles, attempt);
    r.tile.seconds = 1e-3;
    r.wait_seconds = 1e-3;
    r.hold_seconds = 2e-3;
    r.started = started;
    return r;
  };
  std::string why;
  ASSERT_TRUE(f.d.complete(f.w, result(first, 5.0), "", 4e-3, why)) << why;
  ASSERT_TRUE(f.d.complete(f.w, result(second, 5000.0), "", 4e-3, why)) << why;
  for (const std::size_t i : {first, second}) {
    const Attempt& a = f.d.attempts()[i];
    EXPECT_NEAR(f.d.render_start(a), a.symmetric_start(), 1e-12);
    EXPECT_GE(f.d.render_start(a), a.dispatch + a.wait_seconds);
    EXPECT_LE(f.d.render_start(a), a.receive - a.hold_seconds + a.wait_seconds + 1e-12);
  }
}

TEST(Failures, ATakenTileWaitsAfreshForAWorkerThatHasNotFailedIt) {
  const std::vector<Rect> tiles = split_into_tiles(20, 20, 10);
  Dispatcher d{kJob, {1e-6}, tiles};
  const std::size_t a = d.ready(Peer{"a", "A", ""}, Ready{"a:1", "a", 1}, 0.0);
  const std::vector<std::size_t> first = d.assign_lease(a, 0.0);
  ASSERT_EQ(first.size(), 1u);
  const AttemptId failed = d.attempts()[first[0]].id;
  std::string why;
  ASSERT_TRUE(d.fail(a, TileFailed{failed, "cannot"}, why)) << why;
  // A is the only worker: the tile can go to none, and is not offered to A again.
  d.expire(1.0);
  for (std::size_t k : d.assign_lease(a, 1.0))
    EXPECT_NE(d.attempts()[k].id.tile, failed.tile) << "offered again to the peer that failed it";
  EXPECT_TRUE(d.failure().empty());
  // B joins and takes it, between two checks; then B is lost with it.
  const std::size_t b = d.ready(Peer{"b", "B", ""}, Ready{"b:1", "b", 1}, 3.0);
  bool took = false;
  for (int round = 0; round < 4 && !took; ++round)
    for (std::size_t k : d.assign_lease(b, 3.0)) took |= d.attempts()[k].id.tile == failed.tile;
  ASSERT_TRUE(took);
  d.lose(b, "silent");
  d.expire(10.0);  // A alone again: the wait starts now, not at 1 s
  EXPECT_TRUE(d.failure().empty()) << d.failure();
  d.expire(10.0 + kUnplaceableSeconds + 0.5);
  EXPECT_NE(d.failure().find("could not be rendered by any worker on the farm: A said so"),
            std::string::npos)
      << d.failure();
}

}  // namespace
}  // namespace solidfarm
