#include "harness/io/stop_signal.hpp"

#include <signal.h>

#include <atomic>

namespace perigrain {

namespace {

// Lock-free so that the handler's store is async-signal-safe.
std::atomic<int> g_signal{0};
static_assert(std::atomic<int>::is_always_lock_free);

struct sigaction g_old_int, g_old_term;
bool g_installed = false;

extern "C" void onPerigrainStopSignal(int sig) {
  int expected = 0;
  if (!g_signal.compare_exchange_strong(expected, sig)) {
    // Second signal: the user insists. Default action, re-raised.
    ::signal(sig, SIG_DFL);
    ::raise(sig);
  }
}

}  // namespace

void installStopSignalHandlers() {
  g_signal.store(0);
  struct sigaction sa {};
  sa.sa_handler = onPerigrainStopSignal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART;
  if (!g_installed) {
    ::sigaction(SIGINT, &sa, &g_old_int);
    ::sigaction(SIGTERM, &sa, &g_old_term);
    g_installed = true;
  } else {
    ::sigaction(SIGINT, &sa, nullptr);
    ::sigaction(SIGTERM, &sa, nullptr);
  }
}

void restoreStopSignalHandlers() {
  if (!g_installed) return;
  ::sigaction(SIGINT, &g_old_int, nullptr);
  ::sigaction(SIGTERM, &g_old_term, nullptr);
  g_installed = false;
}

bool stopRequested() { return g_signal.load(std::memory_order_relaxed) != 0; }
int stopSignal() { return g_signal.load(std::memory_order_relaxed); }
int stopExitCode() {
  const int s = stopSignal();
  return s == 0 ? 0 : 128 + s;
}
void clearStopRequest() { g_signal.store(0); }

}  // namespace perigrain
