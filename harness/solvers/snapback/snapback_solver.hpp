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
//    pieces have come to rest; or the load-carrying capacity is gone while a
//    residual ligament still connects the grips (see the loop);
//  - checkpoints (harness/solvers/run_checkpoint.hpp) are taken at the end of a loop
//    iteration, so a restored solver re-enters the loop with every member as the
//    uninterrupted run had it: the continuation is bitwise identical;
//  - instability (NaN/Inf, or kinetic energy above what the grips have put in)
//    stops the run with InstabilityError naming the step, the node and the cause.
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
#include <cstring>
#include <functional>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

#include "harness/solvers/grips.hpp"
#include "harness/solvers/run_types.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/parallel/gather.hpp"
#include "harness/solvers/run_checkpoint.hpp"
#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"
#include "harness/io/stop_signal.hpp"
#include "kernel/exact_sum.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/time_step.hpp"

namespace perigrain {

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

  // Checkpoints every output.checkpoint_every steps / checkpoint_minutes and at a
  // signal stop, tagged with the scene's hash (checkpointSceneHash). Off unless called.
  void enableCheckpoints(std::uint64_t scene_hash) { ckpt_hash_ = scene_hash; }

  // Continue from a checkpoint (call before run()): node fields and bond bits of
  // this rank's block, then every member the loop reads.
  void restore(const CheckpointData& d, const std::string& name) {
    restoreCheckpoint(layout_, d, nodes_, state_);
    const SolverBlobReader r(d, name);
    strain_ = r.real("s.strain");
    stress_ = r.real("s.stress");
    energy_since_relax_ = r.real("s.energy_since_relax");
    secant0_ = r.real("s.secant0");
    target_strain_ = r.real("s.target_strain");
    cut_step_ = r.real("s.cut_step");
    plateau_strain_ = r.real("s.plateau_strain");
    plateau_stress_ = r.real("s.plateau_stress");
    final_by_stiffness_ = r.integer("s.final_by_stiffness") != 0;
    work_ = r.real("s.grip_work");
    params_.dt = r.real("s.dt");
    params_.damping = r.real("s.damping");
    total_breaks_ = r.integer("s.total_breaks");
    last_break_step_ = r.integer("s.last_break_step");
    last_cut_step_ = r.integer("s.last_cut_step");
    last_connect_check_break_ = r.integer("s.last_connect_check_break");
    last_ckpt_step_ = r.integer("s.last_checkpoint_step");
    equilibrium_hits_ = static_cast<int>(r.integer("s.equilibrium_hits"));
    final_hits_ = static_cast<int>(r.integer("s.final_hits"));
    snapshots_taken_ = static_cast<int>(r.integer("s.snapshots_taken"));
    const std::int64_t mode = r.integer("s.mode");
    if (mode < 0 || mode > 2) throw CheckpointError(name, CheckpointProblem::kMalformed, "solver mode out of range");
    mode_ = static_cast<Mode>(mode);
    out_.steps = r.integer("o.steps");
    out_.kernel_passes = r.integer("o.kernel_passes");
    out_.snapbacks = static_cast<int>(r.integer("o.snapbacks"));
    out_.time = r.real("o.time");
    out_.peak_stress = r.real("o.peak_stress");
    out_.strain_at_peak = r.real("o.strain_at_peak");
    out_.dt = r.real("o.dt");
    out_.dt_crit = r.real("o.dt_crit");
    unpackInt64s(r.bytes("o.broken"), &out_.broken.by_class_shell[0][0],
                 static_cast<std::size_t>(kBondClassCount) * kMaxShells);
    restored_ = true;
  }

