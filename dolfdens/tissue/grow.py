"""In-silico growth of spruce tissue from morphometric distributions (docs/theory.md §3).

The tissue is built the way a conifer lays it down: radial files of tracheids side by side along
x (T), each file a stack of cells along y (R).

* **Skeleton.** File j has one tangential width W_j (normal, truncated at ±2 sd), so every cell
  of a file shares it. Each cell draws a radial lumen width L_R and a wall thickness t_wall from
  a bivariate lognormal (means, standard deviations and the correlation of the logarithms
  calibrated on the real spruce data, :mod:`dolfdens.tissue.morphometry`); its tangential lumen
  width is L_T = W_j − 2·t_wall and its lumen area L_T·L_R (L_R is the width of the rectangle
  of the lumen's area and tangential width, as in the calibration). Drawing L_R rather than the
  area independently of the file width follows the data: there the lumen area grows with the
  local file width (correlation 0.6–0.8) while L_R hardly depends on L_T (|r| < 0.25), so a
  narrow file has small lumens, not long cells. Its skeleton cell is
  the quadrilateral between the file's two boundaries and two cross walls; the cross walls are
  tilted at random (normal angle, 3° sd, limited so a lumen keeps half its height at its ends),
  and the height of the cell is the one that gives the lumen exactly the drawn area. Files start
  at random heights (the stagger, up to half a mean cell height), so their cross walls meet the
  neighbouring files in T-junctions as in a real section. By default (``flatten``) the faces
  the plates bear on are flat, as those of a specimen cut for a compression test: files whose
  lumens would need scaling by more than ±30 % to be as tall as the mean file are drawn again,
  the lumen heights of each file are scaled by one factor per file (a few per cent for ten
  cells a file) so that all files are exactly equally tall, the cross walls at the faces are
  level, and the end cells take up the stagger (a file's first cell taller by its offset s, its
  last by the stagger's bound minus s): the cut cells of a real specimen's faces.
* **Perimeters.** Each tracheid's outer perimeter is its skeleton cell shrunk inward by t_CML
  with rounded corners, its lumen the skeleton cell shrunk by its own t_wall (docs/theory.md §2: t_wall is
  skeleton-to-lumen and includes t_CML) with corners rounded to a radius of ``lumen_rounding``
  times half the smaller lumen width: offset polygons, rounded as Minkowski sums with a disk,
  sampled every ~0.5 µm (finer on tight corners). The outer corner radius never exceeds the
  lumen's plus the wall, so the wall is nowhere thinner than t_wall − t_CML.
* **CML and outline.** The section's outline is the boundary of the union of the skeleton
  cells. So every tracheid has t_CML of middle lamella outside its outer perimeter: between two
  tracheids the CML is 2·t_CML = 0.7 µm thick, on the free surface of the section t_CML.
* **Sizes along a file.** Neighbouring cells of a file are alike: in the data the lumen areas
  of radially linked cells step by ln(A'/A) with a standard deviation of 0.19 (EW), 0.22 (TW)
  and 0.51 (LW), far less than independent cells would, and their log wall thicknesses
  correlate by 0.65–0.84. The grower draws the scores of L_R and t_wall as first-order
  autoregressive sequences along each file, with the lag-one correlations that give these
  steps (:func:`dolfdens.tissue.morphometry.file_correlations`); this keeps the lognormal
  marginals and their cross-correlation c (the innovations are correlated by
  c·(1 − ρ_L ρ_t)/√((1 − ρ_L²)(1 − ρ_t²))).
* **Wavy radial walls.** Real radial walls are not straight columns: in the micrograph their
  lumen sides lean by about ±10° from R from cell to cell while the files keep their course
  (docs/tissue.md, "Structure"). Each file boundary b is displaced tangentially by D_b(y), a
  zigzag through independent normal values at knots a fixed fraction of the mean cell height
  apart, of a standard deviation that gives its segments the slope spread ``radial_wall_tilt_sd_deg``;
  the displacements of neighbouring boundaries correlate (cells lean as parallelograms, as in
  the micrograph). Walls and CML move with their boundary, so they keep their thickness (but
  for the cosine of the slope, 1.5 % at 10°); across a lumen the displacement blends linearly
  from one boundary's to the next, which changes the lumen's area by a few per cent, zero on
  average. The map moves points along x only, so cross walls keep their heights.
* **Undulation.** Finally the whole section is sheared, x → x + A·sin(2πy/λ + φ): the files
  meander slightly while keeping their width; a shear keeps every area exactly (and thins the
  walls by the cosine of the slope, under 0.05 % for the defaults).
* **Ring.** With ``ring=True`` the cell sizes follow the position-in-ring trend instead of one
  tissue type: the cell in row k of n_R draws from the trend at p = (k + ½)/n_R, earlywood at
  y = 0 to latewood at the top, and files draw their width from the pooled distribution.

Units: µm, µm². Everything is reproducible from the seed (``numpy.random.default_rng(seed)``).
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from dolfdens import __version__
from dolfdens.errors import InputError
from dolfdens.log import get_logger
from dolfdens.tissue import polygons
from dolfdens.tissue.geometry import DEFAULT_CML_THICKNESS, TissueGeometry, Tracheid

TISSUES = ("EW", "TW", "LW")

#: Calibrated distributions per tissue type: a frozen copy of what
#: :func:`dolfdens.tissue.morphometry.calibrate` computes from the shared spruce CSV (a test
#: checks they agree). L_R, t_wall and file width in µm.
CALIBRATED: dict[str, dict[str, float]] = {
    "EW": dict(radial_lumen_width_mean=36.20, radial_lumen_width_sd=9.65, wall_thickness_mean=3.000,
               wall_thickness_sd=0.400, log_correlation=0.161, file_width_mean=33.90, file_width_sd=6.70,
               lumen_width_file_correlation=0.740, wall_thickness_file_correlation=0.651),
    "TW": dict(radial_lumen_width_mean=20.64, radial_lumen_width_sd=4.94, wall_thickness_mean=3.432,
               wall_thickness_sd=0.666, log_correlation=0.594, file_width_mean=35.00, file_width_sd=9.26,
               lumen_width_file_correlation=0.583, wall_thickness_file_correlation=0.836),
    "LW": dict(radial_lumen_width_mean=6.60, radial_lumen_width_sd=4.54, wall_thickness_mean=4.622,
               wall_thickness_sd=1.184, log_correlation=0.023, file_width_mean=29.84, file_width_sd=7.48,
               lumen_width_file_correlation=0.659, wall_thickness_file_correlation=0.819),
}
#: Position-in-ring trend (ten bins of p from 0 to 1): L_R mean, L_R sd, t_wall mean, t_wall sd (µm)
#: and the correlation of their logarithms; frozen copy of ``calibrate().ring``.
RING_TREND = np.array([
    (30.98, 14.81, 2.945, 0.513, 0.080),
    (29.94, 13.06, 2.931, 0.487, 0.159),
    (28.40, 12.99, 2.952, 0.420, 0.082),
    (29.55, 12.76, 3.003, 0.449, 0.071),
    (27.90, 12.27, 3.080, 0.444, 0.022),
    (26.63, 12.12, 3.179, 0.467, -0.034),
    (25.04, 11.88, 3.338, 0.562, -0.095),
    (22.67, 11.39, 3.791, 0.764, -0.178),
    (14.73, 9.80, 4.630, 1.112, -0.354),
    (5.34, 5.06, 4.863, 1.063, 0.051),
])
#: File width of all cells pooled (mean, sd; µm), used by the ring option.
RING_FILE_WIDTH = (32.63, 8.01)
#: Lag-one correlations of log L_R and log t_wall along a file for the ring option: the mean of
#: the three tissue types' (cells of all types pooled give 0.89, most of it the ring trend
#: itself, which the ring option imposes through the moments already).
RING_FILE_CORRELATION = (0.661, 0.769)
#: Names of the columns of :data:`RING_TREND`.
RING_COLUMNS = ("radial_lumen_width_mean", "radial_lumen_width_sd", "wall_thickness_mean", "wall_thickness_sd",
                "log_correlation")

logger = get_logger("grow")

_ARC_POINTS = 25  # samples of each rounded corner before resampling
#: Largest change of the lumen heights of a file by ``flatten`` before a file is judged against
#: the mean height (below).
FLATTEN_LIMIT = 0.3
#: Largest change of the lumen heights of a file that makes the files of a periodic tile, or of
#: a section with flat faces, equally tall; files that would need more are drawn again (files of
#: cells that follow each other in size differ much in height).
PERIODIC_HEIGHT_LIMIT = 0.3
#: How often the files of a periodic tile, or of a section with flat faces, that are too short or
#: too tall are drawn again.
PERIODIC_REDRAWS = 200


@dataclasses.dataclass(frozen=True)
class GrowthParameters:
    """Distributions and shape rules of the grower (lengths µm, areas µm², angles degrees).

    The first nine fields are the calibrated statistics (:data:`CALIBRATED`; the two
    ``*_file_correlation`` are the lag-one correlations of log L_R and log t_wall along a file);
    the others shape the cells. ``radial_wall_tilt_sd_deg`` is the slope spread of the wavy
    radial walls (0: straight files), ``wall_knot_spacing`` the distance between their bends as
    a fraction of the mean cell height, ``wall_shift_correlation`` the correlation of the
    displacements of neighbouring radial walls, ``wall_tilt_sd_deg`` the tilt spread of the
    cross walls. ``stagger`` is the largest start offset of a file as a fraction of the mean cell
    height; ``lumen_rounding`` the lumen corner radius as a fraction of half the smaller lumen
    width; ``min_lumen_width`` the narrowest lumen the grower makes (sampled lumens that would be
    narrower are widened to it); ``flatten`` makes the section's top and bottom faces flat (all
    files equally tall, level end walls, the stagger taken up by the end cells; plates meet all
    files at once).
    """

    radial_lumen_width_mean: float
    radial_lumen_width_sd: float
    wall_thickness_mean: float
    wall_thickness_sd: float
    log_correlation: float
    file_width_mean: float
    file_width_sd: float
    lumen_width_file_correlation: float = 0.0
    wall_thickness_file_correlation: float = 0.0
    file_width_truncation: float = 2.0
    min_lumen_width: float = 2.0
    lumen_rounding: float = 0.5
    outer_corner_radius: float = 3.0
    wall_tilt_sd_deg: float = 8.0
    radial_wall_tilt_sd_deg: float = 10.0
    wall_knot_spacing: float = 0.35
    wall_shift_correlation: float = 0.45
    stagger: float = 0.5
    undulation_amplitude: float = 1.5
    undulation_wavelength: float = 300.0
    flatten: bool = True
    cml_thickness: float = DEFAULT_CML_THICKNESS
    sample_spacing: float = 0.5

    def __post_init__(self):
        for name in ("radial_lumen_width_mean", "wall_thickness_mean", "file_width_mean", "min_lumen_width",
                     "undulation_wavelength", "cml_thickness", "sample_spacing", "wall_knot_spacing"):
            if not getattr(self, name) > 0:
                raise InputError(f"growth parameter {name} must be positive, got {getattr(self, name)!r}")
        for name in ("radial_lumen_width_sd", "wall_thickness_sd", "file_width_sd", "file_width_truncation",
                     "outer_corner_radius", "wall_tilt_sd_deg", "stagger", "undulation_amplitude",
                     "radial_wall_tilt_sd_deg"):
            if not getattr(self, name) >= 0:
                raise InputError(f"growth parameter {name} must be ≥ 0, got {getattr(self, name)!r}")
        for name in ("log_correlation", "lumen_width_file_correlation", "wall_thickness_file_correlation",
                     "wall_shift_correlation"):
            if not -1 < getattr(self, name) < 1:
                raise InputError(f"growth parameter {name} must lie in (−1, 1), got {getattr(self, name)!r}")
        if abs(_innovation_correlation(self.log_correlation, self.lumen_width_file_correlation,
                                       self.wall_thickness_file_correlation)) >= 1:
            raise InputError("growth parameters log_correlation, lumen_width_file_correlation and "
                             "wall_thickness_file_correlation are incompatible: no sequence along a file has them "
                             f"all ({self.log_correlation!r}, {self.lumen_width_file_correlation!r}, "
                             f"{self.wall_thickness_file_correlation!r})")
        if not 0 <= self.lumen_rounding < 1:
            raise InputError(f"growth parameter lumen_rounding must lie in [0, 1), got {self.lumen_rounding!r}")
        for name in ("wall_tilt_sd_deg", "radial_wall_tilt_sd_deg"):
            if not getattr(self, name) < 20:
                raise InputError(f"growth parameter {name} must be below 20°, got {getattr(self, name)!r}")
        if not self.wall_thickness_mean > self.cml_thickness:
            raise InputError(f"mean wall thickness {self.wall_thickness_mean!r} µm must exceed the CML thickness "
                             f"{self.cml_thickness!r} µm (t_wall includes t_CML, docs/theory.md §2)")
        narrowest = self.file_width_mean - self.file_width_truncation * self.file_width_sd
        if not narrowest > 2 * self.cml_thickness + self.min_lumen_width:
            raise InputError(f"file widths down to {narrowest:.3g} µm leave no room for a lumen "
                             f"(file_width_mean − file_width_truncation·file_width_sd must exceed "
                             f"{2 * self.cml_thickness + self.min_lumen_width:.3g} µm)")

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def default_parameters(tissue: str) -> GrowthParameters:
    """The calibrated parameters of ``tissue`` ("EW", "TW" or "LW")."""
    return GrowthParameters(**CALIBRATED[_tissue_name(tissue)])


def _tissue_name(tissue: str) -> str:
    name = str(tissue).strip().upper()
    if name not in TISSUES:
        raise InputError(f"tissue must be one of {', '.join(TISSUES)}, got {tissue!r}")
    return name


def _cell_counts(cells) -> tuple[int, int]:
    try:
        n_t, n_r = (int(c) for c in cells)
        exact = all(float(c) == int(c) for c in cells)
    except (TypeError, ValueError):
        raise InputError(f"cells must be two whole numbers (n_tangential, n_radial), got {cells!r}") from None
    if not exact or n_t < 1 or n_r < 1 or n_t * n_r > 100_000:
        raise InputError(f"cells must be two whole numbers ≥ 1 with at most 100000 cells in all, got {cells!r}")
    return n_t, n_r


# --------------------------------------------------------------------------------------------
# sampling


def _lognormal_moments(mean, sd) -> tuple[np.ndarray, np.ndarray]:
    """μ and σ of the lognormal with the given mean and standard deviation."""
    mean, sd = np.asarray(mean, dtype=float), np.asarray(sd, dtype=float)
    sigma2 = np.log1p((sd / mean) ** 2)
    return np.log(mean) - sigma2 / 2, np.sqrt(sigma2)


def _innovation_correlation(correlation, rho_width, rho_wall):
    """Correlation of the innovations of two AR(1) sequences with lag-one correlations
    ``rho_width``, ``rho_wall`` whose stationary values correlate by ``correlation``."""
    return correlation * (1 - rho_width * rho_wall) / np.sqrt((1 - rho_width ** 2) * (1 - rho_wall ** 2))


def sample_cells(rng: np.random.Generator, width_mean, width_sd, wall_mean, wall_sd,
                 correlation, along_file: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Radial lumen widths (µm) and wall thicknesses (µm) from a bivariate lognormal with the given moments.

    Arguments broadcast: pass arrays (one entry per cell) for the ring trend. With 2-D arguments
    (rows k along a file, files j) and ``along_file = (ρ_L, ρ_t)``, the standard normal scores of
    each file run as AR(1) sequences along axis 0 with these lag-one correlations; their marginals,
    and the correlation of the two at each cell, stay those of the lognormal.
    """
    width_mean, width_sd, wall_mean, wall_sd, correlation = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (width_mean, width_sd, wall_mean, wall_sd, correlation)))
    mu_l, s_l = _lognormal_moments(width_mean, width_sd)
    mu_w, s_w = _lognormal_moments(wall_mean, wall_sd)
    rho_l, rho_w = (float(r) for r in along_file)
    z1, z2 = rng.standard_normal((2,) + width_mean.shape)
    if width_mean.ndim == 2 and (rho_l or rho_w):
        innovation = np.clip(_innovation_correlation(correlation, rho_l, rho_w), -0.999, 0.999)
        z2 = innovation * z1 + np.sqrt(1 - innovation ** 2) * z2
        z1, z2 = _autoregressive(z1, rho_l), _autoregressive(z2, rho_w)
    else:
        z2 = correlation * z1 + np.sqrt(1 - correlation ** 2) * z2
    return np.exp(mu_l + s_l * z1), np.exp(mu_w + s_w * z2)


