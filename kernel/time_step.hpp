// One explicit time step over a layout: drift, forces and damage, kick.
// With MPI (harness/) the same pieces run as: drift, start halo exchange,
// interior bonds, finish halo, boundary strips, apply breaks, kick. kernel/
// knows nothing of MPI: the halo is any object with start() and finish().
#pragma once
#include <omp.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <vector>

#include "kernel/force_kernel.hpp"
#include "kernel/integrator.hpp"

namespace perigrain {

namespace detail {

// The Verlet halves of one thread's row block, run by the sweep's row hooks
// (FusedStepLayout): a row is drifted just before the sweep first reads it and
// kicked as soon as its forces are final. The rows other threads read (ceil(m)
// at each end of the block) are drifted before the sweeps start (driftEdges, then
// a barrier); the rest only this thread reads.
class VerletRowHooks {
 public:
  VerletRowHooks(NodeFields& nodes, const Subdomain& sd, const VerletNode& vn, NodeBox block, int reach)
      : n_(nodes), sd_(sd), vn_(vn), block_(block) {
    inner0_ = std::min(block.ly0 + reach, block.ly1);
    inner1_ = std::max(block.ly1 - reach, inner0_);
    next_ = inner0_;
  }
  void driftEdges() {
    for (int ly = block_.ly0; ly < inner0_; ++ly) drift(ly);
    for (int ly = inner1_; ly < block_.ly1; ++ly) drift(ly);
  }
  void rowsRead(int r) {
    for (; next_ <= r && next_ < inner1_; ++next_) drift(next_);
  }
  void rowDone(int ly, int lx0, int lx1) { verletRow<VerletHalf::kKick>(n_, sd_, vn_, ly, lx0, lx1); }

 private:
  void drift(int ly) { verletRow<VerletHalf::kDrift>(n_, sd_, vn_, ly, block_.lx0, block_.lx1); }

