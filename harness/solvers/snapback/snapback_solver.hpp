// Quasi-static tensile failure with the paper's snap-back control (Sec. 3), by
// damped explicit dynamics (velocity-Verlet with global viscous damping); with
// solver.relaxation = "adr" the states held at a fixed strain are found by
// adaptive dynamic relaxation instead (kernel/quasi_static.hpp).
//
// The grips (the top and bottom ceil(m) rows) follow u_y = strain·(y - H/2) and
// are free in x. The run is a sequence of true static equilibria joined by
// crack growth:
//  - LOADING: the applied strain grows at loading.strain_rate. Whenever the
//    sample is at an equilibrium with no bond breaking, the response up to the
//    next break is linear in the strain (no residual strains), so the state is
//    scaled until the most loaded bond is at kJumpStretchRatio of its critical
//    stretch (an elastic jump) instead of being ramped there;
//  - the energy of the bonds broken since the last relaxation ended
//    (1/2·k·s0^2·|xi| per bond, from exact integer counts) is cumulated; when
//    it reaches kappa (kappa_fraction·W·Gm: a crack over that fraction of the
//    width), the strain is relaxed: the displacement field is scaled by
//    (1 - relax_fraction) and the velocities zeroed (an elastic unloading, which
//    takes the driving force off the crack tip at once instead of over a wave
//    transit), and held (RELAXING) until equilibrium; a crack that runs on is
//    cut again (the paper's rule) once kappa/2 more is released, each cut twice
//    as deep as the one before (up to kMaxCut), so that one relaxation releases
//    about kappa, not a burst of several;
//  - equilibrium (atEquilibrium): the largest out-of-balance force of a free
//    degree of freedom below solver.equilibrium_tolerance × sigma_m·dx at two
//    checks in a row, no bond broken meanwhile, no bond within
//    kNearCriticalMargin of its critical stretch still stretching fast enough to
//    reach it while the state settles (remainingMotionTime), a non-negative
//    reaction (pullsInwards: beyond the peak a slight compression counts as at
//    rest), and with adaptive relaxation each half in force balance
//    (kAdrImbalance);
//  - full failure: the grips are no longer connected through intact bonds
//    (union-find) and the reaction then falls below kFailureStress of the peak,
//    or an equilibrium beyond the peak strain carries less than that (a residual
//    ligament or hinge).
// Every jump and every cut breaks no bond by construction, and every loading
// excursion after a jump ends with at least one break, so the run ends.
//
// Checkpoints (harness/solvers/run_checkpoint.hpp) are taken at the end of a
// loop iteration from one list of members (State::members), so a restored run
// re-enters the loop with every member as the uninterrupted run had it: the
// continuation is bitwise identical. Under MPI every rank runs this solver on
// its subdomain; every global quantity goes through DomainComm as an exact or
// order-free reduction, so every rank takes the same decisions as the serial run.
#pragma once
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstring>
#include <limits>
#include <numbers>
#include <optional>
#include <string>

#include "harness/io/stop_signal.hpp"
#include "harness/parallel/gather.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"
#include "harness/solvers/grips.hpp"
#include "harness/solvers/run_checkpoint.hpp"
#include "harness/solvers/run_phases.hpp"
#include "harness/solvers/run_types.hpp"
#include "kernel/exact_sum.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/quasi_static.hpp"
#include "kernel/time_step.hpp"

namespace perigrain {

template <BondLayout L>
class SnapBackSolver {
 public:
  // Cadences, in steps.
  static constexpr std::int64_t kCheckInterval = 20;      // stability, equilibrium, connectivity
  static constexpr std::int64_t kProgressInterval = 200;  // progress line
  static constexpr int kConnectivityEvery = 10;           // checks between union-finds while relaxing
  // The first equilibrium is found at this fraction of the matrix failure strain.
  static constexpr double kProbeStrain = 0.01;
  // An elastic jump scales the state until the most loaded bond is at this
  // fraction of its critical stretch (the rest is loaded at the strain rate), by a
  // factor of at most kMaxJumpFactor (geometry stays linear only so far).
  static constexpr double kJumpStretchRatio = 0.98;
  static constexpr double kMaxJumpFactor = 4.0;
  // Equilibrium: no intact bond within this margin of s0 may still be stretching.
  static constexpr double kNearCriticalMargin = 0.01;
  static constexpr int kEquilibriumHits = 2;  // consecutive checks
  // With adaptive relaxation an equilibrium also needs each half of the sample in
  // force balance to this fraction of the stress (halfImbalance): the relaxation
  // settles the short modes, and with them the largest nodal force, long before
  // the slow one; jumped from, such a state overshoots the peak.
  static constexpr double kAdrImbalance = 0.01;
  // Full failure: the reaction below this fraction of the peak stress.
  static constexpr double kFailureStress = 0.01;
  // No load path left while the grips are still connected: beyond the peak, below
  // kNoStiffnessCeiling of the peak, the stress the sample carries rises by less
  // than kFailureStress of the peak while the strain grows by kNoStiffnessStrain
  // of the strain at the peak (an incremental modulus below ~4% of the secant at
  // the peak): a hinge or a dragged half, not a ligament.
  static constexpr double kNoStiffnessCeiling = 0.05;
  static constexpr double kNoStiffnessStrain = 0.25;
  static constexpr int kFinalHits = 2;
  static constexpr double kFinalWaitPeriods = 5.0;
  // The deepest cut of the strain when the crack runs on after cuts.
  static constexpr double kMaxCut = 0.5;
  // The damping follows the secant stiffness, down to this fraction of the intact one.
  static constexpr double kMinSecantRatio = 0.0025;
  // Once the crack has crossed, what is left to break are ligaments: loading runs
  // kCrossedRateFactor times faster from an equilibrium at which the sample
  // carries at most kCrossedRateCeiling of the peak (above it the grips' drag
  // reaction, ~ rate, would exceed the peak).
  static constexpr double kCrossedRateFactor = 10.0;
  static constexpr double kCrossedRateCeiling = 0.1;

