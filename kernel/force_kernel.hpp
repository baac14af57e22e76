// The force-and-damage pass: ONE template over the bond layout.
#pragma once
#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "kernel/bond_physics.hpp"
#include "kernel/bond_state.hpp"
#include "kernel/exact_sum.hpp"
#include "kernel/grid.hpp"
#include "kernel/kernel_view.hpp"
#include "kernel/materials.hpp"

namespace perigrain {

// The physics of a directed bond i -> j inside the generic pass: its response
// (bondResponse: stretch, Eq. 2, and fm, Eq. 1, 3, 7), the irreversible break
// test (Eq. 5) and the force accumulated into node i with one explicit FMA per
// component, in the order the layout visits. Bond state is only READ during a
// pass; bonds found breaking go to the BreakLog and are cleared after the pass,
// so what a node sees never depends on another thread's progress.
class ForceAndDamageVisitor {
 public:
  ForceAndDamageVisitor(const KernelView& v, BreakLog& log) : v_(v), log_(log) {}

  void bond(std::size_t i, std::size_t j, int k, std::size_t slot) {
    if (!v_.state->intact(slot)) return;
    const KernelView::Bond b = v_.bondOf(i, j, k);
    const BondResponse r = v_.responseOf(b, k);
    if (bondBreaks(r.s, v_.s0_of_class[b.cls])) [[unlikely]] {
      const bool forward = k >= v_.forward_begin;  // i owns the bond
      log_.record(forward ? i : j, forward ? j : i, slot, b.cls, v_.shell[k], forward, !forward);
      return;
    }
    v_.fx[i] = std::fma(r.fm, b.yx, v_.fx[i]);
    v_.fy[i] = std::fma(r.fm, b.yy, v_.fy[i]);
  }

