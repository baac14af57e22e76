#!/usr/bin/python3
"""The charts of `perigrain verify` with matplotlib, from its verify.json.

    /usr/bin/python3 share/perigrain/verify/figures.py VERIFY_JSON [--out DIR] [--formats png,svg]

`perigrain verify` calls it after writing verify.json (every mode that draws charts);
it writes DIR/<chart>.png and .svg (DIR: the directory of VERIFY_JSON). The
accuracy-against-cost charts of `verify --pareto` (accuracy_pareto*.png) are drawn from
verify.json's series.pareto: log axes of error and cost, the Pareto front as a line, the
presets, the event solver and the default scene's slow snap-back run labelled. Every other
chart is drawn from verify.json's "plots" (every chart's series, labels and colours). Needs
matplotlib only; exit code 3 where it is missing (verify.json is complete without the charts).
"""
import argparse
import json
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "python"), os.path.join(HERE, "..", "..", "python")]

MISSING_MODULES = 3
# Errors below this are drawn at it (a log axis has no zero): 0.01%.
ERROR_FLOOR = 1e-4
ERROR_LABEL = "error: max(|peak / peak$_{ref}$ − 1|, |d − d$_{ref}$|)"
CANDIDATE_TONE, FRONT_TONE, PRESET_TONE, EVENT_TONE = "#7f9fbf", "#d62728", "#2ca02c", "#9467bd"
SLOW_TONE = "#8c564b"


def number(x):
    """JSON null (NaN written by nlohmann) and missing values as NaN."""
    return float("nan") if x is None else float(x)


def error_of(p):
    """The chart's error of a point: the larger of the peak and d errors, floored."""
    e_peak, e_d = number(p.get("peak_rel_err")), number(p.get("d_abs_err"))
    if math.isnan(e_peak) or math.isnan(e_d):
        return float("nan")
    return max(ERROR_FLOOR, e_peak, e_d)


def pareto_front(points, cost):
    """The candidates no cheaper-or-equal candidate beats, by increasing cost (the
    same rule as verify_command.cpp paretoFront and pareto_table.py front)."""
    pts = sorted((cost(p), error_of(p)) for p in points if not math.isnan(error_of(p)) and cost(p) > 0)
    best, front = float("inf"), []
    for c, e in pts:
        if e < best:
            best = e
            front.append((c, e))
    return front


def candidates(points):
    return [p for p in points if p.get("method") == "snapback" and not p.get("preset")]


def label_point(ax, x, y, text, colour, dy=10):
    ax.annotate(text, (x, y), xytext=(6, dy), textcoords="offset points", color=colour, fontsize=9,
                fontweight="bold", arrowprops=dict(arrowstyle="-", color=colour, lw=0.8))


