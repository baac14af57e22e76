// runScene as named phases (RunDriver::run): the scene, the sample and its
// split over ranks, the layout and what derives from it, then --check or the
// outputs, the solver, and the end of the run.
#include "harness/run/run_driver.hpp"

#include <fmt/format.h>
#include <omp.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

#include "harness/io/atomic_file.hpp"
#include "harness/io/process.hpp"
#include "harness/io/stop_signal.hpp"
#include "harness/parallel/gather.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/run/crack_pattern.hpp"
#include "harness/run/output_dir.hpp"
#include "harness/run/run_memory.hpp"
#include "harness/run/run_outputs.hpp"
#include "harness/run/units.hpp"
#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"
#include "harness/solvers/event/event_memory.hpp"
#include "harness/solvers/event/event_solver.hpp"
#include "harness/solvers/run_checkpoint.hpp"
#include "harness/solvers/run_phases.hpp"
#include "harness/solvers/snapback/regime_warnings.hpp"
#include "harness/solvers/snapback/snapback_solver.hpp"
#include "kernel/checksum.hpp"
#include "layouts/layout_registry.hpp"

namespace perigrain {
namespace fs = std::filesystem;

namespace {

// Node fields per padded node: ux, uy, vx, vy, fx, fy; phase; grain; damage; constraint.
constexpr double kNodeFieldBytes = 6 * 8 + 1 + 4 + 2 + 1;

std::size_t countBonds(const AnyLayout& any, const Sample& s, const BondState& state) {
  return std::visit(
      [&](const auto& layout) {
        std::size_t n = 0;
        const int nf = s.horizon.forwardCount();
        for (int ly = 0; ly < s.sd.ny; ++ly)
          for (int lx = 0; lx < s.sd.nx; ++lx)
            for (int f = 0; f < nf; ++f) {
              const std::size_t slot = layout.slotOf(s.sd.index(lx, ly), f);
              n += slot != kNoSlot && state.intact(slot);
            }
        return n;
      },
      any);
}

void printConstants(const Scene& scene, const Sample& s, const DerivedConstants& dc, const BondPhysics& physics,
                    std::size_t bonds, double dt_crit, const UnitScales& u, const Scene& as_written) {
  const bool si = u.name == "SI";
  // SI: the solver's values below, and the dimensional ones in the scene's units too.
  auto in_si = [&](double v, double scale, const std::string& unit) {
    return si ? fmt::format(" = {:.6g} {}", v * scale, unit) : std::string();
  };
  fmt::print("scene            {}\n", scene.source);
  if (si)
    fmt::print("units            SI; the values below are in solver units: length D = {:.6g} m, modulus E_m = {:.6g} "
               "Pa, time D*sqrt(rho_m/E_m) = {:.6g} s, energy per thickness E_m*D^2 = {:.6g} J/m\n",
               u.length, u.stress, u.time, u.energy);
  fmt::print("grid             {} x {} nodes, dx = {:.6g}, horizon m = {} (h = {:.6g}), {} neighbours\n", s.sd.nx,
             s.sd.ny, s.sd.dx, scene.sample.horizon, dc.horizon, s.horizon.size());
  fmt::print("nodes            {}\nbonds            {}\n", s.sd.ownedCount(), bonds);
  fmt::print("grains           {} (packing {}, phi0 = {:.4f}); target phi = {}, meshed phi = {:.4f}\n", s.grain_count,
             s.packing_source, s.packing_phi0, scene.sample.grains.phi, s.meshed_phi);
  fmt::print("notch            {:.4g} long at y = {:.4g}; grips: {} rows top and bottom\n", s.notch.length, s.notch.y,
             s.grip_rows);
  for (int c = 0; c < kBondClassCount; ++c) {
    const auto& k = physics.constants(static_cast<BondClass>(c));
    fmt::print("class {:<11} E = {:.6g}  G = {:.6g}  c = {:.6g}  k = {:.6g}  s0 = {:.6g}\n",
               bondClassName(static_cast<BondClass>(c)), k.E, k.G, k.c, k.k, k.s0);
  }
  fmt::print("matrix lattice   C1111 = {:.6g}  C1122 = {:.6g}  E_axial = {:.6g} (continuum E = {:.6g})\n",
             dc.matrix_lattice.c1111, dc.matrix_lattice.c1122, dc.matrix_lattice.youngAxial(), scene.materials.matrix.E);
  fmt::print("sigma_m          {:.6g}{} (strain {:.6g})\nkappa            {:.6g}{}\n", dc.sigma_m,
             in_si(dc.sigma_m, u.stress, "Pa"), dc.strain_m, dc.kappa, in_si(dc.kappa, u.energy, "J/m"));
  fmt::print("dt_crit          {:.6g}; dt = {:.6g}{} (dt_factor {})\n", dt_crit, scene.solver.dt_factor * dt_crit,
             in_si(scene.solver.dt_factor * dt_crit, u.time, "s"), scene.solver.dt_factor);
  fmt::print("damping          gamma = {:.6g} (zeta = {} of omega_1 = {:.6g})\n", dc.gamma, scene.solver.damping,
             dc.lowest_omega);
  // SI: the preset's strain rate in 1/s, as the scene gives it.
  for (const auto& l : si ? accuracyPresetLines(as_written, false) : accuracyPresetLines(scene, /*solver_units=*/true))
    fmt::print("accuracy         {}\n", l);
}

// `--restart DIR`: the run in DIR continues with DIR's own resolved scene; only the
// layout (and --quiet) may differ, since the checkpoint is layout-independent.
std::string restartScenePath(const RunOptions& o) {
  auto refuse = [&](const std::string& key, const std::string& why) {
    throw SceneError("--restart", 0, 0, key, fmt::format("--restart {}: {}", o.restart, why));
  };
  if (!o.scene_path.empty())
    refuse("scene", "a restarted run uses its own scene (DIR/scene.resolved.toml); allowed: --restart DIR without a "
                    "scene file");
  if (!o.sets.empty())
    refuse("--set", "--set cannot change a run that is being continued; allowed: --restart DIR [--layout L] [--quiet]");
  if (o.out_given) refuse("--out", "the outputs of a restarted run stay in DIR; allowed: --restart DIR without --out");
  const fs::path dir(o.restart);
  if (!fs::is_directory(dir)) refuse("--restart", "no such directory; allowed: the --out directory of an earlier run");
  const fs::path scene = dir / "scene.resolved.toml";
  if (!fs::is_regular_file(scene))
    refuse("--restart", "not the output directory of a perigrain run (no scene.resolved.toml); allowed: the --out "
                        "directory of an earlier run");
  return scene.string();
}

// The end of a solve: how it ended, and where it went unstable if it did.
struct SolveResult {
  RunOutcome out;
  int code = kExitOk;
  std::string error;
  std::optional<InstabilityError::Where> unstable_at;
};

// d (Eq. 8) from the node field: N_g = sum of n(x) over grain nodes, N_tot over all.
struct GrainDamage {
  std::int64_t n_grain = 0, n_total = 0;
  double d() const { return n_total > 0 ? static_cast<double>(n_grain) / n_total : 0.0; }
};

GrainDamage grainDamage(const Sample& local, DomainComm& comm) {
  std::array<std::int64_t, 2> n{0, 0};
  for (int ly = 0; ly < local.sd.ny; ++ly)
    for (int lx = 0; lx < local.sd.nx; ++lx) {
      const std::size_t i = local.sd.index(lx, ly);
      n[1] += local.nodes.damage[i];
      if (local.nodes.phase[i] == kPhaseGrain) n[0] += local.nodes.damage[i];
    }
  comm.sumInt64(n.data(), n.size());
  return {n[0], n[1]};
}

class RunDriver {
 public:
  explicit RunDriver(const RunOptions& o) : o_(o), restart_(!o.restart.empty()) {}

