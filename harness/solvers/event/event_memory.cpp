// Event-solver memory: the grid model, MemAvailable, the --check line, the refusal.
#include "harness/solvers/event/event_memory.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "harness/scene/scene.hpp"

namespace perigrain {

namespace {
// nnz(L)/(n·log2 n) measured with the METIS ordering, m = 3: 10.6 at 32 × 32
// nodes, 15.8 at 64 × 64, 24.8 at 352 × 352 (docs/performance.md, "Event
// solver"); the model is a lower bound, so it takes less than the smallest.
constexpr double kModelFill = 10.0;
constexpr double kBytesPerFactorEntry = 8 + 4 + 8;  // value, row index, the backward pass's copy of the value
constexpr double kMiB = 1024.0 * 1024.0;
// The measured peak resident set of event runs is up to 1.25 times the estimate
// (allocation slack, transient copies; docs/performance.md): a scene fits when
// the estimate times this margin does.
constexpr double kMeasuredMargin = 1.3;
constexpr double kGiB = kMiB * 1024.0;

std::string size(double bytes) {
  return bytes >= kGiB ? fmt::format("{:.2f} GiB", bytes / kGiB) : fmt::format("{:.1f} MiB", bytes / kMiB);
}
}  // namespace

EventMemoryEstimate eventMemoryModel(std::int64_t nx, std::int64_t ny, double m, double bytes_per_node) {
  EventMemoryEstimate e;
  e.from_model = true;
  const double nodes = static_cast<double>(nx) * static_cast<double>(ny);
  const double n = 2.0 * nodes;
  e.unknowns = static_cast<std::int64_t>(n);
  const double nnz = kModelFill * n * std::log2(std::max(2.0, n)) * (m / 3.0) * (m / 3.0);
  // Saturate instead of overflowing: a model this large is refused anyway.
  constexpr double kCap = 0.25 * static_cast<double>(std::numeric_limits<std::int64_t>::max());
  e.factor_nonzeros = static_cast<std::int64_t>(std::min(nnz, kCap / kBytesPerFactorEntry));
  e.factor_bytes = static_cast<std::int64_t>(std::min(nnz * kBytesPerFactorEntry, kCap));
  e.sample_bytes = static_cast<std::int64_t>(std::min(nodes * bytes_per_node, kCap));
  return e;
}

std::int64_t memAvailableBytes() {
  std::ifstream in("/proc/meminfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("MemAvailable:", 0) != 0) continue;
    std::istringstream s(line.substr(13));
    std::int64_t kib = -1;
    std::string unit;
    if (s >> kib >> unit && unit == "kB") return kib * 1024;
    return -1;
  }
  return -1;
}

std::string describeEventMemory(const EventMemoryEstimate& e, std::int64_t available) {
  const std::string avail = available >= 0 ? size(static_cast<double>(available)) : std::string("unknown");
  if (e.from_model)
    return fmt::format("at least {} (model: factor >= {} for {} unknowns, sample and layout {}, the process {}); "
                       "MemAvailable {}",
                       size(e.total()), size(e.factor_bytes), e.unknowns, size(e.sample_bytes), size(e.process_bytes),
                       avail);
  return fmt::format("{} (factor nnz(L) = {} from the symbolic analysis: {}, refactorisation peak {}, workspace {}; "
                     "matrix {}; event loop {}; sample and layout {}; the process {}); MemAvailable {}",
                     size(e.total()), e.factor_nonzeros, size(e.factor_bytes), size(e.factorize_peak_bytes),
                     size(e.workspace_bytes), size(e.matrix_bytes), size(e.solver_bytes), size(e.sample_bytes),
                     size(e.process_bytes), avail);
}

void refuseIfEventMemoryExceeds(const EventMemoryEstimate& e, std::int64_t available, const std::string& source) {
  constexpr std::int64_t kIndexLimit = std::numeric_limits<std::int32_t>::max();
  const bool too_many = e.factor_nonzeros > kIndexLimit;
  const double needed = kMeasuredMargin * static_cast<double>(e.total());
  if (!too_many && (available < 0 || needed <= static_cast<double>(available))) return;
  const bool too_big = available >= 0 && needed > static_cast<double>(available);
  std::string what;
  if (too_big)
    what = fmt::format("it needs about {} (the estimate times {}, the most a run's peak resident set exceeded it) "
                       "and MemAvailable (/proc/meminfo) is {}",
                       size(needed), kMeasuredMargin, size(static_cast<double>(available)));
  if (too_many)
    what += fmt::format("{}its sparse factor needs {} entries, more than the factor's 32-bit indices address ({})",
                        too_big ? "; and " : "", e.factor_nonzeros, kIndexLimit);
  throw SceneError(source, 0, 0, "solver.method",
                   fmt::format("solver.method = \"event\": the scene does not fit: {}; estimate {}; allowed: a scene "
                               "whose estimate fits (fewer nodes: sample.width, sample.height, "
                               "sample.nodes_per_diameter), or solver.method = \"snapback\"",
                               what, describeEventMemory(e, available)));
}

}  // namespace perigrain
