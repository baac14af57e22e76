#include "harness/study/study_command.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <memory>
#include <set>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <tuple>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <toml++/toml.h>

#include "harness/io/atomic_file.hpp"
#include "harness/io/fields_file.hpp"
#include "harness/io/number_text.hpp"
#include "harness/io/process.hpp"
#include "harness/io/stop_signal.hpp"
#include "harness/run/exit_codes.hpp"
#include "kernel/horizon.hpp"
#include "study_preset_convergence.hpp"
#include "study_preset_medium.hpp"
#include "study_preset_paper.hpp"
#include "study_preset_quick.hpp"
#include "study_preset_smoke.hpp"
#include "harness/scene/scene.hpp"


namespace fs = std::filesystem;

namespace perigrain {

namespace {


[[noreturn]] void studyError(const std::string& source, const toml::source_region& where, const std::string& key,
                             const std::string& detail) {
  throw SceneError(source, static_cast<int>(where.begin.line), static_cast<int>(where.begin.column), key, detail);
}

std::string gShort(double v) { return fmt::format("{:g}", v); }

std::vector<std::string> stringList(const toml::node& n, const std::string& source, const std::string& key) {
  const auto* a = n.as_array();
  if (!a) studyError(source, n.source(), key, fmt::format("{} must be an array of strings \"section.key=value\"", key));
  std::vector<std::string> out;
  for (const auto& e : *a) {
    const auto* s = e.as_string();
    if (!s || s->get().find('=') == std::string::npos)
      studyError(source, e.source(), key, fmt::format("{}: every entry must be a string \"section.key=value\"", key));
    out.push_back(s->get());
  }
  return out;
}

std::vector<double> numberList(const toml::node& n, const std::string& source, const std::string& key,
                               const std::string& allowed, bool (*ok)(double)) {
  const auto* a = n.as_array();
  if (!a || a->empty())
    studyError(source, n.source(), key, fmt::format("{} must be a non-empty array of numbers ({})", key, allowed));
  std::vector<double> out;
  for (const auto& e : *a) {
    double v;
    if (const auto* f = e.as_floating_point())
      v = f->get();
    else if (const auto* i = e.as_integer())
      v = static_cast<double>(i->get());
    else
      studyError(source, e.source(), key, fmt::format("{}: every entry must be a number ({})", key, allowed));
    if (!ok(v)) studyError(source, e.source(), key, fmt::format("{} = {} is out of range: allowed {}", key, v, allowed));
    out.push_back(v);
  }
  return out;
}

// ---------------------------------------------------------------------------------------
// Running: one child process per run.


struct StudyOptions {
  std::string study_file, preset, out_dir, aggregate_dir, mpi_launcher = "mpiexec";
  std::vector<std::string> sets;  // --set: after the study file's own sets, for every run
  int jobs = 1, threads = 0, mpi = 0, slurm_parallel = 0;
  std::string slurm_time = "04:00:00", slurm_mem = "4G";  // per array task
  bool emit_slurm = false, no_figures = false, retry_failed = false, print_preset = false, quiet = false;
};

struct Paths {
  fs::path root;
  fs::path runDir(const std::string& id) const { return root / "runs" / id; }
  fs::path summary(const std::string& id) const { return runDir(id) / "summary.json"; }
  // A run is finished when its summary exists and says neither that it was stopped
  // by SIGINT/SIGTERM (complete outputs, but not a result) nor that an output could
  // not be written (a failed run, continued from its checkpoint by --retry-failed).
  bool finished(const std::string& id) const {
    std::ifstream f(summary(id));
    if (!f) return false;
    const nlohmann::json j = nlohmann::json::parse(f, nullptr, false);
    return j.is_object() && j.value("stop_signal", 0) == 0 && j.value("exit_code", kExitOk) != kExitOutputFailed;
  }
  fs::path failedMark(const std::string& id) const { return root / "runs" / (id + ".failed"); }
  fs::path log(const std::string& id) const { return root / "logs" / (id + ".log"); }
  fs::path post(const std::string& id) const { return root / "post" / id; }
};

// `perigrain run` of one sample, quiet and without figures (the study draws its own).
std::vector<std::string> runArgs(const Study& s, const StudyRun& r, const std::string& out) {
  std::vector<std::string> a{"run"};
  if (!s.scene.empty()) a.push_back(s.scene);
  for (const auto& x : r.sets) {
    a.push_back("--set");
    a.push_back(x);
  }
  a.push_back("--overwrite");  // a run the study starts again replaces its own earlier attempt
  a.push_back("--no-figures");
  a.push_back("--out");
  a.push_back(out);
  a.push_back("--quiet");  // last, after the --out directory: the Slurm script reads ARGS[-2]
  return a;
}

bool hasResolutionAxis(const std::vector<StudyRun>& runs) {
  return std::any_of(runs.begin(), runs.end(), [](const StudyRun& r) { return r.nodes_per_diameter > 0; });
}

// The manifest names every run and its arguments; a directory that holds another study's
// manifest is refused (mixing two studies' runs would corrupt the aggregation). Only a
// study with a nodes_per_diameter axis has that column, so that the manifests of studies
// without one, and with them the resumption of their directories, stay as they were.
// `seventeen_digits`: phi and psi as earlier versions wrote them (17 significant
// digits), so that a study they started is still recognised as the same one.
std::string manifestText(const Study& s, const std::vector<StudyRun>& runs, bool seventeen_digits = false) {
  const auto num = seventeen_digits ? g17 : shortestText;
  const bool axis = hasResolutionAxis(runs);
  std::string t = axis ? "id,phi,psi,seed,nodes_per_diameter,scene,sets\n" : "id,phi,psi,seed,scene,sets\n";
  for (const auto& r : runs) {
    std::string sets;
    for (const auto& x : r.sets) {
      std::string v = x;
      if (seventeen_digits && x == "sample.grains.phi=" + shortestText(r.phi)) v = "sample.grains.phi=" + g17(r.phi);
      if (seventeen_digits && x == "materials.psi=" + shortestText(r.psi)) v = "materials.psi=" + g17(r.psi);
      sets += (sets.empty() ? "" : ";") + v;
    }
    const std::string npd = axis ? fmt::format("{},", r.nodes_per_diameter) : std::string();
    t += fmt::format("{},{},{},{},{}{},\"{}\"\n", r.id, num(r.phi), num(r.psi), r.seed, npd,
                     s.scene.empty() ? "<default>" : s.scene, sets);
  }
  return t;
}

std::string readText(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string hms(double s) {
  if (s < 0) return "?";
  const long t = std::lround(s);
  if (t >= 3600) return fmt::format("{}h{:02d}m{:02d}s", t / 3600, (t / 60) % 60, t % 60);
  if (t >= 60) return fmt::format("{}m{:02d}s", t / 60, t % 60);
  return fmt::format("{}s", t);
}

struct Child {
  pid_t pid;
  std::size_t run;
};

pid_t spawnRun(const StudyOptions& o, const std::vector<std::string>& args, int threads, const fs::path& log) {
  std::vector<std::string> argv;
  if (o.mpi > 0) {
    argv = {o.mpi_launcher, "-n", std::to_string(o.mpi)};
  }
  argv.push_back(selfExe());
  argv.insert(argv.end(), args.begin(), args.end());
  std::vector<char*> cargv;
  for (auto& a : argv) cargv.push_back(a.data());
  cargv.push_back(nullptr);
  const std::string log_s = log.string();
  const std::string thr = std::to_string(threads);
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("fork failed");
  if (pid == 0) {
    // Child: same process group (a terminal Ctrl-C reaches the runs too); output to the log.
    signal(SIGINT, SIG_DFL);
    signal(SIGTERM, SIG_DFL);
    const int fd = open(log_s.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      dup2(fd, 1);
      dup2(fd, 2);
      close(fd);
    }
    setenv("OMP_NUM_THREADS", thr.c_str(), 1);
    if (o.mpi > 0)
      execvp(cargv[0], cargv.data());
    else
      execv(cargv[0], cargv.data());
    std::fprintf(stderr, "perigrain study: cannot execute %s\n", cargv[0]);
    _exit(127);
  }
  return pid;
}

// The counts of one executeRuns call.
struct RunCounts {
  std::size_t total = 0, to_run = 0;
  int skipped = 0, failed_before = 0, done = 0, failed = 0;
  // Ended by a signal the study did not send (SIGKILL by a user or the OOM
  // killer): not failures of the run, so not marked failed; the next call
  // continues them from their checkpoints.
  int killed = 0;
};

// The runs to start: not finished, and not failed before unless --retry-failed
// (whose failure marks are removed).
std::vector<std::size_t> pendingRuns(const StudyOptions& o, const std::vector<StudyRun>& runs, const Paths& P,
                                     RunCounts& c) {
  std::vector<std::size_t> todo;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const auto& id = runs[i].id;
    if (P.finished(id)) {
      ++c.skipped;
      continue;
    }
    if (fs::exists(P.failedMark(id))) {
      if (!o.retry_failed) {
        ++c.failed_before;
        continue;
      }
      fs::remove(P.failedMark(id));
    }
    todo.push_back(i);
  }
  c.total = runs.size();
  c.to_run = todo.size();
  return todo;
}

int threadsPerRun(const StudyOptions& o) {
  const int cores = std::max(1u, std::thread::hardware_concurrency());
  const int jobs = std::max(1, o.jobs);
  const int ranks = std::max(1, o.mpi);
  return o.threads > 0 ? o.threads : std::max(1, cores / (jobs * ranks));
}

// The arguments that (re)start a run. A run stopped or killed half-way continues
// from its checkpoint (bitwise the same result as an uninterrupted run); without
// one it is started afresh.
std::vector<std::string> startArgs(const Study& s, const StudyRun& r, const Paths& P) {
  if (fs::exists(P.runDir(r.id) / "ckpt.bin") || fs::exists(P.runDir(r.id) / "ckpt.prev.bin"))
    return {"run", "--restart", P.runDir(r.id).string(), "--quiet", "--no-figures"};
  std::error_code ec;
  fs::remove_all(P.runDir(r.id), ec);
  return runArgs(s, r, P.runDir(r.id).string());
}

// The study's progress line on stderr: rewritten in place on a terminal (at most
// once a second), one line every 30 s to a log.
class ProgressLine {
 public:
  explicit ProgressLine(bool quiet) : quiet_(quiet), tty_(isatty(2)) {}
  bool tty() const { return tty_; }
  double elapsed() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }

