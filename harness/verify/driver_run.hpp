// `perigrain run` as a subprocess with scene overrides, for the verify suites
// that compare whole runs: one thread each (so that runs can share the cores),
// the log beside, and a finished run of the same resolved scene read back
// instead of run again (the physics is deterministic).
#pragma once
#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cstddef>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

namespace perigrain {

struct DriverRun {
  std::filesystem::path dir;
  int exit_code = -1;
  bool reused = false;
  nlohmann::ordered_json summary;  // the run's summary.json; empty if it wrote none
};

// Whether dir holds a finished run (summary.json) whose resolved scene parses to
// defaultScene(sets), with solver.layout = layout where one is given.
bool finishedWithScene(const std::filesystem::path& dir, const std::vector<std::string>& sets,
                       const std::string& layout = "");

// `perigrain run --quiet --overwrite --out dir [--layout layout] --set ...` on one
// OpenMP thread, stdout and stderr to log (dir is emptied first); its exit code,
// -1 if it did not exit normally.
int runDriverProcess(const std::string& exe, const std::filesystem::path& dir, const std::vector<std::string>& sets,
                     const std::filesystem::path& log, const std::string& layout = "");

DriverRun runDriverCase(const std::string& exe, const std::filesystem::path& dir, const std::vector<std::string>& sets,
                        const std::filesystem::path& log, bool reuse);

// Calls fn(i) for i in [0, count), `jobs` at a time (each call typically one
// one-thread subprocess), in index order of start.
template <class Fn>
void inParallel(std::size_t count, int jobs, Fn&& fn) {
  std::atomic<std::size_t> next{0};
  std::vector<std::thread> pool;
  for (int t = 0; t < std::max(1, jobs); ++t)
    pool.emplace_back([&] {
      for (std::size_t i; (i = next.fetch_add(1)) < count;) fn(i);
    });
  for (auto& t : pool) t.join();
}

inline double secondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// The rows of a run's history.csv, by column name.
struct HistoryTable {
  std::vector<std::string> columns;
  std::vector<std::vector<std::string>> rows;
  int column(const std::string& name) const;  // -1 if absent
};
HistoryTable readHistoryTable(const std::filesystem::path& csv);

// The (owner ix, iy, partner jx, jy) of every bond in a run's broken_bonds.csv.
std::vector<std::array<int, 4>> readBrokenBonds(const std::filesystem::path& csv);
// |A ∩ B| / |A ∪ B| of two broken-bond lists (1 when both are empty).
double jaccard(std::vector<std::array<int, 4>> a, std::vector<std::array<int, 4>> b);

}  // namespace perigrain
