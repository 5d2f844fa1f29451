"""The study's figures (matplotlib, headless; rank 0 only). Units: strain as a fraction (shown in %),
stress MPa, work density MJ/m³ (= pJ/µm³: the external work per µm of depth over the section area),
temperature °C, lengths µm.

* :func:`p1_work` — work of densification against ω, one line per red, one panel per strain (P1).
* :func:`p1_work_moisture_red` — the same, and against red with one line per ω, for a moisture ×
  lignin grid of one tissue.
* :func:`p2_increase` — W_P2/W_P1 − 1 at 30 % strain on the (freq, amp) grid; aborted points filled
  by :func:`dolfdens.studies.metrics.interpolate_missing` and hatched.
* :func:`p3_porosity` — porosity against temperature and against the mean cavity pressure per tissue.
* :func:`stress_strain_overlay` — stress–strain curves of all runs, one panel per tissue.
* :func:`tissue_curves` — stress–strain and porosity–strain of several tissues, each on one pair of axes.
* :func:`collapse_map` — the undeformed section, lumens coloured by their collapse strain, numbered
  by collapse order, compaction bands drawn; :func:`localisation` — the per-row strains and the
  localisation index; :func:`folding_report` writes the folding tables of a run folder and both
  figures drawn from them (:func:`folding_figures`).
* :func:`snapshot_grid` — deformed sections at chosen strains side by side, runs as rows.
* :func:`ring_profile` — strain and density across a growth ring (:mod:`dolfdens.studies.ring`).
* :func:`ring_direct` — the ring's series model against the ring crushed directly
  (:mod:`dolfdens.studies.ring_direct`), drawn from its two tables.

A study's own figures (:func:`table_figures`) are drawn from its two tables, ``study.csv`` and
``curves.csv``, read back from the files, and each PNG carries the SHA-256 of those files in its
metadata (:func:`tables_digest`, :func:`figure_tables`): a figure can be made again from a copy of
the tables alone, and one that does not belong to its tables is found by comparing hashes (pixels
differ between platforms; hashes do not).
"""
from __future__ import annotations

import hashlib
import itertools
import math
import pathlib

import numpy as np

from dolfdens.errors import InputError
from dolfdens.log import get_logger
from dolfdens.outputs import run_folder
from dolfdens.plotting import pyplot
from dolfdens.studies import folding
from dolfdens.studies.metrics import interpolate_missing
from dolfdens.studies.runs import run_geometry_path
from dolfdens.studies import study_table
from dolfdens.tissue.geometry import TissueGeometry

plt = pyplot()

logger = get_logger("figures")

TISSUE_COLOURS = {"EW": "tab:green", "TW": "tab:orange", "LW": "tab:brown"}
#: The collapse map a study (or ``dolfdens folding``) draws into each run folder.
COLLAPSE_MAP = "collapse_map.png"


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


#: The PNG text key under which a figure keeps the hashes of the tables it was drawn from.
TABLES_KEY = "dolfdens tables"


def tables_digest(paths) -> str:
    """``study.csv sha256:… curves.csv sha256:…``: the SHA-256 of each table file, by file name."""
    return " ".join(f"{pathlib.Path(p).name} sha256:{hashlib.sha256(pathlib.Path(p).read_bytes()).hexdigest()}"
                    for p in paths)


def figure_tables(path) -> str | None:
    """The table hashes a figure was drawn from (:func:`tables_digest`), None when it has none."""
    from PIL import Image

    with Image.open(path) as image:
        return image.info.get(TABLES_KEY)


def _save(fig, path, tables: str | None = None, layout: bool = True) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if layout:
        fig.tight_layout()
    fig.savefig(path, dpi=130, metadata={TABLES_KEY: tables} if tables else None)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- P1
def _tissue_order(tissue: str):
    return (list(TISSUE_COLOURS).index(tissue) if tissue in TISSUE_COLOURS else 9, tissue)


def work_lines(rows: list[dict], column: str, moisture_key: str = "material.moisture",
               red_key: str | None = "material.red") -> list[tuple[str | None, float | None, np.ndarray, np.ndarray]]:
    """The lines of :func:`p1_work` for one ``column``: (tissue, red, ω in %, work) per red — and per
    tissue (the rows' ``tissue``) when the rows hold more than one, else tissue None — each sorted by
    ω; work NaN where a run did not reach the strain."""
    rows = [r for r in rows if _finite(r.get(moisture_key))]
    reds = sorted({r.get(red_key) for r in rows if red_key and _finite(r.get(red_key))}) if red_key else []
    tissues = sorted({str(r.get("tissue", "?")) for r in rows}, key=_tissue_order)
    lines = []
    for tissue in tissues if len(tissues) > 1 else [None]:
        for red in reds or [None]:
            chosen = sorted((r for r in rows if (red is None or r.get(red_key) == red)
                             and (tissue is None or str(r.get("tissue", "?")) == tissue)), key=lambda r: r[moisture_key])
            if chosen:
                lines.append((tissue, red, np.array([100 * r[moisture_key] for r in chosen]),
                              np.array([r.get(column, np.nan) for r in chosen], dtype=float)))
    return lines