  SnapBackSolver(const L& layout, const BondPhysics& physics, const Scene& scene, const Sample& sample,
                 const DerivedConstants& dc, NodeFields& nodes, BondState& state, RunObserver& observer,
                 DomainComm& comm)
      : layout_(layout), physics_(physics), scene_(scene), sample_(sample), dc_(dc), nodes_(nodes), state_(state),
        obs_(observer), sd_(layout.subdomain()), comm_(comm), boxes_(overlapBoxes(sd_, comm.hasNeighbour())) {
    out_.dt_crit = comm_.minDouble(criticalTimeStep(layout_, physics_, nodes_, state_));
    out_.dt = scene.solver.dt_factor * out_.dt_crit;
    checkTimeStep(out_.dt, out_.dt_crit, scene.solver.force_dt);
    s_.dt = out_.dt;
    s_.damping = dc.gamma;
    if (adr_) relaxation_.setMasses(layout_, physics_, nodes_, state_);
  }

  // Checkpoints every output.checkpoint_every steps / checkpoint_minutes and at a
  // signal stop, tagged with the scene's hash (checkpointSceneHash). Off unless called.
  void enableCheckpoints(std::uint64_t scene_hash) { ckpt_hash_ = scene_hash; }

  // Continue from a checkpoint (call before run()): node fields and bond bits of
  // this rank's block, then every member the loop reads.
  void restore(const CheckpointData& d, const std::string& name) {
    restoreCheckpoint(layout_, d, nodes_, state_);
    const SolverBlobReader r(d, name);
    members([&](const char* key, auto& v) { readMember(r, key, v); });
    if (s_.mode < 0 || s_.mode > 2) throw CheckpointError(name, CheckpointProblem::kMalformed, "solver mode out of range");
    restored_ = true;
  }

  // Where the run's time goes (harness/solvers/run_phases.hpp): an observer the
  // solver never reads and never checkpoints. Off unless called.
  void timePhases(PhaseClock* clock) { clock_ = clock; }

  // The scene's units, in which the instability messages quote positions, displacements,
  // velocities, forces, stresses, energies and dt (SI: m, m/s, N/m, Pa, J/m, s), as the
  // run's other outputs do. Solver units unless called.
  void reportIn(const UnitScales& units) { units_ = units; }

  RunOutcome run() {
    start_ = std::chrono::steady_clock::now();
    last_ckpt_time_ = start_;
    if (!restored_) begin();
    while (!done_) {
      if (limitReached()) break;
      if (!(s_.jump_pending && elasticJump())) timeStep();
      controlCrack();
      if (out_.steps % kCheckInterval == 0) check();
      if (!done_ && out_.steps % scene_.output.history_every == 0) {
        record("");
        maybeSnapshot();
      }
      if (out_.steps % kProgressInterval == 0) progress();
      // Last in the iteration: a checkpoint here holds everything the next
      // iteration reads, so a restored run re-enters the loop exactly here.
      if (!done_ && out_.steps % kCheckInterval == 0 && pollStopAndCheckpoint()) break;
      flushRow();
    }
    flushRow();
    const PhaseScope output(clock_, RunPhase::kOutput);
    out_.strain = s_.strain;
    out_.final_stress = s_.stress;
    out_.released_energy = out_.broken.releasedEnergy(physics_, layout_.horizon());
    progress();
    return out_;
  }

  double stress() const { return s_.stress; }
  const RunOutcome& outcome() const { return out_; }  // so far (e.g. after an InstabilityError)
  const StepTimers& timers() const { return timers_; }

 private:
  enum Mode : std::int64_t { kLoading = 0, kRelaxing = 1, kFinal = 2 };

  // Every member the loop reads, saved and restored from this one list.
  struct State {
    double strain = 0, stress = 0;
    double energy_since_relax = 0;  // since the last relaxation ended (kappa rule)
    double energy_since_cut = 0;    // since the last cut (kappa/2 while relaxing: cut again, deeper)
    double cut = 0;                 // the fraction of the strain the last cut took off
    double secant0 = 0;             // secant stiffness of the intact sample
    double stiffness_ratio = 1;     // secant now / secant0 at the last relaxation (the damping follows it)
    double dt = 0, damping = 0;     // Verlet step and viscous damping rate
    double adr_damping = 0;         // adaptive relaxation: c for the next pseudo step
    double work = 0;                // work of the grips on the sample (energy check)
    double residual = 0;            // out-of-balance force / (sigma_m dx) at the last check
    double residual_before = 0;     // ... at the check before it
    double imbalance = 0;           // halfImbalance / stress at the last check that passed the residual test
    double plateau_strain = -1, plateau_stress = 0;  // start of the no-stiffness window (-1: none)
    std::int64_t total_breaks = 0, last_break_step = -1000, last_connect_check_break = -1;
    std::int64_t last_checkpoint_step = 0, equilibrium_hits = 0, final_hits = 0, snapshots_taken = 0;
    std::int64_t checks = 0, mode = kLoading, jump_pending = 0, by_ligament = 0, final_since = 0, fast_tail = 0;
  };

