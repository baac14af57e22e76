"""fields.h5 (written by `perigrain run`) as numpy arrays, snapshot by snapshot.

Grid arrays are shaped (ny, nx): row iy = 0 is the bottom row of nodes, node (ix, iy)
sits at ((ix + 0.5) dx, (iy + 0.5) dx) and is node index iy * nx + ix of the file's
N-long datasets. Lengths and times are in the units the file states (`units`).
"""
from dataclasses import dataclass

import numpy as np

PHASE_MATRIX, PHASE_GRAIN, PHASE_VOID = 0, 1, 255


@dataclass
class Snapshot:
    index: int
    step: int
    time: float           # in fields.units["time"]
    strain: float
    damage: np.ndarray            # (ny, nx) uint16: n(x), broken bonds of the node
    damage_fraction: np.ndarray   # (ny, nx) float32: broken / initial bonds, 0..1
    displacement: np.ndarray      # (ny, nx, 2): ux, uy in fields.units["length"]


class Fields:
    """The static fields of a run and access to its snapshots (opened lazily)."""

    def __init__(self, path):
        import h5py

        self.path = str(path)
        with h5py.File(self.path, "r", locking=False) as f:
            a = f.attrs
            self.nx, self.ny, self.dx = int(a["nx"]), int(a["ny"]), float(a["dx"])
            self.units = {"system": _text(a.get("unit_system", "nondimensional")),
                          "length": _text(a.get("length_units", "D")),
                          "time": _text(a.get("time_units", ""))}
            self.phase_legend = _text(a.get("phase_legend", "0 = matrix, 1 = grain, 255 = void"))
            self.phase = self.grid(f["phase"][()])
            self.grain_id = self.grid(f["grain_id"][()])
            self.initial_bonds = self.grid(f["initial_bonds"][()]) if "initial_bonds" in f else None
            self.snapshot_count = 0
            while f"snapshot_{self.snapshot_count:04d}" in f:
                self.snapshot_count += 1

    def grid(self, values):
        """An N-long (or N x k) node array as (ny, nx[, k])."""
        v = np.asarray(values)
        return v.reshape((self.ny, self.nx) + v.shape[1:])

    @property
    def x(self):
        return (np.arange(self.nx) + 0.5) * self.dx

    @property
    def y(self):
        return (np.arange(self.ny) + 0.5) * self.dx

    @property
    def extent(self):
        """(left, right, bottom, top) of the node cells, for matplotlib's imshow."""
        return (0.0, self.nx * self.dx, 0.0, self.ny * self.dx)

    @property
    def neighbours(self):
        """Bonds of an interior node (28 at m = 3): the most any node has."""
        return int(self.initial_bonds.max()) if self.initial_bonds is not None else None

    def __len__(self):
        return self.snapshot_count

    def snapshot(self, k=-1):
        import h5py

        if k < 0:
            k += self.snapshot_count
        if not 0 <= k < self.snapshot_count:
            raise IndexError(f"{self.path}: no snapshot {k} (it holds {self.snapshot_count})")
        with h5py.File(self.path, "r", locking=False) as f:
            g = f[f"snapshot_{k:04d}"]
            disp = g["displacement"][()][:, :2]
            frac = g["damage_fraction"][()] if "damage_fraction" in g else None
            return Snapshot(k, int(g.attrs["step"]), float(g.attrs["time"]), float(g.attrs["strain"]),
                            self.grid(g["damage"][()]), None if frac is None else self.grid(frac), self.grid(disp))

    def snapshots(self):
        return [self.snapshot(k) for k in range(self.snapshot_count)]


def open_fields(path):
    return Fields(path)


def _text(v):
    return v.decode() if isinstance(v, bytes) else str(v)
