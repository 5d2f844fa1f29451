"""The series model of a growth ring against the ring crushed directly (dolfdens.studies.ring_direct):
zones from Mork's index file by file, slab strains from the frames' displacements, the comparison at
a pressure, its tables and its figure. The references are built by hand: cells whose Mork class is
set by their wall thickness, and displacement fields whose zone strains are known exactly."""
from __future__ import annotations

import itertools
import json

import h5py
import numpy as np
import pytest

from dolfdens.cli import main
from dolfdens.errors import InputError
from dolfdens.outputs import run_folder
from dolfdens.studies import figures, ring_direct, study_table
from dolfdens.studies.ring import Composition, TissueCurve, ring_profile
from dolfdens.tissue.geometry import TissueGeometry, Tracheid

FILE_WIDTH = 30.0
# (wall thickness µm, lumen tangential × radial µm) of a cell of each class in a 30 µm file:
# Mork's index 4 t / L_R with L_R = lumen area / (30 − 2 t): 0.31 (EW), 0.75 (TW), 1.6 (LW)
CELLS = {0: (2.0, 26.0, 26.0), 1: (3.0, 24.0, 16.0), 2: (4.0, 22.0, 10.0)}


def rectangle(x0, y0, x1, y1) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def ring_geometry(files: list[list[int]]) -> TissueGeometry:
    """Files of rectangular cells side by side, each file a list of classes from the bottom up; the
    outline is the rectangle around them all."""
    tracheids, number = [], 1
    heights = []
    for f, classes in enumerate(files):
        y = 0.0
        for row, c in enumerate(classes):
            t, lt, lr = CELLS[c]
            height = lr + 2 * t
            x0 = f * FILE_WIDTH
            tracheids.append(Tracheid(number, rectangle(x0, y, x0 + FILE_WIDTH, y + height),
                                      rectangle(x0 + t, y + t, x0 + t + lt, y + t + lr), t,
                                      {"file": f, "row": row, "file_width_um": FILE_WIDTH}))
            number += 1
            y += height
        heights.append(y)
    return TissueGeometry(tracheids, rectangle(0, 0, FILE_WIDTH * len(files), max(heights)))


def test_cells_are_classed_by_their_mork_index():
    geometry = ring_geometry([[0, 1, 2]])
    assert ring_direct.tracheid_classes(geometry).tolist() == [0, 1, 2]


def test_a_file_is_split_where_the_fewest_cells_disagree():
    assert ring_direct.split_file([0, 0, 1, 1, 2]) == (2, 4, 0)
    assert ring_direct.split_file([0, 0, 0]) == (3, 3, 0)
    assert ring_direct.split_file([2, 2]) == (0, 0, 0)
    assert ring_direct.split_file([]) == (0, 0, 0)
    # against every split, by brute force, on random files
    rng = np.random.default_rng(3)
    for _ in range(50):
        classes = np.sort(rng.integers(0, 3, rng.integers(1, 12)))
        classes[rng.integers(0, len(classes), 2)] = rng.integers(0, 3, 2)  # a few cells out of place
        wrong = min(int(np.sum(classes[:i] != 0) + np.sum(classes[i:j] != 1) + np.sum(classes[j:] != 2))
                    for i, j in itertools.combinations_with_replacement(range(len(classes) + 1), 2))
        i, j, found = ring_direct.split_file(classes)
        assert found == wrong
        assert int(np.sum(classes[:i] != 0) + np.sum(classes[i:j] != 1) + np.sum(classes[j:] != 2)) == wrong


