#!/usr/bin/env bash
# PeriGrain against Debian's LAMMPS on the same 2D problem, in one go:
#   500 x 500 square lattice, spacing 1, horizon 3 spacings (|xi| <= 3: 28
#   neighbours per interior node), PMB bonds (micro-modulus 1, unit volumes),
#   0.1% tensile pre-strain along x applied after the bonds form, 200 steps of
#   velocity Verlet (LAMMPS: fix nve + fix enforce2d; PeriGrain: BM_TimeStep,
#   drift + force-and-damage pass + kick), on 1 and 2 ranks (LAMMPS: MPI ranks;
#   PeriGrain: OpenMP threads of one process, the kernel's own parallelism).
#
# Normalisation: ns per DIRECTED bond per step. LAMMPS's fix PERI_NEIGH prints
# "total # of bonds" at setup: the sum over atoms of their partner counts, i.e.
# each bond counted from both ends (2 x pairs); pair peri/pmb evaluates every
# partner of every atom, so that is also what it computes. PeriGrain's counter
# counts intact directed bonds the same way. The script checks the two counts
# agree (an exact lattice sum: 4 * sum over offsets of (N-|ox|)(N-|oy|)).
#
# usage: tools/lammps/run_side_by_side.sh [N=500] [STEPS=200]
# Needs: apt-get (installs Debian's lammps if `lmp` is missing), cmake, a C++ build.
set -euo pipefail
N=${1:-500}
STEPS=${2:-200}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${PERIGRAIN_BUILD:-$ROOT/build/release}
WORK=$(mktemp -d /tmp/perigrain_lammps.XXXXXX)
trap 'rm -rf "$WORK"' EXIT

if ! command -v lmp >/dev/null; then
  echo "== installing Debian's lammps (once; takes a while)" >&2
  SUDO=; [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends lammps >&2
fi
if [ ! -x "$BUILD/bench/bench_force_kernel" ]; then
  echo "== building PeriGrain's benchmarks in $BUILD" >&2
  cmake -S "$ROOT" -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release -DPERIGRAIN_BUILD_BENCH=ON >&2
  cmake --build "$BUILD" -j"$(nproc)" --target bench_force_kernel >&2
fi
# mpiexec as root (ci/env.sh's settings, without its OMP_WAIT_POLICY)
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1

expected=$(python3 -c "
N=$N
offs=[(a,b) for a in range(-3,4) for b in range(-3,4) if (a,b)!=(0,0) and a*a+b*b<=9]
print(sum((N-abs(a))*(N-abs(b)) for a,b in offs))")

lammps_run() {  # ranks -> prints 'wall_seconds directed_bonds cpu_percent'
  local np=$1 log=$WORK/lmp_$1.log
  (cd "$WORK" && OMP_NUM_THREADS=1 mpiexec -n "$np" lmp -in "$ROOT/tools/lammps/in.peri_pmb_2d" \
      -var N "$N" -var STEPS "$STEPS" -log none -screen "$log" >/dev/null)
  local loop bonds cpu
  loop=$(grep "^Loop time" "$log" | tail -1 | awk '{print $4}')
  bonds=$(grep "total # of bonds" "$log" | tail -1 | awk -F= '{print $2}' | tr -d ' ')
  cpu=$(grep "% CPU use" "$log" | tail -1 | awk '{print $1}' | tr -d '%')
  echo "$loop $bonds $cpu"
}

echo "== LAMMPS ($(lmp -h | grep -m1 'Large-scale' | sed 's/.*Simulator - //')) peri/pmb, ${N}x${N}, $STEPS steps" >&2
read -r l1 b1 c1 < <(lammps_run 1)
read -r l2 b2 c2 < <(lammps_run 2)

echo "== PeriGrain BM_TimeStep (stencil layout), ${N}x${N}" >&2
"$BUILD/bench/bench_force_kernel" \
  --benchmark_filter="BM_TimeStep<GridStencilLayout, Tensile>/n:$N/" \
  --benchmark_min_time=2 --benchmark_out="$WORK/pg.json" --benchmark_out_format=json >/dev/null 2>"$WORK/pg.err"

python3 - "$WORK/pg.json" "$N" "$STEPS" "$expected" "$l1" "$b1" "$l2" "$b2" "$c1" <<'EOF'
import json, sys
pg, N, steps, expected = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
l1, b1, l2, b2 = float(sys.argv[5]), int(sys.argv[6]), float(sys.argv[7]), int(sys.argv[8])
c1 = float(sys.argv[9]) / 100.0
doc = json.load(open(pg))
rows = {}
for b in doc["benchmarks"]:
    if b.get("run_type", "iteration") != "iteration":
        continue
    rows[int(b["threads"])] = b["ns_per_bond"]
    # 1 thread: CPU time per directed bond too (robust when other jobs share the cores)
    bonds = b["bonds_per_second"] * b["real_time"] * {"ms": 1e-3, "us": 1e-6, "ns": 1e-9}[b["time_unit"]]
    rows[("cpu", int(b["threads"]))] = b["cpu_time"] / bonds * {"ms": 1e6, "us": 1e3, "ns": 1.0}[b["time_unit"]]
if b1 != expected or b2 != expected:
    print(f"WARNING: LAMMPS counts {b1}/{b2} directed bonds, the lattice sum gives {expected}")
lmp = {1: l1 / steps / b1 * 1e9, 2: l2 / steps / b2 * 1e9}
print(f"{N}x{N} square lattice, horizon 3 spacings, {expected} directed bonds "
      f"(LAMMPS 'total # of bonds' = {b1}); ns per directed bond per time step, wall clock")
print("| ranks | LAMMPS peri/pmb | PeriGrain | ratio |")
print("|---|---|---|---|")
for r in (1, 2):
    e = rows[r]
    print(f"| {r} | {lmp[r]:.2f} | {e:.3f} | {lmp[r] / e:.1f}x |")
# On a shared machine wall time depends on what else runs: the one-rank CPU-time
# ratio (LAMMPS: loop time x its reported CPU use) is the steadier number.
lc = l1 * c1 / steps / b1 * 1e9
e = rows[("cpu", 1)]
print(f"| 1 (CPU time) | {lc:.2f} | {e:.3f} | {lc / e:.1f}x |")
EOF
