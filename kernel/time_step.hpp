// One explicit time step over a layout: drift, forces and damage, kick.
// (With MPI, harness/ wraps the same pieces as: start halo exchange, interior
// bonds, finish halo, boundary bonds, integrate.)
#pragma once
#include "kernel/force_kernel.hpp"
#include "kernel/integrator.hpp"

namespace perigrain {

// Advances free nodes by one step. Prescribed (grip) displacements must be set
// by the caller before the call; they enter the forces of this step.
template <BondLayout L>
BreakCounts advanceOneStep(const L& layout, const BondPhysics& physics, NodeFields& nodes, BondState& state,
                           const VerletParameters& p) {
  const NodeBox owned = NodeBox::owned(layout.subdomain());
  verletFirstHalf(nodes, physics, layout.subdomain(), owned, p);
  const BreakCounts broken = computeForcesAndDamage(layout, physics, nodes, state, owned);
  verletSecondHalf(nodes, physics, layout.subdomain(), owned, p);
  return broken;
}

}  // namespace perigrain
