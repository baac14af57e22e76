// Where a run's wall time goes (summary.json "time_split"): exclusive seconds
// per phase, one steady_clock read at each phase change (a few per step, never
// per bond or per node). The clock is an observer: the solver never reads it, it
// is not part of any checkpoint, and a run without one (nullptr) is the same run.
#pragma once
#include <array>
#include <chrono>
#include <string_view>

namespace perigrain {

enum class RunPhase : int {
  kSetup,          // scene, sample, layout, stable time step, outputs opened, solver built
  kForcePass,      // force-and-damage passes (interior and boundary boxes, breaks applied)
  kHaloWait,       // waiting for the halo of the overlapped pass (MPI; zero on one rank)
  kIntegration,    // Verlet halves, or the relaxation's pseudo steps
  kGripsReaction,  // grip displacements imposed, the reaction summed
  kReductions,     // the per-step global reduction (break counts, reaction digits)
  kChecks,         // stability, equilibrium, crack crossing, no-stiffness, final state
  kConnectivity,   // grip-to-grip connectivity (union-find)
  kControl,        // elastic jumps and strain cuts: the stretch scan and the state scaling
  kOutput,         // history rows, progress, snapshots, checkpoints
  kFinish,         // checksum, the final fields, broken bonds, figures
};
inline constexpr int kRunPhaseCount = static_cast<int>(RunPhase::kFinish) + 1;

// The key of each phase in summary.json, in enum order.
inline constexpr std::array<std::string_view, kRunPhaseCount> kRunPhaseNames = {
    "setup",  "force_pass", "halo_wait",    "integration", "grips_reaction", "reductions",
    "checks", "connectivity", "control", "output", "finish"};

class PhaseClock {
 public:
  using Clock = std::chrono::steady_clock;
  static constexpr int kNone = -1;  // between phases: counted in no phase

  explicit PhaseClock(Clock::time_point start = Clock::now()) : since_(start) {}

  // Makes `phase` (or kNone) the running one; returns the one it replaces.
  int enter(int phase) {
    charge(Clock::now());
    const int previous = running_;
    running_ = phase;
    return previous;
  }

  // Time measured inside `from` that belongs to `to` (a split reported by a
  // callee, e.g. StepTimers): moved after `from` has been charged.
  void move(RunPhase from, RunPhase to, double seconds) {
    seconds_[static_cast<int>(from)] -= seconds;
    seconds_[static_cast<int>(to)] += seconds;
  }

  // Charges the running phase up to now (call before reading a split that is
  // still running).
  void settle() { charge(Clock::now()); }

  double seconds(RunPhase p) const { return seconds_[static_cast<int>(p)]; }
  double attributed() const {
    double s = 0.0;
    for (double x : seconds_) s += x;
    return s;
  }

 private:
  void charge(Clock::time_point now) {
    if (running_ != kNone) seconds_[running_] += std::chrono::duration<double>(now - since_).count();
    since_ = now;
  }

  std::array<double, kRunPhaseCount> seconds_{};
  int running_ = kNone;
  Clock::time_point since_;
};

// The phase of a scope; the enclosing one resumes at its end. Nothing without a clock.
class PhaseScope {
 public:
  PhaseScope(PhaseClock* clock, RunPhase phase)
      : clock_(clock), previous_(clock ? clock->enter(static_cast<int>(phase)) : PhaseClock::kNone) {}
  ~PhaseScope() {
    if (clock_) clock_->enter(previous_);
  }
  PhaseScope(const PhaseScope&) = delete;
  PhaseScope& operator=(const PhaseScope&) = delete;

 private:
  PhaseClock* clock_;
  int previous_;
};

}  // namespace perigrain
