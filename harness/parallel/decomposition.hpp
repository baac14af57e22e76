// The 2D Cartesian split of the global grid into one Subdomain per rank (pure
// arithmetic, no MPI: harness/parallel/mpi_comm.cpp picks px x py with MPI_Dims_create
// and checks that MPI_Cart_create numbers the ranks as rankOf() does).
#pragma once
#include <array>
#include <cstddef>
#include <vector>

#include "kernel/grid.hpp"

namespace perigrain {

struct Decomposition {
  int px = 1, py = 1;  // ranks along x and along y
  int nx_global = 0, ny_global = 0, ghost = 0;
  double dx = 0;

  int ranks() const { return px * py; }
  // MPI_Cart_create(dims = {px, py}, reorder = 0) numbers ranks row-major over
  // (cx, cy) with the last dimension fastest: rank = cx·py + cy.
  int rankOf(int cx, int cy) const { return cx * py + cy; }
  std::array<int, 2> coordsOf(int rank) const { return {rank / py, rank % py}; }
  // Block cx of px: [nx·cx/px, nx·(cx+1)/px), the same integer split as the thread blocks.
  Subdomain subdomain(int rank) const;
  // Neighbours {left, right, bottom, top} inside the grid.
  std::array<bool, 4> hasNeighbour(int rank) const;
};

// Throws std::invalid_argument if a block would be narrower than the ghost width
// (a horizon would then reach past the adjacent rank).
Decomposition makeDecomposition(int nx, int ny, int ghost, double dx, int px, int py);

// The padded fields of `local` copied out of the padded fields of the whole grid
// `global_sd` (ghosts inside the grid included; outside it they stay void).
NodeFields extractSubdomain(const NodeFields& global, const Subdomain& global_sd, const Subdomain& local);

}  // namespace perigrain
