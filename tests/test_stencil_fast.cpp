// The evaluate-once passes that computeForcesAndDamage runs for every layout —
// the offset-major sweep of layouts/offset_major_sweep.hpp (GridStencilLayout,
// HorizonMaskLayout) and CsrLayout's CsrSweep — against the generic
// ForceAndDamageVisitor driven through the same layout's traverse(): bit for
// bit in fx, fy, n(x), the bond state after the pass and the break counts, on
// random heterogeneous samples where bonds of every class break during the
// pass, for arbitrary sub-boxes, m = 3, 2.5, 4 (and 7 for the mask layout), with
// and without real (halo) ghost nodes, 1, 2, 3 threads.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "kernel/force_kernel.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

static_assert(OffsetMajorLayout<GridStencilLayout>, "the stencil layout takes the offset-major sweep");
static_assert(OffsetMajorLayout<HorizonMaskLayout>, "the mask layout takes the offset-major sweep");
static_assert(EvaluateOnceLayout<CsrLayout> && !OffsetMajorLayout<CsrLayout>, "CSR takes its node-major sweep");

struct Sample {
  Subdomain sd;
  HorizonStencil h;
  NodeFields nodes;
  Notch notch;
  BondPhysics physics;
};

// A subdomain of a larger global grid (halo: its ghosts are real nodes, as MPI
// fills them, so bonds owned by ghosts exist and break) or the whole grid.
// Disks of grain phase that overlap (inter-grain bonds), holes, a notch, and
// garbage (NaN) displacements on every void node: the sweep evaluates absent
// bonds too and must drop them exactly as the visitor skips them.
// inter_grain: materials whose inter-grain bonds have their own k and s0, not
// the interface's (the per-bond loops then select among all four classes).
Sample makeSample(double m, int nx, int ny, bool halo, std::uint64_t seed, bool inter_grain = false) {
  const double dx = 0.05;
  HorizonStencil h(m, dx);
  const int g = h.ghostWidth();
  const Subdomain sd = halo ? Subdomain{nx + 20, ny + 14, 9, 6, nx, ny, g, dx} : Subdomain::whole(nx, ny, g, dx);
  NodeFields nodes(sd.paddedSize());
  std::mt19937_64 rng(seed);
  auto uniform = [&rng] { return static_cast<double>(rng() >> 11) * 0x1.0p-53; };
  struct Disk {
    double x, y, r;
  };
  std::vector<Disk> disks;
  for (int d = 0; d < 14; ++d)
    disks.push_back({(sd.x0 + uniform() * nx) * dx, (sd.y0 + uniform() * ny) * dx, (3.0 + 6.0 * uniform()) * dx});
  for (int ly = -g; ly < ny + g; ++ly)
    for (int lx = -g; lx < nx + g; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      if (!sd.insideGlobal(lx, ly)) continue;
      nodes.phase[i] = kPhaseMatrix;
      const double x = sd.positionX(lx), y = sd.positionY(ly);
      for (int d = 0; d < static_cast<int>(disks.size()); ++d)
        if ((x - disks[d].x) * (x - disks[d].x) + (y - disks[d].y) * (y - disks[d].y) < disks[d].r * disks[d].r) {
          nodes.phase[i] = kPhaseGrain;
          nodes.grain[i] = d;
        }
      if (uniform() < 0.01) nodes.phase[i] = kPhaseVoid;
    }
  MaterialModel materials = testing::testMaterials(0.5, 2.0);
  if (inter_grain) materials.inter_grain = PairOverride{0.8, 0.6e-4};
  BondPhysics physics(materials, dx, h.horizon());
  Notch notch{(sd.x0 + 0.3 * nx) * dx, (sd.y0 + 0.5 * ny) * dx};
  return {sd, h, std::move(nodes), notch, std::move(physics)};
}

