// The evaluate-once force-and-damage sweep of the offset-major layouts
// (GridStencilLayout, HorizonMaskLayout: only where a bond's state bit lives
// differs, and each layout reads its bits through its RowStateBits,
// kernel/bond_layout.hpp): each bond is evaluated ONCE, at its owner (backward
// end) j along forward offset f; its partner p = j + xi_f reuses the bond's fm
// and its y, negated. Bitwise identical to ForceAndDamageVisitor
// (reference-notes, "What a throw-away kernel probe showed";
// tests/test_stencil_fast.cpp checks it bit for bit):
//  - the visitor's y at p, xi(-f) + (u_j - u_p), is -(xi_f + (u_p - u_j)), the
//    owner's y negated (deformedComponent, kernel/bond_physics.hpp), up to the
//    sign of an exact zero; so r (squares), s, the class (classify is
//    symmetric), the break decision and fm (bondResponse) are the same bits
//    at both ends;
//  - every node accumulates fx = fma(fm, yx, fx) (and fy) over its 2F offsets in
//    increasing canonical k from +0.0, as the visitor does; a bond that is absent,
//    broken or breaking is stored as fm = +0 and SKIPPED (sweptBond,
//    kernel/kernel_view.hpp), and an intact bond with fm == ±0 is skipped too,
//    which is exact: fm == ±0 implies a finite y, and fma(±0, y, acc) == acc for
//    every acc != -0 (acc starts at +0.0 and a sum that starts at +0 never
//    becomes -0). The same argument makes the sign of a zero y component
//    irrelevant. (Not covered: a NaN displacement of a node with intact bonds
//    gives NaN forces on both paths, possibly with another sign or payload.)
//  - all arithmetic is the pure functions of kernel/bond_physics.hpp, built with
//    -ffp-contract=off and no fast-math, so vectorising the loops (correctly
//    rounded sqrt and divide in every lane) does not change a bit.
//
// Schedule, per box (a thread's row block; boxes wider than kStencilStripWidth
// are cut into column strips): rows are swept bottom-up from ceil(m) rows below
// the box (recomputed, never written); while row ly's forward bonds are
// evaluated (divider-bound), row ly-1 accumulates two of its 2F offsets per
// forward offset (ALU/load-bound), reading fm and y of earlier rows from a ring
// that keeps oy_f + 2 rows of forward offset f (what the partners still read).
// The box alone decides what is computed and written, never the order in which
// a node sums its bonds, so the result does not depend on the thread count or
// the strip width. A row and forward offset whose classes change only a few
// times is cut into runs of one class (one classify call on the inputs all their
// bonds have); any other takes a class per bond (one vectorised classify loop,
// selects in the loop), so that it stays one loop. Both are cut again into
// segments whose bonds are all intact, or not: each takes a lean loop variant
// (LoopKind).
//
// Damage bookkeeping is BreakLog::record (kernel/kernel_view.hpp) at the one
// evaluation: each end that lies in the box counts the bond; the slot is
// recorded (and counted) by the owner's visit if j is in the box, or recorded
// only if the partner is in the box and j is not owned by the subdomain.
#pragma once
#include <algorithm>
#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "kernel/bond_physics.hpp"
#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"
#include "kernel/kernel_view.hpp"
#include "kernel/materials.hpp"
#include "kernel/per_thread.hpp"
#include "layouts/sweep_plan.hpp"

