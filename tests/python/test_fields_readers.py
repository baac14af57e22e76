#!/usr/bin/python3
"""fields.xmf + fields.h5 as the field's tools read them: meshio's XDMF
TimeSeriesReader on every snapshot against h5py, the XDMF's declared shapes and
number types against the HDF5 datasets (what ParaView's classic XDMF Reader goes
by), the units and the phase legend in the files, the 0-1 damage fraction, and SI
times and lengths against the nondimensional run of the same physics; on two small runs
and on the default scene's run.

    test_fields_readers.py PERIGRAIN_BIN WORK_DIR
"""
import os
import shutil
import sys
import xml.etree.ElementTree as ET

from common import SI, SMALL, check, require, run

require("numpy", "pandas", "h5py", "meshio")
import h5py  # noqa: E402
import meshio  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

NUMBER_TYPES = {("UChar", "1"): np.uint8, ("UInt", "2"): np.uint16, ("Int", "4"): np.int32,
                ("Int", "8"): np.int64, ("Float", "4"): np.float32, ("Float", "8"): np.float64}


def h5_item(f, text):
    name, path = text.strip().split(":")
    return f[path]


def check_xmf_declarations(d, f):
    """Every DataItem names an existing dataset with the declared shape and type, the
    topology one vertex per node, and the times are the snapshots' time attributes."""
    root = ET.parse(os.path.join(d, "fields.xmf")).getroot()
    n = f.attrs["nx"] * f.attrs["ny"]
    grids = root.findall("./Domain/Grid/Grid")
    check(len(grids) == sum(1 for k in f if k.startswith("snapshot_")), "one XDMF grid per snapshot")
    for k, g in enumerate(grids):
        topo = g.find("Topology")
        check(topo.get("TopologyType") == "Polyvertex" and int(topo.get("NumberOfElements")) == n,
              f"grid {k}: Polyvertex over the {n} nodes")
        check(float(g.find("Time").get("Value")) == f[f"snapshot_{k:04d}"].attrs["time"], f"grid {k}: time")
        for item in g.iter("DataItem"):
            ds = h5_item(f, item.text)
            dims = tuple(int(x) for x in item.get("Dimensions").split())
            check(dims == ds.shape, f"{item.text}: declared {dims}, stored {ds.shape}")
            want = NUMBER_TYPES[(item.get("NumberType"), item.get("Precision"))]
            check(ds.dtype == want, f"{item.text}: declared {want}, stored {ds.dtype}")
    info = {i.get("Name"): i.get("Value") for i in root.findall("./Domain/Information")}
    check(info["phase_legend"] == "0 = matrix, 1 = grain, 255 = void", "phase legend in the XDMF")
    check(info["length_units"] == f.attrs["length_units"] and info["time_units"] == f.attrs["time_units"],
          "the XDMF states the h5 file's units")


def check_units_and_legend(f):
    check(f.attrs["phase_legend"] == "0 = matrix, 1 = grain, 255 = void", "phase legend")
    ph = f["phase"]
    check((ph.attrs["matrix"], ph.attrs["grain"], ph.attrs["void"]) == (0, 1, 255), "phase codes")
    for name, obj in f.items():
        if isinstance(obj, h5py.Dataset):
            check("units" in obj.attrs and "description" in obj.attrs, f"/{name} has units and description")
        else:
            check("time_units" in obj.attrs, f"/{name} has time_units")
            for ds in obj.values():
                check("units" in ds.attrs and "description" in ds.attrs, f"{ds.name} has units and description")


def check_meshio(d, f):
    n = f.attrs["nx"] * f.attrs["ny"]
    with meshio.xdmf.TimeSeriesReader(os.path.join(d, "fields.xmf")) as r:
        points, cells = r.read_points_cells()
        check(np.array_equal(points, f["coordinates"][()]), "meshio points = /coordinates")
        check(len(cells) == 1 and cells[0].type == "vertex" and len(cells[0].data) == n, "one vertex cell per node")
        check(r.num_steps == sum(1 for k in f if k.startswith("snapshot_")), "meshio sees every snapshot")
        for k in range(r.num_steps):
            t, point_data, _ = r.read_data(k)
            g = f[f"snapshot_{k:04d}"]
            check(t == g.attrs["time"], f"snapshot {k}: meshio time")
            want = {"phase": f["phase"], "grain_id": f["grain_id"], "initial_bonds": f["initial_bonds"],
                    "damage": g["damage"], "damage_fraction": g["damage_fraction"], "displacement": g["displacement"]}
            check(set(point_data) == set(want), f"snapshot {k}: attributes {sorted(point_data)}")
            for name, ds in want.items():
                check(np.array_equal(point_data[name], ds[()]), f"snapshot {k}: meshio {name} = h5py {ds.name}")
            frac = g["damage_fraction"][()]
            bonds = f["initial_bonds"][()]
            expect = np.where(bonds > 0, g["damage"][()] / np.maximum(bonds, 1), 0.0).astype(np.float32)
            check(np.array_equal(frac, expect) and frac.min() >= 0 and frac.max() <= 1,
                  f"snapshot {k}: damage_fraction = damage / initial_bonds in [0, 1]")
    return r.num_steps


def check_history_times(d, f):
    """A snapshot's time is the history's time at its step: the same clock and unit."""
    h = pd.read_csv(os.path.join(d, "history.csv"), float_precision="round_trip")  # %.17g read back exactly
    for k in f:
        if not k.startswith("snapshot_"):
            continue
        g = f[k]
        rows = h[h["step"] == g.attrs["step"]]
        if len(rows):
            check(rows["time"].iloc[-1] == g.attrs["time"], f"{k}: history time {rows['time'].iloc[-1]} "
                                                            f"vs fields time {g.attrs['time']}")


def main():
    perigrain, work = sys.argv[1], sys.argv[2]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    nd, si, default = os.path.join(work, "nd"), os.path.join(work, "si"), os.path.join(work, "default")
    run(perigrain, nd, SMALL, ["--no-figures"])
    run(perigrain, si, SMALL + SI, ["--no-figures"])
    run(perigrain, default, [], ["--no-figures"])  # the embedded default scene, every snapshot
    for d in (nd, si, default):
        with h5py.File(os.path.join(d, "fields.h5"), "r") as f:
            check_units_and_legend(f)
            check_xmf_declarations(d, f)
            steps = check_meshio(d, f)
            check_history_times(d, f)
            check(steps >= 3, f"{d}: several snapshots ({steps})")
    with h5py.File(os.path.join(nd, "fields.h5"), "r") as a, h5py.File(os.path.join(si, "fields.h5"), "r") as b:
        check(a.attrs["length_units"] == "D" and b.attrs["length_units"] == "m", "length units")
        check(b.attrs["time_units"] == "s" and b.attrs["unit_system"] == "SI", "SI time units")
        check(np.array_equal(b["coordinates"][()], a["coordinates"][()] * 2.0**-10), "SI coordinates in metres")
        for k in (x for x in a if x.startswith("snapshot_")):
            check(b[k].attrs["time"] == a[k].attrs["time"] * 2.0**-20, f"{k}: SI time in seconds")
            check(np.array_equal(b[k]["displacement"][()], a[k]["displacement"][()] * 2.0**-10),
                  f"{k}: SI displacement in metres")
            check(np.array_equal(b[k]["damage"][()], a[k]["damage"][()]), f"{k}: same damage")
    print("fields readers: meshio and h5py agree on every snapshot of the small runs and the default run")
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
