// The job file: the issue's example reads as it states, absent keys take the documented defaults,
// and every malformed file of tests/jobs/ fails at the line:col its first line states.
#include "core/job/job.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace solidfarm {
namespace {

namespace fs = std::filesystem;

const fs::path kSourceDir = SOLIDFARM_SOURCE_DIR;
const fs::path kCorpus = kSourceDir / "tests" / "jobs";

std::string read_text(const fs::path& path) {
  std::ifstream file(path, std::ios::binary);
  std::ostringstream text;
  text << file.rdbuf();
  return text.str();
}

std::vector<fs::path> corpus(std::string_view prefix) {
  std::vector<fs::path> files;
  if (!fs::is_directory(kCorpus)) return files;
  for (const auto& entry : fs::directory_iterator(kCorpus)) {
    std::string name = entry.path().filename().string();
    if (name.starts_with(prefix) && entry.path().extension() == ".toml") {
      files.push_back(entry.path());
    }
  }
  std::sort(files.begin(), files.end());
  return files;
}

/// The message of the JobError that `text` raises, or a test failure.
JobError error_of(std::string_view text, std::string_view path = "test.toml") {
  try {
    parse_job(text, path);
  } catch (const JobError& error) {
    return error;
  }
  ADD_FAILURE() << "no JobError for:\n" << text;
  return JobError(std::string(path), 0, 0, "none");
}

// The issue's example, verbatim.
constexpr std::string_view kIssueExample = R"([job]
name = "figure8"          # the output folder's name
width = 320               # defaults 320 x 240, as in the paper
height = 240
tile = 32                 # tile edge in pixels

[camera]                  # pinhole, in the paper's terms
eye = [4.0, 3.0, 5.0]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
view = [0.8, 0.6]         # view_x, view_y: the window on the image plane
distance = 1.0            # d, eye to image plane

[light]                   # one light and a flat ambient term: the paper's pictures need no more
direction = [-1.0, -2.0, -1.5]
ambient = 0.25

[texture.stone]
kind = "marble"           # noise | turbulence | marble | shells | bands
scale = 1.0
octaves = 8

[[object]]
shape = "box"             # plane | sphere | box
center = [0.0, 0.0, 0.0]
size = [2.0, 2.0, 2.0]
texture = "stone"

[[variant]]               # one image per variant
name = "box-spread1-gauss"
mode = "gauss"            # point | clamp | gauss | adaptive | supersample | octave
kernel = "surface"        # surface (K_surf) | ray (K_ray)
weight = "box"            # box | bartlett | gaussian
depth = 0.01
spread = 1.0
order = 3                 # gauss
tolerance = 1e-3          # adaptive
samples = 4               # supersample: samples x samples a pixel

[reference]               # optional: the variant every other is measured against
mode = "supersample"
samples = 32
)";

// The smallest job there is: one textured object, one variant.
constexpr std::string_view kMinimal = R"([texture.stone]
kind = "marble"

[[object]]
texture = "stone"

[[variant]]
name = "point"
)";

void expect_issue_example(const Job& job) {
  EXPECT_EQ(job.name, "figure8");
  EXPECT_EQ(job.width, 320);
  EXPECT_EQ(job.height, 240);
  EXPECT_EQ(job.tile, 32);

  EXPECT_EQ(job.camera.eye, (Vec3{4.0, 3.0, 5.0}));
  EXPECT_EQ(job.camera.look_at, (Vec3{0.0, 0.0, 0.0}));
  EXPECT_EQ(job.camera.up, (Vec3{0.0, 1.0, 0.0}));
  EXPECT_EQ(job.camera.view_x, 0.8);
  EXPECT_EQ(job.camera.view_y, 0.6);
  EXPECT_EQ(job.camera.distance, 1.0);

  EXPECT_EQ(job.light.direction, (Vec3{-1.0, -2.0, -1.5}));
  EXPECT_EQ(job.light.ambient, 0.25);

  ASSERT_EQ(job.textures.size(), 1u);
  EXPECT_EQ(job.textures[0].name, "stone");
  EXPECT_EQ(job.textures[0].params.kind, TextureKind::marble);
  EXPECT_EQ(job.textures[0].params.scale, 1.0);
  EXPECT_EQ(job.textures[0].params.octaves, 8);

  ASSERT_EQ(job.objects.size(), 1u);
  EXPECT_EQ(job.objects[0].shape, Shape::box);
  EXPECT_EQ(job.objects[0].center, (Vec3{0.0, 0.0, 0.0}));
  EXPECT_EQ(job.objects[0].size, (Vec3{2.0, 2.0, 2.0}));
  EXPECT_EQ(job.objects[0].texture, 0);

  ASSERT_EQ(job.variants.size(), 1u);
  const VariantParams& variant = job.variants[0];
  EXPECT_EQ(variant.name, "box-spread1-gauss");
  EXPECT_EQ(variant.mode, Mode::gauss);
  EXPECT_EQ(variant.kernel, KernelKind::surface);
  EXPECT_EQ(variant.weight, Weight::box);
  EXPECT_EQ(variant.depth, 0.01);
  EXPECT_EQ(variant.spread, 1.0);
  EXPECT_EQ(variant.gauss.order, 3);
  EXPECT_EQ(variant.adaptive.tolerance, 1e-3);
  EXPECT_EQ(variant.samples, 4);
  EXPECT_FALSE(variant.camera.has_value());

  ASSERT_TRUE(job.reference.has_value());
  EXPECT_EQ(job.reference->name, "reference");
  EXPECT_EQ(job.reference->mode, Mode::supersample);
  EXPECT_EQ(job.reference->samples, 32);
  EXPECT_FALSE(job.kernel_view.enabled);
}

