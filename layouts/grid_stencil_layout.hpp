// GridStencilLayout: structure-of-arrays node fields, bonds visited as sweeps
// over the fixed offsets of the regular grid, bond state in one bit array per
// forward offset (slot = f·N + owner): a sweep over offset k reads a contiguous
// run of state bits. The force pass is the offset-major evaluate-once sweep
// (OffsetMajorSweepPass, layouts/offset_major_sweep.hpp) over RowBits below;
// traverse() is the generic path.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "layouts/offset_major_sweep.hpp"

namespace perigrain {

class GridStencilLayout : public OffsetMajorSweepPass<GridStencilLayout> {
 public:
  static constexpr std::string_view kName = "stencil";

  // Only the subdomain and the horizon matter: every potential bond has a slot.
  explicit GridStencilLayout(const LayoutInputs& in)
      : OffsetMajorSweepPass(in.subdomain, in.horizon), sd_(in.subdomain), h_(in.horizon), n_(sd_.paddedSize()) {
    for (int k = 0; k < h_.size(); ++k) {
      const std::ptrdiff_t d = sd_.delta(h_.offset(k));
      delta_.push_back(d);
      // Forward: the visiting node owns the bond; backward: the partner does.
      slot_shift_.push_back(static_cast<std::ptrdiff_t>(h_.forwardIndex(k) * n_) + (h_.isForward(k) ? 0 : d));
    }
  }

  const Subdomain& subdomain() const { return sd_; }
  const HorizonStencil& horizon() const { return h_; }
  std::size_t slotCount() const { return n_ * h_.forwardCount(); }
  std::size_t slotOf(std::size_t owner, int f) const { return f * n_ + owner; }
  double bytesPerNode() const { return h_.forwardCount() / 8.0; }  // state bits only; no per-bond data

  // Row by row; inside a row, offset by offset over the row's nodes: each node
  // still receives its bonds in increasing k.
  template <class Visitor>
  void traverse(NodeBox box, Visitor& v) const {
    const int nk = h_.size();
    for (int ly = box.ly0; ly < box.ly1; ++ly) {
      const std::size_t row = sd_.index(0, ly);
      for (int k = 0; k < nk; ++k) {
        const std::ptrdiff_t d = delta_[k], shift = slot_shift_[k];
        for (int lx = box.lx0; lx < box.lx1; ++lx) {
          const std::size_t i = row + lx;
          v.bond(i, static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + d), k,
                 static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + shift));
        }
      }
    }
  }

  // The state bits of a row of owners along f: one contiguous run of the bit array.
  class RowBits {
   public:
    RowBits(const std::uint64_t* words, std::size_t n, int forward) : words_(words), n_(n), forward_(forward) {}
    std::size_t slot(int f, std::size_t owner) const { return static_cast<std::size_t>(f) * n_ + owner; }
    void startRow(std::size_t /*jrow*/, int /*n*/) {}
    // The next row's bits, one stretch of n bits per forward offset in F places
    // of the bit array (F·N bits, ~0.9 MB at 700 x 700), are requested while this
    // row's loops run, since the sweep's segmentation reads them on its critical
    // path (its profile peaks at those loads: 13-15% of the pass at 700 x 700; the
    // prefetch's own gain was within the noise of a loaded machine,
    // docs/performance.md).
    void prefetchRow(std::size_t jrow, int n) const {
      constexpr unsigned kBitsPerLineShift = 9;  // 512 bits per 64-byte line
      for (int f = 0; f < forward_; ++f) {
        const std::size_t first = slot(f, jrow) >> kBitsPerLineShift, last = slot(f, jrow + n - 1) >> kBitsPerLineShift;
        for (std::size_t line = first; line <= last; ++line) __builtin_prefetch(words_ + 8 * line, 0, 2);
      }
    }
    std::uint64_t bits(int f, std::size_t j0, int n, int /*block*/) const { return stateBits(words_, slot(f, j0), n); }

   private:
    const std::uint64_t* words_;
    std::size_t n_;
    int forward_;
  };
  RowBits rowBits(const BondState& state) const { return {state.words(), n_, h_.forwardCount()}; }

 private:
  Subdomain sd_;
  HorizonStencil h_;
  std::size_t n_;
  std::vector<std::ptrdiff_t> delta_, slot_shift_;
};

static_assert(OffsetMajorLayout<GridStencilLayout> && FusedStepLayout<GridStencilLayout>);

}  // namespace perigrain
