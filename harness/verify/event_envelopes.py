#!/usr/bin/python3
"""The event solver's envelope against the snap-back trace, one figure per case.

    /usr/bin/python3 harness/verify/event_envelopes.py DIR

Reads DIR/event_envelope_phi<phi>_psi<psi>.csv (columns method, strain,
stress_over_sigma_m), written by `PERIGRAIN_FIGURES=DIR test_event_compare` (docs/accuracy.md,
"Comparison with snap-back"), and writes DIR/event_envelope_phi<phi>_psi<psi>.png/.svg beside
each: the snap-back stress-strain trace faint, the event solver's critical states (one per
broken bond, its snap-backs included) as points on top.
"""
import csv
import glob
import os
import sys

import matplotlib

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "python"), os.path.join(HERE, "..", "..", "python")]
from perigrain import figures as pgfig  # noqa: E402


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        raise SystemExit(__doc__)
    paths = sorted(glob.glob(os.path.join(argv[0], "event_envelope_phi*_psi*.csv")))
    if not paths:
        raise SystemExit(f"{argv[0]}: no event_envelope_phi*_psi*.csv")
    for path in paths:
        series = {"snapback": ([], []), "event": ([], [])}
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                xs, ys = series[r["method"]]
                xs.append(float(r["strain"]))
                ys.append(float(r["stress_over_sigma_m"]))
        name = os.path.basename(path)[: -len(".csv")]
        phi, psi = name[len("event_envelope_phi"):].split("_psi")
        fig = Figure(figsize=(6.0, 4.0), layout="constrained")
        ax = fig.add_subplot()
        ax.plot(*series["snapback"], color="tab:blue", alpha=0.35, lw=0.8, label="snap-back (dynamic reaction)")
        ax.plot(*series["event"], ".", color="tab:red", ms=2.0, label="event solver: critical states (exact)")
        ax.set_xlabel("applied strain $\\varepsilon$")
        ax.set_ylabel("$\\sigma/\\sigma_m$")
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.set_title(f"phi = {phi}, psi = {psi}", fontsize=10)
        ax.legend(fontsize=8)
        pgfig.save_figure(fig, os.path.join(argv[0], name), dpi=130)
    print(f"event envelopes: {len(paths)} figures in {argv[0]}", file=sys.stderr)


if __name__ == "__main__":
    main()
