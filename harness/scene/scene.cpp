// Scene parsing: TOML (toml++) -> Scene, with --set overrides, strict validation
// (unknown keys are errors, because a misspelt key silently taking its default
// is the worst kind of wrong run), and the resolved dump written next to results.
#include "harness/scene/scene.hpp"

#include <fmt/format.h>

#include <toml++/toml.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>
#include <utility>

namespace perigrain {

namespace fs = std::filesystem;

namespace {

// ---------------------------------------------------------------- embedded default

// The default run. examples/default.toml is a byte-for-byte copy (a test checks it).
constexpr std::string_view kDefaultSceneText = R"toml(# PeriGrain default scene: a notched rectangular sample of disks ("grains")
# cemented in a matrix, pulled in tension until it breaks (paper, section 4).
# Every key is optional: a missing key takes the value shown here. Unknown keys
# are errors. Units are nondimensional: lengths in mean grain diameters D,
# the matrix modulus Em = 1 and density 1 (time unit D / sqrt(Em / rho)), and a
# matrix fracture energy Gm = 1e-6 Em D, which puts the critical stretch at a
# fraction of a percent: a small-strain brittle regime in which the crack
# pattern depends on psi and phi only, and stresses are reported over sigma_m.
# Any key can be overridden on the command line: --set sample.grains.phi=0.3

[sample]
# Sample size, in mean grain diameters.
width = 8.0
height = 8.0
# Grid resolution: the node spacing is dx = 1 / nodes_per_diameter. The paper
# uses about 50; 16 is a quick run.
nodes_per_diameter = 16
# Peridynamic horizon as a multiple of the node spacing: m = h / dx.
horizon = 3.0
# Length of the notch cut from the left edge at mid-height, in mean grain
# diameters: it makes the crack start there rather than at a random spot.
notch_length = 1.0

[sample.grains]
# Grain area (solid) fraction; the paper uses 0.3, 0.5 and 0.7.
phi = 0.5
# Seed of the packing generator: the same seed gives the same packing.
seed = 1
# Packing file to read instead of generating one ("" = generate). A relative
# path is relative to the directory of this scene file.
packing = ""
# Relative spread of the grain radii: a slight dispersion avoids local
# crystallisation of the packing.
dispersion = 0.15

[materials]
# Toughness ratio psi = Kg / Km, with the toughness K = sqrt(E G) of a phase.
# It sets the grain fracture energy Gg = psi^2 Em Gm / Eg (= psi^2 Gm for equal
# moduli). psi < 1: soft grains, the crack goes through them; psi > 1: hard
# grains, the crack goes around them. Remove psi to give materials.grain.G
# directly (giving both is an error).
psi = 0.25

[materials.matrix]
E = 1.0        # elastic modulus
G = 1e-6       # fracture energy
density = 1.0  # node mass = density * dx^2

[materials.grain]
E = 1.0
# G is derived from materials.psi.
density = 1.0

# Bonds between two phases follow the paper's rule unless E and/or G are given
# here: E = min(Ea, Eb) and K = (Ka + Kb) / 2.
[materials.interface]    # matrix-grain bonds

[materials.inter_grain]  # bonds between two different grains

[loading]
# Applied tensile strain rate (per time unit), and the strain at which the
# run stops unfinished. strain_rate is left to solver.accuracy ("default":
# 7e-6); a value given here wins over the preset.
# strain_rate = 7e-6
max_strain = 0.05
# Skip the linear elastic ramp: the equilibrium at a small probe strain is
# scaled (the response is linear before the first break) until the most
# loaded bond reaches 95% of its critical stretch.
elastic_jump = true

[solver]
# "snapback": quasi-static loading by snap-back (paper, section 3): the applied
# strain is relaxed each time the energy released by cracking reaches kappa.
# "event": event-driven loading from one bond failure to the next.
method = "snapback"
# kappa is the energy needed to propagate a crack over this fraction of the
# sample width (the paper uses 1 %). Smaller is more quasi-static and slower.
# Left to solver.accuracy ("default": 0.05); a value given here wins.
# kappa_fraction = 0.05
# Global viscous damping of the velocity-Verlet dynamics, as a fraction of the
# critical damping of the sample's lowest mode (1 = critical). Left to
# solver.accuracy ("default": 0.5); a value given here wins.
# damping = 0.5
# Snap-back rule: each time kappa is released, the applied strain is reduced
# by this fraction and held until equilibrium (kinetic energy below
# equilibrium_tolerance times the elastic energy), then loading resumes.
relax_fraction = 0.1
equilibrium_tolerance = 1e-4
# Time step as a fraction of the stable time step; above 1 only with
# force_dt = true (up to 2), for experiments.
dt_factor = 0.7
force_dt = false
# Hard limit on the number of time steps.
max_steps = 2000000
# Accuracy preset: "fast", "default" or "fine". It sets loading.strain_rate,
# solver.kappa_fraction and solver.damping (those the scene does not give) to
# the cheapest measured point that keeps the peak stress of this scene within
# 20% / 5% / 2% of a slow reference, d within 0.05 / 0.03 / 0.02
# (docs/accuracy.md, section 7): fast = 2e-5, 0.05, 0.3; default = 7e-6,
# 0.05, 0.5; fine = 5e-6, 0.05, 0.5. Taller samples lag more (rate x height).
accuracy = "default"
# Bond storage layout of the kernel: "csr", "stencil" or "mask" (same results,
# different speed).
layout = "stencil"
# Arithmetic of the force pass: "exact" (IEEE double sqrt and divide) or
# "fast" (single-precision sqrt and divide refined by two Newton steps in
# double; deterministic across layouts, threads and ranks, but not bitwise
# exact mode; docs/performance.md, "Fast mode"). Snap-back solver only.
precision = "exact"

[output]
# Intermediate damage snapshots, spaced as the crack crosses the sample; the
# final state is always written (0 = final state only).
snapshots = 10
# Write one line of stress-strain history every this many steps.
history_every = 50
# Checkpoints for `perigrain run --restart DIR` (DIR/ckpt.bin, the previous one
# kept as ckpt.prev.bin): every this many steps (0 = off) and whenever this many
# minutes of wall time have passed since the last one (0 = off). A run stopped by
# SIGINT/SIGTERM always writes one; a run that ends removes them.
checkpoint_every = 0
checkpoint_minutes = 10
)toml";

// ---------------------------------------------------------------- schema

enum class Kind { Number, Integer, String, Boolean };

struct KeyInfo {
  std::string_view key;  // full dotted key
  Kind kind;
};

// Every table a scene may contain. A section may be empty or absent.
constexpr std::string_view kSections[] = {
    "sample",          "sample.grains",       "materials", "materials.matrix",
    "materials.grain", "materials.interface", "materials.inter_grain", "loading",
    "solver",          "output",              "units"};

constexpr KeyInfo kKeys[] = {
    {"sample.width", Kind::Number},
    {"sample.height", Kind::Number},
    {"sample.nodes_per_diameter", Kind::Integer},
    {"sample.horizon", Kind::Number},
    {"sample.notch_length", Kind::Number},
    {"sample.grains.phi", Kind::Number},
    {"sample.grains.seed", Kind::Integer},
    {"sample.grains.packing", Kind::String},
    {"sample.grains.dispersion", Kind::Number},
    {"materials.psi", Kind::Number},
    {"materials.matrix.E", Kind::Number},
    {"materials.matrix.G", Kind::Number},
    {"materials.matrix.density", Kind::Number},
    {"materials.grain.E", Kind::Number},
    {"materials.grain.G", Kind::Number},
    {"materials.grain.density", Kind::Number},
    {"materials.interface.E", Kind::Number},
    {"materials.interface.G", Kind::Number},
    {"materials.inter_grain.E", Kind::Number},
    {"materials.inter_grain.G", Kind::Number},
    {"loading.strain_rate", Kind::Number},
    {"loading.max_strain", Kind::Number},
    {"loading.elastic_jump", Kind::Boolean},
    {"solver.method", Kind::String},
    {"solver.kappa_fraction", Kind::Number},
    {"solver.damping", Kind::Number},
    {"solver.relax_fraction", Kind::Number},
    {"solver.equilibrium_tolerance", Kind::Number},
    {"solver.dt_factor", Kind::Number},
    {"solver.force_dt", Kind::Boolean},
    {"solver.max_steps", Kind::Integer},
    {"solver.accuracy", Kind::String},
    {"solver.layout", Kind::String},
    {"solver.precision", Kind::String},
    {"solver.cg_tolerance", Kind::Number},
    {"solver.event_preconditioner", Kind::String},
    {"solver.event_operator", Kind::String},
    {"output.snapshots", Kind::Integer},
    {"output.history_every", Kind::Integer},
    {"output.checkpoint_every", Kind::Integer},
    {"output.checkpoint_minutes", Kind::Number},
    {"units.system", Kind::String},
    {"units.mean_diameter", Kind::Number},
};

constexpr std::string_view kPsiKey = "materials.psi";
constexpr std::string_view kGrainGKey = "materials.grain.G";

std::string join(std::string_view parent, std::string_view child) {
  return parent.empty() ? std::string(child) : fmt::format("{}.{}", parent, child);
}

std::string_view parentOf(std::string_view key) {
  auto dot = key.rfind('.');
  return dot == std::string_view::npos ? std::string_view{} : key.substr(0, dot);
}

std::string_view leafOf(std::string_view key) {
  auto dot = key.rfind('.');
  return dot == std::string_view::npos ? key : key.substr(dot + 1);
}

bool isSection(std::string_view key) {
  return std::find(std::begin(kSections), std::end(kSections), key) != std::end(kSections);
}

const KeyInfo* findKey(std::string_view key) {
  for (const auto& k : kKeys)
    if (k.key == key) return &k;
  return nullptr;
}

// Optimal-string-alignment distance: Levenshtein plus adjacent transpositions,
// so that "widht" is one edit from "width" (the commonest typo).
int editDistance(std::string_view a, std::string_view b) {
  const std::size_t n = a.size(), m = b.size();
  std::vector<std::vector<int>> d(n + 1, std::vector<int>(m + 1));
  for (std::size_t i = 0; i <= n; ++i) d[i][0] = static_cast<int>(i);
  for (std::size_t j = 0; j <= m; ++j) d[0][j] = static_cast<int>(j);
  for (std::size_t i = 1; i <= n; ++i)
    for (std::size_t j = 1; j <= m; ++j) {
      const int cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1])
        d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
    }
  return d[n][m];
}