namespace perigrain {

// A run of owners [begin, end) (relative to the box's first column) of one row
// and forward offset of the sweep whose bonds take one loop variant.
struct StencilSweepSegment {
  int begin, end;
  int cls;  // the class of all its bonds, or -1: per bond (StencilSweepScratch::cls)
  bool all_intact;
};

// Per-thread scratch of the sweep, owned by the layout (kernel/per_thread.hpp).
struct StencilSweepScratch {
  std::vector<double> ring;                // fm, yx, yy of the forward bonds of the last oy_f + 2 rows per f
  std::vector<std::int32_t> changes;       // where (phase, grain) changes along the next ceil(m)+1 rows
  std::vector<std::uint64_t> intact;       // per owner of a row: bond intact (where not all are)
  std::vector<std::int32_t> cls;           // per owner of a row: bond class (where not one for all)
  std::vector<StencilSweepSegment> segs;   // the segments of a row
  std::vector<std::int32_t> cuts;          // where runs of one class start along a row
};

// Boxes wider than kStencilStripWidth are cut into column strips, which bounds
// the scratch; narrower strips cost more than the ring's L2 misses save
// (measured at 1400 columns: one strip 0.87, 720-wide 0.97, 360-wide 1.20 ns
// per directed bond), so the strips are wide.
inline constexpr int kStencilStripWidth = 4096;
inline constexpr int kStateBlock = 64;  // owners per 64-bit window of state bits
// The 64-owner blocks of one strip's row (+ 1: a row of owners may start mid-word).
inline constexpr int kMaxStripBlocks = kStencilStripWidth / kStateBlock + 1;

// The state bits of slots [p, p + n), n <= 64, in bits 0..n-1 (higher bits are
// garbage); reads only words that hold one of those slots.
inline std::uint64_t stateBits(const std::uint64_t* words, std::size_t p, int n) {
  const std::size_t w = p >> 6;
  const unsigned sh = static_cast<unsigned>(p & 63);
  std::uint64_t x = words[w] >> sh;
  if (sh != 0 && sh + static_cast<unsigned>(n) > 64) x |= words[w + 1] << (64 - sh);
  return x;
}

namespace detail {

// Lane masks of a nibble of state bits: kNibbleLanes[b][i] = bit i of b.
inline constexpr auto kNibbleLanes = [] {
  std::array<std::array<std::uint64_t, 4>, 16> t{};
  for (unsigned b = 0; b < 16; ++b)
    for (unsigned i = 0; i < 4; ++i) t[b][i] = (b >> i) & 1u;
  return t;
}();

// What one inner loop of the sweep does over a run of owners, fixed at compile
// time so that each variant is a lean vectorised loop.
struct LoopKind {
  bool evaluate = false;    // evaluates the forward bonds j -> j + xi_f of row ly...
  bool one_class = false;   //   ...which all have one class (else a class per bond)...
  bool three_classes = false;  //   ...and inter-grain bonds have the interface's k and s0
  bool all_intact = false;  //   ...which are all intact (else an intact bit per bond)
  bool accumulate = false;  // sums k = 2f, 2f + 1 into the nodes of row ly - 1...
  int negated = 0;          //   ...the first `negated` of the two reading y negated (backward k)
  bool first = false;       //   ...starting each sum at +0.0 (f == 0)
};
inline constexpr LoopKind evaluating(bool one_class, bool all_intact, bool three_classes = false) {
  return {.evaluate = true, .one_class = one_class, .three_classes = three_classes, .all_intact = all_intact};
}
inline constexpr LoopKind summing(LoopKind kind, int negated, bool first) {
  kind.accumulate = true;
  kind.negated = negated;
  kind.first = first;
  return kind;
}

template <RowStateBits Bits, class Hooks>
class OffsetMajorSweep {
 public:
  OffsetMajorSweep(const KernelView& v, const SweepPlan& plan, Bits& bits, NodeBox box,
                   StencilSweepScratch& scratch, BreakLog& log, Hooks& hooks)
      : v_(v), plan_(plan), sd_(*v.subdomain), bits_(bits), box_(box), log_(log), hooks_(hooks) {
    F_ = plan.F;
    reach_ = plan.reach;
    col0_ = box.lx0 - reach_;
    width_ = (box.lx1 - box.lx0) + 2 * reach_;
    base_row_ = box.ly0 - reach_;
    // Forward index f keeps oy_f + 2 rows: row ly (being written), ly - 1 (its
    // forward k) and ly - 1 - oy_f (the partners' backward k); the rows between
    // are still read by the partners of later rows. A ring of reach + 2 rows for
    // every f would hold rows nobody reads (F = 14: 70 rows instead of 46, 1.19
    // MB instead of 0.78 MB at 700 columns, no longer inside a 1 MiB L2).
    std::size_t ring_size = 0;
    for (int f = 0; f < F_; ++f) {
      ring_depth_[f] = plan.oy[f] + 2;
      ring_off_[f] = ring_size;
      ring_size += static_cast<std::size_t>(ring_depth_[f]) * 3 * width_;
    }
    const std::size_t cols = static_cast<std::size_t>(box.lx1 - box.lx0) + 4;  // + 4: whole nibbles
    ring_ = grown(scratch.ring, ring_size);
    changes_ = grown(scratch.changes, static_cast<std::size_t>(reach_ + 1) * (width_ + 1));
    intact_ = grown(scratch.intact, cols);
    cls_ = grown(scratch.cls, cols);
    segs_ = grown(scratch.segs, cols);
    cuts_ = grown(scratch.cuts, cols);
    // Inter-grain bonds take the interface's values unless overridden
    // (kernel/materials.hpp): then the per-bond loops select among three
    // constants, one select less per constant (BM_ForceAndDamage<GridStencilLayout,
    // Grains>/n:700, one thread, under load: 0.86 against 0.98 ns per bond).
    const auto same = [](double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); };
    inter_grain_as_interface_ = same(v.k_of_class[3], v.k_of_class[2]) && same(v.s0_of_class[3], v.s0_of_class[2]);
  }

