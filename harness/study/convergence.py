#!/usr/bin/python3
"""d and d_bulk against the grid spacing from a study with a nodes_per_diameter axis.

    /usr/bin/python3 harness/study/convergence.py STUDY_DIR [STUDY_DIR ...] [--out DIR]

Reads STUDY_DIR/runs.csv (written by `perigrain study` for a study whose [[grid]]s name
nodes_per_diameter, e.g. examples/studies/convergence.toml; several directories, e.g. with
convergence_fine.toml's, are read as one) and writes into --out (default
FIRST_STUDY_DIR/figures):

  convergence.png/.svg   d and d_bulk against h/D per (phi, psi) for the reference series,
                         mean +- standard error over packings, with the least-squares line
                         and its value at h -> 0; peak stress
  convergence_horizon_size.png/.svg
                         (only with more than one series) d and d_bulk against h/D per
                         (phi, psi) for every series: each horizon m and sample size
  convergence.csv        one row per (series, phi, psi, nodes_per_diameter) ("measured") and
                         one per (series, phi, psi) at h/D = 0 ("extrapolated": intercept +-
                         standard error); where the horizons were run at different sets of
                         resolutions, also their fits over the common ones
                         ("extrapolated_common")
  convergence_table.md   the same as Markdown tables

A series is the runs of one horizon m and one sample width (sample.horizon and
sample.width of each run's scene.resolved.toml); run ids name neither, so each series is a
study directory of its own (e.g. convergence_m2.toml, convergence_size.toml). The reference
series is m = 3 on 4 x 4 D samples (convergence.toml) where present, else the one with the
most runs (the first directory's on a tie).

Per run (finished, full failure): d = N_g / N_tot (Eq. 8, n(x) counted at both ends of a
broken bond), d_bulk = broken bonds wholly inside grains (grain and inter-grain classes) /
all broken bonds (as aggregate.csv's d_bulk), and d_grain = broken bonds within one grain /
all broken bonds: grain fracture proper, without the inter-grain bonds that bridge a thin
matrix ligament between two grains and take the interface's properties. Since N_g = 2 b_grain + b_interface + 2 b_inter_grain and N_tot = 2 b_all,
d - d_bulk = b_interface / (2 b_all) exactly: the grain-side half of the broken interface
bonds ("interface_half").

h = m dx with m the horizon in spacings (sample.horizon of the runs' resolved scene) and
dx = D / nodes_per_diameter, so h/D = m / nodes_per_diameter. Means are over the packings of
a cell, with the sample standard deviation (std) and the standard error of the mean
(se = std / sqrt(samples)). The extrapolation is an
ordinary least-squares line y = a + b h/D through every run (each packing at each
resolution one point), with the textbook standard errors of a and b from the residuals
(n - 2 degrees of freedom). The same packings are meshed at every resolution, so the
points are not independent: read the errors as indicative. A second fit leaves out the
coarsest resolution (columns *_fine) to show how much the intercept depends on it.
"""
import argparse
import csv
import math
import os
import sys
import tomllib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "python"), os.path.join(HERE, "..", "..", "python")]
from perigrain import figures as pgfig  # noqa: E402


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(row for row in f if not row.startswith("#")))


def run_values(row):
    """d, d_bulk, interface_half, peak stress and d_grain of one runs.csv row."""
    b = {c: int(row["broken_" + c]) for c in ("matrix", "grain", "interface", "inter_grain")}
    total = sum(b.values())
    ng, ntot = int(row["N_g"]), int(row["N_tot"])
    d = ng / ntot if ntot > 0 else math.nan
    d_bulk = (b["grain"] + b["inter_grain"]) / total if total > 0 else math.nan
    half = b["interface"] / (2 * total) if total > 0 else math.nan
    d_grain = b["grain"] / total if total > 0 else math.nan
    return d, d_bulk, half, float(row["peak_stress_over_sigma_m"]), d_grain


def mean_std(v):
    v = [x for x in v if not math.isnan(x)]
    if not v:
        return math.nan, math.nan
    m = sum(v) / len(v)
    s = math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else 0.0
    return m, s


