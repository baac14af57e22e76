// Memory of an event-solver run, and the refusal of a scene that would not fit
// (`perigrain run [--check]` with solver.method = "event", exit code 2).
//
// Two estimates: before the sample is built, a model from the grid size alone
// (eventMemoryModel: a lower bound, so that a scene far too large is refused
// before meshing it); after, the exact one, whose sparse factor comes from the
// symbolic analysis of the stiffness (EventSolver::memoryEstimate). Either is
// compared with MemAvailable of /proc/meminfo.
#pragma once
#include <cstdint>
#include <string>

namespace perigrain {

struct EventMemoryEstimate {
  bool from_model = false;              // eventMemoryModel (a lower bound), not the symbolic analysis
  std::int64_t unknowns = 0;
  std::int64_t factor_nonzeros = 0;     // nnz(L), diagonal included
  std::int64_t factor_bytes = 0;        // the numeric factor
  std::int64_t factorize_peak_bytes = 0;  // transient while (re)factorising
  std::int64_t workspace_bytes = 0;     // downdate and solve workspace
  std::int64_t matrix_bytes = 0;        // assembled stiffness, bond and node tables of the linear system
  std::int64_t solver_bytes = 0;        // the event loop's bonds and fields, PCG vectors
  std::int64_t sample_bytes = 0;        // node fields and the layout (what the snap-back solver also holds)
  std::int64_t process_bytes = kProcessBytes;  // the binary and its libraries
  std::int64_t total() const {
    return factor_bytes + factorize_peak_bytes + workspace_bytes + matrix_bytes + solver_bytes + sample_bytes +
           process_bytes;
  }
  // Peak resident set of `perigrain run --check` on a 10 × 10-node scene.
  static constexpr std::int64_t kProcessBytes = std::int64_t{16} << 20;
};

// Lower bound for an nx × ny grid with horizon m (in dx) and `bytes_per_node`
// of node fields and layout: nnz(L) of a nested-dissection factor of the
// grid's stiffness is at least kModelFill·n·log2(n)·(m/3)^2 (n unknowns; the
// constant is below every measured ratio, docs/performance.md).
EventMemoryEstimate eventMemoryModel(std::int64_t nx, std::int64_t ny, double m, double bytes_per_node);

// MemAvailable of /proc/meminfo in bytes; -1 if it cannot be read.
std::int64_t memAvailableBytes();

// One line for `perigrain run --check`: the estimate and what it is made of.
std::string describeEventMemory(const EventMemoryEstimate& e, std::int64_t available);

// Throws SceneError (key solver.method, exit code 2) naming the estimate and the
// available memory when the estimate, times the margin by which measured peaks
// exceeded it, is above `available` (>= 0), or when the factor needs more
// entries than its 32-bit indices can address.
void refuseIfEventMemoryExceeds(const EventMemoryEstimate& e, std::int64_t available, const std::string& source);

}  // namespace perigrain
