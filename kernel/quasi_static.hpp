// What the quasi-static control asks of a state, and the adaptive dynamic
// relaxation that reaches it:
//  - the out-of-balance force on the unconstrained degrees of freedom (every
//    node in x, the non-grip nodes in y): at a static equilibrium the bond
//    forces of every free node sum to zero;
//  - the bonds close to breaking that are still stretching (an equilibrium
//    must not hide a bond about to break);
//  - adaptive dynamic relaxation (Kilic & Madenci 2010, reference-notes "Time
//    integration"): a fictitious diagonal mass from the stiffness, unit time
//    step, and the damping of the lowest mode from a Rayleigh quotient each step.
// Every global quantity is an exact sum or a max: the same bits for every
// layout, thread count and rank split.
#pragma once
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "kernel/bond_physics.hpp"
#include "kernel/exact_sum.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/grid.hpp"

namespace perigrain {

// Out-of-balance force of the owned free degrees of freedom of one subdomain.
struct OutOfBalance {
  double max_abs = 0;  // largest |f| component
  ExactSum sum_sq;     // sum of f^2 over the free components
  std::int64_t components = 0;
};

inline OutOfBalance outOfBalance(const NodeFields& n, const Subdomain& sd) {
  OutOfBalance r;
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      if (n.phase[i] == kPhaseVoid) continue;
      r.max_abs = std::max(r.max_abs, std::abs(n.fx[i]));
      r.sum_sq.add(n.fx[i] * n.fx[i]);
      ++r.components;
      if (n.constraint[i] != kFree) continue;  // a grip holds u_y
      r.max_abs = std::max(r.max_abs, std::abs(n.fy[i]));
      r.sum_sq.add(n.fy[i] * n.fy[i]);
      ++r.components;
    }
  return r;
}

// Intact bonds within `margin` of their critical stretch (s >= (1 - margin)·s0)
// that are still stretching towards it: ds/dt > 0 (from the relative velocity of
// the ends, ds/dt = y·(v_j - v_i) / (|y|·|xi|)) and s + ds/dt·reach >= s0, where
// `reach` is how much longer the state is expected to keep moving (infinite: any
// stretching counts). Counted per directed visit (each bond twice).
template <BondLayout L>
std::int64_t stretchingNearCritical(const L& layout, const BondPhysics& physics, NodeFields& nodes,
                                    const BondState& state, double margin,
                                    double reach = std::numeric_limits<double>::infinity()) {
  const double threshold = 1.0 - margin;
  const double* vx = nodes.vx.data();
  const double* vy = nodes.vy.data();
  const bool bounded = std::isfinite(reach);
  std::int64_t count = 0;
  forEachIntactBond(layout, physics, nodes, state, [&](const KernelView& v, std::size_t i, std::size_t j, int k) {
    const KernelView::Bond b = v.bondOf(i, j, k);
    const double s = v.responseOf(b, k).s, s0 = v.s0_of_class[b.cls];
    if (s < threshold * s0) return;
    const double approach = b.yx * (vx[j] - vx[i]) + b.yy * (vy[j] - vy[i]);  // |y|·|xi|·ds/dt
    if (!(approach > 0.0)) return;
    if (bounded) {
      const double rate = approach / (std::hypot(b.yx, b.yy) * v.len[k]);
      if (s + rate * reach < s0) return;
    }
    ++count;
  });
  return count;
}

// Adaptive dynamic relaxation with unit pseudo time step:
//   v(n+1/2) = ((2 - c)·v(n-1/2) + 2·F(n)/Lambda) / (2 + c),   u(n+1) = u(n) + v(n+1/2)
//   c(n+1) = 2·sqrt(u·K1·u / u·u),  K1_ii = -(F_i(n+1) - F_i(n)) / (Lambda_i·v_i(n+1/2))
// over the free components (c = 0 where the quotient is negative, and c < 2).
// Lambda_i >= (1/4)·sum_j |K_ij| (Gershgorin) makes the unit step stable: a 2D
// bond adds (k/|xi|)·n⊗n to the blocks of both ends, whose absolute row sums are
// at most 2·(k/|xi|)·(1 + sqrt(2))/2 per bond.
class AdaptiveRelaxation {
 public:
  static constexpr double kMassFactor = 0.25 * (1.0 + std::numbers::sqrt2);
  static constexpr double kMaxDamping = 1.9;  // keeps 2 - c > 0

