// Faults that come from the machine, end to end through the `perigrain` binary:
//  - a full file system (a small tmpfs): exit 5, one line naming the file and the
//    error, no HDF5 error stack, complete files left complete, and --restart after
//    the space is freed ends with the uninterrupted run's state_checksum;
//  - an --out that holds another run's outputs: refused (exit 2, nothing changed)
//    unless --overwrite, which replaces only the files a run writes;
//  - a second run into a directory a run is writing into: refused at once; the
//    lock goes with the process, even after SIGKILL;
//  - the output size `run --check` prints against what a run writes.
// The tmpfs cases need mount(2) (root, or a container that allows it); they skip
// with a message where it is refused.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "support/checkpointed_scene.hpp"
#include "support/run_process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace perigrain_test;

namespace {

const std::string& kScene = kCheckpointedScene;

class Faults : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    root_ = fs::temp_directory_path() / (std::string("perigrain_faults_") + info->name() + "_" +
                                         std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(work());
    writeFile(work() / "scene.toml", kScene);
  }
  void TearDown() override {
    for (const auto& m : mounts_) ::umount2(m.c_str(), MNT_DETACH);
    std::error_code ec;
    fs::remove_all(root_, ec);
  }
  fs::path work() const { return root_ / "work"; }
  ProcResult run(const std::vector<std::string>& args) { return runPerigrain(args, work(), root_ / "capture"); }
  // A tmpfs of `kib` KiB at work()/name, or "" (and the reason) if mount is refused.
  std::string mountTmpfs(const std::string& name, int kib) {
    const fs::path at = work() / name;
    fs::create_directories(at);
    const std::string opts = "size=" + std::to_string(kib) + "k";
    if (::mount("tmpfs", at.c_str(), "tmpfs", 0, opts.c_str()) != 0) return {};
    mounts_.push_back(at.string());
    return at.string();
  }
  static bool resize(const std::string& at, int kib) {
    const std::string opts = "size=" + std::to_string(kib) + "k";
    return ::mount("tmpfs", at.c_str(), "tmpfs", MS_REMOUNT, opts.c_str()) == 0;
  }

  fs::path root_;
  std::vector<std::string> mounts_;
};

json readJson(const fs::path& p) { return json::parse(readFile(p), nullptr, false); }

// Starts `perigrain args...` in `cwd` without waiting (stdout/stderr to files).
pid_t spawnPerigrain(const std::vector<std::string>& args, const fs::path& cwd, const fs::path& log) {
  std::vector<std::string> argv_strings{PERIGRAIN_BIN};
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& s : argv_strings) argv.push_back(s.data());
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd < 0 || chdir(cwd.c_str()) != 0) _exit(126);
    dup2(fd, 1);
    dup2(fd, 2);
    setenv("OMP_NUM_THREADS", "1", 1);
    execv(argv[0], argv.data());
    _exit(127);
  }
  return pid;
}

}  // namespace

TEST_F(Faults, ReusedOutputDirectoryIsRefusedUnlessOverwrite) {
  const fs::path dir = work() / "out";
  ASSERT_EQ(run({"run", "scene.toml", "--quiet", "--out", dir.string()}).exit_code, 0);
  writeFile(dir / "notes.txt", "the user's own file\n");
  const std::string summary = readFile(dir / "summary.json");
  const std::set<std::string> before = listTree(dir);

  const ProcResult again = run({"run", "scene.toml", "--quiet", "--out", dir.string(), "--set", "sample.grains.phi=0.3"});
  EXPECT_EQ(again.exit_code, 2) << again.describe();
  EXPECT_TRUE(contains(again.err, "holds another run's outputs")) << again.err;
  EXPECT_TRUE(contains(again.err, "--overwrite")) << again.err;
  EXPECT_EQ(nonEmptyLines(again.err).size(), 1u) << again.err;
  EXPECT_EQ(readFile(dir / "summary.json"), summary) << "a refused run changed the first run's summary";
  EXPECT_EQ(listTree(dir), before);

  // Without a Python that draws, the second run draws no figures: the first run's
  // must not stay beside its data.
  const ProcResult over = runPerigrain(
      {"run", "scene.toml", "--quiet", "--overwrite", "--out", dir.string(), "--set", "sample.grains.phi=0.3"},
      work(), root_ / "capture", {{"PERIGRAIN_PYTHON", (work() / "no-such-python").string()}});
  EXPECT_EQ(over.exit_code, 0) << over.describe();
  EXPECT_EQ(readFile(dir / "notes.txt"), "the user's own file\n") << "--overwrite removed a file no run wrote";
  for (const char* figure : {"crack.png", "stress_strain.png", "crack.svg", "stress_strain.svg"})
    EXPECT_FALSE(fs::exists(dir / figure)) << figure << " of the first run";
  EXPECT_NE(readFile(dir / "summary.json"), summary);
  EXPECT_DOUBLE_EQ(readJson(dir / "summary.json").at("phi_target").get<double>(), 0.3);
}

