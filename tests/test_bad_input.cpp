// Bad input, end to end: the `perigrain` binary run as a user runs it on
// rejected scenes, packing files and command lines. Each case must exit with code 2,
// not crash (no signal, no "terminate called"), print a message naming where
// (file:line:column, or the packing file:line) and what (the key and the allowed
// range), and leave nothing behind: no output directory, no file in the working
// directory. tests/test_driver.cpp (Table/DriverBadInput) holds 29 other kinds; none
// is repeated here. Checkpoint files are checked at the format level in
// tests/test_checkpoint.cpp until `perigrain run --restart` is wired.
// docs/reliability.md lists every kind with its message.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cctype>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "support/run_process.hpp"

namespace fs = std::filesystem;

namespace {

// ProcResult, runPerigrain (one OpenMP thread, stdin /dev/null), listTree: tests/support/run_process.hpp.
using namespace perigrain_test;
using Proc = ProcResult;

enum class Kind { Scene, Packing, CommandLine };

struct BadInput {
  std::string name;
  Kind kind;
  std::vector<std::string> args;              // argv after `perigrain`; "OUT" is replaced by the output path
  std::map<std::string, std::string> files;   // written into the working directory first
  std::vector<std::string> expect;            // substrings of stderr
  std::vector<std::string> dirs = {};         // directories created in the working directory
};

void PrintTo(const BadInput& c, std::ostream* os) { *os << c.name; }

// A scene over packing file g.csv (4 x 4 sample, the packing must be at least as large).
const std::string kPackScene =
    "[sample]\nwidth = 4.0\nheight = 4.0\nnodes_per_diameter = 8\n[sample.grains]\nphi = 0.05\npacking = \"g.csv\"\n";
std::string packing(const std::string& body, const std::string& box = "4") {
  return "# version = perigrain-pack 1\n# box_width = " + box + "\n# box_height = " + box + "\n# phi0 = 0.8\n" + body;
}

BadInput scene(std::string name, std::string text, std::vector<std::string> expect) {
  return {std::move(name), Kind::Scene, {"run", "s.toml", "--out", "OUT"}, {{"s.toml", std::move(text)}}, std::move(expect)};
}
BadInput pack(std::string name, std::string csv, std::vector<std::string> expect) {
  return {std::move(name), Kind::Packing, {"run", "s.toml", "--out", "OUT"},
          {{"s.toml", kPackScene}, {"g.csv", std::move(csv)}}, std::move(expect)};
}
BadInput cli(std::string name, std::vector<std::string> args, std::vector<std::string> expect) {
  return {std::move(name), Kind::CommandLine, std::move(args), {}, std::move(expect)};
}

std::vector<BadInput> cases() {
  return {
      // ---- scene files: syntax and types
      scene("duplicate_key", "[sample]\nwidth = 4.0\nwidth = 5.0\n", {"s.toml:3:", "TOML syntax error", "width"}),
      scene("invalid_utf8", "\xff\xfe[sample]\n", {"s.toml:1:1", "utf-8"}),
      // Found by fuzzing (toml++ 3.3 reached __builtin_unreachable on it).
      scene("non_ascii_in_value", "[materials.matrix]\nG = \xc8\x9a-6\n", {"s.toml:2:5", "non-ASCII character U+021A"}),
      scene("non_ascii_key", "[sample]\nw\xc3\xa9" "dth = 4\n", {"s.toml:2:2", "U+00E9"}),
      scene("integer_overflow", "[solver]\nmax_steps = 99999999999999999999\n", {"s.toml:2:", "64 bits"}),
      scene("section_given_a_value", "sample = 3\n", {"s.toml:1:1", "wrong type", "table", "allowed keys"}),
      scene("array_for_number", "[sample]\nwidth = [1, 2]\n", {"s.toml:2:9", "sample.width", "wrong type", "array"}),
      // ---- scene files: non-finite and out-of-range values
      scene("nan_width", "[sample]\nwidth = nan\n", {"s.toml:2:9", "sample.width", "0 < width <= 1000"}),
      scene("inf_width", "[sample]\nwidth = inf\n", {"s.toml:2:9", "sample.width", "0 < width <= 1000"}),
      scene("huge_width", "[sample]\nwidth = 1e6\n", {"sample.width", "0 < width <= 1000"}),
      scene("huge_grid", "[sample]\nnodes_per_diameter = 100000\n", {"s.toml:2:", "4 <= nodes_per_diameter <= 400"}),
      scene("dispersion_0_9", "[sample.grains]\ndispersion = 0.9\n", {"sample.grains.dispersion", "0 <= dispersion < 0.5"}),
      scene("seed_negative", "[sample.grains]\nseed = -1\n", {"sample.grains.seed", "seed >= 0"}),
      scene("matrix_E_0", "[materials.matrix]\nE = 0\n", {"s.toml:2:5", "materials.matrix.E", "E > 0"}),
      scene("density_negative", "[materials.grain]\ndensity = -1\n", {"materials.grain.density", "density > 0"}),
      scene("interface_E_negative", "[materials.interface]\nE = -1\n", {"materials.interface.E", "E > 0", "mixing rule"}),
      scene("psi_and_grain_G", "[materials]\npsi = 1.0\n[materials.grain]\nG = 1e-6\n",
            {"materials.psi", "materials.grain.G", "one of the two"}),
      scene("strain_rate_0", "[loading]\nstrain_rate = 0\n", {"loading.strain_rate", "strain_rate > 0"}),
      scene("max_strain_negative", "[loading]\nmax_strain = -1\n", {"loading.max_strain", "0 < max_strain <= 1"}),
      scene("max_steps_0", "[solver]\nmax_steps = 0\n", {"s.toml:2:13", "solver.max_steps", "max_steps >= 1"}),
      scene("damping_negative", "[solver]\ndamping = -1\n", {"solver.damping", "0 <= damping <= 100"}),
      scene("relax_fraction_1_5", "[solver]\nrelax_fraction = 1.5\n", {"solver.relax_fraction", "0 < relax_fraction < 1"}),
      scene("kappa_fraction_0", "[solver]\nkappa_fraction = 0\n", {"solver.kappa_fraction", "0 < kappa_fraction <= 1"}),
      scene("equilibrium_tolerance_0", "[solver]\nequilibrium_tolerance = 0\n",
            {"solver.equilibrium_tolerance", "0 < equilibrium_tolerance <= 0.1"}),
      scene("layout_in_scene_unknown", "[solver]\nlayout = \"foo\"\n", {"solver.layout", "\"stencil\", \"mask\", \"csr\""}),
      scene("accuracy_unknown", "[solver]\naccuracy = \"ultra\"\n",
            {"s.toml:2:12", "solver.accuracy", "\"fast\", \"default\", \"fine\""}),
      // solver.precision is not a key (the force pass has one arithmetic): a scene that sets it is refused and
      // the key named, never silently ignored.
      scene("precision_is_not_a_key", "[solver]\nprecision = \"exact\"\n",
            {"s.toml:2:1", "unknown key 'solver.precision'", "allowed in [solver]"}),
      scene("history_every_0", "[output]\nhistory_every = 0\n", {"output.history_every", "1 <= history_every"}),
      scene("snapshots_negative", "[output]\nsnapshots = -1\n", {"output.snapshots", "0 <= snapshots <= 10000"}),
      scene("checkpoint_every_negative", "[output]\ncheckpoint_every = -5\n",
            {"s.toml:2:20", "output.checkpoint_every", "0 <= checkpoint_every"}),
      scene("checkpoint_minutes_nan", "[output]\ncheckpoint_minutes = nan\n",
            {"output.checkpoint_minutes", "0 <= checkpoint_minutes <= 1e6"}),
      scene("units_unknown", "[units]\nsystem = \"imperial\"\n", {"units.system", "\"nondimensional\", \"SI\""}),
      scene("mean_diameter_negative", "[units]\nsystem = \"SI\"\nmean_diameter = -1.0\n",
            {"s.toml:3:", "units.mean_diameter", "mean_diameter > 0"}),
      {"scene_is_a_directory", Kind::Scene, {"run", "adir", "--out", "OUT"}, {}, {"adir", "not a regular file"}, {"adir"}},
      {"packing_is_a_directory", Kind::Scene, {"run", "s.toml", "--out", "OUT"},
       {{"s.toml", "[sample.grains]\npacking = \"adir\"\n"}}, {"s.toml:2:", "sample.grains.packing", "readable file"},
       {"adir"}},
      // ---- packing files (the message names the packing file and its line)
      pack("packing_empty_file", "", {"g.csv:1:", "missing header 'id,x,y,r'", "sample.grains.packing"}),
      pack("packing_bad_header", packing("x,y,r\n"), {"g.csv:5:", "expected the header 'id,x,y,r'"}),
      pack("packing_missing_box_height", "# box_width = 4\nid,x,y,r\n", {"g.csv:2:", "box_height"}),
      pack("packing_version_2", "# version = perigrain-pack 2\n# box_width = 4\n# box_height = 4\n# phi0 = 0.8\nid,x,y,r\n",
           {"g.csv:1:", "unsupported version", "perigrain-pack 1"}),
      pack("packing_phi0_1_5", "# version = perigrain-pack 1\n# box_width = 4\n# box_height = 4\n# phi0 = 1.5\nid,x,y,r\n",
           {"g.csv:4:", "'phi0' must be in (0, 1]"}),
      pack("packing_box_huge", packing("id,x,y,r\n", "1e300"), {"g.csv:2:", "'box_width' must be in (0, 1e6]"}),
      pack("packing_three_columns", packing("id,x,y,r\n0,1,1\n"), {"g.csv:6:", "expected 4 columns"}),
      pack("packing_radius_not_a_number", packing("id,x,y,r\n0,1,1,abc\n"), {"g.csv:6:", "r is not a finite number"}),
      pack("packing_radius_nan", packing("id,x,y,r\n0,1,1,nan\n"), {"g.csv:6:", "r is not a finite number"}),
      pack("packing_radius_negative", packing("id,x,y,r\n0,1,1,-0.5\n"), {"g.csv:6:", "radius must be > 0"}),
      pack("packing_radius_huge", packing("id,x,y,r\n0,1,1,1e300\n"), {"g.csv:6:", "radius"}),
      pack("packing_id_out_of_sequence", packing("id,x,y,r\n1,1,1,0.5\n"), {"g.csv:6:", "out of sequence"}),
      pack("packing_N_mismatch", packing("# N = 3\nid,x,y,r\n0,1,1,0.5\n"), {"g.csv:5:", "N = 3", "1 disk rows"}),
      pack("packing_box_smaller_than_sample", packing("id,x,y,r\n0,1,1,0.5\n", "2"),
           {"s.toml", "packing box 2 x 2 is smaller than the sample 4 x 4", "sample.width"}),
      pack("packing_binary_garbage", std::string("\x89PNG\r\n\x1a\n\0\0\0\rIHDR", 16), {"g.csv:1:", "expected the header"}),
      // ---- command line
      cli("extra_positional_argument", {"run", "a.toml", "b.toml", "--out", "OUT"}, {"b.toml", "not expected"}),
      cli("unknown_option", {"run", "--foo", "--out", "OUT"}, {"--foo", "not expected"}),
      cli("layout_without_value", {"run", "--out", "OUT", "--layout"}, {"--layout"}),
      cli("set_empty_key", {"run", "--set", "=3", "--out", "OUT"}, {"--set '=3'", "empty key", "section.key=value"}),
      cli("set_unknown_section", {"run", "--set", "foo.bar=1", "--out", "OUT"}, {"--set 'foo.bar=1'", "unknown key 'foo.bar'"}),
      cli("restart_missing_directory", {"run", "--restart", "no_such_run"}, {"--restart no_such_run", "no such directory"}),
      cli("restart_not_a_run_directory", {"run", "--restart", "."}, {"not the output directory of a perigrain run"}),
      cli("restart_with_out", {"run", "--restart", ".", "--out", "OUT"}, {"--out", "stay in DIR"}),
      cli("set_accuracy_unknown", {"run", "--set", "solver.accuracy=ultra", "--out", "OUT"},
          {"--set 'solver.accuracy=ultra'", "(column 17)", "solver.accuracy", "\"fast\", \"default\", \"fine\""}),
      cli("set_precision_is_not_a_key", {"run", "--set", "solver.precision=exact", "--out", "OUT"},
          {"--set 'solver.precision=exact'", "unknown key 'solver.precision'", "allowed keys in [solver]"}),
      cli("pack_grains_negative", {"pack", "--grains", "-5", "--seed", "1", "--out", "OUT"}, {"--grains", ">= 1"}),
      cli("pack_grains_two_billion", {"pack", "--grains", "2000000000", "--seed", "1", "--out", "OUT"},
          {"--grains", "<= 10000000"}),
      cli("pack_grains_not_a_number", {"pack", "--grains", "abc", "--out", "OUT"}, {"--grains", "abc"}),
      cli("pack_dispersion_2", {"pack", "--grains", "10", "--dispersion", "2", "--out", "OUT"},
          {"--dispersion", "[0, 0.5)"}),
  };
}

std::string testName() {
  std::string n = ::testing::UnitTest::GetInstance()->current_test_info()->name();
  for (char& c : n)
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  return n;
}

class BadInputTable : public ::testing::TestWithParam<BadInput> {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("perigrain_bad_input_" + testName() + "_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_ / "work");
    fs::create_directories(root_ / "capture");
  }
  void TearDown() override { fs::remove_all(root_); }
  fs::path root_;
};

TEST_P(BadInputTable, ExitsTwoWithMessageAndLeavesNothing) {
  const BadInput& c = GetParam();
  const fs::path work = root_ / "work";
  for (const auto& [name, text] : c.files) std::ofstream(work / name, std::ios::binary) << text;
  for (const auto& d : c.dirs) fs::create_directories(work / d);
  const fs::path out = work / "out_dir";
  std::vector<std::string> args = c.args;
  for (auto& a : args)
    if (a == "OUT") a = c.kind == Kind::CommandLine && args[0] == "pack" ? (work / "p.csv").string() : out.string();
  const auto before = listTree(work);

  const Proc r = runPerigrain(args, work, root_ / "capture");

  EXPECT_EQ(r.exit_code, 2) << r.describe();
  EXPECT_EQ(r.term_signal, 0) << r.describe();
  EXPECT_EQ(r.err.find("terminate called"), std::string::npos) << r.describe();
  EXPECT_EQ(r.err.find("runtime error"), std::string::npos) << "sanitizer report\n" << r.describe();
  EXPECT_FALSE(fs::exists(out)) << "output directory created for rejected input\n" << r.describe();
  EXPECT_EQ(listTree(work), before) << "files left behind in the working directory\n" << r.describe();
  for (const auto& e : c.expect) EXPECT_NE(r.err.find(e), std::string::npos) << "stderr lacks '" << e << "'\n" << r.describe();
}

INSTANTIATE_TEST_SUITE_P(Kinds, BadInputTable, ::testing::ValuesIn(cases()),
                         [](const ::testing::TestParamInfo<BadInput>& i) { return i.param.name; });

// The table must keep covering every source of input (>= 20 kinds in total
// across scene, packing, checkpoint and command line; checkpoint kinds are in
// tests/test_checkpoint.cpp).
TEST(BadInputTableShape, CoversEverySourceOfInput) {
  std::map<Kind, int> n;
  std::set<std::string> names;
  for (const auto& c : cases()) {
    ++n[c.kind];
    EXPECT_TRUE(names.insert(c.name).second) << "duplicate case " << c.name;
  }
  EXPECT_GE(n[Kind::Scene], 20);
  EXPECT_GE(n[Kind::Packing], 10);
  EXPECT_GE(n[Kind::CommandLine], 5);
}

// Control: the packing scene used above is accepted with a well-formed file, so the
// packing cases fail for their defect only.
TEST(BadInputControl, WellFormedPackingIsAccepted) {
  const fs::path root = fs::temp_directory_path() / ("perigrain_bad_input_control_" + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root / "work");
  fs::create_directories(root / "capture");
  std::ofstream(root / "work" / "s.toml") << kPackScene;
  std::ofstream(root / "work" / "g.csv") << packing("# N = 2\nid,x,y,r\n0,1,1,0.5\n1,3,3,0.5\n");
  const Proc r = runPerigrain({"run", "s.toml", "--check"}, root / "work", root / "capture");
  EXPECT_EQ(r.exit_code, 0) << r.describe();
  // Non-ASCII text stays allowed where TOML allows it: comments and strings.
  std::ofstream(root / "work" / "u.toml") << "# caf\xc3\xa9 \xe2\x82\xac\n[sample]\nwidth = 4.0 # \xc8\x9a\n"
                                             "[units]\nsystem = \"nondimensional\" # \xcf\x88\n"
                                             "[sample.grains]\npacking = \"\"\"\"\"\" # '\xc3\xa9'\n";
  const Proc u = runPerigrain({"run", "u.toml", "--check"}, root / "work", root / "capture");
  EXPECT_EQ(u.exit_code, 0) << u.describe();
  fs::remove_all(root);
}

}  // namespace
