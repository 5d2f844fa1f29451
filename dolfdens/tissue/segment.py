"""Micrograph → :class:`~dolfdens.tissue.geometry.TissueGeometry` (docs/theory.md §3, "from images").

:func:`segment_image` runs the steps of :mod:`dolfdens.tissue.image`, measures every closed cell
and rebuilds each kept tracheid with a uniform wall grown from the skeleton:

* outer perimeter = the cell's skeleton boundary shrunk inward by t_CML (0.35 µm, docs/theory.md §2);
* lumen perimeter = the skeleton boundary shrunk inward by the cell's own uniform wall
  thickness t_wall: by default the one that keeps the cell's measured wall (and lumen) area;
  optionally the mean wall thickness of docs/theory.md §3, wall area / skeleton length
  (:attr:`SegmentationParameters.rebuild_thickness` explains the difference);

both as iso-lines of the distance-to-skeleton field inside the cell (a robust pixel-domain
offset), then closed smooth periodic cubic splines through them
(:func:`~dolfdens.tissue.splines.fit_closed_spline`).

Outlines and holes
------------------
The tissue outline is the skeleton line around each connected group of kept cells (cells that
share a wall). Removing the cells cut by the image border and the ray usually leaves *two*
groups, left and right of the ray: they become two outlines, two separate pieces of section,
which is what cutting the ray out of the section makes of it. A dropped cell that kept cells
surround entirely (a masked defect, a cell without lumen) becomes a hole: a void with a free
surface. The CML fills the outlines minus the tracheids and the holes.

Coordinates
-----------
x (tangential) runs along the image columns, y (radial) *up* the image:
``x = col · s``, ``y = (n_rows − row) · s`` in continuous pixel coordinates (pixel (r, c) covers
``[r, r+1) × [c, c+1)``), s the pixel size in µm/px. The image spans [0, W·s] × [0, H·s] and the
geometry is not mirrored: what is on the right of the micrograph is at larger x, what is at its
top at larger y.
"""
from __future__ import annotations

import collections
import dataclasses
import hashlib
import pathlib
from typing import Any

import numpy as np
from scipy import ndimage
from skimage import measure

from dolfdens.errors import InputError
from dolfdens.tissue import image as im
from dolfdens.tissue import polygons, splines
from dolfdens.tissue.geometry import DEFAULT_CML_THICKNESS, TissueGeometry, Tracheid

#: Reasons a region is not turned into a tracheid, in the order they are tested.
DROP_REASONS = ("border", "small", "mask", "ray", "no_lumen", "rebuild")


