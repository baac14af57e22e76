#include "harness/sample/meshing.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace perigrain {

MeshedSample meshDisks(const std::vector<Disk>& disks, double width, double height, int nodes_per_diameter) {
  if (nodes_per_diameter < 1) throw std::invalid_argument("meshDisks: nodes_per_diameter must be >= 1");
  if (!(width > 0 && height > 0)) throw std::invalid_argument("meshDisks: width and height must be > 0");
  MeshedSample m;
  m.dx = 1.0 / nodes_per_diameter;
  m.nx = static_cast<int>(std::lround(width / m.dx));
  m.ny = static_cast<int>(std::lround(height / m.dx));
  if (m.nx < 1 || m.ny < 1) throw std::invalid_argument("meshDisks: box smaller than one node");
  const std::size_t count = static_cast<std::size_t>(m.nx) * m.ny;
  m.phase.assign(count, kPhaseMatrix);
  m.grain.assign(count, -1);
  // Squared distance from each node to the centre of the disk that owns it, for the
  // nearest-centre rule where disks overlap.
  std::vector<double> owner_d2(count, std::numeric_limits<double>::infinity());
  const double dx = m.dx;
  for (std::size_t g = 0; g < disks.size(); ++g) {
    const Disk& d = disks[g];
    if (!(d.r > 0)) continue;
    // Nodes with (i + 0.5) dx in (x - r, x + r): i in (x - r)/dx - 0.5 .. (x + r)/dx - 0.5.
    // The bounds are widened by one node; the exact test below decides.
    const int ix0 = std::max(0, static_cast<int>(std::floor((d.x - d.r) / dx - 0.5)) - 1);
    const int ix1 = std::min(m.nx - 1, static_cast<int>(std::ceil((d.x + d.r) / dx - 0.5)) + 1);
    const int iy0 = std::max(0, static_cast<int>(std::floor((d.y - d.r) / dx - 0.5)) - 1);
    const int iy1 = std::min(m.ny - 1, static_cast<int>(std::ceil((d.y + d.r) / dx - 0.5)) + 1);
    const double r2 = d.r * d.r;
    for (int iy = iy0; iy <= iy1; ++iy) {
      const double py = (iy + 0.5) * dx - d.y;
      for (int ix = ix0; ix <= ix1; ++ix) {
        const double px = (ix + 0.5) * dx - d.x;
        const double d2 = px * px + py * py;
        if (d2 >= r2) continue;  // strictly inside only
        const std::size_t k = static_cast<std::size_t>(iy) * m.nx + ix;
        if (d2 < owner_d2[k]) {  // nearest centre wins; equal distance keeps the lower id
          owner_d2[k] = d2;
          m.grain[k] = static_cast<std::int32_t>(g);
          m.phase[k] = kPhaseGrain;
        }
      }
    }
  }
  std::size_t grain_nodes = 0;
  for (std::uint8_t p : m.phase) grain_nodes += p;
  m.meshed_phi = static_cast<double>(grain_nodes) / static_cast<double>(count);
  return m;
}

}  // namespace perigrain
