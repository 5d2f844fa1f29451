"""Densification protocols P1–P3 and the run folder (docs/theory.md §6, §7).

The runs here are short (a small section, a fraction of the step or a coarse output grid) so the
suite stays fast; the full P1 on meshes/ew_small is in test_protocol_p1_full.py."""
from __future__ import annotations

import csv
import json
import os
import pathlib

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens.errors import InputError
from dolfdens.protocols import runner
from dolfdens.protocols.config import config_from_dict


def run_config(mesh, **tables):
    data = {"tissue": {"mesh": str(mesh)}, "numerics": {"step_time": "0.5 s", "outputs": 20,
                                                        "target_time_increment": "6e-5 s"},
            "output": {"field_frames": 4, "snapshot_strains": [0.05]}}
    for table, values in tables.items():
        data.setdefault(table, {}).update(values)
    return config_from_dict(data)


def read_csv(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


def test_p1_run_folder_has_every_output(short_p1_run):
    out = short_p1_run  # 4 % in 0.2 s, 10 outputs, 5 field frames, snapshots at 2 and 4 %
    rows = read_csv(out / "history.csv")
    assert len(rows) == 11
    for column in ("time_s", "strain", "stress_MPa", "porosity", "work_pJ", "contact_work_pJ", "kinetic_pJ",
                   "internal_pJ", "contact_pJ", "dissipated_pJ", "balance_error_pJ", "active_contacts", "max_penetration_um"):
        assert column in rows[0]
    strain = np.array([float(r["strain"]) for r in rows])
    assert strain[-1] == 0.04  # the last step landed on the step time: exactly the target
    assert float(rows[-1]["time_s"]) == 0.2
    assert float(rows[-1]["stress_MPa"]) > 0
    porosity = np.array([float(r["porosity"]) for r in rows])
    assert porosity[-1] < porosity[0]
    # the work of the loading and the net work of self-contact add up to the energy balance's
    # external work (a section at rest: no energy at step 0)
    column = {key: np.array([float(r[key]) for r in rows]) for key in rows[0] if key.endswith("_pJ")}
    stored = column["kinetic_pJ"] + column["internal_pJ"] + column["dissipated_pJ"] + column["contact_pJ"]
    np.testing.assert_allclose(column["work_pJ"] + column["contact_work_pJ"], stored - column["balance_error_pJ"],
                               rtol=1e-9, atol=1e-9 * column["work_pJ"].max())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "finished" and summary["steps"] > 0 and summary["versions"]["dolfinx"]
    assert summary["mesh"]["tracheids"] == 4
    assert (out / summary["mesh"]["path_from_run"]).resolve() == pathlib.Path(summary["mesh"]["path"]).resolve()
    assert summary["retries"] == {"count": 0, "since_start_or_resume": []}  # a run that never went back
    for name in ("fields.xdmf", "fields.h5", "stress_strain.png", "porosity.png", "energies.png",
                 "lumens.csv", "config.toml", "snapshot_strain_02.0.png", "snapshot_strain_04.0.png"):
        assert (out / name).is_file(), name
    assert (out / "fields.xdmf").read_text().count("<Grid Name=\"frame") == 6  # the initial state + 5
    # the logarithmic strain LE (as ABAQUS names it), a full 3 × 3 tensor per cell (row by row):
    # radial compression under the plates, symmetric, the out-of-plane entries zero (plane strain)
    assert '<Attribute Name="LE" AttributeType="Tensor" Center="Cell">' in (out / "fields.xdmf").read_text()
    import h5py

    with h5py.File(out / "fields.h5", "r") as h5:
        last = sorted(k for k in h5 if k.startswith("frame"))[-1]
        LE = h5[last]["LE"][()]
    assert LE.shape == (summary["mesh"]["cells"], 9)
    assert np.all(LE[:, [2, 5, 6, 7, 8]] == 0.0) and np.all(LE[:, 1] == LE[:, 3]) and np.all(np.isfinite(LE))
    # 4 % radial strain: the walls bend and the lumens close, so the mean wall strain is a small
    # fraction of it, but it is radial compression
    assert np.mean(LE[:, 4]) < -0.05 * 0.04 and np.mean(LE[:, 4]) < np.mean(LE[:, 0])
    lumens = read_csv(out / "lumens.csv")
    assert len(lumens) == len(rows) and len(lumens[0]) == 2 + 4


def test_p2_with_zero_amplitude_is_p1_and_its_plates_follow_the_sine(tiny_ew, tmp_path):
    short = {"step_time": "0.15 s", "outputs": 15}
    p1 = runner.run(run_config(tiny_ew, protocol={"strain": 0.01}, numerics=short), tmp_path / "p1", MPI.COMM_SELF)
    p2_still = runner.run(run_config(tiny_ew, protocol={"name": "P2", "strain": 0.01, "amplitude": 0.0,
                                                        "frequency": "5 Hz"}, numerics=short),
                          tmp_path / "p2a", MPI.COMM_SELF)
    assert len(p1.history) == len(p2_still.history) == 16
    for a, b in zip(p1.history, p2_still.history):
        assert a["stress_MPa"] == b["stress_MPa"] and a["porosity"] == b["porosity"]
    amplitude, frequency = 0.3, 10.0
    p2 = runner.run(run_config(tiny_ew, protocol={"name": "P2", "strain": 0.01, "amplitude": f"{amplitude} um",
                                                  "frequency": f"{frequency} Hz"}, numerics=short),
                    tmp_path / "p2b", MPI.COMM_SELF)
    assert p2.status == "finished", p2.summary["reason"]
    time = np.array([r["time_s"] for r in p2.history])
    plate_x = np.array([r["plate_x_um"] for r in p2.history])
    assert np.allclose(plate_x, amplitude * np.sin(2 * np.pi * frequency * time), atol=1e-12)
    assert np.ptp(plate_x) > 1.5 * amplitude  # the sine really ran
    assert any(abs(a["stress_MPa"] - b["stress_MPa"]) > 1e-6 for a, b in zip(p1.history, p2.history))


def assert_resumes_to(out, straight):
    """The run in ``out`` resumed from its checkpoint finishes with the history ``straight`` of the
    run that was not interrupted (11 rows), bit for bit in every column compared."""
    resumed = runner.resume(out, MPI.COMM_SELF)
    assert resumed.status == "finished"
    assert len(resumed.history) == len(straight) == 11
    for a, b in zip(straight, resumed.history):
        for key in ("time_s", "strain", "stress_MPa", "porosity", "kinetic_pJ", "internal_pJ"):
            assert a[key] == b[key], key


def test_resumed_run_ends_with_the_same_history(short_p1_run, tmp_path):
    """The P1 run of the shared fixture, run again with the same configuration, stopped after 5 of
    its 10 outputs and resumed from its checkpoint (written every 5), ends with the history of the
    run that went straight through, bit for bit: the state, the plates' ties and the contacts'
    holds are all in the checkpoint."""
    from dolfdens.outputs import run_folder
    from dolfdens.protocols.config import load_config

    config = load_config(short_p1_run / "config.toml")
    straight = run_folder.read_history_rows(short_p1_run / "history.csv")
    stopped = runner.run(config, tmp_path / "halves", MPI.COMM_SELF, stop_after_outputs=5)
    assert stopped.status == "interrupted" and "resume" in stopped.summary
    first = stopped.summary["wall_time_s"]
    assert first == pytest.approx(stopped.summary["wall_time_segment_s"], abs=1e-3)
    kept = run_folder.read_checkpoint_state(tmp_path / "halves")["wall_time_s"]
    assert 0 < kept <= first
    assert_resumes_to(tmp_path / "halves", straight)
    # the resumed run's wall time is that of both segments (the checkpoint kept the first's)
    summary = json.loads((tmp_path / "halves" / "summary.json").read_text())
    assert summary["wall_time_s"] == pytest.approx(kept + summary["wall_time_segment_s"], abs=1e-3)


def test_a_run_killed_while_writing_its_checkpoint_resumes_from_a_whole_one(short_p1_run, tmp_path):
    """A checkpoint is written beside the last one and swapped in whole: a run killed while writing
    (a half-written checkpoint.partial, no run.json in it) resumes from its previous checkpoint,
    and one killed between the two renames of the swap (only checkpoint.old left) from that — both
    end with the history of the run that went straight through; a finished swap leaves neither."""
    import shutil

    from dolfdens.outputs import run_folder
    from dolfdens.protocols.config import load_config

    config = load_config(short_p1_run / "config.toml")
    straight = run_folder.read_history_rows(short_p1_run / "history.csv")
    stopped = runner.run(config, tmp_path / "stopped", MPI.COMM_SELF, stop_after_outputs=5)
    files = run_folder.RunFolder(tmp_path / "stopped")
    assert files.checkpoint_state.is_file()
    assert not files.checkpoint_partial.exists() and not files.checkpoint_old.exists()
    assert stopped.status == "interrupted"
    writing = tmp_path / "killed_while_writing"
    shutil.copytree(tmp_path / "stopped", writing)
    partial = run_folder.RunFolder(writing).checkpoint_partial
    partial.mkdir()
    (partial / "rank0.h5").write_bytes(b"half an HDF5 file")
    assert_resumes_to(writing, straight)
    swapping = tmp_path / "killed_while_swapping"
    shutil.copytree(tmp_path / "stopped", swapping)
    moved = run_folder.RunFolder(swapping)
    os.replace(moved.checkpoint, moved.checkpoint_old)
    assert run_folder.resumable(swapping) and run_folder.run_status(swapping)[0] != run_folder.FINISHED
    assert_resumes_to(swapping, straight)


def test_a_resume_with_another_model_is_refused_naming_what_changed(tiny_ew, tmp_path):
    """The run folder's configuration edited between the interruption and the resume (another plate
    friction): the resume refuses, naming the key with its old and new value, rather than go on
    with a history made by two models; an edit of the output table alone is allowed."""
    config = run_config(tiny_ew, protocol={"strain": 0.002},
                        numerics={"step_time": "0.02 s", "outputs": 4, "checkpoint_outputs": 1},
                        output={"field_frames": 0, "snapshot_strains": [], "plots": False})
    stopped = runner.run(config, tmp_path / "run", MPI.COMM_SELF, stop_after_outputs=2)
    assert stopped.status == "interrupted"
    path = tmp_path / "run" / "config.toml"
    original = path.read_text()
    assert "tie_friction = 0.5" in original
    path.write_text(original.replace("tie_friction = 0.5", "tie_friction = 1.0"))
    with pytest.raises(InputError, match=r"protocol.tie_friction: 0.5 → 1.0.*same model"):
        runner.resume(tmp_path / "run", MPI.COMM_SELF)
    path.write_text(original.replace("plots = false", "plots = true"))
    assert runner.resume(tmp_path / "run", MPI.COMM_SELF).status == "finished"


@pytest.mark.parametrize("recorded", ["absolute", "relative"])
def test_a_run_started_with_a_relative_mesh_path_resumes(tiny_ew, tmp_path, monkeypatch, recorded):
    """The mesh given relative to the working directory, as the demos give it: the run folder's
    config.toml holds it absolute, and the checkpoint records it absolute too, so the resume goes
    on (it refused a "changed" mesh path before). A checkpoint written before paths were recorded
    absolute holds the relative path; resumed from the directory the run was started in, it goes
    on as well."""
    import json

    from dolfdens.outputs import run_folder

    monkeypatch.chdir(tiny_ew.parent)
    config = run_config(pathlib.Path(tiny_ew.name), protocol={"strain": 0.002},
                        numerics={"step_time": "0.02 s", "outputs": 4, "checkpoint_outputs": 1},
                        output={"field_frames": 0, "snapshot_strains": [], "plots": False})
    assert not config.tissue.mesh.is_absolute()
    out = tmp_path / "run"
    assert runner.run(config, out, MPI.COMM_SELF, stop_after_outputs=2).status == "interrupted"
    state_file = run_folder.RunFolder(out).checkpoint_state
    state = json.loads(state_file.read_text())
    assert state["configuration"]["tissue"]["mesh"] == str(tiny_ew.resolve())
    if recorded == "relative":
        state["configuration"]["tissue"]["mesh"] = tiny_ew.name
        state_file.write_text(json.dumps(state))
    assert runner.resume(out, MPI.COMM_SELF).status == "finished"


def single_cell_mesh(directory: pathlib.Path) -> pathlib.Path:
    """One square tracheid (30 µm, 2 µm wall) in its CML, meshed at 1.5 µm."""
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue import splines
    from dolfdens.tissue.geometry import TissueGeometry, Tracheid

    def rounded_square(half, radius):
        t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
        points = np.column_stack([np.cos(t), np.sin(t)])
        square = np.sign(points) * np.minimum(np.abs(points) / np.abs(points).max(axis=1, keepdims=True), 1.0)
        return splines.fit_closed_spline(square * half * (1 - 0.0) + 15.0, 0.5, smoothing=radius)

    outer = rounded_square(14.65, 0.05)
    lumen = rounded_square(13.0, 0.05)
    outline = rounded_square(15.0, 0.05)
    geometry = TissueGeometry([Tracheid(1, outer, lumen, 2.0)], [outline], provenance={"kind": "test"})
    stem = directory / "cell"
    mesh_tissue(geometry, size_um=1.5, out=stem, comm=MPI.COMM_SELF)
    return stem


def test_p3_free_cell_collapses_as_the_fluid_contracts(tmp_path):
    """A single free tracheid with a fluid cavity: as T ramps to 15 °C the fluid pulls the walls in
    (docs/theory.md §6 law, checked exactly at every output), and the lumen closes."""
    mesh = single_cell_mesh(tmp_path)
    config = run_config(mesh, protocol={"name": "P3", "temperature_start": "0 C", "temperature_end": "15 C"},
                        material={"moisture": "30%", "red": 0.2},
                        numerics={"outputs": 20, "step_time": "1 s", "mass_damping": "30 1/s"},
                        output={"snapshot_strains": []})
    result = runner.run(config, tmp_path / "p3", MPI.COMM_SELF)
    assert result.status == "finished", result.summary["reason"]
    volume = np.array([r["cavity_volume_total_um3"] for r in result.history])
    temperature = np.array([r["temperature_C"] for r in result.history])
    assert temperature[-1] == pytest.approx(15.0)
    # monotone while the lumen is open and T ramps; once it has slammed shut (below 10 % of V0) the
    # walls rebound on the contact penalty and what is left of the lumen breathes by under 1 % of V0
    steps = np.diff(volume)
    shown = np.array2string(volume, precision=4)
    open_lumen = volume[:-1] > 0.1 * volume[0]
    assert np.all(steps[open_lumen] <= 1e-3 * volume[0]), shown
    assert np.all(steps[~open_lumen] <= 0.01 * volume[0]), shown
    assert volume[-1] < 0.05 * volume[0]  # -45 MPa of fluid tension collapses the cell
    pressure = np.array([r["cavity_pressure_mean_MPa"] for r in result.history])
    # p = K (3α ΔT − ln(V/V0)) with K = 1 kPa, α = −1000 /°C: −45 MPa at 15 °C, nearly volume-independent
    expected = 1e-3 * (3 * -1000 * temperature - np.log(volume / volume[0]))
    assert np.allclose(pressure, expected, rtol=1e-10, atol=1e-12)
    assert "cavity_pressure_scaffold_mean_MPa" in result.history[-1]


@pytest.mark.mpi(min_size=2)
def test_p1_on_two_ranks_matches_one(tiny_ew, tmp_path_factory):
    """P1 to 2 % strain on 2 ranks and on 1 (same increment: it is rounded to 3 digits), while the
    section is still elastic: the stress history agrees to 1e-4 of its maximum and the porosity to
    1e-8, output by output, and both took the same steps. (Past the collapse the walls snap and
    lumens touch — threshold events that round-off from the different summation order can shift by
    a step — and the two histories part by a few %; the full run on two ranks is in the demos.)"""
    comm = MPI.COMM_WORLD
    base = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("mpi")) if comm.rank == 0 else None, root=0))
    config = run_config(tiny_ew, protocol={"strain": 0.02}, numerics={"outputs": 10, "step_time": "0.2 s"},
                        output={"snapshot_strains": []})
    parallel = runner.run(config, base / "parallel", comm)
    serial = runner.run(config, base / f"serial{comm.rank}", MPI.COMM_SELF)
    assert parallel.status == serial.status == "finished"
    stress_p = np.array([r["stress_MPa"] for r in parallel.history])
    stress_s = np.array([r["stress_MPa"] for r in serial.history])
    porosity_p = np.array([r["porosity"] for r in parallel.history])
    porosity_s = np.array([r["porosity"] for r in serial.history])
    assert len(stress_s) == 11 and stress_s[-1] > 0
    assert np.abs(stress_p - stress_s).max() <= 1e-4 * np.abs(stress_s).max()
    assert np.abs(porosity_p - porosity_s).max() <= 1e-8
    assert [r["step"] for r in parallel.history] == [r["step"] for r in serial.history]


