#!/usr/bin/python3
"""Compare the aggregates of the same study run with different model choices.

    /usr/bin/python3 harness/study/sensitivity.py LABEL=STUDY_DIR [LABEL=STUDY_DIR ...] --out DIR

Each STUDY_DIR is a finished `perigrain study` directory (examples/studies/sensitivity.toml
with its variants, see that file). Writes into --out:

  sensitivity.csv   per (variant, phi, psi): d (Eq. 8, cumulated) and its std over samples,
                    d_bulk (broken bonds wholly inside grains over all broken bonds), the
                    shares of the reached grains crossed / deflected / bypassed, samples
  sensitivity.md    the same as a Markdown table
  sensitivity.png/.svg  d and d_bulk against psi, one line per variant
"""
import argparse
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# The perigrain package (save_figure: PNG and SVG without dates, through a temporary
# name): in share/perigrain/python once installed, in python/ in the repository.
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "python"), os.path.join(HERE, "..", "..", "python")]
from perigrain import figures as pgfig  # noqa: E402

COLUMNS = ["d", "d_std", "d_bulk", "crossed_fraction", "deflected_fraction", "bypassed_fraction"]


def fnum(s):
    return float(s) if s not in ("", None) else float("nan")


def read_aggregate(study_dir):
    with open(os.path.join(study_dir, "aggregate.csv"), newline="") as f:
        return [r for r in csv.DictReader(f) if int(r["samples"]) > 0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variants", nargs="+", metavar="LABEL=STUDY_DIR", help="split at the last '='")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    rows = []
    for spec in a.variants:
        label, sep, path = spec.rpartition("=")
        if not sep or not label or not path:
            ap.error(f"{spec!r}: expected LABEL=STUDY_DIR")
        for r in read_aggregate(path):
            rows.append([label, fnum(r["phi"]), fnum(r["psi"])] + [fnum(r.get(c)) for c in COLUMNS] +
                        [int(r["samples"])])
    os.makedirs(a.out, exist_ok=True)
    header = ["variant", "phi", "psi"] + COLUMNS + ["samples"]
    with open(os.path.join(a.out, "sensitivity.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    md = ["| variant | phi | psi | d | d std | d_bulk | crossed | deflected | bypassed | samples |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"{x:.3f}" if not math.isnan(x) else "-" for x in r[3:9]]
        md.append(f"| {r[0]} | {r[1]:g} | {r[2]:g} | " + " | ".join(cells) + f" | {r[9]} |")
    with open(os.path.join(a.out, "sensitivity.md"), "w") as f:
        f.write("\n".join(md) + "\n")

    fig, (ax_d, ax_b) = plt.subplots(1, 2, figsize=(9.0, 3.6), sharey=True)
    for k, label in enumerate(dict.fromkeys(r[0] for r in rows)):
        mine = sorted((r for r in rows if r[0] == label), key=lambda r: r[2])
        psi = [r[2] for r in mine]
        ax_d.errorbar(psi, [r[3] for r in mine], yerr=[r[4] for r in mine], fmt="o-", capsize=3, ms=4,
                      color=f"C{k}", label=label)
        ax_b.plot(psi, [r[5] for r in mine], "o-", ms=4, color=f"C{k}", label=label)
    for ax, title in ((ax_d, "d (Eq. 8) $\\pm$ std over samples"), (ax_b, "$d_{bulk}$: bonds inside grains")):
        ax.set_xlabel("$\\psi = K_g/K_m$")
        ax.set_title(title, fontsize=9)
    ax_d.set_ylabel("grain damage")
    ax_d.legend(fontsize=8)
    fig.tight_layout()
    pgfig.save_figure(fig, os.path.join(a.out, "sensitivity"), dpi=130)
    plt.close(fig)
    print(f"sensitivity: wrote {a.out}/sensitivity.csv, .md, .png, .svg", file=sys.stderr)


if __name__ == "__main__":
    main()
