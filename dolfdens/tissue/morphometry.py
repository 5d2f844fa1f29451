"""Morphometric statistics of real Norway spruce tracheids, to calibrate in-silico growth (docs/theory.md §3).

The data are 11,685 tracheids measured with ROXAS (``spruce_tracheid_morphometry.csv``, package
data of :mod:`dolfdens.data`): lumen area ``CA`` (µm²), mean cell-wall thickness ``CWTALL`` (µm),
cell position ``XCAL`` (tangential) and ``YCAL`` (radial, µm) and the growth ring ``YEAR``. ROXAS measures the
wall from the lumen to the middle of the double wall, so ``CWTALL`` is the skeleton-to-lumen
thickness t_wall of docs/theory.md §2 (it includes the tracheid's share t_CML of the middle lamella).

What is computed here, all by plain functions of the CSV so that the grower's defaults can be
regenerated and tested:

* the **file width** (the tangential width of a radial file, skeleton to skeleton): for each
  cell the distance along x to its nearest tangential neighbour (same ring, at most 35 % as far
  radially as tangentially, 10–80 µm away), and as the *local file width* of the cell the median
  of that distance over the cell and its eight nearest neighbours (one neighbour distance is
  twice the width where a file is missing or a ray intervenes; the median of nine is not).
  The 35 % cone (about 20° about the x axis) is checked against an independent measure, the
  radial spacing of the cells: the radial cell size L_R + 2·t_wall that the widths imply is
  within 2.2 µm (EW), 5.5 µm (TW) and 1.2 µm (LW) of the measured distance to the radial
  neighbour (table in ``docs/tissue.md``); a 45° cone, which also takes diagonal neighbours in
  staggered files, is 12 µm off in EW;
* the **lumen widths**: the tangential lumen width L_T = file width − 2·t_wall, the radial lumen
  width L_R = CA / L_T (the lumen taken as a rectangle of the same area and width);
* the **tissue type** by Mork's criterion (Denne 1989, IAWA Bull. 10:59): a cell is latewood when
  its double wall is at least as thick as its radial lumen width, i.e. the Mork index
  M = 4·t_wall / L_R ≥ 1. Cells with 0.5 ≤ M < 1 are transition wood, those with M < 0.5
  earlywood. The band 0.5 ≤ M < 1 (double wall at least half the lumen) is where the ring trend
  of the data turns from earlywood to latewood: the share of such cells peaks at 0.7–0.8 of the
  ring, just before latewood takes over (the EW/TW/LW columns of the ring table). Mork's index
  with the cell's own local width needs no position in the ring, so it also classifies cells in
  rings whose boundaries are irregular;
* per tissue type the distributions the grower samples: the radial lumen width L_R and the wall
  thickness as a bivariate lognormal (mean and standard deviation of each, matched by moments,
  and the correlation of their logarithms) and the file width as a normal distribution (mean
  and standard deviation of the local file widths);
* the **position-in-ring trend**: the relative position p ∈ [0, 1] of each cell in its ring
  (ring boundaries fitted as straight lines through the first and last cells of 100 µm wide
  tangential strips, since the boundaries are not parallel to x), and the same statistics in
  ten bins of p, pooled over the seven rings.

Units: µm and µm² throughout.
"""
from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
from scipy.spatial import cKDTree

from dolfdens.data import MORPHOMETRY, data_path
from dolfdens.errors import InputError
from dolfdens.tissue import descriptors

#: The tissue types, in the order they grow in a ring.
TISSUES = ("EW", "TW", "LW")
#: Mork-index bounds: M < 0.5 → EW, 0.5 ≤ M < 1 → TW, M ≥ 1 → LW.
MORK_TRANSITION = 0.5
MORK_LATEWOOD = 1.0
#: A tangential neighbour lies at most this fraction of its tangential distance away radially.
TANGENTIAL_CONE = 0.35
#: Tangential neighbour distances considered (µm): closer are the same cell measured twice,
#: farther are across a gap.
NEIGHBOUR_RANGE_UM = (10.0, 80.0)
#: Cells over which the tangential width is taken as a median (a cell and its nearest neighbours).
LOCAL_CELLS = 9
#: Width of the tangential strips in which the ring boundaries are located (µm).
RING_STRIP_UM = 100.0
#: Number of position-in-ring bins of the trend.
RING_BINS = 10

