#include "harness/parallel/decomposition.hpp"

#include <stdexcept>
#include <string>

namespace perigrain {

Subdomain Decomposition::subdomain(int rank) const {
  const auto [cx, cy] = coordsOf(rank);
  const int x0 = static_cast<int>(static_cast<long>(nx_global) * cx / px);
  const int x1 = static_cast<int>(static_cast<long>(nx_global) * (cx + 1) / px);
  const int y0 = static_cast<int>(static_cast<long>(ny_global) * cy / py);
  const int y1 = static_cast<int>(static_cast<long>(ny_global) * (cy + 1) / py);
  return Subdomain{nx_global, ny_global, x0, y0, x1 - x0, y1 - y0, ghost, dx};
}

std::array<bool, 4> Decomposition::hasNeighbour(int rank) const {
  const auto [cx, cy] = coordsOf(rank);
  return {cx > 0, cx + 1 < px, cy > 0, cy + 1 < py};
}

Decomposition makeDecomposition(int nx, int ny, int ghost, double dx, int px, int py) {
  if (px < 1 || py < 1) throw std::invalid_argument("decomposition: px and py must be >= 1");
  // The smallest block has floor(n/p) nodes along that axis.
  if (nx / px < ghost || ny / py < ghost)
    throw std::invalid_argument("decomposition: " + std::to_string(nx) + " x " + std::to_string(ny) + " nodes over " +
                                std::to_string(px) + " x " + std::to_string(py) +
                                " ranks leaves a block narrower than the ghost width " + std::to_string(ghost) +
                                "; use fewer ranks or a larger grid");
  return Decomposition{px, py, nx, ny, ghost, dx};
}

NodeFields extractSubdomain(const NodeFields& global, const Subdomain& gsd, const Subdomain& local) {
  NodeFields out(local.paddedSize());
  for (int ly = -local.ghost; ly < local.ny + local.ghost; ++ly)
    for (int lx = -local.ghost; lx < local.nx + local.ghost; ++lx) {
      if (!local.insideGlobal(lx, ly)) continue;
      const int gx = local.x0 + lx - gsd.x0, gy = local.y0 + ly - gsd.y0;
      const std::size_t i = local.index(lx, ly), g = gsd.index(gx, gy);
      out.ux[i] = global.ux[g];
      out.uy[i] = global.uy[g];
      out.vx[i] = global.vx[g];
      out.vy[i] = global.vy[g];
      out.fx[i] = global.fx[g];
      out.fy[i] = global.fy[g];
      out.phase[i] = global.phase[g];
      out.grain[i] = global.grain[g];
      out.damage[i] = global.damage[g];
      out.constraint[i] = global.constraint[g];
    }
  return out;
}

}  // namespace perigrain
