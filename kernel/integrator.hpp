// Velocity-Verlet with global viscous damping (paper, Sec. 3).
//
// m a = F(u) - gamma·m·v, integrated as
//   v(n+1/2) = v(n) + dt/2·(F(n)/m - gamma·v(n))
//   u(n+1)   = u(n) + dt·v(n+1/2)
//   [forces F(n+1) at u(n+1)]
//   v(n+1)   = (v(n+1/2) + dt/2·F(n+1)/m) / (1 + gamma·dt/2)
// The damping of the second half is taken implicitly at n+1 so that the scheme
// stays second order and unconditionally stable in gamma; gamma = 0 is plain
// velocity-Verlet (symplectic). Void nodes are not integrated; grip nodes have
// their y displacement prescribed by the caller (frictionless grips: x is free,
// so the grips do not restrain the lateral (Poisson) contraction of the sample
// and do not concentrate shear at their edges).
#pragma once
#include <omp.h>

#include <array>
#include <cmath>
#include <stdexcept>
#include <string>

#include "kernel/bond_layout.hpp"
#include "kernel/exact_sum.hpp"
#include "kernel/grid.hpp"
#include "kernel/materials.hpp"

namespace perigrain {

struct VerletParameters {
  double dt = 0.0;
  double damping = 0.0;  // gamma, 1/time
};

// Refuse a step above the Silling–Askari bound unless the caller insists.
inline void checkTimeStep(double dt, double dt_crit, bool force) {
  if (!(dt > 0.0) || !std::isfinite(dt))
    throw std::invalid_argument("time step must be finite and > 0, got " + std::to_string(dt));
  if (dt > dt_crit && !force)
    throw std::invalid_argument("time step " + std::to_string(dt) + " exceeds the stable bound dt_crit = " +
                                std::to_string(dt_crit) +
                                " (Silling & Askari 2005); lower solver.dt_factor below 1 or set solver.force_dt = true");
}

// The step's constants, and 1/m of the two materials (any phase but the matrix
// and void is grain, BondPhysics::nodeMassOf): selected per node, not looked up,
// so that the row loops vectorise.
struct VerletNode {
  double h = 0, dt = 0, damping = 0, inv_denominator = 1, inv_mass_matrix = 0, inv_mass_grain = 0;
  VerletNode(const VerletParameters& p, const BondPhysics& physics)
      : h(0.5 * p.dt), dt(p.dt), damping(p.damping), inv_denominator(1.0 / (1.0 + p.damping * (0.5 * p.dt))),
        inv_mass_matrix(1.0 / physics.nodeMassOf(kPhaseMatrix)), inv_mass_grain(1.0 / physics.nodeMassOf(kPhaseGrain)) {}
};

// One half of the step over columns [lx0, lx1) of row ly, on the calling thread:
// the arithmetic of the scheme above, written once (the whole-box halves below
// and the fused step of kernel/time_step.hpp call it). kDrift: v(n+1/2), u(n+1);
// kKick: v(n+1). A void node keeps its fields, a grip node its y (the caller's).
// Every node is computed and the kept values selected, so that the loop has no
// branch and vectorises; the values written are the branchy loop's bits.
enum class VerletHalf { kDrift, kKick };
template <VerletHalf kHalf>
inline void verletRow(NodeFields& n, const Subdomain& sd, VerletNode vn, int ly, int lx0, int lx1) {
  const std::size_t first = sd.index(lx0, ly);
  const int count = lx1 - lx0;
  double* __restrict ux = n.ux.data() + first;
  double* __restrict uy = n.uy.data() + first;
  double* __restrict vx = n.vx.data() + first;
  double* __restrict vy = n.vy.data() + first;
  const double* __restrict fx = n.fx.data() + first;
  const double* __restrict fy = n.fy.data() + first;
  const std::uint8_t* __restrict phase = n.phase.data() + first;
  const std::uint8_t* __restrict constraint = n.constraint.data() + first;
  const double h = vn.h, dt = vn.dt, damping = vn.damping, inv_denominator = vn.inv_denominator;
  const double im_matrix = vn.inv_mass_matrix, im_grain = vn.inv_mass_grain;
#pragma GCC ivdep
  for (int t = 0; t < count; ++t) {
    const std::uint8_t p = phase[t];
    const bool moves = p != kPhaseVoid, moves_y = moves && constraint[t] == kFree;
    const double im = p == kPhaseMatrix ? im_matrix : im_grain;
    if constexpr (kHalf == VerletHalf::kDrift) {
      const double vxn = vx[t] + h * (fx[t] * im - damping * vx[t]);
      const double vyn = vy[t] + h * (fy[t] * im - damping * vy[t]);
      const double uxn = ux[t] + dt * vxn, uyn = uy[t] + dt * vyn;
      vx[t] = moves ? vxn : vx[t];
      ux[t] = moves ? uxn : ux[t];
      vy[t] = moves_y ? vyn : vy[t];
      uy[t] = moves_y ? uyn : uy[t];
    } else {
      const double vxn = (vx[t] + h * (fx[t] * im)) * inv_denominator;
      const double vyn = (vy[t] + h * (fy[t] * im)) * inv_denominator;
      vx[t] = moves ? vxn : vx[t];
      vy[t] = moves_y ? vyn : vy[t];
    }
  }
}

// The half over the rows of `box`, shared among the OpenMP threads.
template <VerletHalf kHalf>
void verletHalf(NodeFields& n, const BondPhysics& physics, const Subdomain& sd, NodeBox box,
                const VerletParameters& p) {
  const VerletNode vn(p, physics);
#pragma omp parallel for schedule(static)
  for (int ly = box.ly0; ly < box.ly1; ++ly) verletRow<kHalf>(n, sd, vn, ly, box.lx0, box.lx1);
}

inline void verletFirstHalf(NodeFields& n, const BondPhysics& physics, const Subdomain& sd, NodeBox box,
                            const VerletParameters& p) {
  verletHalf<VerletHalf::kDrift>(n, physics, sd, box, p);
}

inline void verletSecondHalf(NodeFields& n, const BondPhysics& physics, const Subdomain& sd, NodeBox box,
                             const VerletParameters& p) {
  verletHalf<VerletHalf::kKick>(n, physics, sd, box, p);
}

// Kinetic energy of the owned nodes, summed exactly.
inline ExactSum kineticEnergy(const NodeFields& n, const BondPhysics& physics, const Subdomain& sd) {
  ExactSum e;
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      const double m = physics.nodeMassOf(n.phase[i]);
      if (m > 0.0) e.add(0.5 * m * (n.vx[i] * n.vx[i] + n.vy[i] * n.vy[i]));
    }
  return e;
}

}  // namespace perigrain
