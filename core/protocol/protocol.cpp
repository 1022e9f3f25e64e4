#include "core/protocol/protocol.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <exception>
#include <type_traits>

#include <immintrin.h>

#include <msgpack.hpp>
#include <msgpack/null_visitor.hpp>

namespace solidfarm {
namespace {

// Pixels travel as raw little-endian bytes: bit-exact, and one memcpy each way.
static_assert(std::endian::native == std::endian::little, "the pixel encoding assumes x86 order");

// The wire codes follow the order of the Message variant: code = index + 1.
enum class Type : std::uint8_t {
  ready = 1,
  job = 2,
  tile = 3,
  result = 4,
  heartbeat = 5,
  goodbye = 6,
  failed = 7,
  submit = 8,
  request = 9,
  reply = 10,
  file = 11
};
constexpr std::string_view kTypeNames[] = {"ready",   "job",    "tile",    "result",
                                           "heartbeat", "goodbye", "failed", "submit",
                                           "request", "reply",  "file"};
constexpr std::uint8_t kLastType = 11;
// The longest verb a Request may carry, and a FilePart's name.
constexpr std::size_t kMaxVerbBytes = 32;
constexpr std::size_t kMaxFileNameBytes = 255;

constexpr std::uint32_t kRectFields = 4;
constexpr std::uint32_t kAttemptFields = 4;
// The largest coordinate of a rectangle; a frame this wide is far beyond any job.
constexpr std::int64_t kMaxCoordinate = std::int64_t{1} << 20;
// Longer than any render (136 years); bounded so that every accepted duration is a plain number.
constexpr double kMaxDurationSeconds = 4294967296.0;

// msgpack::packer wants a stream with write(); appending to the frame's string saves a copy.
struct StringStream {
  std::string* out;
  void write(const char* data, std::size_t size) { out->append(data, size); }
};
using Packer = msgpack::packer<StringStream>;

void pack_string(Packer& pk, std::string_view s) {
  pk.pack_str(static_cast<std::uint32_t>(s.size()));
  pk.pack_str_body(s.data(), static_cast<std::uint32_t>(s.size()));
}

template <class T>
void pack_bytes(Packer& pk, const std::vector<T>& v) {
  static_assert(std::is_trivially_copyable_v<T>);
  const auto size = static_cast<std::uint32_t>(v.size() * sizeof(T));
  pk.pack_bin(size);
  pk.pack_bin_body(reinterpret_cast<const char*>(v.data()), size);
}

// Pixel i's bit in a repeats mask (repeat bits below; Fields::repeat_mask reads one back).
bool repeats_bit(const std::uint8_t* bits, std::size_t i) {
  return bits[i / 8] >> (i % 8) & 1u;
}

// The repeats masks, a bit a pixel (raster order in the tile; bit i of byte i / 8) set where the
// pixel has the bits of the one before it (which then stays out of the field after the mask); each
// returns how many bits are set. Eight pixels a step, from pixel 8 on, by comparing each word with
// the one a pixel before in AVX2 lanes (the build's x86-64-v3): a byte of the mask a step, with no
// branch on the data. Pixels 1-7 and the tail past the last whole byte go one by one; the bits are
// the same either way (Protocol.RepeatMasksAreThePixelByPixelOnes).

// Counts: pixel i repeats when evals[i] == evals[i - 1].
std::size_t count_repeat_bits(const std::uint32_t* evals, std::size_t n,
                              std::vector<std::uint8_t>& bits) {
  bits.assign((n + 7) / 8, 0);
  std::size_t repeated = 0;
  const auto one = [&](std::size_t i) {
    const bool same = evals[i] == evals[i - 1];
    bits[i / 8] |= static_cast<std::uint8_t>(unsigned(same) << (i % 8));
    repeated += same;
  };
  std::size_t i = 1;
  for (; i < std::min<std::size_t>(n, 8); ++i) one(i);
  for (; i + 8 <= n; i += 8) {
    const __m256i a = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(evals + i));
    const __m256i b = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(evals + i - 1));
    const auto mask =
        static_cast<unsigned>(_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(a, b))));
    bits[i / 8] = static_cast<std::uint8_t>(mask);
    repeated += static_cast<std::size_t>(std::popcount(mask));
  }
  for (; i < n; ++i) one(i);
  return repeated;
}

