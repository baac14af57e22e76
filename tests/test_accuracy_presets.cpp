// solver.accuracy presets: what each preset sets, that a key the
// scene gives wins over the preset (in the file or by --set), that the embedded
// default scene leaves the preset's keys to it, SI conversion of the preset's rate,
// the lines the driver prints, the resolved dump round trip, and bad names.
// The values are the table of docs/accuracy.md section 7 (chosen there from
// `perigrain verify --pareto`); a change of preset must change both.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "harness/io/atomic_file.hpp"
#include "harness/io/fields_file.hpp"
#include "harness/scene/scene.hpp"
#include "harness/verify/crack_path.hpp"
#include "support/run_process.hpp"

namespace {

using perigrain::AccuracyPreset;
using perigrain::Scene;
using perigrain::SceneError;

struct Expected {
  const char* name;
  double strain_rate, kappa_fraction, damping, equilibrium_tolerance;
};
// docs/accuracy.md Sec. 7, "Accuracy against cost, and the `solver.accuracy` presets".
constexpr Expected kDocumented[] = {
    {"fast", 1e-5, 0.05, 0.5, 3e-3},
    {"default", 7e-6, 0.05, 0.5, 3e-3},
    {"fine", 7e-6, 0.05, 0.5, 1e-3},
};

Scene parse(const std::string& text, const std::vector<std::string>& sets = {}) {
  return perigrain::parseScene(text, "t.toml", sets);
}

TEST(AccuracyPresets, TableIsTheDocumentedOne) {
  const auto& presets = perigrain::accuracyPresets();
  ASSERT_EQ(presets.size(), std::size(kDocumented));
  for (std::size_t i = 0; i < presets.size(); ++i) {
    SCOPED_TRACE(kDocumented[i].name);
    EXPECT_EQ(presets[i].name, kDocumented[i].name);
    EXPECT_EQ(presets[i].strain_rate, kDocumented[i].strain_rate);
    EXPECT_EQ(presets[i].kappa_fraction, kDocumented[i].kappa_fraction);
    EXPECT_EQ(presets[i].damping, kDocumented[i].damping);
    EXPECT_EQ(presets[i].equilibrium_tolerance, kDocumented[i].equilibrium_tolerance);
    EXPECT_GT(presets[i].peak_tolerance, 0);
    EXPECT_GT(presets[i].d_tolerance, 0);
    if (i > 0) {  // finer presets promise tighter tolerances
      EXPECT_LE(presets[i].peak_tolerance, presets[i - 1].peak_tolerance);
      EXPECT_LE(presets[i].d_tolerance, presets[i - 1].d_tolerance);
    }
  }
  EXPECT_EQ(perigrain::findAccuracyPreset("ultra"), nullptr);
}

TEST(AccuracyPresets, EachPresetSetsItsKeysWhenTheSceneLeavesThemOut) {
  for (const auto& e : kDocumented) {
    SCOPED_TRACE(e.name);
    const Scene in_file = parse(std::string("[solver]\naccuracy = \"") + e.name + "\"\n");
    const Scene by_set = parse("", {std::string("solver.accuracy=") + e.name});
    for (const Scene* s : {&in_file, &by_set}) {
      EXPECT_EQ(s->solver.accuracy, e.name);
      EXPECT_EQ(s->loading.strain_rate, e.strain_rate);
      EXPECT_EQ(s->solver.kappa_fraction, e.kappa_fraction);
      EXPECT_EQ(s->solver.damping, e.damping);
      EXPECT_EQ(s->solver.equilibrium_tolerance, e.equilibrium_tolerance);
    }
  }
  // No accuracy key at all is "default".
  const Scene none = parse("");
  EXPECT_EQ(none.solver.accuracy, "default");
  EXPECT_EQ(none.loading.strain_rate, kDocumented[1].strain_rate);
  EXPECT_EQ(none.solver.kappa_fraction, kDocumented[1].kappa_fraction);
  EXPECT_EQ(none.solver.damping, kDocumented[1].damping);
}

// The quick start (`perigrain run` on the embedded scene) must follow the preset:
// the embedded text leaves the preset's keys out (commented), so --set
// solver.accuracy=fast changes them.
TEST(AccuracyPresets, EmbeddedDefaultSceneLeavesTheKeysToThePreset) {
  const Scene def = perigrain::defaultScene();
  EXPECT_EQ(def.loading.strain_rate, kDocumented[1].strain_rate);
  EXPECT_EQ(def.solver.kappa_fraction, kDocumented[1].kappa_fraction);
  EXPECT_EQ(def.solver.damping, kDocumented[1].damping);
  for (const auto& e : kDocumented) {
    SCOPED_TRACE(e.name);
    const Scene s = perigrain::defaultScene({std::string("solver.accuracy=") + e.name});
    EXPECT_EQ(s.loading.strain_rate, e.strain_rate);
    EXPECT_EQ(s.solver.kappa_fraction, e.kappa_fraction);
    EXPECT_EQ(s.solver.damping, e.damping);
    // Everything else is the default scene's.
    Scene t = s;
    t.loading.strain_rate = def.loading.strain_rate;
    t.solver.kappa_fraction = def.solver.kappa_fraction;
    t.solver.damping = def.solver.damping;
    t.solver.equilibrium_tolerance = def.solver.equilibrium_tolerance;
    t.solver.accuracy = def.solver.accuracy;
    EXPECT_EQ(t, def);
  }
}

TEST(AccuracyPresets, AKeyTheSceneGivesWinsOverThePreset) {
  // In the file, before or after the accuracy key, and in another table.
  const Scene a = parse("[loading]\nstrain_rate = 3e-5\n[solver]\naccuracy = \"fast\"\ndamping = 0.8\n");
  EXPECT_EQ(a.loading.strain_rate, 3e-5);
  EXPECT_EQ(a.solver.damping, 0.8);
  EXPECT_EQ(a.solver.kappa_fraction, kDocumented[0].kappa_fraction);  // left to the preset
  // By --set, over a preset given in the file and over one given by --set.
  const Scene b = parse("[solver]\naccuracy = \"fine\"\n", {"solver.kappa_fraction=0.07"});
  EXPECT_EQ(b.solver.kappa_fraction, 0.07);
  EXPECT_EQ(b.loading.strain_rate, kDocumented[2].strain_rate);
  const Scene c = parse("[solver]\nkappa_fraction = 0.2\n", {"solver.accuracy=fine"});
  EXPECT_EQ(c.solver.kappa_fraction, 0.2);
  EXPECT_EQ(c.solver.damping, kDocumented[2].damping);
  // A given key stays whatever the preset (0.01: the kappa of the settings before the presets).
  const Scene d = parse("[solver]\naccuracy = \"fine\"\nkappa_fraction = 0.01\n");
  EXPECT_EQ(d.solver.kappa_fraction, 0.01);
  // A given key is still range-checked.
  EXPECT_THROW(parse("[solver]\naccuracy = \"fast\"\ndamping = -1\n"), SceneError);
}

TEST(AccuracyPresets, UnknownPresetIsASceneErrorWithPositionKeyAndAllowedValues) {
  try {
    parse("[solver]\naccuracy = \"ultra\"\n");
    FAIL() << "no error";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.source, "t.toml");
    EXPECT_EQ(e.line, 2);
    EXPECT_EQ(e.column, 12);
    EXPECT_EQ(e.key, "solver.accuracy");
    const std::string what = e.what();
    EXPECT_NE(what.find("t.toml:2:12:"), std::string::npos) << what;
    EXPECT_NE(what.find("\"fast\", \"default\", \"fine\""), std::string::npos) << what;
  }
  try {
    parse("", {"solver.accuracy=Fast"});  // case matters
    FAIL() << "no error";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.source, "--set");
    EXPECT_EQ(e.key, "solver.accuracy");
    EXPECT_EQ(e.column, 17);
  }
  EXPECT_THROW(parse("[solver]\naccuracy = 2\n"), SceneError);  // not a string
}

