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


def table(points, ref, mark_front, extra=()):
    """One row per point, by kernel passes; `extra`: (name, point) rows that are not
    candidates (neither on the front nor among the sweep)."""
    on = front(points) if mark_front else set()
    rows = [(p["kernel_passes"], i, None, p) for i, p in enumerate(points)]
    rows += [(p["kernel_passes"], -1, name, p) for name, p in extra]
    print("| run | rate | kappa_fraction | damping | peak / sigma_m | peak − ref | d | d − d_ref "
          "| crack path (dx) | kernel passes | wall s | front |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for _, i, name, p in sorted(rows, key=lambda r: (r[0], r[1])):
        name = name or p["preset"] and f"**preset {p['preset']}**" or (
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
    slow = s["default_scene"].get("slow_snapback")
    print("### Presets (default scene, 8 x 8 D, against the event solver)\n")
    print("| preset | strain_rate | kappa_fraction | damping | equilibrium_tolerance | tolerance peak / d "
          "| peak − ref | d − d_ref | crack path (dx) | kernel passes | wall s "
          "| cheapest point within the tolerance |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    pts_b = {p["preset"]: p for p in s["default_scene"]["points"] if p["preset"]}
    for p in s["presets"]:
        q = pts_b[p["name"]]
        print(f"| {p['name']} | {p['strain_rate']:g} | {p['kappa_fraction']:g} | {p['damping']:g} "
              f"| {num(p.get('equilibrium_tolerance'), '{:g}')} "
              f"| {100 * p['peak_tolerance']:g}% / {p['d_tolerance']:g} | {pct(signed_peak(q, ref_b))} "
              f"| {q['d'] - ref_b['d']:+.3f} | {num(p['path_dist_dx'], '{:.1f}')} | {p['kernel_passes']} "
              f"| {p['wall']:.1f} | {p['cheapest_within_tolerance'] or 'none'} "
              f"({num(p['cheapest_passes'], '{:.0f}')}) |")
    print()
    print(f"Default-scene reference ({' '.join(ref_b['sets'][1:])}): peak {ref_b['peak']:.4f}, "
          f"d {ref_b['d']:.3f}, {ref_b['wall']:.0f} s.\n")
    if slow:
        print(f"Slow snap-back run of the default scene (rate {slow['strain_rate']:g}, kappa_fraction "
              f"{slow['kappa_fraction']:g}, damping {slow['damping']:g}; not a candidate): peak {slow['peak']:.4f} "
              f"({pct(signed_peak(slow, ref_b))}), d {slow['d']:.3f} ({slow['d'] - ref_b['d']:+.3f}), "
              f"{slow['kernel_passes']} kernel passes, {slow['wall']:.0f} s.\n")
    print("### Default scene (8 x 8 D, 128 x 128): candidates against the event solver\n")
    table(s["default_scene"]["points"], ref_b, True, [("slow snap-back", slow)] if slow else [])
    print(f"4 x 4 D reference ({' '.join(ref_a['sets'][4:])}): peak {ref_a['peak']:.4f}, d {ref_a['d']:.3f}, "
          f"{ref_a['kernel_passes']} kernel passes, {ref_a['wall']:.0f} s.\n")
    print("### 4 x 4 D sweep (64 x 64)\n")
    table(s["small"]["points"], ref_a, True)
    paths = s.get("default_scene_paths")
    if paths:
        print("### Crack paths on the default scene\n")
        print("| run | rate | damping | to the event solver's path (dx) | to the slow snap-back run's (dx) |")
        print("|---|---|---|---|---|")
        for p in sorted(paths, key=lambda p: (p["damping"], p["path_dist_event_dx"] or 0)):
            print(f"| {p['label'] or p['name']} | {p['strain_rate']:g} | {p['damping']:g} "
                  f"| {num(p['path_dist_event_dx'], '{:.1f}')} | {num(p['path_dist_slow_snapback_dx'], '{:.1f}')} |")
        print()
    print("### Checks\n")
    print("| check | measured | reference | tolerance | pass |")
    print("|---|---|---|---|---|")
    for c in j["checks"]:
        print(f"| `{c['name']}` | {check_cell(c['measured'])} | {check_cell(c['reference'])} "
              f"| {c['tolerance_kind']} {check_cell(c['tolerance'])} | {'yes' if c['pass'] else '**NO**'} |")


if __name__ == "__main__":
    main()
