// Scene files: the TOML description of one run (sample geometry, phases, loading,
// solver, output), with --set overrides, validation and a "resolved" dump that
// records every value the run actually used.
//
// Units: lengths are in mean grain diameters, so a scene is resolution-independent
// (nodes_per_diameter alone sets the grid spacing dx = 1 / nodes_per_diameter).
// Elastic moduli and fracture energies are relative: only ratios between phases
// matter for the crack pattern (paper §2: K = sqrt(E G), psi = Kg / Km).
#pragma once
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace perigrain {

// Bad input (file, syntax, type, range, override). The CLI prints what() and exits
// with code 2. what() reads like
//   scene.toml:12:7: sample.grains.phi = 0.95 is out of range: allowed 0 < phi < 0.9
// and for a command-line override
//   --set 'sample.grains.phi=0.95' (column 19): sample.grains.phi = 0.95 is out of ...
struct SceneError : std::runtime_error {
  std::string source;        // file path, or "--set" for a command-line override, or "<default>"
  int line = 0, column = 0;  // 1-based; 0 if unknown (line is always 0 for "--set")
  std::string key;           // dotted key, e.g. "sample.grains.phi"; "" if none applies
  std::string detail;        // what() without the "source:line:column: " prefix

  // context: for source "--set", the override text (shown in what()); else unused.
  SceneError(std::string source, int line, int column, std::string key, std::string detail,
             const std::string& context = {});
};

struct PhaseSpec {
  double E = 1.0;
  double G = 1.0;
  double density = 1.0;
  bool operator==(const PhaseSpec&) const = default;
};

// Explicit inter-phase bond override; an absent value means the mixing rule
// (paper §2: E_ab = min(E_a, E_b), K_ab = (K_a + K_b) / 2).
struct PairSpec {
  std::optional<double> E, G;
  bool operator==(const PairSpec&) const = default;
};

struct Scene {
  struct Grains {
    double phi = 0.5;         // grain area (solid) fraction
    std::uint64_t seed = 1;   // packing generator seed
    std::string packing;      // "" => generate; else an absolute, normalised path to an existing file
    double dispersion = 0.15; // relative spread of the grain radii (avoids crystallisation)
    bool operator==(const Grains&) const = default;
  };
  struct Sample {
    double width = 8.0, height = 8.0;  // in mean grain diameters
    int nodes_per_diameter = 16;       // dx = 1 / nodes_per_diameter (paper: about 50)
    double horizon = 3.0;              // m = h / dx
    double notch_length = 1.0;         // in mean grain diameters, from the left edge, at mid-height
    Grains grains;
    bool operator==(const Sample&) const = default;
  } sample;
  struct Materials {
    // Kg / Km. When set, grain.G holds the derived value psi^2 * Em*Gm / Eg (so that
    // Kg = psi Km); nullopt when the scene gives materials.grain.G explicitly.
    std::optional<double> psi = 0.25;
    // Nondimensional units: Em = 1, lengths in mean grain diameters D, and a
    // matrix fracture energy Gm = 1e-6 Em D, small enough that the critical
    // stretch is a fraction of a percent (a small-strain brittle regime, where the
    // crack pattern depends on psi and phi only, not on this unit).
    PhaseSpec matrix{1.0, 1e-6, 1.0}, grain;
    PairSpec interface;    // matrix-grain bonds
    PairSpec inter_grain;  // bonds between two different grains
    bool operator==(const Materials&) const = default;
  } materials;
  struct Loading {
    // Applied strain per unit time (time unit: D / sqrt(Em / rho_m)). parseScene fills
    // strain_rate, solver.kappa_fraction and solver.damping from solver.accuracy
    // when the scene leaves them out; these initialisers are the settings before
    // the presets, kept for code that builds a Scene directly.
    double strain_rate = 2e-5;
    double max_strain = 0.05;       // the run stops (unfinished) if the applied strain reaches this
    bool elastic_jump = true;       // skip the linear elastic ramp by scaling an equilibrium solution
    bool operator==(const Loading&) const = default;
  } loading;
  struct Solver {
    std::string method = "snapback";  // "snapback" | "event"
    double kappa_fraction = 0.01;     // snap-back energy: crack of this fraction of the width
    double damping = 1.0;             // global viscous damping, as a fraction of the critical damping of the lowest mode
    double relax_fraction = 0.1;      // snap-back: the applied strain is reduced by this fraction
    // Equilibrium: the largest out-of-balance force of a free degree of freedom
    // below this x sigma_m·dx (harness/solvers/snapback/snapback_solver.hpp).
    double equilibrium_tolerance = 1e-3;
    // The dynamics that reach each equilibrium: "viscous" (velocity-Verlet with
    // global viscous damping, the paper's) or "adr" (adaptive dynamic relaxation).
    std::string relaxation = "viscous";
    double dt_factor = 0.7;           // dt = dt_factor * stable dt; > 1 only with force_dt
    bool force_dt = false;
    std::int64_t max_steps = 2000000;
    std::string accuracy = "default";  // "fast" | "default" | "fine": accuracyPresets()
    std::string layout = "stencil";    // "csr" | "stencil" | "mask"
    // solver.method = "event" (harness/solvers/event/event_solver.hpp): PCG tolerance ||K u - f|| / ||f||,
    // preconditioner and operator of the static solves.
    double cg_tolerance = 1e-10;
    std::string event_preconditioner = "cholesky";  // "cholesky" | "ic" | "jacobi"
    std::string event_operator = "assembled";       // "assembled" | "matrix_free"
    bool operator==(const Solver&) const = default;
  } solver;
  // "nondimensional" (default): lengths in mean grain diameters D, E, G, density
  // relative (Em = 1 typical). "SI": E in Pa, G in J/m^2, density in kg/m^3,
  // strain_rate in 1/s, and units.mean_diameter (m) gives D; sample lengths stay
  // in mean diameters. The solver always works nondimensionally (toSolverUnits).
  struct Units {
    std::string system = "nondimensional";
    double mean_diameter = 1.0;
    bool operator==(const Units&) const = default;
  } units;
  struct Output {
    int snapshots = 10;
    int history_every = 50;
    std::int64_t checkpoint_every = 0;  // steps between checkpoints, 0 = off
    double checkpoint_minutes = 10;     // wall minutes between checkpoints, 0 = off
    bool operator==(const Output&) const = default;
  } output;
  std::string source;  // where it came from (file path, "<default>", ...)
  bool operator==(const Scene&) const = default;
};

// Parses and validates a scene. source_name names the text in errors and is the
// directory base for a relative sample.grains.packing ("<...>" names, e.g.
// "<default>", and names without a directory use the cwd). overrides are
// "section.key=value" strings applied on top of the text, later ones winning.
// Throws SceneError for any bad input.
Scene parseScene(std::string_view toml_text, const std::string& source_name,
                 const std::vector<std::string>& overrides = {});
// Reads and parses a file; a missing/unreadable file is a SceneError.
Scene loadScene(const std::string& path, const std::vector<std::string>& overrides = {});
// Parses embeddedDefaultSceneText() under the name "<default>".
Scene defaultScene(const std::vector<std::string>& overrides = {});
std::string_view embeddedDefaultSceneText();
// Every key with its value, all defaults filled in, with a header comment;
// parseScene(resolvedSceneToml(s), ...) == s except for Scene::source.
std::string resolvedSceneToml(const Scene& s);

// solver.accuracy: each preset is the set of solver settings chosen from the
// measured accuracy against cost (docs/accuracy.md Sec. 7) as the
// cheapest point that keeps the peak stress and d within the preset's tolerance
// of the exact quasi-static run. A scene key that is
// given (file or --set) wins over the preset; parseScene applies the preset to
// the keys left out.
struct AccuracyPreset {
  std::string_view name;
  double strain_rate;     // loading.strain_rate in solver units (time unit D / sqrt(Em / rho_m))
  double kappa_fraction;  // solver.kappa_fraction
  double damping;         // solver.damping
  double equilibrium_tolerance;  // solver.equilibrium_tolerance
  // What the preset was chosen to meet, against the exact quasi-static (event
  // solver) run of the default scene (relative peak stress error, |d - d_ref|),
  // and the measured values.
  double peak_tolerance, d_tolerance;
  std::string_view measured;  // one line: measured errors and cost (docs/accuracy.md)
};
// "fast", "default", "fine" in that order.
const std::vector<AccuracyPreset>& accuracyPresets();
// nullptr for an unknown name.
const AccuracyPreset* findAccuracyPreset(std::string_view name);
// What solver.accuracy picked, one line per setting, for --check and summary.json:
// the first line names the preset and its tolerance, then one line per key, e.g.
//   loading.strain_rate = 2e-05 (preset "default")
//   solver.damping = 0.3 (given by the scene; the preset's 1 is overridden)
// solver_units: the scene has been through toSolverUnits (its strain_rate is in
// solver units even where units.system = "SI"); false for a scene as parsed.
std::vector<std::string> accuracyPresetLines(const Scene& scene, bool solver_units = false);

}  // namespace perigrain