TEST(Job, IssueExampleParsesToTheValuesItStates) {
  expect_issue_example(parse_job(kIssueExample, "figure8.toml"));
}

TEST(Job, DocumentedExampleIsTheIssueExample) {
  std::string docs = read_text(kSourceDir / "docs" / "jobs.md");
  auto begin = docs.find("```toml\n");
  ASSERT_NE(begin, std::string::npos) << "docs/jobs.md has no ```toml example";
  begin += 8;
  auto end = docs.find("```", begin);
  ASSERT_NE(end, std::string::npos);
  expect_issue_example(parse_job(docs.substr(begin, end - begin), "docs/jobs.md"));
}

TEST(Job, AbsentKeysTakeTheDefaults) {
  Job job = parse_job(kMinimal, "minimal.toml");
  EXPECT_EQ(job.name, "job");
  EXPECT_EQ(job.width, 320);
  EXPECT_EQ(job.height, 240);
  EXPECT_EQ(job.tile, 32);

  CameraParams camera;
  EXPECT_EQ(job.camera.eye, (Vec3{4.0, 3.0, 5.0}));
  EXPECT_EQ(job.camera.eye, camera.eye);
  EXPECT_EQ(job.camera.look_at, camera.look_at);
  EXPECT_EQ(job.camera.up, camera.up);
  EXPECT_EQ(job.camera.view_x, 0.8);
  EXPECT_EQ(job.camera.view_y, 0.6);
  EXPECT_EQ(job.camera.distance, 1.0);

  LightParams light;
  EXPECT_EQ(job.light.direction, light.direction);
  EXPECT_EQ(job.light.ambient, 0.25);
  EXPECT_EQ(job.light.background, (Rgb{0.0, 0.0, 0.0}));

  TextureParams texture;
  EXPECT_EQ(job.textures[0].params.scale, texture.scale);
  EXPECT_EQ(job.textures[0].params.offset, texture.offset);
  EXPECT_EQ(job.textures[0].params.octaves, 8);
  EXPECT_EQ(job.textures[0].params.frequency, texture.frequency);
  EXPECT_EQ(job.textures[0].params.amplitude, texture.amplitude);
  EXPECT_EQ(job.textures[0].params.high_frequency, texture.high_frequency);

  ObjectParams object;
  EXPECT_EQ(job.objects[0].shape, Shape::sphere);
  EXPECT_EQ(job.objects[0].center, object.center);
  EXPECT_EQ(job.objects[0].radius, object.radius);
  EXPECT_EQ(job.objects[0].rotation, object.rotation);

  VariantParams variant;
  const VariantParams& parsed = job.variants[0];
  EXPECT_EQ(parsed.mode, Mode::point);
  EXPECT_EQ(parsed.kernel, KernelKind::surface);
  EXPECT_EQ(parsed.weight, Weight::box);
  EXPECT_EQ(parsed.depth, variant.depth);
  EXPECT_EQ(parsed.spread, variant.spread);
  EXPECT_EQ(parsed.gauss.order, 3);
  EXPECT_EQ(parsed.gauss.split_kink, false);
  EXPECT_EQ(parsed.adaptive.tolerance, variant.adaptive.tolerance);
  EXPECT_EQ(parsed.adaptive.max_depth, variant.adaptive.max_depth);
  EXPECT_EQ(parsed.adaptive.budget, variant.adaptive.budget);
  EXPECT_EQ(parsed.adaptive.rule, AdaptiveRule::genz_malik) << "the resolving rule by default";
  EXPECT_EQ(parsed.samples, 4);
  EXPECT_EQ(parsed.clamp.fade, false);
  EXPECT_EQ(parsed.clamp.compensation, Compensation::none);

  EXPECT_FALSE(job.reference.has_value());
  EXPECT_FALSE(job.kernel_view.enabled);
}

