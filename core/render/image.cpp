#include "core/render/image.h"

#include <fcntl.h>
#include <unistd.h>

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfIO.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>
#include <ImfStringAttribute.h>
#include <ft2build.h>
#include FT_FREETYPE_H
#include <png.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <stdexcept>

#include "core/utf8.h"

namespace solidfarm {

void write_file_atomically(const std::string& path, std::string_view bytes) {
  const std::string partial = path + ".partial";
  const auto fail = [&](const std::string& what, int error) {
    ::unlink(partial.c_str());
    throw std::runtime_error("cannot write " + path + ": " + what + ": " + std::strerror(error));
  };
  // O_NOFOLLOW: a symlink at the temporary name is not written through.
  const int fd =
      ::open(partial.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC | O_NOFOLLOW, 0644);
  if (fd < 0) throw std::runtime_error("cannot write " + path + ": " + std::strerror(errno));
  for (std::size_t written = 0; written < bytes.size();) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int error = n < 0 ? errno : EIO;
      ::close(fd);
      fail("write", error);
    }
    written += static_cast<std::size_t>(n);
  }
  // close reports a deferred write error (NFS, a full disk on some file systems).
  if (::close(fd) != 0) fail("close", errno);
  if (::rename(partial.c_str(), path.c_str()) != 0) fail("rename", errno);
}

namespace {

// OpenEXR writes into memory, so that the file itself goes through write_file_atomically: the
// library's own file stream does not report a failed close.
class MemoryStream : public Imf::OStream {
 public:
  MemoryStream() : Imf::OStream("memory") {}
  void write(const char c[], int n) override {
    const std::size_t end = position_ + static_cast<std::size_t>(n);
    if (bytes_.size() < end) bytes_.resize(end);
    std::memcpy(bytes_.data() + position_, c, static_cast<std::size_t>(n));
    position_ = end;
  }
  std::uint64_t tellp() override { return position_; }
  void seekp(std::uint64_t position) override { position_ = static_cast<std::size_t>(position); }
  const std::string& bytes() const { return bytes_; }

 private:
  std::string bytes_;
  std::size_t position_ = 0;
};

}  // namespace

void write_exr(const std::string& path, const TileBuffer& frame,
               const ImageAttributes& attributes) {
  const int w = frame.rect.width(), h = frame.rect.height();
  // EXR has no 8-bit channel type: flags travel as UINT.
  std::vector<unsigned> flags(frame.flags.begin(), frame.flags.end());
  try {
    Imf::Header header(w, h);
    // ZIP (lossless) at zlib's fastest level, as the PNG previews: a figure 8 frame 10.3 against
    // 12.3 ms at OpenEXR's default level (4) on one core, 493,178 against 488,398 bytes
    // (docs/render.md "Images"). Deflate was most of what a run does after its dispatch.
    header.compression() = Imf::ZIP_COMPRESSION;
    header.zipCompressionLevel() = 1;
    for (const auto& [name, value] : attributes) header.insert(name, Imf::StringAttribute(value));
    for (const char* c : {"R", "G", "B"}) header.channels().insert(c, Imf::Channel(Imf::FLOAT));
    header.channels().insert("evals", Imf::Channel(Imf::UINT));
    header.channels().insert("flags", Imf::Channel(Imf::UINT));

    Imf::FrameBuffer fb;
    auto* base = const_cast<float*>(frame.rgb.data());
    const std::size_t px = 3 * sizeof(float), row = px * w;
    fb.insert("R", Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(base + 0), px, row));
    fb.insert("G", Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(base + 1), px, row));
    fb.insert("B", Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(base + 2), px, row));
    fb.insert("evals",
              Imf::Slice(Imf::UINT,
                         reinterpret_cast<char*>(const_cast<std::uint32_t*>(frame.evals.data())),
                         sizeof(std::uint32_t), sizeof(std::uint32_t) * w));
    fb.insert("flags", Imf::Slice(Imf::UINT, reinterpret_cast<char*>(flags.data()),
                                  sizeof(unsigned), sizeof(unsigned) * w));
    MemoryStream stream;
    {
      Imf::OutputFile file(stream, header);
      file.setFrameBuffer(fb);
      file.writePixels(h);
    }  // the file is complete once OutputFile has written its line offsets, in its destructor
    write_file_atomically(path, stream.bytes());
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot write " + path + ": " + e.what());
  }
}