  void print(const RunCounts& c, std::size_t running, bool force) {
    if (quiet_) return;
    const auto now = std::chrono::steady_clock::now();
    if (!force && now - last_print_ < std::chrono::seconds(tty_ ? 1 : 30)) return;
    last_print_ = now;
    const int finished = c.done + c.failed;
    const double el = elapsed();
    const double eta = finished > 0 ? el / finished * (c.to_run - finished) : -1;
    const std::string line =
        fmt::format("study: {}/{} runs done ({} skipped, {} failed), {} running, elapsed {}, ETA {}",
                    c.skipped + c.done, c.total, c.skipped, c.failed, running, hms(el), hms(eta));
    if (tty_)
      std::fprintf(stderr, "\r%s\033[K", line.c_str());
    else
      std::fprintf(stderr, "%s\n", line.c_str());
  }

 private:
  bool quiet_, tty_;
  std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now();
  std::chrono::steady_clock::time_point last_print_ = t0_ - std::chrono::hours(1);
};

// A run that has exited: done when it left a finished summary (exit 0, full
// failure, or 3/4 with a summary: the aggregation reads which), killed (see
// RunCounts) when a signal ended it, else failed and marked.
void recordExit(const StudyOptions& o, const Paths& P, const std::string& id, int status, bool tty, RunCounts& c) {
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  if (P.finished(id)) {
    ++c.done;
    if (code != 0 && !o.quiet)
      fmt::print(stderr, "{}study: run {} exited with code {} (summary written; see {})\n", tty ? "\n" : "", id, code,
                 P.log(id).string());
    return;
  }
  if (WIFSIGNALED(status)) {
    ++c.killed;
    if (!o.quiet)
      fmt::print(stderr, "{}study: run {} was killed by signal {} ({}) before it finished; the next call continues it "
                         "from its checkpoint; log: {}\n",
                 tty ? "\n" : "", id, WTERMSIG(status), strsignal(WTERMSIG(status)), P.log(id).string());
    return;
  }
  ++c.failed;
  writeFileAtomic(P.failedMark(id).string(), fmt::format("exit_code = {}\nlog = \"{}\"\n", code, P.log(id).string()));
  if (!o.quiet)
    fmt::print(stderr, "{}study: run {} FAILED with exit code {} (no finished summary.json); log: {}\n", tty ? "\n" : "",
               id, code, P.log(id).string());
}

// A run stopped by us is not finished (its summary says stop_signal); it has
// written a checkpoint on the way out, and the next call continues it from there.
void stopRuns(const StudyOptions& o, const std::vector<Child>& running) {
  for (const auto& c : running) kill(c.pid, SIGTERM);
  for (const auto& c : running) waitpid(c.pid, nullptr, 0);
  if (!o.quiet)
    fmt::print(stderr, "\nstudy: interrupted; {} runs stopped half-way will continue from their checkpoints on the "
                       "next call\n",
               running.size());
}

// Runs every unfinished run of the study; returns the number of failed runs (no
// summary); `killed`: see RunCounts.
int executeRuns(const StudyOptions& o, const Study& s, const std::vector<StudyRun>& runs, const Paths& P,
                bool& interrupted, int& killed) {
  const int jobs = std::max(1, o.jobs);
  const int threads = threadsPerRun(o);
  RunCounts c;
  const std::vector<std::size_t> todo = pendingRuns(o, runs, P, c);
  if (!o.quiet)
    fmt::print(stderr,
               "perigrain study '{}': {} runs, {} already finished (skipped), {} failed before (not retried{}), {} to "
               "run; {} at a time x {} threads{} -> {}\n",
               s.name, runs.size(), c.skipped, c.failed_before, o.retry_failed ? "" : "; --retry-failed reruns them",
               todo.size(), jobs, threads, o.mpi > 0 ? fmt::format(" x {} MPI ranks", o.mpi) : "", P.root.string());

  installStopSignalHandlers();
  ProgressLine progress(o.quiet);
  std::vector<Child> running;
  std::size_t next = 0;
  while ((next < todo.size() || !running.empty())) {
    if (stopRequested()) break;
    for (; next < todo.size() && static_cast<int>(running.size()) < jobs; ++next) {
      const StudyRun& r = runs[todo[next]];
      running.push_back({spawnRun(o, startArgs(s, r, P), threads, P.log(r.id)), todo[next]});
    }
    progress.print(c, running.size(), false);
    int status = 0;
    const pid_t pid = waitpid(-1, &status, WNOHANG);
    if (pid <= 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      continue;
    }
    const auto it = std::find_if(running.begin(), running.end(), [&](const Child& ch) { return ch.pid == pid; });
    if (it == running.end()) continue;
    const StudyRun& r = runs[it->run];
    running.erase(it);
    if (stopRequested()) break;
    recordExit(o, P, r.id, status, progress.tty(), c);
    progress.print(c, running.size(), true);
  }
  if (stopRequested()) {
    interrupted = true;
    stopRuns(o, running);
  } else {
    progress.print(c, running.size(), true);
    if (!o.quiet && progress.tty()) std::fprintf(stderr, "\n");
  }
  restoreStopSignalHandlers();
  if (!o.quiet && !interrupted)
    fmt::print(stderr, "study: {} runs in {} ({} failed{})\n", c.done, hms(progress.elapsed()), c.failed,
               c.killed > 0 ? fmt::format(", {} killed", c.killed) : std::string());
  killed = c.killed;
  return c.failed + c.failed_before;
}

// ---------------------------------------------------------------------------------------
// Post-processing of one run: the final damage field as a sparse CSV plus a grain table,
// read from fields.h5 (so that the figure scripts need no HDF5 module).

void postProcessRun(const Paths& P, const std::string& id) {
  const fs::path out = P.post(id);
  if (fs::exists(out / "grains.csv") && fs::exists(out / "damage.csv") &&
      fs::last_write_time(out / "grains.csv") >= fs::last_write_time(P.summary(id)))
    return;
  const fs::path h5 = P.runDir(id) / "fields.h5";
  const std::optional<FieldsReader> f = FieldsReader::open(h5.string());
  StaticFields statics;
  FieldsSnapshot final_state;
  if (!f || !f->staticFields(statics)) throw std::runtime_error("cannot read " + h5.string());
  const int last = f->snapshotCount() - 1;
  if (last < 0 || !f->snapshot(last, final_state)) throw std::runtime_error(h5.string() + ": no snapshot");
  const auto& phase = statics.phase;
  const auto& grain = statics.grain;
  const auto& damage = final_state.damage;
  const std::size_t n = phase.size();
  const double dx = f->dx();
  // Node (ix, iy) sits at ((ix + 0.5) dx, (iy + 0.5) dx), as in /coordinates.
  std::vector<double> coords(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    coords[3 * i] = (static_cast<double>(i % f->nx()) + 0.5) * dx;
    coords[3 * i + 1] = (static_cast<double>(i / f->nx()) + 0.5) * dx;
  }
  double xmin = 1e300, xmax = -1e300, ymin = 1e300, ymax = -1e300;
  for (std::size_t i = 0; i < n; ++i) {
    xmin = std::min(xmin, coords[3 * i]);
    xmax = std::max(xmax, coords[3 * i]);
    ymin = std::min(ymin, coords[3 * i + 1]);
    ymax = std::max(ymax, coords[3 * i + 1]);
  }
  struct G {
    double sx = 0, sy = 0;
    long nodes = 0, damaged = 0, nsum = 0;
    bool edge = false;
  };
  std::map<int, G> grains;
  std::string dcsv = "x,y,n,phase,grain\n";
  for (std::size_t i = 0; i < n; ++i) {
    const double x = coords[3 * i], y = coords[3 * i + 1];
    if (grain[i] >= 0) {
      auto& g = grains[grain[i]];
      g.sx += x;
      g.sy += y;
      ++g.nodes;
      g.damaged += damage[i] > 0;
      g.nsum += damage[i];
      g.edge |= x < xmin + 0.5 * dx || x > xmax - 0.5 * dx || y < ymin + 0.5 * dx || y > ymax - 0.5 * dx;
    }
    if (damage[i] > 0) dcsv += fmt::format("{},{},{},{},{}\n", g17(x), g17(y), damage[i], phase[i], grain[i]);
  }
  std::string gcsv = "grain,xc,yc,r,nodes,damaged_nodes,n_sum,touches_edge\n";
  for (const auto& [gid, g] : grains)
    gcsv += fmt::format("{},{},{},{},{},{},{},{}\n", gid, g17(g.sx / g.nodes), g17(g.sy / g.nodes),
                        g17(std::sqrt(g.nodes * dx * dx / M_PI)), g.nodes, g.damaged, g.nsum, g.edge ? 1 : 0);
  double horizon = 3;
  try {
    const auto t = toml::parse_file((P.runDir(id) / "scene.resolved.toml").string());
    horizon = t["sample"]["horizon"].value_or(3.0);
  } catch (const std::exception&) {
  }
  nlohmann::ordered_json meta;
  meta["dx"] = dx;
  meta["xmin"] = xmin;
  meta["xmax"] = xmax;
  meta["ymin"] = ymin;
  meta["ymax"] = ymax;
  meta["horizon"] = horizon;
  meta["neighbours"] = HorizonStencil(horizon, 1.0).size();
  meta["snapshot"] = fmt::format("snapshot_{:04d}", last);
  fs::create_directories(out);
  writeFileAtomic((out / "damage.csv").string(), dcsv);
  writeFileAtomic((out / "meta.json").string(), meta.dump(2) + "\n");
  writeFileAtomic((out / "grains.csv").string(), gcsv);  // last: marks the post-processing complete
}

// ---------------------------------------------------------------------------------------
// Aggregation (paper Sec. 5): broken bonds per phase cumulated over the samples of each
// (phi, psi); d = N_g / N_tot (Eq. 8) from the cumulated node damage; d_std = standard
// deviation (n - 1) of the per-sample d.

struct ManifestRow {
  std::string id;
  double phi, psi;
  std::int64_t seed;
  int nodes_per_diameter = 0;  // 0: the study has no resolution axis
};

struct Manifest {
  bool resolution_axis = false;  // a nodes_per_diameter column (see manifestText)
  std::vector<ManifestRow> rows;
};

Manifest readManifest(const fs::path& root) {
  std::ifstream f(root / "manifest.csv");
  if (!f) throw std::runtime_error((root / "manifest.csv").string() + ": no study manifest (not a study directory)");
  Manifest m;
  std::string line;
  std::getline(f, line);
  m.resolution_axis = line.rfind("id,phi,psi,seed,nodes_per_diameter,", 0) == 0;
  while (std::getline(f, line)) {
    if (line.empty()) continue;
    std::stringstream ss(line);
    ManifestRow r;
    std::string phi, psi, seed, npd;
    std::getline(ss, r.id, ',');
    std::getline(ss, phi, ',');
    std::getline(ss, psi, ',');
    std::getline(ss, seed, ',');
    r.phi = std::stod(phi);
    r.psi = std::stod(psi);
    r.seed = std::stoll(seed);
    if (m.resolution_axis) {
      std::getline(ss, npd, ',');
      r.nodes_per_diameter = std::stoi(npd);
    }
    m.rows.push_back(r);
  }
  return m;
}

constexpr const char* kClasses[] = {"matrix", "grain", "interface", "inter_grain"};

// The cumulated results of the samples of one (phi, psi) (and nodes_per_diameter, where
// the study has that axis).
struct CellTotals {
  std::int64_t broken[4] = {0, 0, 0, 0}, ng = 0, ntot = 0;
  std::int64_t grains[4] = {0, 0, 0, 0};  // reached, crossed, deflected, bypassed (summed over runs)
  std::vector<double> d, peak;
  int excluded = 0, missing = 0;
};
using CellKey = std::tuple<double, double, int>;  // phi, psi, nodes_per_diameter (0: no axis)
using CellMap = std::map<CellKey, CellTotals>;

// One finished run's summary.json counts.
struct RunDamage {
  bool full_failure = false;
  std::int64_t broken[4] = {0, 0, 0, 0}, ng = 0, ntot = 0;
  double d = 0;
  // How the crack met the grains (summary.json, harness/run/crack_pattern.hpp).
  std::int64_t grains[4] = {0, 0, 0, 0};  // reached, crossed, deflected, bypassed
};

constexpr const char* kGrainsReachedKeys[4] = {"grains_reached", "grains_crossed", "grains_deflected",
                                               "grains_bypassed"};

nlohmann::json readSummary(const Paths& P, const std::string& id) {
  try {
    std::ifstream f(P.summary(id));
    return nlohmann::json::parse(f);
  } catch (const std::exception& e) {
    throw std::runtime_error(P.summary(id).string() + ": " + e.what());
  }
}

// (j is not const: its operator[] reads broken_bonds as the summary's other readers do.)
RunDamage runDamage(nlohmann::json& j) {
  RunDamage r;
  r.full_failure = j.value("full_failure", false);
  for (int c = 0; c < 4; ++c) r.broken[c] = j["broken_bonds"].value(kClasses[c], std::int64_t{0});
  r.ng = j.value("damage_grain_N_g", std::int64_t{0});
  r.ntot = j.value("damage_total_N_tot", std::int64_t{0});
  r.d = r.ntot > 0 ? static_cast<double>(r.ng) / r.ntot : 0.0;
  for (int t = 0; t < 4; ++t) r.grains[t] = j.value(kGrainsReachedKeys[t], std::int64_t{0});
  return r;
}

constexpr const char* kRunsCsvHeader =
    "id,phi,psi,seed,status,full_failure,d,broken_matrix,broken_grain,broken_interface,broken_inter_grain,N_g,N_tot,"
    "peak_stress_over_sigma_m,strain_at_peak,snapbacks,steps,nodes,bonds,grains,phi_meshed,wall_seconds,threads,"
    "ranks,grains_reached,grains_crossed,grains_deflected,grains_bypassed,crack_pattern\n";

// The nodes_per_diameter column that ends the rows of runs.csv and aggregate.csv in a
// study with that axis ("" in one without).
std::string resolutionCell(bool axis, int npd) { return axis ? fmt::format(",{}", npd) : std::string(); }

std::string unfinishedRunRow(const ManifestRow& r, const Paths& P, bool axis) {
  return fmt::format("{},{},{},{},{},,,,,,,,,,,,,,,,,,,,,,,{}\n", r.id, gShort(r.phi), gShort(r.psi), r.seed,
                     fs::exists(P.failedMark(r.id)) ? "failed" : "missing", resolutionCell(axis, r.nodes_per_diameter));
}

std::string finishedRunRow(const ManifestRow& r, const nlohmann::json& j, const RunDamage& g, bool axis) {
  const bool full = g.full_failure;
  return fmt::format("{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}{}\n", r.id,
                     gShort(r.phi), gShort(r.psi), r.seed, full ? "ok" : "not_full_failure", full ? 1 : 0, g17(g.d),
                     g.broken[0], g.broken[1], g.broken[2], g.broken[3], g.ng, g.ntot,
                     g17(j.value("peak_stress_over_sigma_m", 0.0)), g17(j.value("strain_at_peak", 0.0)),
                     j.value("snapbacks", 0), j.value("steps", 0), j.value("nodes", 0), j.value("bonds", 0),
                     j.value("grains", 0), g17(j.value("phi_meshed", 0.0)), g17(j.value("wall_seconds", 0.0)),
                     j.value("threads", 0), j.value("ranks", 0), g.grains[0], g.grains[1], g.grains[2], g.grains[3],
                     j.value("crack_pattern", std::string()), resolutionCell(axis, r.nodes_per_diameter));
}

void addToCell(CellTotals& a, const RunDamage& g, double peak) {
  for (int c = 0; c < 4; ++c) a.broken[c] += g.broken[c];
  a.ng += g.ng;
  a.ntot += g.ntot;
  for (int t = 0; t < 4; ++t) a.grains[t] += g.grains[t];
  a.d.push_back(g.d);
  a.peak.push_back(peak);
}

// Mean and standard deviation (n - 1; 0 for one value, NaN for none).
std::pair<double, double> meanStd(const std::vector<double>& v) {
  if (v.empty()) return std::pair<double, double>(NAN, NAN);
  double m = 0;
  for (double x : v) m += x;
  m /= v.size();
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::pair<double, double>(m, v.size() > 1 ? std::sqrt(s / (v.size() - 1)) : 0.0);
}

std::string aggregateCsv(const CellMap& acc, bool axis) {
  std::string csv =
      "phi,psi,d,d_std,broken_matrix,broken_grain,broken_interface,broken_inter_grain,samples,N_g,N_tot,d_mean,"
      "peak_stress_over_sigma_m_mean,peak_stress_over_sigma_m_std,excluded,missing,d_bulk,grains_reached,"
      "crossed_fraction,deflected_fraction,bypassed_fraction";
  csv += axis ? ",nodes_per_diameter\n" : "\n";
  for (const auto& [k, a] : acc) {
    const auto& [phi, psi, npd] = k;
    const auto [dm, ds] = meanStd(a.d);
    const auto [pm, ps] = meanStd(a.peak);
    const double d = a.ntot > 0 ? static_cast<double>(a.ng) / a.ntot : NAN;
    // d_bulk: the share of broken bonds that lie wholly inside grains (grain-grain and
    // inter-grain bonds), i.e. Eq. 8 without the half of each broken interface bond that
    // n(x) puts on the grain node: it separates cracks through grains from cracks that
    // only graze them within one horizon.
    const std::int64_t btot = a.broken[0] + a.broken[1] + a.broken[2] + a.broken[3];
    const double d_bulk = btot > 0 ? static_cast<double>(a.broken[1] + a.broken[3]) / btot : NAN;
    // The crack-pattern types: the share of the grains the crack reached (over the
    // cell's runs) that it crossed, ran along, passed by.
    const auto share = [&](int t) { return a.grains[0] > 0 ? static_cast<double>(a.grains[t]) / a.grains[0] : NAN; };
    csv += fmt::format("{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}{}\n", gShort(phi), gShort(psi),
                       g17(d), g17(ds), a.broken[0], a.broken[1], a.broken[2], a.broken[3], a.d.size(), a.ng, a.ntot,
                       g17(dm), g17(pm), g17(ps), a.excluded, a.missing, g17(d_bulk), a.grains[0], g17(share(1)),
                       g17(share(2)), g17(share(3)), resolutionCell(axis, npd));
  }
  return csv;
}

void printAggregate(const CellMap& acc, bool axis) {
  fmt::print("{:>5} {:>6}{} {:>8} {:>8} {:>8}\n", "phi", "psi", axis ? "    npd" : "", "d", "d_std", "samples");
  for (const auto& [k, a] : acc) {
    const auto& [phi, psi, npd] = k;
    const double ds = meanStd(a.d).second;
    fmt::print("{:>5} {:>6}{} {:>8.4f} {:>8.4f} {:>8}\n", gShort(phi), gShort(psi),
               axis ? fmt::format(" {:>6}", npd) : std::string(), a.ntot > 0 ? static_cast<double>(a.ng) / a.ntot : NAN,
               ds, a.d.size());
  }
}

int aggregate(const fs::path& root, bool quiet) {
  const Manifest m = readManifest(root);
  const auto& rows = m.rows;
  const bool axis = m.resolution_axis;
  CellMap acc;
  std::string runs_csv = kRunsCsvHeader;
  if (axis) runs_csv.insert(runs_csv.size() - 1, ",nodes_per_diameter");
  Paths P{root};
  int missing = 0, post_errors = 0;
  for (const auto& r : rows) {
    auto& a = acc[{r.phi, r.psi, r.nodes_per_diameter}];
    if (!P.finished(r.id)) {
      ++a.missing;
      ++missing;
      runs_csv += unfinishedRunRow(r, P, axis);
      continue;
    }
    nlohmann::json j = readSummary(P, r.id);
    const RunDamage g = runDamage(j);
    runs_csv += finishedRunRow(r, j, g, axis);
    if (!g.full_failure) {
      ++a.excluded;  // the paper takes the damage after full failure only
      continue;
    }
    addToCell(a, g, j.value("peak_stress_over_sigma_m", 0.0));
    try {
      postProcessRun(P, r.id);
    } catch (const std::exception& e) {
      ++post_errors;
      fmt::print(stderr, "study: post-processing {} failed: {}\n", r.id, e.what());
    }
  }
  writeFileAtomic((root / "runs.csv").string(), runs_csv);
  writeFileAtomic((root / "aggregate.csv").string(), aggregateCsv(acc, axis));
  if (!quiet) {
    fmt::print(stderr, "study: aggregated {} runs ({} missing or failed) -> {}\n", rows.size() - missing, missing,
               (root / "aggregate.csv").string());
    printAggregate(acc, axis);
  }
  return post_errors;
}

fs::path figuresScript() {
  if (const char* e = std::getenv("PERIGRAIN_FIGURES_SCRIPT")) return e;
  return installedScript("study/figures.py");
}

void makeFigures(const fs::path& root, bool quiet) {
  const fs::path script = figuresScript();
  const std::string cmd = fmt::format("/usr/bin/python3 {} {}", shellQuote(script.string()), shellQuote(root.string()));
  if (script.empty() || !fs::exists(script)) {
    fmt::print(stderr, "study: figure script share/perigrain/study/figures.py not found beside the binary; run "
               "harness/study/figures.py {} by hand\n", root.string());
    return;
  }
  if (!quiet) fmt::print(stderr, "study: figures: {}\n", cmd);
  const int rc = std::system(cmd.c_str());
  if (rc != 0) fmt::print(stderr, "study: the figure script failed (status {})\n", rc);
}

// ---------------------------------------------------------------------------------------
// Slurm: a job array, one task per run (an MPI job under srun), and a manifest.

// A run gets SIGTERM this long before its task's time limit: enough for a checkpoint
// and the outputs of a paper-size run.
constexpr int kSlurmStopGraceSeconds = 300;

// The study's scene as the scripts name it: relative to the study directory, which
// the scripts run in (an absolute path only where no relative one exists).
Study slurmStudy(Study s, const Paths& P) {
  if (s.scene.empty()) return s;
  std::error_code ec;
  const fs::path scene = fs::weakly_canonical(s.scene, ec), root = fs::weakly_canonical(fs::absolute(P.root), ec);
  const fs::path rel = scene.lexically_relative(root);
  if (!ec && !rel.empty()) s.scene = rel.string();
  return s;
}

// One .args file per array task (the run's arguments, one a line) and manifest.tsv;
// run directories relative to the study directory, numbers as the shortest decimals
// that read back as the same doubles.
void writeSlurmTasks(const Study& s, const std::vector<StudyRun>& runs, const fs::path& dir) {
  fs::create_directories(dir / "tasks");
  std::string manifest = "task\tid\tphi\tpsi\tseed\tout\n";
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const auto& r = runs[i];
    const std::string out = (fs::path("runs") / r.id).string();
    std::string args;
    for (const auto& a : runArgs(s, r, out)) args += a + "\n";
    writeFileAtomic((dir / "tasks" / fmt::format("{}.args", i)).string(), args);
    manifest += fmt::format("{}\t{}\t{}\t{}\t{}\t{}\n", i, r.id, shortestText(r.phi), shortestText(r.psi), r.seed, out);
  }
  writeFileAtomic((dir / "manifest.tsv").string(), manifest);
}