  template <class F>
  void members(F&& f) {
    f("s.strain", s_.strain);
    f("s.stress", s_.stress);
    f("s.energy_since_relax", s_.energy_since_relax);
    f("s.energy_since_cut", s_.energy_since_cut);
    f("s.cut", s_.cut);
    f("s.secant0", s_.secant0);
    f("s.stiffness_ratio", s_.stiffness_ratio);
    f("s.dt", s_.dt);
    f("s.damping", s_.damping);
    f("s.adr_damping", s_.adr_damping);
    f("s.grip_work", s_.work);
    f("s.residual", s_.residual);
    f("s.residual_before", s_.residual_before);
    f("s.imbalance", s_.imbalance);
    f("s.plateau_strain", s_.plateau_strain);
    f("s.plateau_stress", s_.plateau_stress);
    f("s.total_breaks", s_.total_breaks);
    f("s.last_break_step", s_.last_break_step);
    f("s.last_connect_check_break", s_.last_connect_check_break);
    f("s.last_checkpoint_step", s_.last_checkpoint_step);
    f("s.equilibrium_hits", s_.equilibrium_hits);
    f("s.final_hits", s_.final_hits);
    f("s.snapshots_taken", s_.snapshots_taken);
    f("s.checks", s_.checks);
    f("s.mode", s_.mode);
    f("s.jump_pending", s_.jump_pending);
    f("s.by_ligament", s_.by_ligament);
    f("s.final_since", s_.final_since);
    f("s.fast_tail", s_.fast_tail);
    f("o.steps", out_.steps);
    f("o.kernel_passes", out_.kernel_passes);
    f("o.snapbacks", out_.snapbacks);
    f("o.equilibria", out_.equilibria);
    f("o.crack_crossed_step", out_.crack_crossed_step);
    f("o.max_equilibrium_residual", out_.max_equilibrium_residual);
    f("o.max_equilibrium_imbalance", out_.max_equilibrium_imbalance);
    f("o.time", out_.time);
    f("o.peak_stress", out_.peak_stress);
    f("o.strain_at_peak", out_.strain_at_peak);
    f("o.dt", out_.dt);
    f("o.dt_crit", out_.dt_crit);
    f("o.broken", out_.broken);
  }
  static void readMember(const SolverBlobReader& r, const char* key, double& v) { v = r.real(key); }
  static void readMember(const SolverBlobReader& r, const char* key, std::int64_t& v) { v = r.integer(key); }
  static void readMember(const SolverBlobReader& r, const char* key, int& v) { v = static_cast<int>(r.integer(key)); }
  static void readMember(const SolverBlobReader& r, const char* key, BreakCounts& v) {
    unpackInt64s(r.bytes(key), &v.by_class_shell[0][0], static_cast<std::size_t>(kBondClassCount) * kMaxShells);
  }
  static void writeMember(std::map<std::string, SolverValue>& b, const char* key, double v) { b[key] = v; }
  static void writeMember(std::map<std::string, SolverValue>& b, const char* key, std::int64_t v) { b[key] = v; }
  static void writeMember(std::map<std::string, SolverValue>& b, const char* key, int v) { b[key] = std::int64_t{v}; }
  static void writeMember(std::map<std::string, SolverValue>& b, const char* key, const BreakCounts& v) {
    b[key] = packInt64s(&v.by_class_shell[0][0], static_cast<std::size_t>(kBondClassCount) * kMaxShells);
  }

  // ---------------------------------------------------------------- phases of a run

  // The first state: a small probe strain applied to the whole sample, whose
  // equilibrium is then scaled to the first break (an elastic jump); without
  // jumps (loading.elastic_jump = false), the unstrained sample, loaded from there.
  void begin() {
    if (!scene_.loading.elastic_jump) {
      passForces();
      record("start");
      flushRow();
      return;
    }
    s_.strain = kProbeStrain * dc_.strain_m;
    for (int ly = 0; ly < sd_.ny; ++ly)
      for (int lx = 0; lx < sd_.nx; ++lx)
        nodes_.uy[sd_.index(lx, ly)] = s_.strain * (sd_.positionY(ly) - 0.5 * sample_.height);
    passForces();
    s_.mode = kRelaxing;  // held at the probe strain until equilibrium
    record("start");
    flushRow();
  }

  bool limitReached() {
    if (out_.steps >= scene_.solver.max_steps) {
      out_.stop_reason = "solver.max_steps reached before full failure";
      return true;
    }
    if (s_.strain > scene_.loading.max_strain) {
      out_.stop_reason = "loading.max_strain reached before full failure";
      return true;
    }
    return false;
  }

  // One step of the integrator; the grips move with the strain while loading.
  void timeStep() {
    const double strain_before = s_.strain;
    if (s_.mode == kLoading) s_.strain += loadingRate() * out_.dt;
    imposeGrips(s_.strain);
    CommHalo halo{comm_, nodes_};
    BreakCounts c;
    if (byRelaxation()) {
      {
        const PhaseScope integration(clock_, RunPhase::kIntegration);
        relaxation_.advance(nodes_, sd_, s_.adr_damping);
      }
      c = forcePass(halo);
      PhaseScope integration(clock_, RunPhase::kIntegration);
      const auto q = relaxation_.quotient(nodes_, sd_);
      ExactSum num = q.num, den = q.den;
      {
        const PhaseScope reductions(clock_, RunPhase::kReductions);
        sumExact(comm_, num);
        sumExact(comm_, den);
      }
      s_.adr_damping = AdaptiveRelaxation::damping(num.value(), den.value());
    } else {
      const VerletParameters p{s_.dt, s_.damping};
      const StepTimers before = timers_;
      {
        const PhaseScope pass(clock_, RunPhase::kForcePass);
        c = advanceOneStepOverlapped(layout_, physics_, nodes_, state_, p, boxes_, halo, &timers_);
      }
      moveKernelSplit(before, timers_);
    }
    ++out_.steps;
    ++out_.kernel_passes;
    out_.time += out_.dt;
    account(reduceStep(c));
    // Work of the grips on the sample (the bound of the energy check).
    s_.work += s_.stress * dc_.sigma_m * sample_.width * (s_.strain - strain_before) * sample_.height;
    // A non-finite force reaches the reaction as soon as it reaches a grip.
    if (!std::isfinite(s_.stress)) {
      const PhaseScope checks(clock_, RunPhase::kChecks);
      checkStability();
    }
    notePeak();
  }

  // kappa released since the last relaxation ended (or, while relaxing, since
  // the last cut): cut the strain.
  void controlCrack() {
    if (s_.mode == kFinal) return;
    // A crack that runs on after a cut was not arrested by it: cut again once half
    // of kappa more is released, each time twice as deep (up to kMaxCut).
    const bool again = s_.mode == kRelaxing;
    const double released = again ? s_.energy_since_cut : s_.energy_since_relax;
    if (released < (again ? 0.5 : 1.0) * dc_.kappa) return;
    const PhaseScope control(clock_, RunPhase::kControl);
    record("snapback");  // the state before the cut: a point of the loading envelope
    ++out_.snapbacks;
    s_.cut = again ? std::min(kMaxCut, 2.0 * s_.cut) : scene_.solver.relax_fraction;
    scaleState(1.0 - s_.cut);
    s_.energy_since_cut = 0.0;
    s_.mode = kRelaxing;
    s_.equilibrium_hits = 0;
    s_.jump_pending = 0;
    maybeSnapshot();
  }

