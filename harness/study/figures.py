#!/usr/bin/python3
"""Figures 2-5 of the paper from a `perigrain study` directory, each PNG with its CSV.

    /usr/bin/python3 harness/study/figures.py STUDY_DIR [--out DIR] [--seed S]

Reads STUDY_DIR/aggregate.csv, runs.csv, runs/<id>/history.csv and the per-run exports
post/<id>/{damage.csv,grains.csv,meta.json} written by `perigrain study` (so no HDF5
module is needed). Writes into --out (default STUDY_DIR/figures):

  repro_fig2.png/.csv   stress/sigma_m against strain with the snap-back envelope, phi 0.7, psi 3
  repro_fig3.png/.csv   crack maps, phi 0.5, psi 0.25 and 4
  repro_fig4.png/.csv   d (Eq. 8, cumulated over samples) against psi, mean +- std over samples
  repro_fig5.png/.csv   crack paths near broken grains in grain-centred coordinates / radius,
                        psi 0.5 and 2 at phi 0.4, around every grain the crack reached (the paper's caption)
  repro_fig5_measure.csv  the focusing/deflection measure for every (phi, psi) of the study
  repro_crack_types.png/.csv  the three crack-pattern types: of the grains the crack reached,
                        the shares it crossed, ran along (deflected) and passed by, against psi
                        (summary.json grains_*; harness/run/crack_pattern.hpp defines them)
  repro_tables.md       the aggregate and the measure as Markdown tables

A study with a nodes_per_diameter axis (examples/studies/convergence.toml) gets
convergence.py's figure and tables instead.

Focusing/deflection measure (defined here; the paper shows the superposed paths only).
A grain *reached by the crack* has a node of the crack core (n >= 0.2 x neighbour count)
in it; it is *crossed* if a damaged node lies deeper inside it than one horizon from its
boundary: only grain-grain bonds reach there, so the crack went through the grain rather
than along its interface. Around each grain reached by the crack (centre c, radius R from its meshed area, grains
cut by the sample edge left out) the crack path is traced column by column in the window
|x'|, |y'| <= 2 (x' = (x - cx)/R, y' = (y - cy)/R): in each node column the damaged nodes
with n >= 0.2 x (neighbour count) (the two node rows on each side of a crack line) are
grouped into contiguous clusters, the cluster nearest the previous column's point is kept
and its n-weighted mean y' is the path point. The lateral convergence of a path is

    c = |y'_out| - |y'_mid|,  |y'_out| = mean of |mean y'| over -2 <= x' <= -1.05 (before
                              the grain) and over 1.05 <= x' <= 2 (after it), where traced,
                              y'_mid = mean y' over -0.3 <= x' <= 0.3 (across its centre).

c > 0: the path is drawn towards the grain's axis (focusing, a convergent lens); c < 0:
it is pushed away from the centre (deflection). A straight crack gives c = 0. The table
gives the mean over paths with its standard error (paths of one sample are not fully
independent: read the error as a lower bound) and the mean |y'_mid|.
"""
import argparse
import csv
import json
import math
import os
import sys
import tomllib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

# The perigrain package (the crack maps' colour scale, the Fig. 2 form): installed in
# share/perigrain/python beside share/perigrain/study/, in the repository in python/.
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "python"), os.path.join(HERE, "..", "..", "python")]
from perigrain import figures as pgfig  # noqa: E402

COLOURS = {0.3: "tab:blue", 0.4: "tab:purple", 0.5: "tab:green", 0.7: "tab:red"}


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(row for row in f if not row.startswith("#")))


