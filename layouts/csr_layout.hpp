// CsrLayout: compressed sparse rows of explicit neighbours, as an irregular
// point set would need. Every bond that exists in B0 and touches an owned node
// has one slot: its directed entry seen from its owner (the backward end); the
// slots are numbered in order of (owner, forward index f). Two CSR arrays of
// 32-bit entries, each entry naming its partner and its canonical offset k
// (which stands for the reference vector, its length and the bond's place in
// its owner's list):
//  - the forward half, one entry per slot (packEntry: the partner's padded
//    index minus the owner's, and k): the bonds each owner owns (owned and
//    ghost owners, rows -ghost .. ny - 1), k increasing; owner_begin_ per
//    padded node of those rows (+ 1) points at its first slot;
//  - the backward half of every owned node's row (backEntry: partner delta and
//    k as delta·F + f, which is also where the bond's key owner·F + f lies from
//    the node's i·F), the bonds it does not own, k increasing; row_begin_ per
//    owned node (+ 1).
// An owned node's bonds in canonical order are its backward entries, then its
// own slots (every backward k is below every forward one): 4 bytes per bond end
// and 8 per node (bytesPerNode).
//
// Its evaluate-once pass (CsrSweep, below) is node-major: rows ly0 - ceil(m) ..
// ly1 - 1 are walked in padded-index order over the columns whose bonds reach
// the box, kBatch owners at a time. Each owner's bonds (its slots) are
// evaluated ONCE — y, the class, bondResponse, the break test — and what each
// end of a bond adds to its sums is kept: the owner's (fm, y as seen from it)
// for its own row, the partner's (fm, y as seen from the partner, the
// visitor's arithmetic: keepBatch says why even the sign of an exact zero
// agrees) in a ring of three planes (fm, yx, yy) keyed by owner·F + f. Then
// each owned node of the group that lies in the box sums its row in canonical
// k order: its backward entries from the ring (an entry's partner is the
// bond's owner, an earlier node: a lower row, or the same row further left, so
// it was evaluated already), then its own bonds. A broken or breaking bond is
// kept as fm = +0, y = (-0, -0): fma(+0, -0, acc) == acc for every acc, so
// every sum is a plain chain of fma in canonical order, bitwise the visitor's,
// which skips that bond. Breaks go to the BreakLog. The ring holds every key
// between the oldest still-needed owner (ceil(m) padded rows and ceil(m)
// columns back) and the newest, so key % ring size never collides.
// tests/test_stencil_fast.cpp checks it bit for bit against
// ForceAndDamageVisitor over traverse().
#pragma once
#include <algorithm>
#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <string_view>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "kernel/bond_physics.hpp"
#include "kernel/kernel_view.hpp"
#include "kernel/materials.hpp"
#include "kernel/per_thread.hpp"
#include "layouts/offset_major_sweep.hpp"
#include "layouts/sweep_plan.hpp"

namespace perigrain {

// Per-thread scratch of the CSR sweep: the ring's three planes (fm, yx, yy).
struct CsrSweepScratch {
  std::vector<double> ring;
};

class CsrLayout {
 public:
  static constexpr std::string_view kName = "csr";
  // Owners the sweep evaluates together, as the lanes of one vector loop, and
  // whose nodes' sums it then advances together (independent fma chains).
  static constexpr int kBatch = 4;

  // Stores the bonds that exist in the reference configuration (bondExists).
  explicit CsrLayout(const LayoutInputs& in);

  const Subdomain& subdomain() const { return sd_; }
  const HorizonStencil& horizon() const { return h_; }
  std::size_t slotCount() const { return fwd_.size(); }
  std::size_t slotOf(std::size_t owner, int f) const;
  double bytesPerNode() const;
  // The sweep's ring, in doubles per thread: three planes of a power of two at
  // least the keys owner·F + f from ceil(m) padded rows and ceil(m) columns back
  // (the oldest owner a backward entry names) to the newest owner, a batch beyond
  // the node being summed, plus the run a batch may write past the end. What the
  // memory estimate (harness/run/run_memory.cpp) counts too.
  static std::size_t ringKeys(int stride, int ghost, int forward) {
    return std::bit_ceil((static_cast<std::size_t>(ghost) * (stride + 1) + kBatch) * forward);
  }
  static std::size_t ringDoubles(int stride, int ghost, int forward) {
    return 3 * (ringKeys(stride, ghost, forward) + kBatch * SweepPlan::kMaxForward);
  }
  std::size_t ringDoubles() const { return ringDoubles(sd_.stride(), h_.ghostWidth(), h_.forwardCount()); }

