// The memory a run needs, estimated before anything is allocated
// (harness/run/run_memory.hpp; the event solver's in harness/solvers/event/
// event_memory.hpp), end to end through the `perigrain` binary:
//  - `run --check` prints the estimate, summary.json holds it beside the peak
//    resident set the run measured (VmHWM), and the estimate is within 25% of
//    the peak resident set the kernel reports for the process (wait4's
//    ru_maxrss) for three snap-back scenes and one event-solver scene, each
//    stopped after a few steps (solver.max_steps) with one checkpoint written;
//  - a scene that does not fit is refused with exit code 2 (needed and
//    available MB, the keys that shrink it) and nothing is written; so is
//    `pack --grains` beyond the memory (MemAvailable given by
//    PERIGRAIN_MEMORY_AVAILABLE_MB).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <regex>
#include <string>
#include <vector>

#include "support/run_process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace perigrain_test;

namespace {

class Memory : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    root_ = fs::temp_directory_path() /
            (std::string("perigrain_memory_") + info->name() + "_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(work());
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(root_, ec);
  }
  fs::path work() const { return root_ / "work"; }
  ProcResult run(const std::vector<std::string>& args, std::map<std::string, std::string> env = {}) {
    return runPerigrain(args, work(), root_ / "capture", std::move(env));
  }

  // `run --check` and the run of the same scene; returns {estimate printed by
  // --check, estimate in summary.json, VmHWM in summary.json, ru_maxrss}, in MB.
  struct Measured {
    double check_mb = 0, summary_estimate_mb = 0, summary_peak_mb = 0, rusage_mb = 0;
  };
  Measured measure(const std::string& name, const std::vector<std::string>& sets) {
    std::vector<std::string> check{"run", "--check"};
    check.insert(check.end(), sets.begin(), sets.end());
    const ProcResult c = run(check);
    EXPECT_EQ(c.exit_code, 0) << c.describe();
    Measured m;
    std::smatch match;
    // "memory           peak about 41.3 MiB (...)" or, for the event solver,
    // "event solver     41.3 MiB (factor nnz(L) = ...".
    if (std::regex_search(c.out, match, std::regex(R"(memory +peak about ([0-9.]+) (MiB|GiB))")) ||
        std::regex_search(c.out, match, std::regex(R"(event solver +([0-9.]+) (MiB|GiB))")))
      m.check_mb = std::stod(match[1]) * (match[2] == "GiB" ? 1024.0 : 1.0) * 1048576.0 / 1e6;
    else
      ADD_FAILURE() << "no memory estimate in --check:\n" << c.out;
    const fs::path dir = work() / name;
    std::vector<std::string> args{"run", "--quiet", "--no-figures", "--out", dir.string()};
    args.insert(args.end(), sets.begin(), sets.end());
    const ProcResult r = run(args);
    EXPECT_EQ(r.exit_code, 4) << r.describe();  // stopped by solver.max_steps, outputs written
    const json s = json::parse(readFile(dir / "summary.json"), nullptr, false);
    if (!s.is_object()) {
      ADD_FAILURE() << "no summary.json in " << dir;
      return m;
    }
    m.summary_estimate_mb = s.value("memory_estimate_mb", 0.0);
    m.summary_peak_mb = s.value("peak_memory_mb", 0.0);
    m.rusage_mb = static_cast<double>(r.max_rss_kib) * 1024.0 / 1e6;
    std::printf("[ memory   ] %-8s estimate %8.1f MB (--check %8.1f MB), VmHWM %8.1f MB, ru_maxrss %8.1f MB, "
                "estimate/peak %.3f\n",
                name.c_str(), m.summary_estimate_mb, m.check_mb, m.summary_peak_mb, m.rusage_mb,
                m.summary_estimate_mb / m.rusage_mb);
    return m;
  }

  fs::path root_;
};

std::vector<std::string> sceneSets(double width, int nodes_per_diameter, const std::string& method) {
  // A few steps with one checkpoint among them: the checkpoint's gathers are the
  // largest transient of a snap-back run.
  return {"--set", "sample.width=" + std::to_string(width),
          "--set", "sample.height=" + std::to_string(width),
          "--set", "sample.nodes_per_diameter=" + std::to_string(nodes_per_diameter),
          "--set", "solver.method=" + method,
          "--set", std::string("solver.max_steps=") + (method == "event" ? "10" : "40"),
          "--set", "output.checkpoint_every=20"};
}

void expectWithinAQuarter(const char* what, double estimate, double measured) {
  ASSERT_GT(measured, 0) << what;
  EXPECT_NEAR(estimate / measured, 1.0, 0.25) << what << ": estimate " << estimate << " MB, measured " << measured
                                               << " MB";
}

}  // namespace