def write_csv(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def fnum(s):
    return float(s) if s not in ("", None) else float("nan")


def key(phi, psi):
    return (round(float(phi), 6), round(float(psi), 6))


class Study:
    def __init__(self, root):
        self.root = root
        self.agg = read_csv(os.path.join(root, "aggregate.csv"))
        self.runs = [r for r in read_csv(os.path.join(root, "runs.csv")) if r["status"] == "ok"]

    def runs_of(self, phi, psi):
        k = key(phi, psi)
        return sorted((r for r in self.runs if key(r["phi"], r["psi"]) == k), key=lambda r: int(r["seed"]))

    def pick(self, phi, psi, seed):
        rs = self.runs_of(phi, psi)
        for r in rs:
            if int(r["seed"]) == seed:
                return r
        return rs[0] if rs else None

    def post(self, rid):
        d = os.path.join(self.root, "post", rid)
        dmg = read_csv(os.path.join(d, "damage.csv"))
        grains = read_csv(os.path.join(d, "grains.csv"))
        with open(os.path.join(d, "meta.json")) as f:
            meta = json.load(f)
        x = np.array([fnum(r["x"]) for r in dmg])
        y = np.array([fnum(r["y"]) for r in dmg])
        n = np.array([int(r["n"]) for r in dmg])
        ph = np.array([int(r["phase"]) for r in dmg])
        gid = np.array([int(r["grain"]) for r in dmg])
        return dict(x=x, y=y, n=n, phase=ph, grain=gid, grains=grains, meta=meta)

    def scene(self, rid):
        with open(os.path.join(self.root, "runs", rid, "scene.resolved.toml"), "rb") as f:
            return tomllib.load(f)


def fig2(st, out, seed):
    r = st.pick(0.7, 3.0, seed)
    if r is None:
        print("figures: no finished run at phi 0.7, psi 3: Fig. 2 skipped", file=sys.stderr)
        return
    h = read_csv(os.path.join(st.root, "runs", r["id"], "history.csv"))
    ev = [x["event"] for x in h]
    env = pgfig.loading_peaks(ev)
    eq = [i for i, x in enumerate(ev) if x == "equilibrium"]
    env_set, eq_set = set(env), set(eq)
    write_csv(os.path.join(out, "repro_fig2.csv"), ["strain", "stress_over_sigma_m", "event", "envelope", "rest"],
              [[h[i]["strain"], h[i]["stress_over_sigma_m"], ev[i], int(i in env_set), int(i in eq_set)]
               for i in range(len(h))])
    # The form of every run's stress_strain.png (perigrain.figures.draw_stress_strain).
    fig, ax = plt.subplots(figsize=(6, 4))
    history = pd.read_csv(os.path.join(st.root, "runs", r["id"], "history.csv"))
    method = st.scene(r["id"]).get("solver", {}).get("method", "snapback")
    pgfig.draw_stress_strain(ax, history, method=method)
    ax.set_title(f"phi = 0.7, psi = 3 ({r['id']}, {r['nodes']} nodes)")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "repro_fig2.png"), dpi=130)
    plt.close(fig)


def fig3(st, out, seed):
    cases = [(0.5, 0.25), (0.5, 4.0)]
    picks = [st.pick(phi, psi, seed) for phi, psi in cases]
    if any(p is None for p in picks):
        print("figures: missing runs for Fig. 3: skipped", file=sys.stderr)
        return
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.2))
    rows = []
    for ax, (phi, psi), r, label in zip(axes, cases, picks, "AB"):
        p = st.post(r["id"])
        m = p["meta"]
        sc = st.scene(r["id"])
        for g in p["grains"]:
            ax.add_patch(Circle((fnum(g["xc"]), fnum(g["yc"])), fnum(g["r"]), fc="#e8d3a9", ec="#b59a66", lw=0.4))
        o = np.argsort(p["n"])
        # The colour scale of every crack map (perigrain.figures, crack.png).
        sca = ax.scatter(p["x"][o], p["y"][o], c=p["n"][o], s=2.5, cmap=pgfig.DAMAGE_CMAP,
                         norm=pgfig.damage_norm(m["neighbours"]), marker="s", lw=0)
        notch = sc["sample"]["notch_length"]  # in D; fields.h5's lengths are in metres in SI
        if sc.get("units", {}).get("system") == "SI":
            notch *= sc["units"]["mean_diameter"]
        ymid = 0.5 * (m["ymin"] + m["ymax"])
        ax.plot([m["xmin"], m["xmin"] + notch], [ymid, ymid], "-", color=pgfig.NOTCH_TONE, lw=2)
        ax.set_xlim(m["xmin"], m["xmax"])
        ax.set_ylim(m["ymin"], m["ymax"])
        ax.set_aspect("equal")
        ax.set_title(f"{label}: phi = {phi}, psi = {psi:g}, d = {fnum(r['d']):.3f} ({r['id']})", fontsize=9)
        for i in range(len(p["x"])):
            rows.append([psi, r["id"], p["x"][i], p["y"][i], p["n"][i], p["phase"][i], p["grain"][i]])
    fig.colorbar(sca, ax=axes, shrink=0.7, extend="max", label=pgfig.DAMAGE_LABEL)
    fig.savefig(os.path.join(out, "repro_fig3.png"), dpi=130)
    plt.close(fig)
    write_csv(os.path.join(out, "repro_fig3.csv"), ["psi", "run", "x", "y", "n", "phase", "grain"], rows)


