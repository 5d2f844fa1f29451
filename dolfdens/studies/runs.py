"""What a study needs to know of a run folder beyond its tables: which tissue geometry the run used,
and so which tissue type (EW, TW, LW) it is. The files themselves are read through
:mod:`dolfdens.outputs.run_folder`; here they are read as a run configuration (docs/studies.md).
"""
from __future__ import annotations

import json
import pathlib

from dolfdens.errors import InputError
from dolfdens.outputs import run_folder
from dolfdens.protocols.config import load_config

GEOMETRY_SUFFIX = ".geometry.json"  # as dolfdens.meshing.load: a mesh stem travels with its geometry


def run_geometry_path(folder: str | pathlib.Path) -> pathlib.Path:
    """The ``STEM.geometry.json`` of the mesh a run used.

    Parameters
    ----------
    folder
        The run folder.

    Returns
    -------
    pathlib.Path
        From the mesh path in its ``summary.json`` — where it was made, else the same path
        relative to the run folder (a folder moved with its checkout) —; without one, from its
        ``config.toml`` (the ``[tissue] mesh``, or the mesh the run made from a geometry or an image).

    Raises
    ------
    FileNotFoundError
        When neither file says which mesh the run used, or the geometry file is missing.
    InputError
        When the fallback ``config.toml`` no longer reads as a run configuration.
    """
    files = run_folder.RunFolder(folder)
    summary = run_folder.read_summary(files.summary)
    try:
        stems = [summary["mesh"]["path"]]
        if summary["mesh"].get("path_from_run"):  # the same file, for a run folder moved with its checkout
            stems.append(files.path / summary["mesh"]["path_from_run"])
    except (KeyError, TypeError):  # no summary (None), or one without the mesh
        stems = []
        if files.config.is_file():
            tissue = load_config(files.config).tissue
            stems = [str(tissue.mesh) if tissue.mesh is not None else str(files.mesh_stem)]
    if not stems:
        raise FileNotFoundError(f"{files.path}: neither summary.json nor config.toml says which mesh the run used")
    # a relative path in a summary (a study's record) is relative to the run folder
    paths = [_geometry_of(files.path / stem) for stem in stems]
    for path in paths:
        if path.is_file():
            return path
    raise FileNotFoundError(f"the geometry of the run in {files.path} is missing: {' or '.join(map(str, paths))}")


def _geometry_of(stem: pathlib.Path) -> pathlib.Path:
    for suffix in (".xdmf", ".msh", ".h5"):
        if stem.name.endswith(suffix):
            stem = stem.with_suffix("")
    return stem.with_name(stem.name + GEOMETRY_SUFFIX)


def run_tissue(folder: str | pathlib.Path) -> str:
    """Tissue type of a run: the grown geometry's provenance (``EW``, ``TW``, ``LW``), else the
    mesh's name; ``"?"`` when the run's geometry cannot be found."""
    try:
        path = run_geometry_path(folder)
    except (FileNotFoundError, InputError):
        return "?"
    try:
        provenance = json.loads(path.read_text()).get("provenance", {})
    except (OSError, ValueError):
        provenance = {}
    tissue = provenance.get("tissue")
    if isinstance(tissue, str) and tissue:
        return tissue.upper()
    return path.name[: -len(GEOMETRY_SUFFIX)]
