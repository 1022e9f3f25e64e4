// Images: EXR round trips every bit and carries the parameters; PNGs have the frame's size.
#include <gtest/gtest.h>

#include <ImfHeader.h>
#include <ImfInputFile.h>
#include <ImfStringAttribute.h>

#include <unistd.h>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "core/render/image.h"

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

TEST(Image, PngAndContactSheetSizes) {
  const auto dir = temp_dir();
  const TileBuffer a = pattern(30, 20), b = pattern(30, 20);
  write_png((dir / "a.png").string(), a);
  EXPECT_EQ(png_size(dir / "a.png"), std::make_pair(30, 20));
  // 5 frames in 3 columns: 2 rows, with 4-pixel gaps around every cell.
  std::vector<const TileBuffer*> frames{&a, &b, &a, &b, &a};
  write_contact_sheet((dir / "sheet.png").string(), frames, 3);
  EXPECT_EQ(png_size(dir / "sheet.png"), std::make_pair(3 * 30 + 4 * 4, 2 * 20 + 3 * 4));
  std::filesystem::remove_all(dir);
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
