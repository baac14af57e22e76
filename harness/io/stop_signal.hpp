// Clean stops on SIGINT / SIGTERM: the handler only sets a flag (async-signal-safe);
// the solver polls stopRequested() between steps, writes a checkpoint and its
// outputs, and exits with stopExitCode() (128 + signal: 130 for SIGINT, 143 for
// SIGTERM, the shell's convention for "terminated by that signal").
#pragma once

namespace perigrain {

// Installs the handlers for SIGINT and SIGTERM (sigaction, SA_RESTART so that
// blocking I/O is not interrupted) and clears the flag. Idempotent. A second
// signal of either kind while a stop is pending restores the default action and
// re-raises it, so a user can still kill a stuck run with a second Ctrl-C.
void installStopSignalHandlers();
// Restores the actions that were in place before installStopSignalHandlers().
void restoreStopSignalHandlers();

bool stopRequested();
// The signal that requested the stop (SIGINT / SIGTERM), 0 if none.
int stopSignal();
// 128 + stopSignal() (130 / 143), or 0 if no stop was requested.
int stopExitCode();
// Forgets a pending request (tests; a solver that handled it).
void clearStopRequest();

}  // namespace perigrain
