// Properties of the solid textures, of clamping (with fade and compensation) and of figure 1.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdint>
#include <cstring>
#include <random>
#include <stdexcept>
#include <vector>

#include "core/texture/figure1.h"
#include "core/texture/noise.h"
#include "core/texture/texture.h"
#include "tests/test_points.h"

namespace solidfarm {
namespace {

Texture make(TextureKind kind, double scale = 1.0, Vec3 offset = {}) {
  TextureParams params;
  params.kind = kind;
  params.scale = scale;
  params.offset = offset;
  return Texture(params);
}

constexpr TextureKind kAllKinds[] = {TextureKind::noise, TextureKind::turbulence,
                                     TextureKind::marble, TextureKind::shells, TextureKind::bands};

Rgb average(const std::vector<Rgb>& colours) {
  Rgb sum;
  for (const Rgb& c : colours) sum += c;
  return sum * (1.0 / static_cast<double>(colours.size()));
}

TEST(Texture, BatchIsBitIdenticalToPointEvalWhateverTheBatch) {
  for (TextureKind kind : kAllKinds) {
    // Shells need points around the unit ball; the others see many cells.
    const double extent = kind == TextureKind::shells ? 1.2 : 50.0;
    const Texture texture = make(kind);
    const auto points = random_points(150, extent, 3);
    std::vector<Rgb> whole(points.size());
    texture.eval(points, whole);
    for (std::size_t i = 0; i < points.size(); ++i) {
      ASSERT_TRUE(same_bits(texture.eval(points[i]), whole[i])) << int(kind) << " point " << i;
    }
    for (std::size_t size : {3, 8, 27, 75}) {
      for (std::size_t begin = 0; begin + size <= points.size(); begin += 5) {
        std::vector<Rgb> part(size);
        texture.eval(std::span(points).subspan(begin, size), part);
        for (std::size_t i = 0; i < size; ++i) {
          ASSERT_TRUE(same_bits(part[i], whole[begin + i])) << int(kind) << " batch " << size;
        }
      }
    }
  }
}

TEST(Texture, EvalInAFrameIsEvalAtTheMappedPoints) {
  // The quadrature's call: nodes in box coordinates, mapped as the texture reads them, must give
  // the bits of the same points formed first and evaluated as an array.
  const Vec3 origin{0.31, -0.72, 0.05}, a{0.011, 0.002, -0.004}, b{-0.003, 0.009, 0.001},
      c{0.0005, 0.0002, 0.004};
  const auto nodes = random_points(131, 1.0, 7);
  for (TextureKind kind : kAllKinds) {
    const Texture texture = make(kind, 2.5, {0.1, 0.2, -0.3});
    std::vector<Vec3> points;
    for (const Vec3& n : nodes) points.push_back(origin + a * n.x + b * n.y + c * n.z);
    std::vector<Rgb> expected(points.size()), mapped(points.size());
    texture.eval(points, expected);
    texture.eval(origin, a, b, c, nodes, mapped);
    for (std::size_t i = 0; i < points.size(); ++i)
      ASSERT_TRUE(same_bits(mapped[i], expected[i])) << int(kind) << " node " << i;
  }
}

TEST(Texture, ManyFramesInOneCallAreEachFramesEval) {
  // The renderer's gathered rows: the same nodes in many frames, one call, each frame's bits as
  // its own frame eval gives them (node counts that do and do not divide the 64-point chunk).
  const auto nodes = random_points(9, 1.0, 11);
  std::vector<NodeFrame> frames;
  for (const Vec3& p : random_points(23, 3.0, 13))
    frames.push_back({p, Vec3{0.011, 0.002, -0.004} * (1.0 + p.x), Vec3{-0.003, 0.009, 0.001},
                      Vec3{0.0005, 0.0002, 0.004} * p.y});
  for (TextureKind kind : kAllKinds) {
    const Texture texture = make(kind, 2.5, {0.1, 0.2, -0.3});
    for (const std::size_t n : {std::size_t(1), std::size_t(4), std::size_t(7), nodes.size()}) {
      const std::span<const Vec3> uvw(nodes.data(), n);
      std::vector<Rgb> all(frames.size() * n), one(n);
      texture.eval(frames, uvw, all);
      for (std::size_t f = 0; f < frames.size(); ++f) {
        texture.eval(frames[f].origin, frames[f].a, frames[f].b, frames[f].c, uvw, one);
        for (std::size_t i = 0; i < n; ++i)
          ASSERT_TRUE(same_bits(all[f * n + i], one[i])) << int(kind) << " frame " << f;
      }
    }
  }
}

TEST(Texture, ManyFramesWithTheirPlansInOneOctaveCallAreEachFramesEvalOctave) {
  // The renderer's gathered octave pixels: each frame with its own plan (from every octave kept
  // to every octave replaced), many frames in one call, each frame's bits as its own call gives
  // them. With 12 octaves a call's pairs fill up in the middle of a frame's nodes.
  const auto nodes = random_points(9, 1.0, 17);
  std::vector<NodeFrame> frames;
  std::vector<double> widths;
  int f = 0;
  for (const Vec3& p : random_points(40, 3.0, 19)) {
    frames.push_back(
        {p, Vec3{0.011, 0.002, -0.004}, Vec3{-0.003, 0.009, 0.001}, Vec3{0.0005, 0.0002, 0.004}});
    widths.push_back(std::pow(10.0, -4.0 + 5.0 * (f++ % 7) / 6.0));  // 1e-4 to 10
  }
  for (TextureKind kind : kAllKinds) {
    TextureParams params;
    params.kind = kind;
    params.scale = 2.5;
    params.octaves = 12;
    const Texture texture(params);
    std::vector<OctavePlan> plans;
    std::size_t constant = 0;
    for (const double w : widths) {
      plans.push_back(texture.octave_plan({{w, w, 0.0}, 1.0, 2e-2, {}, 2}));
      constant += plans.back().constant;
    }
    if (kind == TextureKind::turbulence) {
      EXPECT_GT(constant, 0u);  // some frames replace every octave
      EXPECT_LT(constant, plans.size());
    }
    for (const std::size_t n : {std::size_t(1), std::size_t(4), nodes.size()}) {
      const std::span<const Vec3> uvw(nodes.data(), n);
      std::vector<Rgb> all(frames.size() * n), one(n);
      texture.eval_octave(frames, plans, uvw, all);
      for (std::size_t i = 0; i < frames.size(); ++i) {
        texture.eval_octave(frames[i].origin, frames[i].a, frames[i].b, frames[i].c, uvw, plans[i],
                            one);
        for (std::size_t k = 0; k < n; ++k)
          ASSERT_TRUE(same_bits(all[i * n + k], one[k])) << int(kind) << " frame " << i;
      }
    }
  }
}

TEST(Texture, AConstantPlansValueIsWhatEvalOctaveGivesAtEveryNode) {
  // The renderer finishes a pixel whose plan replaces every octave with octave_constant, forming
  // no node: it must be eval_octave's value at any node, bit for bit.
  const auto nodes = random_points(7, 1.0, 31);
  const auto origins = random_points(12, 3.0, 37);
  for (TextureKind kind : kAllKinds) {
    TextureParams params;
    params.kind = kind;
    params.scale = 2.5;
    const Texture texture(params);
    if (!texture.octave_filters()) continue;
    std::size_t constant = 0;
    for (const double w : {1e-3, 1e-1, 3.0, 1e3}) {
      const OctavePlan plan = texture.octave_plan({{w, w, 0.0}, 1.0, 2e-2, {}, 2});
      if (!plan.constant) continue;
      ++constant;
      std::vector<Rgb> out(nodes.size());
      for (const Vec3& o : origins) {
        texture.eval_octave(o, Vec3{w, 0.0, 0.0}, Vec3{0.0, w, 0.0}, Vec3{}, nodes, plan, out);
        for (const Rgb& c : out)
          ASSERT_TRUE(same_bits(c, texture.octave_constant(plan))) << int(kind) << " " << w;
      }
    }
    // Marble's colour map is a function of the node: its plans are never constant.
    EXPECT_EQ(constant > 0, kind != TextureKind::marble) << int(kind);
  }
}

TEST(Texture, TheOctaveCallIsItsKeptOctavesSummedPointByPoint) {
  // The many-frame octave call against a sum written out here, with the single-point noise:
  // turbulence's octave n is 2^-n |noise(2^n q)|, kept with its plan's weight, over the plan's
  // replaced part. 30 octaves (a node's pairs fill a call 8 nodes at a time, 16 left over), 12,
  // and no nodes at all.
  const auto nodes = random_points(11, 1.0, 23);
  std::vector<NodeFrame> frames;
  for (const Vec3& p : random_points(30, 3.0, 29))
    frames.push_back(
        {p, Vec3{0.013, 0.001, -0.002}, Vec3{-0.002, 0.011, 0.003}, Vec3{0.001, -0.001, 0.006}});
  for (const int octaves : {30, 12}) {
    TextureParams params;
    params.kind = TextureKind::turbulence;
    params.scale = 2.5;
    params.offset = {0.1, 0.2, -0.3};
    params.octaves = octaves;
    const Texture texture(params);
    std::vector<OctavePlan> plans;
    std::size_t every = 0;
    for (std::size_t f = 0; f < frames.size(); ++f) {
      const double w = std::pow(10.0, -5.0 + 4.0 * double(f % 5) / 4.0);  // 1e-5 to 0.1
      // Every seventh frame keeps every octave (no tolerance).
      plans.push_back(texture.octave_plan({{w, w, 0.0}, 1.0, f % 7 == 3 ? 0.0 : 1e-3, {}, 2}));
      every += plans.back().weight[std::size_t(octaves - 1)] == 1.0;
    }
    EXPECT_GT(every, 0u);
    std::vector<Rgb> out(frames.size() * nodes.size());
    texture.eval_octave(frames, plans, nodes, out);
    for (std::size_t f = 0; f < frames.size(); ++f)
      for (std::size_t i = 0; i < nodes.size(); ++i) {
        const NodeFrame& fr = frames[f];
        const Vec3 p = fr.origin + fr.a * nodes[i].x + fr.b * nodes[i].y + fr.c * nodes[i].z;
        const Vec3 q = (p - params.offset) * params.scale;
        double sum = plans[f].replaced.r;
        for (int o = 0; o < octaves; ++o) {
          const double w = plans[f].weight[std::size_t(o)];
          if (w > 0.0)
            sum += std::ldexp(1.0, -o) * w * std::abs(double(noise(q * std::ldexp(1.0, o))));
        }
        const Rgb& c = out[f * nodes.size() + i];
        ASSERT_NEAR(c.r, sum, 1e-12) << octaves << " octaves, frame " << f << " node " << i;
        ASSERT_EQ(c.r, c.g);
        ASSERT_EQ(c.r, c.b);
      }
    texture.eval_octave(frames, plans, {}, std::span<Rgb>());  // no nodes: nothing to write
  }
}

TEST(Texture, NoiseIsGreyHalfPlusHalfNoise) {
  const Texture texture = make(TextureKind::noise);
  for (const Vec3& p : random_points(200, 20.0, 5)) {
    const Rgb c = texture.eval(p);
    EXPECT_NEAR(c.r, 0.5 + 0.5 * noise_reference(p), 1e-6);
    EXPECT_EQ(c.r, c.g);
    EXPECT_EQ(c.g, c.b);
  }
}

TEST(Texture, TurbulenceIsGreyTurbulenceOfItsOctaves) {
  TextureParams params;
  params.kind = TextureKind::turbulence;
  params.octaves = 5;
  const Texture texture(params);
  for (const Vec3& p : random_points(200, 1e6, 7)) {
    const Rgb c = texture.eval(p);
    EXPECT_NEAR(c.r, turbulence_reference(p, 5), 1e-6);
    EXPECT_EQ(c.r, c.b);
  }
}

TEST(Texture, TransformPlacesTheTexture) {
  const Vec3 offset{3.0, -2.0, 0.5};
  const double scale = 4.0;
  for (TextureKind kind : kAllKinds) {
    const Texture placed = make(kind, scale, offset), base = make(kind);
    for (const Vec3& q : random_points(50, 0.9, 9)) {
      // Dyadic texture-space points keep (p - offset) * scale exact.
      const Vec3 qd{std::ldexp(std::round(std::ldexp(q.x, 16)), -16),
                    std::ldexp(std::round(std::ldexp(q.y, 16)), -16),
                    std::ldexp(std::round(std::ldexp(q.z, 16)), -16)};
      EXPECT_TRUE(same_bits(placed.eval(qd / scale + offset), base.eval(qd))) << int(kind);
    }
  }
}

TEST(Texture, MarbleIsItsSplineOfSineOfStripeAndTurbulence) {
  TextureParams params;
  params.kind = TextureKind::marble;
  params.frequency = 3.0;
  params.amplitude = 2.5;
  const Texture texture(params);
  for (const Vec3& p : random_points(200, 10.0, 11)) {
    const Rgb expected = marble_spline(std::sin(3.0 * p.x + 2.5 * turbulence_reference(p, 8)));
    // Turbulence within 1e-6, the sine's argument within 2.5e-6, the spline's slope below 2.
    EXPECT_LT(max_abs_diff(texture.eval(p), expected), 1e-5);
  }
}

TEST(Texture, MarbleSplineRunsFromVeinToWhiteInsideTheUnitCube) {
  const Rgb vein = marble_spline(-1.0), white = marble_spline(1.0);
  EXPECT_NEAR(vein.r, 0.22, 1e-12);
  EXPECT_NEAR(white.r, 0.95, 1e-12);
  Rgb previous = vein;
  for (int i = 1; i <= 2000; ++i) {
    const Rgb c = marble_spline(-1.0 + i / 1000.0);
    for (double v : {c.r, c.g, c.b}) {
      EXPECT_GE(v, 0.0);
      EXPECT_LE(v, 1.0);
    }
    // Continuous: no jump at the knots.
    EXPECT_LT(max_abs_diff(c, previous), 0.01);
    previous = c;
  }
  // Outside [-1, 1] the spline holds its ends.
  EXPECT_EQ(marble_spline(-3.0), vein);
  EXPECT_EQ(marble_spline(3.0), white);
}

TEST(Texture, ShellsAreWhiteThenGreenThenTurbulentRed) {
  const Texture texture = make(TextureKind::shells);
  for (const Vec3& p : random_points(2000, 1.2, 13)) {
    const double r = length(p);
    const Rgb c = texture.eval(p);
    if (r > 0.9) {
      EXPECT_EQ(c, (Rgb{1.0, 1.0, 1.0}));
    } else if (r > 0.7) {
      EXPECT_EQ(c, (Rgb{0.0, 1.0, 0.0}));
    } else {
      EXPECT_NEAR(c.r, turbulence_reference(p * 10.0, 8), 1e-6);
      EXPECT_EQ(c.g, 0.0);
      EXPECT_EQ(c.b, 0.0);
    }
  }
}

TEST(Texture, BandsChannelsFollowTheirOwnFrequencies) {
  TextureParams params;
  params.kind = TextureKind::bands;
  params.frequency = 0.5;
  params.high_frequency = 32.0;
  const Texture texture(params);
  for (const Vec3& p : random_points(200, 10.0, 17)) {
    const Rgb c = texture.eval(p);
    EXPECT_NEAR(c.r, 2.0 * std::abs(noise_reference(p * 0.5)), 2e-6);
    EXPECT_NEAR(c.g, 2.0 * std::abs(noise_reference(p * 32.0)), 2e-6);
    EXPECT_EQ(c.b, 0.0);
  }
}

TEST(Texture, MeanIsTheSpatialAverage) {
  for (TextureKind kind : kAllKinds) {
    const Texture texture = make(kind);
    std::vector<Vec3> points;
    std::mt19937_64 rng(19);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    while (points.size() < (1u << 17)) {
      // Shells: uniform in the unit ball, where its mean is taken; the others: a wide box.
      const Vec3 p{u(rng), u(rng), u(rng)};
      if (kind == TextureKind::shells && length(p) > 1.0) continue;
      points.push_back(kind == TextureKind::shells ? p : p * 200.0);
    }
    std::vector<Rgb> colours(points.size());
    texture.eval(points, colours);
    const Rgb sample = average(colours);
    Rgb variance;
    for (const Rgb& c : colours) variance += (c - sample) * (c - sample);
    variance *= 1.0 / static_cast<double>(colours.size());
    const Rgb mean = texture.mean(), se = texture.mean_standard_error();
    const double n = static_cast<double>(colours.size());
    EXPECT_NEAR(sample.r, mean.r, 5.0 * std::hypot(std::sqrt(variance.r / n), se.r)) << int(kind);
    EXPECT_NEAR(sample.g, mean.g, 5.0 * std::hypot(std::sqrt(variance.g / n), se.g)) << int(kind);
    EXPECT_NEAR(sample.b, mean.b, 5.0 * std::hypot(std::sqrt(variance.b / n), se.b)) << int(kind);
  }
}

TEST(Texture, MeanIsExactWhereTheTextureIsASumOfOctaves) {
  EXPECT_EQ(make(TextureKind::noise).mean(), (Rgb{0.5, 0.5, 0.5}));
  EXPECT_DOUBLE_EQ(make(TextureKind::turbulence).mean().g, turbulence_mean(8));
  EXPECT_DOUBLE_EQ(make(TextureKind::bands).mean().r, 2.0 * kMeanAbsNoise);
  EXPECT_EQ(make(TextureKind::turbulence).mean_standard_error(), Rgb{});
  // Marble and shells are estimates with a stated error, the same on every call and every copy.
  const Texture marble = make(TextureKind::marble);
  const Texture copy = marble;
  EXPECT_GT(marble.mean_standard_error().r, 0.0);
  EXPECT_LT(marble.mean_standard_error().r, 2e-3);
  EXPECT_EQ(marble.mean(), copy.mean());
  EXPECT_EQ(make(TextureKind::marble).mean(), marble.mean());
}

TEST(Texture, RejectsParametersItCannotEvaluate) {
  auto with = [](auto change) {
    TextureParams params;
    change(params);
    return params;
  };
  EXPECT_THROW(Texture(with([](TextureParams& p) { p.scale = 0.0; })), std::invalid_argument);
  EXPECT_THROW(Texture(with([](TextureParams& p) { p.octaves = 0; })), std::invalid_argument);
  EXPECT_THROW(Texture(with([](TextureParams& p) { p.octaves = kMaxOctaves + 1; })),
               std::invalid_argument);
  EXPECT_THROW(Texture(with([](TextureParams& p) {
                 p.kind = TextureKind::bands;
                 p.high_frequency = -1.0;
               })),
               std::invalid_argument);
  EXPECT_NO_THROW(Texture(with([](TextureParams& p) { p.octaves = kMaxOctaves; })));
}

// kNoiseBound is what the resolving rule's a-priori resolution rests on: |noise| never passes it.
// Searched where the noise is largest (near the cell centres, where all eight wavelets can add up)
// and at random, then climbed from the best points.
TEST(Texture, NoiseStaysWithinItsBound) {
  std::mt19937_64 random(16);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  double largest = 0.0;
  Vec3 best;
  for (int i = 0; i < 400000; ++i) {
    const Vec3 cell{std::floor(256 * unit(random)), std::floor(256 * unit(random)),
                    std::floor(256 * unit(random))};
    const Vec3 p = cell + (i % 2 ? Vec3{0.5, 0.5, 0.5} + Vec3{unit(random) - 0.5, unit(random) - 0.5,
                                                                unit(random) - 0.5} *
                                                           0.4
                                 : Vec3{unit(random), unit(random), unit(random)});
    const double v = std::abs(noise_reference(p));
    if (v > largest) largest = v, best = p;
  }
  // Climb from the best point found: the largest value nearby, step by step.
  for (double step = 0.05; step > 1e-6; step *= 0.5) {
    for (int k = 0; k < 200; ++k) {
      const Vec3 q = best + Vec3{unit(random) - 0.5, unit(random) - 0.5, unit(random) - 0.5} * step;
      const double v = std::abs(noise_reference(q));
      if (v > largest) largest = v, best = q;
    }
  }
  std::printf("largest |noise| found: %.4f (bound %.4f)\n", largest, kNoiseBound);
  EXPECT_LT(largest, kNoiseBound);
  EXPECT_GT(largest, 0.9) << "the search must reach the noise's peaks";
}

TEST(Texture, FinestWavelengthIsTheFinestOctaveThatCanMoveTheColour) {
  TextureParams params;
  params.kind = TextureKind::turbulence;
  params.scale = 4.0;
  params.octaves = 8;
  const Texture turbulence(params);
  EXPECT_DOUBLE_EQ(turbulence.finest_wavelength(), std::ldexp(1.0, -7) / 4.0);
  // Octave 7 spans 2^-7 kNoiseBound = 0.0096: under a swing of 1e-2 it is left out.
  EXPECT_DOUBLE_EQ(turbulence.finest_wavelength(1e-2), std::ldexp(1.0, -6) / 4.0);
  EXPECT_DOUBLE_EQ(turbulence.finest_wavelength(1e-3), std::ldexp(1.0, -7) / 4.0);
  EXPECT_TRUE(std::isinf(turbulence.finest_wavelength(2.0)));
  EXPECT_DOUBLE_EQ(make(TextureKind::noise, 3.0).finest_wavelength(), 1.0 / 3.0);
  EXPECT_TRUE(std::isinf(make(TextureKind::noise, 3.0).finest_wavelength(kNoiseBound)));
  EXPECT_DOUBLE_EQ(make(TextureKind::bands, 2.0).finest_wavelength(), 1.0 / 32.0);
  EXPECT_DOUBLE_EQ(make(TextureKind::shells).finest_wavelength(), std::ldexp(1.0, -7) / 10.0);
  // Marble's stripe, 2 pi / k, is coarser than its turbulence; only the octaves decide.
  EXPECT_DOUBLE_EQ(make(TextureKind::marble).finest_wavelength(), std::ldexp(1.0, -7));
  TextureParams flat;
  flat.kind = TextureKind::marble;
  flat.frequency = 0.0;
  flat.amplitude = 0.0;
  EXPECT_TRUE(std::isinf(Texture(flat).finest_wavelength()));
}

// Figure 5's plane: y = 0 under turbulence of scale 4 offset by 0.1 in y, one slice of the noise
// lattice (q_y = -0.4). Its mean is the sum of its octaves' slice means, not the 3-d mean.
TEST(Texture, APlaneAlongTheLatticeHasItsSlicesMeanNotTheSpatialOne) {
  TextureParams params;
  params.kind = TextureKind::turbulence;
  params.scale = 4.0;
  params.octaves = 8;
  params.offset = {0.0, 0.1, 0.0};
  const Texture texture(params);
  const MeanEstimate plane = texture.plane_mean({0.0, 1.0, 0.0});
  const std::vector<double> octaves = texture.slice_octave_means({0.0, 1.0, 0.0});
  ASSERT_EQ(octaves.size(), 8u);
  double sum = 0.0;
  for (std::size_t n = 0; n < octaves.size(); ++n) sum += std::ldexp(octaves[n], -int(n));
  std::printf("plane %.4f +- %.4f, octave slices sum %.4f, 3-d mean %.4f; octaves:", plane.mean.r,
              plane.standard_error.r, sum, texture.mean().r);
  for (const double m : octaves) std::printf(" %.4f", m);
  std::printf("\n");
  EXPECT_NEAR(plane.mean.r, sum, 4 * plane.standard_error.r + 1e-3);
  EXPECT_GT(plane.mean.r - texture.mean().r, 10 * plane.standard_error.r)
      << "the slice is brighter than space";
  for (const double m : octaves) EXPECT_GT(std::abs(m - kMeanAbsNoise), 0.003);
  // A plane in general position passes through every height of the lattice: the spatial mean.
  const MeanEstimate tilted = texture.plane_mean({0.3, 1.0, 0.2});
  EXPECT_NEAR(tilted.mean.r, texture.mean().r, 4 * tilted.standard_error.r + 1e-3);
  EXPECT_TRUE(texture.slice_octave_means({0.3, 1.0, 0.2}).empty());
}

TEST(Clamp, MeanCompensationOnASliceUsesTheSlicesOctaveMeans) {
  TextureParams params;
  params.kind = TextureKind::turbulence;
  params.scale = 4.0;
  params.offset = {0.0, 0.1, 0.0};
  const Texture texture(params);
  const std::vector<double> octaves = texture.slice_octave_means({0.0, 1.0, 0.0});
  ClampParams clamp;
  clamp.width = 1e6;  // every octave dropped
  clamp.compensation = Compensation::mean;
  EXPECT_NEAR(texture.eval_clamped({0.3, 0.0, 0.7}, clamp).r, texture.mean().r, 1e-12);
  double expected = 0.0;
  for (std::size_t n = 0; n < octaves.size(); ++n) expected += std::ldexp(octaves[n], -int(n));
  EXPECT_NEAR(texture.eval_clamped({0.3, 0.0, 0.7}, clamp, octaves).r, expected, 1e-12);
  EXPECT_NEAR(expected, texture.plane_mean({0.0, 1.0, 0.0}).mean.r, 2e-3);
}

TEST(Clamp, KeepsOctavesNoShorterThanTheWidth) {
  EXPECT_EQ(clamp_octave_weight(0.25, 0.25, false), 1.0);
  EXPECT_EQ(clamp_octave_weight(0.25, 0.2500001, false), 0.0);
  EXPECT_EQ(clamp_octave_weight(1e-9, 0.0, false), 1.0);
  EXPECT_EQ(clamp_octave_weight(1e-9, -1.0, true), 1.0);
  // Fade: 0 at the width, 1 from twice the width, smooth and rising between.
  EXPECT_EQ(clamp_octave_weight(0.25, 0.25, true), 0.0);
  EXPECT_EQ(clamp_octave_weight(0.5, 0.25, true), 1.0);
  EXPECT_NEAR(clamp_octave_weight(std::sqrt(2.0) * 0.25, 0.25, true), 0.5, 1e-12);
  double previous = 0.0;
  for (int i = 1; i <= 100; ++i) {
    const double w = clamp_octave_weight(0.25 * (1.0 + i / 100.0), 0.25, true);
    EXPECT_GE(w, previous);
    EXPECT_LT(w - previous, 0.03);
    previous = w;
  }
}

TEST(Clamp, ZeroWidthIsPointSampling) {
  for (TextureKind kind : kAllKinds) {
    const Texture texture = make(kind);
    for (Compensation compensation :
         {Compensation::none, Compensation::mean, Compensation::scale}) {
      for (const Vec3& p : random_points(100, kind == TextureKind::shells ? 1.0 : 30.0, 23)) {
        EXPECT_LT(max_abs_diff(texture.eval_clamped(p, {0.0, true, compensation}), texture.eval(p)),
                  1e-5)
            << int(kind);
      }
    }
  }
}

TEST(Clamp, UncompensatedLosesExactlyTheDroppedOctaves) {
  const Texture texture = make(TextureKind::turbulence);
  // Width 0.1: octaves 0-3 (wavelengths 1 ... 1/8) stay, 4-7 go.
  const ClampParams clamp{0.1, false, Compensation::none};
  double lost = 0.0;
  const auto points = random_points(20000, 100.0, 29);
  for (const Vec3& p : points) {
    const double clamped = texture.eval_clamped(p, clamp).r;
    EXPECT_NEAR(clamped, turbulence_reference(p, 4), 1e-6);
    lost += turbulence_reference(p, 8) - clamped;
  }
  // On average the loss is the dropped octaves' mean: kMeanAbsNoise (1/16 + ... + 1/128).
  const double expected = turbulence_mean(8) - turbulence_mean(4);
  EXPECT_NEAR(lost / double(points.size()), expected, 0.03 * expected);
}

TEST(Clamp, MeanCompensationReplacesDroppedOctavesByTheirMean) {
  const Texture texture = make(TextureKind::turbulence);
  for (const Vec3& p : random_points(500, 100.0, 31)) {
    const double none = texture.eval_clamped(p, {0.1, false, Compensation::none}).r;
    const double mean = texture.eval_clamped(p, {0.1, false, Compensation::mean}).r;
    EXPECT_NEAR(mean - none, turbulence_mean(8) - turbulence_mean(4), 1e-12);
  }
}

TEST(Clamp, WideFootprintGivesTheTrueMeanNotPbrtsBrighterOne) {
  const Texture texture = make(TextureKind::turbulence);
  for (Compensation compensation : {Compensation::mean, Compensation::scale}) {
    for (bool fade : {false, true}) {
      for (const Vec3& p : random_points(100, 1e5, 37)) {
        // Every octave's wavelength (at most 1) is under a footprint 2 units wide.
        EXPECT_DOUBLE_EQ(texture.eval_clamped(p, {2.0, fade, compensation}).r, turbulence_mean(8));
      }
    }
  }
  // pbrt-v4 gives 0.2 + 0.2 (2 - 2^-7) here: its compensation counts the first dropped octave twice
  // and takes 0.2 for the mean.
  const double pbrt = 0.2 + 0.2 * (2.0 - 1.0 / 128.0);
  EXPECT_GT(pbrt / turbulence_mean(8), 1.3);
  EXPECT_EQ(texture.eval_clamped({0.3, 0.3, 0.3}, {2.0, false, Compensation::none}).r, 0.0);
}

TEST(Clamp, ScaleCompensationKeepsTheExpectedValue) {
  const Texture texture = make(TextureKind::turbulence);
  const auto points = random_points(40000, 200.0, 41);
  double sum = 0.0, sum_sq = 0.0;
  for (const Vec3& p : points) {
    const double v = texture.eval_clamped(p, {0.3, false, Compensation::scale}).r;
    sum += v;
    sum_sq += v * v;
  }
  const double n = double(points.size()), m = sum / n;
  EXPECT_NEAR(m, turbulence_mean(8), 5.0 * std::sqrt((sum_sq / n - m * m) / n));
}

TEST(Clamp, FadeIsContinuousInTheWidthWhereTheHardCutJumps) {
  const Texture texture = make(TextureKind::turbulence);
  for (const Vec3& p : random_points(50, 30.0, 43)) {
    // Across 1/8, where octave 3 leaves.
    const double below = 0.125 * (1.0 - 1e-9), above = 0.125 * (1.0 + 1e-9);
    const double octave3 = std::abs(noise_reference(p * 8.0)) / 8.0;
    const double hard_jump = texture.eval_clamped(p, {below, false, Compensation::none}).r -
                             texture.eval_clamped(p, {above, false, Compensation::none}).r;
    EXPECT_NEAR(hard_jump, octave3, 1e-6);
    // With fade, every width: a small step in width makes a small step in value.
    double previous = texture.eval_clamped(p, {0.01, true, Compensation::none}).r;
    for (double w = 0.01; w < 2.0; w *= 1.01) {
      const double v = texture.eval_clamped(p, {w, true, Compensation::none}).r;
      EXPECT_LT(std::abs(v - previous), 0.02) << w;
      previous = v;
    }
  }
}

TEST(Clamp, WidthIsInWorldUnits) {
  const Texture scaled = make(TextureKind::turbulence, 4.0), base = make(TextureKind::turbulence);
  for (const Vec3& q : random_points(100, 10.0, 47)) {
    // A footprint 0.05 wide in the world is 0.2 wide in the scaled texture's space.
    EXPECT_NEAR(scaled.eval_clamped(q / 4.0, {0.05, true, Compensation::mean}).r,
                base.eval_clamped(q, {0.2, true, Compensation::mean}).r, 1e-12);
  }
}

// Section 1.1, last paragraph: clamp the high band away and compensate its energy on what is left,
// and the far field keeps its brightness but takes the wrong colour.
TEST(Clamp, BandsUnderEnergyCompensationShowTheWrongColour) {
  const Texture texture = make(TextureKind::bands);  // red at frequency 1, green at 16
  const Rgb truth = texture.mean();
  // Width 0.25: the red band's wavelength 1 stays, the green band's 1/16 goes.
  const auto points = random_points(40000, 100.0, 53);
  auto far_field = [&](Compensation compensation) {
    std::vector<Rgb> colours;
    for (const Vec3& p : points)
      colours.push_back(texture.eval_clamped(p, {0.25, false, compensation}));
    return average(colours);
  };
  auto green_share = [](const Rgb& c) { return c.g / (c.r + c.g); };
  const Rgb energy = far_field(Compensation::scale), mean = far_field(Compensation::mean);
  EXPECT_NEAR(green_share(truth), 0.5, 1e-12);
  // Energy compensation: the brightness is right within sampling error, the colour is red.
  EXPECT_NEAR(energy.r + energy.g, truth.r + truth.g, 0.02 * (truth.r + truth.g));
  EXPECT_LT(green_share(energy), 1e-12);
  // Replacing the dropped band by its own mean keeps the colour.
  EXPECT_NEAR(green_share(mean), 0.5, 0.01);
}

TEST(Figure1, SignalIsTheSumOfSines) {
  EXPECT_DOUBLE_EQ(figure1_signal(3, 0.7), std::sin(0.7) + std::sin(1.4) + std::sin(2.1));
  EXPECT_EQ(figure1_signal(20, 0.0), 0.0);
}

TEST(Figure1, ClosedFormEnergyMatchesNumericIntegral) {
  for (int terms : {1, 10, 15, 20}) {
    const double exact = figure1_energy_exact(terms, -10.0, 10.0);
    EXPECT_NEAR(figure1_energy_numeric(terms, -10.0, 10.0, 400), exact, 1e-9 * exact) << terms;
  }
  // Over one period the cross terms vanish: I = pi N (Parseval).
  EXPECT_NEAR(figure1_energy_exact(7, 0.0, 2.0 * M_PI), 7.0 * M_PI, 1e-12);
}

TEST(Figure1, EnergyFallsAsTheSignalIsClamped) {
  const double i20 = figure1_energy_exact(20, -10.0, 10.0);
  const double i15 = figure1_energy_exact(15, -10.0, 10.0);
  const double i10 = figure1_energy_exact(10, -10.0, 10.0);
  EXPECT_GT(i20, i15);
  EXPECT_GT(i15, i10);
  // Each sine carries about half its interval's length, 10, of energy.
  EXPECT_NEAR(i20 / i10, 2.0, 0.2);
}

}  // namespace
}  // namespace solidfarm
