"""Parameter sweeps (dolfdens.studies.sweep, dolfdens sweep): study files, grid expansion and checks,
run folders, resume without redoing finished runs, aborted runs recorded without stopping the sweep,
and MPI sub-communicators giving the same per-run results as the runs done one by one.

The runs are tiny (a 2 × 2-cell EW section to 1–2 % strain in 0.05–0.1 s), a few seconds each."""
from __future__ import annotations

import csv
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens.errors import InputError
from dolfdens.protocols import runner
from dolfdens.protocols import config as run_config
from dolfdens.protocols.config import MODEL_TABLES
from dolfdens.studies import runs, sweep
from dolfdens.studies.study_table import read_table

from tests.paths import REPO
from tests.mpirun_util import child_mpirun_env
from tests.studies.conftest import base_tables


def history(folder):
    with open(pathlib.Path(folder) / "history.csv") as handle:
        return [{k: float(v) for k, v in row.items() if v != ""} for row in csv.DictReader(handle)]


# ---------------------------------------------------------------------------- study files (no runs)
def test_grid_product_zip_points_and_folder_names(tiny_mesh, tmp_path):
    data = {"study": {"name": "demo study", "strains": [0.01]}, "base": base_tables(tiny_mesh),
            "grid": {"material.moisture": ["0%", "24%"], "material.red": [0.2, 1]},
            "zip": {"protocol.strain": [0.01, 0.02], "numerics.step_time": ["0.05 s", "0.1 s"]},
            "points": [{"material.moisture": 0.3}]}
    study = sweep.study_from_dict(data, tmp_path, "test")
    assert len(study.points) == 2 * 2 * 2 + 1
    first = study.points[0]
    assert first.name == "moisture-0pct_red-0.2_strain-0.01_step_time-0.05s"
    assert first.config.material.moisture == 0.0 and first.config.numerics.step_time_s == 0.05
    assert study.points[3].parameters == {"material.moisture": "0%", "material.red": 1, "protocol.strain": 0.02,
                                          "numerics.step_time": "0.1 s"}
    assert study.points[-1].name == "moisture-0.3" and study.points[-1].config.material.red == 1.0  # the base's
    assert len({p.name for p in study.points}) == len(study.points)
    assert study.out == pathlib.Path("results") / "demo_study" and study.strains == (0.01,)
    assert study.points[4].value("material.moisture") == pytest.approx(0.24)


def test_base_from_a_run_file_with_overrides_and_paths_relative_to_their_files(tiny_mesh, tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "base.toml").write_text(f'[tissue]\nmesh = "{os.path.relpath(tiny_mesh, runs)}"\n'
                                    '[material]\nmoisture = "12%"\n[numerics]\noutputs = 7\n')
    studies = tmp_path / "studies"
    studies.mkdir()
    (studies / "s.toml").write_text('[study]\nout = "out"\n[base]\nconfig = "../runs/base.toml"\n'
                                    '[base.numerics]\noutputs = 5\n'
                                    f'[grid]\n"tissue.mesh" = ["{os.path.relpath(tiny_mesh, studies)}"]\n'
                                    '"material.red" = [0.5]\n')
    study = sweep.load_study(studies / "s.toml")
    config = study.points[0].config
    assert config.tissue.mesh.resolve() == pathlib.Path(tiny_mesh).resolve()
    assert config.numerics.outputs == 5 and config.material.moisture == pytest.approx(0.12)
    assert study.out == studies / "out" and study.points[0].name == "mesh-ew_tiny_red-0.5"
    assert study.name == "s"


