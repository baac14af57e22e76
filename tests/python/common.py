"""Shared by the Python tests (run by ctest with /usr/bin/python3): small runs of the
perigrain binary and the repository's python/ package on sys.path."""
import importlib
import os
import subprocess
import sys

# The exit code ctest reads as "skipped" (SKIP_RETURN_CODE in tests/CMakeLists.txt).
SKIPPED = 77

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
sys.path.insert(0, os.path.join(REPO, "python"))

# A small scene (24 x 24 nodes, a few seconds) with several snapshots.
SMALL = ["sample.width=3", "sample.height=3", "sample.nodes_per_diameter=8", "sample.notch_length=0.5",
         "output.snapshots=4", "output.history_every=20"]
# The same scene in SI units whose scales are powers of two (D = 2^-10 m, Em = 2^30 Pa,
# rho = 2^10 kg/m^3: the time unit is 2^-20 s), so the physics is bit-identical.
SI = ["units.system=SI", "units.mean_diameter=0.0009765625", "materials.matrix.E=1073741824",
      "materials.grain.E=1073741824", "materials.matrix.G=1.048576", "materials.matrix.density=1024",
      "materials.grain.density=1024"]


def run(perigrain, out, sets, extra=()):
    cmd = [perigrain, "run", "--out", out, "--quiet", *extra]
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="passive")
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {p.returncode}:\n{p.stderr}")
    return p


def check(cond, what):
    if not cond:
        raise AssertionError(what)


def require(*modules):
    """Skips the test (exit 77, with the reason) unless every module imports."""
    missing = []
    for m in modules:
        try:
            importlib.import_module(m)
        except ImportError:
            missing.append(m)
    if missing:
        print(f"SKIPPED: {sys.executable} lacks {', '.join(missing)} (Debian: apt install "
              + " ".join(f"python3-{m}" for m in missing) + ", as ci/install_deps.sh does)")
        sys.exit(SKIPPED)
