// How scene values are written back as TOML and how a preset's value is recognised:
// shared by the parser (scene.cpp) and the key table (scene_schema.cpp).
#pragma once
#include <string>
#include <string_view>

#include "harness/scene/scene.hpp"

namespace perigrain {

// Shortest text that reads back as the same double, always with a '.' or an
// exponent so TOML keeps it a float.
std::string tomlDouble(double v);
// A TOML basic string with its escapes.
std::string tomlString(std::string_view s);
// The solver time unit in the scene's units (1 for nondimensional scenes; SI: the
// seconds of one D / sqrt(Em / rho_m), as toSolverUnits uses), so that a preset's
// solver-unit strain rate is written in the scene's units.
double presetTimeUnit(const Scene& s);
// Whether a resolved value is the preset's: parseScene copies the preset's double
// (an SI rate through one division, redone identically by the callers); a scene
// in solver units has it back through one multiplication, so equal to rounding.
bool isPresetValue(double value, double preset_value);

}  // namespace perigrain