@pytest.mark.parametrize("change, message", [
    ({"grid": {"material.moist": [0.1]}}, "has no key 'moist'"),
    ({"grid": {"materials.moisture": [0.1]}}, "unknown table \\[materials\\]"),
    ({"grid": {"moisture": [0.1]}}, "table.key"),
    ({"grid": {"material.moisture": ["12%", "45%"]}}, "point 1 \\(moisture-45pct\\).*outside the model's range"),
    ({"grid": {"material.red": 0.5}}, "non-empty list"),
    ({"zip": {"material.red": [0.5, 1.0], "material.moisture": [0.1]}}, "one length"),
    ({"study": {"strains": [0.3, 1.5]}}, "strains\\[1\\]"),
    ({"study": {"folding": {"threshold": 2}}}, "threshold"),
    ({"study": {"colour": "red"}}, "unknown key 'colour' in \\[study\\]"),
    ({"extra": {}}, "unknown table \\[extra\\]"),
])
def test_study_files_are_refused_naming_the_key(tiny_mesh, tmp_path, change, message):
    data = {"base": base_tables(tiny_mesh)}
    data.update(change)
    with pytest.raises(InputError, match=message):
        sweep.study_from_dict(data, tmp_path, "study.toml")


STUDY_FILES = [
    ("p1_moisture_red", 30, "P1"), ("p2_frequency_amplitude", 16, "P2"), ("p3_tissues", 3, "P3"),
    ("p1_ew_small", 6, "P1"), ("p1_tissues_small", 3, "P1"), ("step_time_auto_small", 3, "P1"), ("step_time_auto", 6, "P1"), ("step_time_periods_small", 4, "P1"),
    ("step_time_damping_small", 4, "P1"),
    ("laws_small", 6, "P1"),
    ("p1_corners_ew_small", 4, "P1"), ("p1_corners_tw_small", 4, "P1"), ("p1_corners_lw_small", 4, "P1"),
    ("p2_map_small", 10, "P2"), ("p2_corners_ew", 5, "P2"), ("p1_moisture_red_small", 12, "P1"),
    ("p1_corners_ew", 4, "P1"), ("p1_tissues", 6, "P1"), ("p1_scatter_small", 3, "P1")]


def test_every_study_file_is_checked():
    """Each study file in demos/studies is one of those the next test parses and validates."""
    shipped = {path.stem for path in (REPO / "demos" / "studies").glob("*.toml")}
    assert shipped == {name for name, _, _ in STUDY_FILES}


