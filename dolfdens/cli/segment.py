"""``dolfdens segment``: a micrograph of a transverse section → tissue geometry (SPEC §3).

Writes into ``--out``:

* ``geometry.json`` — the tissue geometry (:mod:`dolfdens.tissue.geometry`), ready to mesh;
* ``cells.csv`` — one row per tracheid: ``id, centroid_x, centroid_y, lumen_area_um2,
  wall_thickness_um`` (centroid of the lumen in µm, x tangential, y radial up the image);
* ``lumens.png`` — the tracheids' lumens, white, on the input image's pixel grid;
* ``overlay.png`` — the segmentation drawn over the micrograph, dropped cells marked with why.
"""
from __future__ import annotations

import argparse
import pathlib

CSV_COLUMNS = ("id", "centroid_x", "centroid_y", "lumen_area_um2", "wall_thickness_um")


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "segment", help="segment a micrograph of a transverse section into a tissue geometry",
        description="Segment a light micrograph of a transverse wood section (walls stained dark, image rows "
                    "radial) into tracheids and rebuild them as a tissue geometry (SPEC §3). Lengths in µm.")
    parser.add_argument("image", type=pathlib.Path, metavar="IMAGE", help="micrograph (PNG, JPEG, TIFF)")
    parser.add_argument("--pixel-size", type=float, required=True, metavar="UM_PER_PX",
                        help="pixel size in µm per pixel (e.g. 0.441 for 2.2675 px/µm)")
    parser.add_argument("--out", type=pathlib.Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--mask", type=pathlib.Path, metavar="MASK.png",
                        help="exclusion mask of the image's size: white = exclude (rays, defects)")
    parser.add_argument("--channel", choices=("auto", "red", "green", "blue"), default="auto",
                        help="colour channel the walls are dark in (default auto: the best-separating one)")
    parser.add_argument("--no-ray-detection", action="store_true", help="keep narrow radial cells (no automatic rays)")
    parser.add_argument("--rebuild-thickness", choices=("area_preserving", "mean"), default="area_preserving",
                        help="uniform wall each cell is rebuilt with: the one keeping the measured wall area "
                             "(default) or the mean wall thickness wall area / skeleton length")
    parser.set_defaults(func=run)


def write_cells_csv(path: pathlib.Path, cells: dict) -> pathlib.Path:
    """``cells.csv`` with the columns of :data:`CSV_COLUMNS` (µm, µm²)."""
    import csv

    keys = ("id", "centroid_x_um", "centroid_y_um", "lumen_area_um2", "wall_thickness_um")
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for row in zip(*(cells[k] for k in keys)):
            writer.writerow([int(row[0])] + [f"{float(v):.6g}" for v in row[1:]])
    return path


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from mpi4py import MPI
    from skimage import io

    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.tissue.overlay import save_overlay
    from dolfdens.tissue.segment import SegmentationParameters, lumen_mask, read_image, segment_image

    logger = get_logger("segment")
    if not args.pixel_size > 0 or not np.isfinite(args.pixel_size):
        raise InputError(f"--pixel-size must be a positive number of µm per pixel, got {args.pixel_size!r}")
    image, _ = read_image(args.image)
    params = SegmentationParameters(channel=args.channel, detect_rays=not args.no_ray_detection,
                                    rebuild_thickness=args.rebuild_thickness)
    result = segment_image(args.image, args.pixel_size, mask=args.mask, params=params)
    geometry = result.geometry
    if MPI.COMM_WORLD.rank == 0:
        args.out.mkdir(parents=True, exist_ok=True)
        geometry.save(args.out / "geometry.json")
        write_cells_csv(args.out / "cells.csv", result.cells)
        lumens = lumen_mask(geometry, result.image_shape, result.pixel_size_um)
        io.imsave(str(args.out / "lumens.png"), (lumens * 255).astype(np.uint8), check_contrast=False)
        save_overlay(result, image, args.out / "overlay.png")
    dropped = ", ".join(f"{n} {why}" for why, n in result.dropped_counts.items() if n) or "none"
    logger.info(f"{args.image}: {result.kept} tracheids kept; dropped: {dropped}")
    logger.info(f"porosity {geometry.porosity:.4f} (lumen area / section area), "
                f"mean wall thickness {geometry.wall_thicknesses.mean():.3f} µm "
                f"({params.rebuild_thickness.replace('_', '-')}; wall area / skeleton length: "
                f"{np.mean(result.cells['mean_wall_thickness_um']):.3f} µm), "
                f"mean lumen area {geometry.lumen_areas.mean():.1f} µm²")
    logger.info(f"{len(geometry.outlines)} outline(s), {len(geometry.holes)} hole(s); channel {result.channel}")
    logger.info(f"wrote {args.out}/geometry.json, cells.csv, lumens.png, overlay.png")
    return 0