  int run() {
    {
      const PhaseScope setup(&clock_, RunPhase::kSetup);
      prepareScene();
      prepareSample();
      prepareLayout();
      if (o_.check) return printCheck();
      announce();
    }
    try {
      {
        const PhaseScope setup(&clock_, RunPhase::kSetup);
        openOutputs();
      }
      solve();
      const PhaseScope finishing(&clock_, RunPhase::kFinish);
      return finish();
    } catch (const FileError& e) {
      return outputFailed(e);
    }
  }

 private:
  void prepareScene();
  void prepareSample();
  void prepareLayout();
  int printCheck() const;
  void announce() const;
  void findCheckpoint();
  void openOutputs();
  void solve();
  int finish();
  void writeSummary(const GrainDamage& damage, std::uint64_t checksum);
  nlohmann::ordered_json timeSplit(double wall);
  void writeDiagnostic() const;
  void claimOutputDir();
  OutputSize outputSizeOf(const Scene& scene) const {
    const bool checkpoints = scene.output.checkpoint_every > 0 || scene.output.checkpoint_minutes > 0;
    return estimateOutputSize(whole_->sd.ownedCount(), scene.output.snapshots + 1, whole_->horizon.forwardCount(),
                              checkpoints);
  }
  int outputFailed(const FileError& e);
  int figureFailed(const FigureWriteError& e);
  void printWriteFailure(const FileError& e, const std::string& then) const;
  double memoryEstimateBytes() const {
    return static_cast<double>(event_memory_ ? event_memory_->total() : run_memory_.total());
  }

