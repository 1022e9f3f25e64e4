// Writing images: OpenEXR (RGB float plus `evals` and `flags` channels, parameters as header
// attributes), an sRGB PNG preview, and a contact sheet that lays a job's variants out in a grid.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/render/render.h"

namespace solidfarm {

/// Header attributes written into an EXR file as strings: (name, value).
using ImageAttributes = std::vector<std::pair<std::string, std::string>>;

/// Writes `bytes` to path.partial (O_NOFOLLOW), checking every write and the close, and renames it
/// over `path`: a reader, a crash or a full disk never leaves a truncated file at `path`. Throws
/// std::runtime_error naming the path and the reason; the temporary file is removed.
void write_file_atomically(const std::string& path, std::string_view bytes);
/// Writes a whole frame as an EXR file (atomically, as above); throws std::runtime_error naming the
/// path on failure.
void write_exr(const std::string& path, const TileBuffer& frame, const ImageAttributes& attributes);
/// Reads back the RGB, evals and flags channels of an EXR file written by write_exr.
TileBuffer read_exr(const std::string& path);
/// The 8-bit sRGB code of a linear value (IEC 61966-2-1's curve, in double through std::pow,
/// rounded to nearest): 0 at or below 0 and for NaN, 255 at or above 1. The definition.
std::uint8_t srgb_code_exact(float linear);
/// The same code, looked up: the smallest float of each code 1..255, found once by bisection over
/// the floats' bit patterns with srgb_code_exact itself, and a branch-free search of those 255
/// thresholds (eight comparisons for one std::pow). It equals srgb_code_exact for every float:
/// checked over all 2^30 floats in [0, 1] once (docs/render.md "Images"), and in image_test around
/// every threshold. The PNG previews and the contact sheet use it.
std::uint8_t srgb_code(float linear);
/// Writes the frame's RGB as an 8-bit sRGB PNG (atomically).
void write_png(const std::string& path, const TileBuffer& frame);
/// The contact sheet's geometry: kSheetGap white pixels around every cell, and above each panel a
/// kSheetLabel-pixel row holding its name (master/charts.py draws its sheet on the same grid).
constexpr int kSheetGap = 4;
constexpr int kSheetLabel = 16;
/// Lays frames out in a grid of `columns` (row by row) as one PNG, each panel under its name
/// (`names[i]`, UTF-8, set in DejaVu Sans by FreeType, centred and clipped to the panel).
/// Returns false if the font could not be loaded: the sheet is then written with its label rows
/// blank (the caller says so).
bool write_contact_sheet(const std::string& path, const std::vector<const TileBuffer*>& frames,
                         const std::vector<std::string>& names, int columns);
/// The font file the sheet's names are set in (found when the build was configured).
const char* contact_sheet_font();

}  // namespace solidfarm
