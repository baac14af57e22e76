#include "harness/sample/sample.hpp"

#include <fmt/format.h>

#include <cmath>
#include <numbers>

#include "harness/sample/meshing.hpp"
#include "kernel/bond_physics.hpp"

namespace perigrain {

namespace {

// The grid must hold the grips of ghostWidth() rows at each end and a few rows between.
void checkGridSize(const Scene& scene, const HorizonStencil& horizon, double dx) {
  const auto& sc = scene.sample;
  const int nx = static_cast<int>(std::lround(sc.width / dx)), ny = static_cast<int>(std::lround(sc.height / dx));
  const int g = horizon.ghostWidth();
  if (ny < 2 * g + 4 || nx < 4)
    throw SceneError(scene.source, 0, 0, "sample.height",
                     fmt::format("the grid is only {} x {} nodes: too small for grips of {} rows; allowed: at "
                                 "least {} rows (raise sample.height or sample.nodes_per_diameter)",
                                 nx, ny, g, 2 * g + 4));
}

// sample.grains.packing, which must cover the sample and hold its grains inside its box.
Packing readScenePacking(const Scene& scene) {
  const auto& sc = scene.sample;
  Packing packing;
  try {
    packing = readPacking(sc.grains.packing);
  } catch (const PackingError& e) {
    throw SceneError(scene.source, 0, 0, "sample.grains.packing", std::string("sample.grains.packing: ") + e.what());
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
  return packing;
}

// One mean diameter of margin on every side: the sample is the central window
// of the packing, away from the walls, where disks pack looser.
Packing generateScenePacking(const Scene& scene) {
  const auto& sc = scene.sample;
  PackingOptions o;
  o.box_width = sc.width + 2.0;
  o.box_height = sc.height + 2.0;
  o.seed = sc.grains.seed;
  o.dispersion = sc.grains.dispersion;
  return generatePacking(o);
}

// The sample is the central width x height window of the packing; disks that
// reach into it are kept, each radius scaled by `factor` about its centre.
std::vector<Disk> sampleWindow(const Packing& packing, double width, double height, double factor) {
  const double ox = 0.5 * (packing.box_width - width), oy = 0.5 * (packing.box_height - height);
  std::vector<Disk> out;
  for (const Disk& k : packing.disks) {
    const Disk d{k.x - ox, k.y - oy, k.r * factor};
    if (d.x + d.r > 0 && d.x - d.r < width && d.y + d.r > 0 && d.y - d.r < height) out.push_back(d);
  }
  return out;
}

// The grain fraction of the rows between the grips (whose layers hold matrix only).
double fractionBetweenGrips(const MeshedSample& m, int grip_rows) {
  std::size_t grain = 0, all = 0;
  for (int iy = grip_rows; iy < m.ny - grip_rows; ++iy)
    for (int ix = 0; ix < m.nx; ++ix) {
      ++all;
      grain += m.phase[static_cast<std::size_t>(iy) * m.nx + ix] == kPhaseGrain;
    }
  return all ? static_cast<double>(grain) / all : 0.0;
}

struct ShrunkGrains {
  std::vector<Disk> disks;
  MeshedSample mesh;
};

// Shrinking about the centres to phi (paper, Sec. 4): factor sqrt(phi / phi0),
// with phi0 the solid fraction of the window itself as meshed (the window's
// fraction differs slightly from the whole box's because of the walls).
// Both fractions are taken between the grips.
ShrunkGrains shrinkToScenePhi(const Scene& scene, const Packing& packing, int grip_rows) {
  const auto& sc = scene.sample;
  auto window = [&](double factor) { return sampleWindow(packing, sc.width, sc.height, factor); };
  const double phi0_window =
      fractionBetweenGrips(meshDisks(window(1.0), sc.width, sc.height, sc.nodes_per_diameter), grip_rows);
  if (sc.grains.phi > phi0_window)
    throw SceneError(scene.source, 0, 0, "sample.grains.phi",
                     fmt::format("sample.grains.phi = {} exceeds the packing's solid fraction phi0 = {:.4f} in the "
                                 "sample window: grains can only be shrunk; allowed 0 < phi <= phi0",
                                 sc.grains.phi, phi0_window));
  double factor = std::sqrt(sc.grains.phi / phi0_window);
  ShrunkGrains g{window(factor), {}};
  g.mesh = meshDisks(g.disks, sc.width, sc.height, sc.nodes_per_diameter);
  // One correction for the grid's rasterisation of the shrunk disks (at coarse
  // resolutions it is not proportional to the disk area).
  const double meshed = fractionBetweenGrips(g.mesh, grip_rows);
  if (meshed > 0) {
    factor *= std::sqrt(sc.grains.phi / meshed);
    g.disks = window(factor);
    g.mesh = meshDisks(g.disks, sc.width, sc.height, sc.nodes_per_diameter);
  }
  return g;
}

// The mesh's phases into the sample's nodes. The grips hold a layer of matrix
// (the glue the machine's clamps bite into): grains cut by the grip edge would
// otherwise fail inside the grip.
void fillNodes(const MeshedSample& mesh, Sample& s) {
  for (int iy = 0; iy < mesh.ny; ++iy)
    for (int ix = 0; ix < mesh.nx; ++ix) {
      const std::size_t g = static_cast<std::size_t>(iy) * mesh.nx + ix, i = s.sd.index(ix, iy);
      s.nodes.phase[i] = mesh.phase[g];
      s.nodes.grain[i] = mesh.grain[g];
      const bool grip = iy < s.grip_rows || iy >= mesh.ny - s.grip_rows;
      if (grip) {
        s.nodes.phase[i] = kPhaseMatrix;
        s.nodes.grain[i] = -1;
        s.nodes.constraint[i] = iy < s.grip_rows ? kGripBottom : kGripTop;
      }
    }
}

MaterialModel sampleMaterials(const Scene& scene) {
  const auto& m = scene.materials;
  MaterialModel out;
  out.matrix = {m.matrix.E, m.matrix.G, m.matrix.density};
  out.grain = {m.grain.E, m.grain.G, m.grain.density};
  out.interface = {m.interface.E, m.interface.G};
  out.inter_grain = {m.inter_grain.E, m.inter_grain.G};
  return out;
}

}  // namespace

Sample buildSample(const Scene& scene) {
  const auto& sc = scene.sample;
  const double dx = 1.0 / sc.nodes_per_diameter;
  HorizonStencil horizon(sc.horizon, dx);
  checkGridSize(scene, horizon, dx);
  const bool from_file = !sc.grains.packing.empty();
  const Packing packing = from_file ? readScenePacking(scene) : generateScenePacking(scene);
  const int grip_rows = horizon.ghostWidth();
  ShrunkGrains grains = shrinkToScenePhi(scene, packing, grip_rows);
  const MeshedSample& mesh = grains.mesh;

  Sample s{Subdomain::whole(mesh.nx, mesh.ny, horizon.ghostWidth(), dx), horizon, NodeFields{}, Notch{}, {}, 0, 0, 0, 0,
           0, 0, {}, {}};
  s.nodes = NodeFields(s.sd.paddedSize());
  s.width = mesh.nx * dx;
  s.height = mesh.ny * dx;
  s.grip_rows = grip_rows;
  fillNodes(mesh, s);
  // The notch line lies between two node rows at mid-height, so that no node
  // sits on it and the cut is symmetric.
  s.notch = Notch{sc.notch_length, std::round(0.5 * mesh.ny) * dx};
  s.materials = sampleMaterials(scene);
  s.grain_count = static_cast<int>(grains.disks.size());
  s.meshed_phi = fractionBetweenGrips(mesh, grip_rows);
  s.packing_phi0 = packing.phi0;
  s.disks = std::move(grains.disks);
  s.packing_source = from_file ? sc.grains.packing : fmt::format("generated (seed {})", sc.grains.seed);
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