TEST_F(Memory, SnapBackEstimateIsWithinAQuarterOfThePeakResidentSet) {
  // 32 x 32 nodes, the default grid (128 x 128) and 512 x 512: the process, the
  // default run, and one where the grid's arrays are most of the peak.
  const struct {
    const char* name;
    double width;
    int npd;
  } sizes[] = {{"small", 2, 16}, {"default", 8, 16}, {"larger", 16, 32}};
  for (const auto& z : sizes) {
    SCOPED_TRACE(z.name);
    const Measured m = measure(z.name, sceneSets(z.width, z.npd, "snapback"));
    // The three views of one estimate agree (printed in MiB, stored in MB).
    EXPECT_NEAR(m.check_mb, m.summary_estimate_mb, 0.1 + 0.001 * m.summary_estimate_mb);
    // The run's own VmHWM is what the kernel reports for the process.
    EXPECT_NEAR(m.summary_peak_mb / m.rusage_mb, 1.0, 0.05);
    expectWithinAQuarter(z.name, m.summary_estimate_mb, m.rusage_mb);
  }
}

TEST_F(Memory, EventEstimateIsWithinAQuarterOfThePeakResidentSet) {
  // The default grid (128 x 128): the factor (symbolic analysis) is most of it.
  const Measured m = measure("event", sceneSets(8, 16, "event"));
  EXPECT_NEAR(m.check_mb, m.summary_estimate_mb, 0.1 + 0.001 * m.summary_estimate_mb);
  expectWithinAQuarter("event", m.summary_estimate_mb, m.rusage_mb);
}

TEST_F(Memory, SceneThatDoesNotFitIsRefusedBeforeAnythingIsWritten) {
  // 400,000 x 400,000 nodes: terabytes, refused from the scene alone.
  const std::vector<std::string> huge = {"--set", "sample.width=1000", "--set", "sample.height=1000", "--set",
                                         "sample.nodes_per_diameter=400"};
  for (const bool check : {true, false}) {
    SCOPED_TRACE(check ? "--check" : "run");
    std::vector<std::string> args{"run"};
    if (check)
      args.push_back("--check");
    else
      args.insert(args.end(), {"--quiet", "--out", (work() / "big").string()});
    args.insert(args.end(), huge.begin(), huge.end());
    const ProcResult r = run(args);
    EXPECT_EQ(r.exit_code, 2) << r.describe();
    EXPECT_LT(r.seconds, 10.0) << "refused only after building the sample";
    EXPECT_TRUE(contains(r.err, "does not fit in memory")) << r.err;
    EXPECT_TRUE(std::regex_search(r.err, std::regex(R"(needs about [0-9.]+ [GT]iB[^;]*\([0-9]+ MB\))"))) << r.err;
    EXPECT_TRUE(std::regex_search(r.err, std::regex(R"(MemAvailable \(/proc/meminfo\) is [0-9.]+ [MG]iB \([0-9]+ MB\))")))
        << r.err;
    for (const char* key : {"sample.width", "sample.height", "sample.nodes_per_diameter"})
      EXPECT_TRUE(contains(r.err, key)) << key << " not named: " << r.err;
    EXPECT_TRUE(listTree(work()).empty()) << "a refused run wrote " << *listTree(work()).begin();
  }
  // The default scene fits here, and does not in 5 MB.
  EXPECT_EQ(run({"run", "--check"}).exit_code, 0);
  const ProcResult small = run({"run", "--check"}, {{"PERIGRAIN_MEMORY_AVAILABLE_MB", "5"}});
  EXPECT_EQ(small.exit_code, 2) << small.describe();
  EXPECT_TRUE(contains(small.err, "MemAvailable (/proc/meminfo) is 4.8 MiB (5 MB)")) << small.err;
}

TEST_F(Memory, PackBeyondTheMemoryIsRefused) {
  const fs::path out = work() / "grains.csv";
  const ProcResult r = run({"pack", "--grains", "1000000", "--out", out.string()},
                           {{"PERIGRAIN_MEMORY_AVAILABLE_MB", "50"}});
  EXPECT_EQ(r.exit_code, 2) << r.describe();
  EXPECT_TRUE(contains(r.err, "--grains 1000000 does not fit in memory")) << r.err;
  EXPECT_TRUE(std::regex_search(r.err, std::regex(R"(needs about [0-9.]+ MiB \([0-9]+ MB)"))) << r.err;
  EXPECT_TRUE(std::regex_search(r.err, std::regex(R"(allowed: --grains <= [0-9]+)"))) << r.err;
  EXPECT_FALSE(fs::exists(out));
  // What fits in the same memory is packed.
  const ProcResult ok = run({"pack", "--grains", "200", "--quiet", "--out", out.string()},
                            {{"PERIGRAIN_MEMORY_AVAILABLE_MB", "50"}});
  EXPECT_EQ(ok.exit_code, 0) << ok.describe();
  EXPECT_TRUE(fs::exists(out));
}
