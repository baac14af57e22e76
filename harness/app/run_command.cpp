// `perigrain run`: its command line and error reporting; the run itself is
// harness/run/run_driver.hpp.
#include "harness/app/run_command.hpp"

#include <fmt/format.h>
#include <malloc.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>

#include "harness/io/atomic_file.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/run/run_driver.hpp"
#include "harness/scene/scene.hpp"
#include "harness/scene/scene_schema.hpp"
#include "layouts/layout_registry.hpp"

namespace perigrain {

void addRunCommand(CLI::App& app) {
  auto o = std::make_shared<RunOptions>();
  CLI::App* run = app.add_subcommand("run", "Pull a notched composite sample to full failure (snap-back control)");
  run->add_option("scene", o->scene_path, "Scene file (TOML); without one the embedded default scene runs");
  run->add_option("--layout", o->layout, "Bond layout: " + layoutNameList() + " (default: the scene's solver.layout)")
      ->check(CLI::IsMember(std::vector<std::string>(layoutNames().begin(), layoutNames().end())));
  auto* out_opt = run->add_option("--out", o->out_dir, "Output directory")->capture_default_str();
  run->add_option("--restart", o->restart,
                  "Continue the run in DIR from its last checkpoint (DIR/ckpt.bin; its scene is DIR/scene.resolved.toml; "
                  "--layout may differ, and the rank count)")
      ->option_text("DIR");
  run->add_option("--set", o->sets, "Override a scene key: section.key=value (repeatable)");
  run->add_flag("--overwrite", o->overwrite,
                "Replace another run's outputs in --out (only the files a run writes; without it such a directory is "
                "refused)");
  run->add_flag("--quiet", o->quiet, "No progress on stderr");
  auto no_figures = std::make_shared<bool>(false);
  run->add_flag("--no-figures", *no_figures,
                "Do not draw crack.png/.svg and stress_strain.png/.svg (drawn by share/perigrain/run/figures.py "
                "with matplotlib; without it stderr gives the command that draws them later)");
  run->add_flag("--check", o->check, "Validate the scene, print sizes and derived constants, run nothing");
  auto keys = std::make_shared<bool>(false);
  run->add_flag("--keys", *keys, "Print every scene key (default, allowed values, meaning) as a Markdown table");
  run->callback([o, out_opt, keys, no_figures] {
    if (*keys) {
      fmt::print("{}", sceneKeysMarkdown());
      return;
    }
    o->out_given = out_opt->count() > 0;
    o->figures = !*no_figures;
    // Buffers from 256 KiB up (the gathers of snapshots and checkpoints) go back to
    // the system when freed. glibc's default threshold rises to the largest block
    // freed so far (up to 32 MiB), after which such buffers come from the heap and
    // their pages stay resident: a 1024 x 1024-node run then peaked at 239 MB
    // instead of 201 MB, above the estimate it prints (harness/run/run_memory.hpp).
    mallopt(M_MMAP_THRESHOLD, 256 * 1024);
    int code;
    try {
      code = runScene(*o);
    } catch (const SceneError& e) {
      // Input is parsed identically on every rank: all ranks fail here, rank 0 says why.
      if (worldRank() == 0) fmt::print(stderr, "perigrain run: error: {}\n", e.what());
      code = kExitBadInput;
    } catch (const FileError& e) {
      if (worldRank() == 0) fmt::print(stderr, "perigrain run: error: {}\n", e.what());
      code = kExitOutputFailed;
    } catch (const std::filesystem::filesystem_error& e) {
      if (worldRank() == 0) fmt::print(stderr, "perigrain run: error: cannot use the output directory: {}\n", e.what());
      code = kExitBadInput;
    } catch (const std::exception& e) {
      // Possibly one rank only, with the others waiting in a collective: end them all.
      if (worldSize() > 1) {
        fmt::print(stderr, "perigrain run: error on rank {}: {}\n", worldRank(), e.what());
        abortAllRanks(1);
      }
      fmt::print(stderr, "perigrain run: error: {}\n", e.what());
      code = 1;
    }
    // After a failed write HDF5 may still hold the file whose flush failed, and its
    // own exit handler crashes closing it again (1.10): nothing is left to write,
    // so the process ends here, its message and summary already out.
    if (code == kExitOutputFailed && worldSize() == 1) {
      std::fflush(nullptr);
      std::_Exit(code);
    }
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace perigrain
