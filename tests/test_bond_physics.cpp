// One bond and the material rules, against the paper's closed forms.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "kernel/bond_physics.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/materials.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

TEST(BondPhysics, MicroModulusInvertsEquation4) {
  for (double E : {0.3, 1.0, 27.5})
    for (double h : {0.01, 0.3, 2.0}) {
      const double c = microModulus(E, h);
      // Eq. 4 read forwards: E = c·pi·h^3·(1 - nu)/6 with nu = 1/3.
      EXPECT_NEAR(c * std::numbers::pi * h * h * h * (1.0 - 1.0 / 3.0) / 6.0, E, 1e-13 * E);
      EXPECT_NEAR(c, 9.0 * E / (std::numbers::pi * h * h * h), 1e-13 * c);  // reference-notes form
    }
}

TEST(BondPhysics, CriticalStretchInvertsEquation6) {
  for (double E : {0.5, 1.0, 4.0})
    for (double G : {1e-5, 1e-3, 2.0})
      for (double h : {0.03, 0.5}) {
        const double s0 = criticalStretch(E, G, h);
        EXPECT_NEAR(9.0 * E * h * s0 * s0 / (4.0 * std::numbers::pi), G, 1e-12 * G);
        EXPECT_NEAR(fractureEnergy(E, s0, h), G, 1e-12 * G);
      }
}

TEST(BondPhysics, StiffnessAndMassOfEquation7) {
  EXPECT_DOUBLE_EQ(bondStiffness(3.0, 0.5), 3.0 * 0.0625);
  EXPECT_DOUBLE_EQ(nodeMass(2.0, 0.5), 0.5);
}

TEST(Materials, InterPhaseRuleMinModulusMeanToughness) {
  PhaseProperties a{1.0, 4.0, 1.0}, b{3.0, 12.0, 2.0};
  const PhaseProperties ab = interPhase(a, b, {});
  EXPECT_DOUBLE_EQ(ab.E, 1.0);
  const double K = 0.5 * (std::sqrt(1.0 * 4.0) + std::sqrt(3.0 * 12.0));  // (2 + 6)/2 = 4
  EXPECT_NEAR(std::sqrt(ab.E * ab.G), K, 1e-14);
  EXPECT_NEAR(ab.G, 16.0, 1e-13);
  const PhaseProperties o = interPhase(a, b, PairOverride{2.5, 0.7});
  EXPECT_DOUBLE_EQ(o.E, 2.5);
  EXPECT_DOUBLE_EQ(o.G, 0.7);
}

TEST(Materials, BondClassesAndInterGrainDefault) {
  MaterialModel m = testing::testMaterials(0.25, 2.0);
  BondPhysics p(m, 0.1, 0.3);
  EXPECT_EQ(BondPhysics::classify(kPhaseMatrix, -1, kPhaseMatrix, -1), BondClass::Matrix);
  EXPECT_EQ(BondPhysics::classify(kPhaseGrain, 3, kPhaseGrain, 3), BondClass::Grain);
  EXPECT_EQ(BondPhysics::classify(kPhaseGrain, 3, kPhaseMatrix, -1), BondClass::Interface);
  EXPECT_EQ(BondPhysics::classify(kPhaseMatrix, -1, kPhaseGrain, 3), BondClass::Interface);
  EXPECT_EQ(BondPhysics::classify(kPhaseGrain, 3, kPhaseGrain, 4), BondClass::InterGrain);
  // Inter-grain bonds default to the interface values.
  EXPECT_EQ(p.constants(BondClass::InterGrain).k, p.constants(BondClass::Interface).k);
  EXPECT_EQ(p.constants(BondClass::InterGrain).s0, p.constants(BondClass::Interface).s0);
  EXPECT_DOUBLE_EQ(p.constants(BondClass::Interface).E, 1.0);  // min(1, 2)
  // Explicit override of the inter-grain class.
  m.inter_grain = PairOverride{0.5, 1e-6};
  BondPhysics q(m, 0.1, 0.3);
  EXPECT_DOUBLE_EQ(q.constants(BondClass::InterGrain).E, 0.5);
  EXPECT_DOUBLE_EQ(q.constants(BondClass::InterGrain).G, 1e-6);
  EXPECT_NE(q.constants(BondClass::InterGrain).s0, q.constants(BondClass::Interface).s0);
}

