// The one list of scene keys. Every key of a scene file is a row here: its
// dotted name, its TOML kind, where it lives in Scene, the values it allows (a
// check, and the text that errors quote) and what it means. Parsing, --set,
// the resolved scene (scene.resolved.toml), `perigrain run --keys` and the
// README's key table are all made from these rows.
#pragma once
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <variant>

#include "harness/scene/scene.hpp"

namespace perigrain {

enum class SceneKind { Number, Integer, String, Boolean };

using SceneValue = std::variant<double, std::int64_t, std::string, bool>;

// Where a key's default comes from when the scene leaves it out.
enum class SceneDefault {
  kMember,        // Scene's member initialiser (the value of a default-constructed Scene)
  kPreset,        // the solver.accuracy preset (accuracyPresets())
  kMixingRule,    // an inter-phase value: absent means the paper's rule (E = min, K = mean)
  kDerivedByPsi,  // materials.grain.G: derived from materials.psi unless given instead of it
};

struct SceneKey {
  std::string_view key;  // "sample.grains.phi"
  SceneKind kind;
  std::string_view doc;  // what it means, one line (README table, --keys)
  // The allowed values as errors state them; allowedFor() overrides it where the
  // range depends on keys read before (notch_length < width, dt_factor with force_dt).
  std::string_view allowed;
  // The value the scene holds; nullopt where the key is not given as a value: an
  // inter-phase value left to the mixing rule, materials.grain.G derived from psi.
  std::optional<SceneValue> (*get)(const Scene&);
  void (*set)(Scene&, const SceneValue&);
  // nullptr: any value of the kind. `scene` holds the keys read before this one.
  bool (*ok)(const SceneValue& value, const Scene& scene) = nullptr;
  std::string_view choices = {};  // String keys with a fixed set: "csr|stencil|mask"
  SceneDefault default_from = SceneDefault::kMember;
  std::string (*allowed_for)(const Scene& scene) = nullptr;
  // The resolved scene's comment after the value ("dx = 1/16"), or, for a key
  // whose get() is nullopt, the whole comment line that stands for it.
  std::string (*note)(const Scene& scene) = nullptr;
  // SceneDefault::kPreset: the key's value in an accuracy preset, in the scene's units.
  double (*preset)(const AccuracyPreset& preset, const Scene& scene) = nullptr;

  std::string allowedFor(const Scene& scene) const {
    return allowed_for ? allowed_for(scene) : std::string(allowed);
  }
};

// In the order of the resolved scene and the README table. parseScene reads them
// in this order too, so a row's check may look at the rows above it.
std::span<const SceneKey> sceneKeys();
// Every table a scene may contain (a section may be empty or absent).
std::span<const std::string_view> sceneSections();
const SceneKey* findSceneKey(std::string_view key);
bool isSceneSection(std::string_view name);

// A value as the resolved scene writes it ("8.0", "\"stencil\"", "true").
std::string sceneValueText(const SceneValue& v);

// The README's key table (Markdown): key, default, allowed values, meaning.
std::string sceneKeysMarkdown();

}  // namespace perigrain
