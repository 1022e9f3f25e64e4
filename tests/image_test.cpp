// Images: EXR round trips every bit and carries the parameters; PNGs have the frame's size.
#include <gtest/gtest.h>
#include <png.h>

#include <ImfHeader.h>
#include <ImfInputFile.h>
#include <ImfStringAttribute.h>

#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <xmmintrin.h>

#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>

#include "core/render/image.h"
#include "core/utf8.h"

namespace solidfarm {
namespace {

std::filesystem::path temp_dir() {
  auto dir = std::filesystem::temp_directory_path() /
             ("solidfarm_image_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir;
}

TileBuffer pattern(int w, int h) {
  TileBuffer f(Rect{0, 0, w, h});
  for (std::size_t i = 0; i < f.evals.size(); ++i) {
    f.rgb[3 * i] = float(i) * 0.001f;
    f.rgb[3 * i + 1] = std::nextafter(1.0f / float(i + 3), 2.0f);
    f.rgb[3 * i + 2] = -float(i % 7);  // any float survives, negatives included
    f.evals[i] = std::uint32_t(i * 977u);
    f.flags[i] = std::uint8_t(i % 4);
  }
  return f;
}

// Width and height from a PNG's IHDR chunk.
std::pair<int, int> png_size(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  unsigned char b[24];
  in.read(reinterpret_cast<char*>(b), 24);
  EXPECT_EQ(b[1], 'P');
  EXPECT_EQ(b[12], 'I');
  auto be = [&](int o) { return (b[o] << 24) | (b[o + 1] << 16) | (b[o + 2] << 8) | b[o + 3]; };
  return {be(16), be(20)};
}

TEST(Image, ExrRoundTripsEveryBit) {
  const auto dir = temp_dir();
  const TileBuffer f = pattern(37, 23);
  const std::string path = (dir / "round.exr").string();
  write_exr(path, f, {{"variant", "gauss-box"}, {"mode", "gauss"}});
  const TileBuffer g = read_exr(path);
  ASSERT_EQ(g.rect, f.rect);
  EXPECT_EQ(0, std::memcmp(g.rgb.data(), f.rgb.data(), f.rgb.size() * sizeof(float)));
  EXPECT_EQ(g.evals, f.evals);
  EXPECT_EQ(g.flags, f.flags);

  Imf::InputFile file(path.c_str());
  const auto* mode = file.header().findTypedAttribute<Imf::StringAttribute>("mode");
  ASSERT_NE(mode, nullptr);
  EXPECT_EQ(mode->value(), "gauss");
  std::filesystem::remove_all(dir);
}

TEST(Image, UnwritablePathIsAClearError) {
  const TileBuffer f = pattern(4, 4);
  try {
    write_exr("/nonexistent/dir/x.exr", f, {});
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/dir/x.exr"), std::string::npos);
  }
  EXPECT_THROW(write_png("/nonexistent/dir/x.png", f), std::runtime_error);
}

// A full disk, as write() meets it: in a child process whose files may grow to `limit` bytes
// (RLIMIT_FSIZE; write fails with EFBIG, and SIGXFSZ is ignored). The child exits 0 when `write`
// threw, left no file at `path` but its earlier contents, and no temporary file. /dev/full cannot
// stand in: the writers put a temporary file beside the path and rename it.
void expect_full_disk_leaves_no_file(const std::string& path, rlim_t limit,
                                     const std::function<void()>& write) {
  std::filesystem::remove(path);
  { std::ofstream(path) << "old"; }
  const pid_t pid = fork();
  if (pid == 0) {
    ::signal(SIGXFSZ, SIG_IGN);
    const rlimit small{limit, limit};
    ::setrlimit(RLIMIT_FSIZE, &small);
    bool threw = false;
    try {
      write();
    } catch (const std::runtime_error&) {
      threw = true;
    }
    std::ifstream in(path);
    std::string contents((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const bool clean = contents == "old" && !std::filesystem::exists(path + ".partial");
    ::_exit(threw ? (clean ? 0 : 2) : 1);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_NE(WEXITSTATUS(status), 1) << path << ": the write on a full disk did not fail";
  EXPECT_NE(WEXITSTATUS(status), 2) << path << ": a failed write left a file behind";
  EXPECT_EQ(WEXITSTATUS(status), 0);
}

// Before (measured with 1b11672's image.cpp): write_png left the FILE's buffer to fclose, whose
// failure it ignored, and write_exr let OpenEXR write the path itself; both returned normally on a
// full disk and left a truncated 64-byte file in place of the old one (the child exits 1).
TEST(Image, AFullDiskIsAnErrorAndLeavesNoFile) {
  const auto dir = temp_dir();
  const TileBuffer f = pattern(16, 16);
  expect_full_disk_leaves_no_file((dir / "full.png").string(), 64,
                                  [&] { write_png((dir / "full.png").string(), f); });
  expect_full_disk_leaves_no_file((dir / "full.exr").string(), 64,
                                  [&] { write_exr((dir / "full.exr").string(), f, {}); });
  expect_full_disk_leaves_no_file((dir / "sheet.png").string(), 64, [&] {
    write_contact_sheet((dir / "sheet.png").string(), {&f, &f}, {"f", "f"}, 2);
  });
  expect_full_disk_leaves_no_file((dir / "report.md").string(), 64, [&] {
    write_file_atomically((dir / "report.md").string(), std::string(1000, 'x'));
  });
  std::filesystem::remove_all(dir);
}

TEST(Image, WritesAreWholeAndReplaceTheOldFile) {
  const auto dir = temp_dir();
  const std::string path = (dir / "a.txt").string();
  std::ofstream(path) << "old";
  write_file_atomically(path, "new contents");
  std::ifstream in(path);
  std::string contents((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(contents, "new contents");
  EXPECT_FALSE(std::filesystem::exists(path + ".partial"));
  std::filesystem::remove_all(dir);
}

TEST(Image, PngAndContactSheetSizes) {
  const auto dir = temp_dir();
  const TileBuffer a = pattern(30, 20), b = pattern(30, 20);
  write_png((dir / "a.png").string(), a);
  EXPECT_EQ(png_size(dir / "a.png"), std::make_pair(30, 20));
  // 5 frames in 3 columns: 2 rows, with 4-pixel gaps around every cell and a 16-pixel label row
  // above every panel.
  std::vector<const TileBuffer*> frames{&a, &b, &a, &b, &a};
  EXPECT_TRUE(
      write_contact_sheet((dir / "sheet.png").string(), frames, {"a", "b", "c", "d", "e"}, 3));
  EXPECT_EQ(png_size(dir / "sheet.png"), std::make_pair(3 * 30 + 4 * 4, 2 * (16 + 20) + 3 * 4));
  std::filesystem::remove_all(dir);
}

// An 8-bit RGB PNG read back whole (libpng's simplified API).
std::vector<std::uint8_t> read_png_rgb(const std::filesystem::path& path, int& w, int& h) {
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  if (png_image_begin_read_from_file(&image, path.c_str()) == 0)
    throw std::runtime_error("cannot read " + path.string());
  image.format = PNG_FORMAT_RGB;
  std::vector<std::uint8_t> rgb(PNG_IMAGE_SIZE(image));
  if (png_image_finish_read(&image, nullptr, rgb.data(), 0, nullptr) == 0)
    throw std::runtime_error("cannot decode " + path.string());
  w = int(image.width);
  h = int(image.height);
  return rgb;
}

// Issue 14: "the contact sheet labels every panel with its variant's name". Each panel's label row
// holds dark text, the same name draws the same row and another name another; the text stays
// inside its panel (the gaps stay white, a name too long for the panel included), and the panels'
// pixels are the frames' sRGB codes, unmoved by the labels.
TEST(Image, TheContactSheetNamesEveryPanel) {
  const auto dir = temp_dir();
  TileBuffer grey(Rect{0, 0, 60, 20});
  for (float& v : grey.rgb) v = 0.5f;
  const std::vector<const TileBuffer*> frames{&grey, &grey, &grey, &grey};
  const std::vector<std::string> names{"pixel-octave-1-3e-1", "gauss-3", "pixel-octave-1-3e-1",
                                       "a-name-far-longer-than-the-panel-is-wide-at-any-size"};
  ASSERT_TRUE(write_contact_sheet((dir / "sheet.png").string(), frames, names, 2));
  int w = 0, h = 0;
  const std::vector<std::uint8_t> rgb = read_png_rgb(dir / "sheet.png", w, h);
  ASSERT_EQ(w, 2 * 60 + 3 * 4);
  ASSERT_EQ(h, 2 * (16 + 20) + 3 * 4);
  const auto at = [&](int x, int y) { return rgb[3 * (std::size_t(y) * w + x)]; };
  std::vector<std::vector<std::uint8_t>> label_rows;
  for (int i = 0; i < 4; ++i) {
    const int left = 4 + (i % 2) * (60 + 4), top = 4 + (i / 2) * (16 + 20 + 4);
    std::vector<std::uint8_t> row;
    int dark = 0;
    for (int y = top; y < top + 16; ++y)
      for (int x = left; x < left + 60; ++x) {
        row.push_back(at(x, y));
        dark += at(x, y) < 128;
      }
    EXPECT_GT(dark, 10) << names[std::size_t(i)];
    label_rows.push_back(row);
    for (int y = top + 16; y < top + 36; ++y)
      for (int x = left; x < left + 60; ++x)
        ASSERT_EQ(at(x, y), srgb_code(0.5f)) << "panel " << i << " at " << x << ", " << y;
  }
  EXPECT_EQ(label_rows[0], label_rows[2]);
  EXPECT_NE(label_rows[0], label_rows[1]);
  EXPECT_NE(label_rows[1], label_rows[3]);
  // Every gap column and gap row is white.
  for (int y = 0; y < h; ++y)
    for (const int x : {0, 1, 2, 3, 64, 65, 66, 67, 128, 129, 130, 131}) ASSERT_EQ(at(x, y), 255);
  for (const int y : {0, 1, 2, 3, 40, 41, 42, 43, h - 4, h - 1})
    for (int x = 0; x < w; ++x) ASSERT_EQ(at(x, y), 255);
  std::filesystem::remove_all(dir);
}

// The sheet's names are decoded as Unicode recommends (15.0, section 3.9, "U+FFFD substitution of
// maximal subparts"): each well-formed sequence its code point, each ill-formed one a single
// U+FFFD for its longest valid start, the byte that broke it starting the next.
TEST(Image, NamesAreDecodedAsUnicodeRecommends) {
  const auto decode = [](std::initializer_list<unsigned> bytes) {
    std::string s;
    for (const unsigned b : bytes) s.push_back(static_cast<char>(b));
    return utf8_code_points(s);
  };
  const char32_t bad = U'\uFFFD';
  EXPECT_EQ(utf8_code_points("plane-point"), U"plane-point");
  EXPECT_EQ(decode({0xc3, 0xa9, 0xe2, 0x82, 0xac, 0xf0, 0x9f, 0x98, 0x80}),
            U"\u00e9\u20ac\U0001F600");
  EXPECT_EQ(decode({0xf4, 0x8f, 0xbf, 0xbf}), std::u32string(1, U'\U0010FFFF'));
  EXPECT_EQ(decode({0xe2, 0x82}), std::u32string(1, bad));             // cut short at the end
  EXPECT_EQ(decode({0xe2, 0x82, 0x41}), (std::u32string{bad, U'A'}));  // cut short by an A
  EXPECT_EQ(decode({0xc0, 0x80}), (std::u32string{bad, bad}));         // overlong U+0000
  EXPECT_EQ(decode({0xe0, 0x80, 0x80}), (std::u32string{bad, bad, bad}));
  EXPECT_EQ(decode({0xed, 0xa0, 0x80}), (std::u32string{bad, bad, bad}));             // a surrogate
  EXPECT_EQ(decode({0xf4, 0x90, 0x80, 0x80}), (std::u32string{bad, bad, bad, bad}));  // > 10FFFF
  EXPECT_EQ(decode({0xf7, 0xbf, 0xbf, 0xbf}), (std::u32string{bad, bad, bad, bad}));
  EXPECT_EQ(decode({0x80, 0x41}), (std::u32string{bad, U'A'}));  // a stray continuation byte
  EXPECT_EQ(decode({0xf0, 0x9f, 0x98}), std::u32string(1, bad));
}

// A name too wide for its panel at the sheet's 11 pixels is set smaller until it fits, each size
// measured (one proportional step overshot: hinted advances do not scale), down to 6 pixels: the
// names below fit a 120-pixel panel then, so the panel's first and last columns keep no ink.
TEST(Image, ANameTooWideIsSetSmallerUntilItFits) {
  const auto dir = temp_dir();
  TileBuffer grey(Rect{0, 0, 120, 10});
  for (float& v : grey.rgb) v = 0.5f;
  const std::vector<const TileBuffer*> frames{&grey, &grey};
  // At 11 pixels the first is about 147 pixels wide; one proportional step (to 9) left it 121.
  const std::vector<std::string> names{"plane-pixel-octave-1-3e-1", "point"};
  ASSERT_TRUE(write_contact_sheet((dir / "sheet.png").string(), frames, names, 2));
  int w = 0, h = 0;
  const std::vector<std::uint8_t> rgb = read_png_rgb(dir / "sheet.png", w, h);
  ASSERT_EQ(w, 2 * 120 + 3 * 4);
  for (int panel = 0; panel < 2; ++panel) {
    const int left = 4 + panel * (120 + 4);
    int first = -1, last = -1;
    for (int x = left; x < left + 120; ++x)
      for (int y = 4; y < 4 + 16; ++y)
        if (rgb[3 * (std::size_t(y) * w + x)] < 200) {
          if (first < 0) first = x;
          last = x;
        }
    ASSERT_GE(first, 0) << names[std::size_t(panel)];
    EXPECT_LT(last, left + 119) << names[std::size_t(panel)] << ": ink in the panel's last column";
    EXPECT_GT(first, left) << names[std::size_t(panel)] << ": ink in the panel's first column";
  }
  std::filesystem::remove_all(dir);
}

// The looked-up sRGB codes are the definition's (srgb_code_exact, std::pow) wherever the code
// changes: 1025 floats around each of the 255 places, found here from the curve's inverse in
// double (not by the table's own bisection), then a million random floats of [0, 1] and the
// special values, under the default floating-point state and under the renderer's (FTZ and DAZ:
// denormals, code 0 either way). (All 2^31 floats of [-1, 1] were compared once; docs/render.md
// "Images".)
TEST(Image, SrgbCodesByTableAreTheExactCodes) {
  const auto same = [](float x) { return srgb_code(x) == srgb_code_exact(x); };
  for (int k = 0; k < 255; ++k) {
    // The linear value whose encoding is (k + 1/2) / 255: where lround moves from k to k + 1.
    const double s = (k + 0.5) / 255.0;
    const double linear = s <= 12.92 * 0.0031308 ? s / 12.92 : std::pow((s + 0.055) / 1.055, 2.4);
    const auto centre = std::bit_cast<std::uint32_t>(static_cast<float>(linear));
    for (std::uint32_t d = 0; d <= 1024; ++d) {
      const float x = std::bit_cast<float>(centre - 512 + d);
      ASSERT_TRUE(same(x)) << "code " << k << ", x = " << x << ": table " << int(srgb_code(x))
                           << ", exact " << int(srgb_code_exact(x));
    }
  }
  const unsigned default_state = _mm_getcsr();
  for (const bool renderers_state : {false, true}) {
    if (renderers_state) set_rendering_fp_state();
    std::uint64_t state = 0x9E3779B97F4A7C15ull;
    for (int i = 0; i < (1 << 20); ++i) {
      state = state * 6364136223846793005ull + 1442695040888963407ull;
      // Bit patterns 0 to that of 1.0f: every float of [0, 1], denormals included.
      const auto bits = static_cast<std::uint32_t>((state >> 32) % 0x3F800001u);
      const float x = std::bit_cast<float>(bits);
      ASSERT_TRUE(same(x)) << x << (renderers_state ? " (FTZ, DAZ)" : "");
    }
    for (const float x :
         {0.0f, -0.0f, 1.0f, std::nextafter(1.0f, 0.0f), 1.5f, -1.0f, 1e-40f,
          std::numeric_limits<float>::denorm_min(), std::numeric_limits<float>::infinity(),
          -std::numeric_limits<float>::infinity(), std::numeric_limits<float>::quiet_NaN()})
      EXPECT_TRUE(same(x)) << x << (renderers_state ? " (FTZ, DAZ)" : "");
  }
  _mm_setcsr(default_state);
  EXPECT_EQ(srgb_code(0.5f), 188);  // the curve's own value: 1.055 * 0.5^(1/2.4) - 0.055
}

TEST(TileBuffer, BlitPlacesTilesAndSplitCoversTheFrame) {
  const auto tiles = split_into_tiles(50, 33, 16);
  ASSERT_EQ(tiles.size(), 4u * 3u);
  long area = 0;
  for (const Rect& r : tiles) area += r.area();
  EXPECT_EQ(area, 50 * 33);
  TileBuffer frame(Rect{0, 0, 50, 33});
  for (const Rect& r : tiles) {
    TileBuffer t(r);
    for (std::size_t i = 0; i < t.evals.size(); ++i) {
      const int x = r.x0 + int(i) % r.width(), y = r.y0 + int(i) / r.width();
      t.evals[i] = std::uint32_t(y * 1000 + x);
    }
    frame.blit(t);
  }
  for (int y = 0; y < 33; ++y)
    for (int x = 0; x < 50; ++x)
      EXPECT_EQ(frame.evals[std::size_t(y) * 50 + x], std::uint32_t(y * 1000 + x));
}

}  // namespace
}  // namespace solidfarm
