// state_checksum: a 64-bit hash over the final physics state in GLOBAL order,
// equal whenever the physics is identical, whatever the layout, thread count
// or (once gathered) rank count: n(x), the intact bit of every bond owned by
// every node (absent bonds hash as broken), and the displacement bits.
#pragma once
#include <cstdint>
#include <cstring>

#include "kernel/bond_layout.hpp"
#include "kernel/bond_state.hpp"
#include "kernel/grid.hpp"

namespace perigrain {

class Fnv1a64 {
 public:
  void add(const void* data, std::size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < n; ++i) h_ = (h_ ^ p[i]) * 0x100000001b3ULL;
  }
  template <class T>
  void addValue(const T& v) {
    add(&v, sizeof(T));
  }
  std::uint64_t value() const { return h_; }

 private:
  std::uint64_t h_ = 0xcbf29ce484222325ULL;
};

// Hash of the owned nodes of one subdomain, in its row-major order (for the
// whole grid in one subdomain that is the global order).
template <BondLayout L>
std::uint64_t stateChecksum(const L& layout, const NodeFields& nodes, const BondState& state) {
  const Subdomain& sd = layout.subdomain();
  const int nf = layout.horizon().forwardCount();
  Fnv1a64 h;
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      h.addValue(nodes.damage[i]);
      std::uint64_t bits = 0;
      for (int f = 0; f < nf; ++f) {
        const std::size_t slot = layout.slotOf(i, f);
        if (slot != kNoSlot && state.intact(slot)) bits |= std::uint64_t{1} << (f & 63);
        if ((f & 63) == 63 || f == nf - 1) {
          h.addValue(bits);
          bits = 0;
        }
      }
      h.addValue(nodes.ux[i]);
      h.addValue(nodes.uy[i]);
    }
  return h.value();
}

}  // namespace perigrain
