// Running the `perigrain` binary as a user would (fork/exec in a directory, stdin
// from /dev/null, stdout/stderr captured to files, exit code or signal, optional
// signal sent mid-run, timeout), shared by the end-to-end tests.
#pragma once
#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace perigrain_test {
namespace fs = std::filesystem;

struct ProcResult {
  int exit_code = -1;  // WEXITSTATUS, or -1 if the process did not exit normally
  int term_signal = 0; // the signal that killed it (a crash), 0 if none
  bool timed_out = false;
  long max_rss_kib = -1; // the process's peak resident set (wait4's ru_maxrss), -1 if not known
  std::string out, err;
  double seconds = 0;
  std::string describe() const {
    std::ostringstream s;
    s << "exit code " << exit_code;
    if (term_signal) s << ", killed by signal " << term_signal << " (" << strsignal(term_signal) << ")";
    if (timed_out) s << ", TIMED OUT";
    s << "\n--- stdout ---\n" << out.substr(0, 4000) << "\n--- stderr ---\n" << err.substr(0, 4000);
    return s.str();
  }
};

inline std::string readFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// The raw text of a top-level value of a summary.json (no JSON parser needed),
// leading spaces dropped; "" if the key is absent.
inline std::string summaryValue(const std::string& json, const std::string& key) {
  const auto k = json.find("\"" + key + "\"");
  if (k == std::string::npos) return "";
  const auto colon = json.find(':', k);
  const auto end = json.find_first_of(",\n}", colon);
  std::string v = json.substr(colon + 1, end - colon - 1);
  v.erase(0, v.find_first_not_of(' '));
  return v;
}

inline void writeFile(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

// Runs PERIGRAIN_BIN with `args` in `cwd`; stdout/stderr go to files under
// `capture_dir` (outside cwd, so they never count as files the driver left behind).
// `env` entries replace (or add to) the inherited environment; OMP_NUM_THREADS is 1
// unless given.
// With `stop.signal` set, sends that signal once `stop.when_exists` has existed for
// `stop.delay_s` seconds (a user pressing Ctrl-C / a scheduler's SIGTERM mid-run).
struct SignalPlan {
  int signal = 0;
  fs::path when_exists;
  double delay_s = 0;
  bool to_children = false;  // signal the process's children (the ranks under mpiexec), not the process
  int only_child = -1;       // with to_children: signal only this one of them (by pid order), e.g. one rank
};

// Direct children of `pid` (Linux: /proc/PID/task/PID/children).
inline std::vector<pid_t> childrenOf(pid_t pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/task/" + std::to_string(pid) + "/children");
  std::vector<pid_t> out;
  for (pid_t c; f >> c;) out.push_back(c);
  return out;
}

inline ProcResult runProgram(const std::string& program, const std::vector<std::string>& args, const fs::path& cwd,
                             const fs::path& capture_dir, std::map<std::string, std::string> env = {},
                             int timeout_s = 300, const SignalPlan& stop = {}) {
  static int counter = 0;  // one per test binary (inline: one definition)
  const int id = counter++;
  fs::create_directories(capture_dir);
  const fs::path out_path = capture_dir / ("proc_" + std::to_string(id) + ".stdout");
  const fs::path err_path = capture_dir / ("proc_" + std::to_string(id) + ".stderr");
  if (!env.count("OMP_NUM_THREADS")) env["OMP_NUM_THREADS"] = "1";

  std::vector<std::string> env_strings;
  for (char** e = environ; *e; ++e) {
    const std::string s(*e);
    const std::string key = s.substr(0, s.find('='));
    if (!env.count(key)) env_strings.push_back(s);
  }
  for (const auto& [k, v] : env) env_strings.push_back(k + "=" + v);
  std::vector<char*> envp;
  for (auto& s : env_strings) envp.push_back(s.data());
  envp.push_back(nullptr);

  std::vector<std::string> argv_strings{program};
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& s : argv_strings) argv.push_back(s.data());
  argv.push_back(nullptr);

  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = fork();
  if (pid < 0) {
    ProcResult r;
    r.err = "fork failed";
    return r;
  }
  if (pid == 0) {
    // Child: only async-signal-safe calls from here.
    const int fo = open(out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int fe = open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int fi = open("/dev/null", O_RDONLY);
    if (fo < 0 || fe < 0 || fi < 0 || chdir(cwd.c_str()) != 0) _exit(126);
    dup2(fi, 0);
    dup2(fo, 1);
    dup2(fe, 2);
    execve(argv[0], argv.data(), envp.data());
    _exit(127);
  }
  ProcResult r;
  int status = 0;
  struct rusage usage{};
  std::optional<std::chrono::steady_clock::time_point> seen;
  bool signalled = false;
  while (true) {
    const pid_t w = wait4(pid, &status, WNOHANG, &usage);
    if (w == pid) {
      r.max_rss_kib = usage.ru_maxrss;
      break;
    }
    if (stop.signal && !signalled) {
      if (!seen && fs::exists(stop.when_exists)) seen = std::chrono::steady_clock::now();
      if (seen && std::chrono::steady_clock::now() - *seen > std::chrono::duration<double>(stop.delay_s)) {
        if (stop.to_children) {
          auto children = childrenOf(pid);
          std::sort(children.begin(), children.end());
          if (stop.only_child >= 0) {
            if (static_cast<int>(children.size()) > stop.only_child) {
              kill(children[static_cast<std::size_t>(stop.only_child)], stop.signal);
              signalled = true;
            }
          } else {
            for (pid_t c : children) kill(c, stop.signal);
            signalled = !children.empty();
          }
        } else {
          kill(pid, stop.signal);
          signalled = true;
        }
      }
    }
    if (std::chrono::steady_clock::now() - t0 > std::chrono::seconds(timeout_s)) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      r.timed_out = true;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  if (WIFSIGNALED(status)) r.term_signal = WTERMSIG(status);
  r.out = readFile(out_path);
  r.err = readFile(err_path);
  return r;
}

// Every path under `dir`, relative to it.
inline std::set<std::string> listTree(const fs::path& dir) {
  std::set<std::string> out;
  std::error_code ec;
  if (!fs::exists(dir, ec)) return out;
  for (auto it = fs::recursive_directory_iterator(dir, ec); it != fs::recursive_directory_iterator(); ++it)
    out.insert(fs::relative(it->path(), dir).string());
  return out;
}

// Open MPI refuses to run as root and to start more ranks than cores unless told so:
// ci/env.sh tells every test; a test binary that starts mpiexec and is run alone (or
// by ctest, whose discovered tests get only the first entry of an ENVIRONMENT list)
// sets the same, keeping any value already there.
inline bool allowMpiAsRootAndOversubscribed() {
  for (const char* v : {"OMPI_ALLOW_RUN_AS_ROOT", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "OMPI_MCA_rmaps_base_oversubscribe"})
    setenv(v, "1", 0);
  return true;
}

// The non-empty lines of a text (a captured stderr).
inline std::vector<std::string> nonEmptyLines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);)
    if (!l.empty()) out.push_back(l);
  return out;
}

inline bool contains(const std::string& hay, const std::string& needle) { return hay.find(needle) != std::string::npos; }

#ifdef PERIGRAIN_BIN
inline ProcResult runPerigrain(const std::vector<std::string>& args, const fs::path& cwd, const fs::path& capture_dir,
                               std::map<std::string, std::string> env = {}, int timeout_s = 300,
                               const SignalPlan& stop = {}) {
  return runProgram(PERIGRAIN_BIN, args, cwd, capture_dir, std::move(env), timeout_s, stop);
}
#endif

}  // namespace perigrain_test