  // A forward entry: the partner's padded index minus the owner's (24 bits,
  // signed) and the canonical offset k (8 bits).
  static std::uint32_t packEntry(std::ptrdiff_t delta, int k) {
    return (static_cast<std::uint32_t>(delta) << 8) | static_cast<std::uint32_t>(k);
  }
  static std::size_t partnerOf(std::size_t i, std::uint32_t e) {
    return static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + (static_cast<std::int32_t>(e) >> 8));
  }
  static int offsetOf(std::uint32_t e) { return static_cast<int>(e & 0xFFu); }
  // A backward entry of node i along canonical k: its partner (the bond's owner)
  // i + delta and k, as one integer delta·F + f, f = F-1-k the bond's forward
  // index at its owner: the bond's key owner·F + f is i·F plus the entry.
  std::int32_t backEntry(std::ptrdiff_t delta, int k) const {
    return static_cast<std::int32_t>(delta * h_.forwardCount() + h_.forwardIndex(k));
  }
  std::size_t backPartnerOf(std::size_t i, std::int32_t b) const {
    const int nf = h_.forwardCount();
    const std::ptrdiff_t key = static_cast<std::ptrdiff_t>(i) * nf + b;
    return static_cast<std::size_t>(key / nf);
  }
  int backOffsetOf(std::int32_t b) const {
    const int nf = h_.forwardCount(), f = ((b % nf) + nf) % nf;
    return nf - 1 - f;
  }

  template <class Visitor>
  void traverse(NodeBox box, Visitor& v) const {
    const int nf = h_.forwardCount();
    for (int ly = box.ly0; ly < box.ly1; ++ly)
      for (int lx = box.lx0; lx < box.lx1; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        const std::size_t row = static_cast<std::size_t>(ly) * sd_.nx + lx;
        for (std::uint32_t b = row_begin_[row]; b < row_begin_[row + 1]; ++b) {
          const std::size_t q = backPartnerOf(i, bwd_[b]);
          const int k = backOffsetOf(bwd_[b]);
          v.bond(i, q, k, slotOf(q, nf - 1 - k));
        }
        for (std::uint32_t p = owner_begin_[i]; p < owner_begin_[i + 1]; ++p) v.bond(i, partnerOf(i, fwd_[p]), offsetOf(fwd_[p]), p);
      }
  }

  // Evaluate-once pass (EvaluateOnceLayout, kernel/bond_layout.hpp).
  using SweepScratch = CsrSweepScratch;
  std::span<SweepScratch> sweepScratch(int threads) const { return scratch_.forThreads(threads); }
  void sweepForces(const KernelView& v, NodeBox box, SweepScratch& scratch, BreakLog& log) const;
  // With the time step's row hooks (FusedStepLayout, kernel/bond_layout.hpp): a
  // row's forces are final once its owners have been walked.
  template <class Hooks>
  void sweepForces(const KernelView& v, NodeBox box, SweepScratch& scratch, BreakLog& log, Hooks& hooks) const;

 private:
  friend class CsrSweep;

  // The batch loop's per-lane tables: entry t·F + f is offset f's constant.
  static constexpr int kMaxBatchForward = 64;  // the batch loop reads an owner's state bits as one word
  struct LaneTables {
    alignas(64) std::array<double, kMaxBatchForward * kBatch> xi_x, xi_y, len, inv_len;
  };

  Subdomain sd_;
  HorizonStencil h_;
  std::vector<std::uint32_t> owner_begin_;  // per padded node of rows -ghost .. ny - 1, + 1: its first slot
  std::vector<std::uint32_t> fwd_;          // per slot: the bond from its owner (packEntry)
  std::vector<std::uint32_t> row_begin_;    // per owned node (row-major over the owned box) + 1
  std::vector<std::int32_t> bwd_;           // the backward entries of the owned nodes' rows (backEntry)
  SweepPlan plan_;
  std::array<double, SweepPlan::kMaxForward> back_xi_x_{}, back_xi_y_{};  // xi of backward k = F-1-f, by f
  std::size_t ring_size_ = 0;  // ringKeys
  LaneTables lanes_;
  mutable PerThread<SweepScratch> scratch_;
};

