// `perigrain verify [--quick|--full] [--out DIR]`: the physics and numerics checks
// of issue 8 (elasticity, fracture energy, LEFM, composite stiffness, stability,
// accuracy against cost). Writes DIR/verify.json (one entry per check: name,
// measured, reference, tolerance, pass, and why) and DIR/accuracy_*.png, the plots
// behind docs/accuracy.md. Exit code 0 when every check passes, 1 otherwise,
// 2 for bad command-line input.
#pragma once
#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "harness/sample.hpp"
#include "harness/scene.hpp"

namespace perigrain {

void addVerifyCommand(CLI::App& app);

// Warnings for a scene in the regime where the snap-back control was measured
// to depart from its converged answer (docs/accuracy.md, "Stability"): kappa too
// large, loading too fast, damping too weak or too strong, a dt factor near the
// Verlet limit, too few nodes per notch length / horizon. Pure function: the
// driver prints what it returns. Thresholds are the ones the verify sweeps found.
std::vector<std::string> sceneRegimeWarnings(const Scene& scene, const DerivedConstants& dc);

}  // namespace perigrain
