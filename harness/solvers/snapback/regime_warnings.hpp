// The regime in which the snap-back control was measured to depart from its
// converged answer (docs/accuracy.md, "Stability").
#pragma once
#include <string>
#include <vector>

#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"

namespace perigrain {

// Warnings for a scene in the regime where the snap-back control was measured
// to depart from its converged answer (docs/accuracy.md, "Stability"): kappa too
// large, loading too fast, damping too weak or too strong, a dt factor near the
// Verlet limit, too few nodes per notch length / horizon. Pure function: the
// driver prints what it returns. Thresholds are the ones the verify sweeps found.
// `scene` is in solver units; a strain rate is named in the scene's own: per
// `time_unit` (the solver's time unit in the scene's, seconds for SI) and with
// `rate_unit` after it ("1/s"; empty when nondimensional).
std::vector<std::string> sceneRegimeWarnings(const Scene& scene, const DerivedConstants& dc, double time_unit = 1.0,
                                             const std::string& rate_unit = "");

}  // namespace perigrain
