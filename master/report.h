// The timing and accuracy report of a finished run (docs/report.md): report.json (the one source),
// and what is derived from it and the frames: report.md, report.csv, the raw per-pixel maps and the
// charts (master/charts.py, matplotlib). `solidfarm-master report DIR...` rebuilds them from the
// folders of finished runs and puts several runs side by side.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/color.h"
#include "core/render/render.h"

namespace solidfarm {

/// Members keep the order they are written in: two reports diff line by line.
using ReportJson = nlohmann::ordered_json;

/// One frame against its reference, over a set of pixels. Errors are per channel, on the linear
/// RGB the EXR holds; PSNR takes 1 as the peak (the shaded texture's range).
struct Accuracy {
  double rmse = 0.0;
  double max_abs = 0.0;
  double psnr = 0.0;  ///< infinite when the frames are identical (written as null)
  long pixels = 0;
};

/// Over the whole frame; over its far half: the top rows [0, height / 2), where every job of the
/// paper looks down on its scene and the footprints are widest (aliasing lives there); and over
/// its interior: pixels textured in the frame and wholly covered in the reference, without the
/// silhouettes, which one ray a pixel aliases whatever the texture filter does.
struct FrameAccuracy {
  Accuracy whole, far, interior;
};

/// `reference_full_evals` > 0 (a supersampled reference: samples^2) says which reference pixels
/// are wholly covered: those that spent that many evaluations. Throws std::invalid_argument when
/// the two frames differ in size.
FrameAccuracy frame_accuracy(const TileBuffer& frame, const TileBuffer& reference,
                             long reference_full_evals = 0);

/// Per-pixel figures of one frame that need no reference.
struct FrameCounts {
  long pixels = 0;
  long textured = 0;  ///< pixels that evaluated the texture at least once
  long total = 0, max = 0;
  long textured_total = 0;  ///< evaluations of the textured pixels
  long unresolved = 0, bounded = 0, coarse = 0;
  long edges = 0;  ///< pixels supersampled for an edge (kEdgeSampled)
  Rgb mean;      ///< over the textured pixels
  Rgb far_mean;  ///< over the textured pixels of the far half
  long far_textured = 0;
};
/// `full_evals` > 0 (a supersampled frame: samples^2) counts as textured only the pixels every
/// sample of which hit a textured body, so that edge pixels blended with the background do not
/// pull its means down; `edge_evals` (edges^2 of a one-ray variant with `edges`) does the same
/// for its pixels supersampled at an edge.
FrameCounts frame_counts(const TileBuffer& frame, long full_evals = 0, long edge_evals = 0);

/// report.json's "energy": the far field's target for each frame, the mean of what its pixels see
/// (a plane's own mean, or the slab a K_surf frame's boxes cover), with its standard error; the
/// source "none" where the shading is not one constant (docs/report.md).
ReportJson energy_targets(const Job& job);

/// max over channels |frame - reference| per pixel, row-major: the error map.
std::vector<float> error_map(const TileBuffer& frame, const TileBuffer& reference);

/// Derived outputs of one run's report.json (already in `dir`) and its frames (one per entry of
/// report["variants"], in order): maps/*.f32, report.md, report.csv, the charts. Throws
/// std::runtime_error when a file cannot be written or the chart script fails.
void write_derived_outputs(const ReportJson& report, const std::vector<TileBuffer>& frames,
                           const std::string& dir, bool charts = true);

/// report.md's text (no files touched): the tables of docs/report.md.
std::string report_markdown(const ReportJson& report);
/// report.csv's text: a header and one row per frame, the reference included.
std::string report_csv(const ReportJson& report);

/// Throws std::runtime_error naming `where` unless `report` is what the report can be rebuilt
/// from: an object whose "variants" is an array of objects, each with a name the job parser would
/// accept (variant_name_problem, core/job/job.h) and "image" and "preview" plain file names. A
/// report.json may come from another machine; every other member may be missing or of any type,
/// and reads as n/a.
void check_report(const ReportJson& report, const std::string& where);

/// Re-reads DIR/report.json and DIR's EXR files, recomputes every per-frame figure from the
/// pixels (evaluations, flags, accuracy, means), writes report.json at the current version and
/// the derived outputs. Returns the report.
ReportJson rebuild_report(const std::string& dir);

/// Several runs side by side in `out`: comparison.json, comparison.md, comparison.csv and charts
/// (and, across pixel counts or worker counts, the fitted scaling exponents).
void write_comparison(const std::vector<ReportJson>& reports, const std::vector<std::string>& dirs,
                      const std::string& out);

/// The least-squares slope of log(y) against log(x): the exponent of y = c x^k. NaN with fewer
/// than two distinct positive x.
double fitted_exponent(const std::vector<double>& x, const std::vector<double>& y);

}  // namespace solidfarm
