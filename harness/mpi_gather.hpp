// Global questions answered from owned blocks gathered on rank 0: the grip
// connectivity test and the state checksum, both over the global grid in global
// index order, so their answers do not depend on the rank count.
#pragma once
#include <cstdint>
#include <vector>

#include "harness/connectivity.hpp"
#include "harness/mpi_comm.hpp"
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

// Grips connected through intact bonds? Every bond is owned by exactly one owned
// node of one rank (its backward end) and that rank's bit is the bond's state:
// rank 0 unions the global graph from the gathered bits and broadcasts the verdict.
template <BondLayout L>
bool gripsConnectedGlobal(const L& layout, const NodeFields& nodes, const BondState& state, DomainComm& comm) {
  const HorizonStencil& h = layout.horizon();
  const int w = forwardWordCount(h), nf = h.forwardCount();
  const std::vector<std::uint64_t> words = gatherOwned(comm, forwardBitWords(layout, state), w);
  const std::vector<std::uint8_t> constraint = gatherOwned(comm, nodes.constraint);
  std::uint8_t connected = 0;
  if (comm.rank() == 0) {
    const int nx = comm.decomposition().nx_global, ny = comm.decomposition().ny_global;
    const std::size_t n = static_cast<std::size_t>(nx) * ny;
    UnionFind uf(n);
    for (int gy = 0; gy < ny; ++gy)
      for (int gx = 0; gx < nx; ++gx) {
        const std::size_t g = static_cast<std::size_t>(gy) * nx + gx;
        for (int f = 0; f < nf; ++f) {
          if (!((words[g * w + f / 64] >> (f & 63)) & 1)) continue;
          const Offset& o = h.offset(h.canonicalOfForward(f));
          uf.unite(g, static_cast<std::size_t>(gy + o.oy) * nx + (gx + o.ox));
        }
      }
    std::vector<char> bottom_root(n, 0);
    for (std::size_t g = 0; g < n; ++g)
      if (constraint[g] == kGripBottom) bottom_root[uf.find(g)] = 1;
    for (std::size_t g = 0; g < n && !connected; ++g)
      if (constraint[g] == kGripTop && bottom_root[uf.find(g)]) connected = 1;
  }
  comm.broadcast(&connected, 1);
  return connected != 0;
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
