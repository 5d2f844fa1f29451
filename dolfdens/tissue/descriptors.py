"""Structure descriptors of a tissue: how its files run and how its walls lie (docs/tissue.md, "Structure").

Size statistics (lumen area, wall thickness, file width; :mod:`dolfdens.tissue.morphometry`) do
not set a section's stiffness alone: whether the radial walls run as straight columns or
undulate, and whether neighbouring files are offset, matter as much. This module measures that
structure with plain functions, in the same way on the three kinds of tissue the project has —
the ROXAS tracheid table (cell centres only), a segmented micrograph and a grown section (whole
perimeters).

From cell centres (table, image or grown):

* **radial files**: each cell is linked to its nearest neighbour radially outward (a centre
  3–80 µm further along y, within a cone |Δx| < 0.35 Δy) when that cell's nearest inward
  neighbour is this one (mutual nearest); chains of links are the files;
* **file step angle**: the angle of each link from the radial direction (degrees, signed). Its
  standard deviation is how much files zigzag and drift from cell to cell;
* **file tortuosity**: the length of a file's chain of centres over the distance from its first
  to its last centre (files of ≥ 3 cells; 1 for a straight file);
* **neighbour-file offset**: for a cell, the radial distance to the nearest centre of the
  neighbouring file on its right, over the cell's radial pitch — 0 when cross walls line up
  across files, 0.5 for a brick pattern, 0.25 on average for random offsets;
* **size step along a file**: the standard deviation of ln(A_next / A) of the lumen areas of
  linked cells. Cells drawn independently with a log-area spread s give √2·s; cells that follow
  their neighbour in a file give less.

From whole perimeters only (image or grown) — the lumen perimeter of each tracheid is split into
its four sides by the direction of its outward normal (the longest run of edges facing +T, −T,
+R and −R), and each side is measured on its middle half by length, which leaves out the
rounded corners:

* **radial-wall tilt** and **tangential-wall tilt**: the angle of the line fitted to a side
  (the lumen side facing ±T lies along a radial wall, the one facing ±R along a tangential wall)
  from its ideal direction, in degrees;
* **lean correlation**: the correlation of the tilts of the left and right sides of the same
  lumen — positive when cells lean as parallelograms, negative when they taper;
* **radial-wall tortuosity**: the length of a radial-wall side over its chord (1 for a straight
  wall; bulging and undulating walls are longer);
* **double-wall thickness**: the mean over sides of the median distance from a side to the
  nearest other lumen across it (within 30° of the side's outward direction) — two cell walls
  with the CML between them — of radial and of tangential walls, and their ratio (sides with no lumen across within four of
  their own wall thicknesses face the section's free surface and are left out).

Units: µm, degrees; ratios are dimensionless.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from dolfdens.errors import InputError
from dolfdens.tissue.geometry import TissueGeometry

#: A radial neighbour lies at most this fraction of its radial distance away tangentially
#: (the same cone as the tangential neighbours of :mod:`dolfdens.tissue.morphometry`).
FILE_CONE = 0.35
#: Radial distances between linked centres (µm): closer are one cell measured twice (latewood
#: cells are 3 µm apart at the closest), farther are across a gap.
FILE_STEP_UM = (3.0, 80.0)
#: Tangential distances (µm) at which the neighbouring file is looked for.
NEIGHBOUR_FILE_UM = (10.0, 80.0)
#: A lumen side faces the free surface when no other lumen is within this many of its own wall
#: thicknesses.
FREE_SIDE_WALLS = 4.0

SIDES = ("right", "top", "left", "bottom")  # outward normal +T, +R, −T, −R
OUTWARD = {"right": np.array([1.0, 0.0]), "top": np.array([0.0, 1.0]), "left": np.array([-1.0, 0.0]),
           "bottom": np.array([0.0, -1.0])}


@dataclasses.dataclass(frozen=True)
class Descriptors:
    """The structure descriptors of one tissue (µm, degrees; NaN where the tissue has too little to say).

    ``cells`` counts the cells measured; ``links`` the file links; ``sides_*`` the lumen sides
    the wall descriptors were taken from (0 when measured from cell centres only).
    """

    cells: int
    links: int
    file_step_angle_sd_deg: float
    file_tortuosity: float
    neighbour_file_offset: float
    size_step_log_sd: float
    radial_wall_tilt_sd_deg: float = np.nan
    tangential_wall_tilt_sd_deg: float = np.nan
    radial_wall_tortuosity: float = np.nan
    radial_double_wall_um: float = np.nan
    tangential_double_wall_um: float = np.nan
    double_wall_ratio: float = np.nan
    lean_correlation: float = np.nan
    sides_radial: int = 0
    sides_tangential: int = 0

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


#: The descriptors in the order the tables print them: name, label, what they are measured on
#: ("centres" or "perimeters") and their reference ("table": the tracheid table ring by ring;
#: "image": the segmented micrograph with its sampling interval). The double walls are measured
#: on perimeters; their reference is twice the table's mean wall thickness (ROXAS measures the
#: wall from the lumen to the middle of the double wall).
DESCRIPTOR_TABLE = (
    ("file_step_angle_sd_deg", "file step angle, sd (°)", "centres", "table"),
    ("file_tortuosity", "file tortuosity", "centres", "table"),
    ("neighbour_file_offset", "neighbour-file offset (pitch)", "centres", "table"),
    ("size_step_log_sd", "size step along a file, sd of ln(A'/A)", "centres", "table"),
    ("radial_wall_tilt_sd_deg", "radial-wall tilt, sd (°)", "perimeters", "image"),
    ("tangential_wall_tilt_sd_deg", "tangential-wall tilt, sd (°)", "perimeters", "image"),
    ("lean_correlation", "lean correlation (left/right side tilt)", "perimeters", "image"),
    ("radial_wall_tortuosity", "radial-wall tortuosity", "perimeters", "image"),
    ("radial_double_wall_um", "double wall, radial walls (µm)", "perimeters", "table"),
    ("tangential_double_wall_um", "double wall, tangential walls (µm)", "perimeters", "table"),
    ("double_wall_ratio", "double wall, radial over tangential", "perimeters", "image"),
)


#: The tracheid table's references per tissue type, ``{name: (median, lowest, highest)}`` over its
#: seven rings: :func:`table_reference` of the spruce morphometry (a test recomputes them).
TABLE_REFERENCE: dict[str, dict[str, tuple[float, float, float]]] = {
    "EW": {
        "file_step_angle_sd_deg": (2.3859, 2.2183, 2.7152),
        "file_tortuosity": (1.0006, 1.0005, 1.0009),
        "neighbour_file_offset": (0.2486, 0.2099, 0.2605),
        "size_step_log_sd": (0.1890, 0.1676, 0.1981),
        "radial_double_wall_um": (6.0724, 5.6953, 6.4355),
        "tangential_double_wall_um": (6.0724, 5.6953, 6.4355),
    },
    "TW": {
        "file_step_angle_sd_deg": (2.7321, 2.6001, 3.7607),
        "file_tortuosity": (1.0007, 1.0004, 1.0010),
        "neighbour_file_offset": (0.2884, 0.2771, 0.3064),
        "size_step_log_sd": (0.2112, 0.1950, 0.2486),
        "radial_double_wall_um": (6.8262, 6.6222, 7.0780),
        "tangential_double_wall_um": (6.8262, 6.6222, 7.0780),
    },
    "LW": {
        "file_step_angle_sd_deg": (6.0364, 5.2701, 7.1312),
        "file_tortuosity": (1.0045, 1.0030, 1.0062),
        "neighbour_file_offset": (0.3224, 0.2979, 0.3727),
        "size_step_log_sd": (0.5040, 0.4354, 0.5615),
        "radial_double_wall_um": (8.7443, 7.9635, 10.0123),
        "tangential_double_wall_um": (8.7443, 7.9635, 10.0123),
    },
}
#: The segmented micrograph's references (earlywood, 13 tracheids), ``{name: (value, low, high)}``
#: with the 90 % bootstrap interval over its tracheids: :func:`image_reference` of
#: meshes/conifer_earlywood.geometry.json (a test recomputes them).
IMAGE_REFERENCE: dict[str, tuple[float, float, float]] = {
    "radial_wall_tilt_sd_deg": (10.7057, 6.8164, 13.6561),
    "tangential_wall_tilt_sd_deg": (8.7315, 5.6734, 11.1063),
    "radial_wall_tortuosity": (1.0105, 1.0047, 1.0177),
    "radial_double_wall_um": (6.7233, 6.2871, 7.1831),
    "tangential_double_wall_um": (6.5361, 6.2896, 6.7825),
    "double_wall_ratio": (1.0286, 0.9816, 1.0776),
    "lean_correlation": (0.4530, -0.0857, 0.7109),
}


# --------------------------------------------------------------------------------------------
# radial files from cell centres


def link_files(centres: np.ndarray, cone: float = FILE_CONE, step_range=FILE_STEP_UM) -> np.ndarray:
    """Mutual-nearest radial links between cell centres ``(n, 2)`` (µm, x = T, y = R).

    Returns
    -------
    numpy.ndarray
        ``(m, 2)`` pairs ``(inner, outer)`` of cell indices, the outer cell further along +y.
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(centres) < 2:
        return np.zeros((0, 2), dtype=int)
    k = min(13, len(centres))
    dist, idx = cKDTree(centres).query(centres, k=k, distance_upper_bound=step_range[1])
    found = np.isfinite(dist)
    other = np.where(found, idx, 0)
    delta = centres[other] - centres[:, None, :]
    radial_ok = found & (np.abs(delta[..., 0]) < cone * np.abs(delta[..., 1]))
    radial_ok &= (np.abs(delta[..., 1]) > step_range[0]) & (np.abs(delta[..., 1]) < step_range[1])

    def nearest(direction: int) -> np.ndarray:
        good = radial_ok & (direction * delta[..., 1] > 0)
        best = np.where(good, dist, np.inf).argmin(axis=1)
        rows = np.arange(len(centres))
        return np.where(good[rows, best], other[rows, best], -1)

    outward, inward = nearest(+1), nearest(-1)
    inner = np.nonzero(outward >= 0)[0]
    mutual = inward[outward[inner]] == inner
    return np.column_stack([inner[mutual], outward[inner[mutual]]])