 private:
  const KernelView& v_;
  BreakLog& log_;
};

// The generic force-and-damage pass over one box: zeroed forces, then the
// visitor through the layout's traversal (each bond evaluated from both ends).
template <BondLayout L>
void genericForcesAndDamage(const L& layout, const KernelView& view, NodeBox box, BreakLog& log) {
  const Subdomain& sd = layout.subdomain();
  for (int ly = box.ly0; ly < box.ly1; ++ly) {
    const std::size_t row = sd.index(box.lx0, ly);
    std::fill_n(view.fx + row, box.lx1 - box.lx0, 0.0);
    std::fill_n(view.fy + row, box.lx1 - box.lx0, 0.0);
  }
  ForceAndDamageVisitor visitor(view, log);
  if (!box.empty()) layout.traverse(box, visitor);
}

// Contiguous row blocks per thread: the blocks only decide who computes which
// node, never the order in which a node sums its bonds, so the result does not
// depend on the thread count.
inline NodeBox threadBlock(const NodeBox& box, int thread, int threads) {
  const int rows = box.ly1 - box.ly0;
  NodeBox b = box;
  b.ly0 = box.ly0 + static_cast<int>(static_cast<long>(rows) * thread / threads);
  b.ly1 = box.ly0 + static_cast<int>(static_cast<long>(rows) * (thread + 1) / threads);
  return b;
}

// Runs block(t, box_t) on every OpenMP thread t, box_t its block of `box`
// (inside one parallel region: block may hold a barrier).
template <class Block>
void forEachThreadBlock(const NodeBox& box, int threads, Block&& block) {
#pragma omp parallel num_threads(threads)
  block(omp_get_thread_num(), threadBlock(box, omp_get_thread_num(), omp_get_num_threads()));
}

// Forces on (and damage of) the owned nodes of `box` (any sub-box of the owned
// nodes); breaks found are applied to `state` before returning. Returns the
// bonds newly broken that this subdomain owns.
//
// A layout with its own evaluate-once sweep (EvaluateOnceLayout: every
// registered layout, layouts/) takes it; any other takes the generic visitor.
// Both compute the visitor's bits (tests/test_stencil_fast.cpp,
// tests/test_equivalence.cpp).
//
// computeForcesAndDamageDeferred is the same pass with the breaks NOT applied: their
// slots are appended to `broken_out` for the caller to apply once every box of the
// step has been computed. That is what lets one step be cut into boxes (MPI: interior
// bonds while the halo is in flight, then the boundary strips): a box computed later
// must still see the bonds the earlier box found breaking as intact, or the node
// across the box edge would miss its n(x) count.
// The threads' break logs of one pass, in thread order: the counts, and the
// slots appended to broken_out.
inline BreakCounts collectBreaks(const std::vector<BreakLog>& logs, std::vector<std::size_t>& broken_out) {
  BreakCounts total;
  for (const BreakLog& log : logs) {
    total += log.counts();
    broken_out.insert(broken_out.end(), log.brokenSlots().begin(), log.brokenSlots().end());
  }
  return total;
}

template <BondLayout L>
BreakCounts computeForcesAndDamageDeferred(const L& layout, const BondPhysics& physics, NodeFields& nodes,
                                           const BondState& state, NodeBox box, std::vector<std::size_t>& broken_out) {
  const KernelView view(nodes, physics, layout.horizon(), layout.subdomain(), state);
  const int threads = omp_get_max_threads();
  std::vector<BreakLog> logs(threads, BreakLog(view));
  if constexpr (EvaluateOnceLayout<L>) {
    const auto scratch = layout.sweepScratch(threads);
    forEachThreadBlock(box, threads, [&](int t, NodeBox b) {
      layout.sweepForces(view, b, scratch[t], logs[t]);
    });
  } else {
    forEachThreadBlock(box, threads, [&](int t, NodeBox b) { genericForcesAndDamage(layout, view, b, logs[t]); });
  }
  return collectBreaks(logs, broken_out);
}

template <BondLayout L>
BreakCounts computeForcesAndDamage(const L& layout, const BondPhysics& physics, NodeFields& nodes, BondState& state,
                                   NodeBox box) {
  std::vector<std::size_t> broken;
  const BreakCounts total = computeForcesAndDamageDeferred(layout, physics, nodes, state, box, broken);
  for (std::size_t slot : broken) state.breakBond(slot);
  return total;
}

// The reference bond state: every bond that exists in B0 (both ends present,
// not cut by the notch) is intact.
template <BondLayout L>
BondState makeInitialBondState(const L& layout, const NodeFields& nodes, const Notch& notch) {
  const Subdomain& sd = layout.subdomain();
  const HorizonStencil& h = layout.horizon();
  BondState state(layout.slotCount());
  for (int ly = -sd.ghost; ly < sd.ny + sd.ghost; ++ly)
    for (int lx = -sd.ghost; lx < sd.nx + sd.ghost; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      for (int f = 0; f < h.forwardCount(); ++f) {
        const int k = h.canonicalOfForward(f);
        const Offset& o = h.offset(k);
        if (lx + o.ox >= sd.nx + sd.ghost || lx + o.ox < -sd.ghost || ly + o.oy >= sd.ny + sd.ghost) continue;
        const std::size_t slot = layout.slotOf(i, f);
        if (slot != kNoSlot && bondExists(sd, h, nodes, notch, i, k)) state.setIntact(slot);
      }
    }
  return state;
}

// Calls bond(view, i, j, k) for every directed visit of an intact bond of the
// owned nodes, in the layout's order: the measurements below.
template <BondLayout L, class Fn>
void forEachIntactBond(const L& layout, const BondPhysics& physics, NodeFields& nodes, const BondState& state,
                       Fn&& fn) {
  const KernelView view(nodes, physics, layout.horizon(), layout.subdomain(), state);
  struct Visitor {
    const KernelView& view;
    Fn& fn;
    void bond(std::size_t i, std::size_t j, int k, std::size_t slot) {
      if (view.state->intact(slot)) fn(view, i, j, k);
    }
  } visitor{view, fn};
  layout.traverse(NodeBox::owned(layout.subdomain()), visitor);
}

// Silling & Askari (2005) stable step: dt_crit = min_i sqrt(2 m_i / sum_j k_ij/|xi_ij|)
// over the owned nodes that have bonds (reference-notes, "Time integration").
template <BondLayout L>
double criticalTimeStep(const L& layout, const BondPhysics& physics, NodeFields& nodes, const BondState& state) {
  const Subdomain& sd = layout.subdomain();
  std::vector<double> sum(sd.paddedSize(), 0.0);
  forEachIntactBond(layout, physics, nodes, state, [&](const KernelView& v, std::size_t i, std::size_t j, int k) {
    sum[i] += v.k_of_class[v.classOf(i, j)] * v.inv_len[k];
  });
  double dt = std::numeric_limits<double>::infinity();
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      if (sum[i] > 0.0) dt = std::min(dt, std::sqrt(2.0 * physics.nodeMassOf(nodes.phase[i]) / sum[i]));
    }
  return dt;
}

// Elastic energy of the intact bonds touching the owned nodes: each directed
// visit adds half of (1/2) k s^2 |xi|, summed exactly.
template <BondLayout L>
ExactSum elasticEnergy(const L& layout, const BondPhysics& physics, NodeFields& nodes, const BondState& state) {
  ExactSum sum;
  forEachIntactBond(layout, physics, nodes, state, [&](const KernelView& v, std::size_t i, std::size_t j, int k) {
    const KernelView::Bond b = v.bondOf(i, j, k);
    sum.add(0.5 * bondEnergy(v.k_of_class[b.cls], v.responseOf(b, k).s, v.len[k]));
  });
  return sum;
}

// Largest s/s0 over the intact bonds touching the owned nodes: how far the most
// loaded bond is from breaking (used to jump over the linear elastic ramp).
template <BondLayout L>
double maxStretchRatio(const L& layout, const BondPhysics& physics, NodeFields& nodes, const BondState& state) {
  double max = -std::numeric_limits<double>::infinity();
  forEachIntactBond(layout, physics, nodes, state, [&](const KernelView& v, std::size_t i, std::size_t j, int k) {
    const KernelView::Bond b = v.bondOf(i, j, k);
    max = std::max(max, v.responseOf(b, k).s / v.s0_of_class[b.cls]);
  });
  return max;
}

}  // namespace perigrain