// The preset's rate is in solver units: an SI scene gets it in 1/s, i.e. divided
// by the time unit D sqrt(rho / E) (the scale of toSolverUnits).
TEST(AccuracyPresets, SiScenesGetThePresetRateInTheirUnits) {
  const Scene s = parse(
      "[units]\nsystem = \"SI\"\nmean_diameter = 0.001\n[materials.matrix]\nE = 1e9\nG = 1.0\ndensity = 2500\n"
      "[materials.grain]\nE = 1e9\ndensity = 2500\n[solver]\naccuracy = \"fast\"\n");
  const double t_unit = 0.001 * std::sqrt(2500 / 1e9);
  EXPECT_DOUBLE_EQ(s.loading.strain_rate * t_unit, kDocumented[0].strain_rate);
  const auto lines = perigrain::accuracyPresetLines(s);
  ASSERT_EQ(lines.size(), 5u);
  EXPECT_NE(lines[1].find("(preset \"fast\")"), std::string::npos) << lines[1];
  EXPECT_NE(lines[1].find("1/s"), std::string::npos) << lines[1];
  // The same scene in solver units (what the driver holds after toSolverUnits).
  Scene solver = s;
  solver.loading.strain_rate *= t_unit;
  const auto lines2 = perigrain::accuracyPresetLines(solver, /*solver_units=*/true);
  EXPECT_NE(lines2[1].find("(preset \"fast\")"), std::string::npos) << lines2[1];
  EXPECT_EQ(lines2[1].find("1/s"), std::string::npos) << lines2[1];
  // Another rate is named as the scene's.
  Scene other = solver;
  other.loading.strain_rate *= 1.001;
  EXPECT_NE(perigrain::accuracyPresetLines(other, true)[1].find("given by the scene"), std::string::npos);
}

