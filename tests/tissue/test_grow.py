"""In-silico growth (dolfdens.tissue.grow): reproducibility, radial files, calibrated statistics."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dolfdens import __version__
from dolfdens.errors import InputError
from dolfdens.tissue import descriptors, polygons
from dolfdens.tissue.geometry import TissueGeometry
from dolfdens.tissue.grow import CALIBRATED, GrowthParameters, default_parameters, grow_tissue


def chord_width(polygon: np.ndarray, y: float) -> float:
    """Length of the horizontal chord of a convex-ish closed polygon at height y (µm)."""
    p, q = polygon, np.roll(polygon, -1, axis=0)
    crossing = (p[:, 1] - y) * (q[:, 1] - y) < 0
    t = (y - p[crossing, 1]) / (q[crossing, 1] - p[crossing, 1])
    x = p[crossing, 0] + t * (q[crossing, 0] - p[crossing, 0])
    return float(x.max() - x.min())


def test_same_seed_same_tissue_other_seed_other_tissue():
    a = grow_tissue("EW", (3, 4), 7)
    b = grow_tissue("EW", (3, 4), 7)
    c = grow_tissue("EW", (3, 4), 8)
    assert len(a.tracheids) == 12
    for s, t in zip(a.tracheids, b.tracheids):
        assert np.array_equal(s.outer, t.outer) and np.array_equal(s.lumen, t.lumen)
    assert np.array_equal(a.outlines[0], b.outlines[0])
    assert not np.allclose(a.lumen_areas, c.lumen_areas)


def test_cells_of_a_radial_file_share_their_width():
    """With straight radial walls the outer perimeter of every cell of file j is W_j − 2·t_CML
    wide at its mid-height (the undulating shear moves points along x only, so horizontal chords
    keep their length)."""
    g = grow_tissue("TW", (5, 6), 3, params=dataclasses.replace(default_parameters("TW"), radial_wall_tilt_sd_deg=0.0))
    files = np.array([t.attributes["file"] for t in g.tracheids])
    widths = np.array([chord_width(t.outer, t.centroid[1]) for t in g.tracheids])
    for j in range(5):
        in_file = widths[files == j]
        assert np.ptp(in_file) < 1e-2, in_file
        assert in_file[0] == pytest.approx(g.tracheids[np.argmax(files == j)].attributes["file_width_um"]
                                           - 2 * g.cml_thickness, abs=1e-2)
    file_widths = [widths[files == j][0] for j in range(5)]
    assert np.std(file_widths) > 0.5  # files differ


def test_wavy_radial_walls_lean_by_the_set_spread_and_keep_the_file_widths():
    """The wavy walls' lumen sides lean by about three quarters of the segments' slope spread
    (a side's middle half averages over its bends; 0.70–0.82 measured over seeds and tissues),
    and they only move the walls: every file keeps its width on average (the displacements have
    mean zero) and the lumens their areas within a few per cent."""
    from dolfdens.tissue import descriptors

    straight, wavy = (grow_tissue("EW", (10, 8), 4, params=dataclasses.replace(default_parameters("EW"),
                                                                              radial_wall_tilt_sd_deg=tilt))
                      for tilt in (0.0, 12.0))
    lean = descriptors.describe_geometry(wavy).radial_wall_tilt_sd_deg
    assert 0.65 * 12 < lean < 0.85 * 12
    assert descriptors.describe_geometry(straight).radial_wall_tilt_sd_deg < 2.0
    files = np.array([t.attributes["file"] for t in wavy.tracheids])
    for g in (straight, wavy):
        widths = np.array([chord_width(t.outer, t.centroid[1]) for t in g.tracheids])
        nominal = np.array([t.attributes["file_width_um"] for t in g.tracheids]) - 2 * g.cml_thickness
        assert np.mean(widths - nominal) == pytest.approx(0.0, abs=0.5)
    ratio = wavy.lumen_areas / straight.lumen_areas
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.02) and np.std(ratio) < 0.12
    wavy.check(min_wall_um=0.5)


def test_geometry_is_valid_and_cml_has_the_designed_thickness():
    for tissue in ("EW", "TW", "LW"):
        g = grow_tissue(tissue, (3, 3), 11)
        g.check(min_wall_um=0.5)
        straight = grow_tissue(tissue, (3, 3), 11, params=dataclasses.replace(default_parameters(tissue),
                                                                              radial_wall_tilt_sd_deg=0.0))
        # every wall is at least t_wall − t_CML thick (the corners are rounded to keep it so);
        # wavy walls move rigidly with their boundary, thinned only by the cosine of their slope
        # (1.5 % at the 10° spread, 6 % on the steepest segments, 2.5 spreads out)
        for t, s in zip(g.tracheids, straight.tracheids):
            gap = polygons.distance_to_polygon(s.outer, s.lumen).min()
            assert gap == pytest.approx(s.wall_thickness - g.cml_thickness, rel=0.01, abs=0.01)
            gap = polygons.distance_to_polygon(t.outer, t.lumen).min()
            assert 0.93 * (t.wall_thickness - g.cml_thickness) < gap < 1.001 * (t.wall_thickness - g.cml_thickness)
        # the outline lies t_CML outside the outermost outer perimeters (never closer), and two
        # neighbouring tracheids are 2·t_CML apart (with wavy walls thinned by their slope)
        for tissue_, exact in ((straight, True), (g, False)):
            outline = tissue_.outlines[0]
            gaps = np.array([polygons.distance_to_polygon(outline, t.outer).min() for t in tissue_.tracheids])
            a, b = tissue_.tracheid(1), tissue_.tracheid(2)  # neighbours in the bottom row
            between = polygons.distance_to_polygon(b.outer, a.outer).min()
            if exact:  # to 0.015 µm where tilted cross walls meet the rounded outline corners
                assert gaps.min() == pytest.approx(g.cml_thickness, abs=0.015)
                assert between == pytest.approx(2 * g.cml_thickness, abs=0.01)
            else:  # the shear of a steep segment thins the layer most across rounded corners
                assert 0.8 * g.cml_thickness < gaps.min() < 1.01 * g.cml_thickness
                assert 0.8 * 2 * g.cml_thickness < between < 1.01 * 2 * g.cml_thickness
    ring = grow_tissue("EW", (3, 6), 2, ring=True)
    ring.check(min_wall_um=0.5)


def test_large_samples_match_the_calibrated_means():
    """Means of 1000 grown cells (the five inner rows of 200 files of 7: the cells at the two faces
    are made taller to keep the faces flat, so they are not draws) against the data means of each
    tissue type.

    Wall thickness is sampled directly: within 3 %. The lumen area is L_T·L_R with the file width
    and L_R drawn independently, while in the data they correlate a little (|r| < 0.25), which
    biases the mean area by up to 4 % (LW: −3.6 %); with the sampling spread of 200 file widths
    the tolerance is 6 % for EW and TW, 10 % for LW.
    """
    data_area = {"EW": 1000.3, "TW": 569.4, "LW": 141.0}  # CA means of the classes (test_morphometry)
    tolerance = {"EW": 0.06, "TW": 0.06, "LW": 0.10}
    means = {}
    for tissue in ("EW", "TW", "LW"):
        g = grow_tissue(tissue, (200, 7), 2024)
        drawn = ~descriptors.face_cells(g)
        assert drawn.sum() == 1000
        means[tissue] = (g.lumen_areas[drawn].mean(), g.wall_thicknesses[drawn].mean())
        assert means[tissue][0] == pytest.approx(data_area[tissue], rel=tolerance[tissue])
        assert means[tissue][1] == pytest.approx(CALIBRATED[tissue]["wall_thickness_mean"], rel=0.03)
        # the grown lumen reaches its drawn area (exactly with straight walls, rounded corners
        # included; the wavy walls change it by a few per cent, zero on average)
        target = np.array([t.attributes["lumen_area_target_um2"] for t in g.tracheids])
        assert np.mean(g.lumen_areas / target) == pytest.approx(1.0, abs=0.01)
        straight = grow_tissue(tissue, (20, 5), 2024, params=dataclasses.replace(default_parameters(tissue),
                                                                                  radial_wall_tilt_sd_deg=0.0))
        target = np.array([t.attributes["lumen_area_target_um2"] for t in straight.tracheids])
        assert straight.lumen_areas == pytest.approx(target, rel=2e-3)
    assert means["EW"][0] > means["TW"][0] > means["LW"][0]
    assert means["EW"][1] < means["TW"][1] < means["LW"][1]


def test_ring_grows_from_earlywood_to_latewood():
    # 2160 drawn cells in the 18 inner rows (the face rows are made taller to keep the faces
    # flat): the thirds differ by > 4 standard errors
    g = grow_tissue("EW", (120, 20), 5, ring=True)
    rows = np.array([t.attributes["row"] for t in g.tracheids])
    area = np.array([g.lumen_areas[rows == k].mean() for k in range(1, 19)])
    wall = np.array([g.wall_thicknesses[rows == k].mean() for k in range(1, 19)])
    thirds_area = area.reshape(3, 6).mean(axis=1)
    thirds_wall = wall.reshape(3, 6).mean(axis=1)
    assert thirds_area[0] > thirds_area[1] > thirds_area[2]
    assert thirds_wall[0] < thirds_wall[1] < thirds_wall[2]
    assert area[-1] < 0.3 * area[0]  # the last rows are latewood
    assert g.provenance["tissue"] == "ring" and g.provenance["ring"] is True


def test_provenance_and_round_trip(tmp_path):
    params = dataclasses.replace(default_parameters("LW"), stagger=0.0, undulation_amplitude=0.0)
    g = grow_tissue("LW", (2, 3), 9, params=params)
    p = g.provenance
    assert p["tissue"] == "LW" and p["cells"] == [2, 3] and p["seed"] == 9 and p["dolfdens_version"] == __version__
    assert p["parameters"]["stagger"] == 0.0
    loaded = TissueGeometry.load(g.save(tmp_path / "geometry.json"))
    assert loaded.provenance["parameters"]["radial_lumen_width_mean"] == CALIBRATED["LW"]["radial_lumen_width_mean"]
    assert loaded.lumen_areas == pytest.approx(g.lumen_areas, rel=1e-6)  # stored to 1e-6 µm
    # without stagger the files start level: the bottom row's lowest points agree to the tilt
    bottoms = [g.tracheid(i).outer[:, 1].min() for i in (1, 2)]
    assert abs(bottoms[0] - bottoms[1]) < 2.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(tissue="XW"), "tissue"), (dict(cells=(0, 3)), "cells"), (dict(cells=(2.5, 3)), "cells"),
    (dict(cells="4x4"), "cells"), (dict(seed=-1), "seed"), (dict(seed=1.5), "seed"),
])
def test_bad_input_is_refused(kwargs, match):
    arguments = dict(tissue="EW", cells=(2, 2), seed=1) | kwargs
    with pytest.raises(InputError, match=match):
        grow_tissue(**arguments)


def test_bad_parameters_are_refused():
    with pytest.raises(InputError, match="log_correlation"):
        GrowthParameters(**{**CALIBRATED["EW"], "log_correlation": 1.0})
    with pytest.raises(InputError, match="wall thickness"):
        GrowthParameters(**{**CALIBRATED["EW"], "wall_thickness_mean": 0.3})
    with pytest.raises(InputError, match="no room"):
        GrowthParameters(**{**CALIBRATED["EW"], "file_width_sd": 20.0})


@pytest.mark.parametrize("tissue", ["EW", "TW", "LW"])
def test_a_periodic_tile_tiles_the_plane(tissue):
    """A periodic tile encloses exactly one period W·H, every point of its outline has an image one
    lattice vector away on the outline again (opposite sides match, to round-off), and its
    files are all one period tall; the mesher cuts its outline into pieces that pair up."""
    from dolfdens.meshing.gmsh_tissue import periodic_pieces

    g = grow_tissue(tissue, (4, 5), 3, periodic=True)
    g.check(min_wall_um=0.5)
    W, H = g.provenance["periodic"]["period_um"]
    outline = g.outlines[0]
    assert polygons.area(outline) == pytest.approx(W * H, rel=1e-12)
    lattice = [np.array([i * W, j * H]) for i in (-1, 0, 1) for j in (-1, 0, 1) if i or j]
    for point in outline[::3]:
        images = [polygons.distance_to_polygon(outline, (point + t)[None])[0] for t in lattice]
        assert min(images) < 1e-9
    pieces, pairs = periodic_pieces(outline, (W, H), np.array(g.provenance["periodic"]["split_points_um"]))
    assert 2 * len(pairs) == len(pieces)
    for slave, master, t in pairs:
        assert np.allclose(outline[pieces[slave]][[0, -1]], outline[pieces[master]][[-1, 0]] + t, atol=1e-9)
    # the same seed without --periodic is another tissue, and a straight one is not a tile
    assert "periodic" not in grow_tissue(tissue, (4, 5), 3).provenance


def test_periodic_pieces_refuse_an_outline_that_is_not_a_tile():
    from dolfdens.meshing.gmsh_tissue import periodic_pieces

    g = grow_tissue("EW", (3, 3), 3)  # a section with rounded corners: nothing to cut it at
    with pytest.raises(InputError, match="no corner and no split point.*not a tile"):
        periodic_pieces(g.outlines[0], (100.0, 120.0), np.zeros((0, 2)))
    square = np.array([[0, 0], [100, 0], [100, 100], [0, 100], [0, 50.0]])  # cut at its corners, but 100 µm wide
    with pytest.raises(InputError, match="no image on the opposite side.*not a tile"):
        periodic_pieces(square, (100.0, 120.0), np.zeros((0, 2)))


def _face_heights(g: TissueGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The highest point of each file's last cell and the lowest of its first (µm)."""
    rows = np.array([t.attributes["row"] for t in g.tracheids])
    top = np.array([t.outer[:, 1].max() for t, r in zip(g.tracheids, rows) if r == rows.max()])
    bottom = np.array([t.outer[:, 1].min() for t, r in zip(g.tracheids, rows) if r == 0])
    return top, bottom


@pytest.mark.parametrize("tissue", ["EW", "TW", "LW"])
def test_the_faces_the_plates_bear_on_are_flat_and_the_files_stay_staggered(tissue):
    """By default every file ends at the same height at the top and the bottom (files too far
    from the mean height drawn again, the lumens scaled, the end cells taking up the stagger), so
    plates meet all files at once; inside, the cross walls of neighbouring files stay offset.
    Without ``flatten`` latewood files, mostly wall, end tens of µm apart (the measure would
    catch that)."""
    for seed in (1, 2):
        g = grow_tissue(tissue, (6, 6), seed)
        g.check(min_wall_um=0.5)
        top, bottom = _face_heights(g)
        assert np.ptp(top) < 1e-6 and np.ptp(bottom) < 1e-6
        outline = g.outlines[0]
        assert outline[:, 1].max() == pytest.approx(top[0] + g.cml_thickness, abs=1e-6)
        # the cross wall above the first row: staggered from file to file
        rows = np.array([t.attributes["row"] for t in g.tracheids])
        second = np.array([t.outer[:, 1].min() for t, r in zip(g.tracheids, rows) if r == 1])
        assert np.ptp(second) > 0.1 * np.mean(top - bottom) / 6
    ragged = grow_tissue(tissue, (6, 6), 1, params=dataclasses.replace(default_parameters(tissue), flatten=False))
    top, _ = _face_heights(ragged)
    if tissue == "LW":
        assert np.ptp(top) > 10.0
    assert np.ptp(top) > 1.0