static_assert(FusedStepLayout<CsrLayout>);

// One thread's CSR sweep over one box (the pass described above).
class CsrSweep {
 public:
  static constexpr int kBatch = CsrLayout::kBatch;

  CsrSweep(const CsrLayout& layout, const KernelView& v, NodeBox box, CsrSweepScratch& scratch, BreakLog& log)
      : c_(layout), plan_(layout.plan_), v_(v), box_(box), log_(log), F_(plan_.F) {
    // Three planes of ring_size_ + kBatch·F: a batch's keys are written as one
    // run, which may run past the end; the part past it is copied to the start.
    const std::size_t plane = layout.ringDoubles() / 3;
    if (scratch.ring.size() < 3 * plane) scratch.ring.resize(3 * plane);
    ring_fm_ = scratch.ring.data();
    ring_yx_ = ring_fm_ + plane;
    ring_yy_ = ring_yx_ + plane;
    ring_mask_ = layout.ring_size_ - 1;
    batch_ = F_ <= CsrLayout::kMaxBatchForward;
  }

  // Inlined (with the helpers below) into sweepForces, where the sweep object is
  // a local that nothing else sees: its members then stay in registers across
  // the loops.
  template <class Hooks>
  [[gnu::always_inline]] void run(Hooks& hooks) {
    const Subdomain& sd = c_.sd_;
    const int g = sd.ghost, reach = plan_.reach;
    const int c0 = std::max(box_.lx0 - reach, -g), c1 = std::min(box_.lx1 + reach, sd.nx + g);
    const std::uint32_t* owner_begin = c_.owner_begin_.data();
    const std::uint32_t all = static_cast<std::uint32_t>(kBatch * F_);
    for (int ly = std::max(box_.ly0 - reach, -g); ly < box_.ly1; ++ly) {
      const bool row_in_box = ly >= box_.ly0;
      hooks.rowsRead(ly + reach);  // the owners of row ly reach rows ly .. ly + reach
      for (int lx = c0; lx < c1; lx += kBatch) {
        const int nb = std::min(kBatch, c1 - lx);
        const std::size_t j = sd.index(lx, ly);
        if (batch_ && nb == kBatch && owner_begin[j + kBatch] - owner_begin[j] == all)
          evaluateBatch(j, lx, ly);
        else
          for (int t = 0; t < nb; ++t) evaluateOne(j + t, lx + t, ly, t);
        if (row_in_box) accumulateGroup(j, lx, ly, nb);
      }
      if (row_in_box) hooks.rowDone(ly, box_.lx0, box_.lx1);
    }
  }

 private:
  double kOf(int cls) const { return v_.k_of_class[cls]; }
  double s0Of(int cls) const { return v_.s0_of_class[cls]; }

  // The kept value of one end of a bond: fm, y if it adds to the sums, else
  // (+0, -0, -0), which fma leaves every sum unchanged with.
  static double keptFm(bool keep, double fm) { return keep ? fm : 0.0; }
  static double keptY(bool keep, double y) { return keep ? y : -0.0; }

