// The timing and accuracy report (docs/report.md): its figures on frames built by hand, and a tiny
// finished run of the real executables: report.json's members, report.md's tables (the paper's
// figure-8 table among them), report.csv's rows, the charts as PNG and SVG, and
// `solidfarm-master report DIR DIR` rebuilding both runs and putting them side by side.
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cstdio>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include "core/job/job.h"
#include "core/render/image.h"
#include "core/texture/texture.h"
#include "master/outputs.h"
#include "master/report.h"

namespace solidfarm {
namespace {

namespace fs = std::filesystem;

const std::string kMaster = std::string(SOLIDFARM_BIN_DIR) + "/solidfarm-master";

TileBuffer flat_frame(int width, int height, float value) {
  TileBuffer frame({0, 0, width, height});
  std::fill(frame.rgb.begin(), frame.rgb.end(), value);
  std::fill(frame.evals.begin(), frame.evals.end(), 1u);
  return frame;
}

TEST(ReportAccuracy, IdenticalFramesHaveZeroErrorAndNoFinitePsnr) {
  const TileBuffer a = flat_frame(8, 6, 0.4f);
  const FrameAccuracy accuracy = frame_accuracy(a, a);
  EXPECT_EQ(accuracy.whole.rmse, 0.0);
  EXPECT_EQ(accuracy.whole.max_abs, 0.0);
  EXPECT_TRUE(std::isinf(accuracy.whole.psnr));
  EXPECT_EQ(accuracy.whole.pixels, 48);
  EXPECT_EQ(accuracy.far.pixels, 24);
}

TEST(ReportAccuracy, ConstantOffsetIsItsRmseAndMaxAndPsnr) {
  const TileBuffer reference = flat_frame(8, 6, 0.25f);
  const TileBuffer frame = flat_frame(8, 6, 0.75f);
  const FrameAccuracy accuracy = frame_accuracy(frame, reference);
  EXPECT_NEAR(accuracy.whole.rmse, 0.5, 1e-12);
  EXPECT_NEAR(accuracy.whole.max_abs, 0.5, 1e-12);
  EXPECT_NEAR(accuracy.whole.psnr, 20.0 * std::log10(2.0), 1e-9);
}

TEST(ReportAccuracy, FarHalfIsTheTopRowsOnly) {
  const TileBuffer reference = flat_frame(4, 6, 0.5f);
  TileBuffer frame = reference;
  // One channel of one pixel in the bottom row: the whole frame sees it, the far half does not.
  frame.rgb[3 * (5 * 4 + 2) + 1] = 0.9f;
  const FrameAccuracy accuracy = frame_accuracy(frame, reference);
  EXPECT_EQ(accuracy.far.rmse, 0.0);
  EXPECT_NEAR(accuracy.whole.max_abs, 0.4, 1e-6);
  EXPECT_NEAR(accuracy.whole.rmse, std::sqrt(0.4 * 0.4 / (3.0 * 24.0)), 1e-7);
  frame.rgb[1] = 0.1f;  // top row
  EXPECT_NEAR(frame_accuracy(frame, reference).far.max_abs, 0.4, 1e-6);
}

TEST(ReportAccuracy, InteriorLeavesOutPixelsTheReferenceCoversOnlyPartly) {
  TileBuffer reference = flat_frame(2, 2, 0.5f);
  reference.evals = {16, 16, 9, 0};  // 4 x 4 samples: a silhouette pixel, a background pixel
  TileBuffer frame = flat_frame(2, 2, 0.5f);
  frame.evals = {1, 1, 1, 0};
  frame.rgb[6] = 0.9f;  // the silhouette pixel differs
  const FrameAccuracy a = frame_accuracy(frame, reference, 16);
  EXPECT_EQ(a.interior.pixels, 2);
  EXPECT_EQ(a.interior.rmse, 0.0);
  EXPECT_GT(a.whole.rmse, 0.0);
  EXPECT_EQ(frame_accuracy(frame, reference).interior.pixels, 3);
}

TEST(ReportAccuracy, FramesOfDifferentSizesAreRefused) {
  EXPECT_THROW(frame_accuracy(flat_frame(4, 6, 0), flat_frame(6, 4, 0)), std::invalid_argument);
}

TEST(ReportCounts, SupersampledEdgePixelsDoNotCountAsTextured) {
  TileBuffer frame = flat_frame(2, 2, 0.5f);
  frame.evals = {16, 16, 7, 0};  // 4 x 4 samples: one pixel half background, one all background
  std::fill(frame.rgb.begin() + 6, frame.rgb.begin() + 9, 0.1f);
  const FrameCounts full = frame_counts(frame, 16);
  EXPECT_EQ(full.textured, 2);
  EXPECT_EQ(full.total, 39);
  EXPECT_EQ(full.textured_total, 32);
  EXPECT_DOUBLE_EQ(full.mean.r, 0.5);
  const FrameCounts any = frame_counts(frame);
  EXPECT_EQ(any.textured, 3);
  EXPECT_NEAR(any.mean.r, (0.5 + 0.5 + 0.1) / 3.0, 1e-7);
}

TEST(ReportCounts, FlagsAreCountedByKind) {
  TileBuffer frame = flat_frame(3, 1, 0.5f);
  frame.flags = {kUnresolved, kBounded, kUnresolved | kBounded};
  const FrameCounts c = frame_counts(frame);
  EXPECT_EQ(c.unresolved, 2);
  EXPECT_EQ(c.bounded, 2);
}

// Figure 5's plane is one slice of the noise lattice: its target is the plane's own mean, the
// K_surf frames' the slab their boxes cover, and neither is the texture's 3-d mean.
TEST(ReportEnergy, APlanesTargetIsWhatItsPixelsSee) {
  const Job job = load_job(std::string(SOLIDFARM_SOURCE_DIR) + "/jobs/figure5.toml");
  const ReportJson energy = energy_targets(job);
  const Texture texture(job.textures[0].params);
  const MeanEstimate plane = texture.plane_mean({0.0, 1.0, 0.0});
  ASSERT_TRUE(energy["true_mean"].is_array());
  EXPECT_DOUBLE_EQ(energy["true_mean"][0].get<double>(), plane.mean.r);  // shading 1
  EXPECT_DOUBLE_EQ(energy["standard_error"][0].get<double>(), plane.standard_error.r);
  EXPECT_NEAR(plane.mean.r, 0.4581, 4 * plane.standard_error.r);
  EXPECT_DOUBLE_EQ(energy["space_mean"][0].get<double>(), texture.mean().r);
  const ReportJson& frames = energy["frames"];
  EXPECT_EQ(frames["point"]["surface"], "the plane");
  EXPECT_EQ(frames["clamp-compensated"]["surface"], "the plane");
  EXPECT_EQ(frames["gauss"]["surface"], "the slab w in [-0.01, 0.01] (box weight)");
  const double slab = frames["gauss"]["mean"][0].get<double>();
  EXPECT_NEAR(slab, 0.4560, 4 * plane.standard_error.r);
  EXPECT_LT(slab, plane.mean.r) << "the slab reaches heights where the slice is darker";
  EXPECT_GT(plane.mean.r - texture.mean().r, 20 * plane.standard_error.r);
  ASSERT_EQ(energy["surfaces"].size(), 1u);
  EXPECT_DOUBLE_EQ(energy["surfaces"][0]["mean"][0].get<double>(), plane.mean.r);
}

// A sphere or a box is not shaded by one constant: no frame target, but each object's own surface
// mean with its standard error (a constant texture's is itself, exactly).
TEST(ReportEnergy, ASpheresAndABoxsSurfaceMeansAreReported) {
  Job job = load_job(std::string(SOLIDFARM_SOURCE_DIR) + "/jobs/figure8.toml");
  ObjectParams sphere = job.objects[0];
  sphere.shape = Shape::sphere;
  sphere.radius = 0.7;
  job.objects.push_back(sphere);
  const ReportJson energy = energy_targets(job);
  EXPECT_EQ(energy["source"], "none");
  ASSERT_EQ(energy["surfaces"].size(), 2u);
  for (const ReportJson& s : energy["surfaces"]) {
    const double mean = s["mean"][1].get<double>(), error = s["standard_error"][1].get<double>();
    EXPECT_GT(error, 0.0);
    EXPECT_LT(error, 2e-3);
    EXPECT_GT(mean, 0.2);
    EXPECT_LT(mean, 1.0);
  }
  EXPECT_EQ(energy["surfaces"][0]["shape"], "box");
  EXPECT_EQ(energy["surfaces"][1]["shape"], "sphere");
  // Marble over the block's faces is not marble's mean over its period: the faces see their own.
  const double box = energy["surfaces"][0]["mean"][1].get<double>();
  const double space = Texture(job.textures[0].params).mean().g;
  std::printf("marble block's faces %.4f, marble's mean over its period %.4f\n", box, space);
}

TEST(FittedExponent, RecoversAPowerLaw) {
  const std::vector<double> x = {76800, 307200, 1228800};
  std::vector<double> y;
  for (const double p : x) y.push_back(3.0 * std::pow(p, 1.07));
  EXPECT_NEAR(fitted_exponent(x, y), 1.07, 1e-12);
  EXPECT_TRUE(std::isnan(fitted_exponent({5, 5}, {1, 2})));
}

// A tiny job named like figure 8 (so report.md shows the paper's table): point, Gauss, adaptive
// (two tolerances), clamp, against a 4 x 4 supersampled reference.
const char* kTinyJob = R"(
[job]
name = "figure8"
width = 48
height = 36
tile = 16

[camera]
eye = [2.7, 2.1, 3.4]

[texture.stone]
kind = "marble"
scale = 1.5
frequency = 6.0
amplitude = 2.0

[[object]]
shape = "box"
texture = "stone"

[reference]
mode = "supersample"
samples = 4

[[variant]]
name = "point"
mode = "point"

[[variant]]
name = "clamp"
mode = "clamp"

[[variant]]
name = "gauss"
mode = "gauss"

[[variant]]
name = "adaptive-1e-2"
mode = "adaptive"
tolerance = 1e-2

[[variant]]
name = "adaptive-1e-3"
mode = "adaptive"
tolerance = 1e-3
)";

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// (width, height) from a PNG's IHDR.
std::pair<int, int> png_size(const fs::path& path) {
  const std::string png = read_text(path);
  if (png.size() < 24 || png.substr(1, 3) != "PNG" || png.substr(12, 4) != "IHDR") return {0, 0};
  auto be = [&](std::size_t o) {
    return (int(static_cast<unsigned char>(png[o])) << 24) |
           (int(static_cast<unsigned char>(png[o + 1])) << 16) |
           (int(static_cast<unsigned char>(png[o + 2])) << 8) |
           int(static_cast<unsigned char>(png[o + 3]));
  };
  return {be(16), be(20)};
}

int run_master(const std::string& arguments, const fs::path& log) {
  const std::string command = fmt::format("{} {} > {} 2>&1", kMaster, arguments, log.string());
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// One finished run shared by the tests below (rendering it twice would only cost time).
class ReportRun : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / fmt::format("report_test_{}", ::getpid());
    fs::remove_all(root_);
    fs::create_directories(root_);
    std::ofstream(root_ / "tiny.toml") << kTinyJob;
    status_ = run_master(fmt::format("run {} --out {} --local-workers 2",
                                     (root_ / "tiny.toml").string(), (root_ / "a").string()),
                         root_ / "run.log");
    if (status_ == 0)
      report_ = nlohmann::json::parse(read_text(root_ / "a" / "report.json"), nullptr, false);
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  void SetUp() override {
    ASSERT_EQ(status_, 0) << read_text(root_ / "run.log");
    ASSERT_FALSE(report_.is_discarded());
  }

  // Each is one property; they share one test so that ctest, which runs every test in its own
  // process, renders and charts the run once (matplotlib takes seconds).
  void check_JsonHoldsEveryFigureOfEveryFrame();
  void check_AccuracyIsTheImagesAgainstTheReference();
  void check_MarkdownShowsThePapersTableAndEveryFrame();
  void check_CsvHasOneRowPerFrameUnderItsHeader();
  void check_ChartsAndMapsAreDrawnAsPngAndSvg();
  void check_ContactSheetNamesEveryPanel();
  void check_ReportCommandRebuildsTwoRunsAndPutsThemSideBySide();

  static fs::path root_;
  static int status_;
  static nlohmann::json report_;
};
fs::path ReportRun::root_;
int ReportRun::status_ = -1;
nlohmann::json ReportRun::report_;

void ReportRun::check_JsonHoldsEveryFigureOfEveryFrame() {
  EXPECT_EQ(report_["version"], kReportVersion);
  const auto& variants = report_["variants"];
  ASSERT_EQ(variants.size(), 6u);
  for (const auto& v : variants) {
    SCOPED_TRACE(v["name"].get<std::string>());
    for (const char* key : {"mode", "kernel", "weight", "depth", "spread", "order", "tolerance",
                            "samples", "wall_seconds", "render_seconds", "evaluations", "flags",
                            "timing", "accuracy", "attempts", "far_mean"})
      EXPECT_TRUE(v.contains(key)) << key;
    const auto& t = v["timing"];
    EXPECT_EQ(t["tiles"], 9);  // 48 x 36 in tiles of 16
    EXPECT_LE(t["tile_seconds"]["min"].get<double>(), t["tile_seconds"]["median"].get<double>());
    EXPECT_LE(t["tile_seconds"]["median"].get<double>(), t["tile_seconds"]["max"].get<double>());
    // CPU time is measured (the render threads' clocks), so a loaded machine makes it less than
    // the wall time; one render thread a worker spends at most its wall time, and some CPU.
    EXPECT_GT(t["cpu_seconds"].get<double>(), 0.0);
    EXPECT_LE(t["cpu_seconds"].get<double>(), t["render_seconds"].get<double>() * 1.01 + 1e-4);
    long tiles = 0;
    for (const auto& w : t["workers"]) tiles += w["tiles"].get<long>();
    EXPECT_EQ(tiles, 9);
    EXPECT_GE(t["attempts"].get<long>(), 9);
    const bool reference = v["reference"].get<bool>();
    EXPECT_EQ(v["accuracy"].is_null(), reference);
    EXPECT_EQ(v["compared_with"], reference ? "" : "reference");
  }
  EXPECT_EQ(report_["energy"]["source"], "none") << "a box is not shaded by one constant";
  // The interior leaves out the silhouette: fewer pixels than the point frame textures.
  EXPECT_LT(variants[0]["accuracy"]["interior"]["pixels"].get<long>(),
            variants[0]["evaluations"]["textured_pixels"].get<long>());
  EXPECT_GT(variants[0]["accuracy"]["interior"]["pixels"].get<long>(), 0);
  EXPECT_EQ(variants[0]["evaluations"]["max"], 1);
  EXPECT_EQ(variants[2]["evaluations"]["max"], 27);
  EXPECT_GE(variants[4]["evaluations"]["mean_textured"].get<double>(),
            variants[3]["evaluations"]["mean_textured"].get<double>());
}

void ReportRun::check_AccuracyIsTheImagesAgainstTheReference() {
  const TileBuffer reference = read_exr((root_ / "a" / "reference.exr").string());
  for (const auto& v : report_["variants"]) {
    if (v["reference"].get<bool>()) continue;
    const TileBuffer frame = read_exr((root_ / "a" / v["image"].get<std::string>()).string());
    const FrameAccuracy a = frame_accuracy(frame, reference);
    EXPECT_DOUBLE_EQ(v["accuracy"]["whole"]["rmse"].get<double>(), a.whole.rmse);
    EXPECT_DOUBLE_EQ(v["accuracy"]["far"]["max_abs"].get<double>(), a.far.max_abs);
    EXPECT_DOUBLE_EQ(v["accuracy"]["interior"]["rmse"].get<double>(),
                     frame_accuracy(frame, reference, 16).interior.rmse);
    EXPECT_GT(a.whole.rmse, 0.0) << "no variant renders the reference's pixels";
  }
}

void ReportRun::check_MarkdownShowsThePapersTableAndEveryFrame() {
  const std::string md = read_text(root_ / "a" / "report.md");
  for (const char* text : {"The paper's table", "45 s", "2 min", "6 min", "at least 75",
                           "## Accuracy", "## Energy", "## Workers", "| 20 | 188.6700"})
    EXPECT_NE(md.find(text), std::string::npos) << text;
  for (const auto& v : report_["variants"])
    EXPECT_NE(md.find("| " + v["name"].get<std::string>() + " "), std::string::npos);
}

void ReportRun::check_CsvHasOneRowPerFrameUnderItsHeader() {
  std::istringstream csv(read_text(root_ / "a" / "report.csv"));
  std::string line;
  std::getline(csv, line);
  const auto columns = std::count(line.begin(), line.end(), ',');
  EXPECT_NE(line.find("rmse"), std::string::npos);
  int rows = 0;
  while (std::getline(csv, line)) {
    ++rows;
    EXPECT_EQ(std::count(line.begin(), line.end(), ','), columns) << line;
  }
  EXPECT_EQ(rows, 6);
}

void ReportRun::check_ChartsAndMapsAreDrawnAsPngAndSvg() {
  for (const auto& [chart, svg] : {std::pair{"chart_time", true},
                                   {"chart_tradeoff", true},
                                   {"chart_tiles", true},
                                   {"chart_tolerance", true},
                                   {"evaluation_maps", false},
                                   {"error_maps", false}}) {
    SCOPED_TRACE(chart);
    const std::string png = read_text(root_ / "a" / (std::string(chart) + ".png"));
    ASSERT_GT(png.size(), 8u);
    EXPECT_EQ(png.substr(1, 3), "PNG");
    if (!svg) continue;
    EXPECT_NE(read_text(root_ / "a" / (std::string(chart) + ".svg")).find("<svg"),
              std::string::npos);
  }
  EXPECT_EQ(fs::file_size(root_ / "a" / "maps" / "adaptive-1e-3.evaluations.f32"),
            48u * 36u * sizeof(float));
}

void ReportRun::check_ContactSheetNamesEveryPanel() {
  const fs::path dir = root_ / "a";
  // The C++ sheet: the 5 variants' 48 x 36 previews in ceil(sqrt(5)) = 3 columns, 2 rows, 4-pixel
  // gaps around every cell, a 16-pixel row above every panel for its name (image_test checks the
  // names are drawn).
  EXPECT_EQ(png_size(dir / "contact_sheet.png"),
            std::make_pair(3 * 48 + 4 * 4, 2 * (16 + 36) + 3 * 4));
  // charts.py's sheet: the same grid with a 16-pixel label row above every panel.
  EXPECT_EQ(png_size(dir / "contact_sheet_labelled.png"),
            std::make_pair(3 * 48 + 4 * 4, 2 * (16 + 36) + 3 * 4));
  // Its SVG keeps the labels as text: each variant's name once, the reference's not at all (it is
  // not on the sheet).
  const std::string svg = read_text(dir / "contact_sheet_labelled.svg");
  for (const auto& v : report_["variants"]) {
    const std::string label = fmt::format(">{}</text>", v["name"].get<std::string>());
    EXPECT_EQ(svg.find(label) != std::string::npos, !v["reference"].get<bool>()) << label;
  }
  const std::string md = read_text(dir / "report.md");
  EXPECT_NE(md.find("![contact_sheet_labelled](contact_sheet_labelled.png)"), std::string::npos);
}

void ReportRun::check_ReportCommandRebuildsTwoRunsAndPutsThemSideBySide() {
  fs::remove_all(root_ / "b");
  fs::copy(root_ / "a", root_ / "b", fs::copy_options::recursive);
  fs::remove(root_ / "b" / "report.md");
  fs::remove(root_ / "b" / "chart_time.svg");
  const int status = run_master(fmt::format("report {} {} --out {}", (root_ / "a").string(),
                                            (root_ / "b").string(), (root_ / "side").string()),
                                root_ / "report.log");
  ASSERT_EQ(status, 0) << read_text(root_ / "report.log");
  EXPECT_TRUE(fs::exists(root_ / "b" / "report.md"));
  EXPECT_TRUE(fs::exists(root_ / "b" / "chart_time.svg"));
  const auto rebuilt = nlohmann::json::parse(read_text(root_ / "b" / "report.json"));
  for (std::size_t i = 0; i < rebuilt["variants"].size(); ++i)
    EXPECT_EQ(rebuilt["variants"][i]["accuracy"], report_["variants"][i]["accuracy"]);
  const std::string md = read_text(root_ / "side" / "comparison.md");
  EXPECT_NE(md.find((root_ / "a").string()), std::string::npos);
  EXPECT_NE(md.find((root_ / "b").string()), std::string::npos);
  EXPECT_NE(md.find("| adaptive-1e-3 |"), std::string::npos);
  std::istringstream csv(read_text(root_ / "side" / "comparison.csv"));
  std::string line;
  int rows = -1;
  while (std::getline(csv, line)) ++rows;
  EXPECT_EQ(rows, 12);
  EXPECT_TRUE(fs::exists(root_ / "side" / "comparison_time.png"));
  EXPECT_TRUE(fs::exists(root_ / "side" / "comparison_time.svg"));
}

TEST_F(ReportRun, WritesEveryTableChartAndMapAndRebuildsThemSideBySide) {
  {
    SCOPED_TRACE("report.json holds every figure of every frame");
    check_JsonHoldsEveryFigureOfEveryFrame();
  }
  {
    SCOPED_TRACE("accuracy is the images against the reference");
    check_AccuracyIsTheImagesAgainstTheReference();
  }
  {
    SCOPED_TRACE("report.md shows the paper's table and every frame");
    check_MarkdownShowsThePapersTableAndEveryFrame();
  }
  {
    SCOPED_TRACE("report.csv has one row per frame under its header");
    check_CsvHasOneRowPerFrameUnderItsHeader();
  }
  {
    SCOPED_TRACE("charts and maps are drawn as PNG and SVG");
    check_ChartsAndMapsAreDrawnAsPngAndSvg();
  }
  {
    SCOPED_TRACE("the labelled contact sheet names every panel");
    check_ContactSheetNamesEveryPanel();
  }
  {
    SCOPED_TRACE("`report A B` rebuilds both runs and puts them side by side");
    check_ReportCommandRebuildsTwoRunsAndPutsThemSideBySide();
  }
}

TEST(ReportCommand, RunWithoutChartsWritesTablesAndMapsOnly) {
  const fs::path root =
      fs::temp_directory_path() / fmt::format("report_test_no_charts_{}", ::getpid());
  fs::remove_all(root);
  fs::create_directories(root);
  std::ofstream(root / "tiny.toml") << kTinyJob;
  ASSERT_EQ(run_master(fmt::format("run {} --out {} --local-workers 1 --no-charts",
                                   (root / "tiny.toml").string(), (root / "out").string()),
                       root / "run.log"),
            0)
      << read_text(root / "run.log");
  EXPECT_NE(read_text(root / "out" / "report.md").find("No charts were drawn"), std::string::npos);
  EXPECT_TRUE(fs::exists(root / "out" / "report.csv"));
  EXPECT_TRUE(fs::exists(root / "out" / "maps" / "gauss.error.f32"));
  EXPECT_FALSE(fs::exists(root / "out" / "chart_time.png"));
  // Without charts the sheet is the C++ one, unlabelled (docs/report.md).
  EXPECT_TRUE(fs::exists(root / "out" / "contact_sheet.png"));
  EXPECT_FALSE(fs::exists(root / "out" / "contact_sheet_labelled.png"));
  fs::remove_all(root);
}

// A report.json from another machine (docs/report.md): any member may be missing or of another
// type, and the tables read it as n/a; names are checked by the job parser's rule.
TEST(ReportUntrusted, TablesOfAnyShapeOfReportReadAsNa) {
  const std::vector<nlohmann::ordered_json> shapes = {
      nlohmann::ordered_json::parse(R"({"variants": [{"name": "a"}]})"),
      nlohmann::ordered_json::parse(R"({"variants": [{"name": "a", "timing": 3, "accuracy": [1],
        "evaluations": "x", "flags": {"unresolved": -1e300}, "far_mean": [1]}],
        "job": [], "farm": {"workers": 7}, "energy": {"true_mean": [null]}})"),
      nlohmann::ordered_json::parse(R"({"variants": 5, "job": {"width": 18446744073709551615}})"),
      nlohmann::ordered_json::parse(R"([1, 2, 3])"), nlohmann::ordered_json::parse(R"("text")")};
  for (const auto& report : shapes) {
    const std::string md = report_markdown(report);
    const std::string csv = report_csv(report);
    EXPECT_NE(md.find("# Report"), std::string::npos) << report.dump();
    EXPECT_NE(csv.find("name,reference"), std::string::npos) << report.dump();
  }
  EXPECT_NE(report_markdown(shapes[0]).find("| n/a | n/a | 0 | n/a / n/a / n/a |"),
            std::string::npos)
      << report_markdown(shapes[0]);
}