  const RunOptions& o_;
  const bool restart_;
  const std::chrono::steady_clock::time_point wall_start_ = std::chrono::steady_clock::now();
  PhaseClock clock_{wall_start_};  // summary.json "time_split" (snap-back runs)
  Scene user_scene_, scene_;  // as written, and in solver units
  UnitScales units_;
  bool event_ = false;
  std::int64_t available_ = -1;  // MemAvailable at the start
  std::optional<Sample> sample_storage_;  // the whole grid, on every rank
  Sample* whole_ = nullptr;
  std::unique_ptr<DomainComm> comm_;
  // No rank leaves before rank 0 has written everything: mpiexec kills the other
  // ranks as soon as one exits with a non-zero code (4: not finished).
  struct WaitForRoot {
    std::unique_ptr<DomainComm>& comm;
    ~WaitForRoot() {
      if (comm && comm->size() > 1) comm->barrier();
    }
  } wait_for_root_{comm_};
  std::optional<Sample> local_storage_;
  Sample* local_ = nullptr;  // this rank's block (the whole sample when serial)
  DerivedConstants dc_;
  std::optional<BondPhysics> physics_;
  std::optional<AnyLayout> layout_;
  BondState state_;
  std::size_t bonds_ = 0;
  double bytes_per_node_ = 0;
  std::optional<EventMemoryEstimate> event_memory_;
  RunMemoryEstimate run_memory_;  // snap-back runs
  std::int64_t peak_resident_ = -1;  // VmHWM, the largest over ranks
  CrackAtGrains crack_at_grains_;    // rank 0, at the end
  double dt_crit_ = 0;
  std::vector<std::string> warnings_;
  int run_threads_ = 1;
  fs::path dir_;
  std::uint64_t scene_hash_ = 0;
  std::optional<CheckpointData> resume_;
  std::string resume_name_;
  std::int64_t restarted_from_ = -1;
  std::optional<RunOutputs> outputs_;
  std::optional<OutputDirLock> lock_;  // rank 0, for the whole run
  SolveResult result_;
};



// The scene as written (with --set and --layout) and in solver units; a scene far
// too large for the memory is refused before it is meshed.
void RunDriver::prepareScene() {
  const std::string scene_path = restart_ ? restartScenePath(o_) : o_.scene_path;
  user_scene_ = scene_path.empty() ? defaultScene(o_.sets) : loadScene(scene_path, o_.sets);
  if (!o_.layout.empty()) user_scene_.solver.layout = o_.layout;
  units_ = unitScales(user_scene_);
  scene_ = toSolverUnits(user_scene_);
  event_ = scene_.solver.method == "event";
  available_ = availableMemoryBytes();
  if (!event_) {
    // The history is sized by max_steps here (no time step yet); prepareLayout
    // checks again with the time step.
    run_memory_ = estimateRunMemory(scene_, worldSize(), worldRanksOnThisHost(), omp_get_max_threads(), 0.0);
    refuseIfRunMemoryExceeds(run_memory_, available_, scene_.source);
    return;
  }
  refuseIfEventMemoryExceeds(
      eventMemoryModel(std::lround(scene_.sample.width * scene_.sample.nodes_per_diameter),
                       std::lround(scene_.sample.height * scene_.sample.nodes_per_diameter), scene_.sample.horizon,
                       kNodeFieldBytes),
      available_, scene_.source);
}

// Every rank builds the whole sample (packing, meshing: cheap and deterministic,
// so all ranks hold the same bits), then keeps its own subdomain of it.
void RunDriver::prepareSample() {
  sample_storage_.emplace(buildSample(scene_));
  whole_ = &*sample_storage_;
  try {
    comm_ = makeDomainComm(whole_->sd.nx, whole_->sd.ny, whole_->sd.ghost, whole_->sd.dx);
  } catch (const std::invalid_argument& e) {
    throw SceneError(scene_.source, 0, 0, "sample.nodes_per_diameter", e.what());
  }
  if (event_ && comm_->size() > 1)
    throw SceneError(scene_.source, 0, 0, "solver.method",
                     fmt::format("solver.method = \"event\" runs on one MPI rank only (got {} ranks); allowed: "
                                 "\"event\" on 1 rank, or \"snapback\" on any number of ranks",
                                 comm_->size()));
  local_ = whole_;
  if (comm_->size() > 1) {
    local_storage_.emplace(*whole_);
    local_storage_->sd = comm_->subdomain();
    local_storage_->nodes = extractSubdomain(whole_->nodes, whole_->sd, local_storage_->sd);
    local_ = &*local_storage_;
  }
  dc_ = deriveConstants(scene_, *whole_);
  physics_.emplace(whole_->materials, dc_.dx, dc_.horizon);
}

// The layout is chosen here, at run time, once (layouts/layout_registry.hpp);
// everything below a std::visit of it is static. Then what depends on it: the
// bond count, the memory, the event solver's factor, the stable time step.
void RunDriver::prepareLayout() {
  Sample& local = *local_;
  DomainComm& comm = *comm_;
  layout_.emplace(makeLayout(scene_.solver.layout, LayoutInputs{local.sd, local.horizon, local.nodes, local.notch}));
  state_ = std::visit([&](const auto& l) { return makeInitialBondState(l, local.nodes, local.notch); }, *layout_);
  bonds_ = static_cast<std::size_t>(sumInt64(comm, static_cast<std::int64_t>(countBonds(*layout_, local, state_))));
  bytes_per_node_ = kNodeFieldBytes * local.sd.paddedSize() / local.sd.ownedCount() +
                    std::visit([](const auto& l) { return l.bytesPerNode(); }, *layout_);
  if (event_) {
    // The factor from the symbolic analysis of the stiffness (a solver built for
    // that and dropped; the run builds its own).
    event_memory_ = std::visit(
        [&](const auto& l) {
          RunObserver none;
          const EventSolver probe(l, *physics_, scene_, local, dc_, local.nodes, state_, none);
          return probe.memoryEstimate(static_cast<std::int64_t>(bytes_per_node_ * local.sd.ownedCount()));
        },
        *layout_);
    refuseIfEventMemoryExceeds(*event_memory_, available_, scene_.source);
  }
  dt_crit_ = comm.minDouble(
      std::visit([&](const auto& l) { return criticalTimeStep(l, *physics_, local.nodes, state_); }, *layout_));
  try {
    checkTimeStep(scene_.solver.dt_factor * dt_crit_, dt_crit_, scene_.solver.force_dt);
  } catch (const std::invalid_argument& e) {
    throw SceneError(scene_.source, 0, 0, "solver.dt_factor", e.what());
  }
  // Regimes where the snap-back method is known to lose accuracy (thresholds
  // measured by `perigrain verify --full`, docs/accuracy.md); the event solver is
  // quasi-static by construction, so rate, kappa and damping do not apply to it.
  if (!event_) warnings_ = sceneRegimeWarnings(scene_, dc_, units_.time, units_.name == "SI" ? "1/s" : "");
  run_threads_ = omp_get_max_threads();
  if (!event_) {
    run_memory_ = estimateRunMemory(scene_, comm.size(), run_memory_.ranks_on_host, run_threads_,
                                    scene_.solver.dt_factor * dt_crit_);
    refuseIfRunMemoryExceeds(run_memory_, available_, scene_.source);
  }
}

int RunDriver::printCheck() const {
  if (comm_->rank() != 0) return kExitOk;
  printConstants(scene_, *whole_, dc_, *physics_, bonds_, dt_crit_, units_, user_scene_);
  if (event_memory_)
    fmt::print("event solver     {}\n", describeEventMemory(*event_memory_, available_));
  else
    fmt::print("memory           {}\n", describeRunMemory(run_memory_, available_));
  const OutputSize out = outputSizeOf(scene_);
  fmt::print("outputs          about {:.1f} MB on disk ({:.1f} MB at most, while checkpoints are kept)\n",
             out.final_bytes / 1e6, out.peak_bytes / 1e6);
  for (const auto& w : warnings_) fmt::print("warning          {}\n", w);
  return kExitOk;
}

void RunDriver::announce() const {
  if (o_.quiet || comm_->rank() != 0) return;
  for (const auto& w : warnings_) fmt::print(stderr, "perigrain run: warning: {}\n", w);
  const DomainComm& comm = *comm_;
  const std::string ranks = comm.size() > 1 ? fmt::format("{} ranks ({} x {}) x ", comm.size(),
                                                          comm.decomposition().px, comm.decomposition().py)
                                            : std::string();
  fmt::print(stderr,
             "perigrain run: {} x {} nodes, {} bonds, {} grains (phi = {:.3f}), layout {}, {}{} threads, peak memory "
             "about {:.0f} MB{} -> {}\n",
             whole_->sd.nx, whole_->sd.ny, bonds_, whole_->grain_count, whole_->meshed_phi, scene_.solver.layout, ranks,
             run_threads_, memoryEstimateBytes() / 1e6, comm.size() > 1 ? " per rank" : "",
             restart_ ? o_.restart : o_.out_dir);
}

// Rank 0 locks --out (a second concurrent run is refused) and, unless --restart
// or --overwrite, refuses a directory that holds another run's outputs; with
// --overwrite it removes those files only. Collective: a refusal throws on every rank.
void RunDriver::claimOutputDir() {
  std::string refusal;
  if (comm_->rank() == 0) {
    try {
      lock_.emplace(dir_);
      const std::vector<std::string> old = existingRunOutputs(dir_);
      if (!restart_ && !old.empty()) {
        if (!o_.overwrite) {
          std::string list;
          for (std::size_t i = 0; i < old.size() && i < 4; ++i) list += (i ? ", " : "") + old[i];
          throw SceneError("--out", 0, 0, "--out",
                           fmt::format("--out {}: holds another run's outputs ({}{}); allowed: a new or empty "
                                       "directory, --overwrite to replace them, or --restart {} to continue that run",
                                       dir_.string(), list, old.size() > 4 ? ", ..." : "", dir_.string()));
        }
        removeRunOutputs(dir_);
      }
    } catch (const SceneError& e) {
      refusal = e.detail;
    }
  }
  std::int64_t size = static_cast<std::int64_t>(refusal.size());
  comm_->broadcast(&size, sizeof size);
  refusal.resize(static_cast<std::size_t>(size));
  comm_->broadcast(refusal.data(), refusal.size());
  if (!refusal.empty()) throw SceneError("--out", 0, 0, "--out", refusal);
}

namespace {
// What the user does before going on, by the error that stopped the writes.
std::string remedyFor(int error_number) {
  switch (error_number) {
    case ENOSPC:
    case EDQUOT:
    case EFBIG:
      return "free space, then";
    case EACCES:
    case EPERM:
    case EROFS:
      return "make it writable again, then";
    default:
      return "once the cause is fixed,";
  }
}
}  // namespace

// The one line of an output that could not be written: the file and the reason,
// the space free there against what the run's outputs take, what to do about the
// error and `then` how to go on.
void RunDriver::printWriteFailure(const FileError& e, const std::string& then) const {
  const std::int64_t free_bytes = freeBytesAt(e.path());
  fmt::print(stderr, "perigrain run: error: {}; {} free there, the run's outputs take about {:.1f} MB; {} {}\n", e.what(),
             free_bytes >= 0 ? fmt::format("{:.1f} MB", free_bytes / 1e6) : std::string("unknown space"),
             outputSizeOf(scene_).peak_bytes / 1e6, remedyFor(e.errorNumber()), then);
}

// An output or checkpoint could not be written: the line above, going on by a
// restart from the checkpoint left or a run again. A summary.json saying so is
// attempted (it fails too on a full disk). Under MPI the other ranks may wait in a
// collective: the job ends with the code.
int RunDriver::outputFailed(const FileError& e) {
  const bool checkpoint = fs::exists(dir_ / kCheckpointName) || fs::exists(dir_ / kCheckpointPrevName);
  printWriteFailure(e, checkpoint ? fmt::format("continue with --restart {}", dir_.string())
                                  : std::string("run again with --overwrite"));
  try {
    nlohmann::ordered_json j;
    j["full_failure"] = false;
    j["stop_reason"] = std::string("output failed: ") + e.what();
    j["exit_code"] = kExitOutputFailed;
    j["stop_signal"] = 0;
    writeFileAtomic((dir_ / "summary.json").string(), j.dump(2) + "\n");
  } catch (const FileError&) {
  }
  if (comm_->size() > 1) abortAllRanks(kExitOutputFailed);
  return kExitOutputFailed;
}

// A figure could not be written: the same line, going on by the command that draws
// the figures (the data files and summary.json are complete, the checkpoints gone).
int RunDriver::figureFailed(const FigureWriteError& e) {
  printWriteFailure(FileError("cannot write", e.path, e.error_number), "draw the figures: " + e.command);
  return kExitOutputFailed;
}

// --restart: the newest valid checkpoint of DIR (every rank reads the same file);
// none means killed before its first one (start again) or a run that ended.
void RunDriver::findCheckpoint() {
  if (event_)
    throw SceneError("--restart", 0, 0, "solver.method",
                     "--restart continues snap-back runs only (the event solver writes no checkpoints); allowed: "
                     "solver.method = \"snapback\"");
  CheckpointData d;
  const CheckpointExpect expect{scene_hash_, whole_->sd.nx, whole_->sd.ny, whole_->horizon.forwardCount()};
  bool found = false;
  try {
    found = readLatestCheckpoint(dir_.string(), expect, d);
  } catch (const CheckpointError& e) {
    throw SceneError("--restart", 0, 0, "--restart",
                     fmt::format("{}; allowed: a checkpoint written by this scene and this version (delete "
                                 "ckpt.bin and ckpt.prev.bin to start the run again from the beginning)",
                                 e.what()));
  }
  if (found) {
    resume_name_ = (dir_ / (fs::exists(dir_ / kCheckpointName) ? kCheckpointName : kCheckpointPrevName)).string();
    resume_ = std::move(d);
    return;
  }
  const fs::path summary = dir_ / "summary.json";
  if (fs::exists(summary)) {
    std::ifstream f(summary);
    const auto j = nlohmann::json::parse(f, nullptr, /*allow_exceptions=*/false);
    if (!j.is_discarded() && j.value("stop_signal", 0) == 0)
      throw SceneError("--restart", 0, 0, "--restart",
                       fmt::format("--restart {}: the run in it has ended ({}) and left no checkpoint; nothing "
                                   "to continue (run it again without --restart)",
                                   o_.restart, j.value("stop_reason", std::string("?"))));
  }
  if (!o_.quiet && comm_->rank() == 0)
    fmt::print(stderr, "perigrain run: {} holds no checkpoint (stopped before its first one): starting from the "
                       "beginning\n", dir_.string());
}

// The output directory with the resolved scene, and the run's outputs; on
// --restart, their state at the checkpoint (history, snapshots).
void RunDriver::openOutputs() {
  DomainComm& comm = *comm_;
  const bool root = comm.rank() == 0;
  dir_ = restart_ ? o_.restart : o_.out_dir;
  if (fs::exists(dir_) && !fs::is_directory(dir_))
    throw SceneError("--out", 0, 0, "--out",
                     fmt::format("--out {}: exists and is not a directory; allowed: a directory path", o_.out_dir));
  scene_hash_ = checkpointSceneHash(user_scene_);
  claimOutputDir();
  if (restart_) findCheckpoint();
  if (root) {
    fs::create_directories(dir_);
    writeFileAtomic((dir_ / "scene.resolved.toml").string(), resolvedSceneToml(user_scene_));
  }
  comm.barrier();
  const int snapshot_count =
      resume_ ? static_cast<int>(SolverBlobReader(*resume_, resume_name_).integer("observer.snapshots")) : 0;
  const std::string snapshot_source =
      resume_ ? takeSnapshotSource(dir_, snapshot_count, whole_->sd.nx, whole_->sd.ny, comm) : std::string();
  outputs_.emplace(dir_, *whole_, o_.quiet, units_, event_, comm);
  if (!resume_) return;
  restarted_from_ = SolverBlobReader(*resume_, resume_name_).integer("o.steps");
  const int missing = outputs_->restore(*resume_, resume_name_, snapshot_source);
  if (missing > 0 && root)
    fmt::print(stderr, "perigrain run: warning: {} of the {} snapshots written before step {} could not be read "
                       "back from the interrupted run's fields file; fields.h5 continues without them\n",
               missing, snapshot_count, restarted_from_);
  if (!o_.quiet && root)
    fmt::print(stderr, "perigrain run: continuing from the checkpoint at step {} ({})\n", restarted_from_,
               resume_name_);
}

// SIGINT / SIGTERM stop the snap-back solver at its next check (<= 20 steps,
// after a checkpoint) and the event solver after its current event; the outputs
// are then written as for any unfinished run and the exit code is 128 + signal.
void RunDriver::solve() {
  installStopSignalHandlers();
  Sample& local = *local_;
  SolveResult& r = result_;
  auto unstable = [&](const InstabilityError& e) {
    r.error = e.what();
    r.unstable_at = e.where;
    r.code = kExitUnstable;
  };
  std::visit(
      [&](const auto& layout) {
        if (event_) {  // the exact quasi-static solver (harness/solvers/event/event_solver.hpp)
          EventSolver solver(layout, *physics_, scene_, local, dc_, local.nodes, state_, *outputs_);
          try {
            r.out = solver.run();
          } catch (const InstabilityError& e) {
            unstable(e);
          }
          return;
        }
        std::optional<SnapBackSolver<std::decay_t<decltype(layout)>>> solver;
        {
          const PhaseScope setup(&clock_, RunPhase::kSetup);  // its stable time step, the checkpoint read
          solver.emplace(layout, *physics_, scene_, local, dc_, local.nodes, state_, *outputs_, *comm_);
          solver->enableCheckpoints(scene_hash_);
          if (resume_) solver->restore(*resume_, resume_name_);
        }
        solver->timePhases(&clock_);
        solver->reportIn(units_);
        try {
          r.out = solver->run();
        } catch (const InstabilityError& e) {
          unstable(e);
          r.out = solver->outcome();  // how far it got: steps, time, peak, breaks
        }
      },
      *layout_);
  const PhaseScope output(&clock_, RunPhase::kOutput);
  outputs_->endProgress();
}

// The state's checksum and d, the last snapshot and the figures, the broken
// bonds, the summary (and the diagnostic of an unstable run); checkpoints go with
// a run that ended. Returns the exit code.
int RunDriver::finish() {
  Sample& local = *local_;
  DomainComm& comm = *comm_;
  const RunOutcome& out = result_.out;
  const std::uint64_t checksum =
      std::visit([&](const auto& l) { return globalStateChecksum(l, local.nodes, state_, comm); }, *layout_);
  const GrainDamage damage = grainDamage(local, comm);
  outputs_->finish(local.nodes, out.steps, out.time, out.strain);
  std::visit(
      [&](const auto& l) {
        const BrokenBondMap broken = gatherBrokenBonds(l, local, state_, comm);
        if (comm.rank() != 0) return;
        writeBrokenBonds(dir_, broken);
        crack_at_grains_ = crackAtGrains(broken, l.horizon());
      },
      *layout_);
  peak_resident_ = comm.maxInt64(peakResidentBytes());  // after the last gather: the figures are drawn apart
  const int finish_code = out.stop_signal ? 128 + out.stop_signal : (out.full_failure ? kExitOk : kExitNotFinished);
  if (comm.rank() != 0) return result_.code == kExitUnstable ? result_.code : finish_code;
  writeSummary(damage, checksum);
  // A run that ended (not stopped by a signal, not unstable) needs its checkpoints no
  // more once its summary is written (until then a failed write can --restart); a
  // stopped or unstable one keeps them for --restart / inspection.
  if (result_.code != kExitUnstable && out.stop_signal == 0) {
    std::error_code ec;
    for (const char* name : {kCheckpointName, kCheckpointPrevName, "fields.h5.restart"}) fs::remove(dir_ / name, ec);
  }
  if (result_.code == kExitUnstable) writeDiagnostic();
  // crack.png/.svg and stress_strain.png/.svg from the files just written; without
  // Python and matplotlib one line says how to draw them later (the data are complete).
  FigureWriteError figure_error;
  if (o_.figures && !drawFigures("perigrain run", "run/figures.py", {dir_.string()},
                                 "crack.png/.svg and stress_strain.png/.svg", &figure_error) &&
      !figure_error.path.empty())
    return figureFailed(figure_error);
  if (result_.code == kExitUnstable) return result_.code;
  if (!o_.quiet)
    fmt::print(stderr, "perigrain run: {} after {} steps, {} snap-backs, peak stress/sigma_m = {:.4f}, d = {:.4f}, "
                       "{:.1f} s; outputs in {}\n",
               out.full_failure ? "full failure" : out.stop_reason, out.steps, out.snapbacks, out.peak_stress,
               damage.d(), std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start_).count(),
               dir_.string());
  return finish_code;
}

// Where this rank's wall time went (rank 0 writes it): seconds per phase
// (harness/solvers/run_phases.hpp), the part no phase holds (the loop's own
// bookkeeping), and wall over the force passes: how far the run is from a kernel
// alone. Snap-back runs only (the event solver's loop is not split).
nlohmann::ordered_json RunDriver::timeSplit(double wall) {
  if (event_) return nullptr;
  nlohmann::ordered_json seconds;
  for (int p = 0; p < kRunPhaseCount; ++p)
    seconds[std::string(kRunPhaseNames[p])] = clock_.seconds(static_cast<RunPhase>(p));
  nlohmann::ordered_json j;
  j["seconds"] = seconds;
  j["total"] = wall;
  j["unattributed"] = wall - clock_.attributed();
  const double force = clock_.seconds(RunPhase::kForcePass);
  j["wall_over_force_pass"] = force > 0 ? nlohmann::ordered_json(wall / force) : nlohmann::ordered_json(nullptr);
  return j;
}

void RunDriver::writeSummary(const GrainDamage& damage, std::uint64_t checksum) {
  const RunOutcome& out = result_.out;
  const UnitScales& units = units_;
  clock_.settle();  // first: every phase ends before the wall time is read
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start_).count();
  nlohmann::ordered_json j;
  j["version"] = "perigrain 0.1";
  j["full_failure"] = out.full_failure;
  j["stop_reason"] = result_.code == kExitUnstable ? result_.error : out.stop_reason;
  j["nodes"] = whole_->sd.ownedCount();
  j["bonds"] = bonds_;
  j["grains"] = whole_->grain_count;
  j["phi_target"] = scene_.sample.grains.phi;
  j["phi_meshed"] = whole_->meshed_phi;
  j["psi"] = scene_.materials.psi ? nlohmann::json(*scene_.materials.psi) : nlohmann::json(nullptr);
  nlohmann::ordered_json broken;
  for (int c = 0; c < kBondClassCount; ++c)
    broken[std::string(bondClassName(static_cast<BondClass>(c)))] = out.broken.ofClass(static_cast<BondClass>(c));
  j["broken_bonds"] = broken;
  j["broken_bonds_total"] = out.broken.total();
  j["damage_grain_N_g"] = damage.n_grain;
  j["damage_total_N_tot"] = damage.n_total;
  j["grain_damage_d"] = damage.d();
  // How the crack met the grains (harness/run/crack_pattern.hpp): whole grains, those
  // within a horizon of the crack, and of these the crossed, deflected and bypassed.
  const CrackAtGrains& c = crack_at_grains_;
  j["grains_whole"] = c.grains;
  j["grains_reached"] = c.reached;
  j["grains_crossed"] = c.crossed;
  j["grains_deflected"] = c.deflected;
  j["grains_bypassed"] = c.bypassed;
  j["crack_pattern"] = c.dominant();
  // Stresses over the matrix strength (as history.csv's stress_over_sigma_m); sigma_m,
  // the energies and the times in the scene's units, named beside them.
  j["peak_stress_over_sigma_m"] = out.peak_stress;
  j["strain_at_peak"] = out.strain_at_peak;
  j["final_stress_over_sigma_m"] = out.final_stress;
  j["units"] = units.name;
  j["sigma_m"] = dc_.sigma_m * units.stress;
  j["stress_units"] = units.stress_name;
  j["energy_units"] = units.energy_name;
  j["time_units"] = units.time_name;
  j["released_energy"] = out.released_energy * units.energy;
  j["kappa"] = dc_.kappa * units.energy;
  j["snapbacks"] = out.snapbacks;
  j["equilibria"] = out.equilibria;
  // The first step with the crack across the sample (within a horizon of the right
  // edge, away from the grips); -1 if it never got there.
  j["crack_crossed_step"] = out.crack_crossed_step;
  j["max_equilibrium_residual"] = out.max_equilibrium_residual;  // over sigma_m dx
  j["max_equilibrium_imbalance"] = out.max_equilibrium_imbalance;  // over the stress
  j["relaxation"] = scene_.solver.relaxation;
  j["steps"] = out.steps;
  j["kernel_passes"] = out.kernel_passes;
  j["time"] = out.time * units.time;
  j["dt"] = out.dt * units.time;
  j["dt_crit"] = out.dt_crit * units.time;
  j["wall_seconds"] = wall;
  j["time_split"] = timeSplit(wall);
  j["layout"] = scene_.solver.layout;
  j["ranks"] = comm_->size();
  j["warnings"] = warnings_;
  // What solver.accuracy picked, its strain rate in the scene's units (SI: 1/s).
  j["accuracy"] = units.name == "SI" ? accuracyPresetLines(user_scene_, false) : accuracyPresetLines(scene_, true);
  j["stop_signal"] = out.stop_signal;  // 2 (SIGINT) / 15 (SIGTERM) when stopped early, else 0
  j["restarted_from_step"] = restarted_from_ >= 0 ? nlohmann::json(restarted_from_) : nlohmann::json(nullptr);
  j["threads"] = run_threads_;
  // The estimate `run --check` prints and the measured peak resident set (VmHWM)
  // of the largest rank, in MB (1e6 bytes).
  j["memory_estimate_mb"] = std::round(memoryEstimateBytes() / 1e5) / 10;
  j["peak_memory_mb"] = peak_resident_ >= 0 ? nlohmann::json(std::round(peak_resident_ / 1e5) / 10) : nlohmann::json(nullptr);
  j["state_checksum"] = fmt::format("{:016x}", checksum);
  writeFileAtomic((dir_ / "summary.json").string(), j.dump(2) + "\n");
}

