// The output directory of a run: which files a run writes there, the guard
// against overwriting another run's outputs, and the lock that keeps a second
// run out while one is writing.
#pragma once
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace perigrain {

// Every file name `perigrain run` writes into --out (final and temporary). The
// lock file is not among them: it is never removed while a run may hold it.
const std::vector<std::string>& runOutputNames();

// The names of runOutputNames() present in `dir` (empty if none or no dir).
std::vector<std::string> existingRunOutputs(const std::filesystem::path& dir);

// Removes the files of runOutputNames() in `dir` (--overwrite); no other file.
void removeRunOutputs(const std::filesystem::path& dir);

// An advisory lock (flock, LOCK_EX | LOCK_NB) on DIR/.perigrain.lock, held for the
// object's life: the kernel drops it when the process ends, even by SIGKILL. The
// file holds the owner's pid for the message of the run that is refused.
class OutputDirLock {
 public:
  static constexpr const char* kName = ".perigrain.lock";
  // Creates `dir` if needed. Throws SceneError (key --out) if another process
  // holds the lock, FileError if the lock file cannot be created.
  explicit OutputDirLock(const std::filesystem::path& dir);
  ~OutputDirLock();
  OutputDirLock(const OutputDirLock&) = delete;
  OutputDirLock& operator=(const OutputDirLock&) = delete;

 private:
  int fd_ = -1;
};

// What a run's outputs take on disk: at the end (fields.h5 with its static fields
// and `snapshots` snapshots of damage and displacement, broken_bonds.csv, history
// and figures), and at most while the two checkpoints are kept beside them.
struct OutputSize {
  std::int64_t final_bytes = 0, peak_bytes = 0;
};
OutputSize estimateOutputSize(std::int64_t nodes, std::int64_t snapshots, int forward_bonds, bool checkpoints);

// Bytes free for an unprivileged writer on the file system that holds `path`
// (or its nearest existing parent); -1 if unknown.
std::int64_t freeBytesAt(const std::filesystem::path& path);

}  // namespace perigrain
