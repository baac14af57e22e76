// `perigrain verify --quasi-static [--quick] [--out DIR] [--reference DIR] [--reuse]
// [--jobs N]`: is the snap-back control quasi-static?
//  - the scene zoo: samples from 2 x 2 to 16 x 8 mean diameters, notches of 0.5 to
//    3 D, phi 0 to 0.7, psi 0.25 to 4, 10 to 50 nodes per diameter, each run to
//    full failure at the default preset: every equilibrium a true one (residual
//    within its tolerance, no negative stress), the energy released per
//    relaxation (between two equilibria that end relaxations) in kappa units, and
//    the steps after the crack has crossed the sample at most half those before;
//  - the validation: the three accuracy presets on the scenes of
//    `verify --reference` (the exact quasi-static runs, made first if DIR lacks
//    them): peak stress, grain damage d and the overlap (Jaccard) of the
//    broken-bond sets against the event solver's.
// Writes DIR/quasi_static.json and prints the tables (Markdown). Exit code 0 when
// every zoo scene passes, 1 otherwise; the validation is measured, not passed/failed.
#pragma once
#include <string>
#include <vector>

namespace perigrain {

struct QuasiStaticOptions {
  std::string out = "out/quasi_static";
  std::string reference = "out/reference";
  bool quick = false;     // the small zoo scenes only, no validation (seconds: the test suite's)
  bool validate = true;   // run the validation against the event solver
  bool reuse = false;
  int jobs = 2;
  std::vector<std::string> sets;  // scene overrides (KEY=VALUE) for every zoo and validation run
};

int runQuasiStatic(const QuasiStaticOptions& options);

}  // namespace perigrain