TEST(AccuracyPresets, LinesSayWhatThePresetPickedAndWhatTheSceneOverrode) {
  const Scene s = parse("[solver]\naccuracy = \"fast\"\ndamping = 0.8\n");
  const auto lines = perigrain::accuracyPresetLines(s);
  ASSERT_EQ(lines.size(), 5u);
  EXPECT_NE(lines[0].find("solver.accuracy = \"fast\""), std::string::npos) << lines[0];
  EXPECT_NE(lines[0].find("%"), std::string::npos) << lines[0];  // the tolerance it states
  EXPECT_NE(lines[1].find("loading.strain_rate = 1e-05 (preset \"fast\")"), std::string::npos) << lines[1];
  EXPECT_NE(lines[2].find("solver.kappa_fraction = 0.05 (preset \"fast\")"), std::string::npos) << lines[2];
  EXPECT_NE(lines[3].find("solver.damping = 0.8 (given by the scene; the preset's 0.5 is overridden)"),
            std::string::npos)
      << lines[3];
  EXPECT_NE(lines[4].find("solver.equilibrium_tolerance = 0.003 (preset \"fast\")"), std::string::npos) << lines[4];
}

TEST(AccuracyPresets, ResolvedDumpRoundTripsAndMarksThePresetValues) {
  for (const auto& e : kDocumented) {
    SCOPED_TRACE(e.name);
    const Scene s = parse(std::string("[solver]\naccuracy = \"") + e.name + "\"\ndamping = 0.7\n");
    const std::string text = perigrain::resolvedSceneToml(s);
    Scene back = parse(text);
    back.source = s.source;
    EXPECT_EQ(back, s) << text;
    EXPECT_NE(text.find(std::string("# from solver.accuracy = \"") + e.name + "\""), std::string::npos) << text;
    EXPECT_NE(text.find("damping = 0.7  # fraction of the critical damping"), std::string::npos) << text;
  }
}

// The driver prints what the preset picked (`perigrain run --check`).
TEST(AccuracyPresets, CheckPrintsThePresetsChoice) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("perigrain_presets_check_" + std::to_string(::getpid()));
  const perigrain_test::ProcResult r = perigrain_test::runPerigrain(
      {"run", "--check", "--set", "solver.accuracy=fine", "--set", "solver.damping=1"}, fs::temp_directory_path(), dir);
  std::error_code ec;
  fs::remove_all(dir, ec);
  ASSERT_EQ(r.exit_code, 0) << r.describe();
  const std::string out = r.out + r.err;
  EXPECT_NE(out.find("accuracy         solver.accuracy = \"fine\": peak stress within 2%"), std::string::npos) << out;
  EXPECT_NE(out.find("accuracy         loading.strain_rate = 7e-06 (preset \"fine\")"), std::string::npos) << out;
  EXPECT_NE(out.find("accuracy         solver.kappa_fraction = 0.05 (preset \"fine\")"), std::string::npos) << out;
  EXPECT_NE(out.find("accuracy         solver.damping = 1 (given by the scene; the preset's 0.5 is overridden)"),
            std::string::npos)
      << out;
}

// ---- the crack-path distance of `perigrain verify --pareto` (the third error measure)