// " (did you mean 'x'?)" for the closest known name within 2 edits; failing that,
// a known key with the same last component in another section ("phi" under
// [sample] -> sample.grains.phi), since a key in the wrong table is common too.
std::string suggestion(std::string_view unknown, bool want_section) {
  std::string best;
  int best_d = 3;
  auto consider = [&](std::string_view cand) {
    const int d = editDistance(unknown, cand);
    if (d < best_d) best_d = d, best = std::string(cand);
  };
  if (want_section)
    for (auto s : kSections) consider(s);
  else
    for (const auto& k : kKeys) consider(k.key);
  if (best.empty() && !want_section)
    for (const auto& k : kKeys)
      if (leafOf(k.key) == leafOf(unknown)) {
        best = std::string(k.key);
        break;
      }
  return best.empty() ? std::string{} : fmt::format(" (did you mean '{}'?)", best);
}

// "width, height, ..., grains (section)": what may appear in the table `section`.
std::string allowedIn(std::string_view section) {
  std::string out;
  auto add = [&](std::string_view s) { out += out.empty() ? std::string(s) : fmt::format(", {}", s); };
  for (auto s : kSections)
    if (parentOf(s) == section && s != section) add(fmt::format("[{}]", s));
  for (const auto& k : kKeys)
    if (parentOf(k.key) == section) add(leafOf(k.key));
  return out;
}

std::string typeName(const toml::node& n) {
  switch (n.type()) {
    case toml::node_type::table: return "a table";
    case toml::node_type::array: return "an array";
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    default: return "a date/time";
  }
}

std::string kindName(Kind k) {
  switch (k) {
    case Kind::Number: return "a number (integer or float)";
    case Kind::Integer: return "an integer";
    case Kind::String: return "a string";
    case Kind::Boolean: return "a boolean (true or false)";
  }
  return "?";
}

