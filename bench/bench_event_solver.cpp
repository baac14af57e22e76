// Event solver benchmarks (harness/solvers/event/), templated over the layouts
// (GridStencilLayout, HorizonMaskLayout, CsrLayout), swept over the grid:
//   BM_EventSolve  the default scene's 8 × 8 mean-diameter sample at
//                  nodes_per_diameter = N/8 (N × N nodes; phi = 0.5, psi = 0.25,
//                  seed 1), `events` broken bonds from the start of loading,
//                  each a rank-one downdate of the sparse LDL' factor, one
//                  backward pass, the residual check, the stretch scan and the
//                  grip connectivity. Timed: the events only (the symbolic
//                  analysis and the first factorisation are reported apart).
// Counters:
//   s_per_event            wall seconds per broken bond (the rates use wall time)
//   events_per_second      the rate
//   ns_per_factor_entry    s_per_event / nnz(L): flat when a break costs the
//                          factor it touches and one pass over it
//   unknowns, factor_nonzeros  n and nnz(L) (diagonal included)
//   factor_bytes, estimate_bytes  the numeric factor; the run's whole estimate
//                          (harness/solvers/event/event_memory.hpp)
//   max_rss_bytes          the process's peak resident set during the case (VmHWM of
//                          /proc/self/status, reset before it through clear_refs)
//   factorize_seconds      one numeric factorisation; downdate_/backward_/
//                          check_s_per_event: where an event's time goes
#include <benchmark/benchmark.h>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"
#include "harness/solvers/event/event_solver.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"

namespace perigrain {
namespace {

constexpr int kSampleDiameters = 8;  // the default scene's sample
constexpr double kNodeFieldBytes = 6 * 8 + 1 + 4 + 2 + 1;

// The peak resident set, reset (Linux: "5" to /proc/self/clear_refs) and read
// (VmHWM of /proc/self/status, in kB); -1 if unavailable.
void resetPeakResidentSet() { std::ofstream("/proc/self/clear_refs") << "5"; }
double peakResidentBytes() {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmHWM:", 0) == 0) {
      std::istringstream v(line.substr(6));
      double kib = -1;
      v >> kib;
      return 1024.0 * kib;
    }
  return -1.0;
}

template <class L>
void BM_EventSolve(benchmark::State& state) {
  // On the process's OpenMP threads (OMP_NUM_THREADS), as `perigrain run`.
  resetPeakResidentSet();
  const int side = static_cast<int>(state.range(0));
  const int events = static_cast<int>(state.range(1));
  const Scene scene = defaultScene({"solver.method=event",
                                    "sample.nodes_per_diameter=" + std::to_string(side / kSampleDiameters),
                                    "solver.max_steps=" + std::to_string(events)});
  const Sample sample = buildSample(scene);
  const DerivedConstants dc = deriveConstants(scene, sample);
  const BondPhysics physics(sample.materials, dc.dx, dc.horizon);
  const L layout(LayoutInputs{sample.sd, sample.horizon, sample.nodes, sample.notch});
  for (auto _ : state) {
    state.PauseTiming();
    BondState bonds = makeInitialBondState(layout, sample.nodes, sample.notch);
    NodeFields nodes = sample.nodes;
    RunObserver none;
    EventSolver solver(layout, physics, scene, sample, dc, nodes, bonds, none);
    solver.solveAndProbe();  // the first factorisation and solve, not timed
    const EventLinearTotals before = solver.linearTotals();
    state.ResumeTiming();
    const RunOutcome out = solver.run();
    state.PauseTiming();
    const EventLinearTotals& t = solver.linearTotals();
    const SparseLdlSize* f = solver.system().factorSize();
    const double broken = static_cast<double>(out.steps);
    const double nnz = f ? static_cast<double>(f->factor_nonzeros) : 0.0;
    const EventMemoryEstimate e = solver.memoryEstimate(
        static_cast<std::int64_t>((kNodeFieldBytes * sample.sd.paddedSize() / sample.sd.ownedCount() +
                                   layout.bytesPerNode()) *
                                  sample.sd.ownedCount()));
    state.counters["events"] = broken;
    state.counters["unknowns"] = solver.dofCount();
    state.counters["factor_nonzeros"] = nnz;
    state.counters["factor_bytes"] = f ? static_cast<double>(f->factor_bytes) : 0.0;
    state.counters["estimate_bytes"] = static_cast<double>(e.total());
    state.counters["max_rss_bytes"] = peakResidentBytes();
    state.counters["factorize_seconds"] = before.seconds_factor / std::max<std::int64_t>(1, before.factorizations);
    state.counters["downdate_s_per_event"] = (t.seconds_downdate - before.seconds_downdate) / broken;
    state.counters["backward_s_per_event"] = (t.seconds_backward - before.seconds_backward) / broken;
    state.counters["check_s_per_event"] = (t.seconds_check - before.seconds_check) / broken;
    state.counters["s_per_event"] =
        benchmark::Counter(broken, benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
    state.counters["events_per_second"] = benchmark::Counter(broken, benchmark::Counter::kIsRate);
    state.counters["ns_per_factor_entry"] =
        benchmark::Counter(broken * nnz * 1e-9, benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
    state.ResumeTiming();
  }
}

// The sweep: N × N nodes from 32 to 352 (nodes_per_diameter 4 to 44) for the
// stencil layout; the other two layouts (the same linear algebra, their own
// stretch scan and force passes) up to 128.
void sweep(benchmark::internal::Benchmark* b, int largest) {
  b->ArgNames({"nodes_per_side", "events"});
  for (int side : {32, 64, 128, 200, 256, 352})
    if (side <= largest) b->Args({side, side <= 128 ? 60 : 30});
  b->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
}

BENCHMARK_TEMPLATE(BM_EventSolve, GridStencilLayout)->Apply([](auto* b) { sweep(b, 352); });
BENCHMARK_TEMPLATE(BM_EventSolve, HorizonMaskLayout)->Apply([](auto* b) { sweep(b, 128); });
BENCHMARK_TEMPLATE(BM_EventSolve, CsrLayout)->Apply([](auto* b) { sweep(b, 128); });

}  // namespace
}  // namespace perigrain

BENCHMARK_MAIN();
