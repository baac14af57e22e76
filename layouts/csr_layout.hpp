// CsrLayout: compressed sparse rows of explicit neighbours, as an irregular
// point set would need. Row i lists the bonds of owned node i that exist in
// B0, sorted by canonical offset k: partner index, k (which stands for the
// reference vector and its length: an irregular cloud would store xi here) and
// the bond's slot. Slots number the bonds (not the directed entries) compactly,
// in order of (owner, forward index); both entries of a bond carry the same slot.
//
// Its evaluate-once pass (CsrSweep, below) is node-major: rows ly0 - ceil(m) ..
// ly1 - 1 are walked in padded-index order over the columns whose bonds reach
// the box. At each owner j (a node that owns slots, owned or ghost) its forward
// bonds (slots in key order) are evaluated ONCE — y, the class, bondResponse,
// the break test — and fm goes into a ring indexed by slot; then, if j is an
// owned node of the box, its CSR row is accumulated in canonical k order with
// the visitor's own y (xi_k + (u_q - u_j)) and the ring's fm. A backward entry's
// fm was written by its owner (an earlier node: lower row, or same row further
// left) and is the visitor's fm from this end too: the y seen from the two ends
// are exact negations (deformedComponent, kernel/bond_physics.hpp), so r, s, the
// class, the break decision and fm are the same bits. A broken or breaking bond
// is stored as fm = +0 and skipped by a select (sweptBond); breaks go to the
// BreakLog. The ring (8 bytes per slot, L2-resident) holds every slot between
// the oldest still-needed owner (ceil(m) padded rows back) and the newest, so
// slot % ring size never collides. tests/test_stencil_fast.cpp checks it bit for
// bit against ForceAndDamageVisitor over traverse().
#pragma once
#include <algorithm>
#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "kernel/bond_physics.hpp"
#include "kernel/kernel_view.hpp"
#include "kernel/materials.hpp"
#include "kernel/per_thread.hpp"
#include "layouts/sweep_plan.hpp"

namespace perigrain {

// Per-thread scratch of the CSR sweep: the fm of the recent slots.
struct CsrSweepScratch {
  std::vector<double> ring;
};

class CsrLayout {
 public:
  static constexpr std::string_view kName = "csr";

  // Stores the bonds that exist in the reference configuration (bondExists).
  explicit CsrLayout(const LayoutInputs& in);

  const Subdomain& subdomain() const { return sd_; }
  const HorizonStencil& horizon() const { return h_; }
  std::size_t slotCount() const { return slot_keys_.size(); }
  std::size_t slotOf(std::size_t owner, int f) const;
  double bytesPerNode() const;

  template <class Visitor>
  void traverse(NodeBox box, Visitor& v) const {
    for (int ly = box.ly0; ly < box.ly1; ++ly)
      for (int lx = box.lx0; lx < box.lx1; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        const std::size_t row = static_cast<std::size_t>(ly) * sd_.nx + lx;
        for (std::uint32_t b = row_begin_[row]; b < row_begin_[row + 1]; ++b) v.bond(i, partner_[b], offset_[b], slot_[b]);
      }
  }

  // Evaluate-once pass (EvaluateOnceLayout, kernel/bond_layout.hpp).
  using SweepScratch = CsrSweepScratch;
  std::span<SweepScratch> sweepScratch(int threads) const { return scratch_.forThreads(threads); }
  void sweepForces(const KernelView& v, NodeBox box, SweepScratch& scratch, BreakLog& log) const;

 private:
  friend class CsrSweep;

  Subdomain sd_;
  HorizonStencil h_;
  std::vector<std::uint32_t> row_begin_;  // per owned node (row-major over the owned box) + 1
  std::vector<std::uint32_t> partner_;    // padded index of the partner
  std::vector<std::uint8_t> offset_;      // canonical offset index k
  std::vector<std::uint32_t> slot_;       // bond slot
  std::vector<std::uint64_t> slot_keys_;  // owner·F + f for each slot, sorted (slotOf lookups)
  SweepPlan plan_;
  std::size_t ring_size_ = 0;  // a power of two above the slots of ceil(m) + 1 padded rows
  mutable PerThread<SweepScratch> scratch_;
};

static_assert(EvaluateOnceLayout<CsrLayout>);

// One thread's CSR sweep over one box (the pass described above).
class CsrSweep {
 public:
  CsrSweep(const CsrLayout& layout, const KernelView& v, NodeBox box, CsrSweepScratch& scratch, BreakLog& log)
      : c_(layout), plan_(layout.plan_), v_(v), box_(box), log_(log), F_(plan_.F) {
    if (scratch.ring.size() < layout.ring_size_) scratch.ring.resize(layout.ring_size_);
    ring_ = scratch.ring.data();
    ring_mask_ = layout.ring_size_ - 1;
  }

  // Inlined (with the helpers below) into sweepForces, where the sweep object is
  // a local that nothing else sees: its members then stay in registers across
  // the loops (a member of an object whose address escapes is reloaded after
  // every call the break bookkeeping might make; 4% of the pass here).
  [[gnu::always_inline]] void run() {
    const Subdomain& sd = c_.sd_;
    const int g = sd.ghost, reach = plan_.reach;
    const int c0 = std::max(box_.lx0 - reach, -g), c1 = std::min(box_.lx1 + reach, sd.nx + g);
    for (int ly = std::max(box_.ly0 - reach, -g); ly < box_.ly1; ++ly) {
      const std::size_t first = sd.index(c0, ly);
      const auto& keys = c_.slot_keys_;
      std::size_t p = static_cast<std::size_t>(
          std::lower_bound(keys.begin(), keys.end(), static_cast<std::uint64_t>(first) * F_) - keys.begin());
      for (int lx = c0; lx < c1; ++lx) {
        const std::size_t j = first + static_cast<std::size_t>(lx - c0);
        p = evaluateOwner(j, lx, ly, p);
        if (ly >= box_.ly0 && lx >= box_.lx0 && lx < box_.lx1) accumulateRow(j, lx, ly);
      }
    }
  }