def p1_work(path, rows: list[dict], strains, moisture_key: str = "material.moisture",
            red_key: str | None = "material.red", title: str = "P1: work of densification",
            tables: str | None = None) -> pathlib.Path:
    """Work density (MJ/m³) to each strain against ω (%), one line per red — and per tissue when the
    rows hold more than one, coloured by tissue (:func:`work_lines`); aborted runs drawn as × at the
    ω axis of the panels they did not reach. ``tables``: the hashes to keep in the PNG."""
    strains = list(strains)
    if not any(_finite(r.get(moisture_key)) for r in rows):
        raise InputError(f"no run with a value of {moisture_key} to draw")
    fig, axes = plt.subplots(1, len(strains), figsize=(4.2 * len(strains), 3.8), squeeze=False)
    reds = sorted({r.get(red_key) for r in rows if red_key and _finite(r.get(red_key))}) if red_key else []
    cmap = plt.get_cmap("viridis")
    markers, styles = "os^Dv", ["-", "--", ":", "-."]
    labelled = False
    for ax, strain in zip(axes[0], strains):
        for tissue, red, omega, work in work_lines(rows, f"work_density_MJ_m3@{strain:g}", moisture_key, red_key):
            k = reds.index(red) if red in reds else 0
            if tissue is not None:
                colour, style = TISSUE_COLOURS.get(tissue, "0.3"), styles[k % len(styles)]
                label = tissue + (f", red = {red:g}" if red is not None else "")
            else:
                colour, style = cmap(k / max(len(reds) - 1, 1)), "-"
                label = f"red = {red:g}" if red is not None else None
            labelled = labelled or label is not None
            ok = np.isfinite(work)
            ax.plot(omega[ok], work[ok], style, marker=markers[k % len(markers)], color=colour, label=label, ms=4)
            if (~ok).any():
                ax.plot(omega[~ok], np.zeros((~ok).sum()), "x", color=colour, ms=7, clip_on=False)
        ax.set_xlabel("moisture content ω (%)")
        ax.set_ylabel("work of densification (MJ/m³)")
        ax.set_title(f"to ε_R = {strain:.0%}")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    if labelled:
        axes[0][-1].legend(fontsize=8, title="× = run did not reach ε", title_fontsize=7)
    fig.suptitle(title)
    return _save(fig, path, tables)


def work_against(rows: list[dict], column: str, x_key: str, line_key: str) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """The lines of ``column`` (a work density) against ``x_key``, one per value of ``line_key``:
    (line value, x values, work) each sorted by x, the lines by their value; work NaN where a run
    did not reach the strain. Rows without a finite value of either key are left out."""
    rows = [r for r in rows if _finite(r.get(x_key)) and _finite(r.get(line_key))]
    lines = []
    for value in sorted({r[line_key] for r in rows}):
        chosen = sorted((r for r in rows if r[line_key] == value), key=lambda r: r[x_key])
        lines.append((value, np.array([r[x_key] for r in chosen], dtype=float),
                      np.array([r.get(column, np.nan) for r in chosen], dtype=float)))
    return lines


def p1_work_moisture_red(path, rows: list[dict], strains, title: str = "P1: work of densification",
                         tables: str | None = None) -> pathlib.Path:
    """Work density (MJ/m³) to each strain (columns) against ω (%) with one line per red (top row)
    and against red with one line per ω (bottom row): the two views of a moisture × lignin grid of
    one tissue. Aborted runs are drawn as × on the axis of the panels they did not reach."""
    strains = list(strains)
    tissues = {str(r.get("tissue", "?")) for r in rows}
    if len(tissues) > 1:
        raise InputError(f"rows of {len(tissues)} tissues ({', '.join(sorted(tissues))}): the moisture × red "
                         "figure is of one tissue")
    views = (("material.moisture", "material.red", 100.0, "moisture content ω (%)", "red = {:g}"),
             ("material.red", "material.moisture", 1.0, "lignin stiffness factor red", "ω = {:.0%}"))
    fig, axes = plt.subplots(2, len(strains), figsize=(4.2 * len(strains), 7.2), squeeze=False)
    cmap = plt.get_cmap("viridis")
    for row_axes, (x_key, line_key, scale, xlabel, label) in zip(axes, views):
        for ax, strain in zip(row_axes, strains):
            lines = work_against(rows, f"work_density_MJ_m3@{strain:g}", x_key, line_key)
            for k, (value, x, work) in enumerate(lines):
                colour = cmap(k / max(len(lines) - 1, 1))
                ok = np.isfinite(work)
                ax.plot(scale * x[ok], work[ok], "-", marker="os^Dv"[k % 5], ms=4, color=colour,
                        label=label.format(value))
                if (~ok).any():
                    ax.plot(scale * x[~ok], np.zeros((~ok).sum()), "x", color=colour, ms=7, clip_on=False)
            ax.set_xlabel(xlabel)
            ax.set_ylabel("work of densification (MJ/m³)")
            ax.set_title(f"to ε_R = {strain:.0%}")
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3)
        row_axes[-1].legend(fontsize=8, title="× = run did not reach ε", title_fontsize=7)
    fig.suptitle(title)
    return _save(fig, path, tables)


