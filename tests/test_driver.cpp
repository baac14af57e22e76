// End-to-end tests of the `perigrain` binary, run as a user would run it
// (fork/exec, exit code, stderr, files left in the output directory):
//   Table/DriverBadInput.*, DriverTest.*, DriverCli.*   fast (ms each): bad inputs (exit 2,
//                      message, no output dir), --check, --help, max_steps, --out edge cases
//   DriverEndToEnd.*   slow (seconds each): full failure runs of a small sample, their
//                      outputs, layout/thread equivalence, and the psi physics.
// Filter the slow ones out with --gtest_filter=-DriverEndToEnd.* (ctest -E DriverEndToEnd).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <hdf5.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "harness/scene/scene.hpp"
#include "support/run_process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

using namespace perigrain_test;  // ProcResult, runPerigrain, readFile, ... (tests/support/run_process.hpp)

std::string testName() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = std::string(info->test_suite_name()) + "_" + info->name();
  for (char& c : name)
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  return name;
}

// One fresh directory per test (pid in the name: ctest may run tests in parallel):
// root/work is the driver's cwd, root/capture holds its stdout/stderr.
class DriverTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("perigrain_driver_" + testName() + "_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(work());
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(root_, ec);
  }
  fs::path work() const { return root_ / "work"; }
  fs::path capture() const { return root_ / "capture"; }
  ProcResult run(const std::vector<std::string>& args, std::map<std::string, std::string> env = {}) {
    return runPerigrain(args, work(), capture(), std::move(env));
  }
  fs::path root_;
};

// ------------------------------------------------------------------ bad inputs

struct BadCase {
  std::string name;
  std::string scene;  // scene.toml text; empty: no scene file (the default scene runs)
  std::vector<std::string> args;  // after `run [scene.toml]`, before `--out DIR`
  std::vector<std::string> expect;  // substrings of stderr: the dotted key, a word of the allowed range
  std::map<std::string, std::string> files = {};  // extra files written next to scene.toml
};

void PrintTo(const BadCase& c, std::ostream* os) { *os << c.name; }

// A packing in the format of harness/sample/packing.hpp (readPacking): "# key = value"
// comments with box_width, box_height, phi0, then "id,x,y,r" and one row per disk.
std::string packingCsv(const std::vector<std::string>& rows) {
  std::string s =
      "# version = perigrain-pack 1\n# box_width = 4\n# box_height = 4\n# phi0 = 0.8\n# N = " +
      std::to_string(rows.size()) + "\nid,x,y,r\n";
  for (const auto& r : rows) s += r + "\n";
  return s;
}

const std::string kSmallPackingScene =
    "[sample]\nwidth = 4.0\nheight = 4.0\nnodes_per_diameter = 8\n[sample.grains]\nphi = 0.05\n"
    "packing = \"grains.csv\"\n";

std::vector<BadCase> badCases() {
  const std::string S = "[sample]\n";
  return {
      {"toml_syntax_error", "[sample\nwidth = 4.0\n", {}, {"TOML syntax error", "scene.toml:1"}},
      {"unknown_key", S + "width = 4.0\nwidht = 4.0\n", {}, {"sample.widht", "allowed", "sample.width", "scene.toml:3"}},
      {"unknown_section", "[sampel]\nwidth = 4.0\n", {}, {"sampel", "unknown section", "allowed", "[sample]"}},
      {"wrong_type", S + "width = \"four\"\n", {}, {"sample.width", "wrong type", "number"}},
      {"negative_width", S + "width = -4.0\n", {}, {"sample.width", "0 < width"}},
      {"zero_height", S + "height = 0\n", {}, {"sample.height", "0 < height"}},
      {"nodes_per_diameter_2", S + "nodes_per_diameter = 2\n", {}, {"sample.nodes_per_diameter", "4 <= nodes_per_diameter"}},
      {"horizon_0_5", S + "horizon = 0.5\n", {}, {"sample.horizon", "1 <= horizon <= 8"}},
      {"horizon_9", S + "horizon = 9\n", {}, {"sample.horizon", "1 <= horizon <= 8"}},
      {"phi_0", "[sample.grains]\nphi = 0\n", {}, {"sample.grains.phi", "0 < phi < 0.9"}},
      {"phi_0_95", "[sample.grains]\nphi = 0.95\n", {}, {"sample.grains.phi", "0 < phi < 0.9"}},
      {"psi_0", "[materials]\npsi = 0\n", {}, {"materials.psi", "0 < psi"}},
      {"psi_minus_2", "[materials]\npsi = -2.0\n", {}, {"materials.psi", "0 < psi"}},
      {"missing_packing_file", "[sample.grains]\npacking = \"no_such_packing.csv\"\n", {},
       {"sample.grains.packing", "no_such_packing.csv", "does not exist"}},
      {"notch_longer_than_width", S + "width = 4.0\nnotch_length = 5.0\n", {},
       {"sample.notch_length", "notch_length < width"}},
      {"dt_factor_1_5_without_force_dt", "[solver]\ndt_factor = 1.5\n", {},
       {"solver.dt_factor", "dt_factor <= 1", "force_dt"}},
      {"method_unknown", "[solver]\nmethod = \"implicit\"\n", {}, {"solver.method", "snapback", "event"}},
      {"phi_above_packing_phi0", "[sample.grains]\nphi = 0.85\n", {}, {"sample.grains.phi", "phi0"}},
      {"grid_too_small_for_grips", S + "height = 1.0\nnodes_per_diameter = 4\n", {}, {"sample.height", "at least"}},
      {"packing_grain_outside_box", kSmallPackingScene, {},
       {"grains.csv", "outside", "sample.grains.packing"},
       {{"grains.csv", packingCsv({"0,1,1,0.5", "1,2,2,0.5", "2,6.5,2,0.5"})}}},
      {"missing_scene_file", "", {"no_such_scene.toml"}, {"no_such_scene.toml", "does not exist"}},
      // Command line.
      {"layout_foo", "", {"--layout", "foo"}, {"--layout", "foo", "csr", "stencil", "mask"}},
      {"set_without_equals", "", {"--set", "sample.width"}, {"sample.width", "malformed override", "section.key=value"}},
      {"set_phi_0_95", "", {"--set", "sample.grains.phi=0.95"}, {"--set", "sample.grains.phi", "0 < phi < 0.9"}},
      {"set_horizon_9", "", {"--set", "sample.horizon=9"}, {"--set", "sample.horizon", "1 <= horizon <= 8"}},
      {"set_psi_minus_2", "", {"--set", "materials.psi=-2"}, {"--set", "materials.psi", "0 < psi"}},
      {"set_unknown_key", "", {"--set", "sample.widht=3"}, {"sample.widht", "did you mean 'sample.width'"}},
      {"set_wrong_type", "", {"--set", "sample.nodes_per_diameter=10.5"},
       {"sample.nodes_per_diameter", "wrong type", "integer"}},
      {"set_on_scene_file_negative_width", S + "width = 4.0\n", {"--set", "sample.width=-1"},
       {"--set", "sample.width", "0 < width"}},
  };
}

