// Closed-form checks of the force kernel and the integrator: rigid motions,
// homogeneous strain, momentum and energy.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "kernel/force_kernel.hpp"
#include "kernel/time_step.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

struct Plate {
  testing::TestSample s;
  BondPhysics physics;
  GridStencilLayout layout;
  BondState state;
  explicit Plate(testing::TestSampleOptions o, MaterialModel m = testing::testMaterials())
      : s(testing::makeTestSample(o)), physics(m, o.dx, o.m * o.dx), layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch}),
        state(makeInitialBondState(layout, s.nodes, s.notch)) {}
  void forces() { computeForcesAndDamage(layout, physics, s.nodes, state, NodeBox::owned(s.sd)); }
  template <class F>
  void displace(F&& u) {
    for (int ly = 0; ly < s.sd.ny; ++ly)
      for (int lx = 0; lx < s.sd.nx; ++lx) {
        const std::size_t i = s.sd.index(lx, ly);
        auto [ux, uy] = u(s.sd.positionX(lx), s.sd.positionY(ly));
        s.nodes.ux[i] = ux;
        s.nodes.uy[i] = uy;
      }
  }
  double maxForce(int margin) const {
    double m = 0;
    for (int ly = margin; ly < s.sd.ny - margin; ++ly)
      for (int lx = margin; lx < s.sd.nx - margin; ++lx) {
        const std::size_t i = s.sd.index(lx, ly);
        m = std::max({m, std::abs(s.nodes.fx[i]), std::abs(s.nodes.fy[i])});
      }
    return m;
  }
  double k() const { return physics.constants(BondClass::Matrix).k; }
};

TEST(ClosedForm, RigidTranslationGivesExactlyZeroForce) {
  Plate p({.nx = 30, .ny = 25, .disks = 3, .notch_fraction = 0.3});
  p.displace([](double, double) { return std::pair{0.37, -1.25}; });
  p.forces();
  EXPECT_EQ(p.maxForce(0), 0.0);
}

TEST(ClosedForm, SmallRigidRotationGivesNoForceBeyondRoundOff) {
  Plate p({.nx = 30, .ny = 25, .disks = 3});
  const double th = 1e-3, c = std::cos(th), sn = std::sin(th);
  p.displace([&](double x, double y) { return std::pair{(c - 1) * x - sn * y, sn * x + (c - 1) * y}; });
  p.forces();
  // A linear-strain force would be ~ k·theta = 1e-3 k; a rotation stretches nothing.
  EXPECT_LT(p.maxForce(0), 1e-11 * p.k());
}

TEST(ClosedForm, HomogeneousStrainGivesZeroInteriorForce) {
  Plate p({.nx = 30, .ny = 25});
  const double exx = 1e-4, eyy = -3e-5, exy = 2e-5;
  p.displace([&](double x, double y) { return std::pair{exx * x + exy * y, exy * x + eyy * y}; });
  p.forces();
  const double boundary = p.maxForce(0), interior = p.maxForce(3);
  EXPECT_GT(boundary, 1e-2 * p.k() * exx);   // edges feel the missing bonds...
  EXPECT_LT(interior, 1e-9 * p.k() * exx);   // ...every node >= h from an edge feels nothing
}

TEST(ClosedForm, LinearMomentumConservedToRoundOff) {
  Plate p({.nx = 26, .ny = 22, .disks = 4, .notch_fraction = 0.3});
  std::mt19937_64 rng(3);
  p.displace([&](double, double) {
    return std::pair{1e-4 * (static_cast<double>(rng() >> 11) * 0x1.0p-53 - 0.5),
                     1e-4 * (static_cast<double>(rng() >> 11) * 0x1.0p-53 - 0.5)};
  });
  p.forces();
  const double dt = 0.5 * criticalTimeStep(p.layout, p.physics, p.s.nodes, p.state);
  double scale = 0;
  for (int step = 0; step < 200; ++step) {
    advanceOneStep(p.layout, p.physics, p.s.nodes, p.state, {dt, 0.0});
    ExactSum px, py;
    double abs_sum = 0;
    for (int ly = 0; ly < p.s.sd.ny; ++ly)
      for (int lx = 0; lx < p.s.sd.nx; ++lx) {
        const std::size_t i = p.s.sd.index(lx, ly);
        px.add(p.s.nodes.vx[i]);
        py.add(p.s.nodes.vy[i]);
        abs_sum += std::abs(p.s.nodes.vx[i]) + std::abs(p.s.nodes.vy[i]);
      }
    scale = std::max(scale, abs_sum);
    ASSERT_LT(std::abs(px.value()) + std::abs(py.value()), 1e-12 * scale) << "step " << step;
  }
  EXPECT_GT(scale, 0.0);
}

