"""Load a tissue mesh with everything a simulation needs: tags, geometry, wall orientation.

A tissue mesh on disk is a set of files with one stem (written by
:func:`dolfdens.meshing.gmsh_tissue.mesh_tissue`): ``STEM.xdmf`` + ``STEM.h5`` (preferred),
``STEM.msh`` (fallback) and ``STEM.geometry.json`` (always needed: the tracheid curves and wall
thicknesses). Every rank reads the small geometry JSON; the mesh is read and partitioned by
dolfinx.
"""
from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
from mpi4py import MPI

from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.log import get_logger
from dolfdens.meshing import tags as tagging
from dolfdens.meshing.orientation import orientation_function
from dolfdens.meshing.recipes import ensure_mesh
from dolfdens.tissue.geometry import TissueGeometry

GEOMETRY_SUFFIX = ".geometry.json"


@dataclasses.dataclass
class TissueMesh:
    """A distributed tissue mesh and what belongs to it (lengths µm, areas µm², angles radians).

    ``tracheid_ids`` are the ids present (sorted), ``wall_thickness`` their t_wall (aligned with
    ``tracheid_ids``), ``cell_tracheid_ids`` the tracheid of every local cell (owned and ghost;
    0 for the CML) and ``orientation`` the DG0 wall orientation (:mod:`dolfdens.meshing.orientation`).
    """

    mesh: object
    cell_tags: object
    facet_tags: object
    geometry: TissueGeometry
    orientation: object
    tracheid_ids: np.ndarray
    wall_thickness: np.ndarray
    cell_tracheid_ids: np.ndarray
    bounding_box: np.ndarray
    path: pathlib.Path

    @property
    def section_area(self) -> float:
        """Initial area of the section, lumens included, holes excluded (µm², from the geometry)."""
        return self.geometry.section_area

    @property
    def width(self) -> float:
        """Initial tangential (x) width of the mesh's bounding box, µm."""
        return float(self.bounding_box[1, 0] - self.bounding_box[0, 0])

    @property
    def height(self) -> float:
        """Initial radial (y) height of the mesh's bounding box, µm."""
        return float(self.bounding_box[1, 1] - self.bounding_box[0, 1])

    def wall_thickness_of(self, tracheid_id: int) -> float:
        """t_wall of one tracheid, µm."""
        k = np.searchsorted(self.tracheid_ids, tracheid_id)
        if k >= len(self.tracheid_ids) or self.tracheid_ids[k] != tracheid_id:
            raise KeyError(f"no tracheid with id {tracheid_id}")
        return float(self.wall_thickness[k])


def mesh_files(path: str | pathlib.Path) -> dict[str, pathlib.Path]:
    """The files of a tissue mesh given its stem or any one of them: keys msh, xdmf, h5, geometry."""
    path = pathlib.Path(path)
    name = path.name
    if name.endswith(GEOMETRY_SUFFIX):
        stem = path.with_name(name[: -len(GEOMETRY_SUFFIX)])
    elif path.suffix in (".xdmf", ".h5", ".msh"):
        stem = path.with_suffix("")
    else:
        stem = path
    return {"msh": stem.with_name(stem.name + ".msh"), "xdmf": stem.with_name(stem.name + ".xdmf"),
            "h5": stem.with_name(stem.name + ".h5"), "geometry": stem.with_name(stem.name + GEOMETRY_SUFFIX)}


def _choose_mesh_file(path: pathlib.Path, files: dict[str, pathlib.Path]) -> tuple[str, pathlib.Path]:
    if path.suffix == ".msh":
        if not files["msh"].is_file():
            raise FileNotFoundError(f"mesh file {str(files['msh'])!r} does not exist")
        return "msh", files["msh"]
    if files["xdmf"].is_file():
        if not files["h5"].is_file():
            raise FileNotFoundError(f"{files['xdmf']} needs its data file {str(files['h5'])!r}, which does not exist")
        return "xdmf", files["xdmf"]
    if path.suffix in (".xdmf", ".h5"):
        raise FileNotFoundError(f"mesh file {str(files['xdmf'])!r} does not exist")
    if files["msh"].is_file():
        return "msh", files["msh"]
    raise FileNotFoundError(f"no tissue mesh at {str(path)!r}: neither {files['xdmf']} nor {files['msh']} exists")


def cell_values(mesh, cell_tags, default: int = 0) -> np.ndarray:
    """Tag value of every local cell, owned and ghost (``default`` where untagged).

    Tags are copied through a DG0 function and a forward scatter, so ghost cells get their
    owner's value whether or not the tags were distributed to ghosts.
    """
    import dolfinx.fem

    V = _compat.function_space(mesh, "DG", 0)
    values = dolfinx.fem.Function(V)
    dofs = _compat.dofmap_array(V)[:, 0]
    values.x.array[:] = default
    values.x.array[dofs[np.asarray(cell_tags.indices)]] = np.asarray(cell_tags.values)
    values.x.scatter_forward()
    return np.rint(values.x.array[dofs].real).astype(np.int64)


