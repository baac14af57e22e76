"""Run by pvbatch (run_pvbatch.sh): fields.xmf of RUN_DIR in ParaView's "XDMF Reader",
"Xdmf3ReaderS" and "Xdmf3ReaderT"; at every time step the points, the node count and
every attribute must equal fields.h5 (h5py); the damage of the last step is rendered
to OUT_DIR/paraview_damage_<reader>.png, which must not be blank.

    pvbatch check_fields.py RUN_DIR OUT_DIR
"""
import os
import sys

import h5py
import numpy as np
from paraview import simple
from vtkmodules.util.numpy_support import vtk_to_numpy

run_dir, out_dir = sys.argv[1], sys.argv[2]
xmf = os.path.join(run_dir, "fields.xmf")
h5 = h5py.File(os.path.join(run_dir, "fields.h5"), "r")
n = int(h5.attrs["nx"]) * int(h5.attrs["ny"])
snapshots = sorted(k for k in h5 if k.startswith("snapshot_"))
times = [float(h5[k].attrs["time"]) for k in snapshots]
failures = []


def fail(what):
    failures.append(what)
    print("FAIL:", what)


def leaf(obj):
    """The dataset inside a reader's output (the XDMF readers may wrap it in blocks)."""
    while obj is not None and obj.IsA("vtkMultiBlockDataSet"):
        obj = obj.GetBlock(0)
    return obj


def open_reader(kind):
    if kind == "XDMFReader":
        return simple.XDMFReader(FileNames=[xmf])
    return getattr(simple, kind)(FileName=[xmf])


for kind in ("XDMFReader", "Xdmf3ReaderS", "Xdmf3ReaderT"):
    reader = open_reader(kind)
    reader.UpdatePipelineInformation()
    steps = list(reader.TimestepValues) if reader.TimestepValues else []
    if not np.allclose(steps, times, rtol=1e-12, atol=0):
        fail(f"{kind}: time steps {steps} != fields.h5 times {times}")
        continue
    for k, t in enumerate(steps):
        reader.UpdatePipeline(t)
        data = leaf(reader.GetClientSideObject().GetOutputDataObject(0))
        if data is None or data.GetNumberOfPoints() != n:
            fail(f"{kind} step {k}: {None if data is None else data.GetNumberOfPoints()} points, want {n}")
            continue
        points = vtk_to_numpy(data.GetPoints().GetData())
        if not np.array_equal(points, h5["coordinates"][()]):
            fail(f"{kind} step {k}: points differ from /coordinates")
        g = h5[snapshots[k]]
        want = {"phase": h5["phase"], "grain_id": h5["grain_id"], "initial_bonds": h5["initial_bonds"],
                "damage": g["damage"], "damage_fraction": g["damage_fraction"], "displacement": g["displacement"]}
        pd = data.GetPointData()
        for name, ds in want.items():
            arr = pd.GetArray(name)
            if arr is None:
                fail(f"{kind} step {k}: no point array {name}")
                continue
            got = vtk_to_numpy(arr)
            if got.shape != ds.shape or not np.array_equal(got, ds[()]):
                fail(f"{kind} step {k}: {name} {got.shape} differs from {ds.name} {ds.shape}")
    # The README's view: colour by damage at the last step.
    view = simple.CreateRenderView()
    view.ViewSize = [800, 800]
    view.ViewTime = steps[-1] if steps else 0
    display = simple.Show(reader, view)
    display.SetRepresentationType("Points")
    display.PointSize = 3
    simple.ColorBy(display, ("POINTS", "damage"))
    display.RescaleTransferFunctionToDataRange(True)
    simple.ResetCamera(view)
    png = os.path.join(out_dir, f"paraview_damage_{kind}.png")
    simple.SaveScreenshot(png, view, ImageResolution=[800, 800])
    from vtkmodules.vtkIOImage import vtkPNGReader

    r = vtkPNGReader()
    r.SetFileName(png)
    r.Update()
    img = vtk_to_numpy(r.GetOutput().GetPointData().GetScalars())
    if img.std() < 1.0:
        fail(f"{kind}: the rendered damage ({png}) is blank")
    simple.Delete(reader)
    print(f"{kind}: {len(steps)} steps read and compared; damage rendered to {png}")

if failures:
    print(f"{len(failures)} failures")
    sys.exit(1)
print("paraview_fields: the three XDMF readers read every step of fields.xmf as fields.h5 holds it")
