#!/usr/bin/python3
"""harness/study/convergence.py: its least-squares line and standard errors on data whose
answer is known by hand, and its table on a small study over nodes_per_diameter (run
here, drawn through figures.py, which hands such a study to convergence.py), against the
runs' own summary.json; and a second study at another horizon read with the first as two
series, each with its own h/D = m / nodes_per_diameter and its own extrapolation.

    test_convergence.py PERIGRAIN_BIN WORK_DIR
"""
import csv
import json
import math
import os
import shutil
import subprocess
import sys

from common import REPO, check, require

require("numpy", "matplotlib")
sys.path.insert(0, os.path.join(REPO, "harness", "study"))
import convergence  # noqa: E402

STUDY = """[study]
name = "conv"
set = ["sample.width=3.0", "sample.height=3.0", "sample.notch_length=0.5", "output.snapshots=0"]
[[grid]]
phi = [0.5]
psi = [0.25]
seeds = [1, 2]
nodes_per_diameter = [6, 8]
"""
# The same at a horizon of m = 2: a second series (run ids do not name the horizon, so a
# study directory of its own).
STUDY_M2 = STUDY.replace('name = "conv"', 'name = "conv_m2"').replace('"output.snapshots=0"',
                                                                    '"output.snapshots=0", "sample.horizon=2"')


def check_fit():
    # y = a + b x with residuals +-e at x = 0 and x = 1 (two points each): by hand the fit is
    # exact in a and b, s^2 = 4 e^2 / (4 - 2), Sxx = 1, mean x = 1/2, so se(a) = e, se(b) = e sqrt 2.
    a, b, e = 0.3, -1.5, 0.02
    fa, sa, fb, sb = convergence.line_fit([0, 0, 1, 1], [a - e, a + e, a + b - e, a + b + e])
    check(abs(fa - a) < 1e-12 and abs(fb - b) < 1e-12, f"fit {fa} {fb}")
    check(abs(sa - e) < 1e-12 and abs(sb - e * math.sqrt(2)) < 1e-12, f"standard errors {sa} {sb}")
    check(all(math.isnan(v) for v in convergence.line_fit([1, 1, 1], [0, 1, 2])), "no line through one x")


