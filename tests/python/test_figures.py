#!/usr/bin/python3
"""The matplotlib figures of `perigrain verify` and `perigrain pack`, and the line that
says how to draw them later where the figure scripts cannot run.

- verify's accuracy-against-cost charts (harness/verify/figures.py) on a verify.json
  whose front is known: log axes, the front as a staircase line through exactly the
  points no cheaper point beats, the presets, the event solver and the slow snap-back
  run labelled; pareto_table.py's tables of the same file, n/a where a check has no
  reference or tolerance;
- `perigrain verify --only elasticity`: verify.json's "plots", PNG + SVG drawn by the
  script, the per-section and per-check progress lines, --quiet; with no Python no chart,
  verify.json, and one line naming the charts, why, and the command that draws them later
  (which does);
- `perigrain pack --png`: PNG + SVG with matplotlib; without it none, the packing file, and
  the line with the command that draws them later.

    test_figures.py PERIGRAIN_BIN WORK_DIR
"""
import importlib.util
import json
import os
import shutil
import subprocess
import sys

from common import REPO, check, require

require("numpy", "matplotlib")
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def verify_figures_module():
    spec = importlib.util.spec_from_file_location("verify_figures", os.path.join(REPO, "harness", "verify",
                                                                                  "figures.py"))
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


def point(passes, e_peak, e_d, wall, method="snapback", preset="", path=1.0):
    return {"method": method, "preset": preset, "kernel_passes": passes, "wall": wall, "peak_rel_err": e_peak,
            "d_abs_err": e_d, "path_dist_dx": path, "peak": 0.2, "d": 0.8, "strain_rate": 1e-5,
            "kappa_fraction": 0.05, "damping": 0.5, "label": ""}


def pareto_series():
    """Candidates whose front is (1000, 0.3), (2000, 0.1), (5000, 0.02): (1500, 0.5) and
    (3000, 0.2) are beaten by cheaper points; a failed run (null errors) is left out."""
    small = [point(1000, 0.3, 0.01, 1.0), point(1500, 0.5, 0.0, 1.2), point(2000, 0.05, 0.1, 2.0),
             point(3000, 0.2, 0.2, 2.5), point(5000, 0.02, 0.001, 4.0), point(800, None, None, 0.5),
             point(11216, 0.001, 0.07, 25.0, method="event")]
    default = [point(4000, 0.26, 0.01, 8.0), point(6000, 0.033, 0.007, 8.0), point(10000, 0.008, 0.012, 11.0),
               point(5382, 0.166, 0.013, 6.0, preset="fast"), point(6602, 0.033, 0.007, 8.1, preset="default"),
               point(9942, 0.008, 0.012, 10.8, preset="fine")]
    ref = {"peak": 0.2, "d": 0.85, "kernel_passes": 48000, "wall": 88.0, "exit_code": 0, "sets": [],
           "method": "snapback"}
    event = {"peak": 0.1622, "d": 0.801, "kernel_passes": 14000, "wall": 208.0, "exit_code": 0,
             "sets": ["output.snapshots=0", "solver.method=event"], "method": "event"}
    slow = dict(point(12130, 0.066, 0.003, 20.6), strain_rate=2e-6, kappa_fraction=0.05, damping=1.0)
    return {"small": {"reference": ref, "points": small},
            "default_scene": {"reference": event, "slow_snapback": slow, "points": default},
            "default_scene_paths": [], "presets": []}


def texts(ax):
    return [t.get_text() for t in ax.texts]


