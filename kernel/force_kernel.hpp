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
#include "kernel/materials.hpp"
#include "kernel/stencil_sweep.hpp"

namespace perigrain {

inline constexpr int kMaxShells = 64;  // distinct bond lengths; m <= 8 has fewer

// Bonds broken in one pass, counted once each (by the rank that owns the bond's
// owner node), by class and by length shell: integers, so every sum of them is
// exact and the released energy follows without rounding-order questions.
struct BreakCounts {
  std::array<std::array<std::int64_t, kMaxShells>, kBondClassCount> by_class_shell{};
  std::int64_t total() const {
    std::int64_t t = 0;
    for (const auto& c : by_class_shell)
      for (auto v : c) t += v;
    return t;
  }
  std::int64_t ofClass(BondClass c) const {
    std::int64_t t = 0;
    for (auto v : by_class_shell[static_cast<int>(c)]) t += v;
    return t;
  }
  BreakCounts& operator+=(const BreakCounts& o) {
    for (int c = 0; c < kBondClassCount; ++c)
      for (int s = 0; s < kMaxShells; ++s) by_class_shell[c][s] += o.by_class_shell[c][s];
    return *this;
  }
  // Energy released by these breaks: (1/2) k s0^2 |xi| per bond (reference-notes),
  // i.e. the energy whose areal density is G (Eq. 6). Summed in a fixed order.
  double releasedEnergy(const BondPhysics& physics, const HorizonStencil& h) const {
    double e = 0.0;
    for (int c = 0; c < kBondClassCount; ++c) {
      const auto& bc = physics.constants(static_cast<BondClass>(c));
      for (int s = 0; s < h.shellCount(); ++s)
        if (by_class_shell[c][s] != 0)
          e += static_cast<double>(by_class_shell[c][s]) * bondEnergy(bc.k, bc.s0, h.shellLength(s));
    }
    return e;
  }
};

// Everything one pass reads, as raw pointers (so the inner loop sees no
// containers), built once per pass.
struct KernelView {
  const double* ux;
  const double* uy;
  double* fx;
  double* fy;
  std::uint16_t* damage;
  const std::uint8_t* phase;
  const std::int32_t* grain;
  const double* k_of_class;
  const double* s0_of_class;
  const HorizonStencil* horizon;
  const Subdomain* subdomain;
  const BondState* state;
  std::array<double, 256> xi_x, xi_y, len, inv_len;  // 2F <= 256 for every m <= 8
  std::array<int, 256> shell;
  int forward_begin;  // canonical k >= forward_begin are forward offsets

  // The deformed bond i -> j along offset k, written once for every visitor of
  // the generic path: y = xi + (u_j - u_i), r = |y|, s (Eq. 2).
  struct Bond {
    double yx, yy, r, s;
    int cls;
  };
  Bond bondOf(std::size_t i, std::size_t j, int k) const {
    const double yx = xi_x[k] + (ux[j] - ux[i]);
    const double yy = xi_y[k] + (uy[j] - uy[i]);
    const double r = deformedLength(yx, yy);
    return {yx, yy, r, bondStretch(r, len[k], inv_len[k]),
            static_cast<int>(BondPhysics::classify(phase[i], grain[i], phase[j], grain[j]))};
  }

  KernelView(NodeFields& nodes, const BondPhysics& physics, const HorizonStencil& h, const Subdomain& sd,
             const BondState& st)
      : ux(nodes.ux.data()), uy(nodes.uy.data()), fx(nodes.fx.data()), fy(nodes.fy.data()),
        damage(nodes.damage.data()), phase(nodes.phase.data()), grain(nodes.grain.data()),
        k_of_class(physics.stiffnessTable()), s0_of_class(physics.criticalStretchTable()), horizon(&h),
        subdomain(&sd), state(&st), forward_begin(h.forwardCount()) {
    for (int k = 0; k < h.size(); ++k) {
      xi_x[k] = h.xiX(k);
      xi_y[k] = h.xiY(k);
      len[k] = h.length(k);
      inv_len[k] = h.invLength(k);
      shell[k] = h.shell(k);
    }
  }
};

// The physics of a directed bond i -> j inside the pass: stretch (Eq. 2), the
// irreversible break test (Eq. 5) and the force (Eq. 1, 3, 7) accumulated into
// node i with one explicit FMA per component, in the order the layout visits.
// Bond state is only READ during a pass; bonds found breaking are collected and
// cleared after the pass, so what a node sees never depends on another
// thread's progress.
class ForceAndDamageVisitor {
 public:
  explicit ForceAndDamageVisitor(const KernelView& v) : v_(v) {}

