#!/usr/bin/env bash
# Time to full failure of a scene (default: the paper-size sample,
# examples/paper_phi05_psi025.toml: 700 x 700 nodes = 490,000, 50 nodes per mean
# diameter, phi = 0.5, psi = 0.25, ~6.9 M bonds), with the phase split:
#   elastic ramp    steps before the first bond breaks (the elastic-jump
#                   equilibrium included)
#   crack growth    loading steps after the first break (mode Loading)
#   relaxation      steps from each snap-back to the equilibrium that ends it
#   final           from "grips disconnected" to the end
# from history.csv (event rows + a row every output.history_every steps; phase
# boundaries are exact at events, the first break is known to within
# history_every steps) and summary.json (steps, kernel_passes, wall_seconds).
# Wall time per phase is apportioned by steps (every step costs one force pass).
# Then where the wall time went, measured: summary.json "time_split" (seconds
# per solver phase: force pass, halo wait, integration, grips and reaction,
# reductions, checks, connectivity, jumps and cuts, output; plus setup and
# finish) and wall / force pass.
#
# usage: bench/time_to_failure.sh [SCENE] [--set key=value ...]
#   PERIGRAIN_BIN (default build/release/perigrain), OUT (default out/ttf);
#   TTF_ANALYZE_ONLY=1: only print the split of an existing OUT
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${PERIGRAIN_BIN:-$ROOT/build/release/perigrain}
SCENE=${1:-$ROOT/examples/paper_phi05_psi025.toml}
shift || true
OUT=${OUT:-$ROOT/out/ttf}
rc=0
if [ -z "${TTF_ANALYZE_ONLY:-}" ]; then
  rm -rf "$OUT"
  echo "== $BIN run $SCENE --out $OUT $* (OMP_NUM_THREADS=${OMP_NUM_THREADS:-all cores})" >&2
  start=$(date +%s.%N)
  "$BIN" run "$SCENE" --out "$OUT" --quiet --set output.history_every=20 "$@" || rc=$?
  end=$(date +%s.%N)
  echo "== exit code $rc, wall $(python3 -c "print(f'{$end - $start:.1f}')") s" >&2
fi
python3 - "$OUT" <<'EOF'
import csv, json, sys
out = sys.argv[1]
s = json.load(open(f"{out}/summary.json"))
rows = list(csv.DictReader(open(f"{out}/history.csv")))
broken = lambda r: sum(int(r[k]) for k in ("broken_matrix", "broken_grain", "broken_interface", "broken_inter_grain"))
steps_total = int(s["steps"])
phase = {"elastic ramp": 0, "crack growth": 0, "relaxation": 0, "final": 0}
mode, prev, first_break = "elastic ramp", 0, None
# Loading steps (after "start") in which no bond broke: the linear re-loading
# after relaxations and the ramp from the elastic jump to the first break.
started, quiet_loading, prev_broken = False, 0, 0
for r in rows:
    step = int(r["step"])
    if started and mode in ("elastic ramp", "crack growth") and broken(r) == prev_broken:
        quiet_loading += step - prev
    prev_broken = broken(r)
    if r["event"] == "start":
        started = True
    if mode == "elastic ramp" and broken(r) > 0:
        first_break = step
        phase[mode] += step - prev
        prev, mode = step, "crack growth"
    phase[mode] += step - prev
    prev = step
    ev = r["event"]
    if ev == "snapback":
        mode = "relaxation"
    elif ev == "equilibrium" and mode == "relaxation":
        mode = "crack growth" if first_break is not None else "elastic ramp"
    elif ev in ("disconnected", "no_stiffness"):
        mode = "final"
phase[mode] += steps_total - prev
wall = float(s["wall_seconds"])
print(f"scene: {s['nodes']} nodes, {s['bonds']} bonds, {s['grains']} grains, phi {s['phi_meshed']:.3f}, "
      f"psi {s['psi']}, layout {s['layout']}, ranks {s.get('ranks', 1)}")
print(f"result: full_failure={s['full_failure']} ({s['stop_reason']}); d = {s['grain_damage_d']:.4f}, "
      f"peak stress {s['peak_stress_over_sigma_m']:.6g}, snap-backs {s['snapbacks']}")
print(f"wall {wall:.1f} s, {steps_total} steps, {s['kernel_passes']} kernel passes, "
      f"{wall / max(1, s['kernel_passes']) * 1e3:.2f} ms per pass, first break at step {first_break}")
print("| phase | steps | share | wall (apportioned) |")
print("|---|---|---|---|")
for k, v in phase.items():
    print(f"| {k} | {v} | {100.0 * v / max(1, steps_total):.1f}% | {wall * v / max(1, steps_total):.1f} s |")
print(f"loading steps with no new break (to within the history rows): {quiet_loading} "
      f"({100.0 * quiet_loading / max(1, steps_total):.1f}% of the steps)")
ts = s.get("time_split")
if ts:
    total = float(ts["total"])
    print(f"threads {s.get('threads', '?')}, ranks {s.get('ranks', 1)}: where the {total:.2f} s went (time_split)")
    print("| phase | seconds | share of wall |")
    print("|---|---|---|")
    for k, v in ts["seconds"].items():
        print(f"| {k} | {v:.3f} | {100.0 * v / total:.1f}% |")
    print(f"| (unattributed) | {ts['unattributed']:.3f} | {100.0 * ts['unattributed'] / total:.1f}% |")
    r = ts["wall_over_force_pass"]
    print(f"wall / force pass = {r:.2f}" if r is not None else "wall / force pass: no force pass")
EOF
exit $rc
