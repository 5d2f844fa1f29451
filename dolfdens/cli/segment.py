"""``dolfdens segment``: a micrograph of a transverse section → tissue geometry (docs/theory.md §3).

Writes ``geometry.json``, ``cells.csv``, ``lumens.png`` and ``overlay.png`` into ``--out``
(:mod:`dolfdens.tissue.segment_files` says what each holds).
"""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "segment", help="segment a micrograph of a transverse section into a tissue geometry",
        description="Segment a light micrograph of a transverse wood section (walls stained dark, image rows "
                    "radial) into tracheids and rebuild them as a tissue geometry (docs/theory.md §3). Lengths in µm.")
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


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from mpi4py import MPI

    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.tissue.segment import SegmentationParameters, read_image, segment_image
    from dolfdens.tissue.segment_files import save_segmentation

    logger = get_logger("segment")
    if not args.pixel_size > 0 or not np.isfinite(args.pixel_size):
        raise InputError(f"--pixel-size must be a positive number of µm per pixel, got {args.pixel_size!r}")
    image, _ = read_image(args.image)
    params = SegmentationParameters(channel=args.channel, detect_rays=not args.no_ray_detection,
                                    rebuild_thickness=args.rebuild_thickness)
    result = segment_image(args.image, args.pixel_size, mask=args.mask, params=params)
    geometry = result.geometry
    if MPI.COMM_WORLD.rank == 0:
        save_segmentation(result, image, args.out)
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