// The lines every script starts its work with: into the study directory (Slurm runs a
// batch script in the directory it was submitted from), refusing any other.
constexpr const char* kSlurmIntoStudyDir =
    "cd \"${SLURM_SUBMIT_DIR:-.}\"\n"
    "if [ ! -f manifest.csv ] || [ ! -d slurm/tasks ]; then\n"
    "  echo \"$PWD is not the study directory: submit from it (slurm/submit.sh does)\" >&2; exit 2\n"
    "fi\n";

// study.sbatch: the job array, one task per run.
std::string slurmArrayScript(const StudyOptions& o, const Study& s, std::size_t n, const std::string& exe) {
  const int ranks = std::max(1, o.mpi);
  const int threads = std::max(1, o.threads);
  return fmt::format(
      "#!/bin/bash\n"
      "# PeriGrain study '{name}': {n} runs, one Slurm array task each (an MPI job of {ranks} ranks x {threads}\n"
      "# OpenMP threads under srun). Paths are relative to the study directory (this file's parent):\n"
      "# submit from there:  sbatch slurm/study.sbatch  (or slurm/submit.sh, which adds the aggregation).\n"
      "# Then collect:  {exe} study --aggregate .\n"
      "# A task whose run already has a summary.json exits at once, so resubmitting is a resume.\n"
      "#SBATCH --job-name=perigrain-{name}\n"
      "#SBATCH --array=0-{last}{par}\n"
      "#SBATCH --ntasks={ranks}\n"
      "#SBATCH --cpus-per-task={threads}\n"
      "#SBATCH --output=logs/slurm-%A_%a.log\n"
      "#SBATCH --time={time}\n"
      "#SBATCH --mem={mem}\n"
      "# SIGTERM to the run {grace} s before the time limit: it checkpoints and stops (exit 143);\n"
      "# resubmitting the array continues it from there.\n"
      "#SBATCH --signal=TERM@{grace}\n"
      "# Site settings (remove one '#' to use):\n"
      "##SBATCH --partition=PARTITION\n"
      "##SBATCH --account=ACCOUNT\n"
      "set -euo pipefail\n"
      "{into}"
      "mapfile -t ARGS < slurm/tasks/${{SLURM_ARRAY_TASK_ID}}.args\n"
      "OUT=\"${{ARGS[-2]}}\"\n"
      "if [ -f \"$OUT/summary.json\" ] && ! grep -q '\"stop_signal\": [1-9]\\|\"exit_code\": {failed}' \"$OUT/summary.json\"; "
      "then\n"
      "  echo \"$OUT finished before; skipping\"; exit 0\n"
      "fi\n"
      "export OMP_NUM_THREADS=${{SLURM_CPUS_PER_TASK:-{threads}}}\n"
      "# A run stopped (scancel, time limit: SIGTERM) or killed half-way continues from its checkpoint.\n"
      "if [ -f \"$OUT/ckpt.bin\" ] || [ -f \"$OUT/ckpt.prev.bin\" ]; then\n"
      "  srun {exe} run --restart \"$OUT\" --quiet\n"
      "else\n"
      "  rm -rf \"$OUT\"\n"
      "  srun {exe} \"${{ARGS[@]}}\"\n"
      "fi\n",
      fmt::arg("name", s.name), fmt::arg("n", n), fmt::arg("ranks", ranks), fmt::arg("threads", threads),
      fmt::arg("exe", exe), fmt::arg("last", n - 1), fmt::arg("into", kSlurmIntoStudyDir),
      fmt::arg("failed", kExitOutputFailed),
      fmt::arg("time", o.slurm_time), fmt::arg("mem", o.slurm_mem), fmt::arg("grace", kSlurmStopGraceSeconds),
      fmt::arg("par", o.slurm_parallel > 0 ? fmt::format("%{}", o.slurm_parallel) : std::string()));
}