#: The spruce tracheid measurements shipped as package data (:mod:`dolfdens.data`).
DEFAULT_CSV = data_path(MORPHOMETRY)


@dataclasses.dataclass(frozen=True)
class Morphometry:
    """Per-cell measurements (one entry per tracheid): ring, lumen area µm², wall thickness µm, x, y µm."""

    year: np.ndarray
    lumen_area: np.ndarray
    wall_thickness: np.ndarray
    x: np.ndarray
    y: np.ndarray

    def __len__(self) -> int:
        return len(self.lumen_area)


@dataclasses.dataclass(frozen=True)
class TissueStatistics:
    """Fitted distributions of one tissue type (or one position-in-ring bin); µm, µm².

    ``*_mean`` and ``*_sd`` are sample means and standard deviations. The grower samples the
    radial lumen width L_R and the wall thickness t_wall of each cell from a bivariate lognormal
    with these moments and the correlation ``log_correlation`` of log L_R and log t_wall, and the
    width of each file from a normal distribution with ``file_width_mean`` and ``file_width_sd``
    (mean and standard deviation of the per-cell local file widths).
    ``lumen_area_*`` are the measured lumen areas CA; ``tangential_lumen_width`` (L_T) and
    ``aspect_ratio`` (L_R / L_T) means of the derived per-cell values, ``radial_pitch`` the
    median measured distance to the radial neighbour, to check L_R + 2·t_wall against.
    """

    name: str
    count: int
    lumen_area_mean: float
    lumen_area_sd: float
    wall_thickness_mean: float
    wall_thickness_sd: float
    radial_lumen_width_mean: float
    radial_lumen_width_sd: float
    log_correlation: float
    file_width_mean: float
    file_width_sd: float
    tangential_lumen_width: float
    aspect_ratio: float
    radial_pitch: float


@dataclasses.dataclass(frozen=True)
class Calibration:
    """Everything the grower needs: per tissue type, per position-in-ring bin, and pooled."""

    tissues: dict[str, TissueStatistics]
    ring_bin_edges: np.ndarray
    ring: list[TissueStatistics]
    ring_fractions: np.ndarray  # (bins, 3): fraction of EW, TW, LW cells in each bin
    pooled: TissueStatistics
    #: per tissue type: the grower's lag-one correlations (ρ_L, ρ_t) of log L_R and log t_wall
    #: along a file (:func:`file_correlations`)
    file_correlations: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# reading


