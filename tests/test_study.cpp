// Tests of `perigrain study`: the study-file parser and presets (fast), and the
// smoke preset end to end through the binary (a few seconds): aggregation against the
// runs' own summary.json counts and against the damage field, resuming after a deleted
// run and after a SIGTERM, failed runs recorded and not retried, runs that did not reach
// full failure excluded, and the Slurm script.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "harness/scene/scene.hpp"
#include "harness/study/study_command.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

std::string readFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string cur;
  std::stringstream ss(s);
  while (std::getline(ss, cur, sep)) out.push_back(cur);
  if (!s.empty() && s.back() == sep) out.emplace_back();
  return out;
}

// CSV as header -> column values.
struct Csv {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  std::string at(std::size_t r, const std::string& col) const {
    for (std::size_t c = 0; c < header.size(); ++c)
      if (header[c] == col) return rows.at(r).at(c);
    ADD_FAILURE() << "no column " << col;
    return "";
  }
};

Csv readCsv(const fs::path& p) {
  std::ifstream in(p);
  Csv c;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    if (c.header.empty())
      c.header = split(line, ',');
    else
      c.rows.push_back(split(line, ','));
  }
  return c;
}

struct Proc {
  int code = -1;
  std::string err;
};

// Runs the binary with args, stderr captured to a file; returns the exit code.
Proc runBin(const std::vector<std::string>& args, const fs::path& err_file) {
  std::string cmd = std::string("'") + PERIGRAIN_BIN + "'";
  for (const auto& a : args) cmd += " '" + a + "'";
  cmd += " > /dev/null 2> '" + err_file.string() + "'";
  const int st = std::system(cmd.c_str());
  Proc p;
  p.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  p.err = readFile(err_file);
  return p;
}

