"""Which tissue a run folder used, found from its summary — also after the folder moved."""
from __future__ import annotations

import json
import shutil

import pytest

from dolfdens.outputs import run_folder
from dolfdens.studies import runs


def _checkout(root):
    """A checkout with a mesh geometry and a run folder whose summary names it both ways."""
    (root / "meshes").mkdir(parents=True)
    (root / "meshes" / "ew.geometry.json").write_text(json.dumps({"provenance": {"tissue": "EW"}}))
    folder = root / "results" / "study" / "point"
    folder.mkdir(parents=True)
    stem = root / "meshes" / "ew"
    run_folder.write_summary(folder / "summary.json", {"mesh": {
        "path": str(stem), "path_from_run": run_folder.path_from(folder, stem)}})
    return folder


def test_the_mesh_path_from_the_run_folder_is_relative():
    assert run_folder.path_from("/a/results/study/point", "/a/meshes/ew") == "../../../meshes/ew"


def test_a_run_folder_moved_with_its_checkout_finds_its_tissue(tmp_path):
    folder = _checkout(tmp_path / "queue")
    assert runs.run_geometry_path(folder) == tmp_path / "queue" / "meshes" / "ew.geometry.json"
    shutil.move(tmp_path / "queue", tmp_path / "main")  # the absolute path is gone
    moved = tmp_path / "main" / "results" / "study" / "point"
    assert runs.run_geometry_path(moved).resolve() == (tmp_path / "main" / "meshes" / "ew.geometry.json").resolve()
    assert runs.run_tissue(moved) == "EW"


def test_a_summary_with_only_the_absolute_path_names_what_is_missing(tmp_path):
    folder = _checkout(tmp_path / "queue")
    summary = run_folder.read_summary(folder / "summary.json")
    del summary["mesh"]["path_from_run"]
    run_folder.write_summary(folder / "summary.json", summary)
    shutil.move(tmp_path / "queue", tmp_path / "main")
    with pytest.raises(FileNotFoundError, match="queue/meshes/ew.geometry.json"):
        runs.run_geometry_path(tmp_path / "main" / "results" / "study" / "point")
    assert runs.run_tissue(tmp_path / "main" / "results" / "study" / "point") == "?"