@pytest.mark.parametrize("name, runs, protocol", STUDY_FILES)
def test_the_study_files_of_the_spec_table_are_valid(name, runs, protocol):
    """demos/studies: docs/theory.md §6 table (ω and red of P1, ω 24 %/red 0.8 and the (freq, amp) grid of P2,
    ω 30 %/red 0.2 and each tissue with its own end temperature in P3)."""
    study = sweep.load_study(REPO / "demos" / "studies" / f"{name}.toml")
    assert len(study.points) == runs and study.protocol == protocol
    configs = [p.config for p in study.points]
    if name == "p1_moisture_red":
        assert sorted({c.material.moisture for c in configs}) == pytest.approx([0, 0.06, 0.12, 0.18, 0.24, 0.30])
        assert sorted({c.material.red for c in configs}) == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])
    if name == "p2_frequency_amplitude":
        assert {(c.material.moisture, c.material.red) for c in configs} == {(0.24, 0.8)}
        assert sorted({c.protocol.frequency_hz for c in configs}) == [0, 3, 6, 9]
        assert sorted({c.protocol.amplitude_um for c in configs}) == [0, 3, 6, 9]
    if name == "p2_map_small":  # 9 vibrated points and one P1 run, all to 30 %, on ew_small
        assert {(c.material.moisture, c.material.red, c.protocol.strain, c.tissue.mesh.name) for c in configs} == {
            (0.24, 0.8, 0.3, "ew_small")}
        assert sorted((c.protocol.frequency_hz, c.protocol.amplitude_um) for c in configs) == [
            (0, 0)] + [(f, a) for f in (3, 6, 9) for a in (3, 6, 9)]
    if name == "p2_corners_ew":  # the small map's four vibrated corners and its P1 run, on ew
        assert {(c.material.moisture, c.material.red, c.protocol.strain, c.tissue.mesh.name) for c in configs} == {
            (0.24, 0.8, 0.3, "ew")}
        assert sorted((c.protocol.frequency_hz, c.protocol.amplitude_um) for c in configs) == [
            (0, 0)] + [(f, a) for f in (3, 9) for a in (3, 9)]
    if name == "p1_moisture_red_small":
        assert {(c.material.moisture, c.material.red, c.tissue.mesh.name) for c in configs} == {
            (m, r, "ew_small") for m in (0.0, 0.12, 0.24, 0.30) for r in (0.2, 0.6, 1.0)}
    if name == "p1_corners_ew":
        assert {(c.material.moisture, c.material.red, c.tissue.mesh.name) for c in configs} == {
            (m, r, "ew") for m in (0.0, 0.3) for r in (0.2, 1.0)}
    if name == "p1_tissues":
        assert {(c.tissue.mesh.name, c.material.moisture, c.material.red) for c in configs} == {
            (t, m, 1.0) for t in ("ew", "tw", "lw") for m in (0.12, 0.24)}
        assert {c.numerics.step_time_s for c in configs} == {3.0}  # the demos' numerics
    if name.startswith("p1_corners_") and name.endswith("_small"):
        tissue = name.split("_")[2]
        assert {(c.material.moisture, c.material.red, c.tissue.mesh.name) for c in configs} == {
            (m, r, f"{tissue}_small") for m in (0.0, 0.3) for r in (0.2, 1.0)}
    if name.startswith("step_time_auto"):
        from dolfdens.protocols.config import AUTO

        suffix = "_small" if name.endswith("_small") else ""
        # the study-size sections also at the demos' 3 s, the P1 tissue study's runs at 12 %
        step_times = [AUTO] if suffix else [AUTO, 3.0]
        assert sorted((str(c.numerics.step_time_s), c.tissue.mesh.name) for c in configs) == sorted(
            (str(step), f"{t}{suffix}") for step in step_times for t in ("ew", "tw", "lw"))
        if not suffix:
            tissues = {p.config.tissue.mesh.name: p.config for p in sweep.load_study(
                REPO / "demos" / "studies" / "p1_tissues.toml").points if p.config.material.moisture == 0.12}
            for c in configs:
                if c.numerics.step_time_s == 3.0:
                    same = tissues[c.tissue.mesh.name]
                    assert all(getattr(c, t) == getattr(same, t) for t in MODEL_TABLES)
    if name == "step_time_periods_small":  # one section, the P1 demo's model but for the step time
        from dolfdens.protocols.config import AUTO

        assert [c.numerics.step_time_s for c in configs] == ["12 periods", "6 periods", AUTO, "1.5 periods"]
        assert {(c.tissue.mesh.name, c.material.moisture, c.material.red) for c in configs} == {("ew_small", 0.12, 1.0)}
    if name == "step_time_damping_small":  # with and without the demos' mass damping, at two step times
        assert sorted((c.numerics.step_time_s, c.numerics.mass_damping_per_s) for c in configs) == sorted(
            (step, damping) for step in ("6 periods", "12 periods") for damping in (0.0, 5.0))
        assert {(c.tissue.mesh.name, c.material.moisture, c.material.red) for c in configs} == {("ew_small", 0.12, 1.0)}
    if name == "laws_small":  # the two wall laws on each small section, the demos' material
        assert sorted((c.material.law, c.tissue.mesh.name) for c in configs) == sorted(
            (law, f"{t}_small") for law in ("svk", "hencky") for t in ("ew", "tw", "lw"))
        assert {(c.material.moisture, c.material.red, c.numerics.step_time_s) for c in configs} == {(0.12, 1.0, 3.0)}
    if name == "p3_tissues":
        assert {(c.material.moisture, c.material.red) for c in configs} == {(0.30, 0.2)}
        assert [(c.tissue.mesh.name, c.protocol.temperature_end_c) for c in configs] == [
            ("ew", 15.0), ("tw", 35.0), ("lw", 85.0)]


