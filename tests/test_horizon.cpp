// The horizon family against a brute-force N^2 oracle (as Cabana's neighbour
// list tests do): every layout must visit exactly the bonds |xi| <= h of B0,
// cut by free edges, voids and the notch, each node's in canonical order.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <tuple>
#include <vector>

#include "kernel/force_kernel.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

TEST(Horizon, TwentyEightNeighboursAtThreeSpacings) {
  HorizonStencil h(3.0, 0.5);
  EXPECT_EQ(h.size(), 28);
  EXPECT_EQ(h.forwardCount(), 14);
  EXPECT_EQ(h.ghostWidth(), 3);
  // Offsets on the horizon itself (|xi| = 3 dx) are kept, (1,3) is out.
  auto has = [&](int ox, int oy) {
    for (int k = 0; k < h.size(); ++k)
      if (h.offset(k).ox == ox && h.offset(k).oy == oy) return true;
    return false;
  };
  EXPECT_TRUE(has(0, 3));
  EXPECT_TRUE(has(2, 2));
  EXPECT_FALSE(has(1, 3));
  EXPECT_FALSE(has(0, 0));
}

TEST(Horizon, NeighbourCountsForOtherHorizons) {
  // Counts of lattice points 0 < i^2 + j^2 <= m^2 (Gauss circle problem).
  EXPECT_EQ(HorizonStencil(1.0, 1.0).size(), 4);
  EXPECT_EQ(HorizonStencil(2.0, 1.0).size(), 12);
  EXPECT_EQ(HorizonStencil(4.0, 1.0).size(), 48);
  EXPECT_EQ(HorizonStencil(5.0, 1.0).size(), 80);
  EXPECT_THROW(HorizonStencil(0.5, 1.0), std::invalid_argument);
}

TEST(Horizon, CanonicalOrderIsLexicographicAndAntisymmetric) {
  for (double m : {1.0, 2.5, 3.0, 4.2}) {
    HorizonStencil h(m, 1.0);
    for (int k = 0; k < h.size(); ++k) {
      const Offset& a = h.offset(k);
      const Offset& b = h.offset(h.opposite(k));
      EXPECT_EQ(a.ox, -b.ox);
      EXPECT_EQ(a.oy, -b.oy);
      EXPECT_EQ(h.forwardIndex(k), h.forwardIndex(h.opposite(k)));
      EXPECT_EQ(h.length(k), h.length(h.opposite(k)));  // bitwise
      if (k + 1 < h.size()) {
        EXPECT_TRUE(std::tie(a.oy, a.ox) < std::tie(h.offset(k + 1).oy, h.offset(k + 1).ox));
      }
      EXPECT_EQ(h.isForward(k), a.oy > 0 || (a.oy == 0 && a.ox > 0));
    }
  }
}

// Records every directed visit of intact bonds: (i, j) and the k sequence per node.
struct RecordingVisitor {
  const BondState* state;
  std::vector<std::tuple<std::size_t, std::size_t, int>> visits;
  void bond(std::size_t i, std::size_t j, int k, std::size_t slot) {
    if (state->intact(slot)) visits.emplace_back(i, j, k);
  }
};

using Pair = std::pair<std::size_t, std::size_t>;

// Brute force: all ordered pairs of present owned nodes within the horizon
// (distance from positions, not from the offset table), not cut by the notch.
std::set<Pair> oracleBonds(const testing::TestSample& s) {
  std::set<Pair> out;
  const double h = s.horizon.horizon();
  for (int ay = 0; ay < s.sd.ny; ++ay)
    for (int ax = 0; ax < s.sd.nx; ++ax)
      for (int by = 0; by < s.sd.ny; ++by)
        for (int bx = 0; bx < s.sd.nx; ++bx) {
          if (ax == bx && ay == by) continue;
          const std::size_t a = s.sd.index(ax, ay), b = s.sd.index(bx, by);
          if (s.nodes.phase[a] == kPhaseVoid || s.nodes.phase[b] == kPhaseVoid) continue;
          const double xa = s.sd.positionX(ax), ya = s.sd.positionY(ay), xb = s.sd.positionX(bx), yb = s.sd.positionY(by);
          const double d = std::hypot(xb - xa, yb - ya);
          if (d > h * (1 + 1e-12)) continue;
          if (s.notch.cuts(xa, ya, xb, yb)) continue;
          out.emplace(a, b);
        }
  return out;
}

template <class L>
void expectLayoutMatchesOracle(const L& layout, const testing::TestSample& s, const std::set<Pair>& oracle) {
  const BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  RecordingVisitor v{&state, {}};
  layout.traverse(NodeBox::owned(s.sd), v);
  std::set<Pair> seen;
  std::vector<int> last_k(s.sd.paddedSize(), -1);
  for (auto [i, j, k] : v.visits) {
    EXPECT_TRUE(seen.emplace(i, j).second) << L::kName << ": bond visited twice";
    EXPECT_GT(k, last_k[i]) << L::kName << ": node " << i << " not visited in canonical order";
    last_k[i] = k;
  }
  EXPECT_EQ(seen, oracle) << L::kName;
}

class HorizonOracle : public ::testing::TestWithParam<int> {};

TEST_P(HorizonOracle, LayoutsVisitExactlyTheOracleBonds) {
  testing::TestSampleOptions o;
  o.nx = 17;
  o.ny = 14;
  o.notch_fraction = GetParam() >= 1 ? 0.4 : 0.0;
  o.holes = GetParam() >= 2 ? 6 : 0;
  o.m = GetParam() >= 3 ? 2.6 : 3.0;
  const auto s = testing::makeTestSample(o);
  const auto oracle = oracleBonds(s);
  ASSERT_GT(oracle.size(), 1000u);
  expectLayoutMatchesOracle(GridStencilLayout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch}), s, oracle);
  expectLayoutMatchesOracle(HorizonMaskLayout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch}), s, oracle);
  expectLayoutMatchesOracle(CsrLayout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch}), s, oracle);
}

INSTANTIATE_TEST_SUITE_P(FreeEdgesNotchVoidsHorizon, HorizonOracle, ::testing::Values(0, 1, 2, 3));

TEST(HorizonOracle, InteriorNodeHas28BondsAndCornerHasFewer) {
  testing::TestSampleOptions o;
  o.nx = 12;
  o.ny = 12;
  const auto s = testing::makeTestSample(o);
  const auto oracle = oracleBonds(s);
  auto degree = [&](int lx, int ly) {
    std::size_t i = s.sd.index(lx, ly), n = 0;
    for (auto& p : oracle) n += p.first == i;
    return n;
  };
  EXPECT_EQ(degree(6, 6), 28u);
  EXPECT_EQ(degree(0, 0), 10u);  // quarter disk: offsets with ox, oy >= 0, |xi| <= 3
}

TEST(HorizonOracle, NotchCutsBondsAcrossItsLineOnly) {
  testing::TestSampleOptions o;
  o.nx = 20;
  o.ny = 12;
  o.notch_fraction = 0.5;
  const auto s = testing::makeTestSample(o);
  const auto oracle = oracleBonds(s);
  // A node right below the notch at x = 2 loses its upward bonds that cross the slit.
  const std::size_t below = s.sd.index(2, 5), above = s.sd.index(2, 6), far_above = s.sd.index(15, 6),
                    far_below = s.sd.index(15, 5);
  EXPECT_FALSE(oracle.count({below, above}));
  EXPECT_TRUE(oracle.count({far_below, far_above}));
}

}  // namespace
}  // namespace perigrain