// aggregate.sbatch: the aggregation as a job of its own, after every array task has ended well.
std::string slurmAggregateScript(const Study& s, const std::string& exe) {
  return fmt::format(
      "#!/bin/bash\n"
      "# After the array of study.sbatch (submit both with slurm/submit.sh); run in the study directory.\n"
      "#SBATCH --job-name=perigrain-{name}-aggregate\n"
      "#SBATCH --ntasks=1\n"
      "#SBATCH --time=00:30:00\n"
      "#SBATCH --output=logs/slurm-aggregate-%j.log\n"
      "##SBATCH --partition=PARTITION\n"
      "##SBATCH --account=ACCOUNT\n"
      "set -euo pipefail\n"
      "{into}"
      "{exe} study --aggregate .\n",
      fmt::arg("name", s.name), fmt::arg("exe", exe), fmt::arg("into", kSlurmIntoStudyDir));
}

// submit.sh: the run array, then the aggregation once every task has ended well
// (afterok), both submitted from the study directory wherever it now is.
std::string slurmSubmitScript() {
  return "#!/bin/bash\n"
         "# Submits the run array, then the aggregation once every task has ended well (afterok),\n"
         "# from the study directory (this script's parent), wherever it has been moved.\n"
         "set -euo pipefail\n"
         "cd \"$(dirname \"$0\")/..\"\n"
         "array=$(sbatch --parsable slurm/study.sbatch)\n"
         "sbatch --dependency=afterok:${array%%;*} slurm/aggregate.sbatch\n";
}