def test_world_size_must_be_a_multiple_of_ranks_per_run(tiny_mesh, tmp_path):
    study = sweep.study_from_dict({"base": base_tables(tiny_mesh)}, tmp_path, "s", out=tmp_path / "o")
    with pytest.raises(InputError, match="multiple of --ranks-per-run"):
        sweep.run_sweep(study, MPI.COMM_SELF, ranks_per_run=2)


# ---------------------------------------------------------------------------- serial sweeps
def failing_study(tiny_mesh, tmp_path):
    """Two good points, one that blows up (a fixed increment 6× the stable one, which replaces the base's
    target increment: NaN within 20 steps) and one whose run raises (a mesh file without its geometry)."""
    broken = tmp_path / "broken"
    broken.with_suffix(".msh").write_text("not a mesh\n")
    data = {"study": {"strains": [0.01, 0.015]}, "base": base_tables(tiny_mesh),
            "grid": {"material.red": [0.5, 1.0]},
            "points": [{"numerics.time_increment": "3e-4 s"}, {"tissue.mesh": str(broken)}]}
    return sweep.study_from_dict(data, tmp_path, "failing", out=tmp_path / "study")


def test_sweep_resumes_skips_finished_and_records_aborted_runs(tiny_mesh, tmp_path):
    study = failing_study(tiny_mesh, tmp_path)
    names = [p.name for p in study.points]
    assert names == ["red-0.5", "red-1", "time_increment-3e-4s", "mesh-broken"]
    # interrupted: the first run stops after 4 outputs (with a checkpoint), the group stops there
    first = sweep.run_sweep(study, MPI.COMM_SELF, stop_after_outputs=4, figures=False)
    assert first.ran == ["red-0.5"] and first.statuses["red-0.5"] == "interrupted"
    rows = {r["name"]: r for r in first.rows}
    assert rows["red-0.5"]["status"] == "interrupted" and rows["red-1"]["status"] == "pending"
    # the rest: the interrupted run resumes from its checkpoint, the others run; failures do not stop it
    second = sweep.run_sweep(study, MPI.COMM_SELF, figures=False)
    assert second.ran == names and second.skipped == []
    rows = {r["name"]: r for r in second.rows}
    assert rows["red-0.5"]["status"] == rows["red-1"]["status"] == "finished"
    assert rows["time_increment-3e-4s"]["status"] == "aborted" and "NaN" in rows["time_increment-3e-4s"]["reason"]
    assert rows["mesh-broken"]["status"] == "aborted"
    assert "exception in the run: FileNotFoundError" in rows["mesh-broken"]["reason"]
    # the resumed run has exactly the history of the same run done in one go
    reference = runner.run(study.points[0].config, tmp_path / "reference", MPI.COMM_SELF)
    resumed = history(study.folder(study.points[0]))
    assert len(resumed) == len(reference.history) == 11
    for a, b in zip(reference.history, resumed):
        for key in ("time_s", "strain", "stress_MPa", "porosity", "work_pJ"):
            assert a[key] == pytest.approx(b[key], rel=1e-12, abs=0), key
    # study.csv: parameters, status, metrics
    table = {r["name"]: r for r in read_table(study.out / "study.csv")}
    assert set(table) == set(names)
    assert table["red-1"]["material.red"] == 1.0 and table["red-1"]["status"] == "finished"
    work = np.interp(0.015, [r["strain"] for r in reference.history], [r["work_pJ"] for r in reference.history])
    assert table["red-0.5"]["work_pJ@0.015"] == pytest.approx(work, rel=1e-9)
    assert table["red-0.5"]["final_porosity"] == pytest.approx(reference.history[-1]["porosity"], rel=1e-9)
    # how each run was made, from its summary: the step time, KE/IE after the ramp, retries, added mass
    summary = json.loads((study.folder(study.points[1]) / "summary.json").read_text())
    row = table["red-1"]
    assert row["step_time_s"] == summary["step_time"]["step_time_s"] == summary["time_s"]
    assert np.isnan(row["lowest_period_s"])  # a step time given in seconds
    assert row["kinetic_to_internal_mean"] == summary["kinetic_to_internal_after_ramp"]["time_average"] > 0
    assert row["kinetic_to_internal_peak"] == summary["kinetic_to_internal_after_ramp"]["peak"]
    assert row["kinetic_to_internal_peak"] >= row["kinetic_to_internal_mean"]
    assert row["retries"] == summary["retries"]["count"] == 0
    assert row["added_mass_fraction"] == summary["mass"]["variable_added_fraction"]
    assert np.isnan(table["mesh-broken"]["kinetic_to_internal_mean"])
    assert not (study.folder(study.points[3]) / "history.csv").exists()
    assert np.isnan(table["mesh-broken"]["work_pJ@0.01"])  # an empty cell: the run never started
    # a third start runs nothing: finished are skipped, aborted kept …
    mtime = (study.folder(study.points[1]) / "history.csv").stat().st_mtime_ns
    third = sweep.run_sweep(study, MPI.COMM_SELF, figures=False)
    assert third.ran == [] and len(third.skipped) == 4
    assert (study.folder(study.points[1]) / "history.csv").stat().st_mtime_ns == mtime
    # … unless asked to retry them
    fourth = sweep.run_sweep(study, MPI.COMM_SELF, retry_aborted=True, figures=False)
    assert fourth.ran == ["time_increment-3e-4s", "mesh-broken"]