def _autoregressive(innovations: np.ndarray, rho: float) -> np.ndarray:
    """Stationary AR(1) sequences with unit variance along axis 0 of standard normal ``innovations``."""
    z = np.empty_like(innovations)
    z[0] = innovations[0]
    scale = np.sqrt(1 - rho ** 2)
    for k in range(1, len(z)):
        z[k] = rho * z[k - 1] + scale * innovations[k]
    return z


def _truncated_normal(rng, mean, sd, truncation, size):
    values = mean + sd * rng.standard_normal(size)
    bad = np.abs(values - mean) > truncation * sd
    while bad.any():  # redraw the tails: a few percent at ±2 sd
        values[bad] = mean + sd * rng.standard_normal(np.count_nonzero(bad))
        bad = np.abs(values - mean) > truncation * sd
    return values


def ring_trend(position) -> dict[str, np.ndarray]:
    """Moments of the ring trend at relative positions ``position`` ∈ [0, 1] (linear between bin centres)."""
    centres = (np.arange(len(RING_TREND)) + 0.5) / len(RING_TREND)
    p = np.asarray(position, dtype=float)
    return {name: np.interp(p, centres, RING_TREND[:, k]) for k, name in enumerate(RING_COLUMNS)}


# --------------------------------------------------------------------------------------------
# geometry of one convex quadrilateral, vectorised over cells


