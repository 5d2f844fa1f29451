"""Lumped (diagonal, positive) mass for 6-node triangles, and mass scaling (docs/theory.md §4).

Row-sum lumping of the consistent P2 mass puts zero (or negative) mass on the corners, so
dolfdens uses the HRZ diagonal scaling: of an element's mass m_e, 1/19 goes to each corner node
and 16/57 to each mid-side node (Hinton, Rock & Zienkiewicz 1976; exact HRZ for straight-sided
triangles, and the same split is used on curved ones, where it stays positive and conserves m_e).
m_e = ρ_e · A_e with A_e the element's area integrated on its (possibly curved) geometry.

Mass scaling, as ABAQUS does it: a fixed factor on the whole model, and/or scaling only the
elements whose stable increment is below a target (their density times (Δt_target/Δt_e)²).

Units: density kg/µm³ (enter kg/m³ through :func:`dolfdens.units.density_to_internal`),
mass kg (per µm of depth), time s.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat, p2_element
from dolfdens.errors import InputError


@dataclasses.dataclass
class LumpedMass:
    """The diagonal mass as a ghosted PETSc vector on the displacement space, and its report.

    ``vector`` holds the nodal mass for each dof (both components of a node carry the node's
    mass); ``inverse`` its reciprocal. Masses in kg (per µm of depth).
    """

    vector: PETSc.Vec
    inverse: PETSc.Vec
    physical_mass: float
    total_mass: float
    element_density: np.ndarray  # (local cells,) density after scaling, kg/µm³

    @property
    def added_mass(self) -> float:
        """Mass added by scaling, kg (per µm of depth)."""
        return self.total_mass - self.physical_mass

    @property
    def added_fraction(self) -> float:
        return self.added_mass / self.physical_mass

    def report(self) -> dict:
        return {"physical_mass_kg": self.physical_mass, "total_mass_kg": self.total_mass,
                "added_mass_kg": self.added_mass, "added_fraction": self.added_fraction}


def cell_areas(mesh: dolfinx.mesh.Mesh) -> np.ndarray:
    """Area of every local cell (owned and ghost), µm², integrated on the curved geometry."""
    Q = _compat.function_space(mesh, "DG", 0)
    areas = dolfinx.fem.Function(Q)
    form = dolfinx.fem.form(ufl.TestFunction(Q) * ufl.dx(metadata={"quadrature_degree": 4}))
    with _compat.borrowed_petsc_vec(areas) as vec:
        dolfinx.fem.petsc.assemble_vector(vec, form)
    areas.x.scatter_forward()
    return areas.x.array.copy()


def _num_owned_cells(mesh) -> int:
    return mesh.topology.index_map(mesh.topology.dim).size_local


def lumped_mass(V: dolfinx.fem.FunctionSpace, element_density: np.ndarray | float,
                physical_density: np.ndarray | float | None = None, areas: np.ndarray | None = None) -> LumpedMass:
    """Assemble the HRZ lumped mass of the P2 vector space ``V``.

    Parameters
    ----------
    V
        P2 vector displacement space (6 nodes per triangle).
    element_density
        Density per local cell (owned and ghost, kg/µm³), or one value for all — after any mass
        scaling.
    physical_density
        The unscaled density (same shapes) for the added-mass report; defaults to ``element_density``.
    areas
        The local cells' areas (µm², :func:`cell_areas`) when the caller has them: assembled here
        otherwise.

    The vectors belong to the caller, who destroys them when they are replaced (PETSc vectors
    made from a Function's are not freed by the garbage collector in dolfinx 0.5).
    """
    mesh = V.mesh
    dofmap = _compat.dofmap_array(V)
    if dofmap.shape[1] != 6:
        raise InputError(f"HRZ lumping is defined here for 6-node triangles; this space has "
                         f"{dofmap.shape[1]} nodes per cell")
    n_owned = _num_owned_cells(mesh)
    areas = cell_areas(mesh) if areas is None else np.asarray(areas, dtype=float)
    density = np.broadcast_to(np.asarray(element_density, dtype=float), areas.shape).copy()
    if np.any(~np.isfinite(density)) or np.any(density <= 0):
        raise InputError("element densities must be positive and finite (kg/µm³)")
    physical = density if physical_density is None else np.broadcast_to(
        np.asarray(physical_density, dtype=float), areas.shape)
    element_mass = density[:n_owned] * areas[:n_owned]
    weights = p2_element.hrz_weights()
    node_mass = dolfinx.fem.Function(V)
    bs = V.dofmap.index_map_bs
    n_nodes = V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts
    nodal = np.bincount(dofmap[:n_owned].ravel(), weights=(element_mass[:, None] * weights).ravel(),
                        minlength=n_nodes)
    node_mass.x.array[:] = np.repeat(nodal, bs)
    _compat.scatter_reverse_add(node_mass.x)
    node_mass.x.scatter_forward()
    with _compat.borrowed_petsc_vec(node_mass) as wrapped:
        vector = wrapped.copy()
    if vector.min()[1] <= 0:
        raise InputError("a node has no mass: every node of the displacement space must belong to a cell")
    inverse = vector.copy()
    inverse.reciprocal()
    for vec in (vector, inverse):
        vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    comm = mesh.comm
    total = comm.allreduce(float(element_mass.sum()), op=MPI.SUM)
    physical_total = comm.allreduce(float((physical[:n_owned] * areas[:n_owned]).sum()), op=MPI.SUM)
    return LumpedMass(vector, inverse, physical_total, total, density)


def scaled_density(density: np.ndarray, element_dt: np.ndarray | None = None,
                   factor: float = 1.0, target_dt: float | None = None) -> np.ndarray:
    """Density per cell after mass scaling (kg/µm³).

    Parameters
    ----------
    density
        Physical density per cell, kg/µm³.
    element_dt
        Stable increment of each cell at the physical density, s (needed for ``target_dt``).
    factor
        Fixed mass-scaling factor on the whole model (the study uses 1e12).
    target_dt
        Scale (after ``factor``) only the cells whose stable increment is below ``target_dt`` (s),
        to exactly ``target_dt``: their density is multiplied by (target_dt / dt_e)².
    """
    if not factor >= 1.0:
        raise InputError(f"mass scaling factor {factor!r} must be ≥ 1")
    scaled = np.asarray(density, dtype=float) * factor
    if target_dt is not None:
        if not target_dt > 0:
            raise InputError(f"target time increment {target_dt!r} must be positive (s)")
        if element_dt is None:
            raise InputError("scaling to a target increment needs the element increments")
        dt_after_factor = np.asarray(element_dt) * np.sqrt(factor)  # dt ∝ sqrt(ρ)
        ratio = np.where(dt_after_factor < target_dt, (target_dt / dt_after_factor) ** 2, 1.0)
        scaled = scaled * ratio
    return scaled