def files_from_links(links: np.ndarray, n_cells: int) -> list[np.ndarray]:
    """The radial files (cell indices, inner to outer) that ``links`` chain; cells without a link are left out."""
    following = np.full(n_cells, -1)
    following[links[:, 0]] = links[:, 1]
    has_inner = np.zeros(n_cells, dtype=bool)
    has_inner[links[:, 1]] = True
    files = []
    for start in np.nonzero((following >= 0) & ~has_inner)[0]:
        chain = [start]
        while following[chain[-1]] >= 0:
            chain.append(following[chain[-1]])
        files.append(np.array(chain))
    return files


def file_step_angles(centres: np.ndarray, links: np.ndarray) -> np.ndarray:
    """Angle of each link from the radial direction (degrees, positive towards +T)."""
    step = centres[links[:, 1]] - centres[links[:, 0]]
    return np.degrees(np.arctan2(step[:, 0], step[:, 1]))


def file_tortuosities(centres: np.ndarray, files: list[np.ndarray]) -> np.ndarray:
    """Chain length over end-to-end distance of each file of at least three cells."""
    values = []
    for chain in files:
        if len(chain) >= 3:
            points = centres[chain]
            length = np.linalg.norm(np.diff(points, axis=0), axis=1).sum()
            values.append(length / np.linalg.norm(points[-1] - points[0]))
    return np.array(values)


