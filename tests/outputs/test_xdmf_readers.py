"""A run's fields.xdmf as ParaView and VTK read it (docs/running.md, "Looking at the fields in ParaView").

The file is checked in the readers a user opens it with — ParaView's own Xdmf3ReaderS and
Xdmf3ReaderT (through Debian's ``pvpython``) and VTK's ``vtkXdmfReader`` (ParaView's "XDMF Reader",
from the VTK wheel pyvista brings) — at every time step, against what the run wrote and against
the plates' motion: the deformed points are the reference positions plus the run's displacement,
the nodes the top plate holds have moved with it, every field is there with one value per node or
cell, and the time values are the output times of the frames.
"""
from __future__ import annotations

import json
import shutil
import subprocess

import h5py
import numpy as np
import pytest

from dolfdens.outputs import run_folder

#: VTK's cell type of the 6-node triangle.
VTK_QUADRATIC_TRIANGLE = 22
#: The fields every frame carries: name → (centre, components).
FIELDS = {"displacement": ("point", 3), "horizontal displacement": ("point", 1),
          "von Mises stress (MPa, in-plane)": ("cell", 1), "LE": ("cell", 9), "tracheid": ("cell", 1)}


def written_frames(run):
    """(times, reference positions, displacements per frame, cells, tracheid per cell) from fields.h5."""
    with h5py.File(run_folder.RunFolder(run).fields_data, "r") as h5:
        names = sorted(k for k in h5 if k.startswith("frame"))
        times = np.array([float(h5[n].attrs["time"]) for n in names])
        displacement = [h5[n]["displacement"][()] for n in names]
        strain = [h5[n]["LE"][()] for n in names]
        return times, h5["reference"][()], displacement, strain, len(h5["topology"]), h5["cells/tracheid"][()]


def check_frames(run, times_read, points, arrays, cell_types):
    """The checks common to every reader; ``points[k]`` (nodes, 3), ``arrays[k][name]``."""
    times, reference, displacement, strain, n_cells, tracheid = written_frames(run)
    history = run_folder.run_history(run)
    # the readers give the frames' times; a frame is written at the end of an output step, whose
    # history row holds the state at the start of its last increment
    np.testing.assert_allclose(times_read, times, rtol=1e-12, atol=0)
    assert len(times) == 6  # the initial state and the 5 field frames
    increment = np.max(history["time_increment_s"])
    assert all(np.min(np.abs(history["time_s"] - t)) <= 1.001 * increment for t in times)
    n_nodes = len(reference)
    top = reference[:, 1] > reference[:, 1].max() - 1e-6
    for k, time in enumerate(times):
        assert points[k].shape == (n_nodes, 3)
        np.testing.assert_allclose(points[k][:, :2], reference + displacement[k][:, :2], rtol=0, atol=1e-9)
        np.testing.assert_allclose(arrays[k]["displacement"], displacement[k], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(cell_types[k], VTK_QUADRATIC_TRIANGLE)
        assert len(cell_types[k]) == n_cells
        for name, (centre, components) in FIELDS.items():
            values = np.asarray(arrays[k][name])
            assert values.shape[0] == (n_nodes if centre == "point" else n_cells), name
            assert (values.size // values.shape[0]) == components, name
        np.testing.assert_array_equal(np.asarray(arrays[k]["tracheid"]).ravel(), tracheid)
        # the strain tensor in its components' places: LE12 = LE21, the radial LE22 where a reader
        # puts yy (a symmetric Tensor6 swapped them in one of ParaView's readers)
        np.testing.assert_array_equal(np.asarray(arrays[k]["LE"]).reshape(-1, 3, 3), strain[k].reshape(-1, 3, 3))
        # independent of the writer: the nodes on the top face move down with the top plate (they
        # touch it from the first step; within the plate's penetration tolerance, 1 % of the gap)
        travel = np.interp(time, history["time_s"], history["plate_gap_um"])
        initial_gap = history["plate_gap_um"][0]
        top_y = points[k][top, 1]
        assert np.all(np.abs(top_y - (reference[top, 1] - (initial_gap - travel) / 2)) < 0.01 * initial_gap + 1e-9)
    # the last frame has been compressed: 4 % of the height, and the walls' mean strain, as the
    # reader hands out its yy component, is radial compression
    assert np.mean(np.asarray(arrays[-1]["LE"]).reshape(-1, 3, 3)[:, 1, 1]) < 0
    assert points[-1][:, 1].max() - points[-1][:, 1].min() < 0.97 * (reference[:, 1].max() - reference[:, 1].min())


def test_vtk_xdmf_reader_reads_every_frame(short_p1_run):
    vtk_xdmf = pytest.importorskip("vtkmodules.vtkIOXdmf2", reason="VTK (the wheel pyvista brings) is not installed")
    from vtkmodules.util.numpy_support import vtk_to_numpy

    reader = vtk_xdmf.vtkXdmfReader()
    reader.SetFileName(str(run_folder.RunFolder(short_p1_run).fields))
    reader.UpdateInformation()
    info = reader.GetOutputInformation(0)
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as pipeline

    times = np.array(info.Get(pipeline.TIME_STEPS()))
    points, arrays, cell_types = [], [], []
    for time in times:
        reader.UpdateTimeStep(time)
        data = reader.GetOutputDataObject(0)
        if data.IsA("vtkMultiBlockDataSet"):
            data = data.GetBlock(0)
        # copies: the reader reuses its output's memory for the next time step
        points.append(np.array(vtk_to_numpy(data.GetPoints().GetData())))
        frame = {}
        for collection in (data.GetPointData(), data.GetCellData()):
            for index in range(collection.GetNumberOfArrays()):
                frame[collection.GetArrayName(index)] = np.array(vtk_to_numpy(collection.GetArray(index)))
        arrays.append(frame)
        cell_types.append(np.array([data.GetCellType(c) for c in range(data.GetNumberOfCells())]))
    check_frames(short_p1_run, times, points, arrays, cell_types)


@pytest.mark.parametrize("reader", ["Xdmf3ReaderS", "Xdmf3ReaderT"])
def test_paraview_reads_every_frame(short_p1_run, tmp_path, repo_root, reader):
    pvpython = shutil.which("pvpython")
    if pvpython is None:
        pytest.skip("ParaView's pvpython is not installed (tools/setup.sh --test installs Debian's paraview)")
    out = tmp_path / f"{reader}.npz"
    result = subprocess.run([pvpython, str(repo_root / "tests" / "outputs" / "paraview_read.py"),
                             str(run_folder.RunFolder(short_p1_run).fields), str(out), reader],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    data = np.load(out)
    times = data["times"]
    assert report["times"] == len(times)
    points = [data[f"points_{k}"] for k in range(len(times))]
    arrays = [{name: data[f"{kind}:{name}:{k}"] for kind in ("point", "cell") for name in report["names"][kind]}
              for k in range(len(times))]
    cell_types = [data[f"cell_types_{k}"] for k in range(len(times))]
    check_frames(short_p1_run, times, points, arrays, cell_types)
