#include "harness/sample/sample.hpp"

#include <fmt/format.h>

#include <cmath>
#include <numbers>

#include "harness/sample/meshing.hpp"
#include "kernel/bond_physics.hpp"

namespace perigrain {

Sample buildSample(const Scene& scene) {
  const auto& sc = scene.sample;
  const double dx = 1.0 / sc.nodes_per_diameter;
  HorizonStencil horizon(sc.horizon, dx);
  {
    const int nx = static_cast<int>(std::lround(sc.width / dx)), ny = static_cast<int>(std::lround(sc.height / dx));
    const int g = horizon.ghostWidth();
    if (ny < 2 * g + 4 || nx < 4)
      throw SceneError(scene.source, 0, 0, "sample.height",
                       fmt::format("the grid is only {} x {} nodes: too small for grips of {} rows; allowed: at "
                                   "least {} rows (raise sample.height or sample.nodes_per_diameter)",
                                   nx, ny, g, 2 * g + 4));
  }

  Packing packing;
  std::string source;
  if (!sc.grains.packing.empty()) {
    try {
      packing = readPacking(sc.grains.packing);
    } catch (const PackingError& e) {
      throw SceneError(scene.source, 0, 0, "sample.grains.packing",
                       std::string("sample.grains.packing: ") + e.what());
    }
    if (packing.box_width < sc.width - 1e-9 || packing.box_height < sc.height - 1e-9)
      throw SceneError(scene.source, 0, 0, "sample.grains.packing",
                       fmt::format("packing box {} x {} is smaller than the sample {} x {} (sample.width, "
                                   "sample.height); allowed: a packing at least as large as the sample",
                                   packing.box_width, packing.box_height, sc.width, sc.height));
    for (std::size_t d = 0; d < packing.disks.size(); ++d) {
      const Disk& k = packing.disks[d];
      if (k.x < 0 || k.y < 0 || k.x > packing.box_width || k.y > packing.box_height)
        throw SceneError(scene.source, 0, 0, "sample.grains.packing",
                         fmt::format("grain {} at ({}, {}) lies outside the packing box {} x {}", d, k.x, k.y,
                                     packing.box_width, packing.box_height));
    }
    source = sc.grains.packing;
  } else {
    PackingOptions o;
    // One mean diameter of margin on every side: the sample is the central window
    // of the packing, away from the walls, where disks pack looser.
    o.box_width = sc.width + 2.0;
    o.box_height = sc.height + 2.0;
    o.seed = sc.grains.seed;
    o.dispersion = sc.grains.dispersion;
    packing = generatePacking(o);
    source = fmt::format("generated (seed {})", sc.grains.seed);
  }
  // The sample is the central width x height window of the packing; disks that
  // reach into it are kept, each radius scaled by `factor` about its centre.
  const double ox = 0.5 * (packing.box_width - sc.width), oy = 0.5 * (packing.box_height - sc.height);
  auto window = [&](double factor) {
    std::vector<Disk> out;
    for (const Disk& k : packing.disks) {
      const Disk d{k.x - ox, k.y - oy, k.r * factor};
      if (d.x + d.r > 0 && d.x - d.r < sc.width && d.y + d.r > 0 && d.y - d.r < sc.height) out.push_back(d);
    }
    return out;
  };
  // Shrinking about the centres to phi (paper, Sec. 4): factor sqrt(phi / phi0),
  // with phi0 the solid fraction of the window itself as meshed (the window's
  // fraction differs slightly from the whole box's because of the walls).
  // Both fractions are taken between the grips (whose layers hold matrix only).
  const int grip_rows = horizon.ghostWidth();
  auto fractionBetweenGrips = [&](const MeshedSample& m) {
    std::size_t grain = 0, all = 0;
    for (int iy = grip_rows; iy < m.ny - grip_rows; ++iy)
      for (int ix = 0; ix < m.nx; ++ix) {
        ++all;
        grain += m.phase[static_cast<std::size_t>(iy) * m.nx + ix] == kPhaseGrain;
      }
    return all ? static_cast<double>(grain) / all : 0.0;
  };
  const double phi0_window =
      fractionBetweenGrips(meshDisks(window(1.0), sc.width, sc.height, sc.nodes_per_diameter));
  if (sc.grains.phi > phi0_window)
    throw SceneError(scene.source, 0, 0, "sample.grains.phi",
                     fmt::format("sample.grains.phi = {} exceeds the packing's solid fraction phi0 = {:.4f} in the "
                                 "sample window: grains can only be shrunk; allowed 0 < phi <= phi0",
                                 sc.grains.phi, phi0_window));
  double factor = std::sqrt(sc.grains.phi / phi0_window);
  std::vector<Disk> disks = window(factor);
  MeshedSample mesh = meshDisks(disks, sc.width, sc.height, sc.nodes_per_diameter);
  // One correction for the grid's rasterisation of the shrunk disks (at coarse
  // resolutions it is not proportional to the disk area).
  const double meshed = fractionBetweenGrips(mesh);
  if (meshed > 0) {
    factor *= std::sqrt(sc.grains.phi / meshed);
    disks = window(factor);
    mesh = meshDisks(disks, sc.width, sc.height, sc.nodes_per_diameter);
  }

  Sample s{Subdomain::whole(mesh.nx, mesh.ny, horizon.ghostWidth(), dx), horizon, NodeFields{}, Notch{}, {}, 0, 0, 0, 0,
           0, 0, {}, {}};
  s.nodes = NodeFields(s.sd.paddedSize());
  s.width = mesh.nx * dx;
  s.height = mesh.ny * dx;
  s.grip_rows = grip_rows;
  for (int iy = 0; iy < mesh.ny; ++iy)
    for (int ix = 0; ix < mesh.nx; ++ix) {
      const std::size_t g = static_cast<std::size_t>(iy) * mesh.nx + ix, i = s.sd.index(ix, iy);
      s.nodes.phase[i] = mesh.phase[g];
      s.nodes.grain[i] = mesh.grain[g];
      // The grips hold a layer of matrix (the glue the machine's clamps bite
      // into): grains cut by the grip edge would otherwise fail inside the grip.
      const bool grip = iy < s.grip_rows || iy >= mesh.ny - s.grip_rows;
      if (grip) {
        s.nodes.phase[i] = kPhaseMatrix;
        s.nodes.grain[i] = -1;
        s.nodes.constraint[i] = iy < s.grip_rows ? kGripBottom : kGripTop;
      }
    }
  // The notch line lies between two node rows at mid-height, so that no node
  // sits on it and the cut is symmetric.
  s.notch = Notch{sc.notch_length, std::round(0.5 * mesh.ny) * dx};
  s.materials.matrix = {scene.materials.matrix.E, scene.materials.matrix.G, scene.materials.matrix.density};
  s.materials.grain = {scene.materials.grain.E, scene.materials.grain.G, scene.materials.grain.density};
  s.materials.interface = {scene.materials.interface.E, scene.materials.interface.G};
  s.materials.inter_grain = {scene.materials.inter_grain.E, scene.materials.inter_grain.G};
  s.grain_count = static_cast<int>(disks.size());
  s.meshed_phi = fractionBetweenGrips(mesh);
  s.packing_phi0 = packing.phi0;
  s.disks = std::move(disks);
  s.packing_source = source;
  return s;
}

DerivedConstants deriveConstants(const Scene& scene, const Sample& sample) {
  DerivedConstants d;
  d.dx = sample.sd.dx;
  d.horizon = sample.horizon.horizon();
  const auto& m = scene.materials.matrix;
  d.matrix_lattice = latticeModuli(sample.horizon, microModulus(m.E, d.horizon));
  // sigma_m: a homogeneous matrix lattice under uniaxial stress along y fails when
  // its most stretched bond, the one along y (stretch = eps_yy), reaches s0.
  d.strain_m = criticalStretch(m.E, m.G, d.horizon);
  d.sigma_m = d.matrix_lattice.youngAxial() * d.strain_m;
  d.kappa = scene.solver.kappa_fraction * sample.width * m.G;
  // Lowest longitudinal mode of a bar clamped at both ends: omega = pi c / L.
  d.lowest_omega = std::numbers::pi * std::sqrt(d.matrix_lattice.youngAxial() / m.density) / sample.height;
  d.gamma = 2.0 * scene.solver.damping * d.lowest_omega;
  return d;
}

}  // namespace perigrain
