"""The files of a segmentation: ``geometry.json``, ``cells.csv``, ``lumens.png`` and ``overlay.png``.

What ``dolfdens segment`` writes for a :class:`~dolfdens.tissue.segment.SegmentationResult`:

* ``geometry.json`` — the tissue geometry (:mod:`dolfdens.tissue.geometry`), ready to mesh;
* ``cells.csv`` — one row per tracheid: ``id, centroid_x, centroid_y, lumen_area_um2,
  wall_thickness_um`` (centroid of the lumen in µm, x tangential, y radial up the image);
* ``lumens.png`` — the tracheids' lumens, white, on the input image's pixel grid;
* ``overlay.png`` — the segmentation drawn over the micrograph, dropped cells marked with why.
"""
from __future__ import annotations

import csv
import pathlib

import numpy as np

from dolfdens.tissue.geometry import TissueGeometry
from dolfdens.tissue.overlay import save_overlay
from dolfdens.tissue.segment import SegmentationResult, lumen_mask

#: Columns of ``cells.csv``: the tracheid id, its lumen centroid (µm), lumen area (µm²) and wall thickness (µm).
CSV_COLUMNS = ("id", "centroid_x", "centroid_y", "lumen_area_um2", "wall_thickness_um")


def write_cells_csv(path: str | pathlib.Path, cells: dict) -> pathlib.Path:
    """``cells.csv`` with the columns of :data:`CSV_COLUMNS` (µm, µm²) from a segmentation's ``cells`` table."""
    keys = ("id", "centroid_x_um", "centroid_y_um", "lumen_area_um2", "wall_thickness_um")
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for row in zip(*(cells[k] for k in keys)):
            writer.writerow([int(row[0])] + [f"{float(v):.6g}" for v in row[1:]])
    return pathlib.Path(path)


def save_lumen_mask(path: str | pathlib.Path, geometry: TissueGeometry, shape: tuple[int, int],
                    pixel_size_um: float) -> pathlib.Path:
    """``lumens.png``: :func:`~dolfdens.tissue.segment.lumen_mask` as an 8-bit image, lumens white."""
    from skimage import io

    lumens = lumen_mask(geometry, shape, pixel_size_um)
    io.imsave(str(path), (lumens * 255).astype(np.uint8), check_contrast=False)
    return pathlib.Path(path)


def save_segmentation(result: SegmentationResult, image: np.ndarray, out: str | pathlib.Path) -> dict[str, pathlib.Path]:
    """Write the four files of a segmentation into the folder ``out`` (made if missing).

    ``image`` is the micrograph as read (:func:`~dolfdens.tissue.segment.read_image`), drawn under
    the overlay. Returns the path of each file by its name.
    """
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return {"geometry.json": result.geometry.save(out / "geometry.json"),
            "cells.csv": write_cells_csv(out / "cells.csv", result.cells),
            "lumens.png": save_lumen_mask(out / "lumens.png", result.geometry, result.image_shape,
                                          result.pixel_size_um),
            "overlay.png": save_overlay(result, image, out / "overlay.png")}
