"""Micrograph → tissue geometry (dolfdens.tissue.segment, docs/theory.md §3): round trips through rendered
micrographs of known tissue, and the real earlywood section measured by hand."""
from __future__ import annotations

import numpy as np
import pytest
from skimage import io, transform

from dolfdens.errors import InputError
from dolfdens.tissue import image as im
from dolfdens.tissue import polygons
from dolfdens.tissue.geometry import TissueGeometry, Tracheid
from dolfdens.tissue.render import render_micrograph
from dolfdens.tissue.segment import SegmentationParameters, lumen_mask, segment_image

REAL_PIXEL_SIZE = 1 / 2.2675  # µm/px, from the source's metadata (dolfdens/data/README.md)


# ------------------------------------------------------------------------------------ fixtures
def rounded_rectangle(cx, cy, width, height, radius, n_corner=16):
    """Counter-clockwise rounded rectangle (µm)."""
    t = np.linspace(0.0, np.pi / 2, n_corner, endpoint=False)
    corners = [(1, 1, 0.0), (-1, 1, np.pi / 2), (-1, -1, np.pi), (1, -1, 1.5 * np.pi)]
    return np.vstack([np.column_stack([cx + sx * (width / 2 - radius) + radius * np.cos(a0 + t),
                                       cy + sy * (height / 2 - radius) + radius * np.sin(a0 + t)])
                      for sx, sy, a0 in corners])


def grid_tissue(file_widths, row_heights, wall, corner=5.0, origin=(12.0, 12.0), ray_file=None):
    """Tracheids in radial files (columns) of tangential widths ``file_widths`` and rows of radial
    heights ``row_heights`` (µm, skeleton to skeleton), all with the same wall thickness ``wall``
    from the skeleton to the lumen (the skeleton of the rendered image lies in the middle of each
    double wall, so only a uniform wall is recoverable per cell), lumen corners rounded.

    ``ray_file``: index of a file whose cells are ray cells, each two rows tall (attribute "ray").
    """
    x_edges = origin[0] + np.concatenate([[0.0], np.cumsum(file_widths)])
    y_edges = origin[1] + np.concatenate([[0.0], np.cumsum(row_heights)])
    cells = []
    for i in range(len(file_widths)):
        rows = [(j, j + 2) for j in range(0, len(row_heights) - 1, 2)] if i == ray_file else \
            [(j, j + 1) for j in range(len(row_heights))]
        for j0, j1 in rows:
            w, h = x_edges[i + 1] - x_edges[i], y_edges[j1] - y_edges[j0]
            cx, cy = 0.5 * (x_edges[i] + x_edges[i + 1]), 0.5 * (y_edges[j0] + y_edges[j1])
            r_lumen = min(corner - wall, 0.4 * (w - 2 * wall))
            lumen = rounded_rectangle(cx, cy, w - 2 * wall, h - 2 * wall, r_lumen)
            outer = rounded_rectangle(cx, cy, w - 0.7, h - 0.7, r_lumen + wall - 0.35)
            cells.append(Tracheid(len(cells) + 1, outer, lumen, wall,
                                  {"file": i, "row": j0, "ray": i == ray_file, "w": w, "h": h}))
    outline = np.array([[x_edges[0], y_edges[0]], [x_edges[-1], y_edges[0]],
                        [x_edges[-1], y_edges[-1]], [x_edges[0], y_edges[-1]]])
    geometry = TissueGeometry(cells, outline)
    geometry.check()
    return geometry


def disordered_grid(wall, seed):
    """5 × 5 tracheids, lumens about 25 × 30 µm: file widths 27–33 µm and row heights 32–38 µm."""
    rng = np.random.default_rng(seed)
    return grid_tissue(25 + 2 * wall + rng.uniform(-3, 3, 5), 30 + 2 * wall + rng.uniform(-3, 3, 5), wall)


def interior(geometry):
    files = max(t.attributes["file"] for t in geometry.tracheids)
    rows = max(t.attributes["row"] for t in geometry.tracheids)
    return [t for t in geometry.tracheids
            if 0 < t.attributes["file"] < files and 0 < t.attributes["row"] < rows and not t.attributes["ray"]]


def match(result, truth, tolerance_um=2.0):
    """Index of the segmented tracheid whose lumen centroid is nearest to ``truth``'s (None if farther
    than ``tolerance_um``)."""
    centroids = np.column_stack([result.cells["centroid_x_um"], result.cells["centroid_y_um"]])
    distance = np.linalg.norm(centroids - truth.centroid, axis=1)
    k = int(np.argmin(distance))
    return k if distance[k] <= tolerance_um else None


