"""Element estimates of the stable increment from each cell's *current* tangent stiffness.

Irons' element theorem bounds the largest eigenvalue of M⁻¹K by the largest of the cells' own,
λ_max(M_e⁻¹ K_e), when K = Σ K_e and the lumped M = Σ M_e. With a large-strain law K_e is the
tangent at the current state: in the total-Lagrangian form

    K_e = Σ_q w_q B_qᵀ A(F_q) B_q,     A = ∂P/∂F  (the first elasticity tensor: material and
                                                   geometric stiffness together),

with B_q the reference gradients of the shape functions (they never change) and A the second
derivative of the law's energy, taken by UFL (the law's one definition; the inversion barrier on
its own rule where the model carries it). A cell's λ_max depends on its deformation only through
FᵀF (rotations leave it unchanged), so it is computed again only once FᵀF at one of the cell's
points has moved by more than :attr:`ElementTangents.DRIFT` (relative) since the last evaluation;
in between, the last value is used with a margin that covers such a change
(:attr:`ElementTangents.MARGIN_PER_DRIFT`). A drifted cell whose value with its margin stays
far below the stiffest cell's (:attr:`ElementTangents.RELEVANT`) keeps that bound instead: it
cannot set the increment. So the increment follows the tangent of every cell that can set it —
which for the Hencky law grows like (1 − ln λ)/λ² under compression — at a cost that is a small
fraction of the steps.

Units: µm, MPa, kg, 1/s².
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

import dolfinx
import dolfinx.fem
from dolfdens import _compat, p2_element
from dolfdens.log import get_logger
from dolfdens.model import materials
from dolfdens.model.dofs import node_dofs
from dolfdens.native.element_tangent import CompiledElementTangent
from dolfdens.native.kinematics import CompiledKinematics
from dolfdens.native.loader import choose_compiled

logger = get_logger("explicit")


def element_stiffness(gradients: np.ndarray, weights: np.ndarray, elasticity: np.ndarray) -> np.ndarray:
    """K_e = Σ_q w_q B_qᵀ A_q B_q, (n, 12, 12) in the dof order [u0x, u0y, u1x, …].

    ``gradients`` (n, q, 6, 2) are ∂N/∂X, ``weights`` (n, q) the quadrature weights times
    |det ∂X/∂ξ|, ``elasticity`` (n, q, 16) A_iJkL.
    """
    n, q = weights.shape
    # B[(i, J), (a, k)] = δ_ik ∂N_a/∂X_J: how F_iJ changes with the node displacement u_ak; as
    # batched matrix products this is 15–20 × faster than the same sum by einsum
    B = np.zeros((n, q, 2, 2, 6, 2))
    for i in range(2):
        B[:, :, i, :, :, i] = gradients.transpose(0, 1, 3, 2)
    B = B.reshape(n, q, 4, 12)
    AB = elasticity.reshape(n, q, 4, 4) @ B
    weighted = (weights[:, :, None, None] * B).reshape(n, 4 * q, 12)
    return weighted.transpose(0, 2, 1) @ AB.reshape(n, 4 * q, 12)


def inverse_sqrt_dof_mass(element_mass: np.ndarray) -> np.ndarray:
    """1/√m of each of a cell's 12 dofs, (n, 12): its HRZ share of the cell's mass ``element_mass`` (kg)."""
    return 1.0 / np.sqrt(np.repeat(element_mass[:, None] * p2_element.hrz_weights()[None, :], 2, axis=1))


def largest_element_eigenvalue(K: np.ndarray, element_mass: np.ndarray) -> np.ndarray:
    """λ_max(M_e⁻¹ K_e) per cell (1/s²) with M_e the cell's HRZ share of its mass ``element_mass`` (kg)."""
    scale = inverse_sqrt_dof_mass(element_mass)
    A = 0.5 * (K + K.transpose(0, 2, 1)) * scale[:, :, None] * scale[:, None, :]
    return np.linalg.eigvalsh(A)[:, -1]


def choose_kernel(kernel: str, comm) -> CompiledElementTangent | None:
    """The compiled element-tangent kernel, or None for numpy; the same choice on every rank."""
    return choose_compiled(CompiledElementTangent.load, kernel, comm, "element-tangent")