def test_ring_zones_are_the_median_levels_over_the_files():
    # heights: EW 30, TW 22, LW 18 µm. Files 0 and 1 meet TW at 60 µm and LW at 82; file 2 has one
    # EW cell among its TW cells (a disagreeing cell, its file splitting at 60 and 134) and is the
    # tallest (170 µm, the section's top).
    geometry = ring_geometry([[0, 0, 1, 2, 2, 2, 2], [0, 0, 1, 2, 2, 2, 2], [0, 0, 1, 1, 0, 2, 2]])
    zones = ring_direct.ring_zones(geometry)
    composition = zones.composition
    assert composition.tissue == ("EW", "TW", "LW")
    top = 30 + 30 + 22 + 22 + 30 + 18 + 18
    np.testing.assert_allclose(composition.start_um, [0, 60, 82], atol=1e-12)
    np.testing.assert_allclose(composition.end_um, [60, 82, top], atol=1e-12)
    assert zones.disagreement == pytest.approx(1 / 21)
    # a ring without transition wood has two zones
    zones = ring_direct.ring_zones(ring_geometry([[0, 0, 2, 2, 2], [0, 0, 2, 2, 2]]))
    assert zones.composition.tissue == ("EW", "LW")
    np.testing.assert_allclose(zones.composition.end_um, [60, 114])


def test_ring_zones_need_the_files():
    geometry = ring_geometry([[0, 1, 2]])
    del geometry.tracheids[1].attributes["file"]
    with pytest.raises(InputError, match="tracheid 2 has no radial file"):
        ring_direct.ring_zones(geometry)


def test_slabs_cut_each_zone_evenly():
    composition = Composition(("EW", "TW", "LW"), np.array([0.0, 100.0, 130.0]), np.array([100.0, 130.0, 200.0]))
    levels, zone = ring_direct.slab_levels(composition, 30.0)
    np.testing.assert_allclose(levels, [0, 100 / 3, 200 / 3, 100, 130, 165, 200])
    assert zone.tolist() == [0, 0, 0, 1, 2, 2]
    with pytest.raises(InputError, match="slab thickness"):
        ring_direct.slab_levels(composition, 0.0)


def grid_nodes(width: float, height: float, rows: np.ndarray) -> np.ndarray:
    """Nodes on every ``rows`` level, 21 across the width."""
    x = np.linspace(0.0, width, 21)
    return np.array([(a, b) for b in rows for a in x])


def piecewise_displacement(y: np.ndarray, bounds: np.ndarray, strains: np.ndarray) -> np.ndarray:
    """u_y(Y) with u_y(0) = 0 and slope −ε_k in zone k (compression positive)."""
    u = np.zeros_like(y)
    for k, strain in enumerate(strains):
        u -= strain * np.clip(y - bounds[k], 0.0, bounds[k + 1] - bounds[k])
    return u


def test_slab_strains_of_a_piecewise_uniform_compression_are_exact():
    bounds = np.array([0.0, 100.0, 130.0, 200.0])
    strains = np.array([0.4, 0.1, 0.02])
    levels = np.array([0.0, 50.0, 100.0, 130.0, 165.0, 200.0])
    rows = np.unique(np.concatenate([np.linspace(0, 200, 41), levels]))
    nodes = grid_nodes(60.0, 200.0, rows)
    chosen = ring_direct.level_nodes(nodes[:, 1], levels, band_um=0.1)
    assert all(len(c) == 21 for c in chosen)
    result = ring_direct.slab_strains(nodes[:, 1], piecewise_displacement(nodes[:, 1], bounds, strains), levels,
                                      chosen)
    np.testing.assert_allclose(result, [0.4, 0.4, 0.1, 0.02, 0.02], rtol=0, atol=1e-13)
    # a band holding too few nodes falls back on the nearest ones
    chosen = ring_direct.level_nodes(nodes[:, 1], np.array([2.0]), band_um=0.1)
    assert len(chosen[0]) == ring_direct.MIN_NODES and np.all(np.abs(nodes[chosen[0], 1] - 2.0) <= 3.0)


def test_a_level_at_the_sections_edge_is_taken_at_the_edge():
    """Nodes scattered over a band that reaches to one side of the level only (the section's
    bottom): the line through their displacements gives the level's own, not the band middle's."""
    rng = np.random.default_rng(7)
    y = np.concatenate([[0.0], rng.uniform(0.0, 2.0, 40)])
    u = -0.5 - 0.3 * y
    assert ring_direct.level_displacement(y, u, 0.0) == pytest.approx(-0.5, abs=1e-13)
    assert np.mean(u) < -0.7  # the band's mean is not
    assert ring_direct.level_displacement(np.full(5, 3.0), np.arange(5.0), 3.0) == pytest.approx(2.0)


