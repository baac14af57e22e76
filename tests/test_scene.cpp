// Scene files: defaults, examples, round trip through the resolved dump,
// overrides, the psi -> grain G derivation, and a table of bad scenes whose
// errors must name the file, line, dotted key and the allowed range.
#include "harness/scene/scene.hpp"
#include "harness/scene/scene_schema.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

namespace fs = std::filesystem;
using perigrain::Scene;
using perigrain::SceneError;

namespace {

std::string readFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

fs::path examplesDir() { return fs::path(PERIGRAIN_SOURCE_DIR) / "examples"; }

// One fresh directory per test, so parallel ctest runs never share files.
class SceneTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = std::string(info->test_suite_name()) + "_" + info->name();
    for (char& c : name)
      if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
    dir_ = fs::temp_directory_path() / ("perigrain_scene_" + name + "_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  fs::path write(const std::string& name, const std::string& text) {
    const fs::path p = dir_ / name;
    fs::create_directories(p.parent_path());
    std::ofstream(p, std::ios::binary) << text;
    return p;
  }
  fs::path dir_;
};

// Scenes equal in every field; source names where they came from, so it may differ.
void expectSameScene(Scene a, const Scene& b) {
  a.source = b.source;
  EXPECT_TRUE(a == b);
  // Field by field too, so a failure says which one.
  EXPECT_EQ(a.sample.width, b.sample.width);
  EXPECT_EQ(a.sample.height, b.sample.height);
  EXPECT_EQ(a.sample.nodes_per_diameter, b.sample.nodes_per_diameter);
  EXPECT_EQ(a.sample.horizon, b.sample.horizon);
  EXPECT_EQ(a.sample.notch_length, b.sample.notch_length);
  EXPECT_EQ(a.sample.grains.phi, b.sample.grains.phi);
  EXPECT_EQ(a.sample.grains.seed, b.sample.grains.seed);
  EXPECT_EQ(a.sample.grains.packing, b.sample.grains.packing);
  EXPECT_EQ(a.sample.grains.dispersion, b.sample.grains.dispersion);
  EXPECT_EQ(a.materials.psi, b.materials.psi);
  EXPECT_TRUE(a.materials.matrix == b.materials.matrix);
  EXPECT_TRUE(a.materials.grain == b.materials.grain);
  EXPECT_EQ(a.materials.grain.G, b.materials.grain.G);
  EXPECT_TRUE(a.materials.interface == b.materials.interface);
  EXPECT_TRUE(a.materials.inter_grain == b.materials.inter_grain);
  EXPECT_EQ(a.loading.strain_rate, b.loading.strain_rate);
  EXPECT_EQ(a.loading.max_strain, b.loading.max_strain);
  EXPECT_TRUE(a.solver == b.solver);
  EXPECT_TRUE(a.output == b.output);
}

TEST_F(SceneTest, DefaultHasTheDocumentedValues) {
  const Scene s = perigrain::defaultScene();
  EXPECT_EQ(s.source, "<default>");
  EXPECT_EQ(s.sample.width, 8.0);
  EXPECT_EQ(s.sample.height, 8.0);
  EXPECT_EQ(s.sample.nodes_per_diameter, 16);
  EXPECT_EQ(s.sample.horizon, 3.0);
  EXPECT_EQ(s.sample.notch_length, 1.0);
  EXPECT_EQ(s.sample.grains.phi, 0.5);
  EXPECT_EQ(s.sample.grains.seed, 1u);
  EXPECT_EQ(s.sample.grains.packing, "");
  ASSERT_TRUE(s.materials.psi.has_value());
  EXPECT_EQ(*s.materials.psi, 0.25);
  EXPECT_DOUBLE_EQ(s.materials.grain.G, 0.0625 * 1e-6);  // psi^2 Gm with equal moduli, Gm = 1e-6
  EXPECT_FALSE(s.materials.interface.E.has_value());
  EXPECT_EQ(s.solver.method, "snapback");
  EXPECT_EQ(s.solver.layout, "stencil");
  // An empty scene gives the same values: the embedded text agrees with the struct defaults.
  expectSameScene(perigrain::parseScene("", "<empty>"), s);
}

