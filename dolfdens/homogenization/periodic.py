"""Periodic boundary conditions for a tile of a periodic tissue: the estimate between Hill's bounds.

A periodic tile (``dolfdens grow --periodic``) repeats with the lattice of its period (W, H); its
outline runs through the CML, and opposite pieces of it are translates of each other, meshed with
matching nodes (:func:`dolfdens.meshing.gmsh_tissue.periodic_pieces`). Under a mean strain ε̄ the
displacement is u = ε̄ · x + w with a periodic fluctuation w, i.e. on every pair of boundary
nodes x⁺ = x⁻ + L (L a lattice vector)::

    u(x⁺) = u(x⁻) + ε̄ · L

(Suquet 1987; Michel, Moulinec & Suquet, Comput. Methods Appl. Mech. Eng. 172, 1999). The
constraint is imposed by elimination: each group of boundary nodes that are translates of each
other keeps one node's displacement as unknown (its *root*), the others follow it with the jump
ε̄ · L; one root is pinned against rigid translation. The reduced system Pᵀ K P a = −Pᵀ K g (K
the small-strain stiffness, P the elimination, g the jumps) is solved directly. The effective
stress is the average σ̄ = (1/(W H)) ∫ σ dA over the tile (lumens count with zero stress), and
the tractions on opposite sides come out anti-periodic, which the solver checks.

The periodic estimate lies between the minimal-kinematic (lower) and the affine (upper) bound on
the same tile (Hill 1963; for periodic media the ordering holds exactly). Serial and linear law
only: tiles are small, and the assembled matrix is solved with SciPy's sparse LU.

Units: µm, MPa.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from scipy.spatial import cKDTree

from dolfdens.errors import InputError

#: Distance (µm) within which two boundary nodes are one period apart (gmsh copies the nodes of
#: periodic curves to about 1e-6 µm).
PAIR_TOLERANCE_UM = 1e-4


def lattice_vectors(period: tuple[float, float]) -> np.ndarray:
    """The eight nearest lattice vectors of a rectangular period (W, H) (µm)."""
    W, H = period
    return np.array([[i * W, j * H] for i in (-1, 0, 1) for j in (-1, 0, 1) if i or j], dtype=float)


def node_groups(points: np.ndarray, period: tuple[float, float],
                tolerance: float = PAIR_TOLERANCE_UM) -> tuple[np.ndarray, np.ndarray]:
    """Group boundary nodes ``points`` (n, 2; µm) that are translates of each other by the lattice.

    Returns
    -------
    root, shift
        For each node the index of its group's root (the group's lowest index) and the lattice
        vector from the root to it (µm), ``points[i] ≈ points[root[i]] + shift[i]``.

    Raises
    ------
    InputError
        When a node has no image one period away: the mesh is not periodic.
    """
    points = np.asarray(points, dtype=float)
    parent = np.arange(len(points))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    tree = cKDTree(points)
    has_image = np.zeros(len(points), dtype=bool)
    for vector in lattice_vectors(period):
        distance, image = tree.query(points + vector)
        close = distance < tolerance
        has_image |= close
        for i, j in zip(np.nonzero(close)[0], image[close]):
            a, b = find(i), find(j)
            if a != b:
                parent[max(a, b)] = min(a, b)
    if not has_image.all():
        lonely = points[~has_image][:3].round(4).tolist()
        raise InputError(f"{np.count_nonzero(~has_image)} boundary node(s) have no image one period "
                         f"({period[0]:.6g} × {period[1]:.6g} µm) away, e.g. at {lonely}: the mesh is not periodic "
                         "(grow it with --periodic and mesh it with dolfdens mesh)")
    root = np.array([find(i) for i in range(len(points))])
    W, H = period
    shift = points - points[root]
    shift = np.round(shift / [W, H]) * [W, H]
    return root, shift


class PeriodicSystem:
    """The eliminated system of one tile: factorised once, solved for any mean strain.

    Parameters
    ----------
    stiffness_matrix
        K (SciPy CSR, 2n × 2n, dofs interleaved 2·node + component) of the small-strain law, no
        boundary conditions.
    boundary_nodes
        Nodes on the tile's outline.
    positions
        Coordinates (n, 2; µm) of all nodes.
    period
        (W, H), µm.
    """

    def __init__(self, stiffness_matrix, boundary_nodes: np.ndarray, positions: np.ndarray,
                 period: tuple[float, float]):
        n_dofs = stiffness_matrix.shape[0]
        n_nodes = n_dofs // 2
        boundary_nodes = np.asarray(boundary_nodes, dtype=int)
        root, shift = node_groups(positions[boundary_nodes], period)
        target = np.arange(n_nodes)
        target[boundary_nodes] = boundary_nodes[root]
        self.shift = np.zeros((n_nodes, 2))
        self.shift[boundary_nodes] = shift
        # unknowns: the nodes that are their own target, less one root pinned against translation
        free_nodes = np.nonzero(target == np.arange(n_nodes))[0]
        pinned = boundary_nodes[root[0]]
        free_nodes = free_nodes[free_nodes != pinned]
        column_of_node = np.full(n_nodes, -1)
        column_of_node[free_nodes] = np.arange(len(free_nodes))
        rows, columns = [], []
        for component in (0, 1):
            node_columns = column_of_node[target]
            keep = node_columns >= 0
            rows.append(2 * np.nonzero(keep)[0] + component)
            columns.append(2 * node_columns[keep] + component)
        rows, columns = np.concatenate(rows), np.concatenate(columns)
        self.P = scipy.sparse.csr_matrix((np.ones(len(rows)), (rows, columns)), shape=(n_dofs, 2 * len(free_nodes)))
        self.K = stiffness_matrix.tocsr()
        self.reduced = (self.P.T @ self.K @ self.P).tocsc()
        self.factor = scipy.sparse.linalg.splu(self.reduced)
        self.n_groups = len(np.unique(root))
        self.pinned_node = int(pinned)

    def jumps(self, strain: np.ndarray) -> np.ndarray:
        """g: the jumps ε̄ · L of every node that follows a root (µm; 2n, interleaved)."""
        return (self.shift @ np.asarray(strain, dtype=float).T).ravel()

    def solve(self, strain: np.ndarray) -> tuple[np.ndarray, float]:
        """The displacement (µm, 2n) under the mean strain tensor ``strain`` (2 × 2, symmetric), and
        the relative imbalance of the tractions (max |Pᵀ K u| over max |K u|; round-off when the
        tractions on opposite sides are anti-periodic)."""
        g = self.jumps(strain)
        a = self.factor.solve(-(self.P.T @ (self.K @ g)))
        u = self.P @ a + g
        force = self.K @ u
        imbalance = np.abs(self.P.T @ force).max() / max(np.abs(force).max(), 1e-300)
        return u, float(imbalance)


def csr_from_petsc(matrix) -> scipy.sparse.csr_matrix:
    """A serial assembled PETSc AIJ matrix as SciPy CSR."""
    indptr, indices, values = matrix.getValuesCSR()
    return scipy.sparse.csr_matrix((values, indices, indptr), shape=matrix.getSize())