// Displacements that break a few per cent of the bonds of every class: a
// stretch below the matrix s0 plus node noise with a heavy tail.
void perturb(Sample& s, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  auto centred = [&rng] { return 2.0 * static_cast<double>(rng() >> 11) * 0x1.0p-53 - 1.0; };
  const double s0 = s.physics.constants(BondClass::Matrix).s0, dx = s.sd.dx;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int ly = -s.sd.ghost; ly < s.sd.ny + s.sd.ghost; ++ly)
    for (int lx = -s.sd.ghost; lx < s.sd.nx + s.sd.ghost; ++lx) {
      const std::size_t i = s.sd.index(lx, ly);
      if (s.nodes.phase[i] == kPhaseVoid) {
        s.nodes.ux[i] = nan;
        s.nodes.uy[i] = -nan;
        continue;
      }
      const double a = centred(), b = centred(), c = centred();
      s.nodes.ux[i] = 0.3 * s0 * s.sd.positionX(lx) + 0.9 * s0 * dx * a * a * a;
      s.nodes.uy[i] = 0.5 * s0 * s.sd.positionY(ly) + 0.9 * s0 * dx * b * b * b * (c > 0.5 ? 2.0 : 1.0);
    }
}

// Layouts built from a sample.
template <class L>
L makeLayout(const Sample& s) {
  return L(LayoutInputs{s.sd, s.h, s.nodes, s.notch});
}

// Bonds that exist, with a few per cent broken before the pass.
template <class Layout>
BondState initialState(const Layout& layout, const Sample& s, std::uint64_t seed) {
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  std::mt19937_64 rng(seed);
  for (std::size_t slot = 0; slot < state.slotCount(); ++slot)
    if (rng() % 32 == 0) state.breakBond(slot);
  return state;
}

// The generic path: the visitor through layout.traverse, one thread, breaks
// applied after the pass, exactly as computeForcesAndDamage does for a layout
// without an evaluate-once sweep.
template <class Layout>
BreakCounts genericPass(const Layout& layout, const BondPhysics& physics, NodeFields& nodes, BondState& state,
                        NodeBox box) {
  const KernelView view(nodes, physics, layout.horizon(), layout.subdomain(), state);
  BreakLog log(view);
  genericForcesAndDamage(layout, view, box, log);
  for (std::size_t slot : log.brokenSlots()) state.breakBond(slot);
  return log.counts();
}

