#include "harness/app/run_command.hpp"
#include "harness/solvers/snapback/regime_warnings.hpp"

#include <fmt/format.h>
#include <omp.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "harness/parallel/mpi_comm.hpp"
#include "harness/parallel/gather.hpp"
#include "harness/io/atomic_file.hpp"
#include "harness/io/fields_file.hpp"
#include "harness/io/number_text.hpp"
#include "harness/io/plot.hpp"
#include "harness/solvers/run_checkpoint.hpp"
#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"
#include "harness/scene/scene_schema.hpp"
#include "harness/io/stop_signal.hpp"
#include "harness/solvers/event/event_memory.hpp"
#include "harness/solvers/event/event_solver.hpp"
#include "harness/solvers/snapback/snapback_solver.hpp"
#include "kernel/checksum.hpp"
#include "layouts/layout_registry.hpp"

namespace perigrain {
namespace fs = std::filesystem;

namespace {

// Node fields per padded node: ux, uy, vx, vy, fx, fy; phase; grain; damage; constraint.
constexpr double kNodeFieldBytes = 6 * 8 + 1 + 4 + 2 + 1;

struct RunOptions {
  std::string scene_path;
  std::string layout;
  std::string out_dir = "out";
  std::vector<std::string> sets;
  bool quiet = false;
  bool check = false;
  bool keys = false;  // --keys: print the scene key table and exit
  std::string restart;  // --restart DIR: continue the run in DIR from its last checkpoint
  bool out_given = false;
};

// Owned nodes of the (single) subdomain in global row-major order.
template <class T>
std::vector<T> globalField(const Subdomain& sd, const std::vector<T>& padded) {
  std::vector<T> out;
  out.reserve(sd.ownedCount());
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) out.push_back(padded[sd.index(lx, ly)]);
  return out;
}


// The solver works in nondimensional units: lengths in mean grain diameters D,
// moduli in units of Em, densities in units of rho_m, time in D·sqrt(rho_m/Em).
// An SI scene is converted once, here, and the outputs that carry units (time,
// energy per unit thickness, stress) are converted back when written.
struct UnitScales {
  double time = 1.0, energy = 1.0, stress = 1.0;
  std::string name = "nondimensional";
};

UnitScales unitScales(const Scene& s) {
  UnitScales u;
  if (s.units.system != "SI") return u;
  const double D = s.units.mean_diameter, E0 = s.materials.matrix.E, rho0 = s.materials.matrix.density;
  u.time = D * std::sqrt(rho0 / E0);
  u.energy = E0 * D * D;  // J per metre of thickness
  u.stress = E0;
  u.name = "SI";
  return u;
}

Scene toSolverUnits(Scene s) {
  if (s.units.system != "SI") return s;
  const double D = s.units.mean_diameter, E0 = s.materials.matrix.E, rho0 = s.materials.matrix.density;
  auto phase = [&](PhaseSpec& p) {
    p.E /= E0;
    p.G /= E0 * D;
    p.density /= rho0;
  };
  auto pair = [&](PairSpec& p) {
    if (p.E) *p.E /= E0;
    if (p.G) *p.G /= E0 * D;
  };
  phase(s.materials.matrix);
  phase(s.materials.grain);
  pair(s.materials.interface);
  pair(s.materials.inter_grain);
  s.loading.strain_rate *= D * std::sqrt(rho0 / E0);
  return s;
}

// Under MPI every rank runs the observer (the calls are collective: snapshots
// gather the owned blocks); only rank 0 writes files and prints.
class DriverObserver final : public RunObserver {
 public:
  DriverObserver(const fs::path& dir, const Sample& sample, bool quiet, const UnitScales& units, DomainComm& comm)
      : dir_(dir), sample_(sample), quiet_(quiet || comm.rank() != 0), units_(units), comm_(comm),
        root_(comm.rank() == 0), parallel_(comm.size() > 1 && FieldsWriter::parallelSupported()), tty_(isatty(2)), last_write_(std::chrono::steady_clock::now()),
        last_progress_(last_write_) {
    history_ =
        "step,time,strain,stress_over_sigma_m,broken_matrix,broken_grain,broken_interface,broken_inter_grain,"
        "released_energy,snapbacks,event,residual\n";
    // `sample` is the whole grid (every rank builds it): the static fields need no gather.
    StaticFields f{sample.sd.nx, sample.sd.ny, sample.sd.dx, globalField(sample.sd, sample.nodes.phase),
                   globalField(sample.sd, sample.nodes.grain)};
    if (parallel_) {
      // Parallel HDF5: every rank writes its own block of fields.h5 collectively.
      const Subdomain sd = comm.subdomain();
      StaticFields mine{sample.sd.nx, sample.sd.ny, sample.sd.dx, {}, {}};
      for (int ly = 0; ly < sd.ny; ++ly)
        for (int lx = 0; lx < sd.nx; ++lx) {
          const std::size_t g = sample.sd.index(sd.x0 + lx, sd.y0 + ly);
          mine.phase.push_back(sample.nodes.phase[g]);
          mine.grain.push_back(sample.nodes.grain[g]);
        }
      fields_.emplace(dir.string(), mine, FieldsBlock{sd.x0, sd.y0, sd.nx, sd.ny, comm.nativeComm()});
    } else if (root_) {
      fields_.emplace(dir.string(), f);
    }
    static_fields_ = std::move(f);
  }

