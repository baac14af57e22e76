// A notched tensile sample built from a scene: packing (read or generated),
// shrunk to phi, meshed on the grid, grips and notch placed, materials resolved.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "harness/sample/packing.hpp"
#include "harness/scene/scene.hpp"
#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"
#include "kernel/lattice.hpp"
#include "kernel/materials.hpp"

namespace perigrain {

struct Sample {
  Subdomain sd;             // the whole grid in one subdomain (MPI splits it later)
  HorizonStencil horizon;
  NodeFields nodes;         // padded: phase, grain id, grip constraints
  Notch notch;
  MaterialModel materials;
  double width = 0, height = 0;  // physical size (mean grain diameters)
  int grip_rows = 0;             // rows clamped at the top and at the bottom
  int grain_count = 0;
  double meshed_phi = 0;         // grain nodes / all nodes
  double packing_phi0 = 0;       // before shrinking
  std::vector<Disk> disks;       // after shrinking
  std::string packing_source;    // file path, or "generated (seed S)"
};

// Throws SceneError (exit code 2) for problems of the input (a packing that does
// not fit the sample, an unreadable packing file).
Sample buildSample(const Scene& scene);

// Everything derived from the scene and the sample that the solver uses.
struct DerivedConstants {
  double dx = 0, horizon = 0;
  LatticeModuli matrix_lattice;  // exact lattice moduli of the matrix
  double sigma_m = 0;            // uniaxial strength of the homogeneous matrix lattice
  double strain_m = 0;           // its strain at failure (= s0 of the matrix)
  double kappa = 0;              // snap-back energy: kappa_fraction · width · Gm
  double lowest_omega = 0;       // lowest longitudinal mode of the clamped sample
  double gamma = 0;              // viscous damping rate: 2·zeta·omega_1
};

DerivedConstants deriveConstants(const Scene& scene, const Sample& sample);

}  // namespace perigrain
