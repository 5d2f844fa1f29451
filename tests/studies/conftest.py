"""What the study tests share: a tiny grown section and the run tables of a quick P1 run on it."""
from __future__ import annotations

import pathlib

import pytest
from mpi4py import MPI


@pytest.fixture(scope="module")
def tiny_mesh(tmp_path_factory):
    """A 2 × 2-cell EW section (seed 5) meshed at 2 µm, shared by all ranks."""
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue.grow import grow_tissue

    comm = MPI.COMM_WORLD
    directory = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("tiny")) if comm.rank == 0 else None, root=0))
    stem = directory / "ew_tiny"
    mesh_tissue(grow_tissue("EW", (2, 2), seed=5), size_um=2.0, out=stem, comm=comm)
    return stem


def base_tables(mesh, strain=0.02, step_time="0.1 s"):
    """A P1 run on ``mesh`` to ``strain`` in ``step_time``, 10 outputs, no pictures: seconds."""
    return {"tissue": {"mesh": str(mesh)}, "protocol": {"strain": strain},
            "numerics": {"step_time": step_time, "outputs": 10, "target_time_increment": "6e-5 s"},
            "output": {"field_frames": 2, "snapshot_strains": [], "plots": False}}