  void onHistory(const HistoryRow& r) override {
    history_ += fmt::format("{},{},{},{},{},{},{},{},{},{},{},{}\n", r.step, g17(r.time * units_.time),
                            g17(r.strain), g17(r.stress), r.broken[0], r.broken[1], r.broken[2], r.broken[3],
                            g17(r.released_energy * units_.energy), r.snapbacks, r.event,
                            std::isnan(r.residual) ? std::string() : g17(r.residual));
    strain_.push_back(r.strain);
    stress_.push_back(r.stress);
    if (r.event == "snapback") {
      snap_strain_.push_back(r.strain);
      snap_stress_.push_back(r.stress);
    }
    const auto now = std::chrono::steady_clock::now();
    if (now - last_write_ > std::chrono::seconds(10)) {
      writeHistory();
      last_write_ = now;
    }
  }

  void onSnapshot(std::int64_t step, double time, double strain, const NodeFields& n) override {
    if (parallel_) {
      const Subdomain sd = comm_.subdomain();
      fields_->writeSnapshot(step, time, strain, globalField(sd, n.damage), globalField(sd, n.ux), globalField(sd, n.uy));
      return;
    }
    const auto damage = gatherOwned(comm_, n.damage);
    const auto ux = gatherOwned(comm_, n.ux), uy = gatherOwned(comm_, n.uy);
    if (root_) fields_->writeSnapshot(step, time, strain, damage, ux, uy);
  }

  void onProgress(const ProgressInfo& p) override {
    if (quiet_) return;
    const auto now = std::chrono::steady_clock::now();
    if (!tty_ && now - last_progress_ < std::chrono::seconds(5)) return;
    last_progress_ = now;
    const double eta = p.crack_extent > 0.05 ? p.elapsed * (1.0 - p.crack_extent) / p.crack_extent : -1.0;
    const std::string line =
        fmt::format("step {:>8}  strain {:.4e}  stress/sigma_m {:+.4f}  broken {:>7}  snap-backs {:>4}  crack {:3.0f}%  "
                    "elapsed {:6.1f} s  ETA {}",
                    p.step, p.strain, p.stress, p.broken, p.snapbacks, 100 * p.crack_extent, p.elapsed,
                    eta < 0 ? std::string("?") : fmt::format("{:.0f} s", eta));
    if (tty_)
      std::fprintf(stderr, "\r%s\033[K", line.c_str());
    else
      std::fprintf(stderr, "%s\n", line.c_str());
  }

  void endProgress() {
    if (!quiet_ && tty_) std::fprintf(stderr, "\n");
  }

  // The observer's part of a checkpoint: the history so far and how many snapshots
  // fields.h5 holds; rank 0 writes the file (and history.csv, so that the two agree).
  void onCheckpoint(CheckpointData& d) override {
    d.solver["observer.history"] = history_;
    d.solver["observer.snapshots"] = std::int64_t{fields_ ? fields_->snapshotCount() : 0};
    if (!root_) return;
    writeCheckpoint(dir_.string(), d);
    writeHistory();
  }

