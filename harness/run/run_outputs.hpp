// The outputs of a run as the solver produces them (a RunObserver): history.csv,
// fields.h5 + fields.xmf snapshots, the progress line, the observer's part of a
// checkpoint; broken_bonds.csv. The figures are drawn from these files by
// share/perigrain/run/figures.py (RunDriver::finish). Under MPI every rank runs it
// (snapshots are collective); only rank 0 writes files and prints.
#pragma once
#include <fmt/format.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "harness/io/atomic_file.hpp"
#include "harness/io/checkpoint.hpp"
#include "harness/io/fields_file.hpp"
#include "harness/io/number_text.hpp"
#include "harness/parallel/gather.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/run/crack_pattern.hpp"
#include "harness/run/progress_eta.hpp"
#include "harness/run/units.hpp"
#include "harness/sample/sample.hpp"
#include "harness/solvers/run_checkpoint.hpp"
#include "harness/solvers/run_types.hpp"
#include "kernel/force_kernel.hpp"

namespace perigrain {

// Owned nodes of the (single) subdomain in global row-major order.
template <class T>
std::vector<T> globalField(const Subdomain& sd, const std::vector<T>& padded) {
  std::vector<T> out;
  out.reserve(sd.ownedCount());
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) out.push_back(padded[sd.index(lx, ly)]);
  return out;
}

// Intact bonds of every node of the whole sample at the start (the notch cut, no
// bond to a void node, none between two grip nodes), in global row-major order:
// the denominator of fields.h5's damage_fraction.
std::vector<std::uint16_t> initialBondCounts(const Sample& whole);

// Under MPI every rank runs the observer (the calls are collective: snapshots
// gather the owned blocks); only rank 0 writes files and prints.
class RunOutputs final : public RunObserver {
 public:
  // event_solver: every history row is a quasi-static state.
  RunOutputs(const std::filesystem::path& dir, const Sample& sample, bool quiet, const UnitScales& units,
             bool event_solver, DomainComm& comm)
      : dir_(dir), sample_(sample), quiet_(quiet || comm.rank() != 0), units_(units), comm_(comm), root_(comm.rank() == 0),
        parallel_(comm.size() > 1 && FieldsWriter::parallelSupported()), tty_(isatty(2)),
        progress_every_(progressInterval()), remaining_(event_solver),
        last_write_(std::chrono::steady_clock::now()), last_progress_(last_write_) {
    history_ = std::string(kHistoryHeader) + "\n";
    // `sample` is the whole grid (every rank builds it): the static fields need no gather.
    const FieldUnits field_units{units.name, units.length_name, units.time_name};
    StaticFields f{sample.sd.nx, sample.sd.ny, sample.sd.dx * units.length, globalField(sample.sd, sample.nodes.phase),
                   globalField(sample.sd, sample.nodes.grain), initialBondCounts(sample), field_units};
    if (parallel_) {
      // Parallel HDF5: every rank writes its own block of fields.h5 collectively.
      const Subdomain sd = comm.subdomain();
      StaticFields mine{f.nx, f.ny, f.dx, {}, {}, {}, field_units};
      for (int ly = 0; ly < sd.ny; ++ly)
        for (int lx = 0; lx < sd.nx; ++lx) {
          const std::size_t g = sample.sd.index(sd.x0 + lx, sd.y0 + ly);
          const std::size_t r = static_cast<std::size_t>(sd.y0 + ly) * f.nx + sd.x0 + lx;
          mine.phase.push_back(sample.nodes.phase[g]);
          mine.grain.push_back(sample.nodes.grain[g]);
          mine.initial_bonds.push_back(f.initial_bonds[r]);
        }
      fields_.emplace(dir.string(), mine, FieldsBlock{sd.x0, sd.y0, sd.nx, sd.ny, comm.nativeComm()});
    } else if (root_) {
      fields_.emplace(dir.string(), f);
    }
  }

  // history.csv's columns (README, "Outputs and units").
  static constexpr const char* kHistoryHeader =
      "step,time,strain,stress_over_sigma_m,broken_matrix,broken_grain,broken_interface,broken_inter_grain,"
      "released_energy,snapbacks,event,residual";