def test_a_published_study_puts_back_the_runs_its_folder_lost(tiny_mesh, tmp_path):
    """The records of a published study (dolfdens.studies.records) stand in for lost run folders:
    the sweep started again redoes nothing and writes the same table; a record of another
    configuration or of other tissue files is not taken."""
    from dolfdens.studies import records

    mesh = tmp_path / "mesh" / tiny_mesh.name  # a copy, to change its files below
    mesh.parent.mkdir()
    for path in tiny_mesh.parent.glob(tiny_mesh.name + ".*"):
        shutil.copyfile(path, mesh.parent / path.name)
    data = {"study": {"strains": [0.01]}, "base": base_tables(mesh, strain=0.01, step_time="0.05 s"),
            "grid": {"material.red": [0.5, 1.0]}}
    study = sweep.study_from_dict(data, tmp_path, "s", out=tmp_path / "study")
    published = tmp_path / "published"
    first = sweep.run_sweep(study, MPI.COMM_SELF, figures=False, records=published)
    assert first.ran == ["red-0.5", "red-1"]
    # each run was recorded as it ended, without its fields and checkpoints
    for name in first.ran:
        kept = {p.name for p in (published / records.RECORDS / name).iterdir()}
        assert kept == {"config.toml", "summary.json", "history.csv", "lumens.csv", "record.json"}
    # a record names the tissue by paths relative to itself, so it reads the same where the
    # published folder and the mesh move together (another clone of a repository)
    geometry = mesh.with_name(mesh.name + ".geometry.json")
    for name in first.ran:
        record = published / records.RECORDS / name
        for kept_file in ("config.toml", "summary.json"):
            assert str(tmp_path) not in (record / kept_file).read_text(), kept_file
        assert run_config.load_config(record / "config.toml").tissue.mesh.resolve() == mesh.resolve()
        assert runs.run_geometry_path(record).resolve() == geometry.resolve()
    moved = tmp_path / "elsewhere"
    shutil.copytree(published, moved / "published")
    shutil.copytree(mesh.parent, moved / "mesh")
    assert runs.run_geometry_path(moved / "published" / records.RECORDS / "red-1").resolve() == (
        moved / "mesh" / geometry.name).resolve()
    shutil.rmtree(moved)
    before = read_table(study.out / "study.csv")
    shutil.rmtree(study.out)  # the study folder is lost
    second = sweep.run_sweep(study, MPI.COMM_SELF, figures=False, records=published)
    assert second.ran == [] and second.skipped == ["red-0.5", "red-1"]
    after = read_table(study.out / "study.csv")
    assert len(after) == len(before) == 2
    for a, b in zip(before, after):
        assert a.keys() == b.keys()
        for key in a:
            if isinstance(a[key], float) and np.isnan(a[key]):
                assert np.isnan(b[key]), key
            else:
                assert a[key] == b[key], key
    assert not np.isnan(after[0]["collapsed_cells"])  # the folding analytics found the tissue again
    summary = json.loads((study.folder(study.points[1]) / "summary.json").read_text())
    assert summary["restored_from"] == str((published / records.RECORDS / "red-1").resolve())
    # a folder that holds a run is never overwritten by a record
    assert records.restore_record(published / records.RECORDS / "red-1", study.points[1].config,
                                  study.folder(study.points[1])) is False
    # another configuration: the record is not taken, the point runs again
    shutil.rmtree(study.out)
    data["base"]["numerics"]["outputs"] = 12
    changed = sweep.study_from_dict(data, tmp_path, "s", out=tmp_path / "study")
    assert records.restore_records(changed, published) == []
    assert "outputs = 10, the study now asks for 12" in records.record_mismatch(
        published / records.RECORDS / "red-1", changed.points[1].config)
    # the same configuration on a mesh whose files changed since: not taken either
    geometry.write_text(geometry.read_text() + "\n")
    assert "SHA-256" in records.record_mismatch(published / records.RECORDS / "red-1", study.points[1].config)
    assert records.restore_records(study, published) == []


