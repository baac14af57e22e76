// Crash safety of the outputs: `perigrain run` on a small scene is killed
// with SIGKILL at >= 20 moments (fixed seed), spread over the whole run and
// concentrated near its end, where the final outputs are written. After each kill
// every file left in the output directory must be complete and readable:
//   scene.resolved.toml   byte-identical to the uninterrupted run's
//   history.csv           a prefix, at a line boundary, of the uninterrupted run's
//   summary.json          parses, same state_checksum as the uninterrupted run
//   broken_bonds.csv      byte-identical to the uninterrupted run's (written whole)
//   fields.h5             opens; every snapshot's datasets read back
//   fields.xmf            every HDF5 file it names exists and opens, every dataset
//                         it names reads back with the size it states
//   *.png                 signature and a final IEND chunk
//   *.svg                 an <svg> element closed at the end of the file
//   *.tmp                 allowed (a write in progress; never named by the XDMF)
//   .perigrain.lock       allowed (the lock of the output directory)
// Any other file is a failure. Label slow (about a minute).
#include <gtest/gtest.h>
#include <hdf5.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace fs = std::filesystem;

namespace {

const char* const kScene = R"toml(# test_crash_safety: small sample, several snapshots
[sample]
width = 4.0
height = 4.0
nodes_per_diameter = 10
notch_length = 0.8
[sample.grains]
phi = 0.5
[output]
snapshots = 6
history_every = 20
)toml";

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

pid_t spawn(const fs::path& work, const fs::path& out) {
  std::fflush(nullptr);  // else the child inherits unflushed stdout and prints it again
  const pid_t pid = fork();
  if (pid == 0) {
    if (chdir(work.c_str()) != 0) _exit(126);
    std::freopen("/dev/null", "w", stdout);
    std::freopen((work / ("stderr_" + out.filename().string())).c_str(), "w", stderr);
    setenv("OMP_NUM_THREADS", "1", 1);
    execl(PERIGRAIN_BIN, PERIGRAIN_BIN, "run", "scene.toml", "--quiet", "--out", out.c_str(), (char*)nullptr);
    _exit(127);
  }
  return pid;
}

// --------------------------------------------------------------- file checks

bool pngComplete(const std::string& b) {
  static const unsigned char sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  static const unsigned char iend[12] = {0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xae, 0x42, 0x60, 0x82};
  return b.size() >= 20 && std::memcmp(b.data(), sig, 8) == 0 && std::memcmp(b.data() + b.size() - 12, iend, 12) == 0;
}

// Reads a whole dataset; returns its element count, or -1 if it cannot be read.
long long readDataset(hid_t file, const std::string& path) {
  const hid_t d = H5Dopen2(file, path.c_str(), H5P_DEFAULT);
  if (d < 0) return -1;
  const hid_t space = H5Dget_space(d);
  const hssize_t n = space >= 0 ? H5Sget_simple_extent_npoints(space) : -1;
  const hid_t type = H5Dget_type(d);
  const size_t size = type >= 0 ? H5Tget_size(type) : 0;
  long long result = -1;
  if (n >= 0 && size > 0) {
    std::vector<unsigned char> buf(static_cast<std::size_t>(n) * size + 1);
    if (H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) >= 0) result = n;
  }
  if (type >= 0) H5Tclose(type);
  if (space >= 0) H5Sclose(space);
  H5Dclose(d);
  return result;
}

herr_t collect(hid_t, const char* name, const H5L_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}

// "" if fields.h5 is complete (opens, every snapshot group's datasets read), else why not.
std::string checkH5(const fs::path& p) {
  const hid_t f = H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return "does not open";
  std::string why;
  std::vector<std::string> names;
  if (H5Literate(f, H5_INDEX_NAME, H5_ITER_INC, nullptr, collect, &names) < 0) why = "cannot list its groups";
  for (const char* ds : {"/coordinates", "/phase", "/grain_id"})
    if (why.empty() && readDataset(f, ds) < 0) why = std::string("cannot read ") + ds;
  for (const auto& n : names)
    if (why.empty() && n.rfind("snapshot_", 0) == 0)
      for (const char* ds : {"damage", "displacement"})
        if (why.empty() && readDataset(f, "/" + n + "/" + ds) < 0) why = "cannot read /" + n + "/" + ds;
  H5Fclose(f);
  return why;
}