def read_morphometry(path: str | pathlib.Path = DEFAULT_CSV) -> Morphometry:
    """Read the ROXAS CSV (columns YEAR, CA, XCAL, YCAL, CWTALL); drops rows with a missing or
    non-positive lumen area or wall thickness (one row of the packaged data has no wall thickness)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"morphometry file {str(path)!r} does not exist")
    data = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    missing = {"YEAR", "CA", "XCAL", "YCAL", "CWTALL"} - set(data.dtype.names or ())
    if missing:
        raise InputError(f"{path}: missing column(s) {sorted(missing)}; expected YEAR, CA, XCAL, YCAL, CWTALL")
    area = np.asarray(data["CA"], dtype=float)
    wall = np.asarray(data["CWTALL"], dtype=float)
    keep = np.isfinite(area) & np.isfinite(wall) & (area > 0) & (wall > 0)
    return Morphometry(np.asarray(data["YEAR"], dtype=int)[keep], area[keep], wall[keep],
                       np.asarray(data["XCAL"], dtype=float)[keep], np.asarray(data["YCAL"], dtype=float)[keep])


# --------------------------------------------------------------------------------------------
# per-cell derived quantities


def _neighbour_distance(m: Morphometry, along: int) -> np.ndarray:
    """Per cell: distance to the nearest neighbour in the same ring along axis ``along`` (0 = x, 1 = y).

    A neighbour counts when it lies within the cone |other axis| < TANGENTIAL_CONE·|along| and at
    a distance in NEIGHBOUR_RANGE_UM along the axis (for the radial direction from 3 µm, since
    latewood cells are that close). NaN where there is none.
    """
    points = np.column_stack([m.x, m.y])
    result = np.full(len(m), np.nan)
    low = NEIGHBOUR_RANGE_UM[0] if along == 0 else 3.0
    for year in np.unique(m.year):
        rows = np.nonzero(m.year == year)[0]
        p = points[rows]
        dist, idx = cKDTree(p).query(p, k=13, distance_upper_bound=NEIGHBOUR_RANGE_UM[1])
        found = np.isfinite(dist)
        delta = np.abs(p[np.where(found, idx, 0)] - p[:, None, :])
        d_along, d_across = delta[..., along], delta[..., 1 - along]
        good = found & (d_across < TANGENTIAL_CONE * d_along) & (d_along > low)
        nearest = np.where(good, d_along, np.inf).min(axis=1)
        result[rows] = np.where(np.isfinite(nearest), nearest, np.nan)
    return result


def tangential_cell_width(m: Morphometry) -> np.ndarray:
    """Per cell: the distance to its nearest tangential neighbour, an estimate of the file width (µm)."""
    return _neighbour_distance(m, 0)


def radial_cell_pitch(m: Morphometry) -> np.ndarray:
    """Per cell: the distance to its nearest radial neighbour in the same file (µm)."""
    return _neighbour_distance(m, 1)


def lumen_widths(lumen_area, wall_thickness, file_width) -> tuple[np.ndarray, np.ndarray]:
    """Tangential and radial lumen widths (µm) of cells in files of ``file_width`` µm.

    L_T = file_width − 2·t_wall (skeleton to lumen on both sides), at least 1 µm; L_R = CA / L_T.
    """
    tangential = np.maximum(np.asarray(file_width, dtype=float) - 2.0 * np.asarray(wall_thickness, dtype=float), 1.0)
    return tangential, np.asarray(lumen_area, dtype=float) / tangential


def mork_index(lumen_area, wall_thickness, file_width) -> np.ndarray:
    """Mork's index M = 4·t_wall / L_R (≥ 1: latewood), with L_R from :func:`lumen_widths`."""
    _, radial = lumen_widths(lumen_area, wall_thickness, file_width)
    return 4.0 * np.asarray(wall_thickness, dtype=float) / radial


def classify_mork(index: np.ndarray) -> np.ndarray:
    """Tissue type per cell from the Mork index: 0 = EW (M < 0.5), 1 = TW (0.5 ≤ M < 1), 2 = LW (M ≥ 1)."""
    index = np.asarray(index, dtype=float)
    return (index >= MORK_TRANSITION).astype(int) + (index >= MORK_LATEWOOD).astype(int)


def local_file_width(m: Morphometry, width: np.ndarray | None = None, neighbours: int = LOCAL_CELLS) -> np.ndarray:
    """Per cell: the median of :func:`tangential_cell_width` over its ``neighbours`` nearest cells
    in the same ring (itself included), the file width used to classify it (µm)."""
    width = tangential_cell_width(m) if width is None else np.asarray(width, dtype=float)
    points = np.column_stack([m.x, m.y])
    result = np.full(len(m), np.nan)
    for year in np.unique(m.year):
        rows = np.nonzero(m.year == year)[0]
        _, idx = cKDTree(points[rows]).query(points[rows], k=min(neighbours, len(rows)))
        local = width[rows][idx.reshape(len(rows), -1)]
        known = np.isfinite(local).any(axis=1)
        result[rows[known]] = np.nanmedian(local[known], axis=1)
    return np.where(np.isfinite(result), result, np.nanmedian(width))


def classify(m: Morphometry, file_width: np.ndarray | None = None) -> np.ndarray:
    """Tissue type per cell (0, 1, 2 = EW, TW, LW) by Mork's index with the local file width."""
    file_width = local_file_width(m) if file_width is None else file_width
    return classify_mork(mork_index(m.lumen_area, m.wall_thickness, file_width))