  // kBatch consecutive owners j + t with all F bonds each (the interior; F <=
  // 64), lane u = t·F + f: their keys j·F + u are consecutive. Their partners'
  // fields gathered from their entries (entry f of an owner with F slots has
  // k = F + f), then the kBatch·F responses in one vectorised loop (keepBatch)
  // that writes both ends' values, the partners' straight into the ring; then
  // the break bookkeeping, if any broke.
  [[gnu::always_inline]] void evaluateBatch(std::size_t j, int lx, int ly) {
    const std::uint32_t p0 = c_.owner_begin_[j];
    const std::uint32_t* e = c_.fwd_.data() + p0;
    for (int t = 0; t < kBatch; ++t) {
      const std::size_t jt = j + t;
      const std::uint8_t phj = v_.phase[jt];
      const std::int32_t grj = v_.grain[jt];
      const double uxj = v_.ux[jt], uyj = v_.uy[jt];
      const std::uint64_t bits = stateBits(v_.state->words(), p0 + t * F_, F_);
      for (int f = 0; f < F_; ++f) {
        const int u = t * F_ + f;
        const std::size_t q = CsrLayout::partnerOf(jt, e[u]);
        gather_.dux[u] = v_.ux[q] - uxj;
        gather_.duy[u] = v_.uy[q] - uyj;
        gather_.cls[u] = static_cast<std::int64_t>(BondPhysics::classify(phj, grj, v_.phase[q], v_.grain[q]));
        gather_.intact[u] = static_cast<std::int64_t>((bits >> f) & 1u);
      }
    }
    const std::size_t base = (j * static_cast<std::size_t>(F_)) & ring_mask_;
    const CsrLayout::LaneTables& L = c_.lanes_;
    const std::int64_t broke =
        keepBatch(kBatch * F_, L.xi_x.data(), L.xi_y.data(), L.len.data(), L.inv_len.data(), gather_.dux.data(),
                  gather_.duy.data(), gather_.cls.data(), gather_.intact.data(), v_.k_of_class, v_.s0_of_class,
                  own_fm_.data(), own_yx_.data(), own_yy_.data(), ring_fm_ + base, ring_yx_ + base, ring_yy_ + base);
    if (base + kBatch * F_ > ring_mask_ + 1) unwrap(base, kBatch * F_);
    for (int t = 0; t < kBatch; ++t) own_n_[t] = F_;
    if (broke != 0) [[unlikely]]
      for (int u = 0; u < kBatch * F_; ++u) {
        const int t = u / F_, f = u % F_;
        const double yx = plan_.xi_x[f] + gather_.dux[u];
        const double yy = plan_.xi_y[f] + gather_.duy[u];
        const int cls = static_cast<int>(gather_.cls[u]);
        const BondResponse b = bondResponse(yx, yy, plan_.len[f], plan_.inv_len[f], kOf(cls));
        if (gather_.intact[u] != 0 && bondBreaks(b.s, s0Of(cls))) record(j + t, lx + t, ly, p0 + u, e[u]);
      }
  }

  // The n = kBatch·F bonds of a batch, lane u: what each end keeps (the owner's
  // into own, the partner's into the ring), k and s0 selected by the class
  // (kBondClassCount of them). The owner's y is deformedComponent's
  // xi + (u_q - u_j) with du = u_q - u_j; the partner's, xi' + (u_j - u_q) with
  // xi' its reference vector, is computed as (0 - xi) + -du: 0 - xi is xi' bit
  // for bit (the constructor checks it), and -du differs from u_j - u_q only
  // where u_j == u_q, as -0 against +0, which xi' + d does not see (xi' + ±0 ==
  // xi' for xi' != 0, and +0 for xi' == +0). Returns how many broke. One flat
  // loop with every operand indexed by u, restrict-qualified and not inlined
  // (which would lose that), so that gcc vectorises it as it is: no alias
  // checks, no lane permutations (gcc 12 vectorised a loop over f with the
  // owners inside it through permutations, wrongly: a lane took another's k).
  [[gnu::noinline]] static std::int64_t keepBatch(
      int n, const double* __restrict xi_x, const double* __restrict xi_y, const double* __restrict len,
      const double* __restrict inv_len, const double* __restrict dux, const double* __restrict duy,
      const std::int64_t* __restrict cls, const std::int64_t* __restrict intact, const double* k_of_class,
      const double* s0_of_class, double* __restrict own_fm, double* __restrict own_yx, double* __restrict own_yy, double* __restrict rfm,
      double* __restrict ryx, double* __restrict ryy) {
    std::int64_t broke = 0;
    const double k0 = k_of_class[0], k1 = k_of_class[1], k2 = k_of_class[2], k3 = k_of_class[3];
    const double s00 = s0_of_class[0], s01 = s0_of_class[1], s02 = s0_of_class[2], s03 = s0_of_class[3];
    for (int u = 0; u < n; ++u) {
      const double yx = xi_x[u] + dux[u];
      const double yy = xi_y[u] + duy[u];
      const std::int64_t c = cls[u];
      const double k = c == 0 ? k0 : c == 1 ? k1 : c == 2 ? k2 : k3;
      const double s0 = c == 0 ? s00 : c == 1 ? s01 : c == 2 ? s02 : s03;
      const BondResponse b = bondResponse(yx, yy, len[u], inv_len[u], k);
      const bool is_intact = intact[u] != 0;
      const bool breaks = is_intact & bondBreaks(b.s, s0);
      const bool keep = is_intact & !breaks;
      const double fm = keptFm(keep, b.fm);
      own_fm[u] = fm;
      own_yx[u] = keptY(keep, yx);
      own_yy[u] = keptY(keep, yy);
      rfm[u] = fm;
      ryx[u] = keptY(keep, (0.0 - xi_x[u]) + -dux[u]);
      ryy[u] = keptY(keep, (0.0 - xi_y[u]) + -duy[u]);
      broke += breaks;
    }
    return broke;
  }

