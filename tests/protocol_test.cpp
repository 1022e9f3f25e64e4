#include "core/protocol/protocol.h"
#include "core/render/render.h"

#include <gtest/gtest.h>

#include <array>
#include <bit>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <cstring>
#include <functional>
#include <limits>
#include <random>

#include <msgpack.hpp>

namespace solidfarm {
namespace {

TileResult sample_result() {
  TileResult m;
  m.id = {0x0123456789abcdefull, 2, 17, 1};
  m.tile = TileBuffer(Rect{8, 16, 13, 19});
  const auto pixels = static_cast<std::size_t>(m.tile.rect.area());
  m.tile.rgb.resize(3 * pixels);
  m.tile.evals.resize(pixels);
  m.tile.flags.resize(pixels);
  // Values whose bits a lossy encoding would change: signed zero, a denormal, the extremes.
  const float special[] = {-0.0f, std::numeric_limits<float>::denorm_min(),
                           std::numeric_limits<float>::max(), 1.0f / 3.0f};
  for (std::size_t i = 0; i < m.tile.rgb.size(); ++i)
    m.tile.rgb[i] = i < 4 ? special[i] : static_cast<float>(i) * 0.173f;
  for (std::size_t i = 0; i < pixels; ++i) {
    m.tile.evals[i] = static_cast<std::uint32_t>(75 + 27 * i);
    m.tile.flags[i] = static_cast<std::uint8_t>(i % 4);
  }
  m.tile.seconds = 0.0125;
  m.wait_seconds = 0.5;
  m.hold_seconds = 0.75;
  m.tile.cpu_seconds = 0.0117;
  m.started = 86400.000123;  // a day after the worker's clock began
  return m;
}

template <class T>
T round_trip(const T& message) {
  std::string error;
  const std::optional<Message> decoded = decode(encode(message), error);
  EXPECT_TRUE(decoded.has_value()) << error;
  EXPECT_TRUE(decoded && std::holds_alternative<T>(*decoded));
  return decoded ? std::get<T>(*decoded) : T{};
}

bool rejected(std::string_view bytes) {
  std::string error;
  const bool dropped = !decode(bytes, error).has_value();
  return dropped && !error.empty();
}

// A message built field by field, to make frames the encoder never would.
std::string packed(const std::function<void(msgpack::packer<msgpack::sbuffer>&)>& fill) {
  msgpack::sbuffer buffer;
  msgpack::packer<msgpack::sbuffer> pk(buffer);
  fill(pk);
  return std::string(buffer.data(), buffer.size());
}

void pack_str(msgpack::packer<msgpack::sbuffer>& pk, std::string_view s) {
  pk.pack_str(static_cast<std::uint32_t>(s.size()));
  pk.pack_str_body(s.data(), static_cast<std::uint32_t>(s.size()));
}

TEST(Protocol, ReadyRoundTrips) {
  const Ready m = round_trip(Ready{"host:42:0", "host", 8});
  EXPECT_EQ(m.worker, "host:42:0");
  EXPECT_EQ(m.host, "host");
  EXPECT_EQ(m.threads, 8u);
}

TEST(Protocol, JobRoundTripsWithItsHash) {
  const std::string source = "name = \"tiny\"\nwidth = 48\n";
  const JobText m = round_trip(JobText{job_hash(source), source});
  EXPECT_EQ(m.source, source);
  EXPECT_EQ(m.hash, job_hash(source));
}

TEST(Protocol, TileRequestRoundTrips) {
  const TileRequest sent{{99, 3, 4, 5}, Rect{16, 0, 32, 16}};
  const TileRequest m = round_trip(sent);
  EXPECT_EQ(m.id, sent.id);
  EXPECT_EQ(m.rect, sent.rect);
}

TEST(Protocol, TileResultKeepsEveryBit) {
  const TileResult sent = sample_result();
  const TileResult m = round_trip(sent);
  EXPECT_EQ(m.id, sent.id);
  EXPECT_EQ(m.tile.rect, sent.tile.rect);
  ASSERT_EQ(m.tile.rgb.size(), sent.tile.rgb.size());
  for (std::size_t i = 0; i < sent.tile.rgb.size(); ++i)
    EXPECT_EQ(std::bit_cast<std::uint32_t>(m.tile.rgb[i]),
              std::bit_cast<std::uint32_t>(sent.tile.rgb[i]))
        << "channel " << i;
  EXPECT_EQ(m.tile.evals, sent.tile.evals);
  EXPECT_EQ(m.tile.flags, sent.tile.flags);
  EXPECT_EQ(m.tile.seconds, sent.tile.seconds);
  EXPECT_EQ(m.wait_seconds, sent.wait_seconds);
  EXPECT_EQ(m.hold_seconds, sent.hold_seconds);
  EXPECT_EQ(m.tile.cpu_seconds, sent.tile.cpu_seconds);
  EXPECT_EQ(m.started, sent.started);
}

TEST(Protocol, WholeSecondDurationsRoundTrip) {
  // The packer writes integral doubles as integers; the decoder must read them back as durations.
  TileResult sent = sample_result();
  sent.tile.seconds = 0.0;
  sent.wait_seconds = 2.0;
  sent.hold_seconds = 3.0;
  const TileResult m = round_trip(sent);
  EXPECT_EQ(m.tile.seconds, 0.0);
  EXPECT_EQ(m.wait_seconds, 2.0);
  EXPECT_EQ(m.hold_seconds, 3.0);
  TileResult negative = sample_result();
  negative.hold_seconds = -2.0;  // packed as a negative integer
  std::string error;
  EXPECT_FALSE(decode(encode(negative), error).has_value());
}

TEST(Protocol, HeartbeatAndGoodbyeRoundTrip) {
  round_trip(Heartbeat{});
  EXPECT_EQ(round_trip(Goodbye{"SIGTERM"}).reason, "SIGTERM");
  EXPECT_FALSE(round_trip(Goodbye{"done", false}).refused);
  EXPECT_TRUE(round_trip(Goodbye{"blocklisted", true}).refused);
}

TEST(Protocol, TileFailedRoundTrips) {
  const TileFailed failed = round_trip(TileFailed{{7, 1, 2, 3}, "the renderer failed: x"});
  EXPECT_EQ(failed.id, (AttemptId{7, 1, 2, 3}));
  EXPECT_EQ(failed.reason, "the renderer failed: x");
}

// Issue 12: one byte of a label that was not UTF-8 made the master fail after rendering
// everything (its JSON writer threw on the report). Every string is checked at the decoder.
TEST(Protocol, DropsStringsThatAreNotUtf8) {
  EXPECT_FALSE(rejected(encode(Ready{"w\xc3\xa9rker \xe2\x82\xac \xf0\x9f\x98\x80", "h", 1})));
  for (const std::string bad : {"\xff", "a\xc3", "\xc0\xaf", "\xe0\x80\xaf", "\xed\xa0\x80",
                                "\xf4\x90\x80\x80", "\xf8\x88\x80\x80\x80", "\x80"}) {
    EXPECT_FALSE(is_utf8(bad)) << bad.size();
    EXPECT_TRUE(rejected(encode(Ready{bad, "h", 1})));
    EXPECT_TRUE(rejected(encode(Ready{"w", bad, 1})));
    EXPECT_TRUE(rejected(encode(Goodbye{bad})));
    EXPECT_TRUE(rejected(encode(TileFailed{{}, bad})));
    EXPECT_TRUE(rejected(encode(JobText{job_hash(bad), bad})));
  }
}

TEST(Protocol, MessageNamesFollowTheSchema) {
  EXPECT_EQ(message_name(Ready{}), "ready");
  EXPECT_EQ(message_name(JobText{}), "job");
  EXPECT_EQ(message_name(TileRequest{}), "tile");
  EXPECT_EQ(message_name(TileResult{}), "result");
  EXPECT_EQ(message_name(Heartbeat{}), "heartbeat");
  EXPECT_EQ(message_name(Goodbye{}), "goodbye");
  EXPECT_EQ(message_name(TileFailed{}), "failed");
}

TEST(Protocol, JobHashIsFnv1a64) {
  // The published FNV-1a test vectors: the hash must not depend on the build or the host.
  EXPECT_EQ(job_hash(""), 0xcbf29ce484222325ull);
  EXPECT_EQ(job_hash("a"), 0xaf63dc4c8601ec8cull);
  EXPECT_EQ(job_hash("foobar"), 0x85944171f73967e8ull);
}

TEST(Protocol, DropsEveryTruncation) {
  const std::string whole = encode(sample_result());
  for (std::size_t n = 0; n < whole.size(); ++n)
    EXPECT_TRUE(rejected(std::string_view(whole).substr(0, n))) << n << " bytes";
}

TEST(Protocol, DropsTrailingBytes) {
  std::string bytes = encode(Heartbeat{});
  bytes += '\0';
  EXPECT_TRUE(rejected(bytes));
}

TEST(Protocol, DropsAnotherVersion) {
  const std::string bytes = packed([](auto& pk) {
    pk.pack_array(2);
    pk.pack(kProtocolVersion + 1);
    pk.pack(std::uint8_t{5});
  });
  std::string error;
  EXPECT_FALSE(decode(bytes, error).has_value());
  EXPECT_NE(error.find("version"), std::string::npos) << error;
}

TEST(Protocol, TellsTheVersionOfAnyMessage) {
  EXPECT_EQ(message_version(encode(Heartbeat{})), kProtocolVersion);
  EXPECT_EQ(message_version(encode(sample_result())), kProtocolVersion);
  EXPECT_EQ(message_version(packed([](auto& pk) {
              pk.pack_array(2);
              pk.pack(std::uint32_t{200});
              pk.pack(std::uint8_t{5});
            })),
            200u);
  EXPECT_FALSE(message_version("").has_value());
  EXPECT_FALSE(message_version("\x92").has_value());
  EXPECT_FALSE(message_version("garbage").has_value());
  // Version 1's goodbye, the one message an old worker can read: [1, 6, reason].
  const std::string old = encode_version1_goodbye("update");
  const msgpack::object_handle h = msgpack::unpack(old.data(), old.size());
  ASSERT_EQ(h.get().type, msgpack::type::ARRAY);
  ASSERT_EQ(h.get().via.array.size, 3u);
  EXPECT_EQ(h.get().via.array.ptr[0].as<int>(), 1);
  EXPECT_EQ(h.get().via.array.ptr[1].as<int>(), 6);
  EXPECT_EQ(h.get().via.array.ptr[2].as<std::string>(), "update");
}

TEST(Protocol, DropsUnknownTypeAndWrongArity) {
  EXPECT_TRUE(rejected(packed([](auto& pk) {
    pk.pack_array(2);
    pk.pack(kProtocolVersion);
    pk.pack(std::uint8_t{7});
  })));
  EXPECT_TRUE(rejected(packed([](auto& pk) {
    pk.pack_array(3);
    pk.pack(kProtocolVersion);
    pk.pack(std::uint8_t{5});  // a heartbeat has no fields
    pk.pack(1);
  })));
}

// A result of sample_result's attempt and rectangle with the given binary fields (repeats, rgb,
// evals, flags) as they are, with the schema's arity, so that only the fields can be wrong.
// A result whose binary fields (repeats, rgb, evals_repeats, evals, flags) are as given.
std::string result_with_fields(const std::array<std::string, 5>& fields) {
  const TileResult good = sample_result();
  return packed([&](auto& pk) {
    pk.pack_array(2 + 4 + 4 + 10);
    pk.pack(kProtocolVersion);
    pk.pack(std::uint8_t{4});
    pk.pack(good.id.job);
    pk.pack(good.id.variant);
    pk.pack(good.id.tile);
    pk.pack(good.id.attempt);
    pk.pack(good.tile.rect.x0);
    pk.pack(good.tile.rect.y0);
    pk.pack(good.tile.rect.x1);
    pk.pack(good.tile.rect.y1);
    for (const std::string& field : fields) {
      pk.pack_bin(static_cast<std::uint32_t>(field.size()));
      pk.pack_bin_body(field.data(), static_cast<std::uint32_t>(field.size()));
    }
    for (int k = 0; k < 5; ++k) pk.pack(0.5);  // the durations and the start
  });
}

// The same with no repeats (every pixel's colour) and planes of the given lengths in bytes.
std::string result_with_planes(std::size_t rgb, std::size_t evals, std::size_t flags) {
  return result_with_fields({std::string(), std::string(rgb, '\0'), std::string(),
                             std::string(evals, '\0'), std::string(flags, '\0')});
}

TEST(Protocol, DropsPixelsThatDisagreeWithTheRectangle) {
  const std::size_t pixels = static_cast<std::size_t>(sample_result().tile.rect.area());
  const std::size_t rgb = 12 * pixels;
  // The lengths a result may have: counts in 1, 2 or 4 bytes a pixel, flags empty or a byte each.
  for (const std::size_t evals : {pixels, 2 * pixels, 4 * pixels})
    for (const std::size_t flags : {std::size_t{0}, pixels}) {
      std::string error;
      EXPECT_TRUE(decode(result_with_planes(rgb, evals, flags), error).has_value())
          << evals << " " << flags << ": " << error;
    }
  // And what it may not: each plane a byte short or long, counts of 3 bytes, no counts at all.
  const std::size_t bad[][3] = {{rgb - 1, pixels, 0},     {rgb + 1, pixels, 0},
                                {rgb, pixels - 1, 0},     {rgb, 4 * pixels + 1, 0},
                                {rgb, 3 * pixels, 0},     {rgb, 0, 0},
                                {rgb, pixels, pixels - 1}, {rgb, pixels, 1}};
  for (const auto& b : bad) {
    std::string error;
    EXPECT_FALSE(decode(result_with_planes(b[0], b[1], b[2]), error).has_value())
        << b[0] << " " << b[1] << " " << b[2];
    EXPECT_NE(error.find("wrong length"), std::string::npos) << error;
  }
}

// Version 5: a pixel whose colour has the bits of the one before it travels as a bit. A background
// tile is a bit a pixel and one colour; a tile of distinct colours is sent whole; -0 and +0, or
// two NaNs of different bits, are not repeats of each other; and a malformed mask is dropped.
TEST(Protocol, RepeatedColoursTravelAsABitAPixel) {
  TileResult m = sample_result();  // 5 x 3 pixels, all colours distinct
  const std::size_t pixels = m.tile.evals.size();
  const std::size_t whole = encode(m).size();
  EXPECT_EQ(round_trip(m).tile.rgb, m.tile.rgb);
  // Every pixel the colour of the first: one colour and 2 bytes of bits instead of 15 colours.
  TileResult flat = m;
  for (std::size_t i = 3; i < flat.tile.rgb.size(); ++i) flat.tile.rgb[i] = flat.tile.rgb[i % 3];
  EXPECT_EQ(encode(flat).size(), whole - 12 * (pixels - 1) + 2);
  EXPECT_TRUE(same_floats(round_trip(flat).tile.rgb, flat.tile.rgb));
  // Runs broken by one pixel of another colour, and -0 beside +0 (equal, but other bits).
  TileResult runs = flat;
  runs.tile.rgb[3 * 7] = 0.25f;
  runs.tile.rgb[3 * 11 + 1] = -0.0f;
  runs.tile.rgb[3 * 12 + 1] = 0.0f;
  const TileResult back = round_trip(runs);
  EXPECT_TRUE(same_floats(back.tile.rgb, runs.tile.rgb));
  EXPECT_TRUE(std::signbit(back.tile.rgb[3 * 11 + 1]));
  EXPECT_FALSE(std::signbit(back.tile.rgb[3 * 12 + 1]));
  // One repeat saves 12 bytes and costs 2: sent; none: the field stays empty.
  TileResult one = m;
  std::copy_n(&one.tile.rgb[0], 3, &one.tile.rgb[3]);
  EXPECT_EQ(encode(one).size(), whole - 12 + 2);
  EXPECT_TRUE(same_floats(round_trip(one).tile.rgb, one.tile.rgb));

  // Malformed masks, each with an rgb field of the length its bits ask for.
  const auto with_mask = [&](const std::string& mask, std::size_t colours) {
    return result_with_fields({mask, std::string(12 * colours, '\0'), std::string(),
                               std::string(pixels, '\1'), std::string()});
  };
  std::string error;
  ASSERT_TRUE(decode(with_mask(std::string("\x02\x00", 2), pixels - 1), error)) << error;
  // Each refused by the check it names: the mask's own, or rgb's length against what it leaves.
  struct Bad {
    std::string mask;
    std::size_t colours;
    std::string field;
  };
  const Bad bad[] = {
      {std::string("\x01\x00", 2), pixels - 1, "'repeats'"},  // the first has none before it
      {std::string("\x00\x80", 2), pixels - 1, "'repeats'"},  // bit 15: past the 15th pixel
      {std::string("\x02", 1), pixels - 1, "'repeats'"},       // a byte short
      {std::string("\x02\x00\x00", 3), pixels - 1, "'repeats'"},
      {std::string("\x02\x00", 2), pixels, "'rgb'"},  // colours for a pixel its bit repeats
      {std::string("\x06\x00", 2), pixels - 1, "'rgb'"}};
  for (const Bad& b : bad) {
    EXPECT_FALSE(decode(with_mask(b.mask, b.colours), error).has_value())
        << int(static_cast<unsigned char>(b.mask[0])) << " " << b.mask.size() << " " << b.colours;
    EXPECT_NE(error.find("field " + b.field), std::string::npos) << error;
  }
}

// The encoder finds repeats eight pixels at a time (AVX2 lanes) and the runs between them a word
// of the mask at a time: its fields must be, byte for byte, what the format says pixel by pixel.
// Tiles of many widths (pixel counts under 8, at and around multiples of 8 and of 64), runs of
// repeats of random lengths, counts of each width (1, 2 and 4 bytes), and colours that differ from
// the pixel before in one float only, or only in a zero's sign; each field read back raw from the
// message and compared with its definition computed here one pixel at a time.
TEST(Protocol, RepeatMasksAreThePixelByPixelOnes) {
  std::mt19937 random(15);
  const auto bin = [](const msgpack::object& o) {
    EXPECT_EQ(o.type, msgpack::type::BIN);
    return std::string(o.via.bin.ptr, o.via.bin.size);
  };
  int tiles = 0;
  for (const int w : {1, 3, 7, 8, 9, 15, 16, 17, 31, 32, 33, 63, 64, 65})
    for (const int h : {1, 2, 5, 32})
      for (int trial = 0; trial < 6; ++trial) {
        TileResult m = sample_result();
        m.tile = TileBuffer(Rect{0, 0, w, h});
        const std::size_t n = static_cast<std::size_t>(w) * h;
        // Runs: each pixel repeats the one before with a probability that varies by trial.
        std::uniform_real_distribution<double> unit(0.0, 1.0);
        const double p = trial / 5.0;
        for (std::size_t i = 0; i < n; ++i) {
          const bool repeat = i > 0 && unit(random) < p;
          for (int c = 0; c < 3; ++c)
            m.tile.rgb[3 * i + c] = repeat ? m.tile.rgb[3 * (i - 1) + c] : float(random() % 4);
          // Counts of each width in turn: 1 byte (under 256), 2 and 4 (past 65535).
          const std::uint32_t scale = trial % 3 == 0 ? 9u : trial % 3 == 1 ? 300u : 70000u;
          m.tile.evals[i] = repeat ? m.tile.evals[i - 1] : std::uint32_t(random() % 3) * scale;
          if (repeat && unit(random) < 0.2) {  // one float off, or one zero of the other sign
            const int c = int(random() % 3);
            m.tile.rgb[3 * i + c] = m.tile.rgb[3 * i + c] == 0.0f
                                        ? -m.tile.rgb[3 * i + c]
                                        : std::nextafter(m.tile.rgb[3 * i + c], 10.0f);
          }
        }
        // The fields by their definitions (protocol.cpp), one pixel at a time.
        std::string colour_bits((n + 7) / 8, '\0'), count_bits((n + 7) / 8, '\0');
        std::size_t colour_repeats = 0, count_repeats = 0;
        for (std::size_t i = 1; i < n; ++i) {
          if (std::memcmp(&m.tile.rgb[3 * i], &m.tile.rgb[3 * (i - 1)], 12) == 0) {
            colour_bits[i / 8] = char(colour_bits[i / 8] | 1 << (i % 8));
            ++colour_repeats;
          }
          if (m.tile.evals[i] == m.tile.evals[i - 1]) {
            count_bits[i / 8] = char(count_bits[i / 8] | 1 << (i % 8));
            ++count_repeats;
          }
        }
        const bool colours_masked = colour_repeats * 12 > colour_bits.size();
        std::string colours;
        for (std::size_t i = 0; i < n; ++i)
          if (!colours_masked || !(colour_bits[i / 8] >> (i % 8) & 1))
            colours.append(reinterpret_cast<const char*>(&m.tile.rgb[3 * i]), 12);
        const std::uint32_t most = *std::max_element(m.tile.evals.begin(), m.tile.evals.end());
        const std::size_t width = most <= 255 ? 1 : most <= 65535 ? 2 : 4;
        const bool counts_masked = count_repeats * width > count_bits.size();
        std::string counts;
        for (std::size_t i = 0; i < n; ++i)
          if (!counts_masked || !(count_bits[i / 8] >> (i % 8) & 1))
            counts.append(reinterpret_cast<const char*>(&m.tile.evals[i]), width);

        const std::string frame = encode(m);
        const msgpack::object_handle handle = msgpack::unpack(frame.data(), frame.size());
        const msgpack::object_array& fields = handle.get().via.array;
        ASSERT_GE(fields.size, 15u);
        EXPECT_EQ(bin(fields.ptr[10]), colours_masked ? colour_bits : std::string())
            << w << " x " << h << ", trial " << trial;
        EXPECT_EQ(bin(fields.ptr[11]), colours) << w << " x " << h << ", trial " << trial;
        EXPECT_EQ(bin(fields.ptr[12]), counts_masked ? count_bits : std::string())
            << w << " x " << h << ", trial " << trial;
        EXPECT_EQ(bin(fields.ptr[13]), counts) << w << " x " << h << ", trial " << trial;
        const TileResult back = round_trip(m);
        EXPECT_TRUE(same_floats(back.tile.rgb, m.tile.rgb));
        EXPECT_EQ(back.tile.evals, m.tile.evals);
        ++tiles;
      }
  EXPECT_EQ(tiles, 14 * 4 * 6);
}

// Version 4: a result's counts travel in the narrowest width that holds the tile's largest, and its
// flags not at all when they are all 0; every value comes back as it was sent.
TEST(Protocol, ResultCountsTravelInTheNarrowestWidth) {
  TileResult sent = sample_result();
  const std::size_t pixels = sent.tile.evals.size();
  const std::size_t full = encode(sent).size();  // counts up to 453: 2 bytes; flags present
  for (const auto& [most, width] : {std::pair<std::uint32_t, std::size_t>{1, 1}, {255, 1}, {256, 2},
                                    {65535, 2}, {65536, 4}, {UINT32_MAX, 4}}) {
    TileResult m = sent;
    for (std::size_t i = 0; i < pixels; ++i) m.tile.evals[i] = static_cast<std::uint32_t>(i % 2);
    m.tile.evals[pixels / 2] = most;
    EXPECT_EQ(encode(m).size(), full + (width - 2) * pixels) << most;
    EXPECT_EQ(round_trip(m).tile.evals, m.tile.evals) << most;
  }
  TileResult unflagged = sent;
  std::fill(unflagged.tile.flags.begin(), unflagged.tile.flags.end(), std::uint8_t{0});
  EXPECT_EQ(encode(unflagged).size(), full - pixels);
  EXPECT_EQ(round_trip(unflagged).tile.flags, unflagged.tile.flags);
  // One flagged pixel sends them all.
  unflagged.tile.flags[3] = kBounded;
  EXPECT_EQ(encode(unflagged).size(), full);
  EXPECT_EQ(round_trip(unflagged).tile.flags, unflagged.tile.flags);
}

// Version 6: a pixel whose count is the one before it's travels as a bit too. A point tile (one
// count) is a bit a pixel and one count; counts that change at every pixel are sent whole; every
// count comes back in its width; and a malformed mask, or counts of the wrong length for what it
// leaves, are dropped.
TEST(Protocol, RepeatedCountsTravelAsABitAPixel) {
  const TileResult m = sample_result();  // 5 x 3 pixels, counts 75 + 27 i: 2 bytes each, distinct
  const std::size_t pixels = m.tile.evals.size();
  const std::size_t whole = encode(m).size();
  // One count for every pixel: 2 bytes of bits and 1 of count instead of 2 bytes a pixel.
  TileResult flat = m;
  std::fill(flat.tile.evals.begin(), flat.tile.evals.end(), 9u);
  EXPECT_EQ(encode(flat).size(), whole - 2 * pixels + 2 + 1);
  EXPECT_EQ(round_trip(flat).tile.evals, flat.tile.evals);
  // Two runs, the second's count in 4 bytes, and one pixel between them of its own.
  TileResult runs = flat;
  for (std::size_t i = 0; i < pixels; ++i) runs.tile.evals[i] = i < 6 ? 0u : 70000u;
  runs.tile.evals[6] = 1;
  EXPECT_EQ(encode(runs).size(), whole - 2 * pixels + 2 + 4 * 3);
  EXPECT_EQ(round_trip(runs).tile.evals, runs.tile.evals);
  // One repeat saves 2 bytes and costs 2: not sent.
  TileResult one = m;
  one.tile.evals[1] = one.tile.evals[0];
  EXPECT_EQ(encode(one).size(), whole);
  EXPECT_EQ(round_trip(one).tile.evals, one.tile.evals);

  // Malformed: each with every colour sent, refused by the check it names.
  const auto with_mask = [&](const std::string& mask, const std::string& counts) {
    return result_with_fields(
        {std::string(), std::string(12 * pixels, '\0'), mask, counts, std::string()});
  };
  std::string error;
  const auto decoded = decode(with_mask(std::string("\xfe\x7f", 2), std::string("\x05", 1)), error);
  ASSERT_TRUE(decoded) << error;
  EXPECT_EQ(std::get<TileResult>(*decoded).tile.evals, std::vector<std::uint32_t>(pixels, 5u));
  struct Bad {
    std::string mask, counts, field;
  };
  const Bad bad[] = {
      {std::string("\xff\x7f", 2), std::string(1, '\5'), "'evals_repeats'"},  // the first
      {std::string("\xfe\xff", 2), std::string(1, '\5'), "'evals_repeats'"},  // bit 15
      {std::string("\xfe", 1), std::string(1, '\5'), "'evals_repeats'"},       // a byte short
      {std::string("\xfe\x7f", 2), std::string(3, '\5'), "'evals'"},  // 3 bytes for one count
      {std::string("\xfe\x7f", 2), std::string(pixels, '\5'), "'evals'"},  // every pixel's
      {std::string("\xfe\x3f", 2), std::string(1, '\5'), "'evals'"}};      // two counts left
  for (const Bad& b : bad) {
    EXPECT_FALSE(decode(with_mask(b.mask, b.counts), error).has_value())
        << b.mask.size() << " " << b.counts.size();
    EXPECT_NE(error.find("field " + b.field), std::string::npos) << error;
  }
}

TEST(Protocol, DropsOutOfRangeFields) {
  EXPECT_TRUE(rejected(encode(Ready{"w", "h", 0})));
  EXPECT_TRUE(rejected(encode(Ready{"w", "h", kMaxWorkerThreads + 1})));
  EXPECT_TRUE(rejected(encode(TileRequest{{}, Rect{4, 4, 4, 8}})));
  EXPECT_TRUE(rejected(encode(TileRequest{{}, Rect{0, 0, 2048, 2048}})));
  EXPECT_TRUE(rejected(encode(Goodbye{std::string(kMaxLabelBytes + 1, 'x')})));
  TileResult negative = sample_result();
  negative.wait_seconds = -1.0;
  EXPECT_TRUE(rejected(encode(negative)));
  TileResult nan = sample_result();
  nan.tile.seconds = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(rejected(encode(nan)));
}

TEST(Protocol, DropsNegativeCoordinates) {
  EXPECT_TRUE(rejected(packed([](auto& pk) {
    pk.pack_array(10);
    pk.pack(kProtocolVersion);
    pk.pack(std::uint8_t{3});
    for (int i = 0; i < 4; ++i) pk.pack(0);
    pk.pack(-8);
    pk.pack(0);
    pk.pack(8);
    pk.pack(8);
  })));
}

TEST(Protocol, DropsJobWhoseHashDisagrees) {
  EXPECT_TRUE(rejected(encode(JobText{job_hash("a") + 1, "a"})));
}

TEST(Protocol, DropsWrongFieldTypes) {
  EXPECT_TRUE(rejected(packed([](auto& pk) {
    pk.pack_array(5);
    pk.pack(kProtocolVersion);
    pk.pack(std::uint8_t{1});
    pk.pack(7);  // worker id as a number
    pack_str(pk, "host");
    pk.pack(1);
  })));
  EXPECT_TRUE(rejected(packed([](auto& pk) {
    pk.pack_map(1);
    pk.pack(1);
    pk.pack(2);
  })));
}

TEST(Protocol, DropsOversizedFrames) {
  EXPECT_TRUE(rejected(std::string(kMaxMessageBytes + 1, '\x90')));
  // A header that announces a string far longer than a job may be: refused before it is read.
  const std::string huge = packed([](auto& pk) {
    pk.pack_array(4);
    pk.pack(kProtocolVersion);
    pk.pack(std::uint8_t{2});
    pk.pack(std::uint64_t{0});
    pk.pack_str(static_cast<std::uint32_t>(kMaxJobSourceBytes + 1));
  });
  EXPECT_TRUE(rejected(huge));
}

TEST(Protocol, SurvivesCorruptedFrames) {
  // Flip bytes of a real frame and feed noise: every outcome is a message or an error, not a crash.
  const std::string whole = encode(sample_result());
  std::mt19937 random(7);
  int decoded = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    std::string bytes = whole;
    const int flips = 1 + trial % 4;
    for (int k = 0; k < flips; ++k)
      bytes[random() % bytes.size()] = static_cast<char>(random() & 0xff);
    std::string error;
    if (decode(bytes, error))
      ++decoded;
    else
      EXPECT_FALSE(error.empty());
  }
  for (int trial = 0; trial < 2000; ++trial) {
    std::string noise(1 + random() % 64, '\0');
    for (char& c : noise) c = static_cast<char>(random() & 0xff);
    std::string error;
    if (!decode(noise, error)) {
      EXPECT_FALSE(error.empty());
    }
  }
  // Most flips land in pixel bytes, which any value is valid for; the checks must not refuse those.
  EXPECT_GT(decoded, 0);
}

// The master's ZMQ_MAXMSGSIZE for a job is max_worker_frame_bytes(tile pixels): every frame a
// worker legitimately sends must fit it, with the largest values each field can hold.
TEST(Protocol, WorkerFramesFitTheirBound) {
  for (const Rect rect : {Rect{0, 0, 1, 1}, Rect{0, 0, 8, 8}, Rect{0, 0, 32, 32},
                          Rect{7, 3, 71, 67}, Rect{0, 0, 1024, 1024}}) {
    TileResult r;
    r.id = {UINT64_MAX, UINT32_MAX, UINT32_MAX, UINT32_MAX};
    r.tile = TileBuffer(
        Rect{rect.x0 + (1 << 19), rect.y0 + (1 << 19), rect.x1 + (1 << 19), rect.y1 + (1 << 19)});
    r.tile.seconds = 1e300;
    r.wait_seconds = 0.1;
    r.hold_seconds = std::numeric_limits<double>::max();
    EXPECT_LE(encode(r).size(), max_worker_frame_bytes(rect.area())) << rect.area();
  }
  const std::string label(kMaxLabelBytes, 'x');
  EXPECT_LE(encode(Ready{label, label, kMaxWorkerThreads}).size(), max_worker_frame_bytes(1));
  EXPECT_LE(encode(Goodbye{label, true}).size(), max_worker_frame_bytes(1));
  EXPECT_LE(encode(TileFailed{{UINT64_MAX, UINT32_MAX, UINT32_MAX, UINT32_MAX}, label}).size(),
            max_worker_frame_bytes(1));
  EXPECT_LE(encode(Heartbeat{}).size(), max_worker_frame_bytes(1));
}

// The worker's ZMQ_MAXMSGSIZE: the largest lease the master may send (the largest job with its
// header, then a frame's worth of the largest tile requests) fits.
TEST(Protocol, LargestLeaseFitsTheWorkersBound) {
  const std::string source(kMaxJobSourceBytes, '#');
  std::string frame = encode(JobText{job_hash(source), source});
  const std::string request =
      encode(TileRequest{{UINT64_MAX, UINT32_MAX, UINT32_MAX, UINT32_MAX},
                         Rect{(1 << 20) - 1, (1 << 20) - 1, 1 << 20, 1 << 20}});
  EXPECT_LE(request.size(), kMaxTileRequestBytes);
  for (std::size_t n = 1; n < kMaxMessagesPerFrame; ++n) frame += request;
  EXPECT_LE(frame.size(), kMaxMasterFrameBytes);
  std::vector<std::string_view> messages;
  std::string error;
  ASSERT_TRUE(split_frame(frame, messages, error)) << error;
  ASSERT_EQ(messages.size(), kMaxMessagesPerFrame);
  const std::optional<Message> job = decode(messages.front(), error);
  ASSERT_TRUE(job.has_value()) << error;
  EXPECT_TRUE(std::holds_alternative<JobText>(*job));
  const std::optional<Message> tile = decode(messages.back(), error);
  ASSERT_TRUE(tile.has_value()) << error;
  EXPECT_TRUE(std::holds_alternative<TileRequest>(*tile));
}

// A worker's batch goes in frames by pack_frames (worker/worker.cpp's rule): each frame of results
// for a tile fits the master's bound for it, max_batch_frame_bytes, which is never less than one
// message's and never more than kMaxBatchBytes unless one message is; every message arrives once,
// in order.
TEST(Protocol, WorkerBatchesFitTheirBound) {
  for (const int side : {1, 8, 32, 64, 128, 256, 1024}) {
    const long pixels = long{side} * side;
    const std::size_t one = max_worker_frame_bytes(pixels);
    const std::size_t bound = max_batch_frame_bytes(pixels);
    EXPECT_GE(bound, one) << side;
    EXPECT_LE(bound, std::max(one, kMaxBatchBytes)) << side;
    // Results of every pixel distinct, each at its largest (the fields' widest values).
    TileResult r;
    r.id = {UINT64_MAX, UINT32_MAX, UINT32_MAX, UINT32_MAX};
    r.tile = TileBuffer(Rect{0, 0, side, side});
    for (std::size_t i = 0; i < r.tile.rgb.size(); ++i) r.tile.rgb[i] = static_cast<float>(i);
    for (std::size_t i = 0; i < r.tile.evals.size(); ++i)
      r.tile.evals[i] = static_cast<std::uint32_t>(UINT32_MAX - i);
    for (std::size_t i = 0; i < r.tile.flags.size(); ++i) r.tile.flags[i] = 1;
    const std::string message = encode(r);
    EXPECT_LE(message.size(), one) << side;
    const std::size_t count = side <= 256 ? 3 * kMaxMessagesPerFrame + 5 : 3;
    const std::vector<std::string> frames =
        pack_frames(std::vector<std::string>(count, message));
    std::size_t seen = 0;
    for (const std::string& frame : frames) {
      EXPECT_LE(frame.size(), bound) << side;
      std::vector<std::string_view> parts;
      std::string error;
      ASSERT_TRUE(split_frame(frame, parts, error)) << side << ": " << error;
      for (const std::string_view part : parts) EXPECT_EQ(part, message);
      seen += parts.size();
    }
    EXPECT_EQ(seen, count) << side;
  }
  // Tile 32, figure 8's: a whole batch of 32 is 566 KB at most.
  EXPECT_EQ(max_batch_frame_bytes(32 * 32), kMaxMessagesPerFrame * max_worker_frame_bytes(1024));
  // Messages of several sizes keep their order, and a frame never passes kMaxBatchBytes with two.
  std::vector<std::string> mixed;
  for (int n = 0; n < 40; ++n)
    mixed.push_back(std::string(std::size_t(n % 7 + 1) << 19, static_cast<char>('a' + n % 26)));
  std::string joined, rejoined;
  for (const std::string& m : mixed) joined += m;
  for (const std::string& f : pack_frames(mixed)) {
    rejoined += f;
    EXPECT_LE(f.size(), kMaxBatchBytes);
  }
  EXPECT_EQ(rejoined, joined);
}

// A frame holds messages back to back: each comes out with its own bytes, as encode() made them.
TEST(Protocol, AFrameOfMessagesSplitsIntoThem) {
  TileResult r;
  r.id = {7, 1, 2, 0};
  r.tile = TileBuffer(Rect{0, 0, 4, 4});
  for (std::size_t i = 0; i < r.tile.rgb.size(); ++i) r.tile.rgb[i] = 0.25f * static_cast<float>(i);
  const std::vector<std::string> parts = {encode(Ready{"w", "h", 2}), encode(r), encode(Heartbeat{}),
                                          encode(TileFailed{{7, 1, 3, 0}, "it threw"})};
  std::string frame;
  for (const std::string& p : parts) frame += p;
  std::vector<std::string_view> messages;
  std::string error;
  ASSERT_TRUE(split_frame(frame, messages, error)) << error;
  ASSERT_EQ(messages.size(), parts.size());
  for (std::size_t n = 0; n < parts.size(); ++n) {
    EXPECT_EQ(messages[n], parts[n]) << n;
    const std::optional<Message> m = decode(messages[n], error);
    ASSERT_TRUE(m.has_value()) << error;
    EXPECT_EQ(encode(*m), parts[n]) << n;
  }
  // One message is a frame of one, the same bytes as before version 7.
  ASSERT_TRUE(split_frame(parts[1], messages, error)) << error;
  ASSERT_EQ(messages.size(), 1u);
  EXPECT_EQ(messages[0], parts[1]);
}

// A frame that is not whole msgpack values within the decoder's bounds, or holds too many, goes
// whole; a whole value that fails the schema is a message of its own, which decode() refuses.
TEST(Protocol, AFrameIsDroppedWholeOnlyWhereItsBoundariesAreLost) {
  const std::string beat = encode(Heartbeat{});
  const std::string ready = encode(Ready{"w", "h", 1});
  std::vector<std::string_view> messages;
  std::string error;
  std::string full;
  for (std::size_t n = 0; n < kMaxMessagesPerFrame; ++n) full += beat;
  EXPECT_TRUE(split_frame(full, messages, error)) << error;
  EXPECT_EQ(messages.size(), kMaxMessagesPerFrame);
  EXPECT_FALSE(split_frame(full + beat, messages, error));
  EXPECT_NE(error.find("more than 32 messages"), std::string::npos) << error;
  EXPECT_TRUE(messages.empty());
  // Every truncation of a frame of three: one cut short loses the frame.
  const std::string three = ready + beat + ready;
  for (std::size_t cut = 1; cut < three.size(); ++cut) {
    const bool whole = cut == ready.size() || cut == ready.size() + beat.size();
    EXPECT_EQ(split_frame(three.substr(0, cut), messages, error), whole) << cut;
  }
  EXPECT_FALSE(split_frame(beat + "\xc1", messages, error));  // 0xc1: never used by msgpack
  EXPECT_FALSE(split_frame("", messages, error));
  // Past the unpacker's bounds: a map, an array of 33, arrays nested 3 deep.
  msgpack::sbuffer map, wide, deep;
  msgpack::packer<msgpack::sbuffer>(map).pack_map(0);
  msgpack::packer<msgpack::sbuffer> w(wide);
  w.pack_array(33);
  for (int n = 0; n < 33; ++n) w.pack(n);
  msgpack::packer<msgpack::sbuffer>(deep).pack_array(1).pack_array(1).pack_array(0);
  for (const msgpack::sbuffer* b : {&map, &wide, &deep}) {
    EXPECT_FALSE(split_frame(beat + std::string(b->data(), b->size()), messages, error));
    EXPECT_TRUE(messages.empty());
  }
  // A whole value of another version, or of the wrong arity, between good ones.
  msgpack::sbuffer other;
  msgpack::packer<msgpack::sbuffer>(other).pack_array(2).pack(kProtocolVersion + 1).pack(5);
  msgpack::sbuffer arity;
  msgpack::packer<msgpack::sbuffer>(arity).pack_array(3).pack(kProtocolVersion).pack(5).pack(1);
  const std::string mixed = ready + std::string(other.data(), other.size()) + beat +
                            std::string(arity.data(), arity.size());
  ASSERT_TRUE(split_frame(mixed, messages, error)) << error;
  ASSERT_EQ(messages.size(), 4u);
  EXPECT_TRUE(decode(messages[0], error).has_value()) << error;
  EXPECT_FALSE(decode(messages[1], error).has_value());
  EXPECT_NE(error.find("protocol version"), std::string::npos) << error;
  EXPECT_EQ(message_version(messages[1]), kProtocolVersion + 1);
  EXPECT_TRUE(decode(messages[2], error).has_value()) << error;
  EXPECT_FALSE(decode(messages[3], error).has_value());
}

// A result whose pixel fields are shorter than any encoding of its rectangle is refused before its
// pixels are allocated: 40 bytes cannot claim a million pixels' worth of memory.
TEST(Protocol, AResultTooShortForItsRectangleIsRefusedBeforeItsPixels) {
  msgpack::sbuffer b;
  msgpack::packer<msgpack::sbuffer> pk(b);
  pk.pack_array(2 + 18);
  pk.pack(kProtocolVersion).pack(4);                // result
  pk.pack(1).pack(0).pack(0).pack(0);               // attempt id
  pk.pack(0).pack(0).pack(1024).pack(1024);         // rect: 2^20 pixels
  for (int field = 0; field < 5; ++field) pk.pack_bin(0);  // repeats, rgb, evals_repeats, evals, flags
  for (int field = 0; field < 5; ++field) pk.pack(0.0);    // the durations and the start
  std::string error;
  EXPECT_FALSE(decode(std::string(b.data(), b.size()), error).has_value());
  EXPECT_NE(error.find("shorter than any encoding"), std::string::npos) << error;
  // The tersest whole encoding of a tile is accepted: every pixel the first one's colour and count.
  TileResult flat;
  flat.id = {1, 0, 0, 0};
  flat.tile = TileBuffer(Rect{0, 0, 64, 64});
  const std::optional<Message> back = decode(encode(flat), error);
  ASSERT_TRUE(back.has_value()) << error;
  EXPECT_EQ(std::get<TileResult>(*back).tile.rgb, flat.tile.rgb);
}

// A duration is at most 2^32 s. The fuzzer found the reason: an integer near 2^64 read as a
// duration became 2^64, which msgpack-cxx then could not pack back.
TEST(Protocol, DropsDurationsPastTheirBound) {
  TileResult r;
  r.id = {1, 0, 0, 0};
  r.tile = TileBuffer(Rect{0, 0, 1, 1});
  r.hold_seconds = 4294967296.0;
  std::string error;
  EXPECT_TRUE(decode(encode(r), error).has_value()) << error;
  r.hold_seconds = 4294967297.0;
  EXPECT_FALSE(decode(encode(r), error).has_value());
  EXPECT_NE(error.find("hold_seconds"), std::string::npos) << error;

  std::string frame = encode(r);
  // The last field as the integer 2^64 - 242 instead: uint64 0xcf and eight bytes.
  frame.resize(frame.size() - 9);
  frame += std::string("\xcf\xff\xff\xff\xff\xff\xff\xff\x0e", 9);
  EXPECT_FALSE(decode(frame, error).has_value());
  EXPECT_NE(error.find("hold_seconds"), std::string::npos) << error;
}

// Durations travel as float64 whatever their value, so every bit survives (0.0 and 2.0 included).
TEST(Protocol, DurationsTravelAsFloat64) {
  for (const double seconds : {0.0, 2.0, 1e-300, 0.1, 4294967296.0}) {
    TileResult r;
    r.id = {1, 0, 0, 0};
    r.tile = TileBuffer(Rect{0, 0, 1, 1});
    r.tile.seconds = r.wait_seconds = r.hold_seconds = seconds;
    const std::string frame = encode(r);
    EXPECT_EQ(static_cast<unsigned char>(frame[frame.size() - 9]), 0xcbu);
    std::string error;
    const std::optional<Message> m = decode(frame, error);
    ASSERT_TRUE(m.has_value()) << error;
    EXPECT_EQ(std::bit_cast<std::uint64_t>(std::get<TileResult>(*m).hold_seconds),
              std::bit_cast<std::uint64_t>(seconds));
  }
}

}  // namespace
}  // namespace solidfarm

