"""Shared fixtures: the repository root, the real data shipped as package data (dolfdens/data), a
tiny EW section and a short P1 run on it; the ``long`` tier of full-length verification runs, which
runs only with ``--long``."""
from __future__ import annotations

import pathlib

import pytest
from mpi4py import MPI

from tests.paths import REPO


@pytest.fixture(scope="session")
def repo_root() -> pathlib.Path:
    return REPO


@pytest.fixture(scope="session")
def real_data() -> pathlib.Path:
    """The folder of the real micrograph and tracheid measurements (package data, :mod:`dolfdens.data`)."""
    from dolfdens.data import FILES, data_path

    folder = data_path(FILES[0]).parent
    missing = [name for name in FILES if not (folder / name).is_file()]
    assert not missing, f"package data missing from {folder}: {missing}"
    return folder


@pytest.fixture(scope="session")
def tiny_ew(tmp_path_factory):
    """A 2 × 2-cell EW section (seed 5) meshed at 2 µm: about 2000 elements."""
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue.grow import grow_tissue

    comm = MPI.COMM_WORLD
    directory = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("tiny")) if comm.rank == 0 else None, root=0))
    stem = directory / "ew_tiny"
    geometry = grow_tissue("EW", (2, 2), seed=5)
    mesh_tissue(geometry, size_um=2.0, out=stem, comm=comm)
    return stem


@pytest.fixture(scope="session")
def short_p1_run(tiny_ew, tmp_path_factory) -> pathlib.Path:
    """A finished P1 run folder on :func:`tiny_ew` (one rank): 4 % radial strain in 0.2 s, 10 outputs,
    5 field frames, snapshots at 2 and 4 %, checkpoints every 5 outputs — for the tests of what a run
    writes and of what reads a run's files."""
    from dolfdens.protocols import runner
    from dolfdens.protocols.config import config_from_dict

    config = config_from_dict({
        "tissue": {"mesh": str(tiny_ew)}, "protocol": {"strain": 0.04},
        "numerics": {"step_time": "0.2 s", "outputs": 10, "target_time_increment": "6e-5 s", "checkpoint_outputs": 5},
        "output": {"field_frames": 5, "snapshot_strains": [0.02, 0.04]}})
    result = runner.run(config, tmp_path_factory.mktemp("short_p1") / "run", MPI.COMM_SELF)
    assert result.status == "finished", result.summary["reason"]
    return result.out


def pytest_addoption(parser):
    parser.addoption("--long", action="store_true", default=False,
                     help="also run the full-length verification runs (marked long; make test-long)")


def pytest_collection_modifyitems(config, items):
    # the suite (make test) stays within its time budget; the full-length runs — a P1 densification to
    # 50 %, the same protocol on two ranks to the collapse — run with --long (make test-long)
    if config.getoption("--long"):
        return
    skip = pytest.mark.skip(reason="a full-length verification run: pytest --long (make test-long)")
    for item in items:
        if "long" in item.keywords:
            item.add_marker(skip)
