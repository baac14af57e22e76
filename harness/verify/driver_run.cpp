#include "harness/verify/driver_run.hpp"

#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <sstream>

#include "harness/io/process.hpp"
#include "harness/scene/scene.hpp"

namespace perigrain {

namespace fs = std::filesystem;

bool finishedWithScene(const fs::path& dir, const std::vector<std::string>& sets, const std::string& layout) {
  std::ifstream in(dir / "scene.resolved.toml");
  if (!in || !fs::exists(dir / "summary.json")) return false;
  std::ostringstream text;
  text << in.rdbuf();
  // The same scene, compared as parsed (not as text): a resolved file written
  // before a key existed parses to that key's default.
  try {
    Scene want = defaultScene(sets);
    if (!layout.empty()) want.solver.layout = layout;
    Scene had = parseScene(text.str(), (dir / "scene.resolved.toml").string());
    had.source = want.source;
    return had == want;
  } catch (const SceneError&) {
    return false;
  }
}

int runDriverProcess(const std::string& exe, const fs::path& dir, const std::vector<std::string>& sets,
                     const fs::path& log, const std::string& layout) {
  std::error_code ec;
  fs::remove_all(dir, ec);
  fs::create_directories(log.parent_path(), ec);
  std::string cmd = "OMP_NUM_THREADS=1 " + shellQuote(exe) + " run --quiet --overwrite --out " + shellQuote(dir.string());
  if (!layout.empty()) cmd += " --layout " + layout;
  for (const auto& s : sets) cmd += " --set " + shellQuote(s);
  cmd += " > " + shellQuote(log.string()) + " 2>&1";
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

DriverRun runDriverCase(const std::string& exe, const fs::path& dir, const std::vector<std::string>& sets,
                        const fs::path& log, bool reuse) {
  DriverRun r;
  r.dir = dir;
  r.reused = reuse && finishedWithScene(dir, sets);
  if (!r.reused) r.exit_code = runDriverProcess(exe, dir, sets, log);
  std::ifstream in(dir / "summary.json");
  if (in) {
    auto j = nlohmann::ordered_json::parse(in, nullptr, false);
    if (!j.is_discarded()) r.summary = std::move(j);
  }
  if (r.reused) r.exit_code = r.summary.value("full_failure", false) ? 0 : 4;
  return r;
}

namespace {
std::vector<std::string> splitCsvLine(const std::string& line) {
  std::vector<std::string> cells;
  std::size_t pos = 0;
  while (true) {
    const auto c = line.find(',', pos);
    cells.push_back(line.substr(pos, c == std::string::npos ? std::string::npos : c - pos));
    if (c == std::string::npos) return cells;
    pos = c + 1;
  }
}
}  // namespace

int HistoryTable::column(const std::string& name) const {
  const auto it = std::find(columns.begin(), columns.end(), name);
  return it == columns.end() ? -1 : static_cast<int>(it - columns.begin());
}

HistoryTable readHistoryTable(const fs::path& csv) {
  HistoryTable t;
  std::ifstream in(csv);
  std::string line;
  if (!std::getline(in, line)) return t;
  t.columns = splitCsvLine(line);
  while (std::getline(in, line))
    if (!line.empty()) t.rows.push_back(splitCsvLine(line));
  return t;
}

std::vector<std::array<int, 4>> readBrokenBonds(const fs::path& csv) {
  std::vector<std::array<int, 4>> bonds;
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);  // header ix,iy,jx,jy,class
  while (std::getline(in, line)) {
    const auto c = splitCsvLine(line);
    if (c.size() < 4) continue;
    bonds.push_back({std::stoi(c[0]), std::stoi(c[1]), std::stoi(c[2]), std::stoi(c[3])});
  }
  return bonds;
}

double jaccard(std::vector<std::array<int, 4>> a, std::vector<std::array<int, 4>> b) {
  std::sort(a.begin(), a.end());
  std::sort(b.begin(), b.end());
  std::vector<std::array<int, 4>> both;
  std::set_intersection(a.begin(), a.end(), b.begin(), b.end(), std::back_inserter(both));
  const std::size_t any = a.size() + b.size() - both.size();
  return any == 0 ? 1.0 : static_cast<double>(both.size()) / static_cast<double>(any);
}

}  // namespace perigrain
