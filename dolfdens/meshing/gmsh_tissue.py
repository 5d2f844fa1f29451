"""Mesh a tissue geometry with gmsh: conforming 6-node triangles in walls and CML (docs/theory.md §3).

The geometry is built in gmsh's built-in kernel, where conformity holds by construction: each
tracheid's outer perimeter is *one* set of gmsh curves, used both as the outer loop of the
tracheid's wall surface and as a hole of the CML surface, so wall and CML share their nodes on
it (the job a boolean fragment does in the OpenCASCADE kernel, without the cost of booleans on a
few hundred splines, and the same in gmsh 4.8 and 4.13). Lumens are holes of the wall surfaces
and are not meshed.

Curves. The stored perimeter points are thinned to control points about one element apart (and
at most 15° of turning apart, so rounded corners keep their shape); a closed curve is split at
its sharp corners (turning > 30°, e.g. the corners of a polygonal outline), or else into four
pieces, and each piece is a gmsh ``Spline`` through its control points (a line when it has only
two). The mid-side nodes of the second-order elements lie on these splines.

Element size. ``size_um`` applies on the lumens and through the walls; ``cml_size_um`` on the
tracheids' outer perimeters and the outline, so in the CML (the walls grade between the two).
Defaults: ``size_um`` = (thinnest wall, t_wall − t_CML) / 2, so that there are at least two
elements across every wall (docs/theory.md §3), and ``cml_size_um`` = 0.75·``size_um``, the ratio of the
study's 1.5 µm in the CML to 2 µm in the walls (docs/theory.md §6). The CML between two tracheids is
2·t_CML = 0.7 µm thick (t_CML on the free surface), so it has at least one element across
whatever the size.

Valid curved elements. A CML element between an outer perimeter that bends towards it and the
next curve has all its nodes on curves; if an element edge spans too much of the bend, its
mid-side node folds the element. So the outer perimeters are refined at bends tighter than
``cml_size_um / ARC_PER_ELEMENT`` (an element edge turns at most 45° there), growing back to the
CML size along the curve; then gmsh's high-order optimisers run where an element is still
inverted, and as a last resort the curved edges of the few elements left are made straight
(moving a mid-side node by the sagitta of its edge, hundredths of a µm). Valid is not enough for
the explicit step: an element whose Jacobian nearly vanishes at a corner folds there under small
displacements, so the same repair applies to every element whose scaled Jacobian
(:func:`scaled_jacobians`) is below :data:`MIN_SCALED_JACOBIAN`. Nor is a valid Jacobian enough:
gmsh can put the mid-side node of a short edge at a spline's end far off the curve (in a grown
growth-ring section, 8 µm from the middle of a 0.3 µm edge), which makes a valid element whose
edge loops into the lumen — it overlaps the lumen, inflates the contact search radius of the whole
surface and stiffens the stable increment. So the same repair applies to every element with an
edge whose mid-side node lies farther than :data:`MAX_EDGE_BULGE` chords from the chord's middle
(:func:`edge_bulges`). The Jacobian of every element is checked (:func:`count_inverted`) and the
mesh refused if one is inverted.

Checks before meshing (:func:`check_geometry`): :meth:`TissueGeometry.check` (simple, nested,
non-overlapping curves, naming the tracheid), and that no wall is thinner than half an element
(``RESOLVABLE_ELEMENTS_ACROSS``): below that gmsh can only fill it with slivers.

Lengths µm, areas µm².
"""
from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Any

import numpy as np
from mpi4py import MPI

from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.meshing import tags as tagging
from dolfdens.tissue import polygons
from dolfdens.tissue.geometry import TissueGeometry

#: Elements across the thinnest wall that the default element size gives (docs/theory.md §3).
DEFAULT_ELEMENTS_ACROSS = 2.0
#: A wall must be at least this many element sizes thick to be meshed at all.
RESOLVABLE_ELEMENTS_ACROSS = 0.5
#: cml_size / size by default: the study's 1.5 µm / 2 µm (docs/theory.md §6).
CML_SIZE_RATIO = 0.75
#: Turning (radians) above which a curve point is a corner that splits the curve.
CORNER_ANGLE = np.radians(30.0)
#: Largest turning (radians) between two spline control points.
CONTROL_TURN = np.radians(15.0)
#: Largest turning (radians) of a curve along one element edge at tight bends (45°).
ARC_PER_ELEMENT = np.radians(45.0)
#: Growth of the element size along a curve away from a tight bend (µm per µm).
SIZE_GRADING = 0.5
#: gmsh element type of the 6-node triangle.
GMSH_TRIANGLE6 = 9
#: Smallest scaled Jacobian (:func:`scaled_jacobians`) a curved element may have. The explicit
#: step's strain at a node goes with ∂N/∂X ∝ 1/det ∂X/∂ξ there: an element whose Jacobian nearly
#: vanishes at a corner (a strongly curved CML sliver) folds there under a displacement its
#: neighbours carry with ease, and aborts a densification long before the tissue is crushed.
MIN_SCALED_JACOBIAN = 0.3
#: Largest distance of a mid-side node from the middle of its edge's chord, in chords. A circular
#: arc bulges tan(θ/4)/2 chords for a turning θ: 0.5 is a half circle, far beyond the ≤ 45° an
#: element edge turns at the mesher's tight bends (0.1 chord); the grown tissue meshes stay below
#: 0.42, while a misplaced mid-side node sits tens of chords away.
MAX_EDGE_BULGE = 0.5


