// The helpers behind `perigrain verify` against independent closed forms.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include "harness/solvers/snapback/regime_warnings.hpp"
#include "harness/scene/scene.hpp"
#include "harness/verify/lefm_lattice.hpp"
#include "harness/verify/pareto.hpp"
#include "harness/verify/reference.hpp"
#include "harness/verify/verify_elastic.hpp"
#include "kernel/bond_physics.hpp"
#include "kernel/horizon.hpp"
#include "kernel/lattice.hpp"

namespace perigrain {
namespace {

// The verify lattice sum is written separately from kernel/lattice.hpp: they must agree.
TEST(Verify, CubicModuliMatchKernelLatticeSum) {
  for (double m : {2.0, 3.0, 4.0}) {
    const HorizonStencil h(m, 0.05);
    const LatticeModuli k = latticeModuli(h, microModulus(1.0, m * 0.05));
    const verify::CubicModuli v = verify::squareLatticeModuli(m, 1.0);
    EXPECT_NEAR(v.c11, k.c1111, 1e-12 * k.c1111) << m;
    EXPECT_NEAR(v.c12, k.c1122, 1e-12 * k.c1122) << m;
  }
}

// Large horizons approach the continuum: moduli (Eq. 4) and fracture energy (Eq. 6).
TEST(Verify, LargeHorizonApproachesContinuum) {
  // The sharp cut |o| <= m converges like the lattice-point count of a disk
  // (relative error O(1/m) with oscillations): 1.8% at m = 24, 0.2% at m = 64.
  const verify::CubicModuli v = verify::squareLatticeModuli(64.0, 1.0), c = verify::continuumModuli(1.0);
  EXPECT_NEAR(v.c11 / c.c11, 1.0, 0.005);
  EXPECT_NEAR(v.c12 / c.c12, 1.0, 0.005);
  EXPECT_NEAR(verify::lineFractureEnergyFactor(64.0, 0, 1), 1.0, 0.005);
  EXPECT_NEAR(verify::lineFractureEnergyFactor(64.0, 1, 1), 1.0, 0.005);
  EXPECT_NEAR(c.c11, 9.0 / 8.0, 1e-15);
}

// m = 1: the four nearest neighbours only, G_line = (1/m^4) sum |o||o.n| = 2 for a row.
TEST(Verify, NearestNeighbourLineCount) {
  EXPECT_DOUBLE_EQ(verify::lineFractureEnergyFactor(1.0, 0, 1), 2.0);
  // 45 degrees: four bonds with |o.n| = 1/sqrt2
  EXPECT_NEAR(verify::lineFractureEnergyFactor(1.0, 1, 1), 4.0 / std::sqrt(2.0), 1e-12);
}

// The kernel's break counts of a rigid separation equal the lattice count.
TEST(Verify, SeparationMatchesLineCount) {
  EXPECT_NEAR(verify::separationEnergyFactor(16, 2.0, false), verify::lineFractureEnergyFactor(2.0, 0, 1), 1e-9);
  EXPECT_NEAR(verify::separationEnergyFactor(16, 2.0, true), verify::lineFractureEnergyFactor(2.0, 1, 1), 1e-9);
}

// A periodic homogeneous cell under affine strain: the virial stress is C·strain.
TEST(Verify, PeriodicCellGivesLatticeModuli) {
  verify::CellSpec s;
  s.nx = s.ny = 12;
  s.dx = 0.1;
  s.m = 2.0;
  s.periodic_x = s.periodic_y = true;
  s.materials.matrix = {1.0, 1.0, 1.0};
  s.materials.grain = s.materials.matrix;
  const verify::ElasticResult r = verify::solveElastic(s, 0.0, 1e-6);
  const verify::CubicModuli v = verify::squareLatticeModuli(2.0, 1.0);
  EXPECT_NEAR(r.syy / 1e-6, v.c11, 1e-5 * v.c11);
  EXPECT_NEAR(r.sxx / 1e-6, v.c12, 1e-5 * v.c12);
}

TEST(Verify, RegimeWarnings) {
  Scene s;
  DerivedConstants dc;
  dc.lowest_omega = 0.4;  // the default scene: pi·sqrt(E_x)/H, H = 8
  dc.strain_m = 2.7e-3;
  s.loading.strain_rate = 1e-7;  // lag 7.85e-6/6.75e-4 ~ 0.1%: quiet
  for (const auto& m : sceneRegimeWarnings(s, dc)) EXPECT_EQ(m.find("strain_rate"), std::string::npos) << m;
  s.solver.kappa_fraction = 0.3;
  s.loading.strain_rate = 1e-3;
  s.solver.damping = 0.05;
  const auto w = sceneRegimeWarnings(s, dc);
  int kappa = 0, rate = 0, damping = 0;
  for (const auto& m : w) {
    kappa += m.find("kappa_fraction") != std::string::npos;
    rate += m.find("strain_rate") != std::string::npos;
    damping += m.find("damping") != std::string::npos;
  }
  EXPECT_EQ(kappa, 1);
  EXPECT_EQ(rate, 1);
  EXPECT_EQ(damping, 1);
}

// verify --reference: every phi × psi × packing of the validation grid once at 16
// nodes per diameter, the default scene's phi and psi once at 50, each an event-
// solver scene that parses with exactly those values.
TEST(ReferenceSuite, CoversTheValidationGridAndParses) {
  const std::vector<ReferenceCase> suite = referenceSuite();
  std::set<std::tuple<double, double, int>> small;
  int large = 0;
  std::set<std::string> names;
  for (const ReferenceCase& c : suite) {
    EXPECT_TRUE(names.insert(c.name).second) << c.name;
    const Scene scene = defaultScene(c.sets());
    EXPECT_EQ(scene.solver.method, "event") << c.name;
    EXPECT_EQ(scene.sample.width, 4.0);
    EXPECT_EQ(scene.sample.height, 4.0);
    EXPECT_EQ(scene.sample.nodes_per_diameter, c.nodes_per_diameter);
    EXPECT_EQ(scene.sample.grains.phi, c.phi);
    EXPECT_EQ(scene.materials.psi.value_or(-1), c.psi);
    EXPECT_EQ(static_cast<int>(scene.sample.grains.seed), c.seed);
    if (c.large) {
      ++large;
      EXPECT_EQ(c.nodes_per_diameter, 50);
    } else {
      EXPECT_EQ(c.nodes_per_diameter, 16);
      small.insert({c.phi, c.psi, c.seed});
    }
  }
  EXPECT_EQ(large, 1);
  for (double phi : {0.3, 0.7})
    for (double psi : {0.25, 1.0, 4.0})
      for (int seed : {1, 2}) EXPECT_EQ(small.count({phi, psi, seed}), 1u) << phi << " " << psi << " " << seed;
  EXPECT_EQ(small.size(), 12u);
}

// verify --pareto's preset choice: the cheapest point within both tolerances, where
// a failed run (NaN errors) and a setting the driver warns about never count.
TEST(Verify, CheapestWithinToleranceSkipsFailedAndWarnedRuns) {
  using verify::ParetoCandidate;
  const double nan = std::nan("");
  const std::vector<ParetoCandidate> c = {
      {0.001, 0.001, 0.10, 0.5, 1000},  // kappa_fraction above 0.05: the driver warns
      {0.001, 0.001, 0.05, 0.2, 1100},  // damping below 0.3: warns
      {nan, nan, 0.05, 0.5, 1200},      // a failed run
      {0.050, 0.010, 0.05, 0.5, 1300},  // peak error over 3%
      {0.010, 0.080, 0.05, 0.5, 1400},  // d error over 0.06
      {0.030, 0.060, 0.05, 0.5, 9000},  // on both tolerances: within
      {0.020, 0.040, 0.01, 1.0, 5000},  // within, cheaper
      {0.001, 0.001, 0.05, 3.0, 5000},  // within, as cheap: the first wins
  };
  EXPECT_EQ(verify::cheapestWithinTolerance(c, 0.03, 0.06), 6);
  EXPECT_EQ(verify::cheapestWithinTolerance(c, 0.10, 0.10), 3);
  // Only the point that is alone within the tolerance: itself (a preset the sweep
  // does not reach is the cheapest point that meets it).
  EXPECT_EQ(verify::cheapestWithinTolerance(c, 0.005, 0.005), 7);
  EXPECT_EQ(verify::cheapestWithinTolerance(c, 1e-4, 1e-4), -1);
  EXPECT_EQ(verify::cheapestWithinTolerance({}, 1, 1), -1);
}

// The K-field cell: the first break must not depend on where the field is
// prescribed (1/R convergence: 1.0662 at R = 30 dx, 1.0639 at 60 dx), and lies
// within a few % of Griffith's K_c = sqrt(E' G_line).
TEST(VerifyLefm, KFieldFirstBreakIndependentOfCellSize) {
  const double a = verify::kFieldInitiation(30, 3.0, 0).first, b = verify::kFieldInitiation(60, 3.0, 0).first;
  EXPECT_NEAR(a / b, 1.0, 0.004);
  const verify::AnisotropicKField f(verify::squareLatticeModuli(3.0, 1.0));
  EXPECT_NEAR(b / std::sqrt(f.effectiveModulus() * verify::lineFractureEnergyFactor(3.0, 0, 1)), 1.03, 0.01);
}

// E' of the cubic lattice lies below E_x (the lattice is softer in shear than an
// isotropic sheet with its E_x and nu_x); the field's crack faces open symmetrically.
TEST(VerifyLefm, AnisotropicFieldModulusAndOpening) {
  const verify::CubicModuli c = verify::squareLatticeModuli(3.0, 1.0);
  const verify::AnisotropicKField f(c);
  EXPECT_NEAR(f.effectiveModulus() / c.youngAxial(), 0.9774, 1e-3);
  double ux = 0, uy = 0, lx = 0, ly = 0;
  f.displacement(-1.0, 1e-9, ux, uy);
  f.displacement(-1.0, -1e-9, lx, ly);
  EXPECT_GT(uy, 0.0);
  EXPECT_NEAR(uy, -ly, 1e-6);  // mode I: symmetric opening
  EXPECT_NEAR(ux, lx, 1e-6);
  f.displacement(1.0, 0.0, ux, uy);
  EXPECT_NEAR(uy, 0.0, 1e-12);  // ahead of the tip the crack line stays closed
}

// A tall strip under uniform end traction realises Tada's F(a/W) (Irwin-Kies on the lattice).
TEST(VerifyLefm, PinLoadedStripGivesTadaF) {
  verify::SentTractionSpec s;
  s.notch = 20;
  s.nx = 67;
  s.ny = 202;
  auto energyAt = [&](int n) {
    verify::SentTractionSpec t = s;
    t.notch = n;
    return verify::sentUniformTraction(t).energy;
  };
  const double g = (energyAt(22) - energyAt(18)) / 4.0;
  const verify::AnisotropicKField f(verify::squareLatticeModuli(3.0, 1.0));
  const double F = std::sqrt(f.effectiveModulus() * g) / std::sqrt(std::numbers::pi * 20);
  EXPECT_NEAR(F / verify::tadaSentF(20.0 / 67), 1.0, 0.015);  // measured +0.9%
}

}  // namespace
}  // namespace perigrain
