// The running binary, the scripts installed beside it, the Python that runs them,
// and command lines for the subprocesses that `study` and `verify` start.
#pragma once
#include <filesystem>
#include <string>
#include <vector>

namespace perigrain {

// Absolute path of the running perigrain binary (/proc/self/exe); std::runtime_error
// if it cannot be resolved.
std::string selfExe();

// A script shipped with the binary, by its path under share/perigrain/ (e.g.
// "study/figures.py"): <bin>/../share/perigrain/... once installed, <bin>/share/perigrain/...
// in the build tree. Empty if neither exists.
std::filesystem::path installedScript(const std::string& relative);

// `s` as one word for a POSIX shell.
std::string shellQuote(const std::string& s);

// The Python that runs the figure scripts: $PERIGRAIN_PYTHON, else /usr/bin/python3
// (Debian's, where python3-matplotlib, -h5py and -pandas install).
std::string pythonInterpreter();

// Exit code of a figure script whose Python lacks matplotlib, numpy, pandas or h5py.
inline constexpr int kScriptMissingModules = 3;
// Exit code of a figure script that could not write a figure; its last line on
// stderr reads `figures: cannot write 'PATH' (errno N): TEXT`.
inline constexpr int kScriptWriteFailed = 5;

// The figure a script could not write, the errno of the failed write, and the
// command that draws the figures once the cause is gone.
struct FigureWriteError {
  std::string path;
  int error_number = 0;
  std::string command;
};

// Runs `python script args...` and waits for it, its stdout and stderr kept in
// `output`; it is killed if this process dies first (a SIGKILLed run leaves no
// figure script behind). Returns its exit code, 128 + signal if a signal ended it,
// or -1 if the interpreter could not be started.
int runScript(const std::filesystem::path& script, const std::vector<std::string>& args, std::string& output);

// Runs the figure script share/perigrain/<relative> on `args` (what it prints goes to
// stderr). Where it cannot draw (no script, no Python, no matplotlib, an error) prints
// one line to stderr, prefixed by `who`: which `figures` were not drawn, why, and the
// command that draws them later; the caller's data files are complete without them, so
// this is no error. A figure the script could not write (no space, I/O error,
// permission) is an error the caller reports: with `write_error` given it is filled
// and nothing is printed. Returns true if the script drew them.
bool drawFigures(const std::string& who, const std::string& relative, const std::vector<std::string>& args,
                 const std::string& figures, FigureWriteError* write_error = nullptr);

}  // namespace perigrain
