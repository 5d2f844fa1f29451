"""Parameter sweeps: a base run configuration and a grid of its keys, run on MPI sub-communicators.

A study file (TOML; docs/studies.md)::

    [study]
    name = "p1_moisture_red"        # default: the file's stem
    out = "results/p1"              # study folder, relative to this file (default results/<name> in
                                    # the working directory); each run gets a folder inside it
    strains = [0.3, 0.35, 0.5]      # work, stress and porosity are read off at these strains
    baseline = "results/p1/run"     # P2 only, optional: the P1 run its work increase is measured against
    [study.folding]                 # optional: collapse analytics settings (dolfdens.studies.folding)
    threshold = 0.3

    [base]                          # a run configuration: either a file ...
    config = "../p1_ew.toml"
    [base.numerics]                 # ... with tables that override it, or the run tables inline
    outputs = 100

    [grid]                          # run-config keys "table.key" → lists of values: the product
    "material.moisture" = ["0%", "12%", "24%"]
    "material.red" = [0.2, 1.0]

    [zip]                           # optional: lists of equal length that vary together (one axis of
    "tissue.mesh" = ["../../meshes/ew", "../../meshes/tw"]    # the product)
    "protocol.temperature_end" = ["15 C", "35 C"]

    [[points]]                      # optional: single extra points (key → value), after the grid
    "protocol.amplitude" = "0 um"

Every point is validated as a :class:`~dolfdens.protocols.config.RunConfig` before any run starts;
an unknown key is refused by name. Paths in the base (and in a base file) are relative to the file
they are written in; paths in the grid to the study file. A grid value for a key that excludes
another one drops that one from the base: a tissue source (mesh, geometry, image) the others, and
``numerics.time_increment`` ``numerics.target_time_increment`` (and the reverse).

MPI: the world communicator is split into groups of ``ranks_per_run`` ranks
(``comm.Split(color=rank // ranks_per_run)``); each group takes the next pending run when it is
free (:class:`PointQueue`, in the study's order) and runs it with
:func:`dolfdens.protocols.runner.run` on its own sub-communicator. A run folder whose
``summary.json`` says *finished* is skipped when the sweep is started again; an *aborted* one too,
unless ``retry_aborted``; an *interrupted* one with a checkpoint is resumed. A Python exception
inside one run is caught, recorded as an aborted run with its message (``summary.json``), and
the group goes on with its next run. After all groups are done, world rank 0 writes
``study.csv`` (:func:`dolfdens.studies.study_table.collect`) and the figures.
"""
from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import pathlib
import re
import time as _time
import tomllib
import traceback
from typing import Any

import numpy as np
from mpi4py import MPI

from dolfdens.errors import InputError
from dolfdens.log import get_logger
from dolfdens.outputs import run_folder
from dolfdens.protocols import config as run_config
from dolfdens.protocols.config import RunConfig
from dolfdens.studies import records as study_records
from dolfdens.studies import study_table
from dolfdens.studies.folding import FoldingSettings

logger = get_logger("sweep")

#: Strains at which the study table reads work, stress and porosity off each run (docs/studies.md).
DEFAULT_STRAINS = (0.3, 0.35, 0.5)
#: Tissue keys that name where the tissue comes from: a grid value for one replaces the others.
_TISSUE_SOURCES = ("mesh", "geometry", "image")
_PATH_KEYS = {("tissue", "mesh"), ("tissue", "geometry"), ("tissue", "image")}
#: Keys that exclude each other in a run file: a grid value for one drops the other from the base.
_EXCLUSIVE = {("numerics", "time_increment"): ("numerics", "target_time_increment"),
              ("numerics", "target_time_increment"): ("numerics", "time_increment")}


@dataclasses.dataclass(frozen=True)
class StudyPoint:
    """One run of a study: its folder name, the parameters as written and the validated configuration."""

    index: int
    name: str
    parameters: dict[str, Any]
    config: RunConfig

    def value(self, key: str):
        """The parsed (internal-unit) value of a "table.key" parameter in this point's configuration."""
        table, field = _field_of(key)
        value = getattr(getattr(self.config, table), field)
        return str(value) if isinstance(value, pathlib.Path) else value


