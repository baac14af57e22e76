// `perigrain run` as a subprocess with scene overrides, for the verify suites
// that compare whole runs: one thread each (so that runs can share the cores),
// the log beside, and a finished run of the same resolved scene read back
// instead of run again (the physics is deterministic).
#pragma once
#include <array>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace perigrain {

struct DriverRun {
  std::filesystem::path dir;
  int exit_code = -1;
  bool reused = false;
  nlohmann::ordered_json summary;  // the run's summary.json; empty if it wrote none
};

// Whether dir holds a finished run (summary.json) whose resolved scene parses to
// defaultScene(sets).
bool finishedWithScene(const std::filesystem::path& dir, const std::vector<std::string>& sets);

DriverRun runDriverCase(const std::string& exe, const std::filesystem::path& dir, const std::vector<std::string>& sets,
                        const std::filesystem::path& log, bool reuse);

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