def _offset_convex(corners: np.ndarray, distance) -> np.ndarray:
    """Corners of convex CCW polygons ``(n, m, 2)`` moved inward by ``distance`` (n,) along the edge normals."""
    edge = np.roll(corners, -1, axis=1) - corners
    inward = np.stack([-edge[..., 1], edge[..., 0]], axis=-1) / np.linalg.norm(edge, axis=-1, keepdims=True)
    offset = (inward * corners).sum(-1) + np.asarray(distance, dtype=float)[:, None]  # n_i · x = c_i
    # vertex i is where edge i−1 and edge i meet
    n0, c0 = np.roll(inward, 1, axis=1), np.roll(offset, 1, axis=1)
    n1, c1 = inward, offset
    det = n0[..., 0] * n1[..., 1] - n0[..., 1] * n1[..., 0]
    x = (c0 * n1[..., 1] - c1 * n0[..., 1]) / det
    y = (n0[..., 0] * c1 - n1[..., 0] * c0) / det
    return np.stack([x, y], axis=-1)


def _rounded(corners: np.ndarray, inward, radius) -> np.ndarray:
    """Dense samples ``(n, 4·_ARC_POINTS, 2)`` of the quads shrunk by ``inward`` with corners of ``radius``.

    The shape is the quad shrunk by ``inward + radius`` dilated by a disk of ``radius`` (a
    Minkowski sum): straight edges, and at each corner an arc from one edge normal to the next.
    """
    radius = np.asarray(radius, dtype=float)
    core = _offset_convex(corners, np.asarray(inward, dtype=float) + radius)
    edge = np.roll(core, -1, axis=1) - core
    outward = np.arctan2(-edge[..., 0], edge[..., 1])  # angle of the outward normal of each edge
    start = np.roll(outward, 1, axis=1)  # arc at vertex i from normal of edge i−1 ...
    turn = np.mod(outward - start, 2 * np.pi)  # ... to normal of edge i, turning left
    t = np.linspace(0.0, 1.0, _ARC_POINTS)
    angle = start[..., None] + turn[..., None] * t
    arcs = core[..., None, :] + radius[:, None, None, None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    return arcs.reshape(len(corners), -1, 2)


def _resample_rounded(dense: np.ndarray, spacing: float, max_turn: float = np.pi / 24) -> np.ndarray:
    """Resample one curve of :func:`_rounded`: edges every ~``spacing`` µm, corner arcs every
    ``spacing`` or every ``max_turn`` radians of turning, whichever is finer."""
    pieces = []
    arcs = dense.reshape(4, _ARC_POINTS, 2)
    for i in range(4):
        arc = arcs[i]
        chord = np.diff(arc, axis=0)
        length = np.linalg.norm(chord, axis=1).sum()
        heading = np.arctan2(chord[:, 1], chord[:, 0])
        turn = abs(float(np.angle(np.exp(1j * (heading[-1] - heading[0])))))
        n_arc = max(int(np.ceil(length / spacing)), int(np.ceil(turn / max_turn)), 1)
        pieces.append(_polyline_points(arc, n_arc))
        edge = np.array([arc[-1], arcs[(i + 1) % 4][0]])
        pieces.append(_polyline_points(edge, max(int(np.ceil(np.linalg.norm(edge[1] - edge[0]) / spacing)), 1)))
    curve = np.vstack(pieces)
    keep = np.linalg.norm(curve - np.roll(curve, 1, axis=0), axis=1) > 1e-9
    return curve[keep]


def _polyline_points(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points evenly spaced in arc length along an open polyline, its end excluded."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    s = np.linspace(0.0, arc[-1], n, endpoint=False)
    return np.column_stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])])