// What went unstable and where (JSON), next to the state at detection, which is
// the last snapshot of fields.h5 (written by RunOutputs::finish).
void RunDriver::writeDiagnostic() const {
  const RunOutcome& out = result_.out;
  nlohmann::ordered_json diag;
  diag["message"] = result_.error;
  if (result_.unstable_at) {
    const auto& w = *result_.unstable_at;
    diag["kind"] = w.kind;
    diag["step"] = w.step;
    diag["node"] = w.node;
    // In the scene's units (SI: metres, m/s, N/m, J/m), as the message quotes them.
    const double L = units_.length, V = units_.velocity(), F = units_.force(), U = units_.energy;
    diag["position"] = {w.x * L, w.y * L};
    auto finite = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(fmt::format("{}", v)); };
    diag["displacement"] = {finite(w.state[0] * L), finite(w.state[1] * L)};
    diag["velocity"] = {finite(w.state[2] * V), finite(w.state[3] * V)};
    diag["force"] = {finite(w.state[4] * F), finite(w.state[5] * F)};
    diag["kinetic_energy"] = finite(w.kinetic_energy * U);
    diag["grip_work"] = finite(w.grip_work * U);
  }
  diag["units"] = {{"position", units_.length_name},
                   {"displacement", units_.length_name},
                   {"velocity", units_.velocity_name},
                   {"force", units_.force_name + " (per unit thickness)"},
                   {"kinetic_energy", units_.energy_name},
                   {"grip_work", units_.energy_name},
                   {"dt", units_.time_name}};
  diag["dt"] = out.dt * units_.time;
  diag["dt_over_dt_crit"] = out.dt_crit > 0 ? out.dt / out.dt_crit : 0.0;
  diag["dt_factor"] = scene_.solver.dt_factor;
  diag["damping"] = scene_.solver.damping;
  diag["snapshot"] = "the last snapshot of fields.h5 is the state at detection";
  writeFileAtomic((dir_ / "diagnostic.json").string(), diag.dump(2) + "\n");
  fmt::print(stderr, "perigrain run: {}\nperigrain run: diagnostic in {} (state at detection: last snapshot of "
                     "fields.h5)\n",
             result_.error, (dir_ / "diagnostic.json").string());
}

}  // namespace

int runScene(const RunOptions& options) { return RunDriver(options).run(); }

}  // namespace perigrain
