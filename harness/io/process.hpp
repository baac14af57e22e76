// The running binary, the scripts installed beside it, and command lines for the
// subprocesses that `study` and `verify` start.
#pragma once
#include <filesystem>
#include <string>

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

}  // namespace perigrain
