// harness/io/stop_signal.hpp: SIGINT / SIGTERM only set a flag (the solver stops at the
// next step boundary, after a checkpoint), exit codes 130 / 143, a second signal
// kills the process the default way.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include "harness/io/stop_signal.hpp"

namespace perigrain {
namespace {

TEST(StopSignal, NoRequestWithoutASignal) {
  installStopSignalHandlers();
  EXPECT_FALSE(stopRequested());
  EXPECT_EQ(stopSignal(), 0);
  EXPECT_EQ(stopExitCode(), 0);
  restoreStopSignalHandlers();
}

TEST(StopSignal, SigtermRequestsStopWithExitCode143) {
  installStopSignalHandlers();
  ASSERT_EQ(::raise(SIGTERM), 0);  // the process survives: the handler only sets the flag
  EXPECT_TRUE(stopRequested());
  EXPECT_EQ(stopSignal(), SIGTERM);
  EXPECT_EQ(stopExitCode(), 143);
  clearStopRequest();
  EXPECT_FALSE(stopRequested());
  restoreStopSignalHandlers();
}

TEST(StopSignal, SigintRequestsStopWithExitCode130) {
  installStopSignalHandlers();
  ASSERT_EQ(::raise(SIGINT), 0);
  EXPECT_TRUE(stopRequested());
  EXPECT_EQ(stopExitCode(), 130);
  restoreStopSignalHandlers();
  clearStopRequest();
}

TEST(StopSignal, FirstSignalWinsUntilCleared) {
  installStopSignalHandlers();
  ::raise(SIGINT);
  // A second signal while a stop is pending is the user insisting: default action.
  // Checked in a child (it dies); here only that the flag keeps the first signal.
  EXPECT_EQ(stopSignal(), SIGINT);
  restoreStopSignalHandlers();
  clearStopRequest();
}

// Runs body() in a forked child; returns its wait status.
template <class F>
int inChild(F body) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    body();
    ::_exit(0);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  return status;
}

TEST(StopSignal, SecondSignalKillsTheDefaultWay) {
  const int status = inChild([] {
    installStopSignalHandlers();
    ::raise(SIGTERM);
    if (!stopRequested()) ::_exit(10);
    ::raise(SIGINT);  // dies here
    ::_exit(11);
  });
  ASSERT_TRUE(WIFSIGNALED(status)) << "status " << status;
  EXPECT_EQ(WTERMSIG(status), SIGINT);
}

TEST(StopSignal, ExternalKillFromAnotherProcessIsSeen) {
  // A real kill(2) from the parent, not raise(): the child polls like a solver loop.
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t pid = ::fork();
  if (pid == 0) {
    installStopSignalHandlers();
    char c = 1;
    if (::write(ready[1], &c, 1) != 1) ::_exit(20);
    for (long i = 0; i < 2000000000L && !stopRequested(); ++i) ::usleep(1000);
    ::_exit(stopExitCode());
  }
  char c = 0;
  ASSERT_EQ(::read(ready[0], &c, 1), 1);
  ::kill(pid, SIGTERM);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ::close(ready[0]);
  ::close(ready[1]);
  ASSERT_TRUE(WIFEXITED(status)) << status;
  EXPECT_EQ(WEXITSTATUS(status), 143);
}

TEST(StopSignal, RestoreGivesBackThePreviousAction) {
  struct sigaction before {};
  ::sigaction(SIGTERM, nullptr, &before);
  installStopSignalHandlers();
  installStopSignalHandlers();  // idempotent: restore still returns the original
  restoreStopSignalHandlers();
  struct sigaction after {};
  ::sigaction(SIGTERM, nullptr, &after);
  EXPECT_EQ(before.sa_handler, after.sa_handler);
}

}  // namespace
}  // namespace perigrain
