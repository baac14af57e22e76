// The crack-pattern classification (harness/run/crack_pattern.hpp) on grids built by
// hand: one disk grain and a straight crack placed through it, along its interface,
// past it and far from it; a grain cut by an edge; the lattice count n_line.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>

#include "harness/run/crack_pattern.hpp"
#include "kernel/grid.hpp"

namespace perigrain {
namespace {

constexpr int kN = 64;
constexpr double kCx = 32, kCy = 32, kR = 8.5;

// A kN x kN grid of matrix with a disk grain (id 0) of radius kR at (cx, cy).
BrokenBondMap diskGrain(double cx = kCx, double cy = kCy) {
  BrokenBondMap m;
  m.nx = m.ny = kN;
  m.phase.assign(kN * kN, kPhaseMatrix);
  m.grain.assign(kN * kN, -1);
  for (int y = 0; y < kN; ++y)
    for (int x = 0; x < kN; ++x)
      if (std::hypot(x - cx, y - cy) <= kR) {
        m.phase[y * kN + x] = kPhaseGrain;
        m.grain[y * kN + x] = 0;
      }
  return m;
}

// Breaks every bond of the m = 3 family that crosses the line between rows
// `row - 1` and `row` and for which keep(owner, partner) holds.
void crackAlongRow(BrokenBondMap& m, const HorizonStencil& h, int row,
                   const std::function<bool(int, int, int, int)>& keep) {
  for (int k = 0; k < h.size(); ++k) {
    const Offset& o = h.offset(k);
    if (o.oy <= 0) continue;
    for (int iy = row - o.oy; iy < row; ++iy)
      for (int ix = 0; ix < kN; ++ix) {
        const int jx = ix + o.ox, jy = iy + o.oy;
        if (jx < 0 || jx >= kN || iy < 0 || jy >= kN) continue;
        if (keep(ix, iy, jx, jy)) m.bonds.push_back({ix, iy, jx, jy});
      }
  }
}

bool inGrain(const BrokenBondMap& m, int x, int y) { return m.phase[y * kN + x] == kPhaseGrain; }

TEST(CrackPattern, BondsCrossingAUnitLineAreTheLatticeSum) {
  // m = 3: offsets with oy = 1 (|ox| <= 2), 2 (|ox| <= 2), 3 (ox = 0): 5·1 + 5·2 + 1·3.
  EXPECT_EQ(bondsCrossingUnitLine(HorizonStencil(3.0, 1.0)), 18);
  // m = 2: oy = 1 (|ox| <= 1), 2 (ox = 0): 3·1 + 1·2.
  EXPECT_EQ(bondsCrossingUnitLine(HorizonStencil(2.0, 0.5)), 5);
}

TEST(CrackPattern, ACrackThroughTheGrainCrossesIt) {
  const HorizonStencil h(3.0, 1.0);
  BrokenBondMap m = diskGrain();
  crackAlongRow(m, h, 33, [](int, int, int, int) { return true; });
  const CrackAtGrains c = crackAtGrains(m, h);
  EXPECT_EQ(c.grains, 1);
  EXPECT_EQ(c.reached, 1);
  EXPECT_EQ(c.crossed, 1);
  EXPECT_STREQ(c.dominant(), "crossed");
}

TEST(CrackPattern, ACrackAroundTheGrainIsDeflected) {
  const HorizonStencil h(3.0, 1.0);
  BrokenBondMap m = diskGrain();
  // The matrix bonds across the row, and every bond between the grain's upper half
  // and the matrix: the crack leaves the line and runs along the interface.
  crackAlongRow(m, h, 33, [&](int ix, int iy, int jx, int jy) { return !inGrain(m, ix, iy) && !inGrain(m, jx, jy); });
  for (int k = 0; k < h.size(); ++k) {
    const Offset& o = h.offset(k);
    for (int iy = 0; iy < kN; ++iy)
      for (int ix = 0; ix < kN; ++ix) {
        const int jx = ix + o.ox, jy = iy + o.oy;
        if (k < h.forwardCount() || jx < 0 || jx >= kN || jy < 0 || jy >= kN) continue;
        if (inGrain(m, ix, iy) != inGrain(m, jx, jy) && 0.5 * (iy + jy) >= kCy) m.bonds.push_back({ix, iy, jx, jy});
      }
  }
  const CrackAtGrains c = crackAtGrains(m, h);
  EXPECT_EQ(c.reached, 1);
  EXPECT_EQ(c.deflected, 1);
  EXPECT_STREQ(c.dominant(), "deflected");
}

TEST(CrackPattern, ACrackPastTheGrainWithinAHorizonBypassesIt) {
  const HorizonStencil h(3.0, 1.0);
  BrokenBondMap m = diskGrain();
  // The line 2 nodes beyond the grain's edge: within r + h of its centre.
  crackAlongRow(m, h, static_cast<int>(kCy + kR) + 2, [&](int ix, int iy, int jx, int jy) {
    return !inGrain(m, ix, iy) && !inGrain(m, jx, jy);
  });
  const CrackAtGrains c = crackAtGrains(m, h);
  EXPECT_EQ(c.reached, 1);
  EXPECT_EQ(c.bypassed, 1);
  EXPECT_STREQ(c.dominant(), "bypassed");
}

TEST(CrackPattern, AFarCrackReachesNothingAndCutGrainsAreLeftOut) {
  const HorizonStencil h(3.0, 1.0);
  BrokenBondMap m = diskGrain();
  crackAlongRow(m, h, 60, [](int, int, int, int) { return true; });
  CrackAtGrains c = crackAtGrains(m, h);
  EXPECT_EQ(c.grains, 1);
  EXPECT_EQ(c.reached, 0);
  EXPECT_STREQ(c.dominant(), "none");

  BrokenBondMap cut = diskGrain(3.0, kCy);  // reaches past x = 0
  crackAlongRow(cut, h, 33, [](int, int, int, int) { return true; });
  c = crackAtGrains(cut, h);
  EXPECT_EQ(c.grains, 0);
  EXPECT_EQ(c.reached, 0);
}

}  // namespace
}  // namespace perigrain