std::string tomlDouble(double v);
std::string tomlString(std::string_view s);

// A value as TOML writes it, for messages ("0.95", "\"abc\""); containers by type.
std::string show(const toml::node& n) {
  if (n.is_table()) return "a table";
  if (n.is_array()) return "an array";
  // toml++ prints 17 significant digits (0.94999999999999996); users wrote 0.95.
  if (const auto* f = n.as_floating_point()) return tomlDouble(f->get());
  if (const auto* t = n.as_string()) return tomlString(t->get());
  std::ostringstream os;
  n.visit([&](const auto& v) { os << v; });
  return os.str();
}

// Shortest text that reads back as the same double, always with a '.' or an
// exponent so TOML keeps it a float.
std::string tomlDouble(double v) {
  std::string s = fmt::format("{}", v);
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";  // 'n': inf, nan
  return s;
}

std::string tomlString(std::string_view s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\t': out += "\\t"; break;
      case '\r': out += "\\r"; break;
      default:
        if (c < 0x20 || c == 0x7f)
          out += fmt::format("\\u{:04X}", c);
        else
          out += static_cast<char>(c);
    }
  }
  return out + "\"";
}

std::string trim(std::string_view s, std::size_t* lead = nullptr) {
  const auto b = s.find_first_not_of(" \t");
  if (b == std::string_view::npos) {
    if (lead) *lead = s.size();
    return {};
  }
  const auto e = s.find_last_not_of(" \t");
  if (lead) *lead = b;
  return std::string(s.substr(b, e - b + 1));
}

// Where an override came from, so errors about its key point at the command line.
struct OverrideOrigin {
  std::string text;  // the whole "key=value" string
  int column = 1;    // 1-based column of the value in text
  bool bare = false; // the value was not valid TOML and was taken as a string
};
using OverrideMap = std::map<std::string, OverrideOrigin, std::less<>>;

// ---------------------------------------------------------------- structure check

struct Unknown {
  std::string key;
  std::string detail;
  toml::source_position pos;
};

// Collects unknown keys/sections and known sections that are not tables, so the
// first one in file order is reported (toml++ tables iterate in key order).
void checkStructure(const toml::table& table, const std::string& path, std::vector<Unknown>& bad) {
  for (const auto& [k, node] : table) {
    const std::string_view name = k.str();
    // A quoted key with a dot ("sample.width" = 1) must not pass for a path:
    // it is unknown, and named with its quotes.
    const bool plain = name.find('.') == std::string_view::npos;
    const std::string full = join(path, plain ? std::string(name) : tomlString(name));
    // Point at the key for unknown names (the key is what is wrong), at the
    // value for a section given a non-table value.
    const auto pos = k.source().begin.line > 0 ? k.source().begin : node.source().begin;
    const std::string where = path.empty() ? "at the top level" : fmt::format("in [{}]", path);
    if (plain && isSection(full)) {
      if (const auto* t = node.as_table())
        checkStructure(*t, full, bad);
      else
        bad.push_back({full,
                       fmt::format("{} = {} has the wrong type: expected a table (section [{}]), allowed keys: {}",
                                   full, show(node), full, allowedIn(full)),
                       pos});
    } else if (!(plain && findKey(full))) {
      const bool as_section = node.is_table();
      bad.push_back({full,
                     fmt::format("unknown {} '{}'{}; allowed {}: {}", as_section ? "section" : "key", full,
                                 suggestion(full, as_section), where, allowedIn(path)),
                     pos});
    }
  }
}

// ---------------------------------------------------------------- reading values

class SceneReader {
 public:
  SceneReader(const toml::table& root, std::string source, const OverrideMap& overrides)
      : root_(root), source_(std::move(source)), overrides_(overrides) {}

  const toml::node* node(std::string_view key) const { return root_.at_path(key).node(); }
  bool has(std::string_view key) const { return node(key) != nullptr; }
  bool fromOverride(std::string_view key) const { return overrides_.find(key) != overrides_.end(); }

  // The error for `key`, located at its value (command line or file), or at the
  // nearest enclosing table when the key is absent (e.g. a cross-key check).
  [[noreturn]] void fail(std::string_view key, const std::string& detail) const {
    if (auto it = overrides_.find(key); it != overrides_.end())
      throw SceneError("--set", 0, it->second.column, std::string(key), detail, it->second.text);
    for (std::string_view k = key; !k.empty(); k = parentOf(k))
      if (const auto* n = node(k); n && n->source().begin.line > 0)
        throw SceneError(source_, static_cast<int>(n->source().begin.line),
                         static_cast<int>(n->source().begin.column), std::string(key), detail);
    throw SceneError(source_, 0, 0, std::string(key), detail);
  }

  [[noreturn]] void failType(std::string_view key, const toml::node& n, Kind want,
                             std::string_view allowed) const {
    const auto it = overrides_.find(key);
    const bool bare = it != overrides_.end() && it->second.bare;
    fail(key, fmt::format("{} = {} has the wrong type: expected {}, allowed {}; got {}{}", key, show(n),
                          kindName(want), allowed, typeName(n),
                          bare ? " (the override value is not a valid TOML value, so it was read as text)" : ""));
  }

  [[noreturn]] void failRange(std::string_view key, const std::string& shown,
                              std::string_view allowed) const {
    fail(key, fmt::format("{} = {} is out of range: allowed {}", key, shown, allowed));
  }

  std::string shown(std::string_view key, const std::string& fallback) const {
    const auto* n = node(key);
    return n ? show(*n) : fallback;
  }

  std::optional<double> number(std::string_view key, std::string_view allowed) const {
    const auto* n = node(key);
    if (!n) return std::nullopt;
    if (const auto* i = n->as_integer()) return static_cast<double>(i->get());
    if (const auto* f = n->as_floating_point()) return f->get();
    failType(key, *n, Kind::Number, allowed);
  }

  // `ok` is written so that NaN fails it (every comparison with NaN is false).
  template <class Pred>
  double number(std::string_view key, double def, std::string_view allowed, Pred ok) const {
    const double v = number(key, allowed).value_or(def);
    if (!ok(v)) failRange(key, shown(key, tomlDouble(v)), allowed);
    return v;
  }