@dataclasses.dataclass
class MeshReport:
    """What :func:`mesh_tissue` made (lengths µm, areas µm², time s).

    ``min_elements_across`` is measured on the mesh (:func:`elements_across_walls`) and
    ``thinnest_tracheid`` is the tracheid where it is smallest. Areas ``*_mesh`` are integrals
    over the mesh (lumen areas from boundary integrals over the lumen facets), ``*_geometry`` the
    polygon areas of the geometry. ``mesh``, ``cell_tags`` and ``facet_tags`` are the dolfinx
    objects (on the communicator of the call).
    """

    elements: int
    nodes: int
    tracheids: int
    size_um: float
    cml_size_um: float
    min_elements_across: float
    thinnest_tracheid: int
    porosity: float
    porosity_geometry: float
    material_area_mesh: float
    material_area_geometry: float
    lumen_area_mesh: float
    lumen_area_geometry: float
    section_area_mesh: float
    section_area_geometry: float
    inverted_elements: int
    min_scaled_jacobian: float
    meshing_time_s: float
    files: dict[str, str] = dataclasses.field(default_factory=dict)
    mesh: Any = dataclasses.field(default=None, repr=False, compare=False)
    cell_tags: Any = dataclasses.field(default=None, repr=False, compare=False)
    facet_tags: Any = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def area_error(self) -> float:
        """Relative difference of the meshed wall + CML area from the geometry's."""
        return abs(self.material_area_mesh - self.material_area_geometry) / self.material_area_geometry

    @property
    def lumen_area_error(self) -> float:
        """Relative difference of the meshed lumen area from the geometry's."""
        return abs(self.lumen_area_mesh - self.lumen_area_geometry) / max(self.lumen_area_geometry, 1e-300)

    def to_dict(self) -> dict[str, Any]:
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name not in ("mesh", "cell_tags", "facet_tags")}
        data.update(area_error=self.area_error, lumen_area_error=self.lumen_area_error)
        return data

    def summary(self) -> str:
        """A few lines for people: counts, resolution, porosity, area check."""
        return "\n".join([
            f"elements {self.elements}  nodes {self.nodes}  tracheids {self.tracheids}  "
            f"(6-node triangles, size {self.size_um:.3g} µm in walls, {self.cml_size_um:.3g} µm in the CML)",
            f"minimum elements across a wall {self.min_elements_across:.2f} (tracheid {self.thinnest_tracheid}); "
            f"smallest scaled Jacobian {self.min_scaled_jacobian:.2f}",
            f"mesh porosity {self.porosity:.4f} (geometry {self.porosity_geometry:.4f})",
            f"area check: walls + CML {self.material_area_mesh:.1f} µm² vs {self.material_area_geometry:.1f} µm² "
            f"({100 * self.area_error:.2f} %), lumens {self.lumen_area_mesh:.1f} µm² vs "
            f"{self.lumen_area_geometry:.1f} µm² ({100 * self.lumen_area_error:.2f} %)",
            f"meshing time {self.meshing_time_s:.1f} s",
        ])


# --------------------------------------------------------------------------------------------
# checks and sizes


def wall_gaps(geometry: TissueGeometry) -> np.ndarray:
    """Per tracheid, the thinnest distance from its lumen to its outer perimeter (t_wall − t_CML), µm."""
    return np.array([polygons.distance_to_polygon(t.outer, t.lumen).min() for t in geometry.tracheids])


def default_size(geometry: TissueGeometry, elements_across: float = DEFAULT_ELEMENTS_ACROSS) -> float:
    """Element size (µm) that puts ``elements_across`` elements across the thinnest wall."""
    return float(wall_gaps(geometry).min() / elements_across)


def check_geometry(geometry: TissueGeometry, size_um: float) -> None:
    """Fail loudly, naming the tracheid, on geometry that cannot be meshed at element size ``size_um`` (µm)."""
    geometry.check(min_wall_um=RESOLVABLE_ELEMENTS_ACROSS * size_um)


