// perigrain: the driver binary. Subcommands: run, pack, scale, verify, study.
#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <algorithm>
#include <string>
#include <string_view>
#include <vector>

#include "harness/app/pack_command.hpp"
#include "harness/app/run_command.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/scale/scale_command.hpp"
#include "harness/study/study_command.hpp"
#include "harness/verify/verify_command.hpp"

namespace {

constexpr int kExitBadCommandLine = 2;

// Edits (insertions, deletions, substitutions) between a and b.
std::size_t editDistance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] != b[j - 1])});
      diagonal = up;
    }
  }
  return row[b.size()];
}

// The listed subcommands (internal ones have no help group).
std::vector<std::string> listedCommands(const CLI::App& app) {
  std::vector<std::string> names;
  for (const CLI::App* sub : app.get_subcommands([](const CLI::App* s) { return !s->get_group().empty(); }))
    names.push_back(sub->get_name());
  return names;
}

// `perigrain runn`: the unknown command named, the nearest listed one suggested.
// True if argv[1] is a word that names no subcommand (options and known names pass).
bool refuseUnknownCommand(const CLI::App& app, int argc, char** argv) {
  if (argc < 2 || argv[1][0] == '-') return false;
  const std::string word = argv[1];
  for (const CLI::App* sub : app.get_subcommands([](const CLI::App*) { return true; }))
    if (sub->check_name(word)) return false;
  const std::vector<std::string> names = listedCommands(app);
  std::string best;
  std::size_t best_distance = word.size();
  for (const auto& n : names)
    if (const std::size_t d = editDistance(word, n); d < best_distance || (n.starts_with(word) && d <= best_distance)) {
      best = n;
      best_distance = d;
    }
  std::string list;
  for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
  const bool close = !best.empty() && (best_distance <= 2 || best.starts_with(word));
  fmt::print(stderr, "perigrain: unknown command '{}'{}; commands: {} (perigrain --help)\n", word,
             close ? fmt::format(" (did you mean '{}'?)", best) : std::string(), list);
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  // MPI_Init_thread when started by mpiexec (MPI_Finalize when this leaves main).
  const perigrain::MpiSession mpi(&argc, &argv);
  CLI::App app{"PeriGrain: bond-based peridynamic fracture of particle-laden composites"};
  app.set_version_flag("--version", std::string("perigrain ") + PERIGRAIN_VERSION);
  app.require_subcommand(1);
  perigrain::addRunCommand(app);
  perigrain::addPackCommand(app);
  perigrain::addScaleCommand(app);
  perigrain::addVerifyCommand(app);
  perigrain::addStudyCommand(app);
  if (refuseUnknownCommand(app, argc, argv)) return kExitBadCommandLine;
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