def neighbour_file_offsets(centres: np.ndarray, links: np.ndarray, file_range=NEIGHBOUR_FILE_UM) -> np.ndarray:
    """Per cell in a file: radial offset to the nearest centre of the neighbouring file on its
    right, over the cell's radial pitch (0 aligned … 0.5 brick pattern); NaN where it has none.

    The cell's pitch is the mean length of its links; the neighbouring file is the file of the
    nearest cell 10–80 µm to the right that lies radially within that distance (a 45° cone).
    """
    n = len(centres)
    files = files_from_links(links, n)
    file_of = np.full(n, -1)
    for f, chain in enumerate(files):
        file_of[chain] = f
    lengths = np.linalg.norm(centres[links[:, 1]] - centres[links[:, 0]], axis=1)
    pitch = np.bincount(links.ravel(), weights=np.repeat(lengths, 2), minlength=n)
    count = np.bincount(links.ravel(), minlength=n)
    pitch = np.where(count > 0, pitch / np.maximum(count, 1), np.nan)
    offsets = np.full(n, np.nan)
    tree = cKDTree(centres)
    for i in np.nonzero(file_of >= 0)[0]:
        near = np.array(tree.query_ball_point(centres[i], file_range[1]), dtype=int)
        delta = centres[near] - centres[i]
        right = (delta[:, 0] > file_range[0]) & (np.abs(delta[:, 1]) < delta[:, 0]) & (file_of[near] >= 0)
        right &= file_of[near] != file_of[i]
        if not right.any():
            continue
        neighbour_file = file_of[near[right][np.argmin(delta[right, 0])]]
        same = np.nonzero(file_of[near] == neighbour_file)[0]
        offsets[i] = np.abs(delta[same, 1]).min() / pitch[i]
    return offsets


