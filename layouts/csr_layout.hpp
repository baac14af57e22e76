// CsrLayout: compressed sparse rows of explicit neighbours, as an irregular
// point set would need. Row i lists the bonds of owned node i that exist in
// B0, sorted by canonical offset k: partner index, k (which stands for the
// reference vector and its length: an irregular cloud would store xi here) and
// the bond's slot. Slots number the bonds (not the directed entries) compactly,
// in order of (owner, forward index); both entries of a bond carry the same slot.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "kernel/bond_layout.hpp"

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
