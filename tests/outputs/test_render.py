"""Pictures of the deformed section with pyvista (dolfdens.outputs.render, ``dolfdens render``).

The pictures are checked for what a user looks at: not blank, the section where it should be —
the box of the drawn pixels has the deformed section's proportions at that frame — one panel per
strain, one GIF frame per stored frame. VTK is kept out of this test process (it holds gmsh and
FEniCSx; see dolfdens.outputs.render), so the renderer runs as the command a user types.
"""
from __future__ import annotations

import subprocess
import sys

import h5py
import numpy as np
import pytest
from PIL import Image, ImageSequence

from dolfdens.outputs import render, run_folder

needs_pyvista = pytest.mark.skipif(not render.available(),
                                   reason="pyvista is not installed (tools/setup.sh installs it into .venv)")


def dolfdens_render(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dolfdens", "render", *args], capture_output=True, text=True,
                          timeout=600, env=render._environment_without_mpi())


def drawn_box(image: np.ndarray, region: tuple[int, int] | None = None) -> tuple[int, int, int, int]:
    """(x0, x1, y0, y1) of the pixels that are neither white nor text-black-on-white anti-aliasing
    — the coloured and outlined section — in columns ``region`` of an RGB image, rows between the
    title and the colour bar."""
    height = image.shape[0]
    band = image[int(0.12 * height): int(0.80 * height)]
    if region is not None:
        band = band[:, region[0]: region[1]]
    drawn = np.any(band < 235, axis=2)
    rows, columns = np.nonzero(drawn)
    return columns.min(), columns.max(), rows.min(), rows.max()


def section_proportions(run, strain: float) -> float:
    """Height / width of the deformed section in the stored frame nearest to ``strain``."""
    name, _ = run_folder.nearest_frames(run, [strain])[0]
    with h5py.File(run_folder.RunFolder(run).fields_data, "r") as h5:
        xy = h5[name]["geometry"][()][:, :2]
    return float(np.ptp(xy[:, 1]) / np.ptp(xy[:, 0]))


def test_boundary_edges_are_the_edges_of_one_cell_only():
    # two 6-node triangles (VTK order v0 v1 v2 m01 m12 m20) sharing the edge 1–2 (mid-side 4)
    cells = np.array([[0, 1, 2, 3, 4, 5], [1, 6, 2, 7, 8, 4]])
    edges = render.boundary_edges(cells)
    assert sorted(map(tuple, edges[:, [0, 1]].tolist())) == sorted([(0, 1), (2, 0), (1, 6), (6, 2)])
    assert {tuple(e) for e in edges.tolist()} >= {(0, 1, 3), (2, 0, 5), (1, 6, 7), (6, 2, 8)}


@needs_pyvista
def test_boundary_curves_follow_the_curved_edge():
    import pyvista

    # one 6-node triangle whose edge 0–1 bulges: its mid-side node lifted by 0.2
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, -0.2, 0], [0.5, 0.5, 0], [0, 0.5, 0]], dtype=float)
    mesh = pyvista.UnstructuredGrid(np.array([6, 0, 1, 2, 3, 4, 5]), np.array([pyvista.CellType.QUADRATIC_TRIANGLE]),
                                    points)
    curves, edges = render.boundary_curves(mesh, points_per_edge=5)
    assert len(edges) == 3
    assert curves.n_cells == 3 and curves.n_points == 15
    # the quadratic through (0, 0), (0.5, −0.2), (1, 0): y = −0.8 x (1 − x); at x = ¼, y = −0.15
    on_edge = np.asarray(curves.points)[np.isclose(np.asarray(curves.points)[:, 0], 0.25)
                                        & (np.asarray(curves.points)[:, 1] < 0)]
    np.testing.assert_allclose(on_edge[:, 1], -0.15, atol=1e-12)


@needs_pyvista
def test_the_run_snapshots_are_rendered_from_the_frames_written_at_their_strains(short_p1_run):
    # the frame the run wrote when it reached each snapshot strain, and its pyvista picture
    history = run_folder.run_history(short_p1_run)
    per_output = np.max(np.diff(history["strain"]))
    for strain in (0.02, 0.04):
        # the row where the strain was first reached, and a frame there (written at the end of that
        # output step: one increment after the row's time, a hair more strain)
        first = history["strain"][np.argmax(history["strain"] >= strain - 1e-12)]
        name, actual = run_folder.nearest_frames(short_p1_run, [first])[0]
        assert abs(actual - first) < 0.01 * per_output, (strain, actual, first)
        picture = np.asarray(Image.open(run_folder.RunFolder(short_p1_run).snapshot(strain)).convert("RGB"))
        # the renderer's panel (560 px wide), not the matplotlib fallback (780 px)
        assert picture.shape[1] == 560
        assert picture.std() > 20