def _positive(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number (µm), got {value!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"{name} must be a positive length in µm, got {value!r}")
    return value


# --------------------------------------------------------------------------------------------
# gmsh model


def control_points(points: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thin a closed curve to spline control points.

    A point is kept every ``spacing`` µm of arc length, every ``CONTROL_TURN`` of turning, and at
    every corner (turning > ``CORNER_ANGLE`` at that point).

    Returns
    -------
    index, corner, radius
        Indices of the kept points, which of them are corners, and the curve's radius of
        curvature there (µm; ∞ where straight, and at corners): segment length over turning,
        averaged over the point and its two neighbours.
    """
    p = np.asarray(points, dtype=float)
    step = np.roll(p, -1, axis=0) - p
    length = np.linalg.norm(step, axis=1)
    heading = np.arctan2(step[:, 1], step[:, 0])
    turn = np.abs(np.angle(np.exp(1j * (heading - np.roll(heading, 1)))))  # turning at each point
    corner = turn > CORNER_ANGLE
    arc = np.concatenate([[0.0], np.cumsum(length)[:-1]])
    turned = np.cumsum(turn)
    keep = ((np.diff(np.floor(arc / spacing), prepend=-1) > 0)
            | (np.diff(np.floor(turned / CONTROL_TURN), prepend=-1) > 0))
    keep |= corner
    keep[0] = True
    index = np.nonzero(keep)[0]
    # drop kept points closer than a tenth of the spacing to the previous one (not corners)
    gap = np.linalg.norm(p[index] - p[np.roll(index, 1)], axis=1)
    close = (gap < 0.1 * spacing) & ~corner[index]
    close[0] = False
    index = index[~close]
    smooth_turn = np.where(corner, 0.0, turn)
    local_turn = (np.roll(smooth_turn, 1) + smooth_turn + np.roll(smooth_turn, -1)) / 3
    local_length = (np.roll(length, 1) + length) / 2
    radius = np.full(len(p), np.inf)
    bent = local_turn > 1e-9
    radius[bent] = local_length[bent] / local_turn[bent]
    return index, corner[index], radius[index]


def _add_closed_curve(geo, points: np.ndarray, mesh_size: float, refine_bends: bool = False) -> list[int]:
    """Add a closed curve as splines through its control points; returns the curve tags in order.

    The curve is split into pieces at its corners, at both ends of every tight bend (radius
    below ``mesh_size / ARC_PER_ELEMENT``) and where the size has grown back to ``mesh_size``
    beside a bend. gmsh grades the element size along each piece between the sizes of its end
    points: ``mesh_size`` (µm), except at the ends of a tight bend, where it is
    ``radius · ARC_PER_ELEMENT``, so that an element edge turns by at most that angle there and
    a curved 6-node triangle in the thin CML beside it cannot fold. Only the tracheids' outer
    perimeters need this (``refine_bends``): there the CML lies on the concave side of the bend.
    Lumens, holes and the outline bulge away from the elements beside them.
    """
    index, corner, radius = control_points(points, mesh_size)
    p = np.asarray(points, dtype=float)[index]
    n = len(p)
    if n < 4:
        raise InputError(f"a closed curve has only {n} control points at a spacing of {mesh_size:.3g} µm")
    tight = (radius * ARC_PER_ELEMENT < mesh_size) & refine_bends
    sizes = np.where(tight, np.maximum(radius * ARC_PER_ELEMENT, 0.02 * mesh_size), mesh_size)
    starts = tight & ~np.roll(tight, 1)
    ends = tight & ~np.roll(tight, -1)
    breaks = set(np.nonzero(corner | starts | ends)[0].tolist())
    # from each end of a tight bend the size grows back to mesh_size over (mesh_size − size)/SIZE_GRADING
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1))])
    total = arc[-1]
    for k in np.nonzero(starts | ends)[0]:
        ramp = (mesh_size - sizes[k]) / SIZE_GRADING
        direction = 1 if ends[k] else -1
        distance = (direction * (arc[:-1] - arc[k])) % total  # arc length from k in that direction
        beyond = np.nonzero((distance >= ramp) & ~tight)[0]
        if len(beyond):
            first = beyond[np.argmin(distance[beyond])]
            path = (k + direction * np.arange(1, (direction * (first - k)) % n + 1)) % n
            if not tight[path[:-1]].any():  # does not run into the next bend
                breaks.add(int(first))
    breaks = sorted(breaks)
    if len(breaks) < 2:  # smooth, gentle curve: four pieces (plus the single break, if any)
        breaks = sorted(set(breaks) | {int(round(k * n / 4)) % n for k in range(4)})
    point_tags = [geo.addPoint(float(x), float(y), 0.0, float(h)) for (x, y), h in zip(p, sizes)]
    curves = []
    for a, b in zip(breaks, breaks[1:] + [breaks[0] + n]):
        piece = [point_tags[k % n] for k in range(a, b + 1)]
        curves.append(geo.addLine(*piece) if len(piece) == 2 else geo.addSpline(piece))
    return curves


def periodic_pieces(outline: np.ndarray, period: tuple[float, float], splits: np.ndarray,
                    tolerance: float = 1e-6) -> tuple[list[np.ndarray], list[tuple[int, int, np.ndarray]]]:
    """The outline of a periodic tile cut into pieces that map onto each other by translations.

    The closed CCW ``outline`` is cut at its corners (turning > ``CORNER_ANGLE``) and at the
    ``splits`` (points of the outline where a side's image begins, recorded by the grower).

    Returns
    -------
    pieces
        Index arrays into ``outline``, each from one cut to the next (both included).
    pairs
        ``(slave, master, translation)``: piece ``slave`` is piece ``master`` moved by
        ``translation`` (a lattice vector of ``period``, µm) and run backwards, as opposite sides
        of a tile run. Every piece is in exactly one pair.
    """
    p = np.asarray(outline, dtype=float)
    n = len(p)
    step = np.roll(p, -1, axis=0) - p
    heading = np.arctan2(step[:, 1], step[:, 0])
    turn = np.abs(np.angle(np.exp(1j * (heading - np.roll(heading, 1)))))
    cuts = set(np.nonzero(turn > CORNER_ANGLE)[0].tolist())
    scale = max(period)
    for point in np.asarray(splits, dtype=float).reshape(-1, 2):
        distance = np.linalg.norm(p - point, axis=1)
        if distance.min() > tolerance * scale:
            raise InputError(f"periodic tile: split point {point.round(6).tolist()} is not on the outline")
        cuts.add(int(np.argmin(distance)))
    if not cuts:
        raise InputError("periodic tile: the outline has no corner and no split point to cut it into sides; "
                         "it is not a tile of the recorded period")
    cuts = sorted(cuts)
    pieces = [np.arange(a, b + 1) % n for a, b in zip(cuts, cuts[1:] + [cuts[0] + n])]
    W, H = period
    lattice = [np.array([i * W, j * H]) for i in (-1, 0, 1) for j in (-1, 0, 1) if i or j]
    ends = np.array([[p[piece[0]], p[piece[-1]]] for piece in pieces])
    pairs, paired = [], set()
    for master, (start, end) in enumerate(ends):
        if master in paired:
            continue
        for slave in range(len(pieces)):
            if slave == master or slave in paired:
                continue
            translation = ends[slave, 1] - start  # the slave runs backwards: its end is the master's start, moved
            if (np.linalg.norm(ends[slave, 0] - end - translation) < tolerance * scale
                    and any(np.linalg.norm(translation - t) < tolerance * scale for t in lattice)):
                pairs.append((slave, master, np.round(translation / [W, H]) * [W, H]))
                paired |= {master, slave}
                break
    if len(paired) != len(pieces):
        lonely = sorted(set(range(len(pieces))) - paired)
        raise InputError(f"periodic tile: outline pieces {lonely} have no image on the opposite side; the outline "
                         "is not a tile of the recorded period")
    return pieces, pairs


def _thinned(points: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of interior points of an open polyline about ``spacing`` µm apart (ends excluded)."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    count = max(int(np.ceil(arc[-1] / spacing)), 1)
    targets = arc[-1] * np.arange(1, count) / count
    return np.unique(np.clip(np.searchsorted(arc, targets), 1, len(points) - 2)) if len(points) > 2 else np.zeros(0, int)


def _add_periodic_outline(geo, outline: np.ndarray, periodic: dict, mesh_size: float):
    """Add a periodic tile's outline (:func:`periodic_pieces`): the curves in order, and the
    ``(slave curve, master curve, translation)`` pairs for ``gmsh.model.mesh.setPeriodic``."""
    pieces, pairs = periodic_pieces(outline, tuple(periodic["period_um"]), np.asarray(periodic["split_points_um"]))
    p = np.asarray(outline, dtype=float)
    corner_tags = {int(piece[0]): geo.addPoint(*p[piece[0]], 0.0, mesh_size) for piece in pieces}
    interior: dict[int, list[int]] = {}
    curve_of = {}
    masters = {m for _, m, _ in pairs}
    translation_of = {s: (m, t) for s, m, t in pairs}
    for k, piece in enumerate(pieces):
        if k in masters:
            points = p[piece]
            interior[k] = [geo.addPoint(*points[i], 0.0, mesh_size) for i in _thinned(points, mesh_size)]
    for k, piece in enumerate(pieces):
        if k not in masters:  # the master's control points, moved across and run backwards
            master, t = translation_of[k]
            points = p[pieces[master]]
            interior[k] = [geo.addPoint(*(points[i] + t), 0.0, mesh_size)
                           for i in _thinned(points, mesh_size)[::-1]]
    for k, piece in enumerate(pieces):
        chain = [corner_tags[int(piece[0])]] + interior[k] + [corner_tags[int(piece[-1])]]
        curve_of[k] = geo.addLine(*chain) if len(chain) == 2 else geo.addSpline(chain)
    curves = [curve_of[k] for k in range(len(pieces))]
    return curves, [(curve_of[s], curve_of[m], t) for s, m, t in pairs]


def _translation_matrix(translation: np.ndarray) -> list[float]:
    """The 4 × 4 affine matrix (row-major) of a translation in the plane, as gmsh takes it."""
    return [1, 0, 0, float(translation[0]), 0, 1, 0, float(translation[1]), 0, 0, 1, 0, 0, 0, 0, 1]


def _build_model(gmsh, geometry: TissueGeometry, size: float, cml_size: float,
                 frame: float | None = None) -> dict[str, Any]:
    """The gmsh geometry, surfaces and physical groups of ``geometry`` (built-in kernel); with a
    ``frame`` (µm), also a rectangle that far outside the bounding box, the space between it and
    the outlines meshed as the frame (cells and outer facets tagged ``FRAME_TAG``)."""
    geo = gmsh.model.geo
    outer_size = min(size, cml_size)
    outline_loops, hole_loops = [], []
    outline_curves, hole_curves = [], []
    periodic = geometry.provenance.get("periodic")
    periodic_pairs = []
    for outline in geometry.outlines:
        if periodic:
            curves, periodic_pairs = _add_periodic_outline(geo, outline, periodic, cml_size)
        else:
            curves = _add_closed_curve(geo, outline, cml_size)
        outline_curves += curves
        outline_loops.append(geo.addCurveLoop(curves))
    for hole in geometry.holes:
        curves = _add_closed_curve(geo, hole, cml_size)
        hole_curves += curves
        hole_loops.append(geo.addCurveLoop(curves))
    walls, lumens, outer_loops = {}, {}, []
    for t in geometry.tracheids:
        outer = geo.addCurveLoop(_add_closed_curve(geo, t.outer, outer_size, refine_bends=True))
        lumen_curves = _add_closed_curve(geo, t.lumen, size)
        walls[t.id] = geo.addPlaneSurface([outer, geo.addCurveLoop(lumen_curves)])
        lumens[t.id] = lumen_curves
        outer_loops.append(outer)
    # each hole and tracheid goes into the CML surface of the outline that contains it
    def owner(point: np.ndarray) -> int:
        inside = [k for k, o in enumerate(geometry.outlines) if polygons.contains_points(o, point[None])[0]]
        return inside[0] if inside else 0

    cml_surfaces = []
    for k, loop in enumerate(outline_loops):
        holes = [h for h, c in zip(hole_loops, geometry.holes) if owner(c[0]) == k]
        holes += [o for o, t in zip(outer_loops, geometry.tracheids) if owner(t.outer[0]) == k]
        cml_surfaces.append(geo.addPlaneSurface([loop] + holes))
    frame_surfaces, frame_curves = [], []
    if frame is not None:
        low, high = geometry.bounding_box
        corners = [(low[0] - frame, low[1] - frame), (high[0] + frame, low[1] - frame),
                   (high[0] + frame, high[1] + frame), (low[0] - frame, high[1] + frame)]
        frame_size = max(cml_size, min(frame / 4, 4 * size))
        points = [geo.addPoint(x, y, 0.0, frame_size) for x, y in corners]
        frame_curves = [geo.addLine(points[k], points[(k + 1) % 4]) for k in range(4)]
        frame_surfaces = [geo.addPlaneSurface([geo.addCurveLoop(frame_curves)] + outline_loops)]
    geo.synchronize()
    if frame_surfaces:
        gmsh.model.addPhysicalGroup(2, frame_surfaces, tagging.FRAME_TAG)
        gmsh.model.setPhysicalName(2, tagging.FRAME_TAG, "frame")
        gmsh.model.addPhysicalGroup(1, frame_curves, tagging.FRAME_BOUNDARY_TAG)
        gmsh.model.setPhysicalName(1, tagging.FRAME_BOUNDARY_TAG, "frame boundary")
    for slave, master, translation in periodic_pairs:
        gmsh.model.mesh.setPeriodic(1, [slave], [master], _translation_matrix(translation))
    gmsh.model.addPhysicalGroup(2, cml_surfaces, tagging.CML_TAG)
    gmsh.model.setPhysicalName(2, tagging.CML_TAG, "CML")
    for tid, surface in walls.items():
        gmsh.model.addPhysicalGroup(2, [surface], tagging.tracheid_tag(tid))
        gmsh.model.setPhysicalName(2, tagging.tracheid_tag(tid), f"wall {tid}")
    gmsh.model.addPhysicalGroup(1, outline_curves + hole_curves, tagging.OUTER_BOUNDARY_TAG)
    gmsh.model.setPhysicalName(1, tagging.OUTER_BOUNDARY_TAG, "outer boundary")
    for tid, curves in lumens.items():
        gmsh.model.addPhysicalGroup(1, curves, tagging.tracheid_tag(tid))
        gmsh.model.setPhysicalName(1, tagging.tracheid_tag(tid), f"lumen {tid}")
    return {"walls": walls, "cml": cml_surfaces, "outer_curves": outline_curves + hole_curves,
            "periodic_pairs": periodic_pairs, "frame_surfaces": frame_surfaces,
            "frame_size": frame_size if frame_surfaces else None, "outline_curves": outline_curves}


def _set_field_number(gmsh, field: int, names: tuple[str, ...], value) -> None:
    """Set a field option under its gmsh 4.13 name or its older gmsh 4.8 alias."""
    setter = gmsh.model.mesh.field.setNumbers if isinstance(value, list) else gmsh.model.mesh.field.setNumber
    for name in names:
        try:
            setter(field, name, value)
            return
        except Exception:  # noqa: BLE001 - gmsh raises a plain Exception for an unknown option
            continue
    raise RuntimeError(f"gmsh field option {names[0]!r} is not known to this gmsh")


def _restricted(gmsh, field: int, surfaces: list[int], curves: list[int]) -> int:
    """``field`` on the given surfaces and curves only (elsewhere it does not constrain the size)."""
    restrict = gmsh.model.mesh.field.add("Restrict")
    _set_field_number(gmsh, restrict, ("InField", "IField"), field)
    _set_field_number(gmsh, restrict, ("SurfacesList", "FacesList"), [float(s) for s in surfaces])
    _set_field_number(gmsh, restrict, ("CurvesList", "EdgesList"), [float(c) for c in curves])
    return restrict


def _size_fields(gmsh, entities: dict, geometry: TissueGeometry, size: float, cml_size: float) -> None:
    """The background size: the outline's skin refinement (:func:`_refine_outer_skin`) and, around a
    framed section, a frame whose elements grow from the section's size at the outline to the
    frame's size at its outer edge — the frame is homogeneous and needs no wall-size elements (at
    the section's size everywhere it had 20 times the section's elements)."""
    field = gmsh.model.mesh.field
    skin = 3.0 * geometry.cml_thickness < cml_size
    frame = entities["frame_surfaces"]
    if not frame:
        if skin:
            field.setAsBackgroundMesh(_refine_outer_skin(gmsh, entities["outer_curves"], geometry.cml_thickness,
                                                         cml_size))
        return
    section = list(entities["walls"].values()) + list(entities["cml"])
    gmsh.option.setNumber("Mesh.MeshSizeMax", entities["frame_size"])
    # sizes extended from the outline's fine segments would fill the frame: the fields decide instead
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    cap = field.add("MathEval")
    field.setString(cap, "F", repr(float(max(size, cml_size))))
    parts = [_restricted(gmsh, cap, section, [])]
    if skin:
        parts.append(_restricted(gmsh, _refine_outer_skin(gmsh, entities["outer_curves"], geometry.cml_thickness,
                                                          cml_size), section, entities["outer_curves"]))
    distance = field.add("Distance")
    _set_field_number(gmsh, distance, ("CurvesList", "EdgesList"), [float(c) for c in entities["outline_curves"]])
    _set_field_number(gmsh, distance, ("Sampling", "NumPointsPerCurve"), 200)
    growth = field.add("Threshold")
    _set_field_number(gmsh, growth, ("InField", "IField"), distance)
    _set_field_number(gmsh, growth, ("SizeMin", "LcMin"), float(max(size, cml_size)))
    _set_field_number(gmsh, growth, ("SizeMax", "LcMax"), float(entities["frame_size"]))
    _set_field_number(gmsh, growth, ("DistMin",), 0.0)
    _set_field_number(gmsh, growth, ("DistMax",), 2.0 * float(entities["frame_size"]))
    parts.append(_restricted(gmsh, growth, frame, []))
    smallest = field.add("Min")
    _set_field_number(gmsh, smallest, ("FieldsList",), [float(f) for f in parts])
    field.setAsBackgroundMesh(smallest)


def _refine_outer_skin(gmsh, curves: list[int], skin: float, size: float) -> int:
    """Small elements along the outer boundary, where the CML is only t_CML thick.

    Between the outline and the outermost tracheids the CML is a skin of t_CML (0.35 µm); elements
    of the CML size there are slivers that a plate or a shaking tie turns inside out. A distance
    field makes the size ``3 · skin`` on the boundary (triangles of aspect ≲ 3), growing to ``size`` one size away;
    returns the field.
    """
    field = gmsh.model.mesh.field
    distance = field.add("Distance")
    _set_field_number(gmsh, distance, ("CurvesList", "EdgesList"), [float(c) for c in curves])
    _set_field_number(gmsh, distance, ("Sampling", "NumPointsPerCurve"), 200)
    threshold = field.add("Threshold")
    _set_field_number(gmsh, threshold, ("InField", "IField"), distance)
    _set_field_number(gmsh, threshold, ("SizeMin", "LcMin"), 3.0 * skin)
    _set_field_number(gmsh, threshold, ("SizeMax", "LcMax"), size)
    _set_field_number(gmsh, threshold, ("DistMin",), skin)
    _set_field_number(gmsh, threshold, ("DistMax",), skin + size)
    return threshold


def _set_options(gmsh, size: float, cml_size: float, algorithm: int) -> None:
    option = gmsh.option.setNumber
    option("Mesh.ElementOrder", 2)
    option("Mesh.SecondOrderLinear", 0)  # mid-side nodes on the curves
    option("Mesh.HighOrderOptimize", 0)  # run on demand, see _untangle
    option("Mesh.HighOrderThresholdMin", MIN_SCALED_JACOBIAN)  # what the optimisers aim for
    option("Mesh.Algorithm", algorithm)
    option("Mesh.MeshSizeFromPoints", 1)
    option("Mesh.MeshSizeExtendFromBoundary", 1)
    option("Mesh.MeshSizeFromCurvature", 0)  # slow on many splines in gmsh 4.8
    option("Mesh.MeshSizeMax", max(size, cml_size))
    option("Mesh.MeshSizeMin", 0.0)
    option("Mesh.Binary", 1)
    option("Mesh.MshFileVersion", 4.1)


def _wall_elements(gmsh, surfaces: dict[int, int]) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Node coordinates (indexed by gmsh node tag) and each wall's 6-node triangles (node tags)."""
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    x = np.zeros((int(node_tags.max()) + 1, 2))
    x[node_tags.astype(np.int64)] = coords.reshape(-1, 3)[:, :2]
    elements = {}
    for tid, surface in surfaces.items():
        types, _, nodes = gmsh.model.mesh.getElements(2, surface)
        for kind, node_list in zip(types, nodes):
            if kind != GMSH_TRIANGLE6:
                raise RuntimeError(f"gmsh made elements of type {kind} in the wall of tracheid {tid}, "
                                   "expected 6-node triangles")
            elements[tid] = node_list.astype(np.int64).reshape(-1, 6)
    return x, elements


# --------------------------------------------------------------------------------------------
# measures on the mesh


def elements_across_walls(geometry: TissueGeometry, x: np.ndarray, wall_elements: dict[int, np.ndarray],
                          rays: int = 48, samples: int = 40) -> dict[int, float]:
    """Per tracheid: how many elements there are across its wall, measured on the mesh.

    From ``rays`` points spread along the lumen, a ray runs along the outward normal across the
    wall; ``samples`` points on it are located in the wall's elements (their straight-sided
    corner triangles). Along each ray the piece inside each element is measured; the ray's
    count is its length in the wall divided by its longest piece (2 when the wall is split in
    two equal pieces, 1 when one element spans it). The tracheid's value is the smallest over
    its rays. ``x`` are node coordinates by node index, ``wall_elements`` each wall's elements
    (first three columns the corners).
    """
    result = {}
    for t in geometry.tracheids:
        cells = wall_elements[t.id][:, :3]
        corners = x[cells]  # (n, 3, 2)
        lumen = t.lumen
        pick = np.linspace(0, len(lumen), rays, endpoint=False).astype(int)
        tangent = np.roll(lumen, -1, axis=0)[pick] - np.roll(lumen, 1, axis=0)[pick]
        normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])  # outward for a CCW lumen
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        length = 2.0 * t.wall_thickness
        s = (np.arange(samples) + 0.5) / samples * length
        points = lumen[pick][:, None, :] + s[None, :, None] * normal[:, None, :]  # (rays, samples, 2)
        owner = _locate(points.reshape(-1, 2), corners).reshape(rays, samples)
        counts = np.zeros((rays, len(cells) + 1), dtype=int)
        np.add.at(counts, (np.repeat(np.arange(rays), samples), owner.ravel() + 1), 1)
        inside = counts[:, 1:]
        total = inside.sum(axis=1)
        longest = inside.max(axis=1)
        valid = longest > 0
        result[t.id] = float((total[valid] / longest[valid]).min()) if valid.any() else 0.0
    return result


