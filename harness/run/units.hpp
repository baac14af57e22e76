// SI scenes: the solver works in nondimensional units (lengths in mean grain
// diameters D, moduli in units of Em, densities in units of rho_m, time in
// D·sqrt(rho_m/Em)). A scene is converted once, before the run, and the outputs
// that carry units (time, energy per unit thickness, stress) are converted back.
#pragma once
#include <string>

#include "harness/scene/scene.hpp"

namespace perigrain {

// One solver unit of length, time, energy and stress in the scene's units (1 when
// nondimensional), and the names the outputs give those units.
struct UnitScales {
  double length = 1.0, time = 1.0, energy = 1.0, stress = 1.0;
  std::string name = "nondimensional";
  std::string length_name = "D", time_name = "D*sqrt(rho_m/E_m)", stress_name = "E_m", energy_name = "E_m*D^2";
};

UnitScales unitScales(const Scene& s);
// The scene in solver units (itself when nondimensional).
Scene toSolverUnits(Scene s);

}  // namespace perigrain