TEST(Job, KeepsItsSourceAndPath) {
  Job job = parse_job(kMinimal, "jobs/minimal.toml");
  EXPECT_EQ(job.source, kMinimal);
  EXPECT_EQ(job.path, "jobs/minimal.toml");
}

TEST(Job, ObjectsAndVariantsRememberTheLineOfTheirTable) {
  Job job = parse_job(std::string(kMinimal) +
                          "\n[[object]]\ntexture = \"stone\"\n\n[[variant]]\n"
                          "name = \"second\"\n",
                      "lines.toml");
  ASSERT_EQ(job.objects.size(), 2u);
  ASSERT_EQ(job.variants.size(), 2u);
  EXPECT_EQ(job.objects[0].line, 4);
  EXPECT_EQ(job.variants[0].line, 7);
  EXPECT_EQ(job.objects[1].line, 10);
  EXPECT_EQ(job.variants[1].line, 13);
}

TEST(Job, TexturesKeepFileOrderAndObjectsIndexThem) {
  Job job = parse_job(R"([texture.zebra]
kind = "bands"
[texture.apple]
kind = "shells"
[[object]]
texture = "apple"
[[object]]
texture = "zebra"
[[variant]]
name = "v"
)",
                      "order.toml");
  ASSERT_EQ(job.textures.size(), 2u);
  EXPECT_EQ(job.textures[0].name, "zebra");
  EXPECT_EQ(job.textures[1].name, "apple");
  EXPECT_EQ(job.textures[1].params.kind, TextureKind::shells);
  EXPECT_EQ(job.objects[0].texture, 1);
  EXPECT_EQ(job.objects[1].texture, 0);
}

TEST(Job, IntegerIsFineWhereAFloatIsWanted) {
  Job job =
      parse_job(std::string(kMinimal) + "[camera]\ndistance = 2\neye = [4, 3, 5]\n", "int.toml");
  EXPECT_EQ(job.camera.distance, 2.0);
  EXPECT_EQ(job.camera.eye, (Vec3{4.0, 3.0, 5.0}));
}

TEST(Job, FloatIsAnErrorWhereAnIntegerIsWanted) {
  JobError error = error_of("[job]\ntile = 32.0\n" + std::string(kMinimal));
  EXPECT_EQ(error.line(), 2);
  EXPECT_EQ(error.column(), 8);
  EXPECT_NE(std::string(error.what()).find("tile must be an integer"), std::string::npos);
}

TEST(Job, VariantCameraStartsFromTheJobCamera) {
  Job job = parse_job(std::string(kMinimal) +
                          "[variant.camera]\neye = [0.0, 8.0, 6.0]\n\n"
                          "[camera]\nlook_at = [1.0, 0.0, 0.0]\ndistance = 2.0\n",
                      "camera.toml");
  ASSERT_TRUE(job.variants[0].camera.has_value());
  const CameraParams& own = *job.variants[0].camera;
  EXPECT_EQ(own.eye, (Vec3{0.0, 8.0, 6.0}));
  EXPECT_EQ(own.look_at, (Vec3{1.0, 0.0, 0.0}));
  EXPECT_EQ(own.distance, 2.0);
  EXPECT_EQ(own.view_x, job.camera.view_x);
  EXPECT_EQ(job.camera.eye, (Vec3{4.0, 3.0, 5.0}));
}

TEST(Job, VariantCameraIsCheckedAgainstItsInheritedValues) {
  // The variant's eye alone lands on the job's look_at: the error points at that eye.
  JobError error = error_of(std::string(kMinimal) + "[variant.camera]\neye = [0, 0, 0]\n");
  EXPECT_EQ(error.line(), 10);
  EXPECT_EQ(error.column(), 7);
  EXPECT_NE(std::string(error.what()).find("eye and look_at must differ"), std::string::npos);
}

TEST(Job, KernelViewReadsFigure6) {
  Job job = parse_job(std::string(kMinimal) +
                          "[kernel_view]\nwidth = 30\nheight = 20\ndepth = 0.05\nspread = 2\n"
                          "object = 0\nshrink = 0.8\n",
                      "figure6.toml");
  EXPECT_TRUE(job.kernel_view.enabled);
  EXPECT_EQ(job.kernel_view.width, 30);
  EXPECT_EQ(job.kernel_view.height, 20);
  EXPECT_EQ(job.kernel_view.depth, 0.05);
  EXPECT_EQ(job.kernel_view.spread, 2.0);
  EXPECT_EQ(job.kernel_view.object, 0);
  EXPECT_EQ(job.kernel_view.shrink, 0.8);
}

