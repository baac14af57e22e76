#include "harness/run/units.hpp"

#include <cmath>

namespace perigrain {

UnitScales unitScales(const Scene& s) {
  UnitScales u;
  if (s.units.system != "SI") return u;
  const double D = s.units.mean_diameter, E0 = s.materials.matrix.E, rho0 = s.materials.matrix.density;
  u.length = D;
  u.time = D * std::sqrt(rho0 / E0);
  u.energy = E0 * D * D;  // J per metre of thickness
  u.stress = E0;
  u.name = "SI";
  u.length_name = "m";
  u.time_name = "s";
  u.stress_name = "Pa";
  u.energy_name = "J/m";
  u.velocity_name = "m/s";
  u.force_name = "N/m";
  return u;
}

Scene toSolverUnits(Scene s) {
  if (s.units.system != "SI") return s;
  const double D = s.units.mean_diameter, E0 = s.materials.matrix.E, rho0 = s.materials.matrix.density;
  auto phase = [&](PhaseSpec& p) {
    p.E /= E0;
    p.G /= E0 * D;
    p.density /= rho0;
  };
  auto pair = [&](PairSpec& p) {
    if (p.E) *p.E /= E0;
    if (p.G) *p.G /= E0 * D;
  };
  phase(s.materials.matrix);
  phase(s.materials.grain);
  pair(s.materials.interface);
  pair(s.materials.inter_grain);
  s.loading.strain_rate *= D * std::sqrt(rho0 / E0);
  return s;
}

}  // namespace perigrain