def test_a_run_folder_of_another_configuration_is_not_reused(tiny_mesh, tmp_path):
    data = {"base": base_tables(tiny_mesh, strain=0.01, step_time="0.05 s"), "grid": {"material.red": [1.0]}}
    study = sweep.study_from_dict(data, tmp_path, "s", out=tmp_path / "study")
    sweep.run_sweep(study, MPI.COMM_SELF, figures=False)
    data["base"]["numerics"]["outputs"] = 12
    changed = sweep.study_from_dict(data, tmp_path, "s", out=tmp_path / "study")
    with pytest.raises(InputError, match="outputs = 10, the study now asks for 12"):
        sweep.run_sweep(changed, MPI.COMM_SELF, figures=False)


def test_a_run_made_under_other_output_settings_is_kept(tiny_mesh, tmp_path):
    """[output] does not change a run's results: a study whose frame count or snapshot strains
    changed keeps its finished runs, and takes the records of runs made so; its record of a kept
    run says the output settings the run was made with."""
    from dolfdens.studies import records

    data = {"base": base_tables(tiny_mesh, strain=0.01, step_time="0.05 s"), "grid": {"material.red": [1.0]}}
    study = sweep.study_from_dict(data, tmp_path, "s", out=tmp_path / "study")
    published = tmp_path / "published"
    assert sweep.run_sweep(study, MPI.COMM_SELF, figures=False, records=published).ran == ["red-1"]
    data["base"]["output"] = {"field_frames": 3, "snapshot_strains": [0.005], "plots": False}
    changed = sweep.study_from_dict(data, tmp_path, "s", out=tmp_path / "study")
    assert changed.points[0].config.output != study.points[0].config.output
    again = sweep.run_sweep(changed, MPI.COMM_SELF, figures=False)
    assert again.ran == [] and again.skipped == ["red-1"]
    records.save_records(changed, tmp_path / "published_again")  # as a sweep's --publish does
    about = json.loads((tmp_path / "published_again" / records.RECORDS / "red-1" / records.RECORD_ABOUT).read_text())
    assert about["configuration"]["output"]["field_frames"] == study.points[0].config.output.field_frames
    assert records.record_mismatch(published / records.RECORDS / "red-1", changed.points[0].config) is None
    shutil.rmtree(changed.out)
    assert records.restore_records(changed, published) == ["red-1"]
    # put back as what it was, and published again unchanged
    restored = run_config.load_config(changed.folder(changed.points[0]) / "config.toml")
    assert restored.output == study.points[0].config.output
    records.save_records(changed, tmp_path / "published_third")
    again = json.loads((tmp_path / "published_third" / records.RECORDS / "red-1" / records.RECORD_ABOUT).read_text())
    assert again["configuration"]["output"] == about["configuration"]["output"]