// Largest |E(t) - E(0)| / E(0) over a fixed physical time, undamped.
double energyDrift(double dt_fraction, double* dt_used = nullptr) {
  Plate p({.nx = 24, .ny = 20, .disks = 3}, testing::testMaterials(2.0, 3.0));
  std::mt19937_64 rng(11);
  p.displace([&](double x, double y) {
    return std::pair{1e-5 * std::sin(3.1 * x) * std::cos(2.3 * y), 1e-5 * std::cos(1.7 * x + 0.4 * y)};
  });
  p.forces();
  const double dt_crit = criticalTimeStep(p.layout, p.physics, p.s.nodes, p.state);
  const double total_time = 40.0 * dt_crit;
  const double dt = dt_fraction * dt_crit;
  if (dt_used) *dt_used = dt;
  auto energy = [&] {
    return elasticEnergy(p.layout, p.physics, p.s.nodes, p.state).value() +
           kineticEnergy(p.s.nodes, p.physics, p.s.sd).value();
  };
  const double e0 = energy();
  double drift = 0;
  const int steps = static_cast<int>(std::lround(total_time / dt));
  for (int n = 0; n < steps; ++n) {
    advanceOneStep(p.layout, p.physics, p.s.nodes, p.state, {dt, 0.0});
    drift = std::max(drift, std::abs(energy() - e0) / e0);
  }
  return drift;
}

TEST(ClosedForm, VerletEnergyDriftBoundedAndShrinksWithTimeStep) {
  const double d1 = energyDrift(0.4), d2 = energyDrift(0.2), d3 = energyDrift(0.1);
  EXPECT_LT(d1, 0.05);
  // Second order: halving dt divides the energy error by ~4.
  EXPECT_GT(d1 / d2, 3.0);
  EXPECT_GT(d2 / d3, 3.0);
}

TEST(ClosedForm, DampingDissipatesEnergy) {
  Plate p({.nx = 20, .ny = 20});
  p.displace([](double x, double y) { return std::pair{1e-5 * std::sin(4 * x), 1e-5 * std::cos(3 * y)}; });
  p.forces();
  const double dt = 0.5 * criticalTimeStep(p.layout, p.physics, p.s.nodes, p.state);
  const double e0 = elasticEnergy(p.layout, p.physics, p.s.nodes, p.state).value();
  for (int n = 0; n < 2000; ++n) advanceOneStep(p.layout, p.physics, p.s.nodes, p.state, {dt, 0.05 / dt});
  const double e1 = elasticEnergy(p.layout, p.physics, p.s.nodes, p.state).value() +
                    kineticEnergy(p.s.nodes, p.physics, p.s.sd).value();
  EXPECT_LT(e1, 1e-3 * e0);
}

TEST(TimeStep, CriticalStepMatchesSillingAskariForInteriorNode) {
  Plate p({.nx = 20, .ny = 20});
  // Interior node: sum over the 28 offsets of k/|xi|; mass rho dx^2.
  double sum = 0;
  for (int k = 0; k < p.s.horizon.size(); ++k) sum += p.k() * p.s.horizon.invLength(k);
  const double expected = std::sqrt(2.0 * nodeMass(1.0, 0.1) / sum);
  // Edge nodes have fewer bonds, so the interior node is the binding one.
  EXPECT_NEAR(criticalTimeStep(p.layout, p.physics, p.s.nodes, p.state), expected, 1e-12 * expected);
  EXPECT_NO_THROW(checkTimeStep(0.9 * expected, expected, false));
  EXPECT_THROW(checkTimeStep(1.1 * expected, expected, false), std::invalid_argument);
  EXPECT_NO_THROW(checkTimeStep(1.1 * expected, expected, true));
  EXPECT_THROW(checkTimeStep(std::nan(""), expected, true), std::invalid_argument);
}

double growthAbove(double factor) {
  // The bound is conservative but real: well above it a perturbation grows
  // without limit (the measured threshold is in docs/accuracy.md).
  Plate p({.nx = 16, .ny = 16});
  p.displace([](double x, double y) { return std::pair{1e-9 * std::sin(40 * x + 7 * y), 1e-9 * std::cos(33 * y)}; });
  p.forces();
  const double dt = factor * criticalTimeStep(p.layout, p.physics, p.s.nodes, p.state);
  const double e0 = elasticEnergy(p.layout, p.physics, p.s.nodes, p.state).value();
  for (int n = 0; n < 400; ++n) advanceOneStep(p.layout, p.physics, p.s.nodes, p.state, {dt, 0.0});
  return elasticEnergy(p.layout, p.physics, p.s.nodes, p.state).value() / e0;
}

TEST(TimeStep, StepFarAboveTheBoundBlowsUp) {
  // Measured here: stable up to ~1.6 dt_crit, ratio > 1e9 from 1.8 on.
  EXPECT_LT(growthAbove(0.9), 10.0);
  EXPECT_FALSE(growthAbove(2.0) < 1e6);  // NaN or huge
}

}  // namespace
}  // namespace perigrain
