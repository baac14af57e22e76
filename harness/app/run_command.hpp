// `perigrain run`: a full quasi-static tensile failure from a scene (the exit
// codes are in harness/run/run_driver.hpp).
#pragma once
#include <CLI/CLI.hpp>

#include "harness/run/run_driver.hpp"

namespace perigrain {

void addRunCommand(CLI::App& app);

}  // namespace perigrain