TileBuffer read_exr(const std::string& path) {
  try {
    Imf::InputFile file(path.c_str());
    const Imath::Box2i dw = file.header().dataWindow();
    const int w = dw.max.x - dw.min.x + 1, h = dw.max.y - dw.min.y + 1;
    TileBuffer frame(Rect{0, 0, w, h});
    std::vector<unsigned> flags(std::size_t(w) * h);
    Imf::FrameBuffer fb;
    const std::size_t px = 3 * sizeof(float), row = px * w;
    char* base = reinterpret_cast<char*>(frame.rgb.data()) - (dw.min.x * px + dw.min.y * row);
    fb.insert("R", Imf::Slice(Imf::FLOAT, base + 0 * sizeof(float), px, row));
    fb.insert("G", Imf::Slice(Imf::FLOAT, base + 1 * sizeof(float), px, row));
    fb.insert("B", Imf::Slice(Imf::FLOAT, base + 2 * sizeof(float), px, row));
    const std::size_t offset = (dw.min.x + std::size_t(dw.min.y) * w) * sizeof(unsigned);
    fb.insert("evals", Imf::Slice(Imf::UINT, reinterpret_cast<char*>(frame.evals.data()) - offset,
                                  sizeof(unsigned), sizeof(unsigned) * w));
    fb.insert("flags", Imf::Slice(Imf::UINT, reinterpret_cast<char*>(flags.data()) - offset,
                                  sizeof(unsigned), sizeof(unsigned) * w));
    file.setFrameBuffer(fb);
    file.readPixels(dw.min.y, dw.max.y);
    std::transform(flags.begin(), flags.end(), frame.flags.begin(),
                   [](unsigned f) { return std::uint8_t(f); });
    return frame;
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot read " + path + ": " + e.what());
  }
}

namespace {

void append_bytes(png_structp png, png_bytep data, png_size_t size) {
  static_cast<std::string*>(png_get_io_ptr(png))->append(reinterpret_cast<const char*>(data), size);
}

void write_png_rgb8(const std::string& path, int w, int h, const std::vector<std::uint8_t>& rgb8) {
  // Encoded into memory, then written whole under a temporary name and renamed: a full disk is an
  // error, never a 0-byte or truncated PNG.
  std::string bytes;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_write_struct(&png, &info);
    throw std::runtime_error("cannot write " + path + ": libpng out of memory");
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    throw std::runtime_error("cannot write " + path + ": libpng error");
  }
  png_set_write_fn(png, &bytes, append_bytes, nullptr);
  png_set_IHDR(png, info, png_uint_32(w), png_uint_32(h), 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_sRGB(png, info, PNG_sRGB_INTENT_PERCEPTUAL);
  // zlib's fastest level: a preview (the EXR keeps the data). At the default (6), deflate was half
  // of the master's samples (its threads but ZeroMQ's and the writer's) over a run of figure 8's
  // Gauss frames, and the whole run took 508 against 449 ms; the PNGs are 17 % larger
  // (docs/render.md "Images").
  png_set_compression_level(png, 1);
  // One filter for every row, each byte less the one above: libpng's default tries all five on
  // every row and keeps the best, twice the time (a figure 8 frame 2.4 against 1.3 ms on one core)
  // for 2-3 % smaller previews (docs/render.md "Images").
  png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_UP);
  png_write_info(png, info);
  for (int y = 0; y < h; ++y)
    png_write_row(png, const_cast<png_bytep>(rgb8.data() + std::size_t(y) * 3 * w));
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  write_file_atomically(path, bytes);
}

}  // namespace

std::uint8_t srgb_code_exact(float linear) {
  if (std::isnan(linear)) return 0;
  const double c = std::clamp(double(linear), 0.0, 1.0);
  const double s = c <= 0.0031308 ? 12.92 * c : 1.055 * std::pow(c, 1.0 / 2.4) - 0.055;
  return std::uint8_t(std::lround(255.0 * s));
}