  template <class Pred>
  std::int64_t integer(std::string_view key, std::int64_t def, std::string_view allowed, Pred ok) const {
    std::int64_t v = def;
    if (const auto* n = node(key)) {
      const auto* i = n->as_integer();
      if (!i) failType(key, *n, Kind::Integer, allowed);
      v = i->get();
    }
    if (!ok(v)) failRange(key, shown(key, fmt::format("{}", v)), allowed);
    return v;
  }

  std::string string(std::string_view key, std::string def, std::string_view allowed) const {
    const auto* n = node(key);
    if (!n) return def;
    const auto* s = n->as_string();
    if (!s) failType(key, *n, Kind::String, allowed);
    return s->get();
  }

  std::string choice(std::string_view key, std::string def, std::initializer_list<std::string_view> options) const {
    std::string allowed;
    for (auto o : options) allowed += fmt::format("{}\"{}\"", allowed.empty() ? "one of " : ", ", o);
    std::string v = string(key, std::move(def), allowed);
    if (std::find(options.begin(), options.end(), v) == options.end()) failRange(key, tomlString(v), allowed);
    return v;
  }

  bool boolean(std::string_view key, bool def) const {
    const auto* n = node(key);
    if (!n) return def;
    const auto* b = n->as_boolean();
    if (!b) failType(key, *n, Kind::Boolean, "true or false");
    return b->get();
  }

 private:
  const toml::table& root_;
  std::string source_;
  const OverrideMap& overrides_;
};

bool positiveFinite(double v) { return v > 0 && std::isfinite(v); }

// The solver time unit in the scene's units (1 for nondimensional scenes; SI: the
// seconds of one D / sqrt(Em / rho_m), as toSolverUnits uses), so that a preset's
// solver-unit strain rate is written in the scene's units.
double presetTimeUnit(const Scene& s) {
  if (s.units.system != "SI") return 1.0;
  return s.units.mean_diameter * std::sqrt(s.materials.matrix.density / s.materials.matrix.E);
}

// Whether a resolved value is the preset's: parseScene copies the preset's double
// (an SI rate through one division, redone identically by the callers); a scene
// in solver units has it back through one multiplication, so equal to rounding.
bool isPresetValue(double value, double preset_value) {
  return std::abs(value - preset_value) <= 1e-12 * std::abs(preset_value);
}

// ---------------------------------------------------------------- overrides

// Applies "section.key=value" on top of the parsed file. The value is read as a
// TOML value; text that is not one (a bare word, a path) is taken as a string,
// and so is any value given to a string key, so --set solver.method=event and
// --set sample.grains.packing=p.csv both do what they say.
// TOML 1.0 allows non-ASCII characters only inside strings and comments. Found by
// fuzzing (tests/fuzz/regressions/fuzz_scene/): toml++ 3.3 reaches
// __builtin_unreachable (undefined behaviour) in is_non_ascii_horizontal_whitespace
// for a non-ASCII character where whitespace may appear (e.g. U+021A in "G = \u021a"),
// so such text is refused here, with its position, before toml++ sees it.
// Returns the 1-based line and column (in characters) and the code point of the
// first one, or line 0. Invalid UTF-8 is left to toml++ (it reports it).
struct NonAscii {
  int line = 0, column = 0;
  char32_t code = 0;
};
NonAscii firstNonAsciiOutsideStrings(std::string_view t) {
  int line = 1, column = 0;
  std::size_t i = 0;
  auto at = [&](std::size_t k) { return k < t.size() ? t[k] : '\0'; };
  auto advance = [&](std::size_t k) {  // past byte k, keeping line/column
    const unsigned char c = static_cast<unsigned char>(t[k]);
    if (c == '\n') {
      ++line;
      column = 0;
    } else if ((c & 0xC0) != 0x80) {
      ++column;
    }
  };
  while (i < t.size()) {
    const unsigned char c = static_cast<unsigned char>(t[i]);
    if (c == '#') {
      while (i < t.size() && t[i] != '\n') advance(i++);
    } else if (c == '"' || c == '\'') {
      const bool multi = at(i + 1) == static_cast<char>(c) && at(i + 2) == static_cast<char>(c);
      const std::size_t open = multi ? 3 : 1;
      for (std::size_t k = 0; k < open; ++k) advance(i++);
      while (i < t.size()) {
        if (c == '"' && t[i] == '\\' && i + 1 < t.size()) {
          advance(i++);
          advance(i++);
          continue;
        }
        if (!multi && t[i] == '\n') break;
        if (t[i] == static_cast<char>(c) && (!multi || (at(i + 1) == static_cast<char>(c) && at(i + 2) == static_cast<char>(c)))) {
          for (std::size_t k = 0; k < open; ++k) advance(i++);
          break;
        }
        advance(i++);
      }
    } else if (c >= 0x80) {
      const int len = (c & 0xE0) == 0xC0 ? 2 : (c & 0xF0) == 0xE0 ? 3 : (c & 0xF8) == 0xF0 ? 4 : 0;
      bool valid = len > 0 && i + len <= t.size();
      char32_t code = len == 2 ? c & 0x1F : len == 3 ? c & 0x0F : c & 0x07;
      for (int k = 1; valid && k < len; ++k) {
        const unsigned char cc = static_cast<unsigned char>(t[i + k]);
        valid = (cc & 0xC0) == 0x80;
        code = (code << 6) | (cc & 0x3F);
      }
      if (valid) return {line, column + 1, code};
      advance(i++);
    } else {
      advance(i++);
    }
  }
  return {};
}

