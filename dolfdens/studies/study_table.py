"""The study's tables: one row per run folder — its status, what :mod:`~dolfdens.studies.metrics`
reads off its history, and its folding figures — written as ``study.csv``, and every run's curves
(strain, stress, porosity, and for P3 temperature and cavity pressure at each output step) as
``curves.csv`` (docs/studies.md, "study.csv"). The two tables are all the study's figures are
drawn from, so a study folder keeps its figures reproducible without its run folders.

The parameters of the rows are in internal units (strain and moisture as fractions, µm, s, Hz,
°C); the metrics' units are in their column names (``work_pJ@0.3`` pJ per µm of depth,
``stress_MPa@0.3`` MPa, ``work_density_MJ_m3@0.3`` MJ/m³).
"""
from __future__ import annotations

import csv
import math
import os
import pathlib
from typing import Any

import numpy as np

from dolfdens.errors import InputError
from dolfdens.log import get_logger
from dolfdens.outputs import run_folder
from dolfdens.studies import folding, metrics
from dolfdens.studies.runs import run_tissue

logger = get_logger("study_table")

#: The study table's file in the study folder.
STUDY_TABLE = "study.csv"
#: The runs' curves in the study folder.
STUDY_CURVES = "curves.csv"
#: History columns the curves keep (those a run has), after the point's ``name``.
CURVE_COLUMNS = ("strain", "stress_MPa", "porosity", "temperature_C", "cavity_pressure_mean_MPa",
                 "cavity_pressure_scaffold_mean_MPa")
#: Parameters that name a file: written relative to the study folder, so a table does not carry
#: the machine's paths.
PATH_KEYS = ("tissue.mesh", "tissue.geometry", "tissue.image")


def run_folder_row(folder: str | pathlib.Path, strains, folding_settings: dict | None = None) -> dict:
    """Status, metrics (:func:`dolfdens.studies.metrics.run_metrics`) and folding figures of one run.

    Parameters
    ----------
    folder
        The run folder.
    strains
        Radial strains (fractions) at which work, stress and porosity are read off.
    folding_settings
        :class:`~dolfdens.studies.folding.FoldingSettings` as a dict (the study's
        ``[study.folding]``); the analytics run when the folder has ``lumens.csv`` and its summary
        names the mesh — against the temperature for a P3 run, whose band window then defaults to a
        tenth of its temperature range.
    """
    folder = pathlib.Path(folder)
    files = run_folder.RunFolder(folder)
    status, reason = run_folder.run_status(folder)
    summary = run_folder.read_summary(files.summary) or {}
    row: dict[str, Any] = {"status": status, "reason": reason or ""}
    mesh = summary.get("mesh", {})
    row.update(steps=summary.get("steps", float("nan")), wall_time_s=summary.get("wall_time_s", float("nan")),
               ranks=summary.get("ranks", float("nan")), initial_porosity=mesh.get("initial_porosity", float("nan")))
    row.update(run_quality(summary))
    history = run_folder.run_history(folder)
    if history and len(history.get("strain", [])):
        row.update(metrics.run_metrics(history, strains, mesh.get("section_area_um2")))
    if files.lumens.is_file() and mesh.get("path"):
        # a P3 run (its history has a temperature) is analysed against its temperature: its height
        # need not shrink monotonically (docs/studies.md, "Folding-pattern analytics")
        against = "temperature" if "temperature_C" in history else "strain"
        try:
            settings = dict(folding_settings or {})
            settings.setdefault("window", folding.default_window(folder, against))
            analysis = folding.analyse_run(folder, folding.FoldingSettings.from_dict(settings), against)
        except (InputError, FileNotFoundError, KeyError, ValueError) as error:
            logger.warning(f"{folder}: no folding analytics ({error})")
        else:
            row.update(folding.summary_figures(analysis, strains))
    return row


