"""The study table: one row per run folder — its status, what :mod:`~dolfdens.studies.metrics`
reads off its history, and its folding figures — written as ``study.csv`` (docs/studies.md,
"study.csv").

The parameters of the rows are in internal units (strain and moisture as fractions, µm, s, Hz,
°C); the metrics' units are in their column names (``work_pJ@0.3`` pJ per µm of depth,
``stress_MPa@0.3`` MPa, ``work_density_MJ_m3@0.3`` MJ/m³).
"""
from __future__ import annotations

import csv
import math
import pathlib
from typing import Any

from dolfdens.errors import InputError
from dolfdens.log import get_logger
from dolfdens.outputs import run_folder
from dolfdens.studies import folding, metrics

logger = get_logger("study_table")

#: The study table's file in the study folder.
STUDY_TABLE = "study.csv"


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
        names the mesh.
    """
    folder = pathlib.Path(folder)
    files = run_folder.RunFolder(folder)
    status, reason = run_folder.run_status(folder)
    summary = run_folder.read_summary(files.summary) or {}
    row: dict[str, Any] = {"status": status, "reason": reason or ""}
    mesh = summary.get("mesh", {})
    row.update(steps=summary.get("steps", float("nan")), wall_time_s=summary.get("wall_time_s", float("nan")),
               ranks=summary.get("ranks", float("nan")), initial_porosity=mesh.get("initial_porosity", float("nan")))
    history = run_folder.run_history(folder)
    if history and len(history.get("strain", [])):
        row.update(metrics.run_metrics(history, strains, mesh.get("section_area_um2")))
    if files.lumens.is_file() and mesh.get("path"):
        try:
            analysis = folding.analyse_run(folder, folding.FoldingSettings.from_dict(folding_settings or {}))
        except (InputError, FileNotFoundError, KeyError, ValueError) as error:
            logger.warning(f"{folder}: no folding analytics ({error})")
        else:
            row.update(folding.summary_figures(analysis, strains))
    return row


def collect(study) -> list[dict]:
    """One row per point of a :class:`~dolfdens.studies.sweep.Study`: its name and folder, its
    parameters (internal units), then :func:`run_folder_row`."""
    rows = []
    for point in study.points:
        folder = study.folder(point)
        row: dict[str, Any] = {"name": point.name, "folder": str(folder)}
        row.update({key: point.value(key) for key in study.keys if key in point.parameters})
        row.update(run_folder_row(folder, study.strains, study.folding))
        rows.append(row)
    return rows


def status_counts(rows: list[dict]) -> dict[str, int]:
    """How many rows have each status (:data:`dolfdens.outputs.run_folder.STATUSES`, in that order)."""
    return {s: sum(r["status"] == s for r in rows) for s in run_folder.STATUSES}


def write_table(rows: list[dict], path: str | pathlib.Path) -> pathlib.Path:
    """Write ``study.csv``: the union of the rows' columns, in first-seen order; NaN as empty."""
    columns = run_folder.union_columns(rows)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})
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