def readable_log_ticks(axis, fmt, scale=1.0):
    """Labels at 1, 2 and 5 times each power of ten of a log axis (a decade or two of
    data otherwise shows one label or none)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: fmt.format(v * scale)))
    axis.set_minor_formatter(NullFormatter())


def draw_pareto(ax, points, cost_key, cost_label, title, event=None, slow=None, reference_cost=None):
    """Error against cost on log axes: the snap-back candidates, their Pareto front
    (a staircase: at each cost the lowest error reachable at that cost or less), the
    presets labelled; `event`: the event solver's point (scored against a snap-back
    reference); `slow`: a slow snap-back run that is not a candidate; `reference_cost`:
    the cost of the reference itself when it is the event solver (error zero: a
    vertical line)."""
    cost = lambda p: number(p.get(cost_key))
    cand = candidates(points)
    xs = [cost(p) for p in cand if not math.isnan(error_of(p))]
    ys = [error_of(p) for p in cand if not math.isnan(error_of(p))]
    ax.scatter(xs, ys, s=22, color=CANDIDATE_TONE, label="snap-back runs (rate × kappa × damping)", zorder=2)
    front = pareto_front(cand, cost)
    if front:
        fx, fy = zip(*front)
        ax.step(fx, fy, where="post", color=FRONT_TONE, lw=2, label="Pareto front", zorder=3)
        ax.scatter(fx, fy, s=30, color=FRONT_TONE, zorder=4)
    presets = [p for p in points if p.get("preset")]
    for i, p in enumerate(sorted(presets, key=cost)):
        e = error_of(p)
        if math.isnan(e):
            continue
        ax.scatter([cost(p)], [e], s=90, marker="D", facecolor="none", edgecolor=PRESET_TONE, lw=2, zorder=5,
                   label="presets (solver.accuracy)" if i == 0 else None)
        label_point(ax, cost(p), e, p["preset"], PRESET_TONE, dy=12 if i % 2 == 0 else -16)
    if event is not None and not math.isnan(error_of(event)) and cost(event) > 0:
        ax.scatter([cost(event)], [error_of(event)], s=140, marker="*", color=EVENT_TONE, zorder=5,
                   label="event solver (exact quasi-static)")
        label_point(ax, cost(event), error_of(event), "event solver", EVENT_TONE)
    if slow is not None and not math.isnan(error_of(slow)) and cost(slow) > 0:
        ax.scatter([cost(slow)], [error_of(slow)], s=80, marker="s", facecolor="none", edgecolor=SLOW_TONE, lw=2,
                   zorder=5, label="slow snap-back run (not a candidate)")
        label_point(ax, cost(slow), error_of(slow), "slow snap-back", SLOW_TONE, dy=-16)
    if reference_cost is not None and reference_cost > 0:
        ax.axvline(reference_cost, color=EVENT_TONE, lw=1.5, ls="--", zorder=1,
                   label="event solver: the reference (error 0)")
        ax.annotate("event solver (reference)", (reference_cost, 0.5), xycoords=("data", "axes fraction"),
                    xytext=(-4, 0), textcoords="offset points", rotation=90, ha="right", va="center",
                    color=EVENT_TONE, fontsize=9, fontweight="bold")
    ax.set_xscale("log")
    ax.set_yscale("log")
    readable_log_ticks(ax.xaxis, "{:g}")
    readable_log_ticks(ax.yaxis, "{:.3g}%", scale=100)
    ax.margins(0.12)  # room for the labels of the points at the edges
    ax.set_xlabel(cost_label)
    ax.set_ylabel(ERROR_LABEL + " (%)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="major", alpha=0.35)
    ax.grid(True, which="minor", alpha=0.12)
    ax.legend(fontsize=8, loc="upper right")


def event_point(pareto):
    """The event solver's point of part A (a candidate row, scored against A's slow
    snap-back reference), or None."""
    return next((p for p in pareto["small"]["points"] if p.get("method") == "event"), None)


def default_scene_reference_wall(pareto):
    """The wall seconds of part B's reference when it is the event solver, else None."""
    ref = pareto["default_scene"]["reference"]
    return number(ref.get("wall")) if ref.get("method") == "event" and ref.get("exit_code") == 0 else None


PASSES = "cost: kernel passes (force-and-damage passes over the sample; deterministic)"
WALL = "cost: wall seconds (one thread per run, two runs at a time, under load)"


