"""Material axes of the cell walls: the orientation of the nearest lumen wall (docs/theory.md §2).

Each element of a tracheid wall takes the direction of the tangent of its own tracheid's lumen
perimeter at the point nearest to the element's midpoint; the wall's stiffness (wall axes:
tangent, normal) is rotated by this angle into tissue axes (x = T, y = R). Elements of the CML,
which is isotropic, take the tangent of the nearest tracheid *outer* perimeter, so that their
axes follow the middle lamella between two tracheids (the angle matters for output in wall
axes, not for the CML stiffness).

Angles are in radians from the x (T) axis, counter-clockwise, in (−π/2, π/2]: an axis, not a
direction, so θ and θ + π are the same.

The nearest point is found with a KD-tree on the perimeters sampled every ``spacing`` µm (0.1
by default, which puts the tangent within ≈ spacing / (2·radius) of the exact one on a curve of
that radius). The element's own tracheid is enforced without a loop over tracheids: every
perimeter sample carries its tracheid id as a third coordinate, scaled far beyond the size of
the section, so a query with the same third coordinate can only find samples of that tracheid.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.tissue.geometry import TissueGeometry


def axis_angle(tangent: np.ndarray) -> np.ndarray:
    """Angle of the axis along ``tangent`` (n, 2) from x, counter-clockwise, in (−π/2, π/2] (radians)."""
    theta = np.arctan2(tangent[:, 1], tangent[:, 0])
    theta = np.where(theta > np.pi / 2, theta - np.pi, theta)
    return np.where(theta <= -np.pi / 2, theta + np.pi, theta)


def sample_perimeters(curves: list[np.ndarray], spacing: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample closed curves every ≤ ``spacing`` µm.

    Returns
    -------
    points, angles, curve_index
        Samples (n, 2), the axis angle of the curve's tangent at each (radians, central
        difference of the samples) and the index of the curve each belongs to.
    """
    if not spacing > 0:
        raise InputError(f"perimeter sample spacing must be positive (µm), got {spacing!r}")
    points, angles, index = [], [], []
    for k, curve in enumerate(curves):
        closed = np.vstack([curve, curve[:1]])
        step = np.linalg.norm(np.diff(closed, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(step)])
        n = max(int(np.ceil(arc[-1] / spacing)), 8)
        s = np.linspace(0.0, arc[-1], n, endpoint=False)
        samples = np.column_stack([np.interp(s, arc, closed[:, 0]), np.interp(s, arc, closed[:, 1])])
        tangent = np.roll(samples, -1, axis=0) - np.roll(samples, 1, axis=0)
        points.append(samples)
        angles.append(axis_angle(tangent))
        index.append(np.full(n, k))
    return np.vstack(points), np.concatenate(angles), np.concatenate(index)


def wall_orientation(geometry: TissueGeometry, points: np.ndarray, tracheid_ids: np.ndarray,
                     spacing: float = 0.1) -> np.ndarray:
    """Orientation (radians, in (−π/2, π/2]) of the nearest lumen wall at ``points`` (n, 2), µm.

    ``tracheid_ids`` (n,) says whose wall each point is in: the tangent of that tracheid's lumen
    at its nearest point; 0 (CML) takes the tangent of the nearest outer perimeter of any
    tracheid. Ids not in the geometry raise :class:`InputError`.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    tracheid_ids = np.asarray(tracheid_ids, dtype=np.int64).ravel()
    if len(tracheid_ids) != len(points):
        raise InputError(f"{len(points)} points but {len(tracheid_ids)} tracheid ids")
    known = geometry.ids
    unknown = np.setdiff1d(tracheid_ids[tracheid_ids != 0], known)
    if len(unknown):
        raise InputError(f"tracheid ids {unknown[:10].tolist()} are not in the geometry "
                         f"(ids {known.min()}–{known.max()})")
    angle = np.zeros(len(points))
    in_wall = tracheid_ids != 0
    if in_wall.any():
        samples, sample_angle, owner = sample_perimeters([t.lumen for t in geometry.tracheids], spacing)
        # the id as a third coordinate, farther apart than any two points of the section
        box = geometry.bounding_box
        separation = 10.0 * (np.linalg.norm(box[1] - box[0]) + np.abs(box).max() + np.abs(points).max() + 1.0)
        tree = cKDTree(np.column_stack([samples, separation * known[owner]]))
        _, nearest = tree.query(np.column_stack([points[in_wall], separation * tracheid_ids[in_wall]]))
        angle[in_wall] = sample_angle[nearest]
    if (~in_wall).any():
        samples, sample_angle, _ = sample_perimeters([t.outer for t in geometry.tracheids], spacing)
        _, nearest = cKDTree(samples).query(points[~in_wall])
        angle[~in_wall] = sample_angle[nearest]
    return angle


def cell_midpoints(mesh) -> np.ndarray:
    """Midpoints (centroid of the corner nodes) of all local cells, owned and ghost, (n, 2) µm."""
    x = mesh.geometry.x[:, :2]
    corners = _compat.geometry_dofmap(mesh)[:, :3]
    return x[corners].mean(axis=1)


def orientation_function(mesh, cell_tracheid_ids: np.ndarray, geometry: TissueGeometry, spacing: float = 0.1):
    """The wall orientation as a DG0 dolfinx Function (radians, one value per local cell).

    ``cell_tracheid_ids`` gives, for every local cell (owned and ghost), the tracheid whose wall
    it is in, 0 for the CML (see :class:`dolfdens.meshing.load.TissueMesh`).
    """
    import dolfinx.fem

    V = _compat.function_space(mesh, "DG", 0)
    theta = dolfinx.fem.Function(V, name="wall_orientation")
    dofs = _compat.dofmap_array(V)[:, 0]
    cell_tracheid_ids = np.asarray(cell_tracheid_ids)
    if len(cell_tracheid_ids) != len(dofs):
        raise InputError(f"{len(cell_tracheid_ids)} tracheid ids for {len(dofs)} local cells")
    theta.x.array[dofs] = wall_orientation(geometry, cell_midpoints(mesh), cell_tracheid_ids, spacing)
    return theta