template <class T>
bool bitwiseEqual(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

bool sameState(const BondState& a, const BondState& b) {
  return a.wordCount() == b.wordCount() && std::memcmp(a.words(), b.words(), a.wordCount() * 8) == 0;
}

std::vector<NodeBox> boxesOf(const Subdomain& sd) {
  const int nx = sd.nx, ny = sd.ny;
  return {
      NodeBox::owned(sd),
      {4, nx - 5, 4, ny - 3},                  // interior
      {0, nx, 0, 1},                           // bottom row
      {0, nx, ny - 2, ny},                     // top two rows
      {0, 1, 0, ny},                           // left column
      {nx - 3, nx, 0, ny},                     // right strip
      {17, 18, 0, ny},                         // one interior column
      {0, 1, 0, 1},                            // corner node
      {nx - 1, nx, ny - 1, ny},                // opposite corner node
      {nx / 2, nx / 2 + 1, ny / 2, ny / 2 + 1},  // one interior node
      {1, std::min(nx, 66), 2, 9},             // 65 wide: crosses a 64-column block
      {3, nx - 2, ny / 2 - 1, ny / 2 + 1},     // across the notch
  };
}

std::string describe(double m, bool halo, int threads, const NodeBox& b) {
  return "m=" + std::to_string(m) + (halo ? " halo" : " whole") + " threads=" + std::to_string(threads) + " box=[" +
         std::to_string(b.lx0) + "," + std::to_string(b.lx1) + ")x[" + std::to_string(b.ly0) + "," +
         std::to_string(b.ly1) + ")";
}

// One pass of each path from the same start; everything they write must agree.
template <class Layout>
void expectPassIdentical(const Sample& s, const Layout& layout, const BondState& start, NodeBox box, int threads,
                         const std::string& what, BreakCounts* total = nullptr) {
  NodeFields ref_nodes = s.nodes, fast_nodes = s.nodes;
  // Forces outside the box must stay untouched, inside they must be rewritten.
  std::fill(ref_nodes.fx.begin(), ref_nodes.fx.end(), 7.0);
  std::fill(ref_nodes.fy.begin(), ref_nodes.fy.end(), -7.0);
  fast_nodes.fx = ref_nodes.fx;
  fast_nodes.fy = ref_nodes.fy;
  BondState ref_state = start, fast_state = start;
  omp_set_num_threads(1);
  const BreakCounts ref = genericPass(layout, s.physics, ref_nodes, ref_state, box);
  omp_set_num_threads(threads);
  const BreakCounts fast = computeForcesAndDamage(layout, s.physics, fast_nodes, fast_state, box);
  omp_set_num_threads(1);
  EXPECT_TRUE(bitwiseEqual(ref_nodes.fx, fast_nodes.fx)) << what << ": fx differs";
  EXPECT_TRUE(bitwiseEqual(ref_nodes.fy, fast_nodes.fy)) << what << ": fy differs";
  EXPECT_TRUE(bitwiseEqual(ref_nodes.damage, fast_nodes.damage)) << what << ": n(x) differs";
  EXPECT_TRUE(sameState(ref_state, fast_state)) << what << ": bond state after the pass differs";
  EXPECT_EQ(ref.by_class_shell, fast.by_class_shell) << what << ": break counts differ";
  if (total != nullptr) *total += ref;
}

template <class Layout>
void everyBox(double m, bool inter_grain = false) {
  for (bool halo : {false, true}) {
    Sample s = makeSample(m, 70, 40, halo, 11 + static_cast<std::uint64_t>(4 * m) + halo, inter_grain);
    perturb(s, 5 + halo);
    const Layout layout = makeLayout<Layout>(s);
    const BondState start = initialState(layout, s, 3);
    BreakCounts broken;
    for (const NodeBox& box : boxesOf(s.sd))
      for (int threads : {1, 2, 3})
        expectPassIdentical<Layout>(s, layout, start, box, threads,
                                    std::string(Layout::kName) + " " + describe(m, halo, threads, box),
                                    box.lx1 - box.lx0 == s.sd.nx && box.ly1 - box.ly0 == s.sd.ny && threads == 1
                                        ? &broken
                                        : nullptr);
    // The full-box pass broke bonds of every class, so every branch of the
    // break bookkeeping ran.
    for (BondClass c : {BondClass::Matrix, BondClass::Grain, BondClass::Interface, BondClass::InterGrain})
      EXPECT_GT(broken.ofClass(c), 0) << Layout::kName << " m=" << m << (halo ? " halo" : " whole") << ": no "
                                      << bondClassName(c) << " bond broke";
  }
}

class StencilFast : public ::testing::TestWithParam<double> {};
TEST_P(StencilFast, MatchesGenericVisitorBitwiseOnEveryBox) { everyBox<GridStencilLayout>(GetParam()); }
TEST_P(StencilFast, MaskMatchesGenericVisitorBitwiseOnEveryBox) { everyBox<HorizonMaskLayout>(GetParam()); }
TEST_P(StencilFast, CsrMatchesGenericVisitorBitwiseOnEveryBox) { everyBox<CsrLayout>(GetParam()); }

INSTANTIATE_TEST_SUITE_P(HorizonFactors, StencilFast, ::testing::Values(3.0, 2.5, 4.0));

// m = 7: 74 forward offsets, so the masks are 128 bits wide, wider than a state
// word; the mask sweep took 64/W = 0 owners per word and stopped on a division
// by zero (SIGFPE) at the first block with a broken or absent bond.
TEST(StencilFastPasses, MaskWiderThanOneWordMatchesGenericVisitor) { everyBox<HorizonMaskLayout>(7.0); }

// Inter-grain bonds with their own constants (a per-pair override): the sweep
// cannot fold them into the interface class.
TEST(StencilFastPasses, InterGrainOverrideMatchesGenericVisitor) {
  Sample s = makeSample(3.0, 10, 10, false, 1, true);
  ASSERT_NE(s.physics.constants(BondClass::InterGrain).k, s.physics.constants(BondClass::Interface).k);
  ASSERT_NE(s.physics.constants(BondClass::InterGrain).s0, s.physics.constants(BondClass::Interface).s0);
  everyBox<GridStencilLayout>(3.0, true);
  everyBox<HorizonMaskLayout>(3.0, true);
}

// Several passes in a row on the same fields: damage accumulates and broken
// bonds stay broken the same way on both paths.
template <class Layout>
void consecutivePasses() {
  Sample s = makeSample(3.0, 70, 40, true, 99);
  const Layout layout = makeLayout<Layout>(s);
  BondState ref_state = initialState(layout, s, 8), fast_state = ref_state;
  NodeFields ref_nodes = s.nodes, fast_nodes = s.nodes;
  for (int pass = 0; pass < 4; ++pass) {
    perturb(s, 100 + pass);
    ref_nodes.ux = fast_nodes.ux = s.nodes.ux;
    ref_nodes.uy = fast_nodes.uy = s.nodes.uy;
    omp_set_num_threads(1);
    const BreakCounts ref =
        genericPass(layout, s.physics, ref_nodes, ref_state, NodeBox::owned(s.sd));
    omp_set_num_threads(2);
    const BreakCounts fast = computeForcesAndDamage(layout, s.physics, fast_nodes, fast_state, NodeBox::owned(s.sd));
    omp_set_num_threads(1);
    EXPECT_GT(ref.total(), 0);
    EXPECT_TRUE(bitwiseEqual(ref_nodes.fx, fast_nodes.fx)) << "pass " << pass;
    EXPECT_TRUE(bitwiseEqual(ref_nodes.fy, fast_nodes.fy)) << "pass " << pass;
    EXPECT_TRUE(bitwiseEqual(ref_nodes.damage, fast_nodes.damage)) << "pass " << pass;
    EXPECT_TRUE(sameState(ref_state, fast_state)) << "pass " << pass;
    EXPECT_EQ(ref.by_class_shell, fast.by_class_shell) << "pass " << pass;
  }
}
TEST(StencilFastPasses, ConsecutivePassesStayIdentical) { consecutivePasses<GridStencilLayout>(); }
TEST(StencilFastPasses, MaskConsecutivePassesStayIdentical) { consecutivePasses<HorizonMaskLayout>(); }
TEST(StencilFastPasses, CsrConsecutivePassesStayIdentical) { consecutivePasses<CsrLayout>(); }

// Rows wider than one column strip of the sweep (kStencilStripWidth): the
// strips recompute their neighbours' edge bonds and must not change a bit.
TEST(StencilFastPasses, WideRowsCutIntoStrips) {
  const int nx = kStencilStripWidth + 150;
  Sample s = makeSample(3.0, nx, 12, true, 42);
  perturb(s, 43);
  const auto layout = makeLayout<GridStencilLayout>(s);
  const BondState start = initialState(layout, s, 44);
  for (const NodeBox& box : {NodeBox::owned(s.sd), NodeBox{5, nx - 1, 1, 11}})
    for (int threads : {1, 2}) expectPassIdentical(s, layout, start, box, threads, describe(3.0, true, threads, box));
  const auto mask = makeLayout<HorizonMaskLayout>(s);
  const BondState mask_start = initialState(mask, s, 45);
  expectPassIdentical(s, mask, mask_start, NodeBox{5, nx - 1, 1, 11}, 2, "mask " + describe(3.0, true, 2, {}));
}

// Two grains stacked along a long horizontal interface: row blocks of the sweep
// that lie wholly in one grain see partners wholly in the other (one class per
// block, inter-grain), next to blocks that are all matrix or all grain.
TEST(StencilFastPasses, LayeredGrainsWithLongInterfaces) {
  for (bool halo : {false, true}) {
    Sample s = makeSample(3.0, 150, 30, halo, 7);
    // (the mask layout below sees the same layered sample)
    for (int ly = -s.sd.ghost; ly < s.sd.ny + s.sd.ghost; ++ly)
      for (int lx = -s.sd.ghost; lx < s.sd.nx + s.sd.ghost; ++lx) {
        const std::size_t i = s.sd.index(lx, ly);
        if (s.nodes.phase[i] == kPhaseVoid) continue;
        const int band = (s.sd.y0 + ly) / 8;  // matrix, grain 0, grain 1, matrix, ...
        s.nodes.phase[i] = band % 3 == 0 ? kPhaseMatrix : kPhaseGrain;
        s.nodes.grain[i] = band % 3 == 0 ? -1 : band % 3;
      }
    perturb(s, 8);
    const auto layout = makeLayout<GridStencilLayout>(s);
    BondState start = makeInitialBondState(layout, s.nodes, s.notch);  // all intact: whole blocks are
    BreakCounts broken;
    for (int threads : {1, 2})
      expectPassIdentical(s, layout, start, NodeBox::owned(s.sd), threads, describe(3.0, halo, threads,
                                                                                    NodeBox::owned(s.sd)),
                          threads == 1 ? &broken : nullptr);
    EXPECT_GT(broken.ofClass(BondClass::InterGrain), 0);
    expectPassIdentical(s, layout, initialState(layout, s, 9), NodeBox{2, 140, 3, 27}, 2,
                        describe(3.0, halo, 2, NodeBox{2, 140, 3, 27}));
    const auto mask = makeLayout<HorizonMaskLayout>(s);
    expectPassIdentical(s, mask, makeInitialBondState(mask, s.nodes, s.notch), NodeBox::owned(s.sd), 2,
                        "mask " + describe(3.0, halo, 2, NodeBox::owned(s.sd)));
    const auto csr = makeLayout<CsrLayout>(s);
    expectPassIdentical(s, csr, initialState(csr, s, 9), NodeBox{2, 140, 3, 27}, 2,
                        "csr " + describe(3.0, halo, 2, NodeBox{2, 140, 3, 27}));
  }
}

// Undeformed: every bond intact, s == 0 exactly, so fm == 0 and the force is
// +0.0 everywhere (never -0.0), on both paths.
TEST(StencilFastPasses, RestStateGivesPositiveZeroForces) {
  auto t = testing::makeTestSample({.nx = 80, .ny = 20, .dx = 0.1, .m = 3.0, .disks = 3, .holes = 4, .seed = 5});
  BondPhysics physics(testing::testMaterials(), t.sd.dx, t.horizon.horizon());
  const GridStencilLayout layout(LayoutInputs{t.sd, t.horizon, t.nodes, t.notch});
  BondState state = makeInitialBondState(layout, t.nodes, t.notch);
  omp_set_num_threads(2);
  EXPECT_EQ(computeForcesAndDamage(layout, physics, t.nodes, state, NodeBox::owned(t.sd)).total(), 0);
  omp_set_num_threads(1);
  for (int ly = 0; ly < t.sd.ny; ++ly)
    for (int lx = 0; lx < t.sd.nx; ++lx) {
      const std::size_t i = t.sd.index(lx, ly);
      ASSERT_EQ(t.nodes.fx[i], 0.0);
      ASSERT_FALSE(std::signbit(t.nodes.fx[i]));
      ASSERT_FALSE(std::signbit(t.nodes.fy[i]));
    }
}

}  // namespace
}  // namespace perigrain
