#include "harness/run/crack_pattern.hpp"

#include <cmath>
#include <numbers>

#include "kernel/grid.hpp"

namespace perigrain {

const char* CrackAtGrains::dominant() const {
  if (reached == 0) return "none";
  if (crossed >= deflected && crossed >= bypassed) return "crossed";
  return deflected >= bypassed ? "deflected" : "bypassed";
}

int bondsCrossingUnitLine(const HorizonStencil& h) {
  int n = 0;
  for (int k = 0; k < h.size(); ++k)
    if (h.offset(k).oy > 0) n += h.offset(k).oy;
  return n;
}

namespace {

struct GrainShape {
  double sx = 0, sy = 0;
  std::int64_t nodes = 0;
  bool cut = false;  // touches an edge of the grid
  double cx = 0, cy = 0, r = 0;
  std::int64_t inside_breaks = 0, interface_breaks = 0;
  bool reached = false;
};

std::vector<GrainShape> grainShapes(const BrokenBondMap& map) {
  std::vector<GrainShape> g;
  for (int iy = 0; iy < map.ny; ++iy)
    for (int ix = 0; ix < map.nx; ++ix) {
      const std::size_t i = static_cast<std::size_t>(iy) * map.nx + ix;
      if (map.phase[i] != kPhaseGrain || map.grain[i] < 0) continue;
      const auto id = static_cast<std::size_t>(map.grain[i]);
      if (id >= g.size()) g.resize(id + 1);
      g[id].sx += ix;
      g[id].sy += iy;
      ++g[id].nodes;
      g[id].cut = g[id].cut || ix == 0 || iy == 0 || ix == map.nx - 1 || iy == map.ny - 1;
    }
  for (GrainShape& s : g)
    if (s.nodes > 0) {
      s.cx = s.sx / s.nodes;
      s.cy = s.sy / s.nodes;
      s.r = std::sqrt(static_cast<double>(s.nodes) / std::numbers::pi);
    }
  return g;
}

}  // namespace

CrackAtGrains crackAtGrains(const BrokenBondMap& map, const HorizonStencil& h) {
  std::vector<GrainShape> g = grainShapes(map);
  const double reach = h.horizon() / h.dx();
  const auto grainOf = [&](int x, int y) {
    const std::size_t i = static_cast<std::size_t>(y) * map.nx + x;
    return map.phase[i] == kPhaseGrain ? map.grain[i] : -1;
  };
  for (const BrokenBond& b : map.bonds) {
    const double mx = 0.5 * (b.ix + b.jx), my = 0.5 * (b.iy + b.jy);
    const std::int32_t gi = grainOf(b.ix, b.iy), gj = grainOf(b.jx, b.jy);
    for (GrainShape& s : g) {
      if (s.nodes == 0) continue;
      const double d = std::hypot(mx - s.cx, my - s.cy);
      if (d <= s.r + reach) s.reached = true;
    }
    if (gi >= 0 && gi == gj) {
      ++g[static_cast<std::size_t>(gi)].inside_breaks;
    } else {
      if (gi >= 0) ++g[static_cast<std::size_t>(gi)].interface_breaks;
      if (gj >= 0) ++g[static_cast<std::size_t>(gj)].interface_breaks;
    }
  }
  CrackAtGrains c;
  const double n_line = bondsCrossingUnitLine(h);
  for (const GrainShape& s : g) {
    if (s.nodes == 0 || s.cut) continue;
    ++c.grains;
    if (!s.reached) continue;
    ++c.reached;
    const double crack_bonds = kCrackLength * s.r * n_line;  // a crack of length kCrackLength·r
    if (static_cast<double>(s.inside_breaks) >= crack_bonds)
      ++c.crossed;
    else if (static_cast<double>(s.interface_breaks) >= crack_bonds)
      ++c.deflected;
    else
      ++c.bypassed;
  }
  return c;
}

}  // namespace perigrain