TEST_F(SceneTest, DefaultRoundTripsThroughResolvedToml) {
  const Scene s = perigrain::defaultScene();
  const std::string resolved = perigrain::resolvedSceneToml(s);
  EXPECT_EQ(resolved.rfind("# PeriGrain resolved scene", 0), 0u) << resolved;
  EXPECT_NE(resolved.find("derived from materials.psi"), std::string::npos) << resolved;
  expectSameScene(perigrain::parseScene(resolved, "<resolved>"), s);
}

TEST_F(SceneTest, NonDefaultSceneRoundTrips) {
  write("packs/p.txt", "0 0 0.5\n");
  const fs::path scene = write("scene.toml", R"(
[sample]
width = 12.5
height = 7
nodes_per_diameter = 23
horizon = 4.1
notch_length = 0.3
[sample.grains]
phi = 0.3000000000000001
seed = 123456789012
packing = "packs/p.txt"
dispersion = 0
[materials.matrix]
E = 2.5
G = 0.1
density = 3
[materials.grain]
E = 7
G = 1e-7
density = 2.2
[materials.interface]
G = 0.25
[materials.inter_grain]
E = 1e20
[loading]
strain_rate = 3.3e-5
max_strain = 1
[solver]
method = "event"
kappa_fraction = 0.123
damping = 0
dt_factor = 1.5
force_dt = true
max_steps = 9000000000
accuracy = "fine"
layout = "csr"
[output]
snapshots = 0
history_every = 7
)");
  const Scene s = perigrain::loadScene(scene.string());
  EXPECT_FALSE(s.materials.psi.has_value());
  EXPECT_EQ(s.materials.grain.G, 1e-7);
  EXPECT_EQ(s.sample.grains.seed, 123456789012u);
  EXPECT_EQ(s.solver.max_steps, 9000000000);
  EXPECT_EQ(s.sample.grains.packing, (dir_ / "packs/p.txt").lexically_normal().string());
  const std::string resolved = perigrain::resolvedSceneToml(s);
  expectSameScene(perigrain::parseScene(resolved, "<resolved>"), s);
  // The resolved text no longer depends on where it is read from.
  const fs::path elsewhere = write("other/dir/resolved.toml", resolved);
  expectSameScene(perigrain::loadScene(elsewhere.string()), s);
}

TEST_F(SceneTest, ExampleFilesParse) {
  const std::string default_text = readFile(examplesDir() / "default.toml");
  EXPECT_EQ(default_text, perigrain::embeddedDefaultSceneText())
      << "the embedded default is examples/default.toml as configured";
  expectSameScene(perigrain::loadScene((examplesDir() / "default.toml").string()), perigrain::defaultScene());

  const Scene paper = perigrain::loadScene((examplesDir() / "paper_phi05_psi025.toml").string());
  EXPECT_EQ(paper.sample.nodes_per_diameter, 50);
  const double nodes = paper.sample.width * paper.sample.height * 50.0 * 50.0;
  EXPECT_GT(nodes, 450000.0);
  EXPECT_LT(nodes, 550000.0);
  EXPECT_EQ(paper.sample.grains.phi, 0.5);
  EXPECT_EQ(paper.materials.psi, 0.25);

  const Scene hard = perigrain::loadScene((examplesDir() / "hard_grains_psi4.toml").string());
  EXPECT_EQ(hard.materials.psi, 4.0);
  EXPECT_DOUBLE_EQ(hard.materials.grain.G, 16.0 * 1e-6);

  int count = 0;
  for (const auto& entry : fs::directory_iterator(examplesDir()))
    if (entry.path().extension() == ".toml") {
      ++count;
      EXPECT_NO_THROW(perigrain::loadScene(entry.path().string())) << entry.path();
    }
  EXPECT_GE(count, 3);
}