void applyOverride(toml::table& root, const std::string& text, OverrideMap& origins) {
  const auto eq = text.find('=');
  std::size_t key_lead = 0;
  const std::string key = trim(std::string_view(text).substr(0, eq), &key_lead);
  const int key_col = static_cast<int>(key_lead) + 1;
  if (eq == std::string::npos)
    throw SceneError("--set", 0, 1, "",
                     fmt::format("malformed override '{}': expected section.key=value, e.g. sample.grains.phi=0.3",
                                 text),
                     text);
  if (key.empty())
    throw SceneError("--set", 0, key_col, "",
                     fmt::format("malformed override '{}': empty key; expected section.key=value, "
                                 "e.g. sample.grains.phi=0.3",
                                 text),
                     text);
  const KeyInfo* info = findKey(key);
  if (!info) {
    if (isSection(key))
      throw SceneError("--set", 0, key_col, key,
                       fmt::format("'{}' is a section, not a key: an override sets one key, "
                                   "section.key=value; allowed keys in [{}]: {}",
                                   key, key, allowedIn(key)),
                       text);
    throw SceneError("--set", 0, key_col, key,
                     fmt::format("unknown key '{}'{}; allowed keys in [{}]: {}", key, suggestion(key, false),
                                 parentOf(key), allowedIn(parentOf(key))),
                     text);
  }

  std::size_t value_lead = 0;
  const std::string raw = trim(std::string_view(text).substr(eq + 1), &value_lead);
  const int value_col = static_cast<int>(eq + 1 + value_lead) + 1;

  const std::string value_doc = "v = " + raw;
  toml::table parsed;
  bool is_toml_value = false;
  try {
    // Not a TOML value if it has non-ASCII outside strings (see firstNonAsciiOutsideStrings).
    if (firstNonAsciiOutsideStrings(value_doc).line == 0) {
      parsed = toml::parse(std::string_view(value_doc), std::string_view("--set"));
      is_toml_value = parsed.size() == 1 && parsed.contains("v");
    }
  } catch (const toml::parse_error&) {
  }
  const bool bare = !is_toml_value;
  if (!is_toml_value || (info->kind == Kind::String && !parsed["v"].is_string())) {
    parsed = toml::table{};
    parsed.insert_or_assign("v", raw);
  }

  // psi and grain.G are mutually exclusive; an override of one replaces the
  // file's other (override beats file), but both on the command line conflict.
  if (key == kPsiKey || key == kGrainGKey) {
    const std::string other(key == kPsiKey ? kGrainGKey : kPsiKey);
    if (origins.count(other))
      throw SceneError("--set", 0, key_col, key,
                       fmt::format("{} and {} are both set by --set: psi derives the grain fracture energy "
                                   "(G = psi^2 Em Gm / Eg); allowed: one of the two",
                                   kPsiKey, kGrainGKey),
                       text);
    if (auto* t = root.at_path(parentOf(other)).as_table()) t->erase(leafOf(other));
  }

  // Create the enclosing tables as needed; checkStructure already made sure
  // that existing ones are tables.
  toml::table* t = &root;
  std::string_view rest = key;
  for (auto dot = rest.find('.'); dot != std::string_view::npos; dot = rest.find('.')) {
    const std::string part(rest.substr(0, dot));
    rest.remove_prefix(dot + 1);
    if (!t->contains(part)) t->insert(part, toml::table{});
    t = t->get_as<toml::table>(part);
  }
  t->insert_or_assign(std::string(rest), std::move(*parsed.get("v")));
  origins[key] = OverrideOrigin{text, value_col, bare};
}

// Packing paths are relative to the scene file (so a scene and its packing move
// together); for "<default>"-style names and command-line values, to the cwd.
fs::path packingBase(const std::string& source_name, bool from_override) {
  if (from_override || source_name.empty() || source_name.front() == '<') return fs::current_path();
  const fs::path dir = fs::path(source_name).parent_path();
  return dir.empty() ? fs::current_path() : dir;
}

}  // namespace

// ---------------------------------------------------------------- public API

SceneError::SceneError(std::string source_, int line_, int column_, std::string key_, std::string detail_,
                       const std::string& context)
    : std::runtime_error([&] {
        std::string where;
        if (source_ == "--set" && !context.empty())
          where = column_ > 0 ? fmt::format("--set '{}' (column {})", context, column_)
                              : fmt::format("--set '{}'", context);
        else if (line_ > 0 && column_ > 0)
          where = fmt::format("{}:{}:{}", source_, line_, column_);
        else if (line_ > 0)
          where = fmt::format("{}:{}", source_, line_);
        else
          where = source_;
        return fmt::format("{}: {}", where, detail_);
      }()),
      source(std::move(source_)),
      line(line_),
      column(column_),
      key(std::move(key_)),
      detail(std::move(detail_)) {}

std::string_view embeddedDefaultSceneText() { return kDefaultSceneText; }

