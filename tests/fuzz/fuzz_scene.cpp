// libFuzzer target: the scene parser with validation (harness/scene/scene.hpp parseScene).
// Input: TOML text, optionally followed by NUL-separated --set overrides.
// Expected outcomes: a Scene, or a SceneError. Anything else is a finding: another
// exception type, a sanitizer report, or a scene whose resolved dump does not parse
// back to the same scene (scene.hpp promises parseScene(resolvedSceneToml(s)) == s).
#include <cstdint>
#include <cstdlib>
#include <cstdio>
#include <string>
#include <string_view>
#include <vector>

#include "harness/scene/scene.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view all(reinterpret_cast<const char*>(data), size);
  const std::size_t nul = all.find('\0');
  const std::string_view toml = all.substr(0, nul);
  std::vector<std::string> overrides;
  if (nul != std::string_view::npos) {
    std::string_view rest = all.substr(nul + 1);
    while (!rest.empty() && overrides.size() < 8) {
      const std::size_t k = rest.find('\0');
      overrides.emplace_back(rest.substr(0, k));
      if (k == std::string_view::npos) break;
      rest = rest.substr(k + 1);
    }
  }
  perigrain::Scene s;
  try {
    // "<fuzz>": a relative sample.grains.packing is looked up in the cwd.
    s = perigrain::parseScene(toml, "<fuzz>", overrides);
  } catch (const perigrain::SceneError&) {
    return 0;
  }
  const std::string resolved = perigrain::resolvedSceneToml(s);
  perigrain::Scene again;
  try {
    again = perigrain::parseScene(resolved, "<fuzz>");
  } catch (const perigrain::SceneError& e) {
    std::fprintf(stderr, "resolved scene does not parse: %s\n%s\n", e.what(), resolved.c_str());
    std::abort();
  }
  again.source = s.source;
  if (!(again == s)) {
    std::fprintf(stderr, "resolved scene parses to a different scene:\n%s\n", resolved.c_str());
    std::abort();
  }
  return 0;
}
