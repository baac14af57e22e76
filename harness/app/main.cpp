// perigrain: the driver binary. Subcommands: run, pack, scale, verify, study.
#include <CLI/CLI.hpp>

#include "harness/parallel/mpi_comm.hpp"
#include "harness/app/pack_command.hpp"
#include "harness/app/run_command.hpp"
#include "harness/scale/scale_command.hpp"
#include "harness/verify/verify_command.hpp"
#include "harness/study/study_command.hpp"

int main(int argc, char** argv) {
  // MPI_Init_thread when started by mpiexec (MPI_Finalize when this leaves main).
  const perigrain::MpiSession mpi(&argc, &argv);
  CLI::App app{"PeriGrain: bond-based peridynamic fracture of particle-laden composites"};
  app.require_subcommand(1);
  perigrain::addRunCommand(app);
  perigrain::addPackCommand(app);
  perigrain::addScaleCommand(app);
  perigrain::addVerifyCommand(app);
  perigrain::addStudyCommand(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::RuntimeError& e) {
    // A subcommand's own exit code (3 unstable, 4 unfinished, 5 study interrupted,
    // 130 / 143 stopped by SIGINT / SIGTERM, ...), passed through unchanged.
    return e.get_exit_code();
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    // Command-line errors are bad input (exit code 2), as for scenes.
    return code == static_cast<int>(CLI::ExitCodes::Success) ? 0 : (e.get_exit_code() >= 100 ? 2 : code);
  }
  return 0;
}
