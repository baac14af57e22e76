#include "harness/run/output_dir.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cerrno>
#include <string>
#include <system_error>

#include "harness/io/atomic_file.hpp"
#include "harness/scene/scene.hpp"

namespace perigrain {
namespace fs = std::filesystem;

const std::vector<std::string>& runOutputNames() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const char* f : {"scene.resolved.toml", "history.csv", "summary.json", "broken_bonds.csv", "fields.h5",
                          "fields.h5.partial", "fields.h5.restart", "fields.xmf", "crack.png", "crack.svg",
                          "stress_strain.png", "stress_strain.svg", "ckpt.bin", "ckpt.prev.bin", "diagnostic.json"}) {
      n.emplace_back(f);
      n.emplace_back(std::string(f) + ".tmp");
    }
    return n;
  }();
  return names;
}

std::vector<std::string> existingRunOutputs(const fs::path& dir) {
  std::vector<std::string> found;
  std::error_code ec;
  for (const auto& n : runOutputNames())
    if (fs::exists(dir / n, ec)) found.push_back(n);
  return found;
}

void removeRunOutputs(const fs::path& dir) {
  for (const auto& n : runOutputNames()) {
    std::error_code ec;
    fs::remove(dir / n, ec);
    if (ec) throw FileError("cannot remove", (dir / n).string(), ec.value());
  }
}

namespace {

std::string readOwner(int fd) {
  char buf[32] = {};
  const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
  std::string s = n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : std::string();
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

}  // namespace

OutputDirLock::OutputDirLock(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw FileError("cannot create the output directory", dir.string(), ec.value());
  const std::string path = (dir / kName).string();
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw FileError("cannot create the lock file", path, errno);
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int e = errno;
    const std::string owner = readOwner(fd_);
    ::close(fd_);
    fd_ = -1;
    if (e != EWOULDBLOCK) throw FileError("cannot lock", path, e);
    throw SceneError("--out", 0, 0, "--out",
                     "--out " + dir.string() + ": another perigrain run" +
                         (owner.empty() ? std::string() : " (pid " + owner + ")") +
                         " is writing into it; allowed: a directory no running perigrain writes into");
  }
  const std::string pid = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd_, 0) == 0) {
    [[maybe_unused]] const ssize_t n = ::pwrite(fd_, pid.data(), pid.size(), 0);
  }
}

OutputDirLock::~OutputDirLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the lock; the file stays (unlinking it would race)
}

OutputSize estimateOutputSize(std::int64_t nodes, std::int64_t snapshots, int forward_bonds, bool checkpoints) {
  // Per node: coordinates (3 doubles), node index (int64), phase, grain id, initial
  // bonds (uint16); per snapshot n(x) (uint16), damage_fraction (float) and the
  // displacement (3 doubles); a checkpoint holds u, v, f (x, y), n(x) and the bond
  // bits; broken_bonds.csv ~8 bytes per node of a cracked sample; HDF5's headers ~3 kB
  // per snapshot. Fixed: the four figures (PNG and SVG of the crack map and of the
  // stress-strain curve, ~55 kB each),
  // fields.xmf, the history (a few hundred rows), the small files.
  constexpr std::int64_t kStaticPerNode = 3 * 8 + 8 + 1 + 4 + 2, kSnapshotPerNode = 2 + 4 + 3 * 8,
                         kBrokenListPerNode = 8;
  constexpr std::int64_t kStatePerNode = 6 * 8 + 2, kSnapshotHeaders = 3'000;
  constexpr std::int64_t kFixed = 4 * 55'000 + 15'000 + 60'000 + 5'000;
  OutputSize s;
  s.final_bytes = nodes * (kStaticPerNode + snapshots * kSnapshotPerNode + kBrokenListPerNode) +
                  snapshots * kSnapshotHeaders + kFixed;
  const std::int64_t checkpoint = nodes * (kStatePerNode + (forward_bonds + 7) / 8);
  s.peak_bytes = s.final_bytes + (checkpoints ? 2 * checkpoint : 0);
  return s;
}

std::int64_t freeBytesAt(const fs::path& path) {
  fs::path p = path;
  std::error_code ec;
  while (!p.empty() && !fs::exists(p, ec)) p = p.parent_path();
  if (p.empty()) p = ".";
  struct statvfs s{};
  if (::statvfs(p.c_str(), &s) != 0) return -1;
  return static_cast<std::int64_t>(s.f_bavail) * static_cast<std::int64_t>(s.f_frsize);
}

}  // namespace perigrain
