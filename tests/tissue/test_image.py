"""The image-processing steps of docs/theory.md §3 (dolfdens.tissue.image), each on small synthetic images.

References are the construction of the synthetic image itself: a grid of bright square lumens
with walls of known width, so lumen areas, wall thicknesses and cell counts are known exactly.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from skimage import filters, morphology

from dolfdens.errors import InputError
from dolfdens.tissue import image as im
from dolfdens.tissue import polygons


def lumen_grid(n=3, lumen=20, wall=6, frame=None):
    """Float image: ``n × n`` bright square lumens of ``lumen`` px, dark walls of ``wall`` px
    between them and a dark frame of ``frame`` px (default half a wall plus a wall)."""
    frame = wall if frame is None else frame
    size = 2 * frame + n * lumen + (n - 1) * wall
    image = np.zeros((size, size))
    starts = frame + np.arange(n) * (lumen + wall)
    for r in starts:
        for c in starts:
            image[r:r + lumen, c:c + lumen] = 1.0
    return image


def segment_grid(image, closing=0):
    walls = im.otsu_walls(image)
    walls = im.close_lumens(im.close_walls(walls, closing), closing)
    skeleton = im.wall_skeleton(walls)
    return walls, skeleton, im.cell_regions(skeleton)


def interior_cells(labels):
    _, removed = im.remove_border_cells(labels)
    ids = np.setdiff1d(np.unique(labels[labels > 0]), removed)
    return ids


# ------------------------------------------------------------------------------------ channels
def test_auto_channel_picks_the_one_walls_are_dark_in():
    # safranin-like: magenta walls (R and B high, G low) on white lumens
    mask = lumen_grid() > 0.5
    clean = np.where(mask[..., None], [235, 230, 235], [150, 70, 135])
    noise = np.random.default_rng(0).normal(0, 8, clean.shape)
    rgb = np.clip(clean + noise, 0, 255).astype(np.uint8)
    separation = im.channel_separation(rgb)
    # with equal noise, separation ∝ contrast: green 160, red 85, blue 100 grey levels
    assert separation["green"] > 1.5 * max(separation["red"], separation["blue"])
    channel, name = im.color_channel(rgb, "auto")
    assert name == "green"
    assert np.median(channel[~mask]) == pytest.approx(70 / 255, abs=0.01)
    assert np.median(im.red_channel(rgb)[~mask]) == pytest.approx(150 / 255, abs=0.01)
    grey, name = im.color_channel(rgb[..., 0], "red")
    assert name == "grey" and grey.shape == mask.shape
    with pytest.raises(InputError, match="colour channel"):
        im.color_channel(rgb, "purple")
    with pytest.raises(InputError, match="shape"):
        im.color_channel(np.zeros((4, 4, 2)))


def test_upsampling_keeps_pixel_centres():
    # upsampled pixel k sits at (k + ½)/f − ½ in input pixel coordinates: a bright pixel at (5, 7)
    # has its centroid at k = 2·(5 + ½) − ½ = 10.5, 14.5 after upsampling by 2 (by symmetry)
    spot = np.zeros((12, 16))
    spot[5, 7] = 1.0
    up = im.upsample(spot, 2)
    assert up.shape == (24, 32)
    assert ndimage.center_of_mass(up) == pytest.approx((10.5, 14.5), abs=0.01)  # 0.01 px: clipped ringing
    # and a linear ramp is interpolated linearly away from the edges (cubic splines reproduce it)
    ramp = np.tile(np.arange(12.0), (12, 1))
    k = np.arange(8, 16)
    assert im.upsample(ramp, 2)[10, k] == pytest.approx((k + 0.5) / 2 - 0.5, abs=2e-3)
    assert np.array_equal(im.upsample_mask(np.eye(2, dtype=bool), 2)[:, :2], [[1, 1], [1, 1], [0, 0], [0, 0]])
    with pytest.raises(InputError, match="positive integer"):
        im.upsample(ramp, 1.5)


def test_contrast_stretch_maps_percentiles():
    image = np.linspace(0.2, 0.6, 101)[None, :].repeat(3, axis=0)
    out = im.enhance_contrast(image, 10, 90)
    assert out.min() == 0.0 and out.max() == 1.0
    assert np.percentile(out, 50) == pytest.approx(0.5)
    with pytest.raises(InputError, match="no contrast"):
        im.enhance_contrast(np.full((8, 8), 0.3))


def test_flat_field_removes_an_illumination_gradient():
    grid = lumen_grid(n=8)
    transmittance = 0.3 + 0.7 * grid
    rows, cols = np.mgrid[0:grid.shape[0], 0:grid.shape[1]]
    gradient = 1.0 - 0.5 * (0.7 * cols + 0.3 * rows) / grid.shape[1]
    flat = im.flatten_illumination(transmittance * gradient, window_px=60)
    lumens = grid > 0.5
    # lumens (transmittance 1) come out at ≈ 1 everywhere, although lit from 100 % down to 50 %
    assert np.abs(flat[lumens] - 1.0).max() < 0.03
    assert np.abs(flat[~lumens] - 0.3).max() < 0.03


def test_equalisation_methods():
    rng = np.random.default_rng(0)
    image = rng.random((64, 64)) ** 3  # skewed histogram
    flat = im.equalize(image, method="global")
    # global equalisation: the output's distribution is uniform (its quantiles are linear)
    assert np.percentile(flat, [25, 50, 75]) == pytest.approx([0.25, 0.5, 0.75], abs=0.02)
    clahe = im.equalize(image, kernel_size_px=16, clip_limit=0.02, method="clahe")
    assert clahe.shape == image.shape and 0 <= clahe.min() and clahe.max() <= 1
    assert np.array_equal(im.equalize(image, method="none"), np.clip(image, 0, 1))
    with pytest.raises(InputError, match="equalisation method"):
        im.equalize(image, method="local")


# ------------------------------------------------------------------------------------ threshold
def test_threshold_sits_half_way_between_wall_and_lumen_levels():
    # blurred two-level image with few walls: Otsu's threshold drifts, the refined one is half-way
    # walls (level 0.25) 10 px wide, blurred with σ = 1.5 px, lumens (0.9) 60 px: a step edge
    # blurred symmetrically crosses the half-way level 0.575 at its true position
    image = 0.25 + 0.65 * lumen_grid(n=3, lumen=60, wall=10)
    blurred = ndimage.gaussian_filter(image, 1.5)
    assert im.wall_threshold(blurred) == pytest.approx(0.575, abs=0.01)
    assert im.wall_threshold(blurred, refine=False) == pytest.approx(filters.threshold_otsu(blurred))
    # so the thresholded lumens keep their 60 px width under the blur
    lumen = ~im.otsu_walls(blurred)
    runs = np.diff(np.flatnonzero(np.diff(lumen[40].astype(int))))[::2]
    assert runs == pytest.approx([60, 60, 60], abs=1)
    with pytest.raises(InputError, match="uniform"):
        im.otsu_walls(np.ones((5, 5)))


def test_closing_walls_fills_a_one_pixel_gap():
    image = lumen_grid()
    image[6 + 20: 6 + 26, 6 + 10] = 1.0  # a 1 px wide break through the wall below the first lumen
    walls = im.otsu_walls(image)
    broken = im.cell_regions(im.wall_skeleton(walls))
    closed = im.cell_regions(im.wall_skeleton(im.close_walls(walls, 1)))
    assert len(interior_cells(broken)) == 8  # the break merges two of the nine cells
    assert len(interior_cells(closed)) == 9


def test_closing_lumens_removes_a_speck_but_keeps_thin_walls():
    image = lumen_grid(wall=4)
    image[14, 14] = 0.0  # a dark speck inside the first lumen
    walls = im.otsu_walls(image)
    assert walls[14, 14]
    closed = im.close_lumens(walls, 1)
    assert not closed[14, 14]
    # the 4 px walls between lumens survive a closing of radius 1
    assert closed[4 + 20: 4 + 24, 4 + 5].all()


# ------------------------------------------------------------------------------------ skeleton
def test_skeleton_is_one_pixel_wide_and_separates_the_cells():
    walls, skeleton, labels = segment_grid(lumen_grid(n=3, wall=6))
    # one pixel wide: no 2×2 block of skeleton pixels
    blocks = skeleton[:-1, :-1] & skeleton[1:, :-1] & skeleton[:-1, 1:] & skeleton[1:, 1:]
    assert not blocks.any()
    assert (skeleton <= walls | im._frame(walls.shape)).all()  # inside the walls (or the frame)
    cells = interior_cells(labels)
    assert len(cells) == 9
    # every lumen lies in its own region
    starts = 6 + np.arange(3) * 26 + 10
    owners = {int(labels[r, c]) for r in starts for c in starts}
    assert owners == set(cells.tolist())


def test_spurs_are_pruned_without_merging_cells():
    image = lumen_grid(n=2, lumen=30, wall=6)
    image[6 + 10: 6 + 14, 6 + 30 - 4: 6 + 30] = 0.0  # a 4 px bump of wall into the first lumen
    walls = im.otsu_walls(image)
    skeleton = im.wall_skeleton(walls, max_spur_px=10)
    raw = im._frame(walls.shape) | morphology.skeletonize(walls | im._frame(walls.shape))
    assert skeleton.sum() < raw.sum()  # something was pruned
    labels = im.cell_regions(skeleton)
    assert len(interior_cells(labels)) == 4
    # what is left of the skeleton separates regions: each pixel touches two labels (or is frame)
    rows, cols = np.nonzero(skeleton & ~im._frame(walls.shape))
    assert (im._distinct_nonzero(im.neighbour_labels(labels, rows, cols)) != 1).all()


def test_border_cells_are_removed():
    # a grid cut by the image: the cells at the cut edges are dropped, the middle one kept
    image = lumen_grid(n=3, frame=6)[10:-10, 10:-10]  # cuts 4 px into the outer lumens
    _, skeleton, labels = segment_grid(image)
    kept, removed = im.remove_border_cells(labels)
    centres = (6, 32, 58)  # of the lumens in the cut image
    outer_lumens = [(r, c) for r in centres for c in centres if (r, c) != (32, 32)]
    assert all(labels[r, c] in removed for r, c in outer_lumens)
    assert np.unique(kept[kept > 0]).tolist() == [labels[32, 32]]


def test_small_regions_are_merged_into_the_walls():
    image = lumen_grid(n=2, lumen=30, wall=10)  # lumens at rows 10–39 and 50–79
    image[44:46, 20:22] = 1.0  # a 2×2 bright speck inside the 10 px wall between two lumens
    walls = im.otsu_walls(image)
    skeleton = im.wall_skeleton(walls)
    labels = im.cell_regions(skeleton)
    areas = np.bincount(labels.ravel())[1:]
    assert (areas < 50).sum() >= 1  # the speck makes a tiny region
    skeleton, labels, removed = im.remove_small_regions(skeleton, labels, 50)
    assert len(removed) >= 1
    assert np.bincount(labels.ravel())[1:].min() >= 50
    assert len(interior_cells(labels)) == 4


def test_user_mask_excludes_the_cells_it_covers():
    _, skeleton, labels = segment_grid(lumen_grid(n=3))
    centre = labels[6 + 26 + 10, 6 + 26 + 10]
    mask = np.zeros(labels.shape, dtype=bool)
    mask[6 + 26: 6 + 26 + 20, 6 + 26: 6 + 26 + 20] = True  # its lumen: 400 of its 676 px
    mask[6 + 5: 6 + 7, 6 + 5: 6 + 7] = True  # a brush of 4 px on the first cell
    out, removed = im.apply_user_mask(labels, mask)
    assert removed.tolist() == [centre]
    assert (out == centre).sum() == 0 and (out == labels[16, 16]).sum() > 0
    with pytest.raises(InputError, match="does not match"):
        im.apply_user_mask(labels, mask[1:])


def ray_grid(with_ray=True):
    """Tracheid lumens 24 × 30 px in files, and (optionally) a file of ray lumens 4 × 70 px."""
    widths = [24, 24, 4, 24, 24] if with_ray else [24, 24, 24, 24, 24]
    heights = [30, 30, 30, 30] if not with_ray else [30, 30, 30, 30]
    wall, frame = 6, 12
    image = np.zeros((2 * frame + 4 * 30 + 3 * wall, 2 * frame + sum(widths) + 4 * wall))
    c = frame
    for k, w in enumerate(widths):
        if with_ray and k == 2:
            for r in (frame, frame + 2 * (30 + wall)):  # two ray cells, each two rows tall
                image[r:r + 2 * 30 + wall, c:c + w] = 1.0
        else:
            for j in range(4):
                r = frame + j * (30 + wall)
                image[r:r + heights[j], c:c + w] = 1.0
        c += w + wall
    return image


def test_rays_are_narrow_tall_cells_in_a_column():
    _, _, labels = segment_grid(ray_grid(with_ray=True))
    rays = im.detect_rays(labels)
    assert len(rays) == 2
    ray_cols = np.nonzero(np.isin(labels, rays).any(axis=0))[0]
    # the ray cells lie between the tracheid lumens of the files beside them (columns 66 and 82)
    assert 66 <= ray_cols.min() and ray_cols.max() < 82
    _, _, plain = segment_grid(ray_grid(with_ray=False))
    assert len(im.detect_rays(plain)) == 0
    # one narrow tall cell alone is no ray
    assert len(im.detect_rays(labels, min_cells=3)) == 0


# ------------------------------------------------------------------------------------ measures
def test_coordinates_are_not_mirrored():
    shape, s = (100, 200), 0.5
    xy = im.pixel_to_tissue(np.array([0, 99]), np.array([0, 199]), shape, s)
    assert xy[0] == pytest.approx([0.25, 49.75])  # top-left pixel: small x, large y
    assert xy[1] == pytest.approx([99.75, 0.25])
    assert im.tissue_to_pixel(xy, shape, s) == pytest.approx(np.array([[0, 0], [99, 199]]))


def test_wall_thickness_of_square_cells_is_the_known_wall():
    """3×3 square cells: lumens a = 40 px, double walls 2t = 8 px, so the skeleton square of the
    centre cell has side S = a + 2t = 48 px. Its mean wall thickness (docs/theory.md §3, wall area /
    skeleton length) is (S² − a²)/(4S) = t(a + t)/(a + 2t) = 3.667 px, and the uniform wall grown
    from the skeleton that keeps the lumen area is t = 4 px (the inward offset of a square by t
    is the square of side S − 2t = a)."""
    a, t = 40, 4
    image = lumen_grid(n=3, lumen=a, wall=2 * t, frame=2 * t)
    walls, skeleton, labels = segment_grid(image)
    centre = labels[image.shape[0] // 2, image.shape[1] // 2]
    m = im.measure_cells(labels, skeleton, ~walls, pixel_size_um=1.0, cell_ids=[centre])
    S = a + 2 * t
    assert m["lumen_area_um2"][0] == pytest.approx(a * a)
    assert m["cell_area_um2"][0] == pytest.approx(S * S, rel=0.01)
    assert m["skeleton_length_um"][0] == pytest.approx(4 * S, rel=0.02)
    assert m["mean_wall_thickness_um"][0] == pytest.approx(t * (a + t) / (a + 2 * t), abs=0.25)
    assert m["area_preserving_wall_thickness_um"][0] == pytest.approx(t, abs=0.25)
    # the same cell at half the pixel size: the same lengths in µm
    m2 = im.measure_cells(labels, skeleton, ~walls, pixel_size_um=0.5, cell_ids=[centre])
    assert m2["area_preserving_wall_thickness_um"][0] == pytest.approx(0.5 * m["area_preserving_wall_thickness_um"][0])
    assert m2["centroid_x_um"][0] == pytest.approx(0.5 * image.shape[1] / 2, abs=0.3)
    # the rebuilt lumen: iso-line t inside the skeleton square is the a × a square
    contour = im.cell_contour(im.skeleton_distance(skeleton), labels, centre, float(t))
    assert polygons.area(contour) == pytest.approx(a * a, rel=0.02)


def test_skeleton_pixels_are_shared_out_completely():
    walls, skeleton, labels = segment_grid(lumen_grid())
    shares = im.skeleton_shares(skeleton, labels)
    rows, cols = np.nonzero(skeleton)
    orphans = (im._distinct_nonzero(im.neighbour_labels(labels, rows, cols)) == 0).sum()
    assert shares.sum() + orphans == pytest.approx(skeleton.sum())


def test_area_preserving_depth_of_a_straight_wall():
    # pixel rows at depths 1, 2, ..., 10 px from a straight skeleton line, 10 pixels each: the
    # part deeper than t holds 10·(10.5 − t) pixels, so 42 pixels of lumen sit at t = 6.3
    depths = np.repeat(np.arange(1.0, 11.0), 10)
    assert im.area_preserving_depth(depths, 42.0) == pytest.approx(6.3, abs=1e-9)
    assert np.isnan(im.area_preserving_depth(depths, 0.0))


def test_cell_lumens_fill_specks_but_not_walls():
    image = lumen_grid(n=2, lumen=30, wall=6)
    walls = im.otsu_walls(image)
    skeleton = im.wall_skeleton(walls)
    labels = im.cell_regions(skeleton)
    lumens = ~walls
    lumens[15, 15] = False  # a dark speck in a lumen
    owned = im.cell_lumens(labels, lumens)
    assert owned[15, 15] == labels[15, 15]
    assert np.bincount(owned.ravel())[1:].max() == 30 * 30
    assert not owned[walls].any()