  void run() {
    for (int r = base_row_; r < base_row_ + reach_; ++r) computeChanges(r);
    for (int ly = base_row_; ly < box_.ly1; ++ly) {
      computeChanges(ly + reach_);  // rows ly .. ly + reach hold the partners of row ly
      hooks_.rowsRead(ly + reach_);
      edges(ly);
      if (ly - 1 >= box_.ly0) {
        row<true, true>(ly);
        hooks_.rowDone(ly - 1, box_.lx0, box_.lx1);
      } else {
        row<true, false>(ly);
      }
    }
    row<false, true>(box_.ly1);  // accumulates the last row
    hooks_.rowDone(box_.ly1 - 1, box_.lx0, box_.lx1);
  }

 private:
  using Segment = StencilSweepSegment;
  // A row and offset with at most this many class cuts, all kStateBlock apart,
  // takes one loop per run; any other takes a class per bond over the whole row
  // in one loop. Runs of grain-scale length cost more than the selects: each loop
  // ends in a scalar remainder (homogeneous rows cut into runs of 16, 19, 32
  // owners: 0.82, 0.98, 0.71 against 0.65 ns per bond uncut, under load).
  static constexpr int kMaxSparseCuts = 4;

  template <class T>
  static T* grown(std::vector<T>& v, std::size_t n) {
    if (v.size() < n) v.resize(n);
    return v.data();
  }

  // The ring entry of owner row ly, forward index f: fm, then yx, then yy, each
  // indexed by the owner's column.
  double* ringRow(int ly, int f) {
    return ring_ + ring_off_[f] + static_cast<std::size_t>((ly - base_row_) % ring_depth_[f]) * 3 * width_ - col0_;
  }
  // Where (phase, grain) changes along row r, columns [col0_, col0_ + width_):
  // list[0] = count, then the sorted columns c with key(c) != key(c + 1). Found
  // by a vectorised compare per 64 columns and a scalar look only where
  // something changes.
  std::int32_t* changes(int r) {
    return changes_ + static_cast<std::size_t>((r - base_row_) % (reach_ + 1)) * (width_ + 1);
  }
  void computeChanges(int r) {
    std::int32_t* list = changes(r);
    std::int32_t count = 0;
    const std::size_t row = sd_.index(col0_, r);
    const std::uint8_t* ph = v_.phase + row;
    const std::int32_t* gr = v_.grain + row;
    for (int b = 0; b < width_ - 1; b += kStateBlock) {
      const int e = std::min(b + kStateBlock, width_ - 1);
      std::uint8_t dp = 0;
      std::int32_t dg = 0;
      for (int t = b; t < e; ++t) dp |= ph[t] ^ ph[t + 1];
      for (int t = b; t < e; ++t) dg |= gr[t] ^ gr[t + 1];
      if ((dp | dg) == 0) continue;
      for (int t = b; t < e; ++t)
        if (ph[t] != ph[t + 1] || gr[t] != gr[t + 1]) list[1 + count++] = col0_ + t;
    }
    list[0] = count;
  }

