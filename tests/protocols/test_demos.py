"""Every shipped run file (demos/*.toml) is a valid configuration whose mesh is in the repository:
a key renamed in the code, or a mesh left out of meshes/, fails here rather than in a user's run."""
from __future__ import annotations

import pathlib

import pytest

from dolfdens.protocols.config import load_config

DEMOS = sorted((pathlib.Path(__file__).resolve().parents[2] / "demos").glob("*.toml"))


def test_there_are_demos():
    assert {"p1_ew.toml", "p1_tw.toml", "p1_lw.toml", "p1_ring.toml"} <= {path.name for path in DEMOS}


@pytest.mark.parametrize("path", DEMOS, ids=[path.stem for path in DEMOS])
def test_a_demo_loads_and_its_mesh_is_there(path):
    config = load_config(path)
    mesh = getattr(config.tissue, "mesh", None)
    if mesh is not None:  # committed, or kept as the recipe its first use makes it from
        assert pathlib.Path(f"{mesh}.xdmf").is_file() or pathlib.Path(f"{mesh}.recipe.toml").is_file(), \
            f"{path.name}: neither {mesh}.xdmf nor {mesh}.recipe.toml is there"
