#!/usr/bin/python3
"""Markdown tables of `perigrain verify --pareto` (docs/accuracy.md section 7).

Usage: /usr/bin/python3 harness/verify/pareto_table.py out/pareto/verify.json
Prints: the presets, the default-scene candidates, the 4x4 D sweep (sorted by
kernel passes, front points marked), and the checks.
"""
import json
import math
import sys


def pct(x):
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:+.1f}%"


def num(x, fmt="{:.3f}"):
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)


def signed_peak(p, ref):
    return p["peak"] / ref["peak"] - 1 if ref["peak"] else float("nan")


def front(points):
    """Indices on the Pareto front: no cheaper-or-equal point has a smaller error."""
    pts = [(p["kernel_passes"], max(p["peak_rel_err"] or 0, p["d_abs_err"] or 0), i)
           for i, p in enumerate(points) if p["method"] == "snapback" and not p["preset"]
           and p["peak_rel_err"] is not None]
    pts.sort()
    best, out = float("inf"), set()
    for c, e, i in pts:
        if e < best:
            best = e
            out.add(i)
    return out


def table(points, ref, mark_front):
    on = front(points) if mark_front else set()
    rows = sorted(range(len(points)), key=lambda i: points[i]["kernel_passes"])
    print("| run | rate | kappa_fraction | damping | peak / sigma_m | peak − ref | d | d − d_ref "
          "| crack path (dx) | kernel passes | wall s | front |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for i in rows:
        p = points[i]
        name = p["preset"] and f"**preset {p['preset']}**" or (
            "event solver" if p["method"] == "event" else "sweep")
        rate = "—" if p["method"] == "event" else f"{p['strain_rate']:g}"
        kap = "—" if p["method"] == "event" else f"{p['kappa_fraction']:g}"
        damp = "—" if p["method"] == "event" else f"{p['damping']:g}"
        print(f"| {name} | {rate} | {kap} | {damp} | {p['peak']:.4f} | {pct(signed_peak(p, ref))} "
              f"| {p['d']:.3f} | {p['d'] - ref['d']:+.3f} | {num(p['path_dist_dx'], '{:.1f}')} "
              f"| {p['kernel_passes']} | {p['wall']:.1f} | {'yes' if i in on else ''} |")
    print()


def check_cell(x):
    """A check's measured value or reference: a number, a [low, high] range, or
    n/a (JSON null: NaN, e.g. no candidate within a preset's tolerance)."""
    if isinstance(x, list):
        return " .. ".join(check_cell(v) for v in x)
    return "n/a" if x is None else f"{x:g}"


def main():
    j = json.load(open(sys.argv[1]))
    s = j["series"]["pareto"]
    ref_a, ref_b = s["small"]["reference"], s["default_scene"]["reference"]
    print("### Presets (default scene, 8 x 8 D)\n")
    print("| preset | strain_rate | kappa_fraction | damping | tolerance peak / d | peak − ref | d − d_ref "
          "| crack path (dx) | kernel passes | wall s | cheapest candidate within the tolerance |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    pts_b = {p["preset"]: p for p in s["default_scene"]["points"] if p["preset"]}
    for p in s["presets"]:
        q = pts_b[p["name"]]
        print(f"| {p['name']} | {p['strain_rate']:g} | {p['kappa_fraction']:g} | {p['damping']:g} "
              f"| {100 * p['peak_tolerance']:g}% / {p['d_tolerance']:g} | {pct(signed_peak(q, ref_b))} "
              f"| {q['d'] - ref_b['d']:+.3f} | {num(p['path_dist_dx'], '{:.1f}')} | {p['kernel_passes']} "
              f"| {p['wall']:.1f} | {p['cheapest_within_tolerance']} ({num(p['cheapest_passes'], '{:.0f}')}) |")
    print()
    print(f"Default-scene reference ({' '.join(ref_b['sets'][1:])}): peak {ref_b['peak']:.4f}, "
          f"d {ref_b['d']:.3f}, {ref_b['kernel_passes']} kernel passes, {ref_b['wall']:.0f} s.\n")
    print("### Default scene (8 x 8 D, 128 x 128): candidates\n")
    table(s["default_scene"]["points"], ref_b, True)
    print(f"4 x 4 D reference ({' '.join(ref_a['sets'][4:])}): peak {ref_a['peak']:.4f}, d {ref_a['d']:.3f}, "
          f"{ref_a['kernel_passes']} kernel passes, {ref_a['wall']:.0f} s.\n")
    print("### 4 x 4 D sweep (64 x 64)\n")
    table(s["small"]["points"], ref_a, True)
    ev = s.get("default_scene_event")
    if ev:
        r = ev["run"]
        print(f"### Crack paths on the default scene against the event solver's\n\n"
              f"Event solver (exact quasi-static): peak {r['peak']:.4f}, d {r['d']:.3f}, {r['wall']:.0f} s.\n")
        print("| run | rate | damping | to the event solver's path (dx) | to the slow snap-back reference's (dx) |")
        print("|---|---|---|---|---|")
        for p in sorted(ev["paths"], key=lambda p: (p["damping"], p["path_dist_event_dx"] or 0)):
            print(f"| {p['label'] or p['name']} | {p['strain_rate']:g} | {p['damping']:g} "
                  f"| {num(p['path_dist_event_dx'], '{:.1f}')} | {num(p['path_dist_reference_dx'], '{:.1f}')} |")
        print()
    print("### Checks\n")
    print("| check | measured | reference | tolerance | pass |")
    print("|---|---|---|---|---|")
    for c in j["checks"]:
        print(f"| `{c['name']}` | {check_cell(c['measured'])} | {check_cell(c['reference'])} "
              f"| {c['tolerance_kind']} {check_cell(c['tolerance'])} | {'yes' if c['pass'] else '**NO**'} |")


if __name__ == "__main__":
    main()
