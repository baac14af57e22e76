"""One run's output directory (`perigrain run --out DIR`)."""
import json
import math
import os
import tomllib

import pandas as pd

from .fields import Fields


class Run:
    """history (DataFrame), summary (dict), scene (dict), fields (Fields or None),
    broken_bonds (DataFrame or None) of the run in `dir`."""

    def __init__(self, dir):
        self.dir = os.fspath(dir)
        self.summary = _json(self.path("summary.json"))
        # round_trip: the %.17g numbers read back as the doubles written.
        hist = self.path("history.csv")
        self.history = pd.read_csv(hist, float_precision="round_trip") if os.path.exists(hist) else None
        self.scene = _toml(self.path("scene.resolved.toml"))
        h5 = self.path("fields.h5")
        if not os.path.exists(h5) and os.path.exists(self.path("fields.h5.partial")):
            h5 = self.path("fields.h5.partial")  # a run still going, or killed
        self.fields = Fields(h5) if os.path.exists(h5) else None
        bb = self.path("broken_bonds.csv")
        self.broken_bonds = pd.read_csv(bb) if os.path.exists(bb) else None

    def path(self, name):
        return os.path.join(self.dir, name)

    @property
    def units(self):
        """'SI' or 'nondimensional' (summary.json, else the scene)."""
        if self.summary:
            return self.summary.get("units", "nondimensional")
        return (self.scene or {}).get("units", {}).get("system", "nondimensional")

    @property
    def notch(self):
        """(length, y) of the notch in the fields' length units, or None."""
        s = (self.scene or {}).get("sample", {})
        length = s.get("notch_length", 0.0)
        if not self.fields or not length:
            return None
        # Between two node rows at mid-height, as harness/sample/sample.cpp places it.
        return length * self.length_scale, math.floor(0.5 * self.fields.ny + 0.5) * self.fields.dx

    @property
    def length_scale(self):
        """Scene lengths (mean diameters D) in the fields' length unit: D in metres for SI."""
        if self.units == "SI":
            return float((self.scene or {}).get("units", {}).get("mean_diameter", 1.0))
        return 1.0

    def snapshot(self, k=-1):
        if self.fields is None:
            raise FileNotFoundError(f"{self.dir}: no fields.h5")
        return self.fields.snapshot(k)

    def __repr__(self):
        s = self.summary or {}
        return (f"Run({self.dir!r}: {s.get('nodes', '?')} nodes, "
                f"{'full failure' if s.get('full_failure') else s.get('stop_reason', 'no summary')})")


def load_run(dir):
    return Run(dir)


def _json(path):
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def _toml(path):
    if not os.path.exists(path):
        return None
    with open(path, "rb") as f:
        return tomllib.load(f)
