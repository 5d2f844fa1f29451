"""Small meshes and boundary-dof helpers shared by the mechanics tests."""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

import dolfinx
import dolfinx.fem
from dolfdens import _compat, units
from dolfdens.model import materials

#: Cell-wall-like isotropic test material: E = 10 GPa, ν = 0.3 (MPa), 1500 kg/m³.
E_TEST = 1.0e4
NU_TEST = 0.3
RHO_TEST = units.density_to_internal(1500.0)


def rectangle(comm: MPI.Comm, length: float, height: float, nx: int, ny: int, diagonal="right"):
    """[0, length] × [0, height] (µm) in 2·nx·ny triangles (P1 geometry)."""
    kind = {"right": dolfinx.mesh.DiagonalType.right, "crossed": dolfinx.mesh.DiagonalType.crossed}[diagonal]
    return dolfinx.mesh.create_rectangle(comm, [np.array([0.0, 0.0]), np.array([length, height])], [nx, ny],
                                         dolfinx.mesh.CellType.triangle, diagonal=kind)


def curved_square(comm: MPI.Comm, size: float = 10.0, h: float = 2.5):
    """A square with a circular hole meshed by gmsh in 6-node triangles (P2 geometry)."""
    model = None
    session = None
    if comm.rank == 0:
        session = _compat.gmsh_session()
        gmsh = session.__enter__()
        gmsh.model.add("curved")
        square = gmsh.model.occ.addRectangle(0, 0, 0, size, size)
        hole = gmsh.model.occ.addDisk(size / 2, size / 2, 0, size / 5, size / 5)
        gmsh.model.occ.cut([(2, square)], [(2, hole)])
        gmsh.model.occ.synchronize()
        surfaces = [tag for _, tag in gmsh.model.getEntities(2)]
        gmsh.model.addPhysicalGroup(2, surfaces, 1)
        gmsh.option.setNumber("Mesh.CharacteristicLengthMax", h)
        gmsh.model.mesh.generate(2)
        gmsh.model.mesh.setOrder(2)
        model = gmsh.model
    mesh, cell_tags, _ = _compat.model_to_mesh(model, comm, 0, gdim=2)
    if session is not None:
        session.__exit__(None, None, None)
    return mesh


def component_dofs(V, component: int, marker) -> np.ndarray:
    """Local dof indices (into the flat u.x.array) of one component on boundary facets where ``marker``."""
    mesh = V.mesh
    mesh.topology.create_connectivity(1, 2)
    facets = dolfinx.mesh.locate_entities_boundary(mesh, 1, marker)
    Vc, _ = V.sub(component).collapse()
    return np.asarray(dolfinx.fem.locate_dofs_topological((V.sub(component), Vc), 1, facets)[0], dtype=np.int32)


def owned_dof_count(V) -> int:
    return V.dofmap.index_map.size_local * V.dofmap.index_map_bs


def interpolate_vector(V, function) -> dolfinx.fem.Function:
    u = dolfinx.fem.Function(V)
    u.interpolate(function)
    return u


def isotropic_stiffness():
    return materials.isotropic_plane_strain(E_TEST, NU_TEST)


def orthotropic_wall_stiffness():
    """A cell-wall-like orthotropic plane-strain stiffness in wall axes (MPa): stiff along the wall."""
    return np.array([[12000.0, 2500.0, 0.0], [2500.0, 5000.0, 0.0], [0.0, 0.0, 1500.0]])


def gmsh_mesh(comm: MPI.Comm, build, h: float):
    """Mesh a gmsh OCC geometry made by ``build(gmsh)`` in 6-node triangles on rank 0 and distribute it.

    ``build`` adds the geometry and its physical groups (cells and facets).
    """
    model = None
    session = None
    if comm.rank == 0:
        session = _compat.gmsh_session()
        gmsh = session.__enter__()
        gmsh.model.add("test")
        build(gmsh)
        gmsh.option.setNumber("Mesh.CharacteristicLengthMax", h)
        gmsh.option.setNumber("Mesh.CharacteristicLengthMin", h / 4)
        gmsh.model.mesh.generate(2)
        gmsh.model.mesh.setOrder(2)
        model = gmsh.model
    try:
        return _compat.model_to_mesh(model, comm, 0, gdim=2)
    finally:
        if session is not None:
            session.__exit__(None, None, None)


def block_geometry(width: float, height: float):
    """A rectangle with its cells tagged 1 and its whole boundary tagged 1 (the outer boundary)."""
    def build(gmsh):
        surface = gmsh.model.occ.addRectangle(0, 0, 0, width, height)
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(2, [surface], 1)
        curves = [abs(t) for _, t in gmsh.model.getBoundary([(2, surface)], oriented=False)]
        gmsh.model.addPhysicalGroup(1, curves, 1)
    return build