  // Any other owner (lane t of its group): slot by slot, with each entry's own k.
  void evaluateOne(std::size_t j, int lx, int ly, int t) {
    const std::uint32_t p0 = c_.owner_begin_[j];
    const int n = static_cast<int>(c_.owner_begin_[j + 1] - p0);
    own_n_[t] = n;
    const double uxj = v_.ux[j], uyj = v_.uy[j];
    const std::uint32_t* e = c_.fwd_.data() + p0;
    for (int s = 0; s < n; ++s) {
      const std::size_t q = CsrLayout::partnerOf(j, e[s]);
      const int k = CsrLayout::offsetOf(e[s]), f = k - F_;
      const int cls = v_.classOf(j, q);
      const double yx = deformedComponent(v_.xi_x[k], uxj, v_.ux[q]);
      const double yy = deformedComponent(v_.xi_y[k], uyj, v_.uy[q]);
      const BondResponse b = bondResponse(yx, yy, v_.len[k], v_.inv_len[k], kOf(cls));
      const bool intact = v_.state->intact(p0 + s);
      const bool breaks = intact && bondBreaks(b.s, s0Of(cls));
      const bool keep = intact && !breaks;
      const int u = t * F_ + s;
      own_fm_[u] = keptFm(keep, b.fm);
      own_yx_[u] = keptY(keep, yx);
      own_yy_[u] = keptY(keep, yy);
      const std::size_t pos = (j * static_cast<std::size_t>(F_) + f) & ring_mask_;
      ring_fm_[pos] = own_fm_[u];
      ring_yx_[pos] = keptY(keep, deformedComponent(c_.back_xi_x_[f], v_.ux[q], uxj));
      ring_yy_[pos] = keptY(keep, deformedComponent(c_.back_xi_y_[f], v_.uy[q], uyj));
      if (breaks) [[unlikely]]
        record(j, lx, ly, p0 + s, e[s]);
    }
  }

  // The n keys a batch wrote past the ring's end belong at its start.
  void unwrap(std::size_t base, int n) {
    const std::size_t size = ring_mask_ + 1, past = base + n - size;
    std::memcpy(ring_fm_, ring_fm_ + size, past * sizeof(double));
    std::memcpy(ring_yx_, ring_yx_ + size, past * sizeof(double));
    std::memcpy(ring_yy_, ring_yy_ + size, past * sizeof(double));
  }

  // The bookkeeping of bond slot p (owner j at (lx, ly), entry e), found breaking.
  void record(std::size_t j, int lx, int ly, std::size_t p, std::uint32_t e) {
    const std::size_t q = CsrLayout::partnerOf(j, e);
    const int k = CsrLayout::offsetOf(e);
    const Subdomain& sd = c_.sd_;
    log_.record(j, q, p, v_.classOf(j, q), v_.shell[k], box_.contains(lx, ly),
                box_.contains(sd.localX(q), sd.localY(q)));
  }

  // The nodes of one group (nb owners from column lx of row ly, just evaluated)
  // that lie in the box, each summing its row in canonical order, each sum one
  // fma chain from +0.0: its backward entries (fm and y their owners kept for
  // this end, at key i·F + entry in the ring), then its own bonds. A group of
  // kBatch nodes of the box whose rows have the same number of backward entries
  // and of own bonds advances the kBatch chains together (they are independent:
  // the order within each is unchanged).
  [[gnu::always_inline]] void accumulateGroup(std::size_t j, int lx, int ly, int nb) {
    const auto rowOf = [&](int x) { return c_.row_begin_.data() + static_cast<std::size_t>(ly) * c_.sd_.nx + x; };
    if (nb == kBatch && lx >= box_.lx0 && lx + kBatch <= box_.lx1) {
      const std::uint32_t* rb = rowOf(lx);
      const std::uint32_t nback = rb[1] - rb[0];
      bool same = true;
      for (int t = 1; t < kBatch; ++t) same &= rb[t + 1] - rb[t] == nback && own_n_[t] == own_n_[0];
      if (same) {
        accumulateTogether(j, rb, nback);
        return;
      }
    }
    for (int t = 0; t < nb; ++t)
      if (lx + t >= box_.lx0 && lx + t < box_.lx1) accumulateOne(j + t, rowOf(lx + t), t);
  }