@dataclasses.dataclass(frozen=True)
class Study:
    """A validated study: where it goes, what it reads off, and its points."""

    name: str
    out: pathlib.Path
    strains: tuple[float, ...]
    keys: tuple[str, ...]
    points: tuple[StudyPoint, ...]
    source: str = "study"
    baseline: pathlib.Path | None = None
    folding: dict = dataclasses.field(default_factory=dict)

    def folder(self, point: StudyPoint) -> pathlib.Path:
        return self.out / point.name

    @property
    def protocol(self) -> str:
        names = {p.config.protocol.name for p in self.points}
        return names.pop() if len(names) == 1 else "mixed"


@dataclasses.dataclass
class SweepResult:
    """What :func:`run_sweep` did: per point name its status, and the study table (world rank 0)."""

    study: Study
    statuses: dict[str, str]
    ran: list[str]
    skipped: list[str]
    rows: list[dict] | None
    table: pathlib.Path | None


# ---------------------------------------------------------------------------- study files
def _field_of(key: str) -> tuple[str, str]:
    """"table.key" → (table, dataclass field); refuses keys that are not run-config keys."""
    schema = run_config.schema(pathlib.Path("."))
    if not isinstance(key, str) or key.count(".") != 1:
        raise InputError(f"parameter {key!r}: write a run-config key as \"table.key\", e.g. \"material.moisture\"")
    table, name = key.split(".")
    if table not in schema:
        raise InputError(f"parameter {key!r}: unknown table [{table}]; the tables are {', '.join(schema)}")
    if name not in schema[table]:
        raise InputError(f"parameter {key!r}: [{table}] has no key {name!r}; its keys are "
                         f"{', '.join(sorted(schema[table]))}")
    return table, schema[table][name][0]


def _absolute_paths(data: dict, base: pathlib.Path) -> dict:
    """A copy of run-config tables with the tissue's paths made absolute against ``base``."""
    data = copy.deepcopy(data)
    tissue = data.get("tissue")
    if isinstance(tissue, dict):
        for key in _TISSUE_SOURCES:
            if isinstance(tissue.get(key), str) and not pathlib.Path(tissue[key]).is_absolute():
                tissue[key] = str((base / tissue[key]).resolve())
    return data


def _merge(into: dict, tables: dict) -> None:
    for table, values in tables.items():
        if isinstance(values, dict) and isinstance(into.get(table), dict):
            into[table].update(values)
        else:
            into[table] = copy.deepcopy(values)


def _base_tables(base: Any, directory: pathlib.Path, source: str) -> dict:
    if not isinstance(base, dict):
        raise InputError(f"{source}: [base] must be a table (a run configuration, or config = \"run.toml\")")
    base = dict(base)
    data: dict = {}
    if "config" in base:
        path = base.pop("config")
        if not isinstance(path, str):
            raise InputError(f"{source}: [base] config = {path!r}: expected the path of a run file")
        path = pathlib.Path(path) if pathlib.Path(path).is_absolute() else directory / path
        if not path.is_file():
            raise InputError(f"{source}: [base] config = {str(path)!r} does not exist")
        try:
            data = _absolute_paths(tomllib.loads(path.read_text()), path.parent)
        except tomllib.TOMLDecodeError as error:
            raise InputError(f"{path}: not valid TOML ({error})") from None
    _merge(data, _absolute_paths(base, directory))
    if "tissue" not in data:
        raise InputError(f"{source}: [base] has no [tissue]; give config = \"run.toml\" or the run tables inline")
    return data


def _value_list(key: str, values: Any, source: str, table: str) -> list:
    if not isinstance(values, list) or not values:
        raise InputError(f"{source}: [{table}] {key!r} = {values!r}: expected a non-empty list of values")
    return values


