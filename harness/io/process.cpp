#include "harness/io/process.hpp"

#include <fmt/format.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstdlib>
#include <stdexcept>
#include <system_error>

namespace perigrain {

namespace fs = std::filesystem;

std::string selfExe() {
  std::error_code ec;
  const fs::path p = fs::read_symlink("/proc/self/exe", ec);
  if (ec) throw std::runtime_error("cannot resolve /proc/self/exe: " + ec.message());
  return p.string();
}

fs::path installedScript(const std::string& relative) {
  const fs::path bin = fs::path(selfExe()).parent_path();
  std::error_code ec;
  for (const fs::path& share : {bin.parent_path() / "share" / "perigrain", bin / "share" / "perigrain"})
    if (fs::is_regular_file(share / relative, ec)) return share / relative;
  return {};
}

std::string shellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

std::string pythonInterpreter() {
  const char* p = std::getenv("PERIGRAIN_PYTHON");
  return p && *p ? p : "/usr/bin/python3";
}

namespace {
constexpr int kExecFailed = 127;  // the shell's code for a command that could not run
}

int runScript(const fs::path& script, const std::vector<std::string>& args) {
  std::vector<std::string> argv{pythonInterpreter(), script.string()};
  argv.insert(argv.end(), args.begin(), args.end());
  std::vector<char*> cargv;
  for (auto& a : argv) cargv.push_back(a.data());
  cargv.push_back(nullptr);
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) return -1;
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(kExecFailed);  // the parent died before prctl
    ::dup2(2, 1);
    ::execv(cargv[0], cargv.data());
    ::_exit(kExecFailed);
  }
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return -1;
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  const int code = WEXITSTATUS(status);
  return code == kExecFailed ? -1 : code;
}

bool drawFigures(const std::string& who, const std::string& relative, const std::vector<std::string>& args,
                 const std::string& otherwise) {
  const fs::path script = installedScript(relative);
  std::string later = fmt::format("{} {}", pythonInterpreter(),
                                  shellQuote(script.empty() ? fmt::format("share/perigrain/{}", relative) : script.string()));
  for (const auto& a : args) later += fmt::format(" {}", shellQuote(a));
  std::string why;
  const int code = script.empty() ? -2 : runScript(script, args);
  if (code == 0) return true;
  if (code == -2)
    why = fmt::format("share/perigrain/{} is not installed beside the binary", relative);
  else if (code == -1)
    why = fmt::format("{} cannot be run (set PERIGRAIN_PYTHON)", pythonInterpreter());
  else if (code == kScriptMissingModules)
    why = fmt::format("{} lacks matplotlib, h5py or pandas (Debian: apt install python3-matplotlib python3-h5py "
                      "python3-pandas)", pythonInterpreter());
  else
    why = fmt::format("the figure script failed (exit code {})", code);
  fmt::print(stderr, "{}: {}; {}; the matplotlib figures later: {}\n", who, why, otherwise, later);
  return false;
}

}  // namespace perigrain