def size_steps(values: np.ndarray, links: np.ndarray) -> np.ndarray:
    """ln(v_outer / v_inner) of each link, for positive per-cell ``values`` (e.g. lumen areas)."""
    values = np.asarray(values, dtype=float)
    return np.log(values[links[:, 1]] / values[links[:, 0]])


# --------------------------------------------------------------------------------------------
# walls from lumen perimeters


def lumen_sides(lumen: np.ndarray) -> dict[str, np.ndarray]:
    """The four sides of a counter-clockwise lumen perimeter ``(n, 2)``: the points of the longest
    run of edges whose outward normal faces +T ("right"), +R ("top"), −T ("left") and −R ("bottom")."""
    lumen = np.asarray(lumen, dtype=float)
    edge = np.roll(lumen, -1, axis=0) - lumen
    normal = np.column_stack([edge[:, 1], -edge[:, 0]])  # outward for a CCW polygon
    quadrant = np.mod(np.round(np.arctan2(normal[:, 1], normal[:, 0]) / (np.pi / 2)).astype(int), 4)
    sides = {}
    n = len(lumen)
    for q, name in enumerate(SIDES):
        mask = quadrant == q
        if not mask.any():
            continue
        if mask.all():
            run_start, run_length = 0, n
        else:
            start = int(np.argmin(mask))  # an edge outside the side: runs are contiguous from here on
            rolled = np.roll(mask, -start)
            padded = np.concatenate([[False], rolled, [False]]).astype(int)
            edges = np.diff(padded)
            begins, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
            longest = int(np.argmax(ends - begins))
            run_start, run_length = (begins[longest] + start) % n, ends[longest] - begins[longest]
        indices = (run_start + np.arange(run_length + 1)) % n  # the run's edges and their end point
        sides[name] = lumen[indices]
    return sides


def side_core(points: np.ndarray, fraction: float = 0.5) -> np.ndarray:
    """The middle ``fraction`` by arc length of a side's polyline (its corners left out), at least 3 points."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    low, high = 0.5 * (1 - fraction) * arc[-1], 0.5 * (1 + fraction) * arc[-1]
    keep = np.nonzero((arc >= low) & (arc <= high))[0]
    if len(keep) < 3:
        centre = int(np.clip(np.searchsorted(arc, 0.5 * arc[-1]), 1, len(points) - 2))
        keep = np.arange(centre - 1, centre + 2)
    return points[keep]


def side_tilt(points: np.ndarray, side: str) -> float:
    """Angle (degrees) of the line fitted to a side's points from the side's ideal direction
    (R for "left"/"right", T for "top"/"bottom"), in (−90, 90]."""
    centred = points - points.mean(axis=0)
    direction = np.linalg.svd(centred, full_matrices=False)[2][0]
    along, across = (direction[1], direction[0]) if side in ("left", "right") else (direction[0], direction[1])
    angle = np.degrees(np.arctan2(across, along))
    return float((angle + 90.0) % 180.0 - 90.0)


def side_tortuosity(points: np.ndarray) -> float:
    """Length of a side's polyline over its chord."""
    length = np.linalg.norm(np.diff(points, axis=0), axis=1).sum()
    return float(length / np.linalg.norm(points[-1] - points[0]))