@dataclasses.dataclass
class SegmentationParameters:
    """Every knob of :func:`segment_image`; lengths in µm and areas in µm², converted to pixels with
    the pixel size, so one parameter set works on images of any scale.

    Attributes
    ----------
    channel
        Colour channel the walls are dark in: ``"auto"`` (the best-separating one, green for
        safranin), ``"red"`` (docs/theory.md §3; right for blue stains), ``"green"`` or ``"blue"``.
    illumination_window_um
        Window of the flat-field correction (:func:`~dolfdens.tissue.image.flatten_illumination`),
        µm: about two earlywood cells, so that every window holds a lumen. None skips it.
    upsampling
        Integer upsampling factor before thresholding (2: a 0.44 µm pixel becomes 0.22 µm).
    contrast_percentiles
        Intensity percentiles stretched to 0 and 1 (:func:`~dolfdens.tissue.image.enhance_contrast`).
    equalization
        Histogram equalisation before the threshold: ``"none"`` (default), ``"clahe"`` or
        ``"global"``. docs/theory.md §3 lists it; it is off by default because it moves lumen edges (on
        rendered sections CLAHE shrinks lumens by 5–15 % at 0.6–1 µm blur, see
        :func:`~dolfdens.tissue.image.equalize`); the flat-field correction does its job of
        evening out the illumination without that bias.
    clahe_kernel_um
        CLAHE tile size, µm (about two earlywood cells, so every tile holds walls and lumens).
    clahe_clip_limit
        CLAHE contrast limit.
    refine_threshold
        Move Otsu's threshold to half-way between the wall and lumen intensity peaks
        (:func:`~dolfdens.tissue.image.wall_threshold`), which keeps lumen edges where they are
        under blur; False uses Otsu's threshold as it is.
    wall_closing_radius_um
        Disk radius of the closing of the walls, µm: bridges wall breaks up to ~2× this.
    lumen_closing_radius_um
        Disk radius of the closing of the lumens, µm: removes dark specks up to ~2× this; must
        stay below half the thinnest double wall.
    max_spur_length_um
        Skeleton branches that separate nothing and are at most this long are pruned, µm.
    min_region_area_um2
        Regions smaller than this are merged into the walls (skeleton loops in thick corners,
        specks), µm².
    min_cell_area_um2
        Closed regions smaller than this (up to the skeleton) are not taken for tracheids but
        dropped as "small", µm²: intercellular spaces and cut tips. Even latewood tracheids
        (≥ 10 × 20 µm) are larger. A small region that kept cells surround becomes a hole.
    border_margin_um
        Cells that come within this distance of the image edge are dropped as cut by the
        border, µm: their outer wall is not wholly in the image, so its centre line is not where
        the cell ends.
    mask_min_fraction
        A cell is excluded by the user mask when at least this fraction of it is white.
    detect_rays
        Drop ray cells found by :func:`~dolfdens.tissue.image.detect_rays`.
    ray_max_width_ratio, ray_min_aspect, ray_min_cells, ray_min_column_overlap
        Its criterion (see there).
    cml_thickness_um
        t_CML, µm: the outer perimeter is the skeleton boundary shrunk by it (docs/theory.md §2: 0.35).
    rebuild_thickness
        Which uniform wall thickness each cell is rebuilt with (and which the geometry stores as
        its ``wall_thickness``): ``"area_preserving"`` (default) grows from the skeleton the
        uniform wall that has the cell's measured wall area, so the rebuilt lumen has the
        measured lumen area; ``"mean"`` uses the mean wall thickness of docs/theory.md §3, wall area /
        skeleton length, literally. The mean is smaller by the corner term ≈ 4t²/L, so rebuilding
        with it enlarges every lumen: by 2–4 % in earlywood and by a third in latewood (a
        20 × 30 µm cell with 5 µm walls), which would falsify the porosity. Both thicknesses are
        in the cell table.
    spline_spacing_um
        Sample spacing of the closed splines, µm.
    spline_smoothing_px
        RMS distance the splines may keep from the iso-lines, in pixels of the upsampled image;
        removes the staircase of the pixel grid.
    """

    channel: str = "auto"
    illumination_window_um: float | None = 80.0
    upsampling: int = 2
    contrast_percentiles: tuple[float, float] = (1.0, 99.0)
    equalization: str = "none"
    clahe_kernel_um: float = 100.0
    clahe_clip_limit: float = 0.01
    refine_threshold: bool = True
    wall_closing_radius_um: float = 0.5
    lumen_closing_radius_um: float = 0.5
    max_spur_length_um: float = 5.0
    min_region_area_um2: float = 30.0
    min_cell_area_um2: float = 150.0
    border_margin_um: float = 2.0
    mask_min_fraction: float = 0.5
    detect_rays: bool = True
    ray_max_width_ratio: float = 0.6
    ray_min_aspect: float = 3.0
    ray_min_cells: int = 2
    ray_min_column_overlap: float = 0.5
    cml_thickness_um: float = DEFAULT_CML_THICKNESS
    rebuild_thickness: str = "area_preserving"
    spline_spacing_um: float = 0.5
    spline_smoothing_px: float = 0.3

    def __post_init__(self):
        self.contrast_percentiles = tuple(float(p) for p in self.contrast_percentiles)
        if self.channel not in (*im.CHANNELS, "auto"):
            raise InputError(f"channel must be one of {', '.join(im.CHANNELS)} or auto, got {self.channel!r}")
        if self.rebuild_thickness not in ("area_preserving", "mean"):
            raise InputError(f"rebuild_thickness must be 'area_preserving' or 'mean', got {self.rebuild_thickness!r}")
        if self.equalization not in ("none", "clahe", "global"):
            raise InputError(f"equalization must be 'none', 'clahe' or 'global', got {self.equalization!r}")
        if self.illumination_window_um is not None and not self.illumination_window_um > 0:
            raise InputError(f"illumination_window_um must be positive or None, got {self.illumination_window_um!r}")
        if isinstance(self.upsampling, bool) or int(self.upsampling) != self.upsampling or self.upsampling < 1:
            raise InputError(f"upsampling must be a positive integer, got {self.upsampling!r}")
        self.upsampling = int(self.upsampling)
        positive = ("clahe_kernel_um", "clahe_clip_limit", "min_region_area_um2", "min_cell_area_um2", "cml_thickness_um",
                    "spline_spacing_um", "ray_max_width_ratio", "ray_min_aspect", "mask_min_fraction")
        for name in positive:
            if not getattr(self, name) > 0:
                raise InputError(f"segmentation parameter {name} must be positive, got {getattr(self, name)!r}")
        for name in ("border_margin_um", "wall_closing_radius_um", "lumen_closing_radius_um", "max_spur_length_um", "spline_smoothing_px"):
            if not getattr(self, name) >= 0:
                raise InputError(f"segmentation parameter {name} must be ≥ 0, got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["contrast_percentiles"] = list(self.contrast_percentiles)
        return data


@dataclasses.dataclass
class DroppedCell:
    """A region that did not become a tracheid: its label, why, and where (µm, tissue axes)."""

    label: int
    reason: str
    centroid: tuple[float, float]


@dataclasses.dataclass
class SegmentationResult:
    """What :func:`segment_image` found.

    Attributes
    ----------
    geometry
        The rebuilt tissue (checked).
    cells
        Per-tracheid table, one entry per column, rows in the order of ``geometry.tracheids``:
        ``id``, ``label``, ``centroid_x_um``, ``centroid_y_um`` and ``lumen_area_um2`` of the
        rebuilt lumen, ``wall_thickness_um`` (the uniform thickness it was rebuilt with, see
        :attr:`SegmentationParameters.rebuild_thickness`), and the measurements of
        :func:`~dolfdens.tissue.image.measure_cells` (``mean_wall_thickness_um`` = wall area /
        skeleton length of docs/theory.md §3, ``area_preserving_wall_thickness_um``, ``wall_area_um2``,
        ...), with suffix ``_measured`` where a rebuilt value has the same name
        (``lumen_area_measured_um2``, ``centroid_x_measured_um``, ...).
    labels
        Cell labels on the upsampled grid (0 = skeleton).
    skeleton
        Wall centre lines on the upsampled grid.
    lumens
        Measured lumens on the upsampled grid (the owning label on lumen pixels).
    tracheid_of_label
        Region label → tracheid id, for the kept cells.
    dropped
        Every region that did not become a tracheid, with its reason.
    upsampling, pixel_size_um, image_shape, channel
        Upsampling factor, pixel size of the *input* image (µm/px), its (rows, cols) and the
        colour channel used.
    """

    geometry: TissueGeometry
    cells: dict[str, np.ndarray]
    labels: np.ndarray
    skeleton: np.ndarray
    lumens: np.ndarray
    tracheid_of_label: dict[int, int]
    dropped: list[DroppedCell]
    upsampling: int
    pixel_size_um: float
    image_shape: tuple[int, int]
    channel: str

    @property
    def kept(self) -> int:
        return len(self.geometry.tracheids)

    @property
    def dropped_counts(self) -> dict[str, int]:
        """Number of dropped regions per reason (all reasons listed, zeros included)."""
        counts = collections.Counter(d.reason for d in self.dropped)
        return {reason: counts.get(reason, 0) for reason in DROP_REASONS}


# ------------------------------------------------------------------------------------ input
def read_image(image: np.ndarray | str | pathlib.Path) -> tuple[np.ndarray, dict[str, Any]]:
    """The image as an array and its provenance (path and sha256 of the file, or of the array)."""
    if isinstance(image, (str, pathlib.Path)):
        path = pathlib.Path(image)
        if not path.is_file():
            raise FileNotFoundError(f"image file {str(path)!r} does not exist")
        from skimage import io

        try:
            array = np.asarray(io.imread(str(path)))
        except Exception as error:  # imageio/PIL raise many types for a file that is not an image
            raise InputError(f"{path}: cannot be read as an image ({type(error).__name__}: {error})") from None
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        source = {"image": str(path), "image_sha256": digest}
    else:
        array = np.asarray(image)
        source = {"image": None, "image_sha256": hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()}
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (3, 4))):
        raise InputError(f"expected a grey (H, W) or colour (H, W, 3|4) image, got an array of shape {array.shape}")
    if not (array.dtype == bool or np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)):
        raise InputError(f"image must hold numbers, got dtype {array.dtype}")
    if min(array.shape[:2]) < 16:
        raise InputError(f"image of {array.shape[0]}×{array.shape[1]} px is too small to hold cells")
    return array, source