// Colours: pixel i repeats when its three floats have the bits of pixel i - 1's (compared as
// integers: -0 is not +0). Eight pixels are 24 floats, three lanes' compares with the floats three
// before; a pixel repeats where its three bits of that 24-bit mask are all set.
std::size_t colour_repeat_bits(const float* rgb, std::size_t n, std::vector<std::uint8_t>& bits) {
  bits.assign((n + 7) / 8, 0);
  std::size_t repeated = 0;
  const auto one = [&](std::size_t i) {
    const bool same = std::memcmp(rgb + 3 * i, rgb + 3 * (i - 1), 3 * sizeof(float)) == 0;
    bits[i / 8] |= static_cast<std::uint8_t>(unsigned(same) << (i % 8));
    repeated += same;
  };
  const auto equal_words = [&](std::size_t at) {  // floats at..at+7 against at-3..at+4
    const __m256i a = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(rgb + at));
    const __m256i b = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(rgb + at - 3));
    return static_cast<std::uint32_t>(
        _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(a, b))));
  };
  std::size_t i = 1;
  for (; i < std::min<std::size_t>(n, 8); ++i) one(i);
  for (; i + 8 <= n; i += 8) {
    const std::uint32_t words =
        equal_words(3 * i) | equal_words(3 * i + 8) << 8 | equal_words(3 * i + 16) << 16;
    const std::uint32_t whole = words & words >> 1 & words >> 2;  // bit 3j: pixel i + j repeats
    unsigned mask = 0;
    for (unsigned j = 0; j < 8; ++j) mask |= (whole >> (3 * j) & 1u) << j;
    bits[i / 8] = static_cast<std::uint8_t>(mask);
    repeated += static_cast<std::size_t>(std::popcount(mask));
  }
  for (; i < n; ++i) one(i);
  return repeated;
}

// The end of the run of pixels from `i` whose bits are all `set` (at most n).
std::size_t run_end(const std::uint8_t* bits, std::size_t i, std::size_t n, bool set) {
  while (i < n) {
    if (i % 64 == 0 && i + 64 <= n) {
      std::uint64_t word;
      std::memcpy(&word, bits + i / 8, sizeof word);
      if (!set) word = ~word;
      if (word == ~std::uint64_t{0}) {
        i += 64;
        continue;
      }
      return i + static_cast<std::size_t>(std::countr_one(word));
    }
    if (repeats_bit(bits, i) != set) return i;
    ++i;
  }
  return n;
}

// A result's evaluation counts (version 6): `evals_repeats`, a bit a pixel set where the count is
// the pixel before it's (a point or Gauss tile is one or two counts), empty when that saves
// nothing; then the counts of the pixels whose bit is clear, in the narrowest of 1, 2 or 4 bytes
// that holds the tile's largest (little-endian, as the pixels: the build pins x86-64). The decoder
// tells the width from the length: 1, 2 or 4 bytes for each pixel the mask leaves.
void pack_counts(Packer& pk, const std::vector<std::uint32_t>& evals) {
  const std::size_t n = evals.size();
  const std::uint32_t most = evals.empty() ? 0 : *std::max_element(evals.begin(), evals.end());
  const std::size_t width = most <= UINT8_MAX ? 1 : most <= UINT16_MAX ? 2 : 4;
  std::vector<std::uint8_t> repeats;
  const std::size_t repeated = count_repeat_bits(evals.data(), n, repeats);
  const bool masked = repeated * width > repeats.size();
  if (masked)
    pack_bytes(pk, repeats);
  else
    pk.pack_bin(0);
  const std::size_t kept = masked ? n - repeated : n;
  std::string packed(kept * width, '\0');
  char* at = packed.data();
  const auto narrow = [&](std::size_t from, std::size_t to) {  // counts [from, to), none masked
    if (width == 4) {
      std::memcpy(at, evals.data() + from, 4 * (to - from));
      at += 4 * (to - from);
      return;
    }
    for (std::size_t i = from; i < to; ++i, at += width)
      std::memcpy(at, &evals[i], width);  // little-endian: the low `width` bytes are the value
  };
  if (!masked) {
    narrow(0, n);
  } else {
    for (std::size_t i = 0; i < n;) {  // the runs of pixels whose bit is clear
      i = run_end(repeats.data(), i, n, true);
      const std::size_t end = run_end(repeats.data(), i, n, false);
      narrow(i, end);
      i = end;
    }
  }
  pk.pack_bin(static_cast<std::uint32_t>(packed.size()));
  pk.pack_bin_body(packed.data(), static_cast<std::uint32_t>(packed.size()));
}