namespace solidfarm {
namespace {

// Issue 13: the service's control messages.
TEST(Protocol, ControlMessagesRoundTrip) {
  const Submit s = round_trip(Submit{-7, "[job]\nname = \"x\"\n", "jobs/x.toml"});
  EXPECT_EQ(s.priority, -7);
  EXPECT_EQ(s.source, "[job]\nname = \"x\"\n");
  EXPECT_EQ(s.origin, "jobs/x.toml");
  const Request r = round_trip(Request{"cancel", 42});
  EXPECT_EQ(r.verb, "cancel");
  EXPECT_EQ(r.job, 42u);
  const Reply y = round_trip(Reply{true, "{\"id\":3}"});
  EXPECT_TRUE(y.ok);
  EXPECT_EQ(y.text, "{\"id\":3}");
  std::string bytes(1000, '\0');
  for (std::size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<char>(i * 7);
  const FilePart f = round_trip(FilePart{"maps/error.png", bytes, true});
  EXPECT_EQ(f.name, "maps/error.png");
  EXPECT_EQ(f.data, bytes);
  EXPECT_TRUE(f.last);
  EXPECT_EQ(message_name(Submit{}), "submit");
  EXPECT_EQ(message_name(Request{}), "request");
  EXPECT_EQ(message_name(Reply{}), "reply");
  EXPECT_EQ(message_name(FilePart{}), "file");
}

TEST(Protocol, DropsControlMessagesOutOfBounds) {
  EXPECT_TRUE(rejected(encode(Submit{kMaxPriority + 1, "x", "o"})));
  EXPECT_TRUE(rejected(encode(Submit{-kMaxPriority - 1, "x", "o"})));
  EXPECT_TRUE(rejected(encode(Submit{0, std::string(kMaxJobSourceBytes + 1, 'a'), "o"})));
  EXPECT_TRUE(rejected(encode(Request{std::string(33, 'v'), 1})));
  EXPECT_TRUE(rejected(encode(FilePart{std::string(256, 'n'), "", true})));
  EXPECT_TRUE(rejected(encode(FilePart{"a", std::string(kMaxFilePartBytes + 1, 'd'), true})));
  EXPECT_TRUE(rejected(encode(Reply{true, "\xff"})));
  const std::string whole = encode(Submit{3, "text", "origin"});
  for (std::size_t n = 0; n < whole.size(); ++n)
    EXPECT_TRUE(rejected(std::string_view(whole).substr(0, n))) << n << " bytes";
  EXPECT_TRUE(rejected(packed([](auto& pk) {
    pk.pack_array(2);
    pk.pack(kProtocolVersion);
    pk.pack(std::uint8_t{12});  // past the last type
  })));
}

}  // namespace
}  // namespace solidfarm

namespace solidfarm {
namespace {

// The fuzzer's seeds (tests/fuzz/corpus/protocol) are messages of this version, one of each type,
// so that a version bump that leaves them behind is caught here and not by a fuzzer that starts
// from bytes the decoder drops at the header.
TEST(Protocol, TheFuzzSeedsAreMessagesOfThisVersion) {
  namespace fs = std::filesystem;
  std::size_t seeds = 0, frames = 0;
  std::set<std::string> types;
  for (const fs::directory_entry& e :
       fs::directory_iterator(fs::path(SOLIDFARM_SOURCE_DIR) / "tests/fuzz/corpus/protocol")) {
    if (e.path().filename().string().starts_with("regression")) continue;
    std::ifstream in(e.path(), std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::vector<std::string_view> messages;
    std::string error;
    ASSERT_TRUE(split_frame(bytes, messages, error)) << e.path() << ": " << error;
    for (const std::string_view part : messages) {
      const std::optional<Message> m = decode(part, error);
      ASSERT_TRUE(m.has_value()) << e.path() << ": " << error;
      types.insert(std::string(message_name(*m)));
    }
    frames += messages.size() > 1;
    ++seeds;
  }
  EXPECT_EQ(types.size(), std::variant_size_v<Message>) << seeds << " seeds";
  EXPECT_GE(frames, 2u) << "a lease and a batch of results, each one frame";
}

}  // namespace
}  // namespace solidfarm