# ------------------------------------------------------------------------------------ round trips
@pytest.mark.parametrize("wall", [2.0, 3.0])
def test_round_trip_recovers_every_interior_tracheid(wall):
    """Render a mildly disordered 5 × 5 grid of tracheids of known lumen areas and wall thickness as a
    micrograph (0.441 µm/px like the real section, 0.6 µm blur, 3 % noise, 25 % uneven
    illumination), segment it and compare every interior tracheid with its truth: lumen area
    within 5 %, wall thickness within 10 % (the tolerances asked of the segmentation; the errors found are
    below 1 % and 3 %). The outer ring of cells has a single wall against the white outside, so
    its skeleton is not a cell boundary: those cells are not compared."""
    truth = disordered_grid(wall, seed=int(10 * wall))
    picture = render_micrograph(truth, REAL_PIXEL_SIZE, blur_um=0.6, noise=0.03, illumination_gradient=0.25, seed=1)
    result = segment_image(picture, REAL_PIXEL_SIZE)
    assert result.channel == "green"
    checked = 0
    for cell in interior(truth):
        k = match(result, cell)
        assert k is not None, f"interior tracheid {cell.id} not recovered"
        assert result.cells["lumen_area_um2"][k] == pytest.approx(cell.lumen_area, rel=0.05)
        assert result.cells["wall_thickness_um"][k] == pytest.approx(wall, rel=0.10)
        # docs/theory.md §3's mean wall thickness against its closed form for the cell's skeleton rectangle:
        # (w·h − lumen area) / (2(w + h))
        w, h = cell.attributes["w"], cell.attributes["h"]
        assert result.cells["mean_wall_thickness_um"][k] == pytest.approx((w * h - cell.lumen_area) / (2 * (w + h)),
                                                                        rel=0.05)
        checked += 1
    assert checked == 9
    # the section around them: one outline, no hole. Against the white outside, the outer cells
    # have a single wall, and the outline runs along its centre line (plus half a pixel): the
    # grid's W × H rectangle shrunk by half a wall on every side
    geometry = result.geometry
    assert len(geometry.outlines) == 1 and len(geometry.holes) == 0
    (x0, y0), (x1, y1) = truth.bounding_box
    expected = (x1 - x0 - wall) * (y1 - y0 - wall)
    assert polygons.area(geometry.outlines[0]) == pytest.approx(expected, rel=0.01)
    assert geometry.provenance["image_sha256"] and geometry.provenance["parameters"]["upsampling"] == 2


def test_round_trip_through_the_json_file(tmp_path):
    truth = grid_tissue([30.0] * 3, [35.0] * 3, 2.5)
    result = segment_image(render_micrograph(truth, REAL_PIXEL_SIZE, seed=2), REAL_PIXEL_SIZE)
    path = result.geometry.save(tmp_path / "geometry.json")
    loaded = TissueGeometry.load(path)
    loaded.check()
    assert loaded.lumen_areas == pytest.approx(result.geometry.lumen_areas)
    assert loaded.provenance["pixel_size_um"] == pytest.approx(REAL_PIXEL_SIZE)
    # the rebuilt curves are smooth closed splines sampled every ≈ 0.5 µm
    spacing = np.linalg.norm(np.diff(loaded.tracheids[0].lumen, axis=0), axis=1)
    assert spacing.mean() == pytest.approx(0.5, rel=0.1)


def test_a_ray_is_dropped_and_cuts_the_section_in_two():
    """A file of ray cells (10 µm wide, two rows = 70 µm tall) between two pairs of tracheid files:
    the ray is detected, no ray cell becomes a tracheid, and with the ray removed the tracheids
    on either side share no wall, so the section has two outlines."""
    truth = grid_tissue([30.0, 30.0, 10.0, 30.0, 30.0], [35.0] * 4, 2.0, corner=4.0, ray_file=2)
    picture = render_micrograph(truth, REAL_PIXEL_SIZE, blur_um=0.5, noise=0.03, seed=3)
    result = segment_image(picture, REAL_PIXEL_SIZE)
    assert result.dropped_counts["ray"] == 2
    ray_x = [t.centroid[0] for t in truth.tracheids if t.attributes["ray"]][0]
    kept_x = np.asarray(result.cells["centroid_x_um"])
    assert np.abs(kept_x - ray_x).min() > 15.0  # nearest kept lumen is a tracheid file away
    assert result.kept == 16
    assert len(result.geometry.outlines) == 2
    # without detection, the ray cells are kept as (bogus) tracheids
    plain = segment_image(picture, REAL_PIXEL_SIZE, params=SegmentationParameters(detect_rays=False))
    assert plain.kept == 18


