// The outputs of a run as the solver produces them (a RunObserver): history.csv,
// fields.h5 + fields.xmf snapshots, the progress line, the observer's part of a
// checkpoint, and at the end the figures; broken_bonds.csv. Under MPI every rank
// runs it (snapshots are collective); only rank 0 writes files and prints.
#pragma once
#include <fmt/format.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "harness/io/atomic_file.hpp"
#include "harness/io/checkpoint.hpp"
#include "harness/io/fields_file.hpp"
#include "harness/io/number_text.hpp"
#include "harness/io/plot.hpp"
#include "harness/parallel/gather.hpp"
#include "harness/parallel/mpi_comm.hpp"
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

// Under MPI every rank runs the observer (the calls are collective: snapshots
// gather the owned blocks); only rank 0 writes files and prints.
class RunOutputs final : public RunObserver {
 public:
  RunOutputs(const std::filesystem::path& dir, const Sample& sample, bool quiet, const UnitScales& units, DomainComm& comm)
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
  std::filesystem::path dir_;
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

// broken_bonds.csv: every bond the run broke (intact at the start, broken at the
// end), by its two end nodes in global grid coordinates and its class, in
// canonical order (owner node in global row-major order, then forward offset).
// Rank 0 writes it from the gathered forward-bond bits. Collective.
template <BondLayout L>
void writeBrokenBonds(const std::filesystem::path& dir, const L& layout, const Sample& local, const BondState& final_state,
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

// The interrupted run's snapshots live in fields.h5.partial (killed), fields.h5
// (stopped by a signal: finished files) or fields.h5.restart (an earlier restart
// that was itself interrupted). Rank 0 picks the first that holds all `count`
// snapshots the checkpoint knows of and renames it to fields.h5.restart, out of
// the way of the new writer. Returns its path on every rank, or "" if none has them.
std::string takeSnapshotSource(const std::filesystem::path& dir, int count, int nx, int ny, DomainComm& comm);

}  // namespace perigrain
