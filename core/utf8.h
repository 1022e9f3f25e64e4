// UTF-8, read once for the whole project: the protocol's check of every string a peer sends
// (is_utf8) and the contact sheet's decoding of the names it draws (utf8_code_points).
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace solidfarm {

/// The UTF-8 sequence at text[i] (i < text.size()). Well formed (Unicode 15, table 3-7: a lead
/// byte, then continuation bytes 80..BF, the second narrowed after E0, ED, F0 and F4, so no
/// overlong form, no surrogate, nothing past U+10FFFF): `ok`, its code point and its length.
/// Otherwise not `ok`, and `length` is its longest valid start, at least 1 byte (its "maximal
/// subpart"): the byte that broke it begins the next sequence.
struct Utf8Sequence {
  char32_t code = 0;
  std::size_t length = 1;
  bool ok = false;
};

inline Utf8Sequence utf8_sequence(std::string_view text, std::size_t i) {
  const unsigned b = static_cast<unsigned char>(text[i]);
  if (b < 0x80) return {b, 1, true};
  int need = 0;
  char32_t c = 0;
  unsigned lo = 0x80, hi = 0xbf;
  if (b >= 0xc2 && b <= 0xdf) {  // 0xc0, 0xc1: overlong
    need = 1;
    c = b & 0x1f;
  } else if (b >= 0xe0 && b <= 0xef) {
    need = 2;
    c = b & 0x0f;
    if (b == 0xe0) lo = 0xa0;  // overlong
    if (b == 0xed) hi = 0x9f;  // U+D800..U+DFFF, surrogates
  } else if (b >= 0xf0 && b <= 0xf4) {
    need = 3;
    c = b & 0x07;
    if (b == 0xf0) lo = 0x90;  // overlong
    if (b == 0xf4) hi = 0x8f;  // past U+10FFFF
  } else {
    return {};
  }
  std::size_t j = i + 1;
  for (int k = 0; k < need; ++k, ++j) {
    const unsigned x = j < text.size() ? static_cast<unsigned char>(text[j]) : 0u;
    if (j >= text.size() || x < lo || x > hi) return {0, j - i, false};
    c = (c << 6) | (x & 0x3f);
    lo = 0x80;
    hi = 0xbf;
  }
  return {c, j - i, true};
}

/// Whether `text` is well-formed UTF-8.
inline bool is_utf8(std::string_view text) {
  for (std::size_t i = 0; i < text.size();) {
    const Utf8Sequence s = utf8_sequence(text, i);
    if (!s.ok) return false;
    i += s.length;
  }
  return true;
}

/// UTF-8 to code points, each ill-formed sequence one U+FFFD for its maximal subpart, as Unicode
/// recommends.
inline std::u32string utf8_code_points(std::string_view text) {
  std::u32string out;
  for (std::size_t i = 0; i < text.size();) {
    const Utf8Sequence s = utf8_sequence(text, i);
    out.push_back(s.ok ? s.code : U'\uFFFD');
    i += s.length;
  }
  return out;
}

}  // namespace solidfarm
