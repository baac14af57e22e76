// Quasi-static tensile failure by damped explicit dynamics with the paper's
// snap-back control (Sec. 3):
//  - the grips (top and bottom `grip_rows` = ceil(m) rows) move apart at a
//    constant strain rate, each grip node following u_y = strain·(y - H/2);
//    they are frictionless (u_x free);
//  - the energy of the bonds broken since the last relaxation is cumulated
//    (1/2·k·s0^2·|xi| per bond, from exact integer counts);
//  - when it reaches kappa (energy to propagate a crack over kappa_fraction of
//    the width: kappa = kappa_fraction·W·Gm), the applied strain is relaxed:
//    RULE: it is reduced by relax_fraction (strain <- (1 - relax_fraction)·strain)
//    and held until the sample is back in equilibrium (kinetic energy below
//    equilibrium_tolerance × elastic energy at two checks in a row, no bond
//    broken in between). Cutting the strain takes the driving force off the
//    crack tip, so the crack arrests after each kappa of growth instead of
//    running away dynamically: that is what makes the sequence quasi-static.
//    If more than kappa is released while relaxing, the strain is cut again.
//    Loading then resumes from the relaxed strain;
//  - full failure: the grips are no longer connected through intact bonds
//    (union-find), confirmed by a reaction stress below 1% of the peak once the
//    pieces have come to rest.
// Under MPI every rank runs this same solver on its subdomain; every global
// quantity (reaction stress, kinetic energy, break counts, released energy, the
// largest stretch ratio, dt_crit, the crack extent, the stability check, grip
// connectivity) goes through DomainComm as an exact or order-free reduction, so
// every rank takes the same decisions as the serial run, bit for bit.
// Before the first break the response is linear, so with loading.elastic_jump
// the ramp is skipped: the equilibrium at a small probe strain is scaled until
// the most loaded bond reaches 95% of its critical stretch.
#pragma once
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

#include "harness/connectivity.hpp"
#include "harness/mpi_comm.hpp"
#include "harness/mpi_gather.hpp"
#include "harness/sample.hpp"
#include "harness/scene.hpp"
#include "harness/stop_signal.hpp"
#include "kernel/exact_sum.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/time_step.hpp"

namespace perigrain {

// Rightmost damaged column of this subdomain, as a global column index (-1 if no
// node is damaged). Both solvers report crack extent = (max over ranks + 1) / nx_global.
inline std::int64_t rightmostDamagedColumn(const NodeFields& nodes, const Subdomain& sd) {
  int max_x = -1;
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = sd.nx - 1; lx > max_x; --lx)
      if (nodes.damage[sd.index(lx, ly)] > 0) {
        max_x = lx;
        break;
      }
  return max_x < 0 ? -1 : sd.x0 + max_x;
}

struct HistoryRow {
  std::int64_t step = 0;
  double time = 0, strain = 0, stress = 0;  // stress / sigma_m
  std::array<std::int64_t, kBondClassCount> broken{};
  double released_energy = 0;
  int snapbacks = 0;
  std::string event;  // "", "snapback", "equilibrium", "elastic_jump", "disconnected", "final"
};

struct ProgressInfo {
  std::int64_t step = 0;
  double strain = 0, stress = 0, crack_extent = 0;  // crack extent: rightmost damaged x / width
  std::int64_t broken = 0;
  int snapbacks = 0;
  double elapsed = 0;
};

class RunObserver {
 public:
  virtual ~RunObserver() = default;
  virtual void onHistory(const HistoryRow&) {}
  virtual void onSnapshot(std::int64_t /*step*/, double /*time*/, double /*strain*/, const NodeFields&) {}
  virtual void onProgress(const ProgressInfo&) {}
};

// A run that went numerically unstable (exit code 3 in the driver).
struct InstabilityError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct RunOutcome {
  bool full_failure = false;
  std::string stop_reason;
  int stop_signal = 0;  // SIGINT / SIGTERM that stopped the run, 0 if none
  std::int64_t steps = 0, kernel_passes = 0;
  double time = 0, strain = 0;
  double peak_stress = 0, strain_at_peak = 0, final_stress = 0;  // normalised by sigma_m
  int snapbacks = 0;
  BreakCounts broken;
  double released_energy = 0;
  double dt = 0, dt_crit = 0;
};