  // Every kCheckInterval steps: numerical stability, equilibrium and what it
  // decides (the end of a relaxation, an elastic jump, failure at rest), the
  // grips' connectivity after new breaks, and the final state.
  void check() {
    const PhaseScope checks(clock_, RunPhase::kChecks);
    ++s_.checks;
    checkStability();
    if (out_.crack_crossed_step < 0 && crackHasCrossed()) out_.crack_crossed_step = out_.steps;
    const bool at_rest = atEquilibrium();
    if (s_.mode == kFinal) {
      checkFinal(at_rest);
      return;
    }
    if (at_rest) onEquilibrium();
    if (!done_) checkNoStiffness();
    if (!done_) checkConnectivity();
  }

  // With the grips held: done once the reaction is below kFailureStress of the
  // peak at kFinalHits checks in a row, or after kFinalWaitPeriods periods of the
  // intact sample's lowest mode (a hinge or a floating piece that takes longer to
  // come to rest changes nothing). A sample held after no_stiffness that comes to
  // rest carrying more than kNoStiffnessCeiling of the peak is a load path after
  // all: loading resumes.
  void checkFinal(bool at_rest) {
    s_.final_hits = std::abs(s_.stress) <= kFailureStress * out_.peak_stress ? s_.final_hits + 1 : 0;
    const double period_steps = 2.0 * std::numbers::pi / dc_.lowest_omega / out_.dt;
    const bool waited = out_.steps - s_.final_since >= kFinalWaitPeriods * period_steps;
    if (s_.by_ligament && at_rest && s_.stress > kNoStiffnessCeiling * out_.peak_stress) {
      resumeLoading();
      return;
    }
    if (s_.final_hits < kFinalHits && !waited) return;
    if (!s_.by_ligament)
      finish(s_.final_hits >= kFinalHits ? "full failure: grips disconnected and the stress fell below 1% of the peak"
                                         : "full failure: grips disconnected; the pieces still moved after being held "
                                           "for five periods of the intact sample's lowest mode");
    else if (s_.final_hits >= kFinalHits)
      finish("full failure: below 5% of the peak the stress the sample carries stopped growing with the strain (a "
             "residual ligament remains), then it fell below 1% of the peak");
    else
      finish("full failure: below 5% of the peak the stress the sample carries stopped growing with the strain (a "
             "residual ligament remains) and stayed below 5% of the peak while held");
  }

  // See kNoStiffnessCeiling. The stress the sample carries is the grip reaction
  // less the viscous drag of the moving nodes (transmittedStress): two halves
  // dragged by their grips through a hinge have a reaction that is all drag.
  // Loading stops and, as after a disconnection, the run ends once the stress is
  // below kFailureStress of the peak; a sample that comes to rest carrying more
  // is a load path after all, and loading resumes.
  void checkNoStiffness() {
    double carried = 0.0;
    if (s_.mode != kLoading || !pastThePeak() ||
        std::abs(carried = transmittedStress()) > kNoStiffnessCeiling * out_.peak_stress) {
      s_.plateau_strain = -1.0;
      return;
    }
    if (s_.plateau_strain < 0.0) {
      s_.plateau_strain = s_.strain;
      s_.plateau_stress = carried;
      return;
    }
    if (s_.strain - s_.plateau_strain < kNoStiffnessStrain * out_.strain_at_peak) return;
    if (carried - s_.plateau_stress <= kFailureStress * out_.peak_stress) {
      record("no_stiffness");
      if (out_.crack_crossed_step < 0) out_.crack_crossed_step = out_.steps;  // no load path across it
      s_.by_ligament = 1;
      enterFinal();
    }
    s_.plateau_strain = s_.strain;
    s_.plateau_stress = carried;
  }

  // The stress the sample carries, over sigma_m: the mean grip reaction less the
  // viscous drag of the moving nodes, D = gamma·sum_free sign(y - H/2)·m·v_y. By
  // the momentum balance of each half (m·a = f_bonds - gamma·m·v, Sec. 3's
  // damping), reaction - D is the force transmitted across the mid-plane plus
  // inertia. Summed exactly (same on every rank split). The relaxation's
  // velocities are pseudo velocities with no drag of this kind: the reaction.
  double transmittedStress() {
    if (byRelaxation()) return s_.stress;
    ExactSum drag;
    forEachFreeNodeOffMidPlane([&](std::size_t i, bool above) {
      const double m = physics_.nodeMassOf(nodes_.phase[i]);
      if (m > 0.0 && nodes_.vy[i] != 0.0) drag.add((above ? m : -m) * nodes_.vy[i]);
    });
    sumExact(comm_, drag);
    return s_.stress - s_.damping * drag.value() / (2.0 * sample_.width) / dc_.sigma_m;
  }

  void onEquilibrium() {
    ++out_.equilibria;
    out_.max_equilibrium_residual = std::max(out_.max_equilibrium_residual, s_.residual);
    out_.max_equilibrium_imbalance = std::max(out_.max_equilibrium_imbalance, s_.imbalance);
    record("equilibrium");
    const bool was_relaxing = s_.mode == kRelaxing;
    if (was_relaxing) {
      adaptDamping();
      s_.energy_since_relax = 0.0;
      s_.mode = kLoading;
    }
    // Load-carrying capacity lost with the grips still connected (a residual
    // ligament, a hinge): at rest, cracked, below 1% of the peak stress. (Not
    // "beyond the strain of the peak": cuts take the strain below it.)
    if (pastThePeak() && s_.stress <= kFailureStress * out_.peak_stress) {
      finish("full failure: at rest beyond the peak the sample carries less than 1% of the peak stress (a residual "
             "ligament connects the grips)");
      return;
    }
    s_.fast_tail = out_.crack_crossed_step >= 0 && s_.stress <= kCrossedRateCeiling * out_.peak_stress;
    if (was_relaxing) setLoadingVelocities();
    // At the next step: nothing is breaking, jump to the next break.
    s_.jump_pending = scene_.loading.elastic_jump ? 1 : 0;
  }

