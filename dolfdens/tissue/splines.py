"""Closed smooth curves for tissue geometry: periodic cubic splines through boundary points (docs/theory.md §3).

Both geometry sources end here: segmentation fits a spline through the boundary pixels of a cell,
growth through the corners of a generated cell. The result is sampled densely and stored as a
point list in the geometry format.
"""
from __future__ import annotations

import numpy as np
from scipy import interpolate

from dolfdens.errors import InputError
from dolfdens.tissue import polygons


def fit_closed_spline(points: np.ndarray, spacing: float, smoothing: float = 0.0) -> np.ndarray:
    """Fit a periodic cubic spline through a closed curve and sample it every ~``spacing`` µm.

    Parameters
    ----------
    points
        ``(n, 2)`` points along the closed curve (µm), first point not repeated; n ≥ 4.
    spacing
        Target distance between output samples, µm.
    smoothing
        Least-squares smoothing of the fit, as a mean squared distance per point (µm²): 0
        interpolates the points; for pixel boundaries about (pixel size)² / 4 removes the staircase.

    Returns
    -------
    numpy.ndarray
        ``(m, 2)`` counter-clockwise samples of the closed spline, first point not repeated.
    """
    p = np.asarray(points, dtype=float)
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-12  # splprep fails on repeated points
    p = p[keep]
    if len(p) > 1 and np.linalg.norm(p[0] - p[-1]) <= 1e-12:
        p = p[:-1]
    if len(p) < 4:
        raise InputError(f"a closed spline needs at least 4 distinct points, got {len(p)}")
    if not spacing > 0:
        raise InputError(f"spline sample spacing must be positive (µm), got {spacing!r}")
    closed = np.vstack([p, p[:1]])
    tck, _ = interpolate.splprep(closed.T, s=smoothing * len(p), per=1, k=3, quiet=2)
    dense = np.column_stack(interpolate.splev(np.linspace(0.0, 1.0, 20 * len(p) + 1), tck))
    length = np.linalg.norm(np.diff(dense, axis=0), axis=1).sum()
    n_samples = max(int(np.ceil(length / spacing)), 8)
    # resample uniformly in arc length so facet sizes are even for the mesher
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    u = np.interp(np.linspace(0.0, arc[-1], n_samples, endpoint=False), arc, np.linspace(0.0, 1.0, len(dense)))
    samples = np.column_stack(interpolate.splev(u, tck))
    return polygons.counter_clockwise(samples)


def offset_closed_curve(points: np.ndarray, distance: float) -> np.ndarray:
    """Move a smooth closed curve along its normals: inward for ``distance`` > 0 (µm).

    Meant for small offsets of smooth curves (shrinking an outer perimeter by t_CML); the result
    is checked to be a simple curve, so an offset larger than the curvature allows fails loudly.
    """
    p = polygons.counter_clockwise(np.asarray(points, dtype=float))
    tangent = np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    inward = np.column_stack([-tangent[:, 1], tangent[:, 0]])  # left of a CCW curve is inside
    result = p + distance * inward
    # an offset past a centre of curvature reverses the local direction of travel
    reversed_edges = ((np.roll(result, -1, axis=0) - result) * (np.roll(p, -1, axis=0) - p)).sum(axis=1) <= 0
    if reversed_edges.any() or not polygons.is_simple(result) or polygons.signed_area(result) <= 0:
        raise InputError(f"offsetting a closed curve by {distance:g} µm makes it intersect itself "
                         "(the offset is larger than the curve's radius of curvature)")
    return result