class DriverBadInput : public DriverTest, public ::testing::WithParamInterface<BadCase> {};

TEST_P(DriverBadInput, ExitsTwoWithMessageAndWritesNothing) {
  const BadCase& c = GetParam();
  std::vector<std::string> args{"run"};
  if (!c.scene.empty()) {
    writeFile(work() / "scene.toml", c.scene);
    args.push_back("scene.toml");
  }
  for (const auto& [name, text] : c.files) writeFile(work() / name, text);
  args.insert(args.end(), c.args.begin(), c.args.end());
  const fs::path out = work() / "out_dir";
  args.push_back("--out");
  args.push_back(out.string());
  const auto before = listTree(work());

  const ProcResult r = run(args);

  EXPECT_EQ(r.exit_code, 2) << r.describe();
  EXPECT_EQ(r.term_signal, 0) << r.describe();
  EXPECT_FALSE(fs::exists(out)) << "the output directory was created for rejected input\n" << r.describe();
  EXPECT_EQ(listTree(work()), before) << "files were left behind in the working directory";
  EXPECT_FALSE(contains(r.err, "terminate called")) << r.describe();
  for (std::size_t i = 0; i < c.expect.size(); ++i) {
    EXPECT_TRUE(contains(r.err, c.expect[i])) << "stderr lacks '" << c.expect[i] << "'\n" << r.describe();
  }
}

INSTANTIATE_TEST_SUITE_P(Table, DriverBadInput, ::testing::ValuesIn(badCases()),
                         [](const ::testing::TestParamInfo<BadCase>& i) { return i.param.name; });

// The packing case above must fail for the bad row only: the same file without it is accepted.
TEST_F(DriverTest, ValidSmallPackingIsAccepted) {
  writeFile(work() / "scene.toml", kSmallPackingScene);
  writeFile(work() / "grains.csv", packingCsv({"0,1,1,0.5", "1,2,2,0.5"}));
  const ProcResult r = run({"run", "scene.toml", "--check", "--out", (work() / "out_dir").string()});
  EXPECT_EQ(r.exit_code, 0) << r.describe();
  EXPECT_TRUE(contains(r.out, "grains.csv")) << r.describe();
  EXPECT_FALSE(fs::exists(work() / "out_dir"));
}

// ------------------------------------------------------------------ --check, --help

std::optional<double> numberAfter(const std::string& text, const std::string& label) {
  std::smatch m;
  const std::regex re("(^|\\n)" + label + "\\s+([-+0-9.eE]+)");
  if (!std::regex_search(text, m, re)) return std::nullopt;
  return std::stod(m[2].str());
}

using DriverCli = DriverTest;

TEST_F(DriverCli, CheckDefaultScenePrintsSizesAndWritesNothing) {
  const fs::path out = work() / "checked";
  const ProcResult r = run({"run", "--check", "--out", out.string()});
  ASSERT_EQ(r.exit_code, 0) << r.describe();
  std::smatch m;
  ASSERT_TRUE(std::regex_search(r.out, m, std::regex("grid\\s+(\\d+) x (\\d+) nodes"))) << r.out;
  const double nx = std::stod(m[1].str()), ny = std::stod(m[2].str());
  EXPECT_EQ(nx, 8 * 16);  // default scene: width 8, 16 nodes per diameter
  EXPECT_EQ(ny, 8 * 16);
  const auto nodes = numberAfter(r.out, "nodes"), bonds = numberAfter(r.out, "bonds"),
             sigma_m = numberAfter(r.out, "sigma_m");
  ASSERT_TRUE(nodes && bonds && sigma_m) << r.out;
  EXPECT_EQ(*nodes, nx * ny);
  // m = 3: 28 neighbours, 14 per node pair direction; fewer at the edges and across the notch.
  EXPECT_GT(*bonds, 10 * *nodes);
  EXPECT_LT(*bonds, 14 * *nodes);
  EXPECT_GT(*sigma_m, 0);
  EXPECT_FALSE(fs::exists(out));
  EXPECT_TRUE(listTree(work()).empty()) << "--check wrote files";

  // Without --out: the default output directory "out" is not created either.
  const ProcResult r2 = run({"run", "--check"});
  EXPECT_EQ(r2.exit_code, 0) << r2.describe();
  EXPECT_TRUE(listTree(work()).empty()) << "--check wrote files";
}

// The snap-back regime warnings (thresholds from `perigrain verify --full`): the
// default loading rate is flagged with its estimated lag, a slow rate is not, and a
// large kappa is; the event solver (quasi-static by construction) gets none.
TEST_F(DriverCli, CheckWarnsAboutSnapbackRegimes) {
  auto warnings = [](const std::string& out) {
    std::vector<std::string> w;
    std::istringstream in(out);
    for (std::string l; std::getline(in, l);)
      if (l.rfind("warning", 0) == 0) w.push_back(l);
    return w;
  };
  auto mentions = [](const std::vector<std::string>& w, const std::string& key) {
    return std::any_of(w.begin(), w.end(), [&](const std::string& l) { return contains(l, key); });
  };
  const ProcResult def = run({"run", "--check"});
  ASSERT_EQ(def.exit_code, 0) << def.describe();
  EXPECT_TRUE(mentions(warnings(def.out), "loading.strain_rate")) << def.out;
  const ProcResult slow = run({"run", "--check", "--set", "loading.strain_rate=1e-7"});
  ASSERT_EQ(slow.exit_code, 0) << slow.describe();
  EXPECT_FALSE(mentions(warnings(slow.out), "loading.strain_rate")) << slow.out;
  EXPECT_FALSE(mentions(warnings(slow.out), "kappa_fraction")) << slow.out;
  const ProcResult kappa = run({"run", "--check", "--set", "loading.strain_rate=1e-7", "--set",
                                "solver.kappa_fraction=0.2"});
  ASSERT_EQ(kappa.exit_code, 0) << kappa.describe();
  EXPECT_TRUE(mentions(warnings(kappa.out), "kappa_fraction")) << kappa.out;
  const ProcResult event = run({"run", "--check", "--set", "solver.method=event"});
  ASSERT_EQ(event.exit_code, 0) << event.describe();
  EXPECT_TRUE(warnings(event.out).empty()) << event.out;
}

TEST_F(DriverCli, HelpAndMissingSubcommand) {
  const ProcResult run_help = run({"run", "--help"});
  EXPECT_EQ(run_help.exit_code, 0) << run_help.describe();
  EXPECT_TRUE(contains(run_help.out, "--layout") && contains(run_help.out, "--set") &&
              contains(run_help.out, "--check"))
      << run_help.describe();
  const ProcResult pack_help = run({"pack", "--help"});
  EXPECT_EQ(pack_help.exit_code, 0) << pack_help.describe();
  EXPECT_TRUE(contains(pack_help.out, "--grains")) << pack_help.describe();
  const ProcResult none = run({});
  EXPECT_NE(none.exit_code, 0) << none.describe();
  EXPECT_EQ(none.term_signal, 0) << none.describe();
  EXPECT_TRUE(contains(none.err, "subcommand")) << none.describe();
  EXPECT_TRUE(listTree(work()).empty());
}

