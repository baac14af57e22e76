// kernel/halo_pack.hpp: the ghost rows/columns of ux, uy packed into one buffer
// per neighbour and unpacked on the other side, as harness/ exchanges them. Four
// subdomains in a 2 x 2 block of one global field: after one exchange with the
// (up to) eight neighbours every ghost of each holds exactly the neighbour's
// owned value, the corners (from the diagonal neighbour) included.
#include <gtest/gtest.h>

#include <vector>

#include "kernel/halo_pack.hpp"

namespace perigrain {
namespace {

double fieldX(int gx, int gy) { return 1000.0 * gy + gx + 0.25; }
double fieldY(int gx, int gy) { return -(1000.0 * gx + gy) - 0.5; }

TEST(HaloPack, FourBlocksExchangeEveryGhostIncludingCorners) {
  const int nxg = 40, nyg = 30, bx = 20, by = 15;
  const HorizonStencil h(3.0, 0.1);
  const int g = h.ghostWidth();
  std::vector<Subdomain> sd;
  std::vector<NodeFields> nodes;
  for (int j = 0; j < 2; ++j)
    for (int i = 0; i < 2; ++i) {
      sd.push_back(Subdomain{nxg, nyg, i * bx, j * by, bx, by, g, 0.1});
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
  // Block b = 2j + i; its neighbour in direction (dx, dy), or -1.
  auto neighbour = [](int b, int dx, int dy) {
    const int i = b % 2 + dx, j = b / 2 + dy;
    return i < 0 || i > 1 || j < 0 || j > 1 ? -1 : 2 * j + i;
  };
  // Every block packs towards each neighbour; the neighbour unpacks the buffer
  // into its ghosts that face back (direction (-dx, -dy)).
  int messages = 0;
  std::vector<std::vector<double>> sent;
  std::vector<std::pair<int, HaloBoxes>> receivers;
  for (int b = 0; b < 4; ++b)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const int nb = neighbour(b, dx, dy);
        if ((dx == 0 && dy == 0) || nb < 0) continue;
        const HaloBoxes mine = haloBoxes(sd[b], dx, dy), theirs = haloBoxes(sd[nb], -dx, -dy);
        sent.emplace_back(haloDoubles(mine.send));
        EXPECT_EQ(packHalo(sd[b], nodes[b], mine.send, sent.back().data()), haloDoubles(mine.send));
        ASSERT_EQ(haloDoubles(theirs.recv), sent.back().size());
        receivers.emplace_back(nb, theirs);
        ++messages;
      }
  EXPECT_EQ(messages, 4 * 3);  // each block of a 2 x 2 has three neighbours
  for (std::size_t m = 0; m < sent.size(); ++m) {
    const auto& [nb, boxes] = receivers[m];
    EXPECT_EQ(unpackHalo(sd[nb], nodes[nb], boxes.recv, sent[m].data()), sent[m].size());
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
