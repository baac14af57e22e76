// Are the two grips still connected through intact bonds? Union-find over the
// layout's own traversal (one more visitor of the same bonds).
#pragma once
#include <numeric>
#include <vector>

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

}  // namespace perigrain