TEST_F(SceneTest, OverridesBeatFileValues) {
  const fs::path p = write("s.toml", "[sample.grains]\nphi = 0.4\nseed = 5\n[solver]\nmethod = \"snapback\"\n");
  const Scene s = perigrain::loadScene(
      p.string(), {"sample.grains.phi=0.3", "solver.method=event", "solver.layout=\"mask\"",
                   " sample.width = 10 ", "solver.force_dt=true", "solver.dt_factor=1.9", "sample.grains.seed=6",
                   "sample.grains.seed=7"});
  EXPECT_EQ(s.sample.grains.phi, 0.3);
  EXPECT_EQ(s.solver.method, "event");
  EXPECT_EQ(s.solver.layout, "mask");
  EXPECT_EQ(s.sample.width, 10.0);
  EXPECT_TRUE(s.solver.force_dt);
  EXPECT_EQ(s.solver.dt_factor, 1.9);
  EXPECT_EQ(s.sample.grains.seed, 7u);  // the later override wins
  EXPECT_EQ(perigrain::loadScene(p.string()).sample.grains.phi, 0.4);
  EXPECT_EQ(perigrain::defaultScene({"output.snapshots=3"}).output.snapshots, 3);
}

TEST_F(SceneTest, BoundaryValuesAreAccepted) {
  const Scene s = perigrain::parseScene(R"(
[sample]
width = 1000
height = 0.001
nodes_per_diameter = 4
horizon = 1
notch_length = 0
[sample.grains]
phi = 0.899
seed = 0
dispersion = 0
[materials]
psi = 100
[loading]
max_strain = 1
[solver]
kappa_fraction = 1
damping = 0
dt_factor = 1
max_steps = 1
[output]
snapshots = 10000
history_every = 1
)", "<t>");
  EXPECT_EQ(s.sample.width, 1000.0);
  EXPECT_EQ(s.sample.nodes_per_diameter, 4);
  EXPECT_EQ(s.materials.psi, 100.0);
  EXPECT_EQ(s.solver.dt_factor, 1.0);
  EXPECT_EQ(s.output.snapshots, 10000);
  const Scene t = perigrain::parseScene(
      "[sample]\nnodes_per_diameter = 400\nhorizon = 8\n[solver]\nforce_dt = true\ndt_factor = 2\n", "<t>");
  EXPECT_EQ(t.sample.nodes_per_diameter, 400);
  EXPECT_EQ(t.sample.horizon, 8.0);
  EXPECT_EQ(t.solver.dt_factor, 2.0);
}

TEST_F(SceneTest, OverrideOfPsiOrGrainGReplacesTheFileOne) {
  const fs::path with_g = write("g.toml", "[materials.grain]\nG = 3.0\n");
  const Scene a = perigrain::loadScene(with_g.string(), {"materials.psi=2"});
  EXPECT_EQ(a.materials.psi, 2.0);
  EXPECT_DOUBLE_EQ(a.materials.grain.G, 4.0 * 1e-6);  // psi^2 Gm, default Gm = 1e-6
  const Scene b = perigrain::defaultScene({"materials.grain.G=5"});
  EXPECT_FALSE(b.materials.psi.has_value());
  EXPECT_EQ(b.materials.grain.G, 5.0);
}

TEST_F(SceneTest, OverridePackingIsRelativeToCwd) {
  // A path typed on the command line is relative to where it was typed, not to
  // the scene file (here in another directory).
  write("sub/p.txt", "x\n");
  const fs::path scene = write("elsewhere/scene.toml", "[sample]\nwidth = 8.0\n");
  const fs::path old = fs::current_path();
  fs::current_path(dir_);
  Scene s, d;
  EXPECT_NO_THROW(s = perigrain::loadScene(scene.string(), {"sample.grains.packing=sub/p.txt"}));
  EXPECT_NO_THROW(d = perigrain::defaultScene({"sample.grains.packing=sub/p.txt"}));
  fs::current_path(old);
  EXPECT_EQ(s.sample.grains.packing, (dir_ / "sub/p.txt").string());
  EXPECT_EQ(d.sample.grains.packing, (dir_ / "sub/p.txt").string());
}

