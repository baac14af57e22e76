#!/usr/bin/env bash
# Sanitizer builds, each configured, built and run, with its time printed:
#   asan  gcc, -fsanitize=address,undefined at -O0 -g1 (the `asan` preset; no benches,
#         no libFuzzer targets, not the test binaries whose tests are all labelled
#         slow): every test not labelled slow (unit tests, the driver's CLI and
#         bad-input tests through the ASan-built `perigrain`, the fuzz regression
#         replays) except the whole failure runs (DriverEndToEnd.*, two StudyEndToEnd
#         runs, SnapBackRegression.*, verify_quick; ASAN_FULL=1 runs them too), then
#         the 2-rank MPI tests (test_mpi_n2_*, MpiDriver/2), with Open MPI's memory
#         hooks off and its allocations suppressed
#         (ci/openmpi-asan.supp). Fits .ci/run's budget on 2 cores (docs/reliability.md).
#   tsan  clang-14, -fsanitize=thread (the `tsan` preset), OpenMP via libomp with the
#         archer tool (libarcher.so, OMP_TOOL_LIBRARIES) so that OpenMP's own
#         synchronisation is known to TSan: the threaded kernel tests (layout/thread
#         equivalence, the stencil fast path, restart across layouts with 2 threads).
# Usage: bash ci/sanitizers.sh [asan] [tsan]   (default: both)
# Environment: ASAN_BUILD (default build/asan), TSAN_BUILD (default build/tsan), JOBS,
# ASAN_FULL=1 (asan: also the whole failure runs, tens of minutes more on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
source ci/env.sh
src=$PWD
jobs=${JOBS:-$(nproc)}
which=("$@")
[ ${#which[@]} -eq 0 ] && which=(asan tsan)

quiet() { "$@" >/dev/null; }  # CMD's stdout dropped, not timed's line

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

# Test binaries whose every test is labelled slow: not built under ASan (ctest lists
# them as <name>_NOT_BUILT, excluded below).
asan_skip_targets=(test_event_compare test_crash_safety)
# MPI tests: 2 ranks (1 rank is the serial code the unit tests cover; 3-4 ASan ranks
# oversubscribe 2 cores for minutes).
asan_mpi_re='^test_mpi_n2_t[12]$|^Ranks/MpiDriver\.MatchesSerialRunByteForByte/2$'
asan_mpi_all_re='^test_mpi_n[0-9]+_t[0-9]+$|^Ranks/MpiDriver\.'
# Whole failure runs of the driver: seconds each in Release, minutes each under ASan
# (LayoutsAndThreads passed its 600 s timeout at -O1 on the shared 2-core VM;
# SnapBackRegression.* runs a slow strain rate). The same code runs on smaller
# problems in DriverCli.*, Restart.*, MpiDriver/2, StudyEndToEnd.FailedRuns* and the
# unit tests. ASAN_FULL=1 runs them too.
asan_heavy_re='^DriverEndToEnd\.|^StudyEndToEnd\.(SmokeAggregatesAndResumes|KilledStudyResumesWhereItStopped)$'
asan_heavy_re+='|^SnapBackRegression\.|^verify_quick$'
# mpiexec gives the ranks 1 s after a SIGTERM to checkpoint and write their outputs:
# too tight at -O0 with ASan (the Release tier runs it).
asan_heavy_re+='|^Restart\.TwoRankCheckpointContinuesSerially$'
# More whole runs: the scene zoo, the output-size estimate (the default scene among
# them), a lost rank of a 3-rank job, the Python readers of whole runs' files.
asan_heavy_re+='|^verify_quasi_static_quick$|^Faults\.CheckEstimatesTheOutputSize$'
asan_heavy_re+='|^Restart\.LostRankEndsTheJobAndTheCheckpointContinues$|^python_fields_readers$|^python_package$|^paraview_fields$'
# Estimates against the measured peak resident set: ASan's shadow memory is not the
# run's (the refusal tests stay in); the figure, SI and convergence tests run whole small runs.
asan_heavy_re+='|^Memory\..*EstimateIsWithinAQuarterOfThePeakResidentSet$|^python_figures$|^python_si_units$|^python_convergence$'
# The injected write faults preload a shim (LD_PRELOAD) that ASan refuses ahead of its
# runtime; the same error paths run under ASan in Faults.FullFileSystem*.
asan_heavy_re+='|^EachOutput/InjectedFaults\.|^Figures/InjectedFigureFaults\.|^InjectedFaultsStudy\.'

run_asan() {
  # Called as `run_asan || status=1`, where set -e is off: every step checks its status.
  local b=${ASAN_BUILD:-build/asan} skip_re t targets=() rc=0
  timed "asan configure" quiet cmake --preset asan -B "$b" || return 1
  # Every executable of the build (perigrain: the driver tests run it) except the skipped.
  skip_re=$(IFS='|'; echo "${asan_skip_targets[*]}")
  while IFS= read -r t; do targets+=("$t"); done < <(ninja -C "$b" -t targets all |
    sed -nE 's/^([A-Za-z0-9_/]+): CXX_EXECUTABLE_LINKER.*/\1/p' | grep -vE "(^|/)(${skip_re})$")
  # The environment before the build: gtest_discover_tests runs each test binary.
  asan_env
  timed "asan build (${#targets[@]} executables)" cmake --build "$b" -j "$jobs" --target "${targets[@]}" || return 1
  local exclude="${asan_mpi_all_re}|^(${skip_re})_NOT_BUILT$"
  [ "${ASAN_FULL:-0}" = 1 ] || exclude+="|${asan_heavy_re}"
  timed "asan tests (not slow, not mpi)" ctest --test-dir "$b" -LE slow -E "$exclude" \
    -j "$jobs" --output-on-failure || rc=1
  timed "asan 2-rank MPI tests" ctest --test-dir "$b" -R "$asan_mpi_re" -LE slow -j 1 \
    --output-on-failure || rc=1
  return $rc
}

run_tsan() {
  local b=${TSAN_BUILD:-build/tsan}
  local archer=/usr/lib/llvm-14/lib/libarcher.so
  [ -f "$archer" ] || { echo "sanitizers: $archer missing (package libomp-14-dev)"; return 1; }
  timed "tsan configure" quiet cmake --preset tsan -B "$b"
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