@needs_pyvista
def test_render_writes_stills_of_the_section_and_a_gif_of_every_frame(short_p1_run, tmp_path):
    stills, movie = tmp_path / "stills.png", tmp_path / "run.gif"
    result = dolfdens_render(str(short_p1_run), "--strains", "0", "4%", "--out", str(stills), "--movie", str(movie),
                             "--width", "400")
    assert result.returncode == 0, result.stderr[-2000:]
    image = np.asarray(Image.open(stills).convert("RGB")).astype(float)
    assert image.shape[1] == 2 * 400
    assert image.std() > 20  # not blank
    for panel, strain in enumerate((0.0, 0.04)):
        x0, x1, y0, y1 = drawn_box(image, (panel * 400, (panel + 1) * 400))
        # the drawn section has the proportions of the deformed section (within the pixels of the
        # outline and the anti-aliasing), and fills a good part of its panel
        assert (y1 - y0) / (x1 - x0) == pytest.approx(section_proportions(short_p1_run, strain), rel=0.06)
        assert x1 - x0 > 0.4 * 400
    # both panels in one frame: the compressed section is drawn smaller than the initial one
    assert drawn_box(image, (400, 800))[3] - drawn_box(image, (400, 800))[2] < \
        drawn_box(image, (0, 400))[3] - drawn_box(image, (0, 400))[2]
    with h5py.File(run_folder.RunFolder(short_p1_run).fields_data, "r") as h5:
        n_frames = len([k for k in h5 if k.startswith("frame")])
    frames = [np.asarray(f.convert("RGB"), dtype=float) for f in ImageSequence.Iterator(Image.open(movie))]
    assert len(frames) == n_frames
    assert all(f.std() > 20 for f in frames)
    assert np.abs(frames[0] - frames[-1]).mean() > 1.0  # the section moved
    for field in ("stress", "tracheid"):
        out = tmp_path / f"{field}.png"
        result = dolfdens_render(str(short_p1_run), "--strains", "0.04", "--field", field, "--out", str(out))
        assert result.returncode == 0, result.stderr[-2000:]
        assert np.asarray(Image.open(out).convert("RGB")).std() > 20


def test_without_pyvista_or_when_it_fails_the_snapshots_are_drawn_with_matplotlib(short_p1_run, tmp_path,
                                                                                  monkeypatch, caplog):
    import shutil

    from dolfdens.protocols import runner

    run = tmp_path / "run"
    shutil.copytree(short_p1_run, run)
    strains = run_folder.run_history(run)["strain"]
    written = runner.snapshot_pictures(run, [0.02, 0.04], strains, "P1", use_pyvista=False)
    for path in written:
        picture = np.asarray(Image.open(path).convert("RGB"))
        assert picture.shape[1] == 780 and picture.std() > 20  # matplotlib's 6 in at 130 dpi
    # a renderer that fails (no GL here, say): one warning, and the matplotlib pictures
    monkeypatch.setattr(render, "render_in_subprocess",
                        lambda *args, **kwargs: (_ for _ in ()).throw(RuntimeError("no EGL display")))
    for path in written:
        path.unlink()
    written = runner.snapshot_pictures(run, [0.02, 0.04], strains, "P1", use_pyvista=True)
    assert all(np.asarray(Image.open(p)).shape[1] == 780 for p in written)
    assert sum("could not render" in r.message and "no EGL display" in r.message for r in caplog.records) == 1


def test_render_refuses_bad_input_naming_it(short_p1_run, tmp_path):
    from dolfdens.cli import main

    assert main(["render", str(short_p1_run), "--movie", str(tmp_path / "run.mp4")]) == 2
    assert main(["render", str(short_p1_run), "--out", str(tmp_path / "run.jpg")]) == 2
    assert main(["render", str(short_p1_run), "--strains", "-5"]) == 2
    from dolfdens.errors import InputError

    with pytest.raises(InputError, match="has no fields.xdmf"):
        render.read_frames(tmp_path)
    with pytest.raises(InputError, match="choose one of horizontal_displacement, stress, tracheid"):
        render._field("pressure")


@needs_pyvista
def test_render_picks_the_stills_of_a_p3_run_by_temperature(short_p1_run, tmp_path):
    """A P3 run's stills are chosen by temperature (its history's temperature_C); a run without one
    is refused naming the reason, and strains and temperatures together are refused."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(short_p1_run, run)
    files = run_folder.RunFolder(run)
    plain = dolfdens_render(str(run), "--temperatures", "10")
    assert plain.returncode == 2 and "no temperature" in plain.stderr
    rows = run_folder.read_history_rows(files.history)
    end = float(rows[-1]["time_s"])
    for row in rows:  # a temperature ramp of 50 °C over the run
        row["temperature_C"] = 50.0 * float(row["time_s"]) / end
    run_folder.write_history(files.history, rows)
    stills = tmp_path / "stills.png"
    result = dolfdens_render(str(run), "--temperatures", "0", "50 C", "--width", "300", "--out", str(stills))
    assert result.returncode == 0, result.stderr[-2000:]
    image = np.asarray(Image.open(stills).convert("RGB")).astype(float)
    assert image.shape[1] == 2 * 300 and image.std() > 20
    # the first still is the undeformed section, the second the compressed one (4 % strain)
    first, second = drawn_box(image, (0, 300)), drawn_box(image, (300, 600))
    assert second[3] - second[2] < first[3] - first[2]
    both = dolfdens_render(str(run), "--temperatures", "10", "--strains", "0.1")
    assert both.returncode == 2 and "not allowed with" in both.stderr
