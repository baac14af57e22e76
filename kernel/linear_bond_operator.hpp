// Geometrically linear bond forces: the tangent of the bond forces (Eq. 1-3, 7)
// at the reference configuration, for the exact quasi-static solver
// (harness/solvers/event/event_solver.hpp).
//
// The explicit kernel evaluates the bond along the deformed bond vector,
// f_i = k·s·y/r with s = (|xi + eta| - |xi|)/|xi| (Eq. 2). Linearised about
// eta = 0 (small strain): s_lin = n·eta/|xi| = (xi·eta)/|xi|^2 and
// f_i = k·s_lin·n = (k·s_lin/|xi|)·xi, i.e. the stiffness of an intact bond is
// k·(n⊗n)/|xi| with the reference direction n = xi/|xi|. The difference from
// the kernel is second order in the displacement gradient:
// s - s_lin = (|eta|^2 - (n·eta)^2)/(2|xi|^2) + O(eta^3) (the bond rotation
// squared), so at the critical stretches of a brittle run (s0 ~ 3e-3) the two
// agree to a fraction of a percent of s0 (measured in docs/accuracy.md).
//
// Everything here is pure (no MPI, no I/O, no linear-algebra library): the
// operator is one more visitor of the layouts' own traversal, so each node sums
// its bonds in increasing canonical offset k, whatever the layout, and the
// result is bitwise identical across layouts and thread counts.
#pragma once
#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

#include "kernel/bond_layout.hpp"
#include "kernel/bond_state.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/grid.hpp"
#include "kernel/materials.hpp"

namespace perigrain {

// s_lin = (xi·eta)/|xi|^2 for the relative displacement eta = u_j - u_i.
inline double linearStretch(double xix, double xiy, double etax, double etay, double inv_len) {
  return std::fma(xix, etax, xiy * etay) * inv_len * inv_len;
}

// The scalar that multiplies xi in the linear bond force: k·s_lin/|xi|
// (the analogue of bondForceOverLength with r replaced by |xi|).
inline double linearForceOverLength(double k, double s_lin, double inv_len) { return k * s_lin * inv_len; }

// Tables one linear pass reads (per canonical offset and per bond class).
struct LinearBondTables {
  std::array<double, 256> xi_x{}, xi_y{}, inv_len{};
  const double* k_of_class = nullptr;
  const std::uint8_t* phase = nullptr;
  const std::int32_t* grain = nullptr;
  const BondState* state = nullptr;

  LinearBondTables(const HorizonStencil& h, const BondPhysics& physics, const NodeFields& nodes, const BondState& st)
      : k_of_class(physics.stiffnessTable()), phase(nodes.phase.data()), grain(nodes.grain.data()), state(&st) {
    for (int k = 0; k < h.size(); ++k) {
      xi_x[k] = h.xiX(k);
      xi_y[k] = h.xiY(k);
      inv_len[k] = h.invLength(k);
    }
  }
  double stiffness(std::size_t i, std::size_t j) const {
    return k_of_class[static_cast<int>(BondPhysics::classify(phase[i], grain[i], phase[j], grain[j]))];
  }
};

// F_i = sum over the intact bonds of i, in the layout's (canonical) order, of
// (k·s_lin/|xi|)·xi: the linear internal force, F = -K·u.
class LinearForceVisitor {
 public:
  LinearForceVisitor(const LinearBondTables& t, const double* ux, const double* uy, double* fx, double* fy)
      : t_(t), ux_(ux), uy_(uy), fx_(fx), fy_(fy) {}
  void bond(std::size_t i, std::size_t j, int k, std::size_t slot) {
    if (!t_.state->intact(slot)) return;
    const double s = linearStretch(t_.xi_x[k], t_.xi_y[k], ux_[j] - ux_[i], uy_[j] - uy_[i], t_.inv_len[k]);
    const double fm = linearForceOverLength(t_.stiffness(i, j), s, t_.inv_len[k]);
    fx_[i] = std::fma(fm, t_.xi_x[k], fx_[i]);
    fy_[i] = std::fma(fm, t_.xi_y[k], fy_[i]);
  }

 private:
  const LinearBondTables& t_;
  const double* ux_;
  const double* uy_;
  double* fx_;
  double* fy_;
};

// Linear internal forces (fx, fy: padded arrays) of the owned nodes of `box`
// for the displacement (ux, uy) (padded, ghosts filled). The same row blocks per
// thread as computeForcesAndDamage: threads decide who computes a node, never
// the order in which it sums.
template <BondLayout L>
void linearBondForces(const L& layout, const BondPhysics& physics, const NodeFields& nodes, const BondState& state,
                      const double* ux, const double* uy, double* fx, double* fy, NodeBox box) {
  const Subdomain& sd = layout.subdomain();
  const LinearBondTables tables(layout.horizon(), physics, nodes, state);
#pragma omp parallel
  {
    const NodeBox b = threadBlock(box, omp_get_thread_num(), omp_get_num_threads());
    for (int ly = b.ly0; ly < b.ly1; ++ly) {
      const std::size_t row = sd.index(b.lx0, ly);
      std::fill_n(fx + row, b.lx1 - b.lx0, 0.0);
      std::fill_n(fy + row, b.lx1 - b.lx0, 0.0);
    }
    LinearForceVisitor v(tables, ux, uy, fx, fy);
    if (!b.empty()) layout.traverse(b, v);
  }
}

}  // namespace perigrain
