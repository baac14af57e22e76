// kernel/halo_pack.hpp: the ghost rows/columns of ux, uy packed into one buffer
// and unpacked on the other side. Two subdomains side by side (and one above
// the other) of one global field: after the two-phase exchange every ghost of
// each holds exactly the neighbour's owned value, corners included.
#include <gtest/gtest.h>

#include <vector>

#include "kernel/halo_pack.hpp"
#include "layouts/grid_stencil_layout.hpp"

namespace perigrain {
namespace {

double fieldX(int gx, int gy) { return 1000.0 * gy + gx + 0.25; }
double fieldY(int gx, int gy) { return -(1000.0 * gx + gy) - 0.5; }

TEST(HaloPack, FourBlocksExchangeEveryGhostIncludingCorners) {
  const int nxg = 40, nyg = 30, bx = 20, by = 15;
  const HorizonStencil h(3.0, 0.1);
  const int g = h.ghostWidth();
  std::vector<Subdomain> sd;
  std::vector<GridStencilLayout> layouts;
  std::vector<NodeFields> nodes;
  for (int j = 0; j < 2; ++j)
    for (int i = 0; i < 2; ++i) {
      sd.push_back(Subdomain{nxg, nyg, i * bx, j * by, bx, by, g, 0.1});
      layouts.emplace_back(sd.back(), h);
      nodes.emplace_back(sd.back().paddedSize());
      NodeFields& n = nodes.back();
      for (std::size_t k = 0; k < n.size(); ++k) n.ux[k] = n.uy[k] = 1e300;  // stale ghosts
      for (int ly = 0; ly < by; ++ly)
        for (int lx = 0; lx < bx; ++lx) {
          const std::size_t k = sd.back().index(lx, ly);
          n.ux[k] = fieldX(i * bx + lx, j * by + ly);
          n.uy[k] = fieldY(i * bx + lx, j * by + ly);
        }
    }
  // Block b = 2j + i; the neighbour of b across `side` and the side it receives on.
  auto neighbour = [](int b, HaloSide side) {
    const int i = b % 2, j = b / 2;
    switch (side) {
      case HaloSide::Left: return i > 0 ? b - 1 : -1;
      case HaloSide::Right: return i < 1 ? b + 1 : -1;
      case HaloSide::Bottom: return j > 0 ? b - 2 : -1;
      case HaloSide::Top: return j < 1 ? b + 2 : -1;
    }
    return -1;
  };
  const HaloSide opposite[4] = {HaloSide::Right, HaloSide::Left, HaloSide::Top, HaloSide::Bottom};
  for (int phase = 0; phase < 2; ++phase) {
    std::vector<std::vector<double>> sent(4 * 4);
    for (int b = 0; b < 4; ++b)
      for (int side = 2 * phase; side < 2 * phase + 2; ++side) {
        const NodeBox box = haloSendBox(sd[b], static_cast<HaloSide>(side));
        sent[4 * b + side].resize(haloDoubles(box));
        EXPECT_EQ(packHalo(layouts[b], nodes[b], box, sent[4 * b + side].data()), haloDoubles(box));
      }
    for (int b = 0; b < 4; ++b)
      for (int side = 2 * phase; side < 2 * phase + 2; ++side) {
        const int nb = neighbour(b, static_cast<HaloSide>(side));
        if (nb < 0) continue;
        // b's send towards `side` fills nb's ghosts on the opposite side.
        const NodeBox recv = haloRecvBox(sd[nb], opposite[side]);
        ASSERT_EQ(haloDoubles(recv), sent[4 * b + side].size());
        unpackHalo(layouts[nb], nodes[nb], recv, sent[4 * b + side].data());
      }
  }
  int checked = 0;
  for (int b = 0; b < 4; ++b)
    for (int ly = -g; ly < by + g; ++ly)
      for (int lx = -g; lx < bx + g; ++lx) {
        const int gx = sd[b].x0 + lx, gy = sd[b].y0 + ly;
        if (gx < 0 || gx >= nxg || gy < 0 || gy >= nyg) continue;
        const std::size_t k = sd[b].index(lx, ly);
        ASSERT_EQ(nodes[b].ux[k], fieldX(gx, gy)) << "block " << b << " (" << lx << "," << ly << ")";
        ASSERT_EQ(nodes[b].uy[k], fieldY(gx, gy)) << "block " << b << " (" << lx << "," << ly << ")";
        ++checked;
      }
  EXPECT_EQ(checked, 4 * (bx + g) * (by + g));  // every present node, ghosts and the diagonal corner
}

}  // namespace
}  // namespace perigrain