# ---------------------------------------------------------------------------- P2
def p2_increase_grid(rows: list[dict], baseline_work: float | None, strain: float = 0.3,
                     frequency_key: str = "protocol.frequency", amplitude_key: str = "protocol.amplitude"):
    """(frequencies, amplitudes, increase (n_amp, n_freq), interpolated mask, baseline) of a P2 study.

    The increase is W_P2(ε)/W_P1(ε) − 1 with W the external work to ``strain``. W_P1 is ``baseline_work``
    if given, else the mean work of the study's points without vibration (amplitude or frequency 0),
    which are P1. A cell without vibration (frequency or amplitude 0) that the study has no run for
    is P1 by definition: 0, not flagged — so a study needs one P1 run for the whole zero row and
    column. Any other cell without a finished run that reached ``strain`` (an aborted run, or a
    point left out) is filled by :func:`~dolfdens.studies.metrics.interpolate_missing` and flagged.
    """
    column = f"work_pJ@{strain:g}"
    freqs = sorted({r[frequency_key] for r in rows if _finite(r.get(frequency_key))})
    amps = sorted({r[amplitude_key] for r in rows if _finite(r.get(amplitude_key))})
    if not freqs or not amps:
        raise InputError(f"a P2 map needs the study parameters {frequency_key} and {amplitude_key}")
    if baseline_work is None:
        still = [r.get(column) for r in rows if (r.get(frequency_key) == 0 or r.get(amplitude_key) == 0)
                 and r.get("status") == "finished" and _finite(r.get(column))]
        if not still:
            raise InputError(f"no P1 reference: the study has no finished point with amplitude or frequency 0 "
                             f"that reached ε = {strain:g}; add one, or give [study] baseline = a P1 run folder")
        baseline_work = float(np.mean(still))
    values = np.full((len(amps), len(freqs)), np.nan)
    has_run = np.zeros(values.shape, dtype=bool)
    for r in rows:
        if not (_finite(r.get(frequency_key)) and _finite(r.get(amplitude_key))):
            continue
        cell = amps.index(r[amplitude_key]), freqs.index(r[frequency_key])
        has_run[cell] = True
        if r.get("status") == "finished" and _finite(r.get(column)):
            values[cell] = r[column] / baseline_work - 1.0
    F, A = np.meshgrid(freqs, amps)
    values[~has_run & ((F == 0) | (A == 0))] = 0.0  # no vibration: P1 itself
    known = np.isfinite(values)
    filled = interpolate_missing(F, A, values, known).reshape(values.shape)
    return np.array(freqs), np.array(amps), filled, ~known, baseline_work


def p2_increase(path, rows: list[dict], baseline_work: float | None = None, strain: float = 0.3,
                tables: str | None = None) -> pathlib.Path:
    """Heat map of the work increase of P2 over P1 (%) at ``strain``; interpolated cells hatched.
    ``tables``: the hashes to keep in the PNG."""
    freqs, amps, increase, interpolated, baseline = p2_increase_grid(rows, baseline_work, strain)
    fig, ax = plt.subplots(figsize=(6.2, 4.8))
    bound = float(np.nanmax(np.abs(increase))) * 100 or 1.0
    fx = np.arange(len(freqs) + 1) - 0.5
    ay = np.arange(len(amps) + 1) - 0.5
    image = ax.pcolormesh(fx, ay, 100 * increase, cmap="RdBu_r", vmin=-bound, vmax=bound, shading="flat")
    for i in range(len(amps)):
        for j in range(len(freqs)):
            text = f"{100 * increase[i, j]:+.1f}"
            if interpolated[i, j]:
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///", edgecolor="0.3", lw=0))
                text += "\n(interp.)"
            ax.text(j, i, text, ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(freqs)), [f"{f:g}" for f in freqs])
    ax.set_yticks(range(len(amps)), [f"{a:g}" for a in amps])
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("amplitude (µm)")
    ax.set_title(f"P2: work increase over P1 to ε_R = {strain:.0%}\n(W_P1 = {baseline:.4g} pJ/µm; hatched: aborted, "
                 "interpolated)", fontsize=9)
    fig.colorbar(image, ax=ax, label="W_P2 / W_P1 − 1 (%)")
    return _save(fig, path, tables)


# ---------------------------------------------------------------------------- P3 and overlays
def _label(row: dict, keys, skip=("tissue.mesh", "tissue.geometry", "tissue.image")) -> str:
    parts = []
    for key in keys:
        if key in skip or key not in row:
            continue
        value = row[key]
        short = key.split(".")[1]
        if short == "moisture" and _finite(value):
            parts.append(f"ω {100 * value:g}%")
        elif _finite(value):
            parts.append(f"{short} {value:g}")
        else:
            parts.append(f"{short} {value}")
    return ", ".join(parts) or row.get("name", "")


def p3_porosity(path, rows: list[dict], curves: dict[str, dict], keys=(), tables: str | None = None) -> pathlib.Path:
    """Porosity against temperature (°C) and against the mean cavity pressure (MPa), per tissue —
    the fluid's pressure, and when the histories have it the same pressure scaled to a swollen
    delignified scaffold (a third panel; docs/theory.md §6).

    ``curves`` are the runs' histories by name (:func:`dolfdens.studies.study_table.read_curves`),
    the rows' ``tissue`` names their tissue; ``tables``: the hashes to keep in the PNG."""
    scaffold = any("cavity_pressure_scaffold_mean_MPa" in curves.get(row.get("name"), {}) for row in rows)
    fig, axes = plt.subplots(1, 3 if scaffold else 2, figsize=(15 if scaffold else 10, 4))
    drawn = 0
    for row in rows:
        history = curves.get(row.get("name"), {})
        if "temperature_C" not in history or "cavity_pressure_mean_MPa" not in history:
            continue
        tissue = str(row.get("tissue", "?"))
        colour = TISSUE_COLOURS.get(tissue)
        label = f"{tissue} ({_label(row, keys)})" if _label(row, keys) != row.get("name") else tissue
        if row.get("status") != "finished":
            label += f" [{row.get('status')}]"
        axes[0].plot(history["temperature_C"], history["porosity"], color=colour, label=label)
        axes[1].plot(history["cavity_pressure_mean_MPa"], history["porosity"], color=colour, label=label)
        if scaffold and "cavity_pressure_scaffold_mean_MPa" in history:
            axes[2].plot(history["cavity_pressure_scaffold_mean_MPa"], history["porosity"], color=colour, label=label)
        drawn += 1
    if not drawn:
        plt.close(fig)
        raise InputError("no P3 run with a temperature history to draw")
    axes[0].set_xlabel("temperature (°C)")
    axes[1].set_xlabel("mean cavity pressure, fluid (MPa)")
    if scaffold:
        axes[2].set_xlabel("mean cavity pressure, scaled to the delignified scaffold (MPa)")
    for ax in axes:
        ax.set_ylabel("porosity")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("P3 self-densification: porosity")
    return _save(fig, path, tables)


