"""Folding-pattern analytics (dolfdens.studies.folding) on constructed cases whose answer is known: a
grid of square cells with one weak row, first with lumen areas made up so that the collapse strains
are known in closed form, then (slow) a real P1 run of that grid, where the weak row must collapse
first and be the one compaction band."""
from __future__ import annotations

import csv
import json
import math
import pathlib
import shutil

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens.cli import main
from dolfdens.errors import InputError
from dolfdens.studies import figures, folding
from dolfdens.tissue.geometry import TissueGeometry, Tracheid

SIZE = 30.0  # skeleton cell, µm


def rounded_rectangle(x0, y0, x1, y1, radius, spacing=0.4):
    """Counter-clockwise rounded rectangle (µm) sampled about every ``spacing`` µm."""
    corners = [(x1 - radius, y0 + radius, -np.pi / 2), (x1 - radius, y1 - radius, 0.0),
               (x0 + radius, y1 - radius, np.pi / 2), (x0 + radius, y0 + radius, np.pi)]
    points = []
    for k, (cx, cy, a0) in enumerate(corners):
        arc = np.linspace(a0, a0 + np.pi / 2, 8)
        points.append(np.column_stack([cx + radius * np.cos(arc), cy + radius * np.sin(arc)]))
        following = corners[(k + 1) % 4]
        start = points[-1][-1]
        end = np.array([following[0] + radius * np.cos(following[2]), following[1] + radius * np.sin(following[2])])
        t = np.linspace(0, 1, max(int(np.linalg.norm(end - start) / spacing), 1) + 1)[1:-1, None]
        points.append(start + t * (end - start))
    return np.vstack(points)


def grid_geometry(files=3, rows=3, wall=3.0, weak_row=1, weak_wall=1.5, cml=0.35, attributes=True) -> TissueGeometry:
    """``files`` × ``rows`` square tracheids (30 µm skeleton cells, t_wall ``wall``), row ``weak_row``
    with thinner walls; ids 1 + row·files + file."""
    tracheids = []
    for r in range(rows):
        for f in range(files):
            x0, y0 = f * SIZE, r * SIZE
            t = weak_wall if r == weak_row else wall
            outer = rounded_rectangle(x0 + cml, y0 + cml, x0 + SIZE - cml, y0 + SIZE - cml, 2.0)
            lumen = rounded_rectangle(x0 + t, y0 + t, x0 + SIZE - t, y0 + SIZE - t, 1.5)
            tracheids.append(Tracheid(1 + r * files + f, outer, lumen, t, {"file": f, "row": r} if attributes else {}))
    outline = rounded_rectangle(0, 0, files * SIZE, rows * SIZE, 2.0 + cml)
    return TissueGeometry(tracheids, [outline], cml_thickness=cml, provenance={"kind": "weak-row test"})


def synthetic_areas(geometry, strain, collapse_at):
    """Lumen areas whose ratio falls linearly, r = 1 − 0.7 ε / ε_c, reaching the 0.3 threshold exactly at
    ε_c (ε_c = inf: stays at 1), floored at 0.05."""
    a0 = geometry.lumen_areas
    c = np.array([collapse_at.get(t.id, np.inf) for t in geometry.tracheids])
    ratio = np.clip(1.0 - 0.7 * strain[:, None] / c[None, :], 0.05, 1.0)
    return ratio * a0


# the weak row (ids 4, 5, 6) goes first within 0.02 of strain; the others one by one, far apart
COLLAPSES = {5: 0.12, 4: 0.13, 6: 0.14, 2: 0.31, 8: 0.40, 7: 0.52}


def test_collapse_strains_order_and_the_band_of_the_weak_row():
    geometry = grid_geometry()
    strain = np.linspace(0.0, 0.6, 37)  # coarse outputs: the crossing is interpolated between them
    areas = synthetic_areas(geometry, strain, COLLAPSES)
    analysis = folding.analyse(strain, areas, geometry.ids, geometry)
    expected = np.array([COLLAPSES.get(i, np.nan) for i in geometry.ids])
    # the ratio is linear in ε between outputs, so the interpolated crossing is exact
    assert np.allclose(analysis.collapse_strain, expected, atol=1e-12, equal_nan=True)
    order = {int(i): int(o) for i, o in zip(analysis.ids, analysis.order)}
    assert [i for i, _ in sorted(((i, o) for i, o in order.items() if o), key=lambda p: p[1])] == [5, 4, 6, 2, 8, 7]
    assert order[1] == order[3] == order[9] == 0
    assert analysis.row_source == "attributes" and analysis.n_rows == 3
    # exactly one band: the weak row, formed when its second cell of three collapses (fraction 0.5)
    assert len(analysis.bands) == 1
    band = analysis.bands[0]
    assert band.row == 1 and sorted(band.cells) == [4, 5, 6] and band.row_cells == 3
    assert band.formation_strain == pytest.approx(0.13, abs=1e-12)
    assert band.first_collapse_strain == pytest.approx(0.12, abs=1e-12)
    assert band.position_y_um == pytest.approx(1.5 * SIZE, abs=1e-6)  # the row's centre line
    assert band.orientation_deg == pytest.approx(0.0, abs=1e-6)  # a horizontal (tangential) row
    # a window of 0.2 lets row 2 qualify too (8 and 7 collapse 0.12 apart); row 0 has one collapse of
    # three, below the half it needs; a full-row fraction keeps only complete rows
    wide = folding.analyse(strain, areas, geometry.ids, geometry, folding.FoldingSettings(window=0.2))
    assert [b.row for b in wide.bands] == [1, 2]
    full = folding.analyse(strain, areas, geometry.ids, geometry, folding.FoldingSettings(fraction=1.0))
    assert [b.row for b in full.bands] == [1]


