"""Every difference between dolfinx 0.5.2 (Debian 12) and 0.9 (Debian 13) that dolfdens touches.

This is the only module that looks at the dolfinx version. Each function is small and does the
same thing on both versions; the other modules call these instead of branching themselves.

Differences absorbed here (0.5.2 → 0.9):

* function spaces: ``fem.FunctionSpace`` / ``fem.VectorFunctionSpace`` / ``fem.TensorFunctionSpace``
  → ``fem.functionspace(mesh, (family, degree, shape))``;
* a UFL coordinate element for ``create_mesh``: ``ufl.VectorElement`` → ``basix.ufl.element``;
* the PETSc vector of a Function: ``u.vector`` → ``u.x.petsc_vec`` (0.5 never frees it when the
  Function goes, 0.9 does: :func:`borrowed_petsc_vec`);
* reverse (add) scatter of a ``la.Vector``: ``la.ScatterMode.add`` → ``la.InsertMode.add``;
* dofmaps: ``AdjacencyList_int32`` → 2-D ``numpy`` arrays;
* the C++ mesh object: ``mesh._mesh`` → ``mesh._cpp_object``;
* gmsh: ``gmshio.read_from_msh`` is broken in 0.5.2 (returns an undefined name), so reading a
  ``.msh`` goes through ``model_to_mesh`` on both versions;
* XDMF: ``write_meshtags(tags)`` → ``write_meshtags(tags, mesh.geometry)``; ``read_meshtags``
  returns a C++ object in 0.5 and a Python wrapper in 0.9 (both expose ``indices``, ``values``,
  ``dim``);
* bounding-box trees: ``BoundingBoxTree(mesh, dim)`` / ``compute_collisions`` →
  ``bb_tree(mesh, dim)`` / ``compute_collisions_points``;
* the JIT options: ``jit.get_parameters`` → ``jit.get_options`` (:func:`jit_cache_dir`).
"""
from __future__ import annotations

import contextlib
import inspect
import logging
import pathlib
import time

import numpy as np
import dolfinx
import dolfinx.fem
import dolfinx.io
import dolfinx.jit
import dolfinx.la
import dolfinx.mesh
import ufl
from dolfinx.io import gmshio as _gmshio
from mpi4py import MPI
from petsc4py import PETSc

DOLFINX_VERSION: tuple[int, ...] = tuple(int(p) for p in dolfinx.__version__.split(".")[:3] if p.isdigit())
_NEW = DOLFINX_VERSION >= (0, 8, 0)

if _NEW:  # pragma: no cover - exercised on Debian 13
    import basix.ufl



class _QuietJitFilter(logging.Filter):
    """Drop INFO/DEBUG records logged on the root logger itself.

    The JIT of dolfinx 0.5 compiles forms through setuptools, which sets the root logger to INFO
    at each compilation and logs every compiler command line on it; records of named loggers
    (dolfdens's own included) do not pass through this filter.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.WARNING


if not any(isinstance(f, _QuietJitFilter) for f in logging.getLogger().filters):
    logging.getLogger().addFilter(_QuietJitFilter())

ScalarType = PETSc.ScalarType


# --------------------------------------------------------------------------------------------
# function spaces and elements


def function_space(mesh: dolfinx.mesh.Mesh, family: str, degree: int,
                   shape: tuple[int, ...] | None = None) -> dolfinx.fem.FunctionSpace:
    """A scalar (``shape=None``), vector (``shape=(n,)``) or tensor function space."""
    if _NEW:  # pragma: no cover
        return dolfinx.fem.functionspace(mesh, (family, degree) if shape is None else (family, degree, shape))
    if shape is None:
        return dolfinx.fem.FunctionSpace(mesh, (family, degree))
    if len(shape) == 1:
        return dolfinx.fem.VectorFunctionSpace(mesh, (family, degree), dim=shape[0])
    return dolfinx.fem.TensorFunctionSpace(mesh, (family, degree), shape=shape)


def vector_function_space(mesh: dolfinx.mesh.Mesh, family: str = "Lagrange", degree: int = 2):
    """Vector space with ``gdim`` components (the displacement space)."""
    return function_space(mesh, family, degree, (mesh.geometry.dim,))


def coordinate_element(cell: str, degree: int, gdim: int = 2) -> ufl.Mesh:
    """The UFL domain of a Lagrange mesh of ``cell`` (``"triangle"``) and geometric ``degree``."""
    if _NEW:  # pragma: no cover
        return ufl.Mesh(basix.ufl.element("Lagrange", cell, degree, shape=(gdim,)))
    return ufl.Mesh(ufl.VectorElement("Lagrange", getattr(ufl, cell), degree))


def create_mesh(comm: MPI.Comm, cells: np.ndarray, x: np.ndarray, degree: int = 2,
                cell: str = "triangle") -> dolfinx.mesh.Mesh:
    """Build a distributed mesh from DOLFINx-ordered ``cells`` (global node ids) and ``x`` (N, gdim).

    Only the rank that passes data needs to; others pass empty arrays of the right shape.
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    domain = coordinate_element(cell, degree, x.shape[1])
    return dolfinx.mesh.create_mesh(comm, np.ascontiguousarray(cells, dtype=np.int64), x, domain)


