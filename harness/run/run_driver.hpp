// `perigrain run` without its command line: one full quasi-static tensile
// failure of a scene, from the scene file to the outputs, on every MPI rank.
#pragma once
#include <string>
#include <vector>

#include "harness/run/exit_codes.hpp"

namespace perigrain {

struct RunOptions {
  std::string scene_path;  // "" = the embedded default scene
  std::string layout;      // --layout: overrides solver.layout
  std::string out_dir = "out";
  std::vector<std::string> sets;  // --set section.key=value
  bool quiet = false;
  bool figures = true;  // --no-figures: no crack.png / stress_strain.png (the data files are complete)
  bool check = false;   // --check: print sizes and derived constants, run nothing
  std::string restart;  // --restart DIR: continue the run in DIR from its last checkpoint
  bool out_given = false;
  bool overwrite = false;  // --overwrite: replace another run's outputs in --out
};

// Runs the scene (or only checks it); returns the exit code. Bad input throws
// SceneError (exit code 2 for the caller).
int runScene(const RunOptions& options);

}  // namespace perigrain