  // The fictitious masses from the intact bonds of `state` (breaks only lower the
  // stiffness, so masses taken once stay stable).
  template <BondLayout L>
  void setMasses(const L& layout, const BondPhysics& physics, NodeFields& nodes, const BondState& state) {
    const Subdomain& sd = layout.subdomain();
    std::vector<double> sum(sd.paddedSize(), 0.0);  // sum of k/|xi| over the node's intact bonds
    forEachIntactBond(layout, physics, nodes, state, [&](const KernelView& v, std::size_t i, std::size_t j, int k) {
      sum[i] += v.k_of_class[v.classOf(i, j)] * v.inv_len[k];
    });
    inv_mass_.assign(sd.paddedSize(), 0.0);
    for (std::size_t i = 0; i < sum.size(); ++i)
      if (sum[i] > 0.0 && nodes.phase[i] != kPhaseVoid) inv_mass_[i] = 1.0 / (kMassFactor * sum[i]);
  }
  bool ready() const { return !inv_mass_.empty(); }

  // The velocity and displacement update of one pseudo step with damping c; keeps
  // F(n) for the Rayleigh quotient after the next force pass.
  void advance(NodeFields& n, const Subdomain& sd, double c) {
    f_prev_x_.resize(n.fx.size());
    f_prev_y_.resize(n.fy.size());
    const double a = (2.0 - c) / (2.0 + c), b = 2.0 / (2.0 + c);
#pragma omp parallel for schedule(static)
    for (int ly = 0; ly < sd.ny; ++ly)
      for (int lx = 0; lx < sd.nx; ++lx) {
        const std::size_t i = sd.index(lx, ly);
        const double im = inv_mass_[i];
        if (im == 0.0) continue;
        f_prev_x_[i] = n.fx[i];
        f_prev_y_[i] = n.fy[i];
        n.vx[i] = a * n.vx[i] + b * (n.fx[i] * im);
        n.ux[i] = n.ux[i] + n.vx[i];
        if (n.constraint[i] != kFree) continue;
        n.vy[i] = a * n.vy[i] + b * (n.fy[i] * im);
        n.uy[i] = n.uy[i] + n.vy[i];
      }
  }

  // This subdomain's sums of u·K1·u and u·u (exact: per-thread accumulators
  // merged exactly, so the thread count does not matter), after the force pass
  // that followed advance().
  struct Quotient {
    ExactSum num, den;
  };
  Quotient quotient(const NodeFields& n, const Subdomain& sd) const {
    Quotient total;
#pragma omp parallel
    {
      Quotient q;
      auto add = [&](double u, double v, double f, double f_prev, double im) {
        q.den.add(u * u);
        if (v != 0.0) q.num.add(u * (-(f - f_prev) * im / v) * u);
      };
#pragma omp for schedule(static) nowait
      for (int ly = 0; ly < sd.ny; ++ly)
        for (int lx = 0; lx < sd.nx; ++lx) {
          const std::size_t i = sd.index(lx, ly);
          const double im = inv_mass_[i];
          if (im == 0.0) continue;
          add(n.ux[i], n.vx[i], n.fx[i], f_prev_x_[i], im);
          if (n.constraint[i] == kFree) add(n.uy[i], n.vy[i], n.fy[i], f_prev_y_[i], im);
        }
#pragma omp critical(perigrain_adr_quotient)
      {
        total.num.merge(q.num);
        total.den.merge(q.den);
      }
    }
    return total;
  }

  // c from the global sums: 2·sqrt(num/den), 0 if negative, capped below 2.
  static double damping(double num, double den) {
    if (!(den > 0.0) || !(num > 0.0)) return 0.0;
    return std::min(kMaxDamping, 2.0 * std::sqrt(num / den));
  }

 private:
  std::vector<double> inv_mass_;  // 1 / Lambda_i, 0 for void or unbonded nodes
  std::vector<double> f_prev_x_, f_prev_y_;
};

}  // namespace perigrain