  RunOutcome run() {
    start_ = std::chrono::steady_clock::now();
    last_ckpt_time_ = start_;
    if (!restored_) {
      strain_ = 0.0;
      if (scene_.loading.elastic_jump) elasticJump();
      passForces();
      record("start");
    }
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
      const double strain_before = strain_;
      if (mode_ == Mode::Loading) strain_ += scene_.loading.strain_rate * out_.dt;
      else if (strain_ > target_strain_) strain_ = std::max(target_strain_, strain_ - cut_step_);
      stepOnce();
      // Work of the grips on the sample, from the reaction of this step (identical on
      // every rank): the bound of the energy check in checkStability().
      work_ += stress_ * dc_.sigma_m * sample_.width * (strain_ - strain_before) * sample_.height;
      // At most one cut per check interval: the sample needs a few steps to feel it.
      if (energy_since_relax_ >= dc_.kappa && mode_ != Mode::Final && out_.steps - last_cut_step_ >= 20) {
        last_cut_step_ = out_.steps;
        // The grips move back smoothly, over a quarter period of the lowest mode:
        // a jump would send a displacement shock into the rows next to the grips.
        target_strain_ = strain_ * (1.0 - scene_.solver.relax_fraction);
        cut_step_ = (strain_ - target_strain_) / std::max(1.0, 0.5 * std::numbers::pi / dc_.lowest_omega / out_.dt);
        energy_since_relax_ = 0.0;
        ++out_.snapbacks;
        mode_ = Mode::Relaxing;
        equilibrium_hits_ = 0;
        record("snapback");
        maybeSnapshot();
      }
      if (out_.steps % check == 0) {
        checkStability();
        if (mode_ == Mode::Final) {
          // Disconnected: done once the grips carry (next to) nothing at two checks in a row.
          final_hits_ = std::abs(stress_) <= 0.01 * out_.peak_stress ? final_hits_ + 1 : 0;
          if (final_hits_ >= 2) {
            out_.full_failure = true;
            out_.stop_reason = final_by_stiffness_
                                   ? "full failure: below 5% of the peak the stress the sample carries stopped growing with "
                                     "the strain (a residual ligament remains), then the stress fell below 1% of the peak"
                                   : "full failure: grips disconnected and the stress fell below 1% of the peak";
            record("final");
            break;
          }
          // Came to rest still carrying more than 1% of the peak: the ligament is a
          // load path after all; loading resumes (and the window starts again).
          if (final_by_stiffness_ && atEquilibrium()) {
            record("equilibrium");
            mode_ = Mode::Loading;
            final_by_stiffness_ = false;
            plateau_strain_ = -1.0;
          }
        } else if (mode_ == Mode::Relaxing && atEquilibrium()) {
          record("equilibrium");
          adaptDamping();
          mode_ = Mode::Loading;
        }
        // Load-carrying capacity lost: a residual ligament (a hinge) can keep the
        // grips connected while the sample carries nothing. Below 1% of the peak
        // stress, beyond the strain of the peak, and at rest: failed.
        if (mode_ != Mode::Final && out_.peak_stress > 0 && std::abs(stress_) <= 0.01 * out_.peak_stress &&
            strain_ > out_.strain_at_peak && atEquilibrium()) {
          out_.full_failure = true;
          out_.stop_reason = "full failure: the stress fell below 1% of the peak (a residual ligament remains)";
          record("final");
          break;
        }
        // The same while loading goes on. After the crack has crossed, a one-node
        // ligament (a hinge) can keep the grips connected while the two halves are
        // dragged along by the grips: the reaction is then the viscous drag of the
        // moving halves (constant: ~1.5% of the peak in `verify --full`'s SENT, 5.6%
        // in the 700 x 700 paper-size sample), so
        // neither "below 1% of the peak" nor the equilibrium test above (kinetic
        // against the grips' elastic energy, ~0 here) ever passes, and loading ran on
        // to ~10x the peak strain until the bonds next to the grips broke across the
        // width (+40% released energy). What is gone is the STIFFNESS: if the stress
        // the sample carries (the grip reaction less that drag, transmittedStress()),
        // below kNoStiffnessCeiling of the peak, rises by less than 1% of the peak while
        // the applied strain grows by a quarter of the strain at the peak (an incremental
        // modulus below ~4% of the secant at the peak), no load path that matters is
        // left: loading stops and, as after a disconnection, the run ends once the
        // stress has fallen below 1% of the peak; if the sample comes to rest still
        // carrying more, it is a load path after all and loading resumes.
        // A snap-back or an equilibrium restarts the window.
        double carried = 0.0;
        if (mode_ == Mode::Loading && out_.peak_stress > 0 && strain_ > out_.strain_at_peak &&
            std::abs(carried = transmittedStress()) <= kNoStiffnessCeiling * out_.peak_stress) {
          if (plateau_strain_ < 0.0) {
            plateau_strain_ = strain_;
            plateau_stress_ = carried;
          } else if (strain_ - plateau_strain_ >= 0.25 * out_.strain_at_peak) {
            if (carried - plateau_stress_ <= 0.01 * out_.peak_stress) {
              record("no_stiffness");
              mode_ = Mode::Final;
              target_strain_ = strain_;  // hold the grips where they are
              equilibrium_hits_ = 0;
              final_by_stiffness_ = true;
            }
            plateau_strain_ = strain_;
            plateau_stress_ = carried;
          }
        } else {
          plateau_strain_ = -1.0;
        }
        // Connectivity after new breaks (every 10 checks during loading, at each
        // equilibrium while relaxing).
        if (mode_ != Mode::Final && total_breaks_ != last_connect_check_break_ &&
            (out_.steps % (10 * check) == 0 || mode_ == Mode::Loading)) {
          last_connect_check_break_ = total_breaks_;
          if (!gripsConnectedGlobal(layout_, nodes_, state_, comm_)) {
            record("disconnected");
            mode_ = Mode::Final;
            equilibrium_hits_ = 0;
          }
        }
      }
      if (out_.steps % scene_.output.history_every == 0) {
        record("");
        maybeSnapshot();
      }
      if (out_.steps % 200 == 0) progress();
      // Last in the iteration: a checkpoint here holds everything the next
      // iteration reads, so a restored run re-enters the loop exactly here.
      if (out_.steps % check == 0 && pollStopAndCheckpoint()) break;
    }
    out_.strain = strain_;
    out_.final_stress = stress_;
    out_.released_energy = out_.broken.releasedEnergy(physics_, layout_.horizon());
    progress();
    return out_;
  }

  double stress() const { return stress_; }
  const RunOutcome& outcome() const { return out_; }  // so far (e.g. after an InstabilityError)
  const StepTimers& timers() const { return timers_; }

 private:
  enum class Mode { Loading = 0, Relaxing = 1, Final = 2 };

  // SIGINT / SIGTERM (harness/io/stop_signal.hpp) and checkpoints. One collective per
  // check: every rank stops, and checkpoints, at the same step, whichever rank the
  // signal reached or whose clock says a checkpoint is due. Returns true to stop.
  bool pollStopAndCheckpoint() {
    const auto now = std::chrono::steady_clock::now();
    const double minutes = scene_.output.checkpoint_minutes;
    const bool due_time = ckpt_hash_ != 0 && minutes > 0 &&
                          std::chrono::duration<double>(now - last_ckpt_time_).count() >= 60.0 * minutes;
    const std::int64_t flags = comm_.maxInt64((stopRequested() ? 1 : 0) | (due_time ? 2 : 0));
    const std::int64_t every = scene_.output.checkpoint_every;
    const bool due_steps = ckpt_hash_ != 0 && every > 0 && out_.steps - last_ckpt_step_ >= every;
    if (ckpt_hash_ != 0 && (flags != 0 || due_steps)) writeCheckpointNow();
    if (!(flags & 1)) return false;
    out_.stop_signal = static_cast<int>(comm_.maxInt64(stopSignal()));
    out_.stop_reason = fmt::format("stopped by signal {} ({}) before full failure{}", out_.stop_signal,
                                   out_.stop_signal == SIGINT ? "SIGINT" : "SIGTERM",
                                   ckpt_hash_ != 0 ? "; checkpoint written (perigrain run --restart DIR continues)" : "");
    record("stopped");
    return true;
  }

  void writeCheckpointNow() {
    last_ckpt_step_ = out_.steps;
    last_ckpt_time_ = std::chrono::steady_clock::now();
    CheckpointData d = gatherCheckpoint(layout_, nodes_, state_, comm_, ckpt_hash_);
    auto& b = d.solver;
    b["s.strain"] = strain_;
    b["s.stress"] = stress_;
    b["s.energy_since_relax"] = energy_since_relax_;
    b["s.secant0"] = secant0_;
    b["s.target_strain"] = target_strain_;
    b["s.cut_step"] = cut_step_;
    b["s.plateau_strain"] = plateau_strain_;
    b["s.plateau_stress"] = plateau_stress_;
    b["s.final_by_stiffness"] = std::int64_t{final_by_stiffness_ ? 1 : 0};
    b["s.grip_work"] = work_;
    b["s.dt"] = params_.dt;
    b["s.damping"] = params_.damping;
    b["s.total_breaks"] = total_breaks_;
    b["s.last_break_step"] = last_break_step_;
    b["s.last_cut_step"] = last_cut_step_;
    b["s.last_connect_check_break"] = last_connect_check_break_;
    b["s.last_checkpoint_step"] = last_ckpt_step_;
    b["s.equilibrium_hits"] = std::int64_t{equilibrium_hits_};
    b["s.final_hits"] = std::int64_t{final_hits_};
    b["s.snapshots_taken"] = std::int64_t{snapshots_taken_};
    b["s.mode"] = static_cast<std::int64_t>(mode_);
    b["o.steps"] = out_.steps;
    b["o.kernel_passes"] = out_.kernel_passes;
    b["o.snapbacks"] = std::int64_t{out_.snapbacks};
    b["o.time"] = out_.time;
    b["o.peak_stress"] = out_.peak_stress;
    b["o.strain_at_peak"] = out_.strain_at_peak;
    b["o.dt"] = out_.dt;
    b["o.dt_crit"] = out_.dt_crit;
    b["o.broken"] = packInt64s(&out_.broken.by_class_shell[0][0],
                               static_cast<std::size_t>(kBondClassCount) * kMaxShells);
    obs_.onCheckpoint(d);
  }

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

  // The stress the sample carries, over sigma_m: the mean grip reaction less the
  // viscous drag of the moving nodes, D = gamma·sum_free sign(y - H/2)·m·v_y. By
  // the momentum balance of each half (m·a = f_bonds - gamma·m·v, Sec. 3's
  // damping), reaction - D is the force transmitted across the mid-plane plus
  // inertia: ~0 for two halves dragged rigidly by their grips through a hinge,
  // whose reaction is all drag. Summed exactly (same on every rank split).
  double transmittedStress() {
    ExactSum drag;
    const double yc = 0.5 * sample_.height;
    for (int ly = 0; ly < sd_.ny; ++ly) {
      const double y = sd_.positionY(ly);
      if (y == yc) continue;
      for (int lx = 0; lx < sd_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        if (nodes_.constraint[i] != kFree) continue;
        const double m = physics_.nodeMassOf(nodes_.phase[i]);
        if (m > 0.0 && nodes_.vy[i] != 0.0) drag.add((y > yc ? m : -m) * nodes_.vy[i]);
      }
    }
    sumExact(comm_, drag);
    const double d = params_.damping * drag.value() / (2.0 * sample_.width) / dc_.sigma_m;
    return stress_ - d;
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
    const BreakCounts c =
        fast_precision_ ? overlappedForcePass<KernelPrecision::Fast>(layout_, physics_, nodes_, state_, boxes_, halo)
                        : overlappedForcePass(layout_, physics_, nodes_, state_, boxes_, halo);
    ++out_.kernel_passes;
    account(reduceStep(c));
  }

  void stepOnce() {
    imposeGrips(strain_);
    CommHalo halo{comm_, nodes_};
    const BreakCounts c =
        fast_precision_ ? advanceOneStepOverlapped<KernelPrecision::Fast>(layout_, physics_, nodes_, state_, params_,
                                                                          boxes_, halo, &timers_)
                        : advanceOneStepOverlapped(layout_, physics_, nodes_, state_, params_, boxes_, halo, &timers_);
    ++out_.steps;
    ++out_.kernel_passes;
    out_.time += out_.dt;
    account(reduceStep(c));
    // A non-finite force reaches the reaction as soon as it reaches a grip: check
    // now rather than at the next 20-step check (the reaction is global, so every
    // rank takes this branch together).
    if (!std::isfinite(stress_)) checkStability();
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

  // Instability: (1) the first node in global index order (the same node whatever
  // the split, reported identically by every rank) with a non-finite displacement,
  // velocity or force; (2) an energy blow-up: the kinetic energy can never exceed
  // the work the grips have done on the sample (damping and breaking only take
  // energy out), so KE > 2·(work + elastic energy of the grips) + a floor far below
  // any physical energy means the integration itself is adding energy (dt above
  // the stability bound, negative damping): caught while the values are still finite.
  void checkStability() {
    constexpr std::int64_t none = std::numeric_limits<std::int64_t>::max();
    std::int64_t bad = none;
    // |x| < 1e150 rather than isfinite: a finite but huge velocity would overflow
    // 0.5·m·v² in the energy check below (and ExactSum::add needs finite addends).
    auto bad_value = [](double x) { return !(std::abs(x) < 1e150); };
    for (int ly = 0; ly < sd_.ny && bad == none; ++ly)
      for (int lx = 0; lx < sd_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        if (bad_value(nodes_.ux[i]) || bad_value(nodes_.uy[i]) || bad_value(nodes_.vx[i]) ||
            bad_value(nodes_.vy[i]) || bad_value(nodes_.fx[i]) || bad_value(nodes_.fy[i])) {
          bad = static_cast<std::int64_t>(sd_.globalIndex(i));
          break;
        }
      }
    bad = comm_.minInt64(bad);
    const std::string cause = fmt::format(
        "likely cause: the time step (dt = {:.6g} = {:.4g} dt_crit, solver.dt_factor = {}) or too little damping "
        "(solver.damping = {})",
        out_.dt, out_.dt / out_.dt_crit, scene_.solver.dt_factor, scene_.solver.damping);
    InstabilityError::Where w;
    w.step = out_.steps;
    w.grip_work = work_;
    if (bad != none || !std::isfinite(stress_)) {
      w.kind = "non-finite";
      if (bad == none) {
        throw InstabilityError(fmt::format("numerical instability at step {}: the reaction stress is {}; {}", out_.steps,
                                           stress_, cause),
                               w);
      }
      describeNode(bad, w);
      throw InstabilityError(
          fmt::format("numerical instability at step {}: node {} at ({:.6g}, {:.6g}) has a non-finite (or > 1e150) "
                      "displacement, velocity or force (u = ({:.3g}, {:.3g}), v = ({:.3g}, {:.3g}), f = ({:.3g}, {:.3g})); {}",
                      out_.steps, bad, w.x, w.y, w.state[0], w.state[1], w.state[2], w.state[3], w.state[4],
                      w.state[5], cause),
          w);
    }
    ExactSum ke_sum = kineticEnergy(nodes_, physics_, sd_);
    sumExact(comm_, ke_sum);
    const double ke = ke_sum.value();
    const double scale = dc_.sigma_m * dc_.strain_m * sample_.width * sample_.height;  // ~ elastic energy at sigma_m
    const double u_grips = 0.5 * std::abs(stress_ * dc_.sigma_m * sample_.width * strain_ * sample_.height);
    const double bound = 2.0 * (std::max(work_, 0.0) + u_grips) + 1e-6 * scale;
    if (ke > bound) {
      w.kind = "energy";
      w.kinetic_energy = ke;
      describeNode(fastestNode(), w);
      throw InstabilityError(
          fmt::format("numerical instability at step {}: energy blow-up, kinetic energy {:.6g} exceeds twice the work "
                      "done by the grips plus their elastic energy ({:.6g}); the fastest node is {} at ({:.6g}, "
                      "{:.6g}) with v = ({:.3g}, {:.3g}); {}",
                      out_.steps, ke, bound, w.node, w.x, w.y, w.state[2], w.state[3], cause),
          w);
    }
  }

  // Global index of the node with the largest speed (ties: the lowest index).
  std::int64_t fastestNode() {
    double vmax = -1;
    std::int64_t best = std::numeric_limits<std::int64_t>::max();
    for (int ly = 0; ly < sd_.ny; ++ly)
      for (int lx = 0; lx < sd_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        const double v = nodes_.vx[i] * nodes_.vx[i] + nodes_.vy[i] * nodes_.vy[i];
        if (v > vmax) {
          vmax = v;
          best = static_cast<std::int64_t>(sd_.globalIndex(i));
        }
      }
    const double gmax = comm_.maxDouble(vmax);
    return comm_.minInt64(vmax == gmax ? best : std::numeric_limits<std::int64_t>::max());
  }

  // Position and state of global node g, from the rank that owns it (the bit
  // patterns summed with zeros from the other ranks: exact). Collective.
  void describeNode(std::int64_t g, InstabilityError::Where& w) {
    w.node = g;
    const int gx = static_cast<int>(g % sd_.nx_global), gy = static_cast<int>(g / sd_.nx_global);
    w.x = (gx + 0.5) * sd_.dx;
    w.y = (gy + 0.5) * sd_.dx;
    std::array<std::int64_t, 6> bits{};
    const int lx = gx - sd_.x0, ly = gy - sd_.y0;
    if (lx >= 0 && lx < sd_.nx && ly >= 0 && ly < sd_.ny) {
      const std::size_t i = sd_.index(lx, ly);
      const double v[6] = {nodes_.ux[i], nodes_.uy[i], nodes_.vx[i], nodes_.vy[i], nodes_.fx[i], nodes_.fy[i]};
      for (int k = 0; k < 6; ++k) std::memcpy(&bits[k], &v[k], 8);
    }
    comm_.sumInt64(bits.data(), bits.size());
    for (int k = 0; k < 6; ++k) std::memcpy(&w.state[k], &bits[k], 8);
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
    // The energy put in by the jump, (1/2)·F·u of the linear response (the stress
    // scales with the factor): the start of the grip work for the energy check.
    work_ = 0.5 * std::abs(stress_ * factor * dc_.sigma_m * sample_.width * strain_ * sample_.height);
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
  // solver.precision: every force pass of the solver (passForces: the start and
  // the elastic jump's probe; stepOnce: every step) takes the Exact or the Fast
  // instantiation of the kernel (kernel/fast_bond_physics.hpp). The other passes
  // over the bonds (dt_crit, the largest stretch ratio of the elastic jump,
  // energies) stay exact: they set no forces.
  const bool fast_precision_ = scene_.solver.precision == "fast";
  StepTimers timers_;
  VerletParameters params_;
  RunOutcome out_;
  double strain_ = 0, stress_ = 0, energy_since_relax_ = 0;
  std::int64_t total_breaks_ = 0, last_break_step_ = -1000;
  int equilibrium_hits_ = 0, final_hits_ = 0, snapshots_taken_ = 0;
  double secant0_ = 0, target_strain_ = 0, cut_step_ = 0;
  // The no-stiffness window runs below this fraction of the peak stress, on the
  // drag-corrected stress (transmittedStress()): the drag itself grows with
  // rate x damping x H^2 (5.6% of the peak at 700 x 700, above this ceiling).
  static constexpr double kNoStiffnessCeiling = 0.05;
  // Start of the current "no stiffness left" window (see the loop), -1 if none,
  // and the carried stress there.
  double plateau_strain_ = -1.0, plateau_stress_ = 0.0;
  bool final_by_stiffness_ = false;  // Final mode entered by that window (not by disconnection)
  double work_ = 0;                 // work of the grips on the sample (energy check)
  std::int64_t last_cut_step_ = -1000, last_connect_check_break_ = -1, last_ckpt_step_ = 0;
  Mode mode_ = Mode::Loading;
  bool restored_ = false;
  std::uint64_t ckpt_hash_ = 0;  // 0: no checkpoints
  std::chrono::steady_clock::time_point start_, last_ckpt_time_;
};

}  // namespace perigrain
