// Dense random packings of slightly polydisperse disks in a walled box: the granular
// phase of the paper's samples (section 4: dense DEM packings, radii slightly
// dispersed against crystallisation, then shrunk homothetically to phi = 0.3/0.5/0.7).
//
// Lengths are in units of the MEAN DIAMETER (mean radius 0.5), so a mesh with
// n nodes per diameter has spacing dx = 1/n.
#pragma once
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace perigrain {

struct Disk {
  double x, y, r;
};

struct Packing {
  double box_width = 0, box_height = 0;  // walls at x = 0, W and y = 0, H
  std::vector<Disk> disks;
  double phi0 = 0;  // sum(pi r^2) / (W H)
  std::uint64_t seed = 0;
  double dispersion = 0;  // radii uniform in [1-D, 1+D] * mean radius
  std::string algorithm;
  std::string version;
  double max_overlap = 0;  // largest disk-disk or disk-wall overlap / mean radius
  double hexatic = 0;      // |<psi6>|, see hexaticOrder()
};

struct PackingOptions {
  int grains = 0;  // 0 => derive from the box: N = round(target_phi0 * W * H / (pi <r^2>))
  double box_width = 0, box_height = 0;  // if 0: derive from grains and aspect
  double aspect = 1.0;                   // W/H, used when the box is derived
  std::uint64_t seed = 1;
  double dispersion = 0.15;  // D: radii uniform in [1-D, 1+D] * 0.5 before normalisation
  double target_phi0 = 0.82;
  double overlap_tolerance = 0.01;  // largest accepted overlap / mean radius
};

// Thrown by readPacking: "path:LINE: what is wrong" (LINE is 1-based).
class PackingError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr const char* kPackingVersion = "perigrain-pack 1";
inline constexpr const char* kPackingAlgorithm = "soft-disk growth + FIRE (Bitzek 2006), walls";

// Soft-disk growth with FIRE minimisation; see packing.cpp for the algorithm.
// Ends with every overlap <= overlap_tolerance (relative, typically half of it),
// every disk inside the walls, phi0 = target_phi0 or, when the packing jams below
// it (small boxes: the walls lower the jamming fraction), just below its jamming
// point: then the box is larger than asked (the radii are always the drawn ones,
// mean diameter 1). Deterministic: the same options give the same bits on every run and build of
// the same compiler/ISA (no OpenMP, fixed iteration order, own random transforms).
// Throws std::invalid_argument on bad options.
Packing generatePacking(const PackingOptions& options);

// CSV: "# key = value" comment lines, the header "id,x,y,r", one %.17g row per
// disk. Written to path + ".tmp" then renamed. Throws std::runtime_error on I/O errors.
void writePacking(const Packing& packing, const std::string& path);
// Strict reader; every problem throws PackingError naming the offending line.
Packing readPacking(const std::string& path);

// Every radius times sqrt(phi / phi0) about its own centre (homothetic shrinkage of
// each grain, the paper's "geometrical shrinkage factor"), so that
// sum(pi r^2) / (W H) = phi. Throws std::invalid_argument unless 0 < phi <= phi0.
std::vector<Disk> shrinkToPhi(const Packing& packing, double phi);

// Global bond-orientational order |<psi6>| = |(1/N') sum_i psi6_i| with
// psi6_i = (1/n_i) sum_j exp(6 i theta_ij), over the N' disks with at least one
// neighbour; j is a neighbour of i when |x_i - x_j| < 1.2 (r_i + r_j), i.e. contacts
// and near-contacts of a DENSE packing (call it on the unshrunk disks). About 1 for
// a hexagonal crystal, of order 1/sqrt(N) to 0.3 for an amorphous packing.
double hexaticOrder(const std::vector<Disk>& disks, double box_w, double box_h);

// Largest disk-disk or disk-wall overlap divided by the mean radius (brute force
// over a cell list; exposed for tests and reports).
double maxRelativeOverlap(const std::vector<Disk>& disks, double box_w, double box_h);

}  // namespace perigrain
