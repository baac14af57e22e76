// Identical physics means bitwise identical: the three layouts and 1 or 2
// OpenMP threads must give the same forces, displacements, broken-bond sets and
// n(x) after hundreds of steps with breaking on a random heterogeneous sample.
// The reference takes the step as three passes (drift, forces, kick); the
// layouts whose sweep carries the Verlet halves (fusedTimeStep) are checked
// against it.
#include <gtest/gtest.h>
#include <omp.h>

#include <cstring>
#include <vector>

#include "kernel/checksum.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/time_step.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

struct RunResult {
  NodeFields nodes;
  std::vector<std::uint8_t> intact;  // per (owned node, f), canonical
  BreakCounts broken;
  std::uint64_t checksum = 0;
};

testing::TestSampleOptions sampleOptions() {
  return {.nx = 64, .ny = 48, .dx = 0.05, .m = 3.0, .disks = 9, .notch_fraction = 0.3, .grips = true, .holes = 5,
          .seed = 2024};
}

// Pull the top grip up at a constant rate from a pre-strain near the matrix's
// critical stretch, so that bonds of every class break within a few hundred steps.
enum class Step { kFusedWhereOffered, kThreePasses };

template <class Layout>
RunResult runPull(int threads, int steps, Step how = Step::kFusedWhereOffered) {
  omp_set_num_threads(threads);
  auto s = testing::makeTestSample(sampleOptions());
  BondPhysics physics(testing::testMaterials(0.5, 2.0), s.sd.dx, s.horizon.horizon());
  const Layout layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  const double s0 = physics.constants(BondClass::Matrix).s0;
  const double height = s.sd.ny * s.sd.dx;
  auto impose = [&](double strain) {
    for (int ly = 0; ly < s.sd.ny; ++ly)
      for (int lx = 0; lx < s.sd.nx; ++lx) {
        const std::size_t i = s.sd.index(lx, ly);
        if (s.nodes.constraint[i] == kFree) continue;
        s.nodes.ux[i] = 0.0;
        s.nodes.uy[i] = (s.nodes.constraint[i] == kGripTop ? 0.5 : -0.5) * strain * height;
      }
  };
  double strain = 0.8 * s0;
  for (int ly = 0; ly < s.sd.ny; ++ly)
    for (int lx = 0; lx < s.sd.nx; ++lx) s.nodes.uy[s.sd.index(lx, ly)] = strain * (s.sd.positionY(ly) - 0.5 * height);
  impose(strain);
  RunResult r;
  r.broken += computeForcesAndDamage(layout, physics, s.nodes, state, NodeBox::owned(s.sd));
  const double dt = 0.7 * criticalTimeStep(layout, physics, s.nodes, state);
  for (int n = 0; n < steps; ++n) {
    strain += 2e-3 * s0;
    impose(strain);
    r.broken += how == Step::kThreePasses ? advanceOneStepUnfused(layout, physics, s.nodes, state, {dt, 0.02 / dt})
                                          : advanceOneStep(layout, physics, s.nodes, state, {dt, 0.02 / dt});
  }
  for (int ly = 0; ly < s.sd.ny; ++ly)
    for (int lx = 0; lx < s.sd.nx; ++lx)
      for (int f = 0; f < s.horizon.forwardCount(); ++f) {
        const std::size_t slot = layout.slotOf(s.sd.index(lx, ly), f);
        r.intact.push_back(slot != kNoSlot && state.intact(slot));
      }
  r.checksum = stateChecksum(layout, s.nodes, state);
  r.nodes = std::move(s.nodes);
  omp_set_num_threads(1);
  return r;
}

using Stencil = GridStencilLayout;
using Mask = HorizonMaskLayout;