def ring_geometry(radius_out: float, radius_in: float, center=(0.0, 0.0)):
    """An annulus: cells tagged 1001 (tracheid 1), outer boundary tagged 1, lumen tagged 1001."""
    def build(gmsh):
        outer = gmsh.model.occ.addDisk(center[0], center[1], 0, radius_out, radius_out)
        inner = gmsh.model.occ.addDisk(center[0], center[1], 0, radius_in, radius_in)
        (surface_dim_tag,), _ = gmsh.model.occ.cut([(2, outer)], [(2, inner)])
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(2, [surface_dim_tag[1]], 1001)
        curves = [abs(t) for _, t in gmsh.model.getBoundary([surface_dim_tag], oriented=False)]
        lengths = {c: gmsh.model.occ.getMass(1, c) for c in curves}
        outer_curve = max(lengths, key=lengths.get)
        gmsh.model.addPhysicalGroup(1, [outer_curve], 1)
        gmsh.model.addPhysicalGroup(1, [c for c in curves if c != outer_curve], 1001)
    return build


def hollow_square_geometry(size: float, wall: float, corner_radius: float):
    """A square tube: outer square, inner rounded square lumen (cell tag 1001, lumen facet tag 1001)."""
    def build(gmsh):
        outer = gmsh.model.occ.addRectangle(0, 0, 0, size, size)
        inner = gmsh.model.occ.addRectangle(wall, wall, 0, size - 2 * wall, size - 2 * wall, roundedRadius=corner_radius)
        (surface_dim_tag,), _ = gmsh.model.occ.cut([(2, outer)], [(2, inner)])
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(2, [surface_dim_tag[1]], 1001)
        curves = [abs(t) for _, t in gmsh.model.getBoundary([surface_dim_tag], oriented=False)]
        inner_curves = []
        for c in curves:
            x0, y0, _, x1, y1, _ = gmsh.model.getBoundingBox(1, c)
            if min(x0, y0) > wall / 2 and max(x1, y1) < size - wall / 2:
                inner_curves.append(c)
        gmsh.model.addPhysicalGroup(1, [c for c in curves if c not in inner_curves], 1)
        gmsh.model.addPhysicalGroup(1, inner_curves, 1001)
    return build


def dense_array(matrix) -> np.ndarray:
    """A PETSc matrix as a dense NumPy array (a copy; ``matrix`` is left as it is).

    ``Mat.convert`` without ``out`` converts in place, and the array ``getDenseArray`` hands out
    is a view into the dense matrix's memory, freed with it: on a temporary matrix (petsc4py 3.22)
    the view outlives it and reads garbage. So: convert into a new matrix, copy, destroy it.
    """
    from petsc4py import PETSc

    dense = matrix.convert("dense", out=PETSc.Mat())
    array = np.array(dense.getDenseArray(), copy=True)
    dense.destroy()
    return array


def dense_damped_critical(K: np.ndarray, C: np.ndarray | None, m: np.ndarray, mass_damping: float = 0.0,
                          extra_omega2: float = 0.0) -> float:
    """The critical increment (s) of the central-difference scheme with the damping at v_{n−½}, from
    dense matrices: the root of λ_max(M⁻¹(Δt²K/4 + ΔtC/2)) + Δt²ω²_extra/4 + Δtα/2 = 1 (the scheme
    is stable while M − Δt²K/4 − Δt(C + αM)/2 is positive definite; the tests check this against the
    spectral radius of the scheme's amplification matrix)."""
    from scipy.optimize import brentq

    scale = 1.0 / np.sqrt(np.outer(m, m))
    K_hat = K * scale
    C_hat = np.zeros_like(K_hat) if C is None else C * scale

    def excess(dt):
        return (np.linalg.eigvalsh(0.25 * dt * dt * K_hat + 0.5 * dt * C_hat)[-1]
                + 0.25 * dt * dt * extra_omega2 + 0.5 * dt * mass_damping - 1.0)

    undamped = 2.0 / np.sqrt(np.linalg.eigvalsh(K_hat)[-1] + extra_omega2)
    return brentq(excess, 1e-6 * undamped, undamped * (1 + 1e-9), xtol=1e-14 * undamped, rtol=1e-14)


def amplification_radius(K: np.ndarray, C: np.ndarray | None, m: np.ndarray, dt: float,
                         mass_damping: float = 0.0) -> float:
    """Spectral radius of the solver's step on (u_n, v_{n−½}) for M ü + (C + αM) u̇ + K u = 0:
    v_{n+½} = v_{n−½} − Δt M⁻¹(K u_n + (C + αM) v_{n−½}), u_{n+1} = u_n + Δt v_{n+½}."""
    n = len(m)
    damping = (np.zeros((n, n)) if C is None else C / m[:, None]) + mass_damping * np.eye(n)
    stiffness = K / m[:, None]
    velocity = np.hstack([-dt * stiffness, np.eye(n) - dt * damping])
    position = np.hstack([np.eye(n), np.zeros((n, n))]) + dt * velocity
    return float(np.abs(np.linalg.eigvals(np.vstack([position, velocity]))).max())