// --version; a mistyped command named with the nearest one; the internal scale-kernel
// left out of --help.
TEST_F(DriverCli, VersionUnknownCommandAndHiddenInternalCommand) {
  const ProcResult version = run({"--version"});
  EXPECT_EQ(version.exit_code, 0) << version.describe();
  EXPECT_TRUE(contains(version.out, "perigrain 0.")) << version.describe();
  const ProcResult typo = run({"runn", "--quiet"});
  EXPECT_EQ(typo.exit_code, 2) << typo.describe();
  EXPECT_TRUE(contains(typo.err, "unknown command 'runn'")) << typo.describe();
  EXPECT_TRUE(contains(typo.err, "did you mean 'run'?")) << typo.describe();
  const ProcResult far = run({"frobnicate"});
  EXPECT_EQ(far.exit_code, 2) << far.describe();
  EXPECT_TRUE(contains(far.err, "unknown command 'frobnicate'")) << far.describe();
  EXPECT_FALSE(contains(far.err, "did you mean")) << far.describe();
  EXPECT_TRUE(contains(far.err, "run, pack, scale, verify, study")) << far.describe();
  const ProcResult help = run({"--help"});
  EXPECT_EQ(help.exit_code, 0) << help.describe();
  for (const char* c : {"run", "pack", "scale", "verify", "study"}) EXPECT_TRUE(contains(help.out, c)) << c;
  EXPECT_FALSE(contains(help.out, "scale-kernel")) << help.out;
  // Still there for `perigrain scale`, which starts it.
  const ProcResult kernel = run({"scale-kernel", "--help"});
  EXPECT_EQ(kernel.exit_code, 0) << kernel.describe();
  EXPECT_TRUE(listTree(work()).empty());
}

// Figures asked for but no Python that draws them: the run's exit code and data files
// as with figures, no PNG or SVG, and one line on stderr naming the figures, why, and
// the command that draws them later (which does, where /usr/bin/python3 has matplotlib).
// Two ways to lack matplotlib: no Python at all, and a Python without its site packages.
// --no-figures draws none and says nothing.
TEST_F(DriverCli, FiguresWithoutMatplotlibAreLeftToTheCommandItPrints) {
  writeFile(work() / "scene.toml",
            "[sample]\nwidth = 4.0\nheight = 4.0\nnodes_per_diameter = 8\nnotch_length = 0.8\n");
  const fs::path bare_python = work() / "python-without-site-packages";
  writeFile(bare_python, "#!/bin/sh\nexec /usr/bin/python3 -S \"$@\"\n");
  fs::permissions(bare_python, fs::perms::owner_all);
  const bool debian_python = fs::exists("/usr/bin/python3");
  const fs::path script = fs::canonical(PERIGRAIN_BIN).parent_path() / "share" / "perigrain" / "run" / "figures.py";
  ASSERT_TRUE(fs::is_regular_file(script)) << script;
  const std::vector<std::string> data = {"history.csv", "summary.json", "fields.h5", "fields.xmf",
                                         "broken_bonds.csv", "scene.resolved.toml"};
  const std::vector<std::string> figures = {"crack.png", "stress_strain.png", "crack.svg", "stress_strain.svg"};
  struct Case {
    std::string name, python, why, later_python;
  };
  const std::vector<Case> cases = {
      {"no_python", (work() / "no-such-python").string(), "cannot be run (set PERIGRAIN_PYTHON", "/usr/bin/python3"},
      {"no_matplotlib", bare_python.string(), debian_python ? "lacks matplotlib" : "cannot be run",
       debian_python ? bare_python.string() : "/usr/bin/python3"}};
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const fs::path out = work() / c.name;
    const ProcResult r =
        runPerigrain({"run", "scene.toml", "--quiet", "--out", out.string()}, work(), capture(), {{"PERIGRAIN_PYTHON", c.python}});
    ASSERT_EQ(r.exit_code, 0) << r.describe();
    for (const auto& f : data) EXPECT_TRUE(fs::is_regular_file(out / f)) << f << " missing\n" << r.describe();
    for (const auto& f : figures) EXPECT_FALSE(fs::exists(out / f)) << f << " drawn without matplotlib";
    ASSERT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << "one line:\n" << r.err;
    const std::string line = r.err.substr(0, r.err.size() - 1);
    const std::string head = "perigrain run: crack.png/.svg and stress_strain.png/.svg not drawn: ";
    EXPECT_EQ(line.substr(0, head.size()), head) << line;
    EXPECT_TRUE(contains(line, c.python + " " + c.why)) << line;
    const std::string marker = "; to draw them later: ";
    const auto at = line.find(marker);
    ASSERT_NE(at, std::string::npos) << line;
    const std::string later = line.substr(at + marker.size());
    EXPECT_EQ(later, c.later_python + " '" + script.string() + "' '" + out.string() + "'") << line;
    // The command it gives draws them (where this machine's Python can).
    if (c.name == "no_python" && debian_python &&
        std::system("/usr/bin/python3 -c 'import matplotlib, h5py, pandas' 2>/dev/null") == 0) {
      const ProcResult drawn = runProgram("/bin/sh", {"-c", later}, work(), capture());
      EXPECT_EQ(drawn.exit_code, 0) << drawn.describe();
      for (const auto& f : figures) EXPECT_TRUE(fs::is_regular_file(out / f)) << f << " not drawn by: " << later;
    }
  }
  const fs::path none = work() / "none";
  const ProcResult q = run({"run", "scene.toml", "--quiet", "--no-figures", "--out", none.string()});
  ASSERT_EQ(q.exit_code, 0) << q.describe();
  EXPECT_EQ(q.err, "") << q.describe();
  EXPECT_TRUE(fs::is_regular_file(none / "fields.h5"));
  for (const auto& f : figures) EXPECT_FALSE(fs::exists(none / f)) << f;
}

// A run stopped by solver.max_steps: exit 4, full_failure false, all outputs written.
TEST_F(DriverCli, MaxStepsStopsUnfinishedWithOutputs) {
  writeFile(work() / "scene.toml",
            "[sample]\nwidth = 4.0\nheight = 4.0\nnodes_per_diameter = 8\nnotch_length = 0.8\n"
            "[solver]\nmax_steps = 10\n");
  const fs::path out = work() / "out_dir";
  const ProcResult r = run({"run", "scene.toml", "--quiet", "--out", out.string()});
  ASSERT_EQ(r.exit_code, 4) << r.describe();
  for (const char* name : {"history.csv", "summary.json", "fields.h5", "fields.xmf", "crack.png",
                           "stress_strain.png", "scene.resolved.toml"})
    EXPECT_TRUE(fs::is_regular_file(out / name)) << name << " missing";
  for (const auto& rel : listTree(out)) {
    EXPECT_FALSE(rel.ends_with(".tmp")) << rel << " left behind";
    EXPECT_FALSE(rel.ends_with(".partial")) << rel << " left behind";
  }
  std::ifstream in(out / "summary.json");
  const json s = json::parse(in, nullptr, false);
  ASSERT_TRUE(s.is_object());
  EXPECT_FALSE(s.value("full_failure", true));
  EXPECT_TRUE(contains(s.value("stop_reason", ""), "max_steps")) << s.dump(2);
  const auto steps = s.at("steps").get<std::int64_t>();
  EXPECT_GT(steps, 0);
  // Regression: the elastic jump's relaxation used to ignore max_steps.
  EXPECT_LE(steps, 10);
}

