"""Stable time increment of the central-difference scheme (docs/theory.md §4).

Two estimates of the largest eigenvalue ω²_max of M⁻¹K:

* element by element: ω²_max ≤ max_e λ_max(M_e⁻¹ K_e) (Irons' element eigenvalue theorem, since
  K = Σ K_e and the lumped M = Σ M_e) — cheap, always on the safe side;
* global: the largest eigenvalue of the symmetric M^{-1/2} K M^{-1/2} with the assembled
  stiffness, by SLEPc's Krylov–Schur (Lanczos) solver to a relative residual of 1e-8, checked by
  computing the residual r = A x − θ x of the returned pair: an eigenvalue of A lies within ‖r‖
  of θ, so θ + ‖r‖ is used (:func:`largest_eigenvalue`). It is the sharper (larger) increment.

Δt_crit = 2 / ω_max; the solver uses ``safety · Δt_crit``. Stiffness that contact penalties add
enters as an extra ω² bound (``k / m`` of the stiffest penalty spring on the lightest node).

The element matrices are built here in numpy from the P2 shape functions (6-node isoparametric
triangles, the nodes of the displacement space) and the per-cell stiffness — the small-strain
stiffness at the given nodal positions, so a deformed configuration can be passed. Units: µm, s,
MPa, kg.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from dolfdens import p2_element

#: Default safety factor on the critical increment.
DEFAULT_SAFETY = 0.9


def element_stiffness(node_coordinates: np.ndarray, stiffness: np.ndarray, quadrature_degree: int = 2) -> np.ndarray:
    """Small-strain stiffness matrices (n, 12, 12) of 6-node triangles, dofs ordered [u0x, u0y, u1x, ...].

    Parameters
    ----------
    node_coordinates
        (n, 6, 2) node positions (µm) in DOLFINx P2 order.
    stiffness
        (n, 3, 3) Voigt stiffness per element (MPa), [11, 22, 12] with engineering shear.
    """
    grad, weighted_jacobian = p2_element.physical_gradients(node_coordinates, max(quadrature_degree, 2))
    n, q = grad.shape[:2]
    B = np.zeros((n, q, 3, 12))
    B[:, :, 0, 0::2] = grad[..., 0]
    B[:, :, 1, 1::2] = grad[..., 1]
    B[:, :, 2, 0::2] = grad[..., 1]
    B[:, :, 2, 1::2] = grad[..., 0]
    scale = np.abs(weighted_jacobian)
    CB = np.matmul(stiffness[:, None], B)  # (n, q, 3, 12)
    return np.matmul(np.swapaxes(B, -1, -2) * scale[:, :, None, None], CB).sum(axis=1)


def element_omega2(node_coordinates: np.ndarray, stiffness: np.ndarray, element_mass: np.ndarray,
                   quadrature_degree: int = 2, hrz_weights: np.ndarray | None = None) -> np.ndarray:
    """λ_max(M_e⁻¹ K_e) per element (1/s²), with M_e the element's HRZ share of the lumped mass.

    ``element_mass`` is ρ_e A_e (kg).
    """
    if hrz_weights is None:
        hrz_weights = p2_element.hrz_weights()
    K = element_stiffness(node_coordinates, stiffness, quadrature_degree)
    inv_sqrt_m = 1.0 / np.sqrt(np.repeat(element_mass[:, None] * hrz_weights[None, :], 2, axis=1))  # (n, 12)
    A = K * inv_sqrt_m[:, :, None] * inv_sqrt_m[:, None, :]
    return np.linalg.eigvalsh(A)[:, -1]


def element_time_increments(node_coordinates, stiffness, element_mass, quadrature_degree: int = 2) -> np.ndarray:
    """Critical increment 2/ω_e of each element alone (s)."""
    return 2.0 / np.sqrt(element_omega2(node_coordinates, stiffness, element_mass, quadrature_degree))


@dataclasses.dataclass
class PowerIterationResult:
    omega2: float
    iterations: int
    converged: bool


def rough_start_vector(coordinates: np.ndarray, block_size: int = 2) -> np.ndarray:
    """A rough, deterministic vector (owned dofs) that excites every mode: a hash of the node positions.

    It depends on the geometry only, not on the mesh partition, so the power iteration (and so the
    time increment) is the same on any number of ranks.
    """
    x, y = coordinates[:, 0], coordinates[:, 1]
    values = [np.modf(np.abs(np.sin(12.9898 * x + 78.233 * y + 37.719 * c) * 43758.5453))[0] - 0.5
              for c in range(block_size)]
    return np.stack(values, axis=1).ravel()


def power_iteration_omega2(stiffness: PETSc.Mat, inverse_mass: PETSc.Vec, start: np.ndarray | None = None,
                           rtol: float = 1e-6, max_iterations: int = 500) -> PowerIterationResult:
    """Largest eigenvalue of M⁻¹K by power iteration on M^{-1/2} K M^{-1/2} (1/s²).

    The Rayleigh quotient of the symmetric operator never exceeds the true λ_max and converges to
    it; iteration stops when it changes by less than ``rtol`` relative between iterations.
    ``start`` (owned entries) should excite all modes, e.g. :func:`rough_start_vector`; the default
    is a hash of the global dof index.
    """
    scale = inverse_mass.copy()
    scale.sqrtabs()
    x = stiffness.createVecRight()
    if start is None:
        lo, hi = x.getOwnershipRange()
        index = np.arange(lo, hi, dtype=float)
        x.array[:] = np.modf(np.sin(index * 12.9898 + 78.233) * 43758.5453)[0] - 0.5
    else:
        x.array[:] = start
    y = x.duplicate()
    z = x.duplicate()
    x.scale(1.0 / x.norm())
    previous = 0.0
    omega2 = 0.0
    for iteration in range(1, max_iterations + 1):
        y.pointwiseMult(scale, x)
        stiffness.mult(y, z)
        z.pointwiseMult(scale, z)
        omega2 = x.dot(z)
        norm = z.norm()
        if norm == 0.0:
            return PowerIterationResult(0.0, iteration, True)
        z.copy(x)
        x.scale(1.0 / norm)
        if iteration > 5 and abs(omega2 - previous) <= rtol * abs(omega2):
            return PowerIterationResult(float(omega2), iteration, True)
        previous = omega2
    return PowerIterationResult(float(omega2), max_iterations, False)


@dataclasses.dataclass
class EigenEstimate:
    """The largest eigenvalue of M⁻¹A (1/s²) as an upper estimate θ + ‖r‖, with its solve.

    Attributes
    ----------
    omega2
        θ + ‖r‖: the Ritz value plus the norm of its residual (1/s²).
    ritz_value
        θ, the converged Ritz value (1/s²).
    residual
        ‖A x − θ x‖ for the unit Ritz vector x (1/s²).
    iterations
        Iterations of the eigen-solver.
    converged
        Whether the solver converged to its tolerance.
    """

    omega2: float
    ritz_value: float
    residual: float
    iterations: int
    converged: bool


def largest_symmetric_eigensolver(operator: PETSc.Mat, start: PETSc.Vec | None, rtol: float, max_iterations: int):
    """A SLEPc Krylov–Schur solver, set up but not run, for the largest (algebraic) eigenvalue of the
    symmetric ``operator`` (an assembled or a python matrix), started from ``start`` (None:
    SLEPc's random start, which depends on the partition). The caller destroys it."""
    from slepc4py import SLEPc

    eps = SLEPc.EPS().create(operator.getComm())
    eps.setOperators(operator)
    eps.setProblemType(SLEPc.EPS.ProblemType.HEP)
    eps.setType(SLEPc.EPS.Type.KRYLOVSCHUR)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.LARGEST_REAL)
    eps.setDimensions(1)
    eps.setTolerances(rtol, max_iterations)
    if start is not None:
        eps.setInitialSpace([start])
    return eps