def test_a_masked_cell_becomes_a_hole(tmp_path):
    truth = grid_tissue([30.0] * 3, [35.0] * 3, 2.5)
    picture = render_micrograph(truth, REAL_PIXEL_SIZE, seed=4)
    centre = [t for t in truth.tracheids if t.attributes["file"] == 1 and t.attributes["row"] == 1][0]
    only_centre = TissueGeometry([centre], truth.outlines)
    mask = lumen_mask(only_centre, picture.shape[:2], REAL_PIXEL_SIZE)
    io.imsave(str(tmp_path / "mask.png"), (mask * 255).astype(np.uint8), check_contrast=False)
    result = segment_image(picture, REAL_PIXEL_SIZE, mask=tmp_path / "mask.png")
    assert result.dropped_counts["mask"] == 1 and result.kept == 8
    assert match(result, centre) is None
    geometry = result.geometry
    assert len(geometry.holes) == 1
    # the hole is the masked cell up to its skeleton (the 30 × 35 µm pitch rectangle, within a wall)
    assert polygons.area(geometry.holes[0]) == pytest.approx(30 * 35, rel=0.1)
    assert polygons.contains_points(geometry.holes[0], centre.centroid[None])[0]
    assert geometry.provenance["mask_sha256"]


def test_lumen_mask_rasterises_the_lumens():
    truth = grid_tissue([30.0] * 2, [35.0] * 2, 2.5)
    shape, s = (200, 180), 0.441
    mask = lumen_mask(truth, shape, s)
    assert mask.sum() * s ** 2 == pytest.approx(truth.lumen_areas.sum(), rel=0.02)


def test_bad_input_is_refused(tmp_path):
    picture = render_micrograph(grid_tissue([30.0] * 2, [35.0] * 2, 2.5), REAL_PIXEL_SIZE)
    for bad in (0.0, -0.4, float("nan")):
        with pytest.raises(InputError, match="pixel size"):
            segment_image(picture, bad)
    with pytest.raises(FileNotFoundError, match="missing.png"):
        segment_image(tmp_path / "missing.png", 0.4)
    (tmp_path / "notes.png").write_text("not an image")
    with pytest.raises(InputError, match="cannot be read as an image"):
        segment_image(tmp_path / "notes.png", 0.4)
    with pytest.raises(InputError, match="shape"):
        segment_image(np.zeros((40, 40, 2)), 0.4)
    with pytest.raises(InputError, match="no contrast"):
        segment_image(np.full((64, 64, 3), 200, dtype=np.uint8), 0.4)
    with pytest.raises(InputError, match="mask is"):
        segment_image(picture, REAL_PIXEL_SIZE, mask=np.zeros((20, 20)))
    with pytest.raises(InputError, match="upsampling"):
        SegmentationParameters(upsampling=0)
    with pytest.raises(InputError, match="rebuild_thickness"):
        SegmentationParameters(rebuild_thickness="median")
    with pytest.raises(InputError, match="min_cell_area_um2"):
        SegmentationParameters(min_cell_area_um2=-1)


# ------------------------------------------------------------------------------------ real section
@pytest.fixture(scope="module")
def real_section(real_data):
    path = real_data / "conifer_earlywood_section.png"
    return path, io.imread(str(path)), segment_image(path, REAL_PIXEL_SIZE)


def chord(polygon_px, row=None, col=None, through=None):
    """Length (px) of the chord of a closed polygon (row, col) along a row or a column, the one
    that contains the position ``through`` along the line."""
    p = np.asarray(polygon_px)
    q = np.roll(p, -1, axis=0)
    axis, value = (0, row) if row is not None else (1, col)
    other = 1 - axis
    crosses = (p[:, axis] - value) * (q[:, axis] - value) < 0
    t = (value - p[crosses, axis]) / (q[crosses, axis] - p[crosses, axis])
    hits = np.sort(p[crosses, other] + t * (q[crosses, other] - p[crosses, other]))
    for a, b in zip(hits[::2], hits[1::2]):
        if a <= through <= b:
            return b - a
    return 0.0