def stress_strain_overlay(path, rows: list[dict], curves: dict[str, dict], keys=(),
                          title: str = "stress–strain curves", tables: str | None = None) -> pathlib.Path:
    """All runs' σ_R(ε_R), one panel per tissue; aborted runs dashed, ending where they stopped.

    ``curves`` are the runs' histories by name (:func:`dolfdens.studies.study_table.read_curves`),
    the rows' ``tissue`` names their tissue; ``tables``: the hashes to keep in the PNG."""
    groups: dict[str, list] = {}
    for row in rows:
        history = curves.get(row.get("name"), {})
        if len(history.get("strain", [])) < 2 or not np.any(history.get("stress_MPa", np.zeros(1)) != 0):
            continue
        groups.setdefault(str(row.get("tissue", "?")), []).append((row, history))
    if not groups:
        raise InputError("no run with a stress history to draw")
    tissues = sorted(groups, key=lambda t: (list(TISSUE_COLOURS).index(t) if t in TISSUE_COLOURS else 9, t))
    fig, axes = plt.subplots(1, len(tissues), figsize=(5 * len(tissues), 4), squeeze=False)
    for ax, tissue in zip(axes[0], tissues):
        cmap = plt.get_cmap("viridis")
        runs = groups[tissue]
        for k, (row, history) in enumerate(runs):
            style = "-" if row.get("status") == "finished" else "--"
            ax.plot(history["strain"], history["stress_MPa"], style, lw=1.2,
                    color=cmap(k / max(len(runs) - 1, 1)), label=_label(row, keys) + ("" if style == "-" else " (aborted)"))
        ax.set_xlabel("radial strain ε_R")
        ax.set_ylabel("engineering stress σ_R (MPa)")
        ax.set_title(tissue)
        ax.grid(alpha=0.3)
        if len(runs) <= 12:
            ax.legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path, tables)


def tissue_curves(path, rows: list[dict], curves: dict[str, dict], keys=(),
                  title: str = "the tissues compared", tables: str | None = None) -> pathlib.Path:
    """The runs of several tissues on one pair of axes each: σ_R(ε_R) and porosity φ(ε_R), colour by
    tissue, line style by the other parameters (moisture, red, …); aborted runs end where they stopped.

    ``curves`` are the runs' histories by name (:func:`dolfdens.studies.study_table.read_curves`),
    the rows' ``tissue`` names their tissue; ``tables``: the hashes to keep in the PNG."""
    runs = [(row, curves.get(row.get("name"), {})) for row in rows]
    runs = [(row, h) for row, h in runs if len(h.get("strain", [])) >= 2]
    if len({str(row.get("tissue")) for row, _ in runs}) < 2:
        raise InputError("the tissues compared need runs of at least two tissues")
    runs.sort(key=lambda item: _tissue_order(str(item[0].get("tissue"))))
    labels = sorted({_label(row, keys) for row, _ in runs})
    styles = dict(zip(labels, itertools.cycle(["-", "--", ":", "-."])))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for row, history in runs:
        tissue = str(row.get("tissue"))
        label = " ".join(part for part in (tissue, _label(row, keys)) if part)
        if row.get("status") != "finished":
            label += f" ({row.get('status')})"
        style = dict(color=TISSUE_COLOURS.get(tissue, "k"), ls=styles[_label(row, keys)], lw=1.3)
        if "stress_MPa" in history:
            axes[0].plot(100 * history["strain"], history["stress_MPa"], label=label, **style)
        if "porosity" in history:
            axes[1].plot(100 * history["strain"], history["porosity"], label=label, **style)
    axes[0].set_ylabel("engineering stress σ_R (MPa)")
    # log: the tissues' stresses differ by orders of magnitude; the first increments (≈ 0) are left out
    top = max((float(np.nanmax(h["stress_MPa"])) for _, h in runs if "stress_MPa" in h), default=1.0)
    axes[0].set_yscale("log", nonpositive="mask")
    axes[0].set_ylim(1e-3 * top, 2 * top)
    axes[1].set_ylabel("porosity φ")
    for ax in axes:
        ax.set_xlabel("radial strain ε_R (%)")
        ax.grid(alpha=0.3, which="both")
    axes[1].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path, tables)


