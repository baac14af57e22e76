#include "harness/run/run_figures.hpp"

#include "harness/io/plot.hpp"

namespace perigrain {

namespace {
// matplotlib's tab:red, tab:blue, a dark grey and black: the colours figures.py uses.
constexpr Rgb kEnvelopeTone{214, 39, 40}, kRawTone{174, 199, 232}, kRampTone{77, 77, 77}, kRestTone{0, 0, 0};

Series pick(const HistorySeries& h, const std::vector<std::size_t>& rows, Rgb colour, const std::string& label,
            bool markers, bool line, bool from_origin = false) {
  Series s{{}, {}, colour, label, markers, line};
  if (from_origin) {
    s.x.push_back(0.0);
    s.y.push_back(0.0);
  }
  for (std::size_t i : rows) {
    s.x.push_back(h.strain[i]);
    s.y.push_back(h.stress[i]);
  }
  return s;
}
}  // namespace

StressStrainEnvelope stressStrainEnvelope(const std::vector<std::string>& events) {
  StressStrainEnvelope env;
  bool loading = true;
  for (std::size_t i = 0; i < events.size(); ++i) {
    const std::string& e = events[i];
    if (e == "start" || e == "elastic_jump" || e == "equilibrium") loading = true;
    if (e == "equilibrium") env.equilibria.push_back(i);
    if (e == "snapback" && loading) {
      env.peaks.push_back(i);
      loading = false;
    }
  }
  if (!env.peaks.empty()) {
    for (std::size_t i : env.equilibria)
      if (i < env.peaks.front()) env.ramp.push_back(i);
    env.ramp.push_back(env.peaks.front());
  }
  return env;
}

void drawStressStrainPng(const std::string& png_path, const HistorySeries& h, bool event_solver,
                         const std::string& title) {
  std::vector<Series> series;
  if (event_solver) {
    // One row per broken bond: "break" rows are critical states reached by loading (the
    // quasi-static envelope), "snapback" rows the breaks of an avalanche at fixed load.
    std::vector<std::size_t> breaks;
    for (std::size_t i = 0; i < h.event.size(); ++i)
      if (h.event[i] == "break") breaks.push_back(i);
    series.push_back(Series{h.strain, h.stress, kRawTone, "every state (avalanches included)", false, true});
    series.push_back(pick(h, breaks, kEnvelopeTone, "envelope: breaks under rising load", true, true, true));
  } else {
    const StressStrainEnvelope env = stressStrainEnvelope(h.event);
    series.push_back(Series{h.strain, h.stress, kRawTone, "grip reaction (dynamic)", false, true});
    if (!env.peaks.empty()) {
      series.push_back(pick(h, env.ramp, kRampTone, "linear ramp", false, true, true));
      series.push_back(pick(h, env.peaks, kEnvelopeTone, "envelope: loading peaks", true, true));
    }
    if (!env.equilibria.empty())
      series.push_back(pick(h, env.equilibria, kRestTone, "equilibria after relaxation", true, false));
  }
  renderLinePlot(png_path, series, title, "applied strain", "stress / sigma_m");
}

}  // namespace perigrain
