// Owned blocks gathered on rank 0 in global index order: the forward-bond bits
// and the state checksum, so the answers do not depend on the rank count.
#pragma once
#include <cstdint>
#include <vector>

#include "harness/parallel/mpi_comm.hpp"
#include "kernel/bond_layout.hpp"
#include "kernel/bond_state.hpp"
#include "kernel/checksum.hpp"

namespace perigrain {

// Words of forward-bond bits per node: bit (f & 63) of word f / 64 set when the
// bond (node, f) is intact (absent bonds read as broken), as in stateChecksum.
inline int forwardWordCount(const HorizonStencil& h) { return (h.forwardCount() + 63) / 64; }

template <BondLayout L>
std::vector<std::uint64_t> forwardBitWords(const L& layout, const BondState& state) {
  const Subdomain& sd = layout.subdomain();
  const int nf = layout.horizon().forwardCount(), w = forwardWordCount(layout.horizon());
  std::vector<std::uint64_t> words(sd.paddedSize() * w, 0);
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      for (int f = 0; f < nf; ++f) {
        const std::size_t slot = layout.slotOf(i, f);
        if (slot != kNoSlot && state.intact(slot)) words[i * w + f / 64] |= std::uint64_t{1} << (f & 63);
      }
    }
  return words;
}

// stateChecksum (kernel/checksum.hpp) of the global state: the same byte stream
// (per node in global row-major order: n(x), the forward-bond words, ux, uy),
// hashed on rank 0 from the gathered blocks and broadcast.
template <BondLayout L>
std::uint64_t globalStateChecksum(const L& layout, const NodeFields& nodes, const BondState& state, DomainComm& comm) {
  const int w = forwardWordCount(layout.horizon());
  const std::vector<std::uint64_t> words = gatherOwned(comm, forwardBitWords(layout, state), w);
  const std::vector<std::uint16_t> damage = gatherOwned(comm, nodes.damage);
  const std::vector<double> ux = gatherOwned(comm, nodes.ux), uy = gatherOwned(comm, nodes.uy);
  std::uint64_t value = 0;
  if (comm.rank() == 0) {
    Fnv1a64 hash;
    for (std::size_t g = 0; g < damage.size(); ++g) {
      hash.addValue(damage[g]);
      for (int q = 0; q < w; ++q) hash.addValue(words[g * w + q]);
      hash.addValue(ux[g]);
      hash.addValue(uy[g]);
    }
    value = hash.value();
  }
  comm.broadcast(&value, sizeof value);
  return value;
}

}  // namespace perigrain