TEST_F(Faults, SecondRunIntoABusyDirectoryIsRefusedAndTheLockDiesWithTheProcess) {
  const fs::path dir = work() / "busy";
  // The default scene: several seconds, long enough to be caught running.
  const pid_t first = spawnPerigrain({"run", "--quiet", "--out", dir.string()}, work(), root_ / "first.log");
  ASSERT_GT(first, 0);
  const auto t0 = std::chrono::steady_clock::now();
  while (!fs::exists(dir / "scene.resolved.toml") && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60))
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ASSERT_TRUE(fs::exists(dir / "scene.resolved.toml")) << readFile(root_ / "first.log");

  const ProcResult second = run({"run", "--quiet", "--overwrite", "--out", dir.string()});
  int status = 0;
  const bool first_still_running = waitpid(first, &status, WNOHANG) == 0;
  EXPECT_EQ(second.exit_code, 2) << second.describe();
  EXPECT_TRUE(contains(second.err, "another perigrain run (pid " + std::to_string(first) + ")")) << second.err;
  EXPECT_LT(second.seconds, 5.0) << "the refusal must come at once";
  ASSERT_TRUE(first_still_running) << "the first run ended before the second was tried: the test proves nothing";

  kill(first, SIGKILL);
  waitpid(first, &status, 0);
  // The lock went with the killed process: a run may now take the directory.
  const ProcResult third =
      run({"run", "--quiet", "--overwrite", "--out", dir.string(), "--set", "solver.max_steps=50"});
  EXPECT_EQ(third.exit_code, 4) << third.describe();  // max_steps reached: outputs written
  EXPECT_TRUE(fs::exists(dir / "summary.json"));
}

TEST_F(Faults, FullFileSystemEndsWithItsOwnCodeAndRestartContinues) {
  const fs::path ref = work() / "reference";
  ASSERT_EQ(run({"run", "scene.toml", "--quiet", "--out", ref.string()}).exit_code, 0);
  const std::string ref_checksum = readJson(ref / "summary.json").at("state_checksum");
  // The figures are drawn last, after the checkpoints are gone: the sizes below are
  // fractions of the other outputs.
  std::uintmax_t ref_bytes = 0;
  for (const auto& e : fs::directory_iterator(ref)) {
    const std::string name = e.path().filename().string();
    if (!name.starts_with("crack.") && !name.starts_with("stress_strain.")) ref_bytes += e.file_size();
  }
  // File systems that fill up in fields.h5 at its start, in a later snapshot or a
  // checkpoint, and in the final outputs while the checkpoints are still there
  // (fractions of what the run leaves at its end).
  int continued = 0;
  for (const double fraction : {0.05, 0.4, 0.8, 1.1}) {
    const int kib = std::max(16, static_cast<int>(fraction * static_cast<double>(ref_bytes) / 1024));
    SCOPED_TRACE("tmpfs of " + std::to_string(kib) + " KiB");
    const std::string fs_root = mountTmpfs("tmpfs_" + std::to_string(kib), kib);
    if (fs_root.empty()) GTEST_SKIP() << "cannot mount a tmpfs here (needs root or CAP_SYS_ADMIN)";
    const fs::path dir = fs::path(fs_root) / "run";
    const ProcResult r = run({"run", "scene.toml", "--quiet", "--out", dir.string()});
    ASSERT_EQ(r.exit_code, 5) << r.describe();
    const auto err = nonEmptyLines(r.err);
    ASSERT_EQ(err.size(), 1u) << r.err;
    EXPECT_TRUE(std::regex_search(err[0], std::regex("error: .*'" + dir.string() + "/[a-z0-9_.]+'")))
        << "names the file: " << err[0];
    EXPECT_TRUE(contains(err[0], "No space left on device")) << err[0];
    EXPECT_TRUE(contains(err[0], "MB free there")) << err[0];
    EXPECT_FALSE(contains(r.err, "HDF5-DIAG")) << "a library error stack reached stderr";
    // What is left is complete: the resolved scene, a summary that says what happened
    // (where it fitted), and checkpoints that a restart accepts.
    if (fs::exists(dir / "summary.json")) {
      const json s = readJson(dir / "summary.json");
      ASSERT_TRUE(s.is_object());
      EXPECT_EQ(s.at("exit_code"), 5);
      EXPECT_TRUE(contains(s.at("stop_reason").get<std::string>(), "output failed"));
    }
    for (const auto& f : listTree(dir)) EXPECT_FALSE(f.ends_with(".tmp")) << f << " left behind";
    if (!fs::exists(dir / "ckpt.bin")) {
      EXPECT_TRUE(contains(err[0], "run again with --overwrite")) << err[0];
      continue;
    }
    EXPECT_TRUE(contains(err[0], "--restart " + dir.string())) << err[0];
    ASSERT_TRUE(resize(fs_root, 64 * 1024));
    const ProcResult again = run({"run", "--quiet", "--restart", dir.string()});
    ASSERT_EQ(again.exit_code, 0) << again.describe();
    EXPECT_EQ(readJson(dir / "summary.json").at("state_checksum"), ref_checksum);
    ++continued;
  }
  EXPECT_GE(continued, 1) << "no size failed after a checkpoint: the restart path went untested";
}

TEST_F(Faults, CheckEstimatesTheOutputSize) {
  for (const int width : {2, 4, 8}) {
    SCOPED_TRACE("width " + std::to_string(width));
    const std::vector<std::string> sets = {"--set", "sample.width=" + std::to_string(width), "--set",
                                           "sample.height=" + std::to_string(width)};
    std::vector<std::string> check{"run", "--check"};
    check.insert(check.end(), sets.begin(), sets.end());
    const ProcResult c = run(check);
    ASSERT_EQ(c.exit_code, 0) << c.describe();
    std::smatch m;
    ASSERT_TRUE(std::regex_search(c.out, m, std::regex(R"(outputs +about ([0-9.]+) MB)"))) << c.out;
    const double estimate = std::stod(m[1]) * 1e6;
    const fs::path dir = work() / ("size_" + std::to_string(width));
    std::vector<std::string> args{"run", "--quiet", "--out", dir.string()};
    args.insert(args.end(), sets.begin(), sets.end());
    ASSERT_EQ(run(args).exit_code, 0);
    double bytes = 0;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_regular_file()) bytes += static_cast<double>(e.file_size());
    EXPECT_NEAR(estimate / bytes, 1.0, 0.25) << "estimate " << estimate << " bytes, written " << bytes;
  }
}