def main():
    perigrain, work = sys.argv[1], sys.argv[2]
    check_fit()
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    with open(os.path.join(work, "conv.toml"), "w") as f:
        f.write(STUDY)
    out = os.path.join(work, "study")
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="passive",
               PERIGRAIN_FIGURES_SCRIPT=os.path.join(REPO, "harness", "study", "figures.py"))
    p = subprocess.run([perigrain, "study", os.path.join(work, "conv.toml"), "--jobs", "2", "--out", out, "--quiet"],
                       env=env, capture_output=True, text=True)
    check(p.returncode == 0, f"study exited {p.returncode}: {p.stderr}")
    figs = os.path.join(out, "figures")
    for f in ("convergence.png", "convergence.svg", "convergence.csv", "convergence_table.md"):
        check(os.path.getsize(os.path.join(figs, f)) > 0, f"{f} written")
    with open(os.path.join(figs, "convergence.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    measured = [r for r in rows if r["kind"] == "measured"]
    check(len(measured) == 2 and len(rows) == 3, f"two resolutions and one extrapolation: {rows}")
    xs, ds = [], []
    for r in measured:
        npd = int(r["nodes_per_diameter"])
        d, db, dg = [], [], []
        for seed in (1, 2):
            with open(os.path.join(out, "runs", f"phi0.5_psi0.25_s{seed}_npd{npd}", "summary.json")) as f:
                s = json.load(f)
            b = s["broken_bonds"]
            total = b["matrix"] + b["grain"] + b["interface"] + b["inter_grain"]
            d.append(s["damage_grain_N_g"] / s["damage_total_N_tot"])
            db.append((b["grain"] + b["inter_grain"]) / total)
            dg.append(b["grain"] / total)
            # Eq. 8 counts n(x) at both ends: d - d_bulk is half the broken interface share.
            check(abs(d[-1] - db[-1] - b["interface"] / (2 * total)) < 1e-12, "d - d_bulk = interface half")
        check(abs(float(r["h_over_D"]) - 3 / npd) < 1e-6, f"h/D at {npd}")
        check(abs(float(r["d_mean"]) - sum(d) / 2) < 1e-5, f"d mean at {npd}")
        check(abs(float(r["d_std"]) - abs(d[0] - d[1]) / math.sqrt(2)) < 1e-5, f"d std at {npd}")
        check(abs(float(r["d_bulk_mean"]) - sum(db) / 2) < 1e-5, f"d_bulk mean at {npd}")
        check(abs(float(r["d_grain_mean"]) - sum(dg) / 2) < 1e-5, f"d_grain mean at {npd}")
        xs += [3 / npd] * 2
        ds += d
    ext = [r for r in rows if r["kind"] == "extrapolated"][0]
    a, sa, b, sb = convergence.line_fit(xs, ds)
    check(abs(float(ext["d_mean"]) - a) < 1e-5 and abs(float(ext["d_std"]) - sa) < 1e-5, "intercept and its s.e.")
    check(abs(float(ext["d_slope"]) - b) < 1e-5, "slope")
    check_series(perigrain, work, env, out)
    print("convergence: ok")


def run_d(study_dir, run_id):
    with open(os.path.join(study_dir, "runs", run_id, "summary.json")) as f:
        s = json.load(f)
    return s["damage_grain_N_g"] / s["damage_total_N_tot"]


def check_series(perigrain, work, env, out):
    """Two study directories at m = 3 and m = 2: one series each, told apart by the runs' resolved
    scene, not mixed in one fit."""
    with open(os.path.join(work, "conv_m2.toml"), "w") as f:
        f.write(STUDY_M2)
    out2 = os.path.join(work, "study_m2")
    p = subprocess.run([perigrain, "study", os.path.join(work, "conv_m2.toml"), "--jobs", "2", "--out", out2,
                        "--quiet", "--no-figures"], env=env, capture_output=True, text=True)
    check(p.returncode == 0, f"m = 2 study exited {p.returncode}: {p.stderr}")
    figs = os.path.join(work, "figures_both")
    convergence.main([out, out2, "--out", figs])
    for f in ("convergence.png", "convergence_horizon_size.png", "convergence_horizon_size.svg"):
        check(os.path.getsize(os.path.join(figs, f)) > 0, f"{f} written")
    with open(os.path.join(figs, "convergence.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    check(len(rows) == 6, f"two series of two resolutions and one extrapolation each: {rows}")
    for m in (2, 3):
        mine = [r for r in rows if float(r["horizon_m"]) == m]
        check(len(mine) == 3 and all(float(r["sample_width"]) == 3 for r in mine), f"series m = {m}: {mine}")
        xs, ds = [], []
        for r in mine:
            if r["kind"] != "measured":
                continue
            npd = int(r["nodes_per_diameter"])
            check(abs(float(r["h_over_D"]) - m / npd) < 1e-6, f"h/D at m = {m}, {npd}")
            d = [run_d(out if m == 3 else out2, f"phi0.5_psi0.25_s{seed}_npd{npd}") for seed in (1, 2)]
            check(abs(float(r["d_mean"]) - sum(d) / 2) < 1e-5, f"d mean at m = {m}, {npd}")
            check(abs(float(r["d_se"]) - abs(d[0] - d[1]) / 2) < 1e-5, f"d standard error at m = {m}, {npd}")
            xs += [m / npd] * 2
            ds += d
        ext = [r for r in mine if r["kind"] == "extrapolated"][0]
        a, sa, _, _ = convergence.line_fit(xs, ds)
        check(abs(float(ext["d_mean"]) - a) < 1e-5 and abs(float(ext["d_se"]) - sa) < 1e-5, f"intercept at m = {m}")
    # The two horizons give different runs (else the series test would pass on one study read twice).
    check(run_d(out, "phi0.5_psi0.25_s1_npd8") != run_d(out2, "phi0.5_psi0.25_s1_npd8"), "m = 2 differs from m = 3")
    with open(os.path.join(figs, "convergence_table.md")) as f:
        table = f.read()
    check("| m = 2, 3 x 3 D |" in table and "| m = 3, 3 x 3 D |" in table, "every series in the tables")


if __name__ == "__main__":
    main()