# ---------------------------------------------------------------------------- folding
def collapse_map(path, analysis, geometry, title: str = "collapse map", tables: str | None = None) -> pathlib.Path:
    """The undeformed section: walls grey, each lumen coloured by its collapse strain (white: never),
    the collapse order written in it, compaction bands as lines through their cells' centroids.
    ``tables``: the hashes to keep in the PNG."""
    from matplotlib.collections import PolyCollection

    ids = list(analysis.ids)
    aspect = np.ptp(geometry.bounding_box[:, 1]) / max(1.3 * np.ptp(geometry.bounding_box[:, 0]), 1e-9)
    fig, ax = plt.subplots(figsize=(7.5, 1.2 + 6.0 * min(max(aspect, 0.4), 2.0)))
    for outline in geometry.outlines:
        ax.fill(outline[:, 0], outline[:, 1], color="0.85", lw=0)
    tracheids = [geometry.tracheid(int(i)) for i in ids]
    ax.add_collection(PolyCollection([t.outer for t in tracheids], facecolors="0.6", edgecolors="0.4", linewidths=0.4))
    collapse = analysis.collapse_strain
    finite = np.isfinite(collapse)
    top = float(np.nanmax(analysis.strain)) if len(analysis.strain) else 1.0
    bottom = 0.0 if analysis.measure.percent or not len(analysis.strain) else float(np.nanmin(analysis.strain))
    norm = plt.Normalize(bottom, max(top, bottom + 1e-9))
    cmap = plt.get_cmap("plasma")
    colours = [cmap(norm(c)) if np.isfinite(c) else (1, 1, 1, 1) for c in collapse]
    ax.add_collection(PolyCollection([t.lumen for t in tracheids], facecolors=colours, edgecolors="k", linewidths=0.3))
    for k, centroid in enumerate(analysis.centroids):
        if analysis.order[k]:
            ax.text(*centroid, str(analysis.order[k]), ha="center", va="center", fontsize=8,
                    color="w" if norm(collapse[k]) < 0.6 else "k")
    for n, band in enumerate(analysis.bands):
        xy = analysis.centroids[[ids.index(c) for c in band.cells]]
        if len(xy) >= 2 and np.ptp(xy[:, 0]) > 0:
            slope, intercept = np.polyfit(xy[:, 0], xy[:, 1], 1)
            x = np.array([xy[:, 0].min(), xy[:, 0].max()])
            ax.plot(x, intercept + slope * x, "-", color="cyan", lw=2.5, alpha=0.8)
        ax.annotate(f"band {n + 1}: {measure_value(analysis.measure, band.formation_strain)}",
                    (xy[:, 0].max(), xy[:, 1].mean()),
                    xytext=(4, 0), textcoords="offset points", fontsize=7, color="darkcyan", va="center")
    ax.set_aspect("equal")
    (x0, y0), (x1, y1) = geometry.bounding_box
    pad = 0.03 * max(x1 - x0, y1 - y0)
    # room on the right for the band labels
    ax.set_xlim(x0 - pad, x1 + (0.3 * (x1 - x0) if analysis.bands else pad))
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_xlabel("T (µm)")
    ax.set_ylabel("R (µm)")
    ax.set_title(f"{title}\n{int(finite.sum())}/{len(ids)} lumens collapsed (area below "
                 f"{analysis.settings.threshold:.0%}), {len(analysis.bands)} band(s)\n"
                 "numbers: order of collapse; white: never collapsed", fontsize=9)
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(mappable, ax=ax, label=f"collapse {analysis.measure.label}", shrink=0.8)
    return _save(fig, path, tables)


def localisation(path, analysis, title: str = "localisation", tables: str | None = None) -> pathlib.Path:
    """Per-row strain against the radial strain (one line per row, coloured by its height) and the
    localisation index (their coefficient of variation), from a folding analysis; bands' formation
    strains marked. ``tables``: the hashes to keep in the PNG."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True)
    scale = 100.0 if analysis.measure.percent else 1.0
    x = scale * analysis.strain
    heights = analysis.row_y_um
    finite = np.isfinite(heights)
    norm = plt.Normalize(np.nanmin(heights) if finite.any() else 0.0, np.nanmax(heights) if finite.any() else 1.0)
    cmap = plt.get_cmap("viridis")
    for r in range(analysis.n_rows):
        top.plot(x, 100 * analysis.row_strain[:, r], color=cmap(norm(heights[r])), lw=1)
    if analysis.measure.name == "strain":
        top.plot(x, 100 * analysis.strain, "k:", lw=1, label="the section's strain")
        top.legend(fontsize=7)
    top.set_ylabel("row strain (%)")
    bottom.plot(x, analysis.localisation, "k-")
    for n, band in enumerate(analysis.bands):
        for ax in (top, bottom):
            ax.axvline(scale * band.formation_strain, color="darkcyan", lw=0.8, alpha=0.6)
        bottom.annotate(f"band {n + 1}", (scale * band.formation_strain, 0.98), xycoords=("data", "axes fraction"),
                        rotation=90, va="top", ha="right", fontsize=7, color="darkcyan")
    bottom.set_xlabel(f"{analysis.measure.label}" + (" (%)" if analysis.measure.percent else ""))
    bottom.set_ylabel("localisation index")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    top.set_title(f"{title}\n{analysis.n_rows} rows ({analysis.row_source}); localisation index = coefficient of "
                  "variation of the row strains", fontsize=9)
    fig.tight_layout()
    # one colour scale for both panels, so that their strain axes stay aligned
    fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=[top, bottom], label="row height, undeformed (µm)",
                 shrink=0.9)
    return _save(fig, path, tables, layout=False)


def measure_value(measure, value: float) -> str:
    """"ε = 12.3%" for a strain, "T = 41.5 °C" for a temperature."""
    return f"ε = {value:.1%}" if measure.percent else f"T = {value:.1f} °C"


#: The localisation figure a study (or ``dolfdens folding``) draws beside the collapse map.
LOCALISATION = "folding_localisation.png"


def folding_figures(folder: str | pathlib.Path, title: str | None = None,
                    out: str | pathlib.Path | None = None) -> list[pathlib.Path]:
    """The collapse map and the localisation figure drawn from the folding tables in ``folder``
    (:func:`dolfdens.studies.folding.read_tables`) into ``out`` (default ``folder``); each PNG keeps
    the hashes of those tables. ``title`` defaults to the folder's name."""
    folder = pathlib.Path(folder)
    out = folder if out is None else pathlib.Path(out)
    analysis, geometry_path = folding.read_tables(folder)
    if geometry_path is None:
        raise InputError(f"{folder / folding.TABLES[-1]} names no tissue geometry: the collapse map needs one")
    digest = tables_digest([folder / name for name in folding.TABLES])
    title = folder.name if title is None else title
    return [collapse_map(out / COLLAPSE_MAP, analysis, TissueGeometry.load(geometry_path), title, digest),
            localisation(out / LOCALISATION, analysis, title, digest)]