  // --restart: the history and the plot series up to the checkpoint, and its
  // snapshots copied from the interrupted run's file `source` into the new
  // fields.h5 in the same order (so the file is written exactly as an
  // uninterrupted run writes it). Returns how many snapshots could not be read.
  int restore(const CheckpointData& d, const std::string& name, const std::string& source) {
    const SolverBlobReader r(d, name);
    history_ = r.bytes("observer.history");
    // Rebuild the plot series from the history (strain and stress are columns 2 and
    // 3, unscaled; %.17g text reads back to the same doubles).
    std::size_t pos = history_.find('\n');
    while (pos != std::string::npos && pos + 1 < history_.size()) {
      const std::size_t end = history_.find('\n', pos + 1);
      const std::string row = history_.substr(pos + 1, end - pos - 1);
      std::vector<std::string> cols;
      for (std::size_t a = 0, b; a <= row.size(); a = b + 1) {
        b = row.find(',', a);
        if (b == std::string::npos) b = row.size();
        cols.push_back(row.substr(a, b - a));
      }
      if (cols.size() >= 11) {
        const double strain = std::strtod(cols[2].c_str(), nullptr), stress = std::strtod(cols[3].c_str(), nullptr);
        strain_.push_back(strain);
        stress_.push_back(stress);
        if (cols[10] == "snapback") {
          snap_strain_.push_back(strain);
          snap_stress_.push_back(stress);
        }
      }
      pos = end;
    }
    const int k = static_cast<int>(r.integer("observer.snapshots"));
    const int nx = sample_.sd.nx, ny = sample_.sd.ny;
    for (int i = 0; i < k; ++i) {
      FieldsSnapshot snap;
      bool ok = true;
      if (parallel_ || root_) ok = !source.empty() && readFieldsSnapshot(source, i, nx, ny, snap);
      if (parallel_) ok = !comm_.anyTrue(!ok);  // every rank writes (collectively) or none
      if (!ok) return k - i;
      if (parallel_) {
        const Subdomain sd = comm_.subdomain();
        std::vector<std::uint16_t> dmg;
        std::vector<double> ux, uy;
        for (int ly = 0; ly < sd.ny; ++ly)
          for (int lx = 0; lx < sd.nx; ++lx) {
            const std::size_t g = static_cast<std::size_t>(sd.y0 + ly) * nx + sd.x0 + lx;
            dmg.push_back(snap.damage[g]);
            ux.push_back(snap.ux[g]);
            uy.push_back(snap.uy[g]);
          }
        fields_->writeSnapshot(snap.step, snap.time, snap.strain, dmg, ux, uy);
      } else if (root_) {
        fields_->writeSnapshot(snap.step, snap.time, snap.strain, snap.damage, snap.ux, snap.uy);
      }
    }
    return 0;
  }

  void writeHistory() {
    if (root_) writeFileAtomic((dir_ / "history.csv").string(), history_);
  }

  void finish(const NodeFields& n, std::int64_t step, double time, double strain, const std::string& title) {
    onSnapshot(step, time, strain, n);
    const auto damage = gatherOwned(comm_, n.damage);
    if (parallel_) fields_->finish();  // collective
    if (!root_) return;
    if (!parallel_) fields_->finish();
    writeHistory();
    renderCrackMap((dir_ / "crack.png").string(), static_fields_, damage, sample_.horizon.size(),
                   sample_.notch.length, sample_.notch.y, title);
    std::vector<Series> series{{strain_, stress_, Rgb{30, 90, 180}, "stress / sigma_m", false}};
    if (!snap_strain_.empty()) series.push_back({snap_strain_, snap_stress_, Rgb{200, 40, 40}, "snap-back (strain relaxed)", true, false});
    renderLinePlot((dir_ / "stress_strain.png").string(), series, title, "applied strain", "stress / sigma_m");
  }