# --------------------------------------------------------------------------------------------
# the grower


def grow_tissue(tissue: str, cells: tuple[int, int], seed: int, params: GrowthParameters | None = None,
                ring: bool = False, periodic: bool = False) -> TissueGeometry:
    """Grow a section of ``cells = (n_tangential, n_radial)`` tracheids of one tissue type.

    Parameters
    ----------
    tissue
        "EW", "TW" or "LW": selects the calibrated defaults when ``params`` is None. With
        ``ring=True`` the cell sizes follow the ring trend and ``tissue`` is only recorded.
    cells
        Number of radial files (along x = T) and of cells in each file (along y = R).
    seed
        Seed of ``numpy.random.default_rng``; the same seed gives the same tissue.
    params
        Distributions and shape rules (µm, µm²); default :func:`default_parameters` of ``tissue``.
        With ``ring=True`` only the shape rules of ``params`` are used.
    ring
        Grow one growth ring, earlywood at y = 0 to latewood at the top (module docstring).
    periodic
        Grow a tile of a periodic tissue (module docstring, "Periodic tiles"): every file exactly
        equally tall, cross walls, wavy walls and undulation periodic, the outline the tile's sharp
        jigsaw boundary through the CML. Its provenance records ``periodic`` = {"period_um":
        [W, H], "split_points_um": ...}, which the mesher and the homogeniser read.

    Returns
    -------
    TissueGeometry
        Tracheids with ids 1, 2, ... row by row from the bottom (id = 1 + file + row·n_T), in µm
        with the section's bounding box starting at (0, 0); provenance records tissue, cells,
        seed, ring, parameters and the dolfdens version.
    """
    name = _tissue_name(tissue)
    n_t, n_r = _cell_counts(cells)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a whole number ≥ 0, got {seed!r}")
    params = default_parameters(name) if params is None else params
    if not isinstance(params, GrowthParameters):
        raise InputError(f"params must be GrowthParameters, got {type(params).__name__}")
    rng = np.random.default_rng(int(seed))
    t_cml = params.cml_thickness

    # files: widths, boundaries and centres (straight frame, before the undulating shear)
    width_mean, width_sd = RING_FILE_WIDTH if ring else (params.file_width_mean, params.file_width_sd)
    widths = _truncated_normal(rng, width_mean, width_sd, params.file_width_truncation, n_t)
    widths = np.maximum(widths, 2 * t_cml + params.min_lumen_width + 1e-6)
    left = np.concatenate([[0.0], np.cumsum(widths)])
    centre = 0.5 * (left[:-1] + left[1:])

    # cells, indexed [row k, file j]
    if ring:
        trend = ring_trend((np.arange(n_r) + 0.5) / n_r)
        moments = [np.repeat(trend[key][:, None], n_t, axis=1) for key in RING_COLUMNS]
    else:
        moments = [np.full((n_r, n_t), getattr(params, key)) for key in RING_COLUMNS]
    along_file = RING_FILE_CORRELATION if ring else (params.lumen_width_file_correlation,
                                                     params.wall_thickness_file_correlation)
    drawn_lumen_r, drawn_wall = sample_cells(rng, *moments, along_file=along_file)
    width = np.broadcast_to(widths, (n_r, n_t))
    # cross walls: slope[k] is the bottom wall of row k (tilted at random)
    drawn_slope = np.tan(np.radians(params.wall_tilt_sd_deg) * np.clip(rng.standard_normal((n_r + 1, n_t)), -2.5, 2.5))

    def shape(lumen_r, wall, slope):
        """Cell shapes from the drawn sizes and cross-wall tilts (arrays indexed [row, file])."""
        # keep lumens of at least min_lumen_width both ways and walls thicker than the CML
        wall = np.clip(wall, t_cml + 0.05, (width - params.min_lumen_width) / 2)
        lumen_t = width - 2 * wall
        lumen_r = np.maximum(lumen_r, params.min_lumen_width)
        area = lumen_t * lumen_r
        r_lumen = params.lumen_rounding * np.minimum(lumen_t, lumen_r) / 2
        # height of each lumen core (the skeleton cell shrunk by e = t + r, at the file centre) that
        # gives its lumen exactly ``area``: lumen = core ⊕ disk(r), area = W'h + r(W'(σb + σt) + 2h) + πr²
        e = wall + r_lumen
        w_core = width - 2 * e
        sec_sum = np.sqrt(1 + slope[:-1] ** 2) + np.sqrt(1 + slope[1:] ** 2)
        h_core = (area - np.pi * r_lumen ** 2 - r_lumen * w_core * sec_sum) / (w_core + 2 * r_lumen)
        if params.flatten and n_t > 1:
            # scale the lumen heights of each file towards the same file height, by at most
            # ±FLATTEN_LIMIT (files too far from it are drawn again below)
            fixed = (e * sec_sum).sum(axis=0)
            height = h_core + e * sec_sum
            scale = (height.sum(axis=0).mean() - fixed) / h_core.sum(axis=0)
            h_core = h_core * np.clip(scale, 1 - FLATTEN_LIMIT, 1 + FLATTEN_LIMIT)
        h_core = np.maximum(h_core, np.maximum(params.min_lumen_width - 2 * r_lumen, 0.25 * params.min_lumen_width))
        # limit the tilts so that a lumen keeps at least half its height at its ends:
        # |s_top − s_bottom| · W'/2 ≤ h/2, shared out between the two walls of a cell
        room = 0.25 * h_core / np.maximum(w_core / 2, 1e-9)
        slope = np.clip(slope, -np.vstack([room, room[-1:]]), np.vstack([room, room[-1:]]))
        slope = np.clip(slope, -np.vstack([room[:1], room]), np.vstack([room[:1], room]))
        if periodic:  # the top wall of a file's last cell is its first cell's bottom wall, one period up
            slope[-1] = slope[0] = np.clip(slope[0], -np.minimum(room[0], room[-1]), np.minimum(room[0], room[-1]))
        elif flat:  # the section's faces: the bottom wall of the first row, the top wall of the last
            slope[0] = slope[-1] = 0.0
        sec = np.sqrt(1 + slope ** 2)
        sec_sum = sec[:-1] + sec[1:]
        return wall, r_lumen, e, w_core, slope, sec_sum, h_core, h_core + e * sec_sum

    flat = params.flatten and not periodic and n_t > 1
    wall, r_lumen, e, w_core, slope, sec_sum, h_core, height = shape(drawn_lumen_r, drawn_wall, drawn_slope)
    if periodic or flat:
        # a tile's files must all be one period tall, and a section with flat faces has equally
        # tall files: files too far from the mean height are drawn again
        for _ in range(PERIODIC_REDRAWS):
            misfit = _file_height_misfit(h_core, e * sec_sum)
            if not misfit.any():
                break
            redrawn = sample_cells(rng, *(np.asarray(m)[:, misfit] for m in moments), along_file=along_file)
            drawn_lumen_r[:, misfit], drawn_wall[:, misfit] = redrawn
            wall, r_lumen, e, w_core, slope, sec_sum, h_core, height = shape(drawn_lumen_r, drawn_wall, drawn_slope)
        h_core, height = _equal_file_heights(h_core, e * sec_sum, strict=periodic)
    stagger = rng.uniform(0.0, params.stagger * height.mean(), n_t) if params.stagger > 0 else np.zeros(n_t)
    if flat and n_r > 1:
        # the end cells take up the stagger, so that the faces stay flat: a file's cross walls are
        # raised by its offset s, its first cell is taller by s and its last by s_max − s (s_max
        # the stagger's bound), so every file grows by s_max and no cell is shortened — the cut
        # cells at the faces of a real specimen
        largest = params.stagger * height.mean()
        for row, change in ((0, stagger), (-1, largest - stagger)):
            h_core[row] += change
            height[row] += change
        stagger = np.zeros(n_t)
    area = w_core * h_core + r_lumen * (w_core * sec_sum + 2 * h_core) + np.pi * r_lumen ** 2
    bottom = stagger + np.vstack([np.zeros(n_t), np.cumsum(height, axis=0)])  # (n_r + 1, n_t) at centres

    # skeleton quadrilaterals (CCW: bottom-left, bottom-right, top-right, top-left)
    xl, xr = np.broadcast_to(left[:-1], (n_r, n_t)), np.broadcast_to(left[1:], (n_r, n_t))
    # the cross wall below row k is the line y = bottom[k] + slope[k]·(x − centre) of its file
    below = [bottom[:-1] + slope[:-1] * (x - centre) for x in (xl, xr)]
    above = [bottom[1:] + slope[1:] * (x - centre) for x in (xl, xr)]
    quads = np.stack([np.stack([xl, below[0]], -1), np.stack([xr, below[1]], -1),
                      np.stack([xr, above[1]], -1), np.stack([xl, above[0]], -1)], axis=2).reshape(-1, 4, 2)

    # outer corners no rounder than the lumen's plus the wall, so the wall is thinnest on the sides
    side_height = np.minimum(height - np.abs(slope[1:] - slope[:-1]) * width / 2, width)
    r_outer = np.minimum(params.outer_corner_radius, r_lumen + wall - t_cml)
    r_outer = np.minimum(r_outer, 0.45 * side_height - t_cml).clip(min=0.0)
    outer_dense = _rounded(quads, np.full(len(quads), t_cml), r_outer.ravel())
    lumen_dense = _rounded(quads, wall.ravel(), r_lumen.ravel())

    phase = rng.uniform(0.0, 2 * np.pi)
    amplitude = params.undulation_amplitude
    period_height = float(height[:, 0].sum()) if periodic else None
    walls = _wavy_walls(rng, left, wall.max(axis=0), bottom.min() - height.max(), bottom.max() + height.max(),
                        params.wall_knot_spacing * height.mean(), params.radial_wall_tilt_sd_deg,
                        params.wall_shift_correlation, period_height)
    wavelength = params.undulation_wavelength
    if periodic:  # a whole number of undulations per period
        wavelength = period_height / max(1, round(period_height / wavelength))

    def shear(points: np.ndarray) -> np.ndarray:
        x = points[..., 0] + walls(points) + amplitude * np.sin(2 * np.pi * points[..., 1] / wavelength + phase)
        return np.stack([x, points[..., 1]], axis=-1)

    cells_grid = quads.reshape(n_r, n_t, 4, 2)
    if periodic:
        straight_outline, splits = _tile_outline(cells_grid, period_height, params.sample_spacing)
        outline = shear(straight_outline)
    else:
        outline = shear(_outline(cells_grid, r_outer + t_cml, params.sample_spacing))
    origin = outline.min(axis=0)
    outline = outline - origin

    tissue_name = "ring" if ring else name
    tracheids = []
    for index in range(n_r * n_t):
        k, j = divmod(index, n_t)
        outer = _resample_rounded(outer_dense[index], params.sample_spacing)
        lumen = _resample_rounded(lumen_dense[index], params.sample_spacing)
        tracheids.append(Tracheid(
            index + 1, shear(outer) - origin, shear(lumen) - origin, float(wall[k, j]),
            {"file": int(j), "row": int(k), "tissue": tissue_name, "file_width_um": round(float(widths[j]), 6),
             "lumen_area_target_um2": round(float(area[k, j]), 6)}))
    provenance: dict[str, Any] = {
        "source": "grown", "tissue": tissue_name, "cells": [n_t, n_r], "seed": int(seed), "ring": bool(ring),
        "parameters": params.to_dict(), "dolfdens_version": __version__,
        "calibration": "dolfdens.tissue.morphometry on spruce_tracheid_morphometry.csv (package data, dolfdens.data)",
        "undulation_phase": float(phase),
    }
    if periodic:
        provenance["periodic"] = {"period_um": [float(left[-1]), period_height],
                                  "split_points_um": (shear(splits) - origin).round(9).tolist()}
    return TissueGeometry(tracheids, [outline], [], t_cml, None, provenance)