TEST_F(SceneTest, PackingIsRelativeToTheSceneFile) {
  write("a/b/pack.txt", "x\n");
  const fs::path p = write("a/b/scene.toml", "[sample.grains]\npacking = \"pack.txt\"\n");
  EXPECT_EQ(perigrain::loadScene(p.string()).sample.grains.packing, (dir_ / "a/b/pack.txt").string());
  // The same text read from another directory does not find it.
  const fs::path q = write("c/scene.toml", "[sample.grains]\npacking = \"pack.txt\"\n");
  EXPECT_THROW(perigrain::loadScene(q.string()), SceneError);
}

TEST_F(SceneTest, PsiDerivesGrainG) {
  const Scene s = perigrain::parseScene(
      "[materials]\npsi = 2.0\n[materials.matrix]\nE = 2.0\nG = 3.0\n[materials.grain]\nE = 4.0\n", "<t>");
  // Kg = psi Km: sqrt(Eg Gg) = 2 sqrt(2 * 3)  =>  Gg = 4 * 6 / 4.
  EXPECT_EQ(s.materials.grain.G, 6.0);
  EXPECT_NEAR(std::sqrt(s.materials.grain.E * s.materials.grain.G),
              2.0 * std::sqrt(s.materials.matrix.E * s.materials.matrix.G), 1e-12);
  // Explicit grain G without psi: taken as given, psi empty.
  const Scene t = perigrain::parseScene("[materials.grain]\nG = 0.7\n", "<t>");
  EXPECT_FALSE(t.materials.psi.has_value());
  EXPECT_EQ(t.materials.grain.G, 0.7);
  const std::string resolved = perigrain::resolvedSceneToml(t);
  EXPECT_NE(resolved.find("psi not set"), std::string::npos) << resolved;
  // Integers are numbers.
  EXPECT_DOUBLE_EQ(perigrain::parseScene("[materials]\npsi = 3\n", "<t>").materials.grain.G, 9.0 * 1e-6);
}

TEST_F(SceneTest, MissingFileIsASceneError) {
  const std::string missing = (dir_ / "nope.toml").string();
  try {
    perigrain::loadScene(missing);
    FAIL() << "no error";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.source, missing);
    EXPECT_NE(std::string(e.what()).find("does not exist"), std::string::npos) << e.what();
  }
  EXPECT_THROW(perigrain::loadScene(dir_.string()), SceneError);  // a directory
}

TEST_F(SceneTest, ErrorMessageFormat) {
  const fs::path p = write("scene.toml", "# 1\n# 2\n# 3\n# 4\n# 5\n# 6\n# 7\n# 8\n# 9\n[sample.grains]\n# 11\nphi = 0.95\n");
  try {
    perigrain::loadScene(p.string());
    FAIL() << "no error";
  } catch (const SceneError& e) {
    EXPECT_EQ(std::string(e.what()),
              p.string() + ":12:7: sample.grains.phi = 0.95 is out of range: allowed 0 < phi < 0.9");
    EXPECT_EQ(e.line, 12);
    EXPECT_EQ(e.column, 7);
    EXPECT_EQ(e.key, "sample.grains.phi");
  }
}

struct BadScene {
  const char* name;
  std::string toml;
  std::vector<std::string> overrides;
  std::string key;  // expected e.key and in what(); "" for errors without a key
  int line;         // expected line for file errors; for "--set" errors, the expected column
  std::vector<std::string> words;  // must all appear in what()
};