// SIGTERM / SIGINT mid-run: the solver stops at its next check, writes every
// output complete (nothing .tmp/.partial), and exits 128 + signal.
TEST_F(DriverCli, SignalStopsCleanlyWithOutputsAndExitCode) {
  writeFile(work() / "scene.toml",
            "[sample]\nwidth = 4.0\nheight = 4.0\nnodes_per_diameter = 8\nnotch_length = 0.8\n"
            "[loading]\nstrain_rate = 1e-12\n[solver]\nmax_steps = 100000000\n");  // would run for hours
  for (const auto& [sig, name] : std::vector<std::pair<int, std::string>>{{SIGTERM, "SIGTERM"}, {SIGINT, "SIGINT"}}) {
    const fs::path out = work() / ("out_" + name);
    const ProcResult r = runPerigrain({"run", "scene.toml", "--quiet", "--out", out.string()}, work(),
                                      capture(), {}, 120,
                                      SignalPlan{sig, out / "scene.resolved.toml", 2.0});
    ASSERT_FALSE(r.timed_out) << name << ": " << r.describe();
    ASSERT_EQ(r.term_signal, 0) << name << " killed the process instead of stopping it: " << r.describe();
    EXPECT_EQ(r.exit_code, 128 + sig) << r.describe();
    for (const char* file : {"history.csv", "summary.json", "fields.h5", "fields.xmf", "crack.png",
                             "stress_strain.png", "scene.resolved.toml"})
      EXPECT_TRUE(fs::is_regular_file(out / file)) << name << ": " << file << " missing";
    for (const auto& rel : listTree(out)) {
      EXPECT_FALSE(rel.ends_with(".tmp")) << rel << " left behind";
      EXPECT_FALSE(rel.ends_with(".partial")) << rel << " left behind";
    }
    std::ifstream in(out / "summary.json");
    const json j = json::parse(in, nullptr, false);
    ASSERT_TRUE(j.is_object()) << name;
    EXPECT_FALSE(j.value("full_failure", true));
    EXPECT_TRUE(contains(j.value("stop_reason", ""), name)) << j.dump(2);
    EXPECT_TRUE(contains(readFile(out / "history.csv"), "stopped")) << name;
  }
}

// Rejected input must not touch an output directory left by an earlier run.
TEST_F(DriverCli, BadInputLeavesExistingOutputDirUntouched) {
  const fs::path out = work() / "previous";
  writeFile(out / "summary.json", "{\"earlier\": true}\n");
  const ProcResult r = run({"run", "--set", "sample.horizon=9", "--out", out.string()});
  EXPECT_EQ(r.exit_code, 2) << r.describe();
  EXPECT_EQ(listTree(out), std::set<std::string>{"summary.json"});
  EXPECT_EQ(readFile(out / "summary.json"), "{\"earlier\": true}\n");
}

// --out naming an existing regular file: a command-line error, not a crash.
TEST_F(DriverCli, OutIsAnExistingFile) {
  writeFile(work() / "scene.toml",
            "[sample]\nwidth = 2.0\nheight = 2.0\nnodes_per_diameter = 8\nnotch_length = 0.5\n"
            "[solver]\nmax_steps = 100\n");
  writeFile(work() / "afile", "keep me\n");
  const ProcResult r = run({"run", "scene.toml", "--quiet", "--out", "afile"});
  EXPECT_EQ(readFile(work() / "afile"), "keep me\n");
  // Regression: this used to abort (uncaught filesystem_error).
  EXPECT_EQ(r.term_signal, 0) << r.describe();
  EXPECT_EQ(r.exit_code, 2) << r.describe();
  EXPECT_TRUE(contains(r.err, "afile")) << r.describe();
}

// ------------------------------------------------------------------ end to end

// The small sample: a few seconds per run with one thread.
const std::string kSmallScene = R"toml(# test_driver: small end-to-end sample
[sample]
width = 4.0
height = 4.0
nodes_per_diameter = 10
notch_length = 0.8

[sample.grains]
phi = 0.5

[materials]
psi = 0.25

[output]
snapshots = 2
)toml";

const char* const kOutputs[] = {"history.csv",  "summary.json",     "fields.h5",          "fields.xmf",
                                "crack.png",    "stress_strain.png", "scene.resolved.toml"};

struct RunRecord {
  ProcResult proc;
  fs::path dir;
  json summary;
};

// The small-sample runs, shared by the tests of one process (each run once).
class DriverEndToEnd : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(fs::temp_directory_path() / ("perigrain_driver_e2e_" + std::to_string(::getpid())));
    fs::remove_all(*root_);
    fs::create_directories(*root_ / "work");
    writeFile(*root_ / "work" / "small.toml", kSmallScene);
    cache_ = new std::map<std::string, RunRecord>;
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(*root_, ec);
    delete root_;
    delete cache_;
    root_ = nullptr;
    cache_ = nullptr;
  }
  static fs::path work() { return *root_ / "work"; }

  // `perigrain run small.toml --quiet --out <name> extra...` with `threads` OpenMP threads.
  static const RunRecord& smallRun(const std::string& name, const std::vector<std::string>& extra, int threads = 1) {
    auto it = cache_->find(name);
    if (it != cache_->end()) return it->second;
    RunRecord rec;
    rec.dir = work() / name;
    std::vector<std::string> args{"run", "small.toml", "--quiet", "--out", rec.dir.string()};
    args.insert(args.end(), extra.begin(), extra.end());
    std::map<std::string, std::string> env{{"OMP_NUM_THREADS", std::to_string(threads)}};
    // Passive waiting: on a loaded machine (2 shared cores) spinning threads make a
    // 2-thread run 10-20x slower; the wait policy does not change the results.
    if (threads > 1) env["OMP_WAIT_POLICY"] = "PASSIVE";
    rec.proc = runPerigrain(args, work(), *root_ / "capture", env);
    std::ifstream in(rec.dir / "summary.json");
    if (in) rec.summary = json::parse(in, nullptr, /*allow_exceptions=*/false);
    return cache_->emplace(name, std::move(rec)).first->second;
  }
  static const RunRecord& base() { return smallRun("base", {}); }

  static fs::path* root_;
  static std::map<std::string, RunRecord>* cache_;
};
fs::path* DriverEndToEnd::root_ = nullptr;
std::map<std::string, RunRecord>* DriverEndToEnd::cache_ = nullptr;

