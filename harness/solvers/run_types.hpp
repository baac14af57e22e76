// What every solver reports to the driver, whatever its method: the history rows,
// progress, snapshots and checkpoints (through a RunObserver), the outcome of a
// run, and the instability it may stop on.
#pragma once
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "harness/io/checkpoint.hpp"
#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/materials.hpp"

namespace perigrain {

// The broken-bond count n(x) from which a node belongs to the crack itself, not
// to the damage around it: 0.3 of the node's bonds (at m = 3 the rows next to a
// straight crack have n ~ 12 of 28; the crack-path measure of verify uses it too).
inline int crackCoreDamage(const HorizonStencil& h) { return static_cast<int>(std::ceil(0.3 * h.size())); }

// Rightmost column of this subdomain with a node of n(x) >= min_damage, as a
// global column index (-1 if none), over the rows that are not within
// `skip_rows` of the top or bottom edge (the grips and a horizon next to them,
// where bonds may break without the crack being there). Both solvers report
// crack extent = (max over ranks + 1) / nx_global.
inline std::int64_t rightmostDamagedColumn(const NodeFields& nodes, const Subdomain& sd, int skip_rows = 0,
                                           int min_damage = 1) {
  int max_x = -1;
  for (int ly = 0; ly < sd.ny; ++ly) {
    const int gy = sd.y0 + ly;
    if (gy < skip_rows || gy >= sd.ny_global - skip_rows) continue;
    for (int lx = sd.nx - 1; lx > max_x; --lx)
      if (nodes.damage[sd.index(lx, ly)] >= min_damage) {
        max_x = lx;
        break;
      }
  }
  return max_x < 0 ? -1 : sd.x0 + max_x;
}

// The crack's front has reached within a horizon (plus the column of the edge
// node) of the right edge: the cheap test before crackSpansWidth.
inline bool crackReachesRightEdge(double crack_extent, int nx_global, int ghost) {
  return crack_extent >= 1.0 - static_cast<double>(ghost + 1) / nx_global;
}

// The crack has crossed the sample: its core (nodes of n(x) >= min_damage,
// 8-connected) runs from within `reach` columns of the notch tip to within
// `reach` columns of the right edge, in the rows away from the grips. Damage
// ahead of the crack (cracked soft grains, diffuse damage) does not count until
// the crack has joined it. `damage` is the global field, row-major.
inline bool crackSpansWidth(const std::vector<std::uint16_t>& damage, int nx, int ny, int notch_columns,
                            int reach, int skip_rows, int min_damage) {
  std::vector<char> seen(damage.size(), 0);
  std::vector<std::size_t> stack;
  auto core = [&](int x, int y) {
    return x >= 0 && x < nx && y >= skip_rows && y < ny - skip_rows &&
           damage[static_cast<std::size_t>(y) * nx + x] >= min_damage;
  };
  for (int y = skip_rows; y < ny - skip_rows; ++y)
    for (int x = 0; x < std::min(nx, notch_columns + reach); ++x)
      if (core(x, y)) {
        const std::size_t i = static_cast<std::size_t>(y) * nx + x;
        seen[i] = 1;
        stack.push_back(i);
      }
  while (!stack.empty()) {
    const std::size_t i = stack.back();
    stack.pop_back();
    const int x = static_cast<int>(i % nx), y = static_cast<int>(i / nx);
    if (x >= nx - 1 - reach) return true;
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        if (!core(x + dx, y + dy)) continue;
        const std::size_t j = static_cast<std::size_t>(y + dy) * nx + (x + dx);
        if (!seen[j]) {
          seen[j] = 1;
          stack.push_back(j);
        }
      }
  }
  return false;
}

struct HistoryRow {
  std::int64_t step = 0;
  double time = 0, strain = 0, stress = 0;  // stress / sigma_m
  std::array<std::int64_t, kBondClassCount> broken{};
  double released_energy = 0;
  int snapbacks = 0;
  // Out-of-balance force over sigma_m·dx at an equilibrium (NaN on other rows).
  double residual = std::numeric_limits<double>::quiet_NaN();
  std::string event;  // "", "start", "elastic_jump", "snapback", "equilibrium", "disconnected", "no_stiffness", "stopped", "final"
};

struct ProgressInfo {
  std::int64_t step = 0;
  double strain = 0, stress = 0, crack_extent = 0;  // crack extent: rightmost damaged x / width
  std::int64_t broken = 0;
  int snapbacks = 0;
  double elapsed = 0;
};

// A progress line's figures, its elapsed time counted from `start`.
inline ProgressInfo progressAt(std::int64_t step, double strain, double stress, std::int64_t broken, int snapbacks,
                               double crack_extent, std::chrono::steady_clock::time_point start) {
  return {step, strain, stress, crack_extent, broken, snapbacks,
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()};
}

class RunObserver {
 public:
  virtual ~RunObserver() = default;
  virtual void onHistory(const HistoryRow&) {}
  virtual void onSnapshot(std::int64_t /*step*/, double /*time*/, double /*strain*/, const NodeFields&) {}
  virtual void onProgress(const ProgressInfo&) {}
  // Called on every rank (collective); `data` is complete on rank 0 only. The
  // observer adds its own entries (history so far, snapshot count) and writes it.
  virtual void onCheckpoint(CheckpointData& /*data*/) {}
};

// One solver unit of length, time, energy (per unit thickness), stress, velocity and
// nodal force (per unit thickness: m·a with m = rho·dx², Eq. 7) in the scene's units
// (1 when nondimensional; harness/run/units.hpp sets them for SI), and the names the
// outputs give those units.
struct UnitScales {
  double length = 1.0, time = 1.0, energy = 1.0, stress = 1.0;
  std::string name = "nondimensional";
  std::string length_name = "D", time_name = "D*sqrt(rho_m/E_m)", stress_name = "E_m", energy_name = "E_m*D^2";
  std::string velocity_name = "D/(D*sqrt(rho_m/E_m))", force_name = "E_m*D";
  double velocity() const { return length / time; }
  double force() const { return stress * length; }
};

// A run that went numerically unstable (exit code 3 in the driver): what, where
// (the first bad node in global order, identical on every rank) and the node's state.
struct InstabilityError : std::runtime_error {
  struct Where {
    std::string kind;  // "non-finite" or "energy"
    std::int64_t step = 0, node = -1;
    double x = 0, y = 0;
    std::array<double, 6> state{};  // ux, uy, vx, vy, fx, fy of the node
    double kinetic_energy = 0, grip_work = 0;
  } where;
  InstabilityError(const std::string& what, Where w) : std::runtime_error(what), where(std::move(w)) {}
};

struct RunOutcome {
  bool full_failure = false;
  std::string stop_reason;
  int stop_signal = 0;  // SIGINT / SIGTERM that stopped the run, 0 if none
  std::int64_t steps = 0, kernel_passes = 0;
  double time = 0, strain = 0;
  double peak_stress = 0, strain_at_peak = 0, final_stress = 0;  // normalised by sigma_m
  int snapbacks = 0;
  std::int64_t equilibria = 0;          // static equilibria reached (history rows "equilibrium")
  std::int64_t crack_crossed_step = -1;  // first step with the crack across the sample (crackHasCrossed)
  double max_equilibrium_residual = 0;  // the largest residual among them
  double max_equilibrium_imbalance = 0;  // the largest force imbalance of a half among them, over the stress
  BreakCounts broken;
  double released_energy = 0;
  double dt = 0, dt_crit = 0;
};

}  // namespace perigrain