// A result's colours: `repeats`, a bit a pixel set where the pixel's three floats have the bits of
// the pixel before it (raster order in the tile; bit i of byte i / 8), then the colours of the
// pixels whose bit is clear. When the bits would save nothing, `repeats` is empty and every
// colour goes. Exact: a repeated pixel is a copy of the bits.
void pack_colours(Packer& pk, const std::vector<float>& rgb) {
  const std::size_t n = rgb.size() / 3;
  std::vector<std::uint8_t> repeats;
  const std::size_t repeated = colour_repeat_bits(rgb.data(), n, repeats);
  if (repeated * 3 * sizeof(float) <= repeats.size()) {
    pk.pack_bin(0);
    pack_bytes(pk, rgb);
    return;
  }
  pack_bytes(pk, repeats);
  const auto size = static_cast<std::uint32_t>((n - repeated) * 3 * sizeof(float));
  pk.pack_bin(size);
  for (std::size_t i = 0; i < n;) {  // runs of pixels that are not repeats, one write each
    i = run_end(repeats.data(), i, n, true);
    if (i == n) break;
    const std::size_t end = run_end(repeats.data(), i, n, false);
    pk.pack_bin_body(reinterpret_cast<const char*>(&rgb[3 * i]),
                     static_cast<std::uint32_t>((end - i) * 3 * sizeof(float)));
    i = end;
  }
}

// A result's flags, or an empty field when every pixel's are 0 (most tiles).
void pack_flags(Packer& pk, const std::vector<std::uint8_t>& flags) {
  if (std::all_of(flags.begin(), flags.end(), [](std::uint8_t f) { return f == 0; }))
    pk.pack_bin(0);
  else
    pack_bytes(pk, flags);
}

// Always as float64, appended to the frame past the packer (which writes through at once):
// msgpack-cxx's pack(double) writes an integral value as an integer, and for 2^64 (what a uint64
// near its top becomes as a double) it converts out of range, undefined behaviour that
// tests/fuzz/protocol_fuzz found.
void pack_seconds(std::string& out, double seconds) {
  const auto bits = std::bit_cast<std::uint64_t>(seconds);
  out.push_back(static_cast<char>(0xcb));
  for (int shift = 56; shift >= 0; shift -= 8)
    out.push_back(static_cast<char>((bits >> shift) & 0xff));
}

void pack_header(Packer& pk, Type type, std::uint32_t fields) {
  pk.pack_array(2 + fields);
  pk.pack(kProtocolVersion);
  pk.pack(static_cast<std::uint8_t>(type));
}

void pack_attempt(Packer& pk, const AttemptId& id) {
  pk.pack(id.job);
  pk.pack(id.variant);
  pk.pack(id.tile);
  pk.pack(id.attempt);
}

void pack_rect(Packer& pk, const Rect& r) {
  pk.pack(r.x0);
  pk.pack(r.y0);
  pk.pack(r.x1);
  pk.pack(r.y1);
}

struct Encoder {
  Packer& pk;
  std::string& out;  ///< the packer's stream's string

  void operator()(const Ready& m) const {
    pack_header(pk, Type::ready, 3);
    pack_string(pk, m.worker);
    pack_string(pk, m.host);
    pk.pack(m.threads);
  }
  void operator()(const JobText& m) const {
    pack_header(pk, Type::job, 2);
    pk.pack(m.hash);
    pack_string(pk, m.source);
  }
  void operator()(const TileRequest& m) const {
    pack_header(pk, Type::tile, kAttemptFields + kRectFields);
    pack_attempt(pk, m.id);
    pack_rect(pk, m.rect);
  }
  void operator()(const TileResult& m) const {
    pack_header(pk, Type::result, kAttemptFields + kRectFields + 10);
    pack_attempt(pk, m.id);
    pack_rect(pk, m.tile.rect);
    pack_colours(pk, m.tile.rgb);
    pack_counts(pk, m.tile.evals);
    pack_flags(pk, m.tile.flags);
    pack_seconds(out, m.tile.seconds);
    pack_seconds(out, m.wait_seconds);
    pack_seconds(out, m.hold_seconds);
    pack_seconds(out, m.tile.cpu_seconds);
    pack_seconds(out, m.started);
  }
  void operator()(const Heartbeat&) const { pack_header(pk, Type::heartbeat, 0); }
  void operator()(const Goodbye& m) const {
    pack_header(pk, Type::goodbye, 2);
    pack_string(pk, m.reason);
    pk.pack(m.refused);
  }
  void operator()(const TileFailed& m) const {
    pack_header(pk, Type::failed, kAttemptFields + 1);
    pack_attempt(pk, m.id);
    pack_string(pk, m.reason);
  }
  void operator()(const Submit& m) const {
    pack_header(pk, Type::submit, 3);
    pk.pack(m.priority);
    pack_string(pk, m.source);
    pack_string(pk, m.origin);
  }
  void operator()(const Request& m) const {
    pack_header(pk, Type::request, 2);
    pack_string(pk, m.verb);
    pk.pack(m.job);
  }
  void operator()(const Reply& m) const {
    pack_header(pk, Type::reply, 2);
    pk.pack(m.ok);
    pack_string(pk, m.text);
  }
  void operator()(const FilePart& m) const {
    pack_header(pk, Type::file, 3);
    pack_string(pk, m.name);
    pk.pack_bin(static_cast<std::uint32_t>(m.data.size()));
    pk.pack_bin_body(m.data.data(), static_cast<std::uint32_t>(m.data.size()));
    pk.pack(m.last);
  }
};