def test_rows_clustered_from_centroids_match_the_attributes():
    geometry = grid_geometry(files=4, rows=5, weak_row=2, attributes=False)
    rows, files, source = folding.tracheid_rows(geometry, geometry.ids)
    assert source == "clustered"
    assert np.array_equal(rows, (geometry.ids - 1) // 4)
    assert np.all(files == -1)


def test_row_strain_and_localisation_index_against_hand_computed_values():
    """Per-row strain = lost lumen area / outer area of the row. When one row alone loses area, the
    row strains are (0, …, x, …, 0): mean x/n, population std x√(n − 1)/n, so the coefficient of
    variation is √(n − 1) whatever x. When every lumen loses the same fraction s, row r has the strain
    s·ΣA_lumen/ΣA_outer of its cells."""
    geometry = grid_geometry(files=2, rows=4)
    strain = np.linspace(0, 0.3, 7)
    a0 = geometry.lumen_areas
    rows = (geometry.ids - 1) // 2
    outer = np.array([t.outer_area for t in geometry.tracheids])
    one_row = np.tile(a0, (len(strain), 1))
    one_row[:, rows == 1] *= (1 - 2 * strain[:, None])
    analysis = folding.analyse(strain, one_row, geometry.ids, geometry)
    assert np.isnan(analysis.localisation[0])  # nothing lost yet
    assert analysis.localisation[-1] == pytest.approx(math.sqrt(4 - 1), rel=1e-12)
    assert analysis.row_strain[-1, 1] == pytest.approx(2 * 0.3 * a0[rows == 1].sum() / outer[rows == 1].sum(), rel=1e-12)
    uniform = folding.analyse(strain, a0[None, :] * (1 - strain[:, None]), geometry.ids, geometry)
    per_row = np.array([0.3 * a0[rows == r].sum() / outer[rows == r].sum() for r in range(4)])
    assert np.allclose(uniform.row_strain[-1], per_row, rtol=1e-12)
    assert uniform.localisation[-1] == pytest.approx(per_row.std() / per_row.mean(), rel=1e-12)
    assert uniform.localisation[-1] < 0.1 * analysis.localisation[-1]  # far less localised


def test_settings_and_inputs_are_checked():
    with pytest.raises(InputError, match="threshold"):
        folding.FoldingSettings(threshold=1.2)
    with pytest.raises(InputError, match="unknown key 'thresold'"):
        folding.FoldingSettings.from_dict({"thresold": 0.2})
    geometry = grid_geometry(files=1, rows=2)
    with pytest.raises(InputError, match="not tracheids"):
        folding.analyse(np.zeros(2), np.ones((2, 2)), np.array([1, 99]), geometry)


def fake_run(folder: pathlib.Path, geometry: TissueGeometry, strain, areas, ids):
    """A run folder with what the analytics read: lumens.csv (columns in the given id order) and a
    summary.json pointing to the mesh stem whose geometry is saved next to it."""
    folder.mkdir(parents=True)
    stem = folder / "mesh" / "grid"
    geometry.save(stem.with_name("grid.geometry.json"))
    (folder / "summary.json").write_text(json.dumps({"status": "finished", "mesh": {"path": str(stem)}}))
    with open(folder / "lumens.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time_s", "strain"] + [f"lumen_{i}_area_um2" for i in ids])
        for k, s in enumerate(strain):
            writer.writerow([0.1 * k, s, *areas[k]])


