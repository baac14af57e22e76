// `perigrain verify --reference [--out DIR] [--reuse] [--jobs N]`: the exact
// quasi-static reference runs that the snap-back control is validated against.
// The event solver (solver.method = "event") runs every scene of the suite to
// full failure as `perigrain run` does, and each run's outputs (summary.json,
// history.csv, fields.h5, scene.resolved.toml) stay in DIR/runs/<name>/ for the
// comparison; DIR/reference.json lists the runs (scene overrides, peak stress,
// grain damage d, events, wall time, state checksum) and whether each reached
// full failure. Exit code 0 when every run did, 1 otherwise.
#pragma once
#include <string>
#include <vector>

namespace perigrain {

struct ReferenceCase {
  std::string name;
  double phi = 0.5, psi = 0.25;
  int seed = 1, nodes_per_diameter = 16;
  bool large = false;  // run alone, after the small ones
  std::vector<std::string> sets() const;
};

// The suite: phi 0.3 and 0.7 × psi 0.25, 1 and 4 × packings (seeds) 1 and 2 on a
// 4 × 4 D sample at 16 nodes per diameter (64 × 64 nodes), and the default phi
// and psi on the same sample at 50 nodes per diameter (200 × 200 nodes).
std::vector<ReferenceCase> referenceSuite();

struct ReferenceOptions {
  std::string out = "out/reference";
  bool reuse = false;  // a finished run of the same resolved scene is read, not rerun
  int jobs = 2;        // small runs at a time, one thread each
  bool small_only = false;  // the small cases only (what the snap-back validation compares against)
};

int runReference(const ReferenceOptions& options);

}  // namespace perigrain
