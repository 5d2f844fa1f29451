"""Closest-point projection onto quadratic segments, vectorised over node–segment pairs (docs/theory.md §5).

A segment with ends A (ξ = −1), B (ξ = +1) and mid-side node M (ξ = 0) is the curve

    x(ξ) = A ξ(ξ − 1)/2 + B ξ(ξ + 1)/2 + M (1 − ξ²),

the same quadratic map as the 6-node triangle's edge, so contact sees the curved boundary the
elements have. The projection of a point p minimises ½|x(ξ) − p|² by Newton's method started from
the projection on the chord AB. Units: µm.
"""
from __future__ import annotations

import dataclasses

import numpy as np


def shape_functions(xi: np.ndarray) -> np.ndarray:
    """(n, 3) weights of A, B, M at ξ."""
    return np.stack([0.5 * xi * (xi - 1.0), 0.5 * xi * (xi + 1.0), 1.0 - xi * xi], axis=-1)


def segment_normals(xi: np.ndarray, A: np.ndarray, B: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Unit outward normals (n, 2) of the segments (A, B, M), each (n, 2), at the parameters ``xi``
    (the tangent dx/dξ turned clockwise, as in :func:`project`)."""
    dx = A * (xi - 0.5)[:, None] + B * (xi + 0.5)[:, None] - 2.0 * M * xi[:, None]
    length = np.maximum(np.linalg.norm(dx, axis=1), 1e-300)
    return np.column_stack([dx[:, 1], -dx[:, 0]]) / length[:, None]


@dataclasses.dataclass
class Projection:
    """Closest points of points on segments: parameter, point, unit outward normal, signed gap."""

    xi: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    gap: np.ndarray
    inside: np.ndarray  # the closest point lies within the segment (not clamped at an end)


#: Newton iterations of :func:`project` (from the chord projection; converged to round-off on
#: segments as curved as a wall's).
NEWTON_ITERATIONS = 4
#: How far beyond an end (in ξ) a closest point still counts as within the segment.
END_TOLERANCE = 0.02


def project(points: np.ndarray, A: np.ndarray, B: np.ndarray, M: np.ndarray, iterations: int = NEWTON_ITERATIONS,
            end_tolerance: float = END_TOLERANCE) -> Projection:
    """Project ``points`` (n, 2) on the segments (A, B, M), each (n, 2), pairwise.

    The outward normal is the tangent dx/dξ turned clockwise (solid on the left of A→B); the gap
    (p − x(ξ)) · n is negative when p lies behind the segment, in the solid. ``inside`` is False when
    the closest point falls beyond an end by more than ``end_tolerance`` in ξ: the point is then not
    in front of this segment, and a neighbouring segment (or none) is the right master.
    """
    chord = B - A
    xi = 2.0 * np.einsum("ij,ij->i", points - A, chord) / np.maximum(np.einsum("ij,ij->i", chord, chord), 1e-300) - 1.0
    np.clip(xi, -1.5, 1.5, out=xi)
    curvature = A + B - 2.0 * M  # x''(ξ), constant
    for _ in range(iterations):
        x = A * (0.5 * xi * (xi - 1.0))[:, None] + B * (0.5 * xi * (xi + 1.0))[:, None] + M * (1.0 - xi * xi)[:, None]
        dx = A * (xi - 0.5)[:, None] + B * (xi + 0.5)[:, None] - 2.0 * M * xi[:, None]
        r = x - points
        g1 = np.einsum("ij,ij->i", r, dx)
        g2 = np.einsum("ij,ij->i", dx, dx) + np.einsum("ij,ij->i", r, curvature)
        step = np.where(g2 > 1e-300, g1 / np.where(g2 > 1e-300, g2, 1.0), 0.0)
        xi = np.clip(xi - step, -1.5, 1.5)
    inside = np.abs(xi) <= 1.0 + end_tolerance
    xi = np.clip(xi, -1.0, 1.0)
    x = A * (0.5 * xi * (xi - 1.0))[:, None] + B * (0.5 * xi * (xi + 1.0))[:, None] + M * (1.0 - xi * xi)[:, None]
    normal = segment_normals(xi, A, B, M)
    gap = np.einsum("ij,ij->i", points - x, normal)
    return Projection(xi, x, normal, gap, inside)


def segment_neighbours(segments: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """For each segment (A, B, M) the segment that starts where it ends (its B is the other's A)
    and the one that ends where it starts; −1 where there is none (the end of an open chain, or
    a neighbour outside a rank's part of the surface)."""
    index = np.arange(len(segments), dtype=np.int64)
    starting, ending = np.full(n_nodes, -1, dtype=np.int64), np.full(n_nodes, -1, dtype=np.int64)
    starting[segments[:, 0]] = index
    ending[segments[:, 1]] = index
    return starting[segments[:, 1]], ending[segments[:, 0]]


def corner_projection(points: np.ndarray, vertex: np.ndarray, end_normal: np.ndarray, neighbour_normal: np.ndarray,
                      end: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contact of points with the corner where a segment meets its neighbour, for points whose
    closest point on the segment is clamped at that end (``end``: +1 for the B end, −1 for A).

    Behind a corner that turns into the solid (the inside of a fold, the tip of a collapsed lumen
    seen from the solid), points in the wedge between the two segments' end normals project onto
    neither segment: node-to-segment contact is blind there, and a node of the facing wall that
    slides into the wedge is found deep only when it leaves it, its whole overlap at once. The
    closest point of such a point is the corner vertex itself; its signed distance −|p − V| joins
    the segments' gaps continuously at the wedge's edges, where p − V is along an end normal.

    ``vertex`` is the corner (n, 2), ``end_normal`` the segment's unit outward normal at it,
    ``neighbour_normal`` the neighbour's. Returns whether each point lies in the wedge (behind
    both segments and beyond both ends), the unit normal (V − p)/|V − p| that pushes it out, and
    the gap −|p − V| (µm).
    """
    d = points - vertex
    along_end = -d[:, 0] * end_normal[:, 1] + d[:, 1] * end_normal[:, 0]  # d · dx/dξ at the end
    along_neighbour = -d[:, 0] * neighbour_normal[:, 1] + d[:, 1] * neighbour_normal[:, 0]
    behind = ((d[:, 0] * end_normal[:, 0] + d[:, 1] * end_normal[:, 1] < 0.0)
              & (d[:, 0] * neighbour_normal[:, 0] + d[:, 1] * neighbour_normal[:, 1] < 0.0))
    wedge = behind & (end * along_end > 0.0) & (end * along_neighbour < 0.0)
    distance = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    normal = -d / np.maximum(distance, 1e-300)[:, None]
    return wedge, normal, -distance