def interpolation_points(V: dolfinx.fem.FunctionSpace) -> np.ndarray:
    """Reference points at which ``fem.Expression`` must be evaluated to interpolate into ``V``."""
    points = V.element.interpolation_points
    return points() if callable(points) else points


def eval_expression(expression, mesh: dolfinx.mesh.Mesh, cells: np.ndarray) -> np.ndarray:
    """Evaluate a ``fem.Expression`` on ``cells``: array (num_cells, num_points * value_size)."""
    cells = np.ascontiguousarray(cells, dtype=np.int32)
    if _NEW:  # pragma: no cover
        return expression.eval(mesh, cells)
    return expression.eval(cells)


def pack_coefficients(form) -> dict:
    """Packed coefficient arrays of a compiled form, {(integral type, id): (entities, width)}."""
    # 0.9's Python wrapper hands the Python Form to the C++ function and fails: call C++ directly
    return dolfinx.cpp.fem.pack_coefficients(form._cpp_object if _NEW else form)


def pack_constants(form) -> np.ndarray:
    """Packed constants of a compiled form."""
    return dolfinx.cpp.fem.pack_constants(form._cpp_object if _NEW else form)


def integration_cells(form, key) -> np.ndarray:
    """The cells a cell integral of ``form`` runs over, in the order of its packed coefficients.

    ``key`` is a key of :func:`pack_coefficients` (integral type, subdomain id).
    """
    cpp_form = form._cpp_object if _NEW else form
    integral_type, subdomain = key
    return np.asarray(cpp_form.domains(integral_type, subdomain), dtype=np.int64)


def coefficient_columns(form, coefficient: dolfinx.fem.Function) -> slice:
    """Columns of ``coefficient`` in the arrays of :func:`pack_coefficients` of ``form``.

    Coefficients are packed one after another in the order of the compiled form, each taking
    (dofs per cell × block size) columns.
    """
    cpp_form = form._cpp_object if _NEW else form
    target = coefficient.x.array.__array_interface__["data"][0]
    start = 0
    for c in cpp_form.coefficients:
        dofmap = c.function_space.dofmap
        width = dofmap.dof_layout.num_dofs * dofmap.bs
        if c.x.array.__array_interface__["data"][0] == target:
            return slice(start, start + width)
        start += width
    raise ValueError("the coefficient does not appear in the form")


# --------------------------------------------------------------------------------------------
# vectors


def petsc_vec(u: dolfinx.fem.Function) -> PETSc.Vec:
    """The (ghosted) PETSc vector that shares memory with ``u.x.array``."""
    if _NEW:  # pragma: no cover
        return u.x.petsc_vec
    return u.vector


@contextlib.contextmanager
def borrowed_petsc_vec(u: dolfinx.fem.Function):
    """The PETSc vector sharing memory with ``u.x.array``, for one use (a ``with`` block), of a
    Function made for one computation.

    Both versions keep one wrapper per Function, but 0.5 never frees it when the Function goes
    (0.9 does), so code that makes such a Function again and again (the lumped mass after each
    variable mass scaling) lost a vector and its ghost scatter every time. In 0.5 the wrapper is
    destroyed on leaving the block and forgotten (the Function makes a new one if asked again);
    the array stays.
    """
    vec = petsc_vec(u)
    try:
        yield vec
    finally:
        if not _NEW:
            vec.destroy()
            u._petsc_x = None  # 0.5's cache of the wrapper (Function.vector)


def scatter_reverse_add(x: dolfinx.la.Vector) -> None:
    """Add ghost contributions into their owners (the reverse scatter with ``add``)."""
    if _NEW:  # pragma: no cover
        x.scatter_reverse(dolfinx.la.InsertMode.add)
    else:
        x.scatter_reverse(dolfinx.la.ScatterMode.add)


# --------------------------------------------------------------------------------------------
# topology, geometry and dofmaps as plain arrays


def cpp_mesh(mesh: dolfinx.mesh.Mesh):
    """The wrapped C++ mesh (for the few C++ functions that take it)."""
    return mesh._cpp_object if _NEW else mesh._mesh


