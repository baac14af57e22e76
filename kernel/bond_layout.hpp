// What the force-and-damage kernel needs from a bond-storage layout.
//
// A layout decides only WHERE bonds live and HOW they are traversed; the
// physics of a bond (kernel/bond_physics.hpp) and the bond state
// (kernel/bond_state.hpp) are the same for every layout. The contract:
//  - traverse(box, visitor) calls visitor.bond(i, j, k, slot) for every
//    potential bond of every owned node i in `box`, where j is the padded index
//    of the partner, k the canonical offset index and slot the bond's slot in
//    the BondState. Each node's bonds are visited in increasing k (node-major
//    layouts visit node after node; offset-major layouts sweep offset after
//    offset over a row), so every node sums its bonds in the same order in
//    every layout — the invariant behind bitwise-identical forces.
//  - A bond has ONE slot, shared by its two directed visits (from i and from j).
//    slotOf(owner, f) names the slot of the bond owned by `owner` (its backward
//    end) at forward index f, or kNoSlot where the layout stores no such bond.
//  - Only the nodes of `box` are written (by the visitor); traversals of disjoint
//    boxes may run concurrently.
#pragma once
#include <concepts>
#include <cstddef>
#include <limits>
#include <string_view>

#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"

namespace perigrain {

inline constexpr std::size_t kNoSlot = std::numeric_limits<std::size_t>::max();

// A box of owned nodes, local coordinates, half-open.
struct NodeBox {
  int lx0 = 0, lx1 = 0, ly0 = 0, ly1 = 0;
  static NodeBox owned(const Subdomain& sd) { return {0, sd.nx, 0, sd.ny}; }
  bool empty() const { return lx0 >= lx1 || ly0 >= ly1; }
};

// The smallest visitor a layout must accept (used to check the concept).
struct BondVisitorArchetype {
  void bond(std::size_t /*i*/, std::size_t /*j*/, int /*k*/, std::size_t /*slot*/) {}
};

template <class L>
concept BondLayout = requires(const L& layout, std::size_t node, int f, NodeBox box, BondVisitorArchetype& visitor) {
  { L::kName } -> std::convertible_to<std::string_view>;
  { layout.subdomain() } -> std::same_as<const Subdomain&>;
  { layout.horizon() } -> std::same_as<const HorizonStencil&>;
  { layout.slotCount() } -> std::convertible_to<std::size_t>;
  { layout.slotOf(node, f) } -> std::convertible_to<std::size_t>;
  { layout.bytesPerNode() } -> std::convertible_to<double>;  // the layout's own storage per owned node
  layout.traverse(box, visitor);
};

}  // namespace perigrain
