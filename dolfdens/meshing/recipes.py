"""Tissue meshes made on first use from a recipe: a grown section too large to keep its files.

A section of a few hundred tracheids meshes into tens of megabytes (a growth-ring strip of 416
tracheids: ~140 000 six-node triangles), yet it is fully given by a few numbers — the tissue, the
cell counts, the seed of the growth (:func:`dolfdens.tissue.grow.grow_tissue`) and the element
sizes (:func:`dolfdens.meshing.gmsh_tissue.mesh_tissue`). Such a mesh is stored as its recipe,
``STEM.recipe.toml``::

    [grow]
    tissue = "EW"     # "EW", "TW" or "LW" (with ring = true only recorded)
    cells = [16, 26]  # radial files (along T) × cells in each file (along R)
    seed = 21
    ring = true       # one growth ring, earlywood to latewood

    [mesh]
    size_um = 2.5     # element size in the walls, µm
    cml_size_um = 2.2 # element size in the CML, µm

and the first load of ``STEM`` (:func:`ensure_mesh`, called by
:func:`dolfdens.meshing.load.load_tissue_mesh`) — or ``make meshes`` — grows and meshes it next to
the recipe. The growth is deterministic for a seed; gmsh's meshing is deterministic for one gmsh
version, so two machines with different gmsh versions may differ by a few elements.
"""
from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import os
import pathlib
import shutil
import tempfile
import time
import tomllib

from mpi4py import MPI

from dolfdens.errors import InputError
from dolfdens.log import get_logger

RECIPE_SUFFIX = ".recipe.toml"
#: The files a mesh is made of, moved into place in this order: the geometry last, so a mesh
#: whose four files are all present is complete.
MESH_SUFFIXES = (".msh", ".h5", ".xdmf", ".geometry.json")

logger = get_logger("meshing")


@dataclasses.dataclass(frozen=True)
class MeshRecipe:
    """How a grown section is made (lengths in µm)."""

    tissue: str
    cells: tuple[int, int]
    seed: int
    ring: bool
    size_um: float
    cml_size_um: float

    @property
    def tracheids(self) -> int:
        return self.cells[0] * self.cells[1]


def recipe_path(stem: str | pathlib.Path) -> pathlib.Path:
    stem = pathlib.Path(stem)
    return stem.with_name(stem.name + RECIPE_SUFFIX)


def load_recipe(path: str | pathlib.Path) -> MeshRecipe:
    """Read and check a ``.recipe.toml``; an :class:`InputError` names a missing or bad key."""
    path = pathlib.Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise InputError(f"{path}: not valid TOML ({error})") from None
    known = {"grow": {"tissue", "cells", "seed", "ring"}, "mesh": {"size_um", "cml_size_um"}}
    for table, keys in known.items():
        if not isinstance(data.get(table), dict):
            raise InputError(f"{path}: needs a [{table}] table with {', '.join(sorted(keys))}")
        missing, unknown = keys - set(data[table]), set(data[table]) - keys
        if missing or unknown:
            raise InputError(f"{path}: [{table}] " + "; ".join(
                [f"missing {', '.join(sorted(missing))}"] * bool(missing) + [f"unknown {', '.join(sorted(unknown))}"] * bool(unknown)))
    grow, mesh = data["grow"], data["mesh"]
    if grow["tissue"] not in ("EW", "TW", "LW"):
        raise InputError(f"{path}: [grow] tissue = {grow['tissue']!r}: use 'EW', 'TW' or 'LW'")
    cells = grow["cells"]
    if not (isinstance(cells, list) and len(cells) == 2 and all(isinstance(c, int) and c >= 1 for c in cells)):
        raise InputError(f"{path}: [grow] cells = {cells!r}: two whole numbers ≥ 1, [files, cells per file]")
    if not isinstance(grow["seed"], int) or not isinstance(grow["ring"], bool):
        raise InputError(f"{path}: [grow] seed must be a whole number and ring true or false")
    for key in ("size_um", "cml_size_um"):
        if not isinstance(mesh[key], (int, float)) or not mesh[key] > 0:
            raise InputError(f"{path}: [mesh] {key} = {mesh[key]!r} must be a positive length (µm)")
    return MeshRecipe(grow["tissue"], (cells[0], cells[1]), grow["seed"], grow["ring"], float(mesh["size_um"]),
                      float(mesh["cml_size_um"]))