  void onHistory(const HistoryRow& r) override {
    history_ += fmt::format("{},{},{},{},{},{},{},{},{},{},{},{}\n", r.step, g17(r.time * units_.time),
                            g17(r.strain), g17(r.stress), r.broken[0], r.broken[1], r.broken[2], r.broken[3],
                            g17(r.released_energy * units_.energy), r.snapbacks, r.event,
                            std::isnan(r.residual) ? std::string() : g17(r.residual));
    remaining_.onRow(r);
    const auto now = std::chrono::steady_clock::now();
    if (now - last_write_ > std::chrono::seconds(10)) {
      writeHistory();
      last_write_ = now;
    }
  }

  // Snapshots in the scene's units (SI: seconds and metres); what restore() copies
  // from an interrupted run's file is already in them and is written unchanged.
  void onSnapshot(std::int64_t step, double time, double strain, const NodeFields& n) override {
    const double t = time * units_.time;
    if (parallel_) {
      const Subdomain sd = comm_.subdomain();
      fields_->writeSnapshot(step, t, strain, globalField(sd, n.damage), scaled(globalField(sd, n.ux)),
                             scaled(globalField(sd, n.uy)));
      return;
    }
    const auto damage = gatherOwned(comm_, n.damage);
    const auto ux = gatherOwned(comm_, n.ux), uy = gatherOwned(comm_, n.uy);
    if (root_) fields_->writeSnapshot(step, t, strain, damage, scaled(ux), scaled(uy));
  }