// Thrown inside the decoder only; decode() turns it into its error string.
struct Malformed {
  std::string what;
};

// Reads the fields of the message's array in order, checking each one's type and range.
class Fields {
 public:
  explicit Fields(const msgpack::object_array& array) : array_(array) {}

  std::uint32_t size() const { return array_.size; }

  template <class T>
  T integer(std::string_view name, T low, T high) {
    const msgpack::object& o = next(name);
    if (o.type != msgpack::type::POSITIVE_INTEGER && o.type != msgpack::type::NEGATIVE_INTEGER)
      throw Malformed{fmt_field(name, "is not an integer")};
    const bool negative = o.type == msgpack::type::NEGATIVE_INTEGER;
    if (negative ? (std::is_unsigned_v<T> || o.via.i64 < static_cast<std::int64_t>(low))
                 : o.via.u64 > static_cast<std::uint64_t>(high))
      throw Malformed{fmt_field(name, "is out of range")};
    const T value = negative ? static_cast<T>(o.via.i64) : static_cast<T>(o.via.u64);
    if (value < low) throw Malformed{fmt_field(name, "is out of range")};
    return value;
  }

  double seconds(std::string_view name) {
    const msgpack::object& o = next(name);
    double value = 0.0;
    // Other encoders (and solidfarm's before it packed float64 always) write an integral double
    // (0.0, 2.0) as an integer.
    if (o.type == msgpack::type::POSITIVE_INTEGER)
      value = static_cast<double>(o.via.u64);
    else if (o.type == msgpack::type::FLOAT64 || o.type == msgpack::type::FLOAT32)
      value = o.via.f64;
    else if (o.type != msgpack::type::NEGATIVE_INTEGER)
      throw Malformed{fmt_field(name, "is not a number")};
    if (o.type == msgpack::type::NEGATIVE_INTEGER || !std::isfinite(value) || value < 0.0 ||
        value > kMaxDurationSeconds)
      throw Malformed{fmt_field(name, "is not a duration (0 to 2^32 s)")};
    return value;
  }

  // Every string: a label that is not UTF-8 would reach the logs and report.json (whose JSON
  // writer throws on it after the whole job was rendered).
  std::string string(std::string_view name, std::size_t max_bytes) {
    const msgpack::object& o = next(name);
    if (o.type != msgpack::type::STR) throw Malformed{fmt_field(name, "is not a string")};
    if (o.via.str.size > max_bytes) throw Malformed{fmt_field(name, "is too long")};
    const std::string_view text(o.via.str.ptr, o.via.str.size);
    if (!is_utf8(text)) throw Malformed{fmt_field(name, "is not UTF-8")};
    return std::string(text);
  }

  bool boolean(std::string_view name) {
    const msgpack::object& o = next(name);
    if (o.type != msgpack::type::BOOLEAN) throw Malformed{fmt_field(name, "is not a boolean")};
    return o.via.boolean;
  }

  /// Fills `out` (already sized from the rectangle) from a binary field of exactly its length.
  template <class T>
  void bytes(std::string_view name, std::vector<T>& out) {
    const msgpack::object& o = next(name);
    if (o.type != msgpack::type::BIN) throw Malformed{fmt_field(name, "is not binary")};
    if (o.via.bin.size != out.size() * sizeof(T))
      throw Malformed{fmt_field(name, "has the wrong length for the rectangle")};
    if (!out.empty()) std::memcpy(out.data(), o.via.bin.ptr, o.via.bin.size);
  }