  // One bond j -> j + xi_f: the visitor's arithmetic, in order.
  struct Eval {
    double fm, yx, yy;
    bool breaks;
    int cls;
  };
  Eval evaluate(int f, std::size_t j) const {
    const std::size_t q = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(j) + plan_.delta[f]);
    const double yx = deformedComponent(plan_.xi_x[f], v_.ux[j], v_.ux[q]);
    const double yy = deformedComponent(plan_.xi_y[f], v_.uy[j], v_.uy[q]);
    const int cls = v_.classOf(j, q);
    const BondResponse b = bondResponse(yx, yy, plan_.len[f], plan_.inv_len[f], v_.k_of_class[cls]);
    const SweptBond kept = sweptBond(b, v_.s0_of_class[cls], v_.state->intact(bits_.slot(f, j)));
    return {kept.fm, yx, yy, kept.breaks, cls};
  }

  // The breaking bond of owner (jx, jy) along f, at each end in the box.
  void recordBreak(int f, int jx, int jy, int cls) {
    const std::size_t j = sd_.index(jx, jy);
    const int px = jx + plan_.ox[f], py = jy + plan_.oy[f];
    log_.record(j, sd_.index(px, py), bits_.slot(f, j), cls, plan_.shell[f], box_.contains(jx, jy),
                box_.contains(px, py));
  }

  // Scalar: the bonds of row ly whose owner lies left or right of the box and
  // whose partner is in it (owner columns [lx0 - ox, lx0) for ox > 0,
  // [lx1, lx1 - ox) for ox < 0).
  void edges(int ly) {
    for (int f = 0; f < F_; ++f) {
      const int ox = plan_.ox[f];
      if (ox == 0) continue;
      const int a = ox > 0 ? box_.lx0 - ox : box_.lx1, b = ox > 0 ? box_.lx0 : box_.lx1 - ox;
      double* out = ringRow(ly, f);
      for (int c = a; c < b; ++c) {
        const Eval e = evaluate(f, sd_.index(c, ly));
        if (e.breaks) [[unlikely]]
          recordBreak(f, c, ly, e.cls);
        out[c] = e.fm;
        out[c + width_] = e.yx;
        out[c + 2 * width_] = e.yy;
      }
    }
  }

  // What one inner loop reads and writes, columns [c, c + m) of the box.
  struct Step {
    // evaluate: bonds j -> j + xi_f of row ly
    const double* ux = nullptr;
    const double* uy = nullptr;
    std::ptrdiff_t d = 0;
    double xx = 0, xy = 0, l0 = 0, il0 = 0, kc = 0, s0c = 0;
    double* out = nullptr;  // fm; yx at + width_, yy at + 2 width_
    const std::uint64_t* intact = nullptr;  // per owner: 1 if the bond is intact (unless all are)
    const std::int32_t* cls = nullptr;      // per owner: the bond's class (unless all share one)
    // accumulate: canonical k = 2f, 2f + 1 of row ly - 1
    double* fx = nullptr;
    double* fy = nullptr;
    const double* src[2] = {nullptr, nullptr};
  };

  // One row step over the box's columns: the forward bonds of row ly
  // (kEvaluate) and the full canonical accumulation of row ly - 1 (kAccumulate),
  // two offsets k = 2f, 2f + 1 per forward offset f, so that the accumulation
  // issues while the divider works on the bonds.
  template <bool kEvaluate, bool kAccumulate>
  void row(int ly) {
    const int n = box_.lx1 - box_.lx0;
    const std::size_t jrow = kEvaluate ? sd_.index(box_.lx0, ly) : 0;
    if constexpr (kEvaluate) {
      bits_.startRow(jrow, n);
      if (ly + 1 < box_.ly1) bits_.prefetchRow(sd_.index(box_.lx0, ly + 1), n);
    }
    for (int f = 0; f < F_; ++f) {
      const Step base = rowStep<kEvaluate, kAccumulate>(ly, f);
      const int negs = (2 * f < F_) + (2 * f + 1 < F_);  // backward offsets (k < F) read the owner's y, negated
      if constexpr (kEvaluate)
        evaluateRow<kAccumulate>(base, ly, f, jrow, n, negs);
      else
        loopOver<LoopKind{}, true>(base, n, negs, f == 0);
    }
  }