def _locate(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Index of the triangle ``corners`` (n, 3, 2) that contains each point, −1 where none."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    v0, v1 = b - a, c - a
    det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
    d = points[:, None, :] - a[None]
    l1 = (d[..., 0] * v1[None, :, 1] - d[..., 1] * v1[None, :, 0]) / det
    l2 = (v0[None, :, 0] * d[..., 1] - v0[None, :, 1] * d[..., 0]) / det
    inside = (l1 >= -1e-12) & (l2 >= -1e-12) & (l1 + l2 <= 1 + 1e-12)
    return np.where(inside.any(axis=1), inside.argmax(axis=1), -1)


#: DOLFINx's node order of the 6-node triangle in gmsh's: v0 v1 v2, then the mid-side nodes of
#: edges (1,2), (0,2), (0,1) (gmsh: (0,1), (1,2), (2,0)).
GMSH_TO_DOLFINX_TRIANGLE6 = np.array([0, 1, 2, 4, 5, 3])
#: (mid-side node, its edge's two corners) of the 6-node triangle in DOLFINx order.
MID_SIDE_EDGES = ((3, (1, 2)), (4, (0, 2)), (5, (0, 1)))


def p2_jacobians(x: np.ndarray) -> np.ndarray:
    """Jacobian determinants of 6-node triangles ``x`` (cells, 6, 2) in DOLFINx order, at the three
    corners, the three mid-side nodes and the centroid: shape (7, cells)."""
    points = np.array([[0, 0], [1, 0], [0, 1], [0.5, 0.5], [0, 0.5], [0.5, 0], [1 / 3, 1 / 3]])
    det = np.empty((len(points), len(x)))
    for k, (xi, eta) in enumerate(points):
        l0 = 1 - xi - eta
        # derivatives of the P2 shape functions (DOLFINx order) with respect to xi and eta
        dxi = np.array([-(4 * l0 - 1), 4 * xi - 1, 0, 4 * eta, -4 * eta, 4 * (l0 - xi)])
        deta = np.array([-(4 * l0 - 1), 0, 4 * eta - 1, 4 * xi, 4 * (l0 - eta), -4 * xi])
        jx = np.einsum("k,cki->ci", dxi, x)
        je = np.einsum("k,cki->ci", deta, x)
        det[k] = jx[:, 0] * je[:, 1] - jx[:, 1] * je[:, 0]
    return det


def scaled_jacobians(x: np.ndarray) -> np.ndarray:
    """The smallest Jacobian determinant of each 6-node triangle ``x`` (cells, 6, 2; DOLFINx order)
    over its nodes and centroid, over that of its straight-sided triangle, (cells,): 1 for a
    straight-sided element, ≤ 0 for an inverted one (or a degenerate straight triangle)."""
    det = p2_jacobians(x)
    a, b, c = x[:, 0], x[:, 1], x[:, 2]
    straight = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = (det / straight).min(axis=0)
    return np.where(straight != 0, scaled, 0.0)


def edge_bulges(x: np.ndarray) -> np.ndarray:
    """The largest distance of a mid-side node from the middle of its edge's chord, over the
    chord's length, of each 6-node triangle ``x`` (cells, 6, 2; DOLFINx order), (cells,): 0 for a
    straight-sided element, tan(θ/4)/2 for an edge that is a circular arc turning through θ."""
    bulge = np.zeros(len(x))
    for mid, (i, j) in MID_SIDE_EDGES:
        chord = np.linalg.norm(x[:, j] - x[:, i], axis=1)
        offset = np.linalg.norm(x[:, mid] - 0.5 * (x[:, i] + x[:, j]), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            bulge = np.maximum(bulge, np.where(chord > 0, offset / chord, np.inf))
    return bulge


def count_inverted(x: np.ndarray) -> int:
    """How many 6-node triangles ``x`` (cells, 6, 2; DOLFINx order) have a Jacobian that changes
    sign or vanishes: the determinant at the corners, mid-side nodes and centroid must all have
    the sign of the straight-sided triangle."""
    det = p2_jacobians(x)
    a, b, c = x[:, 0], x[:, 1], x[:, 2]
    straight = np.sign((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    return int(np.count_nonzero(np.any(det * straight <= 0, axis=0) | (straight == 0)))


def inverted_cells(mesh) -> int:
    """Number of local cells of a 6-node triangle dolfinx mesh that are inverted (:func:`count_inverted`)."""
    return count_inverted(mesh.geometry.x[:, :2][_compat.geometry_dofmap(mesh)])


def distorted_cells(mesh) -> tuple[int, float]:
    """Local cells of a 6-node triangle dolfinx mesh whose scaled Jacobian is below
    :data:`MIN_SCALED_JACOBIAN` or whose edges bulge more than :data:`MAX_EDGE_BULGE`
    (:func:`edge_bulges`), and the smallest scaled Jacobian (1 for no cells)."""
    x = mesh.geometry.x[:, :2][_compat.geometry_dofmap(mesh)]
    scaled = scaled_jacobians(x)
    bad = (scaled < MIN_SCALED_JACOBIAN) | (edge_bulges(x) > MAX_EDGE_BULGE)
    return int(np.count_nonzero(bad)), float(scaled.min()) if len(scaled) else 1.0


def _gmsh_triangles(gmsh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All 6-node triangles of the current gmsh model: node tags (cells, 6) in DOLFINx order,
    node coordinates by tag, and which cells are inverted, distorted (scaled Jacobian below
    :data:`MIN_SCALED_JACOBIAN`) or have an edge bulging more than :data:`MAX_EDGE_BULGE`."""
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    x = np.zeros((int(node_tags.max()) + 1, 2))
    x[node_tags.astype(np.int64)] = coords.reshape(-1, 3)[:, :2]
    _, nodes = gmsh.model.mesh.getElementsByType(GMSH_TRIANGLE6)
    cells = nodes.astype(np.int64).reshape(-1, 6)[:, GMSH_TO_DOLFINX_TRIANGLE6]
    return cells, x, (scaled_jacobians(x[cells]) < MIN_SCALED_JACOBIAN) | (edge_bulges(x[cells]) > MAX_EDGE_BULGE)


def _untangle(gmsh, optimise: bool = True) -> int:
    """Make every curved 6-node triangle valid, not distorted (scaled Jacobian at least
    :data:`MIN_SCALED_JACOBIAN`) and without a bulging edge (:data:`MAX_EDGE_BULGE`); returns how
    many remain bad (0 on success).

    First gmsh's high-order optimisers (those of gmsh 4.8 raise when they miss their quality
    target even when they did untangle every element, so their errors are caught and the
    elements checked instead). A CML sliver whose nodes all lie on curves cannot be untangled by
    moving inner nodes; its curved edges are then made straight (the mid-side node moved to the
    middle of its chord, by the sagitta of the edge).
    """
    inverted = _gmsh_triangles(gmsh)[2].sum()
    for method in ("HighOrder", "HighOrderElastic") if optimise else ():
        if inverted == 0:
            return 0
        try:
            gmsh.model.mesh.optimize(method)
        except Exception:  # noqa: BLE001 - gmsh raises a bare Exception; the check below decides
            pass
        inverted = _gmsh_triangles(gmsh)[2].sum()
    for _ in range(3):
        cells, x, bad = _gmsh_triangles(gmsh)
        if not bad.any():
            return 0
        for cell in cells[bad]:
            for mid, (i, j) in MID_SIDE_EDGES:
                middle = 0.5 * (x[cell[i]] + x[cell[j]])
                parametric = gmsh.model.mesh.getNode(int(cell[mid]))[1]  # 2 values in 4.8, 4 in 4.13
                gmsh.model.mesh.setNode(int(cell[mid]), [float(middle[0]), float(middle[1]), 0.0], list(parametric))
    return int(_gmsh_triangles(gmsh)[2].sum())


def _straighten_curves(gmsh, curves: list[int]) -> None:
    """Put the mid-side node of every element edge on ``curves`` on its chord.

    A periodic tile's outline is straight between its corners but for the gentle undulation (a
    sagitta of hundredths of a µm per edge), and the high-order optimisers may move a mid-side
    node on one side of the tile and not its image on the other: straight edges on both sides
    keep opposite sides exact translates, which periodic conditions need.
    """
    for curve in curves:
        types, _, nodes = gmsh.model.mesh.getElements(1, curve)
        for kind, tags in zip(types, nodes):
            if kind != 8:  # 3-node line
                continue
            for first, second, middle in np.asarray(tags, dtype=np.int64).reshape(-1, 3):
                a = np.asarray(gmsh.model.mesh.getNode(int(first))[0])
                b = np.asarray(gmsh.model.mesh.getNode(int(second))[0])
                parametric = gmsh.model.mesh.getNode(int(middle))[1]
                gmsh.model.mesh.setNode(int(middle), [float(v) for v in 0.5 * (a + b)], list(parametric))


def _copy_periodic_nodes(gmsh, pairs) -> float:
    """Move every node of a slave curve onto its master node's image (``pairs`` of (slave,
    master, translation)); returns the largest move (µm).

    gmsh copies a master curve's nodes onto its slave, but the high-order optimisers may slide a
    node along one of them afterwards; periodic conditions need exact images.
    """
    largest = 0.0
    for slave, master, translation in pairs:
        master_tags, master_x, _ = gmsh.model.mesh.getNodes(1, master, includeBoundary=True)
        slave_tags, slave_x, _ = gmsh.model.mesh.getNodes(1, slave, includeBoundary=True)
        images = np.asarray(master_x).reshape(-1, 3)[:, :2] + np.asarray(translation)[:2]
        slave_x = np.asarray(slave_x).reshape(-1, 3)[:, :2]
        from scipy.spatial import cKDTree

        distance, nearest = cKDTree(images).query(slave_x)
        largest = max(largest, float(distance.max()) if len(distance) else 0.0)
        for tag, k, moved in zip(slave_tags, nearest, distance):
            if moved > 0:
                parametric = gmsh.model.mesh.getNode(int(tag))[1]
                gmsh.model.mesh.setNode(int(tag), [float(images[k, 0]), float(images[k, 1]), 0.0], list(parametric))
    return largest


def mesh_areas(mesh, cell_tags, facet_tags, tracheid_ids, frame: bool = False) -> tuple[float, float]:
    """(wall + CML area, Σ lumen areas) of a tissue mesh, µm², summed over all ranks.

    The lumen of tracheid i is a hole; its area is −½∮ x·n ds over its facets (n the outward
    normal of the mesh, which points into the lumen). With ``frame``, the embedding frame's cells
    are left out.
    """
    import dolfinx.fem
    import ufl

    one = dolfinx.fem.Constant(mesh, _compat.ScalarType(1.0))
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=cell_tags)
    material = dolfinx.fem.assemble_scalar(dolfinx.fem.form(one * dx))
    if frame:
        material -= dolfinx.fem.assemble_scalar(dolfinx.fem.form(one * dx(tagging.FRAME_TAG)))
    x = ufl.SpatialCoordinate(mesh)
    n = ufl.FacetNormal(mesh)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=facet_tags)
    lumen_tags = [int(tagging.tracheid_tag(i)) for i in tracheid_ids]
    lumen = 0.0
    if lumen_tags:
        measure = ds(lumen_tags[0])
        for tag in lumen_tags[1:]:
            measure = measure + ds(tag)
        lumen = dolfinx.fem.assemble_scalar(dolfinx.fem.form(-0.5 * ufl.dot(x, n) * measure))
    return (float(mesh.comm.allreduce(material, op=MPI.SUM)), float(mesh.comm.allreduce(lumen, op=MPI.SUM)))


# --------------------------------------------------------------------------------------------
# the mesher


def mesh_tissue(geometry: TissueGeometry, size_um: float | None = None, cml_size_um: float | None = None,
                out: str | pathlib.Path | None = None, comm: MPI.Comm = MPI.COMM_WORLD, verbose: bool = False,
                algorithm: int = 6, write_geometry: bool = True, frame_um: float | None = None) -> MeshReport:
    """Mesh ``geometry`` with conforming 6-node triangles and write it next to its geometry.

    Parameters
    ----------
    geometry
        The tissue (µm).
    size_um
        Element size in the walls, µm; default: two elements across the thinnest wall.
    cml_size_um
        Element size in the CML and on the tracheids' outer perimeters, µm; default 0.75·size.
    out
        Path stem: writes ``STEM.msh`` (binary msh 4.1), ``STEM.xdmf`` + ``STEM.h5`` (mesh, cell
        and facet tags) and ``STEM.geometry.json``. None writes nothing.
    comm
        Communicator of the dolfinx mesh; gmsh runs on its rank 0.
    verbose
        Let gmsh print its progress.
    algorithm
        gmsh 2-D algorithm (6 = Frontal-Delaunay).
    write_geometry
        Write ``STEM.geometry.json`` (False when the geometry already lives there).
    frame_um
        Also mesh an embedding frame this wide (µm) around the section's bounding box, for a
        windowed homogenisation (:mod:`dolfdens.homogenization.window`); its cells and outer
        facets carry ``FRAME_TAG``. The section's areas in the report leave it out.

    Returns
    -------
    MeshReport
        Counts, measured resolution, porosity and area checks, the files written and the dolfinx
        mesh with its tags. Tags follow :mod:`dolfdens.meshing.tags`.
    """
    if not isinstance(geometry, TissueGeometry):
        raise InputError(f"mesh_tissue needs a TissueGeometry, got {type(geometry).__name__}")
    size = default_size(geometry) if size_um is None else _positive("element size", size_um)
    cml_size = CML_SIZE_RATIO * size if cml_size_um is None else _positive("CML element size", cml_size_um)
    check_geometry(geometry, size)
    start = time.perf_counter()
    stem = None if out is None else pathlib.Path(out)
    if stem is not None and stem.suffix in (".msh", ".xdmf", ".h5"):
        stem = stem.with_suffix("")
    across, failure = None, None
    files: dict[str, str] = {}
    with _compat.gmsh_session(verbose) as gmsh:
        if comm.rank == 0:
            gmsh.model.add("tissue")
            try:
                entities = _build_model(gmsh, geometry, size, cml_size,
                                        None if frame_um is None else _positive("frame width", frame_um))
                _set_options(gmsh, size, cml_size, int(algorithm))
                _size_fields(gmsh, entities, geometry, size, cml_size)
                gmsh.model.mesh.generate(2)
                left = _untangle(gmsh)
                if geometry.provenance.get("periodic"):
                    _straighten_curves(gmsh, entities["outer_curves"])
                    moved = _copy_periodic_nodes(gmsh, entities["periodic_pairs"])
                    if moved > 0.1 * cml_size:
                        raise InputError(f"periodic tile: a node of the outline is {moved:.3g} µm off its image "
                                         "on the opposite side after meshing")
                    left = _untangle(gmsh, optimise=False)  # straighten what the copies folded
                    _copy_periodic_nodes(gmsh, entities["periodic_pairs"])
                    left = int(_gmsh_triangles(gmsh)[2].sum())
                if left:
                    raise InputError(f"{left} curved 6-node triangles stay inverted, distorted (scaled Jacobian "
                                     f"below {MIN_SCALED_JACOBIAN}) or bulging (a mid-side node more than "
                                     f"{MAX_EDGE_BULGE} chords off its edge's middle) at element size {size:.3g} µm "
                                     f"(CML {cml_size:.3g} µm); choose smaller sizes")
                x, walls = _wall_elements(gmsh, entities["walls"])
                across = elements_across_walls(geometry, x, walls)
                if stem is not None:
                    stem.parent.mkdir(parents=True, exist_ok=True)
                    gmsh.write(str(stem.with_suffix(".msh")))
            except Exception as error:  # noqa: BLE001 - re-raised on every rank below
                failure = error
            # the other ranks wait in model_to_mesh: tell them first whether there is a mesh
            if comm.bcast(failure is None, root=0):
                mesh, cell_tags, facet_tags = _compat.model_to_mesh(gmsh.model, comm, 0, gdim=2)
            gmsh.model.remove()
            if failure is not None:
                comm.bcast(f"{type(failure).__name__}: {failure}", root=0)
                raise failure
        else:
            if not comm.bcast(None, root=0):
                message = comm.bcast(None, root=0)
                raise (InputError if message.startswith("InputError") else RuntimeError)(
                    f"meshing failed on rank 0: {message}")
            mesh, cell_tags, facet_tags = _compat.model_to_mesh(None, comm, 0, gdim=2)
    across = comm.bcast(across, root=0)
    thinnest = min(across, key=across.get)  # the tracheid with the fewest elements across
    if stem is not None:
        _compat.write_mesh_xdmf(stem.with_suffix(".xdmf"), mesh, cell_tags, facet_tags)
        if comm.rank == 0 and write_geometry:
            geometry.save(stem.parent / (stem.name + ".geometry.json"))
        files = {kind: str(stem.parent / (stem.name + suffix))
                 for kind, suffix in (("msh", ".msh"), ("xdmf", ".xdmf"), ("h5", ".h5"),
                                      ("geometry", ".geometry.json"))}
    elapsed = time.perf_counter() - start
    material, lumen = mesh_areas(mesh, cell_tags, facet_tags, geometry.ids, frame=frame_um is not None)
    lumen_geometry = float(geometry.lumen_areas.sum())
    section_geometry = geometry.section_area
    inverted = comm.allreduce(inverted_cells(mesh), op=MPI.SUM)
    min_scaled = comm.allreduce(distorted_cells(mesh)[1], op=MPI.MIN)
    report = MeshReport(
        elements=int(mesh.topology.index_map(2).size_global),
        nodes=int(mesh.geometry.index_map().size_global),
        tracheids=len(geometry.tracheids), size_um=size, cml_size_um=cml_size,
        min_elements_across=float(across[thinnest]), thinnest_tracheid=int(thinnest),
        porosity=lumen / (material + lumen), porosity_geometry=geometry.porosity,
        material_area_mesh=material, material_area_geometry=section_geometry - lumen_geometry,
        lumen_area_mesh=lumen, lumen_area_geometry=lumen_geometry,
        section_area_mesh=material + lumen, section_area_geometry=section_geometry,
        inverted_elements=int(inverted), min_scaled_jacobian=min_scaled, meshing_time_s=elapsed, files=files,
        mesh=mesh, cell_tags=cell_tags, facet_tags=facet_tags)
    if inverted:
        raise InputError(f"the mesh has {inverted} inverted 6-node triangles at element size {size:.3g} µm "
                         f"(CML {cml_size:.3g} µm); choose smaller sizes")
    return report
