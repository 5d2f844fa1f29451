"""The run folder: the names of its files, and the readers and writers of the run's tables.

A run writes everything into one folder (docs/running.md, "What a run writes")::

    config.toml        the configuration as given (a resumed run reads it back)
    history.csv        one row per output step (columns: docs/running.md)
    lumens.csv         the area of every lumen (µm²) at every output step (folding analytics)
    fields.xdmf/.h5    deformed shapes with displacement, horizontal displacement, stress, tracheid
    stress_strain.png, porosity.png, energies.png, snapshot_strain_XX.X.png
    summary.json       inputs, versions, mesh figures, steps, increment, mass scaling, wall time,
                       how the run ended (and how to resume it)
    checkpoint/        the state at the last checkpoint (``dolfdens run --resume DIR``); the run
                       loop's own state is ``checkpoint/run.json``. Written as
                       ``checkpoint.partial/`` and swapped in whole (:func:`commit_checkpoint`)
    checkpoint_failed/ the last good state of a run that aborted
    mesh/tissue.*      the mesh a run made from a geometry or an image

This module is the one place that knows these names and the formats of the tables: every other
module reads and writes a run folder through it. Its functions take paths and plain data (dicts,
lists, NumPy arrays) and keep no state. Units: s, µm, µm², MPa, pJ (per µm of depth), as in the
column names.

How a run ended is its *status* (docs/studies.md, "Resuming, aborted runs"): ``finished``,
``aborted`` or ``interrupted`` as ``summary.json`` says, or ``pending`` when there is nothing to
show yet. A folder with a checkpoint of the run loop is *resumable*.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import os
import pathlib
import shutil

import numpy as np

from dolfdens.errors import InputError

#: The configuration as given (TOML).
CONFIG = "config.toml"
#: One row per output step.
HISTORY = "history.csv"
#: The area of every lumen at every output step.
LUMENS = "lumens.csv"
#: How the run went and how it ended (JSON).
SUMMARY = "summary.json"
#: The deformed shapes for ParaView; their data are in :data:`FIELDS_DATA` next to it.
FIELDS = "fields.xdmf"
#: The HDF5 file of :data:`FIELDS` (the frames' positions and fields).
FIELDS_DATA = str(pathlib.PurePath(FIELDS).with_suffix(".h5"))
#: The folder of the last checkpoint.
CHECKPOINT = "checkpoint"
#: The run loop's state inside :data:`CHECKPOINT` (output index, snapshots done, energy integrals).
CHECKPOINT_STATE = "run.json"
#: A checkpoint being written: it replaces :data:`CHECKPOINT` whole once complete (its run.json is
#: written last), so that a run killed while writing keeps its previous checkpoint.
CHECKPOINT_PARTIAL = "checkpoint.partial"
#: The previous checkpoint during that swap.
CHECKPOINT_OLD = "checkpoint.old"
#: The last good state of a run that aborted.
CHECKPOINT_FAILED = "checkpoint_failed"
#: Stem of the mesh a run made from a geometry or an image (relative to the run folder).
MESH_STEM = pathlib.PurePath("mesh", "tissue")
#: The run's pictures.
STRESS_STRAIN_PLOT = "stress_strain.png"
POROSITY_PLOT = "porosity.png"
ENERGIES_PLOT = "energies.png"

#: The first two columns of ``lumens.csv``; one ``lumen_<id>_area_um2`` column per lumen follows.
LUMENS_LEADING = ("time_s", "strain")

#: How a run ended (``summary.json`` "status").
FINISHED = "finished"
ABORTED = "aborted"
INTERRUPTED = "interrupted"
#: A run folder with nothing to show yet.
PENDING = "pending"
#: Every status of a run folder, in the order the study table counts them.
STATUSES = (FINISHED, ABORTED, INTERRUPTED, PENDING)


def snapshot_name(strain: float) -> str:
    """File name of the snapshot picture at radial strain ``strain`` (fraction): ``snapshot_strain_30.0.png``."""
    return f"snapshot_strain_{100 * strain:04.1f}.png"


def _inside(*parts: str | pathlib.PurePath) -> property:
    """A property of :class:`RunFolder`: the path ``parts`` inside the run folder."""
    name = "/".join(str(p) for p in parts)
    return property(lambda self: self.path.joinpath(*parts), doc=f"``{name}`` in the run folder.")


@dataclasses.dataclass(frozen=True)
class RunFolder:
    """The paths of a run folder's files (nothing is read or checked).

    Parameters
    ----------
    path
        The run folder.
    """

    path: pathlib.Path

    def __post_init__(self):
        object.__setattr__(self, "path", pathlib.Path(self.path))

    config = _inside(CONFIG)
    history = _inside(HISTORY)
    lumens = _inside(LUMENS)
    summary = _inside(SUMMARY)
    fields = _inside(FIELDS)
    fields_data = _inside(FIELDS_DATA)
    checkpoint = _inside(CHECKPOINT)
    checkpoint_state = _inside(CHECKPOINT, CHECKPOINT_STATE)
    checkpoint_partial = _inside(CHECKPOINT_PARTIAL)
    checkpoint_old = _inside(CHECKPOINT_OLD)
    checkpoint_failed = _inside(CHECKPOINT_FAILED)
    mesh_stem = _inside(MESH_STEM)

    def snapshot(self, strain: float) -> pathlib.Path:
        """The snapshot picture at radial strain ``strain`` (fraction)."""
        return self.path / snapshot_name(strain)


# ---------------------------------------------------------------------------- tables
def union_columns(rows: list[dict]) -> list[str]:
    """The keys of all ``rows``, in the order they are first seen (the columns of a table of them)."""
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    return columns


def write_history(path: str | pathlib.Path, rows: list[dict]) -> None:
    """Write ``history.csv``: one row per output step.

    Parameters
    ----------
    path
        The file to write.
    rows
        Column name → value (units in the names: ``time_s``, ``stress_MPa``, ``work_pJ`` …). The
        columns are the union of the rows' keys in first-seen order; a row without a column leaves
        its cell empty. Numbers are written as Python's :mod:`csv` writes them (``str``).
    """
    columns = union_columns(rows)
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def read_history_rows(path: str | pathlib.Path, last_step: int | None = None) -> list[dict]:
    """The rows of a ``history.csv`` as written by :func:`write_history`.

    Parameters
    ----------
    path
        The file to read.
    last_step
        Keep only the rows whose ``step`` is at most this (the rows up to a checkpoint).

    Returns
    -------
    list of dict
        Column name → value: ``step`` an int, every other column a float; empty cells are left out.
    """
    rows = []
    with open(path) as handle:
        for row in csv.DictReader(handle):
            parsed = {k: (int(v) if k == "step" else float(v)) for k, v in row.items() if v != ""}
            if last_step is None or parsed["step"] <= last_step:
                rows.append(parsed)
    return rows


def read_history(path: str | pathlib.Path) -> dict[str, np.ndarray]:
    """The columns of a ``history.csv`` (or of any CSV of numbers with a header) as float arrays.

    Parameters
    ----------
    path
        The file to read.

    Returns
    -------
    dict of str to ndarray
        Column name → (n_rows,) float array, in the units the name says; empty cells are NaN. An
        empty file gives an empty dict.
    """
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        try:
            header = next(reader)
        except StopIteration:
            return {}
        rows = [[float(v) if v != "" else np.nan for v in row] for row in reader if row]
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def run_history(folder: str | pathlib.Path) -> dict[str, np.ndarray]:
    """:func:`read_history` of a run folder's ``history.csv``; an empty dict when it has none."""
    path = RunFolder(folder).history
    return read_history(path) if path.is_file() else {}


