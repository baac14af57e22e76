// Scene parsing: TOML (toml++) -> Scene, with --set overrides, strict validation
// (unknown keys are errors, because a misspelt key silently taking its default
// is the worst kind of wrong run), and the resolved dump written next to results.
#include "harness/scene/scene.hpp"

#include "harness/scene/scene_schema.hpp"
#include "harness/scene/scene_text.hpp"
#include "default_scene_text.hpp"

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

// ---------------------------------------------------------------- schema

using Kind = SceneKind;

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

bool isSection(std::string_view key) { return isSceneSection(key); }
const SceneKey* findKey(std::string_view key) { return findSceneKey(key); }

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
    for (auto s : sceneSections()) consider(s);
  else
    for (const auto& k : sceneKeys()) consider(k.key);
  if (best.empty() && !want_section)
    for (const auto& k : sceneKeys())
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
  for (auto s : sceneSections())
    if (parentOf(s) == section && s != section) add(fmt::format("[{}]", s));
  for (const auto& k : sceneKeys())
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

// The comment on a section line of the resolved scene.
std::string_view sectionNote(std::string_view section) {
  if (section == "materials.interface") return "matrix-grain bonds";
  if (section == "materials.inter_grain") return "bonds between two different grains (default: the interface values)";
  return {};
}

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

  std::optional<std::int64_t> integer(std::string_view key, std::string_view allowed) const {
    const auto* n = node(key);
    if (!n) return std::nullopt;
    const auto* i = n->as_integer();
    if (!i) failType(key, *n, Kind::Integer, allowed);
    return i->get();
  }

  std::optional<std::string> string(std::string_view key, std::string_view allowed) const {
    const auto* n = node(key);
    if (!n) return std::nullopt;
    const auto* s = n->as_string();
    if (!s) failType(key, *n, Kind::String, allowed);
    return s->get();
  }

  std::optional<bool> boolean(std::string_view key) const {
    const auto* n = node(key);
    if (!n) return std::nullopt;
    const auto* b = n->as_boolean();
    if (!b) failType(key, *n, Kind::Boolean, "true or false");
    return b->get();
  }

 private:
  const toml::table& root_;
  std::string source_;
  const OverrideMap& overrides_;
};

// "one of \"csr\", \"stencil\", \"mask\"" for the choices "csr|stencil|mask".
std::string choiceText(std::string_view choices) {
  std::string allowed;
  for (std::string_view rest = choices; !rest.empty();) {
    const auto bar = rest.find('|');
    allowed += fmt::format("{}\"{}\"", allowed.empty() ? "one of " : ", ", rest.substr(0, bar));
    rest = bar == std::string_view::npos ? std::string_view{} : rest.substr(bar + 1);
  }
  return allowed;
}