  void bond(std::size_t i, std::size_t j, int k, std::size_t slot) {
    if (!v_.state->intact(slot)) return;
    const KernelView::Bond b = v_.bondOf(i, j, k);
    if (bondBreaks(b.s, v_.s0_of_class[b.cls])) [[unlikely]] {
      onBreak(i, j, k, slot, b.cls);
      return;
    }
    const double fm = bondForceOverLength(v_.k_of_class[b.cls], b.s, b.r);
    v_.fx[i] = std::fma(fm, b.yx, v_.fx[i]);
    v_.fy[i] = std::fma(fm, b.yy, v_.fy[i]);
  }

  const std::vector<std::size_t>& brokenSlots() const { return broken_; }
  const BreakCounts& counts() const { return counts_; }

 private:
  void onBreak(std::size_t i, std::size_t j, int k, std::size_t slot, int cls) {
    ++v_.damage[i];  // n(x) counts the bond at both ends (paper, Sec. 4): each end counts itself
    if (k >= v_.forward_begin) {
      // i owns the bond: record it and count it (once, globally).
      broken_.push_back(slot);
      ++counts_.by_class_shell[cls][v_.shell[k]];
    } else if (!v_.subdomain->isOwned(j)) {
      // Owner is a ghost (another rank counts it); keep this rank's copy of the state in step.
      broken_.push_back(slot);
    }
  }

  const KernelView& v_;
  std::vector<std::size_t> broken_;
  BreakCounts counts_;
};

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

// Forces on (and damage of) the owned nodes of `box` (any sub-box of the owned
// nodes); breaks found are applied to `state` before returning. Returns the
// bonds newly broken that this subdomain owns.
//
// Every layout evaluates each bond once: GridStencilLayout and HorizonMaskLayout
// by the offset-major sweep of kernel/stencil_sweep.hpp, CsrLayout by its
// node-major sweep; a layout without either capability takes the generic
// visitor. All compute the visitor's bits (tests/test_stencil_fast.cpp,
// tests/test_equivalence.cpp).
//
// computeForcesAndDamageDeferred is the same pass with the breaks NOT applied: their
// slots are appended to `broken_out` for the caller to apply once every box of the
// step has been computed. That is what lets one step be cut into boxes (MPI: interior
// bonds while the halo is in flight, then the boundary strips): a box computed later
// must still see the bonds the earlier box found breaking as intact, or the node
// across the box edge would miss its n(x) count.
//
// Precision P (kernel/fast_bond_physics.hpp): Exact (default) or the opt-in Fast
// mode, computeForcesAndDamage<KernelPrecision::Fast>(...); every layout's
// evaluate-once pass (kernel/stencil_sweep.hpp, CsrLayout::sweepForces) takes it.
template <KernelPrecision P = KernelPrecision::Exact, BondLayout L>
BreakCounts computeForcesAndDamageDeferred(const L& layout, const BondPhysics& physics, NodeFields& nodes,
                                           const BondState& state, NodeBox box, std::vector<std::size_t>& broken_out) {
  const Subdomain& sd = layout.subdomain();
  const KernelView view(nodes, physics, layout.horizon(), sd, state);
  const int threads = omp_get_max_threads();
  std::vector<BreakCounts> counts(threads);
  std::vector<std::vector<std::size_t>> broken(threads);
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    const NodeBox b = threadBlock(box, t, omp_get_num_threads());
    // Evaluate-once pass of the layout (writes every force of b, starting each
    // sum at +0.0), or the generic visitor.
    const bool done = layoutSweepForces<P>(layout, view, b, broken[t], counts[t]);
    if (!done) {
      for (int ly = b.ly0; ly < b.ly1; ++ly) {
        const std::size_t row = sd.index(b.lx0, ly);
        std::fill_n(nodes.fx.data() + row, b.lx1 - b.lx0, 0.0);
        std::fill_n(nodes.fy.data() + row, b.lx1 - b.lx0, 0.0);
      }
      ForceAndDamageVisitor visitor(view);
      if (!b.empty()) layout.traverse(b, visitor);
      counts[t] = visitor.counts();
      broken[t] = visitor.brokenSlots();
    }
  }
  BreakCounts total;
  for (int t = 0; t < threads; ++t) {
    total += counts[t];
    broken_out.insert(broken_out.end(), broken[t].begin(), broken[t].end());
  }
  return total;
}

