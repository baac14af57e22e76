"""Read PeriGrain's outputs from Python.

    import perigrain
    run = perigrain.load_run("out/default")
    run.history            # pandas DataFrame of history.csv
    run.summary            # dict of summary.json
    run.fields.snapshot(-1).damage   # n(x) of the final state, an (ny, nx) array
    study = perigrain.load_study("out/study_smoke")

Pure Python (numpy, pandas, h5py; matplotlib for perigrain.figures only). Installed
with the binary under <prefix>/share/perigrain/python (PYTHONPATH), or from the
repository's python/ directory.
"""
from .fields import Fields, Snapshot, open_fields
from .run import Run, load_run
from .study import Study, load_study

__all__ = ["Fields", "Snapshot", "open_fields", "Run", "load_run", "Study", "load_study"]
__version__ = "0.1.0"