bool isChoice(std::string_view choices, std::string_view v) {
  for (std::string_view rest = choices; !rest.empty();) {
    const auto bar = rest.find('|');
    if (rest.substr(0, bar) == v) return true;
    rest = bar == std::string_view::npos ? std::string_view{} : rest.substr(bar + 1);
  }
  return false;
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
  const SceneKey* info = findKey(key);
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

namespace {

// The TOML text as a table whose every key and section is known: the first
// non-ASCII character outside a string, syntax error or unknown name (in file
// order) is a SceneError.
toml::table parseToml(std::string_view toml_text, const std::string& source_name) {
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
  return root;
}

// The value of row `k` as the scene gives it (file or --set), typed by the row's
// kind and checked against its choices and range; nullopt if the scene leaves it out.
std::optional<SceneValue> readKey(const SceneReader& r, const SceneKey& k, const Scene& so_far) {
  const std::string allowed = k.choices.empty() ? k.allowedFor(so_far) : choiceText(k.choices);
  std::optional<SceneValue> v;
  switch (k.kind) {
    case Kind::Number:
      if (auto x = r.number(k.key, allowed)) v = *x;
      break;
    case Kind::Integer:
      if (auto x = r.integer(k.key, allowed)) v = *x;
      break;
    case Kind::String:
      if (auto x = r.string(k.key, allowed)) v = *x;
      break;
    case Kind::Boolean:
      if (auto x = r.boolean(k.key)) v = *x;
      break;
  }
  if (!v) {
    // A default can fall out of a range that depends on keys given (the default
    // notch in a narrow sample): reported at the key, with the default's value.
    if (const auto def = k.get(so_far); def && k.ok && !k.ok(*def, so_far))
      r.failRange(k.key, sceneValueText(*def), allowed);
    return v;
  }
  const bool in_range = k.choices.empty() ? (!k.ok || k.ok(*v, so_far)) : isChoice(k.choices, std::get<std::string>(*v));
  if (!in_range) r.failRange(k.key, r.shown(k.key, sceneValueText(*v)), allowed);
  return v;
}

// A packing path is relative to the scene file (or the cwd for --set and "<...>"
// sources); it must name a readable file. Returns the absolute, normalised path.
std::string resolvePacking(const SceneReader& r, const std::string& source_name, const std::string& packing) {
  const SceneKey& k = *findKey("sample.grains.packing");
  const fs::path p =
      fs::absolute(packingBase(source_name, r.fromOverride(k.key)) / fs::path(packing)).lexically_normal();
  std::error_code ec;
  if (!fs::exists(p, ec))
    r.fail(k.key, fmt::format("sample.grains.packing: file '{}' does not exist; allowed {}", p.string(), k.allowed));
  if (!fs::is_regular_file(p, ec) || !std::ifstream(p).good())
    r.fail(k.key,
           fmt::format("sample.grains.packing: '{}' is not a readable file; allowed {}", p.string(), k.allowed));
  return p.string();
}

// psi and materials.grain.G exclude each other: psi derives G (K = sqrt(E G) and
// Kg = psi Km  =>  Gg = psi^2 Em Gm / Eg); a scene that gives G has no psi.
void resolvePsi(const SceneReader& r, Scene& s) {
  auto& m = s.materials;
  if (r.has(kPsiKey) && r.has(kGrainGKey))
    r.fail(kGrainGKey, fmt::format("{} and {} are both given: psi derives the grain fracture energy "
                                   "(G = psi^2 Em Gm / Eg, so that Kg = psi Km); allowed: one of the two",
                                   kPsiKey, kGrainGKey));
  if (r.has(kGrainGKey)) {
    m.psi.reset();
    return;
  }
  const double psi = *m.psi;
  m.grain.G = psi * psi * m.matrix.E * m.matrix.G / m.grain.E;
  if (!(m.grain.G > 0 && std::isfinite(m.grain.G)))
    r.fail(kPsiKey, fmt::format("materials.psi = {} derives grain G = {} from the phase moduli; allowed: "
                                "a derived G > 0 (finite)",
                                tomlDouble(psi), tomlDouble(m.grain.G)));
}

}  // namespace

Scene parseScene(std::string_view toml_text, const std::string& source_name,
                 const std::vector<std::string>& overrides) {
  toml::table tree = parseToml(toml_text, source_name);
  OverrideMap origins;
  for (const auto& o : overrides) applyOverride(tree, o, origins);

  const SceneReader r(tree, source_name, origins);
  Scene s;
  s.source = source_name;
  // Every row in table order; the preset's keys last, once the units and the
  // preset they depend on are known (a key the scene gives wins over the preset).
  for (const SceneKey& k : sceneKeys())
    if (k.default_from != SceneDefault::kPreset)
      if (const auto v = readKey(r, k, s)) k.set(s, *v);
  if (!s.sample.grains.packing.empty()) s.sample.grains.packing = resolvePacking(r, source_name, s.sample.grains.packing);
  resolvePsi(r, s);
  const AccuracyPreset& preset = *findAccuracyPreset(s.solver.accuracy);
  for (const SceneKey& k : sceneKeys())
    if (k.default_from == SceneDefault::kPreset) k.set(s, readKey(r, k, s).value_or(SceneValue(k.preset(preset, s))));
  return s;
}

const std::vector<AccuracyPreset>& accuracyPresets() {
  // The cheapest measured settings within each tolerance of the exact quasi-static
  // (event-solver) run of the default scene (docs/accuracy.md Sec. 7, "Accuracy
  // against cost, and the `solver.accuracy` presets").
  static const std::vector<AccuracyPreset> presets = {
      {"fast", 1e-5, 0.05, 0.5, 3e-3, 0.10, 0.10,
       "default scene against the event solver: peak +5.7%, d +0.064, 7192 kernel passes"},
      {"default", 7e-6, 0.05, 0.5, 3e-3, 0.03, 0.06,
       "default scene against the event solver: peak +0.2%, d +0.046, 7731 kernel passes"},
      {"fine", 7e-6, 0.05, 0.5, 1e-3, 0.02, 0.02,
       "default scene against the event solver: peak -0.3%, d +0.008, 11074 kernel passes"},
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
  out.push_back(fmt::format("solver.accuracy = {}: peak stress within {:g}%, d within {:g} of the exact quasi-static "
                            "run ({}; docs/accuracy.md Sec. 7)",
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
  item("solver.equilibrium_tolerance", scene.solver.equilibrium_tolerance, p->equilibrium_tolerance, "");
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
  std::string out;
  auto line = [&](const std::string& text) { out += text + "\n"; };
  std::string src = s.source;
  std::replace_if(src.begin(), src.end(), [](char c) { return c == '\n' || c == '\r'; }, ' ');
  line("# PeriGrain resolved scene: every key with the value this run used, defaults filled in.");
  line(fmt::format("# Source: {}", src.empty() ? "(unnamed)" : src));
  line("# Parsing this file again gives the same scene.");
  if (s.units.system == "SI") {
    line("# Units: SI. E in Pa, G in J/m^2, density in kg/m^3, strain_rate in 1/s; sample lengths in mean");
    line("# grain diameters D = units.mean_diameter metres. Stresses in the outputs are in Pa and over sigma_m.");
  } else {
    line("# Units: nondimensional. Lengths in mean grain diameters D; moduli in units of the matrix");
    line("# modulus scale (Em = 1 by default), densities in units of rho (1), time in D / sqrt(E / rho);");
    line("# fracture energies in E·D. Stresses in the outputs are divided by sigma_m (see README).");
  }
  // Sections in table order, each key as `leaf = value  # note`, or the note line
  // that stands for a key given no value (a mixing rule, G derived from psi).
  std::string_view section;
  for (const SceneKey& k : sceneKeys()) {
    const std::string_view parent = parentOf(k.key);
    if (parent != section) {
      for (std::string_view sec : sceneSections()) {
        // Empty sections between the previous and this one (none today) and this one.
        if (sec == parent) {
          line("");
          const std::string_view doc = sectionNote(sec);
          line(doc.empty() ? fmt::format("[{}]", sec) : fmt::format("[{}]  # {}", sec, doc));
        }
      }
      section = parent;
    }
    const std::optional<SceneValue> v = k.get(s);
    const std::string note = k.note ? k.note(s) : std::string();
    if (v)
      line(note.empty() || note.front() == '#'
               ? fmt::format("{} = {}", leafOf(k.key), sceneValueText(*v))
               : fmt::format("{} = {}  # {}", leafOf(k.key), sceneValueText(*v), note));
    else if (!note.empty())
      line(note);
  }
  return out;
}

}  // namespace perigrain