 private:
  fs::path dir_;
  const Sample& sample_;
  bool quiet_;
  UnitScales units_;
  DomainComm& comm_;
  bool root_;
  bool parallel_;  // fields.h5 by parallel HDF5 (else gathered to rank 0, which writes it)
  bool tty_;
  std::string history_;
  std::optional<FieldsWriter> fields_;
  StaticFields static_fields_;
  std::vector<double> strain_, stress_, snap_strain_, snap_stress_;
  std::chrono::steady_clock::time_point last_write_, last_progress_;
};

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
                    std::size_t bonds, double bytes, double dt_crit) {
  fmt::print("scene            {}\n", scene.source);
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
  fmt::print("sigma_m          {:.6g} (strain {:.6g})\nkappa            {:.6g}\n", dc.sigma_m, dc.strain_m, dc.kappa);
  fmt::print("dt_crit          {:.6g}; dt = {:.6g} (dt_factor {})\n", dt_crit, scene.solver.dt_factor * dt_crit,
             scene.solver.dt_factor);
  fmt::print("damping          gamma = {:.6g} (zeta = {} of omega_1 = {:.6g})\n", dc.gamma, scene.solver.damping,
             dc.lowest_omega);
  for (const auto& l : accuracyPresetLines(scene, /*solver_units=*/true)) fmt::print("accuracy         {}\n", l);
  fmt::print("precision        {}\n",
             scene.solver.precision == "fast"
                 ? "fast (solver.precision: float sqrt and divide + two Newton steps in double; docs/performance.md)"
                 : "exact (solver.precision: IEEE double sqrt and divide)");
  fmt::print("memory           {:.1f} MiB ({:.1f} bytes per node)\n", bytes * s.sd.ownedCount() / (1 << 20), bytes);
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

// The interrupted run's snapshots live in fields.h5.partial (killed), fields.h5
// (stopped by a signal: finished files) or fields.h5.restart (an earlier restart
// that was itself interrupted). Rank 0 picks the first that holds all `count`
// snapshots the checkpoint knows of and renames it to fields.h5.restart, out of
// the way of the new writer. Returns its path on every rank, or "" if none has them.
std::string takeSnapshotSource(const fs::path& dir, int count, int nx, int ny, DomainComm& comm) {
  const fs::path target = dir / "fields.h5.restart";
  std::int64_t found = 0;
  if (comm.rank() == 0 && count > 0) {
    for (const char* name : {"fields.h5.restart", FieldsWriter::kPartialName, FieldsWriter::kH5Name}) {
      FieldsSnapshot probe;
      const fs::path p = dir / name;
      if (!fs::exists(p) || !readFieldsSnapshot(p.string(), count - 1, nx, ny, probe)) continue;
      if (p != target) fs::rename(p, target);
      found = 1;
      break;
    }
  }
  found = comm.maxInt64(found);
  return found ? target.string() : std::string();
}

// broken_bonds.csv: every bond the run broke (intact at the start, broken at the
// end), by its two end nodes in global grid coordinates and its class, in
// canonical order (owner node in global row-major order, then forward offset).
// Rank 0 writes it from the gathered forward-bond bits. Collective.
template <BondLayout L>
void writeBrokenBonds(const fs::path& dir, const L& layout, const Sample& local, const BondState& final_state,
                      DomainComm& comm) {
  const BondState initial = makeInitialBondState(layout, local.nodes, local.notch);
  const int w = forwardWordCount(layout.horizon());
  const auto before = gatherOwned(comm, forwardBitWords(layout, initial), w);
  const auto after = gatherOwned(comm, forwardBitWords(layout, final_state), w);
  const auto phase = gatherOwned(comm, local.nodes.phase);
  const auto grain = gatherOwned(comm, local.nodes.grain);
  if (comm.rank() != 0) return;
  const HorizonStencil& h = layout.horizon();
  const int nx = comm.decomposition().nx_global;
  std::string csv = "ix,iy,jx,jy,class\n";
  for (std::size_t g = 0; g < phase.size(); ++g)
    for (int f = 0; f < h.forwardCount(); ++f) {
      const std::uint64_t bit = std::uint64_t{1} << (f & 63);
      if (!(before[g * w + f / 64] & bit) || (after[g * w + f / 64] & bit)) continue;
      const Offset& o = h.offset(h.canonicalOfForward(f));
      const int ix = static_cast<int>(g % nx), iy = static_cast<int>(g / nx);
      const std::size_t j = static_cast<std::size_t>(iy + o.oy) * nx + (ix + o.ox);
      const BondClass c = BondPhysics::classify(phase[g], grain[g], phase[j], grain[j]);
      csv += fmt::format("{},{},{},{},{}\n", ix, iy, ix + o.ox, iy + o.oy, bondClassName(c));
    }
  writeFileAtomic((dir / "broken_bonds.csv").string(), csv);
}

int runScene(const RunOptions& o) {
  const auto wall_start = std::chrono::steady_clock::now();
  const bool restart = !o.restart.empty();
  const std::string scene_path = restart ? restartScenePath(o) : o.scene_path;
  Scene user_scene = scene_path.empty() ? defaultScene(o.sets) : loadScene(scene_path, o.sets);
  if (!o.layout.empty()) user_scene.solver.layout = o.layout;
  const UnitScales units = unitScales(user_scene);
  Scene scene = toSolverUnits(user_scene);
  const bool event = scene.solver.method == "event";
  // The event loop runs on EventOptions::threads (one). Set before the first
  // parallel region, so that OpenMP's pool is no larger than the loop's teams: an
  // idle larger pool made every region of the one-thread loop cost milliseconds
  // on shared cores (docs/performance.md, "Event solver").
  if (event) omp_set_num_threads(eventOptionsOf(scene).threads);
  const std::int64_t available = event ? memAvailableBytes() : -1;
  if (event)  // a scene far too large for the event solver is refused before it is meshed
    refuseIfEventMemoryExceeds(
        eventMemoryModel(std::lround(scene.sample.width * scene.sample.nodes_per_diameter),
                         std::lround(scene.sample.height * scene.sample.nodes_per_diameter), scene.sample.horizon,
                         kNodeFieldBytes),
        available, scene.source);
  // Every rank builds the whole sample (packing, meshing: cheap and deterministic,
  // so all ranks hold the same bits), then keeps its own subdomain of it.
  Sample sample = buildSample(scene);
  std::unique_ptr<DomainComm> comm_owner;
  try {
    comm_owner = makeDomainComm(sample.sd.nx, sample.sd.ny, sample.sd.ghost, sample.sd.dx);
  } catch (const std::invalid_argument& e) {
    throw SceneError(scene.source, 0, 0, "sample.nodes_per_diameter", e.what());
  }
  DomainComm& comm = *comm_owner;
  if (scene.solver.method == "event" && comm.size() > 1)  // issue 9: one rank for now
    throw SceneError(scene.source, 0, 0, "solver.method",
                     fmt::format("solver.method = \"event\" runs on one MPI rank only (got {} ranks); allowed: "
                                 "\"event\" on 1 rank, or \"snapback\" on any number of ranks",
                                 comm.size()));
  const bool root = comm.rank() == 0;
  // No rank leaves before rank 0 has written everything: mpiexec kills the other
  // ranks as soon as one exits with a non-zero code (4: not finished).
  struct WaitForRoot {
    DomainComm& comm;
    ~WaitForRoot() {
      if (comm.size() > 1) comm.barrier();
    }
  } wait_for_root{comm};
  std::optional<Sample> local_storage;
  if (comm.size() > 1) {
    local_storage.emplace(sample);
    local_storage->sd = comm.subdomain();
    local_storage->nodes = extractSubdomain(sample.nodes, sample.sd, local_storage->sd);
  }
  Sample& local = local_storage ? *local_storage : sample;
  const DerivedConstants dc = deriveConstants(scene, sample);
  const BondPhysics physics(sample.materials, dc.dx, dc.horizon);
  // The layout is chosen here, at run time, once (layouts/layout_registry.hpp);
  // everything below a std::visit of it is static.
  AnyLayout any = makeLayout(scene.solver.layout, LayoutInputs{local.sd, local.horizon, local.nodes, local.notch});
  BondState state = std::visit([&](const auto& l) { return makeInitialBondState(l, local.nodes, local.notch); }, any);
  const std::size_t bonds =
      static_cast<std::size_t>(sumInt64(comm, static_cast<std::int64_t>(countBonds(any, local, state))));
  const double bytes = kNodeFieldBytes * local.sd.paddedSize() / local.sd.ownedCount() +
                       std::visit([](const auto& l) { return l.bytesPerNode(); }, any);
  // The event solver's memory, its factor from the symbolic analysis of the
  // stiffness (a solver built for that and dropped; the run builds its own).
  std::optional<EventMemoryEstimate> event_memory;
  if (event) {
    event_memory = std::visit(
        [&](const auto& l) {
          RunObserver none;
          const EventSolver probe(l, physics, scene, local, dc, local.nodes, state, none);
          return probe.memoryEstimate(static_cast<std::int64_t>(bytes * local.sd.ownedCount()));
        },
        any);
    refuseIfEventMemoryExceeds(*event_memory, available, scene.source);
  }
  const double dt_crit = comm.minDouble(
      std::visit([&](const auto& l) { return criticalTimeStep(l, physics, local.nodes, state); }, any));
  try {
    checkTimeStep(scene.solver.dt_factor * dt_crit, dt_crit, scene.solver.force_dt);
  } catch (const std::invalid_argument& e) {
    throw SceneError(scene.source, 0, 0, "solver.dt_factor", e.what());
  }
  // Regimes where the snap-back method is known to lose accuracy (thresholds measured
  // by `perigrain verify --full`, docs/accuracy.md); the event solver is quasi-static
  // by construction, so rate, kappa and damping do not apply to it.
  const std::vector<std::string> warnings =
      scene.solver.method == "event" ? std::vector<std::string>{} : sceneRegimeWarnings(scene, dc);
  if (o.check) {
    if (root) {
      printConstants(scene, sample, dc, physics, bonds, bytes, dt_crit);
      if (event_memory) fmt::print("event solver     {}\n", describeEventMemory(*event_memory, available));
      for (const auto& w : warnings) fmt::print("warning          {}\n", w);
    }
    return kExitOk;
  }
  if (!o.quiet && root)
    for (const auto& w : warnings) fmt::print(stderr, "perigrain run: warning: {}\n", w);
  const int run_threads = omp_get_max_threads();
  if (!o.quiet && root) {
    const std::string ranks =
        comm.size() > 1 ? fmt::format("{} ranks ({} x {}) x ", comm.size(), comm.decomposition().px,
                                      comm.decomposition().py)
                        : std::string();
    fmt::print(stderr, "perigrain run: {} x {} nodes, {} bonds, {} grains (phi = {:.3f}), layout {}, {}{} threads -> {}\n",
               sample.sd.nx, sample.sd.ny, bonds, sample.grain_count, sample.meshed_phi, scene.solver.layout, ranks,
               run_threads, restart ? o.restart : o.out_dir);
  }
  const fs::path dir(restart ? o.restart : o.out_dir);
  if (fs::exists(dir) && !fs::is_directory(dir))
    throw SceneError("--out", 0, 0, "--out",
                     fmt::format("--out {}: exists and is not a directory; allowed: a directory path", o.out_dir));
  // --restart: the newest valid checkpoint of DIR (every rank reads the same file).
  const std::uint64_t scene_hash = checkpointSceneHash(user_scene);
  std::optional<CheckpointData> resume;
  std::string resume_name;
  if (restart) {
    if (scene.solver.method == "event")
      throw SceneError("--restart", 0, 0, "solver.method",
                       "--restart continues snap-back runs only (the event solver writes no checkpoints); allowed: "
                       "solver.method = \"snapback\"");
    CheckpointData d;
    const CheckpointExpect expect{scene_hash, sample.sd.nx, sample.sd.ny, sample.horizon.forwardCount()};
    bool found = false;
    try {
      found = readLatestCheckpoint(dir.string(), expect, d);
    } catch (const CheckpointError& e) {
      throw SceneError("--restart", 0, 0, "--restart",
                       fmt::format("{}; allowed: a checkpoint written by this scene and this version (delete "
                                   "ckpt.bin and ckpt.prev.bin to start the run again from the beginning)",
                                   e.what()));
    }
    if (found) {
      resume_name = (dir / (fs::exists(dir / kCheckpointName) ? kCheckpointName : kCheckpointPrevName)).string();
      resume = std::move(d);
    } else {
      // No checkpoint: killed before its first one (start again), or a run that ended.
      const fs::path summary = dir / "summary.json";
      if (fs::exists(summary)) {
        std::ifstream f(summary);
        const auto j = nlohmann::json::parse(f, nullptr, /*allow_exceptions=*/false);
        if (!j.is_discarded() && j.value("stop_signal", 0) == 0)
          throw SceneError("--restart", 0, 0, "--restart",
                           fmt::format("--restart {}: the run in it has ended ({}) and left no checkpoint; nothing "
                                       "to continue (run it again without --restart)",
                                       o.restart, j.value("stop_reason", std::string("?"))));
      }
      if (!o.quiet && root)
        fmt::print(stderr, "perigrain run: {} holds no checkpoint (stopped before its first one): starting from the "
                           "beginning\n", dir.string());
    }
  }
  if (root) {
    fs::create_directories(dir);
    writeFileAtomic((dir / "scene.resolved.toml").string(), resolvedSceneToml(user_scene));
  }
  comm.barrier();
  int snapshot_count = 0;
  if (resume) {
    snapshot_count = static_cast<int>(SolverBlobReader(*resume, resume_name).integer("observer.snapshots"));
  }
  const std::string snapshot_source =
      resume ? takeSnapshotSource(dir, snapshot_count, sample.sd.nx, sample.sd.ny, comm) : std::string();

  DriverObserver obs(dir, sample, o.quiet, units, comm);
  std::int64_t restarted_from = -1;
  if (resume) {
    restarted_from = SolverBlobReader(*resume, resume_name).integer("o.steps");
    const int missing = obs.restore(*resume, resume_name, snapshot_source);
    if (missing > 0 && root)
      fmt::print(stderr, "perigrain run: warning: {} of the {} snapshots written before step {} could not be read "
                         "back from the interrupted run's fields file; fields.h5 continues without them\n",
                 missing, snapshot_count, restarted_from);
    if (!o.quiet && root)
      fmt::print(stderr, "perigrain run: continuing from the checkpoint at step {} ({})\n", restarted_from,
                 resume_name);
  }
  // SIGINT / SIGTERM stop the snap-back solver at its next check (<= 20 steps,
  // after a checkpoint) and the event solver after its current event; the outputs
  // are then written as for any unfinished run and the exit code is 128 + signal.
  installStopSignalHandlers();
  RunOutcome out;
  int code = kExitOk;
  std::string error;
  std::optional<InstabilityError::Where> unstable_at;
  std::visit(
      [&](const auto& layout) {
        if (scene.solver.method == "event") {  // exact quasi-static solver (harness/solvers/event/event_solver.hpp)
          EventSolver solver(layout, physics, scene, local, dc, local.nodes, state, obs);
          try {
            out = solver.run();
          } catch (const InstabilityError& e) {
            error = e.what();
            unstable_at = e.where;
            code = kExitUnstable;
          }
          return;
        }
        SnapBackSolver solver(layout, physics, scene, local, dc, local.nodes, state, obs, comm);
        solver.enableCheckpoints(scene_hash);
        if (resume) solver.restore(*resume, resume_name);
        try {
          out = solver.run();
        } catch (const InstabilityError& e) {
          error = e.what();
          unstable_at = e.where;
          code = kExitUnstable;
          out = solver.outcome();  // how far it got: steps, time, peak, breaks
        }
      },
      any);
  obs.endProgress();
  const std::uint64_t checksum =
      std::visit([&](const auto& l) { return globalStateChecksum(l, local.nodes, state, comm); }, any);
  // d (Eq. 8) from the node field: N_g = sum of n(x) over grain nodes, N_tot over all.
  std::array<std::int64_t, 2> n_sums{0, 0};
  for (int ly = 0; ly < local.sd.ny; ++ly)
    for (int lx = 0; lx < local.sd.nx; ++lx) {
      const std::size_t i = local.sd.index(lx, ly);
      n_sums[1] += local.nodes.damage[i];
      if (local.nodes.phase[i] == kPhaseGrain) n_sums[0] += local.nodes.damage[i];
    }
  comm.sumInt64(n_sums.data(), n_sums.size());
  const std::int64_t n_grain = n_sums[0], n_total = n_sums[1];
  const double d = n_total > 0 ? static_cast<double>(n_grain) / n_total : 0.0;
  const std::string title = fmt::format("phi = {}, psi = {}, d = {:.3f}", scene.sample.grains.phi,
                                        scene.materials.psi ? fmt::format("{}", *scene.materials.psi) : "-", d);
  obs.finish(local.nodes, out.steps, out.time, out.strain, title);
  std::visit([&](const auto& l) { writeBrokenBonds(dir, l, local, state, comm); }, any);
  const int finish_code = out.stop_signal ? 128 + out.stop_signal : (out.full_failure ? kExitOk : kExitNotFinished);
  if (!root) return code == kExitUnstable ? code : finish_code;
  // A run that ended (not stopped by a signal, not unstable) needs its checkpoints no
  // more; a stopped or unstable one keeps them for --restart / inspection.
  if (code != kExitUnstable && out.stop_signal == 0) {
    std::error_code ec;
    for (const char* name : {kCheckpointName, kCheckpointPrevName, "fields.h5.restart"}) fs::remove(dir / name, ec);
  }

  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  nlohmann::ordered_json j;
  j["version"] = "perigrain 0.1";
  j["full_failure"] = out.full_failure;
  j["stop_reason"] = code == kExitUnstable ? error : out.stop_reason;
  j["nodes"] = sample.sd.ownedCount();
  j["bonds"] = bonds;
  j["grains"] = sample.grain_count;
  j["phi_target"] = scene.sample.grains.phi;
  j["phi_meshed"] = sample.meshed_phi;
  j["psi"] = scene.materials.psi ? nlohmann::json(*scene.materials.psi) : nlohmann::json(nullptr);
  nlohmann::ordered_json broken;
  for (int c = 0; c < kBondClassCount; ++c)
    broken[std::string(bondClassName(static_cast<BondClass>(c)))] = out.broken.ofClass(static_cast<BondClass>(c));
  j["broken_bonds"] = broken;
  j["broken_bonds_total"] = out.broken.total();
  j["damage_grain_N_g"] = n_grain;
  j["damage_total_N_tot"] = n_total;
  j["grain_damage_d"] = d;
  j["peak_stress"] = out.peak_stress;
  j["strain_at_peak"] = out.strain_at_peak;
  j["final_stress"] = out.final_stress;
  j["units"] = units.name;
  j["sigma_m"] = dc.sigma_m * units.stress;
  j["released_energy"] = out.released_energy * units.energy;
  j["kappa"] = dc.kappa * units.energy;
  j["snapbacks"] = out.snapbacks;
  j["equilibria"] = out.equilibria;
  j["max_equilibrium_residual"] = out.max_equilibrium_residual;  // over sigma_m dx
  j["relaxation"] = scene.solver.relaxation;
  j["steps"] = out.steps;
  j["kernel_passes"] = out.kernel_passes;
  j["time"] = out.time * units.time;
  j["dt"] = out.dt * units.time;
  j["dt_crit"] = out.dt_crit * units.time;
  j["wall_seconds"] = wall;
  j["layout"] = scene.solver.layout;
  j["precision"] = scene.solver.precision;  // arithmetic of the force pass: "exact" | "fast"
  j["ranks"] = comm.size();
  j["warnings"] = warnings;
  j["accuracy"] = accuracyPresetLines(scene, /*solver_units=*/true);  // what solver.accuracy picked
  j["stop_signal"] = out.stop_signal;  // 2 (SIGINT) / 15 (SIGTERM) when stopped early, else 0
  j["restarted_from_step"] = restarted_from >= 0 ? nlohmann::json(restarted_from) : nlohmann::json(nullptr);
  j["threads"] = run_threads;
  j["state_checksum"] = fmt::format("{:016x}", checksum);
  writeFileAtomic((dir / "summary.json").string(), j.dump(2) + "\n");
  if (code == kExitUnstable) {
    // The diagnostic: what and where (JSON), next to the state at detection, which is
    // the last snapshot of fields.h5 (written by obs.finish above).
    nlohmann::ordered_json diag;
    diag["message"] = error;
    if (unstable_at) {
      const auto& w = *unstable_at;
      diag["kind"] = w.kind;
      diag["step"] = w.step;
      diag["node"] = w.node;
      diag["position"] = {w.x, w.y};
      auto finite = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(fmt::format("{}", v)); };
      diag["displacement"] = {finite(w.state[0]), finite(w.state[1])};
      diag["velocity"] = {finite(w.state[2]), finite(w.state[3])};
      diag["force"] = {finite(w.state[4]), finite(w.state[5])};
      diag["kinetic_energy"] = finite(w.kinetic_energy);
      diag["grip_work"] = finite(w.grip_work);
    }
    diag["dt"] = out.dt * units.time;
    diag["dt_over_dt_crit"] = out.dt_crit > 0 ? out.dt / out.dt_crit : 0.0;
    diag["dt_factor"] = scene.solver.dt_factor;
    diag["damping"] = scene.solver.damping;
    diag["snapshot"] = "the last snapshot of fields.h5 is the state at detection";
    writeFileAtomic((dir / "diagnostic.json").string(), diag.dump(2) + "\n");
    fmt::print(stderr, "perigrain run: {}\nperigrain run: diagnostic in {} (state at detection: last snapshot of "
                       "fields.h5)\n",
               error, (dir / "diagnostic.json").string());
    return code;
  }
  if (!o.quiet)
    fmt::print(stderr, "perigrain run: {} after {} steps, {} snap-backs, peak stress/sigma_m = {:.4f}, d = {:.4f}, "
                       "{:.1f} s; outputs in {}\n",
               out.full_failure ? "full failure" : out.stop_reason, out.steps, out.snapbacks, out.peak_stress, d, wall,
               dir.string());
  return finish_code;
}

}  // namespace

