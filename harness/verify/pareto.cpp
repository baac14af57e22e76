#include "harness/verify/pareto.hpp"

namespace perigrain::verify {

int cheapestWithinTolerance(const std::vector<ParetoCandidate>& candidates, double peak_tolerance,
                            double d_tolerance) {
  int best = -1;
  for (std::size_t i = 0; i < candidates.size(); ++i) {
    const ParetoCandidate& c = candidates[i];
    // NaN errors (a failed run) compare false: never within.
    const bool within = c.peak_err <= peak_tolerance && c.d_err <= d_tolerance;
    const bool unwarned = c.kappa_fraction <= 0.05 && c.damping >= 0.3 && c.damping <= 3.0;
    if (within && unwarned && (best < 0 || c.passes < candidates[static_cast<std::size_t>(best)].passes))
      best = static_cast<int>(i);
  }
  return best;
}

}  // namespace perigrain::verify