template <KernelPrecision P = KernelPrecision::Exact, BondLayout L>
BreakCounts computeForcesAndDamage(const L& layout, const BondPhysics& physics, NodeFields& nodes, BondState& state,
                                   NodeBox box) {
  std::vector<std::size_t> broken;
  const BreakCounts total = computeForcesAndDamageDeferred<P>(layout, physics, nodes, state, box, broken);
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

// Sum over intact bonds of k_ij/|xi_ij| per node, for the stable time step.
class StiffnessSumVisitor {
 public:
  StiffnessSumVisitor(const KernelView& v, std::vector<double>& sum) : v_(v), sum_(sum) {}
  void bond(std::size_t i, std::size_t j, int k, std::size_t slot) {
    if (!v_.state->intact(slot)) return;
    const int cls = static_cast<int>(BondPhysics::classify(v_.phase[i], v_.grain[i], v_.phase[j], v_.grain[j]));
    sum_[i] += v_.k_of_class[cls] * v_.inv_len[k];
  }

 private:
  const KernelView& v_;
  std::vector<double>& sum_;
};

// Silling & Askari (2005) stable step: dt_crit = min_i sqrt(2 m_i / sum_j k_ij/|xi_ij|)
// over the owned nodes that have bonds (reference-notes, "Time integration").
template <BondLayout L>
double criticalTimeStep(const L& layout, const BondPhysics& physics, NodeFields& nodes, const BondState& state) {
  const Subdomain& sd = layout.subdomain();
  const KernelView view(nodes, physics, layout.horizon(), sd, state);
  std::vector<double> sum(sd.paddedSize(), 0.0);
  StiffnessSumVisitor visitor(view, sum);
  layout.traverse(NodeBox::owned(sd), visitor);
  double dt = std::numeric_limits<double>::infinity();
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      if (sum[i] > 0.0) dt = std::min(dt, std::sqrt(2.0 * physics.nodeMassOf(nodes.phase[i]) / sum[i]));
    }
  return dt;
}

// Elastic energy of the intact bonds touching the owned nodes of `box`: each
// directed visit adds half of (1/2) k s^2 |xi|, summed exactly.
class ElasticEnergyVisitor {
 public:
  explicit ElasticEnergyVisitor(const KernelView& v) : v_(v) {}
  void bond(std::size_t i, std::size_t j, int k, std::size_t slot) {
    if (!v_.state->intact(slot)) return;
    const KernelView::Bond b = v_.bondOf(i, j, k);
    sum_.add(0.5 * bondEnergy(v_.k_of_class[b.cls], b.s, v_.len[k]));
  }
  const ExactSum& sum() const { return sum_; }

 private:
  const KernelView& v_;
  ExactSum sum_;
};

template <BondLayout L>
ExactSum elasticEnergy(const L& layout, const BondPhysics& physics, NodeFields& nodes, const BondState& state) {
  const Subdomain& sd = layout.subdomain();
  const KernelView view(nodes, physics, layout.horizon(), sd, state);
  ElasticEnergyVisitor visitor(view);
  layout.traverse(NodeBox::owned(sd), visitor);
  return visitor.sum();
}

}  // namespace perigrain

namespace perigrain {

// Largest s/s0 over the intact bonds touching the owned nodes: how far the most
// loaded bond is from breaking (used to jump over the linear elastic ramp).
class StretchRatioVisitor {
 public:
  explicit StretchRatioVisitor(const KernelView& v) : v_(v) {}
  void bond(std::size_t i, std::size_t j, int k, std::size_t slot) {
    if (!v_.state->intact(slot)) return;
    const KernelView::Bond b = v_.bondOf(i, j, k);
    max_ = std::max(max_, b.s / v_.s0_of_class[b.cls]);
  }
  double max() const { return max_; }

 private:
  const KernelView& v_;
  double max_ = -std::numeric_limits<double>::infinity();
};

template <BondLayout L>
double maxStretchRatio(const L& layout, const BondPhysics& physics, NodeFields& nodes, const BondState& state) {
  const KernelView view(nodes, physics, layout.horizon(), layout.subdomain(), state);
  StretchRatioVisitor visitor(view);
  layout.traverse(NodeBox::owned(layout.subdomain()), visitor);
  return visitor.max();
}

}  // namespace perigrain