def nearest_frames(folder: str | pathlib.Path, strains) -> list[tuple[str, float]]:
    """(frame name, its radial strain) in a run's ``fields.h5`` nearest to each of ``strains``
    (fractions).

    Frame times come from the frames' ``time`` attribute; their strains from the run's history
    (time → strain, linear). Without a history the last frame is taken, with strain NaN.
    """
    import h5py

    path = RunFolder(folder).fields_data
    if not path.is_file():
        raise InputError(f"{folder} has no {FIELDS_DATA} (the run wrote no deformed frames)")
    with h5py.File(path, "r") as h5:
        names = sorted(k for k in h5 if k.startswith("frame"))
        times = np.array([float(h5[n].attrs["time"]) for n in names])
    if not names:
        raise InputError(f"{path} holds no frames")
    history = run_history(folder)
    if len(history.get("time_s", [])) < 2:
        return [(names[-1], float("nan")) for _ in strains]
    frame_strain = np.interp(times, history["time_s"], history["strain"])
    chosen = [int(np.argmin(np.abs(frame_strain - target))) for target in strains]
    return [(names[k], float(frame_strain[k])) for k in chosen]


def read_frame(folder: str | pathlib.Path, name: str) -> dict[str, np.ndarray | float]:
    """One frame of a run's ``fields.h5``: ``topology`` ((n, 6) 6-node triangles, XDMF order),
    ``positions`` ((nodes, 2) deformed, µm), ``horizontal_displacement`` (µm) and ``time`` (s)."""
    import h5py

    with h5py.File(RunFolder(folder).fields_data, "r") as h5:
        return {"topology": h5["topology"][()], "positions": h5[name]["geometry"][()][:, :2],
                "horizontal_displacement": h5[name]["horizontal_displacement"][()],
                "time": float(h5[name].attrs["time"])}