void emitSlurm(const StudyOptions& o, const Study& study, const std::vector<StudyRun>& runs, const Paths& P) {
  const fs::path dir = P.root / "slurm";
  const Study s = slurmStudy(study, P);
  writeSlurmTasks(s, runs, dir);
  const std::string exe = selfExe();
  writeFileAtomic((dir / "study.sbatch").string(), slurmArrayScript(o, s, runs.size(), exe));
  writeFileAtomic((dir / "aggregate.sbatch").string(), slurmAggregateScript(s, exe));
  writeFileAtomic((dir / "submit.sh").string(), slurmSubmitScript());
  for (const char* f : {"study.sbatch", "aggregate.sbatch", "submit.sh"})
    fs::permissions(dir / f, fs::perms::owner_exec | fs::perms::group_exec | fs::perms::others_exec,
                    fs::perm_options::add);
  if (!o.quiet)
    fmt::print(stderr, "study: wrote {} ({} array tasks) and {}; submit with {}; after the jobs, in {}: {} study "
                       "--aggregate .\n",
               (dir / "study.sbatch").string(), runs.size(), (dir / "manifest.tsv").string(),
               (dir / "submit.sh").string(), P.root.string(), exe);
}

[[noreturn]] void badCli(const std::string& what) {
  fmt::print(stderr, "perigrain study: error: {}\n", what);
  throw CLI::RuntimeError(2);
}