Scene parseScene(std::string_view toml_text, const std::string& source_name,
                 const std::vector<std::string>& overrides) {
  if (const NonAscii na = firstNonAsciiOutsideStrings(toml_text); na.line > 0)
    throw SceneError(source_name, na.line, na.column, "",
                     fmt::format("TOML syntax error: non-ASCII character U+{:04X} outside a string or comment; "
                                 "allowed: ASCII keys and values (non-ASCII text only inside \"strings\" and # comments)",
                                 static_cast<std::uint32_t>(na.code)));
  toml::table root;
  try {
    root = toml::parse(toml_text, source_name);
  } catch (const toml::parse_error& e) {
    throw SceneError(source_name, static_cast<int>(e.source().begin.line),
                     static_cast<int>(e.source().begin.column), "",
                     fmt::format("TOML syntax error: {}", e.description()));
  }

  std::vector<Unknown> bad;
  checkStructure(root, "", bad);
  if (!bad.empty()) {
    const auto first = std::min_element(bad.begin(), bad.end(), [](const Unknown& a, const Unknown& b) {
      return std::pair(a.pos.line, a.pos.column) < std::pair(b.pos.line, b.pos.column);
    });
    throw SceneError(source_name, static_cast<int>(first->pos.line), static_cast<int>(first->pos.column),
                     first->key, first->detail);
  }

  OverrideMap origins;
  for (const auto& o : overrides) applyOverride(root, o, origins);

  const SceneReader r(root, source_name, origins);
  Scene s;
  s.source = source_name;

  auto& sm = s.sample;
  sm.width = r.number("sample.width", sm.width, "0 < width <= 1000 (mean grain diameters)",
                      [](double v) { return v > 0 && v <= 1000; });
  sm.height = r.number("sample.height", sm.height, "0 < height <= 1000 (mean grain diameters)",
                       [](double v) { return v > 0 && v <= 1000; });
  sm.nodes_per_diameter = static_cast<int>(r.integer("sample.nodes_per_diameter", sm.nodes_per_diameter,
                                                     "4 <= nodes_per_diameter <= 400",
                                                     [](std::int64_t v) { return v >= 4 && v <= 400; }));
  sm.horizon = r.number("sample.horizon", sm.horizon, "1 <= horizon <= 8 (in node spacings)",
                        [](double v) { return v >= 1 && v <= 8; });
  const double width = sm.width;
  sm.notch_length = r.number("sample.notch_length", sm.notch_length,
                             fmt::format("0 <= notch_length < width (= {})", tomlDouble(width)),
                             [&](double v) { return v >= 0 && v < width; });

  auto& g = sm.grains;
  g.phi = r.number("sample.grains.phi", g.phi, "0 < phi < 0.9", [](double v) { return v > 0 && v < 0.9; });
  g.seed = static_cast<std::uint64_t>(r.integer("sample.grains.seed", static_cast<std::int64_t>(g.seed),
                                                "seed >= 0", [](std::int64_t v) { return v >= 0; }));
  g.dispersion = r.number("sample.grains.dispersion", g.dispersion, "0 <= dispersion < 0.5",
                          [](double v) { return v >= 0 && v < 0.5; });
  constexpr std::string_view packing_allowed =
      "\"\" (generate) or a readable file, relative to the scene file's directory";
  g.packing = r.string("sample.grains.packing", g.packing, packing_allowed);
  if (!g.packing.empty()) {
    const fs::path p = fs::absolute(packingBase(source_name, r.fromOverride("sample.grains.packing")) /
                                    fs::path(g.packing))
                           .lexically_normal();
    std::error_code ec;
    if (!fs::exists(p, ec))
      r.fail("sample.grains.packing",
             fmt::format("sample.grains.packing: file '{}' does not exist; allowed {}", p.string(), packing_allowed));
    if (!fs::is_regular_file(p, ec) || !std::ifstream(p).good())
      r.fail("sample.grains.packing", fmt::format("sample.grains.packing: '{}' is not a readable file; allowed {}",
                                                  p.string(), packing_allowed));
    g.packing = p.string();
  }

  auto& m = s.materials;
  constexpr std::string_view positive = "> 0 (finite)";
  auto phase = [&](std::string_view name, PhaseSpec& ph, bool read_g) {
    ph.E = r.number(join(join("materials", name), "E"), ph.E, fmt::format("E {}", positive), positiveFinite);
    if (read_g)
      ph.G = r.number(join(join("materials", name), "G"), ph.G, fmt::format("G {}", positive), positiveFinite);
    ph.density = r.number(join(join("materials", name), "density"), ph.density,
                          fmt::format("density {}", positive), positiveFinite);
  };
  phase("matrix", m.matrix, true);
  phase("grain", m.grain, true);
  for (auto [name, pair] : {std::pair{"interface", &m.interface}, std::pair{"inter_grain", &m.inter_grain}}) {
    for (auto [leaf, field] : {std::pair{"E", &pair->E}, std::pair{"G", &pair->G}}) {
      const std::string key = join(join("materials", name), leaf);
      const std::string allowed = fmt::format("{} {} (absent: the mixing rule)", leaf, positive);
      *field = r.number(key, allowed);
      if (*field && !positiveFinite(**field)) r.failRange(key, r.shown(key, ""), allowed);
    }
  }

  constexpr std::string_view psi_allowed = "0 < psi <= 100";
  if (r.has(kPsiKey) && r.has(kGrainGKey))
    r.fail(kGrainGKey, fmt::format("{} and {} are both given: psi derives the grain fracture energy "
                                   "(G = psi^2 Em Gm / Eg, so that Kg = psi Km); allowed: one of the two",
                                   kPsiKey, kGrainGKey));
  if (r.has(kGrainGKey)) {
    m.psi.reset();
  } else {
    const double psi = r.number(kPsiKey, m.psi.value_or(0.25), psi_allowed,
                                [](double v) { return v > 0 && v <= 100; });
    m.psi = psi;
    // K = sqrt(E G) and Kg = psi Km  =>  Gg = psi^2 Em Gm / Eg.
    m.grain.G = psi * psi * m.matrix.E * m.matrix.G / m.grain.E;
    if (!positiveFinite(m.grain.G))
      r.fail(kPsiKey, fmt::format("materials.psi = {} derives grain G = {} from the phase moduli; allowed: "
                                  "a derived G > 0 (finite)",
                                  tomlDouble(psi), tomlDouble(m.grain.G)));
  }

  // The units and the accuracy preset first: the preset gives the defaults of
  // loading.strain_rate, solver.kappa_fraction and solver.damping (a key the
  // scene gives wins), and its strain rate is in solver units (SI: 1/s here).
  auto& u = s.units;
  u.system = r.choice("units.system", u.system, {"nondimensional", "SI"});
  u.mean_diameter = r.number("units.mean_diameter", u.mean_diameter, "mean_diameter > 0 (finite, metres)",
                             positiveFinite);
  auto& v = s.solver;
  v.accuracy = r.choice("solver.accuracy", v.accuracy, {"fast", "default", "fine"});
  const AccuracyPreset& preset = *findAccuracyPreset(v.accuracy);
  const double preset_rate = preset.strain_rate / presetTimeUnit(s);

  auto& l = s.loading;
  l.strain_rate = r.number("loading.strain_rate", preset_rate, "strain_rate > 0 (finite)", positiveFinite);
  l.max_strain = r.number("loading.max_strain", l.max_strain, "0 < max_strain <= 1",
                          [](double v) { return v > 0 && v <= 1; });
  l.elastic_jump = r.boolean("loading.elastic_jump", l.elastic_jump);

  v.method = r.choice("solver.method", v.method, {"snapback", "event"});
  v.kappa_fraction = r.number("solver.kappa_fraction", preset.kappa_fraction, "0 < kappa_fraction <= 1",
                              [](double x) { return x > 0 && x <= 1; });
  v.damping = r.number("solver.damping", preset.damping, "0 <= damping <= 100 (fraction of critical)",
                       [](double x) { return x >= 0 && x <= 100; });
  v.relax_fraction = r.number("solver.relax_fraction", v.relax_fraction, "0 < relax_fraction < 1",
                              [](double x) { return x > 0 && x < 1; });
  v.equilibrium_tolerance = r.number("solver.equilibrium_tolerance", v.equilibrium_tolerance,
                                     "0 < equilibrium_tolerance <= 0.1", [](double x) { return x > 0 && x <= 0.1; });
  v.force_dt = r.boolean("solver.force_dt", v.force_dt);
  const double dt_max = v.force_dt ? 2.0 : 1.0;
  v.dt_factor = r.number("solver.dt_factor", v.dt_factor,
                         v.force_dt ? "0 < dt_factor <= 2 (with force_dt = true)"
                                    : "0 < dt_factor <= 1 (up to 2 with solver.force_dt = true)",
                         [&](double x) { return x > 0 && x <= dt_max; });
  v.max_steps = r.integer("solver.max_steps", v.max_steps, "max_steps >= 1", [](std::int64_t x) { return x >= 1; });
  v.layout = r.choice("solver.layout", v.layout, {"csr", "stencil", "mask"});
  v.precision = r.choice("solver.precision", v.precision, {"exact", "fast"});
  v.cg_tolerance = r.number("solver.cg_tolerance", v.cg_tolerance, "1e-14 <= cg_tolerance <= 1e-3",
                            [](double x) { return x >= 1e-14 && x <= 1e-3; });
  v.event_preconditioner = r.choice("solver.event_preconditioner", v.event_preconditioner, {"cholesky", "ic", "jacobi"});
  v.event_operator = r.choice("solver.event_operator", v.event_operator, {"assembled", "matrix_free"});
  // The event solver's static solves are linear algebra on the assembled (or
  // matrix-free exact) stiffness: the fast force pass is not used there, so the
  // key would be silently ignored. Refused instead.
  if (v.method == "event" && v.precision == "fast")
    r.fail("solver.precision",
           "solver.precision = \"fast\" applies to the snap-back solver only (solver.method = \"snapback\"); "
           "allowed with solver.method = \"event\": \"exact\"");

  auto& o = s.output;
  o.snapshots = static_cast<int>(r.integer("output.snapshots", o.snapshots, "0 <= snapshots <= 10000",
                                           [](std::int64_t x) { return x >= 0 && x <= 10000; }));
  o.history_every = static_cast<int>(r.integer("output.history_every", o.history_every,
                                               fmt::format("1 <= history_every <= {}", INT_MAX),
                                               [](std::int64_t x) { return x >= 1 && x <= INT_MAX; }));
  o.checkpoint_every = r.integer("output.checkpoint_every", o.checkpoint_every,
                                 "0 <= checkpoint_every <= 9223372036854775807 (0 = off)",
                                 [](std::int64_t x) { return x >= 0; });
  o.checkpoint_minutes = r.number("output.checkpoint_minutes", o.checkpoint_minutes,
                                  "0 <= checkpoint_minutes <= 1e6 (finite; 0 = off)",
                                  [](double x) { return std::isfinite(x) && x >= 0 && x <= 1e6; });
  return s;
}