def check_pareto_charts(work):
    vf = verify_figures_module()
    s = pareto_series()
    front = vf.pareto_front(vf.candidates(s["small"]["points"]), lambda p: p["kernel_passes"])
    check(front == [(1000, 0.3), (2000, 0.1), (5000, 0.02)], f"the Pareto front: {front}")
    figs = vf.pareto_charts(s, plt)
    check(sorted(figs) == ["accuracy_pareto", "accuracy_pareto_default_scene", "accuracy_pareto_path",
                           "accuracy_pareto_wall"], f"the charts: {sorted(figs)}")
    wall_a, wall_b = figs["accuracy_pareto_wall"].axes[:2]
    for ax in (wall_a, wall_b, figs["accuracy_pareto"].axes[0], figs["accuracy_pareto_default_scene"].axes[0]):
        check(ax.get_xscale() == "log" and ax.get_yscale() == "log", f"{ax.get_title()}: log axes of error and cost")
    check("event solver" in texts(wall_a), "A: the event solver's point labelled")
    check("event solver (reference)" in texts(wall_b), f"B: the event solver marked as the reference: {texts(wall_b)}")
    check([ln.get_xdata()[0] for ln in wall_b.lines if "reference" in ln.get_label()] == [208.0],
          "B: the reference's wall time is a vertical line")
    check({"fast", "default", "fine"} <= set(texts(wall_b)), f"the presets labelled: {texts(wall_b)}")
    b = figs["accuracy_pareto_default_scene"].axes[0]
    check({"fast", "default", "fine", "slow snap-back"} <= set(texts(b)),
          f"the presets and the slow snap-back run labelled on the kernel-pass chart: {texts(b)}")
    check("slow snap-back" in texts(wall_b), "the slow snap-back run labelled on B's wall-time chart")
    slow = [c for c in b.collections if c.get_label().startswith("slow snap-back")]
    check(len(slow) == 1 and [list(x) for x in slow[0].get_offsets()] == [[12130, 0.066]],
          "the slow snap-back run at its passes and error, not among the candidates")
    a = figs["accuracy_pareto"].axes[0]
    line = [ln for ln in a.lines if ln.get_label() == "Pareto front"]
    check(len(line) == 1, "the front is one line")
    check(list(line[0].get_xdata()) == [1000, 2000, 5000] and list(line[0].get_ydata()) == [0.3, 0.1, 0.02],
          "the front line goes through the front points")
    check(line[0].get_drawstyle() == "steps-post", "the front is a staircase: at each cost the best error so far")
    check("event solver" not in texts(a), "no event point on the kernel-pass chart (its cost is solves)")
    check(vf.pareto_front(vf.candidates(s["default_scene"]["points"]), lambda p: p["kernel_passes"])
          == [(4000, 0.26), (6000, 0.033), (10000, 0.012)], "B's front: the sweep only")
    for f in figs.values():
        plt.close(f)
    # The script on a verify.json with only series.pareto (as older verify runs wrote).
    d = os.path.join(work, "pareto")
    os.makedirs(d)
    with open(os.path.join(d, "verify.json"), "w") as f:
        json.dump({"series": {"pareto": s}}, f)
    p = subprocess.run([sys.executable, os.path.join(REPO, "harness", "verify", "figures.py"),
                        os.path.join(d, "verify.json")], capture_output=True, text=True)
    check(p.returncode == 0, f"figures.py: exit {p.returncode}\n{p.stderr}")
    for name in figs:
        for ext in ("png", "svg"):
            check(os.path.getsize(os.path.join(d, f"{name}.{ext}")) > 1000, f"{name}.{ext} drawn")


def check_pareto_table(work):
    """pareto_table.py on the same series, with a check that has no reference and no
    tolerance (JSON null: no point within a preset's tolerance) and one with a range."""
    s = pareto_series()
    s["presets"] = [{"name": "fine", "strain_rate": 7e-6, "kappa_fraction": 0.05, "damping": 0.5,
                     "equilibrium_tolerance": 1e-3, "peak_tolerance": 0.02, "d_tolerance": 0.02,
                     "path_dist_dx": 1.0, "kernel_passes": 9942, "wall": 10.8, "cheapest_within_tolerance": "",
                     "cheapest_passes": None}]
    s["default_scene_paths"] = [{"name": "x", "label": "preset fine", "damping": 0.5, "strain_rate": 7e-6,
                                 "path_dist_event_dx": 2.5, "path_shared": 1.0, "path_dist_slow_snapback_dx": None}]
    checks = [{"name": "pareto.preset_fine_cheapest", "measured": 9942, "reference": None, "tolerance": None,
               "tolerance_kind": "at_most", "pass": False},
              {"name": "a.range", "measured": 0.5, "reference": [0.25, 1.0], "tolerance": 0.1,
               "tolerance_kind": "within", "pass": True}]
    path = os.path.join(work, "pareto_table.json")
    with open(path, "w") as f:
        json.dump({"series": {"pareto": s}, "checks": checks}, f)
    p = subprocess.run([sys.executable, os.path.join(REPO, "harness", "verify", "pareto_table.py"), path],
                       capture_output=True, text=True)
    check(p.returncode == 0, f"pareto_table.py: exit {p.returncode}\n{p.stderr}")
    out = p.stdout
    check("| `pareto.preset_fine_cheapest` | 9942 | n/a | at_most n/a | **NO** |" in out, f"null reference:\n{out}")
    check("| `a.range` | 0.5 | 0.25 .. 1 | within 0.1 | yes |" in out, f"a range reference:\n{out}")
    check("| fine | 7e-06 | 0.05 | 0.5 | 0.001 | 2% / 0.02 | +23.3% | -0.001 | 1.0 | 9942 | 10.8 | none (n/a) |" in out,
          f"the preset row against the event solver (peak 0.1622, d 0.801; the point: 0.2, 0.8):\n{out}")
    check("| slow snap-back | 2e-06 | 0.05 | 1 |" in out and "| preset fine | 7e-06 | 0.5 | 2.5 | n/a |" in out,
          f"the slow snap-back row and the crack-path table:\n{out}")


def hint_command(err, who, figures):
    """The one line of `who` on stderr that says `figures` were not drawn: its command."""
    lines = [x for x in err.splitlines() if x.startswith(f"{who}: {figures} not drawn: ")]
    check(len(lines) == 1, f"one line naming {figures}:\n{err}")
    check("cannot be run (set PERIGRAIN_PYTHON" in lines[0], f"why: {lines[0]}")
    marker = "; to draw them later: "
    check(marker in lines[0], f"the command: {lines[0]}")
    return lines[0].split(marker, 1)[1]