namespace {

// --aggregate DIR: the aggregation and figures of a study directory, no runs.
int aggregateOnly(const StudyOptions& o) {
  if (!o.study_file.empty() || !o.preset.empty() || o.emit_slurm)
    badCli("--aggregate DIR takes no study file, --preset or --emit-slurm");
  if (!fs::is_directory(o.aggregate_dir)) badCli("--aggregate " + o.aggregate_dir + ": not a directory");
  const fs::path root(o.aggregate_dir);
  int rc = aggregate(root, o.quiet);
  if (!o.no_figures) makeFigures(root, o.quiet);
  return rc == 0 ? 0 : 1;
}

void checkStudyOptions(const StudyOptions& o) {
  if (!o.study_file.empty() && !o.preset.empty()) badCli("give a study file or --preset, not both");
  // A study is hours of runs: it is never started without being named.
  if (o.study_file.empty() && o.preset.empty())
    badCli("give a study file (perigrain study STUDY.toml) or --preset NAME (smoke, quick, medium, paper, "
           "convergence); "
           "perigrain study --preset quick --print-preset prints one");
  if (o.jobs < 1 || o.jobs > 1024) badCli(fmt::format("--jobs must be in [1, 1024] (got {})", o.jobs));
  if (o.threads < 0 || o.threads > 1024) badCli(fmt::format("--threads must be in [0, 1024] (got {})", o.threads));
  if (o.mpi < 0 || o.mpi > 100000) badCli(fmt::format("--mpi must be >= 1 ranks (got {})", o.mpi));
}

// The study of the file or the preset; the preset's text alone (nothing run) with
// --print-preset, signalled by an empty optional.
std::optional<Study> loadStudy(const StudyOptions& o) {
  const auto withSets = [&](Study s) {
    s.sets.insert(s.sets.end(), o.sets.begin(), o.sets.end());
    return s;
  };
  if (!o.study_file.empty()) {
    std::ifstream f(o.study_file, std::ios::binary);
    if (!f) throw SceneError(o.study_file, 0, 0, "", "cannot read the study file");
    std::stringstream ss;
    ss << f.rdbuf();
    return withSets(parseStudy(ss.str(), o.study_file));
  }
  const std::string& name = o.preset;
  std::string_view text;
  try {
    text = studyPresetText(name);
  } catch (const std::out_of_range&) {
    badCli(fmt::format("--preset {}: unknown; allowed: smoke, quick, medium, paper, convergence", name));
  }
  if (o.print_preset) {
    fmt::print("{}", text);
    return std::nullopt;
  }
  return withSets(parseStudy(text, "<preset " + name + ">"));
}

}  // namespace