# ---------------------------------------------------------------------------- MPI
@pytest.mark.mpi(min_size=2)
def test_two_groups_of_one_rank_give_the_serial_results(tiny_mesh, tmp_path_factory):
    """Under mpirun -n 2 with --ranks-per-run 1 the four points run two at a time, one on each rank; each
    run is the serial run of its configuration, so its history equals the one computed here on one rank
    (exactly: the same computation on one rank). The failing point is aborted and the others finish."""
    comm = MPI.COMM_WORLD
    base = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("mpi_sweep")) if comm.rank == 0 else None, root=0))
    data = {"base": base_tables(tiny_mesh, strain=0.01, step_time="0.05 s"),
            "grid": {"material.red": [0.4, 0.7, 1.0]},
            "points": [{"numerics.time_increment": "3e-4 s"}]}
    study = sweep.study_from_dict(data, base, "mpi", out=base / "study")
    result = sweep.run_sweep(study, comm, ranks_per_run=1, figures=False)
    statuses = comm.bcast(result.statuses if comm.rank == 0 else None, root=0)
    assert [statuses[p.name] for p in study.points] == ["finished"] * 3 + ["aborted"]
    for point in study.points[comm.rank:3:comm.size]:
        serial = runner.run(point.config, base / f"serial-{point.name}", MPI.COMM_SELF)
        swept = history(study.folder(point))
        summary = json.loads((study.folder(point) / "summary.json").read_text())
        assert summary["ranks"] == summary["versions"]["ranks"] == 1  # the group's, not the world's
        assert len(swept) == len(serial.history)
        for a, b in zip(serial.history, swept):
            for key in ("time_s", "strain", "stress_MPa", "porosity", "work_pJ", "internal_pJ"):
                assert a[key] == b[key], (point.name, key)
    comm.barrier()


@pytest.mark.mpi(min_size=2)
def test_a_free_group_takes_the_next_point(tiny_mesh, tmp_path_factory):
    """Points go to whichever group is free: of three points, one ten times as long as the others,
    the group that takes the long one runs only that, and the other group both short ones (dealt out
    in turns, the first group would have run the long one and a short one after it, the second
    group idle)."""
    comm = MPI.COMM_WORLD
    base = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("queue")) if comm.rank == 0 else None, root=0))
    study = sweep.study_from_dict({"base": base_tables(tiny_mesh, strain=0.01, step_time="0.05 s"),
                                   "points": [{"numerics.step_time": "0.5 s"}, {"material.red": 0.5},
                                              {"material.red": 0.6}]}, base, "queue", out=base / "study")
    result = sweep.run_sweep(study, comm, ranks_per_run=comm.size // 2, figures=False)
    if comm.rank == 0:
        assert set(result.statuses.values()) == {"finished"}
        started = {}
        for line in (study.out / "sweep.log").read_text().splitlines():
            found = re.search(r"group (\d+): start (\S+)", line)
            if found:
                started.setdefault(int(found.group(1)), []).append(found.group(2))
        long_group = next(g for g, names in started.items() if study.points[0].name in names)
        assert started[long_group] == [study.points[0].name]
        assert sorted(started[1 - long_group]) == sorted(p.name for p in study.points[1:])
    comm.barrier()


@pytest.mark.mpi(min_size=2)
def test_a_group_done_with_its_points_survives_the_stop_signal(tiny_mesh, tmp_path_factory, monkeypatch):
    """mpirun passes SIGUSR1 to every rank: a rank whose group has run all its points and waits for
    the others must take it as the stop request it is, not die of it (its default action), which
    killed a sweep of four runs on two ranks after the first group's last run. Here one group has
    no point (the study has one), and the rank that runs it signals the other during its run."""
    import os
    import signal

    from dolfdens.solvers.explicit import ExplicitSolver

    comm = MPI.COMM_WORLD
    base = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("idle")) if comm.rank == 0 else None, root=0))
    study = sweep.study_from_dict({"base": base_tables(tiny_mesh, strain=0.01, step_time="0.05 s"),
                                   "grid": {"material.red": [1.0]}}, base, "idle", out=base / "study")
    pids = comm.allgather(os.getpid())
    original = ExplicitSolver.check_health
    sent = []

    def check_health(solver, **options):
        if not sent:
            sent.append(solver.step)
            for pid in pids:
                if pid != os.getpid():
                    os.kill(pid, signal.SIGUSR1)
        return original(solver, **options)

    monkeypatch.setattr(ExplicitSolver, "check_health", check_health)
    result = sweep.run_sweep(study, comm, ranks_per_run=1, figures=False)
    assert comm.allreduce(len(sent)) == 1  # one rank ran the one point and sent the signal once
    statuses = comm.bcast(result.statuses if comm.rank == 0 else None, root=0)
    assert statuses == {study.points[0].name: "finished"}  # the signal went to the idle rank only
    assert signal.getsignal(signal.SIGUSR1) is signal.SIG_DFL  # the handler was put back on every rank
    comm.barrier()