def fig4(st, out):
    rows = []
    fig, ax = plt.subplots(figsize=(6.2, 4.4))
    phis = sorted({round(fnum(a["phi"]), 6) for a in st.agg})
    for phi in phis:
        a = sorted((x for x in st.agg if round(fnum(x["phi"]), 6) == phi and int(x["samples"]) > 0),
                   key=lambda x: fnum(x["psi"]))
        if not a:
            continue
        psi = np.array([fnum(x["psi"]) for x in a])
        d = np.array([fnum(x["d"]) for x in a])
        sd = np.array([fnum(x["d_std"]) for x in a])
        db = np.array([fnum(x["d_bulk"]) for x in a])
        paper = phi in (0.3, 0.5, 0.7)
        c = COLOURS.get(phi, "k")
        ax.errorbar(psi, d, yerr=sd, fmt="o-" if paper else "s", color=c, capsize=3, ms=4,
                    mfc=c if paper else "none", label=f"phi = {phi:g}")
        ax.plot(psi, db, ":", color=c, lw=1)
        ax.axhline(phi, color=c, lw=0.6, ls="--")
        for x in a:
            rows.append([x["phi"], x["psi"], x["d"], x["d_std"], x["d_bulk"], x["samples"]])
    ax.axvline(1.0, color="grey", lw=0.6)
    ax.set_xscale("log")
    ax.set_xticks([0.25, 0.375, 0.5, 1, 2, 3, 4])
    ax.get_xaxis().set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.set_xlabel("toughness ratio $\\psi = K_g/K_m$")
    ax.set_ylabel("grain damage d = $N_g/N_{tot}$ (Eq. 8)")
    ax.set_ylim(0, 1)
    ax.set_title("d (cumulated) $\\pm$ std over samples; dotted: bulk-grain bonds only;\n"
                 "dashed: line-fraction rule d = phi", fontsize=8)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "repro_fig4.png"), dpi=130)
    plt.close(fig)
    write_csv(os.path.join(out, "repro_fig4.csv"), ["phi", "psi", "d", "d_std", "d_bulk", "samples"], rows)


def crack_types(st, out):
    """Shares of the reached grains that the crack crossed, deflected along, bypassed."""
    types = [("crossed_fraction", "crossed"), ("deflected_fraction", "deflected (along the interface)"),
             ("bypassed_fraction", "bypassed (in the matrix)")]
    if not st.agg or "crossed_fraction" not in st.agg[0]:
        return
    rows = []
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 3.4), sharey=True)
    for phi in sorted({round(fnum(a["phi"]), 6) for a in st.agg}):
        a = sorted((x for x in st.agg if round(fnum(x["phi"]), 6) == phi and int(x["samples"]) > 0
                    and int(x["grains_reached"] or 0) > 0), key=lambda x: fnum(x["psi"]))
        if not a:
            continue
        psi = np.array([fnum(x["psi"]) for x in a])
        for ax, (col, title) in zip(axes, types):
            ax.plot(psi, [fnum(x[col]) for x in a], "o-", color=COLOURS.get(phi, "k"), ms=4, label=f"phi = {phi:g}")
        for x in a:
            rows.append([x["phi"], x["psi"], x["grains_reached"], x["crossed_fraction"], x["deflected_fraction"],
                         x["bypassed_fraction"], x["samples"]])
    for ax, (_, title) in zip(axes, types):
        ax.set_xscale("log")
        ax.set_xticks([0.25, 0.5, 1, 2, 4])
        ax.get_xaxis().set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.axvline(1.0, color="grey", lw=0.6)
        ax.set_xlabel("$\\psi = K_g/K_m$")
        ax.set_title(title, fontsize=9)
        ax.set_ylim(-0.02, 1.02)
    axes[0].set_ylabel("share of the grains the crack reached")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "repro_crack_types.png"), dpi=130)
    plt.close(fig)
    write_csv(os.path.join(out, "repro_crack_types.csv"),
              ["phi", "psi", "grains_reached", "crossed", "deflected", "bypassed", "samples"], rows)


