// A write that fails at each kind of output (an I/O error, no space, a permission
// lost mid-run), injected into the `perigrain` binary by tests/support/fault_injection.c
// (LD_PRELOAD). Every case must end as the documented fault does: exit 5, one line on
// stderr naming the file and the error, no library error stack, no temporary file
// left, the files already complete still readable, and a way on: --restart from the
// checkpoint left (same state_checksum as the uninterrupted run) or a run again.
// A study whose run hits such a fault counts it failed, not finished.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>
#include <string>
#include <vector>

#include "support/checkpointed_scene.hpp"
#include "support/run_process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace perigrain_test;

namespace {

struct Fault {
  std::string name;     // the test's name
  std::string path;     // the text of the file's path the fault hits
  std::string error;    // EIO, ENOSPC or EACCES
  int skip;             // calls that still succeed first
  bool mid_run;         // strikes only once the run's first checkpoint exists
  std::string message;  // what strerror says
  bool restart;         // a checkpoint is left to continue from (else: run again)
};

void PrintTo(const Fault& f, std::ostream* os) { *os << f.name; }

// Each kind of output, early (before any checkpoint) and mid-run.
const std::vector<Fault> kFaults = {
    {"ResolvedSceneIoError", "scene.resolved.toml", "EIO", 0, false, "Input/output error", false},
    {"FieldsAtCreationNoSpace", "fields.h5", "ENOSPC", 0, false, "No space left on device", false},
    {"FieldsAtCreationPermissionDenied", "fields.h5", "EACCES", 0, false, "Permission denied", false},
    {"FieldsMidRunIoError", "fields.h5", "EIO", 0, true, "Input/output error", true},
    {"XdmfMidRunNoSpace", "fields.xmf", "ENOSPC", 0, true, "No space left on device", true},
    {"HistoryMidRunIoError", "history.csv", "EIO", 0, true, "Input/output error", true},
    {"CheckpointMidRunIoError", "ckpt", "EIO", 0, true, "Input/output error", true},
    {"CheckpointPermissionLostMidRun", "ckpt", "EACCES", 0, true, "Permission denied", true},
    {"BrokenBondsNoSpace", "broken_bonds.csv", "ENOSPC", 0, false, "No space left on device", true},
    {"SummaryIoError", "summary.json", "EIO", 0, false, "Input/output error", true},
};

std::map<std::string, std::string> faultEnv(const Fault& f, const fs::path& dir) {
  std::map<std::string, std::string> env{{"LD_PRELOAD", PERIGRAIN_FAULT_INJECTION},
                                         {"PERIGRAIN_FAULT_PATH", f.path},
                                         {"PERIGRAIN_FAULT_ERRNO", f.error},
                                         {"PERIGRAIN_FAULT_SKIP", std::to_string(f.skip)}};
  if (f.mid_run) env["PERIGRAIN_FAULT_ARMED_BY"] = (dir / "ckpt.bin").string();
  return env;
}

json readJson(const fs::path& p) { return json::parse(readFile(p), nullptr, false); }

class InjectedFaults : public ::testing::TestWithParam<Fault> {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("perigrain_inject_" + GetParam().name + "_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
    writeFile(root_ / "scene.toml", kCheckpointedScene);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(root_, ec);
  }
  ProcResult run(const std::vector<std::string>& args, std::map<std::string, std::string> env = {}) {
    return runPerigrain(args, root_, root_ / "capture", std::move(env));
  }
  fs::path root_;
};

// history.csv with every row as wide as its header.
void expectCompleteCsv(const fs::path& p) {
  const auto rows = nonEmptyLines(readFile(p));
  ASSERT_FALSE(rows.empty()) << p;
  const auto columns = std::count(rows[0].begin(), rows[0].end(), ',');
  for (const auto& r : rows) EXPECT_EQ(std::count(r.begin(), r.end(), ','), columns) << p << ": " << r;
}

TEST_P(InjectedFaults, EndsWithItsOwnCodeAndOneLineAndCanGoOn) {
  const Fault& f = GetParam();
  const fs::path ref = root_ / "reference";
  const ProcResult clean = run({"run", "scene.toml", "--quiet", "--no-figures", "--out", ref.string()});
  ASSERT_EQ(clean.exit_code, 0) << clean.describe();
  const std::string ref_checksum = readJson(ref / "summary.json").at("state_checksum");

  const fs::path dir = root_ / "run";
  const ProcResult r = run({"run", "scene.toml", "--quiet", "--no-figures", "--out", dir.string()}, faultEnv(f, dir));
  ASSERT_EQ(r.exit_code, 5) << r.describe();
  const auto err = nonEmptyLines(r.err);
  ASSERT_EQ(err.size(), 1u) << r.err;
  EXPECT_TRUE(std::regex_search(err[0], std::regex("error: .*'" + dir.string() + "/[a-z0-9_.]*" + f.path)))
      << "names the file: " << err[0];
  EXPECT_TRUE(contains(err[0], f.message)) << err[0];
  EXPECT_TRUE(contains(err[0], "MB free there")) << err[0];
  EXPECT_FALSE(contains(r.err, "HDF5-DIAG") || contains(r.err, "#000:") || contains(r.err, "Traceback"))
      << "a library error stack reached stderr";
  EXPECT_TRUE(contains(err[0], f.error == "ENOSPC" ? "free space, then"
                               : f.error == "EACCES" ? "make it writable again, then"
                                                     : "once the cause is fixed,"))
      << "the advice fits the error: " << err[0];

  for (const auto& name : listTree(dir)) EXPECT_FALSE(name.ends_with(".tmp")) << name << " left behind";
  if (fs::exists(dir / "scene.resolved.toml")) EXPECT_TRUE(contains(readFile(dir / "scene.resolved.toml"), "[sample]"));
  if (fs::exists(dir / "history.csv")) expectCompleteCsv(dir / "history.csv");
  if (fs::exists(dir / "summary.json")) {
    const json s = readJson(dir / "summary.json");
    ASSERT_TRUE(s.is_object()) << "summary.json is not complete JSON";
    EXPECT_EQ(s.at("exit_code"), 5);
    EXPECT_TRUE(contains(s.at("stop_reason").get<std::string>(), "output failed"));
  }
  if (fs::exists(dir / "fields.h5")) {
    const hid_t h = H5Fopen((dir / "fields.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    EXPECT_GE(h, 0) << "fields.h5 left unreadable";
    if (h >= 0) H5Fclose(h);
  }

  // Once the fault is gone: a restart from the checkpoint left, or a run again.
  const bool checkpoint = fs::exists(dir / "ckpt.bin") || fs::exists(dir / "ckpt.prev.bin");
  ASSERT_EQ(checkpoint, f.restart) << (f.restart ? "no checkpoint left to continue from" : "a checkpoint before the fault");
  ProcResult again;
  if (checkpoint) {
    EXPECT_TRUE(contains(err[0], "--restart " + dir.string())) << err[0];
    again = run({"run", "--quiet", "--no-figures", "--restart", dir.string()});
  } else {
    EXPECT_TRUE(contains(err[0], "run again with --overwrite")) << err[0];
    again = run({"run", "scene.toml", "--quiet", "--no-figures", "--overwrite", "--out", dir.string()});
  }
  ASSERT_EQ(again.exit_code, 0) << again.describe();
  EXPECT_EQ(readJson(dir / "summary.json").at("state_checksum"), ref_checksum);
}

// A study whose run cannot write an output (its summary.json says so) counts that run
// failed, not finished; --retry-failed continues it from its checkpoint once the
// fault is gone, to the aggregate of an undisturbed study.
TEST(InjectedFaultsStudy, RunThatCannotWriteIsFailedAndRetriedToTheUndisturbedAggregate) {
  const fs::path root = fs::temp_directory_path() / ("perigrain_inject_study_" + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root);
  const auto study = [&](const fs::path& out, std::vector<std::string> extra, std::map<std::string, std::string> env) {
    std::vector<std::string> args{"study", "--preset", "smoke", "--jobs", "2", "--threads", "1",
                                  "--out", out.string(), "--no-figures"};
    args.insert(args.end(), extra.begin(), extra.end());
    return runPerigrain(args, root, root / "capture", std::move(env));
  };
  const ProcResult clean = study(root / "clean", {}, {});
  ASSERT_EQ(clean.exit_code, 0) << clean.describe();
  std::vector<std::string> ids;
  for (const auto& e : fs::directory_iterator(root / "clean" / "runs")) ids.push_back(e.path().filename().string());
  std::sort(ids.begin(), ids.end());
  ASSERT_EQ(ids.size(), 4u);

  // broken_bonds.csv of one run, written after its last checkpoint: its summary.json
  // (written by the failing run) says exit code 5.
  const fs::path victim = root / "faulty" / "runs" / ids[1];
  const ProcResult faulty = study(root / "faulty", {},
                                  {{"LD_PRELOAD", PERIGRAIN_FAULT_INJECTION},
                                   {"PERIGRAIN_FAULT_PATH", (victim / "broken_bonds.csv").string()},
                                   {"PERIGRAIN_FAULT_ERRNO", "ENOSPC"}});
  EXPECT_EQ(faulty.exit_code, 1) << faulty.describe();
  EXPECT_TRUE(contains(faulty.err, "run " + ids[1] + " FAILED with exit code 5")) << faulty.err;
  ASSERT_TRUE(fs::exists(victim / "summary.json")) << "the case must leave a summary that says the run failed";
  EXPECT_EQ(json::parse(readFile(victim / "summary.json")).at("exit_code"), 5);

  const ProcResult retried = study(root / "faulty", {"--retry-failed"}, {});
  ASSERT_EQ(retried.exit_code, 0) << retried.describe();
  EXPECT_TRUE(contains(retried.err, "3 already finished (skipped)")) << retried.err;
  EXPECT_EQ(readFile(root / "faulty" / "aggregate.csv"), readFile(root / "clean" / "aggregate.csv"));
  std::error_code ec;
  fs::remove_all(root, ec);
}

INSTANTIATE_TEST_SUITE_P(EachOutput, InjectedFaults, ::testing::ValuesIn(kFaults),
                         [](const auto& info) { return info.param.name; });

// The figures, drawn last by the run's matplotlib script: a figure that cannot be
// written ends the run with exit 5 and the one line, which gives the command that
// draws them once the cause is gone; the data files and summary.json stay complete.
const std::vector<Fault> kFigureFaults = {
    {"CrackPngIoError", "crack.png", "EIO", 0, false, "Input/output error", false},
    {"StressStrainSvgNoSpace", "stress_strain.svg", "ENOSPC", 0, false, "No space left on device", false},
    {"CrackPermissionDenied", "crack", "EACCES", 0, false, "Permission denied", false},
};

class InjectedFigureFaults : public InjectedFaults {};

TEST_P(InjectedFigureFaults, EndWithItsOwnCodeAndTheCommandThatDrawsThem) {
  const Fault& f = GetParam();
  const fs::path ref = root_ / "reference";
  ASSERT_EQ(run({"run", "scene.toml", "--quiet", "--out", ref.string()}).exit_code, 0);
  if (!fs::exists(ref / "crack.png")) GTEST_SKIP() << "no Python with matplotlib here: the figures are not drawn";
  const std::string ref_checksum = readJson(ref / "summary.json").at("state_checksum");

  const fs::path dir = root_ / "run";
  const ProcResult r = run({"run", "scene.toml", "--quiet", "--out", dir.string()}, faultEnv(f, dir));
  ASSERT_EQ(r.exit_code, 5) << r.describe();
  const auto err = nonEmptyLines(r.err);
  ASSERT_EQ(err.size(), 1u) << r.err;
  EXPECT_TRUE(std::regex_search(err[0], std::regex("error: cannot write '" + dir.string() + "/[a-z_.]*" + f.path)))
      << "names the figure: " << err[0];
  EXPECT_TRUE(contains(err[0], f.message)) << err[0];
  EXPECT_TRUE(contains(err[0], "MB free there")) << err[0];
  EXPECT_FALSE(contains(r.err, "Traceback")) << "a Python error stack reached stderr";
  for (const auto& name : listTree(dir)) EXPECT_FALSE(name.ends_with(".tmp")) << name << " left behind";
  const json s = readJson(dir / "summary.json");
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s.at("state_checksum"), ref_checksum) << "the data files are the run's, complete";
  EXPECT_TRUE(s.at("full_failure").get<bool>());
  expectCompleteCsv(dir / "history.csv");

  // The command on the line, once the fault is gone, draws every figure.
  const auto at = err[0].find("draw the figures: ");
  ASSERT_NE(at, std::string::npos) << err[0];
  const std::string command = err[0].substr(at + std::string("draw the figures: ").size());
  EXPECT_EQ(std::system(("cd '" + root_.string() + "' && " + command + " > /dev/null 2>&1").c_str()), 0) << command;
  for (const char* figure : {"crack.png", "crack.svg", "stress_strain.png", "stress_strain.svg"})
    EXPECT_TRUE(fs::exists(dir / figure)) << figure;
}

INSTANTIATE_TEST_SUITE_P(Figures, InjectedFigureFaults, ::testing::ValuesIn(kFigureFaults),
                         [](const auto& info) { return info.param.name; });

}  // namespace
