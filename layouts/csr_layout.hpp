// CsrLayout: compressed sparse rows of explicit neighbours, as an irregular
// point set would need. Row i lists the bonds of owned node i that exist in
// B0, sorted by canonical offset k: partner index, k (which stands for the
// reference vector and its length: an irregular cloud would store xi here) and
// the bond's slot. Slots number the bonds (not the directed entries) compactly,
// in order of (owner, forward index); both entries of a bond carry the same slot.
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include <algorithm>
#include <bit>
#include <cmath>

#include "kernel/bond_layout.hpp"
#include "kernel/bond_physics.hpp"
#include "kernel/fast_bond_physics.hpp"
#include "kernel/materials.hpp"

namespace perigrain {

class CsrLayout {
 public:
  static constexpr std::string_view kName = "csr";

  CsrLayout(const Subdomain& sd, const HorizonStencil& h, const NodeFields& nodes, const Notch& notch);

  const Subdomain& subdomain() const { return sd_; }
  const HorizonStencil& horizon() const { return h_; }
  std::size_t slotCount() const { return slot_keys_.size(); }
  std::size_t slotOf(std::size_t owner, int f) const;
  double bytesPerNode() const;
  std::size_t directedBondCount() const { return partner_.size(); }

  // Node-major evaluate-once capability (computeForcesAndDamage, via
  // layoutSweepForces in kernel/stencil_sweep.hpp): the forces and damage of the
  // owned nodes of `box`, bitwise those of ForceAndDamageVisitor over
  // traverse(box) (tests/test_stencil_fast.cpp).
  //
  // Rows ly0 - ceil(m) .. ly1 - 1 are walked in padded-index order over the
  // columns whose bonds reach the box. At each owner j (a node that owns slots,
  // owned or ghost) its forward bonds (slots in key order) are evaluated ONCE
  // — y, r, s, the class, the break test — and fm goes into a ring indexed by
  // slot; then, if j is an owned node of the box, its CSR row is accumulated in
  // canonical k order with the visitor's own y (xi_k + (u_q - u_j)) and the
  // ring's fm. A backward entry's fm was written by its owner (an earlier node:
  // lower row, or same row further left) and is the visitor's fm from this end
  // too: the y seen from the two ends are exact negations (the argument of
  // kernel/stencil_sweep.hpp: -(xi + (u_p - u_j)) == -xi + (u_j - u_p)), so r,
  // s, the class, the break decision and fm are the same bits. A broken or
  // breaking bond is stored as fm = +0 and skipped by a select. Break
  // bookkeeping is the stencil sweep's onBreak. The ring (8 bytes per slot,
  // L2-resident) holds every slot between the oldest still-needed owner
  // (ceil(m) padded rows back) and the newest, so slot % ring size never collides.
  static constexpr bool kNodeMajorSweep = true;