def trace_paths(p):
    """Crack paths around every broken grain of one run, in grain-centred coordinates."""
    m = p["meta"]
    dx, h = m["dx"], m["horizon"] * m["dx"]
    thr = max(1, round(0.2 * m["neighbours"]))
    x, y, n, gid = p["x"], p["y"], p["n"], p["grain"]
    paths = []
    for g in p["grains"]:
        if int(g["touches_edge"]):
            continue
        cx, cy, R, k = fnum(g["xc"]), fnum(g["yc"]), fnum(g["r"]), int(g["grain"])
        inside = gid == k
        if not (inside & (n >= thr)).any():
            continue  # the crack did not reach this grain
        # crossed: damage deeper than one horizon inside the grain, which only bonds
        # between two grain nodes can give (the crack went through the grain).
        crossed = bool((inside & (np.hypot(x - cx, y - cy) < R - h - 0.5 * dx)).any())
        xs, ys = (x - cx) / R, (y - cy) / R
        sel = (np.abs(xs) <= 2) & (np.abs(ys) <= 2) & (n >= thr)
        if not sel.any():
            continue
        cols = {}
        for i in np.nonzero(sel)[0]:
            cols.setdefault(round(x[i] / dx), []).append(i)
        path, prev = [], None
        for c in sorted(cols):
            idx = sorted(cols[c], key=lambda i: y[i])
            clusters, cur = [], [idx[0]]
            for i in idx[1:]:
                if y[i] - y[cur[-1]] > 1.5 * dx:
                    clusters.append(cur)
                    cur = [i]
                else:
                    cur.append(i)
            clusters.append(cur)
            reps = [(float(np.average(ys[cl], weights=n[cl])), int(n[cl].sum())) for cl in clusters]
            if prev is None:
                yc = max(reps, key=lambda t: t[1])[0]
            else:
                yc = min(reps, key=lambda t: abs(t[0] - prev))[0]
            prev = yc
            path.append((float(xs[cols[c][0]]), yc))
        paths.append(dict(grain=k, R=R, crossed=crossed, path=np.array(path), pts=(xs[sel], ys[sel])))
    return paths


def convergence(path):
    xp, yp = path[:, 0], path[:, 1]
    b = (xp >= -0.3) & (xp <= 0.3)
    if b.sum() < 2:
        return None
    outside = [abs(float(yp[w].mean())) for w in ((xp >= -2) & (xp <= -1.05), (xp >= 1.05) & (xp <= 2)) if w.sum() >= 2]
    if not outside:
        return None
    ymid = abs(float(yp[b].mean()))
    return float(np.mean(outside)) - ymid, ymid


def fig5(st, out):
    measure_rows, all_paths = [], {}
    for a in st.agg:
        phi, psi = fnum(a["phi"]), fnum(a["psi"])
        cs, ymids, ngr, ncross = [], [], 0, 0
        for r in st.runs_of(phi, psi):
            for pth in trace_paths(st.post(r["id"])):
                ngr += 1
                ncross += pth["crossed"]
                all_paths.setdefault(key(phi, psi), []).append((r["id"], pth))
                cv = convergence(pth["path"])
                if cv:
                    cs.append(cv[0])
                    ymids.append(cv[1])
        if cs:
            cs = np.array(cs)
            sem = cs.std(ddof=1) / math.sqrt(len(cs)) if len(cs) > 1 else float("nan")
            measure_rows.append([a["phi"], a["psi"], a["samples"], ngr, len(cs), f"{cs.mean():.4f}", f"{sem:.4f}",
                                 f"{np.mean(ymids):.4f}", ncross])
        else:
            measure_rows.append([a["phi"], a["psi"], a["samples"], ngr, 0, "", "", "", ncross])
    write_csv(os.path.join(out, "repro_fig5_measure.csv"),
              ["phi", "psi", "samples", "grains_reached", "paths", "convergence_mean", "convergence_sem",
               "abs_y_mid_mean", "grains_crossed"], measure_rows)
    phi5 = 0.4 if any(key(0.4, p) in all_paths for p in (0.5, 2.0)) else 0.5
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    rows = []
    for ax, psi, label in zip(axes, (0.5, 2.0), "AB"):
        ps = all_paths.get(key(phi5, psi), [])
        for rid, pth in ps:
            ax.scatter(*pth["pts"], s=1, color="0.75", lw=0)
        for rid, pth in ps:
            ax.plot(pth["path"][:, 0], pth["path"][:, 1], lw=0.6, alpha=0.7)
            for xp, yp in pth["path"]:
                rows.append([phi5, psi, rid, pth["grain"], f"{xp:.5f}", f"{yp:.5f}"])
        ax.add_patch(Circle((0, 0), 1, fill=False, ec="k", lw=1.2))
        ax.axvspan(-2, -1.05, color="tab:blue", alpha=0.06)
        ax.axvspan(1.05, 2, color="tab:blue", alpha=0.06)
        ax.axvspan(-0.3, 0.3, color="tab:orange", alpha=0.08)
        mr = [m for m in measure_rows if key(m[0], m[1]) == key(phi5, psi)]
        txt = f"c = {mr[0][5]} ± {mr[0][6]} ({mr[0][4]} paths)" if mr and mr[0][5] else "no paths"
        ax.set_title(f"{label}: phi = {phi5:g}, psi = {psi:g}: {txt}", fontsize=9)
        ax.set_xlim(-2, 2)
        ax.set_ylim(-2, 2)
        ax.set_aspect("equal")
        ax.set_xlabel("(x - x_c) / R  (crack runs left to right)")
        ax.set_ylabel("(y - y_c) / R")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "repro_fig5.png"), dpi=130)
    plt.close(fig)
    write_csv(os.path.join(out, "repro_fig5.csv"), ["phi", "psi", "run", "grain", "x_over_R", "y_over_R"], rows)
    return measure_rows


