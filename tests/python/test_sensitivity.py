#!/usr/bin/python3
"""`perigrain study --set` (one study, two model variants, each in its own directory) and
harness/study/sensitivity.py's comparison of them, against the studies' own aggregate.csv
and the runs' resolved scenes; a variant into the other's directory and a bad key refused.

    test_sensitivity.py PERIGRAIN_BIN WORK_DIR
"""
import csv
import os
import shutil
import subprocess
import sys
import tomllib

from common import REPO, check, require

require("matplotlib")
sys.path.insert(0, os.path.join(REPO, "harness", "study"))
import sensitivity  # noqa: E402

STUDY = """[study]
name = "sens"
set = ["sample.width=3.0", "sample.height=3.0", "sample.nodes_per_diameter=8", "sample.notch_length=0.5",
       "output.snapshots=0"]
[[grid]]
phi = [0.5]
psi = [0.25, 4.0]
seeds = [1]
"""


def study(perigrain, toml, out, *sets):
    cmd = [perigrain, "study", toml, "--jobs", "2", "--out", out, "--quiet", "--no-figures"]
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="passive")
    return subprocess.run(cmd, env=env, capture_output=True, text=True)


def main():
    perigrain, work = sys.argv[1], sys.argv[2]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    toml = os.path.join(work, "sens.toml")
    with open(toml, "w") as f:
        f.write(STUDY)
    base, stiff = os.path.join(work, "base"), os.path.join(work, "eg2")
    for out, sets in ((base, ()), (stiff, ("materials.grain.E=2",))):
        p = study(perigrain, toml, out, *sets)
        check(p.returncode == 0, f"study {out} exited {p.returncode}: {p.stderr}")
    with open(os.path.join(stiff, "runs", "phi0.5_psi4_s1", "scene.resolved.toml"), "rb") as f:
        check(tomllib.load(f)["materials"]["grain"]["E"] == 2.0, "the --set reached the run")
    with open(os.path.join(base, "runs", "phi0.5_psi4_s1", "scene.resolved.toml"), "rb") as f:
        check(tomllib.load(f)["materials"]["grain"]["E"] == 1.0, "the base run has the default")

    p = study(perigrain, toml, base, "materials.grain.E=2")
    check(p.returncode == 2 and "holds another study" in p.stderr, f"variant into the base directory: {p.stderr}")
    p = study(perigrain, toml, os.path.join(work, "bad"), "materials.grain.Young=2")
    check(p.returncode == 2 and "materials.grain.Young" in p.stderr, f"bad key: {p.stderr}")
    check(not os.path.exists(os.path.join(work, "bad", "runs")), "a refused study started runs")

    out = os.path.join(work, "cmp")
    sensitivity.main([f"base={base}", f"Eg = 2 Em={stiff}", "--out", out])
    for f in ("sensitivity.csv", "sensitivity.md", "sensitivity.png", "sensitivity.svg"):
        check(os.path.getsize(os.path.join(out, f)) > 0, f"{f} written")
    with open(os.path.join(out, "sensitivity.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    check([r["variant"] for r in rows] == ["base", "base", "Eg = 2 Em", "Eg = 2 Em"], f"variants {rows}")
    for label, d in (("base", base), ("Eg = 2 Em", stiff)):
        with open(os.path.join(d, "aggregate.csv"), newline="") as f:
            agg = list(csv.DictReader(f))
        mine = [r for r in rows if r["variant"] == label]
        for a, r in zip(agg, mine):
            check(float(a["psi"]) == float(r["psi"]), "psi order")
            for c in ("d", "d_bulk", "crossed_fraction", "bypassed_fraction"):
                check(abs(float(a[c]) - float(r[c])) < 1e-12, f"{label} psi {a['psi']} {c}: {a[c]} vs {r[c]}")
    print("sensitivity: ok")


if __name__ == "__main__":
    main()
