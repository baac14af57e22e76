#include "harness/scene/scene_schema.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <type_traits>

#include "harness/scene/scene_text.hpp"
#include "layouts/layout_registry.hpp"

namespace perigrain {

namespace {

// ---------------------------------------------------------------- members <-> values

template <class T>
std::optional<SceneValue> toValue(const T& member) {
  if constexpr (std::is_same_v<T, std::optional<double>>) {
    return member ? std::optional<SceneValue>(*member) : std::nullopt;
  } else if constexpr (std::is_same_v<T, bool> || std::is_same_v<T, double> || std::is_same_v<T, std::string>) {
    return SceneValue(member);
  } else {
    static_assert(std::is_integral_v<T>);
    return SceneValue(static_cast<std::int64_t>(member));
  }
}

template <class T>
void fromValue(T& member, const SceneValue& v) {
  if constexpr (std::is_same_v<T, std::optional<double>>) {
    member = std::get<double>(v);
  } else if constexpr (std::is_same_v<T, bool> || std::is_same_v<T, double> || std::is_same_v<T, std::string>) {
    member = std::get<T>(v);
  } else {
    member = static_cast<T>(std::get<std::int64_t>(v));
  }
}

#define PG_FIELD(path)                                                                 \
  [](const Scene& s) -> std::optional<SceneValue> { return toValue(s.path); },        \
      [](Scene& s, const SceneValue& v) { fromValue(s.path, v); }
// A check on the value x (double or int64) of the row; `s` is the scene read so far.
#define PG_NUMBER_OK(expr) \
  [](const SceneValue& value, const Scene& s) { const double x = std::get<double>(value); (void)s; return (expr); }
#define PG_INTEGER_OK(expr) \
  [](const SceneValue& value, const Scene& s) { const std::int64_t x = std::get<std::int64_t>(value); (void)s; return (expr); }

bool positiveFinite(double v) { return v > 0 && std::isfinite(v); }

constexpr SceneKind kNumber = SceneKind::Number, kInteger = SceneKind::Integer, kString = SceneKind::String,
                    kBoolean = SceneKind::Boolean;

// Whether a resolved value is the preset's: parseScene copies the preset's double
// (an SI rate through one division, redone identically here), so equal to rounding.
std::string fromPreset(const Scene& s, double value, double (*preset)(const AccuracyPreset&, const Scene&),
                       std::string_view otherwise) {
  const AccuracyPreset* p = findAccuracyPreset(s.solver.accuracy);
  return p && isPresetValue(value, preset(*p, s)) ? fmt::format("from solver.accuracy = {}", tomlString(p->name))
                                                  : std::string(otherwise);
}

double presetRate(const AccuracyPreset& p, const Scene& s) { return p.strain_rate / presetTimeUnit(s); }
double presetKappa(const AccuracyPreset& p, const Scene&) { return p.kappa_fraction; }
double presetDamping(const AccuracyPreset& p, const Scene&) { return p.damping; }
double presetTolerance(const AccuracyPreset& p, const Scene&) { return p.equilibrium_tolerance; }

// The paper's inter-phase rule for an absent E or G (Sec. 2): E = min(Ea, Eb),
// K = (Ka + Kb)/2, G = K^2/E; written as a comment in the resolved scene.
std::string ruleE(const PhaseSpec& a, const PhaseSpec& b) {
  return fmt::format("# E = {}  (rule: min of the two phases)", tomlDouble(std::min(a.E, b.E)));
}
std::string ruleG(const PhaseSpec& a, const PhaseSpec& b, const PairSpec& p) {
  const double e = p.E.value_or(std::min(a.E, b.E));
  const double k = 0.5 * (std::sqrt(a.E * a.G) + std::sqrt(b.E * b.G));
  return fmt::format("# G = {}  (rule: K = mean of the two phases' K, G = K^2/E)", tomlDouble(k * k / e));
}

const SceneKey kKeys[] = {
    // [sample]
    {"sample.width", kNumber, "sample width in mean grain diameters D", "0 < width <= 1000 (mean grain diameters)",
     PG_FIELD(sample.width), PG_NUMBER_OK(x > 0 && x <= 1000)},
    {"sample.height", kNumber, "sample height in mean grain diameters D", "0 < height <= 1000 (mean grain diameters)",
     PG_FIELD(sample.height), PG_NUMBER_OK(x > 0 && x <= 1000)},
    {"sample.nodes_per_diameter", kInteger, "grid resolution: dx = D / nodes_per_diameter (the paper: ~50)",
     "4 <= nodes_per_diameter <= 400", PG_FIELD(sample.nodes_per_diameter), PG_INTEGER_OK(x >= 4 && x <= 400), {},
     SceneDefault::kMember, nullptr,
     [](const Scene& s) { return fmt::format("dx = 1/{}", s.sample.nodes_per_diameter); }},
    {"sample.horizon", kNumber, "m = h/dx; bonds with |xi| <= m dx (28 neighbours at m = 3)",
     "1 <= horizon <= 8 (in node spacings)", PG_FIELD(sample.horizon), PG_NUMBER_OK(x >= 1 && x <= 8), {},
     SceneDefault::kMember, nullptr, [](const Scene&) { return std::string("m = h/dx"); }},
    {"sample.notch_length", kNumber, "notch from the left edge at mid-height, in D (cuts bonds; no node removed)", "",
     PG_FIELD(sample.notch_length), PG_NUMBER_OK(x >= 0 && x < s.sample.width), {}, SceneDefault::kMember,
     [](const Scene& s) { return fmt::format("0 <= notch_length < width (= {})", tomlDouble(s.sample.width)); }},
    // [sample.grains]
    {"sample.grains.phi", kNumber, "grain area fraction after shrinking the packing", "0 < phi < 0.9",
     PG_FIELD(sample.grains.phi), PG_NUMBER_OK(x > 0 && x < 0.9)},
    {"sample.grains.seed", kInteger, "seed of the generated packing (the same seed gives the same packing)",
     "seed >= 0", PG_FIELD(sample.grains.seed), PG_INTEGER_OK(x >= 0)},
    {"sample.grains.packing", kString, "a file from `perigrain pack` instead of a generated packing",
     "\"\" (generate) or a readable file, relative to the scene file's directory", PG_FIELD(sample.grains.packing),
     nullptr, {}, SceneDefault::kMember, nullptr,
     [](const Scene& s) { return std::string(s.sample.grains.packing.empty() ? "generated" : ""); }},
    {"sample.grains.dispersion", kNumber, "relative spread of the generated radii (uniform in +-dispersion)",
     "0 <= dispersion < 0.5", PG_FIELD(sample.grains.dispersion), PG_NUMBER_OK(x >= 0 && x < 0.5)},
    // [materials]
    {"materials.psi", kNumber, "toughness ratio Kg/Km (K = sqrt(E G)); sets Gg = psi^2 Em Gm / Eg", "0 < psi <= 100",
     PG_FIELD(materials.psi), PG_NUMBER_OK(x > 0 && x <= 100), {}, SceneDefault::kMember, nullptr,
     [](const Scene& s) {
       return std::string(s.materials.psi ? "Kg/Km; derives materials.grain.G"
                                          : "# psi not set: materials.grain.G is given explicitly");
     }},
    {"materials.matrix.E", kNumber, "matrix elastic modulus", "E > 0 (finite)", PG_FIELD(materials.matrix.E),
     PG_NUMBER_OK(positiveFinite(x))},
    {"materials.matrix.G", kNumber, "matrix fracture energy", "G > 0 (finite)", PG_FIELD(materials.matrix.G),
     PG_NUMBER_OK(positiveFinite(x))},
    {"materials.matrix.density", kNumber, "matrix density (node mass = density dx^2)", "density > 0 (finite)",
     PG_FIELD(materials.matrix.density), PG_NUMBER_OK(positiveFinite(x))},
    {"materials.grain.E", kNumber, "grain elastic modulus", "E > 0 (finite)", PG_FIELD(materials.grain.E),
     PG_NUMBER_OK(positiveFinite(x))},
    {"materials.grain.G", kNumber, "grain fracture energy, instead of materials.psi", "G > 0 (finite)",
     [](const Scene& s) -> std::optional<SceneValue> {
       return s.materials.psi ? std::nullopt : std::optional<SceneValue>(s.materials.grain.G);
     },
     [](Scene& s, const SceneValue& v) { s.materials.grain.G = std::get<double>(v); },
     PG_NUMBER_OK(positiveFinite(x)), {}, SceneDefault::kDerivedByPsi, nullptr,
     [](const Scene& s) {
       return fmt::format("# G = {}  (derived from materials.psi: G = psi^2 * Em*Gm/Eg)",
                          tomlDouble(s.materials.grain.G));
     }},
    {"materials.grain.density", kNumber, "grain density", "density > 0 (finite)", PG_FIELD(materials.grain.density),
     PG_NUMBER_OK(positiveFinite(x))},
    {"materials.interface.E", kNumber, "grain-matrix bonds: E (absent: min of the phases)",
     "E > 0 (finite) (absent: the mixing rule)", PG_FIELD(materials.interface.E), PG_NUMBER_OK(positiveFinite(x)),
     {}, SceneDefault::kMixingRule, nullptr,
     [](const Scene& s) { return ruleE(s.materials.matrix, s.materials.grain); }},
    {"materials.interface.G", kNumber, "grain-matrix bonds: G (absent: K = mean of the phases' K)",
     "G > 0 (finite) (absent: the mixing rule)", PG_FIELD(materials.interface.G), PG_NUMBER_OK(positiveFinite(x)),
     {}, SceneDefault::kMixingRule, nullptr,
     [](const Scene& s) { return ruleG(s.materials.matrix, s.materials.grain, s.materials.interface); }},
    {"materials.inter_grain.E", kNumber, "bonds between two different grains: E (absent: the interface rule)",
     "E > 0 (finite) (absent: the mixing rule)", PG_FIELD(materials.inter_grain.E), PG_NUMBER_OK(positiveFinite(x)),
     {}, SceneDefault::kMixingRule, nullptr,
     [](const Scene& s) { return ruleE(s.materials.matrix, s.materials.grain); }},
    {"materials.inter_grain.G", kNumber, "bonds between two different grains: G (absent: the interface rule)",
     "G > 0 (finite) (absent: the mixing rule)", PG_FIELD(materials.inter_grain.G), PG_NUMBER_OK(positiveFinite(x)),
     {}, SceneDefault::kMixingRule, nullptr,
     [](const Scene& s) { return ruleG(s.materials.matrix, s.materials.grain, s.materials.inter_grain); }},
    // [loading]
    {"loading.strain_rate", kNumber, "applied strain per time unit", "strain_rate > 0 (finite)",
     PG_FIELD(loading.strain_rate), PG_NUMBER_OK(positiveFinite(x)), {}, SceneDefault::kPreset, nullptr,
     [](const Scene& s) { return fromPreset(s, s.loading.strain_rate, presetRate, ""); }, presetRate},
    {"loading.max_strain", kNumber, "stop (exit 4) if this strain is reached before failure", "0 < max_strain <= 1",
     PG_FIELD(loading.max_strain), PG_NUMBER_OK(x > 0 && x <= 1)},
    {"loading.elastic_jump", kBoolean,
     "skip elastic loading: scale each equilibrium until the most loaded bond is at 98% of s0", "true or false",
     PG_FIELD(loading.elastic_jump)},
    // [solver]
    {"solver.method", kString, "\"snapback\" (the paper's control) or \"event\" (the exact quasi-static reference)",
     "", PG_FIELD(solver.method), nullptr, "snapback|event"},
    {"solver.kappa_fraction", kNumber, "kappa = energy of a crack over this fraction of the width (f W Gm)",
     "0 < kappa_fraction <= 1", PG_FIELD(solver.kappa_fraction), PG_NUMBER_OK(x > 0 && x <= 1), {},
     SceneDefault::kPreset, nullptr,
     [](const Scene& s) { return fromPreset(s, s.solver.kappa_fraction, presetKappa, "of the sample width"); },
     presetKappa},
    {"solver.damping", kNumber, "global viscous damping, fraction of critical for the lowest mode",
     "0 <= damping <= 100 (fraction of critical)", PG_FIELD(solver.damping), PG_NUMBER_OK(x >= 0 && x <= 100), {},
     SceneDefault::kPreset, nullptr,
     [](const Scene& s) {
       return fromPreset(s, s.solver.damping, presetDamping, "fraction of the critical damping of the lowest mode");
     },
     presetDamping},
    {"solver.relax_fraction", kNumber, "on each snap-back the applied strain is cut by this fraction, then held",
     "0 < relax_fraction < 1", PG_FIELD(solver.relax_fraction), PG_NUMBER_OK(x > 0 && x < 1)},
    {"solver.equilibrium_tolerance", kNumber,
     "equilibrium: the largest out-of-balance force of a free node below this x sigma_m dx",
     "0 < equilibrium_tolerance <= 0.1", PG_FIELD(solver.equilibrium_tolerance), PG_NUMBER_OK(x > 0 && x <= 0.1),
     {}, SceneDefault::kPreset, nullptr,
     [](const Scene& s) {
       return fromPreset(s, s.solver.equilibrium_tolerance, presetTolerance, "of sigma_m dx");
     },
     presetTolerance},
    {"solver.relaxation", kString,
     "the states held at a fixed strain: \"viscous\" (damped velocity-Verlet, as the loading) or \"adr\" "
     "(adaptive dynamic relaxation)",
     "", PG_FIELD(solver.relaxation), nullptr, "viscous|adr"},
    {"solver.force_dt", kBoolean, "allow dt_factor > 1 (up to 2)", "true or false", PG_FIELD(solver.force_dt)},
    {"solver.dt_factor", kNumber, "dt = factor x the Silling-Askari dt_crit", "", PG_FIELD(solver.dt_factor),
     PG_NUMBER_OK(x > 0 && x <= (s.solver.force_dt ? 2.0 : 1.0)), {}, SceneDefault::kMember,
     [](const Scene& s) {
       return std::string(s.solver.force_dt ? "0 < dt_factor <= 2 (with force_dt = true)"
                                            : "0 < dt_factor <= 1 (up to 2 with solver.force_dt = true)");
     }},
    {"solver.max_steps", kInteger, "hard step limit (exit 4)", "max_steps >= 1", PG_FIELD(solver.max_steps),
     PG_INTEGER_OK(x >= 1)},
    {"solver.accuracy", kString, "preset for strain_rate, kappa_fraction and damping where the scene leaves them out",
     "", PG_FIELD(solver.accuracy), nullptr, "fast|default|fine"},
    {"solver.layout", kString, "bond storage of the kernel (same results, different speed); --layout overrides", "",
     PG_FIELD(solver.layout), nullptr, kLayoutChoices},
    {"solver.cg_tolerance", kNumber, "event solver: residual ||K u - f|| / ||f||", "1e-14 <= cg_tolerance <= 1e-3",
     PG_FIELD(solver.cg_tolerance), PG_NUMBER_OK(x >= 1e-14 && x <= 1e-3), {}, SceneDefault::kMember, nullptr,
     [](const Scene&) { return std::string("event solver: ||K u - f|| / ||f||"); }},
    {"solver.event_preconditioner", kString, "event solver: sparse LDL' factor downdated per break (CHOLMOD), or PCG with IC / Jacobi", "",
     PG_FIELD(solver.event_preconditioner), nullptr, "cholesky|ic|jacobi"},
    {"solver.event_operator", kString, "event solver: assembled stiffness or matrix-free products", "",
     PG_FIELD(solver.event_operator), nullptr, "assembled|matrix_free"},
    // [units]
    {"units.system", kString, "\"SI\": E in Pa, G in J/m^2, density in kg/m^3, strain_rate in 1/s", "",
     PG_FIELD(units.system), nullptr, "nondimensional|SI"},
    {"units.mean_diameter", kNumber, "the mean grain diameter D in metres (SI only)",
     "mean_diameter > 0 (finite, metres)", PG_FIELD(units.mean_diameter), PG_NUMBER_OK(positiveFinite(x)), {},
     SceneDefault::kMember, nullptr,
     [](const Scene& s) { return std::string(s.units.system == "SI" ? "metres" : "unused (nondimensional)"); }},
    // [output]
    {"output.snapshots", kInteger, "intermediate snapshots as the crack advances (plus the final state)",
     "0 <= snapshots <= 10000", PG_FIELD(output.snapshots), PG_INTEGER_OK(x >= 0 && x <= 10000)},
    {"output.history_every", kInteger, "history row interval (steps)", "", PG_FIELD(output.history_every),
     PG_INTEGER_OK(x >= 1 && x <= INT_MAX), {}, SceneDefault::kMember,
     [](const Scene&) { return fmt::format("1 <= history_every <= {}", INT_MAX); }},
    {"output.checkpoint_every", kInteger, "checkpoint interval in steps (0 = off), for --restart",
     "0 <= checkpoint_every <= 9223372036854775807 (0 = off)", PG_FIELD(output.checkpoint_every),
     PG_INTEGER_OK(x >= 0)},
    {"output.checkpoint_minutes", kNumber, "checkpoint interval in wall minutes (0 = off)",
     "0 <= checkpoint_minutes <= 1e6 (finite; 0 = off)", PG_FIELD(output.checkpoint_minutes),
     PG_NUMBER_OK(std::isfinite(x) && x >= 0 && x <= 1e6)},
};

#undef PG_FIELD
#undef PG_NUMBER_OK
#undef PG_INTEGER_OK

constexpr std::string_view kSections[] = {
    "sample",          "sample.grains",       "materials",             "materials.matrix",
    "materials.grain", "materials.interface", "materials.inter_grain", "loading",
    "solver",          "units",               "output"};

std::string valueText(const SceneValue& v) {
  return std::visit(
      [](const auto& x) -> std::string {
        using T = std::decay_t<decltype(x)>;
        if constexpr (std::is_same_v<T, double>) return tomlDouble(x);
        if constexpr (std::is_same_v<T, std::int64_t>) return fmt::format("{}", x);
        if constexpr (std::is_same_v<T, std::string>) return tomlString(x);
        if constexpr (std::is_same_v<T, bool>) return x ? "true" : "false";
      },
      v);
}

// Text for a Markdown table cell: a '|' of the text is escaped.
std::string cell(std::string_view text) {
  std::string out;
  for (char c : text) out += c == '|' ? std::string("\\|") : std::string(1, c);
  return out;
}

}  // namespace

std::span<const SceneKey> sceneKeys() { return kKeys; }
std::span<const std::string_view> sceneSections() { return kSections; }

const SceneKey* findSceneKey(std::string_view key) {
  for (const auto& k : kKeys)
    if (k.key == key) return &k;
  return nullptr;
}

bool isSceneSection(std::string_view name) {
  return std::find(std::begin(kSections), std::end(kSections), name) != std::end(kSections);
}

std::string sceneValueText(const SceneValue& v) { return valueText(v); }

std::string sceneKeysMarkdown() {
  const Scene defaults = defaultScene();
  const AccuracyPreset& preset = *findAccuracyPreset(defaults.solver.accuracy);
  std::string out = "| key | default | allowed | meaning |\n|---|---|---|---|\n";
  for (const auto& k : kKeys) {
    std::string def;
    switch (k.default_from) {
      case SceneDefault::kMember: def = valueText(*k.get(defaults)); break;
      case SceneDefault::kPreset:
        def = fmt::format("solver.accuracy (\"{}\": {})", preset.name, tomlDouble(k.preset(preset, defaults)));
        break;
      case SceneDefault::kMixingRule: def = "mixing rule"; break;
      case SceneDefault::kDerivedByPsi: def = "from psi"; break;
    }
    std::string allowed = k.allowedFor(defaults);
    if (!k.choices.empty()) {
      allowed.clear();
      for (std::string_view rest = k.choices; !rest.empty();) {
        const auto bar = rest.find('|');
        allowed += fmt::format("{}`\"{}\"`", allowed.empty() ? "" : ", ", rest.substr(0, bar));
        rest = bar == std::string_view::npos ? std::string_view{} : rest.substr(bar + 1);
      }
    }
    out += fmt::format("| `{}` | {} | {} | {} |\n", k.key, cell(def), cell(allowed), cell(k.doc));
  }
  return out;
}

}  // namespace perigrain
