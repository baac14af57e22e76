// The figures of a run drawn without Python: crack.png and stress_strain.png by the
// built-in plotter (harness/io/plot.hpp), in the form share/perigrain/run/figures.py
// draws them with matplotlib, for a machine without it.
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "harness/io/fields_file.hpp"

namespace perigrain {

// history.csv's strain, stress / sigma_m and event columns.
struct HistorySeries {
  std::vector<double> strain, stress;
  std::vector<std::string> event;
  void add(double e, double s, const std::string& ev) {
    strain.push_back(e);
    stress.push_back(s);
    event.push_back(ev);
  }
};

// The rows of the paper's Fig. 2 form of a snap-back run (indices into the history):
// the loading peaks are the first snap-back trigger after each start of loading (the
// start, an elastic jump or an equilibrium; later triggers of the same relaxation are
// no peaks of the quasi-static response); the ramp is the linear response from the
// origin through the equilibria before the first peak to that peak.
struct StressStrainEnvelope {
  std::vector<std::size_t> ramp, peaks, equilibria;
};
StressStrainEnvelope stressStrainEnvelope(const std::vector<std::string>& events);

// stress_strain.png: the envelope form above (event solver: the line from the origin
// through its "break" rows, the critical states under rising load), every row faint
// behind it.
void drawStressStrainPng(const std::string& png_path, const HistorySeries& h, bool event_solver,
                         const std::string& title);

}  // namespace perigrain