// ---- HDF5

struct H5Fields {
  int nx = 0, ny = 0;
  std::vector<std::uint8_t> phase;
  std::vector<std::uint16_t> damage;  // of the last snapshot
  std::string last_snapshot;
  std::int64_t last_step = -1;
  int snapshots = 0;
};

herr_t collectName(hid_t, const char* name, const H5L_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}

// Reads fields.h5; on failure returns nullopt and sets `error`.
std::optional<H5Fields> readFields(const fs::path& path, std::string& error) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file < 0) {
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_file_locking(fapl, false, true);
    file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl);
    H5Pclose(fapl);
  }
  if (file < 0) {
    error = "H5Fopen failed";
    return std::nullopt;
  }
  H5Fields f;
  bool ok = true;
  auto readIntAttr = [&](hid_t obj, const char* name, auto& value, hid_t type) {
    const hid_t a = H5Aopen(obj, name, H5P_DEFAULT);
    if (a < 0 || H5Aread(a, type, &value) < 0) {
      ok = false;
      error += std::string("cannot read attribute ") + name + "; ";
    }
    if (a >= 0) H5Aclose(a);
  };
  auto readDataset = [&](const std::string& name, auto& vec, hid_t type) {
    const hid_t d = H5Dopen2(file, name.c_str(), H5P_DEFAULT);
    if (d < 0) {
      ok = false;
      error += "cannot open " + name + "; ";
      return;
    }
    const hid_t space = H5Dget_space(d);
    hsize_t dims[2] = {0, 0};
    const int rank = H5Sget_simple_extent_dims(space, dims, nullptr);
    H5Sclose(space);
    if (rank != 1) {
      ok = false;
      error += name + " has rank " + std::to_string(rank) + "; ";
    } else {
      vec.resize(dims[0]);
      if (H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, vec.data()) < 0) {
        ok = false;
        error += "cannot read " + name + "; ";
      }
    }
    H5Dclose(d);
  };
  std::int32_t nx = 0, ny = 0;
  readIntAttr(file, "nx", nx, H5T_NATIVE_INT32);
  readIntAttr(file, "ny", ny, H5T_NATIVE_INT32);
  f.nx = nx;
  f.ny = ny;
  readDataset("/phase", f.phase, H5T_NATIVE_UINT8);
  std::vector<std::string> names;
  H5Literate(file, H5_INDEX_NAME, H5_ITER_INC, nullptr, collectName, &names);
  std::vector<std::string> snaps;
  for (const auto& n : names)
    if (n.rfind("snapshot_", 0) == 0) snaps.push_back(n);
  std::sort(snaps.begin(), snaps.end());  // NNNN is zero-padded: name order = writing order
  f.snapshots = static_cast<int>(snaps.size());
  if (snaps.empty()) {
    ok = false;
    error += "no /snapshot_NNNN group; ";
  } else {
    f.last_snapshot = "/" + snaps.back();
    readDataset(f.last_snapshot + "/damage", f.damage, H5T_NATIVE_UINT16);
    const hid_t g = H5Gopen2(file, f.last_snapshot.c_str(), H5P_DEFAULT);
    if (g >= 0) {
      readIntAttr(g, "step", f.last_step, H5T_NATIVE_INT64);
      H5Gclose(g);
    }
  }
  H5Fclose(file);
  if (!ok) return std::nullopt;
  return f;
}

// ---- history.csv

struct History {
  std::string header;
  std::vector<std::vector<std::string>> rows;
};

History readHistory(const fs::path& p) {
  History h;
  std::istringstream in(readFile(p));
  std::getline(in, h.header);
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::size_t pos = 0;
    while (true) {
      const auto c = line.find(',', pos);
      cells.push_back(line.substr(pos, c == std::string::npos ? std::string::npos : c - pos));
      if (c == std::string::npos) break;
      pos = c + 1;
    }
    h.rows.push_back(std::move(cells));
  }
  return h;
}

// "grips: N rows top and bottom" in the --check output; -1 if absent.
int gripRows(const std::string& check_out) {
  std::smatch m;
  if (!std::regex_search(check_out, m, std::regex("grips: (\\d+) rows"))) return -1;
  return std::stoi(m[1].str());
}

// Stdout of --check without its first line ("scene <source>"), i.e. the values.
// What `run --check` derives from the scene: its output after the "scene" line, with
// the machine's MemAvailable (which changes between two calls) cut from the memory line.
std::string checkValues(const std::string& out) {
  const auto nl = out.find('\n');
  if (nl == std::string::npos) return {};
  return std::regex_replace(out.substr(nl + 1), std::regex("; MemAvailable [^\n]*"), "");
}

// Secant stiffness of an elastic jump's row against the row before it: equal but for
// the bonds' geometric nonlinearity and the equilibrium tolerance (up to 2% measured on
// late, lightly loaded jumps). A row pairing the strain of one state with the stress of
// the other would be off by the jump's whole factor: the test allows a quarter of it.
constexpr double kJumpSecantFloor = 2e-3, kJumpSecantShareOfJump = 0.25;

