// `perigrain run`: a full quasi-static tensile failure from a scene.
#pragma once
#include <CLI/CLI.hpp>

namespace perigrain {

// Exit codes of `perigrain run`.
inline constexpr int kExitOk = 0;            // full failure reached, all outputs written
inline constexpr int kExitBadInput = 2;      // scene, packing or command line rejected; nothing written
inline constexpr int kExitUnstable = 3;      // the run blew up; a diagnostic snapshot is written
inline constexpr int kExitNotFinished = 4;   // max_steps / max_strain reached first; outputs written

void addRunCommand(CLI::App& app);

}  // namespace perigrain
