"""A section kept as its recipe is grown and meshed on first use, once, into the same mesh as
growing and meshing it by hand; a bad recipe is refused naming the key."""
from __future__ import annotations

import pathlib

import pytest
from mpi4py import MPI

from dolfdens.errors import InputError
from dolfdens.meshing import recipes
from dolfdens.meshing.load import load_tissue_mesh

TINY = """[grow]
tissue = "EW"
cells = [2, 3]
seed = 4
ring = true

[mesh]
size_um = 3.0
cml_size_um = 2.5
"""


def test_a_mesh_kept_as_its_recipe_is_made_on_first_load_and_only_then(tmp_path):
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue.grow import grow_tissue

    stem = tmp_path / "tiny_ring"
    recipes.recipe_path(stem).write_text(TINY)
    tissue = load_tissue_mesh(stem, MPI.COMM_SELF)
    assert all(stem.with_name(stem.name + suffix).is_file() for suffix in recipes.MESH_SUFFIXES)
    assert not list(tmp_path.glob(".tiny_ring.building-*"))  # the scratch directory is gone
    assert len(tissue.tracheid_ids) == 6 and tissue.geometry.provenance["ring"] is True
    by_hand = mesh_tissue(grow_tissue("EW", (2, 3), 4, ring=True), 3.0, 2.5, out=None, comm=MPI.COMM_SELF)
    assert tissue.mesh.topology.index_map(2).size_global == by_hand.elements
    written = stem.with_name(stem.name + ".h5").stat().st_mtime_ns
    assert recipes.ensure_mesh(stem, MPI.COMM_SELF) is False  # complete: not made again
    load_tissue_mesh(stem, MPI.COMM_SELF)
    assert stem.with_name(stem.name + ".h5").stat().st_mtime_ns == written
    # a recipe changed since: the files left from the old one are made again, not used
    recipes.recipe_path(stem).write_text(TINY.replace("seed = 4", "seed = 5"))
    assert recipes.ensure_mesh(stem, MPI.COMM_SELF) is True
    assert load_tissue_mesh(stem, MPI.COMM_SELF).geometry.provenance["seed"] == 5


def test_without_a_recipe_a_missing_mesh_is_still_an_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no tissue mesh at"):
        load_tissue_mesh(tmp_path / "nothing", MPI.COMM_SELF)


@pytest.mark.parametrize("change, message", [
    (("seed = 4\n", ""), r"\[grow\] missing seed"),
    (("ring = true\n", "ring = true\nshape = 1\n"), r"\[grow\] unknown shape"),
    (('tissue = "EW"', 'tissue = "XW"'), "tissue = 'XW': use 'EW', 'TW' or 'LW'"),
    (("cells = [2, 3]", "cells = [2, 0]"), r"cells = \[2, 0\]: two whole numbers ≥ 1"),
    (("size_um = 3.0", "size_um = -1"), r"\[mesh\] size_um = -1 must be a positive length"),
    (("[mesh]", "[meshing]"), r"needs a \[mesh\] table"),
])
def test_a_bad_recipe_is_refused_naming_the_key(tmp_path, change, message):
    path = tmp_path / "bad.recipe.toml"
    path.write_text(TINY.replace(*change))
    with pytest.raises(InputError, match=message):
        recipes.load_recipe(path)
    with pytest.raises(InputError, match=message):  # and the first load says so, before any meshing
        load_tissue_mesh(tmp_path / "bad", MPI.COMM_SELF)


def test_the_committed_recipes_are_valid():
    """meshes/ring is kept as its recipe: a growth ring of at least 400 tracheids; the two variants of
    ew_small for the scatter study are ew_small's tissue grown from another seed at its element
    sizes, and ew_small's own seed meshed finer."""
    found = {path.name[: -len(recipes.RECIPE_SUFFIX)]: recipes.load_recipe(path)
             for path in (pathlib.Path(__file__).parents[2] / "meshes").glob("*" + recipes.RECIPE_SUFFIX)}
    assert found["ring"].ring and found["ring"].tracheids >= 400
    tissue, cells, seed, size, cml_size = _grown("ew_small")
    other_seed, finer = found["ew_small_seed4"], found["ew_small_fine"]
    for recipe in (other_seed, finer):
        assert (recipe.tissue, tuple(recipe.cells), recipe.ring) == (tissue, cells, False)
    assert other_seed.seed != seed and (other_seed.size_um, other_seed.cml_size_um) == (size, cml_size)
    assert finer.seed == seed and finer.size_um < size and finer.cml_size_um < cml_size


def _grown(name: str):
    """The row of meshes/regenerate.py's table of committed grown meshes."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("regenerate", pathlib.Path(__file__).parents[2] / "meshes" / "regenerate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.GROWN[name]


@pytest.mark.mpi(min_size=2)
def test_under_mpi_rank_zero_makes_the_mesh_and_every_rank_loads_it(tmp_path):
    comm = MPI.COMM_WORLD
    stem = pathlib.Path(comm.bcast(str(tmp_path / "tiny_ring") if comm.rank == 0 else None))
    if comm.rank == 0:
        recipes.recipe_path(stem).write_text(TINY)
    comm.barrier()
    tissue = load_tissue_mesh(stem, comm)
    assert tissue.mesh.topology.index_map(2).size_global > 0 and len(tissue.tracheid_ids) == 6
