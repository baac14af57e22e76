#!/usr/bin/env python3
"""Print the checks of a verify.json as a Markdown table (used for docs/accuracy.md).

usage: /usr/bin/python3 harness/verify/checks_table.py out/verify_full/verify.json [PREFIX]
"""
import json
import sys


def fmt(v):
    if isinstance(v, list):
        return " .. ".join(fmt(x) for x in v)
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def main():
    j = json.load(open(sys.argv[1]))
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
