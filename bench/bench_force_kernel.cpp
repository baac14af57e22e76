// Kernel benchmarks, templated over the layouts (every one registered in
// layouts/layout_registry.hpp: GridStencilLayout, HorizonMaskLayout, CsrLayout)
// and the sample:
//   Homogeneous  one material under a homogeneous stretch below s0: every bond
//                evaluated, none breaking
//   Grains       grains of 50 nodes per mean diameter at phi ~ 0.5 in a matrix
//                (four bond classes: matrix, grain, interface, inter-grain),
//                stretched below the smallest s0
//   Tensile      one material, 0.1% tensile pre-strain along x (the LAMMPS
//                side-by-side deck, tools/lammps/run_side_by_side.sh)
// Benchmarks:
//   BM_ForceAndDamage  one force-and-damage pass (computeForcesAndDamage)
//   BM_TimeStep        one explicit step: Verlet drift, the pass, kick, as
//                      advanceOneStep takes it (fused into the sweep where the
//                      layout offers it, kernel/time_step.hpp)
//   BM_TimeStepThreePasses  the same step as three passes (advanceOneStepUnfused)
//   BM_HaloPack        the halo exchange of ux, uy as harness/ runs it
//                      (kernel/halo_pack.hpp): pack towards the eight neighbours,
//                      unpack from them; one subdomain, periodic (it exchanges
//                      with itself), one thread; node fields are the same in
//                      every layout, so it is not templated over them
// Counters:
//   ns_per_bond      wall nanoseconds per directed bond (28 per interior node at m = 3)
//   bonds_per_second directed bonds per wall second
//   bytes_per_node   all node fields + the layout's own storage, per owned node
#include <benchmark/benchmark.h>
#include <omp.h>

#include <cmath>
#include <memory>
#include <random>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "kernel/force_kernel.hpp"
#include "kernel/halo_pack.hpp"
#include "kernel/integrator.hpp"
#include "kernel/time_step.hpp"
#include "layouts/layout_registry.hpp"

