// SI scenes: the solver works in nondimensional units (lengths in mean grain
// diameters D, moduli in units of Em, densities in units of rho_m, time in
// D·sqrt(rho_m/Em)). A scene is converted once, before the run, and the outputs
// that carry units (time, energy per unit thickness, stress) are converted back.
#pragma once
#include "harness/scene/scene.hpp"
#include "harness/solvers/run_types.hpp"

namespace perigrain {

// The scales of the scene's units (UnitScales, harness/solvers/run_types.hpp: the
// solvers quote their instability messages in them).
UnitScales unitScales(const Scene& s);
// The scene in solver units (itself when nondimensional).
Scene toSolverUnits(Scene s);

}  // namespace perigrain
