// A study under faults (label slow): `perigrain study --jobs 2` on the smoke preset
// with four seeds instead of one (16 runs of 1-3 s) and a checkpoint every 500 steps
// (about every 0.1 s), so that kills land before the first checkpoint and after
// later ones, while a random run process of the study is SIGKILLed every 0.2-1 s.
// After each exit the same command is given again, until the study ends
// with code 0; its aggregate.csv must then be byte for byte the one of the same
// study run undisturbed, no run may be marked failed, and at least one run must
// have continued from a checkpoint (summary.json restarted_from_step).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "support/run_process.hpp"

namespace fs = std::filesystem;
using namespace perigrain_test;

namespace {

// The smoke preset with seeds 1-4 and checkpoints every 500 steps (they change no result).
std::string soakStudy() {
  std::string text = readFile(fs::path(PERIGRAIN_SOURCE_DIR) / "examples/studies/smoke.toml");
  const std::string last = "\"output.snapshots=0\"]", seeds = "seeds = [1]";
  const auto at = text.find(last);
  if (at == std::string::npos) return {};
  text.replace(at, last.size(), "\"output.snapshots=0\", \"output.checkpoint_every=500\"]");
  const auto s = text.find(seeds);
  if (s == std::string::npos) return {};
  text.replace(s, seeds.size(), "seeds = [1, 2, 3, 4]");
  return text;
}

pid_t spawnStudy(const std::vector<std::string>& args, const fs::path& log) {
  std::vector<std::string> argv_strings{PERIGRAIN_BIN};
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& s : argv_strings) argv.push_back(s.data());
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (fd < 0) _exit(126);
    dup2(fd, 1);
    dup2(fd, 2);
    execv(argv[0], argv.data());
    _exit(127);
  }
  return pid;
}

bool isRunProcess(pid_t pid) {
  const std::string cmdline = readFile("/proc/" + std::to_string(pid) + "/cmdline");
  return cmdline.find(std::string("run") + '\0') != std::string::npos;
}

}  // namespace

TEST(StudySoak, RandomlyKilledRunsResumeToTheUndisturbedAggregate) {
  const fs::path root = fs::temp_directory_path() / ("perigrain_study_soak_" + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root);
  const std::string study = soakStudy();
  ASSERT_FALSE(study.empty()) << "examples/studies/smoke.toml no longer ends its set with output.snapshots=0 "
                                 "or has no 'seeds = [1]'";
  writeFile(root / "smoke.toml", study);
  auto args = [&](const fs::path& out) {
    return std::vector<std::string>{"study", (root / "smoke.toml").string(), "--jobs", "2", "--threads", "1",
                                    "--out", out.string(), "--no-figures"};
  };

  const ProcResult ref = runPerigrain(args(root / "reference"), root, root / "capture", {}, 900);
  ASSERT_EQ(ref.exit_code, 0) << ref.describe();
  const std::string reference = readFile(root / "reference" / "aggregate.csv");
  ASSERT_FALSE(reference.empty());

  std::mt19937 rng(20261222);
  std::uniform_real_distribution<double> pause(0.2, 1.0);
  const fs::path soaked = root / "soaked";
  const fs::path log = root / "soak.log";
  int kills = 0, calls = 0, code = -1;
  constexpr int kMaxKills = 30, kMaxCalls = 60;
  const auto t0 = std::chrono::steady_clock::now();
  while (code != 0 && calls < kMaxCalls && std::chrono::steady_clock::now() - t0 < std::chrono::minutes(20)) {
    ++calls;
    const pid_t pid = spawnStudy(args(soaked), log);
    ASSERT_GT(pid, 0);
    int status = 0;
    auto next_kill = std::chrono::steady_clock::now() + std::chrono::duration<double>(pause(rng));
    while (waitpid(pid, &status, WNOHANG) == 0) {
      if (kills < kMaxKills && std::chrono::steady_clock::now() >= next_kill) {
        std::vector<pid_t> runs;
        for (const pid_t c : childrenOf(pid))
          if (isRunProcess(c)) runs.push_back(c);
        if (!runs.empty()) {
          const pid_t victim = runs[std::uniform_int_distribution<std::size_t>(0, runs.size() - 1)(rng)];
          if (::kill(victim, SIGKILL) == 0) ++kills;
        }
        next_kill = std::chrono::steady_clock::now() + std::chrono::duration<double>(pause(rng));
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_TRUE(WIFEXITED(status)) << readFile(log);
    code = WEXITSTATUS(status);
    // 5: runs were killed and are left for the next call; anything else but 0 is a failure.
    ASSERT_TRUE(code == 0 || code == 5) << "study exited with " << code << "\n" << readFile(log);
  }
  std::printf("[ soak     ] %d kills over %d study calls, %.0f s\n", kills, calls,
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  ASSERT_EQ(code, 0) << readFile(log);
  EXPECT_GE(kills, 10) << "too few kills landed: the soak proves little";
  EXPECT_EQ(readFile(soaked / "aggregate.csv"), reference) << readFile(log);

  int continued = 0;
  for (const auto& e : fs::directory_iterator(soaked / "runs")) {
    EXPECT_NE(e.path().extension(), ".failed") << e.path();
    if (!e.is_directory()) continue;
    const auto j = nlohmann::json::parse(readFile(e.path() / "summary.json"), nullptr, false);
    ASSERT_TRUE(j.is_object()) << e.path();
    continued += !j.at("restarted_from_step").is_null();
  }
  EXPECT_GE(continued, 1) << "no run continued from a checkpoint: the restart path went untested";
  fs::remove_all(root);
}