TEST(ReportUntrusted, NamesAreCheckedAsTheJobParserChecksThem) {
  const auto with_name = [](const std::string& name) {
    return nlohmann::ordered_json{{"variants", {{{"name", name}}}}};
  };
  EXPECT_NO_THROW(check_report(with_name("gauss-box.3"), "r.json"));
  for (const std::string& name :
       std::vector<std::string>{"../../../X", "a/b", ".hidden", "", "contact_sheet", "chart_time",
                                "error_maps", std::string(65, 'a')})
    EXPECT_THROW(check_report(with_name(name), "r.json"), std::runtime_error) << name;
  EXPECT_THROW(check_report(nlohmann::ordered_json::parse(R"({"variants": [3]})"), "r.json"),
               std::runtime_error);
  EXPECT_THROW(check_report(nlohmann::ordered_json::parse(
                                R"({"variants": [{"name": "a", "image": "../a.exr"}]})"),
                            "r.json"),
               std::runtime_error);
  EXPECT_THROW(check_report(nlohmann::ordered_json::parse("[]"), "r.json"), std::runtime_error);
}

TEST(ReportCommand, RefusesAFolderWithoutAReport) {
  const fs::path empty =
      fs::temp_directory_path() / fmt::format("report_test_empty_{}", ::getpid());
  fs::create_directories(empty);
  EXPECT_EQ(run_master(fmt::format("report {}", empty.string()), empty / "e.log"), 1);
  fs::remove_all(empty);
}

}  // namespace
}  // namespace solidfarm
