"""Stable time increment of the central-difference scheme (SPEC §4).

Two estimates of the largest eigenvalue ω²_max of M⁻¹K:

* element by element: ω²_max ≤ max_e λ_max(M_e⁻¹ K_e) (Irons' element eigenvalue theorem, since
  K = Σ K_e and the lumped M = Σ M_e) — cheap, always on the safe side;
* global: power iteration on the symmetric M^{-1/2} K M^{-1/2} with the assembled stiffness; its
  Rayleigh quotient approaches ω²_max from below, so it is the sharper (larger) increment.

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

#: Default safety factor on the critical increment.
DEFAULT_SAFETY = 0.9


def p2_reference_gradients(points: np.ndarray) -> np.ndarray:
    """Gradients of the six P2 shape functions at reference points (q, 6, 2), DOLFINx node order.

    Reference triangle (0,0), (1,0), (0,1); nodes v0, v1, v2, then mid-sides of edges (v1,v2),
    (v0,v2), (v0,v1). With L0 = 1 − x − y, L1 = x, L2 = y: N_vi = Li(2Li − 1), N_e0 = 4 L1 L2,
    N_e1 = 4 L0 L2, N_e2 = 4 L0 L1.
    """
    x, y = np.asarray(points, dtype=float).T
    L0, L1, L2 = 1.0 - x - y, x, y
    dL = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])  # ∇L0, ∇L1, ∇L2
    L = np.stack([L0, L1, L2], axis=1)  # (q, 3)
    grads = np.empty((len(x), 6, 2))
    for i in range(3):
        grads[:, i] = (4.0 * L[:, i] - 1.0)[:, None] * dL[i]
    for k, (i, j) in enumerate([(1, 2), (0, 2), (0, 1)]):
        grads[:, 3 + k] = 4.0 * (L[:, i, None] * dL[j] + L[:, j, None] * dL[i])
    return grads


def triangle_quadrature(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature points (q, 2) and weights (q,) on the reference triangle (area 1/2)."""
    import basix

    points, weights = basix.make_quadrature(basix.CellType.triangle, degree)
    return np.asarray(points, dtype=float), np.asarray(weights, dtype=float)


def element_stiffness(node_coordinates: np.ndarray, stiffness: np.ndarray, quadrature_degree: int = 2) -> np.ndarray:
    """Small-strain stiffness matrices (n, 12, 12) of 6-node triangles, dofs ordered [u0x, u0y, u1x, ...].

    Parameters
    ----------
    node_coordinates
        (n, 6, 2) node positions (µm) in DOLFINx P2 order.
    stiffness
        (n, 3, 3) Voigt stiffness per element (MPa), [11, 22, 12] with engineering shear.
    """
    points, weights = triangle_quadrature(max(quadrature_degree, 2))
    dN = p2_reference_gradients(points)  # (q, 6, 2)
    J = np.einsum("eak,qal->eqkl", node_coordinates, dN)  # (n, q, 2, 2): dx_k / dX_l
    detJ = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    J_inv = np.linalg.inv(J)
    grad = np.einsum("qal,eqlk->eqak", dN, J_inv)  # (n, q, 6, 2): dN_a / dx_k
    n, q = grad.shape[:2]
    B = np.zeros((n, q, 3, 12))
    B[:, :, 0, 0::2] = grad[..., 0]
    B[:, :, 1, 1::2] = grad[..., 1]
    B[:, :, 2, 0::2] = grad[..., 1]
    B[:, :, 2, 1::2] = grad[..., 0]
    scale = weights[None, :] * np.abs(detJ)
    CB = np.matmul(stiffness[:, None], B)  # (n, q, 3, 12)
    return np.matmul(np.swapaxes(B, -1, -2) * scale[:, :, None, None], CB).sum(axis=1)


def element_omega2(node_coordinates: np.ndarray, stiffness: np.ndarray, element_mass: np.ndarray,
                   quadrature_degree: int = 2, hrz_weights: np.ndarray | None = None) -> np.ndarray:
    """λ_max(M_e⁻¹ K_e) per element (1/s²), with M_e the element's HRZ share of the lumped mass.

    ``element_mass`` is ρ_e A_e (kg).
    """
    from dolfdens.model.mass import HRZ_CORNER, HRZ_MIDSIDE

    if hrz_weights is None:
        hrz_weights = np.array([HRZ_CORNER] * 3 + [HRZ_MIDSIDE] * 3)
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


def critical_time_increment(omega2: float, extra_omega2: float = 0.0) -> float:
    """Δt_crit = 2 / sqrt(ω²_material + ω²_extra) (s); the extra term is, e.g., contact penalties."""
    total = omega2 + extra_omega2
    if not total > 0:
        raise ValueError(f"the largest eigenvalue must be positive, got {total!r}")
    return 2.0 / np.sqrt(total)


def global_max(comm: MPI.Comm, values: np.ndarray) -> float:
    local = float(np.max(values)) if len(values) else -np.inf
    return comm.allreduce(local, op=MPI.MAX)
