#!/usr/bin/python3
"""The figures of one run: crack.png/.svg and stress_strain.png/.svg in RUN_DIR.

    /usr/bin/python3 share/perigrain/run/figures.py RUN_DIR [--formats png,svg] [--snapshot K]

`perigrain run` calls it at the end of a run (unless --no-figures). Reads history.csv,
summary.json, scene.resolved.toml and fields.h5 through the perigrain Python package
(share/perigrain/python, or the repository's python/). Exit code 3: numpy, pandas,
h5py or matplotlib is missing (the data files are complete without the figures); 5: a
figure could not be written (the last line says which, with its errno).
"""
import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
# Installed: share/perigrain/run/ beside share/perigrain/python/; in the repository:
# harness/run/ two levels below python/.
sys.path[:0] = [os.path.join(HERE, "..", "python"), os.path.join(HERE, "..", "..", "python")]

MISSING_MODULES = 3
WRITE_FAILED = 5


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--formats", default="png,svg", help="comma-separated: png, svg, pdf")
    ap.add_argument("--snapshot", type=int, default=-1, help="snapshot of the crack map (default: the final state)")
    a = ap.parse_args()
    try:
        import matplotlib  # noqa: F401
        import h5py  # noqa: F401
        import pandas  # noqa: F401

        import perigrain
        from perigrain import figures
    except ImportError as e:
        print(f"figures: {e.name} is missing (Debian: apt install python3-matplotlib python3-h5py python3-pandas)",
              file=sys.stderr)
        return MISSING_MODULES
    formats = [f for f in a.formats.split(",") if f]
    run = perigrain.load_run(a.run_dir)
    written = []
    try:
        if run.fields is not None and len(run.fields) > 0:
            fig, dpi = figures.crack_map_figure(run, a.snapshot)
            written += figures.save_figure(fig, os.path.join(a.run_dir, "crack"), formats, dpi)
        if run.history is not None and len(run.history) > 0:
            fig, dpi = figures.stress_strain_figure(run)
            written += figures.save_figure(fig, os.path.join(a.run_dir, "stress_strain"), formats, dpi)
    except OSError as e:
        # perigrain run reads this line (harness/io/process.cpp) and reports the file.
        print(f"figures: cannot write '{e.filename}' (errno {e.errno}): {e.strerror}", file=sys.stderr)
        return WRITE_FAILED
    if not written:
        print(f"figures: {a.run_dir} holds neither fields.h5 nor history.csv", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
