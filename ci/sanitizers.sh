#!/usr/bin/env bash
# Sanitizer builds (issue 10), each configured, built and run, with its time printed:
#   asan  gcc, -fsanitize=address,undefined (the `asan` preset): every unit test not
#         labelled slow, the fuzz regression replays, and the 2-rank MPI tests
#         (ctest label `mpi`) once they exist, with Open MPI's memory hooks off and
#         its allocations suppressed (ci/openmpi-asan.supp).
#   tsan  clang-14, -fsanitize=thread (the `tsan` preset), OpenMP via libomp with the
#         archer tool (libarcher.so, OMP_TOOL_LIBRARIES) so that OpenMP's own
#         synchronisation is known to TSan: the threaded kernel tests (layout/thread
#         equivalence, the stencil fast path, restart across layouts with 2 threads).
# Usage: bash ci/sanitizers.sh [asan] [tsan]   (default: both)
# Environment: ASAN_BUILD (default build/asan), TSAN_BUILD (default build/tsan), JOBS.
set -euo pipefail
cd "$(dirname "$0")/.."
source ci/env.sh
src=$PWD
jobs=${JOBS:-$(nproc)}
which=("$@")
[ ${#which[@]} -eq 0 ] && which=(asan tsan)

timed() {  # timed LABEL CMD...: runs CMD, prints its wall time
  local label=$1 t0 rc
  shift
  t0=$(date +%s)
  set +e
  "$@"
  rc=$?
  set -e
  echo "sanitizers: $label: $(( $(date +%s) - t0 )) s (exit $rc)"
  return $rc
}

asan_env() {
  # detect_leaks=0: LeakSanitizer needs ptrace, often unavailable in CI containers;
  # set ASAN_OPTIONS yourself (detect_leaks=1) to check leaks, ci/lsan.supp applies.
  export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=0:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=0}
  export UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}
  export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$src/ci/openmpi-asan.supp:print_suppressions=0}
  # Open MPI under ASan: its malloc/munmap patcher fights ASan's interceptors, and
  # containers often lack cross-memory attach (ptrace) for vader's single copy.
  export OMPI_MCA_memory=^patcher
  export OMPI_MCA_btl_vader_single_copy_mechanism=none
}

run_asan() {
  local b=${ASAN_BUILD:-build/asan}
  timed "asan configure" cmake --preset asan -B "$b" >/dev/null
  timed "asan build" cmake --build "$b" -j "$jobs"
  asan_env
  timed "asan unit tests (not slow, not mpi)" ctest --test-dir "$b" -LE 'slow|mpi' -j "$jobs" --output-on-failure
  if ctest --test-dir "$b" -N -L mpi | grep -q 'Total Tests: [1-9]'; then
    timed "asan 2-rank MPI tests" ctest --test-dir "$b" -L mpi -LE slow -j 1 --output-on-failure
  else
    echo "sanitizers: asan: no tests labelled mpi yet"
  fi
}

run_tsan() {
  local b=${TSAN_BUILD:-build/tsan}
  local archer=/usr/lib/llvm-14/lib/libarcher.so
  [ -f "$archer" ] || { echo "sanitizers: $archer missing (package libomp-14-dev)"; return 1; }
  timed "tsan configure" cmake --preset tsan -B "$b" >/dev/null
  timed "tsan build" cmake --build "$b" -j "$jobs" --target test_equivalence test_stencil_fast test_checkpoint
  export OMP_TOOL_LIBRARIES=$archer
  export ARCHER_OPTIONS=${ARCHER_OPTIONS:-verbose=1}
  export TSAN_OPTIONS=${TSAN_OPTIONS:-halt_on_error=1:second_deadlock_stack=1:ignore_noninstrumented_modules=1:suppressions=$src/ci/tsan.supp}
  export OMP_WAIT_POLICY=passive
  # -j 1: TSan's shadow memory and 2-3 OpenMP threads per test already fill 2 cores.
  timed "tsan threaded kernel tests" ctest --test-dir "$b" -R 'Equivalence|StencilFast|CheckpointRestart' -j 1 \
    --output-on-failure
}

status=0
for w in "${which[@]}"; do
  case $w in
    asan) run_asan || status=1 ;;
    tsan) run_tsan || status=1 ;;
    *) echo "usage: $0 [asan] [tsan]"; exit 2 ;;
  esac
done
exit $status