def linear_curve(name: str, modulus: float, porosity: float = 0.5) -> TissueCurve:
    strain = np.linspace(0.0, 0.5, 51)
    return TissueCurve(name, strain, modulus * strain, porosity)


MODULI = {"EW": 10.0, "TW": 40.0, "LW": 200.0}  # MPa: the tissues' linear loading curves


def write_direct_run(folder, geometry: TissueGeometry, zone_moduli: dict[str, float], stress_rate: float = 2.0,
                     frames: int = 6) -> None:
    """A P1 ring run folder made by hand: the zones of the geometry take ε_k = σ(t)/E_k under a plate
    stress σ = stress_rate·t, the plates the thickness-weighted mean (what a series of linear
    zones does); frames at evenly spaced times, history at 4× as many."""
    folder.mkdir()
    stem = folder / "ring"
    geometry.save(str(stem) + ".geometry.json")
    composition = ring_direct.ring_zones(geometry).composition
    bounds = np.concatenate([[composition.start_um[0]], composition.end_um])
    moduli = np.array([zone_moduli[t] for t in composition.tissue])
    box = geometry.bounding_box
    rows = np.unique(np.concatenate([np.linspace(box[0, 1], box[1, 1], 81), bounds,
                                     ring_direct.slab_levels(composition)[0]]))
    nodes = grid_nodes(box[1, 0], box[1, 1], rows)
    time = np.linspace(0.0, 1.0, 4 * frames + 1)
    stress = stress_rate * time
    thickness = np.diff(bounds)
    plates = np.array([np.sum(thickness * s / moduli) / np.sum(thickness) for s in stress])
    run_folder.write_history(folder / "history.csv", [{"step": k, "time_s": t, "strain": e, "stress_MPa": s}
                                                      for k, (t, e, s) in enumerate(zip(time, plates, stress))])
    (folder / "summary.json").write_text(json.dumps({"mesh": {"path": str(stem), "initial_porosity": 0.5}}))
    with h5py.File(folder / "fields.h5", "w") as h5:
        for k, t in enumerate(np.linspace(0.0, 1.0, frames)):
            u = np.zeros((len(nodes), 3))
            u[:, 1] = piecewise_displacement(nodes[:, 1], bounds, stress_rate * t / moduli)
            group = h5.create_group(f"frame{k:05d}")
            group.attrs["time"] = t
            group["displacement"] = u
            group["geometry"] = np.column_stack([nodes, np.zeros(len(nodes))]) + u


RING = [[0, 0, 1, 2, 2, 2, 2], [0, 0, 1, 2, 2, 2, 2]]
# the hand-made frames have a row of nodes on every level: a band that takes that row alone makes
# the slabs' strains exact even where a zone's strain jumps (a wider band averages across the jump)
BAND = 0.1


def test_a_ring_that_acts_in_series_matches_the_model(tmp_path):
    geometry = ring_geometry(RING)
    write_direct_run(tmp_path / "run", geometry, MODULI)
    curves = {name: linear_curve(name, modulus) for name, modulus in MODULI.items()}
    pressures = [0.3, 1.0, 1.7]
    rows, curve_rows, zones, _ = ring_direct.direct_comparison(tmp_path / "run", curves, pressures, band_um=BAND)
    assert zones.composition.tissue == ("EW", "TW", "LW")
    for row in rows:  # every zone, slab and the ring as a whole, at every pressure
        assert row["direct_strain"] == pytest.approx(row["model_strain"], abs=1e-12), row
    ew = [r for r in rows if r["kind"] == "zone" and r["tissue"] == "EW"]
    assert [r["model_strain"] for r in ew] == pytest.approx([p / 10.0 for p in pressures])
    assert [r["time_s"] for r in ew] == pytest.approx([p / 2.0 for p in pressures])
    model = [r for r in curve_rows if r["source"] == "model"]
    assert model[-1]["stress_MPa"] == pytest.approx(2.0)
    assert model[-1]["strain"] == pytest.approx(ring_profile(curves, zones.composition, 2.0).overall_strain)