def build(recipe: MeshRecipe, stem: str | pathlib.Path):
    """Grow and mesh ``recipe`` into ``STEM.*`` on this process alone; returns the
    :class:`~dolfdens.meshing.gmsh_tissue.MeshReport`. Writes into a scratch directory beside the
    stem and moves the files into place, the geometry last (:data:`MESH_SUFFIXES`)."""
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue.grow import grow_tissue

    stem = pathlib.Path(stem)
    geometry = grow_tissue(recipe.tissue, recipe.cells, recipe.seed, ring=recipe.ring)
    scratch = pathlib.Path(tempfile.mkdtemp(prefix=f".{stem.name}.building-", dir=stem.parent))
    try:
        report = mesh_tissue(geometry, recipe.size_um, recipe.cml_size_um, out=scratch / stem.name, comm=MPI.COMM_SELF)
        for suffix in MESH_SUFFIXES:  # the XDMF names its data file by name: the names stay
            os.replace(scratch / (stem.name + suffix), stem.with_name(stem.name + suffix))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return report


def _complete(stem: pathlib.Path) -> bool:
    return all(stem.with_name(stem.name + suffix).is_file() for suffix in MESH_SUFFIXES)


def made_from(recipe: MeshRecipe, stem: pathlib.Path) -> bool:
    """Whether the geometry at ``stem`` was grown as ``recipe`` says (its provenance: tissue,
    cells, seed, ring) — False for a mesh left from an earlier recipe."""
    import json

    provenance = json.loads(stem.with_name(stem.name + ".geometry.json").read_text()).get("provenance", {})
    tissue = "ring" if recipe.ring else recipe.tissue
    return (provenance.get("tissue") == tissue and list(provenance.get("cells", [])) == list(recipe.cells)
            and provenance.get("seed") == recipe.seed and bool(provenance.get("ring")) == recipe.ring)


def _up_to_date(stem: pathlib.Path, recipe: MeshRecipe) -> bool:
    return _complete(stem) and made_from(recipe, stem)


@contextlib.contextmanager
def _lock(path: pathlib.Path):
    """An exclusive lock on ``path`` (created), held while the block runs: one process builds."""
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def ensure_mesh(stem: str | pathlib.Path, comm: MPI.Comm = MPI.COMM_WORLD) -> bool:
    """Make the mesh ``STEM`` from ``STEM.recipe.toml`` if its files are missing, or were made from
    another recipe (:func:`made_from`) (collective).

    Rank 0 builds, holding a lock file beside the recipe so that processes started together (a
    sweep's groups) make it once; the others wait. Returns whether this call made it. Without a
    recipe, or with the mesh complete and made from it, nothing happens.

    Raises
    ------
    dolfdens.errors.InputError
        For a bad recipe, or a directory the mesh cannot be written into.
    """
    stem = pathlib.Path(stem)
    recipe_file = recipe_path(stem)
    if not recipe_file.is_file():
        return False
    built, error = False, None
    if comm.rank == 0:
        try:
            recipe = load_recipe(recipe_file)
            if not _up_to_date(stem, recipe):
                if not os.access(stem.parent, os.W_OK):
                    raise InputError(f"{stem} is made from {recipe_file.name} on first use, but {stem.parent} is "
                                     "not writable: make it where it can be written (make meshes) or copy the recipe")
                built = _build_locked(recipe, recipe_file, stem)
        except Exception as exc:  # reported on every rank below, so no rank waits for a mesh forever
            error = exc
    error, built = comm.bcast((error, built) if comm.rank == 0 else None, root=0)
    if error is not None:
        raise error
    return built


def _build_locked(recipe: MeshRecipe, recipe_file: pathlib.Path, stem: pathlib.Path) -> bool:
    with _lock(stem.with_name(f".{stem.name}.lock")):
        if _up_to_date(stem, recipe):  # another process made it while this one waited
            return False
        why = "on first use" if not _complete(stem) else "again (the files there were made from another recipe)"
        logger.info(f"{stem}: made from {recipe_file.name} {why} — growing {recipe.tracheids} "
                    f"tracheids and meshing them (minutes on one core)")
        started = time.perf_counter()
        report = build(recipe, stem)
        logger.info(f"{stem}: {report.elements} elements, {report.nodes} nodes, porosity "
                    f"{report.porosity:.4f}, in {time.perf_counter() - started:.0f} s")
        return True


__all__ = ["MeshRecipe", "build", "ensure_mesh", "load_recipe", "made_from", "recipe_path"]