  /// A repeats mask (pack_counts, pack_colours) for `n` pixels: null when the field is empty, else
  /// its bits, checked: a bit a pixel, the first pixel's clear and no bit past the last set.
  /// `repeated` is how many are set.
  const std::uint8_t* repeat_mask(std::string_view name, std::size_t n, std::size_t& repeated) {
    const msgpack::object& r = next(name);
    if (r.type != msgpack::type::BIN) throw Malformed{fmt_field(name, "is not binary")};
    repeated = 0;
    if (r.via.bin.size == 0) return nullptr;
    const auto* bits = reinterpret_cast<const std::uint8_t*>(r.via.bin.ptr);
    if (r.via.bin.size != (n + 7) / 8)
      throw Malformed{
          fmt_field(name, "has the wrong length for the rectangle (0 or a bit a pixel)")};
    if ((bits[0] & 1u) || (n % 8 && bits[n / 8] >> (n % 8)))
      throw Malformed{fmt_field(name, "marks a pixel that has none before it, or none at all")};
    for (std::size_t b = 0; b < r.via.bin.size; ++b) repeated += std::popcount(bits[b]);
    return bits;
  }

  /// Evaluation counts (`out` already sized from the rectangle) from `evals_repeats` and `evals`
  /// (pack_counts): 1, 2 or 4 bytes for each pixel the mask leaves (every pixel with no mask), the
  /// width told by the field's length.
  void counts(std::vector<std::uint32_t>& out) {
    const std::size_t n = out.size();
    std::size_t repeated = 0;
    const std::uint8_t* bits = repeat_mask("evals_repeats", n, repeated);
    const msgpack::object& o = next("evals");
    if (o.type != msgpack::type::BIN) throw Malformed{fmt_field("evals", "is not binary")};
    const std::size_t kept = n - repeated, size = o.via.bin.size;
    const auto widen = [&](auto type) {
      using T = decltype(type);
      const char* at = o.via.bin.ptr;
      // Run by run of the mask (run_end): the counts sent, widened without a branch a pixel,
      // then the repeats, each the count before it.
      for (std::size_t i = 0; i < n;) {
        const std::size_t sent = bits ? run_end(bits, i, n, false) : n;
        for (; i < sent; ++i, at += sizeof(T)) {
          T value;
          std::memcpy(&value, at, sizeof(T));
          out[i] = value;
        }
        const std::size_t repeats = bits ? run_end(bits, i, n, true) : n;
        for (; i < repeats; ++i) out[i] = out[i - 1];
      }
    };
    if (size == kept)
      widen(std::uint8_t{});
    else if (size == 2 * kept)
      widen(std::uint16_t{});
    else if (size == 4 * kept)
      widen(std::uint32_t{});
    else
      throw Malformed{fmt_field("evals", "has the wrong length for the rectangle (1, 2 or 4 "
                                         "bytes a pixel its repeats leave)")};
  }

  /// Colours (`out` already sized from the rectangle) from `repeats` and `rgb` (pack_colours):
  /// with no repeats, every pixel's; else the colours of the pixels whose bit is clear.
  void colours(std::vector<float>& out) {
    const std::size_t n = out.size() / 3;
    std::size_t repeated = 0;
    const std::uint8_t* bits = repeat_mask("repeats", n, repeated);
    if (!bits) {
      bytes("rgb", out);
      return;
    }
    const msgpack::object& o = next("rgb");
    if (o.type != msgpack::type::BIN) throw Malformed{fmt_field("rgb", "is not binary")};
    if (o.via.bin.size != (n - repeated) * 3 * sizeof(float))
      throw Malformed{fmt_field("rgb", "has the wrong length for the pixels its repeats leave")};
    const char* next_colour = o.via.bin.ptr;
    // Run by run of the mask (run_end): a run of sent colours in one copy, then each repeat a
    // copy of the pixel before it.
    for (std::size_t i = 0; i < n;) {
      const std::size_t sent = run_end(bits, i, n, false);
      std::memcpy(&out[3 * i], next_colour, (sent - i) * 3 * sizeof(float));
      next_colour += (sent - i) * 3 * sizeof(float);
      i = sent;
      for (const std::size_t repeats = run_end(bits, i, n, true); i < repeats; ++i)
        std::memcpy(&out[3 * i], &out[3 * (i - 1)], 3 * sizeof(float));
    }
  }

  /// Flags (`out` already sized and zero): empty when every pixel's are 0, else a byte a pixel.
  void flags(std::string_view name, std::vector<std::uint8_t>& out) {
    const msgpack::object& o = next(name);
    if (o.type != msgpack::type::BIN) throw Malformed{fmt_field(name, "is not binary")};
    if (o.via.bin.size == 0) return;
    if (o.via.bin.size != out.size())
      throw Malformed{
          fmt_field(name, "has the wrong length for the rectangle (0 or 1 byte a pixel)")};
    std::memcpy(out.data(), o.via.bin.ptr, o.via.bin.size);
  }