def test_a_softer_zone_in_the_ring_shows_against_the_model(tmp_path):
    """The direct run's transition wood twice as soft as its curve: the comparison says so, zone by zone."""
    write_direct_run(tmp_path / "run", ring_geometry(RING), {**MODULI, "TW": 20.0})
    curves = {name: linear_curve(name, modulus) for name, modulus in MODULI.items()}
    rows, _, _, _ = ring_direct.direct_comparison(tmp_path / "run", curves, [1.0], band_um=BAND)
    zone = {r["tissue"]: r for r in rows if r["kind"] == "zone"}
    assert zone["TW"]["direct_strain"] == pytest.approx(2 * zone["TW"]["model_strain"], rel=1e-12)
    assert zone["EW"]["direct_strain"] == pytest.approx(zone["EW"]["model_strain"], abs=1e-12)
    ring = next(r for r in rows if r["kind"] == "ring")
    assert ring["direct_strain"] > ring["model_strain"]


def test_the_zones_cells_beside_the_sections_their_curves_came_from(tmp_path):
    """Each zone's cells in numbers, and those of the section the zone's curve was run on (found
    through that run's folder): the rectangles' lumen areas, walls and lumen fractions by hand."""
    write_direct_run(tmp_path / "run", ring_geometry(RING), MODULI)
    section = tmp_path / "ew_run"  # an EW curve run on a section of three EW cells in one file
    section.mkdir()
    ring_geometry([[0, 0, 0]]).save(str(section / "ew") + ".geometry.json")
    (section / "summary.json").write_text(json.dumps({"mesh": {"path": str(section / "ew"), "initial_porosity": 0.5}}))
    curves = {name: linear_curve(name, modulus) for name, modulus in MODULI.items()}
    curves["EW"] = TissueCurve("EW", curves["EW"].strain, curves["EW"].stress, 0.5, source=str(section))
    *_, cells = ring_direct.direct_comparison(tmp_path / "run", curves, [1.0], band_um=BAND)
    assert [(r["tissue"], r["source"]) for r in cells] == [("EW", "ring"), ("EW", "curve"), ("TW", "ring"),
                                                           ("LW", "ring")]
    counts = {0: 4, 1: 2, 2: 8}  # the cells of each class in RING's two files
    for row, c in zip([cells[0], cells[2], cells[3]], (0, 1, 2)):
        wall, lumen_t, lumen_r = CELLS[c]
        assert row["tracheids"] == counts[c]
        assert row["lumen_area_um2"] == pytest.approx(lumen_t * lumen_r, rel=1e-12)
        assert row["wall_thickness_um"] == pytest.approx(wall, rel=1e-12)
        assert row["lumen_fraction"] == pytest.approx(lumen_t * lumen_r / (FILE_WIDTH * (lumen_r + 2 * wall)), rel=1e-12)
        assert row["mork_index"] == pytest.approx(4 * wall / (lumen_t * lumen_r / (FILE_WIDTH - 2 * wall)), rel=1e-12)
    assert cells[1]["tracheids"] == 3 and cells[1]["lumen_area_um2"] == pytest.approx(26.0 * 26.0, rel=1e-12)
    # mixed cells: means of the areas and walls, Σ lumen / Σ outer (not a mean of ratios), the median Mork index
    mixed = ring_direct.cell_statistics(ring_geometry([[0, 0, 2]]))
    lumen = [CELLS[c][1] * CELLS[c][2] for c in (0, 0, 2)]
    outer = [FILE_WIDTH * (CELLS[c][2] + 2 * CELLS[c][0]) for c in (0, 0, 2)]
    assert mixed["lumen_area_um2"] == pytest.approx(np.mean(lumen), rel=1e-12)
    assert mixed["wall_thickness_um"] == pytest.approx((2 * 2.0 + 4.0) / 3, rel=1e-12)
    assert mixed["lumen_fraction"] == pytest.approx(sum(lumen) / sum(outer), rel=1e-12)
    assert mixed["lumen_fraction"] != pytest.approx(np.mean(np.divide(lumen, outer)), rel=1e-3)
    assert mixed["mork_index"] == pytest.approx(4 * 2.0 / (lumen[0] / (FILE_WIDTH - 4.0)), rel=1e-12)
    with pytest.raises(ValueError, match="mask"):
        ring_direct.cell_statistics(ring_geometry([[0, 0, 2]]), np.ones(2, dtype=bool))
    # given zones and a run whose tissue is gone: the comparison stands, without the cells
    composition = ring_direct.ring_zones(ring_geometry(RING)).composition
    (tmp_path / "run" / "ring.geometry.json").unlink()
    rows, _, zones, cells = ring_direct.direct_comparison(tmp_path / "run", curves, [1.0], composition, band_um=BAND)
    assert zones is None and cells == [] and rows


