// libFuzzer target: the packing CSV reader (harness/sample/packing.hpp readPacking) and what
// the driver does with an accepted file (buildSample: window, shrink to phi, meshing).
// Input: the file's bytes. Expected outcomes: a Packing (and a Sample or a
// SceneError from the driver's checks), or a PackingError. Anything else is a finding.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <string>

#include "harness/sample/packing.hpp"
#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"

namespace {

const std::string& scratchPath() {
  static const std::string p = (std::filesystem::temp_directory_path() /
                                ("perigrain_fuzz_packing_" + std::to_string(::getpid()) + ".csv"))
                                   .string();
  return p;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string& path = scratchPath();
  {
    std::FILE* f = std::fopen(path.c_str(), "wb");
    if (!f) std::abort();
    if (size && std::fwrite(data, 1, size, f) != size) std::abort();
    std::fclose(f);
  }
  perigrain::Packing p;
  try {
    p = perigrain::readPacking(path);
  } catch (const perigrain::PackingError&) {
    return 0;
  }
  // The driver's use of an accepted file: a small scene over it. Validation errors
  // (box smaller than the sample, phi above the window's phi0, ...) are SceneErrors.
  static const std::string scene_text =
      "[sample]\nwidth = 3.0\nheight = 3.0\nnodes_per_diameter = 6\nnotch_length = 0.5\n"
      "[sample.grains]\nphi = 0.3\npacking = \"" + path + "\"\n";
  try {
    const perigrain::Scene scene = perigrain::parseScene(scene_text, "<fuzz>");
    const perigrain::Sample sample = perigrain::buildSample(scene);
    (void)sample;
  } catch (const perigrain::SceneError&) {
  }
  return 0;
}
