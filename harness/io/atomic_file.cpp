#include "harness/io/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace perigrain {

FileError::FileError(const std::string& what, const std::string& path, int error_number)
    : std::runtime_error(what + " '" + path + "': " + std::strerror(error_number)), path_(path),
      error_number_(error_number) {}

namespace {

[[noreturn]] void throwErrno(const std::string& what, const std::string& path) { throw FileError(what, path, errno); }

}  // namespace

// fsync of the directory makes the rename itself durable (POSIX leaves it in the
// directory's page cache otherwise). Best effort: some file systems refuse O_RDONLY
// fsync on directories, and the data itself is already safe by then.
void fsyncDirectoryOf(const std::string& path) {
  std::filesystem::path dir = std::filesystem::path(path).parent_path();
  if (dir.empty()) dir = ".";
  int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

void renameDurably(const std::string& from, const std::string& to) {
  if (std::rename(from.c_str(), to.c_str()) != 0) throwErrno("cannot rename '" + from + "' to", to);
  fsyncDirectoryOf(to);
}

void writeFileDurably(const std::string& path, std::string_view contents) {
  int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throwErrno("cannot create", path);
  auto fail = [&](const char* what) {
    int saved = errno;
    ::close(fd);
    std::remove(path.c_str());
    errno = saved;
    throwErrno(what, path);
  };
  std::size_t done = 0;
  while (done < contents.size()) {
    ssize_t n = ::write(fd, contents.data() + done, contents.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      fail("cannot write");
    }
    done += static_cast<std::size_t>(n);
  }
  // fsync before any rename: otherwise a crash can leave the new name pointing at an empty file.
  if (::fsync(fd) != 0) fail("cannot fsync");
  if (::close(fd) != 0) {
    int saved = errno;
    std::remove(path.c_str());
    errno = saved;
    throwErrno("cannot close", path);
  }
}

void writeFileAtomic(const std::string& path, std::string_view contents) {
  const std::string tmp = path + ".tmp";
  writeFileDurably(tmp, contents);
  try {
    renameDurably(tmp, path);
  } catch (...) {
    std::remove(tmp.c_str());
    throw;
  }
}

std::string readFileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throwErrno("cannot open", path);
  std::ostringstream s;
  s << in.rdbuf();
  if (in.bad()) throw FileError("cannot read", path, EIO);
  return std::move(s).str();
}

}  // namespace perigrain