  /// A binary field of at most `max_bytes`, as it is.
  std::string blob(std::string_view name, std::size_t max_bytes) {
    const msgpack::object& o = next(name);
    if (o.type != msgpack::type::BIN) throw Malformed{fmt_field(name, "is not binary")};
    if (o.via.bin.size > max_bytes) throw Malformed{fmt_field(name, "is too long")};
    return std::string(o.via.bin.ptr, o.via.bin.size);
  }

  /// Before a result's `n` pixels are allocated: the bytes of its next four fields (repeats, rgb,
  /// evals_repeats, evals) are at least what the tersest encoding of n pixels takes, a repeats
  /// mask and one colour, a mask and one count. A result that is shorter cannot be whole, and is
  /// refused before it costs 17 bytes a pixel of memory; one that passes has at most about 70
  /// decoded bytes for each byte on the wire.
  void check_pixel_bytes(std::size_t n) {
    if (index_ + 4 > array_.size) return;  // next() says which field is missing
    std::size_t bytes = 0;
    for (std::size_t k = 0; k < 4; ++k) {
      const msgpack::object& o = array_.ptr[index_ + k];
      if (o.type == msgpack::type::BIN) bytes += o.via.bin.size;
    }
    const std::size_t mask = (n + 7) / 8;
    if (bytes < std::min(12 * n, mask + 12) + std::min(n, mask + 1))
      throw Malformed{"the result's pixel fields are shorter than any encoding of its rectangle's " +
                      std::to_string(n) + " pixels"};
  }

  AttemptId attempt() {
    AttemptId id;
    id.job = integer<std::uint64_t>("job", 0, UINT64_MAX);
    id.variant = integer<std::uint32_t>("variant", 0, UINT32_MAX);
    id.tile = integer<std::uint32_t>("tile", 0, UINT32_MAX);
    id.attempt = integer<std::uint32_t>("attempt", 0, UINT32_MAX);
    return id;
  }

  Rect rect() {
    Rect r;
    r.x0 = integer<int>("x0", 0, kMaxCoordinate);
    r.y0 = integer<int>("y0", 0, kMaxCoordinate);
    r.x1 = integer<int>("x1", 0, kMaxCoordinate);
    r.y1 = integer<int>("y1", 0, kMaxCoordinate);
    if (r.x1 <= r.x0 || r.y1 <= r.y0) throw Malformed{"the rectangle is empty"};
    if (r.area() > kMaxTilePixels) throw Malformed{"the rectangle is larger than a tile may be"};
    return r;
  }

 private:
  const msgpack::object& next(std::string_view name) {
    if (index_ >= array_.size) throw Malformed{fmt_field(name, "is missing")};
    return array_.ptr[index_++];
  }
  static std::string fmt_field(std::string_view name, std::string_view problem) {
    std::string s = "field '";
    s += name;
    s += "' ";
    s += problem;
    return s;
  }

  const msgpack::object_array& array_;
  std::uint32_t index_ = 0;
};

constexpr std::uint32_t arity(Type type) {
  switch (type) {
    case Type::ready:
      return 3;
    case Type::job:
      return 2;
    case Type::tile:
      return kAttemptFields + kRectFields;
    case Type::result:
      return kAttemptFields + kRectFields + 10;
    case Type::heartbeat:
      return 0;
    case Type::goodbye:
      return 2;
    case Type::failed:
      return kAttemptFields + 1;
    case Type::submit:
      return 3;
    case Type::request:
      return 2;
    case Type::reply:
      return 2;
    case Type::file:
      return 3;
  }
  return 0;
}

