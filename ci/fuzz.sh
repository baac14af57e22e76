#!/usr/bin/env bash
# Fuzzing: builds the libFuzzer targets of tests/fuzz with clang-14
# (-fsanitize=fuzzer,address,undefined; the `fuzz` preset) and runs each for
# FUZZ_SECONDS (default 60) seconds from its seed corpus:
#   fuzz_scene       examples/*.toml + tests/fuzz/corpus/fuzz_scene   (parseScene + validation)
#   fuzz_packing     tests/fuzz/corpus/fuzz_packing (`perigrain pack` output)  (readPacking + buildSample)
#   fuzz_checkpoint  tests/fuzz/corpus/fuzz_checkpoint (a written checkpoint)   (parseCheckpoint)
# plus every input in tests/fuzz/regressions/<target>/. A crashing input is kept in
# $FUZZ_WORK/<target>/crashes/ (copy it to tests/fuzz/regressions/<target>/ once fixed);
# the script exits 1 if any target crashed. Prints executions per target.
# Environment: FUZZ_SECONDS, FUZZ_BUILD (build dir, default build/fuzz), FUZZ_WORK
# (corpora and crashes, default $FUZZ_BUILD/work), FUZZ_TARGETS (subset), FUZZ_SEED (default 1:
# CI runs are reproducible up to the time cut-off).
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${FUZZ_SECONDS:-60}
build=${FUZZ_BUILD:-build/fuzz}
work=${FUZZ_WORK:-$build/work}
targets=${FUZZ_TARGETS:-"fuzz_scene fuzz_packing fuzz_checkpoint"}

cmake --preset fuzz -B "$build" >/dev/null
# shellcheck disable=SC2086
cmake --build "$build" -j "$(nproc)" --target $targets

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=0:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}
status=0
summary=""
for t in $targets; do
  corpus=$work/$t/corpus crashes=$work/$t/crashes
  mkdir -p "$corpus" "$crashes"
  cp -f tests/fuzz/corpus/$t/* "$corpus"/ 2>/dev/null || true
  if [ -d tests/fuzz/regressions/$t ]; then cp -f tests/fuzz/regressions/$t/* "$corpus"/ 2>/dev/null || true; fi
  if [ "$t" = fuzz_scene ]; then cp -f examples/*.toml "$corpus"/; fi
  dict=()
  if [ -f tests/fuzz/$t.dict ]; then dict=(-dict="tests/fuzz/$t.dict"); fi
  log=$work/$t/fuzz.log
  echo "== $t: ${secs} s, corpus $(ls "$corpus" | wc -l) files"
  set +e
  "$build/tests/fuzz/$t" "$corpus" "${dict[@]}" -max_total_time="$secs" -max_len=8192 -timeout=20 \
    -rss_limit_mb=2048 -seed="${FUZZ_SEED:-1}" -print_final_stats=1 -artifact_prefix="$crashes/" >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -o "stat::number_of_executed_units: *[0-9]*" "$log" | tail -1 | grep -o "[0-9]*$" || echo "?")
  found=$(ls "$crashes" | wc -l)
  summary+="$t: ${execs} executions in ${secs} s, exit ${rc}, ${found} crash/timeout inputs in $crashes"$'\n'
  if [ "$rc" -ne 0 ] || [ "$found" -ne 0 ]; then
    status=1
    echo "!! $t found a problem; last lines of $log:"
    tail -40 "$log"
  fi
done
printf '%s' "$summary"
exit $status
