"""Plain functions on closed polygons given as ``(n, 2)`` arrays of points (µm), first point not repeated.

Used to check and measure tissue geometry: area, orientation, centroid, simplicity, containment
and overlap. Everything is vectorised numpy; the pairwise segment tests are O(n²) in the number
of points of one polygon, which is a few hundred at most.
"""
from __future__ import annotations

import numpy as np


def signed_area(points: np.ndarray) -> float:
    """Shoelace area, positive for counter-clockwise polygons (µm²)."""
    x, y = np.asarray(points, dtype=float).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def area(points: np.ndarray) -> float:
    """Enclosed area (µm²), whatever the orientation."""
    return abs(signed_area(points))


def counter_clockwise(points: np.ndarray) -> np.ndarray:
    """The same polygon, ordered counter-clockwise."""
    points = np.asarray(points, dtype=float)
    return points if signed_area(points) >= 0 else points[::-1].copy()


def centroid(points: np.ndarray) -> np.ndarray:
    """Area centroid of a simple polygon (µm)."""
    p = np.asarray(points, dtype=float)
    q = np.roll(p, -1, axis=0)
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    a = 0.5 * cross.sum()
    if a == 0:
        return p.mean(axis=0)
    return np.array([((p[:, 0] + q[:, 0]) * cross).sum(), ((p[:, 1] + q[:, 1]) * cross).sum()]) / (6 * a)


def perimeter(points: np.ndarray) -> float:
    """Length of the closed polygon (µm)."""
    p = np.asarray(points, dtype=float)
    return float(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).sum())


def _segments(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(points, dtype=float)
    return p, np.roll(p, -1, axis=0)


def _cross(o, a, b):
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def segments_intersect(a0, a1, b0, b1) -> np.ndarray:
    """Proper intersection of segments a0–a1 and b0–b1 (broadcasting arrays of points).

    Touching at an end point does not count; collinear overlaps do not count either (they do not
    occur between the smooth curves of a tissue geometry).
    """
    d1 = _cross(b0, b1, a0)
    d2 = _cross(b0, b1, a1)
    d3 = _cross(a0, a1, b0)
    d4 = _cross(a0, a1, b1)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def self_intersections(points: np.ndarray) -> np.ndarray:
    """Index pairs ``(i, j)`` of non-adjacent edges that cross; empty for a simple polygon."""
    a0, a1 = _segments(points)
    n = len(a0)
    hit = segments_intersect(a0[:, None], a1[:, None], a0[None, :], a1[None, :])
    i, j = np.nonzero(np.triu(hit, k=2))
    keep = ~((i == 0) & (j == n - 1))  # first and last edges share a point
    return np.stack([i[keep], j[keep]], axis=1)


def is_simple(points: np.ndarray) -> bool:
    """True when no two non-adjacent edges cross."""
    return len(self_intersections(points)) == 0


def curves_cross(first: np.ndarray, second: np.ndarray) -> bool:
    """True when an edge of one closed polygon crosses an edge of the other."""
    a0, a1 = _segments(first)
    b0, b1 = _segments(second)
    lo = np.maximum(a0.min(0), b0.min(0))
    hi = np.minimum(a0.max(0), b0.max(0))
    if np.any(lo > hi):  # bounding boxes apart
        return False
    return bool(segments_intersect(a0[:, None], a1[:, None], b0[None, :], b1[None, :]).any())


def contains_points(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Boolean mask: which ``points`` (m, 2) lie strictly inside ``polygon`` (even–odd rule)."""
    p = np.asarray(polygon, dtype=float)
    q = np.roll(p, -1, axis=0)
    x = np.asarray(points, dtype=float)[:, None, :]
    straddles = (p[None, :, 1] > x[..., 1]) != (q[None, :, 1] > x[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = p[None, :, 0] + (x[..., 1] - p[None, :, 1]) * (q[None, :, 0] - p[None, :, 0]) / (q[None, :, 1] - p[None, :, 1])
    return (np.count_nonzero(straddles & (x[..., 0] < x_cross), axis=1) % 2) == 1


def distance_to_polygon(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` (m, 2) to the closed polygon's edges (µm)."""
    a, b = _segments(polygon)
    x = np.asarray(points, dtype=float)[:, None, :]
    ab = b - a
    t = np.clip(((x - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(x - nearest, axis=-1).min(axis=1)


def self_intersection_depth(points: np.ndarray) -> float:
    """How deep the worst crossing of a polygon goes (µm); 0 for a simple polygon.

    For two crossing edges, the depth is the shortest distance an end point must move back across
    the other edge's line to undo the crossing — a shallow penalty penetration gives a depth of the
    order of the penetration, a wall passing through another gives a depth of the order of the
    element size.
    """
    pairs = self_intersections(points)
    if len(pairs) == 0:
        return 0.0
    a0, a1 = _segments(points)

    def line_distance(p, q0, q1):
        d = q1 - q0
        return np.abs(d[:, 0] * (p[:, 1] - q0[:, 1]) - d[:, 1] * (p[:, 0] - q0[:, 0])) / np.linalg.norm(d, axis=1)

    i, j = pairs[:, 0], pairs[:, 1]
    depth = np.minimum.reduce([line_distance(a0[i], a0[j], a1[j]), line_distance(a1[i], a0[j], a1[j]),
                               line_distance(a0[j], a0[i], a1[i]), line_distance(a1[j], a0[i], a1[i])])
    return float(depth.max())