def expand(grid: dict[str, list], zipped: dict[str, list] | None = None,
           points: list[dict] | None = None) -> list[dict[str, Any]]:
    """The parameter sets of a study: the product of the grid axes (in the order given, the last
    varying fastest) with the zipped lists as one more axis, then the single extra points."""
    axes: list[list[dict]] = [[{key: v} for v in values] for key, values in grid.items()]
    if zipped:
        lengths = {key: len(values) for key, values in zipped.items()}
        if len(set(lengths.values())) > 1:
            raise InputError(f"[zip] lists must have one length, got {lengths}")
        n = next(iter(lengths.values()))
        axes.append([{key: values[i] for key, values in zipped.items()} for i in range(n)])
    combos = [dict(kv for part in combo for kv in part.items()) for combo in itertools.product(*axes)] if axes else []
    return combos + [dict(p) for p in (points or [])]


def _slug(text: str) -> str:
    text = str(text).strip().replace("%", "pct").replace("µ", "u").replace("°", "")
    text = re.sub(r"\s+", "", text)
    text = re.sub(r"[^A-Za-z0-9._+-]+", "-", text).strip("-.")
    return text or "x"


def _label(key: str, value: Any) -> str:
    if tuple(key.split(".")) in _PATH_KEYS:
        return _slug(pathlib.Path(str(value)).name)
    if isinstance(value, float):
        return _slug(f"{value:g}")
    return _slug(value)


def point_names(parameter_sets: list[dict[str, Any]]) -> list[str]:
    """Readable, filesystem-safe, unique folder names: ``moisture-24pct_red-0.8``.

    A key is shown by its last part unless two keys share it; values keep the user's spelling
    (``24%`` → ``24pct``; a mesh path by its file name). Names that still collide get ``-2``, ``-3``.
    """
    keys = list(dict.fromkeys(k for params in parameter_sets for k in params))
    short = {k: k.split(".")[1] for k in keys}
    clashes = {s for s in short.values() if list(short.values()).count(s) > 1}
    shown = {k: (k.replace(".", "-") if short[k] in clashes else short[k]) for k in keys}
    names, seen = [], {}
    for params in parameter_sets:
        name = "_".join(f"{_slug(shown[k])}-{_label(k, v)}" for k, v in params.items()) or "base"
        seen[name] = seen.get(name, 0) + 1
        names.append(name if seen[name] == 1 else f"{name}-{seen[name]}")
    return names


def study_from_dict(data: dict, directory: pathlib.Path = pathlib.Path("."), source: str = "study",
                    out: str | pathlib.Path | None = None, default_name: str = "study") -> Study:
    """Validate a parsed study file; every point becomes a RunConfig before anything runs."""
    directory = pathlib.Path(directory)
    unknown = sorted(set(data) - {"study", "base", "grid", "zip", "points"})
    if unknown:
        raise InputError(f"{source}: unknown table [{unknown[0]}]; a study has [study], [base], [grid], [zip], [[points]]")
    meta = data.get("study", {})
    if not isinstance(meta, dict):
        raise InputError(f"{source}: [study] must be a table")
    bad = sorted(set(meta) - {"name", "out", "strains", "baseline", "folding"})
    if bad:
        raise InputError(f"{source}: unknown key {bad[0]!r} in [study]; allowed: baseline, folding, name, out, strains")
    name = meta.get("name", default_name)
    if not isinstance(name, str) or not name.strip():
        raise InputError(f"{source}: [study] name = {name!r}: expected a non-empty string")
    strains = tuple(run_config.parse_strains(meta.get("strains", list(DEFAULT_STRAINS)), "[study] strains"))
    folding = meta.get("folding", {})
    if not isinstance(folding, dict):
        raise InputError(f"{source}: [study] folding must be a table")
    FoldingSettings.from_dict(folding)  # validate now, not after the runs
    if out is not None:
        out_dir = pathlib.Path(out)
    elif "out" in meta:
        out_dir = directory / str(meta["out"])
    else:
        out_dir = pathlib.Path("results") / _slug(re.sub(r"\s+", "_", name.strip()))
    baseline = directory / meta["baseline"] if "baseline" in meta else None
    base = _base_tables(data.get("base", {}), directory, source)
    grid = data.get("grid", {})
    zipped = data.get("zip", {})
    extra = data.get("points", [])
    if not isinstance(grid, dict) or not isinstance(zipped, dict):
        raise InputError(f"{source}: [grid] and [zip] must be tables of \"table.key\" = [values]")
    if not isinstance(extra, list) or not all(isinstance(p, dict) for p in extra):
        raise InputError(f"{source}: [[points]] must be an array of tables of \"table.key\" = value")
    for table, entries in (("grid", grid), ("zip", zipped)):
        for key, values in entries.items():
            _field_of(key)
            _value_list(key, values, source, table)
    for k, point in enumerate(extra):
        for key in point:
            _field_of(key)
    overlap = sorted(set(grid) & set(zipped))
    if overlap:
        raise InputError(f"{source}: {overlap[0]!r} is in both [grid] and [zip]")
    parameter_sets = expand(grid, zipped, extra)
    if not parameter_sets:
        parameter_sets = [{}]
    names = point_names(parameter_sets)
    keys = tuple(dict.fromkeys(k for params in parameter_sets for k in params))
    points = []
    for index, (params, point_name) in enumerate(zip(parameter_sets, names)):
        tables = copy.deepcopy(base)
        for key, value in params.items():
            table, field = key.split(".")
            section = tables.setdefault(table, {})
            if table == "tissue" and field in _TISSUE_SOURCES:
                # a new tissue source replaces the base's, with the keys that only it had
                for other in _TISSUE_SOURCES:
                    if other != field:
                        section.pop(other, None)
                if field == "mesh":
                    section.pop("mesh_size", None)
                if field != "image":
                    section.pop("pixel_size", None)
                if isinstance(value, str) and not pathlib.Path(value).is_absolute():
                    value = str((directory / value).resolve())
            if (table, field) in _EXCLUSIVE:
                other_table, other = _EXCLUSIVE[(table, field)]
                if f"{other_table}.{other}" not in params:  # both given: config_from_dict refuses it
                    tables.get(other_table, {}).pop(other, None)
            section[field] = value
        try:
            config = run_config.config_from_dict(tables, directory, f"{source} [{point_name}]")
        except InputError as error:
            raise InputError(f"{source}: point {index} ({point_name}) is not a valid run: {error}") from None
        points.append(StudyPoint(index, point_name, dict(params), config))
    return Study(name=name, out=out_dir, strains=strains, keys=keys, points=tuple(points), source=source,
                 baseline=baseline, folding=dict(folding))