const std::vector<BadScene> kBadScenes = {
    {"syntax", "[sample]\nwidth = = 3\n", {}, "", 2, {"syntax"}},
    {"unclosed_table", "[sample\nwidth = 3\n", {}, "", 1, {"syntax"}},
    {"unknown_key", "[sample]\nwidth = 8.0\nfoo = 1\n", {}, "sample.foo", 3, {"unknown key", "allowed", "width"}},
    {"unknown_section", "[geometry]\nwidth = 1.0\n", {}, "geometry", 1, {"unknown section", "allowed", "[sample]"}},
    {"misspelled_key", "[sample]\n\nwidht = 8\n", {}, "sample.widht", 3, {"did you mean 'sample.width'"}},
    {"misspelled_section", "[smaple]\nwidth = 8\n", {}, "smaple", 1, {"did you mean 'sample'"}},
    {"key_in_wrong_section", "[sample]\nphi = 0.3\n", {}, "sample.phi", 2, {"did you mean 'sample.grains.phi'"}},
    {"top_level_key", "psi = 0.3\n", {}, "psi", 1, {"unknown key", "materials.psi"}},
    {"quoted_dotted_key", "\"sample.width\" = 3.0\n", {}, "\"sample.width\"", 1, {"unknown key"}},
    {"section_as_value", "sample = 3\n", {}, "sample", 1, {"wrong type", "table", "width"}},
    {"string_for_number", "[sample]\nwidth = \"eight\"\n", {}, "sample.width", 2, {"wrong type", "number", "1000"}},
    {"float_for_int", "[sample]\nnodes_per_diameter = 1.5\n", {}, "sample.nodes_per_diameter", 2,
     {"wrong type", "integer", "400"}},
    {"int_for_bool", "[solver]\nforce_dt = 1\n", {}, "solver.force_dt", 2, {"wrong type", "true or false"}},
    {"number_for_string", "[solver]\nmethod = 3\n", {}, "solver.method", 2, {"wrong type", "snapback"}},
    {"negative_width", "[sample]\nwidth = -8.0\n", {}, "sample.width", 2, {"out of range", "0 < width <= 1000"}},
    {"zero_height", "[sample]\nheight = 0\n", {}, "sample.height", 2, {"out of range", "0 < height <= 1000"}},
    {"nodes_per_diameter_2", "[sample]\nnodes_per_diameter = 2\n", {}, "sample.nodes_per_diameter", 2,
     {"4 <= nodes_per_diameter <= 400"}},
    {"horizon_0_5", "[sample]\nhorizon = 0.5\n", {}, "sample.horizon", 2, {"1 <= horizon <= 8"}},
    {"horizon_9", "[sample]\n\nhorizon = 9\n", {}, "sample.horizon", 3, {"1 <= horizon <= 8"}},
    {"phi_0", "[sample.grains]\nphi = 0\n", {}, "sample.grains.phi", 2, {"0 < phi < 0.9"}},
    {"phi_0_95", "[sample.grains]\nphi = 0.95\n", {}, "sample.grains.phi", 2, {"0 < phi < 0.9"}},
    {"phi_0_9", "[sample.grains]\nphi = 0.9\n", {}, "sample.grains.phi", 2, {"0 < phi < 0.9"}},
    {"width_above_1000", "[sample]\nwidth = 1000.5\n", {}, "sample.width", 2, {"0 < width <= 1000"}},
    {"nodes_per_diameter_401", "[sample]\nnodes_per_diameter = 401\n", {}, "sample.nodes_per_diameter", 2,
     {"4 <= nodes_per_diameter <= 400"}},
    {"phi_nan", "[sample.grains]\nphi = nan\n", {}, "sample.grains.phi", 2, {"0 < phi < 0.9"}},
    {"negative_seed", "[sample.grains]\nseed = -1\n", {}, "sample.grains.seed", 2, {"seed >= 0"}},
    {"dispersion_0_5", "[sample.grains]\ndispersion = 0.5\n", {}, "sample.grains.dispersion", 2,
     {"0 <= dispersion < 0.5"}},
    {"psi_0", "[materials]\npsi = 0\n", {}, "materials.psi", 2, {"0 < psi <= 100"}},
    {"psi_negative", "[materials]\npsi = -1\n", {}, "materials.psi", 2, {"0 < psi <= 100"}},
    {"negative_E", "[materials.matrix]\nE = -1.0\n", {}, "materials.matrix.E", 2, {"E > 0"}},
    {"infinite_E", "[materials.grain]\nE = inf\n", {}, "materials.grain.E", 2, {"E > 0", "finite"}},
    {"zero_density", "[materials.grain]\ndensity = 0.0\n", {}, "materials.grain.density", 2, {"density > 0"}},
    {"zero_pair_G", "[materials.inter_grain]\nG = 0.0\n", {}, "materials.inter_grain.G", 2, {"G > 0"}},
    {"missing_packing", "[sample.grains]\npacking = \"no_such_packing.txt\"\n", {}, "sample.grains.packing", 2,
     {"does not exist", "readable file"}},
    {"notch_longer_than_width", "[sample]\nwidth = 4.0\nnotch_length = 5.0\n", {}, "sample.notch_length", 3,
     {"notch_length < width (= 4.0)"}},
    // The notch is not given: the error points at the [sample] table.
    {"default_notch_vs_narrow_width", "\n[sample]\nwidth = 0.5\n", {}, "sample.notch_length", 2,
     {"notch_length < width (= 0.5)"}},
    {"max_strain_2", "[loading]\nmax_strain = 2\n", {}, "loading.max_strain", 2, {"0 < max_strain <= 1"}},
    {"zero_strain_rate", "[loading]\nstrain_rate = 0.0\n", {}, "loading.strain_rate", 2, {"strain_rate > 0"}},
    {"dt_factor_without_force", "[solver]\ndt_factor = 1.5\n", {}, "solver.dt_factor", 2,
     {"0 < dt_factor <= 1", "force_dt"}},
    {"dt_factor_above_2", "[solver]\nforce_dt = true\ndt_factor = 2.5\n", {}, "solver.dt_factor", 3,
     {"0 < dt_factor <= 2"}},
    {"bad_method", "[solver]\nmethod = \"explicit\"\n", {}, "solver.method", 2, {"\"snapback\", \"event\""}},
    {"bad_layout", "[solver]\nlayout = \"aos\"\n", {}, "solver.layout", 2, {"\"stencil\", \"mask\", \"csr\""}},
    {"bad_accuracy", "[solver]\naccuracy = \"ultra\"\n", {}, "solver.accuracy", 2, {"\"fast\", \"default\", \"fine\""}},
    {"zero_kappa", "[solver]\nkappa_fraction = 0\n", {}, "solver.kappa_fraction", 2, {"0 < kappa_fraction <= 1"}},
    {"negative_damping", "[solver]\ndamping = -0.1\n", {}, "solver.damping", 2, {"0 <= damping <= 100"}},
    {"zero_max_steps", "[solver]\nmax_steps = 0\n", {}, "solver.max_steps", 2, {"max_steps >= 1"}},
    {"too_many_snapshots", "[output]\nsnapshots = 10001\n", {}, "output.snapshots", 2, {"0 <= snapshots <= 10000"}},
    {"zero_history_every", "[output]\nhistory_every = 0\n", {}, "output.history_every", 2, {"1 <= history_every"}},
    {"psi_and_grain_G", "[materials]\npsi = 0.5\n[materials.grain]\nG = 2.0\n", {}, "materials.grain.G", 4,
     {"materials.psi", "both given", "one of the two"}},
    // Override errors: `line` holds the expected column in the override string.
    {"override_without_equals", "", {"samplewidth8"}, "", 1, {"malformed", "section.key=value"}},
    {"override_empty_key", "", {" =3"}, "", 2, {"malformed", "empty key", "section.key=value"}},
    {"override_unknown_key", "", {"sample.widht=3"}, "sample.widht", 1,
     {"unknown key", "did you mean 'sample.width'"}},
    {"override_section", "", {"sample=3"}, "sample", 1, {"is a section", "section.key=value"}},
    {"override_out_of_range", "[sample.grains]\nphi = 0.5\n", {"sample.grains.phi=0.95"}, "sample.grains.phi", 19,
     {"--set 'sample.grains.phi=0.95' (column 19)", "0.95 is out of range", "0 < phi < 0.9"}},
    {"override_float_for_int", "", {"sample.nodes_per_diameter= 1.5"}, "sample.nodes_per_diameter", 28,
     {"wrong type", "integer"}},
    {"override_not_a_value", "", {"materials.matrix.E=abc"}, "materials.matrix.E", 20,
     {"wrong type", "\"abc\"", "E > 0", "read as text"}},
    {"override_bad_method", "", {"solver.method=explicit"}, "solver.method", 15, {"\"snapback\", \"event\""}},
    {"override_psi_and_G", "", {"materials.psi=2", "materials.grain.G=1"}, "materials.grain.G", 1,
     {"materials.psi", "one of the two"}},
};

