// The `perigrain study` subcommand: a parametric study (the paper's Sec. 5 grid of
// solid fraction phi x toughness ratio psi x packing seeds) run as one `perigrain run`
// subprocess per sample, several at once, resumable, with aggregation (Eq. 8 from the
// broken-bond counts cumulated over the samples of each (phi, psi)) and figures.
#pragma once
#include <CLI/CLI.hpp>

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace perigrain {

// One grid of a study file: every (phi, psi, seed) combination is one run, and every
// nodes_per_diameter of it where the grid names that axis (a convergence study).
struct StudyGrid {
  std::vector<double> phi, psi;
  std::vector<std::int64_t> seeds;
  std::vector<int> nodes_per_diameter;  // empty: the resolution of the scene and sets
  std::vector<std::string> sets;  // extra `--set` overrides for this grid's runs
};

struct Study {
  std::string name;
  std::string scene;              // absolute path of the base scene; "" = embedded default
  std::vector<std::string> sets;  // `--set` overrides for every run
  std::vector<StudyGrid> grids;
  std::string source;             // where it came from (file path or "<preset NAME>")
};

// One run of the study: `perigrain run <scene> <args...> --out DIR/runs/<id>`.
struct StudyRun {
  std::string id;  // phi<phi>_psi<psi>_s<seed>[_npd<n>], unique in a study
  double phi = 0, psi = 0;
  std::int64_t seed = 0;
  int nodes_per_diameter = 0;     // from the grid's axis; 0 = the scene's own
  std::vector<std::string> sets;  // study sets, grid sets, then nodes_per_diameter/phi/psi/seed
};

// Parses a study file. Throws SceneError (file:line:column, key, allowed values) on bad
// input; a relative `scene` is relative to the study file's directory.
Study parseStudy(std::string_view text, const std::string& source_name);
// The embedded presets: "smoke", "quick", "medium", "paper", "convergence" (same text as
// examples/studies/<name>.toml). Throws std::out_of_range for another name.
std::string_view studyPresetText(const std::string& name);
std::vector<std::string> studyPresetNames();
// Expands the grids into runs (duplicates removed, in grid order). Every run's scene is
// validated by the scene parser (bad keys or ranges throw SceneError).
std::vector<StudyRun> expandStudy(const Study& s);

// Registers `study` on app (see README "Parametric studies").
void addStudyCommand(CLI::App& app);

}  // namespace perigrain
