// `perigrain verify [--quick|--full|--pareto] [--out DIR]`: the physics and numerics
// checks (elasticity, fracture energy, LEFM, composite stiffness, stability, accuracy
// against cost). Writes DIR/verify.json (one entry per check: name, measured,
// reference, tolerance, pass, and why) and DIR/accuracy_*.png, the plots behind
// docs/accuracy.md. Exit code 0 when every check passes, 1 otherwise, 2 for bad
// command-line input.
#pragma once
#include <CLI/CLI.hpp>

namespace perigrain {

void addVerifyCommand(CLI::App& app);

}  // namespace perigrain