def load_study(path: str | pathlib.Path, out: str | pathlib.Path | None = None) -> Study:
    """Read and validate a study file (module docstring); ``out`` overrides its study folder."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"study file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise InputError(f"{path}: not valid TOML ({error})") from None
    return study_from_dict(data, path.parent, str(path), out, default_name=path.stem)


# ---------------------------------------------------------------------------- run folders
def _normalised(config: RunConfig) -> dict:
    data = config.to_dict()
    for key in _TISSUE_SOURCES:
        if data["tissue"].get(key):
            data["tissue"][key] = str(pathlib.Path(data["tissue"][key]).resolve())
    return data


def check_folder_config(point: StudyPoint, folder: pathlib.Path) -> None:
    """Refuse to reuse a run folder that holds a run of another model (names the first key).

    Only the model's tables count (:data:`~dolfdens.protocols.config.MODEL_TABLES`): a run made
    with other [output] settings has the same results, only other fields and pictures beside them
    (as a resumed run may), and hours of computing are not thrown away for a frame count."""
    stored = run_folder.RunFolder(folder).config
    if not stored.is_file():
        return
    try:
        old = _normalised(run_config.load_config(stored))
    except InputError as error:
        raise InputError(f"run folder {str(folder)!r}: its config.toml no longer reads as a run ({error}); "
                         "remove the folder to run the point again") from None
    new = _normalised(point.config)
    for table in run_config.MODEL_TABLES:
        for key in new[table]:
            if old[table].get(key) != new[table][key]:
                raise InputError(f"run folder {str(folder)!r} holds a run with [{table}] {key} = "
                                 f"{old[table].get(key)!r}, the study now asks for {new[table][key]!r}: remove "
                                 "the folder or give the study another out folder")


def plan(study: Study, retry_aborted: bool = False) -> tuple[list[StudyPoint], list[StudyPoint], dict[str, str]]:
    """(pending points to run, points to skip, status of every point) from the run folders."""
    pending, skipped, statuses = [], [], {}
    for point in study.points:
        folder = study.folder(point)
        status, _ = run_folder.run_status(folder)
        statuses[point.name] = status
        if status != run_folder.PENDING:
            check_folder_config(point, folder)
        if status == run_folder.FINISHED or (status == run_folder.ABORTED and not retry_aborted):
            skipped.append(point)
        else:
            pending.append(point)
    return pending, skipped, statuses


def _write_failure(folder: pathlib.Path, point: StudyPoint, reason: str, details: str, wall: float, ranks: int) -> None:
    """The summary.json of a run that raised: status aborted, the message and the traceback."""
    folder.mkdir(parents=True, exist_ok=True)
    summary = {"status": run_folder.ABORTED, "reason": reason, "exception": details,
               "inputs": point.config.to_dict(), "wall_time_s": wall, "ranks": ranks, "steps": 0}
    run_folder.write_summary(run_folder.RunFolder(folder).summary, summary)


def execute_point(study: Study, point: StudyPoint, comm: MPI.Comm,
                  stop_after_outputs: int | None = None) -> tuple[str, str | None, float]:
    """Run (or resume) one point on ``comm``; returns (status, reason, wall time s). Never raises for
    a failure inside the run: it is recorded as aborted with the exception's message."""
    from dolfdens.protocols import runner

    folder = study.folder(point)
    started = _time.perf_counter()
    status, reason, details = run_folder.ABORTED, None, ""
    resume = run_folder.resumable(folder) and run_folder.run_status(folder)[0] == run_folder.INTERRUPTED
    if not resume and comm.rank == 0 and folder.is_dir():
        # a fresh start (a retried abort, a run killed before its first checkpoint)
        run_folder.discard_stopped_state(folder)
    comm.barrier()
    try:
        # two groups' progress lines interleave in one log: each says which point it is
        label = f"{point.config.protocol.name} {point.name}"
        if resume:
            result = runner.resume(folder, comm, stop_after_outputs, label)
        else:
            result = runner.run(point.config, folder, comm, stop_after_outputs, label)
        status, reason = result.status, result.summary.get("reason")
        failed = False
    except Exception as error:  # a bug or bad data inside one run must not stop the sweep
        failed = True
        reason = f"{type(error).__name__}: {error}".strip()
        details = traceback.format_exc()
    # every rank of the group took part in the run, so every rank arrives here: agree on the outcome
    reasons = comm.allgather(reason if failed else None)
    wall = _time.perf_counter() - started
    if any(r is not None for r in reasons):
        reason = next(r for r in reasons if r is not None)
        status = run_folder.ABORTED
        if comm.rank == 0:
            _write_failure(folder, point, f"exception in the run: {reason}", details, wall, comm.size)
    comm.barrier()
    return status, reason, wall


