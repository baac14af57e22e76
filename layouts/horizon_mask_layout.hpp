// HorizonMaskLayout: one bitmask per node over the fixed forward offsets (bit f
// set = the bond to x + xi_f exists and is intact); no per-bond index or
// reference vector is stored. A node reads its own mask for its forward bonds
// and its partner's mask for the backward ones, so each bond's bit is stored
// once and both ends always agree on it. The mask IS the BondState: slot =
// owner·W + f with W = forward offsets rounded up to a power of two bits.
// The force pass takes the offset-major evaluate-once sweep of
// kernel/stencil_sweep.hpp (it reads bit f of consecutive owners' masks);
// traverse() is the generic path the tests compare it with.
#pragma once
#include <algorithm>
#include <bit>
#include <cstddef>
#include <string_view>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "kernel/stencil_sweep.hpp"

namespace perigrain {

class HorizonMaskLayout {
 public:
  static constexpr std::string_view kName = "mask";

  HorizonMaskLayout(const Subdomain& sd, const HorizonStencil& h)
      : sd_(sd), h_(h), width_(std::bit_ceil(static_cast<unsigned>(std::max(8, h.forwardCount())))) {
    for (int k = 0; k < h.size(); ++k) delta_.push_back(sd.delta(h.offset(k)));
  }

  const Subdomain& subdomain() const { return sd_; }
  const HorizonStencil& horizon() const { return h_; }
  std::size_t slotCount() const { return sd_.paddedSize() * width_; }
  std::size_t slotOf(std::size_t owner, int f) const { return owner * width_ + f; }
  double bytesPerNode() const { return width_ / 8.0; }
  int maskBits() const { return static_cast<int>(width_); }
  // Offset-major sweep capability (kernel/stencil_sweep.hpp): slotOf(owner, f) ==
  // forwardSlotBase(f) + owner·sweepOwnerStride(). The sweep reads bit f of
  // consecutive owners' masks and evaluates each bond once, like the stencil.
  static constexpr bool kOffsetMajorSweep = true;
  std::size_t forwardSlotBase(int f) const { return static_cast<std::size_t>(f); }
  std::size_t sweepOwnerStride() const { return width_; }

  template <class Visitor>
  void traverse(NodeBox box, Visitor& v) const {
    const int nk = h_.size(), nf = h_.forwardCount();
    for (int ly = box.ly0; ly < box.ly1; ++ly)
      for (int lx = box.lx0; lx < box.lx1; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        for (int k = 0; k < nk; ++k) {
          const std::size_t j = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + delta_[k]);
          const bool forward = k >= nf;
          const int f = forward ? k - nf : nf - 1 - k;
          v.bond(i, j, k, (forward ? i : j) * width_ + f);
        }
      }
  }

 private:
  Subdomain sd_;
  HorizonStencil h_;
  std::size_t width_;
  std::vector<std::ptrdiff_t> delta_;
};

static_assert(BondLayout<HorizonMaskLayout>);
static_assert(OffsetMajorSweepLayout<HorizonMaskLayout>);

}  // namespace perigrain