template <BondLayout L>
class SnapBackSolver {
 public:
  SnapBackSolver(const L& layout, const BondPhysics& physics, const Scene& scene, const Sample& sample,
                 const DerivedConstants& dc, NodeFields& nodes, BondState& state, RunObserver& observer,
                 DomainComm& comm)
      : layout_(layout), physics_(physics), scene_(scene), sample_(sample), dc_(dc), nodes_(nodes), state_(state),
        obs_(observer), sd_(layout.subdomain()), comm_(comm), boxes_(overlapBoxes(sd_, comm.hasNeighbour())) {
    out_.dt_crit = comm_.minDouble(criticalTimeStep(layout_, physics_, nodes_, state_));
    out_.dt = scene.solver.dt_factor * out_.dt_crit;
    checkTimeStep(out_.dt, out_.dt_crit, scene.solver.force_dt);
    params_ = {out_.dt, dc.gamma};

  }

  RunOutcome run() {
    start_ = std::chrono::steady_clock::now();
    strain_ = 0.0;
    if (scene_.loading.elastic_jump) elasticJump();
    passForces();
    record("start");
    enum class Mode { Loading, Relaxing, Final } mode = Mode::Loading;
    std::int64_t last_connect_check_break = -1;
    const int check = 20;
    while (true) {
      if (out_.steps >= scene_.solver.max_steps) {
        out_.stop_reason = "solver.max_steps reached before full failure";
        break;
      }
      if (strain_ > scene_.loading.max_strain) {
        out_.stop_reason = "loading.max_strain reached before full failure";
        break;
      }
      if (mode == Mode::Loading) strain_ += scene_.loading.strain_rate * out_.dt;
      else if (strain_ > target_strain_) strain_ = std::max(target_strain_, strain_ - cut_step_);
      stepOnce();
      // At most one cut per check interval: the sample needs a few steps to feel it.
      if (energy_since_relax_ >= dc_.kappa && mode != Mode::Final && out_.steps - last_cut_step_ >= 20) {
        last_cut_step_ = out_.steps;
        // The grips move back smoothly, over a quarter period of the lowest mode:
        // a jump would send a displacement shock into the rows next to the grips.
        target_strain_ = strain_ * (1.0 - scene_.solver.relax_fraction);
        cut_step_ = (strain_ - target_strain_) / std::max(1.0, 0.5 * std::numbers::pi / dc_.lowest_omega / out_.dt);
        energy_since_relax_ = 0.0;
        ++out_.snapbacks;
        mode = Mode::Relaxing;
        equilibrium_hits_ = 0;
        record("snapback");
        maybeSnapshot();
      }
      if (out_.steps % check == 0) {
        // SIGINT / SIGTERM (harness/stop_signal.hpp): every rank stops at the same
        // step, whichever rank the signal reached (one collective per check).
        if (comm_.anyTrue(stopRequested())) {
          out_.stop_signal = static_cast<int>(comm_.maxInt64(stopSignal()));
          out_.stop_reason = fmt::format("stopped by signal {} ({}) before full failure", out_.stop_signal,
                                         out_.stop_signal == SIGINT ? "SIGINT" : "SIGTERM");
          record("stopped");
          break;
        }
        checkStability();
        if (mode == Mode::Final) {
          // Disconnected: done once the grips carry (next to) nothing at two checks in a row.
          final_hits_ = std::abs(stress_) <= 0.01 * out_.peak_stress ? final_hits_ + 1 : 0;
          if (final_hits_ >= 2) {
            out_.full_failure = true;
            out_.stop_reason = "full failure: grips disconnected and the stress fell below 1% of the peak";
            record("final");
            break;
          }
        } else if (mode == Mode::Relaxing && atEquilibrium()) {
          record("equilibrium");
          adaptDamping();
          mode = Mode::Loading;
        }
        // Load-carrying capacity lost: a residual ligament (a hinge) can keep the
        // grips connected while the sample carries nothing. Below 1% of the peak
        // stress, beyond the strain of the peak, and at rest: failed.
        if (mode != Mode::Final && out_.peak_stress > 0 && std::abs(stress_) <= 0.01 * out_.peak_stress &&
            strain_ > out_.strain_at_peak && atEquilibrium()) {
          out_.full_failure = true;
          out_.stop_reason = "full failure: the stress fell below 1% of the peak (a residual ligament remains)";
          record("final");
          break;
        }
        // Connectivity after new breaks (every 10 checks during loading, at each
        // equilibrium while relaxing).
        if (mode != Mode::Final && total_breaks_ != last_connect_check_break &&
            (out_.steps % (10 * check) == 0 || mode == Mode::Loading)) {
          last_connect_check_break = total_breaks_;
          if (!gripsConnectedGlobal(layout_, nodes_, state_, comm_)) {
            record("disconnected");
            mode = Mode::Final;
            equilibrium_hits_ = 0;
          }
        }
      }
      if (out_.steps % scene_.output.history_every == 0) {
        record("");
        maybeSnapshot();
      }
      if (out_.steps % 200 == 0) progress();
    }
    out_.strain = strain_;
    out_.final_stress = stress_;
    out_.released_energy = out_.broken.releasedEnergy(physics_, layout_.horizon());
    progress();
    return out_;
  }