fs::path tempDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("perigrain_test_study_" + name + "_" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// ------------------------------------------------------------------ parser and presets

TEST(StudyPresets, EmbeddedTextEqualsExampleFiles) {
  for (const auto& name : perigrain::studyPresetNames()) {
    const fs::path p = fs::path(PERIGRAIN_SOURCE_DIR) / "examples" / "studies" / (name + ".toml");
    ASSERT_TRUE(fs::exists(p)) << p;
    EXPECT_EQ(readFile(p), std::string(perigrain::studyPresetText(name))) << name;
  }
}

TEST(StudyPresets, QuickIsThePapersGridPlusFig5AndPsi1) {
  const auto s = perigrain::parseStudy(perigrain::studyPresetText("quick"), "<preset quick>");
  const auto runs = perigrain::expandStudy(s);
  ASSERT_EQ(runs.size(), 108u + 12u + 6u);
  std::set<std::string> ids;
  int paper = 0;
  const std::set<double> phis{0.3, 0.5, 0.7}, psis{0.25, 0.375, 0.5, 2.0, 3.0, 4.0};
  for (const auto& r : runs) {
    ids.insert(r.id);
    paper += phis.count(r.phi) && psis.count(r.psi) && r.seed >= 1 && r.seed <= 6;
  }
  EXPECT_EQ(ids.size(), runs.size());
  EXPECT_EQ(paper, 108);
  // The run's scene is what the id says.
  const auto& r = runs[7];
  const auto scene = perigrain::defaultScene(r.sets);
  EXPECT_EQ(scene.sample.grains.phi, r.phi);
  ASSERT_TRUE(scene.materials.psi.has_value());
  EXPECT_EQ(*scene.materials.psi, r.psi);
  EXPECT_EQ(static_cast<std::int64_t>(scene.sample.grains.seed), r.seed);
  EXPECT_EQ(scene.sample.nodes_per_diameter, 14);
}

TEST(StudyPresets, PaperResolution) {
  const auto s = perigrain::parseStudy(perigrain::studyPresetText("paper"), "<preset paper>");
  const auto runs = perigrain::expandStudy(s);
  const auto scene = perigrain::defaultScene(runs[0].sets);
  const double nodes = std::pow(scene.sample.width * scene.sample.nodes_per_diameter, 2);
  EXPECT_NEAR(nodes, 500000, 20000);  // the paper's ~500,000 nodes, ~50 per mean diameter
  EXPECT_EQ(scene.sample.nodes_per_diameter, 50);
}

TEST(StudyPresets, ConvergenceIsFivePointsAtFourResolutions) {
  const auto s = perigrain::parseStudy(perigrain::studyPresetText("convergence"), "<preset convergence>");
  const auto runs = perigrain::expandStudy(s);
  std::map<std::pair<double, double>, std::map<int, std::set<std::int64_t>>> cells;
  for (const auto& r : runs) {
    const auto scene = perigrain::defaultScene(r.sets);
    // Every run's scene is at the resolution its id names, on the same small sample.
    EXPECT_EQ(scene.sample.nodes_per_diameter, r.nodes_per_diameter) << r.id;
    EXPECT_NE(r.id.find("_npd" + std::to_string(r.nodes_per_diameter)), std::string::npos) << r.id;
    EXPECT_EQ(scene.sample.width, 4.0);
    EXPECT_EQ(scene.sample.horizon, 3.0);
    cells[{r.phi, r.psi}][r.nodes_per_diameter].insert(r.seed);
  }
  const std::set<std::pair<double, double>> points{{0.3, 0.25}, {0.5, 1.0}, {0.5, 4.0}, {0.7, 3.0}, {0.7, 4.0}};
  ASSERT_EQ(cells.size(), points.size());
  for (const auto& [k, by_npd] : cells) {
    EXPECT_TRUE(points.count(k)) << k.first << " " << k.second;
    EXPECT_GE(by_npd.size(), 4u);
    for (const auto& [npd, seeds] : by_npd) EXPECT_GE(seeds.size(), 3u) << npd;
  }
}

// examples/studies/convergence_fine.toml (run by path): the same points, packings and
// sample at 40 nodes per diameter.
TEST(StudyPresets, ConvergenceFineIsTheSameRunsAtFortyNodesPerDiameter) {
  const fs::path p = fs::path(PERIGRAIN_SOURCE_DIR) / "examples" / "studies" / "convergence_fine.toml";
  const auto fine = perigrain::expandStudy(perigrain::parseStudy(readFile(p), p.string()));
  const auto coarse = perigrain::expandStudy(
      perigrain::parseStudy(perigrain::studyPresetText("convergence"), "<preset convergence>"));
  std::set<std::string> expected;
  for (const auto& r : coarse)
    if (r.nodes_per_diameter == 28) expected.insert(r.id.substr(0, r.id.size() - 2) + "40");
  std::set<std::string> ids;
  for (const auto& r : fine) {
    ids.insert(r.id);
    EXPECT_EQ(perigrain::defaultScene(r.sets).sample.nodes_per_diameter, 40) << r.id;
    EXPECT_EQ(perigrain::defaultScene(r.sets).sample.width, 4.0) << r.id;
  }
  EXPECT_EQ(ids, expected);
}

namespace {
std::vector<perigrain::StudyRun> studyFileRuns(const std::string& name) {
  const fs::path p = fs::path(PERIGRAIN_SOURCE_DIR) / "examples" / "studies" / (name + ".toml");
  return perigrain::expandStudy(perigrain::parseStudy(readFile(p), p.string()));
}

// The convergence preset's run ids at the resolutions given (its ids end _npd<n>).
std::set<std::string> convergenceIdsAt(const std::set<int>& npds) {
  std::set<std::string> ids;
  const auto coarse = perigrain::expandStudy(
      perigrain::parseStudy(perigrain::studyPresetText("convergence"), "<preset convergence>"));
  for (const auto& r : coarse)
    if (r.nodes_per_diameter == 28) {
      const std::string stem = r.id.substr(0, r.id.size() - 2);
      for (int n : npds) ids.insert(stem + std::to_string(n));
    }
  return ids;
}
}  // namespace

// convergence_50.toml: the same points, packings and sample at the paper's 50 per diameter.
TEST(StudyPresets, ConvergenceFiftyIsTheSameRunsAtFiftyNodesPerDiameter) {
  std::set<std::string> ids;
  for (const auto& r : studyFileRuns("convergence_50")) {
    ids.insert(r.id);
    const auto scene = perigrain::defaultScene(r.sets);
    EXPECT_EQ(scene.sample.nodes_per_diameter, 50) << r.id;
    EXPECT_EQ(scene.sample.width, 4.0) << r.id;
    EXPECT_EQ(scene.sample.horizon, 3.0) << r.id;
  }
  EXPECT_EQ(ids, convergenceIdsAt({50}));
}

// convergence_m2.toml and convergence_m4.toml: the same points, packings and sample at 14, 20
// and 28 per diameter; only the horizon differs from the m = 3 runs of the same ids.
TEST(StudyPresets, ConvergenceHorizonFilesChangeOnlyTheHorizon) {
  for (int m : {2, 4}) {
    std::set<std::string> ids;
    for (const auto& r : studyFileRuns("convergence_m" + std::to_string(m))) {
      ids.insert(r.id);
      const auto scene = perigrain::defaultScene(r.sets);
      EXPECT_EQ(scene.sample.horizon, m) << r.id;
      EXPECT_EQ(scene.sample.width, 4.0) << r.id;
      EXPECT_EQ(scene.sample.height, 4.0) << r.id;
      EXPECT_EQ(scene.sample.nodes_per_diameter, r.nodes_per_diameter) << r.id;
    }
    EXPECT_EQ(ids, convergenceIdsAt({14, 20, 28})) << "m = " << m;
  }
}

// convergence_size.toml and convergence_size14.toml: (0.5, 1) and (0.7, 4), 3 packings, at 28
// per diameter and m = 3 on 8 x 8 and 14 x 14 D.
TEST(StudyPresets, ConvergenceSizeFilesAreTwoPointsOnLargerSamples) {
  for (const auto& [name, width] : std::vector<std::pair<std::string, double>>{{"convergence_size", 8.0},
                                                                               {"convergence_size14", 14.0}}) {
    std::set<std::string> ids;
    for (const auto& r : studyFileRuns(name)) {
      ids.insert(r.id);
      const auto scene = perigrain::defaultScene(r.sets);
      EXPECT_EQ(scene.sample.width, width) << r.id;
      EXPECT_EQ(scene.sample.height, width) << r.id;
      EXPECT_EQ(scene.sample.horizon, 3.0) << r.id;
      EXPECT_EQ(scene.sample.nodes_per_diameter, 28) << r.id;
      EXPECT_EQ(scene.sample.notch_length, 1.0) << r.id;
    }
    std::set<std::string> expected;
    for (const char* cell : {"phi0.5_psi1", "phi0.7_psi4"})
      for (int seed : {1, 2, 3}) expected.insert(fmt::format("{}_s{}_npd28", cell, seed));
    EXPECT_EQ(ids, expected) << name;
  }
}

// convergence_packings.toml: seeds 4-6 of the two phi = 0.7 points at 28, 40 and 50 per
// diameter, on the convergence study's sample and horizon (new packings, not reruns).
TEST(StudyPresets, ConvergencePackingsAreNewSeedsAtThePhiSevenPoints) {
  std::set<std::string> ids, expected;
  for (const auto& r : studyFileRuns("convergence_packings")) {
    ids.insert(r.id);
    const auto scene = perigrain::defaultScene(r.sets);
    EXPECT_EQ(scene.sample.width, 4.0) << r.id;
    EXPECT_EQ(scene.sample.horizon, 3.0) << r.id;
    EXPECT_EQ(scene.sample.nodes_per_diameter, r.nodes_per_diameter) << r.id;
  }
  for (const char* cell : {"phi0.7_psi3", "phi0.7_psi4"})
    for (int seed : {4, 5, 6})
      for (int npd : {28, 40, 50}) expected.insert(fmt::format("{}_s{}_npd{}", cell, seed, npd));
  EXPECT_EQ(ids, expected);
}

TEST(StudyParse, NodesPerDiameterAxis) {
  const auto s = perigrain::parseStudy("[study]\nset = [\"sample.nodes_per_diameter=20\"]\n[[grid]]\nphi = [0.5]\n"
                                       "psi = [4.0]\nseeds = [1, 2]\nnodes_per_diameter = [8, 12]\n"
                                       "[[grid]]\nphi = [0.3]\npsi = [1.0]\nseeds = [1]\n",
                                       "s.toml");
  const auto runs = perigrain::expandStudy(s);
  std::vector<std::string> ids;
  for (const auto& r : runs) ids.push_back(r.id);
  // Seed-major, coarse to fine within a seed; a grid without the axis keeps its ids.
  const std::vector<std::string> expected{"phi0.5_psi4_s1_npd8", "phi0.5_psi4_s1_npd12", "phi0.3_psi1_s1",
                                          "phi0.5_psi4_s2_npd8", "phi0.5_psi4_s2_npd12"};
  EXPECT_EQ(ids, expected);
  // The axis overrides the study's own resolution; without it the study's set holds.
  EXPECT_EQ(perigrain::defaultScene(runs[1].sets).sample.nodes_per_diameter, 12);
  EXPECT_EQ(runs[1].nodes_per_diameter, 12);
  EXPECT_EQ(perigrain::defaultScene(runs[2].sets).sample.nodes_per_diameter, 20);
  EXPECT_EQ(runs[2].nodes_per_diameter, 0);
}

void expectStudyError(const std::string& text, int line, const std::string& key, const std::string& fragment) {
  try {
    (void)perigrain::expandStudy(perigrain::parseStudy(text, "s.toml"));
    ADD_FAILURE() << "accepted: " << text;
  } catch (const perigrain::SceneError& e) {
    EXPECT_EQ(e.line, line) << e.what();
    EXPECT_EQ(e.key, key) << e.what();
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(StudyParse, BadInputsNameLineAndKey) {
  const std::string grid = "[[grid]]\nphi = [0.5]\npsi = [1.0]\nseeds = [1]\n";
  expectStudyError("[study]\nnmae = \"x\"\n" + grid, 2, "study.nmae", "allowed keys in [study]");
  expectStudyError("[study]\nname = \"x\"\n[[grid]]\nphi = [0.95]\npsi = [1.0]\nseeds = [1]\n", 4, "grid.phi",
                   "0 < phi < 0.9");
  expectStudyError("[[grid]]\nphi = [0.5]\npsi = [1.0]\nseeds = [1.5]\n", 4, "grid.seeds", "integers");
  expectStudyError("[[grid]]\nphi = [0.5]\npsi = [1.0]\n", 1, "grid", "needs phi, psi and seeds");
  expectStudyError("[[grid]]\nphi = [0.5]\npsi = [1.0]\nseeds = [1]\ncolour = 3\n", 5, "grid.colour", "allowed keys");
  expectStudyError("[study]\nname = \"x\"\n", 1, "grid", "at least one [[grid]]");
  expectStudyError(grid + "nodes_per_diameter = [8, 2]\n", 5, "grid.nodes_per_diameter",
                   "4 <= nodes_per_diameter <= 400");
  expectStudyError(grid + "nodes_per_diameter = [12.5]\n", 5, "grid.nodes_per_diameter", "integers");
  expectStudyError(grid + "nodes_per_diameter = []\n", 5, "grid.nodes_per_diameter", "non-empty");
  expectStudyError("[study]\nscene = \"no_such_scene.toml\"\n" + grid, 2, "study.scene", "no such file");
  // A bad override is found by the scene parser before anything runs.
  try {
    (void)perigrain::expandStudy(perigrain::parseStudy("[study]\nset = [\"sample.nodes_per_diameter=2\"]\n" + grid, "s.toml"));
    ADD_FAILURE() << "accepted nodes_per_diameter=2";
  } catch (const perigrain::SceneError& e) {
    EXPECT_EQ(e.key, "sample.nodes_per_diameter") << e.what();
  }
}

TEST(StudyCli, BadInputExitsWithTwoAndWritesNothing) {
  const fs::path d = tempDir("cli");
  const fs::path bad = d / "bad.toml";
  std::ofstream(bad) << "[study]\nname = \"x\"\nwat = 1\n[[grid]]\nphi = [0.5]\npsi = [1.0]\nseeds = [1]\n";
  auto p = runBin({"study", bad.string(), "--out", (d / "o").string()}, d / "err.txt");
  EXPECT_EQ(p.code, 2) << p.err;
  EXPECT_NE(p.err.find("bad.toml:3:7"), std::string::npos) << p.err;
  EXPECT_FALSE(fs::exists(d / "o"));
  p = runBin({"study", "--preset", "nope", "--out", (d / "o").string()}, d / "err.txt");
  EXPECT_EQ(p.code, 2) << p.err;
  EXPECT_NE(p.err.find("allowed: smoke, quick, medium, paper, convergence"), std::string::npos) << p.err;
  p = runBin({"study", "--preset", "smoke", "--jobs", "0", "--out", (d / "o").string()}, d / "err.txt");
  EXPECT_EQ(p.code, 2) << p.err;
  EXPECT_FALSE(fs::exists(d / "o"));
  // No study named: an error, not the start of a preset's hours of runs.
  p = runBin({"study", "--jobs", "2", "--out", (d / "o").string()}, d / "err.txt");
  EXPECT_EQ(p.code, 2) << p.err;
  EXPECT_NE(p.err.find("give a study file"), std::string::npos) << p.err;
  EXPECT_NE(p.err.find("--preset NAME"), std::string::npos) << p.err;
  EXPECT_FALSE(fs::exists(d / "o"));
  fs::remove_all(d);
}

// ------------------------------------------------------------------ end to end

// Finished runs only: a run stopped by the study's SIGTERM also writes a summary.json
// (with stop_signal set) and a checkpoint, and is continued by the next call.
std::map<std::string, fs::file_time_type> summaryTimes(const fs::path& dir) {
  std::map<std::string, fs::file_time_type> t;
  for (const auto& e : fs::directory_iterator(dir / "runs")) {
    const fs::path p = e.path() / "summary.json";
    if (!fs::exists(p)) continue;
    std::ifstream f(p);
    const json j = json::parse(f, nullptr, false);
    if (j.is_object() && j.value("stop_signal", 0) == 0) t[e.path().filename().string()] = fs::last_write_time(p);
  }
  return t;
}

// aggregate.csv against the runs' own summary.json and against the damage fields.
void checkAggregate(const fs::path& dir, std::size_t expected_samples) {
  const Csv agg = readCsv(dir / "aggregate.csv");
  const std::vector<std::string> lead{"phi", "psi", "d", "d_std", "broken_matrix", "broken_grain", "broken_interface",
                                      "broken_inter_grain", "samples"};
  ASSERT_GE(agg.header.size(), lead.size());
  for (std::size_t i = 0; i < lead.size(); ++i) EXPECT_EQ(agg.header[i], lead[i]);
  ASSERT_EQ(agg.rows.size(), 4u);
  std::size_t samples = 0;
  for (std::size_t r = 0; r < agg.rows.size(); ++r) {
    const double phi = std::stod(agg.at(r, "phi")), psi = std::stod(agg.at(r, "psi"));
    std::int64_t b[4] = {0, 0, 0, 0}, ng = 0, nt = 0, field_total = 0, reached[4] = {0, 0, 0, 0};
    int n = 0;
    for (const auto& e : fs::directory_iterator(dir / "runs")) {
      if (!fs::exists(e.path() / "summary.json")) continue;
      const json j = json::parse(readFile(e.path() / "summary.json"));
      if (j["phi_target"].get<double>() != phi || j["psi"].get<double>() != psi) continue;
      ++n;
      const char* cls[] = {"matrix", "grain", "interface", "inter_grain"};
      for (int c = 0; c < 4; ++c) b[c] += j["broken_bonds"][cls[c]].get<std::int64_t>();
      const char* types[] = {"grains_reached", "grains_crossed", "grains_deflected", "grains_bypassed"};
      for (int t = 0; t < 4; ++t) reached[t] += j[types[t]].get<std::int64_t>();
      ng += j["damage_grain_N_g"].get<std::int64_t>();
      nt += j["damage_total_N_tot"].get<std::int64_t>();
      // Independent of the summary: the exported final damage field sums to N_tot.
      const Csv dmg = readCsv(dir / "post" / e.path().filename() / "damage.csv");
      for (std::size_t k = 0; k < dmg.rows.size(); ++k) field_total += std::stoll(dmg.at(k, "n"));
    }
    EXPECT_EQ(std::stoll(agg.at(r, "samples")), n);
    samples += n;
    EXPECT_EQ(std::stoll(agg.at(r, "broken_matrix")), b[0]);
    EXPECT_EQ(std::stoll(agg.at(r, "broken_grain")), b[1]);
    EXPECT_EQ(std::stoll(agg.at(r, "broken_interface")), b[2]);
    EXPECT_EQ(std::stoll(agg.at(r, "broken_inter_grain")), b[3]);
    // n(x) counts each broken bond at both ends: N_tot = 2 x broken bonds, and a grain node
    // gets both ends of a grain or inter-grain bond and one end of an interface bond.
    EXPECT_EQ(nt, 2 * (b[0] + b[1] + b[2] + b[3]));
    EXPECT_EQ(ng, 2 * b[1] + b[2] + 2 * b[3]);
    EXPECT_EQ(field_total, nt);
    EXPECT_DOUBLE_EQ(std::stod(agg.at(r, "d")), static_cast<double>(ng) / nt);  // Eq. 8, cumulated
    EXPECT_EQ(std::stod(agg.at(r, "d_std")), 0.0);  // one sample each
    // Every reached grain is of one of the three crack-pattern types; the shares are
    // the cell's sums over its runs.
    EXPECT_EQ(reached[0], reached[1] + reached[2] + reached[3]);
    EXPECT_EQ(std::stoll(agg.at(r, "grains_reached")), reached[0]);
    ASSERT_GT(reached[0], 0) << "the crack reached no grain: the crack-pattern columns went untested";
    EXPECT_DOUBLE_EQ(std::stod(agg.at(r, "crossed_fraction")), static_cast<double>(reached[1]) / reached[0]);
    EXPECT_DOUBLE_EQ(std::stod(agg.at(r, "bypassed_fraction")), static_cast<double>(reached[3]) / reached[0]);
    // Soft grains are crossed, hard ones are not (paper Fig. 3 and 4).
    if (psi < 1) EXPECT_GT(reached[1], 0) << phi << " " << psi;
    if (psi > 3) EXPECT_EQ(reached[1], 0) << phi << " " << psi;
    // Soft grains break, hard grains do not (paper Fig. 3 and 4).
    if (psi < 1) EXPECT_GT(b[1], 0) << phi << " " << psi;
    if (psi > 3) EXPECT_EQ(b[1], 0) << phi << " " << psi;
  }
  EXPECT_EQ(samples, expected_samples);
}

TEST(StudyEndToEnd, SmokeAggregatesAndResumes) {
  const fs::path d = tempDir("smoke");
  const fs::path out = d / "study";
  auto p = runBin({"study", "--preset", "smoke", "--jobs", "2", "--out", out.string(), "--no-figures"}, d / "err1.txt");
  ASSERT_EQ(p.code, 0) << p.err;
  checkAggregate(out, 4);
  EXPECT_EQ(readCsv(out / "runs.csv").rows.size(), 4u);
  // The progress line (stderr is a file here: one line per change): runs done,
  // skipped, failed, running, elapsed and an ETA, "?" until a run has finished.
  EXPECT_NE(p.err.find("study: 0/4 runs done (0 skipped, 0 failed), 2 running, elapsed 0s, ETA ?\n"),
            std::string::npos) << p.err;
  EXPECT_NE(p.err.find("study: 1/4 runs done (0 skipped, 0 failed), "), std::string::npos) << p.err;
  EXPECT_NE(p.err.find("study: 4/4 runs done (0 skipped, 0 failed), 0 running, elapsed "), std::string::npos) << p.err;
  EXPECT_NE(p.err.find(", ETA 0s\n"), std::string::npos) << p.err;

  // A manifest as earlier versions wrote it (phi and psi to 17 digits) is the same
  // study: it resumes instead of being refused. --quiet prints no progress.
  {
    std::string m = readFile(out / "manifest.csv");
    int replaced = 0;
    for (const std::string from : {",0.3,", "phi=0.3;"})
      for (std::size_t at = m.find(from); at != std::string::npos; at = m.find(from, at + 1), ++replaced)
        m.replace(at + from.size() - 4, 3, "0.29999999999999999");
    EXPECT_EQ(replaced, 4) << m;  // the phi column and the set of the two phi = 0.3 runs
    std::ofstream(out / "manifest.csv", std::ios::binary) << m;
    p = runBin({"study", "--preset", "smoke", "--out", out.string(), "--no-figures", "--quiet"}, d / "err0.txt");
    ASSERT_EQ(p.code, 0) << p.err;
    EXPECT_EQ(p.err.find("runs done"), std::string::npos) << p.err;
    EXPECT_EQ(p.err.find("holds another study"), std::string::npos) << p.err;
  }

  // Resume: delete one run; only that one runs again.
  auto before = summaryTimes(out);
  ASSERT_EQ(before.size(), 4u);
  const std::string victim = before.begin()->first;
  fs::remove_all(out / "runs" / victim);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  p = runBin({"study", "--preset", "smoke", "--jobs", "2", "--out", out.string(), "--no-figures"}, d / "err2.txt");
  ASSERT_EQ(p.code, 0) << p.err;
  EXPECT_NE(p.err.find("3 already finished (skipped)"), std::string::npos) << p.err;
  EXPECT_NE(p.err.find("1 to run"), std::string::npos) << p.err;
  const auto after = summaryTimes(out);
  ASSERT_EQ(after.size(), 4u);
  for (const auto& [id, t] : before)
    if (id != victim) EXPECT_EQ(after.at(id), t) << id << " was rerun";
  checkAggregate(out, 4);

  // Another study in the same directory is refused.
  p = runBin({"study", "--preset", "quick", "--out", out.string()}, d / "err3.txt");
  EXPECT_EQ(p.code, 2) << p.err;
  EXPECT_NE(p.err.find("holds another study"), std::string::npos) << p.err;

  // --aggregate alone gives the same table.
  const std::string agg = readFile(out / "aggregate.csv");
  fs::remove(out / "aggregate.csv");
  p = runBin({"study", "--aggregate", out.string(), "--no-figures"}, d / "err4.txt");
  ASSERT_EQ(p.code, 0) << p.err;
  EXPECT_EQ(readFile(out / "aggregate.csv"), agg);
  fs::remove_all(d);
}

TEST(StudyEndToEnd, KilledStudyResumesWhereItStopped) {
  const fs::path d = tempDir("kill");
  const fs::path out = d / "study";
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const std::string err = (d / "err1.txt").string();
    freopen(err.c_str(), "w", stderr);
    freopen("/dev/null", "w", stdout);
    // One thread: OpenMP teams crawl on an oversubscribed machine.
    execl(PERIGRAIN_BIN, PERIGRAIN_BIN, "study", "--preset", "smoke", "--jobs", "1", "--threads", "1", "--out",
          out.c_str(), "--no-figures", static_cast<char*>(nullptr));
    _exit(127);
  }
  // Wait for the first finished run, then stop the study in the middle of the second.
  const auto t0 = std::chrono::steady_clock::now();
  std::size_t finished = 0;
  while (std::chrono::steady_clock::now() - t0 < std::chrono::seconds(300)) {
    finished = fs::exists(out / "runs") ? summaryTimes(out).size() : 0;
    if (finished >= 1) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGTERM);  // also when the wait timed out: leave no study behind
  int st = 0;
  waitpid(pid, &st, 0);
  ASSERT_GE(finished, 1u);
  ASSERT_TRUE(WIFEXITED(st));
  const auto before = summaryTimes(out);
  if (before.size() < 4u) EXPECT_EQ(WEXITSTATUS(st), 5) << readFile(d / "err1.txt");
  EXPECT_FALSE(fs::exists(out / "aggregate.csv"));  // no aggregate of a half study

  const auto p = runBin({"study", "--preset", "smoke", "--jobs", "2", "--out", out.string(), "--no-figures"}, d / "err2.txt");
  ASSERT_EQ(p.code, 0) << p.err;
  EXPECT_NE(p.err.find(std::to_string(before.size()) + " already finished (skipped)"), std::string::npos) << p.err;
  const auto after = summaryTimes(out);
  for (const auto& [id, t] : before) EXPECT_EQ(after.at(id), t) << id << " was rerun";
  checkAggregate(out, 4);
  fs::remove_all(d);
}

TEST(StudyEndToEnd, FailedRunsAreRecordedNotRetriedAndUnfinishedRunsExcluded) {
  const fs::path d = tempDir("fail");
  // A launcher that always fails: every run ends without a summary.json.
  auto p = runBin({"study", "--preset", "smoke", "--mpi", "1", "--mpi-launcher", "/bin/false", "--out",
                   (d / "a").string(), "--no-figures"},
                  d / "err1.txt");
  EXPECT_EQ(p.code, 1) << p.err;
  EXPECT_NE(p.err.find("FAILED with exit code 1"), std::string::npos) << p.err;
  int marks = 0;
  for (const auto& e : fs::directory_iterator(d / "a" / "runs")) marks += e.path().extension() == ".failed";
  EXPECT_EQ(marks, 4);
  const Csv agg = readCsv(d / "a" / "aggregate.csv");
  ASSERT_EQ(agg.rows.size(), 4u);
  for (std::size_t r = 0; r < 4; ++r) EXPECT_EQ(agg.at(r, "samples"), "0");
  p = runBin({"study", "--preset", "smoke", "--out", (d / "a").string(), "--no-figures"}, d / "err2.txt");
  EXPECT_EQ(p.code, 1) << p.err;
  EXPECT_NE(p.err.find("4 failed before (not retried"), std::string::npos) << p.err;
  EXPECT_NE(p.err.find("0 to run"), std::string::npos) << p.err;

  // Runs stopped by max_steps (exit 4, summary written) are listed but not aggregated.
  const fs::path study = d / "short.toml";
  std::ofstream(study) << "[study]\nname = \"short\"\nset = [\"sample.width=3.0\", \"sample.height=3.0\", "
                          "\"sample.nodes_per_diameter=8\", \"solver.max_steps=20\", \"output.snapshots=0\"]\n"
                          "[[grid]]\nphi = [0.5]\npsi = [0.25]\nseeds = [1, 2]\n";
  p = runBin({"study", study.string(), "--out", (d / "b").string(), "--no-figures"}, d / "err3.txt");
  EXPECT_EQ(p.code, 0) << p.err;
  const Csv agg2 = readCsv(d / "b" / "aggregate.csv");
  ASSERT_EQ(agg2.rows.size(), 1u);
  EXPECT_EQ(agg2.at(0, "samples"), "0");
  EXPECT_EQ(agg2.at(0, "excluded"), "2");
  const Csv runs = readCsv(d / "b" / "runs.csv");
  ASSERT_EQ(runs.rows.size(), 2u);
  EXPECT_EQ(runs.at(0, "status"), "not_full_failure");
  fs::remove_all(d);
}

// A study over nodes_per_diameter: one aggregate row per (phi, psi, resolution), each the
// runs at that resolution only.
TEST(StudyEndToEnd, ResolutionAxisAggregatesPerResolution) {
  const fs::path d = tempDir("npd");
  const fs::path study = d / "conv.toml";
  std::ofstream(study) << "[study]\nname = \"conv\"\nset = [\"sample.width=3.0\", \"sample.height=3.0\", "
                          "\"sample.notch_length=0.5\", \"output.snapshots=0\"]\n"
                          "[[grid]]\nphi = [0.5]\npsi = [0.25]\nseeds = [1, 2]\nnodes_per_diameter = [6, 8]\n";
  auto p = runBin({"study", study.string(), "--jobs", "2", "--out", (d / "o").string(), "--no-figures"}, d / "err.txt");
  ASSERT_EQ(p.code, 0) << p.err;
  const std::string manifest = readFile(d / "o" / "manifest.csv");
  EXPECT_EQ(manifest.rfind("id,phi,psi,seed,nodes_per_diameter,scene,sets\n", 0), 0u) << manifest;
  const Csv runs = readCsv(d / "o" / "runs.csv");
  ASSERT_EQ(runs.rows.size(), 4u);
  ASSERT_EQ(runs.header.back(), "nodes_per_diameter");
  const Csv agg = readCsv(d / "o" / "aggregate.csv");
  ASSERT_EQ(agg.header.back(), "nodes_per_diameter");
  ASSERT_EQ(agg.rows.size(), 2u);
  for (std::size_t r = 0; r < 2; ++r) {
    const int npd = std::stoi(agg.at(r, "nodes_per_diameter"));
    EXPECT_EQ(npd, r == 0 ? 6 : 8);
    EXPECT_EQ(agg.at(r, "samples"), "2");
    std::int64_t ng = 0, nt = 0, nodes = 0;
    for (std::int64_t seed : {1, 2}) {
      const fs::path run = d / "o" / "runs" / ("phi0.5_psi0.25_s" + std::to_string(seed) + "_npd" + std::to_string(npd));
      const json j = json::parse(readFile(run / "summary.json"));
      ng += j["damage_grain_N_g"].get<std::int64_t>();
      nt += j["damage_total_N_tot"].get<std::int64_t>();
      nodes = j["nodes"].get<std::int64_t>();
    }
    EXPECT_EQ(nodes, (3 * npd) * (3 * npd)) << npd;  // the run was meshed at its resolution
    ASSERT_GT(nt, 0);
    EXPECT_DOUBLE_EQ(std::stod(agg.at(r, "d")), static_cast<double>(ng) / nt) << npd;
  }
  fs::remove_all(d);
}

TEST(StudyEndToEnd, EmitSlurmWritesOneTaskPerRun) {
  const fs::path d = tempDir("slurm");
  auto p = runBin({"study", "--preset", "smoke", "--emit-slurm", "--mpi", "4", "--threads", "2",
                   "--slurm-max-parallel", "2", "--out", d.string() + "/s"},
                  d / "err.txt");
  ASSERT_EQ(p.code, 0) << p.err;
  const std::string sb = readFile(d / "s" / "slurm" / "study.sbatch");
  EXPECT_NE(sb.find("#SBATCH --array=0-3%2"), std::string::npos) << sb;
  EXPECT_NE(sb.find("#SBATCH --ntasks=4"), std::string::npos) << sb;
  EXPECT_NE(sb.find("#SBATCH --cpus-per-task=2"), std::string::npos) << sb;
  EXPECT_NE(sb.find("srun "), std::string::npos) << sb;
  EXPECT_NE(sb.find("study --aggregate"), std::string::npos) << sb;
  EXPECT_NE(sb.find("#SBATCH --time=04:00:00"), std::string::npos) << sb;
  EXPECT_NE(sb.find("#SBATCH --mem=4G"), std::string::npos) << sb;
  EXPECT_NE(sb.find("#SBATCH --signal=TERM@"), std::string::npos) << sb;
  EXPECT_NE(sb.find("##SBATCH --partition="), std::string::npos) << sb;
  EXPECT_NE(sb.find("##SBATCH --account="), std::string::npos) << sb;
  const std::string agg = readFile(d / "s" / "slurm" / "aggregate.sbatch");
  EXPECT_NE(agg.find("study --aggregate"), std::string::npos) << agg;
  const std::string submit = readFile(d / "s" / "slurm" / "submit.sh");
  EXPECT_NE(submit.find("sbatch --dependency=afterok:"), std::string::npos) << submit;
  EXPECT_NE(submit.find("aggregate.sbatch"), std::string::npos) << submit;
  const auto manifest = split(readFile(d / "s" / "slurm" / "manifest.tsv"), '\n');
  EXPECT_EQ(manifest.size(), 1u + 4u + 1u);  // header, 4 tasks, trailing empty
  for (int i = 0; i < 4; ++i) {
    const auto args = split(readFile(d / "s" / "slurm" / "tasks" / (std::to_string(i) + ".args")), '\n');
    ASSERT_GE(args.size(), 4u);
    EXPECT_EQ(args[0], "run");
    EXPECT_EQ(args[args.size() - 2], "--quiet");  // ARGS[-2] in the script is the --out directory
  }
  EXPECT_FALSE(fs::exists(d / "s" / "runs" / "phi0.3_psi0.25_s1"));  // nothing ran
  fs::remove_all(d);
}

// A script or argument file names no path of the machine it was written on but the
// binary's: the study directory moved elsewhere is submitted from there (fake sbatch
// and srun record what they are given), its array task runs the sample into that
// directory, and every number is the shortest decimal of its double (0.3, not
// 0.29999999999999999).
TEST(StudyEndToEnd, EmitSlurmPathsAreRelativeToTheStudyDirectory) {
  const fs::path d = tempDir("slurm_relative");
  fs::create_directories(d / "scenes");
  fs::create_directories(d / "studies");
  {
    std::ofstream(d / "scenes" / "tiny.toml") << "[sample]\nwidth = 3.0\nheight = 3.0\nnodes_per_diameter = 8\n"
                                                 "notch_length = 0.5\n[output]\nsnapshots = 0\n";
    std::ofstream(d / "studies" / "s.toml") << "[study]\nname = \"rel\"\nscene = \"../scenes/tiny.toml\"\n"
                                               "[[grid]]\nphi = [0.3]\npsi = [0.1, 4.0]\nseeds = [1]\n";
  }
  auto p = runBin({"study", (d / "studies" / "s.toml").string(), "--emit-slurm", "--out", (d / "s").string()},
                  d / "err.txt");
  ASSERT_EQ(p.code, 0) << p.err;
  // The study directory moves; nothing in slurm/ may still point at the old place.
  fs::rename(d / "s", d / "moved");
  const fs::path root = d / "moved";
  const std::string old_place = (d / "s").string();
  for (const auto& e : fs::recursive_directory_iterator(root / "slurm")) {
    if (!e.is_regular_file()) continue;
    const std::string text = readFile(e.path());
    EXPECT_EQ(text.find(old_place), std::string::npos) << e.path() << ":\n" << text;
    // The one absolute path: the binary (a line's first '/' begins it).
    for (const auto& line : split(text, '\n'))
      for (std::size_t at = line.find(" /"); at != std::string::npos; at = line.find(" /", at + 1))
        EXPECT_EQ(line.compare(at + 1, std::string(PERIGRAIN_BIN).size(), PERIGRAIN_BIN), 0)
            << e.path() << ": " << line;
  }
  const auto args = split(readFile(root / "slurm" / "tasks" / "0.args"), '\n');
  ASSERT_GE(args.size(), 4u);
  EXPECT_EQ(args[1], "../scenes/tiny.toml");  // the scene, relative to the study directory
  EXPECT_EQ(args[args.size() - 3], "runs/phi0.3_psi0.1_s1");
  std::set<std::string> sets;
  for (std::size_t i = 0; i + 1 < args.size(); ++i)
    if (args[i] == "--set") sets.insert(args[i + 1]);
  EXPECT_TRUE(sets.count("sample.grains.phi=0.3")) << readFile(root / "slurm" / "tasks" / "0.args");
  EXPECT_TRUE(sets.count("materials.psi=0.1")) << readFile(root / "slurm" / "tasks" / "0.args");
  for (const auto& kv : sets) {
    const std::string v = kv.substr(kv.find('=') + 1);
    EXPECT_EQ(fmt::format("{}", std::stod(v)), v) << kv << " is not the shortest decimal of its value";
  }
  const auto manifest = split(readFile(root / "slurm" / "manifest.tsv"), '\n');
  ASSERT_GE(manifest.size(), 3u);
  EXPECT_EQ(manifest[1], "0\tphi0.3_psi0.1_s1\t0.3\t0.1\t1\truns/phi0.3_psi0.1_s1");
  // Fake sbatch and srun: sbatch records its working directory and arguments.
  const fs::path bin = d / "fakebin";
  fs::create_directories(bin);
  std::ofstream(bin / "sbatch") << "#!/bin/bash\necho \"$PWD $*\" >> " << (d / "sbatch.log").string()
                                << "\necho 42\n";
  std::ofstream(bin / "srun") << "#!/bin/bash\nexec \"$@\"\n";
  for (const char* f : {"sbatch", "srun"}) fs::permissions(bin / f, fs::perms::owner_all, fs::perm_options::add);
  const std::string path = "PATH='" + bin.string() + "':\"$PATH\" ";
  ASSERT_EQ(std::system(("cd / && " + path + "bash '" + (root / "slurm" / "submit.sh").string() + "'").c_str()), 0);
  const auto submitted = split(readFile(d / "sbatch.log"), '\n');
  ASSERT_GE(submitted.size(), 2u);
  EXPECT_EQ(submitted[0], root.string() + " --parsable slurm/study.sbatch");
  EXPECT_EQ(submitted[1], root.string() + " --dependency=afterok:42 slurm/aggregate.sbatch");
  // The array task as Slurm starts it: in the submission directory.
  const std::string task = "cd / && " + path + "SLURM_ARRAY_TASK_ID=0 SLURM_SUBMIT_DIR='" + root.string() +
                           "' OMP_NUM_THREADS=1 bash '" + (root / "slurm" / "study.sbatch").string() + "' > '" +
                           (d / "task.log").string() + "' 2>&1";
  EXPECT_EQ(std::system(task.c_str()), 0) << readFile(d / "task.log");
  EXPECT_TRUE(fs::exists(root / "runs" / "phi0.3_psi0.1_s1" / "summary.json")) << readFile(d / "task.log");
  // Submitted from anywhere else, a task refuses to start.
  const std::string astray = "cd / && " + path + "SLURM_ARRAY_TASK_ID=1 SLURM_SUBMIT_DIR=/ bash '" +
                             (root / "slurm" / "study.sbatch").string() + "' > /dev/null 2>&1";
  const int st = std::system(astray.c_str());
  EXPECT_EQ(WIFEXITED(st) ? WEXITSTATUS(st) : -1, 2);
  EXPECT_FALSE(fs::exists(root / "runs" / "phi0.3_psi4_s1" / "summary.json"));
  fs::remove_all(d);
}

}  // namespace
