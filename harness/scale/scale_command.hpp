// `perigrain scale`: the strong/weak scaling harness.
//  perigrain scale --out DIR [--steps S] [--strong-grid N] [--weak-grid N]
//                  [--max-ranks R] [--threads 1,2] [--layout L] [--mpiexec PATH]
// launches `mpiexec -n R perigrain scale-kernel ...` for every ranks x threads
// combination with R·T <= the cores present (or --max-workers), collects one JSON
// per run, and writes DIR/scaling.json (time per step split into interior bonds,
// halo wait, boundary bonds, integrate, reduce; speed-up; efficiency; MPI
// ping-pong latency and bandwidth), then runs harness/scale/plot_scaling.py
// (plots and the performance model extrapolated to 1,024 ranks).
// `perigrain scale-kernel` is the measured kernel itself (one run, under mpiexec).
#pragma once
#include <CLI/CLI.hpp>

namespace perigrain {

void addScaleCommand(CLI::App& app);

}  // namespace perigrain