_LUMEN_PREFIX, _LUMEN_SUFFIX = "lumen_", "_area_um2"


def lumen_column(tracheid: int) -> str:
    """The ``lumens.csv`` column of a lumen's area (µm²): ``lumen_<id>_area_um2``."""
    return f"{_LUMEN_PREFIX}{tracheid}{_LUMEN_SUFFIX}"


def write_lumens(path: str | pathlib.Path, ids, rows: list[list[float]]) -> None:
    """Write ``lumens.csv``: the area of every lumen at every output step.

    Parameters
    ----------
    path
        The file to write.
    ids
        The tracheid ids of the lumens, in the order of the area columns.
    rows
        Per output step ``[time (s), radial strain (fraction), area of each lumen (µm²) …]``.
    """
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(list(LUMENS_LEADING) + [lumen_column(i) for i in ids])
        writer.writerows(rows)


def read_lumens(path: str | pathlib.Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The table of a ``lumens.csv`` written by :func:`write_lumens`.

    Parameters
    ----------
    path
        The file to read.

    Returns
    -------
    time : ndarray
        (n_t,) time of each output step, s.
    strain : ndarray
        (n_t,) radial strain, fraction.
    areas : ndarray
        (n_t, n) lumen areas, µm².
    ids : ndarray
        (n,) tracheid id of each area column.

    Raises
    ------
    InputError
        When the columns are not ``time_s, strain, lumen_<id>_area_um2, …``.
    """
    path = pathlib.Path(path)
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        rows = [list(map(float, r)) for r in reader if r]
    if not header or tuple(header[:2]) != LUMENS_LEADING:
        raise InputError(f"{path}: expected the columns time_s, strain, lumen_<id>_area_um2, …")
    ids = []
    for name in header[2:]:
        if not (name.startswith(_LUMEN_PREFIX) and name.endswith(_LUMEN_SUFFIX)):
            raise InputError(f"{path}: column {name!r} is not lumen_<id>_area_um2")
        ids.append(int(name[len(_LUMEN_PREFIX): -len(_LUMEN_SUFFIX)]))
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return data[:, 0], data[:, 1], data[:, 2:], np.array(ids, dtype=int)


# ---------------------------------------------------------------------------- summary and status
def path_from(folder: str | pathlib.Path, path: str | pathlib.Path) -> str:
    """``path`` relative to the run folder ``folder`` (with ``..`` where needed), POSIX style: what
    a summary records beside the absolute path, so that a run folder moved together with the files
    it names still finds them."""
    return pathlib.Path(os.path.relpath(pathlib.Path(path).resolve(), pathlib.Path(folder).resolve())).as_posix()


def _json_value(value):
    """What JSON has no type for: a number (a NumPy scalar) as a float, anything else as text."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return str(value)


def write_summary(path: str | pathlib.Path, summary: dict) -> None:
    """Write ``summary.json`` (indented by one space).

    Parameters
    ----------
    path
        The file to write.
    summary
        Plain data; values JSON has no type for are written as floats when they are numbers
        (NumPy scalars), else as their text.
    """
    pathlib.Path(path).write_text(json.dumps(summary, indent=1, default=_json_value))


def read_summary(path: str | pathlib.Path) -> dict | None:
    """The content of a ``summary.json``; None when there is none or it is unreadable."""
    try:
        return json.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError):
        return None


