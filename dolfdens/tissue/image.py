"""Micrograph → cells: the image-processing steps of docs/theory.md §3, each a plain function over arrays.

The steps, in the order :func:`dolfdens.tissue.segment.segment_image` runs them::

    color_channel → flatten_illumination → upsample → enhance_contrast → [equalize]
    → otsu_walls → close_walls → close_lumens → wall_skeleton → cell_regions
    → remove_small_regions → remove_border_cells / apply_user_mask / detect_rays
    → measure_cells → cell_contour

Conventions
-----------
* Images are 2-D float arrays in [0, 1] after :func:`color_channel`; masks are boolean; label
  images are integer with 0 on the skeleton (the walls' centre lines).
* Cell walls are *dark*. With safranin (magenta walls, white lumens) the walls absorb green
  light: on the real section ``conifer_earlywood_section.png`` Otsu's two classes are separated
  by 6.8 pooled standard deviations in the green channel, 3.4 in the red and 3.9 in the blue
  (:func:`channel_separation`); segmented in the red channel it keeps 1 of its 13 tracheids,
  in the green all 13. docs/theory.md §3 names the red channel, which is the right one for stains that
  absorb red (toluidine or astra blue); :func:`color_channel` therefore takes the channel by
  name, and ``"auto"`` (the default of the segmentation) picks the one that separates the two
  classes best.
* Pixel coordinates: pixel ``(r, c)`` covers ``[r, r+1) × [c, c+1)``; :func:`pixel_to_tissue`
  maps them to tissue coordinates in µm with x = T along the columns and y = R pointing *up*
  the image (``y = (n_rows − row) · pixel size``; towards the pith when, as in the real section,
  the pith is at the top), so the tissue is not mirrored.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage
from skimage import exposure, filters, measure, morphology, transform

from dolfdens.errors import InputError
from dolfdens.tissue import polygons

#: Colour channel indices of an RGB(A) image.
CHANNELS = {"red": 0, "green": 1, "blue": 2}


# ------------------------------------------------------------------------------------ intensity
def as_unit_float(image: np.ndarray) -> np.ndarray:
    """An image as floats: integer images divided by their dtype's largest value (so uint8 255 → 1),
    booleans as 0 and 1, float images taken as they are (not clipped); any other dtype is an
    :class:`~dolfdens.errors.InputError`."""
    image = np.asarray(image)
    if image.dtype == bool:
        return image.astype(float)
    if np.issubdtype(image.dtype, np.integer):
        return image.astype(float) / np.iinfo(image.dtype).max
    if np.issubdtype(image.dtype, np.floating):
        return image.astype(float)
    raise InputError(f"image must hold numbers, got dtype {image.dtype}")


def _check_image(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] in (3, 4):
        return image
    if image.ndim == 2:
        return image
    raise InputError(f"expected a grey (H, W) or colour (H, W, 3|4) image, got an array of shape {image.shape}")


def channel_separation(image: np.ndarray) -> dict[str, float]:
    """How well each colour channel separates dark walls from bright lumens.

    For each channel, Otsu's threshold splits the pixels in two classes; the separation is the
    distance between the class means in units of the pooled class standard deviation (Fisher's
    criterion). Values above ~3 give a clean threshold.

    Parameters
    ----------
    image
        RGB(A) image ``(H, W, 3|4)``, any numeric dtype.
    """
    image = _check_image(image)
    if image.ndim != 3:
        raise InputError("channel_separation needs a colour image (H, W, 3|4)")
    result = {}
    for name, index in CHANNELS.items():
        channel = as_unit_float(image[..., index]).ravel()
        if channel.max() <= channel.min():
            result[name] = 0.0
            continue
        threshold = filters.threshold_otsu(channel)
        dark, bright = channel[channel <= threshold], channel[channel > threshold]
        pooled = np.sqrt(0.5 * (dark.var() + bright.var()))
        result[name] = float((bright.mean() - dark.mean()) / pooled) if pooled > 0 else float("inf")
    return result


def color_channel(image: np.ndarray, channel: str = "auto") -> tuple[np.ndarray, str]:
    """One channel of a micrograph as floats in [0, 1], and the channel's name.

    Parameters
    ----------
    image
        ``(H, W)`` grey or ``(H, W, 3|4)`` colour image, integer (scaled by the dtype's range) or
        float in [0, 1].
    channel
        ``"red"``, ``"green"``, ``"blue"`` or ``"auto"`` (the channel with the largest
        :func:`channel_separation`; green for safranin-stained sections). A grey image is
        returned as it is, whatever ``channel`` says, with the name ``"grey"``.
    """
    image = _check_image(image)
    if channel not in (*CHANNELS, "auto"):
        raise InputError(f"colour channel must be one of {', '.join(CHANNELS)} or auto, got {channel!r}")
    if image.ndim == 2:
        return as_unit_float(image), "grey"
    if channel == "auto":
        separation = channel_separation(image)
        channel = max(separation, key=separation.get)
    return as_unit_float(image[..., CHANNELS[channel]]), channel


def red_channel(image: np.ndarray) -> np.ndarray:
    """The red channel of an RGB(A) micrograph as floats in [0, 1] (the channel docs/theory.md §3 names)."""
    return color_channel(image, "red")[0]


def upsample(image: np.ndarray, factor: int) -> np.ndarray:
    """Bicubic upsampling by an integer ``factor`` (pixel centres stay where they were).

    Upsampling before thresholding puts the skeleton and the distance offsets of docs/theory.md §3 on a
    finer grid, so that a wall of 4 px is not resolved by a 1 px skeleton and 1 px steps.
    """
    factor = _positive_int(factor, "upsampling factor")
    image = np.asarray(image, dtype=float)
    if factor == 1:
        return image.copy()
    shape = (image.shape[0] * factor, image.shape[1] * factor)
    resized = transform.resize(image, shape, order=3, mode="edge", anti_aliasing=False, preserve_range=True)
    return np.clip(resized, image.min(), image.max())


def upsample_mask(mask: np.ndarray, factor: int) -> np.ndarray:
    """Nearest-neighbour upsampling of a mask or label image by an integer ``factor``."""
    factor = _positive_int(factor, "upsampling factor")
    return np.repeat(np.repeat(np.asarray(mask), factor, axis=0), factor, axis=1)


def enhance_contrast(image: np.ndarray, low_percentile: float = 1.0, high_percentile: float = 99.0) -> np.ndarray:
    """Stretch intensities linearly so that the given percentiles map to 0 and 1 (clipped).

    Parameters
    ----------
    image
        Float image.
    low_percentile, high_percentile
        Percentiles (0–100) mapped to 0 and 1.
    """
    if not 0.0 <= low_percentile < high_percentile <= 100.0:
        raise InputError(f"contrast percentiles must satisfy 0 ≤ low < high ≤ 100, got {low_percentile}, {high_percentile}")
    image = np.asarray(image, dtype=float)
    low, high = np.percentile(image, [low_percentile, high_percentile])
    if not high > low:
        raise InputError(f"the image has no contrast (its {low_percentile}th and {high_percentile}th "
                         f"percentiles are both {low:.4g}): nothing to segment")
    return np.clip((image - low) / (high - low), 0.0, 1.0)


def flatten_illumination(image: np.ndarray, window_px: float) -> np.ndarray:
    """Divide out uneven illumination: the image over its local lumen brightness (flat-field).

    In bright-field microscopy the recorded intensity is illumination × transmittance; lumens
    transmit fully, so the brightness of the lumens *is* the illumination. It is measured in
    windows of ``window_px`` (which must hold a lumen: 1–2 cells) on a grid of half-overlapping
    windows: in each, the median of the pixels brighter than half-way between the window's 5th
    and 95th percentiles (its lumen pixels; a median, so a gradient across the window does not
    bias it towards its bright side). Between window centres it is interpolated linearly and
    extrapolated linearly to the border, so a linear illumination gradient is removed exactly.
    The result is the transmittance: about 1 in lumens, everywhere.

    Parameters
    ----------
    image
        Float image, bright lumens.
    window_px
        Window size, px.
    """
    from scipy.interpolate import RegularGridInterpolator

    image = np.asarray(image, dtype=float)
    if not window_px >= 4:
        raise InputError(f"illumination window must be at least 4 px, got {window_px!r}")
    half = int(np.ceil(window_px / 2))
    axes = []
    for size in image.shape:  # window centres: half a window in from both ends, ~half a window apart
        n = max(int(np.ceil((size - 2 * half) / half)) + 1, 1) if size > 2 * half else 1
        axes.append(np.linspace(min(half, size / 2), max(size - half, size / 2), n))
    level = np.empty((len(axes[0]), len(axes[1])))
    for i, r in enumerate(axes[0]):
        for j, c in enumerate(axes[1]):
            window = image[max(int(r) - half, 0):int(r) + half, max(int(c) - half, 0):int(c) + half]
            low, high = np.percentile(window, [5, 95])
            level[i, j] = np.median(window[window >= 0.5 * (low + high)])
    if level.shape == (1, 1):
        return image / max(level[0, 0], 1e-6)
    points = [a if len(a) > 1 else np.array([a[0] - 1, a[0] + 1]) for a in axes]
    values = level
    for axis, a in enumerate(axes):
        if len(a) == 1:
            values = np.repeat(values, 2, axis=axis)
    interpolate = RegularGridInterpolator(points, values, method="linear", bounds_error=False, fill_value=None)
    rows, cols = np.meshgrid(np.arange(image.shape[0]) + 0.5, np.arange(image.shape[1]) + 0.5, indexing="ij")
    background = interpolate(np.stack([rows.ravel(), cols.ravel()], axis=1)).reshape(image.shape)
    return image / np.maximum(background, 1e-6)


def equalize(image: np.ndarray, kernel_size_px: int | None = None, clip_limit: float = 0.01,
             method: str = "clahe") -> np.ndarray:
    """Histogram equalisation: adaptive (CLAHE) or global.

    CLAHE (``skimage.exposure.equalize_adapthist``) equalises tiles of ``kernel_size_px`` and
    blends them; global equalisation (``skimage.exposure.equalize_hist``) maps intensities by
    their cumulative histogram.

    Either makes the threshold follow pixel *counts* instead of intensities, which moves lumen
    edges: on rendered sections with 0.6–1 µm blur, CLAHE before thresholding shrinks lumens by
    5–15 %. :func:`~dolfdens.tissue.segment.segment_image` therefore does not equalise by default
    (it flattens the illumination with :func:`flatten_illumination` instead); use this for
    badly stained sections where the walls' darkness varies a lot.

    Parameters
    ----------
    image
        Float image in [0, 1].
    kernel_size_px
        CLAHE tile size, px (default 1/8 of the image, scikit-image's default); tiles must hold
        both walls and lumens (about two cells across) or a lumen-only tile amplifies noise.
    clip_limit
        CLAHE contrast limit in (0, 1]; higher gives more contrast.
    method
        ``"clahe"``, ``"global"``, or ``"none"`` (return the image unchanged).
    """
    image = np.clip(np.asarray(image, dtype=float), 0.0, 1.0)
    if method == "none":
        return image
    if method == "global":
        return exposure.equalize_hist(image)
    if method != "clahe":
        raise InputError(f"equalisation method must be 'clahe', 'global' or 'none', got {method!r}")
    if not 0.0 < clip_limit <= 1.0:
        raise InputError(f"CLAHE clip limit must be in (0, 1], got {clip_limit!r}")
    if kernel_size_px is not None:
        kernel_size_px = max(int(round(kernel_size_px)), 8)
    return exposure.equalize_adapthist(image, kernel_size=kernel_size_px, clip_limit=clip_limit)


# ------------------------------------------------------------------------------------ masks
def wall_threshold(image: np.ndarray, refine: bool = True) -> float:
    """Intensity below which a pixel is wall: Otsu's threshold, refined to the half-way level.

    Otsu's threshold splits the pixels into two classes; where it falls between them depends on
    the classes' sizes and on the blurred pixels along every edge. With ``refine`` the threshold
    is moved to half-way between the two classes' peaks (the modes of each class's smoothed
    histogram): a step edge blurred by a symmetric point-spread function crosses that level at
    its true position, so lumen sizes do not change with the blur.

    Parameters
    ----------
    image
        Float image (any range), walls dark.
    refine
        False returns Otsu's threshold itself.
    """
    image = np.asarray(image, dtype=float)
    low, high = float(image.min()), float(image.max())
    if not high > low:
        raise InputError("the image is uniform: Otsu's threshold needs two intensity classes")
    otsu = float(filters.threshold_otsu(image))
    if not refine:
        return otsu
    counts, edges = np.histogram(image, bins=256, range=(low, high))
    centres = 0.5 * (edges[1:] + edges[:-1])
    counts = ndimage.gaussian_filter1d(counts.astype(float), 2.0)  # noise in a histogram of 256 bins
    dark = centres <= otsu
    if dark.all() or not dark.any():
        return otsu
    return 0.5 * (centres[dark][np.argmax(counts[dark])] + centres[~dark][np.argmax(counts[~dark])])


def otsu_walls(image: np.ndarray, refine: bool = True) -> np.ndarray:
    """Walls = pixels at or below :func:`wall_threshold` (stained walls are dark in the chosen channel)."""
    image = np.asarray(image, dtype=float)
    return image <= wall_threshold(image, refine)


def _closing(mask: np.ndarray, radius_px: float) -> np.ndarray:
    """Binary closing with a disk; the image is padded by replication so borders do not erode."""
    mask = np.asarray(mask, dtype=bool)
    radius = int(round(radius_px))
    if radius_px < 0:
        raise InputError(f"closing radius must be ≥ 0 px, got {radius_px!r}")
    if radius == 0:
        return mask.copy()
    padded = np.pad(mask, radius + 1, mode="edge")
    closed = ndimage.binary_closing(padded, structure=morphology.disk(radius))
    return closed[radius + 1:-radius - 1, radius + 1:-radius - 1]


def close_walls(walls: np.ndarray, radius_px: float) -> np.ndarray:
    """Morphological closing of the wall mask with a disk of ``radius_px``: bridges breaks in walls
    narrower than about 2·radius (a wall broken by the threshold would merge two cells)."""
    return _closing(walls, radius_px)


def close_lumens(walls: np.ndarray, radius_px: float) -> np.ndarray:
    """Closing of the *inverted* wall mask (the lumens): removes dark specks narrower than about
    2·radius from lumens and smooths lumen edges. Returns the wall mask.

    The radius must stay below half the thinnest double wall, or thin walls are opened.
    """
    return ~_closing(~np.asarray(walls, dtype=bool), radius_px)


def neighbour_labels(labels: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Labels of the 3×3 neighbourhood of each pixel ``(rows[k], cols[k])`` of a label image.

    Returns an integer array ``(k, 9)``, row-major over the offsets (−1, −1) … (+1, +1), the pixel
    itself in column 4; neighbours outside the image count as label 0 (the skeleton's label).
    """
    padded = np.pad(labels, 1)
    offsets = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
    return np.stack([padded[rows + 1 + dr, cols + 1 + dc] for dr, dc in offsets], axis=1)


def _distinct_nonzero(neighbours: np.ndarray) -> np.ndarray:
    """Number of distinct non-zero labels in each row of ``neighbours``."""
    s = np.sort(neighbours, axis=1)
    new = np.ones_like(s, dtype=bool)
    new[:, 1:] = s[:, 1:] != s[:, :-1]
    return np.count_nonzero(new & (s > 0), axis=1)


def _frame(shape: tuple[int, int]) -> np.ndarray:
    frame = np.zeros(shape, dtype=bool)
    frame[[0, -1], :] = True
    frame[:, [0, -1]] = True
    return frame


def wall_skeleton(walls: np.ndarray, max_spur_px: float = 10.0) -> np.ndarray:
    """One-pixel-wide centre lines of the walls, closed by the image frame, without spurs.

    ``skimage.morphology.skeletonize`` thins the wall mask with the image's outermost pixels set
    to wall, so that every wall running out of the image joins the frame and cells cut by the
    border stay separate from each other (rather than flowing together around line ends).

    Spurs are then pruned: a spur is a connected piece of skeleton, at most ``max_spur_px``
    pixels long, whose pixels all touch a single cell region in their 3×3 neighbourhood. It
    separates nothing (a branch into a bump of a wall, a speck in a lumen) and would dent the
    distance-to-skeleton field that the walls are rebuilt from. Longer dangling lines are kept:
    they are walls whose far end is broken, and removing them would merge more cells. Pixels
    that separate two regions, and the frame, are never removed, so pruning merges no cells.
    """
    walls = np.asarray(walls, dtype=bool)
    frame = _frame(walls.shape)
    skeleton = morphology.skeletonize(walls | frame) | frame
    regions = measure.label(~skeleton, connectivity=1)
    rows, cols = np.nonzero(skeleton & ~frame)
    one_sided = np.zeros_like(skeleton)
    one_sided[rows, cols] = _distinct_nonzero(neighbour_labels(regions, rows, cols)) == 1
    pieces, n = ndimage.label(one_sided, structure=np.ones((3, 3)))
    size = np.bincount(pieces.ravel(), minlength=n + 1)
    spur = (size <= max_spur_px) & (np.arange(n + 1) > 0)
    return skeleton & ~spur[pieces]


def cell_regions(skeleton: np.ndarray) -> np.ndarray:
    """Label the regions between skeleton lines (4-connected, so an 8-connected line separates them);
    0 on the skeleton."""
    return measure.label(~np.asarray(skeleton, dtype=bool), connectivity=1)


def remove_small_regions(skeleton: np.ndarray, labels: np.ndarray, min_area_px: float,
                         max_spur_px: float = 10.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge regions smaller than ``min_area_px`` into the walls.

    Tiny regions are not cells: loops of the skeleton around a bright speck inside a thick wall,
    a dark speck in a lumen, or slivers between the image frame and a wall running along it.
    Inside the image they are filled and thinned again with the skeleton around them
    (:func:`wall_skeleton` with ``max_spur_px``), so the centre line of the wall runs through
    them; slivers cut by the image border are simply added to the skeleton (thinning them again
    next to the frame would only make new slivers, and the cells there are cut anyway).

    Returns
    -------
    skeleton, labels
        The new skeleton and its cell labels.
    removed
        ``(k, 2)`` centroids (row, col, px) of the removed regions inside the image, for
        reporting (slivers at the border are artefacts of the frame, not cells, and are not listed).
    """
    skeleton = np.asarray(skeleton, dtype=bool)
    slivers = np.zeros_like(skeleton)
    removed = []
    for _ in range(4):  # re-thinning can leave a new tiny loop; it converges in one or two rounds
        areas = np.bincount(labels.ravel())
        small = np.nonzero(areas < min_area_px)[0]
        small = small[small > 0]
        if len(small) == 0:
            break
        _, cut = remove_border_cells(labels)
        interior = np.setdiff1d(small, cut)
        if len(interior):
            removed.append(np.array(ndimage.center_of_mass(labels > 0, labels, interior)).reshape(-1, 2))
        inside = np.isin(labels, interior)
        slivers |= np.isin(labels, np.intersect1d(small, cut))
        if inside.any():
            skeleton = wall_skeleton(skeleton | inside, max_spur_px)
        skeleton = skeleton | slivers
        labels = cell_regions(skeleton)
    removed = np.vstack(removed) if removed else np.zeros((0, 2))
    return skeleton, labels, removed


def remove_border_cells(labels: np.ndarray, margin_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Zero the regions cut by the image border; returns (labels, removed ids).

    A region is cut when it comes within ``margin_px`` of the image's outermost pixels (which
    :func:`wall_skeleton` makes the frame of the skeleton). A margin of about a wall's half
    thickness also drops cells whose outer wall is only partly in the image: the centre line of
    a wall cut lengthwise is not where the cell ends.
    """
    labels = np.asarray(labels)
    band = max(int(np.ceil(margin_px)), 1) + 1
    edge = np.concatenate([labels[:band].ravel(), labels[-band:].ravel(),
                           labels[:, :band].ravel(), labels[:, -band:].ravel()])
    removed = np.unique(edge[edge > 0])
    out = labels.copy()
    out[np.isin(out, removed)] = 0
    return out, removed


def apply_user_mask(labels: np.ndarray, mask: np.ndarray, min_fraction: float = 0.5
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Zero the regions that a user mask covers (white = exclude: rays, defects, damaged cells).

    A region is excluded when at least ``min_fraction`` of its pixels are under the mask, so a
    mask painted roughly over a ray excludes the ray cells but not the tracheids it brushes.
    Returns (labels, removed ids).
    """
    labels = np.asarray(labels)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != labels.shape:
        raise InputError(f"mask of shape {mask.shape} does not match the image's {labels.shape}")
    if not 0.0 < min_fraction <= 1.0:
        raise InputError(f"mask fraction must be in (0, 1], got {min_fraction!r}")
    n = labels.max() + 1
    area = np.bincount(labels.ravel(), minlength=n)
    covered = np.bincount(labels[mask], minlength=n)
    fraction = covered / np.maximum(area, 1)
    removed = np.nonzero(fraction >= min_fraction)[0]
    removed = removed[removed > 0]
    out = labels.copy()
    out[np.isin(out, removed)] = 0
    return out, removed


def detect_rays(labels: np.ndarray, max_width_ratio: float = 0.6, min_aspect: float = 3.0,
                min_cells: int = 2, min_column_overlap: float = 0.5) -> np.ndarray:
    """Ids of the regions that belong to a ray: narrow, radially elongated cells stacked in a column.

    In a transverse section a ray is a file of cells one cell wide running radially (down the
    image's columns); its cells are far narrower tangentially than tracheids and much longer
    radially than wide. With a region's *mean tangential width* w = area / radial extent (robust
    to slanted walls, unlike the bounding box) and its *aspect* = radial extent / w:

    1. *candidates*: w below ``max_width_ratio`` × the median w of the whole regions (those
       that touch no border), and aspect above ``min_aspect``. Regions cut by the left or right
       border have a meaningless width and are never candidates; regions cut by the top or
       bottom border are (cutting only lowers their aspect);
    2. *connection along a column*: candidates whose column spans overlap by at least
       ``min_column_overlap`` of the narrower span are chained; chains of at least ``min_cells``
       candidates are rays, so a single odd tracheid is never taken for one;
    3. *the band*: any other narrow region (w below the same bound) whose column span lies at
       least half inside a ray's column band joins it (short ray cells, cut ends).

    Parameters
    ----------
    labels
        Cell labels (0 = skeleton); include the regions cut by the border, they help chaining.
    max_width_ratio, min_aspect, min_cells, min_column_overlap
        Thresholds of the criterion above (dimensionless).

    Returns
    -------
    numpy.ndarray
        Labels of the ray regions (empty when there is no ray).
    """
    labels = np.asarray(labels)
    if not 0.0 < max_width_ratio < 1.0 or min_aspect <= 0 or min_cells < 1 or not 0.0 < min_column_overlap <= 1.0:
        raise InputError(f"ray criterion needs 0 < width ratio < 1, aspect > 0, cells ≥ 1, 0 < overlap ≤ 1; got "
                         f"{max_width_ratio}, {min_aspect}, {min_cells}, {min_column_overlap}")
    slices = ndimage.find_objects(labels)
    ids = np.array([i + 1 for i, s in enumerate(slices) if s is not None], dtype=int)
    if len(ids) == 0:
        return ids
    boxes = np.array([[slices[i - 1][0].start, slices[i - 1][0].stop, slices[i - 1][1].start, slices[i - 1][1].stop]
                      for i in ids])
    area = np.bincount(labels.ravel(), minlength=labels.max() + 1)[ids]
    height = boxes[:, 1] - boxes[:, 0]
    span = boxes[:, 3] - boxes[:, 2]
    mean_width = area / height
    side_cut = (boxes[:, 2] <= 1) | (boxes[:, 3] >= labels.shape[1] - 1)
    whole = ~side_cut & (boxes[:, 0] > 1) & (boxes[:, 1] < labels.shape[0] - 1)
    reference = np.median(mean_width[whole]) if whole.any() else np.median(mean_width)
    narrow = (mean_width < max_width_ratio * reference) & ~side_cut
    candidate = narrow & (height > min_aspect * mean_width)
    c = np.nonzero(candidate)[0]
    if len(c) == 0:
        return np.zeros(0, dtype=int)
    lo, hi = boxes[c, 2], boxes[c, 3]
    overlap = np.minimum(hi[:, None], hi[None, :]) - np.maximum(lo[:, None], lo[None, :])
    linked = overlap >= min_column_overlap * np.minimum(span[c][:, None], span[c][None, :])
    n_chains, chain = connected_components(linked)
    ray = np.zeros(len(ids), dtype=bool)
    for k in range(n_chains):
        members = c[chain == k]
        if len(members) < min_cells:
            continue
        ray[members] = True
        band_lo, band_hi = boxes[members, 2].min(), boxes[members, 3].max()
        inside = (np.minimum(boxes[:, 3], band_hi) - np.maximum(boxes[:, 2], band_lo)) >= 0.5 * span
        ray |= narrow & inside
    return ids[ray]


def connected_components(adjacency: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the undirected graph with the (n, n) boolean ``adjacency`` matrix.

    Returns the number of components and, for each of the n nodes, the index of its component
    (0 … count − 1), as :func:`scipy.sparse.csgraph.connected_components` numbers them.
    """
    from scipy.sparse import csgraph, csr_matrix

    return csgraph.connected_components(csr_matrix(adjacency), directed=False)


# ------------------------------------------------------------------------------------ measures
def skeleton_distance(skeleton: np.ndarray) -> np.ndarray:
    """Euclidean distance of every pixel centre to the nearest skeleton pixel centre, px."""
    return ndimage.distance_transform_edt(~np.asarray(skeleton, dtype=bool))


def pixel_to_tissue(rows, cols, shape: tuple[int, int], pixel_size_um: float) -> np.ndarray:
    """Pixel index coordinates (centre of pixel (r, c) at (r, c)) → tissue coordinates ``(x, y)`` in µm.

    x = (col + ½) · pixel size (tangential), y = (n_rows − row − ½) · pixel size (radial, up), so
    the image spans [0, W·s] × [0, H·s] and the tissue is not mirrored.
    """
    rows = np.asarray(rows, dtype=float)
    cols = np.asarray(cols, dtype=float)
    return np.stack([(cols + 0.5) * pixel_size_um, (shape[0] - rows - 0.5) * pixel_size_um], axis=-1)


def tissue_to_pixel(points_um: np.ndarray, shape: tuple[int, int], pixel_size_um: float) -> np.ndarray:
    """Inverse of :func:`pixel_to_tissue`: ``(x, y)`` µm → pixel index coordinates ``(row, col)``."""
    p = np.asarray(points_um, dtype=float)
    return np.stack([shape[0] - p[..., 1] / pixel_size_um - 0.5, p[..., 0] / pixel_size_um - 0.5], axis=-1)


def skeleton_shares(skeleton: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Area (px) of the skeleton that belongs to each region: every skeleton pixel is shared equally
    among the distinct regions in its 3×3 neighbourhood. Indexed by label (entry 0 unused)."""
    rows, cols = np.nonzero(skeleton)
    neighbours = neighbour_labels(labels, rows, cols)
    s = np.sort(neighbours, axis=1)
    first = np.ones_like(s, dtype=bool)
    first[:, 1:] = s[:, 1:] != s[:, :-1]
    first &= s > 0
    count = np.count_nonzero(first, axis=1)
    weight = np.where(first, 1.0 / np.maximum(count, 1)[:, None], 0.0)
    return np.bincount(s.ravel(), weights=weight.ravel(), minlength=labels.max() + 1)


def cell_lumens(labels: np.ndarray, lumens: np.ndarray) -> np.ndarray:
    """The lumen of each cell: the largest lumen component inside its region, holes filled.

    Returns a label image: the owning cell's label on its lumen pixels, 0 elsewhere.
    """
    labels = np.asarray(labels)
    inside = np.asarray(lumens, dtype=bool) & (labels > 0)
    parts, n = ndimage.label(inside)  # 4-connected: parts cannot cross a skeleton line
    if n == 0:
        return np.zeros_like(labels)
    size = np.bincount(parts.ravel(), minlength=n + 1)
    owner = np.zeros(n + 1, dtype=labels.dtype)
    flat_parts, flat_labels = parts.ravel(), labels.ravel()
    owner[flat_parts] = flat_labels
    order = np.lexsort((-size[1:], owner[1:])) + 1  # by owner, largest first
    best = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
    chosen = np.zeros(n + 1, dtype=bool)
    chosen[best] = True
    lumen = chosen[parts]
    # Holes: pieces of the rest that do not reach the skeleton (label 0). The walls of every cell
    # reach it, so only specks inside a lumen qualify; filling holes of the whole mask instead
    # would fill whole cells enclosed by a bright background around the section.
    rest, _ = ndimage.label(~lumen)
    reaches_skeleton = np.bincount(rest[labels == 0], minlength=rest.max() + 1) > 0
    reaches_skeleton[0] = True
    return np.where(lumen | ~reaches_skeleton[rest], labels, 0)


def _largest_closed_contour(field: np.ndarray, level: float) -> np.ndarray | None:
    contours = [c for c in measure.find_contours(field, level) if len(c) >= 4 and np.allclose(c[0], c[-1])]
    if not contours:
        return None
    areas = [polygons.area(c) for c in contours]
    return contours[int(np.argmax(areas))][:-1]


def cell_contour(distance: np.ndarray, labels: np.ndarray, label: int, level_px: float,
                 bbox: tuple[slice, slice] | None = None) -> np.ndarray | None:
    """The iso-line ``distance = level_px`` inside one cell: its skeleton boundary moved inward.

    This is the pixel-domain offset of docs/theory.md §3: ``distance`` is :func:`skeleton_distance`, zero
    on the skeleton and set to zero outside the cell, so the iso-line is the cell's skeleton
    boundary shrunk by ``level_px`` (sub-pixel, by linear interpolation between pixel centres).
    A cell pinched in two at that depth yields its larger part.

    Returns
    -------
    numpy.ndarray or None
        ``(n, 2)`` points ``(row, col)`` in pixel index coordinates of the largest closed
        iso-line, first point not repeated; None when the cell is nowhere that deep.
    """
    if bbox is None:
        bbox = ndimage.find_objects((labels == label).astype(int))[0]
    r0, c0 = max(bbox[0].start - 2, 0), max(bbox[1].start - 2, 0)
    r1, c1 = min(bbox[0].stop + 2, labels.shape[0]), min(bbox[1].stop + 2, labels.shape[1])
    field = np.where(labels[r0:r1, c0:c1] == label, distance[r0:r1, c0:c1], 0.0)
    field = np.pad(field, 1)  # closes iso-lines of cells cut by the image border
    contour = _largest_closed_contour(field, level_px)
    if contour is None:
        return None
    return contour + np.array([r0 - 1, c0 - 1])


def area_preserving_depth(depths: np.ndarray, area_px: float) -> float:
    """Depth t (px) at which the part of a cell deeper than t from the skeleton has ``area_px`` pixels.

    ``depths`` are the distances to the skeleton of the cell's pixels. Each pixel counts with the
    fraction of it deeper than t, ``clip(d − t + ½, 0, 1)`` (exact for a straight wall, where
    the iso-line at t cuts pixels linearly), so the area is continuous in t and the root is found
    by bisection. NaN when ``area_px`` is 0 or the cell is smaller.
    """
    depths = np.asarray(depths, dtype=float)
    if not 0 < area_px < len(depths):
        return float("nan")
    low, high = 0.0, float(depths.max()) + 0.5
    for _ in range(40):  # 2⁻⁴⁰ of the cell's depth: far below a pixel
        mid = 0.5 * (low + high)
        if np.clip(depths - mid + 0.5, 0.0, 1.0).sum() > area_px:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def measure_cells(labels: np.ndarray, skeleton: np.ndarray, lumens: np.ndarray, pixel_size_um: float,
                  distance: np.ndarray | None = None, cell_ids: np.ndarray | None = None
                  ) -> dict[str, np.ndarray]:
    """Per-cell measurements of docs/theory.md §3, in µm.

    For each cell (region between skeleton lines):

    * ``cell_area_um2``: region up to the skeleton's centre line (region pixels plus its share of
      the skeleton pixels, :func:`skeleton_shares`);
    * ``lumen_area_um2``: its lumen (:func:`cell_lumens`);
    * ``wall_area_um2`` = cell − lumen area: the wall from the skeleton to the lumen;
    * ``skeleton_length_um``: the cell's perimeter along the skeleton centre line, measured on the
      iso-line δ = ½ px inside it (half-way to the centres of the pixels next to the skeleton)
      and corrected by Steiner's formula for parallel curves, L = L(δ) + 2πδ (exact for a smooth
      convex cell; a polygonal one with n corners of angle α has 2δΣcot(α/2) instead of 2πδ, a
      difference below 1 px per cell);
    * ``mean_wall_thickness_um`` = wall area / skeleton length (docs/theory.md §3);
    * ``area_preserving_wall_thickness_um``: the uniform thickness t for which the part of the
      cell deeper than t from the skeleton has the lumen's area (:func:`area_preserving_depth`):
      a uniform wall of this thickness grown from the skeleton keeps the measured lumen area.
      For a convex polygonal cell it is the root of A_wall = L·t − Σcot(αᵢ/2)·t² (Σ = 4 for a
      rectangle), so it exceeds the mean thickness A/L by the corner term, ≈ 4t²/L: 5–8 % for
      earlywood, 20 % and more for latewood;
    * ``centroid_x_um``, ``centroid_y_um``: lumen centroid in tissue coordinates
      (:func:`pixel_to_tissue`); ``row``, ``col``: the same in pixel index coordinates;
    * ``width_um``, ``height_um``: tangential and radial extent of the region.

    Parameters
    ----------
    labels, skeleton, lumens
        Cell labels, skeleton and lumen mask, all of the same shape.
    pixel_size_um
        Size of one pixel of these arrays, µm/px.
    distance
        :func:`skeleton_distance` of ``skeleton`` (computed when not given).
    cell_ids
        Labels to measure (default all).
    """
    if not pixel_size_um > 0:
        raise InputError(f"pixel size must be positive (µm/px), got {pixel_size_um!r}")
    labels = np.asarray(labels)
    distance = skeleton_distance(skeleton) if distance is None else distance
    slices = ndimage.find_objects(labels)
    if cell_ids is None:
        cell_ids = np.array([i + 1 for i, s in enumerate(slices) if s is not None], dtype=int)
    cell_ids = np.asarray(cell_ids, dtype=int)
    n = labels.max() + 1
    region_px = np.bincount(labels.ravel(), minlength=n).astype(float)
    shares = skeleton_shares(skeleton, labels)
    lumen_labels = cell_lumens(labels, lumens)
    lumen_px = np.bincount(lumen_labels.ravel(), minlength=n).astype(float)
    lumen_px[0] = 0.0
    centroid = np.full((n, 2), np.nan)
    has_lumen = cell_ids[lumen_px[cell_ids] > 0]
    if len(has_lumen):
        centroid[has_lumen] = np.array(ndimage.center_of_mass(lumen_labels > 0, lumen_labels, has_lumen)).reshape(-1, 2)

    length_px = np.full(len(cell_ids), np.nan)
    preserving_px = np.full(len(cell_ids), np.nan)
    for k, label in enumerate(cell_ids):
        box = slices[label - 1]
        contour = cell_contour(distance, labels, label, 0.5, box)
        if contour is not None:
            length_px[k] = np.linalg.norm(np.diff(np.vstack([contour, contour[:1]]), axis=0), axis=1).sum() + np.pi
        preserving_px[k] = area_preserving_depth(distance[box][labels[box] == label], lumen_px[label])
    cell_px = region_px[cell_ids] + shares[cell_ids]
    wall_px = cell_px - lumen_px[cell_ids]
    px, px2 = pixel_size_um, pixel_size_um ** 2
    heights = np.array([slices[i - 1][0].stop - slices[i - 1][0].start for i in cell_ids])
    widths = np.array([slices[i - 1][1].stop - slices[i - 1][1].start for i in cell_ids])
    xy = pixel_to_tissue(centroid[cell_ids, 0], centroid[cell_ids, 1], labels.shape, px)
    with np.errstate(invalid="ignore", divide="ignore"):
        thickness = wall_px / length_px * px
    return {
        "label": cell_ids,
        "cell_area_um2": cell_px * px2,
        "lumen_area_um2": lumen_px[cell_ids] * px2,
        "wall_area_um2": wall_px * px2,
        "skeleton_length_um": length_px * px,
        "mean_wall_thickness_um": thickness,
        "area_preserving_wall_thickness_um": preserving_px * px,
        "centroid_x_um": xy[:, 0],
        "centroid_y_um": xy[:, 1],
        "row": centroid[cell_ids, 0],
        "col": centroid[cell_ids, 1],
        "width_um": widths * px,
        "height_um": heights * px,
    }


def _positive_int(value, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or int(value) != value or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    return int(value)
