"""The run folder's files (dolfdens.outputs.run_folder): the tables are written as the csv module
writes them and read back as written; the summary and the status of a folder."""
from __future__ import annotations

import json

import numpy as np
import pytest

from dolfdens.errors import InputError
from dolfdens.outputs import run_folder
from dolfdens.outputs.run_folder import RunFolder


def test_history_rows_round_trip_with_a_column_that_appears_later(tmp_path):
    rows = [{"step": 0, "time_s": 0.0, "strain": 0.0},
            {"step": 40, "time_s": 0.125, "strain": 0.1 + 0.2, "temperature_C": 3.5}]
    path = tmp_path / run_folder.HISTORY
    run_folder.write_history(path, rows)
    assert path.read_bytes() == b"step,time_s,strain,temperature_C\r\n0,0.0,0.0,\r\n40,0.125,0.30000000000000004,3.5\r\n"
    back = run_folder.read_history_rows(path)
    assert back == rows and isinstance(back[1]["step"], int)
    assert run_folder.read_history_rows(path, last_step=39) == rows[:1]
    columns = run_folder.read_history(path)
    assert list(columns) == ["step", "time_s", "strain", "temperature_C"]
    assert np.isnan(columns["temperature_C"][0]) and columns["temperature_C"][1] == 3.5
    assert run_folder.run_history(tmp_path)["strain"][1] == 0.1 + 0.2
    assert run_folder.run_history(tmp_path / "elsewhere") == {}


def test_lumens_table_round_trip_and_a_foreign_column_refused(tmp_path):
    path = tmp_path / run_folder.LUMENS
    run_folder.write_lumens(path, [7, 3], [[0.0, 0.0, 10.0, 20.0], [0.5, 0.25, 9.0, 5.5]])
    assert path.read_text().splitlines()[0] == "time_s,strain,lumen_7_area_um2,lumen_3_area_um2"
    time, strain, areas, ids = run_folder.read_lumens(path)
    assert time.tolist() == [0.0, 0.5] and strain.tolist() == [0.0, 0.25]
    assert areas.tolist() == [[10.0, 20.0], [9.0, 5.5]] and ids.tolist() == [7, 3]
    path.write_text("time_s,strain,area\n0,0,1\n")
    with pytest.raises(InputError, match="not lumen_<id>_area_um2"):
        run_folder.read_lumens(path)


def test_summary_values_json_has_no_type_for(tmp_path):
    path = RunFolder(tmp_path).summary
    run_folder.write_summary(path, {"status": "finished", "steps": np.int64(3), "peak": np.float32(0.5),
                                    "where": tmp_path})
    assert path.read_text().startswith('{\n "status": "finished",\n "steps": 3.0,')
    assert run_folder.read_summary(path) == {"status": "finished", "steps": 3.0, "peak": 0.5, "where": str(tmp_path)}
    path.write_text("{not json")
    assert run_folder.read_summary(path) is None
    assert run_folder.read_summary(tmp_path / "none.json") is None


def test_status_of_a_run_folder(tmp_path):
    folder = RunFolder(tmp_path / "run")
    assert run_folder.run_status(folder.path) == (run_folder.PENDING, None)
    folder.checkpoint.mkdir(parents=True)
    run_folder.write_checkpoint_state(folder.path, {"output_index": 4, "last_after_ramp": None})
    assert run_folder.read_checkpoint_state(folder.path) == {"output_index": 4, "last_after_ramp": None}
    assert run_folder.resumable(folder.path)
    assert run_folder.run_status(folder.path)[0] == run_folder.INTERRUPTED
    run_folder.write_summary(folder.summary, {"status": "aborted", "reason": "inverted element"})
    assert run_folder.run_status(folder.path) == (run_folder.ABORTED, "inverted element")
    folder.checkpoint_failed.mkdir()
    run_folder.write_history(folder.history, [{"step": 0}])
    run_folder.discard_stopped_state(folder.path)
    assert not folder.summary.exists() and not folder.checkpoint.exists() and not folder.checkpoint_failed.exists()
    assert folder.history.is_file() and run_folder.run_status(folder.path) == (run_folder.PENDING, None)


def test_run_folders_found_under_a_study_folder(tmp_path):
    for name in ("b", "a", "c"):
        (tmp_path / name).mkdir()
    for name in ("b", "a"):
        (tmp_path / name / run_folder.HISTORY).write_text("step\n")
    assert run_folder.find_runs(tmp_path) == [tmp_path / "a", tmp_path / "b"]
    assert run_folder.find_runs(tmp_path / "a") == [tmp_path / "a"]
    assert json.loads(json.dumps(run_folder.STATUSES)) == ["finished", "aborted", "interrupted", "pending"]