def ring_position(m: Morphometry) -> np.ndarray:
    """Relative position of each cell in its ring, 0 at the first earlywood, 1 at the last latewood.

    Ring boundaries are not parallel to x; in each ring, the first (smallest y) and last cell of
    every 100 µm wide tangential strip with at least 10 cells give points on the two boundaries,
    each fitted by a straight line y(x). Positions are clipped to [0, 1].
    """
    p = np.empty(len(m))
    for year in np.unique(m.year):
        rows = np.nonzero(m.year == year)[0]
        x, y = m.x[rows], m.y[rows]
        strip = np.floor((x - x.min()) / RING_STRIP_UM).astype(int)
        counts = np.bincount(strip)
        full = np.nonzero(counts >= 10)[0]
        if len(full) < 2:  # too narrow to fit a slope: flat boundaries
            low, high = np.polyfit([0.0, 1.0], [y.min()] * 2, 1), np.polyfit([0.0, 1.0], [y.max()] * 2, 1)
        else:
            order = np.lexsort((y, strip))
            starts = np.searchsorted(strip[order], full)
            ends = np.searchsorted(strip[order], full, side="right") - 1
            centres = np.array([x[strip == s].mean() for s in full])
            low = np.polyfit(centres, y[order][starts], 1)
            high = np.polyfit(centres, y[order][ends], 1)
        y0, y1 = np.polyval(low, x), np.polyval(high, x)
        p[rows] = np.clip((y - y0) / np.maximum(y1 - y0, 1e-9), 0.0, 1.0)
    return p


# --------------------------------------------------------------------------------------------
# statistics


def statistics(name: str, lumen_area, wall_thickness, file_width, radial_pitch) -> TissueStatistics:
    """Fit the distributions of one group of cells (see :class:`TissueStatistics`); µm, µm².

    ``file_width`` is the per-cell (local) file width, ``radial_pitch`` the per-cell distance to
    the radial neighbour (NaN where there is none).
    """
    area = np.asarray(lumen_area, dtype=float)
    wall = np.asarray(wall_thickness, dtype=float)
    file_width = np.asarray(file_width, dtype=float)
    if len(area) < 3:
        raise InputError(f"{name}: {len(area)} cells are too few to fit a distribution (need ≥ 3)")
    tangential, radial = lumen_widths(area, wall, file_width)
    return TissueStatistics(
        name=name, count=int(len(area)),
        lumen_area_mean=float(area.mean()), lumen_area_sd=float(area.std(ddof=1)),
        wall_thickness_mean=float(wall.mean()), wall_thickness_sd=float(wall.std(ddof=1)),
        radial_lumen_width_mean=float(radial.mean()), radial_lumen_width_sd=float(radial.std(ddof=1)),
        log_correlation=float(np.corrcoef(np.log(radial), np.log(wall))[0, 1]),
        file_width_mean=float(file_width.mean()), file_width_sd=float(file_width.std(ddof=1)),
        tangential_lumen_width=float(tangential.mean()), aspect_ratio=float((radial / tangential).mean()),
        radial_pitch=float(np.nanmedian(radial_pitch)))


def file_correlations(m: Morphometry, select: np.ndarray, radial_lumen_width_cv: float) -> tuple[float, float]:
    """Lag-one correlations (ρ_L, ρ_t) along radial files for the grower's L_R and t_wall (dimensionless).

    Files are linked ring by ring (:func:`dolfdens.tissue.descriptors.link_files`) and the pairs
    of linked cells that are both ``select``-ed are pooled over the rings. ρ_t is the correlation
    of their log wall thicknesses. ρ_L is set so that the grown lumen areas step along a file as
    the measured ones do: within a file the area changes through L_R (the file width is shared),
    and for a lognormal L_R of coefficient of variation ``radial_lumen_width_cv`` the standard
    deviation of ln(A'/A) is √(2 (1 − ρ_L) ln(1 + cv²)), so ρ_L = 1 − s²/(2 ln(1 + cv²)) with s
    that of the data (clipped to [0, 0.95]). The data's own L_R, derived from the area and a
    neighbour-based width estimate, carries that estimate's scatter and cannot be used directly.
    """
    inner, outer = [], []
    for year in np.unique(m.year):
        rows = np.nonzero(m.year == year)[0]
        links = descriptors.link_files(np.column_stack([m.x[rows], m.y[rows]]))
        both = select[rows][links[:, 0]] & select[rows][links[:, 1]]
        inner.append(rows[links[both, 0]])
        outer.append(rows[links[both, 1]])
    inner, outer = np.concatenate(inner), np.concatenate(outer)
    if len(inner) < 3:
        raise InputError(f"{len(inner)} linked pairs of cells are too few for a correlation along files (need ≥ 3)")
    step = np.log(m.lumen_area[outer] / m.lumen_area[inner]).std(ddof=1)
    rho_width = float(np.clip(1 - step ** 2 / (2 * np.log1p(radial_lumen_width_cv ** 2)), 0.0, 0.95))
    rho_wall = float(np.corrcoef(np.log(m.wall_thickness[inner]), np.log(m.wall_thickness[outer]))[0, 1])
    return rho_width, rho_wall