  // Connectivity after new breaks: every kConnectivityEvery checks while
  // relaxing, at every check while loading.
  void checkConnectivity() {
    if (s_.total_breaks == s_.last_connect_check_break) return;
    if (s_.mode == kRelaxing && s_.checks % kConnectivityEvery != 0) return;
    s_.last_connect_check_break = s_.total_breaks;
    bool connected = false;
    {
      const PhaseScope connectivity(clock_, RunPhase::kConnectivity);
      connected = gripsConnectedGlobal(layout_, nodes_, state_, comm_);
    }
    if (connected) return;
    record("disconnected");
    if (out_.crack_crossed_step < 0) out_.crack_crossed_step = out_.steps;  // it has, by now
    enterFinal();
  }

  // The grips hold still; the pieces are stopped where they are (their motion
  // would only take time to die out, and the reaction with it).
  void enterFinal() {
    s_.mode = kFinal;
    s_.final_since = out_.steps;
    s_.jump_pending = 0;
    s_.final_hits = 0;
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      nodes_.vx[i] = 0.0;
      nodes_.vy[i] = 0.0;
    }
    s_.adr_damping = 0.0;
  }

  // Bonds have broken and the stress has been higher than it is now.
  bool pastThePeak() const { return s_.total_breaks > 0 && out_.peak_stress > 0 && s_.stress < out_.peak_stress; }

  void resumeLoading() {
    ++out_.equilibria;
    out_.max_equilibrium_residual = std::max(out_.max_equilibrium_residual, s_.residual);
    out_.max_equilibrium_imbalance = std::max(out_.max_equilibrium_imbalance, s_.imbalance);
    record("equilibrium");
    s_.mode = kLoading;
    s_.by_ligament = 0;
    s_.plateau_strain = -1.0;
    setLoadingVelocities();
  }

  void finish(const char* reason) {
    out_.full_failure = true;
    out_.stop_reason = reason;
    record("final");
    done_ = true;
  }

  // ---------------------------------------------------------------- equilibrium, jumps, cuts

  // A true static equilibrium (see the header comment). Sets s_.residual.
  bool atEquilibrium() {
    s_.residual_before = s_.residual;
    s_.residual = residual();
    const bool quiet = out_.steps - s_.last_break_step >= kCheckInterval;
    bool ok = quiet && s_.residual <= scene_.solver.equilibrium_tolerance && !pullsInwards();
    if (ok) {
      s_.imbalance = halfImbalance() / std::max(std::abs(s_.stress), kFailureStress * out_.peak_stress);
      if (adr_) ok = s_.imbalance <= kAdrImbalance;
    }
    if (ok)
      ok = comm_.maxInt64(stretchingNearCritical(layout_, physics_, nodes_, state_, kNearCriticalMargin,
                                                 remainingMotionTime())) == 0;
    s_.equilibrium_hits = ok ? s_.equilibrium_hits + 1 : 0;
    return s_.equilibrium_hits >= kEquilibriumHits;
  }

  // Under a positive extension a grip reaction that pulls the grips inwards is a
  // state in mid-oscillation, except one that carries less than kFailureStress of
  // the peak beyond it: pieces at rest on a ligament or a hinge, whose rotation
  // (the bonds are geometrically nonlinear) can leave a slight compression.
  bool pullsInwards() const {
    if (!(s_.strain > 0 && s_.stress < 0)) return false;
    return !(s_.total_breaks > 0 && -s_.stress <= kFailureStress * out_.peak_stress);
  }

  // How much longer (in the integrator's time) the state is expected to move: the
  // out-of-balance force fell by q = residual / residual_before over the last
  // check interval; if the approach is geometric at that ratio, the motion still
  // to come is q / (1 - q) times that of one interval. Infinite unless it fell.
  double remainingMotionTime() const {
    if (!(s_.residual_before > 0.0) || !(s_.residual < s_.residual_before))
      return std::numeric_limits<double>::infinity();
    const double q = s_.residual / s_.residual_before;
    const double interval = static_cast<double>(kCheckInterval) * (byRelaxation() ? 1.0 : out_.dt);
    return interval * q / (1.0 - q);
  }

  // fn(i, above) for each owned node that no grip holds and that lies off the
  // mid-plane, in the fixed order of the exact sums; `above`: y above the mid-plane.
  template <class Fn>
  void forEachFreeNodeOffMidPlane(Fn&& fn) const {
    const double yc = 0.5 * sample_.height;
    for (int ly = 0; ly < sd_.ny; ++ly) {
      const double y = sd_.positionY(ly);
      if (y == yc) continue;
      for (int lx = 0; lx < sd_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        if (nodes_.constraint[i] == kFree) fn(i, y > yc);
      }
    }
  }

  // The out-of-balance force of each half of the sample (the free nodes above and
  // below the mid-plane), summed in y, over sigma_m·W: a smooth (slow-mode) error
  // that the largest nodal force hides shows here as a stress.
  double halfImbalance() {
    ExactSum top, bottom;
    forEachFreeNodeOffMidPlane([&](std::size_t i, bool above) {
      if (nodes_.phase[i] != kPhaseVoid) (above ? top : bottom).add(nodes_.fy[i]);
    });
    sumExact(comm_, top);
    sumExact(comm_, bottom);
    return std::max(std::abs(top.value()), std::abs(bottom.value())) / (sample_.width * dc_.sigma_m);
  }

  // The largest out-of-balance force component of a free degree of freedom, over
  // sigma_m·dx (the force a node's cross-section carries at the matrix strength).
  double residual() {
    const double local = outOfBalance(nodes_, sd_).max_abs;
    return comm_.maxDouble(local) / (dc_.sigma_m * sd_.dx);
  }

