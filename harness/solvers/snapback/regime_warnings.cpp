#include "harness/solvers/snapback/regime_warnings.hpp"

#include <fmt/format.h>

#include <numbers>

namespace perigrain {

std::vector<std::string> sceneRegimeWarnings(const Scene& scene, const DerivedConstants& dc, double time_unit,
                                             const std::string& rate_unit) {
  std::vector<std::string> w;
  const auto& sv = scene.solver;
  // Thresholds from `perigrain verify --full` (docs/accuracy.md Sec. 5, "Stability where the
  // methods fail", and Sec. 6, "The snap-back control: kappa, loading rate, where it fails").
  if (sv.kappa_fraction > 0.05)
    w.push_back(fmt::format("solver.kappa_fraction = {} > 0.05: the crack runs far between relaxations; peak stress "
                            "and d of composites depart from the small-kappa values (docs/accuracy.md)",
                            sv.kappa_fraction));
  // Quasi-static lag of a ramp: the sample trails the grips by one wave transit
  // H/c = pi/omega_1, so the peak overshoots by ~ rate·(H/c)/strain_at_peak
  // (measured within a factor 1.5, docs/accuracy.md). strain_at_peak is not known
  // before the run; notched samples peak at >~ 0.25 of the matrix strength.
  if (dc.lowest_omega > 0 && dc.strain_m > 0) {
    const double lag = scene.loading.strain_rate * (std::numbers::pi / dc.lowest_omega) / (0.25 * dc.strain_m);
    // The rate as the scene gives it (SI: 1/s), not in solver units.
    const double rate = scene.loading.strain_rate / time_unit;
    const std::string unit = rate_unit.empty() ? "" : " " + rate_unit;
    if (lag > 0.02)
      w.push_back(fmt::format("loading.strain_rate = {}{}: the sample lags the grips by ~{:.0f}% of the strain at the "
                              "peak (rate x H/c / (0.25 s0)); the peak stress overshoots by about that much; for 2% "
                              "use strain_rate <= {:.2g}{}",
                              rate, unit, 100 * lag, rate * 0.02 / lag, unit));
  }
  if (sv.damping < 0.3 || sv.damping > 3.0)
    w.push_back(fmt::format("solver.damping = {} is outside [0.3, 3] of critical: equilibria take several times more "
                            "steps (docs/accuracy.md, damping sweep)",
                            sv.damping));
  if (sv.dt_factor > 1.0 && sv.force_dt)
    w.push_back(fmt::format("solver.dt_factor = {} > 1 (forced): Verlet on the square lattice is stable only up to "
                            "~1.67 dt_SA at m = 3, and energy errors grow as (dt/dt_max)^2",
                            sv.dt_factor));
  const double notch_nodes = scene.sample.notch_length * scene.sample.nodes_per_diameter;
  if (notch_nodes > 0 && notch_nodes < 5 * scene.sample.horizon)
    w.push_back(fmt::format("sample.notch_length is only {:.1f} horizons: the notch tip is inside the nonlocal zone "
                            "and the sample's strength is not notch-controlled",
                            notch_nodes / scene.sample.horizon));
  return w;
}

}  // namespace perigrain
