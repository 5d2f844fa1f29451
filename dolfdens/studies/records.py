"""A run's record in a published study: the small files of a finished (or aborted) run, kept beside
the study's tables so that the run need not be done again when its folder is lost (a purged scratch
disk, another machine), and put back into the study folder before a sweep plans its runs.

A record is ``DIR/runs/NAME/`` of a published study ``DIR`` (``dolfdens sweep --publish DIR``):
the run's ``config.toml``, ``summary.json``, ``history.csv`` and ``lumens.csv`` (and the geometry of a
mesh the run made itself), without its fields and checkpoints, and ``record.json``: the point's
configuration and the SHA-256 of the tissue files it ran on. The record's ``config.toml`` and
``summary.json`` name those files by paths relative to the record, not by the machine's absolute
paths, so a record committed in a repository reads the same in every clone. That is what the study's table and
its folding analytics read (:mod:`dolfdens.studies.study_table`), so a restored run counts as the
run itself there; its fields (pictures, snapshots, ``fields.xdmf``) are not kept.

A record is put back only for a point whose folder holds nothing yet (no summary, no checkpoint),
and only when it was made from the same model — every key of the model's tables (not [output],
which only chooses the fields and pictures written besides), the tissue files compared by
their content (so a record made in another checkout of the repository is taken, and one made on a
mesh since regenerated is not). The functions take the study's points and plain paths, and are
called on one rank.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib
import shutil
from typing import Any

from dolfdens.errors import InputError
from dolfdens.log import get_logger
from dolfdens.meshing.load import mesh_files
from dolfdens.outputs import run_folder
from dolfdens.protocols.config import MODEL_TABLES, RunConfig, load_config, to_toml

logger = get_logger("sweep")

#: The folder of a published study that holds its runs' records.
RECORDS = "runs"
#: What a record was made from (JSON): the configuration and the tissue files' SHA-256.
RECORD_ABOUT = "record.json"
#: The run folder's files a record keeps (those the run has).
RECORD_FILES = (run_folder.CONFIG, run_folder.SUMMARY, run_folder.HISTORY, run_folder.LUMENS)
#: Tissue keys that name files: compared by the files' content, not their path.
_TISSUE_FILES = ("mesh", "geometry", "image")


def tissue_files(config: RunConfig) -> list[pathlib.Path]:
    """The files the run's tissue is read from: a mesh's data file and its geometry (the
    ``.xdmf``'s ``.h5``, else the ``.msh``), a geometry file, or an image."""
    tissue = config.tissue
    if tissue.mesh is not None:
        files = mesh_files(tissue.mesh)
        data = files["h5"] if files["xdmf"].is_file() else files["msh"]
        return [data, files["geometry"]]
    return [pathlib.Path(p) for p in (tissue.geometry, tissue.image) if p is not None]


def tissue_sha256(config: RunConfig) -> str | None:
    """SHA-256 over the contents of :func:`tissue_files`, in order; None when one is missing."""
    digest = hashlib.sha256()
    for path in tissue_files(config):
        if not path.is_file():
            return None
        digest.update(path.read_bytes())
    return digest.hexdigest()


def comparable(config: RunConfig) -> dict[str, Any]:
    """The configuration as plain JSON data without the tissue's file paths (compared by content)."""
    data = json.loads(json.dumps(config.to_dict(), default=str))
    for key in _TISSUE_FILES:
        data["tissue"].pop(key, None)
    return data


def _made_with(files: run_folder.RunFolder, config: RunConfig) -> RunConfig:
    """``config`` with the [output] table the run in ``files`` was made with (a study keeps a run
    made under other output settings), as its own config.toml says."""
    try:
        own = load_config(files.config)
    except (OSError, InputError):
        return config
    return dataclasses.replace(config, output=own.output)


def _recorded_output(record: pathlib.Path, config: RunConfig) -> RunConfig:
    """``config`` with the [output] table its record says the run was made with (a record made
    under other output settings is put back as what it was, and published again unchanged)."""
    try:
        recorded = json.loads((record / RECORD_ABOUT).read_text())["configuration"]["output"]
        fields = {f.name for f in dataclasses.fields(config.output)}
        output = dataclasses.replace(config.output, **{key: tuple(value) if isinstance(value, list) else value
                                                        for key, value in recorded.items() if key in fields})
    except (OSError, ValueError, KeyError, TypeError):
        return config
    return dataclasses.replace(config, output=output)


def save_record(folder: str | pathlib.Path, config: RunConfig, destination: str | pathlib.Path) -> list[pathlib.Path]:
    """Copy the record of the run in ``folder`` (made from ``config``) to ``destination``.

    Returns the files written; nothing for a run that has not finished or aborted (an interrupted
    run is resumed from its own folder, which a record cannot replace)."""
    folder, destination = pathlib.Path(folder), pathlib.Path(destination)
    status, _ = run_folder.run_status(folder)
    if status not in (run_folder.FINISHED, run_folder.ABORTED):
        return []
    shutil.rmtree(destination, ignore_errors=True)
    destination.mkdir(parents=True)
    files = run_folder.RunFolder(folder)
    made_with = _made_with(files, config)
    written = [pathlib.Path(shutil.copyfile(folder / name, destination / name))
               for name in RECORD_FILES if name not in (run_folder.CONFIG, run_folder.SUMMARY)
               and (folder / name).is_file()]
    # the record names files by paths relative to itself, not by this machine's absolute paths
    files_config = destination / run_folder.CONFIG
    files_config.write_text(to_toml(made_with, relative_to=destination))
    written.append(files_config)
    summary = run_folder.read_summary(files.summary)
    if summary is not None:
        run_folder.write_summary(destination / run_folder.SUMMARY, _portable_summary(summary, folder, destination))
        written.append(destination / run_folder.SUMMARY)
    made_mesh = mesh_files(files.mesh_stem)["geometry"]
    if made_mesh.is_file():  # a run from a geometry or an image meshed it in its folder
        target = destination / made_mesh.relative_to(folder)
        target.parent.mkdir(parents=True, exist_ok=True)
        written.append(pathlib.Path(shutil.copyfile(made_mesh, target)))
    about = {"status": status, "configuration": comparable(made_with), "tissue_sha256": tissue_sha256(config)}
    (destination / RECORD_ABOUT).write_text(json.dumps(about, indent=1))
    return written + [destination / RECORD_ABOUT]


def _portable_summary(summary: dict, folder: pathlib.Path, destination: pathlib.Path) -> dict:
    """The run's ``summary.json`` as its record keeps it: every tissue file it names by its path
    relative to the record (a file inside the run folder by its path within it, as the record
    holds it too), and without where a restored run was put back from."""
    def portable(path: str) -> str:
        path = pathlib.Path(path).resolve()
        if path.is_relative_to(folder.resolve()):
            return path.relative_to(folder.resolve()).as_posix()
        return run_folder.path_from(destination, path)

    summary = json.loads(json.dumps(summary))
    summary.pop("restored_from", None)
    mesh = summary.get("mesh")
    if isinstance(mesh, dict) and mesh.get("path"):
        mesh["path"] = mesh["path_from_run"] = portable(mesh["path"])
    inputs = summary.get("inputs")
    tissue = inputs.get("tissue", {}) if isinstance(inputs, dict) else {}
    for key in _TISSUE_FILES:
        if isinstance(tissue.get(key), str) and pathlib.Path(tissue[key]).is_absolute():
            tissue[key] = portable(tissue[key])
    return summary


def record_mismatch(record: str | pathlib.Path, config: RunConfig) -> str | None:
    """Why the record in ``record`` is not a run of ``config`` (None when it is)."""
    record = pathlib.Path(record)
    try:
        about = json.loads((record / RECORD_ABOUT).read_text())
    except (OSError, ValueError):
        return f"{record / RECORD_ABOUT} is missing or unreadable"
    if about.get("status") not in (run_folder.FINISHED, run_folder.ABORTED):
        return f"it records a run that is {about.get('status')!r}"
    wanted = comparable(config)
    stored = about.get("configuration", {})
    for table in MODEL_TABLES:  # [output] only chooses what else the run wrote
        for key in wanted[table]:
            if stored.get(table, {}).get(key) != wanted[table][key]:
                return (f"it was made with [{table}] {key} = {stored.get(table, {}).get(key)!r}, "
                        f"the study now asks for {wanted[table][key]!r}")
    sha = tissue_sha256(config)
    if sha is None or sha != about.get("tissue_sha256"):
        return "it was made on other tissue files (their SHA-256 differs)"
    return None


def restorable(record: str | pathlib.Path, config: RunConfig, folder: str | pathlib.Path, warn: bool = False) -> bool:
    """Whether :func:`restore_record` would put ``record`` back as ``folder``: the folder holds
    nothing yet and the record is a run of ``config`` (with ``warn``, say why not when it is not)."""
    record, folder = pathlib.Path(record), pathlib.Path(folder)
    if not (record / run_folder.SUMMARY).is_file() or run_folder.run_status(folder)[0] != run_folder.PENDING:
        return False
    why = record_mismatch(record, config)
    if why is not None and warn:
        logger.warning(f"{record}: not put back as {folder}: {why}")
    return why is None


def restore_record(record: str | pathlib.Path, config: RunConfig, folder: str | pathlib.Path) -> bool:
    """Put the record in ``record`` back as the run folder ``folder`` of ``config``, if it holds a
    run of that configuration and the folder holds nothing yet. Returns whether it did.

    The folder gets the record's tables, a ``config.toml`` of ``config`` (this checkout's paths), and
    a ``summary.json`` whose mesh path is this checkout's, so that the run's tissue is found again."""
    record, folder = pathlib.Path(record), pathlib.Path(folder)
    if not restorable(record, config, folder, warn=True):
        return False
    folder.mkdir(parents=True, exist_ok=True)
    for name in RECORD_FILES:
        if name != run_folder.CONFIG and (record / name).is_file():
            shutil.copyfile(record / name, folder / name)
    files = run_folder.RunFolder(folder)
    made = mesh_files(record / run_folder.MESH_STEM)["geometry"]
    if made.is_file():
        files.mesh_stem.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(made, mesh_files(files.mesh_stem)["geometry"])
        mesh_path = files.mesh_stem
    else:
        mesh_path = pathlib.Path(config.tissue.mesh).resolve()
    files.config.write_text(to_toml(_recorded_output(record, config)))
    summary = run_folder.read_summary(files.summary) or {}
    summary.setdefault("mesh", {}).update(path=str(mesh_path), path_from_run=run_folder.path_from(folder, mesh_path))
    summary["restored_from"] = str(record.resolve())
    run_folder.write_summary(files.summary, summary)
    return True


def save_records(study, destination: str | pathlib.Path) -> list[pathlib.Path]:
    """:func:`save_record` of every finished or aborted point of ``study`` into ``destination/runs/``."""
    written = []
    for point in study.points:
        written += save_record(study.folder(point), point.config, pathlib.Path(destination) / RECORDS / point.name)
    return written


def restore_records(study, source: str | pathlib.Path) -> list[str]:
    """:func:`restore_record` for every point of ``study`` from ``source/runs/``; the names put back."""
    records = pathlib.Path(source) / RECORDS
    if not records.is_dir():
        return []
    return [point.name for point in study.points
            if restore_record(records / point.name, point.config, study.folder(point))]