def test_pressures_beyond_the_run_are_nan(tmp_path):
    write_direct_run(tmp_path / "run", ring_geometry(RING), MODULI)
    curves = {name: linear_curve(name, modulus) for name, modulus in MODULI.items()}
    rows, _, _, _ = ring_direct.direct_comparison(tmp_path / "run", curves, [5.0], band_um=BAND)
    assert all(np.isnan(r["direct_strain"]) and np.isnan(r["time_s"]) for r in rows)
    from dolfdens.studies.figures import ring_strain_label

    assert ring_strain_label(rows[0]["direct_strain"]) == "pressure not reached"  # the legend, not "nan%"
    assert ring_strain_label(0.0123) == "ε = 1.2%"


def test_a_direct_run_needs_its_frames(tmp_path):
    write_direct_run(tmp_path / "run", ring_geometry(RING), MODULI)
    (tmp_path / "run" / "fields.h5").unlink()
    curves = {name: linear_curve(name, modulus) for name, modulus in MODULI.items()}
    with pytest.raises(InputError, match="fields.h5"):
        ring_direct.direct_comparison(tmp_path / "run", curves, [1.0], band_um=BAND)


def test_the_comparison_on_the_command_line_and_its_figure_from_its_tables(tmp_path, capsys):
    write_direct_run(tmp_path / "run", ring_geometry(RING), MODULI)
    strain = np.linspace(0.0, 0.5, 51)
    specs = []
    for name, modulus in MODULI.items():
        path = tmp_path / f"{name}.csv"
        path.write_text("strain,stress_MPa\n" + "".join(f"{e},{modulus * e}\n" for e in strain))
        specs += [f"{name}={path}"]
    porosity = [f"--porosity={name}=0.5" for name in MODULI]
    out = tmp_path / "cmp" / "ring.png"
    assert main(["ring-profile", "--curves", *specs, *porosity, "--direct", str(tmp_path / "run"), "--band", "0.1 um",
                 "--pressure", "0.5,1,1.5", "--out", str(out)]) == 0
    folder = out.parent
    assert {p.name for p in folder.iterdir()} == {"ring.png", "ring.csv", "ring_direct.png", "ring_direct.csv",
                                                 "ring_direct_curves.csv", "ring_direct_cells.csv"}
    # curves read from CSV files have no section to compare cells with: the ring's zones alone
    assert [(r["tissue"], r["source"]) for r in study_table.read_table(folder / "ring_direct_cells.csv")] == [
        ("EW", "ring"), ("TW", "ring"), ("LW", "ring")]
    rows = study_table.read_table(folder / "ring_direct.csv")
    assert max(abs(r["direct_strain"] - r["model_strain"]) for r in rows) < 1e-12
    digest = figures.tables_digest([folder / "ring_direct.csv", folder / "ring_direct_curves.csv"])
    assert figures.figure_tables(folder / "ring_direct.png") == digest
    (folder / "ring_direct.png").unlink()
    assert main(["ring-profile", "--from-tables", str(folder)]) == 0
    assert figures.figure_tables(folder / "ring_direct.png") == digest
    capsys.readouterr()
    assert main(["ring-profile", "--curves", *specs, *porosity, "--pressure", "1"]) == 2
    assert "--composition is needed" in capsys.readouterr().err
