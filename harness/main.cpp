// perigrain: the driver binary. Subcommands: run, pack.
#include <CLI/CLI.hpp>

#include "harness/pack_command.hpp"
#include "harness/run_command.hpp"

int main(int argc, char** argv) {
  CLI::App app{"PeriGrain: bond-based peridynamic fracture of particle-laden composites"};
  app.require_subcommand(1);
  perigrain::addRunCommand(app);
  perigrain::addPackCommand(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    // Command-line errors are bad input (exit code 2), as for scenes.
    return code == static_cast<int>(CLI::ExitCodes::Success) ? 0 : (e.get_exit_code() > 100 ? 2 : code);
  }
  return 0;
}