def test_run_folder_analytics_tables_and_collapse_map(tmp_path):
    geometry = grid_geometry()
    strain = np.linspace(0.0, 0.6, 25)
    areas = synthetic_areas(geometry, strain, COLLAPSES)
    order = np.array([3, 6, 2, 1, 9, 5, 4, 8, 7])  # lumens.csv lists lumens in the contact loops' order
    index = [list(geometry.ids).index(i) for i in order]
    fake_run(tmp_path / "run", geometry, strain, areas[:, index], order)
    analysis = folding.analyse_run(tmp_path / "run")
    assert list(analysis.ids) == list(order)
    assert analysis.collapse_strain[list(order).index(8)] == pytest.approx(0.40, abs=1e-12)
    paths = folding.write_tables(analysis, tmp_path / "run")
    with open(paths[1]) as handle:
        bands = list(csv.DictReader(handle))
    assert len(bands) == 1 and bands[0]["row"] == "1" and sorted(bands[0]["tracheids"].split()) == ["4", "5", "6"]
    with open(paths[0]) as handle:
        cells = {int(r["tracheid"]): r for r in csv.DictReader(handle)}
    assert cells[5]["collapse_order"] == "1" and cells[1]["collapse_strain"] == "" and cells[6]["band"] == "1"
    assert float(cells[4]["initial_lumen_area_um2"]) == pytest.approx(geometry.tracheid(4).lumen_area, rel=1e-5)
    picture = figures.collapse_map(tmp_path / "run" / "collapse_map.png", analysis, geometry)
    assert picture.stat().st_size > 10_000
    # the folding.json beside the tables has no geometry without one given: nothing to draw a map on
    with pytest.raises(InputError, match="names no tissue geometry"):
        figures.folding_figures(tmp_path / "run")
    summary = folding.summary_figures(analysis, (0.3,))
    assert summary["bands"] == 1 and summary["first_collapse_id"] == 5 and summary["collapsed_cells"] == 6


@pytest.mark.slow
def test_real_p1_run_collapses_the_weak_row_first(tmp_path):
    """A 3 × 3 grid of square tracheids with one row of half-thick walls (1.5 µm against 3 µm) pressed
    by P1 to 24 % strain (fast: 0.2 s, so the loading is dynamic, which does not matter for the order):
    the weak row's lumens go below 30 % of their area first and form the only compaction band."""
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.protocols import runner
    from dolfdens.protocols.config import config_from_dict

    geometry = grid_geometry()
    geometry.check()
    mesh_tissue(geometry, size_um=2.0, out=tmp_path / "grid", comm=MPI.COMM_SELF)
    config = config_from_dict({
        "tissue": {"mesh": str(tmp_path / "grid")}, "protocol": {"strain": 0.24},
        "numerics": {"step_time": "0.2 s", "outputs": 40, "target_time_increment": "6e-5 s",
                     "mass_damping": "20 1/s"},
        "output": {"field_frames": 0, "snapshot_strains": [], "plots": False}})
    result = runner.run(config, tmp_path / "run", MPI.COMM_SELF)
    assert result.status == "finished", result.summary["reason"]
    analysis = folding.analyse_run(tmp_path / "run")
    collapsed = {int(i) for i, c in zip(analysis.ids, analysis.collapse_strain) if np.isfinite(c)}
    assert collapsed == {4, 5, 6}
    first = int(analysis.ids[np.nanargmin(analysis.collapse_strain)])
    assert first in (4, 5, 6)
    assert len(analysis.bands) == 1 and analysis.bands[0].row == 1
    assert analysis.bands[0].position_y_um == pytest.approx(45.0, abs=1.0)
    assert abs(analysis.bands[0].orientation_deg) < 5.0
    # the weak row took most of the densification: its row strain is the largest by far
    final = analysis.row_strain[-1]
    assert np.argmax(final) == 1 and final[1] > 3 * max(final[0], final[2])


def test_folding_figures_are_drawn_from_the_tables_and_again_from_a_copy(tmp_path):
    """dolfdens folding writes the tables and draws both figures from them; the figures carry the
    tables' hashes; a copy of the tables elsewhere (the geometry where folding.json says) draws the
    same; a changed geometry or table is found."""
    geometry = grid_geometry()
    strain = np.linspace(0.0, 0.6, 25)
    fake_run(tmp_path / "run", geometry, strain, synthetic_areas(geometry, strain, COLLAPSES), geometry.ids)
    out = tmp_path / "analysis"
    assert main(["folding", str(tmp_path / "run"), "--out", str(out)]) == 0
    tables = [out / name for name in folding.TABLES]
    digest = figures.tables_digest(tables)
    assert {p.name for p in out.glob("*.png")} == {figures.COLLAPSE_MAP, figures.LOCALISATION}
    assert all(figures.figure_tables(p) == digest for p in out.glob("*.png"))
    # read back: the same analysis to the tables' six digits
    analysis = folding.analyse_run(tmp_path / "run")
    again, geometry_path = folding.read_tables(out)
    assert geometry_path == (tmp_path / "run" / "mesh" / "grid.geometry.json").resolve()
    assert list(again.ids) == list(analysis.ids) and list(again.order) == list(analysis.order)
    np.testing.assert_allclose(again.collapse_strain, analysis.collapse_strain, rtol=1e-5)
    np.testing.assert_allclose(again.localisation, analysis.localisation, rtol=1e-5)
    np.testing.assert_allclose(again.row_y_um, analysis.row_y_um, rtol=1e-5)
    assert [b.cells for b in again.bands] == [b.cells for b in analysis.bands]
    assert again.settings == analysis.settings and again.row_source == analysis.row_source
    # the tables copied into another folder next to the run: drawn again, same hashes
    copy = tmp_path / "copy"
    copy.mkdir()
    for table in tables:
        shutil.copy(table, copy)
    assert main(["folding", "--from-tables", str(copy)]) == 0
    assert all(figures.figure_tables(copy / name) == digest for name in (figures.COLLAPSE_MAP, figures.LOCALISATION))
    # a geometry that changed since is refused
    geometry.tracheids[0].wall_thickness += 0.1
    geometry.save(tmp_path / "run" / "mesh" / "grid.geometry.json")
    with pytest.raises(InputError, match="not the geometry the folding analysis"):
        figures.folding_figures(copy)