// "" if every file and dataset named by the XDMF exists and reads back with its size.
std::string checkXmf(const fs::path& dir, const std::string& xml, std::set<std::string>& named_files) {
  if (xml.find("</Xdmf>") == std::string::npos) return "truncated (no </Xdmf>)";
  const std::regex item(R"re(<DataItem Dimensions="([0-9 ]+)"[^>]*>([^:<]+):([^<]+)</DataItem>)re");
  std::map<std::string, hid_t> open;
  std::string why;
  for (auto it = std::sregex_iterator(xml.begin(), xml.end(), item); it != std::sregex_iterator() && why.empty(); ++it) {
    const std::string dims = (*it)[1], file = (*it)[2], path = (*it)[3];
    named_files.insert(file);
    long long expect = 1;
    std::istringstream ds(dims);
    for (long long d; ds >> d;) expect *= d;
    if (!open.count(file)) {
      if (!fs::exists(dir / file)) {
        why = "names " + file + ", which does not exist";
        break;
      }
      const hid_t f = H5Fopen((dir / file).c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
      if (f < 0) {
        why = "names " + file + ", which does not open";
        break;
      }
      open[file] = f;
    }
    const long long n = readDataset(open[file], path);
    if (n != expect) why = "names " + file + ":" + path + " (" + dims + "), which reads back as " + std::to_string(n);
  }
  for (auto& [name, f] : open) H5Fclose(f);
  return why;
}

struct Reference {
  std::string scene_resolved, history, broken_bonds, checksum;
  double seconds = 0;
};

struct KillReport {
  double at = 0;
  bool killed = false;  // false: it had already exited
  std::vector<std::string> files, problems;
};

KillReport inspect(const fs::path& dir, const Reference& ref) {
  KillReport r;
  if (!fs::exists(dir)) return r;
  std::set<std::string> xmf_named;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    r.files.push_back(name);
    const std::string b = slurp(e.path());
    auto bad = [&](const std::string& why) { r.problems.push_back(name + ": " + why); };
    if (name.ends_with(".tmp")) continue;
    if (name == ".perigrain.lock") continue;  // the run's advisory lock (harness/run/output_dir.hpp)
    if (name == "scene.resolved.toml") {
      if (b != ref.scene_resolved) bad("differs from the uninterrupted run's (" + std::to_string(b.size()) + " bytes)");
    } else if (name == "history.csv") {
      if (b.empty() || b.back() != '\n') bad("does not end with a complete line");
      else if (ref.history.compare(0, b.size(), b) != 0) bad("is not a prefix of the uninterrupted run's history");
    } else if (name == "broken_bonds.csv") {
      if (b != ref.broken_bonds) bad("differs from the uninterrupted run's (" + std::to_string(b.size()) + " bytes)");
    } else if (name == "summary.json") {
      const auto j = nlohmann::json::parse(b, nullptr, false);
      if (j.is_discarded()) bad("is not valid JSON");
      else if (j.value("state_checksum", "") != ref.checksum) bad("state_checksum differs");
    } else if (name == "fields.h5") {
      if (const std::string why = checkH5(e.path()); !why.empty()) bad(why);
    } else if (name == "fields.h5.partial") {
      // Checked through the XDMF that names it (the snapshots it lists must read).
    } else if (name == "fields.xmf") {
      if (const std::string why = checkXmf(dir, b, xmf_named); !why.empty()) bad(why);
    } else if (name.ends_with(".svg")) {
      const std::size_t end = b.rfind("</svg>");
      if (b.find("<svg") == std::string::npos || end == std::string::npos ||
          b.find_first_not_of(" \n", end + 6) != std::string::npos)
        bad("incomplete SVG (" + std::to_string(b.size()) + " bytes)");
    } else if (name.ends_with(".png")) {
      if (!pngComplete(b)) bad("incomplete PNG (" + std::to_string(b.size()) + " bytes)");
    } else {
      bad("unexpected file");
    }
  }
  for (const auto& f : xmf_named)
    if (f.ends_with(".tmp")) r.problems.push_back("fields.xmf names the temporary " + f);
  return r;
}

