#include "harness/verify/verify_command.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <nlohmann/json.hpp>
#include <numbers>
#include <thread>
#include <tuple>

#include "harness/sample/meshing.hpp"
#include "harness/io/atomic_file.hpp"
#include "harness/io/fields_file.hpp"
#include "harness/io/process.hpp"
#include "harness/sample/packing.hpp"
#include "harness/verify/crack_path.hpp"
#include "harness/verify/driver_run.hpp"
#include "harness/verify/lefm_lattice.hpp"
#include "harness/verify/pareto.hpp"
#include "harness/verify/quasi_static.hpp"
#include "harness/verify/reference.hpp"
#include "harness/verify/verify_elastic.hpp"
#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"
#include "kernel/bond_physics.hpp"

namespace perigrain {

namespace fs = std::filesystem;
using nlohmann::ordered_json;
using namespace perigrain::verify;

namespace {

// One series of a chart, as verify.json's "plots" hold it for share/perigrain/verify/
// figures.py: NaN breaks a line.
struct Series {
  std::vector<double> x, y;
  std::string color;  // "#rrggbb"
  std::string label;
  bool markers = false;
  bool line = true;  // false: markers only
};

// verify --quiet: no progress, no passing checks; failures, errors and the result stay.
bool g_quiet = false;

[[gnu::format(printf, 1, 2)]] void note(const char* format, ...) {
  if (g_quiet) return;
  va_list args;
  va_start(args, format);
  std::vfprintf(stderr, format, args);
  va_end(args);
}

// ---------------------------------------------------------------- checks
struct Check {
  std::string name;
  double measured = 0, reference = 0, tolerance = 0;
  std::string kind;  // "relative": |m-r| <= tol·|r|; "absolute": |m-r| <= tol;
                     // "within": ref <= m <= reference_hi, widened by tol (relative);
                     // "at_least": m >= r - tol; "at_most": m <= r + tol
  double reference_hi = std::numeric_limits<double>::quiet_NaN();
  std::string reference_is, tolerance_why;
  bool pass = false;
};

bool evaluate(Check& c) {
  const double m = c.measured, r = c.reference, t = c.tolerance;
  if (!std::isfinite(m)) return c.pass = false;
  if (c.kind == "relative") c.pass = std::abs(m - r) <= t * std::abs(r);
  else if (c.kind == "absolute") c.pass = std::abs(m - r) <= t;
  else if (c.kind == "within") c.pass = m >= r * (1 - t) && m <= c.reference_hi * (1 + t);
  else if (c.kind == "at_least") c.pass = m >= r - t;
  else if (c.kind == "at_most") c.pass = m <= r + t;
  return c.pass;
}

struct Ctx {
  bool full = false;
  bool reuse = false;  // verify --reuse
  fs::path out;
  fs::path exe;
  std::vector<Check> checks;
  ordered_json series = ordered_json::object();
  ordered_json runs = ordered_json::array();
  std::mutex runs_mutex;  // runDriver may be called from two threads (verify --pareto)
  std::vector<std::string> figures;

  std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
  // The progress of the current mode: its sections (quick, full) or runs (pareto).
  int section = 0, sections = 0, runs_started = 0, runs_total = 0;

