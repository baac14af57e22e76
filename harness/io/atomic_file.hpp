// Crash-safe small files: every output is written under path + ".tmp", flushed
// (fsync), then renamed over path, so a reader (or a restarted run) sees either
// the old or the new file, never half of one.
#pragma once
#include <stdexcept>
#include <string>
#include <string_view>

namespace perigrain {

// A file could not be written or read: which file, what was tried and the
// system's reason (errno).
class FileError : public std::runtime_error {
 public:
  FileError(const std::string& what, const std::string& path, int error_number);
  const std::string& path() const { return path_; }
  int errorNumber() const { return error_number_; }

 private:
  std::string path_;
  int error_number_;
};

// Writes `contents` to path + ".tmp", fsyncs it, renames it over `path` and fsyncs the
// directory. Throws FileError naming the path and the errno text.
void writeFileAtomic(const std::string& path, std::string_view contents);
// Writes `contents` to `path` (created or truncated) and fsyncs it; on failure the
// file is removed and FileError thrown.
void writeFileDurably(const std::string& path, std::string_view contents);
// rename(from, to), then fsync of the directory; FileError on failure.
void renameDurably(const std::string& from, const std::string& to);
// fsync of the directory that holds `path` (best effort).
void fsyncDirectoryOf(const std::string& path);
// The whole file; FileError if it cannot be opened or read.
std::string readFileBytes(const std::string& path);

}  // namespace perigrain
