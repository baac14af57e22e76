// What the kernel needs from a bond-storage layout: the concepts, their
// contracts, and the archetypes (the least a type must offer to model each).
//
// A layout decides only WHERE bonds live and HOW they are traversed; the
// physics of a bond (kernel/bond_physics.hpp), the bond state
// (kernel/bond_state.hpp) and the break bookkeeping (kernel/kernel_view.hpp)
// are the same for every layout. Every layout is built from LayoutInputs
// (layouts/layout_registry.hpp names them).
#pragma once
#include <concepts>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <string_view>

#include "kernel/bond_physics.hpp"
#include "kernel/bond_state.hpp"
#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"
#include "kernel/kernel_view.hpp"

namespace perigrain {

inline constexpr std::size_t kNoSlot = std::numeric_limits<std::size_t>::max();

// A box of owned nodes, local coordinates, half-open.
struct NodeBox {
  int lx0 = 0, lx1 = 0, ly0 = 0, ly1 = 0;
  static NodeBox owned(const Subdomain& sd) { return {0, sd.nx, 0, sd.ny}; }
  bool empty() const { return lx0 >= lx1 || ly0 >= ly1; }
  bool contains(int lx, int ly) const { return lx >= lx0 && lx < lx1 && ly >= ly0 && ly < ly1; }
};

// What every layout is built from, L(const LayoutInputs&): the subdomain (with
// ghosts at least ceil(m) wide), the horizon, and the reference configuration
// (phases and constraints of the nodes, the notch) for layouts that store only
// the bonds that exist. The references need only outlive the constructor.
struct LayoutInputs {
  const Subdomain& subdomain;
  const HorizonStencil& horizon;
  const NodeFields& nodes;
  const Notch& notch;
};

// ---- BondLayout: every layout ------------------------------------------------------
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

// The visitor a layout must accept.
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

struct BondLayoutArchetype {
  static constexpr std::string_view kName = "archetype";
  const Subdomain& subdomain() const;
  const HorizonStencil& horizon() const;
  std::size_t slotCount() const;
  std::size_t slotOf(std::size_t owner, int f) const;
  double bytesPerNode() const;
  void traverse(NodeBox box, BondVisitorArchetype& visitor) const;
};
static_assert(BondLayout<BondLayoutArchetype>);

// ---- EvaluateOnceLayout: a layout with its own force-and-damage sweep ----------------
// sweepForces(view, box, scratch, log) computes the forces and damage of the
// owned nodes of `box` (one thread's share of a pass) evaluating each bond once:
// it writes fx, fy of every node of box (each sum from +0.0), increments n(x) and
// records breaks through `log`, bitwise as ForceAndDamageVisitor through
// traverse(box) would, and reads the bond state only. Boxes of one pass are
// disjoint and run concurrently, each with its own scratch: sweepScratch(threads)
// hands out the layout's per-thread scratch for `threads` threads (called before
// the threads start; the layout owns it, so one pass at a time per layout object).
struct SweepScratchArchetype {};

template <class L>
concept EvaluateOnceLayout =
    BondLayout<L> && requires(const L& layout, int threads, const KernelView& view, NodeBox box,
                              typename L::SweepScratch& scratch, BreakLog& log) {
      { layout.sweepScratch(threads) } -> std::same_as<std::span<typename L::SweepScratch>>;
      layout.sweepForces(view, box, scratch, log);
    };

struct EvaluateOnceLayoutArchetype : BondLayoutArchetype {
  using SweepScratch = SweepScratchArchetype;
  std::span<SweepScratch> sweepScratch(int threads) const;
  void sweepForces(const KernelView& view, NodeBox box, SweepScratch& scratch, BreakLog& log) const;
};
static_assert(EvaluateOnceLayout<EvaluateOnceLayoutArchetype>);

// ---- FusedStepLayout: a sweep the time step can ride along -------------------------
// sweepForces(view, box, scratch, log, hooks) is the same pass, and it calls
//  - hooks.rowsRead(r) before it first reads the displacements of a row <= r (r
//    increasing; a box cut into column strips starts again at each strip), and
//  - hooks.rowDone(ly, lx0, lx1) once fx, fy of row ly of box, columns [lx0, lx1),
//    are final,
// so that the Verlet halves run row by row while the row is in cache
// (fusedTimeStep, kernel/time_step.hpp). The pass never reads velocities.
struct RowHooksArchetype {
  void rowsRead(int /*r*/) {}
  void rowDone(int /*ly*/, int /*lx0*/, int /*lx1*/) {}
};
using NoRowHooks = RowHooksArchetype;  // the plain pass

template <class L>
concept FusedStepLayout =
    EvaluateOnceLayout<L> && requires(const L& layout, const KernelView& view, NodeBox box,
                                      typename L::SweepScratch& scratch, BreakLog& log, RowHooksArchetype& hooks) {
      layout.sweepForces(view, box, scratch, log, hooks);
    };

// ---- OffsetMajorLayout: the state bits the offset-major sweep reads ------------------
// The offset-major sweep (layouts/offset_major_sweep.hpp) evaluates the bonds of
// one row of owners along one forward offset f at a time and reads their state
// bits through the layout's RowStateBits, which knows where they live:
//  - slot(f, owner): the slot of bond (owner, f), == slotOf(owner, f);
//  - startRow(jrow, n): owners jrow + [0, n) are the next row (a layout may
//    precompute per row);
//  - prefetchRow(jrow, n): the row after it, to request from memory early;
//  - bits(f, j0, n, block): the bits of bonds (j0 + t, f), t < n <= 64, in
//    bits 0..n-1 (higher bits unspecified), where j0 starts 64-owner block
//    `block` of the row begun by startRow.
struct RowStateBitsArchetype {
  std::size_t slot(int f, std::size_t owner) const;
  void startRow(std::size_t jrow, int n);
  void prefetchRow(std::size_t jrow, int n) const;
  std::uint64_t bits(int f, std::size_t j0, int n, int block) const;
};

template <class B>
concept RowStateBits = requires(B& bits, const B& cbits, int f, std::size_t owner, int n, int block) {
  { cbits.slot(f, owner) } -> std::same_as<std::size_t>;
  bits.startRow(owner, n);
  cbits.prefetchRow(owner, n);
  { cbits.bits(f, owner, n, block) } -> std::same_as<std::uint64_t>;
};
static_assert(RowStateBits<RowStateBitsArchetype>);

template <class L>
concept OffsetMajorLayout = EvaluateOnceLayout<L> && requires(const L& layout, const BondState& state) {
  { layout.rowBits(state) } -> RowStateBits;
};

}  // namespace perigrain