  double stress() const { return stress_; }
  const StepTimers& timers() const { return timers_; }

 private:
  // Rows (local) that lie in the global top or bottom grip_rows (a rank of the
  // middle of the sample has none).
  bool isGripRow(int ly) const {
    const int gy = sd_.y0 + ly;
    return gy < sample_.grip_rows || gy >= sd_.ny_global - sample_.grip_rows;
  }

  // Grip nodes follow the homogeneous field u_y = strain·(y - H/2): a rigid
  // translation of whole grip layers would over-stretch the bonds that cross the
  // grip's inner edge (by ~ strain·thickness/dx) and break the material there.
  void imposeGrips(double strain) {
    const double yc = 0.5 * sample_.height;
    for (int ly = 0; ly < sd_.ny; ++ly) {
      if (!isGripRow(ly)) continue;
      const double uy = strain * (sd_.positionY(ly) - yc);
      for (int lx = 0; lx < sd_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        if (nodes_.constraint[i] == kFree) continue;
        nodes_.uy[i] = uy;
        nodes_.vy[i] = 0.0;
      }
    }
  }

  // Mean of the forces the sample exerts on the two grips, over sigma_m:
  // sigma = (F_bottom - F_top) / (2 W), summed exactly.
  ExactSum localReaction() const {
    ExactSum f;
    for (int ly = 0; ly < sd_.ny; ++ly) {
      if (!isGripRow(ly)) continue;
      for (int lx = 0; lx < sd_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        if (nodes_.constraint[i] == kGripBottom) f.add(nodes_.fy[i]);
        if (nodes_.constraint[i] == kGripTop) f.add(-nodes_.fy[i]);
      }
    }
    return f;
  }

  // The per-step reduction, one allreduce: this rank's break counts (integers) and
  // the digits of its reaction-force sum. Returns the global counts; sets stress_.
  BreakCounts reduceStep(BreakCounts c) {
    ExactSum f = localReaction();
    if (comm_.size() > 1) {
      f.normalize();
      constexpr std::size_t nc = static_cast<std::size_t>(kBondClassCount) * kMaxShells;
      std::array<std::int64_t, nc + ExactSum::kDigits> buf;
      for (int k = 0; k < kBondClassCount; ++k)
        std::copy(c.by_class_shell[k].begin(), c.by_class_shell[k].end(), buf.begin() + k * kMaxShells);
      std::copy(f.digits().begin(), f.digits().end(), buf.begin() + nc);
      comm_.sumInt64(buf.data(), buf.size());
      for (int k = 0; k < kBondClassCount; ++k)
        std::copy_n(buf.begin() + k * kMaxShells, kMaxShells, c.by_class_shell[k].begin());
      std::copy_n(buf.begin() + nc, ExactSum::kDigits, f.digits().begin());
    }
    stress_ = f.value() / (2.0 * sample_.width) / dc_.sigma_m;
    return c;
  }