  std::size_t ringPos(std::size_t i, std::int32_t b) const {
    return (i * static_cast<std::size_t>(F_) + static_cast<std::size_t>(static_cast<std::ptrdiff_t>(b))) & ring_mask_;
  }

  void accumulateOne(std::size_t i, const std::uint32_t* rb, int t) {
    const std::int32_t* bwd = c_.bwd_.data();
    double sx = 0.0, sy = 0.0;
    for (std::uint32_t b = rb[0]; b < rb[1]; ++b) {
      const std::size_t pos = ringPos(i, bwd[b]);
      const double fm = ring_fm_[pos];
      sx = std::fma(fm, ring_yx_[pos], sx);
      sy = std::fma(fm, ring_yy_[pos], sy);
    }
    for (int s = 0; s < own_n_[t]; ++s) {
      const int u = t * F_ + s;
      sx = std::fma(own_fm_[u], own_yx_[u], sx);
      sy = std::fma(own_fm_[u], own_yy_[u], sy);
    }
    v_.fx[i] = sx;
    v_.fy[i] = sy;
  }

  [[gnu::always_inline]] void accumulateTogether(std::size_t j, const std::uint32_t* rb, std::uint32_t nback) {
    const std::int32_t* bwd = c_.bwd_.data();
    std::array<double, kBatch> sx{}, sy{};
    for (std::uint32_t b = 0; b < nback; ++b)
#pragma GCC unroll 4
      for (int t = 0; t < kBatch; ++t) {
        const std::size_t pos = ringPos(j + t, bwd[rb[t] + b]);
        const double fm = ring_fm_[pos];
        sx[t] = std::fma(fm, ring_yx_[pos], sx[t]);
        sy[t] = std::fma(fm, ring_yy_[pos], sy[t]);
      }
    for (int s = 0; s < own_n_[0]; ++s)
#pragma GCC unroll 4
      for (int t = 0; t < kBatch; ++t) {
        const int u = t * F_ + s;
        sx[t] = std::fma(own_fm_[u], own_yx_[u], sx[t]);
        sy[t] = std::fma(own_fm_[u], own_yy_[u], sy[t]);
      }
#pragma GCC unroll 4
    for (int t = 0; t < kBatch; ++t) {
      v_.fx[j + t] = sx[t];
      v_.fy[j + t] = sy[t];
    }
  }

  const CsrLayout& c_;
  const SweepPlan& plan_;
  const KernelView& v_;
  NodeBox box_;
  BreakLog& log_;
  int F_;
  bool batch_ = false;
  double* ring_fm_ = nullptr;
  double* ring_yx_ = nullptr;
  double* ring_yy_ = nullptr;
  std::size_t ring_mask_ = 0;
  // The owners of the current group, entry t·F + s for slot s of lane t: their
  // own ends (fm, y as seen from the owner), for their rows.
  static constexpr std::size_t kLanes = SweepPlan::kMaxForward * kBatch;
  alignas(64) std::array<double, kLanes> own_fm_, own_yx_, own_yy_;
  std::array<int, kBatch> own_n_{};
  // What evaluateBatch gathers per bond, lane t·F + f.
  struct Gather {
    alignas(64) std::array<double, kLanes> dux, duy;
    alignas(64) std::array<std::int64_t, kLanes> cls, intact;
  } gather_;
};

inline void CsrLayout::sweepForces(const KernelView& v, NodeBox box, SweepScratch& scratch, BreakLog& log) const {
  NoRowHooks none;
  sweepForces(v, box, scratch, log, none);
}

template <class Hooks>
void CsrLayout::sweepForces(const KernelView& v, NodeBox box, SweepScratch& scratch, BreakLog& log,
                            Hooks& hooks) const {
  if (!box.empty()) CsrSweep(*this, v, box, scratch, log).run(hooks);
}

}  // namespace perigrain