class BadSceneTest : public SceneTest, public ::testing::WithParamInterface<BadScene> {};

TEST_P(BadSceneTest, ThrowsSceneErrorWithLocationKeyAndRange) {
  const BadScene& bad = GetParam();
  const fs::path p = write("bad.toml", bad.toml);
  try {
    perigrain::loadScene(p.string(), bad.overrides);
    FAIL() << "no SceneError for: " << bad.toml;
  } catch (const SceneError& e) {
    const std::string what = e.what();
    SCOPED_TRACE(what);
    EXPECT_EQ(e.key, bad.key);
    EXPECT_NE(what.find(bad.key), std::string::npos);
    if (bad.overrides.empty()) {
      EXPECT_EQ(e.source, p.string());
      EXPECT_EQ(e.line, bad.line);
      EXPECT_GT(e.column, 0);
      EXPECT_EQ(what.rfind(p.string() + ":" + std::to_string(bad.line) + ":", 0), 0u);
    } else {
      EXPECT_EQ(e.source, "--set");
      EXPECT_EQ(e.column, bad.line);
      EXPECT_EQ(what.rfind("--set '", 0), 0u);
    }
    for (const auto& w : bad.words) EXPECT_NE(what.find(w), std::string::npos) << "missing: " << w;
  } catch (const std::exception& e) {
    FAIL() << "wrong exception type: " << e.what();
  }
}

