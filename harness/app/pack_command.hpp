// The `perigrain pack` subcommand: generate a dense disk packing, write it as CSV
// (harness/sample/packing.hpp), optionally draw it.
#pragma once
#include <CLI/CLI.hpp>

namespace perigrain {

// Registers `pack` on app. Options: --grains N (required), --seed S (1), --out FILE
// (required), --dispersion D (0.15), --aspect W/H (1), --phi0 TARGET (0.82),
// --png FILE, --quiet. Out-of-range values print a message to stderr and throw
// CLI::RuntimeError with exit code 2 from the callback (CLI11's app.exit(e) prints
// nothing for a RuntimeError and returns its code); generation or I/O failures
// exit with code 1 the same way.
void addPackCommand(CLI::App& app);

}  // namespace perigrain
