#include "harness/run/progress_eta.hpp"

#include <algorithm>
#include <cmath>

namespace perigrain {

void RemainingSteps::onRow(const HistoryRow& r) {
  if (r.stress > peak_) {
    peak_ = r.stress;
    peak_step_ = r.step;
    last_rest_after_peak_.reset();
  }
  const bool at_rest = event_ ? (r.event == "break" || r.event == "snapback") : r.event == "equilibrium";
  if (!at_rest) return;
  if (initial_stiffness_ <= 0 && r.strain > 0 && r.stress > 0) initial_stiffness_ = r.stress / r.strain;
  if (r.step > peak_step_ && r.stress < peak_) last_rest_after_peak_ = Rest{r.step, r.stress, r.strain};
}

// Two measures of how far the sample has gone from its peak towards the end, each
// extrapolated linearly in steps from the peak to its value at the end:
// ln(stress / peak) (the end: ln 0.01) and ln(secant stiffness / initial stiffness);
// their geometric mean, times the calibration. Past both ends, at least the steps
// since the last state at rest again.
std::optional<double> RemainingSteps::at(std::int64_t step) const {
  if (!last_rest_after_peak_ || peak_ <= 0) return std::nullopt;
  const Rest& rest = *last_rest_after_peak_;
  const double since_peak = static_cast<double>(rest.step - peak_step_);
  const double since_rest = static_cast<double>(step - rest.step);
  const double stress = std::max(rest.stress, 1e-6 * peak_);
  double log_sum = 0;
  int measures = 0;
  auto extrapolate = [&](double y) {
    if (!(y < 0) || since_peak <= 0) return;
    const double end = std::log(kEndStressFraction);
    const double target = y < end ? 1.25 * y : end;  // beyond the end value already: a quarter more
    const double left = (target - y) / (y / since_peak) - since_rest;
    if (left > 0) {
      log_sum += std::log(left);
      ++measures;
    }
  };
  extrapolate(std::log(stress / peak_));
  if (initial_stiffness_ > 0 && rest.strain > 0) extrapolate(std::log(stress / rest.strain / initial_stiffness_));
  const double estimate = measures > 0 ? kCalibration * std::exp(log_sum / measures) : 0.0;
  return std::max(estimate, since_rest);
}

}  // namespace perigrain
