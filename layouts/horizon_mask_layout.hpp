// HorizonMaskLayout: one bitmask per node over the fixed forward offsets (bit f
// set = the bond to x + xi_f exists and is intact); no per-bond index or
// reference vector is stored. A node reads its own mask for its forward bonds
// and its partner's mask for the backward ones, so each bond's bit is stored
// once and both ends always agree on it. The mask IS the BondState: slot =
// owner·W + f with W = forward offsets rounded up to a power of two bits.
// The force pass takes the offset-major evaluate-once sweep
// (OffsetMajorSweepPass, layouts/offset_major_sweep.hpp), which reads bit f of
// consecutive owners' masks through RowBits below; traverse() is the generic
// path the tests compare it with.
#pragma once
#include <algorithm>
#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "layouts/offset_major_sweep.hpp"

namespace perigrain {

class HorizonMaskLayout : public OffsetMajorSweepPass<HorizonMaskLayout> {
 public:
  static constexpr std::string_view kName = "mask";
  static constexpr int kMinMaskBits = 8;

  // Only the subdomain and the horizon matter: every potential bond has a bit.
  explicit HorizonMaskLayout(const LayoutInputs& in)
      : OffsetMajorSweepPass(in.subdomain, in.horizon), sd_(in.subdomain), h_(in.horizon),
        width_(std::bit_ceil(static_cast<unsigned>(std::max(kMinMaskBits, h_.forwardCount())))) {
    for (int k = 0; k < h_.size(); ++k) delta_.push_back(sd_.delta(h_.offset(k)));
  }

  const Subdomain& subdomain() const { return sd_; }
  const HorizonStencil& horizon() const { return h_; }
  std::size_t slotCount() const { return sd_.paddedSize() * width_; }
  std::size_t slotOf(std::size_t owner, int f) const { return owner * width_ + f; }
  double bytesPerNode() const { return width_ / 8.0; }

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

  // Bit f of the W-bit masks of a row of consecutive owners. Once per row the
  // masks of each 64 owners are ANDed (their first 64 bits): where bit f
  // survives, the block is all intact along f without a bit extraction per
  // owner, row and offset.
  class RowBits {
   public:
    static constexpr int kWordBits = 64;
    RowBits(const std::uint64_t* words, std::size_t width) : words_(words), W_(width) {}
    std::size_t slot(int f, std::size_t owner) const { return owner * W_ + static_cast<std::size_t>(f); }
    void startRow(std::size_t jrow, int n) {
      const std::uint64_t lane = W_ >= kWordBits ? ~std::uint64_t{0} : (std::uint64_t{1} << W_) - 1;
      for (int w = 0, b = 0; w < n; w += kStateBlock, ++b) {
        const int m = std::min(kStateBlock, n - w);
        std::uint64_t a = ~std::uint64_t{0};
        for (int t = 0; t < m; ++t) {
          const std::size_t s = slot(0, jrow + w + t);
          a &= (words_[s >> 6] >> (s & 63)) & lane;
        }
        block_and_[b] = a;
      }
    }
    void prefetchRow(std::size_t /*jrow*/, int /*n*/) const {}
    std::uint64_t bits(int f, std::size_t j0, int n, int block) const {
      if (f < kWordBits && ((block_and_[block] >> f) & 1u)) return ~std::uint64_t{0};
      return maskBits(f, j0, n);
    }

   private:
    // Bit f of the masks of owners j0 + [0, n), a word (64/W owners, or one owner
    // for masks wider than a word) at a time.
    std::uint64_t maskBits(int f, std::size_t j0, int n) const {
      const std::size_t per = std::max<std::size_t>(1, kWordBits / W_);
      std::uint64_t x = 0;
      for (int t = 0; t < n;) {
        const std::size_t j = j0 + t, s = slot(f, j);
        const std::uint64_t word = words_[s >> 6] >> (s & 63);  // bit f of owner j in bit 0
        const int take = std::min<int>(n - t, static_cast<int>(per - (j % per)));
        for (int o = 0; o < take; ++o) x |= ((word >> (o * W_)) & 1u) << (t + o);
        t += take;
      }
      return x;
    }

    const std::uint64_t* words_;
    std::size_t W_;
    std::array<std::uint64_t, kMaxStripBlocks> block_and_{};
  };
  RowBits rowBits(const BondState& state) const { return {state.words(), width_}; }

 private:
  Subdomain sd_;
  HorizonStencil h_;
  std::size_t width_;
  std::vector<std::ptrdiff_t> delta_;
};

static_assert(OffsetMajorLayout<HorizonMaskLayout> && FusedStepLayout<HorizonMaskLayout>);

}  // namespace perigrain