  NodeFields& n_;
  const Subdomain& sd_;
  VerletNode vn_;
  NodeBox block_;
  int inner0_ = 0, inner1_ = 0, next_ = 0;
};

}  // namespace detail

// Drift, force pass and kick of the owned box in one parallel region: each
// thread's rows are drifted and kicked inside its sweep (detail::VerletRowHooks).
// Per node the same arithmetic as the three separate passes, and every row is
// drifted before any bond reads it, so the same bits.
template <FusedStepLayout L>
BreakCounts fusedTimeStep(const L& layout, const BondPhysics& physics, NodeFields& nodes, BondState& state,
                          const VerletParameters& p) {
  const Subdomain& sd = layout.subdomain();
  const NodeBox owned = NodeBox::owned(sd);
  const KernelView view(nodes, physics, layout.horizon(), sd, state);
  const VerletNode vn(p, physics);
  const int threads = omp_get_max_threads(), reach = layout.horizon().ghostWidth();
  std::vector<BreakLog> logs(threads, BreakLog(view));
  const auto scratch = layout.sweepScratch(threads);
  forEachThreadBlock(owned, threads, [&](int t, NodeBox block) {
    detail::VerletRowHooks hooks(nodes, sd, vn, block, reach);
    hooks.driftEdges();
#pragma omp barrier
    layout.sweepForces(view, block, scratch[t], logs[t], hooks);
  });
  std::vector<std::size_t> broken;
  const BreakCounts total = collectBreaks(logs, broken);
  for (std::size_t slot : broken) state.breakBond(slot);
  return total;
}

// The step as three passes (drift, forces, kick) for every layout: the reference
// the fused step is tested against.
template <BondLayout L>
BreakCounts advanceOneStepUnfused(const L& layout, const BondPhysics& physics, NodeFields& nodes, BondState& state,
                                  const VerletParameters& p) {
  const NodeBox owned = NodeBox::owned(layout.subdomain());
  verletFirstHalf(nodes, physics, layout.subdomain(), owned, p);
  const BreakCounts broken = computeForcesAndDamage(layout, physics, nodes, state, owned);
  verletSecondHalf(nodes, physics, layout.subdomain(), owned, p);
  return broken;
}

// Advances free nodes by one step. Prescribed (grip) displacements must be set
// by the caller before the call; they enter the forces of this step.
template <BondLayout L>
BreakCounts advanceOneStep(const L& layout, const BondPhysics& physics, NodeFields& nodes, BondState& state,
                           const VerletParameters& p) {
  if constexpr (FusedStepLayout<L>)
    return fusedTimeStep(layout, physics, nodes, state, p);
  else
    return advanceOneStepUnfused(layout, physics, nodes, state, p);
}

// The owned box cut for overlap: `interior` (owned nodes whose whole horizon is
// owned on the sides that have a neighbour, i.e. shrunk by the ghost width there)
// can be computed before the halo arrives; `boundary` (at most four strips: bottom
// and top rows over the full width, then left and right columns between them)
// needs it. Together they tile the owned box exactly once. Sides without a
// neighbour (the global edge) are not shrunk: their ghosts are void.
struct OverlapBoxes {
  NodeBox interior;
  std::vector<NodeBox> boundary;
};

// has_neighbour: {left, right, bottom, top}.
inline OverlapBoxes overlapBoxes(const Subdomain& sd, const std::array<bool, 4>& has_neighbour) {
  const int g = sd.ghost;
  int xl = has_neighbour[0] ? g : 0, xr = sd.nx - (has_neighbour[1] ? g : 0);
  int yb = has_neighbour[2] ? g : 0, yt = sd.ny - (has_neighbour[3] ? g : 0);
  OverlapBoxes b;
  if (xl >= xr || yb >= yt) {  // too small to have an interior: everything waits for the halo
    b.interior = NodeBox{0, 0, 0, 0};
    b.boundary.push_back(NodeBox::owned(sd));
    return b;
  }
  b.interior = NodeBox{xl, xr, yb, yt};
  if (yb > 0) b.boundary.push_back(NodeBox{0, sd.nx, 0, yb});
  if (yt < sd.ny) b.boundary.push_back(NodeBox{0, sd.nx, yt, sd.ny});
  if (xl > 0) b.boundary.push_back(NodeBox{0, xl, yb, yt});
  if (xr < sd.nx) b.boundary.push_back(NodeBox{xr, sd.nx, yb, yt});
  return b;
}

// Wall-clock split of the steps (for the scaling harness): seconds summed over steps.
struct StepTimers {
  double interior = 0, halo_wait = 0, boundary = 0, integrate = 0;
  std::int64_t steps = 0;
};

// A halo with nothing to exchange (one subdomain holding the whole grid).
struct NoHalo {
  void start() {}
  void finish() {}
};

// The force pass of one step, overlapped with the halo exchange. Per-node bond
// sums stay in canonical offset order inside every box, and breaks are applied
// only after all boxes, so the result is bitwise that of one pass over the owned
// box (tests/test_mpi.cpp checks it for every layout).
template <BondLayout L, class Halo>
BreakCounts overlappedForcePass(const L& layout, const BondPhysics& physics, NodeFields& nodes, BondState& state,
                                const OverlapBoxes& boxes, Halo& halo, StepTimers* timers = nullptr) {
  using Clock = std::chrono::steady_clock;
  auto t0 = Clock::now();
  std::vector<std::size_t> broken;
  halo.start();
  BreakCounts total = computeForcesAndDamageDeferred(layout, physics, nodes, state, boxes.interior, broken);
  auto t1 = Clock::now();
  halo.finish();
  auto t2 = Clock::now();
  for (const NodeBox& b : boxes.boundary)
    total += computeForcesAndDamageDeferred(layout, physics, nodes, state, b, broken);
  for (std::size_t slot : broken) state.breakBond(slot);
  auto t3 = Clock::now();
  if (timers) {
    timers->interior += std::chrono::duration<double>(t1 - t0).count();
    timers->halo_wait += std::chrono::duration<double>(t2 - t1).count();
    timers->boundary += std::chrono::duration<double>(t3 - t2).count();
  }
  return total;
}

// Whether a step may take the fused form (fusedTimeStep) where the layout and
// the subdomain allow it.
enum class StepFusion { kWhereOffered, kNever };

// One step: drift, overlapped force pass, kick. A subdomain with no neighbour
// (nothing to overlap) takes the fused step, whose time is all `interior`,
// unless `fusion` is kNever.
template <BondLayout L, class Halo>
BreakCounts advanceOneStepOverlapped(const L& layout, const BondPhysics& physics, NodeFields& nodes, BondState& state,
                                     const VerletParameters& p, const OverlapBoxes& boxes, Halo& halo,
                                     StepTimers* timers = nullptr, StepFusion fusion = StepFusion::kWhereOffered) {
  using Clock = std::chrono::steady_clock;
  const NodeBox owned = NodeBox::owned(layout.subdomain());
  if constexpr (FusedStepLayout<L>) {
    if (boxes.boundary.empty() && fusion == StepFusion::kWhereOffered) {
      const auto t0 = Clock::now();
      halo.start();
      const BreakCounts broken = fusedTimeStep(layout, physics, nodes, state, p);
      halo.finish();
      if (timers) {
        timers->interior += std::chrono::duration<double>(Clock::now() - t0).count();
        ++timers->steps;
      }
      return broken;
    }
  }
  auto t0 = Clock::now();
  verletFirstHalf(nodes, physics, layout.subdomain(), owned, p);
  auto t1 = Clock::now();
  const BreakCounts broken = overlappedForcePass(layout, physics, nodes, state, boxes, halo, timers);
  auto t2 = Clock::now();
  verletSecondHalf(nodes, physics, layout.subdomain(), owned, p);
  auto t3 = Clock::now();
  if (timers) {
    timers->integrate += std::chrono::duration<double>((t1 - t0) + (t3 - t2)).count();
    ++timers->steps;
  }
  return broken;
}

}  // namespace perigrain