def read_mask(mask: np.ndarray | str | pathlib.Path, shape: tuple[int, int]) -> tuple[np.ndarray, dict[str, Any]]:
    """A user mask as booleans (white = exclude: above half the intensity range), checked against ``shape``."""
    array, source = read_image(mask)
    grey = im.as_unit_float(array)
    if grey.ndim == 3:
        grey = grey[..., :3].mean(axis=2)
    if grey.shape != tuple(shape):
        raise InputError(f"mask is {grey.shape[0]}×{grey.shape[1]} px but the image is {shape[0]}×{shape[1]} px")
    return grey > 0.5, {"mask": source["image"], "mask_sha256": source["image_sha256"]}


# ------------------------------------------------------------------------------------ helpers
def _pair_counts(skeleton: np.ndarray, labels: np.ndarray) -> dict[tuple[int, int], int]:
    """Number of skeleton pixels between each pair of regions (a, b), a < b (their shared wall, px)."""
    rows, cols = np.nonzero(skeleton)
    s = np.sort(im.neighbour_labels(labels, rows, cols), axis=1)
    n = int(labels.max()) + 1
    codes = []
    for i in range(9):
        for j in range(i + 1, 9):
            ok = (s[:, i] > 0) & (s[:, j] > s[:, i])
            codes.append(np.stack([np.nonzero(ok)[0], s[ok, i] * n + s[ok, j]], axis=1))
    codes = np.unique(np.vstack(codes), axis=0)[:, 1]  # one count per pixel and pair
    pair, count = np.unique(codes, return_counts=True)
    return {(int(p // n), int(p % n)): int(c) for p, c in zip(pair, count)}


def _groups(kept: np.ndarray, pairs: dict[tuple[int, int], int], min_shared_px: int) -> list[np.ndarray]:
    """Connected groups of kept cells; two cells are connected when they share a wall of at least
    ``min_shared_px`` skeleton pixels (a touch at a corner does not join two pieces of section)."""
    index = {int(label): k for k, label in enumerate(kept)}
    adjacency = np.zeros((len(kept), len(kept)), dtype=bool)
    for (a, b), count in pairs.items():
        if a in index and b in index and count >= min_shared_px:
            adjacency[index[a], index[b]] = adjacency[index[b], index[a]] = True
    n, group = im.connected_components(adjacency)
    return [kept[group == g] for g in range(n)]


def _group_contours(labels: np.ndarray, skeleton: np.ndarray, members: np.ndarray) -> list[np.ndarray]:
    """Closed skeleton lines around a group of cells: its outline first, then the holes in it.

    A ternary field is +1 on the group's cells and the skeleton between them, 0 on the skeleton
    that separates the group from other regions, −1 elsewhere; its iso-line at −½ runs half a
    pixel outside the bounding skeleton's centre line. The half pixel keeps the smoothed outline
    clear of the outer perimeters of the cells along it (t_CML inside the centre line, which at
    coarse pixel sizes is less than a pixel); it thickens the CML along the section's edge by
    half a pixel (0.1 µm at 0.22 µm/px). Points are (row, col) pixel index coordinates.
    """
    rows, cols = np.nonzero(skeleton)
    neighbours = im.neighbour_labels(labels, rows, cols)
    member = np.zeros(int(labels.max()) + 1, dtype=bool)
    member[members] = True
    in_group = member[neighbours] & (neighbours > 0)
    outside = ~member[neighbours] & (neighbours > 0)
    field = np.where(member[labels], 1.0, -1.0)
    touches = in_group.any(axis=1)
    field[rows[touches], cols[touches]] = np.where(outside[touches].any(axis=1), 0.0, 1.0)
    contours = [c[:-1] - 1 for c in measure.find_contours(np.pad(field, 1, constant_values=-1.0), -0.5)
                if len(c) > 4 and np.allclose(c[0], c[-1])]
    contours.sort(key=lambda c: -polygons.area(c))
    return contours


def _smooth_curve(points_px: np.ndarray, shape, pixel_size_um: float, params: SegmentationParameters) -> np.ndarray:
    points = im.pixel_to_tissue(points_px[:, 0], points_px[:, 1], shape, pixel_size_um)
    smoothing = (params.spline_smoothing_px * pixel_size_um) ** 2
    return splines.fit_closed_spline(points, params.spline_spacing_um, smoothing)


def _rebuild_cell(distance, labels, label, box, t_cml_px, t_wall_px, pixel_size_um, params):
    """Outer and lumen curves (µm) of one cell, or the reason it cannot be rebuilt."""
    outer_px = im.cell_contour(distance, labels, label, t_cml_px, box)
    lumen_px = im.cell_contour(distance, labels, label, t_wall_px, box)
    if outer_px is None or lumen_px is None or len(lumen_px) < 8:
        return None, None
    try:
        outer = _smooth_curve(outer_px, labels.shape, pixel_size_um, params)
        lumen = _smooth_curve(lumen_px, labels.shape, pixel_size_um, params)
    except InputError:
        return None, None
    if (not polygons.is_simple(outer) or not polygons.is_simple(lumen) or polygons.curves_cross(outer, lumen)
            or not polygons.contains_points(outer, lumen).all()):
        return None, None
    return outer, lumen


# ------------------------------------------------------------------------------------ pipeline
def segment_image(image: np.ndarray | str | pathlib.Path, pixel_size_um: float, mask: np.ndarray | str | pathlib.Path | None = None,
                  params: SegmentationParameters | None = None) -> SegmentationResult:
    """Segment a transverse micrograph into tracheids and rebuild them as a tissue geometry (docs/theory.md §3).

    Parameters
    ----------
    image
        RGB(A) or grey image (array or path to a PNG/JPEG/TIFF) with dark walls and bright lumens;
        rows run radially, columns tangentially.
    pixel_size_um
        Size of one image pixel, µm/px (0.441 for 2.2675 px/µm).
    mask
        Optional exclusion mask (array or path) of the image's size: white = exclude (rays,
        defects); cells at least ``params.mask_min_fraction`` white are dropped.
    params
        :class:`SegmentationParameters` (defaults when None).

    Returns
    -------
    SegmentationResult
        The checked :class:`~dolfdens.tissue.geometry.TissueGeometry`, the per-cell table, the
        label images and the dropped regions with their reasons.
    """
    params = params or SegmentationParameters()
    if isinstance(pixel_size_um, bool) or not isinstance(pixel_size_um, (int, float, np.floating, np.integer)) \
            or not np.isfinite(pixel_size_um) or not pixel_size_um > 0:
        raise InputError(f"pixel size must be a positive number of µm per pixel, got {pixel_size_um!r}")
    pixel_size_um = float(pixel_size_um)
    array, provenance = read_image(image)
    shape = array.shape[:2]
    user_mask = None
    if mask is not None:
        user_mask, mask_source = read_mask(mask, shape)
        provenance.update(mask_source)

    f = params.upsampling
    px = pixel_size_um / f  # pixel size of the upsampled grid
    channel, channel_name = im.color_channel(array, params.channel)
    if params.illumination_window_um is not None:
        channel = im.flatten_illumination(channel, params.illumination_window_um / pixel_size_um)
    grey = im.upsample(channel, f)
    grey = im.enhance_contrast(grey, *params.contrast_percentiles)
    grey = im.equalize(grey, params.clahe_kernel_um / px, params.clahe_clip_limit, params.equalization)
    walls = im.otsu_walls(grey, params.refine_threshold)
    walls = im.close_walls(walls, params.wall_closing_radius_um / px)
    walls = im.close_lumens(walls, params.lumen_closing_radius_um / px)
    spur_px = params.max_spur_length_um / px
    skeleton = im.wall_skeleton(walls, spur_px)
    labels = im.cell_regions(skeleton)
    skeleton, labels, small = im.remove_small_regions(skeleton, labels, params.min_region_area_um2 / px ** 2, spur_px)
    up_shape = labels.shape

    dropped = [DroppedCell(0, "small", tuple(im.pixel_to_tissue(r, c, up_shape, px).tolist())) for r, c in small]
    reason: dict[int, str] = {}
    _, border = im.remove_border_cells(labels, params.border_margin_um / px)
    reason.update({int(i): "border" for i in border})
    cell_area_px = np.bincount(labels.ravel()) + im.skeleton_shares(skeleton, labels)
    too_small = np.nonzero(cell_area_px * px ** 2 < params.min_cell_area_um2)[0]
    reason.update({int(i): "small" for i in too_small if i > 0 and int(i) not in reason})
    if user_mask is not None:
        _, masked = im.apply_user_mask(labels, im.upsample_mask(user_mask, f), params.mask_min_fraction)
        reason.update({int(i): "mask" for i in masked if int(i) not in reason})
    if params.detect_rays:
        rays = im.detect_rays(labels, params.ray_max_width_ratio, params.ray_min_aspect, params.ray_min_cells,
                              params.ray_min_column_overlap)
        reason.update({int(i): "ray" for i in rays if int(i) not in reason})

    all_labels = np.arange(1, int(labels.max()) + 1)
    candidates = np.array([i for i in all_labels if int(i) not in reason], dtype=int)
    distance = im.skeleton_distance(skeleton)
    table = im.measure_cells(labels, skeleton, ~walls, px, distance, candidates)
    lumen_labels = im.cell_lumens(labels, ~walls)
    slices = ndimage.find_objects(labels)
    t_cml_px = params.cml_thickness_um / px

    tracheids, kept_rows, kept_labels = [], [], []
    thickness_key = {"mean": "mean_wall_thickness_um", "area_preserving": "area_preserving_wall_thickness_um"}
    for k, label in enumerate(candidates):
        t_wall = table[thickness_key[params.rebuild_thickness]][k]
        if not table["lumen_area_um2"][k] > 0 or not np.isfinite(t_wall):
            reason[int(label)] = "no_lumen"
            continue
        if t_wall / px <= t_cml_px + 1.0:  # the lumen must lie inside the outer perimeter
            reason[int(label)] = "rebuild"
            continue
        outer, lumen = _rebuild_cell(distance, labels, label, slices[label - 1], t_cml_px, t_wall / px, px, params)
        if outer is None:
            reason[int(label)] = "no_lumen" if im.cell_contour(distance, labels, label, t_wall / px,
                                                               slices[label - 1]) is None else "rebuild"
            continue
        tracheids.append(Tracheid(len(tracheids) + 1, outer, lumen, float(t_wall),
                                  {"source": "segmentation", "label": int(label),
                                   "lumen_area_measured_um2": float(table["lumen_area_um2"][k]),
                                   "wall_area_um2": float(table["wall_area_um2"][k]),
                                   "skeleton_length_um": float(table["skeleton_length_um"][k]),
                                   "mean_wall_thickness_um": float(table["mean_wall_thickness_um"][k]),
                                   "wall_thickness_definition": params.rebuild_thickness}))
        kept_rows.append(k)
        kept_labels.append(int(label))
    if not tracheids:
        raise InputError("no closed cell survived segmentation (check the pixel size, the channel and the mask)")

    region_centroids = ndimage.center_of_mass(labels > 0, labels, all_labels)
    for label, why in sorted(reason.items()):
        r, c = region_centroids[label - 1]
        dropped.append(DroppedCell(label, why, tuple(im.pixel_to_tissue(r, c, up_shape, px).tolist())))

    kept = np.array(kept_labels, dtype=int)
    pairs = _pair_counts(skeleton, labels)
    outlines, holes = [], []
    min_shared_px = max(3, int(np.ceil(1.0 / px)))  # a shared wall of at least 1 µm
    for members in _groups(kept, pairs, min_shared_px):
        contours = _group_contours(labels, skeleton, members)
        outline = _smooth_curve(contours[0], up_shape, px, params)
        outlines.append(outline)
        for contour in contours[1:]:
            if polygons.area(contour) * px ** 2 >= params.min_region_area_um2:
                holes.append(_smooth_curve(contour, up_shape, px, params))

    from dolfdens import __version__
    import skimage

    counts = collections.Counter(d.reason for d in dropped)
    provenance.update({
        "source": "segmentation",
        "image_shape": [int(shape[0]), int(shape[1])],
        "pixel_size_um": pixel_size_um,
        "channel": channel_name,
        "parameters": params.to_dict(),
        "coordinates": "x = col*s (tangential), y = (rows - row)*s (radial, up), s = pixel_size_um; "
                       "pixel (r, c) covers [r, r+1) x [c, c+1)",
        "kept": len(tracheids),
        "dropped": {why: counts.get(why, 0) for why in DROP_REASONS},
        "dolfdens_version": __version__,
        "scikit_image_version": skimage.__version__,
    })
    geometry = TissueGeometry(tracheids, outlines, holes, params.cml_thickness_um, pixel_size_um, provenance)
    geometry.check()

    rows = np.array(kept_rows, dtype=int)
    cells = {
        "id": geometry.ids,
        "label": kept,
        "centroid_x_um": np.array([t.centroid[0] for t in tracheids]),
        "centroid_y_um": np.array([t.centroid[1] for t in tracheids]),
        "lumen_area_um2": geometry.lumen_areas,
        "wall_thickness_um": geometry.wall_thicknesses,
    }
    for key, values in table.items():
        if key == "label":
            continue
        name = key.replace("_um", "_measured_um", 1) if key in cells else key
        cells[name] = np.asarray(values)[rows]
    return SegmentationResult(geometry, cells, labels, skeleton, lumen_labels,
                              {int(label): int(t.id) for label, t in zip(kept, tracheids)}, dropped, f,
                              pixel_size_um, (int(shape[0]), int(shape[1])), channel_name)


def lumen_mask(geometry: TissueGeometry, shape: tuple[int, int], pixel_size_um: float) -> np.ndarray:
    """Boolean image of ``shape`` that is True inside the tracheids' lumen perimeters.

    Pixels whose centre lies inside a lumen polygon are set; coordinates as in
    :func:`~dolfdens.tissue.image.pixel_to_tissue` with ``pixel_size_um`` (µm/px).
    """
    from skimage import draw

    mask = np.zeros(shape, dtype=bool)
    for tracheid in geometry.tracheids:
        rc = im.tissue_to_pixel(tracheid.lumen, shape, pixel_size_um)
        rr, cc = draw.polygon(rc[:, 0], rc[:, 1], shape=shape)
        mask[rr, cc] = True
    return mask