def test_image_to_simulation_segments_meshes_and_runs(real_data, tmp_path):
    """A run straight from the real micrograph: segmented, meshed (into the run folder) and loaded."""
    config = config_from_dict({
        "tissue": {"image": str(real_data / "conifer_earlywood_section.png"), "pixel_size": "0.441 um",
                   "mesh_size": "3 um"},
        "protocol": {"strain": 0.001},
        "numerics": {"step_time": "0.003 s", "outputs": 2, "target_time_increment": "6e-5 s"},
        "output": {"field_frames": 1, "snapshot_strains": [], "plots": False}})
    result = runner.run(config, tmp_path / "image", MPI.COMM_SELF)
    assert result.status == "finished", result.summary["reason"]
    assert result.summary["mesh"]["tracheids"] == 13  # the segmentation's count on this section
    assert (tmp_path / "image" / "mesh" / "tissue.geometry.json").is_file()
    assert result.history[-1]["porosity"] == pytest.approx(0.725, abs=0.02)


def test_a_signal_stops_the_run_inside_an_output_interval_and_it_resumes_bit_for_bit(short_p1_run, tmp_path,
                                                                                        monkeypatch):
    """SIGUSR1 (what mpirun passes on to the ranks without killing them) arriving between two
    outputs stops the run at the next health check, not at the next output — an output of a
    crushed section can be minutes away, and Open MPI kills the ranks a second after a SIGTERM —
    with a checkpoint there; the resumed run ends the interval at the step the straight run ended
    it and finishes with the straight run's history, bit for bit."""
    import os
    import signal

    from dolfdens.outputs import run_folder
    from dolfdens.protocols.config import load_config
    from dolfdens.solvers.explicit import ExplicitSolver

    config = load_config(short_p1_run / "config.toml")
    straight = run_folder.read_history_rows(short_p1_run / "history.csv")
    original = ExplicitSolver.check_health
    sent = []

    def check_health(solver, **options):
        if solver.step >= 1234 and not sent:  # once, in the third of the ten output intervals
            sent.append(solver.step)
            os.kill(os.getpid(), signal.SIGUSR1)
        return original(solver, **options)

    monkeypatch.setattr(ExplicitSolver, "check_health", check_health)
    stopped = runner.run(config, tmp_path / "signalled", MPI.COMM_SELF)
    monkeypatch.setattr(ExplicitSolver, "check_health", original)
    assert stopped.status == "interrupted" and "SIGUSR1" in stopped.summary["reason"]
    state = run_folder.read_checkpoint_state(tmp_path / "signalled")
    assert state["step"] == sent[0]  # stopped at that very health check
    assert len(stopped.history) < 5  # inside an interval: the stop was not at an output
    assert state["step"] not in {int(row["step"]) for row in straight}
    assert signal.getsignal(signal.SIGUSR1) is signal.SIG_DFL  # the handler was put back
    assert_resumes_to(tmp_path / "signalled", straight)