def run_quality(summary: dict) -> dict:
    """How a run was made, from its ``summary.json``: the step time (s) and, when it was chosen
    from the section (``step_time = "auto"`` or ``"N periods"``), the lowest period T₁ (s) it is
    a multiple of; the kinetic over internal energy after the ramp (time average and peak,
    fractions) — how quasi-static the run was; its retries; and the mass variable mass scaling
    added (a fraction of the model's mass). NaN for what the summary does not hold (an older run,
    a failed set-up)."""
    nan = float("nan")
    step_time = summary.get("step_time") or {}
    kinetic = summary.get("kinetic_to_internal_after_ramp") or {}
    retries = summary.get("retries") or {}
    mass = summary.get("mass") or {}
    return {"step_time_s": step_time.get("step_time_s", nan),
            "lowest_period_s": step_time.get("lowest_period_s", nan),
            "kinetic_to_internal_mean": kinetic.get("time_average", nan),
            "kinetic_to_internal_peak": kinetic.get("peak", nan),
            "retries": retries.get("count", nan),
            "added_mass_fraction": mass.get("variable_added_fraction", nan)}


def collect(study) -> list[dict]:
    """One row per point of a :class:`~dolfdens.studies.sweep.Study`: its name and folder, its
    parameters (internal units), then :func:`run_folder_row`."""
    rows = []
    baseline = None
    if getattr(study, "baseline", None) is not None:
        baseline = run_folder_row(study.baseline, (0.3,)).get("work_pJ@0.3", float("nan"))
    for point in study.points:
        folder = study.folder(point)
        row: dict[str, Any] = {"name": point.name, "folder": str(folder), "tissue": run_tissue(folder)}
        row.update({key: point.value(key) for key in study.keys if key in point.parameters})
        row.update(run_folder_row(folder, study.strains, study.folding))
        if baseline is not None:  # the P2 map's reference, so that it is drawn from this table alone
            row["baseline_work_pJ@0.3"] = baseline
        rows.append(row)
    return rows


def curve_rows(rows: list[dict]) -> list[dict]:
    """Every run's history at its output steps (:data:`CURVE_COLUMNS` it has), in long form: one
    row per (run, output step), the run by its ``name``. Runs without a history add nothing."""
    out = []
    for row in rows:
        history = run_folder.run_history(row["folder"])
        columns = [c for c in CURVE_COLUMNS if c in history]
        if not columns or not len(history[columns[0]]):
            continue
        for k in range(len(history[columns[0]])):
            out.append({"name": row["name"], **{c: float(history[c][k]) for c in columns}})
    return out


def read_curves(path: str | pathlib.Path) -> dict[str, dict[str, np.ndarray]]:
    """``curves.csv`` as run name → column → values (empty cells → NaN), runs in first-seen order."""
    curves: dict[str, dict[str, list]] = {}
    with open(path, newline="") as handle:
        for row in csv.DictReader(handle):
            run = curves.setdefault(row["name"], {})
            for key, text in row.items():
                if key != "name":
                    run.setdefault(key, []).append(float(text) if text != "" else np.nan)
    return {name: {k: np.asarray(v, dtype=float) for k, v in run.items()
                   if np.any(np.isfinite(np.asarray(v, dtype=float)))} for name, run in curves.items()}


def status_counts(rows: list[dict]) -> dict[str, int]:
    """How many rows have each status (:data:`dolfdens.outputs.run_folder.STATUSES`, in that order)."""
    return {s: sum(r["status"] == s for r in rows) for s in run_folder.STATUSES}


def _relative(value: Any, start: pathlib.Path) -> Any:
    """A path (absolute, or relative to the working directory) relative to ``start``."""
    if isinstance(value, str) and value:
        return os.path.relpath(os.path.abspath(value), start)
    return value


def write_table(rows: list[dict], path: str | pathlib.Path) -> pathlib.Path:
    """Write ``study.csv`` (or ``curves.csv``): the union of the rows' columns, in first-seen order;
    NaN as empty; the run ``folder`` and file parameters (:data:`PATH_KEYS`) relative to the
    table's folder."""
    columns = run_folder.union_columns(rows)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    start = path.parent.resolve()
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v)
                                 else _relative(v, start) if k == "folder" or k in PATH_KEYS else v)
                             for k, v in row.items()})
    return path


def read_table(path: str | pathlib.Path) -> list[dict]:
    """Rows of a ``study.csv`` with numbers parsed (empty cells → NaN)."""
    def parse(text: str):
        if text == "":
            return float("nan")
        try:
            return float(text)
        except ValueError:
            return text
    with open(path, newline="") as handle:
        return [{k: parse(v) for k, v in row.items()} for row in csv.DictReader(handle)]
