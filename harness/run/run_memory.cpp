// The snap-back run's memory estimate, its --check line and its refusal.
#include "harness/run/run_memory.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <sstream>

#include "harness/solvers/event/event_memory.hpp"
#include "kernel/horizon.hpp"
#include "layouts/csr_layout.hpp"

namespace perigrain {

namespace {

constexpr double kMiB = 1024.0 * 1024.0;

// Peak resident set of a run of 32 × 32 nodes less its arrays (the binary, HDF5
// with fields.h5 open, the C++ runtime, OpenMP's pool), and what MPI_Init and
// Open MPI's shared-memory transport add to each rank.
constexpr double kProcessBytes = 20.0 * kMiB;
constexpr double kMpiProcessBytes = 8.0 * kMiB;
// Node fields per padded node: ux, uy, vx, vy, fx, fy; phase; grain; damage; constraint.
constexpr double kNodeFieldBytes = 6 * 8 + 1 + 4 + 2 + 1;
// A history.csv row (12 numbers in full precision and the event name).
constexpr double kHistoryRowBytes = 200;
// `perigrain pack`'s own peak resident set without HDF5 files open.
constexpr double kPackProcessBytes = 14.0 * kMiB;
// A packing's disk: position, radius, velocity, force, FIRE's state, cell lists.
constexpr double kPackBytesPerDisk = 220;
// Broken bonds of a sample broken in two, per node of the grid (a crack one
// horizon wide across the width: well under one bond per node), as text.
constexpr double kBrokenBondTextPerNode = 0.5 * 20;

double balancedPy(int ranks) {
  // MPI_Dims_create's 2D split: the largest divisor not above sqrt(ranks).
  int py = 1;
  for (int d = 1; static_cast<double>(d) * d <= ranks; ++d)
    if (ranks % d == 0) py = d;
  return py;
}

std::string mib(double bytes) {
  return bytes >= 1024.0 * kMiB ? fmt::format("{:.2f} GiB", bytes / (1024.0 * kMiB))
                                : fmt::format("{:.1f} MiB", bytes / kMiB);
}

std::int64_t saturated(double bytes) {
  constexpr double kCap = 0.01 * static_cast<double>(std::numeric_limits<std::int64_t>::max());
  return static_cast<std::int64_t>(std::min(std::max(bytes, 0.0), kCap));
}

}  // namespace

namespace {

// The grid and the block of the largest rank (the cuts run between rows on a tall grid).
struct GridSizes {
  double nx = 1, ny = 1, g = 0, F = 0, w = 0;  // w: 64-bit words of forward-bond bits per node
  double N = 1, padded = 1;                    // nodes, with the ghost frame
  double bx = 1, by = 1, n = 1, block_padded = 1;
};

GridSizes gridSizes(const Scene& scene, int ranks) {
  GridSizes z;
  const double npd = scene.sample.nodes_per_diameter;
  z.nx = std::max(1.0, std::round(scene.sample.width * npd));
  z.ny = std::max(1.0, std::round(scene.sample.height * npd));
  const HorizonStencil h(scene.sample.horizon, 1.0);
  z.g = h.ghostWidth();
  z.F = h.forwardCount();
  z.w = std::ceil(z.F / 64.0);
  z.N = z.nx * z.ny;
  z.padded = (z.nx + 2 * z.g) * (z.ny + 2 * z.g);
  double px = ranks / balancedPy(ranks), py = balancedPy(ranks);
  if (z.ny >= z.nx) std::swap(px, py);
  z.bx = std::ceil(z.nx / px);
  z.by = std::ceil(z.ny / py);
  z.n = z.bx * z.by;
  z.block_padded = (z.bx + 2 * z.g) * (z.by + 2 * z.g);
  return z;
}

// Bond state: one bit per slot (the layouts' slotCount).
double bondStateBits(const std::string& layout, const GridSizes& z) {
  return layout == "mask" ? z.block_padded * std::ceil(z.F / 8.0) * 8 : z.block_padded * z.F;
}

// History: one row every output.history_every steps; the string doubles as it
// grows (old and new buffers at once): returns one buffer.
double historyBytes(const Scene& scene, double dt) {
  double steps = static_cast<double>(scene.solver.max_steps);
  if (dt > 0 && scene.loading.strain_rate > 0)
    steps = std::min(steps, scene.loading.max_strain / (scene.loading.strain_rate * dt));
  return kHistoryRowBytes * (steps / std::max(1, scene.output.history_every) + 10);
}

// Rank 0's transients, one at a time, everything gathered in global order
// (gatherOwned holds the rank's block, the received bytes and the result): sets
// the largest of them.
void setLargestTransient(const Scene& scene, const GridSizes& z, double state_bits, double history,
                         RunMemoryEstimate& e) {
  const bool ckpt_on = scene.output.checkpoint_every > 0 || scene.output.checkpoint_minutes > 0;
  struct Transient {
    const char* name;
    double bytes;
  };
  const double N = z.N, w = z.w;
  const double words_padded = 8 * w * z.block_padded;  // forwardBitWords
  const double ckpt_file = N * (6 * 8 + 2) + std::ceil(N * z.F / 64) * 8 + history;
  const Transient phases[] = {
      // u, v, f, n(x) and the bond bits gathered, and the file's bytes (serialised
      // whole before it is written).
      {"checkpoint", ckpt_on ? 2 * ckpt_file : 0.0},
      // n(x), ux, uy gathered, their scaled copies, the interleaved displacement
      // and the damage fraction written to fields.h5.
      {"snapshot", N * (2 + 16 + 16 + 24 + 4)},
      // The bond words (three copies while gathered), the grip flags, the
      // union-find parents and the roots.
      {"grip connectivity", words_padded + 3 * 8 * w * N + 3 * N + 8 * N + N},
      // The bond words, n(x), ux, uy gathered for state_checksum.
      {"state checksum", words_padded + N * (8 * w + 2 + 3 * 8)},
      // The initial bond state again, the words before and after, phase, grain,
      // the CSV text.
      {"broken_bonds.csv", state_bits / 8 + words_padded + N * (2 * 8 * w + 3 * 8 * w + 5 + kBrokenBondTextPerNode)},
      // fields.h5's static fields: coordinates, node index, phase, grain, bond counts.
      {"static fields", N * (24 + 8 + 1 + 4 + 2)},
  };
  for (const auto& t : phases)
    if (t.bytes > static_cast<double>(e.transient_bytes)) {
      e.transient_bytes = saturated(t.bytes);
      e.transient_name = t.name;
    }
}

}  // namespace

RunMemoryEstimate estimateRunMemory(const Scene& scene, int ranks, int ranks_on_host, int threads, double dt) {
  RunMemoryEstimate e;
  ranks = std::max(1, ranks);
  threads = std::max(1, threads);
  e.ranks = ranks;
  e.ranks_on_host = std::clamp(ranks_on_host, 1, ranks);
  const GridSizes z = gridSizes(scene, ranks);
  e.nx = saturated(z.nx);
  e.ny = saturated(z.ny);
  e.nodes = saturated(z.N);
  e.rank_nodes = saturated(z.n);

  e.process_bytes = saturated(kProcessBytes + (ranks > 1 ? kMpiProcessBytes : 0.0));
  e.sample_bytes = saturated(kNodeFieldBytes * z.padded);
  if (ranks > 1) e.block_bytes = saturated(kNodeFieldBytes * z.block_padded);
  // Adaptive dynamic relaxation keeps 1/mass and the previous force per node.
  if (scene.solver.relaxation == "adr") e.block_bytes += saturated(3 * 8 * z.block_padded);

  const double state_bits = bondStateBits(scene.solver.layout, z);
  // CSR (layouts/csr_layout.hpp): per owned node the start of its backward
  // entries, per padded node of its rows and the ghost rows below the start of
  // its slots (4 bytes each), and one 4-byte entry per bond end.
  const bool csr = scene.solver.layout == "csr";
  const double tables = csr ? z.n * (4 + 2 * z.F * 4) + 4 * (z.by + z.g) * (z.bx + 2 * z.g) : 0.0;
  e.bond_bytes = saturated(state_bits / 8 + tables);
  // The force sweep's ring per thread: CSR's (CsrLayout::ringDoubles), or the
  // offset-major sweep's fm, yx, yy of F forward bonds over the horizon's rows
  // plus two, across its strip.
  e.kernel_bytes =
      csr ? saturated(8.0 * threads *
                      static_cast<double>(CsrLayout::ringDoubles(static_cast<int>(z.bx + 2 * z.g),
                                                                 static_cast<int>(z.g), static_cast<int>(z.F))))
          : saturated(3 * 8 * z.F * (z.g + 2) * (z.bx + 2 * z.g * threads));
  // ux, uy of the ghost frame, sent and received: 2 fields x 2 directions.
  if (ranks > 1) e.halo_bytes = saturated(2 * 2 * 8 * (2 * z.g * (z.bx + z.by) + 4 * z.g * z.g));
  const double history = historyBytes(scene, dt);
  e.history_bytes = saturated(2 * history);
  setLargestTransient(scene, z, state_bits, history, e);
  return e;
}

std::string describeRunMemory(const RunMemoryEstimate& e, std::int64_t available) {
  const std::string per = e.ranks > 1 ? fmt::format(" per rank ({} ranks, {} on this host)", e.ranks, e.ranks_on_host)
                                      : std::string();
  std::string parts = fmt::format("node fields {}", mib(static_cast<double>(e.sample_bytes + e.block_bytes)));
  parts += fmt::format(", bonds {}", mib(static_cast<double>(e.bond_bytes)));
  if (e.ranks > 1) parts += fmt::format(", halo {}", mib(static_cast<double>(e.halo_bytes)));
  parts += fmt::format(", sweep {}, history {}, {} {}, the process {}", mib(static_cast<double>(e.kernel_bytes)),
                       mib(static_cast<double>(e.history_bytes)), e.transient_name,
                       mib(static_cast<double>(e.transient_bytes)), mib(static_cast<double>(e.process_bytes)));
  return fmt::format("peak about {}{} ({}); MemAvailable {}", mib(static_cast<double>(e.total())), per, parts,
                     available >= 0 ? mib(static_cast<double>(available)) : std::string("unknown"));
}

void refuseIfRunMemoryExceeds(const RunMemoryEstimate& e, std::int64_t available, const std::string& source) {
  const double needed = static_cast<double>(e.total()) * e.ranks_on_host;
  if (available < 0 || needed <= static_cast<double>(available)) return;
  const std::string ranks =
      e.ranks_on_host > 1 ? fmt::format(" ({} ranks on this host, {} each)", e.ranks_on_host, mib(static_cast<double>(e.total()))) : "";
  throw SceneError(source, 0, 0, "sample.nodes_per_diameter",
                   fmt::format("the scene does not fit in memory: it needs about {}{} ({} MB) and MemAvailable "
                               "(/proc/meminfo) is {} ({} MB), for a grid of {} x {} nodes; allowed: a scene whose estimate fits "
                               "(fewer nodes: sample.width, sample.height, sample.nodes_per_diameter; a smaller "
                               "sample.horizon), or more hosts for its MPI ranks",
                               mib(needed), ranks, std::llround(needed / 1e6), mib(static_cast<double>(available)),
                               std::llround(static_cast<double>(available) / 1e6),
                               e.nx, e.ny));
}

std::int64_t availableMemoryBytes() {
  if (const char* v = std::getenv("PERIGRAIN_MEMORY_AVAILABLE_MB"); v && *v) {
    char* end = nullptr;
    const double mb = std::strtod(v, &end);
    if (end != v && *end == '\0' && mb >= 0 && std::isfinite(mb)) return saturated(mb * 1e6);
  }
  return memAvailableBytes();
}

std::int64_t estimatePackMemory(std::int64_t grains) {
  return saturated(kPackProcessBytes + kPackBytesPerDisk * static_cast<double>(std::max<std::int64_t>(grains, 0)));
}

void refuseIfPackMemoryExceeds(std::int64_t grains, std::int64_t available) {
  const double needed = static_cast<double>(estimatePackMemory(grains));
  if (available < 0 || needed <= static_cast<double>(available)) return;
  throw SceneError("--grains", 0, 0, "--grains",
                   fmt::format("--grains {} does not fit in memory: the packing needs about {} ({} MB, {:.0f} bytes "
                               "per disk) and MemAvailable (/proc/meminfo) is {} ({} MB); allowed: --grains <= {}",
                               grains, mib(needed), std::llround(needed / 1e6), kPackBytesPerDisk,
                               mib(static_cast<double>(available)), std::llround(static_cast<double>(available) / 1e6),
                               std::max<std::int64_t>(0, saturated((static_cast<double>(available) - kPackProcessBytes) /
                                                                   kPackBytesPerDisk))));
}

std::int64_t peakResidentBytes() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmHWM:", 0) != 0) continue;
    std::istringstream s(line.substr(6));
    std::int64_t kib = -1;
    std::string unit;
    if (s >> kib >> unit && unit == "kB") return kib * 1024;
    return -1;
  }
  return -1;
}

}  // namespace perigrain