def folding_report(folder: str | pathlib.Path, settings: folding.FoldingSettings = folding.FoldingSettings(),
                   out: str | pathlib.Path | None = None, title: str | None = None,
                   against: str = "strain") -> tuple[folding.FoldingAnalysis, pathlib.Path]:
    """The folding analytics of a run folder, written out.

    Parameters
    ----------
    folder
        The run folder (its ``lumens.csv`` and its mesh's geometry are read).
    settings
        Thresholds of the analytics.
    out
        Folder for the ``folding_*.csv`` tables (:func:`dolfdens.studies.folding.write_tables`) and
        ``collapse_map.png`` and ``folding_localisation.png`` (drawn from the tables written,
        :func:`folding_figures`); default the run folder.
    title
        Of the collapse map; default the run folder's name.
    against
        ``"strain"`` (default) or, for a P3 run, ``"temperature"``: what the collapses are measured against.

    Returns
    -------
    analysis : FoldingAnalysis
        What :func:`dolfdens.studies.folding.analyse_run` found.
    picture : pathlib.Path
        The collapse map.
    """
    folder = pathlib.Path(folder)
    out = folder if out is None else pathlib.Path(out)
    analysis = folding.analyse_run(folder, settings, against)
    folding.write_tables(analysis, out, run_geometry_path(folder))
    picture = folding_figures(out, folder.name if title is None else title)[0]
    return analysis, picture


# ---------------------------------------------------------------------------- snapshots
def select_frames(folder: str | pathlib.Path, strains) -> list[tuple[str, float]]:
    """(frame name, its radial strain) nearest to each of ``strains``: :func:`run_folder.nearest_frames`."""
    folder = pathlib.Path(folder)
    if not run_folder.RunFolder(folder).fields_data.is_file():
        raise FileNotFoundError(f"{folder} has no fields.h5 (the run wrote no deformed frames)")
    return run_folder.nearest_frames(folder, strains)


def snapshot_grid(path, folders, strains, labels=None, title: str | None = None) -> pathlib.Path:
    """Deformed sections coloured by horizontal displacement (µm): one row per run folder, one column
    per strain (the stored frame nearest to it; its actual strain is written), one colour scale."""
    import h5py
    import matplotlib.tri as mtri

    from dolfdens.outputs.pictures import linear_triangles

    folders = [pathlib.Path(f) for f in folders]
    strains = list(strains)
    if not folders or not strains:
        raise InputError("snapshots need at least one run folder and one strain")
    panels = []
    for folder in folders:
        frames = select_frames(folder, strains)
        with h5py.File(run_folder.RunFolder(folder).fields_data, "r") as h5:
            topology = linear_triangles(h5["topology"][()])
            row = [(h5[name]["geometry"][()][:, :2], h5[name]["horizontal_displacement"][()], actual)
                   for name, actual in frames]
        panels.append((topology, row))
    bound = max(float(np.max(np.abs(p[1]))) for _, row in panels for p in row) or 1.0
    # one frame for all panels, so that the sections shrink visibly as they densify
    every = np.vstack([p[0] for _, row in panels for p in row])
    low, high = every.min(axis=0), every.max(axis=0)
    pad = 0.02 * float(np.max(high - low))
    extent = (high[1] - low[1]) / max(high[0] - low[0], 1e-9)
    fig, axes = plt.subplots(len(folders), len(strains), squeeze=False,
                             figsize=(3.4 * len(strains) + 1.0, 3.4 * len(folders) * min(max(extent, 0.5), 2.0)))
    image = None
    for r, (topology, row) in enumerate(panels):
        for c, (xy, ux, actual) in enumerate(row):
            ax = axes[r][c]
            tri = mtri.Triangulation(xy[:, 0], xy[:, 1], topology)
            image = ax.tripcolor(tri, ux, shading="gouraud", cmap="coolwarm", vmin=-bound, vmax=bound)
            ax.set_aspect("equal")
            ax.set_xlim(low[0] - pad, high[0] + pad)
            ax.set_ylim(low[1] - pad, high[1] + pad)
            ax.set_xticks([])
            ax.set_yticks([])
            name = (labels[r] if labels else folders[r].name)
            ax.set_title(f"{name}\nε_R = {actual:.1%}" if np.isfinite(actual) else name, fontsize=8)
    fig.colorbar(image, ax=axes, label="horizontal displacement (µm)", shrink=0.7)
    if title:
        fig.suptitle(title)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- ring