def tables(st, out, measure_rows):
    lines = ["| phi | psi | samples | d (Eq. 8, cumulated) | d std | d_bulk | broken matrix | grain | interface | "
             "inter-grain | peak stress / sigma_m |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for a in st.agg:
        if int(a["samples"]) == 0:
            continue
        lines.append(f"| {a['phi']} | {a['psi']} | {a['samples']} | {fnum(a['d']):.3f} | {fnum(a['d_std']):.3f} | "
                     f"{fnum(a['d_bulk']):.3f} | {a['broken_matrix']} | {a['broken_grain']} | {a['broken_interface']} | "
                     f"{a['broken_inter_grain']} | {fnum(a['peak_stress_over_sigma_m_mean']):.3f} ± {fnum(a['peak_stress_over_sigma_m_std']):.3f} |")
    lines += ["", "| phi | psi | grains reached (crossed) | paths | convergence c (mean ± s.e.) | mean abs y'_mid |",
              "|---|---|---|---|---|---|"]
    for m in measure_rows:
        lines.append(f"| {m[0]} | {m[1]} | {m[3]} ({m[8]}) | {m[4]} | {m[5]} ± {m[6]} | {m[7]} |" if m[5] else
                     f"| {m[0]} | {m[1]} | {m[3]} ({m[8]}) | 0 | - | - |")
    if st.agg and "crossed_fraction" in st.agg[0]:
        lines += ["", "| phi | psi | grains reached | crossed | deflected | bypassed |", "|---|---|---|---|---|---|"]
        for a in st.agg:
            if int(a["samples"]) > 0 and int(a["grains_reached"] or 0) > 0:
                lines.append(f"| {a['phi']} | {a['psi']} | {a['grains_reached']} | {fnum(a['crossed_fraction']):.2f} | "
                             f"{fnum(a['deflected_fraction']):.2f} | {fnum(a['bypassed_fraction']):.2f} |")
    with open(os.path.join(out, "repro_tables.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study_dir")
    ap.add_argument("--out", default=None)
    ap.add_argument("--seed", type=int, default=1, help="sample shown in Fig. 2 and 3")
    a = ap.parse_args()
    out = a.out or os.path.join(a.study_dir, "figures")
    os.makedirs(out, exist_ok=True)
    # A study over nodes_per_diameter has several resolutions per (phi, psi): Fig. 2-5 would
    # mix them, so it gets the convergence figure instead.
    with open(os.path.join(a.study_dir, "manifest.csv")) as f:
        if "nodes_per_diameter" in f.readline().split(","):
            import convergence
            convergence.main([a.study_dir, "--out", out])
            return
    st = Study(a.study_dir)
    fig2(st, out, a.seed)
    fig3(st, out, a.seed)
    fig4(st, out)
    mr = fig5(st, out)
    crack_types(st, out)
    tables(st, out, mr)
    print(f"figures: wrote {out}/repro_fig[2-5].png with their CSVs and repro_tables.md", file=sys.stderr)


if __name__ == "__main__":
    main()
