"""Study figures and the snapshots command (dolfdens.studies.figures) on hand-made run folders: the
pictures are written headless, and the frame chosen for a strain is the stored frame nearest to it."""
from __future__ import annotations

import csv
import json

import h5py
import numpy as np
import pytest

from dolfdens.cli import main
from dolfdens.outputs import run_folder
from dolfdens.studies import figures, runs, study_table
from dolfdens.tissue.geometry import TissueGeometry, Tracheid


def square(x0, y0, size):
    return np.array([[x0, y0], [x0 + size, y0], [x0 + size, y0 + size], [x0, y0 + size]], dtype=float)


def fake_run(folder, tissue="EW", n_frames=6, step_time=1.0, strain_end=0.5, status="finished"):
    """A run folder with history.csv (strain = strain_end · t / step_time), fields.h5 holding a single
    6-node triangle squashed frame by frame, and a geometry with a provenance tissue."""
    folder.mkdir(parents=True)
    time = np.linspace(0, step_time, 51)
    strain = strain_end * time / step_time
    with open(folder / "history.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["step", "time_s", "strain", "stress_MPa", "porosity", "work_pJ"])
        for k in range(len(time)):
            writer.writerow([k, time[k], strain[k], 3 * strain[k], 0.6 - strain[k], 100 * strain[k] ** 2])
    stem = folder / "mesh"
    geometry = TissueGeometry([Tracheid(1, square(1, 1, 8), square(3, 3, 4), 2.0, {"row": 0, "file": 0})],
                              [square(0, 0, 10)], provenance={"tissue": tissue})
    geometry.save(folder / "mesh.geometry.json")
    (folder / "summary.json").write_text(json.dumps({"status": status, "mesh": {"path": str(stem),
                                                                               "initial_porosity": 0.16}}))
    reference = np.array([[0, 0], [10, 0], [0, 10], [5, 0], [5, 5], [0, 5]], dtype=float)
    with h5py.File(folder / "fields.h5", "w") as h5:
        h5.create_dataset("topology", data=np.array([[0, 1, 2, 3, 4, 5]]))
        for k, t in enumerate(np.linspace(0, step_time, n_frames)):
            group = h5.create_group(f"frame{k:05d}")
            group.attrs["time"] = t
            squash = reference * [1.0, 1.0 - strain_end * t / step_time]
            group.create_dataset("geometry", data=np.column_stack([squash, np.zeros(6)]))
            group.create_dataset("horizontal_displacement", data=0.1 * k * reference[:, 0])
    return folder


def test_nearest_frames_to_the_asked_strains(tmp_path):
    run = fake_run(tmp_path / "a")  # frames at strains 0, 0.1, 0.2, 0.3, 0.4, 0.5
    frames = figures.select_frames(run, [0.12, 0.31, 0.9])
    assert [name for name, _ in frames] == ["frame00001", "frame00003", "frame00005"]
    assert [s for _, s in frames] == pytest.approx([0.1, 0.3, 0.5])


def test_snapshots_command_draws_runs_side_by_side(tmp_path):
    a, b = fake_run(tmp_path / "a"), fake_run(tmp_path / "b", tissue="LW")
    out = tmp_path / "side.png"
    assert main(["snapshots", str(a), str(b), "--strains", "10%", "0.3", "--out", str(out)]) == 0
    assert out.stat().st_size > 5_000
    assert main(["snapshots", str(a), "--labels", "x", "y", "--out", str(out)]) == 2  # one label per run


def test_study_figures_from_rows(tmp_path):
    rows = []
    for omega in (0.0, 0.12, 0.24):
        for red in (0.2, 1.0):
            name = f"w{omega}_r{red}"
            folder = fake_run(tmp_path / name, status="finished" if omega < 0.24 or red < 1 else "aborted")
            rows.append({"name": name, "folder": str(folder), "material.moisture": omega, "material.red": red,
                         "tissue": runs.run_tissue(folder),
                         "status": "finished", "work_density_MJ_m3@0.3": 1 + omega + red,
                         "work_density_MJ_m3@0.5": np.nan if omega == 0.24 else 2 + omega})
    curves = {row["name"]: run_folder.run_history(row["folder"]) for row in rows}
    assert figures.p1_work(tmp_path / "w.png", rows, (0.3, 0.5)).stat().st_size > 10_000
    assert figures.stress_strain_overlay(tmp_path / "s.png", rows, curves, ["material.moisture", "material.red"]).is_file()
    assert runs.run_tissue(rows[0]["folder"]) == "EW"
    with pytest.raises(figures.InputError, match="no run with a stress history"):
        figures.stress_strain_overlay(tmp_path / "s.png", rows, {}, ["material.moisture"])


def test_the_tissues_compared_on_one_pair_of_axes(tmp_path):
    """One line per run on each panel, coloured by tissue, styled by the other parameter; a study of
    one tissue has nothing to compare."""
    strain = np.linspace(0.0, 0.5, 11)
    rows, curves = [], {}
    for tissue, scale in (("EW", 1.0), ("TW", 3.0), ("LW", 10.0)):
        for omega in (0.12, 0.24):
            name = f"{tissue}_{omega}"
            rows.append({"name": name, "tissue": tissue, "material.moisture": omega, "status": "finished"})
            curves[name] = {"strain": strain, "stress_MPa": scale * (1 + 10 * strain), "porosity": 0.6 - strain}
    keys = ["tissue.mesh", "material.moisture"]
    path = figures.tissue_curves(tmp_path / "t.png", rows, curves, keys, tables="study.csv sha256:x")
    assert figures.figure_tables(path) == "study.csv sha256:x"
    fig_rows = [r for r in rows if r["tissue"] == "EW"]
    with pytest.raises(figures.InputError, match="at least two tissues"):
        figures.tissue_curves(tmp_path / "t.png", fig_rows, curves, keys)
    # the lines drawn: six on each panel, colour by tissue, two line styles for the two moistures
    import matplotlib.pyplot as plt
    closed = []
    original = plt.close
    plt.close = lambda fig=None: closed.append(fig)
    try:
        figures.tissue_curves(tmp_path / "t.png", rows, curves, keys)
    finally:
        plt.close = original
    stress, porosity = closed[-1].axes
    assert len(stress.lines) == len(porosity.lines) == 6
    assert {line.get_color() for line in stress.lines} == set(figures.TISSUE_COLOURS.values())
    assert {line.get_linestyle() for line in porosity.lines} == {"-", "--"}
    assert [line.get_label() for line in porosity.lines][:2] == ["EW ω 12%", "EW ω 24%"]
    original(closed[-1])


def test_work_lines_keep_tissues_apart():
    """A study over tissues and ω (p1_tissues) draws one line per tissue and red, not one zig-zag
    through all tissues at each ω."""
    rows = [{"tissue": t, "material.moisture": m, "material.red": r, "work_density_MJ_m3@0.3": w + 10 * m + r}
            for t, w in (("LW", 100.0), ("EW", 10.0)) for m in (0.3, 0.0) for r in (0.2, 1.0)]
    lines = figures.work_lines(rows, "work_density_MJ_m3@0.3")
    assert [(t, r) for t, r, _, _ in lines] == [("EW", 0.2), ("EW", 1.0), ("LW", 0.2), ("LW", 1.0)]
    tissue, red, omega, work = lines[3]
    assert list(omega) == [0.0, 30.0] and list(work) == pytest.approx([101.0, 104.0])
    single = figures.work_lines([r for r in rows if r["tissue"] == "EW"], "work_density_MJ_m3@0.3")
    assert [(t, r) for t, r, _, _ in single] == [(None, 0.2), (None, 1.0)]


def test_the_moisture_red_figure_draws_both_views_of_a_grid(tmp_path):
    """A moisture × red grid of one tissue: against ω one line per red, against red one line per ω,
    each sorted along its axis whatever the rows' order; a run that did not reach a strain is NaN
    there (drawn as ×); rows of two tissues are refused, naming them."""
    rows = [{"tissue": "EW", "material.moisture": m, "material.red": r,
             "work_density_MJ_m3@0.3": np.nan if (m, r) == (0.3, 0.2) else 10.0 - 10 * m + r,
             "work_density_MJ_m3@0.5": 20.0 - 10 * m + 2 * r}
            for m in (0.3, 0.0, 0.12) for r in (1.0, 0.2)]
    by_red = figures.work_against(rows, "work_density_MJ_m3@0.3", "material.moisture", "material.red")
    assert [value for value, _, _ in by_red] == [0.2, 1.0]
    value, omega, work = by_red[0]
    assert list(omega) == [0.0, 0.12, 0.3] and work[:2] == pytest.approx([10.2, 9.0]) and np.isnan(work[2])
    by_moisture = figures.work_against(rows, "work_density_MJ_m3@0.5", "material.red", "material.moisture")
    assert [value for value, _, _ in by_moisture] == [0.0, 0.12, 0.3]
    assert [list(red) for _, red, _ in by_moisture] == [[0.2, 1.0]] * 3
    assert list(by_moisture[2][2]) == pytest.approx([17.4, 19.0])
    path = figures.p1_work_moisture_red(tmp_path / "g.png", rows, (0.3, 0.5), tables="abc")
    assert path.stat().st_size > 20_000 and figures.figure_tables(path) == "abc"
    with pytest.raises(figures.InputError, match="2 tissues \\(EW, LW\\)"):
        figures.p1_work_moisture_red(tmp_path / "h.png", rows + [dict(rows[0], tissue="LW")], (0.3,))


def test_p2_map_and_p3_porosity_figures(tmp_path):
    rows = [{"protocol.frequency": f, "protocol.amplitude": a, "status": "aborted" if (f, a) == (5.0, 5.0) else "finished",
             "work_pJ@0.3": np.nan if (f, a) == (5.0, 5.0) else 100.0 * (1 + 0.01 * f * a)}
            for f in (0.0, 5.0, 9.0) for a in (0.0, 5.0, 9.0)]
    assert figures.p2_increase(tmp_path / "p2.png", rows).stat().st_size > 10_000
    p3 = []
    for tissue, t_end in (("EW", 15.0), ("LW", 85.0)):
        folder = tmp_path / tissue
        fake_run(folder, tissue=tissue)
        with open(folder / "history.csv", "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["time_s", "strain", "temperature_C", "cavity_pressure_mean_MPa",
                             "cavity_pressure_scaffold_mean_MPa", "porosity"])
            for t in np.linspace(0, 1, 11):
                writer.writerow([t, 0.1 * t, t_end * t, -3 * t_end * t * 1e-3, -3 * t_end * t * 1e-3 * 0.00545,
                                 0.6 - 0.3 * t])
        p3.append({"name": tissue, "folder": str(folder), "status": "finished", "tissue": tissue})
    curves = {row["name"]: run_folder.run_history(row["folder"]) for row in p3}
    assert figures.p3_porosity(tmp_path / "p3.png", p3, curves).stat().st_size > 10_000
    # the scaffold's scale is a third panel when the histories have it (curves.csv keeps the column)
    assert "cavity_pressure_scaffold_mean_MPa" in study_table.CURVE_COLUMNS
    import matplotlib.pyplot as plt
    closed = []
    original = plt.close
    plt.close = lambda fig=None: closed.append(fig)
    try:
        figures.p3_porosity(tmp_path / "p3.png", p3, curves)
        without = {name: {k: v for k, v in c.items() if "scaffold" not in k} for name, c in curves.items()}
        figures.p3_porosity(tmp_path / "p3.png", p3, without)
    finally:
        plt.close = original
    assert [len(fig.axes) for fig in closed] == [3, 2]
    assert closed[0].axes[2].lines[1].get_xdata()[-1] == pytest.approx(-85 * 3e-3 * 0.00545)
    for fig in closed:
        original(fig)