  template <bool kEvaluate, bool kAccumulate>
  Step rowStep(int ly, int f) {
    Step st{};
    const int c0 = box_.lx0;
    if constexpr (kEvaluate) {
      const std::size_t jrow = sd_.index(c0, ly);
      st.ux = v_.ux + jrow;
      st.uy = v_.uy + jrow;
      st.d = plan_.delta[f];
      st.xx = plan_.xi_x[f];
      st.xy = plan_.xi_y[f];
      st.l0 = plan_.len[f];
      st.il0 = plan_.inv_len[f];
      st.out = ringRow(ly, f) + c0;
    }
    if constexpr (kAccumulate) {
      const std::size_t irow = sd_.index(c0, ly - 1);
      st.fx = v_.fx + irow;
      st.fy = v_.fy + irow;
      for (int h = 0; h < 2; ++h) {
        const int k = 2 * f + h;
        st.src[h] = ringRow(ly - 1 + plan_.src_dy[k], plan_.src_f[k]) + c0 + plan_.src_dx[k];
      }
    }
    return st;
  }

  // Cut the row into segments whose bonds all have one class (their owners share
  // one (phase, grain) and so do their partners: classify is called once, on the
  // inputs every bond of the segment has) and are all intact or not; blocks where
  // (phase, grain) changes too often keep a per-bond class.
  template <bool kAccumulate>
  void evaluateRow(const Step& base, int ly, int f, std::size_t jrow, int n, int negs) {
    const int nseg = segment(ly, f, jrow, n);
    for (int g = 0; g < nseg; ++g) {
      const Segment& sg = segs_[g];
      const int w = sg.begin, m = sg.end - sg.begin;
      Step st = base;
      st.ux += w;
      st.uy += w;
      st.out += w;
      st.intact = intact_ + w;
      st.cls = cls_ + w;
      if constexpr (kAccumulate) {
        st.fx += w;
        st.fy += w;
        st.src[0] += w;
        st.src[1] += w;
      }
      std::uint64_t any_break;
      if (sg.cls >= 0) {
        st.kc = v_.k_of_class[sg.cls];
        st.s0c = v_.s0_of_class[sg.cls];
        any_break = sg.all_intact ? loopOver<evaluating(true, true), kAccumulate>(st, m, negs, f == 0)
                                  : loopOver<evaluating(true, false), kAccumulate>(st, m, negs, f == 0);
      } else {
        if (inter_grain_as_interface_)
          any_break = sg.all_intact ? loopOver<evaluating(false, true, true), kAccumulate>(st, m, negs, f == 0)
                                    : loopOver<evaluating(false, false, true), kAccumulate>(st, m, negs, f == 0);
        else
          any_break = sg.all_intact ? loopOver<evaluating(false, true), kAccumulate>(st, m, negs, f == 0)
                                    : loopOver<evaluating(false, false), kAccumulate>(st, m, negs, f == 0);
      }
      if (any_break) [[unlikely]]
        recordBreaks(f, ly, jrow, w, m);
    }
  }

  // Rare: the breaking bonds of owners jrow + [w, w + m), found again with the
  // same scalar arithmetic.
  void recordBreaks(int f, int ly, std::size_t jrow, int w, int m) {
    for (int t = w; t < w + m; ++t) {
      const Eval e = evaluate(f, jrow + t);
      if (e.breaks) recordBreak(f, box_.lx0 + t, ly, e.cls);
    }
  }

  // Fills segs_ for row ly, forward index f (owners jrow + [0, n)) and returns
  // their number; also intact_ (lanes of blocks with a broken or absent bond)
  // and cls_ (rows with per-bond classes).
  int segment(int ly, int f, std::size_t jrow, int n) {
    nseg_ = 0;
    // Few, far apart cuts (a homogeneous row: none, or one where the partners
    // leave the grid): one class per run and the state bits a word at a time;
    // only blocks with a broken or absent bond expand their lanes. Two rows with
    // more than 2·kMaxSparseCuts changes of (phase, grain) between them (their
    // box columns and the reach either side) are taken per bond without merging
    // their cuts: exact either way, and the merge is the costlier part then.
    bool sparse = changes(ly)[0] + changes(ly + plan_.oy[f])[0] <= 2 * kMaxSparseCuts;
    const int ncut = sparse ? classCuts(ly, f, n) : 0;
    sparse = sparse && ncut <= kMaxSparseCuts;
    for (int c = 1; c < ncut && sparse; ++c) sparse = cuts_[c] - cuts_[c - 1] >= kStateBlock;
    if (sparse)
      segmentSparse(f, jrow, n, ncut);
    else
      segmentPerBond(f, jrow, n);
    return nseg_;
  }