def _log_line(study: Study, text: str) -> None:
    study.out.mkdir(parents=True, exist_ok=True)
    with open(study.out / "sweep.log", "a") as handle:
        handle.write(f"{_time.strftime('%Y-%m-%d %H:%M:%S')}  {text}\n")


def write_plan(study: Study) -> None:
    """``study.json``: the points, their parameters and folders (rank 0)."""
    study.out.mkdir(parents=True, exist_ok=True)
    data = {"name": study.name, "source": study.source, "strains": list(study.strains), "keys": list(study.keys),
            "points": [{"index": p.index, "name": p.name, "parameters": p.parameters,
                        "values": {k: p.value(k) for k in p.parameters}} for p in study.points]}
    (study.out / "study.json").write_text(json.dumps(data, indent=1, default=str))


class PointQueue:
    """The pending points handed out one at a time to whichever group asks first: a counter on rank
    0 of ``comm`` that each group's rank 0 takes and increments in one MPI one-sided fetch-and-add,
    so that no rank has to stop and serve the others (rank 0 is running a point itself). A group
    whose runs are quick takes more of them; handed out in fixed turns, the small LW section's
    four corners left one group idle for an hour while the other ran its two longest points.
    Collective to make and to free."""

    def __init__(self, comm: MPI.Comm):
        self._window = MPI.Win.Allocate(8 if comm.rank == 0 else 0, 8, comm=comm)
        if comm.rank == 0:
            self._window.Lock(0)
            self._window.Put(np.zeros(1, dtype=np.int64), 0)
            self._window.Unlock(0)
        comm.Barrier()

    def take(self) -> int:
        """The next number, from 0 (each number is handed out once)."""
        taken = np.empty(1, dtype=np.int64)
        self._window.Lock(0)
        self._window.Fetch_and_op(np.ones(1, dtype=np.int64), taken, 0, 0, MPI.SUM)
        self._window.Unlock(0)
        return int(taken[0])

    def free(self) -> None:
        self._window.Free()