const std::vector<AccuracyPreset>& accuracyPresets() {
  // Chosen from `perigrain verify --pareto` (docs/accuracy.md section 7, table
  // "presets"): the cheapest measured point within each tolerance.
  static const std::vector<AccuracyPreset> presets = {
      {"fast", 2e-5, 0.05, 0.3, 0.20, 0.05, "default scene: peak +16.6%, d +0.013, 5382 kernel passes"},
      {"default", 7e-6, 0.05, 0.5, 0.05, 0.03, "default scene: peak +3.3%, d -0.007, 6602 kernel passes"},
      {"fine", 5e-6, 0.05, 0.5, 0.02, 0.02, "default scene: peak -0.8%, d -0.012, 9942 kernel passes"},
  };
  return presets;
}

const AccuracyPreset* findAccuracyPreset(std::string_view name) {
  for (const auto& p : accuracyPresets())
    if (p.name == name) return &p;
  return nullptr;
}

std::vector<std::string> accuracyPresetLines(const Scene& scene, bool solver_units) {
  std::vector<std::string> out;
  const AccuracyPreset* p = findAccuracyPreset(scene.solver.accuracy);
  if (!p) return {fmt::format("solver.accuracy = {}: unknown preset", tomlString(scene.solver.accuracy))};
  out.push_back(fmt::format("solver.accuracy = {}: peak stress within {:g}%, d within {:g} of a slow reference "
                            "({}; docs/accuracy.md section 7)",
                            tomlString(p->name), 100 * p->peak_tolerance, p->d_tolerance, p->measured));
  const double t_unit = solver_units ? 1.0 : presetTimeUnit(scene);
  auto item = [&](std::string_view key, double value, double preset_value, std::string_view unit) {
    if (isPresetValue(value, preset_value))
      out.push_back(fmt::format("{} = {:.6g}{} (preset {})", key, value, unit, tomlString(p->name)));
    else
      out.push_back(fmt::format("{} = {:.6g}{} (given by the scene; the preset's {:.6g} is overridden)", key, value,
                                unit, preset_value));
  };
  const bool si = scene.units.system == "SI" && !solver_units;
  item("loading.strain_rate", scene.loading.strain_rate, p->strain_rate / t_unit, si ? " 1/s" : "");
  item("solver.kappa_fraction", scene.solver.kappa_fraction, p->kappa_fraction, "");
  item("solver.damping", scene.solver.damping, p->damping, "");
  return out;
}