INSTANTIATE_TEST_SUITE_P(Table, BadSceneTest, ::testing::ValuesIn(kBadScenes),
                         [](const ::testing::TestParamInfo<BadScene>& info) { return std::string(info.param.name); });

TEST(SceneBadTable, IsLargeEnough) { EXPECT_GE(kBadScenes.size(), 18u); }

}  // namespace

// ------------------------------------------------------------------ the key table

TEST(SceneKeys, ReadmeTableIsTheGeneratedOne) {
  const std::string readme = readFile(fs::path(PERIGRAIN_SOURCE_DIR) / "README.md");
  const std::string begin = "`perigrain run --keys` (a test keeps this table equal to it) -->\n";
  const std::string end = "<!-- end of scene keys -->";
  const auto a = readme.find(begin), b = readme.find(end);
  ASSERT_NE(a, std::string::npos);
  ASSERT_NE(b, std::string::npos);
  EXPECT_EQ(readme.substr(a + begin.size(), b - a - begin.size()), perigrain::sceneKeysMarkdown())
      << "README.md's scene key table differs from `perigrain run --keys`: paste its output between the markers";
}

// A row's get and set name the same member, and the resolved scene writes and
// reads it back: every numeric and boolean key, moved off its default, survives
// resolvedSceneToml -> parseScene.
TEST(SceneKeys, EveryValueSurvivesTheResolvedScene) {
  using perigrain::SceneKind;
  using perigrain::SceneValue;
  for (const perigrain::SceneKey& k : perigrain::sceneKeys()) {
    Scene s = perigrain::defaultScene();
    const auto v = k.get(s);
    if (!v || k.kind == SceneKind::String) continue;
    SceneValue moved = *v;
    if (k.kind == SceneKind::Number) moved = std::get<double>(*v) * 1.01;
    if (k.kind == SceneKind::Integer) moved = std::get<std::int64_t>(*v) + 1;
    if (k.kind == SceneKind::Boolean) moved = !std::get<bool>(*v);
    k.set(s, moved);
    if (k.key == "materials.psi") s.materials.grain.G = 0;  // derived again by the parser
    const Scene back = perigrain::parseScene(perigrain::resolvedSceneToml(s), "<resolved>");
    const auto got = k.get(back);
    ASSERT_TRUE(got.has_value()) << k.key;
    EXPECT_TRUE(*got == moved) << k.key << ": " << perigrain::sceneValueText(*got) << " vs "
                               << perigrain::sceneValueText(moved);
  }
}
