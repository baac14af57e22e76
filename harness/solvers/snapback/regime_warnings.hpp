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
std::vector<std::string> sceneRegimeWarnings(const Scene& scene, const DerivedConstants& dc);

}  // namespace perigrain