def _warn_if_distorted(mesh, mesh_file: pathlib.Path, comm: MPI.Comm) -> None:
    """Warn (rank 0) when curved elements are close to folding at a node (a mesh made before the
    mesher repaired them, or by another mesher)."""
    from dolfdens.meshing.gmsh_tissue import MAX_EDGE_BULGE, MIN_SCALED_JACOBIAN, distorted_cells

    count, smallest = distorted_cells(mesh)
    count, smallest = comm.allreduce(count, op=MPI.SUM), comm.allreduce(smallest, op=MPI.MIN)
    if count and comm.rank == 0:
        get_logger("mesh").warning(
            f"{mesh_file}: {count} curved elements have a scaled Jacobian below {MIN_SCALED_JACOBIAN} "
            f"(smallest {smallest:.3g}) or an edge whose mid-side node is more than {MAX_EDGE_BULGE} chords "
            "off its middle; such an element can fold at a corner under compression or overlap a lumen. "
            "Meshing the geometry again with `dolfdens mesh` repairs them.")


def load_tissue_mesh(path: str | pathlib.Path, comm: MPI.Comm = MPI.COMM_WORLD) -> TissueMesh:
    """Read a tissue mesh (stem or any of its files; ``.xdmf`` preferred, ``.msh`` fallback).

    A mesh whose files are missing but whose ``STEM.recipe.toml`` is there is grown and meshed
    first (:func:`dolfdens.meshing.recipes.ensure_mesh`). Raises FileNotFoundError when the mesh
    or its ``.geometry.json`` is missing, and
    :class:`InputError` when the mesh and the geometry do not belong together (their tracheid
    ids or extents differ).
    """
    path = pathlib.Path(path)
    files = mesh_files(path)
    # a section kept as its recipe (too large to keep its files) is made on first use
    ensure_mesh(files["msh"].with_suffix(""), comm)
    kind, mesh_file = _choose_mesh_file(path, files)
    if not files["geometry"].is_file():
        raise FileNotFoundError(f"the mesh {mesh_file} has no geometry file {str(files['geometry'])!r} "
                                "(a tissue mesh always travels with its geometry)")
    geometry = TissueGeometry.load(files["geometry"])
    if kind == "xdmf":
        mesh, cell_tags, facet_tags = _compat.read_mesh_xdmf(mesh_file, comm)
    else:
        mesh, cell_tags, facet_tags = _compat.read_msh(mesh_file, comm)
    if _compat.geometry_dofmap(mesh).shape[1] != 6:
        raise InputError(f"{mesh_file}: expected 6-node triangles, got "
                         f"{_compat.geometry_dofmap(mesh).shape[1]} nodes a cell")
    cell_ids = tagging.tracheid_id(cell_values(mesh, cell_tags, default=-1))
    if np.any(cell_ids < 0):
        raise InputError(f"{mesh_file}: {np.count_nonzero(cell_ids < 0)} cells carry no cell tag")
    present = np.unique(np.concatenate(comm.allgather(np.unique(cell_ids[cell_ids > 0]))))
    lumens = np.unique(np.concatenate(comm.allgather(
        np.unique(tagging.tracheid_id(np.asarray(facet_tags.values)))))).astype(np.int64)
    expected = np.sort(geometry.ids)
    if not np.array_equal(present, expected) or not np.array_equal(lumens[lumens > 0], expected):
        missing = np.setdiff1d(expected, present).tolist()[:10]
        extra = np.setdiff1d(present, expected).tolist()[:10]
        raise InputError(f"{mesh_file} and {files['geometry']} do not match: the mesh has {len(present)} tracheid "
                         f"walls and {np.count_nonzero(lumens > 0)} lumens, the geometry {len(expected)} tracheids "
                         f"(missing in the mesh: {missing}, not in the geometry: {extra})")
    x = mesh.geometry.x[:, :2]
    low, high = np.empty(2), np.empty(2)
    comm.Allreduce(x.min(axis=0) if len(x) else np.full(2, np.inf), low, op=MPI.MIN)
    comm.Allreduce(x.max(axis=0) if len(x) else np.full(2, -np.inf), high, op=MPI.MAX)
    box = geometry.bounding_box
    tolerance = 0.01 * max(float(np.max(box[1] - box[0])), 1.0)
    if np.any(np.abs(low - box[0]) > tolerance) or np.any(np.abs(high - box[1]) > tolerance):
        raise InputError(f"{mesh_file} and {files['geometry']} do not match: the mesh spans "
                         f"{low.round(2).tolist()}–{high.round(2).tolist()} µm, the geometry "
                         f"{box[0].round(2).tolist()}–{box[1].round(2).tolist()} µm")
    _warn_if_distorted(mesh, mesh_file, comm)
    thickness = {t.id: t.wall_thickness for t in geometry.tracheids}
    return TissueMesh(
        mesh=mesh, cell_tags=cell_tags, facet_tags=facet_tags, geometry=geometry,
        orientation=orientation_function(mesh, cell_ids, geometry),
        tracheid_ids=expected, wall_thickness=np.array([thickness[i] for i in expected]),
        cell_tracheid_ids=cell_ids, bounding_box=np.array([low, high]), path=files["geometry"].with_name(
            files["geometry"].name[: -len(GEOMETRY_SUFFIX)]))
