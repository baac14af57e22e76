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
  const int nf = h.forwardCount();
  // An entry keeps its partner as a 24-bit signed delta and k in 8 bits; slots
  // and entries are counted in 32 bits.
  const std::ptrdiff_t max_delta = static_cast<std::ptrdiff_t>(h.ghostWidth()) * (sd.stride() + 1);
  const double max_entries = static_cast<double>(sd.paddedSize()) * h.size();
  if (max_delta >= (std::ptrdiff_t{1} << 23) || h.size() > 255 || max_entries >= 4294967295.0)
    throw std::invalid_argument("CsrLayout: subdomain too large for its 32-bit entries");
  const auto same = [](double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); };
  for (int f = 0; f < nf; ++f) {
    back_xi_x_[f] = h.xiX(nf - 1 - f);
    back_xi_y_[f] = h.xiY(nf - 1 - f);
    // The batch loop takes the partner's reference vector as 0 - xi.
    if (!same(back_xi_x_[f], 0.0 - plan_.xi_x[f]) || !same(back_xi_y_[f], 0.0 - plan_.xi_y[f]))
      throw std::logic_error("CsrLayout: a backward reference vector is not 0 - its forward one");
  }
  if (nf <= kMaxBatchForward)
    for (int t = 0; t < kBatch; ++t)
      for (int f = 0; f < nf; ++f) {
        const int u = t * nf + f;
        lanes_.xi_x[u] = plan_.xi_x[f];
        lanes_.xi_y[u] = plan_.xi_y[f];
        lanes_.len[u] = plan_.len[f];
        lanes_.inv_len[u] = plan_.inv_len[f];
      }
  ring_size_ = ringKeys(sd.stride(), h.ghostWidth(), nf);
  // The forward half: the bonds (owner, f) that touch an owned node, in (owner, f) order.
  owner_begin_.reserve(static_cast<std::size_t>(sd.ny + sd.ghost) * sd.stride() + 1);
  owner_begin_.push_back(0);
  for (int ly = -sd.ghost; ly < sd.ny; ++ly)
    for (int lx = -sd.ghost; lx < sd.nx + sd.ghost; ++lx) {
      const std::size_t owner = sd.index(lx, ly);
      for (int f = 0; f < nf; ++f) {
        const int k = h.canonicalOfForward(f);
        const Offset& o = h.offset(k);
        const int jx = lx + o.ox, jy = ly + o.oy;
        const bool owner_owned = lx >= 0 && lx < sd.nx && ly >= 0;
        const bool partner_owned = jx >= 0 && jx < sd.nx && jy >= 0 && jy < sd.ny;
        if (!owner_owned && !partner_owned) continue;
        if (!bondExists(sd, h, nodes, notch, owner, k)) continue;
        fwd_.push_back(packEntry(sd.delta(o), k));
      }
      owner_begin_.push_back(static_cast<std::uint32_t>(fwd_.size()));
    }
  // The backward half of the owned nodes' rows, k increasing.
  row_begin_.reserve(sd.ownedCount() + 1);
  row_begin_.push_back(0);
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      for (int k = 0; k < nf; ++k) {
        if (h.isForward(k)) throw std::logic_error("CsrLayout: canonical order without its backward half first");
        if (!bondExists(sd, h, nodes, notch, i, k)) continue;
        const std::ptrdiff_t d = sd.delta(h.offset(k));
        const std::size_t owner = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + d);
        if (slotOf(owner, h.forwardIndex(k)) == kNoSlot) throw std::logic_error("CsrLayout: bond without a slot");
        bwd_.push_back(backEntry(d, k));
      }
      row_begin_.push_back(static_cast<std::uint32_t>(bwd_.size()));
    }
}

std::size_t CsrLayout::slotOf(std::size_t owner, int f) const {
  if (owner + 1 >= owner_begin_.size() || f < 0 || f >= h_.forwardCount()) return kNoSlot;
  const std::uint32_t p0 = owner_begin_[owner], p1 = owner_begin_[owner + 1];
  const int k = h_.canonicalOfForward(f);
  // An owner's entries are in increasing k: all F of them, or a search.
  if (p1 - p0 == static_cast<std::uint32_t>(h_.forwardCount())) return p0 + static_cast<std::size_t>(f);
  for (std::uint32_t p = p0; p < p1; ++p) {
    const int kp = offsetOf(fwd_[p]);
    if (kp == k) return p;
    if (kp > k) break;
  }
  return kNoSlot;
}

double CsrLayout::bytesPerNode() const {
  // The four arrays, and the bond state's bit per slot.
  const double bytes = (owner_begin_.size() + fwd_.size() + row_begin_.size() + bwd_.size()) * sizeof(std::uint32_t) +
                       fwd_.size() / 8.0;
  return bytes / static_cast<double>(sd_.ownedCount());
}

}  // namespace perigrain