TEST_F(DriverEndToEnd, SmallSampleFullFailureAndOutputs) {
  const RunRecord& r = base();
  ASSERT_EQ(r.proc.exit_code, 0) << r.proc.describe();
  std::cerr << "[ info ] small sample run: " << r.proc.seconds << " s\n";

  // All outputs, nothing half-written.
  for (const char* name : kOutputs) {
    const fs::path p = r.dir / name;
    EXPECT_TRUE(fs::is_regular_file(p)) << name << " missing";
    if (fs::is_regular_file(p)) {
      EXPECT_GT(fs::file_size(p), 0u) << name << " is empty";
    }
  }
  for (const auto& rel : listTree(r.dir)) {
    EXPECT_FALSE(rel.ends_with(".tmp")) << rel << " left behind";
    EXPECT_FALSE(rel.ends_with(".partial")) << rel << " left behind";
  }
  for (const char* png : {"crack.png", "stress_strain.png"})
    EXPECT_EQ(readFile(r.dir / png).substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8)) << png;
  const std::string xmf = readFile(r.dir / "fields.xmf");
  EXPECT_TRUE(contains(xmf, "fields.h5")) << xmf;
  EXPECT_FALSE(contains(xmf, "fields.h5.partial")) << xmf;

  // summary.json.
  const json& s = r.summary;
  ASSERT_TRUE(s.is_object()) << "summary.json does not parse:\n" << readFile(r.dir / "summary.json");
  EXPECT_EQ(s.value("full_failure", false), true) << s.dump(2);
  EXPECT_EQ(s.value("threads", 0), 1);
  EXPECT_EQ(s.value("layout", ""), "stencil");
  const double peak = s.at("peak_stress_over_sigma_m").get<double>();
  EXPECT_GT(peak, 0.0);

  // grain_damage_d = N_g / N_tot recomputed from the last snapshot of fields.h5.
  std::string h5_error;
  const auto f = readFields(r.dir / "fields.h5", h5_error);
  ASSERT_TRUE(f) << h5_error;
  ASSERT_GT(f->nx, 0);
  ASSERT_GT(f->ny, 0);
  const std::size_t n = static_cast<std::size_t>(f->nx) * f->ny;
  EXPECT_EQ(n, s.at("nodes").get<std::size_t>());
  ASSERT_EQ(f->phase.size(), n);
  ASSERT_EQ(f->damage.size(), n);
  EXPECT_EQ(f->last_step, s.at("steps").get<std::int64_t>()) << f->last_snapshot << " is not the final state";
  EXPECT_GE(f->snapshots, 1);
  // fields.xmf indexes exactly the snapshots in fields.h5.
  std::size_t xmf_grids = 0;
  for (auto pos = xmf.find("<Grid Name=\"snapshot_"); pos != std::string::npos;
       pos = xmf.find("<Grid Name=\"snapshot_", pos + 1))
    ++xmf_grids;
  EXPECT_EQ(xmf_grids, static_cast<std::size_t>(f->snapshots));
  std::int64_t n_g = 0, n_tot = 0;
  for (std::size_t i = 0; i < n; ++i) {
    n_tot += f->damage[i];
    if (f->phase[i] == 1) n_g += f->damage[i];
  }
  ASSERT_GT(n_tot, 0);
  EXPECT_EQ(n_g, s.at("damage_grain_N_g").get<std::int64_t>());
  EXPECT_EQ(n_tot, s.at("damage_total_N_tot").get<std::int64_t>());
  EXPECT_DOUBLE_EQ(s.at("grain_damage_d").get<double>(), static_cast<double>(n_g) / static_cast<double>(n_tot));
  // n(x) counts a broken bond at both of its ends (kernel/force_kernel.hpp).
  EXPECT_EQ(n_tot, 2 * s.at("broken_bonds_total").get<std::int64_t>());

  // The crack reaches the right edge: damaged nodes in the rightmost column, between
  // the grips (grip nodes do not count: see GripsStayIntact).
  const ProcResult check_orig = runPerigrain({"run", "small.toml", "--check"}, work(), *root_ / "capture");
  ASSERT_EQ(check_orig.exit_code, 0) << check_orig.describe();
  const int grips = gripRows(check_orig.out);
  ASSERT_GT(grips, 0) << check_orig.out;
  ASSERT_LT(2 * grips, f->ny);
  int damaged_right = 0;
  for (int iy = grips; iy < f->ny - grips; ++iy)
    damaged_right += f->damage[static_cast<std::size_t>(iy) * f->nx + f->nx - 1] > 0;
  EXPECT_GT(damaged_right, 0) << "no damaged free node in the rightmost column: the crack did not cross the sample";

  // history.csv: the last row carries (next to) nothing.
  const History h = readHistory(r.dir / "history.csv");
  EXPECT_EQ(h.header,
            "step,time,strain,stress_over_sigma_m,broken_matrix,broken_grain,broken_interface,broken_inter_grain,"
            "released_energy,snapbacks,event,residual");
  ASSERT_GE(h.rows.size(), 3u);
  const auto& last = h.rows.back();
  ASSERT_EQ(last.size(), 12u);
  EXPECT_EQ(last[10], "final");
  EXPECT_EQ(std::stoll(last[0]), s.at("steps").get<std::int64_t>());
  // Full failure: below 1% of the peak, or, for a residual ligament held until its
  // pieces should have come to rest, below the 5% under which it stopped stiffening.
  const std::string reason = s.at("stop_reason").get<std::string>();
  const double final_bound = reason.find("stayed below 5%") != std::string::npos ? 0.05 : 0.01;
  EXPECT_LT(std::abs(std::stod(last[3])), final_bound * peak) << "last history row: stress " << last[3] << "; " << reason;
  double history_max = 0;
  std::int64_t previous_step = -1, equilibria = 0;
  const double tolerance = perigrain::loadScene((r.dir / "scene.resolved.toml").string()).solver.equilibrium_tolerance;
  for (const auto& row : h.rows) {
    ASSERT_EQ(row.size(), 12u);
    history_max = std::max(history_max, std::stod(row[3]));
    // One row per step, and every equilibrium a true one: balanced forces and a
    // non-negative reaction under the positive extension.
    EXPECT_GT(std::stoll(row[0]), previous_step) << "step " << row[0] << " appears twice";
    previous_step = std::stoll(row[0]);
    if (row[10] != "equilibrium") {
      EXPECT_TRUE(row[11].empty()) << "a residual on a row that is no equilibrium, step " << row[0];
      continue;
    }
    ++equilibria;
    ASSERT_FALSE(row[11].empty()) << "equilibrium without its residual, step " << row[0];
    EXPECT_LE(std::stod(row[11]), tolerance) << "step " << row[0];
    EXPECT_GE(std::stod(row[3]), 0.0) << "equilibrium at negative stress, step " << row[0];
  }
  EXPECT_GT(equilibria, 0);
  EXPECT_EQ(equilibria, s.at("equilibria").get<std::int64_t>());
  // An elastic jump scales the state at rest before it: its row pairs the scaled strain
  // with the reaction of the scaled state, so its secant stiffness is the one of the
  // row before.
  int jumps = 0;
  for (std::size_t i = 1; i < h.rows.size(); ++i) {
    if (h.rows[i][10] != "elastic_jump") continue;
    ++jumps;
    const auto& before = h.rows[i - 1];
    const double e0 = std::stod(before[2]), s0 = std::stod(before[3]);
    const double e1 = std::stod(h.rows[i][2]), s1 = std::stod(h.rows[i][3]);
    EXPECT_GT(e1, e0) << "elastic jump at step " << h.rows[i][0];
    ASSERT_GT(e0, 0.0);
    EXPECT_NEAR((s1 / e1) / (s0 / e0), 1.0, std::max(kJumpSecantFloor, kJumpSecantShareOfJump * (e1 / e0 - 1.0)))
        << "elastic jump at step " << h.rows[i][0] << ": (" << e1 << ", " << s1 << ") after " << before[10] << " ("
        << e0 << ", " << s0 << ")";
  }
  EXPECT_GT(jumps, 0);
  EXPECT_LE(s.at("max_equilibrium_residual").get<double>(), tolerance);
  EXPECT_GE(peak, history_max);
  EXPECT_GT(history_max, 0.5 * peak);  // the history samples the peak region too

  // scene.resolved.toml reads back as the same scene: --check accepts it and prints
  // the same sizes and constants as the original, and the parser gives equal values.
  const ProcResult check_res =
      runPerigrain({"run", (r.dir / "scene.resolved.toml").string(), "--check"}, work(), *root_ / "capture");
  ASSERT_EQ(check_res.exit_code, 0) << check_res.describe();
  EXPECT_FALSE(checkValues(check_res.out).empty());
  EXPECT_EQ(checkValues(check_res.out), checkValues(check_orig.out));
  perigrain::Scene a = perigrain::loadScene((work() / "small.toml").string());
  const perigrain::Scene b = perigrain::loadScene((r.dir / "scene.resolved.toml").string());
  EXPECT_EQ(b.sample.width, 4.0);
  EXPECT_EQ(b.sample.nodes_per_diameter, 10);
  EXPECT_EQ(b.output.snapshots, 2);
  a.source = b.source;
  EXPECT_TRUE(a == b) << "scene.resolved.toml differs from small.toml:\n" << readFile(r.dir / "scene.resolved.toml");
}