def geometry_dofmap(mesh: dolfinx.mesh.Mesh) -> np.ndarray:
    """Cell → geometry node indices (local), shape ``(num_cells_local_and_ghost, nodes_per_cell)``."""
    dofmap = mesh.geometry.dofmap
    if isinstance(dofmap, np.ndarray):  # pragma: no cover - 0.9
        return dofmap
    num_cells = dofmap.num_nodes
    return dofmap.array.reshape(num_cells, -1)


def dofmap_array(V: dolfinx.fem.FunctionSpace) -> np.ndarray:
    """Cell → dof (block) indices (local), shape ``(num_cells_local_and_ghost, dofs_per_cell)``."""
    dofmap = V.dofmap.list
    if isinstance(dofmap, np.ndarray):  # pragma: no cover - 0.9
        return dofmap
    return dofmap.array.reshape(dofmap.num_nodes, -1)


def adjacency_links(adjacency) -> tuple[np.ndarray, np.ndarray]:
    """``(array, offsets)`` of a topology connectivity (an ``AdjacencyList_int32`` on both versions)."""
    return np.asarray(adjacency.array), np.asarray(adjacency.offsets)


def original_cell_index(mesh: dolfinx.mesh.Mesh) -> np.ndarray:
    """Input (file) index of every local cell, owned then ghost."""
    return np.asarray(mesh.topology.original_cell_index, dtype=np.int64)


# --------------------------------------------------------------------------------------------
# mesh tags


def meshtags(mesh: dolfinx.mesh.Mesh, dim: int, entities, values, name: str | None = None):
    """Tags for ``entities`` (local indices) of dimension ``dim``; sorts and checks them first."""
    entities = np.asarray(entities, dtype=np.int32).ravel()
    values = np.broadcast_to(np.asarray(values, dtype=np.int32), entities.shape)
    order = np.argsort(entities, kind="stable")
    entities, values = entities[order], np.ascontiguousarray(values[order])
    if entities.size and np.any(np.diff(entities) == 0):
        raise ValueError("meshtags: an entity is tagged twice")
    tags = dolfinx.mesh.meshtags(mesh, dim, entities, values)
    if name is not None:
        tags.name = name
    return tags


def tag_indices(tags, value: int) -> np.ndarray:
    """Local entity indices that carry tag ``value``."""
    return np.asarray(tags.indices)[np.asarray(tags.values) == value]


# --------------------------------------------------------------------------------------------
# gmsh


def model_to_mesh(model, comm: MPI.Comm, rank: int = 0, gdim: int = 2):
    """Distribute the gmsh ``model`` that lives on ``rank``; returns ``(mesh, cell_tags, facet_tags)``.

    Only physical groups reach dolfinx: cells of the top dimension and facets one below it.
    """
    mesh, cell_tags, facet_tags = _gmshio.model_to_mesh(model, comm, rank, gdim=gdim)[:3]
    cell_tags.name = "cell_tags"
    facet_tags.name = "facet_tags"
    return mesh, cell_tags, facet_tags


_gmsh_depth = 0


@contextlib.contextmanager
def gmsh_session(verbose: bool = False):
    """Initialise gmsh for the duration of a ``with`` block (re-entrant), quiet unless ``verbose``.

    gmsh 4.8 (Debian 12) has neither ``isInitialized`` nor the ``interruptible`` flag of gmsh
    4.13 (Debian 13), which otherwise takes over Ctrl-C; this hides both.
    """
    import gmsh

    global _gmsh_depth
    if _gmsh_depth == 0:
        if "interruptible" in inspect.signature(gmsh.initialize).parameters:  # pragma: no cover
            gmsh.initialize(interruptible=False)
        else:
            gmsh.initialize()
    _gmsh_depth += 1
    try:
        gmsh.option.setNumber("General.Terminal", 1 if verbose else 0)
        yield gmsh
    finally:
        _gmsh_depth -= 1
        if _gmsh_depth == 0:
            gmsh.finalize()


def read_msh(path: str | pathlib.Path, comm: MPI.Comm, rank: int = 0, gdim: int = 2):
    """Read a gmsh ``.msh`` file into ``(mesh, cell_tags, facet_tags)`` on ``comm``.

    ``gmshio.read_from_msh`` of dolfinx 0.5.2 returns an undefined name, so both versions go
    through :func:`model_to_mesh` here.
    """
    path = pathlib.Path(path)
    exists = comm.bcast(path.is_file() if comm.rank == rank else None, root=rank)
    if not exists:
        raise FileNotFoundError(f"mesh file {str(path)!r} does not exist")
    if comm.rank != rank:
        return model_to_mesh(None, comm, rank, gdim)
    with gmsh_session() as gmsh:
        gmsh.model.add(f"read {path.name}")
        gmsh.merge(str(path))
        try:
            return model_to_mesh(gmsh.model, comm, rank, gdim)
        finally:
            gmsh.model.remove()