def pareto_charts(pareto, plt):
    """accuracy_pareto.png (A), accuracy_pareto_default_scene.png (B), accuracy_pareto_wall.png
    (A and B against wall time) and accuracy_pareto_path.png: name -> (figure, dpi)."""
    a, b = pareto["small"]["points"], pareto["default_scene"]["points"]
    figs = {}
    fig, ax = plt.subplots(figsize=(7.5, 5.2), layout="constrained")
    draw_pareto(ax, a, "kernel_passes", PASSES,
                "A: default scene cut to 4 × 4 D (64 × 64 nodes) against a slow reference (rate 1e-6)\n"
                "(the event solver is left out: its cost is solves, not kernel passes; see the wall-time chart)")
    figs["accuracy_pareto"] = fig
    fig, ax = plt.subplots(figsize=(7.5, 5.2), layout="constrained")
    slow = pareto["default_scene"].get("slow_snapback")
    draw_pareto(ax, b, "kernel_passes", PASSES,
                "B: the default scene (8 × 8 D, 128 × 128 nodes) against the exact quasi-static event solver",
                slow=slow)
    figs["accuracy_pareto_default_scene"] = fig
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(13, 5.2), layout="constrained")
    draw_pareto(ax_a, a, "wall", WALL, "A: 4 × 4 D (64 × 64 nodes)", event=event_point(pareto))
    draw_pareto(ax_b, b, "wall", WALL, "B: the default scene (128 × 128 nodes), against the event solver",
                slow=slow, reference_cost=default_scene_reference_wall(pareto))
    fig.suptitle("Accuracy against wall time (under load on a shared machine: identical runs differ by up to ~3×)",
                 fontsize=11)
    figs["accuracy_pareto_wall"] = fig
    fig, ax = plt.subplots(figsize=(7.5, 5.2), layout="constrained")
    for pts, name, tone in ((a, "A: 4 × 4 D runs", CANDIDATE_TONE), (b, "B: default-scene runs", "#ff7f0e")):
        rows = [(number(p["kernel_passes"]), number(p.get("path_dist_dx"))) for p in pts
                if p.get("method") == "snapback" and not math.isnan(number(p.get("path_dist_dx")))]
        if rows:
            ax.scatter(*zip(*rows), s=22, color=tone, label=name)
    for p in b:
        if p.get("preset") and not math.isnan(number(p.get("path_dist_dx"))):
            ax.scatter([p["kernel_passes"]], [p["path_dist_dx"]], s=90, marker="D", facecolor="none",
                       edgecolor=PRESET_TONE, lw=2, zorder=5)
            label_point(ax, p["kernel_passes"], p["path_dist_dx"], p["preset"], PRESET_TONE)
    ax.set_xscale("log")
    ax.set_xlabel(PASSES)
    ax.set_ylabel("crack-path distance to the reference's (mean |y$_c$ − y$_{c,ref}$|, dx)")
    ax.set_title("Crack-path distance to the reference's path (A: slow snap-back; B: event solver; presets on B)",
                 fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=8)
    figs["accuracy_pareto_path"] = fig
    return figs


def generic_chart(plot, plt):
    """One chart of verify.json's "plots": its series, labels and colours with matplotlib."""
    fig, ax = plt.subplots(figsize=(7.5, 5), layout="constrained")
    for s in plot["series"]:
        x = [number(v) for v in s["x"]]
        y = [number(v) for v in s["y"]]
        ax.plot(x, y, color=s["color"], marker="o" if s["markers"] else None, markersize=4,
                linestyle="-" if s["line"] else "none", label=s["label"] or None)
    ax.set_title(plot["title"], fontsize=10)
    ax.set_xlabel(plot["x_label"])
    ax.set_ylabel(plot["y_label"])
    ax.grid(True, alpha=0.3)
    if any(s["label"] for s in plot["series"]):
        ax.legend(fontsize=8)
    return fig


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("verify_json")
    ap.add_argument("--out", help="directory of the charts (default: that of VERIFY_JSON)")
    ap.add_argument("--formats", default="png,svg", help="comma-separated: png, svg, pdf")
    a = ap.parse_args()
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from perigrain.figures import save_figure
    except ImportError as e:
        print(f"verify figures: {e.name} is missing (Debian: apt install python3-matplotlib)", file=sys.stderr)
        return MISSING_MODULES
    with open(a.verify_json) as f:
        j = json.load(f)
    out = a.out or os.path.dirname(os.path.abspath(a.verify_json))
    os.makedirs(out, exist_ok=True)
    formats = [f for f in a.formats.split(",") if f]
    figs = {}
    pareto = j.get("series", {}).get("pareto")
    if pareto:
        figs.update(pareto_charts(pareto, plt))
    for plot in j.get("plots", []):
        base = os.path.splitext(plot["file"])[0]
        if base not in figs:
            figs[base] = generic_chart(plot, plt)
    if not figs:
        print(f"verify figures: {a.verify_json} holds no charts (neither series.pareto nor plots)", file=sys.stderr)
        return 1
    for base, fig in figs.items():
        save_figure(fig, os.path.join(out, base), formats, dpi=150)
        plt.close(fig)
    return 0


if __name__ == "__main__":
    sys.exit(main())