// Bonds between two grip nodes are prescribed (the grips are the machine's clamps):
// they must not break. A crack running along a grip edge may damage a strip of grip
// nodes, never most of them.
// summary.json "time_split" (harness/solvers/run_phases.hpp): every phase present,
// finite and non-negative, and together the run's wall time up to the loop's own
// bookkeeping (a few percent): no phase counted twice, none of the run left out.
// A consistency check of the accounting, not a timing.
TEST_F(DriverEndToEnd, TimeSplitAccountsForTheWallTime) {
  constexpr double kUnattributedShare = 0.05;
  for (const RunRecord* r : {&base(), &smallRun("stencil_2threads", {"--layout", "stencil"}, 2)}) {
    ASSERT_EQ(r->proc.exit_code, 0) << r->proc.describe();
    const json& s = r->summary;
    ASSERT_TRUE(s.contains("time_split") && s["time_split"].is_object()) << s.dump(2);
    const json& t = s["time_split"];
    const double wall = s.at("wall_seconds").get<double>();
    EXPECT_EQ(t.at("total").get<double>(), wall);
    const std::set<std::string> phases = {"setup",  "force_pass",   "halo_wait", "integration", "grips_reaction",
                                          "reductions", "checks", "connectivity", "control", "output", "finish"};
    double sum = 0.0;
    std::set<std::string> keys;
    for (const auto& [name, v] : t.at("seconds").items()) {
      keys.insert(name);
      ASSERT_TRUE(v.is_number()) << name;
      EXPECT_TRUE(std::isfinite(v.get<double>())) << name;
      EXPECT_GE(v.get<double>(), 0.0) << name;
      sum += v.get<double>();
    }
    EXPECT_EQ(keys, phases);
    EXPECT_GT(t["seconds"]["force_pass"].get<double>(), 0.0);
    // One subdomain, stencil layout: the Verlet halves run inside the sweep
    // (fusedTimeStep, kernel/time_step.hpp) and are charged to force_pass.
    EXPECT_EQ(t["seconds"]["integration"].get<double>(), 0.0);
    EXPECT_LE(sum, wall);
    EXPECT_GE(sum, (1.0 - kUnattributedShare) * wall) << t.dump(2);
    EXPECT_NEAR(t.at("unattributed").get<double>(), wall - sum, 1e-9 * wall);
    EXPECT_DOUBLE_EQ(t.at("wall_over_force_pass").get<double>(), wall / t["seconds"]["force_pass"].get<double>());
  }
}

TEST_F(DriverEndToEnd, GripsStayIntact) {
  const ProcResult check = runPerigrain({"run", "small.toml", "--check"}, work(), *root_ / "capture");
  const int grips = gripRows(check.out);
  ASSERT_GT(grips, 0) << check.describe();
  // psi = 4 loads the sample to about twice the matrix failure strain before it fails.
  std::string bug;
  for (const auto& [name, rec] : {std::pair<std::string, const RunRecord*>{"psi = 0.25", &base()},
                                  std::pair<std::string, const RunRecord*>{"psi = 4", &smallRun("psi4", {"--set", "materials.psi=4"})}}) {
    const RunRecord& r = *rec;
    ASSERT_EQ(r.proc.exit_code, 0) << name << ": " << r.proc.describe();
    std::string h5_error;
    const auto f = readFields(r.dir / "fields.h5", h5_error);
    ASSERT_TRUE(f) << name << ": " << h5_error;
    ASSERT_EQ(f->damage.size(), static_cast<std::size_t>(f->nx) * f->ny);
    int grip_nodes = 0, damaged = 0;
    std::int64_t grip_damage = 0;
    for (int iy = 0; iy < f->ny; ++iy) {
      if (iy >= grips && iy < f->ny - grips) continue;
      for (int ix = 0; ix < f->nx; ++ix) {
        const auto n = f->damage[static_cast<std::size_t>(iy) * f->nx + ix];
        ++grip_nodes;
        damaged += n > 0;
        grip_damage += n;
      }
    }
    ASSERT_GT(grip_nodes, 0);
    // The old bug broke every bond between two grip nodes: 38% of N_tot sat in the
    // grips. Bonds crossing the grip edge may still break late in a run.
    if (grip_damage * 10 > r.summary.value("damage_total_N_tot", std::int64_t{0})) {
      std::ostringstream m;
      m << name << ": " << damaged << " of " << grip_nodes << " grip nodes damaged (damage " << grip_damage
        << " of N_tot = " << r.summary.value("damage_total_N_tot", -1) << ", final strain "
        << readHistory(r.dir / "history.csv").rows.back().at(2) << "); ";
      bug += m.str();
    }
  }
  // Regression: bonds between two grip nodes used to exist and all broke once
  // the applied strain passed s0 (they are now absent from the bond set).
  EXPECT_TRUE(bug.empty()) << bug;
}

// output.snapshots = 2: "Number of damage snapshots written over the run".
TEST_F(DriverEndToEnd, SnapshotCountFollowsScene) {
  const RunRecord& r = base();
  ASSERT_EQ(r.proc.exit_code, 0) << r.proc.describe();
  std::string h5_error;
  const auto f = readFields(r.dir / "fields.h5", h5_error);
  ASSERT_TRUE(f) << h5_error;
  ASSERT_GE(f->snapshots, 1);
  // Two intermediate snapshots as the crack advances, plus the final state.
  EXPECT_GE(f->snapshots, 2);
  EXPECT_LE(f->snapshots, 3);
}

TEST_F(DriverEndToEnd, LayoutsAndThreadsGiveIdenticalResults) {
  struct Variant {
    std::string name;
    std::vector<std::string> args;
    int threads;
    std::string layout;
  };
  const std::vector<Variant> variants{{"csr", {"--layout", "csr"}, 1, "csr"},
                                      {"stencil", {"--layout", "stencil"}, 1, "stencil"},
                                      {"mask", {"--layout", "mask"}, 1, "mask"},
                                      {"stencil_2threads", {"--layout", "stencil"}, 2, "stencil"}};
  std::vector<const RunRecord*> runs;
  for (const auto& v : variants) {
    const RunRecord& r = smallRun(v.name, v.args, v.threads);
    ASSERT_EQ(r.proc.exit_code, 0) << v.name << ": " << r.proc.describe();
    ASSERT_TRUE(r.summary.is_object()) << v.name;
    std::cerr << "[ info ] " << v.name << ": " << r.proc.seconds << " s\n";
    EXPECT_EQ(r.summary.value("layout", ""), v.layout);
    EXPECT_EQ(r.summary.value("threads", 0), v.threads) << "OMP_NUM_THREADS not honoured";
    runs.push_back(&r);
  }
  const std::string ref_checksum = runs[0]->summary.at("state_checksum").get<std::string>();
  const std::string ref_history = readFile(runs[0]->dir / "history.csv");
  ASSERT_GT(ref_history.size(), 100u);
  EXPECT_EQ(ref_checksum.size(), 16u);
  for (std::size_t i = 1; i < runs.size(); ++i) {
    EXPECT_EQ(runs[i]->summary.at("state_checksum").get<std::string>(), ref_checksum)
        << variants[i].name << " vs csr";
    EXPECT_TRUE(readFile(runs[i]->dir / "history.csv") == ref_history)
        << variants[i].name << ": history.csv differs from csr's";
    EXPECT_EQ(runs[i]->summary.at("broken_bonds"), runs[0]->summary.at("broken_bonds")) << variants[i].name;
  }
}