@dataclasses.dataclass(frozen=True)
class SideMeasures:
    """Per lumen side of a tissue: tracheid index, side name, tilt (°), tortuosity, double wall (µm; NaN on a free side)."""

    tracheid: np.ndarray
    side: np.ndarray
    tilt_deg: np.ndarray
    tortuosity: np.ndarray
    double_wall_um: np.ndarray

    @property
    def radial(self) -> np.ndarray:
        """Mask of the sides along radial walls (facing ±T)."""
        return np.isin(self.side, ("left", "right"))


def side_measures(geometry: TissueGeometry) -> SideMeasures:
    """Tilt, tortuosity and double-wall thickness of every lumen side of ``geometry`` (µm, degrees)."""
    lumens = [t.lumen for t in geometry.tracheids]
    owner = np.concatenate([np.full(len(lumen), k) for k, lumen in enumerate(lumens)])
    points_all = np.vstack(lumens)
    tree = cKDTree(points_all)
    rows = []
    for k, tracheid in enumerate(geometry.tracheids):
        for side, points in lumen_sides(tracheid.lumen).items():
            if len(points) < 3:
                continue
            middle = side_core(points)
            reach = FREE_SIDE_WALLS * tracheid.wall_thickness
            near = np.unique(np.concatenate([np.asarray(i, dtype=int) for i in tree.query_ball_point(middle, reach)]))
            foreign = near[owner[near] != k]
            double_wall = np.nan
            if len(foreign):
                # across the wall: the nearest other lumen within 30° of the side's outward normal
                offsets = points_all[foreign][None, :, :] - middle[:, None, :]
                distance = np.linalg.norm(offsets, axis=-1)
                across = offsets @ OUTWARD[side] > np.cos(np.radians(30.0)) * distance
                nearest = np.where(across & (distance <= reach), distance, np.inf).min(axis=1)
                if np.isfinite(nearest).mean() > 0.5:
                    double_wall = float(np.median(nearest[np.isfinite(nearest)]))
            rows.append((k, side, side_tilt(middle, side), side_tortuosity(middle), double_wall))
    if not rows:
        raise InputError("no lumen sides to measure: the tissue has no tracheids with a lumen perimeter")
    tracheid, side, tilt, tortuosity, wall = zip(*rows)
    return SideMeasures(np.array(tracheid), np.array(side), np.array(tilt), np.array(tortuosity), np.array(wall))


# --------------------------------------------------------------------------------------------
# the descriptors of a tissue


def _sd(values: np.ndarray, minimum: int = 3) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(values.std(ddof=1)) if len(values) >= minimum else np.nan


def _mean(values: np.ndarray, minimum: int = 1) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) >= minimum else np.nan


