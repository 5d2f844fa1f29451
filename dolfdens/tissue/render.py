"""Synthetic micrographs of a tissue geometry: a known truth to test segmentation against.

The picture imitates a safranin-stained transverse section under a light microscope: walls and
CML magenta (dark in the green channel, the one the segmentation picks), lumens, holes and the
space outside the section white, then optical blur, uneven illumination and sensor noise.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from dolfdens.errors import InputError
from dolfdens.tissue import image as im
from dolfdens.tissue.geometry import TissueGeometry

#: Mean colours of the two classes of the real section ``conifer_earlywood_section.png`` (RGB 0–255).
WALL_RGB = (150.0, 70.0, 135.0)
LUMEN_RGB = (235.0, 230.0, 235.0)


def _coverage(polygons_um, shape, pixel_size_um, supersampling):
    """Fraction of each pixel inside the union of ``polygons_um`` (µm), by supersampling."""
    from skimage import draw

    k = supersampling
    fine = np.zeros((shape[0] * k, shape[1] * k), dtype=bool)
    for polygon in polygons_um:
        rc = im.tissue_to_pixel(polygon, shape, pixel_size_um)  # pixel index coordinates
        rr, cc = draw.polygon((rc[:, 0] + 0.5) * k - 0.5, (rc[:, 1] + 0.5) * k - 0.5, shape=fine.shape)
        fine[rr, cc] = True
    return fine.reshape(shape[0], k, shape[1], k).mean(axis=(1, 3))


def render_micrograph(geometry: TissueGeometry, pixel_size_um: float, blur_um: float = 0.5, noise: float = 0.03,
                      illumination_gradient: float = 0.2, seed: int = 0, margin_um: float = 10.0,
                      shape: tuple[int, int] | None = None, supersampling: int = 4) -> np.ndarray:
    """Render ``geometry`` as an RGB light micrograph of a stained transverse section.

    The image uses the coordinates of :func:`dolfdens.tissue.image.pixel_to_tissue` (x along the
    columns, y up the rows, the image spanning [0, W·s] × [0, H·s]), so segmenting it with the
    same pixel size gives back the geometry in its own coordinates.

    Parameters
    ----------
    geometry
        The tissue; its outlines must lie at x, y ≥ 0 (µm).
    pixel_size_um
        Pixel size, µm/px.
    blur_um
        Standard deviation of the Gaussian optical blur, µm.
    noise
        Standard deviation of the additive Gaussian noise, as a fraction of the full range (0–1).
    illumination_gradient
        Relative drop of brightness from the top-left to the bottom-right corner (0 = even
        illumination, 0.3 = 30 % darker in the far corner).
    seed
        Seed of the noise.
    margin_um
        White margin right of and above the geometry when ``shape`` is not given, µm.
    shape
        Image size (rows, cols); default: enough for the outlines plus ``margin_um``.
    supersampling
        Sub-pixels per pixel side for anti-aliased edges.

    Returns
    -------
    numpy.ndarray
        ``(H, W, 3)`` uint8 RGB image.
    """
    if not pixel_size_um > 0:
        raise InputError(f"pixel size must be positive (µm/px), got {pixel_size_um!r}")
    if blur_um < 0 or noise < 0 or not 0 <= illumination_gradient < 1:
        raise InputError(f"need blur ≥ 0 µm, noise ≥ 0 and 0 ≤ illumination gradient < 1; got {blur_um}, "
                         f"{noise}, {illumination_gradient}")
    low, high = geometry.bounding_box
    if np.any(low < 0):
        raise InputError(f"geometry reaches x = {low[0]:.3g}, y = {low[1]:.3g} µm; the renderer draws x, y ≥ 0 "
                         "(translate the geometry)")
    if shape is None:
        shape = (int(np.ceil((high[1] + margin_um) / pixel_size_um)), int(np.ceil((high[0] + margin_um) / pixel_size_um)))
    shape = (int(shape[0]), int(shape[1]))
    tissue = _coverage(geometry.outlines, shape, pixel_size_um, supersampling)
    voids = _coverage([t.lumen for t in geometry.tracheids] + list(geometry.holes), shape, pixel_size_um, supersampling)
    wall = np.clip(tissue - voids, 0.0, 1.0)
    wall_rgb, lumen_rgb = np.array(WALL_RGB) / 255, np.array(LUMEN_RGB) / 255
    picture = lumen_rgb + wall[..., None] * (wall_rgb - lumen_rgb)
    if blur_um > 0:
        sigma = blur_um / pixel_size_um
        picture = np.stack([ndimage.gaussian_filter(picture[..., c], sigma, mode="nearest") for c in range(3)], axis=2)
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
    ramp = 0.5 * (rows / max(shape[0] - 1, 1) + cols / max(shape[1] - 1, 1))
    picture = picture * (1.0 - illumination_gradient * ramp)[..., None]
    rng = np.random.default_rng(seed)
    picture = picture + rng.normal(0.0, noise, picture.shape)
    return np.round(np.clip(picture, 0.0, 1.0) * 255).astype(np.uint8)