def resumable(folder: str | pathlib.Path) -> bool:
    """Whether the run in ``folder`` can be resumed: it has a checkpoint of the run loop (or a
    complete one that a kill left in the middle of its swap, :func:`recover_checkpoint`)."""
    paths = RunFolder(folder)
    return any((directory / CHECKPOINT_STATE).is_file()
               for directory in (paths.checkpoint, paths.checkpoint_partial, paths.checkpoint_old))


def commit_checkpoint(folder: str | pathlib.Path) -> None:
    """Put the complete :data:`CHECKPOINT_PARTIAL` of ``folder`` in the place of its checkpoint (one
    process): the old one is moved aside, the new one renamed into place, the old one removed."""
    paths = RunFolder(folder)
    shutil.rmtree(paths.checkpoint_old, ignore_errors=True)
    if paths.checkpoint.exists():
        os.replace(paths.checkpoint, paths.checkpoint_old)
    os.replace(paths.checkpoint_partial, paths.checkpoint)
    shutil.rmtree(paths.checkpoint_old, ignore_errors=True)


def recover_checkpoint(folder: str | pathlib.Path) -> bool:
    """Finish a checkpoint swap that a kill interrupted (one process): without a complete
    checkpoint, a complete :data:`CHECKPOINT_PARTIAL` (its run.json is written last) takes its
    place, or else the :data:`CHECKPOINT_OLD` moved aside. Returns whether there is a checkpoint."""
    paths = RunFolder(folder)
    if paths.checkpoint_state.is_file():
        return True
    for candidate in (paths.checkpoint_partial, paths.checkpoint_old):
        if (candidate / CHECKPOINT_STATE).is_file():
            shutil.rmtree(paths.checkpoint, ignore_errors=True)
            os.replace(candidate, paths.checkpoint)
            return True
    return False


def run_status(folder: str | pathlib.Path) -> tuple[str, str | None]:
    """How the run in ``folder`` ended.

    Returns
    -------
    status : str
        :data:`FINISHED`, :data:`ABORTED` or :data:`INTERRUPTED` as its ``summary.json`` says; a
        folder whose run was killed without a summary but left a checkpoint counts as interrupted;
        otherwise :data:`PENDING` (nothing to show yet).
    reason : str or None
        Why it stopped (the summary's reason), None when it does not say.
    """
    summary = read_summary(RunFolder(folder).summary)
    if summary is not None and summary.get("status") in (FINISHED, ABORTED, INTERRUPTED):
        return summary["status"], summary.get("reason")
    if resumable(folder):
        return INTERRUPTED, "stopped without a summary; resumable from its checkpoint"
    return PENDING, None


def write_checkpoint_state(folder: str | pathlib.Path, state: dict, directory: str | pathlib.Path | None = None) -> None:
    """Write the run loop's state next to the solver's checkpoint (``checkpoint/run.json``), whole
    or not at all (a temporary file renamed into place).

    Parameters
    ----------
    folder
        The run folder; its checkpoint folder must exist.
    state
        Plain data (output index, step, snapshots done, energy integrals in pJ·s …).
    directory
        The checkpoint folder to write into (default the run folder's :data:`CHECKPOINT`).
    """
    path = (RunFolder(folder).checkpoint if directory is None else pathlib.Path(directory)) / CHECKPOINT_STATE
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(state))
    os.replace(partial, path)


def read_checkpoint_state(folder: str | pathlib.Path) -> dict:
    """The run loop's state written by :func:`write_checkpoint_state`."""
    return json.loads(RunFolder(folder).checkpoint_state.read_text())


def discard_stopped_state(folder: str | pathlib.Path) -> None:
    """Remove what a stopped run left for a resume: its summary, checkpoint and failed checkpoint.

    Before a run starts afresh in a folder that holds an earlier attempt, so that no stale
    summary or checkpoint outlives it and misleads a later resume.
    """
    paths = RunFolder(folder)
    paths.summary.unlink(missing_ok=True)
    for stale in (paths.checkpoint, paths.checkpoint_partial, paths.checkpoint_old, paths.checkpoint_failed):
        shutil.rmtree(stale, ignore_errors=True)


def find_runs(directory: str | pathlib.Path) -> list[pathlib.Path]:
    """The run folders in ``directory``: itself when it holds a ``history.csv``, else its
    sub-folders that do (sorted)."""
    directory = pathlib.Path(directory)
    if RunFolder(directory).history.is_file():
        return [directory]
    return sorted(p.parent for p in directory.glob(f"*/{HISTORY}"))
