// `perigrain verify --quasi-static`: the scene zoo and the validation against the
// event solver (see quasi_static.hpp).
#include "harness/verify/quasi_static.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "harness/io/atomic_file.hpp"
#include "harness/io/process.hpp"
#include "harness/scene/scene.hpp"
#include "harness/verify/driver_run.hpp"
#include "harness/verify/reference.hpp"

namespace perigrain {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

namespace {

// The termination rule of the zoo: the steps after the crack has crossed the
// sample at most this fraction of the steps before.
constexpr double kMaxStepsAfterCrossing = 0.5;
// "Kappa-sized" relaxations: the energy released in [0.5, 2] kappa.
constexpr double kKappaLow = 0.5, kKappaHigh = 2.0;

struct ZooScene {
  std::string name;
  std::vector<std::string> sets;
  bool quick = false;  // small: part of the test suite's quick run
};

std::vector<std::string> sample(double w, double h, int npd, double notch, double phi, double psi) {
  return {fmt::format("sample.width={}", w),         fmt::format("sample.height={}", h),
          fmt::format("sample.nodes_per_diameter={}", npd), fmt::format("sample.notch_length={}", notch),
          fmt::format("sample.grains.phi={}", phi),  fmt::format("materials.psi={}", psi),
          "output.snapshots=0"};
}

// Sizes 2 x 2 to 16 x 8 D, notches 0.5 to 3 D, phi 0 (grains with the matrix's
// properties: a homogeneous sample), 0.3 and 0.7, psi 0.25, 1 and 4, and 10 to
// 50 nodes per diameter.
std::vector<ZooScene> zoo() {
  return {
      {"size2x2_npd16", sample(2, 2, 16, 0.5, 0.5, 0.25), true},
      {"size4x4_npd10_homogeneous", [] {
         auto s = sample(4, 4, 10, 0.5, 0.05, 1);
         s.push_back("materials.grain.E=1");
         return s;
       }(), true},
      {"size4x4_npd10_phi0.7_psi4", sample(4, 4, 10, 0.5, 0.7, 4), true},
      {"size4x4_npd10_phi0.3_psi0.25", sample(4, 4, 10, 1, 0.3, 0.25), true},
      {"size4x4_npd16_phi0.5_psi1", sample(4, 4, 16, 0.5, 0.5, 1)},
      {"size8x8_npd16_default", sample(8, 8, 16, 1, 0.5, 0.25)},
      {"size8x8_npd16_notch3", sample(8, 8, 16, 3, 0.5, 0.25)},
      {"size8x8_npd16_phi0.7_psi4", sample(8, 8, 16, 1, 0.7, 4)},
      {"size16x8_npd10_phi0.3_psi1", sample(16, 8, 10, 1, 0.3, 1)},
      {"size4x4_npd24_phi0.7_psi4", sample(4, 4, 24, 0.5, 0.7, 4)},
      {"size4x4_npd50_phi0.5_psi0.25", sample(4, 4, 50, 0.5, 0.5, 0.25)},
  };
}

// What the history says about one run: equilibria that are not true ones, the
// energy per relaxation in kappa units, and the steps before and after the crack
// crossed.
struct HistoryFindings {
  int equilibria = 0, bad_equilibria = 0;
  std::vector<double> energy_per_relaxation;  // kappa units
  std::vector<double> steps_per_relaxation;   // from the first cut to the equilibrium that ends it
};

HistoryFindings readFindings(const fs::path& dir, double tolerance, double kappa) {
  HistoryFindings f;
  const HistoryTable h = readHistoryTable(dir / "history.csv");
  const int ev = h.column("event"), st = h.column("stress_over_sigma_m"), res = h.column("residual"),
            en = h.column("released_energy"), sp = h.column("step");
  if (ev < 0 || st < 0 || res < 0 || en < 0 || sp < 0) return f;
  bool snapback_since = false;
  double energy_at_end = 0, first_cut_step = 0;
  for (const auto& row : h.rows) {
    if (static_cast<int>(row.size()) <= std::max({ev, st, res, en, sp})) continue;
    if (row[ev] == "snapback" && !snapback_since) {
      snapback_since = true;
      first_cut_step = std::stod(row[sp]);
    }
    if (row[ev] != "equilibrium") continue;
    ++f.equilibria;
    const bool ok = !row[res].empty() && std::stod(row[res]) <= tolerance && std::stod(row[st]) >= 0.0;
    f.bad_equilibria += !ok;
    if (!snapback_since) continue;  // an equilibrium that ends no relaxation
    const double e = std::stod(row[en]);
    f.energy_per_relaxation.push_back((e - energy_at_end) / kappa);
    f.steps_per_relaxation.push_back(std::stod(row[sp]) - first_cut_step);
    energy_at_end = e;
    snapback_since = false;
  }
  return f;
}

double fractionWithin(const std::vector<double>& v, double lo, double hi) {
  if (v.empty()) return 1.0;
  return static_cast<double>(std::count_if(v.begin(), v.end(), [&](double x) { return x >= lo && x <= hi; })) /
         static_cast<double>(v.size());
}

double median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

ordered_json zooEntry(const ZooScene& z, const DriverRun& r) {
  const auto& s = r.summary;
  const Scene scene = loadScene((r.dir / "scene.resolved.toml").string());
  const HistoryFindings f = readFindings(r.dir, scene.solver.equilibrium_tolerance, s.value("kappa", 1.0));
  const std::int64_t steps = s.value("steps", std::int64_t{0}), crossed = s.value("crack_crossed_step", std::int64_t{-1});
  const double after_over_before =
      crossed > 0 ? static_cast<double>(steps - crossed) / static_cast<double>(crossed) : std::nan("");
  ordered_json j;
  j["name"] = z.name;
  j["sets"] = z.sets;
  j["exit_code"] = r.exit_code;
  j["full_failure"] = s.value("full_failure", false);
  j["nodes"] = s.value("nodes", 0LL);
  j["steps"] = steps;
  j["crack_crossed_step"] = crossed;
  j["steps_after_over_before_crossing"] = after_over_before;
  j["equilibria"] = f.equilibria;
  j["bad_equilibria"] = f.bad_equilibria;
  j["relaxations"] = f.energy_per_relaxation.size();
  j["energy_per_relaxation_median_kappa"] = median(f.energy_per_relaxation);
  j["energy_per_relaxation_max_kappa"] =
      f.energy_per_relaxation.empty() ? std::nan("")
                                      : *std::max_element(f.energy_per_relaxation.begin(), f.energy_per_relaxation.end());
  j["fraction_within_kappa_band"] = fractionWithin(f.energy_per_relaxation, kKappaLow, kKappaHigh);
  j["steps_per_relaxation_median"] = median(f.steps_per_relaxation);
  j["max_equilibrium_imbalance"] = s.value("max_equilibrium_imbalance", std::nan(""));
  j["peak_stress_over_sigma_m"] = s.value("peak_stress_over_sigma_m", 0.0);
  j["grain_damage_d"] = s.value("grain_damage_d", 0.0);
  j["wall_seconds"] = s.value("wall_seconds", 0.0);
  // Every run that ends in full failure has crossed (the solver sets the step at
  // a disconnection or a loss of stiffness at the latest).
  const bool terminates = crossed > 0 && after_over_before <= kMaxStepsAfterCrossing;
  j["pass"] = r.exit_code == 0 && j["full_failure"].get<bool>() && f.bad_equilibria == 0 && terminates;
  return j;
}

ordered_json runZoo(const QuasiStaticOptions& o, const std::string& exe, const fs::path& out) {
  std::vector<ZooScene> scenes;
  for (auto z : zoo())
    if (!o.quick || z.quick) {
      z.sets.insert(z.sets.end(), o.sets.begin(), o.sets.end());
      scenes.push_back(std::move(z));
    }
  std::vector<ordered_json> entries(scenes.size());
  inParallel(scenes.size(), o.jobs, [&](std::size_t i) {
    const DriverRun r =
        runDriverCase(exe, out / "zoo" / scenes[i].name, scenes[i].sets, out / "logs" / (scenes[i].name + ".log"), o.reuse);
    entries[i] = zooEntry(scenes[i], r);
    std::fprintf(stderr, "  zoo %-32s %s  steps %7lld  crossed %7lld  eq %3d (bad %d)  E/relax median %.2f kappa  %.1f s\n",
                 scenes[i].name.c_str(), entries[i]["pass"].get<bool>() ? "pass" : "FAIL",
                 static_cast<long long>(entries[i]["steps"].get<std::int64_t>()),
                 static_cast<long long>(entries[i]["crack_crossed_step"].get<std::int64_t>()),
                 entries[i]["equilibria"].get<int>(), entries[i]["bad_equilibria"].get<int>(),
                 entries[i]["energy_per_relaxation_median_kappa"].get<double>(),
                 entries[i]["wall_seconds"].get<double>());
  });
  return ordered_json(entries);
}

// One preset on one reference scene, against the event solver's run of it.
ordered_json validationEntry(const ordered_json& ref, const std::string& preset, const DriverRun& r,
                             const fs::path& reference_dir) {
  const fs::path ref_dir = reference_dir / ref.at("dir").get<std::string>();
  const double ref_peak = ref.value("peak_stress_over_sigma_m", 0.0), ref_d = ref.value("grain_damage_d", 0.0);
  const auto& s = r.summary;
  ordered_json j;
  j["scene"] = ref.at("name");
  j["preset"] = preset;
  j["full_failure"] = s.value("full_failure", false);
  j["peak_rel_error"] = ref_peak > 0 ? s.value("peak_stress_over_sigma_m", 0.0) / ref_peak - 1 : std::nan("");
  j["d_error"] = s.value("grain_damage_d", 0.0) - ref_d;
  j["jaccard"] = jaccard(readBrokenBonds(r.dir / "broken_bonds.csv"), readBrokenBonds(ref_dir / "broken_bonds.csv"));
  j["kernel_passes"] = s.value("kernel_passes", 0LL);
  j["wall_seconds"] = s.value("wall_seconds", 0.0);
  return j;
}

ordered_json runValidation(const QuasiStaticOptions& o, const std::string& exe, const fs::path& out) {
  ReferenceOptions ro;
  ro.out = o.reference;
  ro.reuse = true;
  ro.jobs = o.jobs;
  ro.small_only = true;  // the validation compares the small cases
  runReference(ro);
  std::ifstream in(fs::path(o.reference) / "reference.json");
  const auto refs = ordered_json::parse(in, nullptr, false);
  struct Job {
    ordered_json ref;
    std::string preset;
  };
  std::vector<Job> jobs;
  for (const auto& ref : refs.value("runs", ordered_json::array()))
    if (ref.value("nodes_per_diameter", 0) <= 16)
      for (const char* preset : {"fast", "default", "fine"}) jobs.push_back(Job{ref, std::string(preset)});
  std::vector<ordered_json> entries(jobs.size());
  inParallel(jobs.size(), o.jobs, [&](std::size_t i) {
    std::vector<std::string> sets;
    for (const auto& s : jobs[i].ref.at("sets"))
      if (s.get<std::string>() != "solver.method=event") sets.push_back(s.get<std::string>());
    sets.push_back("solver.accuracy=" + jobs[i].preset);
    sets.insert(sets.end(), o.sets.begin(), o.sets.end());
    const std::string name = jobs[i].ref.at("name").get<std::string>() + "_" + jobs[i].preset;
    const DriverRun r = runDriverCase(exe, out / "validation" / name, sets, out / "logs" / (name + ".log"), o.reuse);
    entries[i] = validationEntry(jobs[i].ref, jobs[i].preset, r, o.reference);
  });
  return ordered_json(entries);
}

void printTables(const ordered_json& zoo_entries, const ordered_json& validation) {
  fmt::print("| zoo scene | nodes | steps | crossed at | after/before | equilibria (bad) | largest imbalance | "
             "relaxations | steps per relaxation (median) | E/relaxation median (kappa) | in [0.5, 2] kappa | pass "
             "|\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& z : zoo_entries)
    fmt::print("| {} | {} | {} | {} | {:.2f} | {} ({}) | {:.1f}% | {} | {:.0f} | {:.2f} | {:.0f}% | {} |\n",
               z["name"].get<std::string>(), z["nodes"].get<std::int64_t>(), z["steps"].get<std::int64_t>(),
               z["crack_crossed_step"].get<std::int64_t>(), z["steps_after_over_before_crossing"].get<double>(),
               z["equilibria"].get<int>(), z["bad_equilibria"].get<int>(),
               100 * z["max_equilibrium_imbalance"].get<double>(), z["relaxations"].get<std::size_t>(),
               z["steps_per_relaxation_median"].get<double>(), z["energy_per_relaxation_median_kappa"].get<double>(),
               100 * z["fraction_within_kappa_band"].get<double>(), z["pass"].get<bool>() ? "yes" : "**no**");
  if (validation.empty()) return;
  fmt::print("\n| reference scene | preset | peak vs exact | d - d_exact | broken-bond overlap (Jaccard) | kernel "
             "passes |\n|---|---|---|---|---|---|\n");
  for (const auto& v : validation)
    fmt::print("| {} | {} | {:+.1f}% | {:+.3f} | {:.2f} | {} |\n", v["scene"].get<std::string>(),
               v["preset"].get<std::string>(), 100 * v["peak_rel_error"].get<double>(), v["d_error"].get<double>(),
               v["jaccard"].get<double>(), v["kernel_passes"].get<std::int64_t>());
  fmt::print("\n| preset | scenes | peak vs exact: median of abs / range | d - d_exact: largest abs | Jaccard: median "
             "/ smallest | kernel passes, all scenes |\n|---|---|---|---|---|---|\n");
  for (const char* preset : {"fast", "default", "fine"}) {
    std::vector<double> peak, d, jac;
    std::int64_t passes = 0;
    for (const auto& v : validation) {
      if (v["preset"].get<std::string>() != preset) continue;
      peak.push_back(v["peak_rel_error"].get<double>());
      d.push_back(std::abs(v["d_error"].get<double>()));
      jac.push_back(v["jaccard"].get<double>());
      passes += v["kernel_passes"].get<std::int64_t>();
    }
    if (peak.empty()) continue;
    std::vector<double> abs_peak(peak.size());
    std::transform(peak.begin(), peak.end(), abs_peak.begin(), [](double x) { return std::abs(x); });
    fmt::print("| {} | {} | {:.1f}% / {:+.1f}% to {:+.1f}% | {:.3f} | {:.2f} / {:.2f} | {} |\n", preset, peak.size(),
               100 * median(abs_peak), 100 * *std::min_element(peak.begin(), peak.end()),
               100 * *std::max_element(peak.begin(), peak.end()), *std::max_element(d.begin(), d.end()),
               median(jac), *std::min_element(jac.begin(), jac.end()), passes);
  }
}

}  // namespace

int runQuasiStatic(const QuasiStaticOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  const fs::path out(o.out);
  fs::create_directories(out);
  const std::string exe = selfExe();
  std::fprintf(stderr, "perigrain verify --quasi-static%s -> %s\n", o.quick ? " --quick" : "", out.c_str());
  const ordered_json zoo_entries = runZoo(o, exe, out);
  const ordered_json validation = o.validate && !o.quick ? runValidation(o, exe, out) : ordered_json::array();
  int failed = 0;
  for (const auto& z : zoo_entries) failed += !z["pass"].get<bool>();
  ordered_json j;
  j["version"] = "perigrain verify --quasi-static 1";
  j["passed"] = failed == 0;
  j["zoo_failed"] = failed;
  j["rules"] = {{"steps_after_over_before_crossing_at_most", kMaxStepsAfterCrossing},
                {"kappa_band", {kKappaLow, kKappaHigh}}};
  j["zoo"] = zoo_entries;
  j["validation"] = validation;
  j["wall_seconds"] = secondsSince(t0);
  writeFileAtomic((out / "quasi_static.json").string(), j.dump(2) + "\n");
  printTables(zoo_entries, validation);
  std::fprintf(stderr, "perigrain verify --quasi-static: %d of %zu zoo scenes failed, %.1f s; %s\n", failed,
               zoo_entries.size(), j["wall_seconds"].get<double>(), (out / "quasi_static.json").c_str());
  return failed == 0 ? 0 : 1;
}

}  // namespace perigrain