def relative_change(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """How far FᵀF moved, in its own frame: max |μ − 1| over the eigenvalues μ of C₀⁻¹C₁.

    ``before`` and ``after`` are (..., 3) as [C11, C22, C12]. This is the relative change of the
    squared stretches along every direction, so a small absolute change of a strongly compressed
    direction counts as much as it changes that direction's stiffness.
    """
    a, b, c = before[..., 0], before[..., 1], before[..., 2]
    p, q, r = after[..., 0], after[..., 1], after[..., 2]
    det_before = a * b - c * c
    # M = C₀⁻¹ C₁ = [[b, −c], [−c, a]] [[p, r], [r, q]] / det C₀
    trace = (b * p - c * r - c * r + a * q) / det_before
    det = (p * q - r * r) / det_before
    half = 0.5 * trace
    root = np.sqrt(np.maximum(half * half - det, 0.0))
    return np.maximum(np.abs(half + root - 1.0), np.abs(half - root - 1.0))


class ElementTangents:
    """λ_max(M_e⁻¹ K_e) of every owned cell at its current tangent, updated as the cells deform.

    Parameters
    ----------
    u
        The displacement Function (µm).
    stiffness
        The DG0 (3, 3) stiffness field (MPa).
    model
        The material model (a large-strain law).
    cell_nodes
        (local cells, 6) node indices.
    reference_positions
        (local nodes, 2) reference positions (µm).
    n_cells
        Number of owned cells.
    kernel
        ``"auto"`` (the compiled K_e and λ_max of :mod:`dolfdens.native.element_tangent` and FᵀF
        of :mod:`dolfdens.native.kinematics` where they build on every rank, else numpy),
        ``"native"`` or ``"numpy"`` (the reference).
    point_gradients
        (∂N/∂X (n_cells, P, 6, 2), det ∂X/∂ξ (n_cells, P)) of the owned cells at
        :func:`dolfdens.p2_element.evaluation_points` of the law's and the barrier's rules — the
        rules' points first, then the nodes —, as :class:`dolfdens.solvers.diagnostics.DeformationProbe`
        holds them: the tangents read the rules' points of that array instead of computing their
        own. None: computed here.
    """

    #: Relative change of FᵀF at a point (:func:`relative_change`) since the last evaluation beyond
    #: which a cell is evaluated again — if its value can matter (:attr:`RELEVANT`).
    DRIFT = 0.02
    #: A cell that has drifted by d ≤ DRIFT since its last evaluation gets that value times
    #: 1 + MARGIN_PER_DRIFT · d: a relative change d of FᵀF changed λ_max of either law by at most
    #: 1.6 d on states sampled down to λ = 0.1 (tests/solvers/test_element_tangent.py). Beyond
    #: DRIFT the margin is compounded, (1 + MARGIN_PER_DRIFT · DRIFT)^(d/DRIFT) (:meth:`margin`).
    MARGIN_PER_DRIFT = 3.0
    #: A drifted cell whose value with its margin is below this fraction of the largest over all
    #: cells is not evaluated again: it cannot set the increment, and its margin bounds it. In a
    #: densified section most drifted cells are crushed walls ringing far below the stiffest
    #: (in the small LW section at ε = 0.46, 99.6 % of them below half of it).
    RELEVANT = 0.5
    #: A cell drifted further than this is evaluated again whatever its value (the compounded
    #: margin is checked up to here).
    DRIFT_LIMIT = 0.3

    def __init__(self, u: dolfinx.fem.Function, stiffness: dolfinx.fem.Function, model: materials.MaterialModel,
                 cell_nodes: np.ndarray, reference_positions: np.ndarray, n_cells: int, kernel: str = "auto",
                 point_gradients: tuple[np.ndarray, np.ndarray] | None = None):
        if model.linear:
            raise ValueError("the linear law has a constant tangent: its element estimate never changes")
        self.u, self.model, self.mesh = u, model, u.function_space.mesh
        self.native = choose_kernel(kernel, self.mesh.comm)
        self.kinematics = choose_compiled(CompiledKinematics.load, kernel, self.mesh.comm, "kinematics")
        self.n_cells = n_cells
        self._rules = []  # (gradients, |weights|, A expression) of the law and, if any, the barrier
        rules = [(model.quadrature_degree, False)]
        if materials.has_barrier(model):
            rules.append((model.barrier_rule, True))
        points = p2_element.evaluation_points(*[degree for degree, _ in rules])
        self.n_points = len(points) - len(p2_element.REFERENCE_NODES)  # FᵀF there is what λ_max depends on
        if point_gradients is None:
            gradients, det = p2_element.gradients_at(reference_positions[cell_nodes[:n_cells]], points[: self.n_points])
        else:
            gradients, det = point_gradients
            if gradients.shape[:2] != (n_cells, len(points)) or det.shape != (n_cells, len(points)):
                raise ValueError(f"point_gradients: expected ∂N/∂X of shape ({n_cells}, {len(points)}, 6, 2) and "
                                 f"det ∂X/∂ξ ({n_cells}, {len(points)}) at the evaluation points of rules "
                                 f"{[degree for degree, _ in rules]}, got {gradients.shape} and {det.shape}")
        #: ∂N/∂X at the rules' points (the first n_points of each cell; a shared array may hold more)
        self._point_gradients = gradients
        start = 0
        for degree, barrier in rules:
            rule_points, weights = p2_element.quadrature(degree)
            expression = dolfinx.fem.Expression(materials.elasticity_tensor(u, stiffness, model, barrier), rule_points)
            stop = start + len(rule_points)
            self._rules.append((gradients[:, start:stop], np.abs(weights[None, :] * det[:, start:stop]), expression))
            start = stop
        self._cell_dofs = node_dofs(cell_nodes[:n_cells])
        #: λ_max × element mass (mass-independent: scaling a cell's density divides its λ_max) and FᵀF
        #: at the last evaluation of each cell
        self.stiffness_eigenvalue = np.full(n_cells, np.nan)
        self.evaluated_at = np.zeros((n_cells, self.n_points, 3))
        self.evaluations = 0  # cell evaluations so far (a cost figure)

    def cell_displacements(self) -> np.ndarray:
        """(n, 6, 2) nodal displacements of every owned cell (µm), ghosts as last scattered."""
        return self.u.x.array[self._cell_dofs].reshape(self.n_cells, 6, 2)

    def cauchy_green(self) -> np.ndarray:
        """FᵀF at the rules' points of every owned cell, (n, points, 3) as [C11, C22, C12].

        F from the nodal displacements (:func:`dolfdens.p2_element.deformation_gradients`, what
        :func:`dolfdens.model.materials.deformation_gradient` is in UFL; the tests compare them).
        """
        F = p2_element.deformation_gradients(self._point_gradients[:, : self.n_points], self.cell_displacements())
        return np.stack([F[..., 0, 0] ** 2 + F[..., 1, 0] ** 2, F[..., 0, 1] ** 2 + F[..., 1, 1] ** 2,
                         F[..., 0, 0] * F[..., 0, 1] + F[..., 1, 0] * F[..., 1, 1]], axis=-1)

    def drift(self) -> tuple[np.ndarray, np.ndarray]:
        """FᵀF of every owned cell (:meth:`cauchy_green`) and each cell's largest relative change of
        it since its last evaluation (:func:`relative_change`, max over the cell's points)."""
        if self.kinematics is not None:
            C = np.empty((self.n_cells, self.n_points, 3))
            drift = self.kinematics.cauchy_green_drift(self._point_gradients, np.ascontiguousarray(self.cell_displacements()),
                                                   self.evaluated_at, C)
            return C, drift
        C = self.cauchy_green()
        return C, relative_change(self.evaluated_at, C).max(axis=1)

    def evaluate(self, cells: np.ndarray, element_mass: np.ndarray) -> np.ndarray:
        """λ_max(M_e⁻¹ K_e) of ``cells`` at the current state (1/s²); ``element_mass`` of all owned cells (kg)."""
        cells = np.asarray(cells, dtype=np.int32)
        if not len(cells):
            return np.zeros(0)
        K = np.zeros((len(cells), 12, 12))
        for gradients, weights, expression in self._rules:
            A = _compat.eval_expression(expression, self.mesh, cells).reshape(len(cells), -1, 16)
            if self.native is not None:
                self.native.stiffness_add(np.ascontiguousarray(gradients[cells]), np.ascontiguousarray(weights[cells]),
                                          np.ascontiguousarray(A), K)
            else:
                K += element_stiffness(gradients[cells], weights[cells], A)
        self.evaluations += len(cells)
        if self.native is not None:
            return self.native.largest(K, np.ascontiguousarray(inverse_sqrt_dof_mass(element_mass[cells])))
        return largest_element_eigenvalue(K, element_mass[cells])

    def initialise(self, omega2: np.ndarray, element_mass: np.ndarray) -> None:
        """Start from the undeformed state's element estimates ``omega2`` (1/s²; exact there)."""
        self.stiffness_eigenvalue = omega2[: self.n_cells] * element_mass[: self.n_cells]
        self.evaluated_at = np.zeros((self.n_cells, self.n_points, 3))
        self.evaluated_at[..., 0] = self.evaluated_at[..., 1] = 1.0

    @classmethod
    def margin(cls, drift: np.ndarray) -> np.ndarray:
        """The factor on a cell's last λ_max after a drift d of its FᵀF: 1 + MARGIN_PER_DRIFT · d up
        to DRIFT, (1 + MARGIN_PER_DRIFT · DRIFT)^(d/DRIFT) beyond (the same growth per DRIFT of
        drift, compounded); NaN stays NaN."""
        drift = np.asarray(drift, dtype=float)
        step = 1.0 + cls.MARGIN_PER_DRIFT * cls.DRIFT
        with np.errstate(over="ignore"):
            return np.where(drift <= cls.DRIFT, 1.0 + cls.MARGIN_PER_DRIFT * drift, step ** (drift / cls.DRIFT))

    def near_barrier(self) -> np.ndarray:
        """The cells where det F at the last evaluation lay within reach of the barrier's J₀ — in
        [J₀/(1 + DRIFT_LIMIT), J₀/(1 − DRIFT_LIMIT)] at some point: a drift d changes det F by at
        most a factor 1 ± d, and the barrier's tangent jumps where det F crosses J₀, which no
        margin on the last value covers. None of them without a barrier."""
        if not materials.has_barrier(self.model):
            return np.zeros(self.n_cells, dtype=bool)
        j0 = self.model.barrier_j0
        C = self.evaluated_at
        J = np.sqrt(np.maximum(C[..., 0] * C[..., 1] - C[..., 2] ** 2, 0.0))
        return np.any((J >= j0 / (1.0 + self.DRIFT_LIMIT)) & (J <= j0 / (1.0 - self.DRIFT_LIMIT)), axis=1)

    def omega2(self, element_mass: np.ndarray, every_cell: bool = False, needed=None) -> np.ndarray:
        """λ_max(M_e⁻¹ K_e) of every owned cell at the current state, or a bound of it (1/s²);
        collective.

        Every cell's last value is raised by its :meth:`margin`. A cell whose FᵀF moved by more
        than :attr:`DRIFT` since its last evaluation is evaluated again when that bound can matter:
        at or above :attr:`RELEVANT` × the largest bound over all ranks' cells, for
        ``needed(bounds)`` (a boolean mask: e.g. the cells variable mass scaling would act on),
        beyond :attr:`DRIFT_LIMIT`, or within reach of the barrier (:meth:`near_barrier`); the
        others keep their bound. Whether a cell is evaluated
        depends only on its own state and on global maxima, so a run does the same on any number
        of ranks. Rounds of evaluation repeat until no drifted cell's bound is at or above
        :attr:`RELEVANT` × the new largest value. With ``every_cell`` all are evaluated.
        """
        mass = element_mass[: self.n_cells]
        C, drift = self.drift()
        comm = self.mesh.comm
        drifted = (drift > self.DRIFT) | np.isnan(drift) | every_cell
        if every_cell:
            must = drifted
        else:
            must = drifted & ((drift > self.DRIFT_LIMIT) | np.isnan(drift) | self.near_barrier())
        done = np.zeros(self.n_cells, dtype=bool)
        while True:
            bound = self.stiffness_eigenvalue / mass * self.margin(drift)
            finite = bound[np.isfinite(bound)]
            top = comm.allreduce(float(finite.max()) if len(finite) else -np.inf, op=MPI.MAX)
            relevant = must | (bound >= self.RELEVANT * top)
            if needed is not None:
                relevant |= needed(bound)
            stale = np.nonzero(drifted & relevant & ~done)[0]
            if len(stale):
                self.stiffness_eigenvalue[stale] = self.evaluate(stale, element_mass) * mass[stale]
                self.evaluated_at[stale] = C[stale]
                drift[stale] = 0.0
                done[stale] = True
            if not comm.allreduce(bool(len(stale)), op=MPI.LOR):
                return bound
            must = np.zeros_like(must)


    def state(self) -> dict:
        """What a checkpoint keeps, so that a resumed run evaluates the same cells at the same steps."""
        return {"tangent_eigenvalue": self.stiffness_eigenvalue.copy(),
                "tangent_state": self.evaluated_at.reshape(self.n_cells, -1).copy()}

    def load_state(self, state: dict) -> None:
        """Take the saved evaluations; a state saved with other rules (another number of points per
        cell) is left out: every deformed cell then drifts from the undeformed evaluation it keeps
        and is evaluated again at the next refresh."""
        if ("tangent_eigenvalue" in state and len(state["tangent_eigenvalue"]) == self.n_cells
                and np.size(state["tangent_state"]) == self.n_cells * self.n_points * 3):
            self.stiffness_eigenvalue = np.asarray(state["tangent_eigenvalue"], dtype=float).copy()
            self.evaluated_at = np.asarray(state["tangent_state"], dtype=float).reshape(self.n_cells, self.n_points, 3).copy()