  void account(const BreakCounts& c) {
    const std::int64_t n = c.total();
    if (n == 0) return;
    out_.broken += c;
    total_breaks_ += n;
    energy_since_relax_ += c.releasedEnergy(physics_, layout_.horizon());
    last_break_step_ = out_.steps;
  }

  void passForces() {
    imposeGrips(strain_);
    CommHalo halo{comm_, nodes_};
    const BreakCounts c = overlappedForcePass(layout_, physics_, nodes_, state_, boxes_, halo);
    ++out_.kernel_passes;
    account(reduceStep(c));
  }

  void stepOnce() {
    imposeGrips(strain_);
    CommHalo halo{comm_, nodes_};
    const BreakCounts c = advanceOneStepOverlapped(layout_, physics_, nodes_, state_, params_, boxes_, halo, &timers_);
    ++out_.steps;
    ++out_.kernel_passes;
    out_.time += out_.dt;
    account(reduceStep(c));
    if (stress_ > out_.peak_stress) {
      out_.peak_stress = stress_;
      out_.strain_at_peak = strain_;
    }
  }

  // Secant stiffness of the sample now, relative to the intact one. The damping
  // rate follows the lowest mode of the damaged sample, omega ~ sqrt(stiffness):
  // with a rate fixed to the intact sample's mode, a cracked sample's slow mode
  // would be overdamped and creep to equilibrium (decay rate omega^2/gamma).
  void adaptDamping() {
    if (!(strain_ > 0.0) || !(stress_ > 0.0)) return;
    const double secant = stress_ / strain_;
    if (secant0_ <= 0.0) secant0_ = secant;
    const double ratio = std::clamp(secant / secant0_, 0.0025, 1.0);  // gamma >= 5% of the intact value
    params_.damping = dc_.gamma * std::sqrt(ratio);
  }

  bool atEquilibrium() {
    ExactSum ke_sum = kineticEnergy(nodes_, physics_, sd_);
    sumExact(comm_, ke_sum);
    const double ke = ke_sum.value();
    // Elastic energy in equilibrium = work of the grips, (1/2)·F·displacement:
    // no extra pass over the bonds needed.
    const double u = 0.5 * (stress_ * dc_.sigma_m * sample_.width) * (strain_ * sample_.height);
    const bool quiet = out_.steps - last_break_step_ >= 20;
    const bool ok = quiet && (ke <= scene_.solver.equilibrium_tolerance * u || u <= 0.0 ||
                              ke <= 1e-30 * (1.0 + u));
    equilibrium_hits_ = ok ? equilibrium_hits_ + 1 : 0;
    return equilibrium_hits_ >= 2;
  }

  // The first non-finite node in global index order (the same node whatever the
  // split), reported identically by every rank.
  void checkStability() {
    std::int64_t bad = std::numeric_limits<std::int64_t>::max();
    for (int ly = 0; ly < sd_.ny && bad == std::numeric_limits<std::int64_t>::max(); ++ly)
      for (int lx = 0; lx < sd_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        if (!std::isfinite(nodes_.ux[i]) || !std::isfinite(nodes_.uy[i]) || !std::isfinite(nodes_.vx[i]) ||
            !std::isfinite(nodes_.vy[i])) {
          bad = static_cast<std::int64_t>(sd_.globalIndex(i));
          break;
        }
      }
    bad = comm_.minInt64(bad);
    if (bad != std::numeric_limits<std::int64_t>::max()) {
      const int gx = static_cast<int>(bad % sd_.nx_global), gy = static_cast<int>(bad / sd_.nx_global);
          throw InstabilityError(
              "numerical instability at step " + std::to_string(out_.steps) + ": node " +
              std::to_string(bad) + " at (" + std::to_string((gx + 0.5) * sd_.dx) + ", " +
              std::to_string((gy + 0.5) * sd_.dx) +
              ") has a non-finite displacement or velocity; likely cause: the time step (solver.dt_factor = " +
              std::to_string(scene_.solver.dt_factor) + ", dt/dt_crit) or too little damping (solver.damping)");
      }
  }