TEST(CrashSafety, SigkillAtRandomMomentsLeavesOnlyCompleteFiles) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // failures are reported by the checks
  const fs::path root = fs::temp_directory_path() / ("perigrain_crash_" + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root);
  std::ofstream(root / "scene.toml") << kScene;

  // The uninterrupted run: what complete files look like, and how long a run takes.
  Reference ref;
  {
    const auto t0 = std::chrono::steady_clock::now();
    const pid_t pid = spawn(root, root / "ref");
    int status = 0;
    waitpid(pid, &status, 0);
    ref.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_TRUE(WIFEXITED(status)) << status;
    ASSERT_EQ(WEXITSTATUS(status), 0) << slurp(root / "stderr_ref");
    ref.scene_resolved = slurp(root / "ref" / "scene.resolved.toml");
    ref.history = slurp(root / "ref" / "history.csv");
    ref.broken_bonds = slurp(root / "ref" / "broken_bonds.csv");
    ref.checksum = nlohmann::json::parse(slurp(root / "ref" / "summary.json")).value("state_checksum", "");
    const KillReport control = inspect(root / "ref", ref);
    ASSERT_TRUE(control.problems.empty()) << "the uninterrupted run's outputs fail the checks: " << control.problems[0];
    for (const char* f : {"history.csv", "summary.json", "broken_bonds.csv", "fields.h5", "fields.xmf", "crack.png", "stress_strain.png"})
      ASSERT_TRUE(fs::exists(root / "ref" / f)) << f;
  }
  std::printf("uninterrupted run: %.2f s\n", ref.seconds);

  std::mt19937_64 rng(20261213);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int kills = 0, attempts = 0, with_problems = 0;
  std::map<std::string, int> seen;  // file name -> kills after which it was present
  std::vector<std::string> failures;
  while (kills < 24 && attempts < 60) {
    const int k = attempts++;
    // Two thirds over the whole run, one third over its last 15% (final outputs).
    const double frac = k % 3 == 2 ? 0.85 + 0.2 * u(rng) : 1.05 * u(rng);
    const double at = frac * ref.seconds;
    const fs::path dir = root / ("kill_" + std::to_string(k));
    const auto t0 = std::chrono::steady_clock::now();
    const pid_t pid = spawn(root, dir);
    std::this_thread::sleep_until(t0 + std::chrono::duration<double>(at));
    int status = 0;
    const bool alive = waitpid(pid, &status, WNOHANG) == 0;
    if (alive) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
    }
    KillReport r = inspect(dir, ref);
    r.at = at;
    r.killed = alive && WIFSIGNALED(status);
    kills += r.killed;
    for (const auto& f : r.files) ++seen[f];
    std::string files;
    for (const auto& f : r.files) files += " " + f;
    std::printf("kill %2d at %.3f s (%s):%s\n", k, at, r.killed ? "killed" : "had exited", files.c_str());
    if (!r.problems.empty()) {
      ++with_problems;
      for (const auto& p : r.problems) failures.push_back("kill " + std::to_string(k) + " at " + std::to_string(at) + " s: " + p);
    }
  }
  std::printf("%d kills in %d attempts; %d left files failing the checks\n", kills, attempts, with_problems);
  for (const auto& [f, n] : seen) std::printf("  %-22s present after %d runs\n", f.c_str(), n);
  EXPECT_GE(kills, 20);
  for (const auto& f : failures) ADD_FAILURE() << f;
  if (failures.empty()) fs::remove_all(root);
  else std::printf("outputs kept in %s\n", root.c_str());
}

}  // namespace
