// Small samples for the tests: a rectangular grid in one subdomain, optional
// random disks of grain phase, optional notch and grips.
#pragma once
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"
#include "kernel/materials.hpp"

namespace perigrain::testing {

struct TestSample {
  Subdomain sd;
  HorizonStencil horizon;
  NodeFields nodes;
  Notch notch;
};

struct TestSampleOptions {
  int nx = 40, ny = 30;
  double dx = 0.1;
  double m = 3.0;
  int disks = 0;           // random grains
  double disk_radius = 0;  // in dx units (0 => 0.12 of the shorter side)
  double notch_fraction = 0.0;  // notch length / width, at mid-height
  bool grips = false;      // top/bottom ghost-width rows are grips
  int holes = 0;           // random void nodes
  std::uint64_t seed = 7;
};

inline TestSample makeTestSample(const TestSampleOptions& o) {
  HorizonStencil h(o.m, o.dx);
  Subdomain sd = Subdomain::whole(o.nx, o.ny, h.ghostWidth(), o.dx);
  NodeFields nodes(sd.paddedSize());
  std::mt19937_64 rng(o.seed);
  auto uniform = [&rng] { return static_cast<double>(rng() >> 11) * 0x1.0p-53; };
  struct C { double x, y, r; };
  std::vector<C> disks;
  const double r0 = o.disk_radius > 0 ? o.disk_radius * o.dx : 0.12 * std::min(o.nx, o.ny) * o.dx;
  for (int d = 0; d < o.disks; ++d) disks.push_back({uniform() * o.nx * o.dx, uniform() * o.ny * o.dx, r0 * (0.8 + 0.4 * uniform())});
  for (int ly = 0; ly < o.ny; ++ly)
    for (int lx = 0; lx < o.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      nodes.phase[i] = kPhaseMatrix;
      nodes.grain[i] = -1;
      const double x = sd.positionX(lx), y = sd.positionY(ly);
      for (int d = 0; d < static_cast<int>(disks.size()); ++d) {
        const double ddx = x - disks[d].x, ddy = y - disks[d].y;
        if (ddx * ddx + ddy * ddy < disks[d].r * disks[d].r) {
          nodes.phase[i] = kPhaseGrain;
          nodes.grain[i] = d;
        }
      }
      if (o.grips) {
        if (ly < sd.ghost) nodes.constraint[i] = kGripBottom;
        if (ly >= o.ny - sd.ghost) nodes.constraint[i] = kGripTop;
      }
    }
  for (int hcount = 0; hcount < o.holes; ++hcount) {
    const int lx = static_cast<int>(uniform() * o.nx), ly = sd.ghost + static_cast<int>(uniform() * (o.ny - 2 * sd.ghost));
    nodes.phase[sd.index(lx, ly)] = kPhaseVoid;
  }
  Notch notch{o.notch_fraction * o.nx * o.dx, 0.5 * o.ny * o.dx};
  return {sd, h, std::move(nodes), notch};
}

inline MaterialModel testMaterials(double psi = 0.5, double eg = 1.0) {
  MaterialModel m;
  m.matrix = {1.0, 1.0e-4, 1.0};
  m.grain = {eg, psi * psi * 1.0e-4 / eg, 1.0};  // Kg = psi·Km with K = sqrt(E G)
  return m;
}

}  // namespace perigrain::testing