def test_real_section_against_hand_measurements(real_section, tmp_path):
    """The real earlywood section (dolfdens/data/conifer_earlywood_section.png, 2.2675 px/µm).

    Hand measurements, made once on the image with numpy (not with this code):

    * Cells: counting on the picture the cells that are closed inside the image, left and right
      of the ray (columns ~255–290 px), gives 13: three in the top row (x ≈ 160–300, 290–385,
      385–470 px), four in the second (x ≈ 85–175, 180–260, 295–365, 370–450), a small lens-
      shaped cell at (x, y) ≈ (450, 390) px, and five at the bottom (x ≈ 15–80, 85–160, 170–250,
      285–365, 375–445). The ray's cells, and the cells cut by the border, are not tracheids.
    * Threshold: the green channel's histogram has its wall peak at 69 and its lumen peak at
      230; half-way is 149.5.
    * Lumens: runs of pixels brighter than 149.5 along rows and columns through the cells,
      ``np.diff(np.flatnonzero(np.diff(g[row] > 149.5)))``: row 230 crosses lumens of 79 px
      (x 90–169), 78 px (x 183–261) and 65 px (x 373–438); column 120 crosses 153 px (y 128–281)
      and 119 px (y 296–415); column 330 crosses 125 px (y 92–217), 125 px (y 230–355) and
      107 px (y 371–478); column 410 crosses 118 px (y 123–241) and 126 px (y 255–381).
    * Walls: the dark runs between two such lumens are the double walls: 11–22 px on those
      lines, mean 15.3 px = 6.7 µm, so a tracheid's wall (skeleton to lumen) is ≈ 3.4 µm; thicker
      (18–22 px) in the bottom row, towards the bark.
    * Porosity: 74.2 % of the pixels left and right of the ray band are brighter than 149.5.

    The rebuilt tissue is compared with these: the count exactly, lumen chords along the same
    lines within 10 % (the rebuilt lumen is the skeleton shrunk by a uniform wall, so a wall
    thicker or thinner than the cell's mean moves it), the mean wall thickness within 15 % and
    the porosity within 0.04.
    """
    path, picture, result = real_section
    geometry = result.geometry
    assert result.kept == 13
    assert geometry.porosity == pytest.approx(0.742, abs=0.04)
    assert geometry.wall_thicknesses.mean() == pytest.approx(3.4, rel=0.15)
    # docs/theory.md §3's mean thickness (wall area / skeleton length) is below the uniform wall by the
    # corner term ≈ 4t²/L (L ≈ 190 µm): about 0.2–0.3 µm here
    corner_term = geometry.wall_thicknesses.mean() - np.mean(result.cells["mean_wall_thickness_um"])
    assert 0.1 < corner_term < 0.5
    shape = result.image_shape
    lumens_px = [im.tissue_to_pixel(t.lumen, shape, REAL_PIXEL_SIZE) for t in geometry.tracheids]
    hand = [("row", 230, 130, 79), ("row", 230, 222, 78), ("row", 230, 405, 65),
            ("col", 120, 205, 153), ("col", 120, 355, 119),
            ("col", 330, 155, 125), ("col", 330, 292, 125), ("col", 330, 425, 107),
            ("col", 410, 182, 118), ("col", 410, 318, 126)]
    for kind, line, through, length in hand:
        point = (line, through) if kind == "row" else (through, line)
        owners = [p for p in lumens_px if polygons.contains_points(p, np.array([point]))[0]]
        assert len(owners) == 1, f"no tracheid lumen at (row, col) = {point}"
        measured = chord(owners[0], **{kind: line}, through=through)
        assert measured == pytest.approx(length, rel=0.10), (kind, line, through)
    # nothing kept in the ray: its lumens at (row, col) = (120, 275), (230, 277), (350, 272), (440, 267)
    ray_points = np.array([[120, 275], [230, 277], [350, 272], [440, 267]], dtype=float)
    for p in lumens_px:
        assert not polygons.contains_points(p, ray_points).any()
    centroid_cols = np.array([im.tissue_to_pixel(t.centroid, shape, REAL_PIXEL_SIZE)[1] for t in geometry.tracheids])
    assert not ((centroid_cols > 255) & (centroid_cols < 290)).any()
    assert result.dropped_counts["ray"] >= 1
    # the overlay
    from dolfdens.tissue.overlay import save_overlay

    out = save_overlay(result, picture, tmp_path / "overlay.png", dpi=60)
    drawn = io.imread(str(out))
    assert drawn.ndim == 3 and drawn.shape[0] > 200 and drawn[..., :3].std() > 10


@pytest.mark.parametrize("variant", ["rescaled 0.6", "contrast 0.4"])
def test_real_section_does_not_depend_on_scale_or_contrast(real_section, variant):
    """The same section rescaled to 0.6× (pixel size scaled to match) or with its contrast cut to
    40 % around mid-grey: the same tracheids, the mean wall thickness within 10 %."""
    _, picture, reference = real_section
    if variant.startswith("rescaled"):
        scale = 0.6
        changed = transform.rescale(picture, scale, channel_axis=2, anti_aliasing=True, preserve_range=True)
        result = segment_image(np.round(changed).astype(np.uint8), REAL_PIXEL_SIZE / scale)
    else:
        changed = 128 + 0.4 * (picture.astype(float) - 128)
        result = segment_image(np.round(changed).astype(np.uint8), REAL_PIXEL_SIZE)
    assert result.kept == reference.kept
    assert result.geometry.wall_thicknesses.mean() == pytest.approx(reference.geometry.wall_thicknesses.mean(),
                                                                    rel=0.10)
    assert result.geometry.porosity == pytest.approx(reference.geometry.porosity, abs=0.02)
    for k in range(reference.kept):
        x, y = reference.cells["centroid_x_um"][k], reference.cells["centroid_y_um"][k]
        distance = np.hypot(result.cells["centroid_x_um"] - x, result.cells["centroid_y_um"] - y)
        assert distance.min() < 2.0