int runStudy(const StudyOptions& o) {
  if (!o.aggregate_dir.empty()) return aggregateOnly(o);
  checkStudyOptions(o);
  const std::optional<Study> loaded = loadStudy(o);
  if (!loaded) return 0;
  const Study& s = *loaded;
  const auto runs = expandStudy(s);
  Paths P{o.out_dir.empty() ? fs::path("out") / ("study_" + s.name) : fs::path(o.out_dir)};
  if (fs::exists(P.root) && !fs::is_directory(P.root)) badCli("--out " + P.root.string() + ": exists and is not a directory");
  const std::string manifest = manifestText(s, runs);
  auto sortedLines = [](const std::string& text) {
    std::vector<std::string> v;
    std::stringstream ss(text);
    for (std::string l; std::getline(ss, l);) v.push_back(l);
    std::sort(v.begin(), v.end());
    return v;
  };
  if (fs::exists(P.root / "manifest.csv") && sortedLines(readText(P.root / "manifest.csv")) != sortedLines(manifest) &&
      sortedLines(readText(P.root / "manifest.csv")) != sortedLines(manifestText(s, runs, true)))
    badCli(fmt::format("{} holds another study (its manifest.csv lists other runs or settings); choose another "
                       "--out or delete that directory",
                       P.root.string()));
  fs::create_directories(P.root / "runs");
  fs::create_directories(P.root / "logs");
  writeFileAtomic((P.root / "manifest.csv").string(), manifest);
  if (!o.study_file.empty())
    writeFileAtomic((P.root / "study.toml").string(), readText(o.study_file));
  else
    writeFileAtomic((P.root / "study.toml").string(), std::string(studyPresetText(o.preset)));
  if (o.emit_slurm) {
    emitSlurm(o, s, runs, P);
    return 0;
  }
  bool interrupted = false;
  int killed = 0;
  const int failed = executeRuns(o, s, runs, P, interrupted, killed);
  if (interrupted) return 5;  // not 130: main maps codes above 100 to 2 (bad input)
  const int post_errors = aggregate(P.root, o.quiet);
  if (!o.no_figures) makeFigures(P.root, o.quiet);
  if (failed > 0) fmt::print(stderr, "study: {} runs failed (see {}/runs/*.failed)\n", failed, P.root.string());
  if (failed > 0 || post_errors > 0) return 1;
  if (killed > 0) {
    fmt::print(stderr, "study: {} runs were killed before they finished; run the same command again to continue "
                       "them\n", killed);
    return 5;  // interrupted: the aggregate above lacks them
  }
  return 0;
}

// The keys of [study]: name, scene (relative to the study file), set.
void parseStudySection(const toml::table& st, const std::string& source, Study& s) {
  for (const auto& [k, v] : st) {
    const std::string key(k.str());
    if (key == "name") {
      const auto* n = v.as_string();
      if (!n || n->get().empty() || n->get().find_first_of("/\\ ") != std::string::npos)
        studyError(source, v.source(), "study.name", "study.name must be a non-empty string without '/' or spaces");
      s.name = n->get();
    } else if (key == "scene") {
      const auto* n = v.as_string();
      if (!n) studyError(source, v.source(), "study.scene", "study.scene must be a string (\"\" = the default scene)");
      if (!n->get().empty()) {
        fs::path p(n->get());
        if (p.is_relative() && source.front() != '<') p = fs::path(source).parent_path() / p;
        if (!fs::exists(p))
          studyError(source, v.source(), "study.scene",
                     fmt::format("study.scene = \"{}\": no such file (relative paths are relative to the study file)",
                                 n->get()));
        s.scene = fs::absolute(p).lexically_normal().string();
      }
    } else if (key == "set") {
      s.sets = stringList(v, source, "study.set");
    } else {
      studyError(source, v.source(), "study." + key,
                 fmt::format("unknown key 'study.{}'; allowed keys in [study]: name, scene, set", key));
    }
  }
}

// One [[grid]]: phi, psi and seeds (required), nodes_per_diameter, set.
StudyGrid parseGrid(const toml::node& gn, const std::string& source) {
  const auto* gt = gn.as_table();
  if (!gt) studyError(source, gn.source(), "grid", "grid must be an array of tables [[grid]]");
  StudyGrid g;
  bool has_phi = false, has_psi = false, has_seeds = false;
  for (const auto& [k, v] : *gt) {
    const std::string key(k.str());
    if (key == "phi") {
      g.phi = numberList(v, source, "grid.phi", "0 < phi < 0.9", [](double x) { return x > 0 && x < 0.9; });
      has_phi = true;
    } else if (key == "psi") {
      g.psi = numberList(v, source, "grid.psi", "0 < psi <= 1000", [](double x) { return x > 0 && x <= 1000; });
      has_psi = true;
    } else if (key == "seeds") {
      for (double x : numberList(v, source, "grid.seeds", "integers >= 0",
                                 [](double x) { return x >= 0 && x == std::floor(x) && x < 9e15; }))
        g.seeds.push_back(static_cast<std::int64_t>(x));
      has_seeds = true;
    } else if (key == "nodes_per_diameter") {
      // The scene key's range (sample.nodes_per_diameter), checked here so that the error
      // points at the study file.
      for (double x : numberList(v, source, "grid.nodes_per_diameter", "integers 4 <= nodes_per_diameter <= 400",
                                 [](double x) { return x >= 4 && x <= 400 && x == std::floor(x); }))
        g.nodes_per_diameter.push_back(static_cast<int>(x));
    } else if (key == "set") {
      g.sets = stringList(v, source, "grid.set");
    } else {
      studyError(source, v.source(), "grid." + key,
                 fmt::format("unknown key 'grid.{}'; allowed keys in [[grid]]: phi, psi, seeds, nodes_per_diameter, "
                             "set", key));
    }
  }
  if (!has_phi || !has_psi || !has_seeds)
    studyError(source, gn.source(), "grid", "every [[grid]] needs phi, psi and seeds (arrays)");
  return g;
}

}  // namespace

