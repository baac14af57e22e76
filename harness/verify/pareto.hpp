// The preset choice of `perigrain verify --pareto` (docs/accuracy.md Sec. 7): which
// measured point is the cheapest that meets a preset's tolerance.
#pragma once
#include <cstdint>
#include <vector>

namespace perigrain::verify {

// One measured run of the default scene, scored against the reference.
struct ParetoCandidate {
  double peak_err;  // |peak / peak_ref - 1|; NaN when the run failed
  double d_err;     // |d - d_ref|; NaN when the run failed
  double kappa_fraction, damping;
  std::int64_t passes;  // kernel passes: the cost
};

// The index of the candidate with the fewest kernel passes whose peak and d errors
// are both within the tolerances, among the settings the driver has no kappa or
// damping warning for (kappa_fraction <= 0.05, damping in [0.3, 3]); on a tie the
// first; -1 when none is.
int cheapestWithinTolerance(const std::vector<ParetoCandidate>& candidates, double peak_tolerance,
                            double d_tolerance);

}  // namespace perigrain::verify