def mpirun(n, args, cwd):
    env = child_mpirun_env()
    # --oversubscribe: more ranks than cores (Open MPI 5 ignores the 4.x MCA variable above)
    command = [shutil.which("mpirun"), "--oversubscribe", "-n", str(n), sys.executable, "-m", "dolfdens", "sweep", *args]
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_mpirun_four_ranks_in_pairs_matches_the_runs_one_by_one(tiny_mesh, tmp_path):
    """``mpirun -n 4 dolfdens sweep --ranks-per-run 2`` (two runs at a time, each on two ranks) against
    ``mpirun -n 2 … --ranks-per-run 2`` (the same four runs one after another on two ranks): each run
    is the same two-rank computation, so the per-run results agree to round-off (1e-10 relative: the
    reductions of a split communicator may add in another order than those of the world) and the
    step counts exactly."""
    if MPI.COMM_WORLD.size > 1 or shutil.which("mpirun") is None:
        pytest.skip("starts mpirun itself: serial pass only, with Open MPI's mpirun")
    study = tmp_path / "study.toml"
    study.write_text(f'[study]\nstrains = [0.0025, 0.005]\n[base.tissue]\nmesh = "{tiny_mesh}"\n'
                     '[base.protocol]\nstrain = 0.005\n[base.numerics]\nstep_time = "0.025 s"\noutputs = 5\n'
                     'target_time_increment = "6e-5 s"\n[base.output]\nfield_frames = 0\nsnapshot_strains = []\n'
                     'plots = false\n[grid]\n"material.moisture" = ["0%", "24%"]\n"material.red" = [0.5, 1.0]\n')
    pairs = mpirun(4, [str(study), "--ranks-per-run", "2", "--out", "pairs", "--no-figures"], tmp_path)
    assert pairs.returncode == 0, pairs.stdout[-2000:] + pairs.stderr[-2000:]
    assert "4 finished" in pairs.stdout
    one = mpirun(2, [str(study), "--ranks-per-run", "2", "--out", "one", "--no-figures"], tmp_path)
    assert one.returncode == 0, one.stdout[-2000:] + one.stderr[-2000:]
    a = read_table(tmp_path / "pairs" / "study.csv")
    b = read_table(tmp_path / "one" / "study.csv")
    assert [r["name"] for r in a] == [r["name"] for r in b] and len(a) == 4
    for ra, rb in zip(a, b):
        assert ra["status"] == rb["status"] == "finished" and ra["ranks"] == rb["ranks"] == 2
        assert ra["steps"] == rb["steps"]
        for key in ("work_pJ@0.0025", "work_pJ@0.005", "stress_MPa@0.005", "final_porosity"):
            assert ra[key] == pytest.approx(rb[key], rel=1e-10, abs=0), (ra["name"], key)
