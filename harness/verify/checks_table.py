#!/usr/bin/env python3
"""Print the checks of a verify.json as a Markdown table (used for docs/accuracy.md).

usage: /usr/bin/python3 harness/verify/checks_table.py out/verify_full/verify.json [PREFIX]
       /usr/bin/python3 harness/verify/checks_table.py out/verify_full/verify.json --composite-sweep
         (the default-composite sweep of section 6: its reference line and table)
"""
import json
import sys


def fmt(v):
    if isinstance(v, list):
        return " .. ".join(fmt(x) for x in v)
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def composite_sweep(j):
    sc = j["series"]["snapback_composite"]
    r = sc["reference"]
    print(f"Reference: peak {r['peak']:.4f} sigma_m, d = {r['d']:.4f}, {r['passes']} kernel passes, {r['wall']:.1f} s.\n")
    print("| run | value | peak | d | peak/ref − 1 | d − d_ref | kernel passes | wall s |")
    print("|---|---|---|---|---|---|---|---|")
    for p in sc["points"]:
        print(f"| {p['param']} | {p['value']:g} | {p['peak']:.4f} | {p['d']:.4f} | {p['peak'] / r['peak'] - 1:+.3f} "
              f"| {p['d'] - r['d']:+.4f} | {p['kernel_passes']} | {p['wall']:.1f} |")


def main():
    j = json.load(open(sys.argv[1]))
    if len(sys.argv) > 2 and sys.argv[2] == "--composite-sweep":
        return composite_sweep(j)
    prefix = sys.argv[2] if len(sys.argv) > 2 else ""
    print("| check | measured | reference | tolerance | pass |")
    print("|---|---|---|---|---|")
    for c in j["checks"]:
        if not c["name"].startswith(prefix):
            continue
        print(f"| `{c['name']}` | {fmt(c['measured'])} | {fmt(c['reference'])} | {c['tolerance_kind']} {fmt(c['tolerance'])} "
              f"| {'yes' if c['pass'] else '**NO**'} |")


if __name__ == "__main__":
    main()