def ring_profile(path, profiles, title: str = "growth-ring densification") -> pathlib.Path:
    """Strain and density across the ring (undeformed radial position) for one or more pressures.

    ``profiles`` is a list of :class:`dolfdens.studies.ring.RingProfile`; with several pressures a
    third panel shows the overall densification against the pressure.
    """
    profiles = list(profiles)
    several = len(profiles) > 1
    fig, axes = plt.subplots(1, 3 if several else 2, figsize=(14 if several else 10, 4))
    cmap = plt.get_cmap("viridis")
    for k, profile in enumerate(profiles):
        colour = cmap(k / max(len(profiles) - 1, 1))
        x = np.column_stack([profile.start_um, profile.end_um]).ravel()
        label = f"P = {profile.pressure_mpa:g} MPa: overall ε = {profile.overall_strain:.1%}"
        axes[0].plot(x, np.repeat(profile.strain, 2), color=colour, label=label)
        axes[1].plot(x, np.repeat(profile.density_kg_m3, 2), color=colour)
        if k == 0:
            axes[1].plot(x, np.repeat(profile.initial_density_kg_m3, 2), color="0.5", ls=":", label="before")
    for ax in axes[:2]:
        ax.set_xlabel("radial position in the ring, undeformed (µm)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("radial strain ε_R")
    axes[1].set_ylabel("density (kg/m³)")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    # shade the zones by tissue
    first = profiles[0]
    for start, end, tissue in zip(first.start_um, first.end_um, first.tissue):
        if tissue in TISSUE_COLOURS:
            for ax in axes[:2]:
                ax.axvspan(start, end, color=TISSUE_COLOURS[tissue], alpha=0.08, lw=0)
    if several:
        pressure = np.array([p.pressure_mpa for p in profiles])
        axes[2].plot(pressure, [100 * p.overall_strain for p in profiles], "o-")
        axes[2].set_xlabel("pressure (MPa)")
        axes[2].set_ylabel("overall densification (%)")
        axes[2].grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def ring_strain_label(strain: float) -> str:
    """"ε = 1.2%" for a ring strain (fraction), or what a NaN means: the pressure was not reached."""
    return f"ε = {strain:.1%}" if np.isfinite(strain) else "pressure not reached"


def ring_direct(path, rows: list[dict], curve_rows: list[dict], title: str = "growth ring: series model and direct run",
                tables: str | None = None) -> pathlib.Path:
    """The series model against a direct ring run (:mod:`dolfdens.studies.ring_direct`), from the
    rows of its two tables: left, the strain along the ring (undeformed radial position) at each
    pressure — the direct run's slabs solid, the model's zones dashed; right, the ring's loading
    curve, direct and model, with the compared pressures marked. ``tables``: the hashes to keep."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    pressures = sorted({r["pressure_MPa"] for r in rows})
    cmap = plt.get_cmap("viridis")
    for k, pressure in enumerate(pressures):
        colour = cmap(k / max(len(pressures) - 1, 1))
        slabs = [r for r in rows if r["pressure_MPa"] == pressure and r["kind"] == "slab"]
        zones = [r for r in rows if r["pressure_MPa"] == pressure and r["kind"] == "zone"]
        ring = next(r for r in rows if r["pressure_MPa"] == pressure and r["kind"] == "ring")
        for kind, value, ls in ((slabs, "direct_strain", "-"), (zones, "model_strain", "--")):
            x = np.column_stack([[r["start_um"] for r in kind], [r["end_um"] for r in kind]]).ravel()
            label = (f"direct, P = {pressure:g} MPa: {ring_strain_label(ring[value])}" if kind is slabs
                     else f"model: {ring_strain_label(ring[value])}")
            axes[0].plot(x, np.repeat([100 * r[value] for r in kind], 2), color=colour, ls=ls, label=label)
        axes[1].plot([100 * ring["direct_strain"], 100 * ring["model_strain"]], [pressure, pressure], "o",
                     color=colour, ms=4)
    first = [r for r in rows if r["pressure_MPa"] == pressures[0] and r["kind"] == "zone"]
    for zone in first:
        if zone["tissue"] in TISSUE_COLOURS:
            axes[0].axvspan(zone["start_um"], zone["end_um"], color=TISSUE_COLOURS[zone["tissue"]], alpha=0.08, lw=0)
            axes[0].text(0.5 * (zone["start_um"] + zone["end_um"]), 0.02, zone["tissue"], ha="center", va="bottom",
                         transform=axes[0].get_xaxis_transform(), fontsize=8)
    axes[0].set_xlabel("radial position in the ring, undeformed (µm)")
    axes[0].set_ylabel("radial strain ε_R (%)")
    axes[0].legend(fontsize=6, loc="best")
    for source, ls in (("direct", "-"), ("model", "--")):
        curve = [r for r in curve_rows if r["source"] == source]
        axes[1].plot([100 * r["strain"] for r in curve], [r["stress_MPa"] for r in curve], ls=ls, color="k",
                     label="direct run" if source == "direct" else "series model of the tissues' curves")
    axes[1].set_xlabel("radial strain of the ring (%)")
    axes[1].set_ylabel("plate stress (MPa)")
    axes[1].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path, tables)


def ring_direct_from_tables(folder: str | pathlib.Path, out: str | pathlib.Path | None = None) -> pathlib.Path:
    """:func:`ring_direct` drawn from ``ring_direct.csv`` and ``ring_direct_curves.csv`` in ``folder``
    into ``out`` (default ``folder/ring_direct.png``); the PNG keeps both tables' hashes."""
    from dolfdens.studies import ring_direct as direct

    folder = pathlib.Path(folder)
    paths = [folder / direct.COMPARISON_TABLE, folder / direct.CURVES_TABLE]
    for table in paths:
        if not table.is_file():
            raise InputError(f"{table} is missing: the comparison's figure is drawn from "
                             f"{direct.COMPARISON_TABLE} and {direct.CURVES_TABLE} (dolfdens ring-profile --direct writes both)")
    out = folder / "ring_direct.png" if out is None else pathlib.Path(out)
    return ring_direct(out, study_table.read_table(paths[0]), study_table.read_table(paths[1]),
                       tables=tables_digest(paths))


# ---------------------------------------------------------------------------- a study's figures
def table_figures(study, tables_folder: str | pathlib.Path | None = None,
                  out: str | pathlib.Path | None = None) -> list[pathlib.Path]:
    """The study's figures drawn from its tables alone (``study.csv`` and ``curves.csv`` in
    ``tables_folder``, default the study folder) into ``out`` (default the same folder): P1 work
    against ω when ω varies (and against red too when both vary), the P2 map when frequency and amplitude vary, P3 porosity, stress–strain
    overlays for plate protocols. Each PNG keeps the tables' hashes (:func:`tables_digest`). A figure
    that cannot be drawn is reported and skipped.
    """
    tables_folder = pathlib.Path(study.out if tables_folder is None else tables_folder)
    out = tables_folder if out is None else pathlib.Path(out)
    table_path = tables_folder / study_table.STUDY_TABLE
    curves_path = tables_folder / study_table.STUDY_CURVES
    for path in (table_path, curves_path):
        if not path.is_file():
            raise InputError(f"{path} is missing: a study's figures are drawn from its study.csv and curves.csv "
                             "(dolfdens sweep writes both; --table-only writes them again from the run folders)")
    rows = study_table.read_table(table_path)
    curves = study_table.read_curves(curves_path)
    digest = tables_digest((table_path, curves_path))
    keys = list(study.keys)
    protocol = study.protocol
    jobs = []
    if protocol in ("P1", "P2", "mixed") and "material.moisture" in keys:
        jobs.append(("work_vs_moisture", lambda: p1_work(out / "work_vs_moisture.png", rows, study.strains,
                                                          red_key="material.red" if "material.red" in keys else None,
                                                          title=f"{study.name}: work of densification",
                                                          tables=digest)))
    if protocol in ("P1", "P2", "mixed") and "material.moisture" in keys and "material.red" in keys:
        jobs.append(("work_moisture_red", lambda: p1_work_moisture_red(
            out / "work_moisture_red.png", rows, study.strains, title=f"{study.name}: work of densification",
            tables=digest)))
    if protocol == "P2" and "protocol.frequency" in keys and "protocol.amplitude" in keys:
        def p2():
            baseline = None
            if study.baseline is not None:
                baseline = rows[0].get("baseline_work_pJ@0.3") if rows else None
                if not _finite(baseline):
                    raise InputError(f"[study] baseline {study.baseline} did not reach 30 % strain")
            return p2_increase(out / "p2_work_increase.png", rows, baseline, 0.3, tables=digest)
        jobs.append(("p2_work_increase", p2))
    if protocol == "P3":
        jobs.append(("porosity", lambda: p3_porosity(out / "p3_porosity.png", rows, curves, keys, tables=digest)))
    if protocol in ("P1", "P2", "mixed"):
        jobs.append(("stress_strain", lambda: stress_strain_overlay(out / "stress_strain.png", rows, curves, keys,
                                                                    f"{study.name}: stress–strain", tables=digest)))
    if protocol in ("P1", "P2", "mixed") and len({str(r.get("tissue")) for r in rows}) > 1:
        jobs.append(("tissue_curves", lambda: tissue_curves(out / "tissue_curves.png", rows, curves, keys,
                                                            f"{study.name}: the tissues compared", tables=digest)))
    return _draw(jobs)


def run_figures(study, rows: list[dict]) -> list[pathlib.Path]:
    """The figures drawn into the run folders: a collapse map of every run that has lumens.csv."""
    settings = folding.FoldingSettings.from_dict(study.folding)
    jobs = []
    for row in rows:
        folder = pathlib.Path(row["folder"])
        if run_folder.RunFolder(folder).lumens.is_file():
            def draw(folder=folder):
                return folding_report(folder, settings, title=f"{study.name}: {folder.name}")[1]
            jobs.append((f"collapse map of {folder.name}", draw))
    return _draw(jobs)


def _draw(jobs) -> list[pathlib.Path]:
    made: list[pathlib.Path] = []
    for name, job in jobs:
        try:
            made.append(job())
        except (InputError, FileNotFoundError, ValueError, KeyError) as error:
            logger.warning(f"figure {name} not drawn: {error}")
    return made