TEST(Job, UnknownKeyNamesTheKeysThatAreAllowed) {
  JobError error = error_of("[light]\ncolour = [1, 1, 1]\n" + std::string(kMinimal));
  std::string message = error.what();
  EXPECT_EQ(error.line(), 2);
  EXPECT_EQ(error.column(), 1);
  EXPECT_NE(message.find("\"colour\""), std::string::npos) << message;
  EXPECT_NE(message.find("direction, ambient, background"), std::string::npos) << message;
}

TEST(Job, MissingTextureListsTheOnesThatExist) {
  JobError error = error_of(R"([texture.stone]
[texture.wood]
kind = "bands"
[[object]]
texture = "iron"
[[variant]]
name = "v"
)");
  std::string message = error.what();
  EXPECT_NE(message.find("\"stone\", \"wood\""), std::string::npos) << message;
}

TEST(Job, EveryPrefixOfAJobParsesOrFailsWithAJobError) {
  // A file cut short anywhere, as an interrupted copy leaves it: never a crash, never another
  // exception, and every error carries a position.
  for (std::size_t size = 0; size <= kIssueExample.size(); ++size) {
    std::string_view prefix = kIssueExample.substr(0, size);
    try {
      parse_job(prefix, "cut.toml");
    } catch (const JobError& error) {
      ASSERT_GE(error.line(), 1) << "prefix of " << size << " bytes: " << error.what();
      ASSERT_EQ(std::string(error.what()).rfind("cut.toml:", 0), 0u) << error.what();
    }
  }
}

TEST(Job, UnreadableFileIsAJobErrorWithoutPosition) {
  std::string path = (kCorpus / "no-such-job.toml").string();
  try {
    load_job(path);
    FAIL() << "loaded a file that does not exist";
  } catch (const JobError& error) {
    EXPECT_EQ(error.line(), 0);
    EXPECT_EQ(std::string(error.what()).rfind(path + ": ", 0), 0u) << error.what();
  }
}

TEST(JobNames, RoundTripThroughTheirNames) {
  for (auto kind : {TextureKind::noise, TextureKind::turbulence, TextureKind::marble,
                    TextureKind::shells, TextureKind::bands}) {
    TextureKind back{};
    ASSERT_TRUE(parse_texture_kind(to_string(kind), back));
    EXPECT_EQ(back, kind);
  }
  for (auto compensation : {Compensation::none, Compensation::mean, Compensation::scale}) {
    Compensation back{};
    ASSERT_TRUE(parse_compensation(to_string(compensation), back));
    EXPECT_EQ(back, compensation);
  }
  for (auto weight : {Weight::box, Weight::bartlett, Weight::gaussian}) {
    Weight back{};
    ASSERT_TRUE(parse_weight(to_string(weight), back));
    EXPECT_EQ(back, weight);
  }
  for (auto mode : {Mode::point, Mode::clamp, Mode::gauss, Mode::adaptive, Mode::supersample,
                    Mode::octave}) {
    Mode back{};
    ASSERT_TRUE(parse_mode(to_string(mode), back));
    EXPECT_EQ(back, mode);
  }
  for (auto kernel : {KernelKind::surface, KernelKind::ray, KernelKind::pixel}) {
    KernelKind back{};
    ASSERT_TRUE(parse_kernel(to_string(kernel), back));
    EXPECT_EQ(back, kernel);
  }
  for (auto shape : {Shape::plane, Shape::sphere, Shape::box}) {
    Shape back{};
    ASSERT_TRUE(parse_shape(to_string(shape), back));
    EXPECT_EQ(back, shape);
  }
}

TEST(JobNames, UnknownNamesAreRejected) {
  TextureKind kind{};
  Compensation compensation{};
  Weight weight{};
  Mode mode{};
  KernelKind kernel{};
  Shape shape{};
  EXPECT_FALSE(parse_texture_kind("Marble", kind));
  EXPECT_FALSE(parse_compensation("", compensation));
  EXPECT_FALSE(parse_weight("tent", weight));
  EXPECT_FALSE(parse_mode("gaus", mode));
  EXPECT_FALSE(parse_kernel("volume", kernel));
  EXPECT_FALSE(parse_shape("cube", shape));
  EXPECT_EQ(to_string(Mode::supersample), "supersample");
  EXPECT_EQ(to_string(KernelKind::ray), "ray");
  EXPECT_EQ(to_string(KernelKind::pixel), "pixel");
}