def calibrate(path: str | pathlib.Path = DEFAULT_CSV) -> Calibration:
    """All calibrated statistics of the grower, computed from the morphometry CSV (µm, µm²)."""
    m = read_morphometry(path)
    width = local_file_width(m)
    pitch = radial_cell_pitch(m)
    classes = classify(m, width)

    def group(name: str, rows: np.ndarray) -> TissueStatistics:
        return statistics(name, m.lumen_area[rows], m.wall_thickness[rows], width[rows], pitch[rows])

    tissues = {name: group(name, classes == k) for k, name in enumerate(TISSUES)}
    edges = np.linspace(0.0, 1.0, RING_BINS + 1)
    bins = np.clip(np.searchsorted(edges, ring_position(m), side="right") - 1, 0, RING_BINS - 1)
    ring = [group(f"{edges[b]:.1f}–{edges[b + 1]:.1f}", bins == b) for b in range(RING_BINS)]
    fractions = np.array([np.bincount(classes[bins == b], minlength=3) / np.count_nonzero(bins == b)
                          for b in range(RING_BINS)])
    correlations = {name: file_correlations(m, classes == k, s.radial_lumen_width_sd / s.radial_lumen_width_mean)
                    for (name, s), k in zip(tissues.items(), range(len(TISSUES)))}
    return Calibration(tissues, edges, ring, fractions, group("all", np.ones(len(m), dtype=bool)), correlations)


# --------------------------------------------------------------------------------------------
# documentation


def calibration_tables(calibration: Calibration) -> str:
    """The calibrated defaults as Markdown tables (for ``docs/tissue.md``)."""
    columns = ("cells | L_R mean µm | L_R sd µm | t_wall mean µm | t_wall sd µm | corr(log L_R, log t) | "
               "file width µm | file width sd µm | CA mean µm² | CA sd µm² | L_T µm | L_R/L_T | "
               "L_R + 2t µm | radial pitch µm")

    def row(s: TissueStatistics) -> str:
        return (f"| {s.name} | {s.count} | {s.radial_lumen_width_mean:.2f} | {s.radial_lumen_width_sd:.2f} | "
                f"{s.wall_thickness_mean:.3f} | {s.wall_thickness_sd:.3f} | {s.log_correlation:.3f} | "
                f"{s.file_width_mean:.2f} | {s.file_width_sd:.2f} | {s.lumen_area_mean:.1f} | {s.lumen_area_sd:.1f} | "
                f"{s.tangential_lumen_width:.2f} | {s.aspect_ratio:.2f} | "
                f"{s.radial_lumen_width_mean + 2 * s.wall_thickness_mean:.1f} | {s.radial_pitch:.1f} |")

    lines = [f"| tissue | {columns} |", "|---" * 15 + "|"]
    lines += [row(calibration.tissues[t]) for t in TISSUES] + [row(calibration.pooled), ""]
    lines += [f"| position in ring | {columns} | EW | TW | LW |", "|---" * 18 + "|"]
    for stats, fractions in zip(calibration.ring, calibration.ring_fractions):
        lines.append(row(stats) + "".join(f" {f:.2f} |" for f in fractions))
    return "\n".join(lines) + "\n"
