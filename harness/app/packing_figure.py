#!/usr/bin/python3
"""The picture of a packing from `perigrain pack`, with matplotlib.

    /usr/bin/python3 share/perigrain/pack/packing_figure.py PACKING.csv OUT.png [--formats png,svg]

`perigrain pack --png OUT.png` calls it after writing the packing: OUT.png and, beside it,
OUT.svg (the other formats of --formats). The disks in their walled box, coloured by
radius, with N, the box and phi0 in the title. Needs matplotlib and numpy; exit code 3
where one is missing (the packing file is complete without the picture).
"""
import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "python"), os.path.join(HERE, "..", "..", "python")]

MISSING_MODULES = 3


def read_packing(path):
    """(header: dict of the '# key = value' lines, disks: list of (x, y, r))."""
    header, disks, columns = {}, [], None
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            if line.startswith("#"):
                key, sep, value = line[1:].partition("=")
                if sep:
                    header[key.strip()] = value.strip()
                continue
            if columns is None:
                columns = line.split(",")
                continue
            row = dict(zip(columns, line.split(",")))
            disks.append((float(row["x"]), float(row["y"]), float(row["r"])))
    return header, disks


def packing_figure(header, disks):
    from matplotlib.collections import PatchCollection
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    w, h = float(header["box_width"]), float(header["box_height"])
    fig = Figure(figsize=(6.4 * min(2.0, max(0.5, w / h)) + 1.2, 6.4), layout="constrained")
    ax = fig.add_subplot()
    ax.add_patch(Rectangle((0, 0), w, h, facecolor="#cdcdcd", edgecolor="black", lw=1.2, zorder=0))
    circles = PatchCollection([Circle((x, y), r) for x, y, r in disks], cmap="viridis", edgecolor="none", zorder=1)
    circles.set_array([r for _, _, r in disks])
    ax.add_collection(circles)
    fig.colorbar(circles, ax=ax, shrink=0.8, label="disk radius (mean diameter = 1)")
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mean diameters)")
    ax.set_ylabel("y (mean diameters)")
    phi = sum(3.141592653589793 * r * r for _, _, r in disks) / (w * h)
    ax.set_title(f"N = {len(disks)}, box {w:.2f} × {h:.2f}, phi0 = {phi:.3f} (seed {header.get('seed', '?')})",
                 fontsize=10)
    return fig


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("packing")
    ap.add_argument("png")
    ap.add_argument("--formats", default="png,svg", help="comma-separated: png, svg, pdf")
    a = ap.parse_args()
    try:
        import matplotlib  # noqa: F401
        import numpy  # noqa: F401

        from perigrain.figures import save_figure
    except ImportError as e:
        print(f"packing figure: {e.name} is missing (Debian: apt install python3-matplotlib)", file=sys.stderr)
        return MISSING_MODULES
    header, disks = read_packing(a.packing)
    base = a.png[:-4] if a.png.lower().endswith(".png") else a.png
    save_figure(packing_figure(header, disks), base, [f for f in a.formats.split(",") if f], dpi=150)
    return 0


if __name__ == "__main__":
    sys.exit(main())