Scene loadScene(const std::string& path, const std::vector<std::string>& overrides) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw SceneError(path, 0, 0, "", "cannot read scene file: it does not exist");
  if (!fs::is_regular_file(path, ec)) throw SceneError(path, 0, 0, "", "cannot read scene file: not a regular file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw SceneError(path, 0, 0, "", "cannot read scene file: it is not readable");
  // Not `os << in.rdbuf()`: that flags an empty (valid) file as a failure.
  std::string text{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  if (in.bad()) throw SceneError(path, 0, 0, "", "cannot read scene file: read error");
  return parseScene(text, path, overrides);
}

Scene defaultScene(const std::vector<std::string>& overrides) {
  return parseScene(embeddedDefaultSceneText(), "<default>", overrides);
}

std::string resolvedSceneToml(const Scene& s) {
  const auto& m = s.materials;
  std::string out;
  auto line = [&](std::string text) { out += text + "\n"; };
  auto num = [&](std::string_view key, double v, std::string_view note = {}) {
    line(note.empty() ? fmt::format("{} = {}", key, tomlDouble(v)) : fmt::format("{} = {}  # {}", key, tomlDouble(v), note));
  };
  std::string src = s.source;
  std::replace_if(src.begin(), src.end(), [](char c) { return c == '\n' || c == '\r'; }, ' ');

  line("# PeriGrain resolved scene: every key with the value this run used, defaults filled in.");
  line(fmt::format("# Source: {}", src.empty() ? "(unnamed)" : src));
  line("# Parsing this file again gives the same scene.");
  line("# Units: nondimensional. Lengths in mean grain diameters D; moduli in units of the matrix");
  line("# modulus scale (Em = 1 by default), densities in units of rho (1), time in D / sqrt(E / rho);");
  line("# fracture energies in E·D. Stresses in the outputs are divided by sigma_m (see README).");
  line("");
  line("[sample]");
  num("width", s.sample.width);
  num("height", s.sample.height);
  line(fmt::format("nodes_per_diameter = {}  # dx = 1/{}", s.sample.nodes_per_diameter, s.sample.nodes_per_diameter));
  num("horizon", s.sample.horizon, "m = h/dx");
  num("notch_length", s.sample.notch_length);
  line("");
  line("[sample.grains]");
  num("phi", s.sample.grains.phi);
  line(fmt::format("seed = {}", s.sample.grains.seed));
  line(fmt::format("packing = {}{}", tomlString(s.sample.grains.packing),
                   s.sample.grains.packing.empty() ? "  # generated" : ""));
  num("dispersion", s.sample.grains.dispersion);
  line("");
  line("[materials]");
  if (m.psi)
    num("psi", *m.psi, "Kg/Km; derives materials.grain.G");
  else
    line("# psi not set: materials.grain.G is given explicitly");
  line("");
  line("[materials.matrix]");
  num("E", m.matrix.E);
  num("G", m.matrix.G);
  num("density", m.matrix.density);
  line("");
  line("[materials.grain]");
  num("E", m.grain.E);
  if (m.psi)  // a comment: writing it as a key would conflict with psi on re-parse
    line(fmt::format("# G = {}  (derived from materials.psi: G = psi^2 * Em*Gm/Eg)", tomlDouble(m.grain.G)));
  else
    num("G", m.grain.G);
  num("density", m.grain.density);

  // Absent pair values are shown (commented) with what the paper's rule gives:
  // E = min(Ea, Eb), K = (Ka + Kb)/2, G = K^2/E.
  auto pair = [&](std::string_view name, const PairSpec& p, const PhaseSpec& a, const PhaseSpec& b,
                  std::string_view what) {
    line("");
    line(fmt::format("[materials.{}]  # {}", name, what));
    const double e = p.E.value_or(std::min(a.E, b.E));
    if (p.E)
      num("E", *p.E);
    else
      line(fmt::format("# E = {}  (rule: min of the two phases)", tomlDouble(e)));
    if (p.G) {
      num("G", *p.G);
    } else {
      const double k = 0.5 * (std::sqrt(a.E * a.G) + std::sqrt(b.E * b.G));
      line(fmt::format("# G = {}  (rule: K = mean of the two phases' K, G = K^2/E)", tomlDouble(k * k / e)));
    }
  };
  pair("interface", m.interface, m.matrix, m.grain, "matrix-grain bonds");
  pair("inter_grain", m.inter_grain, m.matrix, m.grain,
       "bonds between two different grains (default: the interface values)");

  line("");
  line("[loading]");
  // The keys solver.accuracy sets are written out (a re-parse then takes them as
  // given, with the same values), marked when they are the preset's.
  const AccuracyPreset* preset = findAccuracyPreset(s.solver.accuracy);
  auto from_preset = [&](double value, double preset_value, std::string_view note) {
    return preset && isPresetValue(value, preset_value)
               ? fmt::format("from solver.accuracy = {}", tomlString(preset->name))
               : std::string(note);
  };
  num("strain_rate", s.loading.strain_rate,
      from_preset(s.loading.strain_rate, preset ? preset->strain_rate / presetTimeUnit(s) : 0, ""));
  num("max_strain", s.loading.max_strain);
  line(fmt::format("elastic_jump = {}", s.loading.elastic_jump ? "true" : "false"));
  line("");
  line("[solver]");
  line(fmt::format("method = {}", tomlString(s.solver.method)));
  num("kappa_fraction", s.solver.kappa_fraction,
      from_preset(s.solver.kappa_fraction, preset ? preset->kappa_fraction : 0, "of the sample width"));
  num("damping", s.solver.damping,
      from_preset(s.solver.damping, preset ? preset->damping : 0,
                  "fraction of the critical damping of the lowest mode"));
  num("relax_fraction", s.solver.relax_fraction);
  num("equilibrium_tolerance", s.solver.equilibrium_tolerance);
  num("dt_factor", s.solver.dt_factor);
  line(fmt::format("force_dt = {}", s.solver.force_dt ? "true" : "false"));
  line(fmt::format("max_steps = {}", s.solver.max_steps));
  line(fmt::format("accuracy = {}", tomlString(s.solver.accuracy)));
  line(fmt::format("layout = {}", tomlString(s.solver.layout)));
  line(fmt::format("precision = {}", tomlString(s.solver.precision)));
  num("cg_tolerance", s.solver.cg_tolerance, "event solver: ||K u - f|| / ||f||");
  line(fmt::format("event_preconditioner = {}", tomlString(s.solver.event_preconditioner)));
  line(fmt::format("event_operator = {}", tomlString(s.solver.event_operator)));
  line("");
  line("[units]");
  line(fmt::format("system = {}", tomlString(s.units.system)));
  num("mean_diameter", s.units.mean_diameter, s.units.system == "SI" ? "metres" : "unused (nondimensional)");
  line("");
  line("[output]");
  line(fmt::format("snapshots = {}", s.output.snapshots));
  line(fmt::format("history_every = {}", s.output.history_every));
  line(fmt::format("checkpoint_every = {}", s.output.checkpoint_every));
  num("checkpoint_minutes", s.output.checkpoint_minutes);
  return out;
}

}  // namespace perigrain
