#!/bin/bash
# Old-vs-new kernel timings on a shared, noisy machine: runs each benchmark binary
# in turn (ROUNDS rounds, each 3 repetitions x 0.2 s), interleaved so that both
# see the same load, and prints the minimum wall and CPU ns per directed bond per
# (benchmark, binary). Binaries must have distinct file names (copy the old one).
#   bench/ab_compare.sh FILTER ROUNDS BIN...
#   e.g. bench/ab_compare.sh 'ForceAndDamage<GridStencilLayout, Homogeneous>/n:700/threads:[12]' 3 \
#          /tmp/old/bench_force_kernel build/release/bench/bench_force_kernel
set -euo pipefail
F=$1; R=$2; shift 2
tmp=$(mktemp)
trap 'rm -f "$tmp"' EXIT
for r in $(seq "$R"); do
  for b in "$@"; do
    "$b" --benchmark_filter="$F" --benchmark_min_time=0.2 --benchmark_repetitions=3 --benchmark_format=json 2>/dev/null |
      /usr/bin/python3 -c "
import json, sys
for x in json.load(sys.stdin)['benchmarks']:
    if x.get('run_type') != 'iteration' or 'ns_per_bond' not in x: continue
    n = x['run_name'].replace('/real_time', '').replace(' ', '')
    print('$(basename "$b")', n, x['ns_per_bond'], x['ns_per_bond'] * x['cpu_time'] / x['real_time'])
" >> "$tmp"
  done
done
/usr/bin/python3 - "$tmp" <<'PY'
import collections, sys
d = collections.defaultdict(list)
for line in open(sys.argv[1]):
    b, n, w, c = line.split()
    d[(n, b)].append((float(w), float(c)))
for (n, b), v in sorted(d.items()):
    print('%-70s %-24s min wall %.3f  min cpu %.3f  ns/bond (%d runs)' % (n, b, min(x[0] for x in v), min(x[1] for x in v), len(v)))
PY
