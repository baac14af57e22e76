#!/usr/bin/python3
"""The perigrain Python package on the outputs of a small run and of the smoke study:
load_run (history, summary, fields per snapshot, broken bonds), load_study, and the
figures the driver draws with it (the crack map is the node grid, one pixel per node,
on the common n(x) scale).

    test_package.py PERIGRAIN_BIN WORK_DIR
"""
import base64
import io
import os
import re
import shutil
import subprocess
import sys

from common import SMALL, check, require, run

require("numpy", "pandas", "h5py", "matplotlib")
import numpy as np  # noqa: E402

import perigrain  # noqa: E402 (common puts the repository's python/ on sys.path)
from perigrain import figures  # noqa: E402

HISTORY_COLUMNS = ["step", "time", "strain", "stress_over_sigma_m", "broken_matrix", "broken_grain",
                   "broken_interface", "broken_inter_grain", "released_energy", "snapbacks", "event", "residual"]


def check_run(d):
    r = perigrain.load_run(d)
    check(list(r.history.columns[:len(HISTORY_COLUMNS)]) == HISTORY_COLUMNS, f"history columns {list(r.history.columns)}")
    check(r.history["step"].is_monotonic_increasing, "history steps increase")
    check(r.summary["full_failure"] is True, "the small run fails fully")
    f = r.fields
    check(f.phase.shape == (f.ny, f.nx) and f.neighbours == 28, "static fields on the (ny, nx) grid, 28 bonds at m = 3")
    check(len(f) == len(f.snapshots()) >= 3, "snapshots")
    last = r.snapshot(-1)
    check(last.damage.shape == (f.ny, f.nx) and last.displacement.shape == (f.ny, f.nx, 2), "snapshot arrays")
    check(int(last.damage.sum()) == r.summary["damage_total_N_tot"], "sum of n(x) = N_tot")
    check(int(last.damage[f.phase == 1].sum()) == r.summary["damage_grain_N_g"], "n(x) over grains = N_g")
    check(len(r.broken_bonds) == r.summary["broken_bonds_total"], "broken_bonds.csv: one row per broken bond")
    # Every broken bond adds one to n(x) at each end.
    n = np.zeros((f.ny, f.nx), int)
    np.add.at(n, (r.broken_bonds["iy"], r.broken_bonds["ix"]), 1)
    np.add.at(n, (r.broken_bonds["jy"], r.broken_bonds["jx"]), 1)
    check(np.array_equal(n, last.damage), "broken_bonds.csv gives n(x) of the final snapshot")
    check(r.notch[0] == 0.5 and r.notch[1] == 12 * f.dx, "notch from the scene, between two rows at mid-height")
    return r


def embedded_image(svg_path):
    """The raster matplotlib embeds in an SVG for imshow(interpolation='none'), row 0 at
    the bottom of the figure (the image element's transform says which way it is stored)."""
    from matplotlib import image

    text = open(svg_path).read()
    m = re.search(r'xlink:href="data:image/png;base64,([^"]+)"[^>]*?transform="matrix\(([^)]*)\)', text)
    check(m is not None, f"{svg_path}: an embedded image")
    img = image.imread(io.BytesIO(base64.b64decode(m.group(1))), format="png")
    d = float(m.group(2).split()[3])  # the y scale: < 0 when stored bottom row first
    return img if d < 0 else img[::-1]


def check_figures(r):
    from matplotlib import colormaps, image

    f, last = r.fields, r.snapshot(-1)
    rgba = figures.crack_rgba(f.phase, last.damage, f.neighbours)
    check(rgba.shape == (f.ny, f.nx, 4), "one colour per node")
    iy, ix = np.unravel_index(np.argmax(last.damage), last.damage.shape)
    want = colormaps[figures.DAMAGE_CMAP](min(1.0, last.damage[iy, ix] / figures.damage_vmax(28)))
    check(np.allclose(rgba[iy, ix], want), "a damaged node on the common n(x) scale")
    matrix = np.argwhere((f.phase == 0) & (last.damage == 0))[0]
    check(np.allclose(rgba[tuple(matrix)][:3], [0xcd / 255] * 3), "an intact matrix node is grey")
    # The crack map the driver drew: the node grid itself, row iy = 0 at the bottom.
    for name in ("crack.png", "crack.svg", "stress_strain.png", "stress_strain.svg"):
        check(os.path.getsize(os.path.join(r.dir, name)) > 1000, f"{name} drawn")
    img = embedded_image(os.path.join(r.dir, "crack.svg"))
    check(img.shape[:2] == (f.ny, f.nx), f"crack.svg embeds the {f.nx} x {f.ny} node grid (got {img.shape[:2]})")
    check(np.allclose(img[:, :, :3], rgba[:, :, :3], atol=1 / 255 + 1e-6), "crack.svg pixels = crack_rgba")
    png = image.imread(os.path.join(r.dir, "crack.png"))
    check(png.shape[0] >= f.ny and png.shape[1] >= f.nx, "crack.png: at least one pixel per node")
    # The stress-strain figure's envelope: loading peaks are snap-back rows, one per loading.
    ev = r.history["event"].fillna("").tolist()
    peaks = figures.loading_peaks(ev)
    check(peaks and all(ev[i] == "snapback" for i in peaks), "loading peaks are snap-back triggers")
    check(len(peaks) <= ev.count("equilibrium") + 1, "at most one peak per loading")


def check_study(perigrain_bin, d):
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="passive")
    p = subprocess.run([perigrain_bin, "study", "--preset", "smoke", "--jobs", "2", "--out", d, "--no-figures",
                        "--quiet"], env=env, capture_output=True, text=True)
    check(p.returncode == 0, f"smoke study: exit {p.returncode}\n{p.stderr}")
    s = perigrain.load_study(d)
    check(len(s.manifest) == 4 and sorted(s.finished()) == sorted(s.ids), "four finished runs")
    check(s.aggregate is not None and len(s.aggregate) == 4, "aggregate: one row per (phi, psi)")
    check(s.runs is not None and set(s.runs["status"]) == {"ok"}, "runs.csv")
    for rid in s.ids:
        r = s.run(rid)
        row = s.runs[s.runs["id"] == rid].iloc[0]
        check(abs(r.summary["grain_damage_d"] - row["d"]) < 1e-12, f"{rid}: d of the run = runs.csv's")
        check(r.fields is not None and len(r.fields) >= 1, f"{rid}: fields")


def main():
    perigrain_bin, work = sys.argv[1], sys.argv[2]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    d = os.path.join(work, "run")
    run(perigrain_bin, d, SMALL)  # with figures
    r = check_run(d)
    check_figures(r)
    check_study(perigrain_bin, os.path.join(work, "study"))
    print("perigrain package: run, fields, broken bonds, figures and the smoke study read back")
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