  // Linear elastic ramp skipped exactly: equilibrium at a probe strain, scaled.
  void elasticJump() {
    const double probe = 0.01 * dc_.strain_m;
    strain_ = probe;
    for (int ly = 0; ly < sd_.ny; ++ly)
      for (int lx = 0; lx < sd_.nx; ++lx)
        nodes_.uy[sd_.index(lx, ly)] = probe * (sd_.positionY(ly) - 0.5 * sample_.height);
    passForces();
    equilibrium_hits_ = 0;
    const std::int64_t limit = std::min<std::int64_t>(out_.steps + 200000, scene_.solver.max_steps);
    while (out_.steps < limit) {
      stepOnce();
      if (out_.steps % 20 == 0) {
        checkStability();
        if (atEquilibrium()) break;
      }
    }
    adaptDamping();  // sets the reference secant stiffness of the intact sample
    if (total_breaks_ > 0) return;  // not linear any more: load normally from here
    const double q = comm_.maxDouble(maxStretchRatio(layout_, physics_, nodes_, state_));
    if (!(q > 0.0)) return;
    const double factor = 0.95 / q;
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      nodes_.ux[i] *= factor;
      nodes_.uy[i] *= factor;
      nodes_.vx[i] = 0.0;
      nodes_.vy[i] = 0.0;
    }
    strain_ *= factor;
    record("elastic_jump");
  }

  // Intermediate snapshots as the crack crosses the sample: one each time the
  // crack extent (rightmost damaged node / width, monotone) passes the next of
  // output.snapshots evenly spaced marks; the final state is written by the caller.
  void maybeSnapshot() {
    const int n = scene_.output.snapshots;
    if (snapshots_taken_ >= n) return;
    if (crackExtent() >= static_cast<double>(snapshots_taken_ + 1) / (n + 1)) {
      ++snapshots_taken_;
      obs_.onSnapshot(out_.steps, out_.time, strain_, nodes_);
    }
  }

  // Rightmost damaged column of the global grid (a max over ranks), over the width.
  double crackExtent() {
    return (static_cast<double>(comm_.maxInt64(rightmostDamagedColumn(nodes_, sd_))) + 1.0) / sd_.nx_global;
  }

  void record(const char* event) {
    HistoryRow r;
    r.step = out_.steps;
    r.time = out_.time;
    r.strain = strain_;
    r.stress = stress_;
    for (int c = 0; c < kBondClassCount; ++c) r.broken[c] = out_.broken.ofClass(static_cast<BondClass>(c));
    r.released_energy = out_.broken.releasedEnergy(physics_, layout_.horizon());
    r.snapbacks = out_.snapbacks;
    r.event = event;
    obs_.onHistory(r);
  }

  void progress() {
    ProgressInfo p;
    p.step = out_.steps;
    p.strain = strain_;
    p.stress = stress_;
    p.broken = total_breaks_;
    p.snapbacks = out_.snapbacks;
    p.elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    p.crack_extent = crackExtent();
    obs_.onProgress(p);
  }

  const L& layout_;
  const BondPhysics& physics_;
  const Scene& scene_;
  const Sample& sample_;
  const DerivedConstants& dc_;
  NodeFields& nodes_;
  BondState& state_;
  RunObserver& obs_;
  const Subdomain& sd_;
  DomainComm& comm_;
  OverlapBoxes boxes_;
  StepTimers timers_;
  VerletParameters params_;
  RunOutcome out_;
  double strain_ = 0, stress_ = 0, energy_since_relax_ = 0;
  std::int64_t total_breaks_ = 0, last_break_step_ = -1000;
  int equilibrium_hits_ = 0, final_hits_ = 0, snapshots_taken_ = 0;
  double secant0_ = 0, target_strain_ = 0, cut_step_ = 0;
  std::int64_t last_cut_step_ = -1000;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace perigrain