  template <KernelPrecision P, class View, class Counts>
  bool sweepForces(const View& v, NodeBox box, std::vector<std::size_t>& broken, Counts& counts) const {
    if (box.empty()) return true;
    const int F = h_.forwardCount(), g = sd_.ghost, reach = h_.ghostWidth();
    if (g < reach || F > 128) return false;
    const std::size_t span = (static_cast<std::size_t>(reach + 1) * sd_.stride() + 1) * F + F;
    const std::size_t ring_size = std::bit_ceil(span), ring_mask = ring_size - 1;
    static thread_local std::vector<double> ring;  // fm per slot (y is recomputed: 8 bytes, L2-resident)
    if (ring.size() < ring_size) ring.resize(ring_size);
    double* const R = ring.data();
    std::array<std::ptrdiff_t, 128> delta{};
    std::array<double, 128> xix{}, xiy{}, l0{}, il0{};
    std::array<int, 128> shell{}, ox{}, oy{};
    std::array<double, 256> kxix{}, kxiy{};  // per canonical k, for the accumulation
    for (int k = 0; k < h_.size(); ++k) {
      kxix[k] = h_.xiX(k);
      kxiy[k] = h_.xiY(k);
    }
    for (int f = 0; f < F; ++f) {
      const int k = h_.canonicalOfForward(f);
      delta[f] = sd_.delta(h_.offset(k));
      xix[f] = h_.xiX(k);
      xiy[f] = h_.xiY(k);
      l0[f] = h_.length(k);
      il0[f] = h_.invLength(k);
      shell[f] = h_.shell(k);
      ox[f] = h_.offset(k).ox;
      oy[f] = h_.offset(k).oy;
    }
    const std::uint64_t* words = v.state->words();
    auto inBox = [&](int lx, int ly) { return lx >= box.lx0 && lx < box.lx1 && ly >= box.ly0 && ly < box.ly1; };
    const int c0 = std::max(box.lx0 - reach, -g), c1 = std::min(box.lx1 + reach, sd_.nx + g);
    for (int ly = std::max(box.ly0 - reach, -g); ly < box.ly1; ++ly) {
      const std::size_t first = sd_.index(c0, ly);
      std::size_t p = static_cast<std::size_t>(
          std::lower_bound(slot_keys_.begin(), slot_keys_.end(), static_cast<std::uint64_t>(first) * F) -
          slot_keys_.begin());
      const bool accumulate_row = ly >= box.ly0;
      for (int lx = c0; lx < c1; ++lx) {
        const std::size_t j = first + static_cast<std::size_t>(lx - c0);
        const std::uint64_t key0 = static_cast<std::uint64_t>(j) * F, key1 = key0 + F;
        // Evaluate the bonds j owns. An owner with all F bonds (the interior)
        // takes a fixed-trip loop over f that gcc vectorises (gathers); the same
        // arithmetic per bond, so the same bits.
        if (p + F <= slot_keys_.size() && slot_keys_[p] == key0 && slot_keys_[p + F - 1] == key1 - 1) {
          const std::uint8_t phj = v.phase[j];
          const std::int32_t grj = v.grain[j];
          const double uxj = v.ux[j], uyj = v.uy[j];
          alignas(64) std::array<double, 128> s_of, fm_of;
          alignas(64) std::array<std::int32_t, 128> cls_of;
#pragma GCC ivdep
          for (int f = 0; f < F; ++f) {
            const std::size_t q = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(j) + delta[f]);
            const double yx = xix[f] + (v.ux[q] - uxj);
            const double yy = xiy[f] + (v.uy[q] - uyj);
            const std::uint8_t phq = v.phase[q];
            const std::int32_t grq = v.grain[q];
            // BondPhysics::classify, branch-free
            const bool mj = phj == kPhaseMatrix, mq = phq == kPhaseMatrix;
            const std::int32_t cls = mj && mq ? 0 : (!mj && !mq ? (grj == grq ? 1 : 3) : 2);
            const double r = deformedLength(yx, yy);
            double sv, fmv;  // (r below is unused in fast mode; the compiler drops it)
            if constexpr (P == KernelPrecision::Fast) {
              const FastBond b = fastBond(yx, yy, l0[f], il0[f], v.k_of_class[cls]);
              sv = b.s;
              fmv = b.fm;
            } else {
              sv = bondStretch(r, l0[f], il0[f]);
              fmv = bondForceOverLength(v.k_of_class[cls], sv, r);
            }
            s_of[f] = sv;
            fm_of[f] = fmv;
            cls_of[f] = cls;
          }
          for (int f = 0; f < F; ++f, ++p) {
            const int cls = cls_of[f];
            const bool intact = (words[p >> 6] >> (p & 63)) & 1u;
            const bool breaks = intact && bondBreaks(s_of[f], v.s0_of_class[cls]);
            R[p & ring_mask] = intact && !breaks ? fm_of[f] : 0.0;
            if (breaks) [[unlikely]] {
              const std::size_t q = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(j) + delta[f]);
              const int px = lx + ox[f], py = ly + oy[f];
              if (inBox(lx, ly)) {
                ++v.damage[j];
                broken.push_back(p);
                ++counts.by_class_shell[cls][shell[f]];
              }
              if (inBox(px, py)) {
                ++v.damage[q];
                if (!sd_.isOwned(j)) broken.push_back(p);
              }
            }
          }
        }
        for (; p < slot_keys_.size() && slot_keys_[p] < key1; ++p) {
          const int f = static_cast<int>(slot_keys_[p] - key0);
          const std::size_t q = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(j) + delta[f]);
          const double yx = xix[f] + (v.ux[q] - v.ux[j]);
          const double yy = xiy[f] + (v.uy[q] - v.uy[j]);
          const int cls = static_cast<int>(BondPhysics::classify(v.phase[j], v.grain[j], v.phase[q], v.grain[q]));
          double s, fm;
          if constexpr (P == KernelPrecision::Fast) {
            const FastBond b = fastBond(yx, yy, l0[f], il0[f], v.k_of_class[cls]);
            s = b.s;
            fm = b.fm;
          } else {
            const double r = deformedLength(yx, yy);
            s = bondStretch(r, l0[f], il0[f]);
            fm = bondForceOverLength(v.k_of_class[cls], s, r);
          }
          const bool intact = (words[p >> 6] >> (p & 63)) & 1u;
          const bool breaks = intact && bondBreaks(s, v.s0_of_class[cls]);
          R[p & ring_mask] = intact && !breaks ? fm : 0.0;
          if (breaks) [[unlikely]] {
            const int px = lx + ox[f], py = ly + oy[f];
            if (inBox(lx, ly)) {  // the owner's (forward) visit
              ++v.damage[j];
              broken.push_back(p);
              ++counts.by_class_shell[cls][shell[f]];
            }
            if (inBox(px, py)) {  // the partner's (backward) visit
              ++v.damage[q];
              if (!sd_.isOwned(j)) broken.push_back(p);
            }
          }
        }
        // Accumulate j's row, in canonical order, if j is a node of the box.
        if (!accumulate_row || lx < box.lx0 || lx >= box.lx1) continue;
        const std::size_t row = static_cast<std::size_t>(ly) * sd_.nx + lx;
        // y from this end, as the visitor computes it (KernelView::bondOf); fm
        // from the ring (the same bits at both ends).
        double sx = 0.0, sy = 0.0;
        const double uxi = v.ux[j], uyi = v.uy[j];
        for (std::uint32_t b = row_begin_[row]; b < row_begin_[row + 1]; ++b) {
          const double fm = R[slot_[b] & ring_mask];
          const int k = offset_[b];
          const std::size_t q = partner_[b];
          const double yx = kxix[k] + (v.ux[q] - uxi), yy = kxiy[k] + (v.uy[q] - uyi);
          sx = fm != 0.0 ? std::fma(fm, yx, sx) : sx;
          sy = fm != 0.0 ? std::fma(fm, yy, sy) : sy;
        }
        v.fx[j] = sx;
        v.fy[j] = sy;
      }
    }
    return true;
  }

  template <class Visitor>
  void traverse(NodeBox box, Visitor& v) const {
    for (int ly = box.ly0; ly < box.ly1; ++ly)
      for (int lx = box.lx0; lx < box.lx1; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        const std::size_t row = static_cast<std::size_t>(ly) * sd_.nx + lx;
        for (std::uint32_t b = row_begin_[row]; b < row_begin_[row + 1]; ++b) v.bond(i, partner_[b], offset_[b], slot_[b]);
      }
  }

 private:
  Subdomain sd_;
  HorizonStencil h_;
  std::vector<std::uint32_t> row_begin_;  // per owned node (row-major over the owned box) + 1
  std::vector<std::uint32_t> partner_;    // padded index of the partner
  std::vector<std::uint8_t> offset_;      // canonical offset index k
  std::vector<std::uint32_t> slot_;       // bond slot
  std::vector<std::uint64_t> slot_keys_;  // owner·F + f for each slot, sorted (slotOf lookups)
};

static_assert(BondLayout<CsrLayout>);

}  // namespace perigrain