namespace perigrain {
namespace {

struct Homogeneous {};
struct Grains {};
struct Tensile {};

MaterialModel grainMaterials() {
  MaterialModel m;
  m.matrix = {1.0, 1.0, 1.0};
  const double psi = 0.25, eg = 2.0;
  m.grain = {eg, psi * psi * 1.0 / eg, 1.0};  // K_g = psi·K_m with K = sqrt(E·G) (tests/sample_builder.hpp)
  return m;
}

template <class Kind>
struct BenchSample {
  Subdomain sd;
  HorizonStencil h;
  NodeFields nodes;
  Notch notch;
  BondPhysics physics;
  BenchSample(int n, double m)
      : sd(Subdomain::whole(n, n, static_cast<int>(std::ceil(m)), 1.0 / n)), h(m, 1.0 / n), nodes(sd.paddedSize()),
        physics(std::is_same_v<Kind, Grains> ? grainMaterials() : MaterialModel{}, 1.0 / n, m / n) {
    for (int ly = 0; ly < n; ++ly)
      for (int lx = 0; lx < n; ++lx) nodes.phase[sd.index(lx, ly)] = kPhaseMatrix;
    if constexpr (std::is_same_v<Kind, Grains>) {
      // Disks of 50 nodes mean diameter (+-15%) at random, non-overlapping where
      // possible, until ~half the area is grain.
      std::mt19937_64 rng(12345);
      std::uniform_real_distribution<double> u(0.0, 1.0);
      double area = 0.0;
      int id = 0;
      for (int tries = 0; tries < 200000 && area < 0.5 * n * n; ++tries) {
        const double r = 25.0 * (0.85 + 0.3 * u(rng)), cx = u(rng) * n, cy = u(rng) * n;
        bool free = true;
        for (int y = std::max(0, int(cy - r)); y < std::min(n, int(cy + r) + 1) && free; ++y)
          for (int x = std::max(0, int(cx - r)); x < std::min(n, int(cx + r) + 1); ++x)
            if ((x - cx) * (x - cx) + (y - cy) * (y - cy) < r * r && nodes.phase[sd.index(x, y)] != kPhaseMatrix) {
              free = false;
              break;
            }
        if (!free) continue;
        for (int y = std::max(0, int(cy - r)); y < std::min(n, int(cy + r) + 1); ++y)
          for (int x = std::max(0, int(cx - r)); x < std::min(n, int(cx + r) + 1); ++x)
            if ((x - cx) * (x - cx) + (y - cy) * (y - cy) < r * r) {
              nodes.phase[sd.index(x, y)] = kPhaseGrain;
              nodes.grain[sd.index(x, y)] = id;
              area += 1.0;
            }
        ++id;
      }
    }
    double sx, sy;
    if constexpr (std::is_same_v<Kind, Tensile>) {
      sx = 1e-3;
      sy = 0.0;
    } else {
      double s0 = physics.constants(BondClass::Matrix).s0;
      for (int c = 0; c < kBondClassCount; ++c) s0 = std::min(s0, physics.constants(static_cast<BondClass>(c)).s0);
      sx = 0.3 * s0;
      sy = 0.5 * s0;
    }
    for (int ly = 0; ly < n; ++ly)
      for (int lx = 0; lx < n; ++lx) {
        const std::size_t i = sd.index(lx, ly);
        nodes.ux[i] = sx * sd.positionX(lx);
        nodes.uy[i] = sy * sd.positionY(ly);
      }
  }
};

struct CountVisitor {
  const BondState* state;
  std::int64_t n = 0;
  void bond(std::size_t, std::size_t, int, std::size_t slot) { n += state->intact(slot); }
};

template <class L, class S>
std::unique_ptr<L> makeLayout(const S& s) {
  return std::make_unique<L>(LayoutInputs{s.sd, s.h, s.nodes, s.notch});
}

constexpr double kFieldBytes = 6 * sizeof(double) + sizeof(std::uint8_t) + sizeof(std::int32_t) +
                               sizeof(std::uint16_t) + sizeof(std::uint8_t);

template <class S, class L>
void setCounters(benchmark::State& bs, const S& s, const L& layout, double bonds, int threads) {
  bs.counters["ns_per_bond"] = benchmark::Counter(bonds * 1e-9, benchmark::Counter::kIsIterationInvariantRate |
                                                                    benchmark::Counter::kInvert);
  bs.counters["bonds_per_second"] = benchmark::Counter(bonds, benchmark::Counter::kIsIterationInvariantRate);
  bs.counters["bytes_per_node"] =
      kFieldBytes * static_cast<double>(s.sd.paddedSize()) / s.sd.ownedCount() + layout.bytesPerNode();
  bs.counters["threads"] = threads;
}

template <class L, class Kind>
void BM_ForceAndDamage(benchmark::State& bs) {
  const int n = static_cast<int>(bs.range(0)), threads = static_cast<int>(bs.range(1));
  BenchSample<Kind> s(n, 3.0);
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
  setCounters(bs, s, *layout, static_cast<double>(count.n), threads);
  omp_set_num_threads(1);
}

template <class L, class Kind, bool kThreePasses = false>
void BM_TimeStep(benchmark::State& bs) {
  const int n = static_cast<int>(bs.range(0)), threads = static_cast<int>(bs.range(1));
  BenchSample<Kind> s(n, 3.0);
  auto layout = makeLayout<L>(s);
  BondState state = makeInitialBondState(*layout, s.nodes, s.notch);
  CountVisitor count{&state};
  layout->traverse(NodeBox::owned(s.sd), count);
  omp_set_num_threads(threads);
  const VerletParameters p{0.5 * criticalTimeStep(*layout, s.physics, s.nodes, state), 0.0};
  const NodeBox owned = NodeBox::owned(s.sd);
  computeForcesAndDamage(*layout, s.physics, s.nodes, state, owned);
  std::int64_t broken = 0;
  for (auto _ : bs) {
    broken += (kThreePasses ? advanceOneStepUnfused(*layout, s.physics, s.nodes, state, p)
                            : advanceOneStep(*layout, s.physics, s.nodes, state, p))
                  .total();
    benchmark::ClobberMemory();
  }
  bs.counters["broken"] = static_cast<double>(broken);
  setCounters(bs, s, *layout, static_cast<double>(count.n), threads);
  omp_set_num_threads(1);
}

// The production exchange with one subdomain as its own neighbour on every side:
// what is sent towards (dx, dy) fills the ghosts that face (-dx, -dy).
void BM_HaloPack(benchmark::State& bs) {
  const int n = static_cast<int>(bs.range(0));
  BenchSample<Homogeneous> s(n, 3.0);
  struct Link {
    NodeBox send, recv;
    std::vector<double> buf;
  };
  std::vector<Link> links;
  std::size_t doubles = 0;
  for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx) {
      if (dx == 0 && dy == 0) continue;
      const NodeBox send = haloBoxes(s.sd, dx, dy).send;
      links.push_back({send, haloBoxes(s.sd, -dx, -dy).recv, std::vector<double>(haloDoubles(send))});
      doubles += links.back().buf.size();
    }
  for (auto _ : bs) {
    for (Link& l : links) packHalo(s.sd, s.nodes, l.send, l.buf.data());
    for (const Link& l : links) unpackHalo(s.sd, s.nodes, l.recv, l.buf.data());
    benchmark::ClobberMemory();
  }
  // Each double is read and written twice (pack, unpack).
  bs.SetBytesProcessed(static_cast<std::int64_t>(bs.iterations()) * static_cast<std::int64_t>(doubles) * 32);
  bs.counters["ghost_nodes"] = static_cast<double>(doubles / 2);
  bs.counters["ns_per_ghost_node"] = benchmark::Counter(static_cast<double>(doubles / 2) * 1e-9,
                                                        benchmark::Counter::kIsIterationInvariantRate |
                                                            benchmark::Counter::kInvert);
}

void gridSizes(benchmark::internal::Benchmark* b) {
  b->ArgsProduct({{200, 500, 700}, {1, 2}})->ArgNames({"n", "threads"})->UseRealTime()->Unit(benchmark::kMillisecond);
}
void bigGrid(benchmark::internal::Benchmark* b) {
  b->ArgsProduct({{700}, {1, 2}})->ArgNames({"n", "threads"})->UseRealTime()->Unit(benchmark::kMillisecond);
}
// The step on grids that stay in cache (128 x 128: the default scene) and in between.
void smallGrids(benchmark::internal::Benchmark* b) {
  b->ArgsProduct({{128, 350}, {1, 2}})->ArgNames({"n", "threads"})->UseRealTime()->Unit(benchmark::kMillisecond);
}
void lammpsGrid(benchmark::internal::Benchmark* b) {
  b->ArgsProduct({{500}, {1, 2}})->ArgNames({"n", "threads"})->UseRealTime()->Unit(benchmark::kMillisecond);
}

// The unqualified C++ name of T (gcc and clang spell T in __PRETTY_FUNCTION__),
// so that the names read as BENCHMARK_TEMPLATE's: BM_TimeStep<GridStencilLayout, Homogeneous>.
template <class T>
std::string_view typeName() {
  const std::string_view f = __PRETTY_FUNCTION__;
  const std::size_t begin = f.find("T = ") + 4, end = f.find_first_of(";]", begin);
  const std::string_view name = f.substr(begin, end - begin);
  const std::size_t colons = name.rfind("::");
  return colons == std::string_view::npos ? name : name.substr(colons + 2);
}

template <class L, class Kind>
std::string benchName(std::string_view bench) {
  return std::string(bench) + "<" + std::string(typeName<L>()) + ", " + std::string(typeName<Kind>()) + ">";
}

template <class L, class Kind>
void addPass(void (*sizes)(benchmark::internal::Benchmark*)) {
  benchmark::RegisterBenchmark(benchName<L, Kind>("BM_ForceAndDamage").c_str(), BM_ForceAndDamage<L, Kind>)
      ->Apply(sizes);
}
template <class L, class Kind>
void addStep(void (*sizes)(benchmark::internal::Benchmark*)) {
  benchmark::RegisterBenchmark(benchName<L, Kind>("BM_TimeStep").c_str(), BM_TimeStep<L, Kind>)->Apply(sizes);
}
template <class L, class Kind>
void addThreePassStep(void (*sizes)(benchmark::internal::Benchmark*)) {
  benchmark::RegisterBenchmark(benchName<L, Kind>("BM_TimeStepThreePasses").c_str(), BM_TimeStep<L, Kind, true>)
      ->Apply(sizes);
}

void registerBenchmarks() {
  // The pass over grid sizes, every layout.
  RegisteredLayouts::forEach([](auto l) { addPass<typename decltype(l)::type, Homogeneous>(gridSizes); });
  // Heterogeneous sample: grains, four bond classes.
  RegisteredLayouts::forEach([](auto l) { addPass<typename decltype(l)::type, Grains>(bigGrid); });
  // A full time step.
  RegisteredLayouts::forEach([](auto l) { addStep<typename decltype(l)::type, Homogeneous>(bigGrid); });
  addStep<GridStencilLayout, Homogeneous>(smallGrids);
  addThreePassStep<GridStencilLayout, Homogeneous>(smallGrids);
  addThreePassStep<GridStencilLayout, Homogeneous>(bigGrid);
  addPass<GridStencilLayout, Homogeneous>(smallGrids);
  // The LAMMPS deck (tools/lammps/run_side_by_side.sh): 500 x 500, 0.1% tension.
  addStep<GridStencilLayout, Tensile>(lammpsGrid);
  // The halo exchange (one thread: each rank packs its own halo).
  benchmark::RegisterBenchmark("BM_HaloPack", BM_HaloPack)
      ->Arg(200)
      ->Arg(700)
      ->ArgName("n")
      ->Unit(benchmark::kMicrosecond);
}

}  // namespace
}  // namespace perigrain

int main(int argc, char** argv) {
  perigrain::registerBenchmarks();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