std::vector<std::string> studyPresetNames() { return {"smoke", "quick", "medium", "paper", "convergence"}; }

std::string_view studyPresetText(const std::string& name) {
  if (name == "smoke") return kPreset_smoke;
  if (name == "quick") return kPreset_quick;
  if (name == "medium") return kPreset_medium;
  if (name == "paper") return kPreset_paper;
  if (name == "convergence") return kPreset_convergence;
  throw std::out_of_range("unknown study preset " + name);
}

Study parseStudy(std::string_view text, const std::string& source) {
  toml::table root;
  try {
    root = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw SceneError(source, static_cast<int>(e.source().begin.line), static_cast<int>(e.source().begin.column), "",
                     fmt::format("TOML syntax error: {}", e.description()));
  }
  Study s;
  s.source = source;
  for (const auto& [k, v] : root) {
    const std::string key(k.str());
    if (key != "study" && key != "grid")
      studyError(source, v.source(), key, fmt::format("unknown key '{}'; allowed: [study], [[grid]]", key));
  }
  if (const auto* st = root["study"].as_table())
    parseStudySection(*st, source, s);
  else if (root.contains("study"))
    studyError(source, root["study"].node()->source(), "study", "study must be a table [study]");
  if (s.name.empty()) s.name = source.front() == '<' ? "study" : fs::path(source).stem().string();
  const auto* grids = root["grid"].as_array();
  if (!grids || grids->empty())
    studyError(source, root.source(), "grid", "a study needs at least one [[grid]] with phi, psi and seeds");
  for (const auto& gn : *grids) s.grids.push_back(parseGrid(gn, source));
  return s;
}

std::vector<StudyRun> expandStudy(const Study& s) {
  std::vector<StudyRun> runs;
  std::set<std::string> seen;
  // Seed-major order: a study stopped half-way (or still running) already has samples
  // of every (phi, psi) cell, so its partial aggregate covers the whole grid.
  std::size_t max_seeds = 0;
  for (const auto& g : s.grids) max_seeds = std::max(max_seeds, g.seeds.size());
  // Within a seed the resolutions go coarse to fine in the order given: the cheap runs first.
  for (std::size_t k = 0; k < max_seeds; ++k)
  for (const auto& g : s.grids)
    for (int npd : g.nodes_per_diameter.empty() ? std::vector<int>{0} : g.nodes_per_diameter)
    for (double phi : g.phi)
      for (double psi : g.psi)
        if (k < g.seeds.size()) {
          const auto seed = g.seeds[k];
          StudyRun r;
          r.id = fmt::format("phi{}_psi{}_s{}", gShort(phi), gShort(psi), seed);
          if (npd > 0) r.id += fmt::format("_npd{}", npd);
          if (!seen.insert(r.id).second) continue;
          r.phi = phi;
          r.psi = psi;
          r.seed = seed;
          r.nodes_per_diameter = npd;
          r.sets = s.sets;
          r.sets.insert(r.sets.end(), g.sets.begin(), g.sets.end());
          // After the study's and grid's sets: the axis overrides a resolution given there.
          if (npd > 0) r.sets.push_back(fmt::format("sample.nodes_per_diameter={}", npd));
          r.sets.push_back("sample.grains.phi=" + shortestText(phi));
          r.sets.push_back("materials.psi=" + shortestText(psi));
          r.sets.push_back(fmt::format("sample.grains.seed={}", seed));
          // Validate now: a bad key or range stops the study before anything runs.
          if (s.scene.empty())
            (void)defaultScene(r.sets);
          else
            (void)loadScene(s.scene, r.sets);
          runs.push_back(std::move(r));
        }
  return runs;
}

void addStudyCommand(CLI::App& app) {
  auto o = std::make_shared<StudyOptions>();
  CLI::App* sub = app.add_subcommand(
      "study", "Run a parametric study (phi x psi x packing seeds), resumable, then aggregate d (Eq. 8) and plot");
  sub->add_option("study", o->study_file, "Study file (TOML); or --preset NAME");
  sub->add_option("--preset", o->preset, "Embedded study: smoke, quick, medium, paper or convergence");
  sub->add_option("--set", o->sets,
                  "Scene override SECTION.KEY=VALUE for every run, after the study's [study] set and before its grids' "
                  "(repeatable); a study directory holds one set of overrides: variants go to separate --out "
                  "directories");
  sub->add_option("--jobs,-j", o->jobs, "Runs at the same time")->capture_default_str();
  sub->add_option("--threads", o->threads, "OpenMP threads per run (default: cores / (jobs x ranks))");
  sub->add_option("--out", o->out_dir, "Study directory (default out/study_<name>)");
  sub->add_option("--mpi", o->mpi, "Run each sample as `mpiexec -n R perigrain run ...`");
  sub->add_option("--mpi-launcher", o->mpi_launcher, "MPI launcher for --mpi")->capture_default_str();
  sub->add_flag("--emit-slurm", o->emit_slurm, "Write a Slurm job-array script and manifest instead of running");
  sub->add_option("--slurm-max-parallel", o->slurm_parallel, "Array tasks at once in the Slurm script (%N)");
  sub->add_option("--slurm-time", o->slurm_time, "Time limit of each array task (#SBATCH --time)")->capture_default_str();
  sub->add_option("--slurm-mem", o->slurm_mem, "Memory of each array task (#SBATCH --mem)")->capture_default_str();
  sub->add_option("--aggregate", o->aggregate_dir, "Only aggregate (and plot) the finished runs of study DIR");
  sub->add_flag("--no-figures", o->no_figures, "Do not run harness/study/figures.py after aggregating");
  sub->add_flag("--retry-failed", o->retry_failed, "Rerun runs that failed before (default: reported, skipped)");
  sub->add_flag("--print-preset", o->print_preset, "Print the --preset study file and exit");
  sub->add_flag("--quiet", o->quiet, "No progress on stderr");
  sub->callback([o] {
    int code;
    try {
      code = runStudy(*o);
    } catch (const CLI::RuntimeError&) {
      throw;
    } catch (const SceneError& e) {
      fmt::print(stderr, "perigrain study: error: {}\n", e.what());
      code = 2;
    } catch (const std::exception& e) {
      fmt::print(stderr, "perigrain study: error: {}\n", e.what());
      code = 1;
    }
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace perigrain