  // The response is linear in the strain up to the next break: scale the state
  // until the most loaded bond is at kJumpStretchRatio of s0, as one step of the
  // run. False (no step taken) if that bond is there already.
  bool elasticJump() {
    const PhaseScope control(clock_, RunPhase::kControl);
    s_.jump_pending = 0;
    const double q = comm_.maxDouble(maxStretchRatio(layout_, physics_, nodes_, state_));
    const double factor = q > 0.0 ? std::min(kJumpStretchRatio / q, kMaxJumpFactor) : kMaxJumpFactor;
    if (!(factor > 1.0)) return false;
    const double stress_before = s_.stress, strain_before = s_.strain;
    scaleState(factor, loadingRate());
    // The energy the jump puts in, (1/2)·(F0 + F1)·(u1 - u0) of the linear response.
    s_.work += 0.5 * (stress_before + s_.stress) * dc_.sigma_m * sample_.width * (s_.strain - strain_before) *
               sample_.height;
    ++out_.steps;
    out_.time += out_.dt;
    notePeak();
    record("elastic_jump");
    return true;
  }

  // u <- factor·u, strain <- factor·strain, forces and reaction anew; the
  // velocities are those of uniform stretching at `rate` (0 for a state held at
  // rest): a state that goes on deforming as the linear response to a strain
  // growing at `rate`. Starting a ramp from rest instead makes the grips outrun
  // the sample, whose reaction then overshoots the quasi-static one (the peak
  // with it).
  void scaleState(double factor, double rate = 0.0) {
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      nodes_.ux[i] *= factor;
      nodes_.uy[i] *= factor;
    }
    s_.strain *= factor;
    setStretchingVelocities(rate);
    s_.adr_damping = 0.0;
    passForces();
  }

  // v = rate·u / strain: the velocity field of the linear response to a strain
  // growing at `rate`.
  void setStretchingVelocities(double rate) {
    const double v_per_u = s_.strain > 0 ? rate / s_.strain : 0.0;
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      nodes_.vx[i] = v_per_u * nodes_.ux[i];
      nodes_.vy[i] = v_per_u * nodes_.uy[i];
    }
  }

  // With solver.relaxation = "adr", the states held at a fixed strain (relaxing
  // after a cut, the probe, the final hold) are found by adaptive dynamic
  // relaxation; loading, where the path matters, is damped dynamics.
  bool byRelaxation() const { return adr_ && s_.mode != kLoading; }

  // Loading resumes from a state found by relaxation, whose velocities are pseudo
  // velocities: it starts as the linear response to the growing strain.
  void setLoadingVelocities() {
    if (adr_) setStretchingVelocities(loadingRate());
  }

  // ---------------------------------------------------------------- forces, grips, reductions

  BreakCounts forcePass(CommHalo& halo) {
    StepTimers split;
    BreakCounts c;
    {
      const PhaseScope pass(clock_, RunPhase::kForcePass);
      c = overlappedForcePass(layout_, physics_, nodes_, state_, boxes_, halo, &split);
    }
    moveKernelSplit(StepTimers{}, split);
    return c;
  }

  // What the kernel timed inside a force-pass phase (StepTimers, from `before` to
  // `after`) that is not the pass: the halo wait and the Verlet halves.
  void moveKernelSplit(const StepTimers& before, const StepTimers& after) {
    if (!clock_) return;
    clock_->move(RunPhase::kForcePass, RunPhase::kHaloWait, after.halo_wait - before.halo_wait);
    clock_->move(RunPhase::kForcePass, RunPhase::kIntegration, after.integrate - before.integrate);
  }

  // Forces at the current displacements (no time step).
  void passForces() {
    imposeGrips(s_.strain);
    CommHalo halo{comm_, nodes_};
    const BreakCounts c = forcePass(halo);
    ++out_.kernel_passes;
    account(reduceStep(c));
  }

  // Rows (local) in the global top or bottom grip_rows (a middle rank has none).
  bool isGripRow(int ly) const {
    const int gy = sd_.y0 + ly;
    return gy < sample_.grip_rows || gy >= sd_.ny_global - sample_.grip_rows;
  }

  // Grip nodes follow the homogeneous field u_y = strain·(y - H/2): a rigid
  // translation of whole grip layers would over-stretch the bonds that cross the
  // grip's inner edge (by ~ strain·thickness/dx) and break the material there.
  void imposeGrips(double strain) {
    const PhaseScope grips(clock_, RunPhase::kGripsReaction);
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
  // the digits of its reaction-force sum. Returns the global counts; sets the stress.
  BreakCounts reduceStep(BreakCounts c) {
    ExactSum f;
    {
      const PhaseScope grips(clock_, RunPhase::kGripsReaction);
      f = localReaction();
    }
    if (comm_.size() > 1) {
      const PhaseScope reductions(clock_, RunPhase::kReductions);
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
    s_.stress = f.value() / (2.0 * sample_.width) / dc_.sigma_m;
    return c;
  }

  void account(const BreakCounts& c) {
    const std::int64_t n = c.total();
    if (n == 0) return;
    out_.broken += c;
    s_.total_breaks += n;
    const double e = c.releasedEnergy(physics_, layout_.horizon());
    s_.energy_since_relax += e;
    s_.energy_since_cut += e;
    s_.last_break_step = out_.steps;
  }

  void notePeak() {
    if (s_.stress > out_.peak_stress) {
      out_.peak_stress = s_.stress;
      out_.strain_at_peak = s_.strain;
    }
  }

  // The applied strain rate; see kCrossedRateFactor. (Raising it as the sample
  // softens, before the crack has crossed, was tried: the grips' reaction to their
  // own speed, ~ rho·c·v, does not soften, and its spikes exceeded the peak.)
  double loadingRate() const { return scene_.loading.strain_rate * (s_.fast_tail ? kCrossedRateFactor : 1.0); }

  // Secant stiffness of the sample now, relative to the intact one. The damping
  // rate follows the lowest mode of the damaged sample, omega ~ sqrt(stiffness):
  // with a rate fixed to the intact sample's mode, a cracked sample's slow mode
  // would be overdamped and creep to equilibrium (decay rate omega^2/gamma).
  void adaptDamping() {
    if (!(s_.strain > 0.0) || !(s_.stress > 0.0)) return;
    const double secant = s_.stress / s_.strain;
    if (s_.secant0 <= 0.0) s_.secant0 = secant;
    s_.stiffness_ratio = std::clamp(secant / s_.secant0, kMinSecantRatio, 1.0);
    s_.damping = dc_.gamma * std::sqrt(s_.stiffness_ratio);
  }

  // ---------------------------------------------------------------- stability

  // Instability: (1) the first node in global index order (the same node whatever
  // the split, reported identically by every rank) with a non-finite displacement,
  // velocity or force; (2) with viscous dynamics, an energy blow-up: the kinetic
  // energy can never exceed the work the grips have done on the sample (damping
  // and breaking only take energy out), so KE > 2·(work + elastic energy of the
  // grips) + a floor far below any physical energy means the integration itself
  // is adding energy (dt above the stability bound, negative damping). The
  // relaxation's velocities are pseudo velocities: only (1) applies there.
  void checkStability() {
    constexpr std::int64_t none = std::numeric_limits<std::int64_t>::max();
    const std::int64_t bad = comm_.minInt64(firstBadNode());
    InstabilityError::Where w;
    w.step = out_.steps;
    w.grip_work = s_.work;
    if (bad != none || !std::isfinite(s_.stress)) {
      w.kind = "non-finite";
      if (bad == none)
        throw InstabilityError(fmt::format("numerical instability at step {}: the reaction stress is {} {}; {}",
                                           out_.steps, s_.stress * dc_.sigma_m * units_.stress, units_.stress_name,
                                           likelyCause()),
                               w);
      describeNode(bad, w);
      const double length = units_.length, velocity = units_.velocity(), force = units_.force();
      throw InstabilityError(
          fmt::format("numerical instability at step {}: node {} at ({:.6g}, {:.6g}) {} has a non-finite (or > 1e150 "
                      "in solver units) displacement, velocity or force (u = ({:.3g}, {:.3g}) {}, v = ({:.3g}, {:.3g}) "
                      "{}, f = ({:.3g}, {:.3g}) {}); {}",
                      out_.steps, bad, w.x * length, w.y * length, units_.length_name, w.state[0] * length,
                      w.state[1] * length, units_.length_name, w.state[2] * velocity, w.state[3] * velocity,
                      units_.velocity_name, w.state[4] * force, w.state[5] * force, units_.force_name, likelyCause()),
          w);
    }
    if (!byRelaxation()) checkEnergy(w);
  }

  // Global index of this rank's first node with a value beyond 1e150 (rather than
  // only non-finite: a finite but huge velocity would overflow 0.5·m·v²).
  std::int64_t firstBadNode() const {
    auto bad_value = [](double x) { return !(std::abs(x) < 1e150); };
    for (int ly = 0; ly < sd_.ny; ++ly)
      for (int lx = 0; lx < sd_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        if (bad_value(nodes_.ux[i]) || bad_value(nodes_.uy[i]) || bad_value(nodes_.vx[i]) ||
            bad_value(nodes_.vy[i]) || bad_value(nodes_.fx[i]) || bad_value(nodes_.fy[i]))
          return static_cast<std::int64_t>(sd_.globalIndex(i));
      }
    return std::numeric_limits<std::int64_t>::max();
  }

  void checkEnergy(InstabilityError::Where& w) {
    ExactSum ke_sum = kineticEnergy(nodes_, physics_, sd_);
    sumExact(comm_, ke_sum);
    const double ke = ke_sum.value();
    const double scale = dc_.sigma_m * dc_.strain_m * sample_.width * sample_.height;  // ~ elastic energy at sigma_m
    const double u_grips = 0.5 * std::abs(s_.stress * dc_.sigma_m * sample_.width * s_.strain * sample_.height);
    const double bound = 2.0 * (std::max(s_.work, 0.0) + u_grips) + 1e-6 * scale;
    if (ke <= bound) return;
    w.kind = "energy";
    w.kinetic_energy = ke;
    describeNode(fastestNode(), w);
    const double length = units_.length, velocity = units_.velocity(), energy = units_.energy;
    throw InstabilityError(
        fmt::format("numerical instability at step {}: energy blow-up, kinetic energy {:.6g} {} exceeds twice the "
                    "work done by the grips plus their elastic energy ({:.6g} {}); the fastest node is {} at ({:.6g}, "
                    "{:.6g}) {} with v = ({:.3g}, {:.3g}) {}; {}",
                    out_.steps, ke * energy, units_.energy_name, bound * energy, units_.energy_name, w.node,
                    w.x * length, w.y * length, units_.length_name, w.state[2] * velocity, w.state[3] * velocity,
                    units_.velocity_name, likelyCause()),
        w);
  }

  std::string likelyCause() const {
    return fmt::format(
        "likely cause: the time step (dt = {:.6g} {} = {:.4g} dt_crit, solver.dt_factor = {}) or too little damping "
        "(solver.damping = {})",
        out_.dt * units_.time, units_.time_name, out_.dt / out_.dt_crit, scene_.solver.dt_factor,
        scene_.solver.damping);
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

  // ---------------------------------------------------------------- observers

  // SIGINT / SIGTERM (harness/io/stop_signal.hpp) and checkpoints. One collective per
  // check: every rank stops, and checkpoints, at the same step, whichever rank the
  // signal reached or whose clock says a checkpoint is due. Returns true to stop.
  bool pollStopAndCheckpoint() {
    const PhaseScope output(clock_, RunPhase::kOutput);
    const auto now = std::chrono::steady_clock::now();
    const double minutes = scene_.output.checkpoint_minutes;
    const bool due_time = ckpt_hash_ != 0 && minutes > 0 &&
                          std::chrono::duration<double>(now - last_ckpt_time_).count() >= 60.0 * minutes;
    const std::int64_t flags = comm_.maxInt64((stopRequested() ? 1 : 0) | (due_time ? 2 : 0));
    const std::int64_t every = scene_.output.checkpoint_every;
    const bool due_steps = ckpt_hash_ != 0 && every > 0 && out_.steps - s_.last_checkpoint_step >= every;
    const bool stop = flags & 1;
    flushRow();  // this step's row belongs to the history the checkpoint holds
    if (ckpt_hash_ != 0 && (flags != 0 || due_steps)) writeCheckpointNow();
    if (stop) {
      out_.stop_signal = static_cast<int>(comm_.maxInt64(stopSignal()));
      out_.stop_reason =
          fmt::format("stopped by signal {} ({}) before full failure{}", out_.stop_signal,
                      out_.stop_signal == SIGINT ? "SIGINT" : "SIGTERM",
                      ckpt_hash_ != 0 ? "; checkpoint written (perigrain run --restart DIR continues)" : "");
      // After the checkpoint, so that a restarted run's history is the uninterrupted
      // one's; the one row that may repeat the step of the row before it.
      record("stopped");
      flushRow(/*may_repeat_step=*/true);
    }
    return stop;
  }

  void writeCheckpointNow() {
    s_.last_checkpoint_step = out_.steps;
    last_ckpt_time_ = std::chrono::steady_clock::now();
    CheckpointData d = gatherCheckpoint(layout_, nodes_, state_, comm_, ckpt_hash_);
    members([&](const char* key, auto& v) { writeMember(d.solver, key, v); });
    obs_.onCheckpoint(d);
  }

  // Intermediate snapshots as the crack crosses the sample: one each time the
  // crack extent (rightmost damaged node / width, monotone) passes the next of
  // output.snapshots evenly spaced marks; the final state is written by the caller.
  void maybeSnapshot() {
    const int n = scene_.output.snapshots;
    if (s_.snapshots_taken >= n) return;
    const PhaseScope output(clock_, RunPhase::kOutput);
    if (crackExtent() >= static_cast<double>(s_.snapshots_taken + 1) / (n + 1)) {
      ++s_.snapshots_taken;
      obs_.onSnapshot(out_.steps, out_.time, s_.strain, nodes_);
    }
  }

  // See crackSpansWidth: decided on rank 0 from the gathered damage, once the
  // crack's front is at the right edge. Collective.
  bool crackHasCrossed() {
    // n(x) changes only with breaks: between two breaks the answer cannot change.
    if (s_.total_breaks == last_crossing_check_break_) return false;
    last_crossing_check_break_ = s_.total_breaks;
    if (!crackReachesRightEdge(crackExtent(), sd_.nx_global, sd_.ghost)) return false;
    const std::vector<std::uint16_t> damage = gatherOwned(comm_, nodes_.damage);
    std::uint8_t crossed = 0;
    if (comm_.rank() == 0) {
      const int notch_columns = static_cast<int>(std::lround(sample_.notch.length / sd_.dx));
      crossed = crackSpansWidth(damage, sd_.nx_global, sd_.ny_global, notch_columns, sd_.ghost,
                                sample_.grip_rows + sd_.ghost, crackCoreDamage(layout_.horizon()));
    }
    comm_.broadcast(&crossed, 1);
    return crossed != 0;
  }

  // Rightmost damaged column of the global grid (a max over ranks), over the width.
  double crackExtent() {
    return (static_cast<double>(comm_.maxInt64(rightmostDamagedColumn(nodes_, sd_, sample_.grip_rows + sd_.ghost, crackCoreDamage(layout_.horizon())))) + 1.0) / sd_.nx_global;
  }

  // One history row per step, handed on by flushRow() at the end of the step: of
  // two events of one step the more telling is kept, with the state it saw.
  static int eventRank(std::string_view e) {
    constexpr std::string_view order[] = {"", "start", "elastic_jump", "equilibrium", "snapback", "stopped",
                                          "disconnected", "no_stiffness", "final"};
    return static_cast<int>(std::find(std::begin(order), std::end(order), e) - std::begin(order));
  }
  void record(const char* event) {
    if (row_ && row_->step == out_.steps && eventRank(event) <= eventRank(row_->event)) return;
    HistoryRow r;
    r.step = out_.steps;
    r.time = out_.time;
    r.strain = s_.strain;
    r.stress = s_.stress;
    for (int c = 0; c < kBondClassCount; ++c) r.broken[c] = out_.broken.ofClass(static_cast<BondClass>(c));
    r.released_energy = out_.broken.releasedEnergy(physics_, layout_.horizon());
    r.snapbacks = out_.snapbacks;
    r.residual = std::string_view(event) == "equilibrium" ? s_.residual : std::numeric_limits<double>::quiet_NaN();
    r.event = event;
    row_ = r;
  }

  void flushRow(bool may_repeat_step = false) {
    if (!row_) return;
    const PhaseScope output(clock_, RunPhase::kOutput);
    if (row_ && (may_repeat_step || row_->step != last_flushed_step_)) {
      obs_.onHistory(*row_);
      last_flushed_step_ = row_->step;
    }
    row_.reset();
  }

  void progress() {
    const PhaseScope output(clock_, RunPhase::kOutput);
    obs_.onProgress(progressAt(out_.steps, s_.strain, s_.stress, s_.total_breaks, out_.snapbacks, crackExtent(), start_));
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
  // Breaks at the last crackHasCrossed() test (not checkpointed: a restart tests again).
  std::int64_t last_crossing_check_break_ = -1;
  OverlapBoxes boxes_;
  const bool adr_ = scene_.solver.relaxation == "adr";
  AdaptiveRelaxation relaxation_;
  StepTimers timers_;
  PhaseClock* clock_ = nullptr;  // timePhases()
  UnitScales units_;             // reportIn()
  State s_;
  RunOutcome out_;
  std::optional<HistoryRow> row_;
  std::int64_t last_flushed_step_ = -1;
  bool done_ = false, restored_ = false;
  std::uint64_t ckpt_hash_ = 0;  // 0: no checkpoints
  std::chrono::steady_clock::time_point start_, last_ckpt_time_;
};

}  // namespace perigrain
