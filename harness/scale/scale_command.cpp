#include "harness/scale/scale_command.hpp"

#include <fmt/format.h>
#include <omp.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "harness/parallel/decomposition.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/io/atomic_file.hpp"
#include "harness/io/fields_file.hpp"
#include "harness/io/process.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/time_step.hpp"
#include "layouts/layout_registry.hpp"

namespace perigrain {
namespace fs = std::filesystem;

namespace {

std::vector<std::string> registeredLayoutNames() { return {layoutNames().begin(), layoutNames().end()}; }

struct KernelOptions {
  int nx = 700, ny = 700, steps = 200, warmup = 20;
  double horizon = 3.0;
  std::string layout = "stencil";
  std::string json;
};

// The grid spacing of the measured plate (16 nodes per unit length).
constexpr double kScaleDx = 1.0 / 16.0;

// Every node matrix, stretched to 30% of s0 and set vibrating (a deterministic
// displacement field), ghosts inside the plate included.
NodeFields vibratingPlate(const Subdomain& sd, double s0, double dx) {
  NodeFields nodes(sd.paddedSize());
  for (int ly = -sd.ghost; ly < sd.ny + sd.ghost; ++ly)
    for (int lx = -sd.ghost; lx < sd.nx + sd.ghost; ++lx) {
      if (!sd.insideGlobal(lx, ly)) continue;
      const std::size_t i = sd.index(lx, ly);
      const double x = sd.positionX(lx), y = sd.positionY(ly);
      nodes.phase[i] = kPhaseMatrix;
      nodes.ux[i] = 0.3 * s0 * (x + 0.1 * dx * std::sin(7.0 * x + 3.0 * y));
      nodes.uy[i] = 0.3 * s0 * (y + 0.1 * dx * std::cos(5.0 * x - 2.0 * y));
    }
  return nodes;
}

// The intact bonds owned by this rank.
template <class Layout>
std::int64_t ownedIntactBonds(const Layout& layout, const Subdomain& sd, const HorizonStencil& h,
                              const BondState& state) {
  std::int64_t bonds = 0;
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx)
      for (int f = 0; f < h.forwardCount(); ++f) {
        const std::size_t slot = layout.slotOf(sd.index(lx, ly), f);
        bonds += slot != kNoSlot && state.intact(slot);
      }
  return bonds;
}

// The measured steps: the kernel's component timers, the per-step reduction's
// time, the wall time, and the bonds broken (all ranks).
struct StepTimings {
  StepTimers timers;
  double reduce = 0, wall = 0;
  std::int64_t broken = 0;
};

template <class Layout>
StepTimings timeSteps(const KernelOptions& o, DomainComm& comm, const Layout& layout, const BondPhysics& physics,
                      NodeFields& nodes, BondState& state, const OverlapBoxes& boxes) {
  const double dt = 0.7 * comm.minDouble(criticalTimeStep(layout, physics, nodes, state));
  CommHalo halo{comm, nodes};
  const VerletParameters p{dt, 0.0};
  StepTimings r;
  auto step = [&](StepTimers* t) {
    // The step as three passes at every rank count (one rank would fuse it): the
    // split and the model then compare like with like.
    BreakCounts c = advanceOneStepOverlapped(layout, physics, nodes, state, p, boxes, halo, t, StepFusion::kNever);
    // The solver's per-step reduction: break counts and the reaction's ExactSum digits.
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<std::int64_t> buf(static_cast<std::size_t>(kBondClassCount) * kMaxShells + ExactSum::kDigits, 0);
    for (int k = 0; k < kBondClassCount; ++k)
      std::copy(c.by_class_shell[k].begin(), c.by_class_shell[k].end(), buf.begin() + k * kMaxShells);
    comm.sumInt64(buf.data(), buf.size());
    for (std::size_t q = 0; q < static_cast<std::size_t>(kBondClassCount) * kMaxShells; ++q) r.broken += buf[q];
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  for (int n = 0; n < o.warmup; ++n) step(nullptr);
  comm.barrier();
  const auto start = std::chrono::steady_clock::now();
  for (int n = 0; n < o.steps; ++n) r.reduce += step(&r.timers);
  comm.barrier();
  r.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

// Seconds per step of each component, the max over ranks (the slowest rank sets the pace).
nlohmann::ordered_json secondsPerStep(DomainComm& comm, const StepTimings& r, int steps) {
  const double per = 1.0 / steps;
  nlohmann::ordered_json s;
  s["total"] = comm.maxDouble(r.wall * per);
  s["interior"] = comm.maxDouble(r.timers.interior * per);
  s["halo_wait"] = comm.maxDouble(r.timers.halo_wait * per);
  s["boundary"] = comm.maxDouble(r.timers.boundary * per);
  s["integrate"] = comm.maxDouble(r.timers.integrate * per);
  s["reduce"] = comm.maxDouble(r.reduce * per);
  return s;
}

// The measured problem: a homogeneous matrix plate of nx x ny nodes (dx = 1/16,
// m = 3: 28 neighbours), every bond intact, stretched to 30% of s0 and set
// vibrating, integrated without breaking: the cost of a step is then the same at
// every step and on every rank count.
template <class Layout>
nlohmann::ordered_json runKernel(const KernelOptions& o, DomainComm& comm) {
  const double dx = kScaleDx;
  const HorizonStencil h(o.horizon, dx);
  const Subdomain sd = comm.subdomain();
  MaterialModel materials;
  materials.matrix = {1.0, 1.0e-4, 1.0};
  materials.grain = materials.matrix;
  const BondPhysics physics(materials, dx, h.horizon());
  NodeFields nodes = vibratingPlate(sd, physics.constants(BondClass::Matrix).s0, dx);
  const Notch notch{};
  const Layout layout(LayoutInputs{sd, h, nodes, notch});
  BondState state = makeInitialBondState(layout, nodes, notch);
  const std::int64_t bonds = sumInt64(comm, ownedIntactBonds(layout, sd, h, state));
  const OverlapBoxes boxes = overlapBoxes(sd, comm.hasNeighbour());
  const StepTimings timings = timeSteps(o, comm, layout, physics, nodes, state, boxes);
  nlohmann::ordered_json j;
  j["ranks"] = comm.size();
  j["threads"] = omp_get_max_threads();
  j["px"] = comm.decomposition().px;
  j["py"] = comm.decomposition().py;
  j["nx"] = o.nx;
  j["ny"] = o.ny;
  j["nodes"] = static_cast<std::int64_t>(o.nx) * o.ny;
  j["bonds"] = bonds;
  j["layout"] = std::string(Layout::kName);
  j["horizon_m"] = o.horizon;
  j["steps"] = o.steps;
  j["broken_bonds"] = timings.broken;  // 0: the measured steps must not break anything
  const nlohmann::ordered_json s = secondsPerStep(comm, timings, o.steps);
  j["seconds_per_step"] = s;
  j["halo_bytes_per_step"] = sumInt64(comm, static_cast<std::int64_t>(comm.haloBytesPerStep()));
  j["halo_bytes_per_step_max_rank"] = comm.maxInt64(static_cast<std::int64_t>(comm.haloBytesPerStep()));
  j["interior_nodes_fraction"] =
      static_cast<double>(static_cast<std::int64_t>(boxes.interior.lx1 - boxes.interior.lx0) *
                          std::max(0, boxes.interior.ly1 - boxes.interior.ly0)) /
      static_cast<double>(sd.ownedCount());
  j["ns_per_bond"] = 1e9 * (s["interior"].get<double>() + s["boundary"].get<double>()) * comm.size() *
                     omp_get_max_threads() / static_cast<double>(bonds);
  if (comm.size() > 1) {
    const PingPong pp = measurePingPong(200);
    j["mpi_latency_s"] = pp.latency;
    j["mpi_bandwidth_Bps"] = pp.bandwidth;
  }
  return j;
}

int scaleKernel(const KernelOptions& o) {
  const double dx = kScaleDx;
  auto comm = makeDomainComm(o.nx, o.ny, HorizonStencil(o.horizon, dx).ghostWidth(), dx);
  const nlohmann::ordered_json j =
      withLayout(o.layout, [&](auto layout) { return runKernel<typename decltype(layout)::type>(o, *comm); });
  if (comm->rank() == 0) {
    const std::string text = j.dump(2) + "\n";
    if (o.json.empty())
      fmt::print("{}", text);
    else
      writeFileAtomic(o.json, text);
  }
  return 0;
}

struct ScaleOptions {
  std::string out = "out/scale";
  int steps = 200, strong_grid = 700, weak_grid = 350, max_ranks = 0, max_workers = 0;
  std::vector<int> threads{1, 2};
  std::string layout = "stencil";
  std::string mpiexec = "mpiexec";
  std::string python = "/usr/bin/python3";
  std::string label;
};

std::string cpuModel() {
  std::ifstream f("/proc/cpuinfo");
  for (std::string l; std::getline(f, l);)
    if (l.rfind("model name", 0) == 0) return l.substr(l.find(':') + 2);
  return "unknown";
}

int scaleDriver(const ScaleOptions& o) {
  const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const int workers = o.max_workers > 0 ? o.max_workers : cores;
  const int max_ranks = o.max_ranks > 0 ? o.max_ranks : workers;
  fs::create_directories(fs::path(o.out) / "runs");
  nlohmann::ordered_json all;
  all["command"] = "perigrain scale";
  all["machine"] = {{"cpu", cpuModel()}, {"cores", cores}};
  all["label"] = o.label;
  all["steps"] = o.steps;
  all["layout"] = o.layout;
  for (const std::string kind : {"strong", "weak"}) {
    nlohmann::ordered_json runs = nlohmann::json::array();
    for (int t : o.threads)
      for (int r = 1; r <= max_ranks; ++r) {
        if (r * t > workers) continue;
        const int grid = kind == "strong" ? o.strong_grid
                                          : static_cast<int>(std::lround(o.weak_grid * std::sqrt(double(r * t))));
        const fs::path json = fs::path(o.out) / "runs" / fmt::format("{}_r{}_t{}.json", kind, r, t);
        // Open MPI binds each rank to one core when there are <= 2 ranks: a rank's
        // OpenMP threads would then share that core (measured: 1 rank x 2 threads ran
        // at 0.90x of 1 thread). Threaded ranks are left unbound.
        const std::string launcher = fs::path(o.mpiexec).filename().string();
        const bool open_mpi_launcher = launcher == "mpiexec" || launcher == "mpirun";
        const std::string bind = t > 1 && open_mpi_launcher ? " --bind-to none" : "";
        const std::string cmd = fmt::format(
            "OMP_NUM_THREADS={} {}{} -n {} {} scale-kernel --nx {} --ny {} --steps {} --layout {} --json {}", t,
            o.mpiexec, bind, r, selfExe(), grid, grid, o.steps, o.layout, json.string());
        fmt::print(stderr, "perigrain scale: {}\n", cmd);
        const int rc = std::system(cmd.c_str());
        if (rc != 0) {
          fmt::print(stderr, "perigrain scale: error: the run failed (status {})\n", rc);
          return 1;
        }
        std::ifstream f(json);
        runs.push_back(nlohmann::ordered_json::parse(f));
      }
    // Speed-up and efficiency against the 1-rank, 1-thread run of the same kind.
    const nlohmann::ordered_json* base = nullptr;
    for (const auto& run : runs)
      if (run["ranks"] == 1 && run["threads"] == 1) base = &run;
    if (base) {
      const double t1 = (*base)["seconds_per_step"]["total"].get<double>();
      const double n1 = (*base)["nodes"].get<double>();
      for (auto& run : runs) {
        const double tp = run["seconds_per_step"]["total"].get<double>();
        const double np = run["nodes"].get<double>();
        const int p = run["ranks"].get<int>() * run["threads"].get<int>();
        if (kind == "strong") {
          run["speedup"] = t1 / tp;
          run["efficiency"] = t1 / tp / p;
        } else {  // work grows with the workers: efficiency = (t1/N1) / (tp/Np) / p
          run["efficiency"] = (t1 / n1) / (tp / np) / p;
          run["speedup"] = (t1 / n1) / (tp / np);
        }
      }
    }
    all[kind] = runs;
  }
  const fs::path out_json = fs::path(o.out) / "scaling.json";
  writeFileAtomic(out_json.string(), all.dump(2) + "\n");
  fmt::print(stderr, "perigrain scale: wrote {}\n", out_json.string());
  const fs::path script = installedScript("scale/plot_scaling.py");
  const std::string plot = fmt::format("{} {} {} --out {}", o.python, script.string(), out_json.string(), o.out);
  fmt::print(stderr, "perigrain scale: {}\n", plot);
  if (std::system(plot.c_str()) != 0) {
    fmt::print(stderr, "perigrain scale: error: plotting failed (needs matplotlib)\n");
    return 1;
  }
  return 0;
}

}  // namespace

void addScaleCommand(CLI::App& app) {
  auto k = std::make_shared<KernelOptions>();
  CLI::App* kernel = app.add_subcommand("scale-kernel", "One timed kernel run (under mpiexec) for `perigrain scale`");
  kernel->group("");  // internal: `perigrain scale` starts it; not listed in --help
  kernel->add_option("--nx", k->nx, "Grid nodes along x")->check(CLI::Range(8, 100000))->capture_default_str();
  kernel->add_option("--ny", k->ny, "Grid nodes along y")->check(CLI::Range(8, 100000))->capture_default_str();
  kernel->add_option("--steps", k->steps, "Timed steps")->check(CLI::Range(1, 10000000))->capture_default_str();
  kernel->add_option("--warmup", k->warmup, "Untimed steps first")->check(CLI::Range(0, 100000))->capture_default_str();
  kernel->add_option("--horizon", k->horizon, "m = h/dx")->check(CLI::Range(1.0, 8.0))->capture_default_str();
  kernel->add_option("--layout", k->layout, layoutNameList())->check(CLI::IsMember(registeredLayoutNames()));
  kernel->add_option("--json", k->json, "Write the result here (rank 0) instead of stdout");
  kernel->callback([k] {
    int code = 0;
    try {
      code = scaleKernel(*k);
    } catch (const std::invalid_argument& e) {
      if (worldRank() == 0) fmt::print(stderr, "perigrain scale-kernel: error: {}\n", e.what());
      code = 2;
    }
    if (code != 0) throw CLI::RuntimeError(code);
  });

  auto o = std::make_shared<ScaleOptions>();
  CLI::App* scale = app.add_subcommand("scale", "Strong and weak scaling over MPI ranks x OpenMP threads, with plots "
                                                "and a performance model to 1,024 ranks");
  scale->add_option("--out", o->out, "Output directory")->capture_default_str();
  scale->add_option("--steps", o->steps, "Timed steps per run")->check(CLI::Range(1, 1000000))->capture_default_str();
  scale->add_option("--strong-grid", o->strong_grid, "Strong scaling: N x N nodes")->check(CLI::Range(16, 100000))
      ->capture_default_str();
  scale->add_option("--weak-grid", o->weak_grid, "Weak scaling: N x N nodes per worker (rank x thread)")
      ->check(CLI::Range(16, 100000))->capture_default_str();
  scale->add_option("--max-ranks", o->max_ranks, "Largest rank count (default: the cores present)");
  scale->add_option("--max-workers", o->max_workers, "Largest ranks x threads (default: the cores present)");
  scale->add_option("--threads", o->threads, "OpenMP thread counts per rank")->delimiter(',')->capture_default_str();
  scale->add_option("--layout", o->layout, layoutNameList())->check(CLI::IsMember(registeredLayoutNames()))
      ->capture_default_str();
  scale->add_option("--mpiexec", o->mpiexec, "The MPI launcher")->capture_default_str();
  scale->add_option("--python", o->python, "Python with matplotlib, for the plots")->capture_default_str();
  scale->add_option("--label", o->label, "A note printed on the plots (e.g. the machine's state)");
  scale->callback([o] {
    const int code = scaleDriver(*o);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace perigrain
