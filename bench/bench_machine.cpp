// This machine's limits, for context next to the kernel numbers:
//   BM_StreamTriad   a[i] = b[i] + s·c[i]  (bytes_per_second counts 24 bytes per element)
//   BM_SqrtDivide    y[i] = k / sqrt(x[i]·x[i] + 1)  — the exact sqrt and divide every bond needs
// Both over 1 and 2 threads; UseRealTime() since they are threaded.
#include <benchmark/benchmark.h>
#include <omp.h>

#include <cmath>
#include <vector>

namespace {

void BM_StreamTriad(benchmark::State& state) {
  const std::size_t n = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  std::vector<double> a(n, 0.0), b(n, 1.0), c(n, 2.0);
  const double s = 3.0;
  omp_set_num_threads(threads);
  for (auto _ : state) {
#pragma omp parallel for schedule(static)
    for (std::size_t i = 0; i < n; ++i) a[i] = b[i] + s * c[i];
    benchmark::ClobberMemory();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * static_cast<std::int64_t>(n) * 24);
  state.counters["threads"] = threads;
  omp_set_num_threads(1);
}
BENCHMARK(BM_StreamTriad)
    ->ArgsProduct({{1 << 16, 1 << 23}, {1, 2}})
    ->ArgNames({"n", "threads"})
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

void BM_SqrtDivide(benchmark::State& state) {
  const std::size_t n = 1 << 14;  // in L1/L2: measures the divider, not memory
  const int threads = static_cast<int>(state.range(0));
  omp_set_num_threads(threads);
  std::vector<std::vector<double>> xs(threads, std::vector<double>(n)), ys(threads, std::vector<double>(n));
  for (auto& x : xs)
    for (std::size_t i = 0; i < n; ++i) x[i] = 1.0 + 1e-3 * static_cast<double>(i);
  for (auto _ : state) {
#pragma omp parallel
    {
      const int t = omp_get_thread_num();
      const double* x = xs[t].data();
      double* y = ys[t].data();
      for (int rep = 0; rep < 16; ++rep)
        for (std::size_t i = 0; i < n; ++i) y[i] = 2.5 / std::sqrt(x[i] * x[i] + 1.0);
    }
    benchmark::ClobberMemory();
  }
  const double per_iter = 16.0 * static_cast<double>(n) * threads;
  state.counters["ns_per_sqrt_divide_per_core"] = benchmark::Counter(
      per_iter / threads * 1e-9, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["threads"] = threads;
  omp_set_num_threads(1);
}
BENCHMARK(BM_SqrtDivide)->Arg(1)->Arg(2)->ArgName("threads")->UseRealTime()->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
