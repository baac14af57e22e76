// Exit codes of `perigrain run`: its contract with scripts and with `perigrain study`,
// which reads them (README, "Exit codes").
#pragma once

namespace perigrain {

inline constexpr int kExitOk = 0;           // full failure reached, all outputs written
inline constexpr int kExitBadInput = 2;     // scene, packing or command line rejected; nothing written
inline constexpr int kExitUnstable = 3;     // the run blew up; a diagnostic snapshot is written
inline constexpr int kExitNotFinished = 4;  // max_steps / max_strain reached first; outputs written
inline constexpr int kExitOutputFailed = 5;  // an output or checkpoint could not be written (no space, I/O
                                             // error, permission); files already complete stay complete

}  // namespace perigrain
