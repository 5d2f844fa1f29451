"""The internal force of :mod:`dolfdens.model.materials`, compiled from C for the explicit step.

The explicit step evaluates ∫ P(u) : ∇w dX once per increment; through dolfinx's generic assembly
that costs a coefficient gather, a generated kernel that recomputes the reference geometry of
every element, and a scatter. In a total-Lagrangian law the geometry never changes, so this
module computes once, per cell and quadrature point, the gradients G = ∂N/∂X of the six P2 shape
functions and the weight w = weight · |det ∂X/∂ξ| (:func:`element_records`), and a small C loop
(``internal_force.c``) does the rest per step: gather u, F = I + Σ u ⊗ G, the wall law's (Hencky, SVK or linear)
stress, and f −= Σ w P G. Same integrals, same quadrature rule (basix's, as FFCx uses), and no
geometry recomputed per step; the stepper's bulk viscosity ∫ η div v div w dX rides along in the
same pass. The inversion barrier has a kernel of its own over the watched cells, on its own
(degree-4) rule: :class:`BarrierForce`. (Storing (∂X/∂ξ)⁻¹ instead of G halves the records but was
measured 12 % slower: the kernel is bound by arithmetic, not by memory.)

The UFL forms stay the definition: the kernels are checked against the assembled UFL forms in the
tests (to round-off, orthotropic rotated C, large deformation, any degree, with the barrier), and
``ExplicitSettings(force_kernel="ufl")`` steps with dolfinx assembly instead.

The C source is compiled on first use and cached (:mod:`dolfdens.native.loader`). Units: µm, MPa,
µN (per µm of depth).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from dolfdens import p2_element
from dolfdens.native.loader import NativeKernelUnavailable, double_pointers, load

#: The kernel's name: ``internal_force.c`` with its declarations in ``internal_force.h``.
KERNEL = "internal_force"

#: The laws of the kernel, by the name :class:`dolfdens.model.materials.MaterialModel` gives them
#: (the values of ``enum internal_force_law`` in the header).
LAWS = {"linear": 0, "svk": 1, "hencky": 2}

__all__ = ["BarrierForce", "InternalForce", "LAWS", "NativeKernelUnavailable", "barrier_force", "element_records",
           "internal_force", "library", "point_records"]


def library():
    """The compiled module of ``internal_force.c`` (``.lib``, ``.ffi``; see :func:`dolfdens.native.load`)."""
    return load(KERNEL)


def element_records(node_positions: np.ndarray, stiffness: np.ndarray, quadrature_degree: int,
                    viscosity: np.ndarray | None = None) -> np.ndarray:
    """Per-cell data of the kernel: per point G = ∂N/∂X (6 × 2) and w, then C (3 × 3) and η.

    Parameters
    ----------
    node_positions
        (n, 6, 2) reference positions of the P2 nodes (µm), DOLFINx node order.
    stiffness
        (n, 3, 3) Voigt stiffness per cell in tissue axes (MPa).
    quadrature_degree
        Degree of basix's default rule on the triangle (as FFCx uses for the UFL form).
    viscosity
        (n,) bulk-viscosity coefficient η per cell (kg/(µm·s) per µm of depth, i.e. µN·s/µm²): the
        damping force is ∫ η div v div w dX; default zero.

    Returns
    -------
    (n, 13 · n_points + 10) float64 array.
    """
    per_point = point_records(node_positions, quadrature_degree)
    n = len(per_point)
    eta = np.zeros(n) if viscosity is None else np.asarray(viscosity, dtype=float)
    return np.hstack([per_point, np.asarray(stiffness, dtype=float).reshape(n, 9), eta[:, None]])


def point_records(node_positions: np.ndarray, rule: int | str) -> np.ndarray:
    """Per cell and point of ``rule`` (:func:`dolfdens.p2_element.quadrature`): G = ∂N/∂X (6 × 2,
    row-major) and w = weight · |det ∂X/∂ξ|, as (n, 13 · n_points); ``node_positions`` (n, 6, 2) in µm."""
    degenerate = ValueError("degenerate reference element (det ∂X/∂ξ = 0 or not finite)")
    try:
        gradients, weighted_jacobian = p2_element.physical_gradients(node_positions, rule)
    except np.linalg.LinAlgError:
        raise degenerate from None
    if np.any(weighted_jacobian == 0) or not np.all(np.isfinite(weighted_jacobian)):
        raise degenerate
    n, q = weighted_jacobian.shape
    records = np.empty((n, q, 13))
    records[..., :12] = gradients.reshape(n, q, 12)  # ∂N_a/∂X_k
    records[..., 12] = np.abs(weighted_jacobian)
    return records.reshape(n, 13 * q)


def batch_layout(nodes: np.ndarray, records: np.ndarray, lanes: int) -> tuple[np.ndarray, np.ndarray]:
    """Cells in batches of ``lanes``, as the kernel reads them: nodes (n_padded, 6) int32 and
    records (batches, fields, lanes) float64; the last batch is padded with copies of the last cell
    (computed, never scattered)."""
    n = len(nodes)
    padded = -(-n // lanes) * lanes
    if n == 0:
        return np.zeros((0, 6), dtype=np.int32), np.zeros((0, records.shape[1], lanes))
    fill = np.full(padded - n, n - 1)
    order = np.concatenate([np.arange(n), fill]).astype(np.int64)
    batched_nodes = np.ascontiguousarray(nodes[order], dtype=np.int32)
    batched_records = np.ascontiguousarray(records[order].reshape(padded // lanes, lanes, -1).transpose(0, 2, 1))
    return batched_nodes, batched_records


class _BatchedCells:
    """Cells of a kernel in its batched layout, with the pointers handed to C."""

    def _lay_out(self, nodes: np.ndarray, records: np.ndarray, fields: int, n_points: int) -> None:
        if nodes.ndim != 2 or nodes.shape[1] != 6:
            raise ValueError(f"nodes must be (n, 6), got {nodes.shape}")
        if records.shape != (len(nodes), fields):
            raise ValueError(f"records {records.shape} do not match {len(nodes)} cells of {n_points} points")
        module = library()
        self._lib, self._ffi = module.lib, module.ffi
        self._batched_nodes, self._batched_records = batch_layout(nodes, records, module.lib.native_lanes())
        self._nodes_pointer = self._ffi.cast("const int32_t *", self._batched_nodes.ctypes.data)
        self._records_pointer = self._ffi.cast("const double *", self._batched_records.ctypes.data)
        self._max_node = int(nodes.max()) if nodes.size else -1

    def _pointers(self, *arrays: np.ndarray):
        """C pointers to flat local arrays (None → NULL), after checking type, layout and size."""
        pointers = double_pointers(self._ffi, *arrays)
        if arrays[0].size < 2 * (self._max_node + 1):
            raise ValueError(f"the arrays ({arrays[0].size}) are too short for node {self._max_node}")
        return pointers


@dataclasses.dataclass
class InternalForce(_BatchedCells):
    """The compiled internal force over a set of cells; :meth:`subtract` is the per-step call.

    Attributes
    ----------
    nodes
        (n, 6) local node indices of the cells (int32).
    records
        :func:`element_records` of the cells (laid out in the kernel's batches on construction).
    n_points
        Quadrature points per cell.
    law
        The wall law: ``"hencky"``, ``"svk"`` or ``"linear"`` (small strain), see :data:`LAWS`.
    """

    nodes: np.ndarray
    records: np.ndarray
    n_points: int
    law: str

    def __post_init__(self):
        if self.law not in LAWS:
            raise ValueError(f"law {self.law!r} has no compiled kernel; the kernel has {', '.join(LAWS)}")
        self.nodes = np.ascontiguousarray(self.nodes, dtype=np.int32)
        self.records = np.ascontiguousarray(self.records, dtype=np.float64)
        self._lay_out(self.nodes, self.records, 13 * self.n_points + 10, self.n_points)

    def subtract(self, u: np.ndarray, force: np.ndarray, velocity: np.ndarray | None = None,
                 damping: np.ndarray | None = None) -> None:
        """force −= f_int(u) for the flat local arrays (2 values per node, owned and ghost; µm, µN).

        With ``velocity`` (µm/s), also force −= d and damping += d for the bulk-viscosity force
        d = ∫ η div v div w dX (this rank's unassembled share, µN).
        """
        if (velocity is None) != (damping is None):
            raise TypeError("velocity and damping go together")
        u_p, f_p, v_p, d_p = self._pointers(u, force, velocity, damping)
        self._lib.subtract_internal_forces(len(self.nodes), self.n_points, LAWS[self.law], self._nodes_pointer,
                                           self._records_pointer, u_p, v_p, f_p, d_p)

    def set_viscosity(self, viscosity: np.ndarray) -> None:
        """Set η per cell (n,) of the bulk viscosity (µN·s/µm²) in place."""
        viscosity = np.asarray(viscosity, dtype=float)
        if viscosity.shape != (len(self.nodes),):
            raise ValueError(f"viscosity must have one value per cell ({len(self.nodes)}), got {viscosity.shape}")
        self.records[:, -1] = viscosity
        lanes = self._batched_records.shape[2] if self._batched_records.size else 1
        padded = np.concatenate([viscosity, np.full(self._batched_nodes.shape[0] - len(viscosity),
                                                    viscosity[-1] if len(viscosity) else 0.0)])
        self._batched_records[:, -1, :] = padded.reshape(-1, lanes)


@dataclasses.dataclass
class BarrierForce(_BatchedCells):
    """The compiled inversion barrier of :mod:`dolfdens.model.materials` over a set of cells.

    f = ∫ κ ln(J/J₀) F⁻ᵀ : ∇w dX where J = det F < J₀ (zero elsewhere), on the barrier's own rule.

    Attributes
    ----------
    nodes
        (n, 6) local node indices of the cells (int32).
    records
        :func:`point_records` of the cells with κ (MPa) appended, (n, 13 · n_points + 1).
    n_points
        Quadrature points per cell.
    j0
        J₀ of the barrier (0 < J₀ < 1).
    """

    nodes: np.ndarray
    records: np.ndarray
    n_points: int
    j0: float

    def __post_init__(self):
        self.nodes = np.ascontiguousarray(self.nodes, dtype=np.int32)
        self.records = np.ascontiguousarray(self.records, dtype=np.float64)
        if not 0.0 < self.j0 < 1.0:
            raise ValueError(f"j0 = {self.j0!r} must lie in (0, 1)")
        self._lay_out(self.nodes, self.records, 13 * self.n_points + 1, self.n_points)

    def subtract(self, u: np.ndarray, force: np.ndarray) -> None:
        """force −= f_barrier(u) for the flat local arrays (µm, µN)."""
        if not len(self.nodes):
            return
        u_p, f_p = self._pointers(u, force)
        self._lib.subtract_barrier_forces(len(self.nodes), self.n_points, float(self.j0), self._nodes_pointer,
                                          self._records_pointer, u_p, f_p)


def barrier_force(nodes: np.ndarray, records: np.ndarray, j0: float) -> BarrierForce:
    """The compiled barrier over cells with ``nodes`` (n, 6) and their :func:`barrier_records`."""
    return BarrierForce(nodes, records, (records.shape[1] - 1) // 13, j0)


def barrier_records(node_positions: np.ndarray, kappa: np.ndarray, rule: int | str) -> np.ndarray:
    """What :class:`BarrierForce` holds per cell: the :func:`point_records` of ``rule`` and κ (MPa)
    appended, (n, 13 · n_points + 1); ``node_positions`` (n, 6, 2) in µm. A row depends on its
    cell alone, so rows made for one set of cells serve any other set that contains the cell."""
    return np.hstack([point_records(node_positions, rule), np.asarray(kappa, dtype=float).reshape(-1, 1)])


def internal_force(nodes: np.ndarray, node_positions: np.ndarray, stiffness: np.ndarray, quadrature_degree: int,
                   law: str, viscosity: np.ndarray | None = None) -> InternalForce:
    """The compiled internal force of cells with ``nodes`` (n, 6), reference ``node_positions``
    (n, 6, 2) in µm and Voigt ``stiffness`` (n, 3, 3) in MPa, on basix's rule of ``quadrature_degree``,
    for the wall ``law`` (``"hencky"``, ``"svk"`` or ``"linear"``); ``viscosity`` η per cell (µN·s/µm²) for the
    bulk viscosity (see :func:`element_records`)."""
    n_points = len(p2_element.quadrature(quadrature_degree)[1])
    return InternalForce(nodes, element_records(node_positions, stiffness, quadrature_degree, viscosity),
                         n_points, law)