// A field with a straight crack between rows r and r + 1: the two face rows get
// 12 broken bonds of 28, the next rows 7 (what a cut along a row gives at m = 3).
perigrain::DamageField straightCrack(int nx, int ny, int r, int x_end) {
  perigrain::DamageField f;
  f.nx = nx, f.ny = ny;
  f.n.assign(static_cast<std::size_t>(nx) * ny, 0);
  for (int ix = 0; ix < x_end; ++ix) {
    for (int iy : {r, r + 1}) f.n[static_cast<std::size_t>(iy) * nx + ix] = 12;
    for (int iy : {r - 1, r + 2}) f.n[static_cast<std::size_t>(iy) * nx + ix] = 7;
  }
  return f;
}

TEST(CrackPath, StraightCracksAreTheirFaceRowAndDistancesAreRowOffsets) {
  const auto a = straightCrack(40, 40, 19, 40), b = straightCrack(40, 40, 23, 40);
  const auto pa = perigrain::crackPath(a, 3.0, 6), pb = perigrain::crackPath(b, 3.0, 6);
  ASSERT_EQ(pa.size(), 40u);
  for (double y : pa) EXPECT_EQ(y, 19);  // the weighted median of two equal face rows: the lower
  const auto d = perigrain::pathDistance(pb, pa);
  EXPECT_DOUBLE_EQ(d.mean_dx, 4.0);
  EXPECT_DOUBLE_EQ(d.shared, 1.0);
  EXPECT_DOUBLE_EQ(perigrain::pathDistance(pa, pa).mean_dx, 0.0);
  // A crack that stops half-way: distance over the shared columns, shared = 1/2.
  const auto half = perigrain::crackPath(straightCrack(40, 40, 21, 20), 3.0, 6);
  EXPECT_TRUE(std::isnan(half[30]));
  const auto dh = perigrain::pathDistance(half, pa);
  EXPECT_DOUBLE_EQ(dh.mean_dx, 2.0);
  EXPECT_DOUBLE_EQ(dh.shared, 0.5);
  // No crack at all: no distance.
  perigrain::DamageField none = a;
  none.n.assign(none.n.size(), 0);
  EXPECT_TRUE(std::isnan(perigrain::pathDistance(perigrain::crackPath(none, 3.0, 6), pa).mean_dx));
}

TEST(CrackPath, SideBranchesAndGripRowsDoNotMoveThePath) {
  auto f = straightCrack(40, 40, 19, 40);
  // A short side branch in column 5 (rows 30-31, n = 10): the median moves by one
  // row at most (a mean would move to ~23).
  f.n[30 * 40 + 5] = 10;
  f.n[31 * 40 + 5] = 10;
  // Damage inside the skipped grip rows (top and bottom 6 rows) is ignored.
  for (int ix = 0; ix < 40; ++ix) f.n[2 * 40 + ix] = f.n[38 * 40 + ix] = 28;
  const auto p = perigrain::crackPath(f, 3.0, 6);
  EXPECT_EQ(p[5], 20);
  EXPECT_EQ(p[6], 19);
  EXPECT_EQ(p[0], 19);
}

TEST(CrackPath, ReadsTheLastSnapshotOfFieldsH5) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("perigrain_crackpath_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const int nx = 12, ny = 16;
  perigrain::StaticFields sf;
  sf.nx = nx, sf.ny = ny, sf.dx = 0.1;
  sf.phase.assign(nx * ny, 0);
  sf.grain.assign(nx * ny, -1);
  sf.initial_bonds.assign(nx * ny, 28);
  const std::vector<double> zero(nx * ny, 0.0);
  const auto first = straightCrack(nx, ny, 6, nx), last = straightCrack(nx, ny, 9, nx);
  {
    perigrain::FieldsWriter w(dir.string(), sf);
    w.writeSnapshot(1, 1.0, 0.001, first.n, zero, zero);
    w.writeSnapshot(2, 2.0, 0.002, last.n, zero, zero);
    w.finish();
  }
  const auto read = perigrain::readFinalDamage(dir / "fields.h5");
  ASSERT_TRUE(read.has_value());
  EXPECT_EQ(read->nx, nx);
  EXPECT_EQ(read->ny, ny);
  EXPECT_EQ(read->n, last.n);
  EXPECT_FALSE(perigrain::readFinalDamage(dir / "missing.h5").has_value());
  fs::remove_all(dir);
}

}  // namespace
