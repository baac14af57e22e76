#include "layouts/csr_layout.hpp"

#include <algorithm>
#include <bit>
#include <limits>
#include <stdexcept>

namespace perigrain {

CsrLayout::CsrLayout(const LayoutInputs& in) : sd_(in.subdomain), h_(in.horizon), plan_(sd_, h_) {
  const Subdomain& sd = sd_;
  const HorizonStencil& h = h_;
  const NodeFields& nodes = in.nodes;
  const Notch& notch = in.notch;
  if (sd.paddedSize() >= std::numeric_limits<std::uint32_t>::max() / 2 || h.size() > 255)
    throw std::invalid_argument("CsrLayout: subdomain too large for 32-bit indices");
  const int nf = h.forwardCount();
  // The sweep's ring: the slots of the owners from ceil(m) + 1 padded rows back to the newest.
  const std::size_t span = (static_cast<std::size_t>(h.ghostWidth() + 1) * sd.stride() + 1) * nf + nf;
  ring_size_ = std::bit_ceil(span);
  // Pass 1: the bonds (owner, f) that touch an owned node, in key order.
  for (int ly = -sd.ghost; ly < sd.ny; ++ly)
    for (int lx = -sd.ghost; lx < sd.nx + sd.ghost; ++lx) {
      const std::size_t owner = sd.index(lx, ly);
      for (int f = 0; f < nf; ++f) {
        const Offset& o = h.offset(h.canonicalOfForward(f));
        const int jx = lx + o.ox, jy = ly + o.oy;
        const bool owner_owned = lx >= 0 && lx < sd.nx && ly >= 0;
        const bool partner_owned = jx >= 0 && jx < sd.nx && jy >= 0 && jy < sd.ny;
        if (!owner_owned && !partner_owned) continue;
        if (!bondExists(sd, h, nodes, notch, owner, h.canonicalOfForward(f))) continue;
        slot_keys_.push_back(static_cast<std::uint64_t>(owner) * nf + f);
      }
    }
  // Keys were generated in increasing (owner, f) order already.
  // Pass 2: rows of the owned nodes, entries in canonical k order.
  row_begin_.reserve(sd.ownedCount() + 1);
  row_begin_.push_back(0);
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      for (int k = 0; k < h.size(); ++k) {
        if (!bondExists(sd, h, nodes, notch, i, k)) continue;
        const std::size_t j = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + sd.delta(h.offset(k)));
        const int f = h.forwardIndex(k);
        const std::size_t slot = slotOf(h.isForward(k) ? i : j, f);
        if (slot == kNoSlot) throw std::logic_error("CsrLayout: bond without a slot");
        partner_.push_back(static_cast<std::uint32_t>(j));
        offset_.push_back(static_cast<std::uint8_t>(k));
        slot_.push_back(static_cast<std::uint32_t>(slot));
      }
      row_begin_.push_back(static_cast<std::uint32_t>(partner_.size()));
    }
}

std::size_t CsrLayout::slotOf(std::size_t owner, int f) const {
  const std::uint64_t key = static_cast<std::uint64_t>(owner) * h_.forwardCount() + f;
  auto it = std::lower_bound(slot_keys_.begin(), slot_keys_.end(), key);
  if (it == slot_keys_.end() || *it != key) return kNoSlot;
  return static_cast<std::size_t>(it - slot_keys_.begin());
}

double CsrLayout::bytesPerNode() const {
  const double bytes = row_begin_.size() * sizeof(std::uint32_t) +
                       partner_.size() * (sizeof(std::uint32_t) + sizeof(std::uint8_t) + sizeof(std::uint32_t)) +
                       slot_keys_.size() * sizeof(std::uint64_t) + slot_keys_.size() / 8.0;
  return bytes / static_cast<double>(sd_.ownedCount());
}

}  // namespace perigrain