def test_every_output_is_within_one_increment_of_its_time_when_the_increment_changes_inside_it(
        short_p1_run, tmp_path, monkeypatch):
    """An output interval is stepped to its time, not to a step count planned from the increment at
    its start: an increment cut to a quarter in the middle of an interval (as a retry's cut is) and
    grown back later must neither end an interval early nor carry it past its time (a run on the
    small LW section once ended 1.5 % past its step time)."""
    from dolfdens.outputs import run_folder
    from dolfdens.protocols.config import load_config
    from dolfdens.solvers.explicit import ExplicitSolver
    from dolfdens.solvers.increment import round_increment

    config = load_config(short_p1_run / "config.toml")
    original = ExplicitSolver.refresh_time_increment
    cut = []

    def refresh(solver):
        dt = original(solver)
        if 0.05 <= solver.time <= 0.056:  # in the third of the ten 0.02 s output intervals
            solver.dt = round_increment(0.25 * dt)
            cut.append(solver.step)
        return solver.dt

    monkeypatch.setattr(ExplicitSolver, "refresh_time_increment", refresh)
    result = runner.run(config, tmp_path / "cut", MPI.COMM_SELF)
    assert result.status == "finished" and len(cut) >= 2
    rows = run_folder.read_history_rows(tmp_path / "cut" / "history.csv")
    interval = config.numerics.step_time_s / config.numerics.outputs
    for k, row in enumerate(rows[1:-1], start=1):  # a row is the state at the start of its last step
        target, dt = k * interval, float(row["time_increment_s"])
        assert target - dt * (1 + 1e-9) <= float(row["time_s"]) < target, (k, row["time_s"], dt)
    assert float(rows[-1]["time_s"]) == pytest.approx(config.numerics.step_time_s, rel=1e-12)