 private:
  std::size_t partnerOf(std::size_t j, int f) const {
    return static_cast<std::size_t>(static_cast<std::ptrdiff_t>(j) + plan_.delta[f]);
  }

  // The bonds j owns, slots p.. in key order: each evaluated, its fm kept in the
  // ring. Returns the first slot of the next owner.
  [[gnu::always_inline]] std::size_t evaluateOwner(std::size_t j, int lx, int ly, std::size_t p) {
    const auto& keys = c_.slot_keys_;
    const std::uint64_t key0 = static_cast<std::uint64_t>(j) * F_, key1 = key0 + F_;
    if (p + F_ <= keys.size() && keys[p] == key0 && keys[p + F_ - 1] == key1 - 1)
      return evaluateAllForward(j, lx, ly, p);
    for (; p < keys.size() && keys[p] < key1; ++p) {
      const int f = static_cast<int>(keys[p] - key0);
      const std::size_t q = partnerOf(j, f);
      const int cls = v_.classOf(j, q);
      keep(j, lx, ly, f, p, cls, response(q, f, v_.ux[j], v_.uy[j], v_.k_of_class[cls]));
    }
    return p;
  }

  BondResponse response(std::size_t q, int f, double uxj, double uyj, double k) const {
    const double yx = deformedComponent(plan_.xi_x[f], uxj, v_.ux[q]);
    const double yy = deformedComponent(plan_.xi_y[f], uyj, v_.uy[q]);
    return bondResponse(yx, yy, plan_.len[f], plan_.inv_len[f], k);
  }

  // An owner with all F bonds (the interior): the F responses in one fixed-trip
  // loop over f, then the state bits and the ring in a second one; the same
  // arithmetic per bond as the scalar path, so the same bits. (gcc 12 leaves the
  // first loop scalar: its partner loads go through the table of deltas.)
  [[gnu::always_inline]] std::size_t evaluateAllForward(std::size_t j, int lx, int ly, std::size_t p) {
    const std::uint8_t phj = v_.phase[j];
    const std::int32_t grj = v_.grain[j];
    const double uxj = v_.ux[j], uyj = v_.uy[j];
    alignas(64) std::array<double, SweepPlan::kMaxForward> s_of, fm_of;
    alignas(64) std::array<std::int32_t, SweepPlan::kMaxForward> cls_of;
#pragma GCC ivdep
    for (int f = 0; f < F_; ++f) {
      const std::size_t q = partnerOf(j, f);
      const std::int32_t cls = static_cast<std::int32_t>(BondPhysics::classify(phj, grj, v_.phase[q], v_.grain[q]));
      const BondResponse b = response(q, f, uxj, uyj, v_.k_of_class[cls]);
      s_of[f] = b.s;
      fm_of[f] = b.fm;
      cls_of[f] = cls;
    }
    for (int f = 0; f < F_; ++f, ++p) keep(j, lx, ly, f, p, cls_of[f], {s_of[f], fm_of[f]});
    return p;
  }

  // What the ring keeps of bond slot p (owner j at (lx, ly), forward index f),
  // and its bookkeeping if it breaks now.
  void keep(std::size_t j, int lx, int ly, int f, std::size_t p, int cls, const BondResponse& b) {
    const SweptBond kept = sweptBond(b, v_.s0_of_class[cls], v_.state->intact(p));
    ring_[p & ring_mask_] = kept.fm;
    if (kept.breaks) [[unlikely]]
      log_.record(j, partnerOf(j, f), p, cls, plan_.shell[f], box_.contains(lx, ly),
                  box_.contains(lx + plan_.ox[f], ly + plan_.oy[f]));
  }

  // j's CSR row, in canonical order: y from this end, as the visitor computes it
  // (KernelView::bondOf); fm from the ring (the same bits at both ends).
  void accumulateRow(std::size_t j, int lx, int ly) {
    const std::size_t row = static_cast<std::size_t>(ly) * c_.sd_.nx + lx;
    double sx = 0.0, sy = 0.0;
    const double uxi = v_.ux[j], uyi = v_.uy[j];
    for (std::uint32_t b = c_.row_begin_[row]; b < c_.row_begin_[row + 1]; ++b) {
      const double fm = ring_[c_.slot_[b] & ring_mask_];
      const int k = c_.offset_[b];
      const std::size_t q = c_.partner_[b];
      const double yx = deformedComponent(v_.xi_x[k], uxi, v_.ux[q]), yy = deformedComponent(v_.xi_y[k], uyi, v_.uy[q]);
      sx = fm != 0.0 ? std::fma(fm, yx, sx) : sx;
      sy = fm != 0.0 ? std::fma(fm, yy, sy) : sy;
    }
    v_.fx[j] = sx;
    v_.fy[j] = sy;
  }

  const CsrLayout& c_;
  const SweepPlan& plan_;
  const KernelView& v_;
  NodeBox box_;
  BreakLog& log_;
  int F_;
  double* ring_ = nullptr;
  std::size_t ring_mask_ = 0;
};

inline void CsrLayout::sweepForces(const KernelView& v, NodeBox box, SweepScratch& scratch, BreakLog& log) const {
  if (!box.empty()) CsrSweep(*this, v, box, scratch, log).run();
}

}  // namespace perigrain
