"""Health of an explicit run: deformation measures at the points that matter, the checks that stop
a run (NaN/Inf, an inverted element, a broken energy balance) and where they name the trouble.

The checks only *find* a problem and say where it is; stopping the run — saving the last good
state and raising :class:`dolfdens.errors.SimulationAborted` — is the stepper's job.
Units: µm, pJ.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

import dolfinx
import dolfinx.fem
from dolfdens import p2_element
from dolfdens.meshing import tags
from dolfdens.model.dofs import node_dofs
from dolfdens.native.kinematics import CompiledKinematics
from dolfdens.native.loader import choose_compiled
from dolfdens.solvers.energies import EnergyRecord

class DeformationProbe:
    """det F of every owned cell at the quadrature points of the internal force, at those of the
    inversion barrier's rule, and at the six nodes (:func:`dolfdens.p2_element.evaluation_points`).

    det F comes from the nodal displacements and the reference gradients of the shape functions
    at those points (F = I + Σ_a u_a ⊗ ∂N_a/∂X, :func:`dolfdens.p2_element.deformation_gradients`):
    UFL's ``det(I + grad u)``, which the tests compare it with, without tabulating the element at
    every check.

    Parameters
    ----------
    u
        The displacement Function (µm) the solver steps.
    quadrature_degree
        Degree of the internal force's rule.
    n_cells
        Number of owned cells.
    cell_nodes
        (local cells, 6) node indices.
    reference_positions
        (local nodes, 2) reference positions (µm).
    barrier_degree
        Degree of the barrier's rule (None: no barrier). Its ln J must see J > 0: an element can
        invert between the internal force's points and its nodes, where only these points lie.
    kernel
        ``"auto"`` (the compiled :mod:`dolfdens.native.kinematics` where it builds on every rank,
        else numpy), ``"native"`` or ``"numpy"`` (the reference).
    """

    def __init__(self, u: dolfinx.fem.Function, quadrature_degree: int, n_cells: int, cell_nodes: np.ndarray,
                 reference_positions: np.ndarray, barrier_degree: int | None = None, kernel: str = "auto"):
        self.u = u
        more = () if barrier_degree is None else (barrier_degree,)
        self.points = p2_element.evaluation_points(quadrature_degree, *more)
        nodes = np.asarray(cell_nodes[:n_cells])
        #: ∂N/∂X (cells, points, 6, 2) and det ∂X/∂ξ (cells, points) at the points, on the
        #: reference mesh (the element tangents read the rules' points of the same arrays)
        self.gradients, self.reference_det = p2_element.gradients_at(reference_positions[nodes], self.points)
        self._cell_dofs = node_dofs(nodes)
        self.compiled = choose_compiled(CompiledKinematics.load, kernel, u.function_space.mesh.comm, "kinematics")

    def jacobians(self, cells: np.ndarray | None = None) -> np.ndarray:
        """det F at the quadrature points and the six nodes of every owned cell (or of ``cells``),
        (cells, points)."""
        gradients, dofs = self.gradients, self._cell_dofs
        if cells is not None:
            cells = np.asarray(cells, dtype=np.int64)
            gradients, dofs = np.ascontiguousarray(gradients[cells]), dofs[cells]
        displacement = self.u.x.array[dofs].reshape(len(dofs), 6, 2)
        if self.compiled is not None:
            return self.compiled.jacobians(gradients, displacement)
        F = p2_element.deformation_gradients(gradients, displacement)
        return F[..., 0, 0] * F[..., 1, 1] - F[..., 0, 1] * F[..., 1, 0]


class CellLocator:
    """Names a local cell for a message: 'tracheid 12 at (x, y) µm' or 'the CML at …'.

    Parameters
    ----------
    cell_nodes
        (local cells, 6) node indices of every local cell.
    reference_positions
        (local nodes, 2) reference positions (µm).
    cell_tags
        The tissue's cell tags (None: cells are named by index).
    """

    def __init__(self, cell_nodes: np.ndarray, reference_positions: np.ndarray, cell_tags=None):
        self.cell_nodes = cell_nodes
        self.reference_positions = reference_positions
        self.cell_tags = cell_tags

    def describe(self, cell: int, displacement: np.ndarray) -> str:
        """Where ``cell`` is, at its current centre (``displacement`` is the flat local u, µm)."""
        nodes = self.cell_nodes[cell]
        centre = (self.reference_positions + displacement.reshape(-1, 2))[nodes].mean(axis=0)
        where = f"cell {cell}"
        if self.cell_tags is not None:
            tag_values = np.asarray(self.cell_tags.values)
            tag_cells = np.asarray(self.cell_tags.indices)
            match = np.nonzero(tag_cells == cell)[0]
            if len(match):
                value = int(tag_values[match[0]])
                where = f"tracheid {tags.tracheid_id(value)}" if tags.is_tracheid_tag(value) else "the CML"
        if not np.all(np.isfinite(centre)):  # the motion blew up there: say where it was
            centre = self.reference_positions[nodes].mean(axis=0)
            return f"{where} at ({centre[0]:.2f}, {centre[1]:.2f}) µm in the undeformed section"
        return f"{where} at ({centre[0]:.2f}, {centre[1]:.2f}) µm"

    def cell_of_node(self, node: int) -> int:
        """The first local cell that holds ``node``."""
        return int(np.nonzero((self.cell_nodes == node).any(axis=1))[0][0])


def inversion_problem(comm: MPI.Comm, J_min_cell: np.ndarray, min_jacobian: float, warn_jacobian: float,
                      describe, warn: bool = True) -> tuple[str | None, str | None]:
    """An inverted element (det F ≤ ``min_jacobian``) anywhere, or with ``warn`` one close to it
    (det F below ``warn_jacobian``), named by ``describe(cell)`` (collective).

    ``J_min_cell`` is each owned cell's smallest det F. Returns (problem, warning): the problem
    that stops the run, or else a warning for the near-inverted element (either may be None).
    """
    local_min = float(J_min_cell.min()) if len(J_min_cell) else np.inf
    worst = comm.allreduce((local_min, comm.rank), op=MPI.MINLOC)
    if worst[0] <= min_jacobian or (warn and worst[0] < warn_jacobian):
        place = describe(int(np.argmin(J_min_cell))) if comm.rank == worst[1] else None
        place = comm.bcast(place, root=worst[1])
        if worst[0] <= min_jacobian:
            return f"element inverted (det F = {worst[0]:.3g} ≤ {min_jacobian:g}) in {place}", None
        return None, f"near-inverted element (det F = {worst[0]:.3g}) in {place}"
    return None, None


def non_finite_problem(comm: MPI.Comm, u: np.ndarray, v: np.ndarray, locator: CellLocator,
                       n_cells: int) -> str | None:
    """NaN/Inf in the displacement or velocity anywhere, named by place (collective)."""
    finite = bool(np.isfinite(u).all() and np.isfinite(v).all())
    if comm.allreduce(finite, op=MPI.LAND):
        return None
    bad_rank = comm.allreduce(comm.rank if not finite else comm.size, op=MPI.MIN)
    place = None
    if comm.rank == bad_rank:
        bad_dof = int(np.nonzero(~np.isfinite(u) | ~np.isfinite(v))[0][0])
        node = bad_dof // 2
        cell = locator.cell_of_node(node)
        place = locator.describe(cell, u) if cell < n_cells else f"node {node}"
    place = comm.bcast(place, root=bad_rank)
    return f"NaN/Inf in the displacement or velocity near {place} (the increment may be unstable)"


def energy_balance_problem(record: EnergyRecord, largest_energy: float, tolerance: float | None,
                           floor: float, check_after: int) -> str | None:
    """A balance error above ``tolerance`` of ``largest_energy`` (pJ), once the run is past
    ``check_after`` steps and the energies above ``floor`` (pJ); None when all is well."""
    if tolerance is None or largest_energy < floor or record.step < check_after:
        return None
    if abs(record.balance_error) > tolerance * largest_energy:
        return (f"energy balance error {record.balance_error:.4g} pJ is {abs(record.balance_error) / largest_energy:.1%} "
                f"of the largest energy ({largest_energy:.4g} pJ), above the {tolerance:.0%} allowed")
    return None