def _wavy_walls(rng: np.random.Generator, boundaries: np.ndarray, file_walls: np.ndarray, y_low: float,
                y_high: float, knot_spacing: float, tilt_sd_deg: float, correlation: float,
                period: float | None = None):
    """The tangential displacement of the wavy radial walls (module docstring), as a function of points.

    Boundary b (at x = ``boundaries[b]`` in the straight frame) moves by D_b(y), linear between
    knots ``knot_spacing`` µm apart (at heights shared by all boundaries, the first at a random
    phase) with normal values of standard deviation tan(tilt)·spacing/√2, so that the slopes of
    its segments have the standard deviation tan(tilt). At each knot the values of neighbouring
    boundaries correlate by ``correlation`` (an AR(1) sequence across the files): cells lean
    rather than widen and narrow. Within ``file_walls[j]`` (file j's thickest wall) of a boundary
    points move with the boundary, so walls and CML keep their thickness (but for the cosine of
    the slope); between, across the lumens, the displacement is the linear blend of the two.
    With a ``period`` (µm) the displacement repeats along y with it (a whole number of knots per
    period) and the last boundary moves as the first (the tile repeats along x too).
    """
    n_boundaries = len(boundaries)
    if tilt_sd_deg == 0 or n_boundaries < 2:
        return lambda points: np.zeros(np.shape(points)[:-1])
    if period is not None:
        per_period = max(int(round(period / knot_spacing)), 2)
        knot_spacing = period / per_period
        y_low = y_low - period * np.ceil((y_high - y_low) / period)  # whole periods below, so wrapping lines up
    n_knots = int(np.ceil((y_high - y_low) / knot_spacing)) + 2
    start = np.full(n_boundaries, y_low - rng.uniform(0.0, knot_spacing))
    knots = start[:, None] + knot_spacing * np.arange(n_knots)  # (boundaries, knots)
    scores = _autoregressive(rng.standard_normal(knots.shape), correlation)
    if period is not None:
        scores = scores[:, np.arange(n_knots) % per_period]  # repeat along y
        scores[-1] = scores[0]  # the last boundary is the first one of the next tile
    values = np.tan(np.radians(tilt_sd_deg)) * knot_spacing / np.sqrt(2) * scores

    def displacement(points: np.ndarray) -> np.ndarray:
        x, y = np.asarray(points)[..., 0], np.asarray(points)[..., 1]
        file = np.clip(np.searchsorted(boundaries, x, side="right") - 1, 0, n_boundaries - 2)
        margin = file_walls[file]
        blend = np.clip((x - boundaries[file] - margin) / (boundaries[file + 1] - boundaries[file] - 2 * margin),
                        0.0, 1.0)
        shift = np.empty(x.shape + (2,))
        for side in (0, 1):
            b = file + side
            position = (y - knots[b, 0]) / knot_spacing
            k = np.clip(np.floor(position).astype(int), 0, n_knots - 2)
            t = np.clip(position - k, 0.0, 1.0)
            shift[..., side] = (1 - t) * values[b, k] + t * values[b, k + 1]
        return (1 - blend) * shift[..., 0] + blend * shift[..., 1]

    return displacement


