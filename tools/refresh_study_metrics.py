"""Recompute the collapse and plateau columns of a published study's ``study.csv`` from its
``curves.csv`` (after their definition in dolfdens.studies.metrics changed) and draw its figures
again from the two tables, when the study's run folders are no longer there.

    .venv/bin/python tools/refresh_study_metrics.py demos/studies/NAME.toml docs/studies/NAME

The columns are those :func:`dolfdens.studies.metrics.run_metrics` takes from
:func:`~dolfdens.studies.metrics.plateau` (``collapse_strain``, ``collapse_stress_MPa``,
``plateau_stress_MPa``, ``plateau_start_strain``, ``plateau_end_strain``, ``densified``); the
curves are the runs' histories at their output steps, the same samples the sweep computed them
from, so the result is what ``dolfdens sweep --table-only`` would write with the runs.
"""
from __future__ import annotations

import argparse
import csv
import math
import pathlib

import numpy as np

from dolfdens.studies import figures, metrics, study_table, sweep


def refresh(study_file: pathlib.Path, folder: pathlib.Path) -> list[str]:
    """Rewrite the plateau columns of ``folder/study.csv`` (every other cell as it was) and draw the
    figures again when a row changed; returns the names of the rows that changed."""
    table = folder / study_table.STUDY_TABLE
    with open(table, newline="") as handle:
        reader = csv.DictReader(handle)
        columns, rows = reader.fieldnames, list(reader)
    curves = study_table.read_curves(folder / study_table.STUDY_CURVES)
    changed = []
    for row in rows:
        curve = curves.get(row["name"])
        if curve is None or "stress_MPa" not in curve or not np.any(curve["stress_MPa"] != 0):
            continue
        new = metrics.plateau_columns(metrics.plateau(curve["strain"], curve["stress_MPa"]))
        text = {k: "" if math.isnan(v) else str(v) for k, v in new.items()}  # as study_table.write_table
        if any(row.get(k, "") != v for k, v in text.items()):
            changed.append(row["name"])
            row.update(text)
    if changed:
        with open(table, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=columns)
            writer.writeheader()
            writer.writerows(rows)
        figures.table_figures(sweep.load_study(study_file, out=folder), folder)
    return changed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("study", type=pathlib.Path, help="the study file (demos/studies/NAME.toml)")
    parser.add_argument("folder", type=pathlib.Path, help="the published study (docs/studies/NAME)")
    args = parser.parse_args(argv)
    changed = refresh(args.study, args.folder)
    print(f"{args.folder}: {len(changed)} rows changed" + (": " + ", ".join(changed) if changed else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