def test_a_p3_run_is_analysed_against_its_temperature(tmp_path):
    """A self-densifying section's height need not shrink monotonically while its lumens close (on
    the P3 latewood section it recovers from 6.9 to 2.8 %), its temperature ramps steadily. Lumen
    areas made to cross the 0.3 ratio at known temperatures, linearly in T, with a strain that rises
    and falls: against temperature the collapse temperatures are exact, the band window is a tenth
    of the temperature range (4 °C), and the tables, folding.json and figures say °C."""
    geometry = grid_geometry()
    steps = np.arange(25)
    temperature = 40.0 * steps / 24
    strain = 0.1 * np.sin(np.pi * steps / 24)
    at = {5: 8.0, 4: 9.0, 6: 10.0, 2: 25.0, 8: 30.0, 7: 38.0}
    fake_run(tmp_path / "run", geometry, strain, synthetic_areas(geometry, temperature, at), geometry.ids)
    with pytest.raises(InputError, match="no temperature"):
        folding.analyse_run(tmp_path / "run", against="temperature")
    with open(tmp_path / "run" / "history.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["step", "time_s", "strain", "temperature_C"])
        for k in steps:
            writer.writerow([k, 0.1 * k, strain[k], temperature[k]])
    assert folding.default_window(tmp_path / "run", "temperature") == pytest.approx(4.0)
    settings = folding.FoldingSettings(window=folding.default_window(tmp_path / "run", "temperature"))
    analysis = folding.analyse_run(tmp_path / "run", settings, against="temperature")
    ids = list(analysis.ids)
    for tracheid, collapse in at.items():
        assert analysis.collapse_strain[ids.index(tracheid)] == pytest.approx(collapse, abs=1e-9)
    assert [analysis.order[ids.index(t)] for t in (5, 4, 6, 2, 8, 7)] == [1, 2, 3, 4, 5, 6]
    assert len(analysis.bands) == 1 and analysis.bands[0].row == 1
    assert analysis.bands[0].formation_strain == pytest.approx(9.0, abs=1e-9)
    # against the strain the same run misorders the late collapses (the strain is falling then)
    by_strain = folding.analyse_run(tmp_path / "run")
    assert by_strain.order[ids.index(7)] < by_strain.order[ids.index(8)]
    out = tmp_path / "analysis"
    assert main(["folding", str(tmp_path / "run"), "--against", "temperature", "--out", str(out)]) == 0
    with open(out / "folding_tracheids.csv") as handle:
        assert "collapse_temperature_C" in next(csv.reader(handle))
    assert json.loads((out / "folding.json").read_text())["measure"] == "temperature"
    again, _ = folding.read_tables(out)
    assert again.measure.name == "temperature"
    np.testing.assert_allclose(again.collapse_strain, analysis.collapse_strain, rtol=1e-5)
    assert {p.name for p in out.glob("*.png")} == {figures.COLLAPSE_MAP, figures.LOCALISATION}
    with pytest.raises(InputError, match="choose one of strain, temperature"):
        folding.analyse_run(tmp_path / "run", against="pressure")
    # a study's table takes the P3 run's folding figures against its temperature
    from dolfdens.studies import study_table

    figures_row = folding.summary_figures(analysis, (0.3,))
    assert figures_row["first_collapse_temperature_C"] == pytest.approx(8.0, abs=1e-9)
    assert figures_row["first_band_temperature_C"] == pytest.approx(9.0, abs=1e-9)
    assert "first_collapse_strain" not in figures_row and "localisation@0.3" not in figures_row
    row = study_table.run_folder_row(tmp_path / "run", (0.3,))
    assert row["first_collapse_temperature_C"] == pytest.approx(8.0, abs=1e-9) and row["bands"] == 1