def _file_height_scale(h_core: np.ndarray, fixed: np.ndarray) -> tuple[np.ndarray, float]:
    """The factor on each file's lumen-core heights that makes it as tall as the mean file, and
    that mean height (µm); ``fixed`` (n_r, n_t) is the part of each cell height the scale leaves."""
    target = (h_core + fixed).sum(axis=0).mean()
    return (target - fixed.sum(axis=0)) / h_core.sum(axis=0), float(target)


def _file_height_misfit(h_core: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """Files whose lumens would have to be scaled by more than :data:`PERIODIC_HEIGHT_LIMIT` to
    make the file as tall as the mean file."""
    return np.abs(_file_height_scale(h_core, fixed)[0] - 1) > PERIODIC_HEIGHT_LIMIT


def _equal_file_heights(h_core: np.ndarray, fixed: np.ndarray, strict: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Lumen-core heights scaled per file so that every file is exactly as tall as the mean file
    (the period of a tile, or the height of a section with flat faces); ``fixed`` (n_r, n_t) is
    the part of each cell height the scale leaves. A file that needs more than
    :data:`PERIODIC_HEIGHT_LIMIT` is an error when ``strict`` (a tile cannot be made), otherwise
    scaled by the limit and left that much shorter or taller (and said so)."""
    scale, target = _file_height_scale(h_core, fixed)
    off = np.abs(scale - 1) > PERIODIC_HEIGHT_LIMIT
    if off.any() and strict:
        worst = int(np.argmax(np.abs(scale - 1)))
        raise InputError(f"a periodic tile needs every file equally tall: file {worst} would have its lumens "
                         f"scaled by {scale[worst]:.2f} (at most 1 ± {PERIODIC_HEIGHT_LIMIT}); grow more cells per "
                         "file or another seed")
    if off.any():
        scale = np.clip(scale, 1 - PERIODIC_HEIGHT_LIMIT, 1 + PERIODIC_HEIGHT_LIMIT)
        misfit = (fixed + h_core * scale).sum(axis=0) - target
        logger.warning(f"{int(off.sum())} file(s) could not be made as tall as the others within "
                       f"{PERIODIC_HEIGHT_LIMIT:.0%} of their lumen heights; the faces of the section are "
                       f"ragged by up to {np.abs(misfit).max():.1f} µm (grow more cells per file or another seed)")
    h_core = h_core * scale
    return h_core, h_core + fixed


def _tile_outline(quads: np.ndarray, period: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The sharp jigsaw boundary of a periodic tile of skeleton cells ``(n_r, n_t, 4, 2)`` (CCW,
    sampled every ~``spacing`` µm), and its two split points (``(2, 2)``).

    Bottom edges of the first row with vertical steps between files, the right side, the top
    edges of the last row (the bottom ones one ``period`` up), the left side. The left side of
    the tile runs from y_L to y_L + H, its right side from y_R to y_R + H: each is split where
    the other's ends fall when moved across (y_R + kH on the left, y_L + kH on the right), so
    that its pieces map onto the other side's by one translation each.
    """
    n_r, n_t = quads.shape[:2]
    bottom = [quads[0, j, c] for j in range(n_t) for c in (0, 1)]
    top = [quads[n_r - 1, j, c] for j in range(n_t - 1, -1, -1) for c in (2, 3)]
    y_left, y_right = bottom[0][1], bottom[-1][1]
    x_left, x_right = bottom[0][0], bottom[-1][0]
    k = np.floor((y_left - y_right) / period) + 1  # y_R + kH lies in (y_L, y_L + H]
    split_left = np.array([x_left, y_right + k * period])
    k = np.floor((y_right - y_left) / period) + 1
    split_right = np.array([x_right, y_left + k * period])
    corners = bottom + [split_right] + top + [split_left]
    corners = [c for c, d in zip(corners, corners[1:] + corners[:1]) if np.linalg.norm(np.asarray(d) - c) > 1e-9]
    points = []
    for a, b in zip(corners, corners[1:] + corners[:1]):
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        points.append(a + (b - a) * np.linspace(0.0, 1.0, n, endpoint=False)[:, None])
    return polygons.counter_clockwise(np.vstack(points)), np.array([split_left, split_right])


def _outline(quads: np.ndarray, radius: np.ndarray, spacing: float) -> np.ndarray:
    """Boundary of the union of the skeleton cells ``(n_r, n_t, 4, 2)``, densely sampled (CCW).

    Bottom edges of the first row, left to right, with vertical steps between files; the right
    side up; the top edges of the last row, right to left; the left side down. Each convex
    corner is a corner of one cell and is rounded concentrically with that tracheid's outer
    perimeter (``radius`` (n_r, n_t) = its outer corner radius + t_CML), so the CML keeps its
    thickness t_CML around it; the arc shrinks where a step between files is too short for it.
    """
    n_r, n_t = quads.shape[:2]
    chain = []  # (row, file, corner)
    for j in range(n_t):
        chain += [(0, j, 0), (0, j, 1)]
    for j in range(n_t - 1, -1, -1):
        chain += [(n_r - 1, j, 2), (n_r - 1, j, 3)]
    corners = np.array([quads[k, j, c] for k, j, c in chain])
    keep = np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1) > 1e-9
    corners, chain = corners[keep], [c for c, k in zip(chain, keep) if k]
    incoming = corners - np.roll(corners, 1, axis=0)
    outgoing = np.roll(corners, -1, axis=0) - corners
    convex = incoming[:, 0] * outgoing[:, 1] - incoming[:, 1] * outgoing[:, 0] > 1e-12
    length_in = np.linalg.norm(incoming, axis=1)
    length_out = np.linalg.norm(outgoing, axis=1)
    # an arc may take at most 45 % of each neighbouring edge
    r = np.array([radius[k, j] for k, j, _ in chain])
    r = np.where(convex, np.minimum(r, 0.45 * np.minimum(length_in, length_out)), 0.0)
    points = []
    for i, corner in enumerate(corners):
        if r[i] > 0:
            u_in, u_out = incoming[i] / length_in[i], outgoing[i] / length_out[i]
            normal_in = np.array([u_in[1], -u_in[0]])  # outward normals of a CCW polygon
            normal_out = np.array([u_out[1], -u_out[0]])
            half = np.arccos(np.clip(np.dot(u_in, u_out), -1, 1)) / 2
            centre = corner - r[i] * (normal_in + normal_out) / (1 + np.dot(normal_in, normal_out))
            start = np.arctan2(normal_in[1], normal_in[0])
            n_arc = max(int(np.ceil(2 * half / (np.pi / 24))), 2)
            angle = start + 2 * half * np.linspace(0.0, 1.0, n_arc + 1)
            arc = centre + r[i] * np.column_stack([np.cos(angle), np.sin(angle)])
        else:
            arc = corner[None]
        points.append(arc)
    # join the corners by straight edges sampled every ~spacing µm, so the shear bends them smoothly
    segments = []
    for i, arc in enumerate(points):
        segments.append(arc[:-1] if len(arc) > 1 else arc)
        a, b = arc[-1], points[(i + 1) % len(points)][0]
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        segments.append(a + (b - a) * np.linspace(0.0, 1.0, n, endpoint=False)[:, None])
    curve = np.vstack(segments)
    keep = np.linalg.norm(curve - np.roll(curve, 1, axis=0), axis=1) > 1e-9
    return polygons.counter_clockwise(curve[keep])