  // The progress line: every call on a terminal (rewritten in place), else every
  // progress_every_ seconds ($PERIGRAIN_PROGRESS_SECONDS, default 5). The ETA is the
  // remaining steps (RemainingSteps) at the mean step rate of this process so far.
  void onProgress(const ProgressInfo& p) override {
    if (quiet_) return;
    const auto now = std::chrono::steady_clock::now();
    if (!first_progress_) first_progress_ = std::pair{p.step, p.elapsed};
    if (!tty_ && now - last_progress_ < progress_every_) return;
    last_progress_ = now;
    const std::optional<double> left = remaining_.at(p.step);
    const auto [step0, elapsed0] = *first_progress_;
    const double per_step = p.step > step0 ? (p.elapsed - elapsed0) / static_cast<double>(p.step - step0)
                                           : (p.step > 0 ? p.elapsed / static_cast<double>(p.step) : 0.0);
    const std::string eta = left && per_step > 0
                                ? fmt::format("ETA {:.0f} s (~{:.0f} steps)", *left * per_step, *left)
                                : std::string("ETA ?");
    const std::string line =
        fmt::format("step {:>8}  strain {:.4e}  stress/sigma_m {:+.4f}  broken {:>7}  snap-backs {:>4}  crack {:3.0f}%  "
                    "elapsed {:6.1f} s  {}",
                    p.step, p.strain, p.stress, p.broken, p.snapbacks, 100 * p.crack_extent, p.elapsed, eta);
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

  // --restart: the history up to the checkpoint, and its snapshots copied from the
  // interrupted run's file `source` into the new fields.h5 in the same order (so the
  // file is written exactly as an uninterrupted run writes it). Returns how many
  // snapshots could not be read.
  int restore(const CheckpointData& d, const std::string& name, const std::string& source) {
    const SolverBlobReader r(d, name);
    history_ = r.bytes("observer.history");
    feedRestored(history_);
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

  // The final snapshot, fields.h5 renamed into place, history.csv. Collective.
  void finish(const NodeFields& n, std::int64_t step, double time, double strain) {
    onSnapshot(step, time, strain, n);
    if (parallel_) fields_->finish();  // collective
    if (!root_) return;
    if (!parallel_) fields_->finish();
    writeHistory();
  }

 private:
  static std::chrono::duration<double> progressInterval() {
    const char* e = std::getenv("PERIGRAIN_PROGRESS_SECONDS");
    return std::chrono::duration<double>(e && *e ? std::max(0.0, std::strtod(e, nullptr)) : 5.0);
  }

  // The ETA's view of a restored history: step, strain, stress (columns 0, 2, 3;
  // %.17g reads back to the same doubles) and the event (column 10).
  void feedRestored(const std::string& csv) {
    std::size_t pos = csv.find('\n');
    while (pos != std::string::npos && pos + 1 < csv.size()) {
      const std::size_t end = csv.find('\n', pos + 1);
      const std::string row = csv.substr(pos + 1, end - pos - 1);
      std::vector<std::string> cols;
      for (std::size_t a = 0, b; a <= row.size(); a = b + 1) {
        b = row.find(',', a);
        if (b == std::string::npos) b = row.size();
        cols.push_back(row.substr(a, b - a));
      }
      if (cols.size() >= 11) {
        HistoryRow h;
        h.step = std::strtoll(cols[0].c_str(), nullptr, 10);
        h.strain = std::strtod(cols[2].c_str(), nullptr);
        h.stress = std::strtod(cols[3].c_str(), nullptr);
        h.event = cols[10];
        remaining_.onRow(h);
      }
      pos = end;
    }
  }

  // Lengths in the scene's units (a no-op when nondimensional: x 1.0 keeps the bits).
  std::vector<double> scaled(std::vector<double> v) const {
    if (units_.length != 1.0)
      for (double& x : v) x *= units_.length;
    return v;
  }

  std::filesystem::path dir_;
  const Sample& sample_;
  bool quiet_;
  UnitScales units_;
  DomainComm& comm_;
  bool root_;
  bool parallel_;  // fields.h5 by parallel HDF5 (else gathered to rank 0, which writes it)
  bool tty_;
  std::chrono::duration<double> progress_every_;
  RemainingSteps remaining_;
  std::optional<std::pair<std::int64_t, double>> first_progress_;  // (step, elapsed) of the first progress call
  std::string history_;
  std::optional<FieldsWriter> fields_;
  std::chrono::steady_clock::time_point last_write_, last_progress_;
};

// Every bond the run broke (intact at the start, broken at the end), by its two
// end nodes in global grid coordinates, in canonical order (owner node in global
// row-major order, then forward offset), with the grid's phases and grains: rank 0
// holds it, from the gathered forward-bond bits. Collective.
template <BondLayout L>
BrokenBondMap gatherBrokenBonds(const L& layout, const Sample& local, const BondState& final_state, DomainComm& comm) {
  const BondState initial = makeInitialBondState(layout, local.nodes, local.notch);
  const int w = forwardWordCount(layout.horizon());
  const auto before = gatherOwned(comm, forwardBitWords(layout, initial), w);
  const auto after = gatherOwned(comm, forwardBitWords(layout, final_state), w);
  BrokenBondMap map;
  map.phase = gatherOwned(comm, local.nodes.phase);
  map.grain = gatherOwned(comm, local.nodes.grain);
  if (comm.rank() != 0) return map;
  const HorizonStencil& h = layout.horizon();
  map.nx = comm.decomposition().nx_global;
  map.ny = comm.decomposition().ny_global;
  for (std::size_t g = 0; g < map.phase.size(); ++g)
    for (int f = 0; f < h.forwardCount(); ++f) {
      const std::uint64_t bit = std::uint64_t{1} << (f & 63);
      if (!(before[g * w + f / 64] & bit) || (after[g * w + f / 64] & bit)) continue;
      const Offset& o = h.offset(h.canonicalOfForward(f));
      const int ix = static_cast<int>(g % map.nx), iy = static_cast<int>(g / map.nx);
      map.bonds.push_back({ix, iy, ix + o.ox, iy + o.oy});
    }
  return map;
}

// broken_bonds.csv from rank 0's map: one row per bond, in canonical order.
void writeBrokenBonds(const std::filesystem::path& dir, const BrokenBondMap& map);

// The interrupted run's snapshots live in fields.h5.partial (killed), fields.h5
// (stopped by a signal: finished files) or fields.h5.restart (an earlier restart
// that was itself interrupted). Rank 0 picks the first that holds all `count`
// snapshots the checkpoint knows of and renames it to fields.h5.restart, out of
// the way of the new writer. Returns its path on every rank, or "" if none has them.
std::string takeSnapshotSource(const std::filesystem::path& dir, int count, int nx, int ny, DomainComm& comm);

}  // namespace perigrain
