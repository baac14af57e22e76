// GridStencilLayout: structure-of-arrays node fields, bonds visited as sweeps
// over the fixed offsets of the regular grid, bond state in one bit array per
// forward offset (slot = f·N + owner): a sweep over offset k reads a contiguous
// run of state bits.
#pragma once
#include <cstddef>
#include <string_view>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "kernel/stencil_sweep.hpp"

namespace perigrain {

class GridStencilLayout {
 public:
  static constexpr std::string_view kName = "stencil";

  GridStencilLayout(const Subdomain& sd, const HorizonStencil& h) : sd_(sd), h_(h), n_(sd.paddedSize()) {
    for (int k = 0; k < h.size(); ++k) {
      const std::ptrdiff_t d = sd.delta(h.offset(k));
      delta_.push_back(d);
      // Forward: the visiting node owns the bond; backward: the partner does.
      slot_shift_.push_back(static_cast<std::ptrdiff_t>(h.forwardIndex(k) * n_) + (h.isForward(k) ? 0 : d));
    }
  }

  const Subdomain& subdomain() const { return sd_; }
  const HorizonStencil& horizon() const { return h_; }
  std::size_t slotCount() const { return n_ * h_.forwardCount(); }
  std::size_t slotOf(std::size_t owner, int f) const { return f * n_ + owner; }
  // Offset-major sweep capability (kernel/stencil_sweep.hpp): slotOf(owner, f) ==
  // forwardSlotBase(f) + owner, contiguous along a row.
  static constexpr bool kOffsetMajorSweep = true;
  std::size_t forwardSlotBase(int f) const { return f * n_; }
  std::size_t sweepOwnerStride() const { return 1; }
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

 private:
  Subdomain sd_;
  HorizonStencil h_;
  std::size_t n_;
  std::vector<std::ptrdiff_t> delta_, slot_shift_;
};

static_assert(BondLayout<GridStencilLayout>);
static_assert(OffsetMajorSweepLayout<GridStencilLayout>);

}  // namespace perigrain
