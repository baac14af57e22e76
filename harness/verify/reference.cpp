// `perigrain verify --reference`: the suite, its runs as subprocesses, reference.json.
#include "harness/verify/reference.hpp"

#include <fmt/format.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "harness/io/atomic_file.hpp"
#include "harness/io/process.hpp"
#include "harness/scene/scene.hpp"
#include "harness/verify/driver_run.hpp"

namespace perigrain {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

namespace {

// The sample of every case: 4 × 4 mean diameters, the default notch and grips.
constexpr double kSampleSize = 4.0;
constexpr int kSmallResolution = 16, kLargeResolution = 50;

struct RunRecord {
  ReferenceCase c;
  int exit_code = -1;
  bool reused = false;
  ordered_json summary;  // the run's summary.json, empty if it wrote none
};

RunRecord runCase(const ReferenceCase& c, const fs::path& out, const std::string& exe, bool reuse) {
  RunRecord r;
  r.c = c;
  const fs::path dir = out / "runs" / c.name;
  const std::vector<std::string> sets = c.sets();
  const DriverRun run = runDriverCase(exe, dir, sets, out / "logs" / (c.name + ".log"), reuse);
  r.exit_code = run.exit_code;
  r.reused = run.reused;
  r.summary = run.summary;
  std::fprintf(stderr, "  %-40s exit %d%s  events %6lld  peak %.4f  d %.4f  %7.1f s\n", c.name.c_str(),
               r.exit_code, r.reused ? " (reused)" : "", static_cast<long long>(r.summary.value("steps", 0LL)),
               r.summary.value("peak_stress_over_sigma_m", 0.0), r.summary.value("grain_damage_d", 0.0),
               r.summary.value("wall_seconds", 0.0));
  return r;
}

ordered_json recordJson(const RunRecord& r, const fs::path& out) {
  const auto& s = r.summary;
  ordered_json j;
  j["name"] = r.c.name;
  j["phi"] = r.c.phi;
  j["psi"] = r.c.psi;
  j["seed"] = r.c.seed;
  j["nodes_per_diameter"] = r.c.nodes_per_diameter;
  j["sets"] = r.c.sets();
  j["dir"] = fs::relative(out / "runs" / r.c.name, out).string();
  j["exit_code"] = r.exit_code;
  j["reused"] = r.reused;
  j["full_failure"] = s.value("full_failure", false);
  j["events"] = s.value("steps", 0LL);
  j["nodes"] = s.value("nodes", 0LL);
  j["peak_stress_over_sigma_m"] = s.value("peak_stress_over_sigma_m", 0.0);
  j["strain_at_peak"] = s.value("strain_at_peak", 0.0);
  j["grain_damage_d"] = s.value("grain_damage_d", 0.0);
  j["snapbacks"] = s.value("snapbacks", 0LL);
  j["wall_seconds"] = s.value("wall_seconds", 0.0);
  j["state_checksum"] = s.value("state_checksum", std::string());
  return j;
}

std::string number(double v) { return fmt::format("{}", v); }

}  // namespace

std::vector<std::string> ReferenceCase::sets() const {
  return {"solver.method=event",
          "sample.width=" + number(kSampleSize),
          "sample.height=" + number(kSampleSize),
          "sample.nodes_per_diameter=" + std::to_string(nodes_per_diameter),
          "sample.grains.phi=" + number(phi),
          "materials.psi=" + number(psi),
          "sample.grains.seed=" + std::to_string(seed)};
}

std::vector<ReferenceCase> referenceSuite() {
  std::vector<ReferenceCase> suite;
  for (double phi : {0.3, 0.7})
    for (double psi : {0.25, 1.0, 4.0})
      for (int seed : {1, 2})
        suite.push_back({fmt::format("event_phi{}_psi{}_seed{}_npd{}", phi, psi, seed, kSmallResolution), phi, psi,
                         seed, kSmallResolution, false});
  // The default scene's phi, psi and packing at the resolution of the paper.
  const Scene d = defaultScene();
  ReferenceCase large{"", d.sample.grains.phi, d.materials.psi.value_or(0.25), static_cast<int>(d.sample.grains.seed),
                      kLargeResolution, true};
  large.name = fmt::format("event_phi{}_psi{}_seed{}_npd{}", large.phi, large.psi, large.seed, kLargeResolution);
  suite.push_back(large);
  return suite;
}

int runReference(const ReferenceOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  const fs::path out(o.out);
  fs::create_directories(out / "runs");
  fs::create_directories(out / "logs");
  const std::string exe = selfExe();
  std::vector<ReferenceCase> suite = referenceSuite();
  if (o.small_only) std::erase_if(suite, [](const ReferenceCase& c) { return c.large; });
  std::vector<RunRecord> records(suite.size());
  std::fprintf(stderr, "perigrain verify --reference: %zu event-solver runs -> %s\n", suite.size(), out.c_str());
  // The small cases `jobs` at a time, in suite order; then the large ones alone.
  inParallel(suite.size(), o.jobs, [&](std::size_t i) {
    if (!suite[i].large) records[i] = runCase(suite[i], out, exe, o.reuse);
  });
  for (std::size_t i = 0; i < suite.size(); ++i)
    if (suite[i].large) records[i] = runCase(suite[i], out, exe, o.reuse);
  int failed = 0;
  ordered_json runs = ordered_json::array();
  for (const RunRecord& r : records) {
    failed += !(r.exit_code == 0 && r.summary.value("full_failure", false));
    runs.push_back(recordJson(r, out));
  }
  const double wall = secondsSince(t0);
  ordered_json j;
  j["version"] = "perigrain verify --reference 1";
  j["what"] = "exact quasi-static reference (solver.method = \"event\") for the snap-back validation";
  j["passed"] = failed == 0;
  j["runs_failed"] = failed;
  j["runs_total"] = records.size();
  j["wall_seconds"] = wall;
  j["runs"] = runs;
  writeFileAtomic((out / "reference.json").string(), j.dump(2) + "\n");
  std::fprintf(stderr, "perigrain verify --reference: %d of %zu runs did not reach full failure, %.1f s; %s\n", failed,
               records.size(), wall, (out / "reference.json").c_str());
  return failed == 0 ? 0 : 1;
}

}  // namespace perigrain
