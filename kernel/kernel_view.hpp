// What one force-and-damage pass reads and writes, shared by the generic pass
// (kernel/force_kernel.hpp) and the layouts' evaluate-once sweeps (layouts/):
// the raw view of the fields and tables (KernelView), the integer break counts
// (BreakCounts) and the one place where a breaking bond is recorded (BreakLog).
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "kernel/bond_physics.hpp"
#include "kernel/bond_state.hpp"
#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"
#include "kernel/materials.hpp"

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
  static constexpr int kMaxOffsets = 256;  // 2F <= 256 for every m <= 8

  const double* ux;
  const double* uy;
  double* fx;
  double* fy;
  std::uint16_t* damage;
  const std::uint8_t* phase;
  const std::int32_t* grain;
  const double* k_of_class;
  const double* s0_of_class;
  const Subdomain* subdomain;
  const BondState* state;
  std::array<double, kMaxOffsets> xi_x, xi_y, len, inv_len;
  std::array<int, kMaxOffsets> shell;
  int forward_begin;  // canonical k >= forward_begin are forward offsets

  // The bond i -> j along offset k as the generic path sees it: its deformed
  // vector y (Eq. 2) and its class.
  struct Bond {
    double yx, yy;
    int cls;
  };
  Bond bondOf(std::size_t i, std::size_t j, int k) const {
    return {deformedComponent(xi_x[k], ux[i], ux[j]), deformedComponent(xi_y[k], uy[i], uy[j]), classOf(i, j)};
  }
  int classOf(std::size_t i, std::size_t j) const {
    return static_cast<int>(BondPhysics::classify(phase[i], grain[i], phase[j], grain[j]));
  }
  BondResponse responseOf(const Bond& b, int k) const {
    return bondResponse(b.yx, b.yy, len[k], inv_len[k], k_of_class[b.cls]);
  }

  KernelView(NodeFields& nodes, const BondPhysics& physics, const HorizonStencil& h, const Subdomain& sd,
             const BondState& st)
      : ux(nodes.ux.data()), uy(nodes.uy.data()), fx(nodes.fx.data()), fy(nodes.fy.data()),
        damage(nodes.damage.data()), phase(nodes.phase.data()), grain(nodes.grain.data()),
        k_of_class(physics.stiffnessTable()), s0_of_class(physics.criticalStretchTable()), subdomain(&sd),
        state(&st), forward_begin(h.forwardCount()) {
    for (int k = 0; k < h.size(); ++k) {
      xi_x[k] = h.xiX(k);
      xi_y[k] = h.xiY(k);
      len[k] = h.length(k);
      inv_len[k] = h.invLength(k);
      shell[k] = h.shell(k);
    }
  }
};

// The bonds one thread of a pass finds breaking (Eq. 5), and their bookkeeping,
// for every layout and path. A breaking bond contributes no force; n(x) counts
// it at both ends (paper, Sec. 4), each end that the pass computes counting
// itself; its slot is recorded for the caller to clear after the pass (bond
// state is only read during a pass), and it is counted by class and shell once,
// globally: by the visit from its owner (backward end), or, if only the partner
// is computed here and the owner is a ghost, recorded only (the owner's rank
// counts it; this rank's copy of the state must still follow).
class BreakLog {
 public:
  explicit BreakLog(const KernelView& v) : v_(&v) {}

  // The breaking bond `slot` of class cls and length shell `shell`, owned by
  // `owner`, to `partner`; at_owner / at_partner: that end is a node this pass
  // computes.
  void record(std::size_t owner, std::size_t partner, std::size_t slot, int cls, int shell, bool at_owner,
              bool at_partner) {
    if (at_owner) {
      ++v_->damage[owner];
      broken_.push_back(slot);
      ++counts_.by_class_shell[cls][shell];
    }
    if (at_partner) {
      ++v_->damage[partner];
      if (!v_->subdomain->isOwned(owner)) broken_.push_back(slot);
    }
  }

  const std::vector<std::size_t>& brokenSlots() const { return broken_; }
  const BreakCounts& counts() const { return counts_; }

 private:
  const KernelView* v_;
  std::vector<std::size_t> broken_;
  BreakCounts counts_;
};

// What an evaluate-once sweep keeps of a bond it evaluated at its owner: fm if
// the bond is intact and does not break now, +0 otherwise (the accumulation skips
// +0: a select, never fma(0, y, acc), so garbage in absent nodes cannot leak in),
// and whether it breaks now (Eq. 5).
struct SweptBond {
  double fm;
  bool breaks;
};
inline SweptBond sweptBond(const BondResponse& b, double s0, bool intact) {
  const bool breaks = intact && bondBreaks(b.s, s0);
  return {intact && !breaks ? b.fm : 0.0, breaks};
}

}  // namespace perigrain
