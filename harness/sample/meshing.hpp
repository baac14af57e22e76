// Rasterising a disk packing onto the regular peridynamic grid: every node gets a
// phase (matrix or grain) and, for grain nodes, the id of its grain.
#pragma once
#include <cstdint>
#include <vector>

#include "harness/sample/packing.hpp"
#include "kernel/materials.hpp"  // kPhaseMatrix, kPhaseGrain

namespace perigrain {

struct MeshedSample {
  int nx = 0, ny = 0;
  double dx = 0;
  std::vector<std::uint8_t> phase;  // 0 = matrix, 1 = grain; row-major, index = iy*nx + ix
  std::vector<std::int32_t> grain;  // grain (disk) id, -1 for matrix
  double meshed_phi = 0;            // grain nodes / all nodes
};

// dx = 1/nodes_per_diameter (lengths in mean diameters); nx = round(width/dx),
// ny = round(height/dx); node (ix, iy) sits at ((ix+0.5)dx, (iy+0.5)dx) with y
// upward (the convention of kernel/grid.hpp). A node belongs to disk g when its
// centre is strictly inside (|x - c_g| < r_g); when overlapping disks both contain
// it, the disk whose centre is nearest wins (ties: the lower id). Each disk only
// visits the nodes of its bounding box, so the cost is O(nodes inside disks).
// Throws std::invalid_argument on a non-positive size or resolution.
MeshedSample meshDisks(const std::vector<Disk>& disks, double width, double height, int nodes_per_diameter);

}  // namespace perigrain