  // Owner columns (relative to the box's first column) where a run of one class
  // can start: after a change of (phase, grain) along the owners' row (list entry
  // c: key(c) != key(c + 1), a run starts at c + 1) or along the partners' row (at
  // c + 1 - ox). Merged from the two sorted lists into cuts_, cuts_[count] = n.
  int classCuts(int ly, int f, int n) {
    const int c0 = box_.lx0, ox = plan_.ox[f];
    const std::int32_t* oj = changes(ly);
    const std::int32_t* ej = oj + 1 + oj[0];
    oj = std::lower_bound(oj + 1, ej, c0);
    const std::int32_t* op = changes(ly + plan_.oy[f]);
    const std::int32_t* ep = op + 1 + op[0];
    op = std::lower_bound(op + 1, ep, c0 + ox);
    int ncut = 0;
    for (;;) {
      const int a = oj != ej && *oj < c0 + n - 1 ? *oj + 1 - c0 : n;
      const int b = op != ep && *op < c0 + ox + n - 1 ? *op + 1 - ox - c0 : n;
      if (a == n && b == n) break;
      const int c = std::min(a, b);
      if (ncut == 0 || cuts_[ncut - 1] != c) cuts_[ncut++] = c;
      if (a == c) ++oj;
      if (b == c) ++op;
    }
    cuts_[ncut] = n;  // sentinel
    return ncut;
  }

  void append(int begin, int end, int cls, bool all_intact) {
    if (nseg_ > 0 && segs_[nseg_ - 1].cls == cls && segs_[nseg_ - 1].all_intact == all_intact)
      segs_[nseg_ - 1].end = end;
    else
      segs_[nseg_++] = {begin, end, cls, all_intact};
  }