def run_verify(perigrain, out, extra=(), env=None):
    cmd = [perigrain, "verify", "--quick", "--only", "elasticity", "--out", out, *extra]
    e = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="passive", **(env or {}))
    p = subprocess.run(cmd, capture_output=True, text=True, env=e)
    check(p.returncode == 0, f"{' '.join(cmd)}: exit {p.returncode}\n{p.stderr}")
    return p.stderr


def check_verify(perigrain, work):
    out = os.path.join(work, "verify")
    err = run_verify(perigrain, out)
    j = json.load(open(os.path.join(out, "verify.json")))
    files = [p["file"] for p in j["plots"]]
    check(files == j["figures"] and "accuracy_elastic_width.png" in files, f"verify.json plots: {files}")
    check(all(s["x"] and len(s["x"]) == len(s["y"]) for p in j["plots"] for s in p["series"]), "plot series")
    for f in files:
        base = os.path.join(out, f[:-4])
        check(open(base + ".png", "rb").read(8) == PNG_MAGIC, f"{f} drawn")
        check(os.path.getsize(base + ".svg") > 1000, f"{f[:-4]}.svg drawn by matplotlib")
    check("verify: section 1 of 1 (elasticity), 0 checks so far, elapsed" in err, f"section progress line:\n{err}")
    n = j["checks_total"]
    check(n >= 2 and f"  check {n} (section 1 of 1, elapsed" in err, f"a progress line per check:\n{err}")
    quiet = run_verify(perigrain, os.path.join(work, "verify_quiet"), ["--quiet"])
    check("section 1 of 1" not in quiet and "  check " not in quiet, f"--quiet: no progress lines:\n{quiet}")
    check(quiet.strip().startswith("perigrain verify (quick): 0 of"), f"--quiet keeps the result line:\n{quiet}")
    # Without a Python that runs the script: verify.json, no chart, and the command that
    # draws them later (one line after the result line); that command draws them.
    bare = os.path.join(work, "verify_without_python")
    err = run_verify(perigrain, bare, ["--quiet"], {"PERIGRAIN_PYTHON": os.path.join(work, "no-such-python")})
    check(os.path.isfile(os.path.join(bare, "verify.json")), "verify.json written")
    for f in files:
        check(not os.path.exists(os.path.join(bare, f)), f"no {f} without matplotlib")
        check(not os.path.exists(os.path.join(bare, f[:-4] + ".svg")), f"no {f[:-4]}.svg without matplotlib")
    later = hint_command(err, "perigrain verify", f"the {len(files)} charts (accuracy_*.png/.svg)")
    p = subprocess.run(later, shell=True, capture_output=True, text=True)
    check(p.returncode == 0, f"{later}: exit {p.returncode}\n{p.stderr}")
    for f in files:
        check(open(os.path.join(bare, f), "rb").read(8) == PNG_MAGIC, f"{f} drawn by the command given")


def check_pack(perigrain, work):
    d = os.path.join(work, "pack")
    os.makedirs(d)
    for env, name in (({}, "m"), ({"PERIGRAIN_PYTHON": os.path.join(work, "no-such-python")}, "b")):
        csv, png = os.path.join(d, f"{name}.csv"), os.path.join(d, f"{name}.png")
        p = subprocess.run([perigrain, "pack", "--grains", "40", "--seed", "3", "--out", csv, "--png", png, "--quiet"],
                           capture_output=True, text=True, env=dict(os.environ, **env))
        check(p.returncode == 0, f"pack: exit {p.returncode}\n{p.stderr}")
        svg = os.path.join(d, f"{name}.svg")
        if env:
            check(os.path.getsize(csv) > 0, f"{csv} written")
            check(not os.path.exists(png) and not os.path.exists(svg), f"no picture without matplotlib: {p.stderr}")
            later = hint_command(p.stderr, "perigrain pack", f"{png} and {svg}")
            d2 = subprocess.run(later, shell=True, capture_output=True, text=True)
            check(d2.returncode == 0 and os.path.getsize(svg) > 1000, f"{later}: exit {d2.returncode}\n{d2.stderr}")
        else:
            check(open(png, "rb").read(8) == PNG_MAGIC, f"{png} drawn")
            check(os.path.getsize(svg) > 1000 and p.stderr == "", f"matplotlib PNG + SVG: {p.stderr}")
            check(open(svg).read().count("<path") >= 40, "one path per disk (at least) in the SVG")


def main():
    perigrain, work = sys.argv[1], sys.argv[2]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    check_pareto_charts(work)
    check_pareto_table(work)
    check_pack(perigrain, work)
    check_verify(perigrain, work)
    print("figures: verify's Pareto charts and tables, section charts, pack's picture, and the commands that "
          "draw them later without matplotlib")
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