TEST(Materials, RejectsNonPositiveProperties) {
  MaterialModel m = testing::testMaterials();
  m.grain.G = 0.0;
  EXPECT_THROW(BondPhysics(m, 0.1, 0.3), std::invalid_argument);
}

// Two nodes, one bond along x: stretch it to just below and just above s0.
struct TwoNodes {
  testing::TestSample s = testing::makeTestSample({.nx = 2, .ny = 1, .dx = 0.1, .m = 1.0});
  BondPhysics physics{testing::testMaterials(), 0.1, 0.1};
  GridStencilLayout layout{LayoutInputs{s.sd, s.horizon, s.nodes, s.notch}};
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  std::size_t a = s.sd.index(0, 0), b = s.sd.index(1, 0);
  BreakCounts pullTo(double ux) {
    s.nodes.ux[b] = ux;
    return computeForcesAndDamage(layout, physics, s.nodes, state, NodeBox::owned(s.sd));
  }
};

TEST(SingleBond, BreaksExactlyAtCriticalStretchAndNeverHeals) {
  TwoNodes t;
  const double s0 = t.physics.constants(BondClass::Matrix).s0, dx = 0.1;
  // Largest displacement whose computed stretch is below s0, by bisection on the
  // kernel's own stretch function.
  double lo = 0.0, hi = 2.0 * s0 * dx;
  for (int it = 0; it < 200; ++it) {
    const double mid = 0.5 * (lo + hi);
    if (bondStretch(deformedLength(dx + mid, 0.0), t.s.horizon.length(t.s.horizon.canonicalOfForward(0)),
                    t.s.horizon.invLength(0)) < s0)
      lo = mid;
    else
      hi = mid;
  }
  ASSERT_NEAR(lo, s0 * dx, 1e-12);
  EXPECT_EQ(t.pullTo(lo).total(), 0);
  // Below s0: the bond pulls the nodes together with f = c s (Eq. 3) times the volumes.
  const double k = t.physics.constants(BondClass::Matrix).k;
  EXPECT_NEAR(t.s.nodes.fx[t.a], k * s0, 1e-9 * k * s0);
  EXPECT_EQ(t.s.nodes.fx[t.a], -t.s.nodes.fx[t.b]);
  EXPECT_EQ(t.s.nodes.damage[t.a], 0);
  // At the next representable displacement the stretch reaches s0: broken.
  const BreakCounts c = t.pullTo(hi);
  EXPECT_EQ(c.total(), 1);
  EXPECT_EQ(c.ofClass(BondClass::Matrix), 1);
  EXPECT_EQ(t.s.nodes.fx[t.a], 0.0);
  EXPECT_EQ(t.s.nodes.damage[t.a], 1);  // n(x) counts the bond at both ends
  EXPECT_EQ(t.s.nodes.damage[t.b], 1);
  // Released energy: (1/2) k s0^2 |xi|.
  EXPECT_NEAR(c.releasedEnergy(t.physics, t.s.horizon), 0.5 * k * s0 * s0 * dx, 1e-15);
  // Back to rest and compressed: it stays broken.
  EXPECT_EQ(t.pullTo(0.0).total(), 0);
  EXPECT_EQ(t.s.nodes.fx[t.a], 0.0);
  t.pullTo(-0.5 * dx);
  EXPECT_EQ(t.s.nodes.fx[t.a], 0.0);
  EXPECT_EQ(t.s.nodes.damage[t.a], 1);
}

TEST(SingleBond, CompressionNeverBreaks) {
  TwoNodes t;
  EXPECT_EQ(t.pullTo(-0.09).total(), 0);
  EXPECT_LT(t.s.nodes.fx[t.a], 0.0);  // a is pushed away from b (to -x)
  EXPECT_GT(t.s.nodes.fx[t.b], 0.0);
}

}  // namespace
}  // namespace perigrain
