// The peak memory of a snap-back run, per MPI rank, from the scene alone: what
// `perigrain run [--check]` prints, and the refusal (exit code 2) of a scene that
// would not fit in MemAvailable, before the sample is built. Event-solver runs
// have their own estimate (harness/solvers/event/event_memory.hpp), whose sparse
// factor comes from the symbolic analysis.
//
// The terms follow what the driver and the snap-back solver hold (node fields
// padded by the ghost width, bond tables and state by layout, halo buffers, the
// history text) plus the largest transient of rank 0: the gathers of a
// checkpoint, a snapshot, the grip-connectivity test or broken_bonds.csv, which
// exist one at a time. Checked against the measured peak resident set (VmHWM) by
// tests/test_memory.cpp; figures in docs/reliability.md.
#pragma once
#include <cstdint>
#include <string>

#include "harness/scene/scene.hpp"

namespace perigrain {

struct RunMemoryEstimate {
  std::int64_t nx = 0, ny = 0;   // the whole grid
  std::int64_t nodes = 0;
  std::int64_t rank_nodes = 0;   // the largest rank's block
  int ranks = 1, ranks_on_host = 1;
  std::int64_t process_bytes = 0;    // the binary and its libraries (and MPI's, with ranks)
  std::int64_t sample_bytes = 0;     // the whole sample's node fields (every rank builds it), meshing
  std::int64_t block_bytes = 0;      // the rank's own block of node fields (with more than one rank)
  std::int64_t bond_bytes = 0;       // the layout's tables and the bond state
  std::int64_t kernel_bytes = 0;     // the force sweep's per-thread rings
  std::int64_t halo_bytes = 0;       // halo send and receive buffers (with more than one rank)
  std::int64_t history_bytes = 0;    // history.csv's text, kept for the checkpoints
  std::int64_t transient_bytes = 0;  // the largest gather of rank 0 (see transient_name)
  const char* transient_name = "";
  std::int64_t total() const {
    return process_bytes + sample_bytes + block_bytes + bond_bytes + kernel_bytes + halo_bytes + history_bytes +
           transient_bytes;
  }
};

// `scene` in solver units; `ranks` MPI ranks of which `ranks_on_host` share this
// host's memory; `threads` OpenMP threads per rank; `dt` the time step if known
// (> 0: the history is sized by the steps to loading.max_strain, else by
// solver.max_steps alone). Saturates instead of overflowing for absurd grids.
RunMemoryEstimate estimateRunMemory(const Scene& scene, int ranks, int ranks_on_host, int threads, double dt);

// One line for `perigrain run --check`: per rank, its parts, MemAvailable.
std::string describeRunMemory(const RunMemoryEstimate& e, std::int64_t available);

// Throws SceneError (exit code 2) naming the needed and available memory and the
// keys that shrink a run when ranks_on_host × the estimate exceeds `available`
// (>= 0; -1 = unknown: never refused).
void refuseIfRunMemoryExceeds(const RunMemoryEstimate& e, std::int64_t available, const std::string& source);

// MemAvailable of /proc/meminfo in bytes (-1 if unknown), or
// $PERIGRAIN_MEMORY_AVAILABLE_MB megabytes where set: what the refusals compare
// with (the override lets the tests refuse a scene without filling the memory).
std::int64_t availableMemoryBytes();

// `perigrain pack --grains N`: the peak memory of the packing (its disks, their
// cell lists and FIRE's vectors) and the refusal (SceneError with key --grains)
// when it exceeds `available` (>= 0).
std::int64_t estimatePackMemory(std::int64_t grains);
void refuseIfPackMemoryExceeds(std::int64_t grains, std::int64_t available);

// The peak resident set of this process so far (VmHWM of /proc/self/status), in
// bytes; -1 if it cannot be read.
std::int64_t peakResidentBytes();

}  // namespace perigrain
