// How many steps a run has left, from its history: the phase it is in (loading to
// the peak, or failing) and how fast the load it carries at rest has fallen per step
// since the peak. The crack's extent alone says little: the damage reaches the far
// edge long before the last ligament breaks (a third of the default run).
#pragma once
#include <cstdint>
#include <optional>

#include "harness/solvers/run_types.hpp"

namespace perigrain {

class RemainingSteps {
 public:
  // event_solver: every history row is a quasi-static state (one per broken bond);
  // snap-back: only "equilibrium" rows are at rest.
  explicit RemainingSteps(bool event_solver) : event_(event_solver) {}

  void onRow(const HistoryRow& r);

  // Steps left at `step`; nullopt before the load has fallen at rest after its peak
  // (while loading to the peak the end cannot be told from the history).
  std::optional<double> at(std::int64_t step) const;

  // The end of a run: the sample at rest carries this fraction of the peak stress
  // (the snap-back solver's criterion), or its grips are disconnected.
  static constexpr double kEndStressFraction = 0.01;
  // The extrapolations overshoot the end: late in a run the load falls faster than
  // linearly in log scale. With this factor the default scene's estimates are 0.7 to
  // 1.6 times the steps actually left from a quarter to 85% of the run
  // (docs/performance.md, "Progress and ETA"); one scene measured, not a fit.
  static constexpr double kCalibration = 0.7;

 private:
  bool event_;
  double peak_ = 0;
  std::int64_t peak_step_ = 0;
  double initial_stiffness_ = 0;  // stress / strain of the first state at rest
  struct Rest {
    std::int64_t step = 0;
    double stress = 0, strain = 0;
  };
  std::optional<Rest> last_rest_after_peak_;
};

}  // namespace perigrain