def line_fit(x, y):
    """Ordinary least squares y = a + b x: (a, se_a, b, se_b). The standard errors need at
    least 3 points with 2 distinct x (else NaN)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = len(x)
    if n < 2 or np.ptp(x) == 0:
        return math.nan, math.nan, math.nan, math.nan
    xm = x.mean()
    sxx = float(((x - xm) ** 2).sum())
    b = float(((x - xm) * (y - y.mean())).sum() / sxx)
    a = float(y.mean() - b * xm)
    if n < 3:
        return a, math.nan, b, math.nan
    s2 = float(((y - a - b * x) ** 2).sum()) / (n - 2)
    return a, math.sqrt(s2 * (1.0 / n + xm * xm / sxx)), b, math.sqrt(s2 / sxx)


REFERENCE_SERIES = (3.0, 4.0)  # m = 3 on 4 x 4 D: convergence.toml and convergence_fine.toml


def series_of(study_dir, run_id):
    """(horizon m, sample width in D) of one run, from its resolved scene."""
    with open(os.path.join(study_dir, "runs", run_id, "scene.resolved.toml"), "rb") as f:
        sample = tomllib.load(f)["sample"]
    return float(sample["horizon"]), float(sample["width"])


def collect(study_dirs):
    """{(m, width): {(phi, psi): {npd: [(d, d_bulk, half, peak, d_grain), ...]}}}."""
    series = {}
    for study_dir in study_dirs:
        rows = read_csv(os.path.join(study_dir, "runs.csv"))
        if not rows or "nodes_per_diameter" not in rows[0]:
            raise SystemExit(f"{study_dir}/runs.csv has no nodes_per_diameter column: not a convergence study")
        for r in rows:
            if r["status"] != "ok":
                continue
            cells = series.setdefault(series_of(study_dir, r["id"]), {})
            k = (float(r["phi"]), float(r["psi"]))
            cells.setdefault(k, {}).setdefault(int(r["nodes_per_diameter"]), []).append(run_values(r))
    return series


def reference_series(series):
    if REFERENCE_SERIES in series:
        return REFERENCE_SERIES
    return max(series, key=lambda k: sum(len(v) for c in series[k].values() for v in c.values()))


def mean_se(ms_n):
    (m, s), n = ms_n
    return m, s / math.sqrt(n) if n > 0 else math.nan


def summarise(cells, m, only=None):
    """The measured rows and, per (phi, psi), the two fits of d and d_bulk (a fit needs two
    resolutions; with one the values are NaN); `only`: the resolutions to use (default all)."""
    measured, fits = [], {}
    for (phi, psi), by_npd in sorted(cells.items()):
        if only is not None:
            by_npd = {n: v for n, v in by_npd.items() if n in only}
            if not by_npd:
                continue
        pts = {"d": ([], []), "d_bulk": ([], []), "d_grain": ([], [])}
        for npd, vals in sorted(by_npd.items()):
            h = m / npd
            d, db, half, peak, dg = zip(*vals)
            measured.append(dict(phi=phi, psi=psi, npd=npd, h=h, n=len(vals), d=mean_std(d), d_bulk=mean_std(db),
                                 half=mean_std(half), peak=mean_std(peak), d_grain=mean_std(dg)))
            for name, v in (("d", d), ("d_bulk", db), ("d_grain", dg)):
                pts[name][0].extend([h] * len(v))
                pts[name][1].extend(v)
        coarsest = min(by_npd)
        f = {}
        for name, (x, y) in pts.items():
            f[name] = line_fit(x, y)
            keep = [i for i, xi in enumerate(x) if xi < m / coarsest]
            f[name + "_fine"] = line_fit([x[i] for i in keep], [y[i] for i in keep])
        f["n"] = len(pts["d"][0])
        f["n_fine"] = f["n"] - len(by_npd[coarsest])
        f["resolutions"] = len(by_npd)
        fits[(phi, psi)] = f
    return measured, fits


CSV_HEADER = ["kind", "phi", "psi", "nodes_per_diameter", "h_over_D", "samples", "d_mean", "d_std", "d_bulk_mean",
              "d_bulk_std", "interface_half_mean", "interface_half_std", "peak_stress_over_sigma_m_mean",
              "peak_stress_over_sigma_m_std", "d_slope", "d_slope_se", "d_bulk_slope", "d_bulk_slope_se",
              "d_fine", "d_fine_se", "d_bulk_fine", "d_bulk_fine_se", "d_grain_mean", "d_grain_std",
              "horizon_m", "sample_width", "d_se", "d_bulk_se"]


def g(x):
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.6g}"


def series_name(key):
    m, width = key
    return f"m = {g(m)}, {g(width)} x {g(width)} D"


def csv_rows(key, measured, fits):
    tail = [g(key[0]), g(key[1])]
    rows = []
    for r in measured:
        se = [g(mean_se((r[k], r["n"]))[1]) for k in ("d", "d_bulk")]
        rows.append(["measured", g(r["phi"]), g(r["psi"]), r["npd"], g(r["h"]), r["n"], g(r["d"][0]), g(r["d"][1]),
                     g(r["d_bulk"][0]), g(r["d_bulk"][1]), g(r["half"][0]), g(r["half"][1]), g(r["peak"][0]),
                     g(r["peak"][1])] + [""] * 8 + [g(r["d_grain"][0]), g(r["d_grain"][1])] + tail + se)
    for (phi, psi), f in fits.items():
        if f["resolutions"] < 2:
            continue
        a, sa, b, sb = f["d"]
        ab, sab, bb, sbb = f["d_bulk"]
        af, saf = f["d_fine"][:2]
        abf, sabf = f["d_bulk_fine"][:2]
        rows.append(["extrapolated", g(phi), g(psi), "", 0, f["n"], g(a), g(sa), g(ab), g(sab), "", "", "", "", g(b),
                     g(sb), g(bb), g(sbb), g(af), g(saf), g(abf), g(sabf), g(f["d_grain"][0]), g(f["d_grain"][1])]
                    + tail + [g(sa), g(sab)])
    return rows


def pm(ms, digits=3):
    return f"{ms[0]:.{digits}f} ± {ms[1]:.{digits}f}"


def measured_table(measured, series=None):
    """Mean ± standard error over the packings of each cell."""
    lead = "| series " if series else ""
    lines = [lead + "| phi | psi | npd | h/D | samples | d | d_bulk | d_grain | d − d_bulk (interface half) | peak σ/σ_m |",
             ("|---" if series else "") + "|---|---|---|---|---|---|---|---|---|---|"]
    for r in measured:
        se = {k: mean_se((r[k], r["n"])) for k in ("d", "d_bulk", "d_grain", "half", "peak")}
        lines.append((f"| {series} " if series else "") +
                     f"| {g(r['phi'])} | {g(r['psi'])} | {r['npd']} | {r['h']:.3f} | {r['n']} | {pm(se['d'])} | "
                     f"{pm(se['d_bulk'])} | {pm(se['d_grain'], 4)} | {pm(se['half'])} | {pm(se['peak'])} |")
    return lines


def fit_table(fits, series=None):
    lead = "| series " if series else ""
    lines = [lead + "| phi | psi | d at h → 0 | d_bulk at h → 0 | d_grain at h → 0 | slope of d | slope of d_bulk | "
             "runs | d at h → 0 without the coarsest | d_bulk at h → 0 without the coarsest | runs |",
             ("|---" if series else "") + "|---|---|---|---|---|---|---|---|---|---|---|"]
    for (phi, psi), f in fits.items():
        if f["resolutions"] < 2:
            continue
        fine = (f"{pm(f['d_fine'][:2])} | {pm(f['d_bulk_fine'][:2])} | {f['n_fine']}" if f["resolutions"] > 2
                else "– | – | –")
        lines.append((f"| {series} " if series else "") +
                     f"| {g(phi)} | {g(psi)} | {pm(f['d'][:2])} | {pm(f['d_bulk'][:2])} | {pm(f['d_grain'][:2], 4)} | "
                     f"{pm(f['d'][2:])} | {pm(f['d_bulk'][2:])} | {f['n']} | {fine} |")
    return lines


def common_resolutions(series, ref):
    """The resolutions that every horizon on the reference width has, where that leaves out
    some resolution of one of them (else None): the horizons' fits over the same h/D range."""
    keys = [k for k in series if k[1] == ref[1]]
    if len(keys) < 2:
        return None
    sets = [{n for c in series[k].values() for n in c} for k in keys]
    common = set.intersection(*sets)
    if len(common) < 2 or all(s_ == common for s_ in sets):
        return None
    return common


