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

namespace detail {
inline std::array<double, 256> inverseMassTable(const BondPhysics& physics) {
  std::array<double, 256> t{};
  for (int p = 0; p < 256; ++p) {
    const double m = physics.nodeMassOf(static_cast<std::uint8_t>(p));
    t[p] = m > 0.0 ? 1.0 / m : 0.0;
  }
  return t;
}
}  // namespace detail

// Calls node(i, 1/m_i) for every node of `box` that has material (not void),
// the rows shared among the OpenMP threads. Each thread runs its own copy of
// `node`, so that the constants it holds stay in registers (read through a
// pointer, a double could alias the fields the loop stores and be reloaded at
// every node).
template <class Node>
void forEachMassiveNode(const NodeFields& n, const BondPhysics& physics, const Subdomain& sd, NodeBox box,
                        const Node& node) {
  const auto inv_mass = detail::inverseMassTable(physics);
#pragma omp parallel
  {
    Node mine = node;
#pragma omp for schedule(static)
    for (int ly = box.ly0; ly < box.ly1; ++ly)
      for (int lx = box.lx0; lx < box.lx1; ++lx) {
        const std::size_t i = sd.index(lx, ly);
        if (n.phase[i] != kPhaseVoid) mine(i, inv_mass[n.phase[i]]);
      }
  }
}

inline void verletFirstHalf(NodeFields& n, const BondPhysics& physics, const Subdomain& sd, NodeBox box,
                            const VerletParameters& p) {
  // The constants by value (see forEachMassiveNode).
  const double h = 0.5 * p.dt, dt = p.dt, damping = p.damping;
  forEachMassiveNode(n, physics, sd, box, [&n, h, dt, damping](std::size_t i, double im) {
    n.vx[i] = n.vx[i] + h * (n.fx[i] * im - damping * n.vx[i]);
    n.ux[i] = n.ux[i] + dt * n.vx[i];
    if (n.constraint[i] != kFree) return;
    n.vy[i] = n.vy[i] + h * (n.fy[i] * im - damping * n.vy[i]);
    n.uy[i] = n.uy[i] + dt * n.vy[i];
  });
}

inline void verletSecondHalf(NodeFields& n, const BondPhysics& physics, const Subdomain& sd, NodeBox box,
                             const VerletParameters& p) {
  const double h = 0.5 * p.dt;
  const double inv_denominator = 1.0 / (1.0 + p.damping * h);
  // The constants by value (see forEachMassiveNode).
  forEachMassiveNode(n, physics, sd, box, [&n, h, inv_denominator](std::size_t i, double im) {
    n.vx[i] = (n.vx[i] + h * (n.fx[i] * im)) * inv_denominator;
    if (n.constraint[i] != kFree) return;
    n.vy[i] = (n.vy[i] + h * (n.fy[i] * im)) * inv_denominator;
  });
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
