// The regular grid, one rectangular subdomain of it with ghost layers, the node
// fields that live on it, and the notch that cuts bonds.
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "kernel/horizon.hpp"
#include "kernel/materials.hpp"

namespace perigrain {

// A rectangular block [x0, x0+nx) x [y0, y0+ny) of the global nx_global x ny_global
// grid, padded with `ghost` = ceil(m) layers on every side so that every bond of an
// owned node ends inside the padded array. Padded arrays are row-major with
// stride() entries per row; local coordinates (lx, ly) run over [-ghost, n + ghost).
// Node (gx, gy) sits at ((gx + 0.5)·dx, (gy + 0.5)·dx); y grows upward.
// The kernel and the layouts only ever see one Subdomain; MPI (harness/) decides
// how the global grid is cut and fills the ghosts.
struct Subdomain {
  int nx_global = 0, ny_global = 0;
  int x0 = 0, y0 = 0;  // global index of the first owned node
  int nx = 0, ny = 0;  // owned nodes per row / rows
  int ghost = 0;
  double dx = 0.0;

  static Subdomain whole(int nx, int ny, int ghost, double dx) { return {nx, ny, 0, 0, nx, ny, ghost, dx}; }

  int stride() const { return nx + 2 * ghost; }
  int paddedRows() const { return ny + 2 * ghost; }
  std::size_t paddedSize() const { return static_cast<std::size_t>(stride()) * paddedRows(); }
  std::size_t ownedCount() const { return static_cast<std::size_t>(nx) * ny; }
  std::size_t index(int lx, int ly) const {
    return static_cast<std::size_t>(ly + ghost) * stride() + static_cast<std::size_t>(lx + ghost);
  }
  int localX(std::size_t i) const { return static_cast<int>(i % stride()) - ghost; }
  int localY(std::size_t i) const { return static_cast<int>(i / stride()) - ghost; }
  bool isOwned(std::size_t i) const {
    const int lx = localX(i), ly = localY(i);
    return lx >= 0 && lx < nx && ly >= 0 && ly < ny;
  }
  bool insideGlobal(int lx, int ly) const {
    const int gx = x0 + lx, gy = y0 + ly;
    return gx >= 0 && gx < nx_global && gy >= 0 && gy < ny_global;
  }
  // Neighbour displacement of offset o in the padded array.
  std::ptrdiff_t delta(const Offset& o) const { return static_cast<std::ptrdiff_t>(o.oy) * stride() + o.ox; }
  double positionX(int lx) const { return (x0 + lx + 0.5) * dx; }
  double positionY(int ly) const { return (y0 + ly + 0.5) * dx; }
  std::size_t globalIndex(std::size_t i) const {
    return static_cast<std::size_t>(y0 + localY(i)) * nx_global + static_cast<std::size_t>(x0 + localX(i));
  }
};

// A straight pre-crack: the segment from (0, y) to (length, y). Bonds whose
// segment crosses it do not exist (a zero-width slit; no node is removed).
struct Notch {
  double length = 0.0;
  double y = 0.0;
  bool cuts(double xa, double ya, double xb, double yb) const {
    if (length <= 0.0) return false;
    if ((ya - y) * (yb - y) >= 0.0) return false;  // both on one side (or touching)
    const double t = (y - ya) / (yb - ya);
    const double xc = xa + t * (xb - xa);
    return xc >= 0.0 && xc < length;
  }
};

// Boundary conditions of a node.
inline constexpr std::uint8_t kFree = 0;
inline constexpr std::uint8_t kGripBottom = 1;  // displacement prescribed
inline constexpr std::uint8_t kGripTop = 2;

// Structure-of-arrays node fields over the padded subdomain. Ghost entries hold
// copies (MPI halo) or void nodes outside the global grid.
struct NodeFields {
  std::vector<double> ux, uy;  // displacement
  std::vector<double> vx, vy;  // velocity
  std::vector<double> fx, fy;  // bond force (not divided by mass)
  std::vector<std::uint8_t> phase;       // kPhaseMatrix / kPhaseGrain / kPhaseVoid
  std::vector<std::int32_t> grain;       // grain id, -1 in the matrix
  std::vector<std::uint16_t> damage;     // n(x): broken bonds at the node (paper, Sec. 4)
  std::vector<std::uint8_t> constraint;  // kFree / kGripBottom / kGripTop

  explicit NodeFields(std::size_t n = 0)
      : ux(n, 0.0), uy(n, 0.0), vx(n, 0.0), vy(n, 0.0), fx(n, 0.0), fy(n, 0.0),
        phase(n, kPhaseVoid), grain(n, -1), damage(n, 0), constraint(n, kFree) {}
  std::size_t size() const { return ux.size(); }
};

// Does the bond from padded node i along canonical offset k exist in the
// reference configuration? Both ends present, not cut by the notch, and not
// both inside grips: grip nodes have their displacement prescribed, so a bond
// between two of them carries nothing the solution needs, and breaking it (the
// grips follow the applied strain, which passes s0 late in a run) would count
// damage that no material suffered.
inline bool bondExists(const Subdomain& sd, const HorizonStencil& h, const NodeFields& nodes, const Notch& notch,
                       std::size_t i, int k) {
  const Offset& o = h.offset(k);
  const int lx = sd.localX(i), ly = sd.localY(i);
  const int jx = lx + o.ox, jy = ly + o.oy;
  if (!sd.insideGlobal(lx, ly) || !sd.insideGlobal(jx, jy)) return false;
  const std::size_t j = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + sd.delta(o));
  if (nodes.phase[i] == kPhaseVoid || nodes.phase[j] == kPhaseVoid) return false;
  if (nodes.constraint[i] != kFree && nodes.constraint[j] != kFree) return false;
  return !notch.cuts(sd.positionX(lx), sd.positionY(ly), sd.positionX(jx), sd.positionY(jy));
}

}  // namespace perigrain