def run_sweep(study: Study, comm: MPI.Comm = MPI.COMM_WORLD, ranks_per_run: int = 1, retry_aborted: bool = False,
              figures: bool = True, stop_after_runs: int | None = None,
              stop_after_outputs: int | None = None, records: pathlib.Path | None = None) -> SweepResult:
    """Run the study's pending points on groups of ``ranks_per_run`` ranks of ``comm`` (collective).

    Parameters
    ----------
    study
        From :func:`load_study`.
    comm
        All the ranks of the sweep; its size must be a multiple of ``ranks_per_run``.
    ranks_per_run
        Ranks of each run's sub-communicator.
    retry_aborted
        Run again the points whose folders say aborted (otherwise they are kept as they are).
    figures
        Draw the study's figures after the table.
    stop_after_runs
        Each group stops after this many runs (an interruption on purpose; the sweep resumes).
    stop_after_outputs
        Each run stops after this many output steps, with a checkpoint (see ``runner.run``).
    records
        A published copy of the study (:func:`publish`): before planning, the runs it records are
        put back into the folders that hold nothing yet (:mod:`dolfdens.studies.records`), and each
        run that finishes or aborts is recorded there at once.
    """
    from dolfdens.protocols.runner import InterruptFlag

    if not isinstance(ranks_per_run, int) or ranks_per_run < 1:
        raise InputError(f"--ranks-per-run {ranks_per_run!r}: must be a whole number ≥ 1")
    if comm.size % ranks_per_run:
        raise InputError(f"{comm.size} MPI ranks cannot be split into runs of {ranks_per_run} ranks: the number of "
                         f"ranks must be a multiple of --ranks-per-run (e.g. mpirun -n {ranks_per_run * max(comm.size // ranks_per_run, 1)})")
    n_groups = comm.size // ranks_per_run
    color = comm.rank // ranks_per_run
    decided = None
    if comm.rank == 0:
        try:
            if records is not None:
                restored = study_records.restore_records(study, records)
                if restored:
                    _log_line(study, f"{len(restored)} runs put back from the records in {records}: "
                                     + ", ".join(restored))
            pending, skipped, statuses = plan(study, retry_aborted)
            write_plan(study)
            _log_line(study, f"sweep of {len(study.points)} runs on {comm.size} ranks ({n_groups} groups of "
                             f"{ranks_per_run}): {len(pending)} to run, {len(skipped)} kept")
            decided = ([p.index for p in pending], [p.index for p in skipped], statuses, None)
        except (InputError, OSError) as error:  # every rank must hear of it, or the others wait forever
            decided = ([], [], {}, error)
    pending_idx, skipped_idx, statuses, error = comm.bcast(decided, root=0)
    if error is not None:
        raise error
    kept = ", ".join(study.points[i].name for i in skipped_idx[:4]) + (", …" if len(skipped_idx) > 4 else "")
    logger.info(f"study {study.name}: {len(study.points)} runs, {len(skipped_idx)} kept from before"
                + (f" ({kept})" if kept else "") + f", {len(pending_idx)} to run on {n_groups} group(s) of "
                f"{ranks_per_run} rank(s) → {study.out}/")
    group = comm.Split(color, comm.rank)
    queue = PointQueue(comm)
    ran: list[str] = []
    interrupted = InterruptFlag()
    outcomes: dict[str, str] = {}
    try:
        for count in itertools.count():
            if stop_after_runs is not None and count >= stop_after_runs:
                break
            if group.allreduce(interrupted.raised, op=MPI.LOR):
                break
            taken = group.bcast(queue.take() if group.rank == 0 else None, root=0)
            if taken >= len(pending_idx):
                break
            point = study.points[pending_idx[taken]]
            if group.rank == 0:
                _log_line(study, f"group {color}: start {point.name}")
            status, reason, wall = execute_point(study, point, group, stop_after_outputs)
            outcomes[point.name] = status
            ran.append(point.name)
            if group.rank == 0:
                _log_line(study, f"group {color}: {point.name} {status} in {wall:.1f} s" + (f" — {reason}" if reason else ""))
                if records is not None:  # at once: a run finished is kept even if the sweep is lost later
                    study_records.save_record(study.folder(point), point.config,
                                              pathlib.Path(records) / study_records.RECORDS / point.name)
            logger.info(f"[group {color}] {point.name}: {status}" + (f" ({reason})" if reason and status != "finished" else ""))
            if status == run_folder.INTERRUPTED:
                break
        # the handlers stay until the results are written: a group done with its points waits here
        # for the others, and mpirun's SIGUSR1 (which stops the runs still going) must not kill it
        all_outcomes = comm.gather(outcomes if group.rank == 0 else {}, root=0)
        all_ran = comm.gather(ran if group.rank == 0 else [], root=0)
        queue.free()
        group.Free()
        if comm.rank == 0:
            for part in all_outcomes:
                statuses.update(part)
            ran = [name for part in all_ran for name in part]
        rows, table = write_results(study, comm, figures)
    finally:
        interrupted.restore()
    skipped = [study.points[i].name for i in skipped_idx]
    return SweepResult(study, statuses, ran if comm.rank == 0 else [], skipped, rows, table)


