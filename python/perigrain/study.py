"""A study directory (`perigrain study --out DIR`)."""
import os

import pandas as pd

from .run import Run


class Study:
    """manifest, runs and aggregate (DataFrames; runs/aggregate None before `--aggregate`)
    and each run by its id: study.run("phi0.5_psi0.25_s1")."""

    def __init__(self, dir):
        self.dir = os.fspath(dir)
        manifest = os.path.join(self.dir, "manifest.csv")
        if not os.path.exists(manifest):
            raise FileNotFoundError(f"{self.dir}: no manifest.csv (not a study directory)")
        self.manifest = pd.read_csv(manifest)
        self.runs = _csv(os.path.join(self.dir, "runs.csv"))
        self.aggregate = _csv(os.path.join(self.dir, "aggregate.csv"))

    @property
    def ids(self):
        return list(self.manifest["id"])

    def run(self, id):
        return Run(os.path.join(self.dir, "runs", id))

    def finished(self):
        """Ids of the runs with a summary.json."""
        return [i for i in self.ids if os.path.exists(os.path.join(self.dir, "runs", i, "summary.json"))]

    def __repr__(self):
        return f"Study({self.dir!r}: {len(self.manifest)} runs, {len(self.finished())} finished)"


def load_study(dir):
    return Study(dir)


def _csv(path):
    return pd.read_csv(path) if os.path.exists(path) else None
