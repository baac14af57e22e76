// Are the two grips still connected through intact bonds? Union-find over the
// layout's own traversal (one more visitor of the same bonds), or, on several
// ranks, over the global graph gathered on rank 0.
#pragma once
#include <numeric>
#include <vector>

#include "harness/parallel/gather.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "kernel/bond_layout.hpp"
#include "kernel/bond_state.hpp"
#include "kernel/grid.hpp"

namespace perigrain {

class UnionFind {
 public:
  explicit UnionFind(std::size_t n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), std::size_t{0}); }
  std::size_t find(std::size_t a) {
    while (parent_[a] != a) a = parent_[a] = parent_[parent_[a]];
    return a;
  }
  void unite(std::size_t a, std::size_t b) {
    a = find(a);
    b = find(b);
    if (a != b) parent_[std::max(a, b)] = std::min(a, b);
  }

 private:
  std::vector<std::size_t> parent_;
};

template <BondLayout L>
bool gripsConnected(const L& layout, const NodeFields& nodes, const BondState& state) {
  const Subdomain& sd = layout.subdomain();
  UnionFind uf(sd.paddedSize());
  struct Visitor {
    const BondState* state;
    UnionFind* uf;
    void bond(std::size_t i, std::size_t j, int, std::size_t slot) {
      if (state->intact(slot)) uf->unite(i, j);
    }
  } v{&state, &uf};
  layout.traverse(NodeBox::owned(sd), v);
  std::vector<char> bottom_root(sd.paddedSize(), 0);
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      if (nodes.constraint[i] == kGripBottom) bottom_root[uf.find(i)] = 1;
    }
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      if (nodes.constraint[i] == kGripTop && bottom_root[uf.find(i)]) return true;
    }
  return false;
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

}  // namespace perigrain