Message decode_body(Type type, Fields& f) {
  switch (type) {
    case Type::ready: {
      Ready m;
      m.worker = f.string("worker", kMaxLabelBytes);
      m.host = f.string("host", kMaxLabelBytes);
      m.threads = f.integer<std::uint32_t>("threads", 1, kMaxWorkerThreads);
      return m;
    }
    case Type::job: {
      JobText m;
      m.hash = f.integer<std::uint64_t>("hash", 0, UINT64_MAX);
      m.source = f.string("source", kMaxJobSourceBytes);
      if (job_hash(m.source) != m.hash) throw Malformed{"the job's hash does not match its text"};
      return m;
    }
    case Type::tile: {
      TileRequest m;
      m.id = f.attempt();
      m.rect = f.rect();
      return m;
    }
    case Type::result: {
      TileResult m;
      m.id = f.attempt();
      const Rect rect = f.rect();
      f.check_pixel_bytes(static_cast<std::size_t>(rect.area()));
      m.tile = TileBuffer(rect);
      const auto pixels = static_cast<std::size_t>(m.tile.rect.area());
      m.tile.rgb.resize(3 * pixels);
      m.tile.evals.resize(pixels);
      m.tile.flags.assign(pixels, 0);
      f.colours(m.tile.rgb);
      f.counts(m.tile.evals);
      f.flags("flags", m.tile.flags);
      m.tile.seconds = f.seconds("render_seconds");
      m.wait_seconds = f.seconds("wait_seconds");
      m.hold_seconds = f.seconds("hold_seconds");
      m.tile.cpu_seconds = f.seconds("cpu_seconds");
      m.started = f.seconds("started");
      return m;
    }
    case Type::heartbeat:
      return Heartbeat{};
    case Type::goodbye: {
      Goodbye m;
      m.reason = f.string("reason", kMaxLabelBytes);
      m.refused = f.boolean("refused");
      return m;
    }
    case Type::failed: {
      TileFailed m;
      m.id = f.attempt();
      m.reason = f.string("reason", kMaxLabelBytes);
      return m;
    }
    case Type::submit: {
      Submit m;
      m.priority = f.integer<std::int32_t>("priority", -kMaxPriority, kMaxPriority);
      m.source = f.string("source", kMaxJobSourceBytes);
      m.origin = f.string("origin", kMaxLabelBytes);
      return m;
    }
    case Type::request: {
      Request m;
      m.verb = f.string("verb", kMaxVerbBytes);
      m.job = f.integer<std::uint64_t>("job", 0, UINT64_MAX);
      return m;
    }
    case Type::reply: {
      Reply m;
      m.ok = f.boolean("ok");
      m.text = f.string("text", kMaxReplyBytes);
      return m;
    }
    case Type::file: {
      FilePart m;
      m.name = f.string("name", kMaxFileNameBytes);
      m.data = f.blob("data", kMaxFilePartBytes);
      m.last = f.boolean("last");
      return m;
    }
  }
  throw Malformed{"unknown message type"};
}

}  // namespace

std::string_view message_name(const Message& message) {
  return kTypeNames[message.index()];
}

std::optional<std::uint32_t> message_version(std::string_view bytes) {
  if (bytes.size() < 2) return std::nullopt;
  const auto b = [&](std::size_t i) { return static_cast<unsigned char>(bytes[i]); };
  // fixarray (0x90-0x9f), array 16 (0xdc) or array 32 (0xdd), then a positive integer.
  std::size_t at = 0;
  if (b(0) >= 0x90 && b(0) <= 0x9f)
    at = 1;
  else if (b(0) == 0xdc)
    at = 3;
  else if (b(0) == 0xdd)
    at = 5;
  else
    return std::nullopt;
  if (at >= bytes.size()) return std::nullopt;
  if (b(at) <= 0x7f) return b(at);  // positive fixint
  if (b(at) == 0xcc && at + 1 < bytes.size()) return b(at + 1);
  return std::nullopt;
}

std::string encode_version1_goodbye(std::string_view reason) {
  std::string out;
  StringStream stream{&out};
  Packer pk(stream);
  pk.pack_array(3);
  pk.pack(std::uint32_t{1});
  pk.pack(static_cast<std::uint8_t>(Type::goodbye));
  pack_string(pk, reason);
  return out;
}

std::uint64_t job_hash(std::string_view source) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : source) {
    h ^= c;
    h *= 0x100000001b3ull;
  }
  return h;
}

std::string encode(const Message& message) {
  std::string out;
  StringStream stream{&out};
  Packer pk(stream);
  std::visit(Encoder{pk, out}, message);
  return out;
}

namespace {

// The limits bound what a hostile frame can make the unpacker allocate.
const msgpack::unpack_limit kUnpackLimit(/*array=*/32, /*map=*/0, /*str=*/kMaxReplyBytes,
                                         /*bin=*/static_cast<std::size_t>(kMaxTilePixels) * 12,
                                         /*ext=*/0, /*depth=*/2);

// One unpacked msgpack value against the schema; throws Malformed.
Message decode_value(const msgpack::object& root) {
  if (root.type != msgpack::type::ARRAY) throw Malformed{"the message is not an array"};
  Fields f(root.via.array);
  if (f.size() < 2) throw Malformed{"the message has no header"};
  const auto version = f.integer<std::uint32_t>("version", 0, UINT32_MAX);
  if (version != kProtocolVersion)
    throw Malformed{"protocol version " + std::to_string(version) + ", expected " +
                    std::to_string(kProtocolVersion)};
  const auto code = f.integer<std::uint8_t>("type", 1, kLastType);
  const auto type = static_cast<Type>(code);
  if (f.size() != 2 + arity(type))
    throw Malformed{"a '" + std::string(kTypeNames[code - 1]) + "' message with " +
                    std::to_string(f.size() - 2) + " fields, expected " +
                    std::to_string(arity(type))};
  return decode_body(type, f);
}

}  // namespace