namespace {

// The codes of the floats in (0, 1), by the top 16 bits of their bit patterns (16,256 buckets of
// 65,536 consecutive floats each): a bucket's first code and where in it (the low 16 bits) the
// code steps up by one, if it does. Positive floats order as their bit patterns and the code never
// falls as the float rises (checked over every float in [0, 1]), so each code's first float is
// one bisection with srgb_code_exact, and no bucket holds two of them (checked here: such a
// bucket, were there one, would be looked up exactly).
class SrgbTable {
 public:
  SrgbTable() {
    constexpr std::uint32_t kOne = 0x3F800000;  // 1.0f
    std::uint32_t first[256] = {};              // first[k]: the smallest float of code k >= 1
    for (int k = 1; k < 256; ++k) {
      std::uint32_t below = 0, at = kOne;  // code(below) < k <= code(at)
      while (at - below > 1) {
        const std::uint32_t mid = below + (at - below) / 2;
        (srgb_code_exact(std::bit_cast<float>(mid)) >= k ? at : below) = mid;
      }
      first[k] = at;
    }
    int code = 0;  // the code at the start of bucket b
    for (std::uint32_t b = 0; b < kBuckets; ++b) {
      int steps = 0;
      std::uint32_t low = 0;
      while (code + steps < 255 && first[code + steps + 1] >> 16 == b)
        low = first[code + steps + 1] & 0xFFFF, ++steps;
      entries_[b] =
          steps > 1 ? kExact : std::uint32_t(code) | std::uint32_t(steps) << 8 | low << 16;
      code += steps;
    }
  }
  std::uint8_t operator()(std::uint32_t bits) const {  // bits of a float in (0, 1)
    const std::uint32_t e = entries_[bits >> 16];
    if (e == kExact) return srgb_code_exact(std::bit_cast<float>(bits));
    return std::uint8_t((e & 0xFF) + ((bits & 0xFFFF) >= e >> 16 ? (e >> 8 & 1) : 0));
  }

 private:
  static constexpr std::uint32_t kBuckets = 0x3F800000 >> 16;
  static constexpr std::uint32_t kExact = 0xFFFFFFFF;
  std::uint32_t entries_[kBuckets];
};

}  // namespace

std::uint8_t srgb_code(float linear) {
  static const SrgbTable table;
  if (!(linear > 0.0f)) return 0;  // zero, negative, NaN
  if (!(linear < 1.0f)) return 255;
  return table(std::bit_cast<std::uint32_t>(linear));
}

void write_png(const std::string& path, const TileBuffer& frame) {
  std::vector<std::uint8_t> rgb8(frame.rgb.size());
  std::transform(frame.rgb.begin(), frame.rgb.end(), rgb8.begin(), srgb_code);
  write_png_rgb8(path, frame.rect.width(), frame.rect.height(), rgb8);
}

namespace {

// The panels' names, set in DejaVu Sans (the font charts.py's matplotlib sets them in) by
// FreeType: anti-aliased black on the white label row.
class LabelFont {
 public:
  LabelFont() {
    if (FT_Init_FreeType(&library_) != 0) {
      library_ = nullptr;
      return;
    }
    if (FT_New_Face(library_, SOLIDFARM_LABEL_FONT, 0, &face_) != 0) face_ = nullptr;
  }
  ~LabelFont() {
    if (face_ != nullptr) FT_Done_Face(face_);
    if (library_ != nullptr) FT_Done_FreeType(library_);
  }
  LabelFont(const LabelFont&) = delete;
  LabelFont& operator=(const LabelFont&) = delete;

  bool ok() const { return face_ != nullptr; }
  bool size(int pixels) { return FT_Set_Pixel_Sizes(face_, 0, FT_UInt(pixels)) == 0; }
  int ascender() const { return int(face_->size->metrics.ascender >> 6); }
  int descender() const { return int(-(face_->size->metrics.descender >> 6)); }

  /// The text's advance in pixels at the current size.
  int width(const std::u32string& text) {
    long advance = 0;
    for (const char32_t c : text)
      if (FT_Load_Char(face_, FT_ULong(c), FT_LOAD_DEFAULT) == 0)
        advance += face_->glyph->advance.x;
    return int(advance >> 6);
  }