  // The state bits of one 64-owner block of the row (owners from column w, m of them).
  struct BlockBits {
    std::uint64_t bits;
    int w, m;
    bool expanded = false;
  };
  // Are the bonds of owners [w + a, w + e) all intact? If not, the block's lanes
  // go to intact_ (once per block).
  bool allIntact(BlockBits& block, int a, int e) {
    const std::uint64_t want = (e - a == 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << (e - a)) - 1) << a;
    if ((block.bits & want) == want) return true;
    if (!block.expanded) {
      for (int t = 0; t < block.m; t += 4)
        std::memcpy(intact_ + block.w + t, kNibbleLanes[(block.bits >> t) & 15u].data(), 32);
      block.expanded = true;
    }
    return false;
  }
  BlockBits blockBits(int f, std::size_t jrow, int w, int n) const {
    const int m = std::min(kStateBlock, n - w);
    return {bits_.bits(f, jrow + w, m, w / kStateBlock), w, m};
  }

  void segmentSparse(int f, std::size_t jrow, int n, int ncut) {
    for (int c = 0, a = 0; c <= ncut; ++c) {
      const int b = cuts_[c];  // cuts_[ncut] == n
      if (b <= a) continue;
      const int cls = v_.classOf(jrow + a, partnerOf(jrow + a, f));
      for (int w = a - a % kStateBlock; w < b; w += kStateBlock) {
        const int lo = std::max(a, w), hi = std::min(b, w + kStateBlock);
        BlockBits block = blockBits(f, jrow, w, n);
        append(lo, hi, cls, allIntact(block, lo - w, hi - w));
      }
      a = b;
    }
  }

  // Classes that change often along the row: a class per bond for the whole row
  // (one vectorised classify loop), so that the row stays one loop (as many
  // segments as intact / not-intact stretches).
  void segmentPerBond(int f, std::size_t jrow, int n) {
    classifyEach(jrow, plan_.delta[f], n, cls_);
    for (int w = 0; w < n; w += kStateBlock) {
      BlockBits block = blockBits(f, jrow, w, n);
      append(w, w + block.m, -1, allIntact(block, 0, block.m));
    }
  }

  std::size_t partnerOf(std::size_t j, int f) const {
    return static_cast<std::size_t>(static_cast<std::ptrdiff_t>(j) + plan_.delta[f]);
  }
  // classify for the m bonds of owners j0 + [0, m) along delta d (vectorised).
  void classifyEach(std::size_t j0, std::ptrdiff_t d, int m, std::int32_t* cls) const {
    const std::uint8_t* phj = v_.phase + j0;
    const std::int32_t* grj = v_.grain + j0;
    for (int t = 0; t < m; ++t)
      cls[t] = static_cast<std::int32_t>(BondPhysics::classify(phj[t], grj[t], phj[t + d], grj[t + d]));
  }

  // loopOver and loop are always inlined: with the per-bond variants gcc
  // otherwise leaves some loops out of line (and the one-class loop slower,
  // 0.69 against 0.63 ns per bond on the homogeneous sample, under load).
  // The loop variant for the accumulation's sign pattern: negs = how many of
  // k = 2f, 2f + 1 are backward; f == 0 (negs == 2) starts each node's sums at
  // +0.0, as the visitor's zeroed fx.
  template <LoopKind kKind, bool kAccumulate>
  [[gnu::always_inline]] std::uint64_t loopOver(const Step& st, int m, int negs, bool first) {
    if constexpr (!kAccumulate) {
      return loop<kKind>(st, m);
    } else {
      if (negs == 2) return first ? loop<summing(kKind, 2, true)>(st, m) : loop<summing(kKind, 2, false)>(st, m);
      if (negs == 1) return loop<summing(kKind, 1, false)>(st, m);
      return loop<summing(kKind, 0, false)>(st, m);
    }
  }

  template <LoopKind kKind>
  [[gnu::always_inline]] std::uint64_t loop(const Step& st, int m) {
    static_assert(kBondClassCount == 4, "the class -> (k, s0) selects below list every class");
    const double k0 = v_.k_of_class[0], k1 = v_.k_of_class[1], k2 = v_.k_of_class[2], k3 = v_.k_of_class[3];
    const double q0 = v_.s0_of_class[0], q1 = v_.s0_of_class[1], q2 = v_.s0_of_class[2], q3 = v_.s0_of_class[3];
    const std::uint64_t* intact = st.intact;
    const std::int32_t* cls = st.cls;
    const double* ux = st.ux;
    const double* uy = st.uy;
    const std::ptrdiff_t d = st.d;
    double* outm = st.out;
    double* outx = kKind.evaluate ? st.out + width_ : nullptr;
    double* outy = kKind.evaluate ? st.out + 2 * width_ : nullptr;
    double* fx = st.fx;
    double* fy = st.fy;
    const double* am = st.src[0];
    const double* axv = kKind.accumulate ? am + width_ : nullptr;
    const double* ayv = kKind.accumulate ? am + 2 * width_ : nullptr;
    const double* bm = st.src[1];
    const double* bxv = kKind.accumulate ? bm + width_ : nullptr;
    const double* byv = kKind.accumulate ? bm + 2 * width_ : nullptr;
    constexpr bool kNegA = kKind.negated >= 1, kNegB = kKind.negated >= 2;
    std::uint64_t any_break = 0;
#pragma GCC ivdep
    for (int t = 0; t < m; ++t) {
      if constexpr (kKind.evaluate) {
        const double yx = deformedComponent(st.xx, ux[t], ux[t + d]);
        const double yy = deformedComponent(st.xy, uy[t], uy[t + d]);
        double kc = st.kc, s0c = st.s0c;
        if constexpr (!kKind.one_class) {  // k_of_class[c], s0_of_class[c], as selects on c's two bits
          const std::int32_t c = cls[t];
          const bool b0 = (c & 1) != 0, b1 = (c & 2) != 0;
          if constexpr (kKind.three_classes) {  // classes 2 and 3 share their constants: one select less
            kc = b1 ? k2 : (b0 ? k1 : k0);
            s0c = b1 ? q2 : (b0 ? q1 : q0);
          } else {
            kc = b1 ? (b0 ? k3 : k2) : (b0 ? k1 : k0);
            s0c = b1 ? (b0 ? q3 : q2) : (b0 ? q1 : q0);
          }
        }
        const BondResponse b = bondResponse(yx, yy, st.l0, st.il0, kc);
        // sweptBond as bitwise masks, not short-circuit: the (possibly trapping)
        // compare then runs unconditionally and gcc if-converts the loop.
        const std::uint64_t in = kKind.all_intact ? 1 : intact[t];
        const std::uint64_t breaks = bondBreaks(b.s, s0c) ? in : 0;
        outm[t] = (in ^ breaks) != 0 ? b.fm : 0.0;  // intact and not breaking
        outx[t] = yx;
        outy[t] = yy;
        any_break |= breaks;
      }
      if constexpr (kKind.accumulate) {
        double sx = kKind.first ? 0.0 : fx[t], sy = kKind.first ? 0.0 : fy[t];
        const double fa = am[t];
        const double yxa = kNegA ? -axv[t] : axv[t], yya = kNegA ? -ayv[t] : ayv[t];
        sx = fa != 0.0 ? std::fma(fa, yxa, sx) : sx;
        sy = fa != 0.0 ? std::fma(fa, yya, sy) : sy;
        const double fb = bm[t];
        const double yxb = kNegB ? -bxv[t] : bxv[t], yyb = kNegB ? -byv[t] : byv[t];
        sx = fb != 0.0 ? std::fma(fb, yxb, sx) : sx;
        sy = fb != 0.0 ? std::fma(fb, yyb, sy) : sy;
        fx[t] = sx;
        fy[t] = sy;
      }
    }
    return any_break;
  }

  const KernelView& v_;
  const SweepPlan& plan_;
  const Subdomain& sd_;
  Bits& bits_;
  NodeBox box_;
  BreakLog& log_;
  Hooks& hooks_;
  int F_ = 0, reach_ = 0, col0_ = 0, width_ = 0, base_row_ = 0, nseg_ = 0;
  bool inter_grain_as_interface_ = false;
  std::array<int, SweepPlan::kMaxForward> ring_depth_{};
  std::array<std::size_t, SweepPlan::kMaxForward> ring_off_{};
  double* ring_ = nullptr;
  std::int32_t* changes_ = nullptr;
  std::uint64_t* intact_ = nullptr;
  std::int32_t* cls_ = nullptr;
  Segment* segs_ = nullptr;
  std::int32_t* cuts_ = nullptr;
};

}  // namespace detail