def write_results(study: Study, comm: MPI.Comm = MPI.COMM_WORLD,
                  figures: bool = True) -> tuple[list[dict] | None, pathlib.Path | None]:
    """``study.csv``, ``curves.csv`` and the figures from the run folders, on rank 0 of ``comm``
    (collective). The study's figures are drawn from the two tables as written
    (:func:`dolfdens.studies.figures.table_figures`), the collapse maps into the run folders.

    A failure on rank 0 is passed to every rank, so none waits for rank 0 forever.
    """
    rows, table, failure = None, None, None
    if comm.rank == 0:
        try:
            rows = study_table.collect(study)
            table = study_table.write_table(rows, study.out / study_table.STUDY_TABLE)
            study_table.write_table(study_table.curve_rows(rows), study.out / study_table.STUDY_CURVES)
            _log_line(study, f"{study_table.STUDY_TABLE} written: "
                      + ", ".join(f"{s} {n}" for s, n in study_table.status_counts(rows).items()))
            if figures:
                from dolfdens.studies import figures as study_figures

                for path in study_figures.table_figures(study) + study_figures.run_figures(study, rows):
                    logger.info(f"figure {path}")
        except Exception as error:  # noqa: BLE001 - re-raised on every rank below
            failure = (isinstance(error, InputError), f"{type(error).__name__}: {error}")
            logger.error(traceback.format_exc())
    failure = comm.bcast(failure, root=0)
    if failure is not None:
        raise (InputError if failure[0] else RuntimeError)(f"writing the study's results failed: {failure[1]}")
    return rows, table


def publish(study: Study, destination: str | pathlib.Path) -> list[pathlib.Path]:
    """Copy the study's tables (``study.csv``, ``curves.csv``) to ``destination`` and draw its
    figures there from the copies: the results without the run folders, e.g. to commit beside the
    documentation; and keep the record of every finished or aborted run in ``destination/runs/``
    (:mod:`dolfdens.studies.records`), from which a sweep can put the runs back. Returns the files
    written."""
    import shutil

    from dolfdens.studies import figures as study_figures

    destination = pathlib.Path(destination)
    destination.mkdir(parents=True, exist_ok=True)
    written = []
    for name in (study_table.STUDY_TABLE, study_table.STUDY_CURVES):
        source = study.out / name
        if not source.is_file():
            raise InputError(f"{source} is missing: run the sweep (or --table-only) before publishing its results")
        written.append(pathlib.Path(shutil.copyfile(source, destination / name)))
    written += study_records.save_records(study, destination)
    return written + study_figures.table_figures(study, destination)
