"""The 6-node triangle (P2) that every dolfdens mesh is made of: shape-function gradients,
quadrature, the physical gradients and weights of a cell's points, and the HRZ mass weights.

The explicit step's compiled kernels (:mod:`dolfdens.native`), the element estimate of the stable
increment (:mod:`dolfdens.solvers.increment`) and the lumped mass (:mod:`dolfdens.model.mass`)
all compute with this element outside of dolfinx's generated code; this module is the one place
that knows its node order, its shape functions and its rules. Units: µm for positions.

Reference triangle (0, 0), (1, 0), (0, 1); DOLFINx node order v0, v1, v2, then the mid-sides of
edges (v1, v2), (v0, v2), (v0, v1).
"""
from __future__ import annotations

import numpy as np

#: HRZ weights of a 6-node triangle: the share of the element mass at each corner (local nodes
#: 0–2) and each mid-side node (3–5) — Hinton, Rock & Zienkiewicz (1976), exact for straight sides.
HRZ_CORNER = 1.0 / 19.0
HRZ_MIDSIDE = 16.0 / 57.0

#: The six nodes of the reference triangle, DOLFINx order.
REFERENCE_NODES = np.array([[0, 0], [1, 0], [0, 1], [.5, .5], [0, .5], [.5, 0]], dtype=float)


def hrz_weights() -> np.ndarray:
    """The six HRZ mass weights in node order (they sum to 1)."""
    return np.array([HRZ_CORNER] * 3 + [HRZ_MIDSIDE] * 3)


def reference_gradients(points: np.ndarray) -> np.ndarray:
    """Gradients ∂N/∂ξ of the six P2 shape functions at reference points, (q, 6, 2).

    With L0 = 1 − x − y, L1 = x, L2 = y: N_vi = Li(2Li − 1), N_e0 = 4 L1 L2, N_e1 = 4 L0 L2,
    N_e2 = 4 L0 L1.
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


#: Name of the rule whose points are the six nodes and the centroid (see :func:`quadrature`).
NODAL_RULE = "nodal"


def quadrature(rule: int | str) -> tuple[np.ndarray, np.ndarray]:
    """Points (q, 2) and weights (q,) of a rule on the reference triangle (area 1/2).

    An integer ``rule`` is a degree: basix's default rule of that degree, as FFCx uses it.
    ``"nodal"`` (:data:`NODAL_RULE`) is the rule on the six nodes (DOLFINx order) and the centroid,
    with weights 1/20 (vertices), 2/15 (mid-sides) and 9/20 (centroid) of the area: exact for
    cubics, and its points include every node, where det F of a 6-node triangle turns negative
    first when the element folds at a corner or a mid-side node is pushed through its edge.
    """
    if rule == NODAL_RULE:
        points = np.vstack([REFERENCE_NODES, [[1.0 / 3.0, 1.0 / 3.0]]])
        weights = 0.5 * np.array([1.0 / 20.0] * 3 + [2.0 / 15.0] * 3 + [9.0 / 20.0])
        return points, weights
    import basix

    points, weights = basix.make_quadrature(basix.CellType.triangle, int(rule))
    return np.asarray(points, dtype=float), np.asarray(weights, dtype=float)


def measure_metadata(rule: int | str) -> dict:
    """The metadata of a UFL measure that FFCx integrates on ``rule`` (see :func:`quadrature`)."""
    if rule == NODAL_RULE:
        points, weights = quadrature(rule)
        return {"quadrature_rule": "custom", "quadrature_degree": 3,
                "quadrature_points": points.tolist(), "quadrature_weights": weights.tolist()}
    return {"quadrature_degree": int(rule)}


def evaluation_points(quadrature_degree: int | str, *more_degrees: int | str) -> np.ndarray:
    """The rule's points (and those of ``more_degrees``' rules) followed by the six nodes of the
    reference triangle: where the health checks look at det F (an element can invert at a node
    before it does at a quadrature point)."""
    rules = [quadrature(degree)[0] for degree in (quadrature_degree, *more_degrees)]
    return np.vstack([*rules, REFERENCE_NODES])


def physical_gradients(node_positions: np.ndarray, quadrature_degree: int | str) -> tuple[np.ndarray, np.ndarray]:
    """∂N/∂X at the rule's points of each cell, (n, q, 6, 2), and w = weight · det ∂X/∂ξ, (n, q).

    ``node_positions`` (n, 6, 2) are the cells' node positions (µm), DOLFINx order; w keeps the
    sign of the Jacobian (callers take |w| for integrals over a possibly inverted cell).
    """
    points, weights = quadrature(quadrature_degree)
    grads, detJ = gradients_at(node_positions, points)
    return grads, weights[None, :] * detJ


def gradients_at(node_positions: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """∂N/∂X at reference ``points`` (q, 2) of each cell, (n, q, 6, 2), and det ∂X/∂ξ there, (n, q).

    ``node_positions`` (n, 6, 2) are the cells' node positions (µm), DOLFINx order.
    """
    dN = reference_gradients(np.asarray(points, dtype=float))  # (q, 6, 2) ∂N/∂ξ
    J = np.einsum("eak,qal->eqkl", np.asarray(node_positions, dtype=float), dN)  # ∂X_k/∂ξ_l
    detJ = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    n, q = detJ.shape
    grads = np.empty((n, q, 6, 2))
    if n:
        grads[:] = np.einsum("qal,eqlk->eqak", dN, np.linalg.inv(J))  # ∂N_a/∂X_k
    return grads, detJ


def deformation_gradients(gradients: np.ndarray, displacement: np.ndarray) -> np.ndarray:
    """F = I + Σ_a u_a ⊗ ∂N_a/∂X at each point, (n, q, 2, 2), from the reference gradients
    ``gradients`` (n, q, 6, 2) (:func:`gradients_at`) and the cells' nodal ``displacement``
    (n, 6, 2) (µm): the P2 field's deformation gradient, UFL's ``I + grad(u)``."""
    F = np.matmul(np.asarray(displacement).transpose(0, 2, 1)[:, None], gradients)  # Σ_a u_ai ∂N_a/∂X_J
    F[..., 0, 0] += 1.0
    F[..., 1, 1] += 1.0
    return F
