"""The deformed-shape series (dolfdens.outputs.xdmf) written by every rank for its own rows: on 1
and 2 ranks, the file holds every node and cell once, each at the positions and values the field
functions give there — checked from the file alone, against the reference coordinates it holds —
and a resumed series keeps its earlier frames and drops the later ones."""
from __future__ import annotations

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from dolfdens import _compat
from dolfdens.outputs.xdmf import DeformedSeries

from tests.mechanics_util import rectangle


def displacement_at(x: np.ndarray, time: float) -> np.ndarray:
    return np.column_stack([time * np.sin(x[:, 1]), -time * x[:, 0] * x[:, 1]])


def write_series(comm, folder, times, resume_time=None):
    mesh = rectangle(comm, 6.0, 3.0, 6, 3)
    V = _compat.vector_function_space(mesh)
    x = V.tabulate_dof_coordinates()[:, :2]
    n_cells = mesh.topology.index_map(2).size_local
    cell_nodes = _compat.dofmap_array(V)[:n_cells]
    centroid = x[cell_nodes[:, :3]].mean(axis=1)  # of the three vertices
    tracheid = np.floor(centroid[:, 0]).astype(np.int64)  # a cell field: which unit strip the cell is in
    series = DeformedSeries(folder / "fields.xdmf", V, {"tracheid": tracheid}, resume_time)
    for time in times:
        series.write(time, displacement_at(x, time).ravel(), cell_stress=time * centroid[:, 1],
                     extra_node_fields={"height": x[:, 1].copy()},
                     cell_tensors={"LE": np.column_stack([centroid, time + 0 * centroid[:, 0]])})
    return series


def check_file(folder, times):
    """Every frame from the file alone: positions = reference + the displacement field there, cell
    values at the centroid of the cell's own nodes, each node and cell written once."""
    with h5py.File(folder / "fields.h5", "r") as h5:
        reference, topology = h5["reference"][()], h5["topology"][()]
        tracheid = h5["cells/tracheid"][()]
        frames = sorted(k for k in h5 if k.startswith("frame"))
        assert [float(h5[name].attrs["time"]) for name in frames] == times
        assert len(np.unique(np.round(reference, 9), axis=0)) == len(reference) == 7 * 13  # P2 nodes of 6 × 3
        assert sorted(np.unique(topology)) == list(range(len(reference))) and len(topology) == 36
        centroid = reference[topology[:, :3]].mean(axis=1)
        assert np.array_equal(tracheid, np.floor(centroid[:, 0] + 1e-12).astype(np.int64))
        for name, time in zip(frames, times):
            group = h5[name]
            u = displacement_at(reference, time)
            np.testing.assert_allclose(group["geometry"][()][:, :2], reference + u, rtol=0, atol=1e-12)
            np.testing.assert_allclose(group["displacement"][()][:, :2], u, rtol=0, atol=1e-12)
            np.testing.assert_allclose(group["height"][()], reference[:, 1], rtol=0, atol=1e-12)
            np.testing.assert_allclose(group["stress"][()], time * centroid[:, 1], rtol=1e-12, atol=1e-12)
            LE = group["LE"][()]
            np.testing.assert_allclose(LE[:, [0, 4, 1, 3]], np.column_stack([centroid, np.full((36, 2), time)]),
                                       rtol=1e-12, atol=1e-12)
    text = (folder / "fields.xdmf").read_text()
    assert text.count('<Grid Name="frame') == len(times)


@pytest.mark.parametrize("comm", [MPI.COMM_SELF, pytest.param(MPI.COMM_WORLD, marks=pytest.mark.mpi(min_size=2))],
                         ids=["1 rank", "2 ranks"])
def test_each_rank_writes_its_rows_of_the_series(comm, tmp_path_factory):
    folder = tmp_path_factory.mktemp("series") if comm.rank == 0 else None
    folder = comm.bcast(folder, root=0)
    write_series(comm, folder, [0.0, 0.5, 1.0])
    checked_on_rank_0(comm, folder, [0.0, 0.5, 1.0])
    # a resume at t = 0.5 keeps the first two frames, drops the third and goes on from there
    series = write_series(comm, folder, [0.75], resume_time=0.5)
    assert [t for t, _ in series.frames] == [0.0, 0.5, 0.75]
    checked_on_rank_0(comm, folder, [0.0, 0.5, 0.75])


def checked_on_rank_0(comm, folder, times):
    """:func:`check_file` on rank 0, its verdict on every rank (a rank left waiting would hang)."""
    failure = None
    if comm.rank == 0:
        try:
            check_file(folder, times)
        except AssertionError as error:
            failure = str(error)
    failure = comm.bcast(failure, root=0)
    assert failure is None, failure


@pytest.mark.mpi(min_size=2)
def test_a_rank_that_cannot_write_stops_every_rank(tmp_path_factory, monkeypatch):
    """The last rank fails to open the file (a lost folder, a full disk): every rank raises, none
    waits for a turn that never comes."""
    comm = MPI.COMM_WORLD
    folder = comm.bcast(tmp_path_factory.mktemp("series") if comm.rank == 0 else None, root=0)
    series = write_series(comm, folder, [0.0])
    if comm.rank == comm.size - 1:
        def refuse(*args, **kwargs):
            raise OSError("no space left on device (test)")
        monkeypatch.setattr(h5py, "File", refuse)
    with pytest.raises(OSError, match=f"rank {comm.size - 1} could not write"):
        series.write(1.0, np.zeros(2 * series.n_owned_nodes))
