"""Folding-pattern analytics: which lumens collapse, in what order and where; compaction bands;
how localised the densification is. Input: a run's ``lumens.csv`` (the area of every lumen at every
output step, µm²) and its tissue geometry (lumen centroids, outer perimeters, row/file attributes).

Definitions (also in docs/studies.md)
-------------------------------------
* **Lumen area ratio** r_i(ε) = A_i(ε) / A_i(0) of tracheid i against the radial strain ε.
* **Collapse strain** ε_c,i: the first strain where r_i falls below ``threshold`` (default 0.3),
  interpolated linearly between the two output steps around the crossing; NaN if it never does.
  The **collapse order** ranks the tracheids by ε_c (1 = first).
* **Rows**: tracheids at the same initial radial position. The grown geometry records each cell's
  ``row`` (and ``file``) in its attributes, which are used when every tracheid has one; otherwise
  the lumen centroids are clustered in y: sorted, and split wherever two neighbours are further
  apart than half the median radial extent of a cell (staggered files can defeat this; segmented
  micrographs of regular tissue do not).
* **Compaction band**: a row in which at least ``fraction`` (default 50 %) of its cells collapse
  within a strain window of ``window`` (default 0.05). Its *formation strain* is the collapse strain of
  the cell that completes that fraction (the earliest such window); its cells are the row's cells
  that collapse within the window; its *position* the mean y of their centroids (µm, undeformed); its
  *orientation* the angle of the least-squares line y(x) through them, degrees from the tangential
  axis T (0° = a band across the loading direction).
* **Against temperature** (P3, ``measure="temperature"``): the same, with the temperature (°C) of
  each output step in place of the radial strain — a self-densifying section need not shorten
  monotonically (a latewood section's height shrinks 6.9 % and then recovers to 2.8 % while its
  lumens go on closing), while its temperature ramps steadily. Collapse and band formation are then
  temperatures, and the band window is in °C.
* **Per-row strain** ε_row(ε) = (lumen area the row has lost) / (initial area inside its cells'
  outer perimeters): the radial strain the row would have if all of its lost lumen area were lost
  height at constant width. The **localisation index** L(ε) is the coefficient of variation
  (population standard deviation over mean) of ε_row across rows: 0 when every row densifies alike,
  √(n_rows − 1) when one row of equal-area rows takes all of it.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import pathlib

import numpy as np

from dolfdens.errors import InputError
from dolfdens.outputs import run_folder
from dolfdens.studies.metrics import value_at_strain
from dolfdens.studies.runs import run_geometry_path
from dolfdens.tissue.geometry import TissueGeometry


@dataclasses.dataclass(frozen=True)
class Measure:
    """What the collapses are measured against: a history column, its label, and its unit."""

    name: str
    column: str     # in history.csv / the tables' header
    label: str
    percent: bool   # shown in %: a fraction


#: The loading measures of an analysis: the radial strain (default), or the temperature of a P3 run.
MEASURES = {"strain": Measure("strain", "strain", "radial strain ε_R", True),
            "temperature": Measure("temperature", "temperature_C", "temperature (°C)", False)}


def measure(name: str) -> Measure:
    """The :data:`MEASURES` entry ``name``; InputError naming the choices otherwise."""
    if name not in MEASURES:
        raise InputError(f"folding against {name!r}: choose one of {', '.join(MEASURES)}")
    return MEASURES[name]


@dataclasses.dataclass(frozen=True)
class FoldingSettings:
    """Thresholds of the analytics: lumen area ratio of a collapse, band window (strain) and fraction."""

    threshold: float = 0.3
    window: float = 0.05
    fraction: float = 0.5

    def __post_init__(self):
        if not 0.0 < self.threshold < 1.0:
            raise InputError(f"folding threshold = {self.threshold!r}: a lumen area ratio in (0, 1)")
        if not self.window >= 0.0:
            raise InputError(f"folding window = {self.window!r}: a strain window ≥ 0")
        if not 0.0 < self.fraction <= 1.0:
            raise InputError(f"folding fraction = {self.fraction!r}: a fraction of a row's cells in (0, 1]")

    @classmethod
    def from_dict(cls, data: dict) -> "FoldingSettings":
        allowed = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise InputError(f"folding settings: unknown key {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
        values = {}
        for key, value in data.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"folding {key} = {value!r}: expected a number")
            values[key] = float(value)
        return cls(**values)


@dataclasses.dataclass(frozen=True)
class Band:
    """A compaction band (module docstring): lengths µm, angle degrees from T, strains fractions."""

    row: int
    cells: tuple[int, ...]
    row_cells: int
    position_y_um: float
    orientation_deg: float
    formation_strain: float
    first_collapse_strain: float


@dataclasses.dataclass
class FoldingAnalysis:
    """Everything :func:`analyse` finds; arrays per tracheid follow ``ids``, per row follow ``row_y_um``.

    ``strain``, ``collapse_strain`` and the bands' strains hold the loading ``measure``: the radial
    strain (a fraction), or for an analysis against temperature the temperature (°C).
    """

    strain: np.ndarray           # (n_t,) radial strain (or the measure) of each output step
    ids: np.ndarray              # (n,) tracheid ids
    ratio: np.ndarray            # (n_t, n) lumen area ratio
    initial_areas: np.ndarray    # (n,) initial lumen areas, µm²
    collapse_strain: np.ndarray  # (n,) NaN: never collapsed
    order: np.ndarray            # (n,) 1 = first to collapse, 0 = never
    rows: np.ndarray             # (n,) row index, 0 = lowest
    files: np.ndarray            # (n,) file index from the attributes, −1 when unknown
    centroids: np.ndarray        # (n, 2) undeformed lumen centroids, µm
    row_y_um: np.ndarray         # (n_rows,) mean centroid y of each row
    row_strain: np.ndarray       # (n_t, n_rows)
    localisation: np.ndarray     # (n_t,) coefficient of variation of the row strains
    bands: list[Band]
    settings: FoldingSettings
    row_source: str              # "attributes" or "clustered"
    measure: Measure = MEASURES["strain"]

    @property
    def n_rows(self) -> int:
        return len(self.row_y_um)


def lumen_area_ratio(areas: np.ndarray) -> np.ndarray:
    """A(t)/A(0) per column of ``areas`` (n_t, n) (µm²); refuses a lumen without initial area."""
    areas = np.asarray(areas, dtype=float)
    if areas.ndim != 2 or len(areas) == 0:
        raise InputError(f"lumen areas must be a table (steps × tracheids), got shape {areas.shape}")
    if np.any(~(areas[0] > 0)):
        bad = int(np.argmax(~(areas[0] > 0)))
        raise InputError(f"lumen {bad} has initial area {areas[0, bad]!r} µm²: a ratio needs a positive one")
    return areas / areas[0]


def collapse_strains(strain: np.ndarray, ratio: np.ndarray, threshold: float) -> np.ndarray:
    """First strain where each column of ``ratio`` drops below ``threshold``, linearly interpolated."""
    strain = np.asarray(strain, dtype=float)
    below = ratio < threshold
    hit = below.any(axis=0)
    k = np.argmax(below, axis=0)
    out = np.full(ratio.shape[1], np.nan)
    idx = np.nonzero(hit)[0]
    kk = k[idx]
    first = kk == 0
    out[idx[first]] = strain[0]
    j, c = kk[~first], idx[~first]
    r0, r1 = ratio[j - 1, c], ratio[j, c]
    w = (r0 - threshold) / (r0 - r1)
    out[c] = strain[j - 1] + w * (strain[j] - strain[j - 1])
    return out


def collapse_order(collapse: np.ndarray) -> np.ndarray:
    """Rank of each collapse (1 = first; ties keep their input order); 0 for cells that never collapse."""
    order = np.zeros(len(collapse), dtype=int)
    done = np.nonzero(np.isfinite(collapse))[0]
    ranked = done[np.argsort(collapse[done], kind="stable")]
    order[ranked] = np.arange(1, len(ranked) + 1)
    return order


def cluster_rows(y: np.ndarray, gap: float) -> np.ndarray:
    """Row index of each centroid height ``y`` (µm): sorted, split where neighbours are > ``gap`` apart."""
    y = np.asarray(y, dtype=float)
    order = np.argsort(y, kind="stable")
    breaks = np.concatenate([[0], (np.diff(y[order]) > gap).astype(int)])
    rows = np.empty(len(y), dtype=int)
    rows[order] = np.cumsum(breaks)
    return rows


def tracheid_rows(geometry: TissueGeometry, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """(rows, files, source) of the tracheids ``ids``: from their attributes when all have them, else
    clustered in y (module docstring). Rows are renumbered 0, 1, … from the bottom."""
    tracheids = [geometry.tracheid(int(i)) for i in ids]
    attrs = [t.attributes or {} for t in tracheids]
    files = np.array([int(a["file"]) if isinstance(a.get("file"), (int, float)) else -1 for a in attrs])
    if all(isinstance(a.get("row"), (int, float)) for a in attrs):
        raw = np.array([a["row"] for a in attrs], dtype=float)
        y = np.array([t.centroid[1] for t in tracheids])
        # renumber by mean height so row 0 is the lowest whatever the grower's numbering
        values = np.unique(raw)
        heights = np.array([y[raw == v].mean() for v in values])
        rank = np.empty(len(values), dtype=int)
        rank[np.argsort(heights)] = np.arange(len(values))
        return rank[np.searchsorted(values, raw)], files, "attributes"
    extents = np.array([np.ptp(t.outer[:, 1]) for t in tracheids])
    y = np.array([t.centroid[1] for t in tracheids])
    return cluster_rows(y, 0.5 * float(np.median(extents))), files, "clustered"


def find_bands(collapse: np.ndarray, rows: np.ndarray, centroids: np.ndarray, ids: np.ndarray,
               settings: FoldingSettings) -> list[Band]:
    """Compaction bands (module docstring), in the order they form."""
    bands = []
    for row in np.unique(rows):
        members = np.nonzero(rows == row)[0]
        need = max(1, int(math.ceil(settings.fraction * len(members) - 1e-12)))
        done = members[np.isfinite(collapse[members])]
        if len(done) < need:
            continue
        done = done[np.argsort(collapse[done], kind="stable")]
        strains = collapse[done]
        spans = strains[need - 1:] - strains[: len(strains) - need + 1]
        fits = np.nonzero(spans <= settings.window + 1e-12)[0]
        if len(fits) == 0:
            continue
        start = int(fits[0])
        first = strains[start]
        cells = done[(strains >= first) & (strains <= first + settings.window + 1e-12)]
        xy = centroids[cells]
        angle = float("nan")
        if len(cells) >= 2 and np.ptp(xy[:, 0]) > 0:
            slope = np.polyfit(xy[:, 0], xy[:, 1], 1)[0]
            angle = float(np.degrees(np.arctan(slope)))
        bands.append(Band(row=int(row), cells=tuple(int(i) for i in ids[cells]), row_cells=len(members),
                          position_y_um=float(xy[:, 1].mean()), orientation_deg=angle,
                          formation_strain=float(strains[start + need - 1]), first_collapse_strain=float(first)))
    return sorted(bands, key=lambda b: b.formation_strain)


def row_strains(areas: np.ndarray, rows: np.ndarray, outer_areas: np.ndarray) -> np.ndarray:
    """(n_t, n_rows): lost lumen area of each row over its initial area inside the outer perimeters."""
    areas = np.asarray(areas, dtype=float)
    n_rows = int(rows.max()) + 1
    lost = areas[0] - areas
    per_row = np.zeros((len(areas), n_rows))
    np.add.at(per_row.T, rows, lost.T)
    size = np.bincount(rows, weights=outer_areas, minlength=n_rows)
    return per_row / size


def localisation_index(row_strain: np.ndarray) -> np.ndarray:
    """Coefficient of variation of the row strains at each step (NaN where the mean is not positive)."""
    mean = row_strain.mean(axis=1)
    std = row_strain.std(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mean > 0, std / np.where(mean > 0, mean, 1.0), np.nan)


def analyse(strain: np.ndarray, areas: np.ndarray, ids: np.ndarray, geometry: TissueGeometry,
            settings: FoldingSettings = FoldingSettings(), against: str = "strain") -> FoldingAnalysis:
    """Collapse analytics of lumen areas ``areas`` (n_t, n; µm²) of tracheids ``ids`` against the
    radial strain ``strain`` (n_t,) — or, with ``against="temperature"``, against the temperatures
    (°C) given as ``strain`` —, with the undeformed ``geometry`` (module docstring)."""
    strain = np.asarray(strain, dtype=float)
    areas = np.asarray(areas, dtype=float)
    ids = np.asarray(ids, dtype=int)
    if areas.shape != (len(strain), len(ids)):
        raise InputError(f"lumen areas have shape {areas.shape}, expected ({len(strain)} steps, {len(ids)} tracheids)")
    missing = sorted(set(ids.tolist()) - set(geometry.ids.tolist()))
    if missing:
        raise InputError(f"lumens {missing[:5]} are not tracheids of the geometry")
    ratio = lumen_area_ratio(areas)
    collapse = collapse_strains(strain, ratio, settings.threshold)
    rows, files, source = tracheid_rows(geometry, ids)
    tracheids = [geometry.tracheid(int(i)) for i in ids]
    centroids = np.array([t.centroid for t in tracheids])
    outer = np.array([t.outer_area for t in tracheids])
    per_row = row_strains(areas, rows, outer)
    row_y = np.array([centroids[rows == r, 1].mean() for r in range(int(rows.max()) + 1)])
    return FoldingAnalysis(strain=strain, ids=ids, ratio=ratio, initial_areas=areas[0].copy(), collapse_strain=collapse,
                           order=collapse_order(collapse), rows=rows, files=files, centroids=centroids,
                           row_y_um=row_y, row_strain=per_row, localisation=localisation_index(per_row),
                           bands=find_bands(collapse, rows, centroids, ids, settings), settings=settings,
                           row_source=source, measure=measure(against))


# ---------------------------------------------------------------------------- run folders
def analyse_run(folder: str | pathlib.Path, settings: FoldingSettings = FoldingSettings(),
                against: str = "strain") -> FoldingAnalysis:
    """:func:`analyse` of a run folder (its ``lumens.csv`` and its mesh's geometry), against the
    radial strain or, for a P3 run, ``against="temperature"`` (its history's, at the lumens' times)."""
    times, strain, areas, ids = run_folder.read_lumens(run_folder.RunFolder(folder).lumens)
    if measure(against).name == "temperature":
        history_times, temperatures = _run_temperatures(folder)
        strain = np.interp(times, history_times, temperatures)
    return analyse(strain, areas, ids, TissueGeometry.load(run_geometry_path(folder)), settings, against)


#: The band window of an analysis against temperature, as a share of the run's temperature range
#: (the strain window's 0.05 is a tenth of a crush to 50 %).
TEMPERATURE_WINDOW_SHARE = 0.1


def default_window(folder: str | pathlib.Path, against: str = "strain") -> float:
    """The band window of :class:`FoldingSettings` by default: 0.05 of strain, or against temperature
    :data:`TEMPERATURE_WINDOW_SHARE` of the run's temperature range (°C)."""
    if measure(against).name == "strain":
        return FoldingSettings().window
    return TEMPERATURE_WINDOW_SHARE * float(np.ptp(_run_temperatures(folder)[1]))


def _run_temperatures(folder: str | pathlib.Path) -> tuple[np.ndarray, np.ndarray]:
    """(times s, temperatures °C) of a run's history; InputError for a run without them (not P3)."""
    history = run_folder.run_history(folder)
    if "temperature_C" not in history or len(history["time_s"]) < 2:
        raise InputError(f"{folder}: its history has no temperature (only P3 runs have one); analyse it "
                         "against the strain")
    return history["time_s"], history["temperature_C"]


def summary_figures(analysis: FoldingAnalysis, strains=()) -> dict[str, float]:
    """The columns the study table takes from the analytics: ``first_collapse_strain`` and
    ``first_band_strain`` — ``first_collapse_temperature_C`` and ``first_band_temperature_C`` for an
    analysis against temperature, which has no ``localisation@S`` at the radial strains ``strains``."""
    done = np.isfinite(analysis.collapse_strain)
    first = int(np.nanargmin(analysis.collapse_strain)) if done.any() else -1
    column = analysis.measure.column
    out = {"collapsed_cells": int(done.sum()), "collapsed_fraction": float(done.mean()),
           f"first_collapse_{column}": float(analysis.collapse_strain[first]) if first >= 0 else float("nan"),
           "first_collapse_id": int(analysis.ids[first]) if first >= 0 else -1,
           "bands": len(analysis.bands),
           f"first_band_{column}": analysis.bands[0].formation_strain if analysis.bands else float("nan"),
           "first_band_y_um": analysis.bands[0].position_y_um if analysis.bands else float("nan"),
           "localisation_max": float(np.nanmax(analysis.localisation)) if np.isfinite(analysis.localisation).any()
           else float("nan")}
    if analysis.measure.name == "strain":
        for s in strains:
            out[f"localisation@{s:g}"] = value_at_strain(analysis.strain, analysis.localisation, s)
    return out


#: The tables of an analysis, in the order :func:`write_tables` returns them; the figures drawn from
#: an analysis are drawn from these files (read back by :func:`read_tables`).
TABLES = ("folding_tracheids.csv", "folding_bands.csv", "folding_rows.csv", "folding_ratios.csv", "folding.json")


def write_tables(analysis: FoldingAnalysis, out: str | pathlib.Path,
                 geometry_path: str | pathlib.Path | None = None) -> list[pathlib.Path]:
    """``folding_tracheids.csv``, ``folding_bands.csv``, ``folding_rows.csv``, ``folding_ratios.csv`` in
    ``out``, and ``folding.json``: the settings, how the rows were found, and the tissue geometry
    the analysis used (its path relative to ``out`` and its SHA-256), so that the analysis can be
    read back and drawn again from these files (:func:`read_tables`)."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / name for name in TABLES]
    about = {"format": "dolfdens-folding", "version": 1, "settings": dataclasses.asdict(analysis.settings),
             "row_source": analysis.row_source, "measure": analysis.measure.name, "geometry": None,
             "geometry_sha256": None}
    column = analysis.measure.column
    if geometry_path is not None:
        geometry_path = pathlib.Path(geometry_path)
        about["geometry"] = os.path.relpath(geometry_path.resolve(), out.resolve())
        about["geometry_sha256"] = hashlib.sha256(geometry_path.read_bytes()).hexdigest()
    paths[4].write_text(json.dumps(about, indent=1) + "\n")
    band_of = {cell: k + 1 for k, band in enumerate(analysis.bands) for cell in band.cells}
    with open(paths[0], "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["tracheid", "row", "file", "centroid_x_um", "centroid_y_um", "initial_lumen_area_um2",
                         "final_area_ratio", f"collapse_{column}", "collapse_order", "band"])
        for k, tracheid in enumerate(analysis.ids):
            c = analysis.collapse_strain[k]
            writer.writerow([int(tracheid), int(analysis.rows[k]), int(analysis.files[k]),
                             f"{analysis.centroids[k, 0]:.6g}", f"{analysis.centroids[k, 1]:.6g}",
                             f"{analysis.initial_areas[k]:.6g}", f"{analysis.ratio[-1, k]:.6g}", "" if not np.isfinite(c) else f"{c:.6g}",
                             int(analysis.order[k]), band_of.get(int(tracheid), "")])
    with open(paths[1], "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["band", "row", "cells", "row_cells", "position_y_um", "orientation_deg",
                         f"formation_{column}", f"first_collapse_{column}", "tracheids"])
        for k, band in enumerate(analysis.bands):
            writer.writerow([k + 1, band.row, len(band.cells), band.row_cells, f"{band.position_y_um:.6g}",
                             "" if not np.isfinite(band.orientation_deg) else f"{band.orientation_deg:.4g}",
                             f"{band.formation_strain:.6g}", f"{band.first_collapse_strain:.6g}",
                             " ".join(map(str, band.cells))])
    with open(paths[2], "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([column] + [f"row_{r}_strain" for r in range(analysis.n_rows)] + ["localisation_index"])
        for t in range(len(analysis.strain)):
            writer.writerow([f"{analysis.strain[t]:.6g}"] + [f"{v:.6g}" for v in analysis.row_strain[t]]
                            + ["" if not np.isfinite(analysis.localisation[t]) else f"{analysis.localisation[t]:.6g}"])
    with open(paths[3], "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([column] + [f"lumen_{i}_ratio" for i in analysis.ids])
        for t in range(len(analysis.strain)):
            writer.writerow([f"{analysis.strain[t]:.6g}"] + [f"{v:.6g}" for v in analysis.ratio[t]])
    return paths


def _csv_columns(path: pathlib.Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise InputError(f"{path}: empty table")
        return header, list(reader)


def _number(text: str) -> float:
    return float(text) if text.strip() else float("nan")


def read_tables(folder: str | pathlib.Path) -> tuple[FoldingAnalysis, pathlib.Path | None]:
    """The analysis :func:`write_tables` wrote into ``folder``, read back from its files (numbers to
    the tables' six significant digits), and the tissue geometry it names (None when it names none).

    Raises
    ------
    InputError
        When a table is missing, or the geometry file is no longer the one the analysis used.
    """
    folder = pathlib.Path(folder)
    paths = [folder / name for name in TABLES]
    for path in paths:
        if not path.is_file():
            raise InputError(f"{path} is missing: the folding figures are drawn from {', '.join(TABLES)} "
                             "(dolfdens folding writes them)")
    about = json.loads(paths[4].read_text())
    geometry = None
    if about.get("geometry"):
        geometry = (folder / about["geometry"]).resolve()
        if not geometry.is_file():
            raise InputError(f"{paths[4]}: the geometry {about['geometry']!r} it names is missing ({geometry})")
        if hashlib.sha256(geometry.read_bytes()).hexdigest() != about.get("geometry_sha256"):
            raise InputError(f"{geometry} is not the geometry the folding analysis in {folder} used "
                             "(its SHA-256 differs): run dolfdens folding on the run again")
    _, cells = _csv_columns(paths[0])
    ids = np.array([int(r[0]) for r in cells], dtype=int)
    rows = np.array([int(r[1]) for r in cells], dtype=int)
    centroids = np.array([[float(r[3]), float(r[4])] for r in cells])
    collapse = np.array([_number(r[7]) for r in cells])
    _, bands = _csv_columns(paths[1])
    _, per_step = _csv_columns(paths[2])
    strain = np.array([float(r[0]) for r in per_step])
    row_strain = np.array([[float(v) for v in r[1:-1]] for r in per_step]).reshape(len(per_step), -1)
    _, ratios = _csv_columns(paths[3])
    ratio = np.array([[float(v) for v in r[1:]] for r in ratios]).reshape(len(ratios), -1)
    n_rows = row_strain.shape[1]
    return FoldingAnalysis(
        strain=strain, ids=ids, ratio=ratio, initial_areas=np.array([float(r[5]) for r in cells]),
        collapse_strain=collapse, order=np.array([int(r[8]) for r in cells], dtype=int), rows=rows,
        files=np.array([int(r[2]) for r in cells], dtype=int), centroids=centroids,
        row_y_um=np.array([centroids[rows == r, 1].mean() if np.any(rows == r) else np.nan for r in range(n_rows)]),
        row_strain=row_strain, localisation=np.array([_number(r[-1]) for r in per_step]),
        bands=[Band(row=int(b[1]), cells=tuple(int(c) for c in b[8].split()), row_cells=int(b[3]),
                    position_y_um=float(b[4]), orientation_deg=_number(b[5]), formation_strain=float(b[6]),
                    first_collapse_strain=float(b[7])) for b in bands],
        settings=FoldingSettings.from_dict(about["settings"]), row_source=str(about["row_source"]),
        measure=measure(about.get("measure", "strain"))), geometry
