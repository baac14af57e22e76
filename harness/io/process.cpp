#include "harness/io/process.hpp"

#include <fmt/format.h>
#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <regex>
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

namespace {
constexpr int kExecFailed = 127;  // the shell's code for a command that could not run
constexpr const char* kDebianPython = "/usr/bin/python3";
}  // namespace

std::string pythonInterpreter() {
  const char* p = std::getenv("PERIGRAIN_PYTHON");
  return p && *p ? p : kDebianPython;
}

int runScript(const fs::path& script, const std::vector<std::string>& args, std::string& output) {
  std::vector<std::string> argv{pythonInterpreter(), script.string()};
  argv.insert(argv.end(), args.begin(), args.end());
  std::vector<char*> cargv;
  for (auto& a : argv) cargv.push_back(a.data());
  cargv.push_back(nullptr);
  int pipe_fds[2];
  if (::pipe2(pipe_fds, O_CLOEXEC) != 0) return -1;
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(pipe_fds[0]);
    ::close(pipe_fds[1]);
    return -1;
  }
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(kExecFailed);  // the parent died before prctl
    ::dup2(pipe_fds[1], 1);
    ::dup2(pipe_fds[1], 2);
    ::execv(cargv[0], cargv.data());
    ::_exit(kExecFailed);
  }
  ::close(pipe_fds[1]);
  char buffer[4096];
  for (;;) {
    const ssize_t n = ::read(pipe_fds[0], buffer, sizeof buffer);
    if (n > 0) output.append(buffer, static_cast<std::size_t>(n));
    else if (n == 0 || errno != EINTR) break;
  }
  ::close(pipe_fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return -1;
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  const int code = WEXITSTATUS(status);
  return code == kExecFailed ? -1 : code;
}

namespace {
// The figure named by a script's `figures: cannot write 'PATH' (errno N): TEXT` line.
std::optional<FigureWriteError> writeErrorIn(const std::string& output) {
  static const std::regex line(R"(figures: cannot write '(.*)' \(errno ([0-9]+)\): .*)");
  std::smatch m;
  std::optional<FigureWriteError> e;
  for (std::sregex_iterator it(output.begin(), output.end(), line), end; it != end; ++it)
    e = FigureWriteError{(*it)[1].str(), std::stoi((*it)[2].str()), {}};
  return e;
}
}  // namespace

bool drawFigures(const std::string& who, const std::string& relative, const std::vector<std::string>& args,
                 const std::string& figures, FigureWriteError* write_error) {
  const fs::path script = installedScript(relative);
  std::string output;
  const int code = script.empty() ? -2 : runScript(script, args, output);
  std::optional<FigureWriteError> failed_write =
      code == kScriptWriteFailed ? writeErrorIn(output) : std::optional<FigureWriteError>();
  // The command that draws them later names a Python that may run: not one that could not.
  const std::string python = code != -1                          ? pythonInterpreter()
                             : pythonInterpreter() != kDebianPython ? std::string(kDebianPython)
                                                                    : std::string("python3");
  std::string later = fmt::format("{} {}", python,
                                  shellQuote(script.empty() ? fmt::format("share/perigrain/{}", relative) : script.string()));
  for (const auto& a : args) later += fmt::format(" {}", shellQuote(a));
  if (failed_write && write_error) {
    *write_error = *failed_write;
    write_error->command = later;
    return false;
  }
  // The script's own words, but for a missing module or a failed write: the line
  // below says that.
  if (code != kScriptMissingModules && !failed_write) std::fputs(output.c_str(), stderr);
  if (code == 0) return true;
  std::string why;
  if (code == -2)
    why = fmt::format("share/perigrain/{} is not installed beside the binary", relative);
  else if (code == -1)
    why = fmt::format("{} cannot be run (set PERIGRAIN_PYTHON to a Python with matplotlib)", pythonInterpreter());
  else if (code == kScriptMissingModules)
    why = fmt::format("{} lacks matplotlib, h5py or pandas (Debian: apt install python3-matplotlib python3-h5py "
                      "python3-pandas)", pythonInterpreter());
  else if (failed_write)
    why = fmt::format("cannot write '{}': {}", failed_write->path, std::strerror(failed_write->error_number));
  else
    why = fmt::format("the figure script failed (exit code {})", code);
  fmt::print(stderr, "{}: {} not drawn: {}; to draw them later: {}\n", who, figures, why, later);
  return false;
}

}  // namespace perigrain