def centre_descriptors(centres: np.ndarray, lumen_area: np.ndarray, select: np.ndarray | None = None) -> dict:
    """The centre-based descriptors of cells at ``centres`` (µm) with lumen areas ``lumen_area`` (µm²).

    With ``select`` (a boolean mask), files are linked over all cells but only the links whose
    cells are both selected, and the selected cells, are measured (one tissue type of a ring).
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    select = np.ones(len(centres), dtype=bool) if select is None else np.asarray(select, dtype=bool)
    links = link_files(centres)
    inside = select[links[:, 0]] & select[links[:, 1]] if len(links) else np.zeros(0, dtype=bool)
    files = files_from_links(links[inside], len(centres))
    offsets = neighbour_file_offsets(centres, links)[select]
    return dict(cells=int(select.sum()), links=int(inside.sum()),
                file_step_angle_sd_deg=_sd(file_step_angles(centres, links[inside])),
                file_tortuosity=_mean(file_tortuosities(centres, files)),
                neighbour_file_offset=_mean(offsets, minimum=3),
                size_step_log_sd=_sd(size_steps(lumen_area, links[inside])))


def _wall_measures(sides: SideMeasures, mask: np.ndarray) -> dict[str, float]:
    """The perimeter-based descriptors of the sides in ``mask``."""
    radial = sides.radial[mask]
    wall = sides.double_wall_um[mask]

    radial_wall, tangential_wall = _mean(wall[radial]), _mean(wall[~radial])
    tilts = {}
    for tracheid, side, tilt in zip(sides.tracheid[mask], sides.side[mask], sides.tilt_deg[mask]):
        tilts.setdefault(int(tracheid), {})[str(side)] = tilt
    pairs = np.array([(t["left"], t["right"]) for t in tilts.values() if "left" in t and "right" in t]).reshape(-1, 2)
    lean = float(np.corrcoef(pairs.T)[0, 1]) if len(pairs) >= 3 and np.ptp(pairs, axis=0).min() > 0 else np.nan
    return {"radial_wall_tilt_sd_deg": _sd(sides.tilt_deg[mask][radial]),
            "tangential_wall_tilt_sd_deg": _sd(sides.tilt_deg[mask][~radial]),
            "radial_wall_tortuosity": _mean(sides.tortuosity[mask][radial]),
            "radial_double_wall_um": radial_wall, "tangential_double_wall_um": tangential_wall,
            "double_wall_ratio": radial_wall / tangential_wall, "lean_correlation": lean}


def face_cells(geometry: TissueGeometry) -> np.ndarray:
    """Mask of the tracheids in the first and the last row of a grown section (a grown tracheid
    records its ``row``): the cut cells at the faces, which the grower makes taller to keep the
    faces flat and gives level end walls (:mod:`dolfdens.tissue.grow`). None for other tissues."""
    rows = [t.attributes.get("row") for t in geometry.tracheids]
    if any(row is None for row in rows) or len(rows) == 0:
        return np.zeros(len(rows), dtype=bool)
    rows = np.asarray(rows, dtype=int)
    if rows.max() < 2:  # fewer than three rows: no interior to measure
        return np.zeros(len(rows), dtype=bool)
    return (rows == 0) | (rows == rows.max())


def describe_geometry(geometry: TissueGeometry) -> Descriptors:
    """All descriptors of a segmented or grown tissue (µm, degrees).

    A grown section is measured without its face cells (:func:`face_cells`): the references
    describe tissue, not the faces of a specimen cut from it (files are still linked over all
    cells, so the links from a face cell inward are left out with it).
    """
    centres = np.array([t.centroid for t in geometry.tracheids]).reshape(-1, 2)
    measured = ~face_cells(geometry)
    sides = side_measures(geometry)
    return Descriptors(**centre_descriptors(centres, geometry.lumen_areas, select=measured),
                       **_wall_measures(sides, measured[sides.tracheid]),
                       sides_radial=int(sides.radial[measured[sides.tracheid]].sum()),
                       sides_tangential=int((~sides.radial)[measured[sides.tracheid]].sum()))


def describe_table(centres: np.ndarray, lumen_area: np.ndarray, groups: np.ndarray,
                   select: np.ndarray | None = None) -> list[Descriptors]:
    """Centre-based descriptors of a cell table, one :class:`Descriptors` per group (e.g. per ring).

    Files are linked within each group only (rings are measured apart: their coordinates may
    overlap); ``select`` limits the measured cells within each group (e.g. one tissue type).
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    groups = np.asarray(groups)
    select = np.ones(len(centres), dtype=bool) if select is None else np.asarray(select, dtype=bool)
    result = []
    for group in np.unique(groups):
        rows = np.nonzero(groups == group)[0]
        result.append(Descriptors(**centre_descriptors(centres[rows], np.asarray(lumen_area)[rows], select[rows])))
    return result