  // One line per check: its number, the section it belongs to, the time since the start.
  void add(Check c) {
    evaluate(c);
    if (!g_quiet || !c.pass)
      std::fprintf(stderr, "  check %zu (section %d of %d, %s) %-44s %s  measured %.6g  reference %.6g%s  (%s %.3g)\n",
                   checks.size() + 1, section, sections, elapsedText().c_str(), c.name.c_str(),
                   c.pass ? "PASS" : "FAIL", c.measured, c.reference,
                   std::isfinite(c.reference_hi) ? fmt::format("..{:.6g}", c.reference_hi).c_str() : "",
                   c.kind.c_str(), c.tolerance);
    checks.push_back(std::move(c));
  }
  std::string elapsedText() const {
    const long s = std::lround(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    return s >= 60 ? fmt::format("elapsed {}m{:02d}s", s / 60, s % 60) : fmt::format("elapsed {}s", s);
  }
  // A chart of the run: its data goes into verify.json ("plots") for
  // share/perigrain/verify/figures.py (drawVerifyFigures).
  struct Plot {
    std::string file;
    std::vector<Series> series;
    std::string title, x_label, y_label;
  };
  std::vector<Plot> plots;
  void plot(const std::string& name, std::vector<Series> s, std::string title, std::string x_label,
            std::string y_label) {
    figures.push_back(name);
    plots.push_back({name, std::move(s), std::move(title), std::move(x_label), std::move(y_label)});
  }
};

// matplotlib's tab: colours (blue, red, green, purple, orange, cyan, brown) and a dark grey.
std::string palette(int i) {
  static const char* const c[] = {"#1f77b4", "#d62728", "#2ca02c", "#9467bd",
                                  "#ff7f0e", "#17becf", "#8c564b", "#505050"};
  return c[i % 8];
}

// ---------------------------------------------------------------- driver runs
struct RunResult {
  int exit_code = -1;
  bool full_failure = false;
  double peak = 0, d = 0, released = 0, wall = 0, strain_at_peak = 0, sigma_m = 0, kappa = 0;
  std::int64_t steps = 0, passes = 0, nodes = 0, snapbacks = 0;
  fs::path dir;  // the run's --out directory (fields.h5 for the crack path)
};

// The fields of the run's summary.json into r; false if it wrote none (or one
// that does not parse).
bool readRunSummary(const fs::path& dir, RunResult& r) {
  std::ifstream in(dir / "summary.json");
  if (!in) return false;
  const auto j = nlohmann::json::parse(in, nullptr, false);
  if (j.is_discarded()) return false;
  r.full_failure = j.value("full_failure", false);
  r.peak = j.value("peak_stress_over_sigma_m", 0.0);
  r.d = j.value("grain_damage_d", 0.0);
  r.released = j.value("released_energy", 0.0);
  r.strain_at_peak = j.value("strain_at_peak", 0.0);
  r.sigma_m = j.value("sigma_m", 0.0);
  r.kappa = j.value("kappa", 0.0);
  r.steps = j.value("steps", std::int64_t{0});
  r.passes = j.value("kernel_passes", std::int64_t{0});
  r.nodes = j.value("nodes", std::int64_t{0});
  r.snapbacks = j.value("snapbacks", std::int64_t{0});
  r.wall = j.value("wall_seconds", r.wall);
  return true;
}

// The run's entry in verify.json's "runs".
ordered_json runRecord(const std::string& name, const std::vector<std::string>& sets, const std::string& layout,
                       bool reused, const RunResult& r) {
  ordered_json jr;
  jr["name"] = name;
  jr["sets"] = sets;
  jr["layout"] = layout.empty() ? "stencil" : layout;
  jr["exit_code"] = r.exit_code;
  jr["reused"] = reused;
  jr["peak_stress_over_sigma_m"] = r.peak;
  jr["grain_damage_d"] = r.d;
  jr["released_energy"] = r.released;
  jr["steps"] = r.steps;
  jr["kernel_passes"] = r.passes;
  jr["nodes"] = r.nodes;
  jr["snapbacks"] = r.snapbacks;
  jr["wall_seconds"] = r.wall;
  return jr;
}

// `perigrain run` as a subprocess (the driver as users run it), one thread so that
// wall times compare; reads its summary.json.
RunResult runDriver(Ctx& ctx, const std::string& name, const std::vector<std::string>& sets,
                    const std::string& layout = "") {
  const fs::path dir = ctx.out / "runs" / name;
  // --reuse: a finished run of the same resolved scene is the same physics
  // (bit-identical, deterministic): read its summary instead of running it again.
  const bool reused = ctx.reuse && finishedWithScene(dir, sets, layout);
  RunResult r;
  r.dir = dir;
  const auto t0 = std::chrono::steady_clock::now();
  r.exit_code =
      reused ? 0 : runDriverProcess(ctx.exe.string(), dir, sets, ctx.out / "runs" / (name + ".log"), layout);
  r.wall = secondsSince(t0);
  // A reused run's exit code is the one the driver gave: 4 when it stopped unfinished.
  if (readRunSummary(dir, r) && reused) r.exit_code = r.full_failure ? 0 : 4;
  const std::lock_guard<std::mutex> lock(ctx.runs_mutex);
  ctx.runs.push_back(runRecord(name, sets, layout, reused, r));
  ++ctx.runs_started;
  const std::string of = ctx.runs_total > 0 ? fmt::format(" {} of {}", ctx.runs_started, ctx.runs_total) : "";
  note("    run%s %-28s exit %d  peak %.4f  d %.4f  steps %lld  %.1f s, %s\n", of.c_str(), name.c_str(), r.exit_code,
       r.peak, r.d, static_cast<long long>(r.steps), r.wall, ctx.elapsedText().c_str());
  return r;
}

// The solver settings of sections 2-6, pinned: they were measured at the
// defaults before the solver.accuracy presets (rate 2e-5, kappa_fraction 0.01,
// damping 1), and a later --set (a sweep's own value) still wins over these.
const std::vector<std::string> kSettingsBeforePresets = {"loading.strain_rate=2e-5", "solver.kappa_fraction=0.01",
                                                         "solver.damping=1"};

// The Pareto front of (cost, err): the points no cheaper point beats, by increasing cost.
void paretoFront(const std::vector<double>& cost, const std::vector<double>& err, std::vector<double>& fx,
                 std::vector<double>& fy) {
  std::vector<std::size_t> order(cost.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](auto a, auto b) { return cost[a] < cost[b]; });
  double best = 1e9;
  for (auto i : order)
    if (err[i] < best) {
      best = err[i];
      fx.push_back(cost[i]);
      fy.push_back(err[i]);
    }
}

// A homogeneous sample through the driver: grains identical to the matrix
// (Eg = Em, psi = 1 gives Gg = Gm, the interface rule then gives the same E and K).
std::vector<std::string> homogeneousSets(double w, double h, int npd, double m, double a) {
  return {kSettingsBeforePresets[0], kSettingsBeforePresets[1], kSettingsBeforePresets[2],
          fmt::format("sample.width={}", w),         fmt::format("sample.height={}", h),
          fmt::format("sample.nodes_per_diameter={}", npd), fmt::format("sample.horizon={}", m),
          fmt::format("sample.notch_length={}", a),  "materials.psi=1",
          "materials.grain.E=1",                      "sample.grains.phi=0.05",
          "output.snapshots=0"};
}

// The applied strain of the linear static solves (they are linear: any small value).
constexpr double kProbeStrain = 1e-6;
// The grid spacing of the static cells: 16 nodes per unit length.
constexpr double kCellDx = 1.0 / 16;

// An nx x ny cell of one isotropic phase (grains with the matrix's properties).
CellSpec homogeneousCell(int nx, int ny, double dx, double young = 1.0) {
  CellSpec s;
  s.nx = nx;
  s.ny = ny;
  s.dx = dx;
  s.materials.matrix = {young, 1.0, 1.0};
  s.materials.grain = s.materials.matrix;
  return s;
}

// ---------------------------------------------------------------- 1. elasticity
// Uniaxial stress along x in a plate periodic in x (no grips: the load is the
// macroscopic strain carried by the periodic images) with free surfaces at y = 0, H.
struct PlateResult {
  double e_eff, nu_eff;
  int iterations;
};
PlateResult plate(int nx, int ny, double m) {
  CellSpec s = homogeneousCell(nx, ny, kCellDx);
  s.m = m;
  s.periodic_x = true;
  const double e = kProbeStrain;
  const ElasticResult r = solveElastic(s, e, 0.0);
  return {r.sxx / e, -r.eyy_measured / e, r.cg_iterations};
}

// Bulk (periodic in x and y): sigma/strain = the lattice sums exactly.
void checkBulkModuli(Ctx& ctx, const CubicModuli& lat, double E) {
  CellSpec s = homogeneousCell(16, 16, kCellDx, E);
  s.periodic_x = s.periodic_y = true;
  const double e = kProbeStrain;
  const ElasticResult r = solveElastic(s, e, 0.0);
  const std::string why =
      "affine strain 1e-6 is the exact equilibrium of the periodic lattice; the virial uses deformed bond "
      "vectors, so the stress carries O(strain) = 1e-6 geometric terms: 1e-5 leaves room for them only";
  ctx.add({"elastic.bulk_C11_m3", r.sxx / e, lat.c11, 1e-5, "relative", NAN,
           "C11 = (c/2) sum V |xi| nx^4 over the m = 3 family (exact lattice sum)", why});
  ctx.add({"elastic.bulk_C12_m3", r.syy / e, lat.c12, 1e-5, "relative", NAN,
           "C12 = (c/2) sum V |xi| nx^2 ny^2 (exact lattice sum)", why});
}

// Plates of growing width at m = 3, relative to the lattice's E_x and nu_x.
struct WidthSweep {
  std::vector<int> rows;
  std::vector<double> h_over_H, e_rel, nu_rel;
};

WidthSweep sweepPlateWidths(bool full, const CubicModuli& lat) {
  WidthSweep w;
  w.rows = full ? std::vector<int>{8, 12, 16, 24, 32, 48, 64, 96, 128} : std::vector<int>{8, 12, 16, 24, 32, 48, 64};
  const int nx = 8;  // periodic direction: any length >= 2h+1 gives the same answer
  for (int ny : w.rows) {
    const PlateResult p = plate(nx, ny, 3.0);
    w.h_over_H.push_back(3.0 / ny);
    w.e_rel.push_back(p.e_eff / lat.youngAxial());
    w.nu_rel.push_back(p.nu_eff / lat.poissonAxial());
  }
  return w;
}

// The free surfaces lose bonds within h of the edge, so E_eff(H) = E_x (1 - 2 delta / H)
// once H >> h; the two widest plates extrapolate to 1/H -> 0. Returns delta (in h).
double checkPlateWidths(Ctx& ctx, const WidthSweep& w, const CubicModuli& lat) {
  const std::size_t n = w.rows.size();
  const std::vector<double>& inv_h = w.h_over_H;
  auto extrapolate = [&](const std::vector<double>& v) {
    const double x1 = inv_h[n - 2], x2 = inv_h[n - 1];
    return v[n - 1] - (v[n - 2] - v[n - 1]) / (x1 - x2) * x2;
  };
  const double e_inf = extrapolate(w.e_rel) * lat.youngAxial(), nu_inf = extrapolate(w.nu_rel) * lat.poissonAxial();
  ctx.add({"elastic.plate_Ex_extrapolated_m3", e_inf, lat.youngAxial(), 2e-3, "relative", NAN,
           "E_x = C11 - C12^2/C11 of the m = 3 lattice (uniaxial stress along a grid axis, sigma_yy = 0)",
           "linear extrapolation in 1/H from the two widest plates; the surface layers stop interacting once H >> "
           "h, so what is left is O(1/H^2) ~ (h/H)^2 x the surface loss: < 0.1% here; 0.2% allows for it"});
  ctx.add({"elastic.plate_nu_extrapolated_m3", nu_inf, lat.poissonAxial(), 5e-3, "relative", NAN,
           "nu_x = C12/C11 of the m = 3 lattice",
           "same extrapolation; the lateral strain is read from the mean top/bottom row displacements over "
           "(ny-1)dx, an O(dx/H) definition error that the extrapolation removes to O((h/H)^2)"});
  // Surface effect: the stiffness lost, as a depth delta = (1 - E_eff/E_x)·H/2 per free edge.
  const double delta_a = (1 - w.e_rel[n - 1]) / inv_h[n - 1] / 2, delta_b = (1 - w.e_rel[n - 3]) / inv_h[n - 3] / 2;
  ctx.add({"elastic.surface_loss_depth_consistency", delta_a, delta_b, 0.05, "relative", NAN,
           fmt::format("the depth (in h) of stiffness lost at each free surface, from H = {} rows vs H = {} rows",
                       w.rows[n - 1], w.rows[n - 3]),
           "a surface effect is a fixed loss per edge: the two widths must give the same depth; 5% allows the "
           "O(h/H) interaction of the two surface layers at the narrower width"});
  return delta_a;
}

// Lattice against continuum (Eq. 4 calibrates c to the continuum integral).
void checkLatticeVsContinuum(Ctx& ctx, const CubicModuli& lat, const CubicModuli& con) {
  ctx.add({"elastic.lattice_vs_continuum_Ex_m3", lat.youngAxial(), con.youngAxial(), 0.10, "relative", NAN,
           "continuum bond-based PD, plane stress: E (Eq. 4 calibration), nu = 1/3",
           "the discrete m = 3 sum differs from the integral by a few % (the cubic grid, the |xi| <= m cut); > 10% "
           "would mean c (Eq. 4) or the horizon family is wrong"});
  ctx.add({"elastic.lattice_vs_continuum_nu_m3", lat.poissonAxial(), 1.0 / 3.0, 0.10, "relative", NAN,
           "continuum bond-based PD in 2D: nu = 1/3", "as above"});
}

// Against m: the discrete family approaches the continuum, and a plate 16h wide
// (extrapolation skipped: its ratio to E is reported).
struct HorizonSweep {
  std::vector<double> m, lattice_ex, lattice_nu, anisotropy, plate_e;
};

HorizonSweep sweepHorizon(bool full, double E) {
  HorizonSweep h;
  h.m = full ? std::vector<double>{2, 2.5, 3, 3.5, 4, 5, 6} : std::vector<double>{2, 3, 4};
  for (double m : h.m) {
    const CubicModuli L = squareLatticeModuli(m, E);
    h.lattice_ex.push_back(L.youngAxial() / E);
    h.lattice_nu.push_back(L.poissonAxial() * 3.0);
    h.anisotropy.push_back(L.anisotropy());
    const int rows = static_cast<int>(std::lround(16 * m)), cols = 2 * static_cast<int>(std::ceil(m)) + 2;
    h.plate_e.push_back(plate(cols, rows, m).e_eff / E);
  }
  return h;
}

ordered_json elasticitySeries(const WidthSweep& w, const HorizonSweep& h, const CubicModuli& lat,
                              const CubicModuli& con, double E, double surface_depth) {
  ordered_json s;
  s["h_over_H"] = w.h_over_H;
  s["E_eff_over_Ex"] = w.e_rel;
  s["nu_eff_over_nux"] = w.nu_rel;
  s["rows"] = w.rows;
  s["lattice_m3"] = {{"C11", lat.c11}, {"C12", lat.c12}, {"C66", lat.c66}, {"E_x", lat.youngAxial()},
                     {"nu_x", lat.poissonAxial()}, {"anisotropy_2C66_over_C11_minus_C12", lat.anisotropy()}};
  s["continuum"] = {{"C11", con.c11}, {"C12", con.c12}, {"C66", con.c66}, {"E", E}, {"nu", 1.0 / 3.0}};
  s["surface_loss_depth_over_h"] = surface_depth;
  s["m"] = h.m;
  s["lattice_Ex_over_E"] = h.lattice_ex;
  s["lattice_nu_over_third"] = h.lattice_nu;
  s["lattice_anisotropy"] = h.anisotropy;
  s["plate_16h_E_eff_over_E"] = h.plate_e;
  return s;
}

void plotElasticity(Ctx& ctx, const WidthSweep& w, const HorizonSweep& h) {
  ctx.plot("accuracy_elastic_width.png",
                 {{w.h_over_H, w.e_rel, palette(0), "E_eff / E_x (lattice)", true},
                  {w.h_over_H, w.nu_rel, palette(1), "nu_eff / nu_x (lattice)", true}},
                 "Plate under uniaxial stress (periodic in x, free edges), m = 3", "h / H (horizon over plate width)",
                 "measured / exact lattice value");
  ctx.plot("accuracy_elastic_m.png",
                 {{h.m, h.lattice_ex, palette(0), "lattice E_x / E", true},
                  {h.m, h.lattice_nu, palette(1), "lattice nu_x / (1/3)", true},
                  {h.m, h.anisotropy, palette(2), "anisotropy 2 C66/(C11-C12)", true},
                  {h.m, h.plate_e, palette(3), "plate 16h wide: E_eff / E", true}},
                 "Square-lattice moduli against the horizon m (continuum = 1)", "m = h/dx", "ratio");
}

void checkElasticity(Ctx& ctx) {
  note("1. elasticity\n");
  const double E = 1.0;
  const CubicModuli lat = squareLatticeModuli(3.0, E), con = continuumModuli(E);
  checkBulkModuli(ctx, lat, E);
  const WidthSweep widths = sweepPlateWidths(ctx.full, lat);
  const double surface_depth = checkPlateWidths(ctx, widths, lat);
  checkLatticeVsContinuum(ctx, lat, con);
  const HorizonSweep horizons = sweepHorizon(ctx.full, E);
  ctx.series["elasticity"] = elasticitySeries(widths, horizons, lat, con, E, surface_depth);
  plotElasticity(ctx, widths, horizons);
}

// ---------------------------------------------------------------- 2. fracture energy
void checkFractureEnergy(Ctx& ctx, double& g_row_out) {
  note("2. fracture energy\n");
  const double row = lineFractureEnergyFactor(3.0, 0, 1), diag = lineFractureEnergyFactor(3.0, 1, 1);
  g_row_out = row;
  const std::string why =
      "integer break counts times (1/2)k s0^2|xi| against the same count done analytically: only rounding of "
      "the released-energy sum (1e-12) separates them";
  ctx.add({"fracture.separation_row_m3", separationEnergyFactor(32, 3.0, false), row, 1e-9, "relative", NAN,
           "G_line/G = (1/m^4) sum_o |o| |o.n|, n = (0,1): the bonds crossing a grid row (lattice count)", why});
  ctx.add({"fracture.separation_45deg_m3", separationEnergyFactor(32, 3.0, true), diag, 1e-9, "relative", NAN,
           "G_line/G with n = (1,-1)/sqrt2: the bonds crossing a 45-degree line (lattice count)", why});
  ctx.add({"fracture.row_line_vs_G_m3", row, 1.0, 0.10, "relative", NAN,
           "continuum: the Eq. 6 integral gives exactly G per unit crack length",
           "the discrete count differs from the integral by the same few % as the moduli; > 10% would mean s0 "
           "(Eq. 6) is inconsistent with the horizon family"});
  std::vector<double> ms = {2, 2.5, 3, 3.5, 4, 5, 6}, fr, fd;
  for (double m : ms) {
    fr.push_back(lineFractureEnergyFactor(m, 0, 1));
    fd.push_back(lineFractureEnergyFactor(m, 1, 1));
  }
  ctx.series["fracture_energy"] = {{"m", ms}, {"row_over_G", fr}, {"diag45_over_G", fd}};
  ctx.plot("accuracy_fracture_energy_m.png",
                 {{ms, fr, palette(0), "crack along a grid row", true},
                  {ms, fd, palette(1), "crack at 45 degrees", true},
                  {ms, std::vector<double>(ms.size(), 1.0), palette(7), "continuum G", false}},
                 "Energy per unit crack length of a straight cut / G", "m = h/dx", "G_line / G");
}

// ---------------------------------------------------------------- 3. LEFM
struct LefmPrediction {
  double sigma_c_over_sigma_m;  // from the compliance of this very lattice and grips
  double f_clamped;             // equivalent geometry factor of the clamped grips
};
// Irwin–Kies on the lattice itself: U(a) at fixed grip strain e from static
// solves with the driver's boundary conditions (u_y = e(y - H/2) on ceil(m) rows
// at each end, u_x free), G(a) = -dU/da by a central difference over +-2dx,
// then sigma_c = sigma(a)·sqrt(G_c/G(a)) with G_c = G_line (the energy that the
// lattice actually needs per unit length of a row crack).
LefmPrediction lefmPrediction(double w, double h, int npd, double m, double a, double g_line_factor) {
  const double dx = 1.0 / npd;
  CellSpec s = homogeneousCell(static_cast<int>(std::lround(w / dx)), static_cast<int>(std::lround(h / dx)), dx);
  s.m = m;
  s.grip_rows = static_cast<int>(std::ceil(m));
  const double e = kProbeStrain, notch_y = std::round(0.5 * s.ny) * dx;
  auto energyAt = [&](double len, double* stress) {
    CellSpec c = s;
    c.notch = Notch{len, notch_y};
    const ElasticResult r = solveElastic(c, 0.0, e, 1e-9);
    if (stress) *stress = r.grip_force / (s.nx * dx);
    // U = work of the grips = (1/2) sum F·u over grip nodes; for the linear
    // system equal to (1/2) sigma W x (mean grip displacement difference).
    return r.energy;
  };
  double sigma = 0;
  energyAt(a, &sigma);
  const double da = 2 * dx;
  const double up = energyAt(a + da, nullptr), um = energyAt(a - da, nullptr);
  const double g = -(up - um) / (2 * da);
  if (std::getenv("PERIGRAIN_VERIFY_DEBUG"))
    note("lefm a=%g sigma=%.6g U+=%.10g U-=%.10g G=%.6g\n", a, sigma, up, um, g);
  const double gm = 1.0, em = 1.0;
  const double s0 = criticalStretch(em, 1.0, m * dx);  // G = 1 here; only ratios enter
  const double gc = g_line_factor * gm;
  const double sigma_c = sigma * std::sqrt(gc / g);
  const CubicModuli L = squareLatticeModuli(m, em);
  const double sigma_m = L.youngAxial() * s0;
  // Equivalent F: K = sqrt(E_x G_c) = F sigma_c sqrt(pi a).
  const double f = std::sqrt(L.youngAxial() * gc) / (sigma_c * std::sqrt(std::numbers::pi * a));
  return {sigma_c / sigma_m, f};
}


// The SENT sample of sections 3 and 5b: W = H = 4 mean diameters, m = 3.
constexpr double kSentSize = 4, kSentHorizon = 3;
// The matrix fracture energy that the LEFM references of the SENT runs take.
constexpr double kSentMatrixG = 1e-6;
// The notch depth of the convergence and snap-back sweeps.
constexpr double kSentSweepNotch = 0.3;

// The homogeneous SENT scene; --full loads it at the converged rate (see snapback_sent).
std::vector<std::string> sentSets(const Ctx& ctx, int npd, double m, double a) {
  auto sets = homogeneousSets(kSentSize, kSentSize, npd, m, a);
  if (ctx.full) sets.push_back("loading.strain_rate=5e-6");
  return sets;
}

// Peak stress over notch depth a/W: measured, LEFM on the clamped lattice, LEFM with Tada's F.
struct NotchSweep {
  std::vector<double> a_over_w, measured, predicted, tada, f_clamped;
};

// sigma_c / sigma_m of Tada's pin-loaded SENT (notch a = x W) with K_c = sqrt(E_x G_line G_m).
double tadaPeak(double x, double a, int npd, double g_row) {
  const CubicModuli L = squareLatticeModuli(kSentHorizon, 1.0);
  const double sigma_m = L.youngAxial() * criticalStretch(1.0, kSentMatrixG, kSentHorizon / npd);
  const double k_c = std::sqrt(L.youngAxial() * g_row * kSentMatrixG);
  return k_c / (tadaSentF(x) * std::sqrt(std::numbers::pi * a)) / sigma_m;
}

void checkNotchRun(Ctx& ctx, double x, const RunResult& r, const LefmPrediction& p) {
  // Energy balance: the first increment of crack must be paid at least G_line
  // per unit length, so the measured peak cannot lie below the LEFM stress with
  // G_c = G_line (3%: the snap-back's discrete load steps and the +-2dx
  // difference of U(a)).
  ctx.add({fmt::format("lefm.sent_energy_balance_aW{:.1f}", x), r.peak / p.sigma_c_over_sigma_m, 1.0, 0.03,
           "at_least", NAN,
           "LEFM: sigma_c = sigma(a) sqrt(G_line/G(a)), G(a) = -dU/da at fixed grips from static solves of the same "
           "lattice with the driver's frictionless clamped grips (Irwin-Kies); measured / LEFM >= 1",
           "Griffith's energy balance is a necessary condition for growth; 3% for the discrete load steps and "
           "the finite difference of U(a)"});
  if (r.exit_code != 0)
    ctx.add({fmt::format("lefm.sent_run_aW{:.1f}_full_failure", x), static_cast<double>(r.exit_code), 0, 0,
             "absolute", NAN, "exit code 0 (full failure)", "the run must finish"});
}

// Fracture energy of the propagating crack (item 2): released energy per length of ligament.
void checkPropagatingCrack(Ctx& ctx, const RunResult& r, double ligament, double g_row) {
  const double per_length = r.released / ligament / kSentMatrixG;
  ctx.add({"fracture.propagating_row_crack_sent_aW0.3", per_length, g_row, 0.30, "at_most", NAN,
           "G_line of a grid row (the least a straight crack can dissipate); measured: the driver's released "
           "energy (broken bonds x (1/2)k s0^2|xi|) over the ligament W - a",
           "a real crack is rough and breaks extra bonds, so it dissipates more than the straight-cut minimum; "
           "more than 30% above means diffuse damage rather than one crack (at_most: G_line + 0.30 G)"});
  ctx.add({"fracture.propagating_row_crack_at_least_line", per_length, g_row, 0.02, "at_least", NAN,
           "a crack that separates the sample must cut at least the bonds of one straight line",
           "the ligament is W - a only to within the notch-tip geometry: 2%"});
}

NotchSweep sweepNotchDepths(Ctx& ctx, int npd, double g_row) {
  NotchSweep s;
  s.a_over_w = {0.1, 0.2, 0.3, 0.4, 0.5};
  for (double x : s.a_over_w) {
    const double a = x * kSentSize;
    const RunResult r = runDriver(ctx, fmt::format("sent_aW{:.1f}_npd{}", x, npd), sentSets(ctx, npd, kSentHorizon, a));
    const LefmPrediction p = lefmPrediction(kSentSize, kSentSize, npd, kSentHorizon, a, g_row);
    s.measured.push_back(r.peak);
    s.predicted.push_back(p.sigma_c_over_sigma_m);
    s.f_clamped.push_back(p.f_clamped);
    s.tada.push_back(tadaPeak(x, a, npd, g_row));
    checkNotchRun(ctx, x, r, p);
    if (std::abs(x - kSentSweepNotch) < 1e-9) checkPropagatingCrack(ctx, r, kSentSize - a, g_row);
  }
  return s;
}

// LEFM's dependence on a (with the clamped-grip F): PD initiates at
// K_init = C sqrt(E G_line) with C independent of a once a >> h (the tip field
// is K-dominated outside a zone of size ~h): measured/LEFM must be the same
// constant for every a/W >= 0.2 (a >= 8 dx). Returns that constant C.
double checkNotchShape(Ctx& ctx, const NotchSweep& s) {
  const auto& ratios = s.a_over_w;
  double mean = 0;
  int cnt = 0;
  for (std::size_t i = 0; i < ratios.size(); ++i)
    if (ratios[i] >= 0.2 - 1e-9) mean += s.measured[i] / s.predicted[i], ++cnt;
  mean /= cnt;
  for (std::size_t i = 0; i < ratios.size(); ++i)
    if (ratios[i] >= 0.2 - 1e-9)
      ctx.add({fmt::format("lefm.sent_shape_aW{:.1f}", ratios[i]), s.measured[i] / s.predicted[i], mean, 0.06,
               "relative", NAN, "the mean of measured/LEFM over a/W = 0.2..0.5 (the initiation constant C; ~1.3 measured)",
               "LEFM fixes how sigma_c falls with a; a and the ligament are 8-30 dx here, so the K-field covers the "
               "tip only to O(h/a) ~ 5%: 6%"});
  return mean;
}

ordered_json lefmSeries(const NotchSweep& s, int npd) {
  std::vector<double> f_tada;
  for (double x : s.a_over_w) f_tada.push_back(tadaSentF(x));
  return {{"a_over_W", s.a_over_w},     {"measured_peak", s.measured}, {"compliance_prediction", s.predicted},
          {"tada_pin_loaded", s.tada},  {"F_clamped_equivalent", s.f_clamped},
          {"F_tada", f_tada},           {"npd", npd}, {"W", kSentSize}, {"H", kSentSize}, {"m", kSentHorizon}};
}

// PD peak / LEFM - 1 of the a/W = 0.3 SENT at npd nodes/D and horizon m.
double sentPeakError(Ctx& ctx, const std::string& name, int npd, double m, double g_line) {
  const double a = kSentSweepNotch * kSentSize;
  const RunResult r = runDriver(ctx, name, sentSets(ctx, npd, m, a));
  const LefmPrediction lp = lefmPrediction(kSentSize, kSentSize, npd, m, a, g_line);
  return r.peak / lp.sigma_c_over_sigma_m - 1;
}

// Convergence in dx at fixed m and (--full) in m at fixed h (a/W = 0.3).
void checkLefmConvergence(Ctx& ctx, double g_row) {
  std::vector<int> npds = ctx.full ? std::vector<int>{8, 12, 16, 24} : std::vector<int>{8, 12};
  std::vector<double> dxs, err_dx;
  for (int p : npds) {
    err_dx.push_back(sentPeakError(ctx, fmt::format("sent_conv_dx_npd{}", p), p, kSentHorizon, g_row));
    dxs.push_back(1.0 / p);
  }
  ordered_json conv = {{"dx", dxs}, {"rel_error_dx", err_dx}};
  std::vector<Series> cs = {{dxs, err_dx, palette(0), "dx at m = 3", true}};
  if (ctx.full) {
    // m at fixed h = 3/16: npd = 16 m / 3
    std::vector<double> mm = {2, 3, 4}, hs, err_m;
    for (double mv : mm) {
      const int p = static_cast<int>(std::lround(16 * mv / 3));
      err_m.push_back(
          sentPeakError(ctx, fmt::format("sent_conv_m{}_npd{}", mv, p), p, mv, lineFractureEnergyFactor(mv, 0, 1)));
      hs.push_back(1.0 / p);
    }
    conv["m_at_fixed_h"] = mm;
    conv["dx_at_fixed_h"] = hs;
    conv["rel_error_m"] = err_m;
    cs.push_back({hs, err_m, palette(1), "m = 2..5 at h = 3/16 (x = dx)", true});
  }
  ctx.series["lefm_convergence"] = conv;
  ctx.plot("accuracy_lefm_convergence.png", cs, "SENT a/W = 0.3: PD peak / LEFM - 1", "dx (mean diameters)",
                 "relative error");
  ctx.add({"lefm.convergence_dx_constant_C", 1 + err_dx.back(), 1 + err_dx.front(), 0.05, "relative", NAN,
           fmt::format("measured/LEFM at the coarsest grid (nodes/D = {}); measured at the finest ({})", npds.front(),
                       npds.back()),
           "at fixed m, C = K_init/sqrt(E G_line) depends on m only (dimensional analysis: h is the only length at "
           "the tip): it must not move with dx by more than the 5% of the discrete crack advance"});
}

void checkLefmPinned(Ctx& ctx);

void checkLefm(Ctx& ctx, double g_row) {
  note("3. LEFM (single-edge-notched tension)\n");
  const int npd = ctx.full ? 16 : 12;
  const NotchSweep s = sweepNotchDepths(ctx, npd, g_row);
  ctx.series["lefm_initiation_constant_C"] = checkNotchShape(ctx, s);
  ctx.series["lefm"] = lefmSeries(s, npd);
  ctx.plot("accuracy_lefm.png",
                 {{s.a_over_w, s.measured, palette(0), "PD peak stress (perigrain run)", true},
                  {s.a_over_w, s.predicted, palette(1), "LEFM, compliance of the clamped lattice", true},
                  {s.a_over_w, s.tada, palette(2), "LEFM, Tada F (pin-loaded)", true}},
                 fmt::format("SENT, W = H = {}, {} nodes/D, m = 3", kSentSize, npd), "a / W", "sigma_c / sigma_m");
  checkLefmConvergence(ctx, g_row);
  checkLefmPinned(ctx);
}

// ---------------------------------------------------------------- 3b. LEFM, pin-loaded SENT
// The driver's grips clamp the ends against rotation, so its SENT runs cannot
// be held against Tada's F (free rotation). These cases are static lattice
// solves instead (lefm_lattice.hpp): a strip H = 3W under uniform end traction,
// the driver's line-cut notch at mid-height, sequentially linear breaking.
// Units dx = 1, E = G = 1 (m = 3); K_c = sqrt(E' G_line), E' the anisotropic
// plane modulus of the cubic lattice (G = K^2/E' for a crack along a grid axis).
struct PinSentPoint {
  double a_over_w = 0;
  int a = 0, nx = 0, ny = 0;
  double f_lattice = 0;          // Irwin-Kies on the strip: sqrt(E' G(a))/(sigma sqrt(pi a))
  double first_over_tada = 0;    // first break / (K_c / (F sqrt(pi a)))
  double peak_over_tada = 0;     // peak of the break sequence / the same
  double first_over_kfield = 0;  // first break x F sqrt(pi a) / K of the first break in the K-field cell
  int peak_event = 0, events = 0;
  double peak_x = 0;             // where the peak's bond lies, ahead of the notch tip (dx)
  bool peak_capped = false;      // the sequence hit kPinMaxEvents with the load still rising
};

constexpr double kPinHeightOverWidth = 3.0;
// The break sequence stops once the load factor falls below 0.8 of the peak
// (growth at falling load: past the peak under load control) or after 60
// events (~3 dx of growth: a line of the m = 3 family is crossed by 18 bonds
// per dx); a peak at the last event is marked capped (the load still rising).
constexpr int kPinMaxEvents = 60;

PinSentPoint pinSent(int a, double a_over_w, double k_c, double k_first_field) {
  SentTractionSpec s;
  s.notch = a;
  s.nx = static_cast<int>(std::lround(a / a_over_w));
  s.ny = 2 * static_cast<int>(std::lround(kPinHeightOverWidth * s.nx / 2));
  s.m = kSentHorizon;
  s.max_events = kPinMaxEvents;
  const LatticeFracture r = sentUniformTraction(s);
  // Irwin-Kies at fixed load: G = dU/da, U = (1/2) f·u at unit traction, +-2 dx.
  auto energyAt = [&](int n) {
    SentTractionSpec t = s;
    t.notch = n;
    t.max_events = 0;
    return sentUniformTraction(t).energy;
  };
  const double g = (energyAt(a + 2) - energyAt(a - 2)) / 4.0;
  const AnisotropicKField field(squareLatticeModuli(kSentHorizon, 1.0));
  const double x = static_cast<double>(a) / s.nx, root = std::sqrt(std::numbers::pi * a);
  const double sigma_tada = k_c / (tadaSentF(x) * root);
  PinSentPoint p;
  p.a_over_w = a_over_w;
  p.a = a;
  p.nx = s.nx;
  p.ny = s.ny;
  p.f_lattice = std::sqrt(field.effectiveModulus() * g) / root;
  p.first_over_tada = r.first / sigma_tada;
  p.peak_over_tada = r.peak / sigma_tada;
  p.first_over_kfield = r.first * tadaSentF(x) * root / k_first_field;
  p.peak_event = r.peak_event;
  p.events = static_cast<int>(r.events.size());
  p.peak_x = r.events.empty() ? 0.0 : r.events[r.peak_event].x;
  p.peak_capped = p.events >= kPinMaxEvents && r.events.back().lambda >= s.stop_fraction * r.peak;
  return p;
}

void checkPinSent(Ctx& ctx, const PinSentPoint& p) {
  const std::string tag = fmt::format("aW{:.1f}_adx{}", p.a_over_w, p.a);
  const double x = static_cast<double>(p.a) / p.nx;
  ctx.add({"lefm.pin_sent_F_" + tag, p.f_lattice, tadaSentF(x), 0.03, "relative", NAN,
           fmt::format("Tada's F(a/W) at a/W = {:.4f} (free end rotation); measured: Irwin-Kies G = dU/da at fixed "
                       "uniform traction on the {} x {} strip, F = sqrt(E' G)/(sigma sqrt(pi a))",
                       x, p.nx, p.ny),
           "elastic LEFM on the lattice: the crack tip is known to +-dx/2 (the line cut ends between two node "
           "columns) and the ligament is 30-160 dx: measured within 2.4%; 3%"});
  ctx.add({"lefm.pin_sent_first_break_vs_kfield_" + tag, p.first_over_kfield, 1.0, 0.03, "relative", NAN,
           "K = F sigma sqrt(pi a) at the SENT's first break over the K at which the first bond of the same tip "
           "breaks in the K-field cell (lefm.kfield_*): LEFM carries the tip's K from one geometry to the other",
           "the SENT tip also sees the T-stress and higher terms of its field, O(sqrt(dx/a)); 3% leaves a 5% "
           "error in sigma, F or a outside the window for every case measured (offsets up to 2%)"});
}

void checkLefmPinned(Ctx& ctx) {
  note("3b. LEFM, pin-loaded SENT (static lattice, uniform end traction)\n");
  const CubicModuli lat = squareLatticeModuli(kSentHorizon, 1.0);
  const AnisotropicKField field(lat);
  const double k_c = std::sqrt(field.effectiveModulus() * lineFractureEnergyFactor(kSentHorizon, 0, 1));
  // The K-field cell: first break, and (--full) the break sequence of the first columns.
  const int half = 60;
  const LatticeFracture kf = kFieldInitiation(half, kSentHorizon, ctx.full ? 60 : 0);
  ordered_json kj = {{"half_width_dx", half}, {"K_first_over_Kc", kf.first / k_c}, {"E_eff_over_Ex",
                     field.effectiveModulus() / lat.youngAxial()}, {"K_c", k_c}};
  if (ctx.full) {
    std::vector<double> lam, xs;
    for (const LatticeEvent& e : kf.events) lam.push_back(e.lambda / k_c), xs.push_back(e.x);
    kj["events_K_over_Kc"] = lam;
    kj["events_x_dx"] = xs;
    const LatticeFracture big = kFieldInitiation(2 * half, kSentHorizon, 0);
    kj["K_first_over_Kc_half120"] = big.first / k_c;
    ctx.add({"lefm.kfield_first_break_cell_size", big.first / kf.first, 1.0, 0.005, "relative", NAN,
             fmt::format("K of the first break in a cell of half-width {} dx over the same in {} dx", 2 * half, half),
             "the prescribed field is the exact anisotropic K-field: the first break must not depend on where it "
             "is prescribed; the cell's free crack faces and lattice effects at its edges reach the tip as "
             "O(h/R): 0.5%"});
  }
  ctx.add({"lefm.kfield_first_break_over_Kc", kf.first / k_c, 1.0, 0.05, "relative", NAN,
           "Griffith: K_c = sqrt(E' G_line), E' the cubic lattice's plane modulus for a crack along a grid axis",
           "the first bond at a sharp line-cut tip breaks at K = C_first K_c, C_first a constant of m (h is the "
           "only length at the tip); the check states that C_first is within 5% of 1, as measured (1.03)"});
  const std::vector<int> as = ctx.full ? std::vector<int>{20, 30, 40} : std::vector<int>{20};
  const std::vector<double> aws = ctx.full ? std::vector<double>{0.2, 0.3, 0.4} : std::vector<double>{0.3};
  ordered_json pts = ordered_json::array();
  for (int a : as)
    for (double aw : aws) {
      const PinSentPoint p = pinSent(a, aw, k_c, kf.first);
      note("    pin-loaded SENT a = %d dx, a/W = %.1f (%d x %d): F %.4f (Tada %.4f), first/Tada %.4f, peak/Tada %.4f "
           "(event %d of %d%s, %.1f dx ahead), first/K-field %.4f, %s\n",
           p.a, p.a_over_w, p.nx, p.ny, p.f_lattice, tadaSentF(static_cast<double>(p.a) / p.nx), p.first_over_tada,
           p.peak_over_tada, p.peak_event, p.events, p.peak_capped ? ", capped" : "", p.peak_x, p.first_over_kfield, ctx.elapsedText().c_str());
      checkPinSent(ctx, p);
      pts.push_back({{"a_dx", p.a}, {"a_over_W", p.a_over_w}, {"nx", p.nx}, {"ny", p.ny}, {"F_lattice", p.f_lattice},
                     {"F_tada", tadaSentF(static_cast<double>(p.a) / p.nx)}, {"first_over_tada", p.first_over_tada},
                     {"peak_over_tada", p.peak_over_tada}, {"first_over_kfield", p.first_over_kfield},
                     {"peak_event", p.peak_event}, {"events", p.events}, {"peak_x_dx", p.peak_x},
                     {"peak_capped", p.peak_capped}});
    }
  kj["sent"] = pts;
  ctx.series["lefm_pin_loaded"] = kj;
}

// ---------------------------------------------------------------- 4. composites
struct HsBounds {
  double k_lo, k_hi, e_lo, e_hi;
};
// 2D Hashin–Shtrikman (reference-notes), phases isotropic with the lattice's
// bulk kappa = (C11 + C12)/2 and shear mu = (C11 - C12)/2 (the E_x, nu_x pair).
HsBounds hashinShtrikman(double k1, double mu1, double k2, double mu2, double f2) {
  auto bound = [](double kr, double mr, double ko, double mo, double fo) {
    const double fr = 1 - fo;
    const double hr = kr * mr / (kr + 2 * mr);
    const double k = kr + fo / (1 / (ko - kr) + fr / (kr + mr));
    const double mu = mr + fo / (1 / (mo - mr) + fr / (mr + hr));
    return std::pair{k, mu};
  };
  const bool two_stiffer = k2 > k1;
  auto [ku, mu_u] = two_stiffer ? bound(k2, mu2, k1, mu1, 1 - f2) : bound(k1, mu1, k2, mu2, f2);
  auto [kl, mu_l] = two_stiffer ? bound(k1, mu1, k2, mu2, f2) : bound(k2, mu2, k1, mu1, 1 - f2);
  auto young = [](double k, double mu) { return 4 * k * mu / (k + mu); };
  return {kl, ku, young(kl, mu_l), young(ku, mu_u)};
}


// One periodic composite cell: its meshed and bond phase fractions, measured
// moduli and the HS bounds at both fractions.
struct CompositePoint {
  double ratio, phi, phi_meshed, phi_bond, ex, kappa;
  HsBounds by_bond, by_node;
  int cg_iterations;
};

// The packing's disks shifted to the window at (1, 1), radii scaled by f.
std::vector<Disk> packingWindow(const Packing& pk, double f) {
  const double ox = 1.0, oy = 1.0;
  std::vector<Disk> out;
  for (const Disk& k : pk.disks) out.push_back({k.x - ox, k.y - oy, k.r * f});
  return out;
}

// The L x L window meshed with its radii scaled twice towards the meshed fraction phi.
MeshedSample meshAtFraction(const Packing& pk, double L, int npd, double phi) {
  MeshedSample mesh = meshDisks(packingWindow(pk, 1.0), L, L, npd);
  double fac = std::sqrt(phi / mesh.meshed_phi);
  mesh = meshDisks(packingWindow(pk, fac), L, L, npd);
  fac *= std::sqrt(phi / mesh.meshed_phi);
  return meshDisks(packingWindow(pk, fac), L, L, npd);
}

// The periodic cell of a meshed sample, grains ratio x stiffer; reads mesh, which must outlive it.
CellSpec compositeCell(const MeshedSample& mesh, int npd, double ratio) {
  CellSpec c;
  c.nx = mesh.nx;
  c.ny = mesh.ny;
  c.dx = 1.0 / npd;
  c.periodic_x = c.periodic_y = true;
  c.materials.matrix = {1.0, 1.0, 1.0};
  c.materials.grain = {ratio, 1.0, 1.0};
  c.phase_of = [&mesh](int ix, int iy) {
    const std::size_t g = static_cast<std::size_t>(iy) * mesh.nx + ix;
    return std::pair<std::uint8_t, std::int32_t>{mesh.phase[g], mesh.grain[g]};
  };
  return c;
}

CompositePoint measureComposite(const Packing& pk, double L, int npd, double ratio, double phi,
                                const CubicModuli& lat) {
  const MeshedSample mesh = meshAtFraction(pk, L, npd, phi);
  const CellSpec c = compositeCell(mesh, npd, ratio);
  const double e = kProbeStrain;
  const ElasticResult rx = solveElastic(c, e, 0.0, 1e-8), ry = solveElastic(c, 0.0, e, 1e-8);
  const double c11 = rx.sxx / e, c21 = rx.syy / e, c12 = ry.sxx / e, c22 = ry.syy / e;
  const double cs = 0.5 * (c12 + c21);
  CompositePoint p;
  p.ratio = ratio;
  p.phi = phi;
  p.phi_meshed = mesh.meshed_phi;
  p.ex = c11 - cs * cs / c22;
  p.kappa = 0.25 * (c11 + c22 + 2 * cs);
  p.cg_iterations = rx.cg_iterations;
  // The kernel's phase fraction: interface (and inter-grain) bonds take the
  // softer phase's E, so by bonds the stiff phase is smaller than by nodes.
  const auto wts = bondClassWeights(c);
  const double wsum = wts[0] + wts[1] + wts[2] + wts[3];
  p.phi_bond = ratio > 1 ? wts[1] / wsum : (wts[1] + wts[2] + wts[3]) / wsum;
  p.by_bond = hashinShtrikman(lat.bulk(), lat.shear45(), ratio * lat.bulk(), ratio * lat.shear45(), p.phi_bond);
  p.by_node = hashinShtrikman(lat.bulk(), lat.shear45(), ratio * lat.bulk(), ratio * lat.shear45(), p.phi_meshed);
  return p;
}

void checkCompositeBounds(Ctx& ctx, const CompositePoint& p, const CubicModuli& lat) {
  const HsBounds& b = p.by_bond;
  const HsBounds& bn = p.by_node;
  const std::string nm = fmt::format("composite.Eg{}_phi{}", p.ratio, p.phi);
  const std::string why =
      "HS bounds assume isotropic phases; the lattice phases are cubic (anisotropy 2C66/(C11-C12) = " +
      fmt::format("{:.3f}", lat.anisotropy()) +
      "), the cell holds a few dozen disks (a finite, slightly anisotropic sample) and interface bonds take "
      "E = min(Eg, Em) (handled by the phi envelope): 2% beyond the bounds";
  // The model's phase fraction lies between the node count and the bond
  // count (interface bonds: a shell ~h wide of the softer E): the check takes
  // the envelope of the HS bounds over both.
  ctx.add({nm + "_Ex", p.ex, std::min(b.e_lo, bn.e_lo), 0.02, "within", std::max(b.e_hi, bn.e_hi),
           fmt::format("2D Hashin-Shtrikman bounds on E, envelope over phi_node = {:.4f} and phi_bond = {:.4f} "
                       "(fraction of bonds with the grain's E side: grain-grain bonds for stiff grains, all "
                       "grain-touching bonds for soft ones)",
                       p.phi_meshed, p.phi_bond),
           why});
  ctx.add({nm + "_bulk", p.kappa, std::min(b.k_lo, bn.k_lo), 0.02, "within", std::max(b.k_hi, bn.k_hi),
           "2D Hashin-Shtrikman bounds on the bulk modulus, same envelope", why});
}

ordered_json compositeJson(const CompositePoint& p) {
  const HsBounds& b = p.by_bond;
  return {{"Eg_over_Em", p.ratio}, {"phi", p.phi}, {"phi_meshed", p.phi_meshed}, {"phi_bond", p.phi_bond},
          {"E_x", p.ex}, {"bulk", p.kappa}, {"hs_E", {b.e_lo, b.e_hi}}, {"hs_bulk", {b.k_lo, b.k_hi}},
          {"hs_E_at_node_phi", {p.by_node.e_lo, p.by_node.e_hi}}, {"cg_iterations", p.cg_iterations}};
}

void plotComposites(Ctx& ctx, const std::vector<CompositePoint>& pts, const std::vector<double>& ratios, double L,
                    int npd) {
  std::vector<Series> ser;
  int ci = 0;
  for (double ratio : ratios) {
    std::vector<double> phis, meas, lo, hi;
    for (const CompositePoint& p : pts)
      if (p.ratio == ratio) {
        phis.push_back(p.phi_bond);
        meas.push_back(p.ex);
        lo.push_back(p.by_bond.e_lo);
        hi.push_back(p.by_bond.e_hi);
      }
    ser.push_back({phis, meas, palette(ci), fmt::format("measured, Eg/Em = {}", ratio), true});
    ser.push_back({phis, lo, palette(ci), "", false});
    ser.push_back({phis, hi, palette(ci), "", false});
    ++ci;
  }
  ctx.plot("accuracy_composite.png", ser,
                 fmt::format("Disk composites, periodic {}x{} D cell, {} nodes/D: E_x vs 2D HS bounds (thin lines)", L, L, npd),
                 "fraction of bonds with the grain's E (phi_b)", "E_x (lattice units, Em = 1)");
}

// Low contrast: to first order in (Eg/Em - 1) the lattice's E* and kappa* are
// Em + phi_bond (Eg - Em) (the affine field is exact at first order and the
// |xi|-weighted bond fraction is the first-order weight of kappa), and both HS
// bounds share that first-order term: the window is narrow, so a 5% error in a
// phase modulus must leave it. The two cells with a phase modulus off by 5%
// are measured against the window of the true moduli to show that it does.
void checkLowContrast(Ctx& ctx, const Packing& pk, double L, int npd, const CubicModuli& lat, ordered_json& s) {
  const double ratio = 1.1, phi = 0.5, tol = 0.002;
  const CompositePoint p = measureComposite(pk, L, npd, ratio, phi, lat);
  const HsBounds& b = p.by_bond;
  const std::string why =
      "at Eg/Em = 1.1 the bounds differ at second order in the contrast (the HS band is " +
      fmt::format("{:.3f}", 100 * (b.k_hi / b.k_lo - 1)) +
      "% wide for the bulk modulus); the cubic lattice and the finite cell move the measured value at second order "
      "too (measured: within 0.01% of the band): 0.2% beyond it, a ninth of what a 5% error in one phase's "
      "modulus moves it";
  ctx.add({"composite.low_contrast_Eg1.1_phi0.5_bulk", p.kappa, b.k_lo, tol, "within", b.k_hi,
           fmt::format("2D HS bounds on kappa at the measured bond fraction phi_bond = {:.4f} (phi_node = {:.4f})",
                       p.phi_bond, p.phi_meshed),
           why});
  ctx.add({"composite.low_contrast_Eg1.1_phi0.5_Ex", p.ex, b.e_lo, tol, "within", b.e_hi,
           "2D HS bounds on E at the same phi_bond", why});
  // Grain modulus 5% high (Eg = 1.155 Em), judged by the window of Eg = 1.1 Em.
  const CompositePoint g = measureComposite(pk, L, npd, ratio * 1.05, phi, lat);
  ctx.add({"composite.low_contrast_window_excludes_Eg_x1.05", g.kappa / (b.k_hi * (1 + tol)), 1.0, 0.0, "at_least",
           NAN, "kappa* of the cell with Eg 5% high over the upper edge of the Eg/Em = 1.1 window: >= 1 (outside)",
           "the window must be narrower than the shift a 5% modulus error makes"});
  // Matrix modulus 5% low: kappa*(0.95 Em, Eg) = 0.95 kappa*(Em, Eg/0.95) (the model is linear in E).
  const CompositePoint mx = measureComposite(pk, L, npd, ratio / 0.95, phi, lat);
  ctx.add({"composite.low_contrast_window_excludes_Em_x0.95", 0.95 * mx.kappa / (b.k_lo * (1 - tol)), 1.0, 0.0,
           "at_most", NAN,
           "kappa* of the cell with Em 5% low over the lower edge of the Eg/Em = 1.1 window: <= 1 (outside)",
           "as above, for the matrix"});
  ordered_json j = compositeJson(p);
  j["bulk_Eg_x1.05"] = g.kappa;
  j["bulk_Em_x0.95"] = 0.95 * mx.kappa;
  j["window_tolerance"] = tol;
  s.push_back(j);
}

void checkComposites(Ctx& ctx) {
  note("4. composite stiffness\n");
  const double L = ctx.full ? 6.0 : 4.0;
  const int npd = 16;
  const CubicModuli lat = squareLatticeModuli(3.0, 1.0);
  PackingOptions o;
  o.box_width = o.box_height = L + 2;
  o.seed = 5;
  const Packing pk = generatePacking(o);  // one seeded packing, its radii scaled per phi
  const std::vector<double> ratios = {0.25, 4.0};
  std::vector<CompositePoint> pts;
  ordered_json s = ordered_json::array();
  for (double ratio : ratios)
    for (double phi : {0.3, 0.5, 0.7}) {
      pts.push_back(measureComposite(pk, L, npd, ratio, phi, lat));
      checkCompositeBounds(ctx, pts.back(), lat);
      s.push_back(compositeJson(pts.back()));
    }
  ctx.series["composites"] = s;
  plotComposites(ctx, pts, ratios, L, npd);
  ordered_json low = ordered_json::array();
  checkLowContrast(ctx, pk, L, npd, lat, low);
  ctx.series["composites_low_contrast"] = low;
}

// ---------------------------------------------------------------- 5. stability
// The measured Verlet limit in dt/dt_SA: bisection, blow-up = energy x10 within N steps.
double measuredVerletLimit(const CellSpec& s, bool full) {
  const int steps = 600;
  double lo = 1.0, hi = 2.5;
  if (verletEnergy(s, lo, steps).blew_up) lo = 0.0;
  for (int it = 0; it < (full ? 9 : 7); ++it) {
    const double mid = 0.5 * (lo + hi);
    (verletEnergy(s, mid, steps).blew_up ? hi : lo) = mid;
  }
  return 0.5 * (lo + hi);
}

// Energy traces of undamped Verlet at several dt, and at the driver's 0.7 dt_SA
// the check of its energy oscillation against the single-mode bound.
ordered_json checkVerletTraces(Ctx& ctx, const CellSpec& s, double predicted, double measured) {
  std::vector<Series> ser;
  ordered_json traces = ordered_json::array();
  int ci = 0;
  for (double f : {0.5, 0.7, 0.9, 1.0, 1.1, 1.2}) {
    const VerletEnergyTrace t = verletEnergy(s, f, 1000);
    std::vector<double> le;
    for (double e : t.energy) le.push_back(std::log10(std::max(e, 1e-3)));
    ser.push_back({t.step, le, palette(ci++), fmt::format("dt/dt_SA = {}", f), false});
    traces.push_back({{"dt_factor", f}, {"blew_up", t.blew_up}, {"final_energy_ratio", t.energy.back()}});
    if (std::abs(f - 0.7) < 1e-9) {
      double worst = 0;
      for (double e : t.energy) worst = std::max(worst, std::abs(e - 1));
      // One harmonic mode under velocity Verlet keeps the shadow energy
      // E~ = E + (omega dt)^2/4 · (1/2) m v^2-type terms: |E/E~ - 1| <= q/(1 - q),
      // q = (omega dt)^2/4; the worst mode has omega_max dt = 2 f/f*.
      const double q = std::pow(f / predicted, 2);
      ctx.add({"stability.verlet_energy_bounded_at_0.7", worst, q / (1 - q), 0.0, "at_most", NAN,
               "undamped Verlet at the driver's default dt = 0.7 dt_SA: max |E(t)/E(0) - 1| over 1000 steps vs the "
               "single-mode Verlet bound q/(1-q), q = (omega_max dt)^2/4 = (0.7/threshold)^2",
               "exact bound of the shadow-energy oscillation of the stiffest mode; a drifting (non-symplectic) "
               "integrator would exceed it"});
    }
  }
  ctx.plot("accuracy_verlet.png", ser,
                 fmt::format("Undamped Verlet, periodic 24x24, m = 3 (measured limit {:.3f} dt_SA)", measured), "step",
                 "log10 E(t)/E(0)");
  return traces;
}

// Damping: steps from the homogeneous strain guess to equilibrium (driver tolerance 1e-4).
struct DampingSweep {
  std::vector<double> fraction, steps;
};

DampingSweep checkDampingSweep(Ctx& ctx) {
  CellSpec g = homogeneousCell(40, 40, kCellDx);
  g.grip_rows = 3;
  DampingSweep d;
  d.fraction = {0.05, 0.1, 0.3, 0.6, 1.0, 2.0, 4.0, 10.0};
  for (double z : d.fraction) {
    const std::int64_t n = stepsToEquilibrium(g, z, 1e-4, 100000);
    d.steps.push_back(n > 0 ? static_cast<double>(n) : NAN);
  }
  const auto best = std::min_element(d.steps.begin(), d.steps.end(), [](double a, double b) {
    return std::isfinite(a) && (!std::isfinite(b) || a < b);
  });
  const double z_best = d.fraction[best - d.steps.begin()];
  ctx.add({"stability.optimal_damping_fraction", z_best, 0.3, 0.0, "within", 3.0,
           "the damping is a fraction of critical for the lowest mode: the fastest equilibrium must lie near 1",
           "the sweep's grid is 0.05..10; an optimum outside [0.3, 3] would mean omega_1 is mis-estimated"});
  return d;
}

void checkStability(Ctx& ctx) {
  note("5. stability\n");
  CellSpec s = homogeneousCell(24, 24, kCellDx);
  s.periodic_x = s.periodic_y = true;
  // Exact Verlet limit: dt < 2/sqrt(lambda_max(M^-1 K)).
  const double lambda = maxEigenvalue(s, ctx.full ? 800 : 300);
  const VerletEnergyTrace probe = verletEnergy(s, 0.1, 1);
  const double predicted = 2.0 / std::sqrt(lambda) / probe.dt_crit_sa;
  const double measured = measuredVerletLimit(s, ctx.full);
  ctx.add({"stability.verlet_threshold_vs_eigenvalue", measured, predicted, 0.03, "relative", NAN,
           "dt_max/dt_SA = 2/sqrt(lambda_max(M^-1 K)) / dt_SA, lambda_max by power iteration on the kernel",
           "bisection resolves 1.5/2^7 ~ 1%; near the limit an unstable mode grows slowly, so 600 steps detect it "
           "only ~1% above; the power iteration's Rayleigh quotient approaches lambda_max from below: 3%"});
  ctx.add({"stability.silling_askari_bound_is_safe", measured, 1.0, 0.0, "at_least", NAN,
           "the Silling-Askari dt is a sufficient (Gershgorin-type) bound: the measured limit must be >= 1",
           "exact inequality"});
  const ordered_json traces = checkVerletTraces(ctx, s, predicted, measured);
  const DampingSweep d = checkDampingSweep(ctx);
  ctx.series["stability"] = {{"lambda_max", lambda}, {"dt_sa", probe.dt_crit_sa}, {"threshold_predicted", predicted},
                             {"threshold_measured", measured}, {"traces", traces}, {"damping_fraction", d.fraction},
                             {"steps_to_equilibrium", d.steps}};
  std::vector<double> lz;
  for (double z : d.fraction) lz.push_back(std::log10(z));
  ctx.plot("accuracy_damping.png", {{lz, d.steps, palette(0), "steps to KE < 1e-4 U", true}},
                 "Damping sweep: 40x40 plate, grips, from the homogeneous-strain guess", "log10 damping / critical",
                 "steps");
}

// ---------------------------------------------------------------- 5b/6. snap-back sweeps, accuracy vs cost
// The converged reference of the SENT snap-back sweep, and the pinned settings of
// Sec. 2-6 (the defaults before the solver.accuracy presets).
constexpr double kSentRefKappa = 0.0025, kSentRefRate = 5e-6;
constexpr double kPinnedKappa = 0.01, kPinnedRate = 2e-5;

// The homogeneous SENT (a/W = 0.3, 12 nodes/D) at a kappa_fraction and loading rate.
std::vector<std::string> sentControlSets(double kappa, double rate) {
  auto s = homogeneousSets(kSentSize, kSentSize, 12, kSentHorizon, kSentSweepNotch * kSentSize);
  s.push_back(fmt::format("solver.kappa_fraction={}", kappa));
  s.push_back(fmt::format("loading.strain_rate={}", rate));
  return s;
}

// Peak / reference peak - 1 against log10 of the swept parameter.
struct PeakErrorSweep {
  std::vector<double> log10_value, rel_err;
};

template <class RunAt>
PeakErrorSweep sweepPeakError(const std::vector<double>& values, double ref_peak, RunAt&& run_at) {
  PeakErrorSweep s;
  for (double v : values) {
    const RunResult r = run_at(v);
    s.log10_value.push_back(std::log10(v));
    s.rel_err.push_back(r.peak / ref_peak - 1);
  }
  return s;
}

// A method that cannot fail to converge is not being tested: the fast-loading
// end must be seen to depart (overshoot by inertia), which is what the driver
// warning is for. The oracle of the slow end is the exact quasi-static solver
// on the same sample.
void checkSentAgainstEvent(Ctx& ctx, const RunResult& ref, double big_kappa, double big_kappa_err) {
  auto event_sets = sentControlSets(big_kappa, kSentRefRate);
  event_sets.push_back("solver.method=event");
  const RunResult exact = runDriver(ctx, "sent_event", event_sets);
  ctx.add({"snapback.sent_peak_vs_exact", ref.peak / exact.peak - 1, 0.0, 0.05, "absolute", NAN,
           fmt::format("peak at kappa_fraction 0.0025, rate 5e-6 vs the event solver's ({:.4f} vs {:.4f})", ref.peak,
                       exact.peak),
           "the converged snap-back run is the quasi-static path: its peak within 5% of the exact one"});
  const double big_kappa_peak = (big_kappa_err + 1.0) * ref.peak;
  ctx.add({"snapback.sent_kappa_insensitive", big_kappa_peak / exact.peak - 1, 0.0, 0.05, "absolute", NAN,
           fmt::format("peak at kappa_fraction = {} (rate 5e-6) vs the event solver's", big_kappa),
           "a notched homogeneous sample fails unstably at its peak: the snap-back acts after the peak, so even a "
           "large kappa keeps the peak within 5% of the exact quasi-static one"});
}

// (a) Homogeneous SENT (a/W = 0.3): the peak stress must converge as kappa and
// the loading rate go to 0, and the pinned rate's overshoot must follow the lag law.
void checkSnapbackSent(Ctx& ctx) {
  const RunResult ref = runDriver(ctx, "sent_ref_k0.0025_r5e-6", sentControlSets(kSentRefKappa, kSentRefRate));
  const RunResult def = runDriver(ctx, "sent_default_k0.01_r2e-5", sentControlSets(kPinnedKappa, kPinnedRate));
  // The quasi-static error of a ramp: the sample lags the grips by about one
  // wave transit H/c, so the peak overshoots by ~ rate·(H/c)/strain_at_peak.
  const double c_wave = std::sqrt(squareLatticeModuli(3.0, 1.0).youngAxial());
  const double predicted = kPinnedRate * (kSentSize / c_wave) / ref.strain_at_peak;
  ctx.add({"snapback.sent_default_rate_overshoot", def.peak / ref.peak - 1, predicted, 0.5, "relative", NAN,
           "overshoot of the peak at the pinned strain_rate 2e-5 of Sec. 2-6 (kappa 0.01; the settings before the "
           "presets) over the converged run (rate 5e-6, kappa 0.0025): predicted rate·(H/c)/strain_at_peak",
           "the lag estimate is an order-of-magnitude law (one transit time; the damping adds to it): within a "
           "factor [0.5, 1.5]"});
  const std::vector<double> kap = ctx.full ? std::vector<double>{0.0025, 0.005, 0.01, 0.02, 0.05, 0.1, 0.3}
                                           : std::vector<double>{0.3};
  const std::vector<double> rat = ctx.full ? std::vector<double>{5e-6, 2e-5, 1e-4, 5e-4, 2e-3}
                                           : std::vector<double>{2e-3};
  const PeakErrorSweep by_kappa = sweepPeakError(kap, ref.peak, [&](double k) {
    return runDriver(ctx, fmt::format("sent_kappa{}", k), sentControlSets(k, kSentRefRate));
  });
  const PeakErrorSweep by_rate = sweepPeakError(rat, ref.peak, [&](double q) {
    return runDriver(ctx, fmt::format("sent_rate{}", q), sentControlSets(kSentRefKappa, q));
  });
  checkSentAgainstEvent(ctx, ref, kap.back(), by_kappa.rel_err.back());
  ctx.add({"snapback.sent_fast_rate_departs", by_rate.rel_err.back(), 0.05, 0.0, "at_least", NAN,
           fmt::format("strain_rate = {} overshoots the converged peak by more than 5%", rat.back()),
           "dynamic overshoot: the sample is loaded faster than it can equilibrate (the regime the driver must warn "
           "about)"});
  ctx.series["snapback_sent"] = {{"reference_peak", ref.peak},           {"default_peak", def.peak},
                                 {"log10_kappa_fraction", by_kappa.log10_value}, {"kappa_peak_rel_err", by_kappa.rel_err},
                                 {"log10_strain_rate", by_rate.log10_value},     {"rate_peak_rel_err", by_rate.rel_err}};
  ctx.plot("accuracy_kappa_rate.png",
                 {{by_kappa.log10_value, by_kappa.rel_err, palette(0), "vs log10 kappa_fraction (rate 5e-6)", true},
                  {by_rate.log10_value, by_rate.rel_err, palette(1), "vs log10 strain_rate (kappa 0.0025)", true}},
                 "SENT a/W = 0.3, 48x48: peak stress / converged - 1", "log10 parameter", "relative error of the peak");
}

// The default scene at 4 x 4 D, 12 nodes/D, with extra settings.
std::vector<std::string> compositeSweepSets(const std::vector<std::string>& extra) {
  const double w = 4;
  const int npd = 12;
  std::vector<std::string> s = kSettingsBeforePresets;
  s.insert(s.end(), {fmt::format("sample.width={}", w), fmt::format("sample.height={}", w),
                     fmt::format("sample.nodes_per_diameter={}", npd), "output.snapshots=0"});
  s.insert(s.end(), extra.begin(), extra.end());
  return s;
}

struct SweepPoint {
  std::string param;
  double value;
  RunResult r;
};

std::vector<SweepPoint> runCompositeSweep(Ctx& ctx) {
  auto base = compositeSweepSets;
  std::vector<SweepPoint> pts;
  for (double k : {0.005, 0.01, 0.02, 0.05, 0.1, 0.3})
    pts.push_back({"kappa_fraction", k,
                   runDriver(ctx, fmt::format("sb_kappa{}", k), base({fmt::format("solver.kappa_fraction={}", k)}))});
  for (double r : {5e-6, 1e-4, 5e-4, 2e-3})
    pts.push_back({"strain_rate", r,
                   runDriver(ctx, fmt::format("sb_rate{}", r), base({fmt::format("loading.strain_rate={}", r)}))});
  for (double z : {0.1, 0.3, 3.0})
    pts.push_back({"damping", z, runDriver(ctx, fmt::format("sb_damp{}", z), base({fmt::format("solver.damping={}", z)}))});
  pts.push_back({"default", 0, runDriver(ctx, "sb_default", base({}))});
  pts.push_back({"layout_mask", 0, runDriver(ctx, "sb_default_mask", base({}), "mask")});
  pts.push_back({"layout_csr", 0, runDriver(ctx, "sb_default_csr", base({}), "csr")});
  return pts;
}

// (b) Composite (the default scene at 4 x 4 D): peak stress and d against a fine
// reference over kappa, rate, damping, resolution and layout; cost = kernel passes.
void checkSnapbackComposite(Ctx& ctx) {
  const RunResult ref =
      runDriver(ctx, "sb_ref", compositeSweepSets({"solver.kappa_fraction=0.0025", "loading.strain_rate=5e-6"}));
  const std::vector<SweepPoint> pts = runCompositeSweep(ctx);
  ordered_json sj = ordered_json::array();
  std::vector<double> cost, err, wall;
  for (const auto& p : pts) {
    const double ep = ref.peak > 0 ? std::abs(p.r.peak / ref.peak - 1) : NAN;
    const double ed = std::abs(p.r.d - ref.d);
    sj.push_back({{"param", p.param}, {"value", p.value}, {"peak", p.r.peak}, {"d", p.r.d},
                  {"peak_rel_err", ep}, {"d_abs_err", ed}, {"kernel_passes", p.r.passes}, {"wall", p.r.wall},
                  {"exit_code", p.r.exit_code}});
    cost.push_back(std::log10(std::max<double>(1, static_cast<double>(p.r.passes))));
    err.push_back(std::log10(std::max(1e-4, std::max(ep, ed))));
    wall.push_back(std::log10(std::max(1e-3, p.r.wall)));
  }
  ctx.series["snapback_composite"] = {
      {"reference", {{"peak", ref.peak}, {"d", ref.d}, {"passes", ref.passes}, {"wall", ref.wall}}}, {"points", sj}};
  // Pareto front over kernel passes (the noise-free cost).
  std::vector<double> fx, fy;
  paretoFront(cost, err, fx, fy);
  ctx.plot("accuracy_composite_sweep.png",
                 {{cost, err, palette(0), "runs (kappa, rate, damping, layout)", true, false},
                  {fx, fy, palette(1), "Pareto front", true}},
                 "Default scene 4x4 D, 12 nodes/D: error vs cost", "log10 kernel passes",
                 "log10 max(|peak/peak_ref - 1|, |d - d_ref|)");
  ctx.plot("accuracy_composite_sweep_wall.png", {{wall, err, palette(0), "runs", true, false}},
                 "Same runs against wall time (1 thread, busy 2-vCPU VM: noisy)", "log10 wall seconds",
                 "log10 max(|peak/peak_ref - 1|, |d - d_ref|)");
}

void checkSnapback(Ctx& ctx) {
  note("5b/6. snap-back sweeps and accuracy against cost\n");
  checkSnapbackSent(ctx);
  if (ctx.full) checkSnapbackComposite(ctx);
}

// ---------------------------------------------------------------- 7. accuracy presets
// The horizon of the default scene, and the columns a crack path skips at each side.
constexpr double kParetoHorizon = 3;
// The slow snap-back runs: A's reference on the 4 x 4 D cut; on the default scene
// (B) a second, labelled point against the event solver, B's reference.
constexpr double kSmallRefRate = 1e-6, kSmallRefKappa = 0.0025;
constexpr double kDefaultSlowRate = 2e-6, kDefaultSlowKappa = 0.05;

struct ParetoPoint {
  std::string name, label, preset, method = "snapback";
  double rate = NAN, kappa = NAN, damping = NAN;
  std::vector<std::string> sets;
  RunResult r;
  double e_peak = NAN, e_d = NAN, e_path = NAN, shared = NAN;
  double e_path_second = NAN, shared_second = NAN;  // B: to the slow snap-back run's path
};

// A point of the sweep: the scene `base` at (rate r, kappa k, damping z), or
// through a named preset, or the event solver.
ParetoPoint paretoPoint(const std::string& prefix, std::vector<std::string> base, double r, double k, double z,
                        const std::string& preset = "", const std::string& method = "snapback") {
  ParetoPoint p;
  p.rate = r, p.kappa = k, p.damping = z, p.preset = preset, p.method = method;
  if (!preset.empty()) {
    const AccuracyPreset* ap = findAccuracyPreset(preset);
    p.rate = ap->strain_rate, p.kappa = ap->kappa_fraction, p.damping = ap->damping;
    p.name = prefix + "_preset_" + preset;
    p.label = fmt::format("preset {} (rate {} kappa {} damping {})", preset, p.rate, p.kappa, p.damping);
    base.push_back("solver.accuracy=" + preset);
  } else if (method == "event") {
    p.name = prefix + "_event";
    p.label = "event solver (exact quasi-static)";
    base.push_back("solver.method=event");
  } else {
    p.name = fmt::format("{}_r{}_k{}_z{}", prefix, r, k, z);
    p.label = fmt::format("rate {} kappa {} damping {}", r, k, z);
    base.insert(base.end(), {fmt::format("loading.strain_rate={}", r), fmt::format("solver.kappa_fraction={}", k),
                             fmt::format("solver.damping={}", z)});
  }
  p.sets = std::move(base);
  return p;
}

ParetoPoint paretoReference(const std::string& prefix, const std::vector<std::string>& base, double r, double k) {
  ParetoPoint p = paretoPoint(prefix, base, r, k, 1.0);
  p.name = prefix + "_ref";
  return p;
}

void runPoint(Ctx& ctx, ParetoPoint& p) { p.r = runDriver(ctx, p.name, p.sets); }

void runPoints(Ctx& ctx, std::vector<ParetoPoint>& pts) {
  for (auto& p : pts) runPoint(ctx, p);
}

// The crack path of a run's last snapshot (empty if it wrote none).
std::vector<double> crackPathOf(const RunResult& r) {
  const int skip = 2 * static_cast<int>(std::ceil(kParetoHorizon));
  const auto f = readFinalDamage(r.dir / "fields.h5");
  return f ? crackPath(*f, kParetoHorizon, skip) : std::vector<double>{};
}

ordered_json pointJson(const ParetoPoint& p) {
  return {{"name", p.name},          {"label", p.label},          {"method", p.method},
          {"preset", p.preset},      {"strain_rate", p.rate},     {"kappa_fraction", p.kappa},
          {"damping", p.damping},    {"peak", p.r.peak},          {"d", p.r.d},
          {"peak_rel_err", p.e_peak}, {"d_abs_err", p.e_d},       {"path_dist_dx", p.e_path},
          {"path_shared", p.shared}, {"kernel_passes", p.r.passes}, {"wall", p.r.wall},
          {"exit_code", p.r.exit_code}};
}

// Errors against the reference `ref`; with `second_path`, also the crack-path
// distance to that path.
ordered_json scorePoints(std::vector<ParetoPoint>& pts, const RunResult& ref,
                         const std::vector<double>& second_path = {}) {
  const std::vector<double> ref_path = crackPathOf(ref);
  const bool ref_ok = ref.exit_code == 0 && ref.peak > 0;  // an unfinished reference scores nothing
  ordered_json out = ordered_json::array();
  for (auto& p : pts) {
    p.e_peak = ref_ok && p.r.exit_code == 0 ? std::abs(p.r.peak / ref.peak - 1) : NAN;
    p.e_d = ref_ok && p.r.exit_code == 0 ? std::abs(p.r.d - ref.d) : NAN;
    if (const std::vector<double> path = crackPathOf(p.r); !path.empty()) {
      if (!ref_path.empty()) {
        const PathDistance pd = pathDistance(path, ref_path);
        p.e_path = pd.mean_dx;
        p.shared = pd.shared;
      }
      if (!second_path.empty()) {
        const PathDistance pd = pathDistance(path, second_path);
        p.e_path_second = pd.mean_dx;
        p.shared_second = pd.shared;
      }
    }
    out.push_back(pointJson(p));
  }
  return out;
}

// A: the default scene cut to 4 x 4 D.
std::vector<std::string> smallParetoScene() {
  const double w = 4;
  return {fmt::format("sample.width={}", w), fmt::format("sample.height={}", w),
          fmt::format("sample.notch_length={}", w / 8), "output.snapshots=0"};
}

std::vector<ParetoPoint> smallParetoPoints() {
  const std::vector<std::string> small = smallParetoScene();
  std::vector<ParetoPoint> a;
  auto add = [&](double r, double k, double z) { a.push_back(paretoPoint("pareto_small", small, r, k, z)); };
  for (double r : {2e-6, 5e-6, 1e-5, 2e-5, 5e-5, 1e-4, 2e-4}) add(r, 0.01, 1.0);
  for (double r : {2e-6, 5e-6, 2e-5}) add(r, 0.0025, 1.0);
  for (double r : {2e-6, 5e-6, 1e-5, 2e-5, 5e-5, 1e-4}) add(r, 0.05, 1.0);
  for (double r : {5e-6, 2e-5}) add(r, 0.1, 1.0);
  for (double z : {0.5, 0.3}) {
    for (double r : {5e-6, 2e-5}) add(r, 0.01, z);
    for (double r : {2e-6, 5e-6, 1e-5, 2e-5, 5e-5}) add(r, 0.05, z);
  }
  add(1e-5, 0.01, 0.5);
  add(1e-4, 0.05, 0.3);
  add(1e-5, 0.1, 0.5);
  add(2e-5, 0.1, 0.3);
  add(5e-5, 0.1, 0.3);
  a.push_back(paretoPoint("pareto_small", small, 0, 0, 0, "", "event"));
  return a;
}

// B: the default scene itself (8 x 8 D).
const std::vector<std::string> kDefaultParetoScene = {"output.snapshots=0"};

std::vector<ParetoPoint> defaultSceneParetoPoints() {
  std::vector<ParetoPoint> b;
  for (auto [r, k, z] : std::vector<std::tuple<double, double, double>>{
           {2e-5, 0.01, 1.0}, {5e-5, 0.05, 0.3}, {2e-5, 0.05, 0.3}, {2e-5, 0.05, 0.5}, {1e-5, 0.05, 0.3},
           {1e-5, 0.05, 0.5}, {1e-5, 0.05, 1.0}, {7e-6, 0.05, 0.5}, {5e-6, 0.05, 0.3}, {5e-6, 0.05, 0.5},
           {5e-6, 0.05, 1.0}, {5e-6, 0.01, 0.5}, {3e-6, 0.05, 0.5}})
    b.push_back(paretoPoint("pareto_default", kDefaultParetoScene, r, k, z));
  for (const auto& ap : accuracyPresets())
    b.push_back(paretoPoint("pareto_default", kDefaultParetoScene, 0, 0, 0, std::string(ap.name)));
  return b;
}

// The reference of A: converged in the rate (the same kappa at twice the rate),
// and the exact quasi-static event solver must agree with it.
void checkSmallReference(Ctx& ctx, const std::vector<ParetoPoint>& a, const ParetoPoint& ref_a) {
  const auto ref2 = std::find_if(a.begin(), a.end(), [&](const ParetoPoint& p) {
    return p.method == "snapback" && p.rate == 2 * kSmallRefRate && p.kappa == kSmallRefKappa && p.damping == 1.0;
  });
  if (ref2 != a.end()) {
    ctx.add({"pareto.small_reference_converged_peak", ref2->e_peak, 0.0, 0.01, "absolute", NAN,
             fmt::format("|peak(rate {}) / peak(rate {}) - 1| at kappa_fraction {}", 2 * kSmallRefRate, kSmallRefRate,
                         kSmallRefKappa),
             "the reference must be converged in the rate well below the finest preset's 2%: halving the rate may "
             "move the peak by 1% at most"});
    ctx.add({"pareto.small_reference_converged_d", ref2->e_d, 0.0, 0.06, "absolute", NAN, "|d(2e-6) - d(1e-6)|",
             "d of a ~20-grain sample changes by a few hundredths when the crack takes another grain: 0.06 is the "
             "scatter of the converged runs here, and no preset can promise less"});
  }
  if (const auto ev = std::find_if(a.begin(), a.end(), [](const ParetoPoint& p) { return p.method == "event"; });
      ev != a.end()) {
    ctx.add({"pareto.event_vs_slow_snapback_peak", ev->r.peak, ref_a.r.peak, 0.02, "relative", NAN,
             "peak of the slow snap-back reference (rate 1e-6, kappa_fraction 0.0025) on the same sample",
             "both approximate the quasi-static limit: the event solver exactly, up to its linearised bonds "
             "(0.13%); the snap-back to its rate and kappa error (<= 1%, the check above): 2%"});
  }
}

// The cheapest point of B (the sweep and the presets) within the preset's
// tolerances; null when none is.
const ParetoPoint* cheapestWithin(const std::vector<ParetoPoint>& b, const AccuracyPreset& ap) {
  std::vector<ParetoCandidate> c;
  for (const auto& p : b) c.push_back({p.e_peak, p.e_d, p.kappa, p.damping, p.r.passes});
  const int i = cheapestWithinTolerance(c, ap.peak_tolerance, ap.d_tolerance);
  return i < 0 ? nullptr : &b[static_cast<std::size_t>(i)];
}

// B: each preset within its tolerance of the event solver's run of the default
// scene (the reference accuracyPresets() states its tolerances against), and no
// measured point within that tolerance more than 5% cheaper.
ordered_json checkPresets(Ctx& ctx, const std::vector<ParetoPoint>& b, const RunResult& ev) {
  const bool ev_ok = ev.exit_code == 0;
  const double ref_peak = ev_ok ? ev.peak : NAN, ref_d = ev_ok ? ev.d : NAN;
  ordered_json pj = ordered_json::array();
  for (const auto& ap : accuracyPresets()) {
    const auto it = std::find_if(b.begin(), b.end(), [&](const ParetoPoint& p) { return p.preset == ap.name; });
    if (it == b.end()) continue;
    const std::string n(ap.name);
    const bool ok = it->r.exit_code == 0;
    ctx.add({"pareto.preset_" + n + "_peak", ok ? it->r.peak : NAN, ref_peak, ap.peak_tolerance, "relative", NAN,
             "peak / sigma_m of the exact quasi-static event solver (solver.method = event) on the default scene",
             fmt::format("the tolerance the \"{}\" preset states against that run (scene.cpp accuracyPresets); the "
                         "event solver is exact up to its linearised bonds (0.13%), well inside the finest 2%",
                         n)});
    ctx.add({"pareto.preset_" + n + "_d", ok ? it->r.d : NAN, ref_d, ap.d_tolerance, "absolute", NAN,
             "d of the event solver's run of the default scene",
             fmt::format("the tolerance the \"{}\" preset states against that run", n)});
    const ParetoPoint* cheapest = cheapestWithin(b, ap);
    const std::string cheapest_name = cheapest ? cheapest->label : "";
    const double c = cheapest ? static_cast<double>(cheapest->r.passes) : NAN;
    ctx.add({"pareto.preset_" + n + "_cheapest", static_cast<double>(it->r.passes), c, 0.05 * c, "at_most", NAN,
             fmt::format("kernel passes of the cheapest measured point of the default scene (sweep and presets) "
                         "within the tolerance: {}",
                         cheapest ? cheapest_name : "none"),
             "no measured setting that meets the preset's tolerance is more than 5% cheaper than the preset, among "
             "those without a kappa or damping warning (kappa_fraction <= 0.05, damping in [0.3, 3]); the 5% keeps "
             "a preset with a margin to its tolerance; no point within: no reference, and the check fails"});
    pj.push_back({{"name", n}, {"strain_rate", ap.strain_rate}, {"kappa_fraction", ap.kappa_fraction},
                  {"damping", ap.damping}, {"equilibrium_tolerance", ap.equilibrium_tolerance},
                  {"peak_tolerance", ap.peak_tolerance}, {"d_tolerance", ap.d_tolerance},
                  {"peak_rel_err", it->e_peak}, {"d_abs_err", it->e_d}, {"path_dist_dx", it->e_path},
                  {"kernel_passes", it->r.passes}, {"wall", it->r.wall}, {"cheapest_within_tolerance", cheapest_name},
                  {"cheapest_passes", c}});
  }
  return pj;
}

// Every default-scene point's crack-path distance to the event solver's path and
// to the slow snap-back run's (that run's own row first).
ordered_json defaultScenePaths(const ParetoPoint& slow, const std::vector<ParetoPoint>& b) {
  ordered_json out = ordered_json::array();
  auto row = [&](const ParetoPoint& p, double to_slow) {
    out.push_back({{"name", p.name}, {"label", p.label}, {"damping", p.damping}, {"strain_rate", p.rate},
                   {"path_dist_event_dx", p.e_path}, {"path_shared", p.shared},
                   {"path_dist_slow_snapback_dx", to_slow}});
    note("    path %-34s to the event solver's %6.2f dx, to the slow snap-back run's %6.2f dx\n", p.name.c_str(),
         p.e_path, to_slow);
  };
  row(slow, 0.0);
  for (const auto& p : b) row(p, p.e_path_second);
  return out;
}

ordered_json referenceJson(const ParetoPoint& p) {
  return ordered_json{{"sets", p.sets},   {"method", p.method},           {"label", p.label},
                      {"peak", p.r.peak}, {"d", p.r.d},                   {"kernel_passes", p.r.passes},
                      {"wall", p.r.wall}, {"exit_code", p.r.exit_code}};
}

double log10Passes(const RunResult& r) { return std::log10(std::max<double>(1, static_cast<double>(r.passes))); }
double log10Error(const ParetoPoint& p) { return std::log10(std::max(1e-4, std::max(p.e_peak, p.e_d))); }

// log10 of max(peak error, d error) against log10 kernel passes, with the front
// (the lowest error at each cost) and the presets marked.
void paretoChart(Ctx& ctx, const std::string& file, const std::vector<ParetoPoint>& pts, const std::string& title) {
  std::vector<double> cost, err, fx, fy, px, py;
  for (const auto& p : pts) {
    if (p.method == "event" || !std::isfinite(p.e_peak)) continue;
    (p.preset.empty() ? cost : px).push_back(log10Passes(p.r));
    (p.preset.empty() ? err : py).push_back(log10Error(p));
  }
  paretoFront(cost, err, fx, fy);
  std::vector<Series> s = {{cost, err, palette(0), "snap-back runs (rate, kappa, damping)", true, false},
                           {fx, fy, palette(1), "Pareto front", true}};
  if (!px.empty()) s.push_back({px, py, palette(2), "presets fast / default / fine", true, false});
  ctx.plot(file, s, title, "log10 kernel passes", "log10 max(|peak/peak_ref - 1|, |d - d_ref|)");
}

void pathDistanceChart(Ctx& ctx, const std::vector<ParetoPoint>& a, const std::vector<ParetoPoint>& b) {
  std::vector<double> cx, cy, dx_, dy_;
  for (const auto& p : a)
    if (p.method == "snapback" && std::isfinite(p.e_path)) {
      cx.push_back(log10Passes(p.r));
      cy.push_back(p.e_path);
    }
  for (const auto& p : b)
    if (std::isfinite(p.e_path)) {
      dx_.push_back(log10Passes(p.r));
      dy_.push_back(p.e_path);
    }
  ctx.plot("accuracy_pareto_path.png",
                 {{cx, cy, palette(0), "4x4 D runs", true, false}, {dx_, dy_, palette(3), "8x8 D runs", true, false}},
                 "Crack-path distance to the reference (A and B)", "log10 kernel passes",
                 "mean |y_crack - y_crack,ref| (dx)");
}

void wallTimeChart(Ctx& ctx, const std::vector<ParetoPoint>& a) {
  std::vector<double> wx, wy, ex, ey;
  for (const auto& p : a) {
    if (!std::isfinite(p.e_peak)) continue;
    (p.method == "event" ? ex : wx).push_back(std::log10(std::max(1e-3, p.r.wall)));
    (p.method == "event" ? ey : wy).push_back(log10Error(p));
  }
  ctx.plot("accuracy_pareto_wall.png",
                 {{wx, wy, palette(0), "snap-back runs", true, false},
                  {ex, ey, palette(3), "event solver (exact quasi-static)", true, false}},
                 "A against wall time (1 thread, loaded 2-vCPU VM)", "log10 wall seconds",
                 "log10 max(|peak/peak_ref - 1|, |d - d_ref|)");
}

// `perigrain verify --pareto`: the data the solver.accuracy presets are chosen
// from, in two parts that run at the same time (one OpenMP thread per run each):
//  A. the front: the default scene at 4 x 4 D (its 16 nodes/D, notch W/8, phi 0.5,
//     psi 0.25, seed 1: 64 x 64 nodes) over loading rate x kappa_fraction x
//     damping, against a fine snap-back reference (rate 1e-6, kappa 0.0025) and
//     the exact quasi-static event solver;
//  B. the selection: the default scene itself (8 x 8 D, 128 x 128: the quick
//     start) at the points along A's front, the three presets (run through
//     --set solver.accuracy=..., so that the scene resolution is what is
//     measured) and the settings before the presets, against the exact
//     quasi-static event solver on it (what the presets' tolerances are stated
//     against), with a slow snap-back run (rate 2e-6, damping 1) as a second point.
// Errors: |peak/peak_ref - 1|, |d - d_ref| and the crack-path distance (mean
// |y_c - y_c,ref| in dx); cost: kernel passes (noise-free), wall seconds (noisy).
void checkPareto(Ctx& ctx) {
  note("7. accuracy presets: the accuracy-against-cost front\n");
  ParetoPoint ref_a = paretoReference("pareto_small", smallParetoScene(), kSmallRefRate, kSmallRefKappa);
  std::vector<ParetoPoint> a = smallParetoPoints();
  // B's reference: the exact quasi-static event solver. Not a candidate (its cost
  // is solves, not kernel passes).
  ParetoPoint ev_b = paretoPoint("pareto_default", kDefaultParetoScene, 0, 0, 0, "", "event");
  std::vector<ParetoPoint> b = defaultSceneParetoPoints();
  // The slow snap-back run of the default scene: critically damped, its grips'
  // drag adds to the reaction, so it is not B's reference (docs/accuracy.md Sec. 7);
  // scored against the event solver like the candidates, and not one of them.
  ParetoPoint slow_b = paretoReference("pareto_default", kDefaultParetoScene, kDefaultSlowRate, kDefaultSlowKappa);
  slow_b.label = fmt::format("slow snap-back (rate {} kappa {} damping 1)", kDefaultSlowRate, kDefaultSlowKappa);
  ctx.runs_total = static_cast<int>(a.size() + b.size()) + 3;  // with ref_a, ev_b and slow_b
  std::thread part_b([&] {
    runPoint(ctx, ev_b);
    runPoints(ctx, b);
    runPoint(ctx, slow_b);
  });
  runPoint(ctx, ref_a);
  runPoints(ctx, a);
  part_b.join();

  const std::vector<double> slow_path = crackPathOf(slow_b.r);
  const ordered_json aj = scorePoints(a, ref_a.r), bj = scorePoints(b, ev_b.r, slow_path);
  std::vector<ParetoPoint> slow_only = {slow_b};
  const ordered_json slow_j = scorePoints(slow_only, ev_b.r).at(0);
  checkSmallReference(ctx, a, ref_a);
  const ordered_json pj = checkPresets(ctx, b, ev_b.r);
  const ordered_json paths = defaultScenePaths(slow_only[0], b);
  ctx.series["pareto"] = {
      {"small", {{"reference", referenceJson(ref_a)}, {"points", aj}}},
      {"default_scene", {{"reference", referenceJson(ev_b)}, {"slow_snapback", slow_j}, {"points", bj}}},
      {"default_scene_paths", paths},
      {"presets", pj}};
  paretoChart(ctx, "accuracy_pareto.png", a, "A: default scene cut to 4x4 D (64x64), ref. rate 1e-6");
  paretoChart(ctx, "accuracy_pareto_default_scene.png", b, "B: default scene 8x8 D (128x128), ref. event solver");
  pathDistanceChart(ctx, a, b);
  wallTimeChart(ctx, a);
}

// The sections of `verify` (quick and --full), in the order they run.
constexpr const char* kSections[] = {"elasticity", "fracture_energy", "lefm", "composites", "stability", "snapback"};

ordered_json checkJson(const Check& c) {
  ordered_json j;
  j["name"] = c.name;
  j["measured"] = c.measured;
  j["reference"] = std::isfinite(c.reference_hi) ? ordered_json{c.reference, c.reference_hi} : ordered_json(c.reference);
  j["tolerance"] = c.tolerance;
  j["tolerance_kind"] = c.kind;
  j["pass"] = c.pass;
  j["reference_is"] = c.reference_is;
  j["tolerance_why"] = c.tolerance_why;
  return j;
}

// verify.json's "plots": every chart's series (NaN breaks a line; JSON null), for
// share/perigrain/verify/figures.py.
ordered_json plotsJson(const std::vector<Ctx::Plot>& plots) {
  ordered_json out = ordered_json::array();
  for (const auto& p : plots) {
    ordered_json series = ordered_json::array();
    for (const auto& s : p.series)
      series.push_back({{"label", s.label},
                        {"color", s.color},
                        {"markers", s.markers},
                        {"line", s.line},
                        {"x", s.x},
                        {"y", s.y}});
    out.push_back({{"file", p.file}, {"title", p.title}, {"x_label", p.x_label}, {"y_label", p.y_label},
                   {"series", series}});
  }
  return out;
}

// The charts with matplotlib (PNG + SVG) from verify.json; where that cannot run, one
// line says how to draw them later (verify.json holds their data).
void drawVerifyFigures(const Ctx& ctx) {
  if (ctx.plots.empty()) return;
  drawFigures("perigrain verify", "verify/figures.py", {(ctx.out / "verify.json").string()},
              fmt::format("the {} charts (accuracy_*.png/.svg)", ctx.plots.size()));
}

int runVerify(bool full, bool pareto, bool reuse, const std::string& out_dir, const std::string& only) {
  Ctx ctx;
  ctx.full = full;
  ctx.reuse = reuse;
  ctx.out = out_dir;
  ctx.exe = selfExe();
  fs::create_directories(ctx.out);
  const auto t0 = ctx.t0;
  ordered_json timing;
  ctx.sections = pareto ? 1 : only.empty() ? static_cast<int>(std::size(kSections)) : 1;
  auto timed = [&](const char* name, auto&& f) {
    if (!only.empty() && only != name) return;
    ++ctx.section;
    note("verify: section %d of %d (%s), %zu checks so far, %s\n", ctx.section, ctx.sections, name, ctx.checks.size(),
         ctx.elapsedText().c_str());
    const auto t = std::chrono::steady_clock::now();
    f();
    timing[name] = secondsSince(t);
  };
  double g_row = 1.0;
  if (pareto) {
    timed("pareto", [&] { checkPareto(ctx); });
  } else {
    timed("elasticity", [&] { checkElasticity(ctx); });
    timed("fracture_energy", [&] { checkFractureEnergy(ctx, g_row); });
    timed("lefm", [&] { checkLefm(ctx, g_row); });
    timed("composites", [&] { checkComposites(ctx); });
    timed("stability", [&] { checkStability(ctx); });
    timed("snapback", [&] { checkSnapback(ctx); });
  }
  int failed = 0;
  ordered_json checks = ordered_json::array();
  for (const auto& c : ctx.checks) {
    failed += !c.pass;
    checks.push_back(checkJson(c));
  }
  const char* mode = pareto ? "pareto" : full ? "full" : "quick";
  ordered_json j;
  j["version"] = "perigrain verify 1";
  j["mode"] = mode;
  j["passed"] = failed == 0;
  j["checks_failed"] = failed;
  j["checks_total"] = ctx.checks.size();
  j["wall_seconds"] = secondsSince(t0);
  j["section_seconds"] = timing;
  j["checks"] = checks;
  j["series"] = ctx.series;
  j["runs"] = ctx.runs;
  j["figures"] = ctx.figures;
  j["plots"] = plotsJson(ctx.plots);
  writeFileAtomic((ctx.out / "verify.json").string(), j.dump(2) + "\n");
  drawVerifyFigures(ctx);
  std::fprintf(stderr, "perigrain verify (%s): %d of %zu checks failed, %.1f s; %s\n", mode, failed,
               ctx.checks.size(), secondsSince(t0), (ctx.out / "verify.json").c_str());
  return failed == 0 ? 0 : 1;
}

struct VerifyOptions {
  bool quick = false, full = false, pareto = false, reference = false, quasi_static = false, reuse = false,
       quiet = false;
  std::string out = "out/verify";
  std::string reference_dir = "out/reference";
  std::string only;
  int jobs = 2;
  std::vector<std::string> sets;
};

void addVerifyOptions(CLI::App* v, VerifyOptions& o) {
  v->add_flag("--quick", o.quick, "Small plates, < ~60 s on one core (the CI test)");
  v->add_flag("--full", o.full, "The larger sweeps (minutes)");
  v->add_flag("--pareto", o.pareto,
              "The accuracy-against-cost sweep the solver.accuracy presets are chosen from (tens of minutes)");
  v->add_flag("--reference", o.reference,
              "The event solver's exact quasi-static reference runs for the snap-back validation (phi x psi x "
              "packings at 16 nodes per diameter, one sample at 50; tens of minutes; --out default out/reference)");
  v->add_flag("--quasi-static", o.quasi_static,
              "Is the snap-back control quasi-static? The scene zoo (termination, true equilibria, kappa-sized "
              "relaxations) and the presets against the event solver's runs of --reference-dir (made if missing); "
              "with --quick the small zoo scenes only (--out default out/quasi_static)");
  v->add_option("--reference-dir", o.reference_dir, "--quasi-static: where the --reference runs are (or go)")
      ->capture_default_str();
  v->add_option("--jobs", o.jobs, "--reference, --quasi-static: runs at a time, one thread each")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  v->add_flag("--reuse", o.reuse,
              "Reuse a run under --out/runs/ whose scene.resolved.toml equals this build's for the same settings "
              "(same physics) instead of running it again");
  v->add_flag("--quiet", o.quiet,
              "--quick, --full, --pareto: no progress lines and no passing checks (failures, errors and the result "
              "line stay)");
  v->add_option("--out", o.out, "Output directory (verify.json, accuracy_*.png, runs/)")->capture_default_str();
  v->add_option("--only", o.only, "Run one section: elasticity, fracture_energy, lefm, composites, stability, snapback");
  v->add_option("--set", o.sets,
                "--quasi-static: KEY=VALUE scene override for every zoo and validation run (repeatable), e.g. "
                "solver.relaxation=adr");
}

// Runs one mode of verify: an exception is reported and exits 1, a non-zero code exits with it.
template <class Mode>
void runMode(Mode&& mode) {
  int code;
  try {
    code = mode();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "perigrain verify: error: %s\n", e.what());
    code = 1;
  }
  if (code != 0) throw CLI::RuntimeError(code);
}

// Exits 2 on modes that exclude each other and on an unknown --only section.
void checkVerifyOptions(const VerifyOptions& o) {
  if (o.full + o.pareto + o.reference + o.quasi_static > 1 || (o.quick && (o.full || o.pareto || o.reference))) {
    std::fprintf(stderr, "perigrain verify: --full, --pareto, --reference and --quasi-static exclude each other "
                         "(--quick goes alone or with --quasi-static)\n");
    throw CLI::RuntimeError(2);
  }
  if (!o.sets.empty() && !o.quasi_static) {
    std::fprintf(stderr, "perigrain verify: --set goes with --quasi-static only\n");
    throw CLI::RuntimeError(2);
  }
  for (const auto& kv : o.sets)
    if (kv.find('=') == std::string::npos || kv.front() == '=') {
      std::fprintf(stderr, "perigrain verify: --set %s: expected KEY=VALUE (a scene key, as for perigrain run --set)\n",
                   kv.c_str());
      throw CLI::RuntimeError(2);
    }
  if (!o.only.empty() && !o.quasi_static && !o.reference &&
      std::none_of(std::begin(kSections), std::end(kSections), [&](const char* n) { return o.only == n; })) {
    std::fprintf(stderr,
                 "perigrain verify: --only %s: unknown section; allowed: elasticity, fracture_energy, lefm, "
                 "composites, stability, snapback\n",
                 o.only.c_str());
    throw CLI::RuntimeError(2);
  }
}

}  // namespace

void addVerifyCommand(CLI::App& app) {
  auto o = std::make_shared<VerifyOptions>();
  CLI::App* v = app.add_subcommand("verify", "Check the physics against closed forms and exact lattice sums");
  addVerifyOptions(v, *o);
  v->callback([o, v] {
    checkVerifyOptions(*o);
    // --quasi-static and --reference write elsewhere unless --out is given.
    auto out_or = [&](const char* fallback) { return v->count("--out") ? o->out : std::string(fallback); };
    if (o->quasi_static) {
      runMode([&] {
        QuasiStaticOptions q;
        q.out = out_or("out/quasi_static");
        q.reference = o->reference_dir;
        q.quick = o->quick;
        q.reuse = o->reuse;
        q.jobs = o->jobs;
        q.sets = o->sets;
        return runQuasiStatic(q);
      });
    } else if (o->reference) {
      runMode([&] { return runReference({out_or("out/reference"), o->reuse, o->jobs}); });
    } else {
      g_quiet = o->quiet;
      runMode([&] { return runVerify(o->full, o->pareto, o->reuse, o->out, o->only); });
    }
  });
}

}  // namespace perigrain