template <class T>
bool bitwiseEqual(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

void expectIdentical(const RunResult& ref, const RunResult& r, const char* what) {
  EXPECT_TRUE(bitwiseEqual(ref.nodes.ux, r.nodes.ux)) << what << ": ux differs";
  EXPECT_TRUE(bitwiseEqual(ref.nodes.uy, r.nodes.uy)) << what << ": uy differs";
  EXPECT_TRUE(bitwiseEqual(ref.nodes.vx, r.nodes.vx)) << what << ": vx differs";
  EXPECT_TRUE(bitwiseEqual(ref.nodes.vy, r.nodes.vy)) << what << ": vy differs";
  EXPECT_TRUE(bitwiseEqual(ref.nodes.fx, r.nodes.fx)) << what << ": fx differs";
  EXPECT_TRUE(bitwiseEqual(ref.nodes.fy, r.nodes.fy)) << what << ": fy differs";
  EXPECT_TRUE(bitwiseEqual(ref.nodes.damage, r.nodes.damage)) << what << ": n(x) differs";
  EXPECT_EQ(ref.intact, r.intact) << what << ": broken-bond sets differ";
  EXPECT_EQ(ref.broken.by_class_shell, r.broken.by_class_shell) << what << ": break counts differ";
  EXPECT_EQ(ref.checksum, r.checksum) << what << ": state_checksum differs";
}

class Equivalence : public ::testing::Test {
 protected:
  static constexpr int kSteps = 300;
  static const RunResult& reference() {
    static const RunResult r = runPull<Stencil>(1, kSteps, Step::kThreePasses);
    return r;
  }
};

static_assert(FusedStepLayout<GridStencilLayout> && FusedStepLayout<HorizonMaskLayout> && FusedStepLayout<CsrLayout>);

TEST_F(Equivalence, FusedStepIsTheThreePassStepBitwise) {
  expectIdentical(reference(), runPull<Stencil>(1, kSteps), "stencil fused x1");
  expectIdentical(reference(), runPull<Stencil>(3, kSteps), "stencil fused x3");
  expectIdentical(reference(), runPull<Mask>(3, kSteps), "mask fused x3");
  expectIdentical(reference(), runPull<CsrLayout>(2, kSteps), "csr fused x2");
  // Blocks of fewer rows than the horizon reaches (48 rows on 20 threads): every
  // row is drifted before the sweeps start.
  expectIdentical(reference(), runPull<Stencil>(20, kSteps), "stencil fused x20");
  expectIdentical(reference(), runPull<Mask>(2, kSteps, Step::kThreePasses), "mask three passes x2");
}

TEST_F(Equivalence, ReferenceRunBreaksBondsOfEveryClass) {
  const RunResult& r = reference();
  for (BondClass c : {BondClass::Matrix, BondClass::Grain, BondClass::Interface})
    EXPECT_GT(r.broken.ofClass(c), 10) << bondClassName(c);
  // Not everything: the sample is still partly intact.
  std::size_t intact = 0;
  for (auto b : r.intact) intact += b;
  EXPECT_GT(intact, r.intact.size() / 4);
  // n(x) sums to twice the broken bonds (both ends).
  std::int64_t n_total = 0;
  for (auto n : r.nodes.damage) n_total += n;
  EXPECT_EQ(n_total, 2 * r.broken.total());
}

TEST_F(Equivalence, StencilTwoThreadsBitwiseIdentical) { expectIdentical(reference(), runPull<Stencil>(2, kSteps), "stencil x2"); }
TEST_F(Equivalence, MaskOneThreadBitwiseIdentical) { expectIdentical(reference(), runPull<Mask>(1, kSteps), "mask x1"); }
TEST_F(Equivalence, MaskTwoThreadsBitwiseIdentical) { expectIdentical(reference(), runPull<Mask>(2, kSteps), "mask x2"); }
TEST_F(Equivalence, CsrOneThreadBitwiseIdentical) { expectIdentical(reference(), runPull<CsrLayout>(1, kSteps), "csr x1"); }
TEST_F(Equivalence, CsrThreeThreadsBitwiseIdentical) { expectIdentical(reference(), runPull<CsrLayout>(3, kSteps), "csr x3"); }

TEST_F(Equivalence, ChecksumSeesASingleFlippedBit) {
  // Guard against a checksum that cannot fail: one ulp in one displacement changes it.
  RunResult r = runPull<Stencil>(1, 20);
  auto s = testing::makeTestSample(sampleOptions());
  const GridStencilLayout layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  s.nodes = r.nodes;
  const std::uint64_t a = stateChecksum(layout, s.nodes, state);
  const std::size_t i = s.sd.index(10, 10);
  s.nodes.ux[i] = std::nextafter(s.nodes.ux[i], 1.0);
  EXPECT_NE(a, stateChecksum(layout, s.nodes, state));
}

}  // namespace
}  // namespace perigrain