# --------------------------------------------------------------------------------------------
# the references: the tracheid table ring by ring, the micrograph with its sampling spread


def table_reference(centres: np.ndarray, lumen_area: np.ndarray, wall_thickness: np.ndarray, rings: np.ndarray,
                    select: np.ndarray) -> dict[str, tuple[float, float, float]]:
    """The references a cell table gives for its ``select``-ed cells, ring by ring:
    ``{name: (median, lowest, highest)}`` over the rings — the centre-based descriptors, and as
    both double walls twice the mean wall thickness (µm)."""
    rows = describe_table(centres, lumen_area, rings, select)
    reference = {}
    for name, _, measured, source in DESCRIPTOR_TABLE:
        if measured == "centres":
            values = np.array([getattr(r, name) for r in rows])
            values = values[np.isfinite(values)]
            reference[name] = (float(np.median(values)), float(values.min()), float(values.max()))
    rings = np.asarray(rings)
    select = np.asarray(select, dtype=bool)
    double = np.array([2 * np.mean(np.asarray(wall_thickness)[(rings == ring) & select]) for ring in np.unique(rings)
                       if np.any((rings == ring) & select)])
    for name in ("radial_double_wall_um", "tangential_double_wall_um"):
        reference[name] = (float(np.median(double)), float(double.min()), float(double.max()))
    return reference


def image_reference(geometry: TissueGeometry, resamples: int = 2000, seed: int = 0,
                    level: float = 0.9) -> dict[str, tuple[float, float, float]]:
    """The perimeter-based descriptors of a segmented section with their bootstrap interval:
    ``{name: (value, low, high)}``, the interval holding ``level`` of the values over
    ``resamples`` resamplings of its tracheids with replacement (``seed`` fixes them)."""
    sides = side_measures(geometry)
    n = len(geometry.tracheids)
    rng = np.random.default_rng(seed)

    value = _wall_measures(sides, np.arange(len(sides.tracheid)))
    members = [np.nonzero(sides.tracheid == k)[0] for k in range(n)]
    draws = [_wall_measures(sides, np.concatenate([members[k] for k in rng.integers(0, n, n)]))
             for _ in range(resamples)]
    tail = 100 * (1 - level) / 2
    return {name: (value[name], *(float(p) for p in np.nanpercentile([d[name] for d in draws], [tail, 100 - tail])))
            for name in value}


def compare(grown: Descriptors, table: dict | None, image: dict | None) -> list[dict]:
    """One row per descriptor of :data:`DESCRIPTOR_TABLE`: the grown value beside its reference
    (``(value, low, high)`` from ``table`` or ``image``, e.g. ``TABLE_REFERENCE["EW"]`` and
    :data:`IMAGE_REFERENCE`) and whether it lies inside (None when there is no reference). The
    micrograph is earlywood: for transition and latewood its wall shapes are an assumption,
    not a measurement."""
    rows = []
    for name, label, _, source in DESCRIPTOR_TABLE:
        reference = (table if source == "table" else image) or {}
        value = getattr(grown, name)
        low_high = reference.get(name)
        inside = None if low_high is None or not np.isfinite(value) else bool(low_high[1] <= value <= low_high[2])
        rows.append(dict(name=name, label=label,
                         source="tracheid table" if source == "table" else "micrograph (earlywood)",
                         grown=value, reference=low_high, inside=inside))
    return rows


def comparison_lines(rows: list[dict]) -> list[str]:
    """:func:`compare`'s rows as aligned text lines (for ``dolfdens grow``)."""
    lines = [f"{'descriptor':44s} {'grown':>8s}   reference (median or value, range)"]
    for row in rows:
        ref = row["reference"]
        digits = ".4f" if "tortuosity" in row["name"] else ".3g"
        text = "—" if ref is None else f"{ref[0]:{digits}} [{ref[1]:{digits}}, {ref[2]:{digits}}] {row['source']}"
        mark = {True: "inside", False: "OUTSIDE", None: ""}[row["inside"]]
        lines.append(f"{row['label']:44s} {row['grown']:8{digits}}   {text}  {mark}")
    return lines