def write_outputs(out, summaries, ref, common=None):
    """summaries: {series: (measured, fits, m)}; the reference series' tables first, then
    (with more than one series) every series in two long tables; common: (resolutions,
    {series: fits over them only}) for the horizons of the reference width, or None."""
    rows = []
    for key in [ref] + [k for k in sorted(summaries) if k != ref]:
        rows += csv_rows(key, *summaries[key][:2])
    if common:
        for key, fits in sorted(common[1].items()):
            rows += [["extrapolated_common"] + r[1:] for r in csv_rows(key, [], fits)]
    with open(os.path.join(out, "convergence.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_HEADER)
        w.writerows(rows)
    measured, fits, _ = summaries[ref]
    lines = [f"Reference series ({series_name(ref)}), mean ± standard error over packings:", ""]
    lines += measured_table(measured) + [""] + fit_table(fits)
    if len(summaries) > 1:
        lines += ["", "Every series (horizon m, sample size), mean ± standard error over packings:", ""]
        for i, key in enumerate(sorted(summaries, key=lambda k: (k[1], k[0]))):
            lines += measured_table(summaries[key][0], series_name(key))[0 if i == 0 else 2:]
        fit_lines = []
        for key in sorted(summaries, key=lambda k: (k[1], k[0])):
            t = fit_table(summaries[key][1], series_name(key))
            fit_lines += t[2:]
        if fit_lines:
            lines += ["", "Extrapolation to h → 0 per series (series with two or more resolutions):", ""]
            lines += fit_table({}, "x")[:2] + fit_lines
    if common:
        npds = ", ".join(str(n) for n in sorted(common[0]))
        lines += ["", f"Extrapolation to h → 0 per horizon over the resolutions every horizon has ({npds} nodes per "
                  "diameter; CSV kind extrapolated_common):", ""]
        lines += fit_table({}, "x")[:2]
        for key, fits in sorted(common[1].items()):
            lines += fit_table(fits, series_name(key))[2:]
    with open(os.path.join(out, "convergence_table.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")


def errorbar_se(ax, rs, name, dx=0.0, **kw):
    ses = [mean_se((r[name], r["n"]))[1] for r in rs]
    ax.errorbar([r["h"] + dx for r in rs], [r[name][0] for r in rs], yerr=ses, **kw)


def draw(out, measured, fits, m):
    keys = list(fits)
    ncol = 3
    nrow = math.ceil((len(keys) + 1) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), squeeze=False)
    hmax = max(r["h"] for r in measured)
    xs = np.linspace(0, hmax * 1.05, 50)
    for ax, (phi, psi) in zip(axes.flat, keys):
        rs = [r for r in measured if (r["phi"], r["psi"]) == (phi, psi)]
        f = fits[(phi, psi)]
        for name, colour, marker, label in (("d", "tab:red", "o", "d (Eq. 8)"),
                                            ("d_bulk", "tab:blue", "s", "d_bulk (bonds inside grains)")):
            errorbar_se(ax, rs, name, fmt=marker, color=colour, capsize=3, label=label)
            a, sa, b, _ = f[name]
            if not math.isnan(a):
                ax.plot(xs, a + b * xs, "--", color=colour, lw=1)
                ax.errorbar([0], [a], yerr=[sa if not math.isnan(sa) else 0], fmt=marker, mfc="white", color=colour,
                            capsize=3)
        # Grain fracture proper (no fit drawn: it is d_bulk less the inter-grain bonds), set off
        # to the right so that it does not hide d_bulk where they coincide.
        off = 0.012 * hmax
        errorbar_se(ax, rs, "d_grain", off, fmt="^", color="tab:green", ms=4, capsize=2,
                    label="d_grain (bonds within one grain), offset in x")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.set_xlim(-0.01, hmax * 1.08)
        ax.set_title(f"phi = {g(phi)}, psi = {g(psi)}", fontsize=10)
        ax.set_xlabel(f"h/D = {g(m)}/(nodes per diameter)")
        ax.set_ylabel("damage fraction")
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7, loc="best")
    ax = axes.flat[len(keys)]
    for (phi, psi) in keys:
        rs = [r for r in measured if (r["phi"], r["psi"]) == (phi, psi)]
        errorbar_se(ax, rs, "peak", fmt="o-", capsize=3, label=f"phi {g(phi)}, psi {g(psi)}")
    ax.set_xlim(-0.01, hmax * 1.08)
    ax.set_xlabel("h/D")
    ax.set_ylabel("peak stress / sigma_m")
    ax.set_title("peak stress", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(keys) + 1:]:
        ax.axis("off")
    fig.suptitle(f"Convergence in dx at m = {g(m)}: mean ± standard error over packings; open symbols: "
                 "least-squares value at h → 0", fontsize=10)
    fig.tight_layout()
    pgfig.save_figure(fig, os.path.join(out, "convergence"))
    plt.close(fig)


SERIES_STYLE = {2.0: ("tab:orange", "v"), 3.0: ("tab:blue", "o"), 4.0: ("tab:purple", "D")}


def draw_series(out, summaries, ref):
    """d (top row) and d_bulk (bottom row) against h/D per (phi, psi), one colour per horizon
    m (4 x 4 D); a larger sample at one resolution as black stars, set off slightly in x."""
    keys = sorted({k for s in summaries.values() for k in s[1]})
    fig, axes = plt.subplots(2, len(keys), figsize=(3.3 * len(keys), 6.4), squeeze=False)
    hmax = max(r["h"] for s in summaries.values() for r in s[0])
    ref_width = ref[1]
    for col, (phi, psi) in enumerate(keys):
        for row, (name, label) in enumerate((("d", "d (Eq. 8)"), ("d_bulk", "d_bulk"))):
            ax = axes[row][col]
            for key in sorted(summaries, key=lambda k: (k[1], k[0])):
                measured, fits, m = summaries[key]
                rs = [r for r in measured if (r["phi"], r["psi"]) == (phi, psi)]
                if not rs:
                    continue
                if key[1] == ref_width:
                    colour, marker = SERIES_STYLE.get(key[0], ("0.4", "x"))
                    errorbar_se(ax, rs, name, fmt=marker, color=colour, ms=5, capsize=3, label=f"m = {g(key[0])}")
                    a, sa, b, _ = fits[(phi, psi)][name]
                    if fits[(phi, psi)]["resolutions"] >= 2 and not math.isnan(a):
                        # Each line only over its own h/D range and down to 0.
                        xs = np.linspace(0, max(r["h"] for r in rs), 20)
                        ax.plot(xs, a + b * xs, "--", color=colour, lw=1)
                        # The intercepts of the horizons side by side rather than on top of each other.
                        ax.errorbar([0.012 * hmax * (key[0] - 3)], [a], yerr=[0 if math.isnan(sa) else sa],
                                    fmt=marker, mfc="white", color=colour, capsize=3)
                else:
                    big = sorted({k[1] for k in summaries if k[1] != ref_width}).index(key[1])
                    errorbar_se(ax, rs, name, 0.012 * hmax * (1 + big), fmt="*P^"[big % 3], color="black",
                                ms=8, capsize=3, label=f"{g(key[1])} x {g(key[1])} D, m = {g(key[0])}")
            ax.axhline(0, color="0.6", lw=0.6)
            ax.set_xlim(-0.02 * hmax, hmax * 1.08)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(f"phi = {g(phi)}, psi = {g(psi)}", fontsize=10)
            else:
                ax.set_xlabel("h/D = m/(nodes per diameter)")
            if col == 0:
                ax.set_ylabel(label)
    # One legend for the figure: every series, whichever panels it appears in.
    seen = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=len(seen), fontsize=8, frameon=False)
    fig.suptitle(f"Horizon and sample size ({g(ref_width)} x {g(ref_width)} D unless marked): mean ± standard error "
                 "over packings\ndashed: least-squares line per m; open symbols: its value at h → 0 (set off in x "
                 "by m)", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    pgfig.save_figure(fig, os.path.join(out, "convergence_horizon_size"))
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study_dir", nargs="+")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    out = a.out or os.path.join(a.study_dir[0], "figures")
    os.makedirs(out, exist_ok=True)
    series = collect(a.study_dir)
    if not series:
        raise SystemExit(f"{' '.join(a.study_dir)}: no finished run that failed fully")
    summaries = {key: summarise(cells, key[0]) + (key[0],) for key, cells in series.items()}
    ref = reference_series(series)
    npds = common_resolutions(series, ref)
    common = None
    if npds:
        common = (npds, {k: summarise(c, k[0], npds)[1] for k, c in series.items() if k[1] == ref[1]})
    write_outputs(out, summaries, ref, common)
    draw(out, *summaries[ref])
    written = "convergence.png/.svg"
    if len(summaries) > 1:
        draw_series(out, summaries, ref)
        written += ", convergence_horizon_size.png/.svg"
    print(f"convergence: wrote {out}/{written}, convergence.csv and convergence_table.md", file=sys.stderr)


if __name__ == "__main__":
    main()
