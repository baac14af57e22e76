/* A write fault injected into a process (LD_PRELOAD), for the tests of what a run
 * does when an output cannot be written. Configured by the environment:
 *   PERIGRAIN_FAULT_PATH   the fault hits files whose path contains this text;
 *   PERIGRAIN_FAULT_ERRNO  EIO, ENOSPC or EACCES: EIO / ENOSPC fail writes
 *                          (write, pwrite, writev), EACCES fails opening the file for
 *                          writing (a permission lost mid-run);
 *   PERIGRAIN_FAULT_SKIP   the number of such calls that still succeed first (0);
 *   PERIGRAIN_FAULT_ARMED_BY  if set, the fault strikes only once this path exists
 *                          (e.g. a run's first checkpoint: a fault mid-run).
 * Once it has struck the fault stays (a disk stays full, a permission stays lost).
 * Every libc entry point a PeriGrain output goes through (its own writes, HDF5's
 * sec2 driver, Python's file objects) is covered; stdio's internal writes are not,
 * and no output uses them. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

static long calls_seen;

static int faultErrno(void) {
  const char* e = getenv("PERIGRAIN_FAULT_ERRNO");
  if (!e || strcmp(e, "EIO") == 0) return EIO;
  if (strcmp(e, "ENOSPC") == 0) return ENOSPC;
  if (strcmp(e, "EACCES") == 0) return EACCES;
  return EIO;
}

/* Whether this call on `path` fails: the path matches and SKIP calls have passed. */
static int strikes(const char* path, int for_open) {
  const char* pattern = getenv("PERIGRAIN_FAULT_PATH");
  if (!pattern || !*pattern || !path || !strstr(path, pattern)) return 0;
  if ((faultErrno() == EACCES) != for_open) return 0;
  const char* armed_by = getenv("PERIGRAIN_FAULT_ARMED_BY");
  if (armed_by && *armed_by && access(armed_by, F_OK) != 0) return 0;
  const char* skip = getenv("PERIGRAIN_FAULT_SKIP");
  return __atomic_add_fetch(&calls_seen, 1, __ATOMIC_SEQ_CST) > (skip ? atol(skip) : 0);
}

static int fdStrikes(int fd) {
  if (!getenv("PERIGRAIN_FAULT_PATH")) return 0;
  char link[64], path[4096];
  snprintf(link, sizeof link, "/proc/self/fd/%d", fd);
  const ssize_t n = readlink(link, path, sizeof path - 1);
  if (n <= 0) return 0;
  path[n] = '\0';
  return strikes(path, 0);
}

static int opensForWriting(int flags) { return (flags & (O_WRONLY | O_RDWR | O_CREAT | O_TRUNC)) != 0; }

#define NEXT(name) ((__typeof__(&name))dlsym(RTLD_NEXT, #name))

ssize_t write(int fd, const void* buf, size_t n) {
  if (fdStrikes(fd)) return errno = faultErrno(), -1;
  return NEXT(write)(fd, buf, n);
}
ssize_t pwrite(int fd, const void* buf, size_t n, off_t at) {
  if (fdStrikes(fd)) return errno = faultErrno(), -1;
  return NEXT(pwrite)(fd, buf, n, at);
}
ssize_t pwrite64(int fd, const void* buf, size_t n, off64_t at) {
  if (fdStrikes(fd)) return errno = faultErrno(), -1;
  return NEXT(pwrite64)(fd, buf, n, at);
}
ssize_t writev(int fd, const struct iovec* v, int count) {
  if (fdStrikes(fd)) return errno = faultErrno(), -1;
  return NEXT(writev)(fd, v, count);
}

static mode_t modeOf(int flags, va_list ap) { return (flags & (O_CREAT | O_TMPFILE)) ? va_arg(ap, mode_t) : 0; }

/* The four ways of opening a file, each failing with EACCES where the fault says so. */
#define OPEN_WRAPPER(name, ...)                                                 \
  {                                                                             \
    va_list ap;                                                                 \
    va_start(ap, flags);                                                        \
    const mode_t mode = modeOf(flags, ap);                                      \
    va_end(ap);                                                                 \
    if (opensForWriting(flags) && strikes(path, 1)) return errno = EACCES, -1; \
    return NEXT(name)(__VA_ARGS__, flags, mode);                                \
  }
int open(const char* path, int flags, ...) OPEN_WRAPPER(open, path)
int open64(const char* path, int flags, ...) OPEN_WRAPPER(open64, path)
int openat(int dir, const char* path, int flags, ...) OPEN_WRAPPER(openat, dir, path)
int openat64(int dir, const char* path, int flags, ...) OPEN_WRAPPER(openat64, dir, path)