void addRunCommand(CLI::App& app) {
  auto o = std::make_shared<RunOptions>();
  CLI::App* run = app.add_subcommand("run", "Pull a notched composite sample to full failure (snap-back control)");
  run->add_option("scene", o->scene_path, "Scene file (TOML); without one the embedded default scene runs");
  run->add_option("--layout", o->layout, "Bond layout: " + layoutNameList() + " (default: the scene's solver.layout)")
      ->check(CLI::IsMember(std::vector<std::string>(layoutNames().begin(), layoutNames().end())));
  auto* out_opt = run->add_option("--out", o->out_dir, "Output directory")->capture_default_str();
  run->add_option("--restart", o->restart,
                  "Continue the run in DIR from its last checkpoint (DIR/ckpt.bin; its scene is DIR/scene.resolved.toml; "
                  "--layout may differ, and the rank count)")
      ->option_text("DIR");
  run->add_option("--set", o->sets, "Override a scene key: section.key=value (repeatable)");
  run->add_flag("--quiet", o->quiet, "No progress on stderr");
  run->add_flag("--check", o->check, "Validate the scene, print sizes and derived constants, run nothing");
  auto* keys = run->add_flag("--keys", o->keys, "Print every scene key (default, allowed values, meaning) as a Markdown table");
  run->callback([o, out_opt, keys] {
    if (keys->count() > 0) {
      fmt::print("{}", sceneKeysMarkdown());
      return;
    }
    o->out_given = out_opt->count() > 0;
    int code;
    try {
      code = runScene(*o);
    } catch (const SceneError& e) {
      // Input is parsed identically on every rank: all ranks fail here, rank 0 says why.
      if (worldRank() == 0) fmt::print(stderr, "perigrain run: error: {}\n", e.what());
      code = kExitBadInput;
    } catch (const std::filesystem::filesystem_error& e) {
      if (worldRank() == 0) fmt::print(stderr, "perigrain run: error: cannot use the output directory: {}\n", e.what());
      code = kExitBadInput;
    } catch (const std::exception& e) {
      // Possibly one rank only, with the others waiting in a collective: end them all.
      if (worldSize() > 1) {
        fmt::print(stderr, "perigrain run: error on rank {}: {}\n", worldRank(), e.what());
        abortAllRanks(1);
      }
      fmt::print(stderr, "perigrain run: error: {}\n", e.what());
      code = 1;
    }
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace perigrain
