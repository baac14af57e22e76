// Force-and-damage pass per layout: a square grid of n x n nodes, m = 3, one
// material under a homogeneous stretch below s0 (every bond evaluated, none
// breaking), 1 and 2 OpenMP threads.
//   ns_per_bond     wall nanoseconds per directed bond (28 per interior node)
//   bonds_per_second directed bonds per wall second
//   bytes_per_node  all node fields + the layout's own storage, per owned node
#include <benchmark/benchmark.h>
#include <omp.h>

#include <memory>

#include "kernel/force_kernel.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"

namespace perigrain {
namespace {

struct BenchSample {
  Subdomain sd;
  HorizonStencil h;
  NodeFields nodes;
  Notch notch;
  BondPhysics physics;
  BenchSample(int n, double m)
      : sd(Subdomain::whole(n, n, static_cast<int>(std::ceil(m)), 1.0 / n)), h(m, 1.0 / n), nodes(sd.paddedSize()),
        physics(MaterialModel{}, 1.0 / n, m / n) {
    const double s0 = physics.constants(BondClass::Matrix).s0;
    for (int ly = 0; ly < n; ++ly)
      for (int lx = 0; lx < n; ++lx) {
        const std::size_t i = sd.index(lx, ly);
        nodes.phase[i] = kPhaseMatrix;
        nodes.ux[i] = 0.3 * s0 * sd.positionX(lx);
        nodes.uy[i] = 0.5 * s0 * sd.positionY(ly);
      }
  }
};

struct CountVisitor {
  const BondState* state;
  std::int64_t n = 0;
  void bond(std::size_t, std::size_t, int, std::size_t slot) { n += state->intact(slot); }
};

template <class L>
std::unique_ptr<L> makeLayout(const BenchSample& s) {
  if constexpr (std::is_same_v<L, CsrLayout>)
    return std::make_unique<L>(s.sd, s.h, s.nodes, s.notch);
  else
    return std::make_unique<L>(s.sd, s.h);
}

template <class L>
void BM_ForceAndDamage(benchmark::State& bs) {
  const int n = static_cast<int>(bs.range(0)), threads = static_cast<int>(bs.range(1));
  BenchSample s(n, 3.0);
  auto layout = makeLayout<L>(s);
  BondState state = makeInitialBondState(*layout, s.nodes, s.notch);
  CountVisitor count{&state};
  layout->traverse(NodeBox::owned(s.sd), count);
  omp_set_num_threads(threads);
  std::int64_t broken = 0;
  for (auto _ : bs) {
    broken += computeForcesAndDamage(*layout, s.physics, s.nodes, state, NodeBox::owned(s.sd)).total();
    benchmark::DoNotOptimize(s.nodes.fx.data());
    benchmark::ClobberMemory();
  }
  if (broken != 0) bs.SkipWithError("bonds broke during the benchmark");
  const double bonds = static_cast<double>(count.n);
  const double field_bytes = 6 * sizeof(double) + sizeof(std::uint8_t) + sizeof(std::int32_t) +
                             sizeof(std::uint16_t) + sizeof(std::uint8_t);
  bs.counters["ns_per_bond"] = benchmark::Counter(bonds * 1e-9, benchmark::Counter::kIsIterationInvariantRate |
                                                                    benchmark::Counter::kInvert);
  bs.counters["bonds_per_second"] = benchmark::Counter(bonds, benchmark::Counter::kIsIterationInvariantRate);
  bs.counters["bytes_per_node"] =
      field_bytes * static_cast<double>(s.sd.paddedSize()) / s.sd.ownedCount() + layout->bytesPerNode();
  bs.counters["threads"] = threads;
  omp_set_num_threads(1);
}

void gridSizes(benchmark::internal::Benchmark* b) {
  b->ArgsProduct({{200, 700}, {1, 2}})->ArgNames({"n", "threads"})->UseRealTime()->Unit(benchmark::kMillisecond);
}

BENCHMARK_TEMPLATE(BM_ForceAndDamage, GridStencilLayout)->Apply(gridSizes);
BENCHMARK_TEMPLATE(BM_ForceAndDamage, HorizonMaskLayout)->Apply(gridSizes);
BENCHMARK_TEMPLATE(BM_ForceAndDamage, CsrLayout)->Apply(gridSizes);

}  // namespace
}  // namespace perigrain

BENCHMARK_MAIN();