// Adaptive relaxation for the states held at a fixed strain: the run ends in full
// failure, each of its equilibria has both halves in force balance, and the run is
// the same on another layout and thread count. Regression: with the relaxation
// also integrating the loading, this sample was pulled to ~60 times the strain at
// its peak before it counted as failed (damped dynamics throughout: ~11 times).
TEST_F(DriverEndToEnd, AdaptiveRelaxationEndsInBalancedEquilibria) {
  const RunRecord& adr = smallRun("adr", {"--set", "solver.relaxation=adr", "--set", "solver.max_steps=200000"});
  ASSERT_EQ(adr.proc.exit_code, 0) << adr.proc.describe();
  EXPECT_TRUE(adr.summary.value("full_failure", false)) << adr.summary.dump(2);
  EXPECT_GT(adr.summary.value("equilibria", 0), 2);
  EXPECT_LE(adr.summary.at("max_equilibrium_imbalance").get<double>(), 0.01);
  const History h = readHistory(adr.dir / "history.csv");
  ASSERT_FALSE(h.rows.empty());
  EXPECT_LE(std::stod(h.rows.back()[2]), 20.0 * adr.summary.at("strain_at_peak").get<double>());
  const RunRecord& other = smallRun("adr_csr_2threads", {"--set", "solver.relaxation=adr", "--set",
                                                         "solver.max_steps=200000", "--layout", "csr"},
                                    2);
  ASSERT_EQ(other.proc.exit_code, 0) << other.proc.describe();
  EXPECT_EQ(other.summary.at("state_checksum"), adr.summary.at("state_checksum"));
  EXPECT_TRUE(readFile(other.dir / "history.csv") == readFile(adr.dir / "history.csv"));
  // The default relaxation reports the imbalance of its equilibria too.
  EXPECT_TRUE(base().summary.at("max_equilibrium_imbalance").is_number());
}

TEST_F(DriverEndToEnd, SoftGrainsBreakHardGrainsDoNot) {
  const RunRecord& soft = base();  // psi = 0.25
  const RunRecord& hard = smallRun("psi4", {"--set", "materials.psi=4"});
  ASSERT_EQ(soft.proc.exit_code, 0) << soft.proc.describe();
  ASSERT_EQ(hard.proc.exit_code, 0) << hard.proc.describe();
  std::cerr << "[ info ] psi = 4 run: " << hard.proc.seconds << " s\n";
  ASSERT_TRUE(soft.summary.is_object() && hard.summary.is_object());
  EXPECT_EQ(soft.summary.at("psi").get<double>(), 0.25);
  EXPECT_EQ(hard.summary.at("psi").get<double>(), 4.0);
  EXPECT_TRUE(hard.summary.value("full_failure", false));
  auto grainFraction = [](const json& s) {
    const double total = s.at("broken_bonds_total").get<double>();
    return total > 0 ? s.at("broken_bonds").at("grain").get<double>() / total : -1.0;
  };
  const double soft_fraction = grainFraction(soft.summary), hard_fraction = grainFraction(hard.summary);
  EXPECT_GT(soft_fraction, 0.10) << soft.summary.dump(2);
  EXPECT_GE(hard_fraction, 0.0);
  EXPECT_LT(hard_fraction, 0.02) << hard.summary.dump(2);
  EXPECT_GT(soft.summary.at("grain_damage_d").get<double>(), hard.summary.at("grain_damage_d").get<double>());
}

}  // namespace

// An SI scene is the nondimensional one in other units: with scales that are
// powers of two (D = 2^-10 m, Em = 2^30 Pa, rho = 2^10 kg/m^3, so the time unit
// is 2^-20 s) the conversion is exact and the physics must be bit-identical.
TEST_F(DriverEndToEnd, SiUnitsGiveTheSamePhysicsAsNondimensional) {
  const RunRecord& nd = base();
  const RunRecord& si = smallRun(
      "si", {"--set", "units.system=SI", "--set", "units.mean_diameter=0.0009765625", "--set",
             "materials.matrix.E=1073741824", "--set", "materials.grain.E=1073741824", "--set",
             "materials.matrix.G=1.048576", "--set", "materials.matrix.density=1024", "--set",
             "materials.grain.density=1024"});  // strain_rate from solver.accuracy, in 1/s (exact: powers of 2)
  ASSERT_EQ(nd.proc.exit_code, 0) << nd.proc.describe();
  ASSERT_EQ(si.proc.exit_code, 0) << si.proc.describe();
  EXPECT_EQ(si.summary.value("units", ""), "SI");
  EXPECT_EQ(nd.summary.value("units", ""), "nondimensional");
  EXPECT_EQ(si.summary.value("state_checksum", "si"), nd.summary.value("state_checksum", "nd"));
  EXPECT_EQ(si.summary.value("steps", -1), nd.summary.value("steps", -2));
  EXPECT_EQ(si.summary.value("time", -1.0), nd.summary.value("time", -2.0) * 0x1p-20);      // seconds
  EXPECT_EQ(si.summary.value("sigma_m", -1.0), nd.summary.value("sigma_m", -2.0) * 0x1p30);  // pascals
  EXPECT_EQ(si.summary.value("peak_stress_over_sigma_m", -1.0), nd.summary.value("peak_stress_over_sigma_m", -2.0));
  EXPECT_FALSE(si.summary.contains("peak_stress")) << "a name that does not say its normalisation";
  // Every dimensional value's unit, named beside it.
  for (const auto& [key, si_unit, nd_unit] : std::vector<std::tuple<std::string, std::string, std::string>>{
           {"stress_units", "Pa", "E_m"}, {"energy_units", "J/m", "E_m*D^2"}, {"time_units", "s", "D*sqrt(rho_m/E_m)"}}) {
    EXPECT_EQ(si.summary.value(key, ""), si_unit) << key;
    EXPECT_EQ(nd.summary.value(key, ""), nd_unit) << key;
  }
  std::ifstream resolved(si.dir / "scene.resolved.toml");
  std::stringstream text;
  text << resolved.rdbuf();
  EXPECT_NE(text.str().find("system = \"SI\""), std::string::npos) << text.str();
}