# --------------------------------------------------------------------------------------------
# XDMF


def write_meshtags(xdmf: dolfinx.io.XDMFFile, tags, mesh: dolfinx.mesh.Mesh) -> None:
    """Write ``tags`` of ``mesh`` (the mesh must have been written to ``xdmf`` first)."""
    if _NEW:  # pragma: no cover
        xdmf.write_meshtags(tags, mesh.geometry)
    else:
        xdmf.write_meshtags(tags)


def write_mesh_xdmf(path: str | pathlib.Path, mesh: dolfinx.mesh.Mesh, cell_tags=None, facet_tags=None) -> None:
    """Write ``mesh`` with its cell and facet tags to ``path`` (``.xdmf`` + ``.h5``) for ParaView."""
    mesh.topology.create_connectivity(mesh.topology.dim - 1, mesh.topology.dim)
    with dolfinx.io.XDMFFile(mesh.comm, str(path), "w") as xdmf:
        xdmf.write_mesh(mesh)
        for tags in (cell_tags, facet_tags):
            if tags is not None:
                write_meshtags(xdmf, tags, mesh)


def read_mesh_xdmf(path: str | pathlib.Path, comm: MPI.Comm, mesh_name: str = "mesh",
                   cell_tags_name: str = "cell_tags", facet_tags_name: str = "facet_tags"):
    """Read what :func:`write_mesh_xdmf` wrote: ``(mesh, cell_tags, facet_tags)``."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file {str(path)!r} does not exist")
    with dolfinx.io.XDMFFile(comm, str(path), "r") as xdmf:
        mesh = xdmf.read_mesh(name=mesh_name)
        mesh.topology.create_connectivity(mesh.topology.dim - 1, mesh.topology.dim)
        cell_tags = xdmf.read_meshtags(mesh, cell_tags_name)
        facet_tags = xdmf.read_meshtags(mesh, facet_tags_name)
    return mesh, cell_tags, facet_tags


# --------------------------------------------------------------------------------------------
# point location


def colliding_cells(mesh: dolfinx.mesh.Mesh, points: np.ndarray) -> np.ndarray:
    """For each point (N, 3), one local cell that contains it, or -1."""
    import dolfinx.geometry as geometry

    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    tdim = mesh.topology.dim
    if _NEW:  # pragma: no cover
        tree = geometry.bb_tree(mesh, tdim)
        candidates = geometry.compute_collisions_points(tree, points)
    else:
        tree = geometry.BoundingBoxTree(mesh, tdim)
        candidates = geometry.compute_collisions(tree, points)
    colliding = geometry.compute_colliding_cells(mesh, candidates, points)
    cells = np.full(len(points), -1, dtype=np.int32)
    for i in range(len(points)):
        links = colliding.links(i)
        if len(links):
            cells[i] = links[0]
    return cells


# --------------------------------------------------------------------------------------------
# the JIT cache

def jit_cache_dir() -> pathlib.Path:
    """The folder where FFCx keeps the compiled forms and expressions."""
    options = dolfinx.jit.get_options() if _NEW else dolfinx.jit.get_parameters()
    return pathlib.Path(options["cache_dir"]).expanduser()


def remove_abandoned_jit_sources(older_than_s: float = 300.0, cache_dir: pathlib.Path | None = None) -> list[pathlib.Path]:
    """Remove the C sources that a killed compile left in FFCx's cache; returns those removed.

    FFCx claims a module by creating its ``.c`` file exclusively and marks it compiled with a
    ``.c.cached`` file beside it. A process killed in between (Ctrl-C or a time limit during the
    first compile of a form) leaves the ``.c`` alone, and every later compile of that form waits
    for the mark and fails with "JIT compilation timed out" until the file is removed by hand. A
    source without its mark older than ``older_than_s`` (s; a compile takes seconds, and FFCx's
    own waiters give up after 10 s) is such a leftover.
    """
    folder = jit_cache_dir() if cache_dir is None else pathlib.Path(cache_dir)
    removed = []
    now = time.time()
    try:
        sources = list(folder.glob("libffcx_*.c"))
    except OSError:
        return removed
    for source in sources:
        try:
            if (not source.with_suffix(".c.cached").exists()
                    and now - source.stat().st_mtime > older_than_s):
                source.unlink()
                removed.append(source)
        except FileNotFoundError:  # another process removed or finished it meanwhile
            continue
    for source in removed:
        logging.getLogger("dolfdens").warning("removed %s, left in the JIT cache by an interrupted compile", source)
    return removed


# once per process, before anything here compiles a form: every dolfdens module that builds forms
# goes through this one (the renderer, which must not load FEniCSx, does not)
remove_abandoned_jit_sources()