std::optional<Message> decode(std::string_view bytes, std::string& error) {
  if (bytes.size() > kMaxMessageBytes) {
    error = "the message is larger than the protocol allows";
    return std::nullopt;
  }
  try {
    std::size_t offset = 0;
    // The strings and binaries are referenced where they lie in `bytes`, not copied into the
    // unpacker's zone: decode_value copies each into the message it builds, and `bytes` outlives
    // the handle. (msgpack-cxx copies them when given no reference function: for a result, its
    // pixels once more, in a zone chunk allocated for them.)
    const auto in_place = [](msgpack::type::object_type type, std::size_t, void*) {
      return type == msgpack::type::BIN || type == msgpack::type::STR;
    };
    const msgpack::object_handle handle =
        msgpack::unpack(bytes.data(), bytes.size(), offset, in_place, nullptr, kUnpackLimit);
    if (offset != bytes.size()) throw Malformed{"trailing bytes after the message"};
    return decode_value(handle.get());
  } catch (const Malformed& m) {
    error = m.what;
  } catch (const std::exception& e) {
    error = std::string("undecodable: ") + e.what();
  } catch (...) {
    error = "undecodable";
  }
  return std::nullopt;
}

namespace {

// Finds where each value of a frame ends, within the unpacker's own bounds (kUnpackLimit), and
// builds nothing: a value the decoder would refuse to unpack stops the split.
struct Boundaries : msgpack::null_visitor {
  std::size_t depth = 0;
  std::string problem;
  bool refuse(std::string why) {
    problem = std::move(why);
    return false;
  }
  bool visit_str(const char*, std::uint32_t size) {
    return size <= kUnpackLimit.str() || refuse("a string longer than the protocol allows");
  }
  bool visit_bin(const char*, std::uint32_t size) {
    return size <= kUnpackLimit.bin() || refuse("a binary field longer than the protocol allows");
  }
  bool visit_ext(const char*, std::uint32_t) { return refuse("an ext value"); }
  bool start_array(std::uint32_t elements) {
    if (elements > kUnpackLimit.array()) return refuse("an array of more elements than any message");
    return ++depth <= kUnpackLimit.depth() || refuse("arrays nested deeper than any message");
  }
  bool end_array() {
    --depth;
    return true;
  }
  bool start_map(std::uint32_t) { return refuse("a map"); }
  void parse_error(std::size_t, std::size_t) { problem = "bytes that are not msgpack"; }
  void insufficient_bytes(std::size_t, std::size_t) { problem = "a message cut short"; }
};

}  // namespace

bool split_frame(std::string_view frame, std::vector<std::string_view>& messages,
                 std::string& error) {
  messages.clear();
  if (frame.size() > kMaxMessageBytes) {
    error = "the frame is larger than the protocol allows";
    return false;
  }
  if (frame.empty()) {
    error = "the frame is empty";
    return false;
  }
  std::size_t offset = 0;
  while (offset < frame.size()) {
    if (messages.size() == kMaxMessagesPerFrame) {
      error = "the frame holds more than " + std::to_string(kMaxMessagesPerFrame) + " messages";
      messages.clear();
      return false;
    }
    const std::size_t start = offset;
    Boundaries boundaries;
    bool parsed = false;
    try {
      parsed = msgpack::parse(frame.data(), frame.size(), offset, boundaries);
    } catch (...) {
      parsed = false;  // msgpack-cxx throws for some malformed input; it is refused all the same
    }
    if (!parsed || offset <= start) {
      error = "message " + std::to_string(messages.size() + 1) + " of the frame, at byte " +
              std::to_string(start) + ": " +
              (boundaries.problem.empty() ? "not a whole msgpack value" : boundaries.problem);
      messages.clear();
      return false;
    }
    messages.push_back(frame.substr(start, offset - start));
  }
  return true;
}

std::vector<std::string> pack_frames(std::vector<std::string> messages) {
  std::vector<std::string> frames;
  std::size_t in_frame = 0;
  for (std::string& m : messages) {
    if (frames.empty() || in_frame == kMaxMessagesPerFrame ||
        frames.back().size() + m.size() > kMaxBatchBytes) {
      frames.push_back(std::move(m));
      in_frame = 1;
      continue;
    }
    frames.back() += m;
    ++in_frame;
  }
  return frames;
}

}  // namespace solidfarm
