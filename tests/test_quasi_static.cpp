// What the quasi-static control asks of a state (kernel/quasi_static.hpp),
// against closed forms on a homogeneous plate.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>

#include "kernel/quasi_static.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

struct Plate {
  testing::TestSample s;
  BondPhysics physics;
  GridStencilLayout layout;
  BondState state;
  explicit Plate(testing::TestSampleOptions o)
      : s(testing::makeTestSample(o)), physics(testing::testMaterials(), o.dx, o.m * o.dx),
        layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch}), state(makeInitialBondState(layout, s.nodes, s.notch)) {}
  // u_x = strain·x, v_x = rate·x: every bond along x has stretch `strain` and
  // stretch rate `rate` exactly; a bond at angle theta stretches by about
  // strain·cos²(theta) <= 0.9·strain (the closest to x is (3, 1)).
  void stretchAlongX(double strain, double rate) {
    for (int ly = 0; ly < s.sd.ny; ++ly)
      for (int lx = 0; lx < s.sd.nx; ++lx) {
        const std::size_t i = s.sd.index(lx, ly);
        s.nodes.ux[i] = strain * s.sd.positionX(lx);
        s.nodes.vx[i] = rate * s.sd.positionX(lx);
      }
  }
  double s0() const { return physics.constants(BondClass::Matrix).s0; }
};

// Directed visits of the bonds along x (offsets (±1..3, 0)) of an nx × ny plate.
std::int64_t xBondVisits(int nx, int ny) {
  std::int64_t n = 0;
  for (int k = 1; k <= 3; ++k) n += 2 * static_cast<std::int64_t>(nx - k) * ny;
  return n;
}

TEST(StretchingNearCritical, CountsTheBondsWithinTheMarginThatStillStretch) {
  Plate p({.nx = 12, .ny = 9});
  const double s0 = p.s0();
  p.stretchAlongX(0.995 * s0, 1e-3 * s0);
  EXPECT_EQ(stretchingNearCritical(p.layout, p.physics, p.s.nodes, p.state, 0.01), xBondVisits(12, 9));
  // Outside the margin: none.
  EXPECT_EQ(stretchingNearCritical(p.layout, p.physics, p.s.nodes, p.state, 0.004), 0);
  // Closing bonds are not stretching towards s0.
  p.stretchAlongX(0.995 * s0, -1e-3 * s0);
  EXPECT_EQ(stretchingNearCritical(p.layout, p.physics, p.s.nodes, p.state, 0.01), 0);
}

// A bond at 0.995·s0 stretching at r reaches s0 after 0.005·s0 / r: with less
// motion to come than that it is no threat to the equilibrium.
TEST(StretchingNearCritical, OnlyBondsTheRemainingMotionCarriesToBreakingCount) {
  Plate p({.nx = 12, .ny = 9});
  const double s0 = p.s0(), rate = 1e-3 * s0;
  p.stretchAlongX(0.995 * s0, rate);
  const double time_to_s0 = 0.005 * s0 / rate;
  EXPECT_EQ(stretchingNearCritical(p.layout, p.physics, p.s.nodes, p.state, 0.01, 0.5 * time_to_s0), 0);
  EXPECT_EQ(stretchingNearCritical(p.layout, p.physics, p.s.nodes, p.state, 0.01, 2.0 * time_to_s0),
            xBondVisits(12, 9));
  EXPECT_EQ(stretchingNearCritical(p.layout, p.physics, p.s.nodes, p.state, 0.01,
                                   std::numeric_limits<double>::infinity()),
            xBondVisits(12, 9));
}

}  // namespace
}  // namespace perigrain