// Forces and damage of the nodes of `box` (one thread's share of a pass), by the
// sweep above, reading the state bits through `bits`; boxes wider than
// kStencilStripWidth are cut into column strips.
template <RowStateBits Bits, class Hooks>
void offsetMajorSweepForces(const KernelView& v, const SweepPlan& plan, Bits& bits, NodeBox box,
                            StencilSweepScratch& scratch, BreakLog& log, Hooks& hooks) {
  if (box.empty()) return;
  const int width = box.lx1 - box.lx0;
  const int strips = (width + kStencilStripWidth - 1) / kStencilStripWidth;
  for (int s = 0; s < strips; ++s) {
    NodeBox b = box;
    b.lx0 = box.lx0 + static_cast<int>(static_cast<long>(width) * s / strips);
    b.lx1 = box.lx0 + static_cast<int>(static_cast<long>(width) * (s + 1) / strips);
    detail::OffsetMajorSweep<Bits, Hooks>(v, plan, bits, b, scratch, log, hooks).run();
  }
}

// The evaluate-once pass (EvaluateOnceLayout, kernel/bond_layout.hpp) of an
// offset-major layout L: the sweep above over L's RowBits (L::rowBits(state)),
// with the plan of L's offsets and L's per-thread scratch.
template <class L>
class OffsetMajorSweepPass {
 public:
  using SweepScratch = StencilSweepScratch;
  std::span<SweepScratch> sweepScratch(int threads) const { return scratch_.forThreads(threads); }
  void sweepForces(const KernelView& v, NodeBox box, SweepScratch& scratch, BreakLog& log) const {
    NoRowHooks none;
    sweepForces(v, box, scratch, log, none);
  }
  // With the time step's row hooks (FusedStepLayout, kernel/bond_layout.hpp).
  template <class Hooks>
  void sweepForces(const KernelView& v, NodeBox box, SweepScratch& scratch, BreakLog& log, Hooks& hooks) const {
    auto bits = static_cast<const L&>(*this).rowBits(*v.state);
    offsetMajorSweepForces(v, plan_, bits, box, scratch, log, hooks);
  }

 protected:
  OffsetMajorSweepPass(const Subdomain& sd, const HorizonStencil& h) : plan_(sd, h) {}

 private:
  SweepPlan plan_;
  mutable PerThread<SweepScratch> scratch_;
};

}  // namespace perigrain