def largest_eigenvalue(operator: PETSc.Mat, inverse_mass: PETSc.Vec, start: np.ndarray | None = None,
                       rtol: float = 1e-8, max_iterations: int = 2000) -> EigenEstimate:
    """Largest (algebraic) eigenvalue of M⁻¹A for a symmetric ``operator`` A and diagonal M (1/s²).

    Solved on the symmetric M^{-1/2} A M^{-1/2} with SLEPc's Krylov–Schur method (collective),
    started from ``start`` (owned entries; e.g. :func:`rough_start_vector`, so that the result
    does not depend on the partition beyond round-off). The residual of the returned pair is
    computed here, not taken from the solver, and added to the Ritz value.
    """
    scale = inverse_mass.copy()
    scale.sqrtabs()
    A = operator.copy()
    A.diagonalScale(scale, scale)
    x = A.createVecRight()
    vector, residual = A.createVecRight(), A.createVecLeft()
    if start is not None:
        x.array[:] = start
        x.scale(1.0 / x.norm())
    eps = largest_symmetric_eigensolver(A, None if start is None else x, rtol, max_iterations)
    try:
        eps.solve()
        iterations = eps.getIterationNumber()
        if eps.getConverged() < 1:
            return EigenEstimate(np.nan, np.nan, np.inf, iterations, False)
        theta = eps.getEigenpair(0, vector).real
        vector.scale(1.0 / vector.norm())
        A.mult(vector, residual)
        residual.axpy(-theta, vector)
        norm = residual.norm()
        return EigenEstimate(float(theta + norm), float(theta), float(norm), int(iterations), True)
    finally:
        # every PETSc object freed here: called at every few increment refreshes of a run, and
        # what the garbage collector left of it added up (1.2 MB a call on the small EW section)
        for obj in (eps, A, x, vector, residual, scale):
            obj.destroy()


def critical_time_increment(omega2: float, extra_omega2: float = 0.0) -> float:
    """Δt_crit = 2 / sqrt(ω²_material + ω²_extra) (s); the extra term is, e.g., contact penalties."""
    total = omega2 + extra_omega2
    if not total > 0:
        raise ValueError(f"the largest eigenvalue must be positive, got {total!r}")
    return 2.0 / np.sqrt(total)


def global_max(comm: MPI.Comm, values: np.ndarray) -> float:
    local = float(np.max(values)) if len(values) else -np.inf
    return comm.allreduce(local, op=MPI.MAX)