  /// Draws the text from pen position x on `baseline`, clipped to columns [left, right) and rows
  /// [top, bottom) of a w-pixel-wide RGB canvas.
  void draw(const std::u32string& text, int x, int baseline, int left, int right, int top,
            int bottom, int w, std::vector<std::uint8_t>& rgb8) {
    long pen = long(x) << 6;
    for (const char32_t c : text) {
      if (FT_Load_Char(face_, FT_ULong(c), FT_LOAD_RENDER) != 0) continue;
      const FT_GlyphSlot g = face_->glyph;
      const FT_Bitmap& bm = g->bitmap;
      // Anti-aliased glyphs only (8-bit coverage); any other bitmap (a font's mono strikes) is
      // skipped, its advance kept.
      if (bm.pixel_mode != FT_PIXEL_MODE_GRAY) {
        pen += g->advance.x;
        continue;
      }
      const int gx = int(pen >> 6) + g->bitmap_left, gy = baseline - g->bitmap_top;
      for (unsigned r = 0; r < bm.rows; ++r)
        for (unsigned col = 0; col < bm.width; ++col) {
          const int px = gx + int(col), py = gy + int(r);
          if (px < left || px >= right || py < top || py >= bottom) continue;
          const std::uint8_t coverage = bm.buffer[std::ptrdiff_t(r) * bm.pitch + col];
          for (int k = 0; k < 3; ++k) {
            std::uint8_t& v = rgb8[3 * (std::size_t(py) * w + px) + k];
            v = std::min<std::uint8_t>(v, std::uint8_t(255 - coverage));
          }
        }
      pen += g->advance.x;
    }
  }

 private:
  FT_Library library_ = nullptr;
  FT_Face face_ = nullptr;
};

}  // namespace

const char* contact_sheet_font() {
  return SOLIDFARM_LABEL_FONT;
}

bool write_contact_sheet(const std::string& path, const std::vector<const TileBuffer*>& frames,
                         const std::vector<std::string>& names, int columns) {
  if (frames.empty() || columns < 1)
    throw std::runtime_error("contact sheet " + path + ": no frames");
  if (names.size() != frames.size())
    throw std::runtime_error("contact sheet " + path + ": a name for each frame is needed");
  int cell_w = 0, cell_h = 0;
  for (const TileBuffer* f : frames) {
    cell_w = std::max(cell_w, f->rect.width());
    cell_h = std::max(cell_h, f->rect.height());
  }
  const int rows = (int(frames.size()) + columns - 1) / columns;
  const int w = columns * cell_w + (columns + 1) * kSheetGap;
  const int h = rows * (kSheetLabel + cell_h) + (rows + 1) * kSheetGap;
  std::vector<std::uint8_t> rgb8(std::size_t(3) * w * h, 255);  // white gaps and label rows
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const TileBuffer& f = *frames[i];
    const int ox = kSheetGap + int(i % columns) * (cell_w + kSheetGap);
    const int oy = kSheetGap + int(i / columns) * (kSheetLabel + cell_h + kSheetGap) + kSheetLabel;
    for (int y = 0; y < f.rect.height(); ++y)
      for (int x = 0; x < f.rect.width(); ++x)
        for (int c = 0; c < 3; ++c)
          rgb8[3 * (std::size_t(oy + y) * w + ox + x) + c] =
              srgb_code(f.rgb[3 * (std::size_t(y) * f.rect.width() + x) + c]);
  }

  // The names: one size for all, 11 pixels an em (charts.py's 8 points at 100 dpi) or smaller
  // until the longest fits a panel's width, at least 6 (hinted advances do not scale with the
  // size, so each size is measured); each centred over its panel, clipped to it.
  LabelFont font;
  bool labelled = font.ok() && font.size(11);
  if (labelled) {
    std::vector<std::u32string> texts;
    for (const std::string& n : names) texts.push_back(utf8_code_points(n));
    const auto longest = [&] {
      int most = 1;
      for (const std::u32string& t : texts) most = std::max(most, font.width(t));
      return most;
    };
    const int room = std::max(1, cell_w - 2);
    for (int pixels = 11; labelled && pixels > 6 && longest() > room;)
      labelled = font.size(--pixels);
    for (std::size_t i = 0; labelled && i < frames.size(); ++i) {
      const int left = kSheetGap + int(i % columns) * (cell_w + kSheetGap);
      const int top = kSheetGap + int(i / columns) * (kSheetLabel + cell_h + kSheetGap);
      const int baseline =
          top + (kSheetLabel - (font.ascender() + font.descender())) / 2 + font.ascender();
      // Centred if it fits, else from the panel's left edge (its start is the part to read).
      const int x = left + std::max(0, (cell_w - font.width(texts[i])) / 2);
      font.draw(texts[i], x, baseline, left, left + cell_w, top, top + kSheetLabel, w, rgb8);
    }
  }
  write_png_rgb8(path, w, h, rgb8);
  return labelled;
}

}  // namespace solidfarm
