"""Polygon helpers and the versioned tissue geometry format."""
from __future__ import annotations

import json

import numpy as np
import pytest

from dolfdens.errors import InputError
from dolfdens.tissue import polygons
from dolfdens.tissue.geometry import TissueGeometry, Tracheid


def circle(radius, center=(0.0, 0.0), n=400):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)])


def square(half, center=(0.0, 0.0)):
    cx, cy = center
    return np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half]])


def test_polygon_measures_against_closed_forms():
    sq = square(1.0, (2.0, 3.0))
    assert polygons.area(sq) == pytest.approx(4.0)
    assert polygons.signed_area(sq[::-1]) == pytest.approx(-4.0)
    assert polygons.perimeter(sq) == pytest.approx(8.0)
    assert polygons.centroid(sq) == pytest.approx([2.0, 3.0])
    # inscribed 400-gon of a unit circle: area n/2 sin(2π/n)
    assert polygons.area(circle(1.0)) == pytest.approx(200 * np.sin(2 * np.pi / 400), rel=1e-12)


def test_simplicity_containment_and_distance():
    bow_tie = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float)
    assert not polygons.is_simple(bow_tie)
    assert polygons.is_simple(square(1.0)) and polygons.is_simple(circle(1.0))
    inside = polygons.contains_points(square(1.0), np.array([[0, 0], [0.99, 0], [1.01, 0]]))
    assert inside.tolist() == [True, True, False]
    assert polygons.distance_to_polygon(square(1.0), np.array([[0.0, 0.0], [3.0, 0.0]])) == pytest.approx([1.0, 2.0])
    assert polygons.curves_cross(square(1.0), square(1.0, (1.5, 0.3)))
    assert not polygons.curves_cross(square(1.0), square(1.0, (2.5, 0)))


def one_cell_geometry(lumen_half=4.0, outer_half=5.0):
    cell = Tracheid(1, square(outer_half), square(lumen_half)[::-1], wall_thickness=outer_half - lumen_half + 0.35)
    return TissueGeometry([cell], square(outer_half + 0.35), provenance={"kind": "test"})


def test_round_trip_keeps_everything(tmp_path):
    geometry = one_cell_geometry()
    path = geometry.save(tmp_path / "geometry.json")
    data = json.loads(path.read_text())
    assert data["format"] == "dolfdens-tissue-geometry" and data["version"] == 1
    assert data["tracheids"][0]["lumen_area_um2"] == pytest.approx(64.0)
    loaded = TissueGeometry.load(path)
    assert loaded.tracheids[0].lumen_area == pytest.approx(64.0)
    assert polygons.signed_area(loaded.tracheids[0].lumen) > 0  # stored counter-clockwise
    assert loaded.porosity == pytest.approx(64.0 / 5.35 ** 2 / 4)
    loaded.check(min_wall_um=0.5)


def test_checks_name_the_tracheid():
    with pytest.raises(InputError, match="tracheid 1: wall is 1 µm"):
        one_cell_geometry().check(min_wall_um=1.5)
    bad = one_cell_geometry(lumen_half=5.5)
    with pytest.raises(InputError, match="tracheid 1: lumen is not inside"):
        bad.check()
    twin = one_cell_geometry()
    twin.tracheids.append(Tracheid(2, square(5.0, (3.0, 0.0)), square(4.0, (3.0, 0.0)), 1.35))
    twin.outlines = [square(20.0)]
    with pytest.raises(InputError, match="tracheids 1 and 2 overlap"):
        twin.check()


def test_bad_files_give_clear_errors(tmp_path):
    (tmp_path / "g.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(InputError, match="not a dolfdens tissue geometry"):
        TissueGeometry.load(tmp_path / "g.json")
    with pytest.raises(FileNotFoundError, match="missing.json"):
        TissueGeometry.load(tmp_path / "missing.json")


def test_closed_spline_through_circle_points_recovers_the_circle():
    from dolfdens.tissue import splines

    samples = splines.fit_closed_spline(circle(10.0, n=40)[::-1], spacing=0.5)
    radii = np.linalg.norm(samples, axis=1)
    assert np.abs(radii - 10.0).max() < 1e-3 * 10.0  # cubic spline through 40 points: ~1e-4 relative
    assert polygons.signed_area(samples) > 0
    steps = np.linalg.norm(np.diff(samples, axis=0), axis=1)
    assert steps.max() < 0.51 and steps.min() > 0.49  # uniform in arc length
    shrunk = splines.offset_closed_curve(samples, 1.0)
    assert np.abs(np.linalg.norm(shrunk, axis=1) - 9.0).max() < 2e-3


def test_offset_larger_than_curvature_is_refused():
    from dolfdens.tissue import splines

    with pytest.raises(InputError, match="intersect itself"):
        splines.offset_closed_curve(circle(1.0, n=100), 1.5)


def test_two_outlines_and_a_hole():
    left = Tracheid(1, square(5.0, (-10, 0)), square(4.0, (-10, 0)), 1.35)
    right = Tracheid(2, square(5.0, (10, 0)), square(4.0, (10, 0)), 1.35)
    geometry = TissueGeometry([left, right], [square(6.0, (-10, 0)), square(8.0, (10, 0))],
                              holes=[square(0.5, (10, 6.5))])
    geometry.check()
    assert geometry.section_area == pytest.approx(144 + 256 - 1)
    assert geometry.bounding_box.tolist() == [[-16, -8], [18, 8]]
    geometry.holes = [square(0.5, (14.8, 0))]  # cuts tracheid 2's wall
    with pytest.raises(InputError, match="tracheid 2 overlaps hole 0"):
        geometry.check()
    geometry.holes = []
    geometry.outlines = [square(6.0, (-10, 0)), square(8.0, (-5, 0))]
    with pytest.raises(InputError, match="outlines 0 and 1 overlap"):
        geometry.check()