// ---------------------------------------------------------------------------------------------
// The corpus of tests/jobs/: bad-*.toml state "# expect: LINE:COL fragment" on their first line.

struct Expectation {
  int line = 0, column = 0;
  std::string fragment;
};

bool read_expectation(const std::string& text, Expectation& expectation) {
  static const std::regex pattern(R"(^# expect: (\d+):(\d+) (.+)\n)");
  std::smatch match;
  if (!std::regex_search(text, match, pattern)) return false;
  expectation.line = std::stoi(match[1]);
  expectation.column = std::stoi(match[2]);
  expectation.fragment = match[3];
  return true;
}

std::string test_name(const fs::path& path) {
  std::string name = path.stem().string();
  std::replace_if(
      name.begin(), name.end(), [](char c) { return !std::isalnum(c); }, '_');
  return name;
}

class MalformedJob : public testing::TestWithParam<fs::path> {};

TEST_P(MalformedJob, FailsAtTheStatedLineAndColumn) {
  std::string path = GetParam().string();
  std::string text = read_text(GetParam());
  Expectation expected;
  ASSERT_TRUE(read_expectation(text, expected)) << path << " lacks its '# expect: L:C ...' line";
  try {
    load_job(path);
    FAIL() << path << " loaded without an error";
  } catch (const JobError& error) {
    std::string message = error.what();
    std::string position =
        path + ":" + std::to_string(expected.line) + ":" + std::to_string(expected.column) + ": ";
    EXPECT_EQ(message.rfind(position, 0), 0u) << "expected " << position << "\n got " << message;
    EXPECT_EQ(error.line(), expected.line);
    EXPECT_EQ(error.column(), expected.column);
    EXPECT_NE(message.find(expected.fragment), std::string::npos)
        << "expected the fragment: " << expected.fragment << "\n got " << message;
  }
}

INSTANTIATE_TEST_SUITE_P(Corpus, MalformedJob, testing::ValuesIn(corpus("bad-")),
                         [](const auto& param_info) { return test_name(param_info.param); });

TEST(JobCorpus, HoldsAtLeastThirtyMalformedFiles) {
  EXPECT_GE(corpus("bad-").size(), 30u);
}

TEST(Job, AdaptiveRuleKeyNamesTheRule) {
  for (const auto& [name, rule] : {std::pair{"genz-malik", AdaptiveRule::genz_malik},
                                   std::pair{"paper", AdaptiveRule::paper}}) {
    const Job job = parse_job(std::string(kMinimal) + "mode = \"adaptive\"\nrule = \"" + name +
                                  "\"\n",
                              "rule.toml");
    EXPECT_EQ(job.variants[0].adaptive.rule, rule) << name;
    AdaptiveRule back;
    ASSERT_TRUE(parse_adaptive_rule(to_string(rule), back));
    EXPECT_EQ(back, rule);
  }
}

TEST(JobCorpus, ValidFilesParse) {
  auto files = corpus("good-");
  EXPECT_GE(files.size(), 3u);
  for (const auto& file : files) {
    EXPECT_NO_THROW(load_job(file.string())) << file;
  }
}

TEST(JobCorpus, EveryKeyOfTheFullJobIsDocumented) {
  // good-every-key.toml gives every key the parser takes; docs/jobs.md must name each one.
  std::string docs = read_text(kSourceDir / "docs" / "jobs.md");
  std::string full = read_text(kCorpus / "good-every-key.toml");
  ASSERT_FALSE(full.empty());
  static const std::regex key_line(R"(^([a-z_]+) =)", std::regex::multiline);
  std::set<std::string> keys;
  for (std::sregex_iterator it(full.begin(), full.end(), key_line), end; it != end; ++it) {
    keys.insert((*it)[1]);
  }
  EXPECT_GE(keys.size(), 40u);
  for (const auto& key : keys) {
    EXPECT_NE(docs.find("`" + key + "`"), std::string::npos) << key << " is not in docs/jobs.md";
  }
}

TEST(JobCorpus, ProjectJobsParse) {
  // The figure jobs of jobs/: every one must load (none is fine).
  fs::path jobs = kSourceDir / "jobs";
  if (!fs::is_directory(jobs)) return;
  for (const auto& entry : fs::directory_iterator(jobs)) {
    if (entry.path().extension() != ".toml") continue;
    EXPECT_NO_THROW({
      try {
        load_job(entry.path().string());
      } catch (const JobError& error) {
        ADD_FAILURE() << error.what();
        throw;
      }
    }) << entry.path();
  }
}

}  // namespace
}  // namespace solidfarm
