"""``dolfdens grow``: grow a tissue section in silico from the calibrated spruce statistics (docs/theory.md §3)."""
from __future__ import annotations

import argparse
import pathlib
import re

from dolfdens.errors import InputError

_CELLS = re.compile(r"^\s*(\d+)\s*[xX×]\s*(\d+)\s*$")


def parse_cells(text: str) -> tuple[int, int]:
    """``"4x4"`` → (4, 4): radial files (tangential count) × cells per file (radial count)."""
    match = _CELLS.match(str(text))
    if not match:
        raise InputError(f"--cells must look like NTxNR (e.g. 4x4: files along T × cells along R), got {text!r}")
    n_t, n_r = int(match.group(1)), int(match.group(2))
    if n_t < 1 or n_r < 1 or n_t * n_r > 100_000:
        raise InputError(f"--cells {text!r}: both counts must be ≥ 1 and their product at most 100000")
    return n_t, n_r


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "grow", help="grow an early-, transition- or latewood section from calibrated spruce statistics",
        description="Grow a tissue section of radial files of tracheids (µm; x = T, y = R) and write "
                    "DIR/geometry.json and a picture DIR/tissue.png.")
    parser.add_argument("--tissue", type=str.upper, choices=["EW", "TW", "LW"],
                        help="tissue type (required unless --ring)")
    parser.add_argument("--cells", required=True, help="NTxNR: radial files × cells per file, e.g. 4x4")
    parser.add_argument("--seed", type=int, required=True, help="random seed (the same seed gives the same tissue)")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="output folder")
    parser.add_argument("--ring", action="store_true",
                        help="grow one growth ring, earlywood at the bottom to latewood at the top, "
                             "following the position-in-ring trend of the data")
    parser.add_argument("--periodic", action="store_true",
                        help="grow a tile of a periodic tissue (opposite sides match; for periodic homogenisation, "
                             "not for crushing: its lumens are closed but its outline runs through the CML)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.log import get_logger
    from dolfdens.tissue import descriptors
    from dolfdens.tissue.draw import draw_tissue
    from dolfdens.tissue.grow import grow_tissue

    logger = get_logger("grow")
    cells = parse_cells(args.cells)
    if args.tissue is None and not args.ring:
        raise InputError("--tissue EW|TW|LW is required (or --ring for a whole growth ring)")
    if args.seed < 0:
        raise InputError(f"--seed must be ≥ 0, got {args.seed}")
    geometry = grow_tissue(args.tissue or "EW", cells, args.seed, ring=args.ring, periodic=args.periodic)
    geometry.check()
    if MPI.COMM_WORLD.rank == 0:
        path = geometry.save(args.out / "geometry.json")
        kind = ("ring (EW → LW)" if args.ring else args.tissue) + (", periodic tile" if args.periodic else "")
        picture = draw_tissue(geometry, args.out / "tissue.png",
                              title=f"grown {kind}, {cells[0]}x{cells[1]} cells, seed {args.seed}")
        box = geometry.bounding_box
        logger.info(f"grew {len(geometry.tracheids)} tracheids ({kind}, seed {args.seed}): "
                    f"{box[1, 0] - box[0, 0]:.1f} x {box[1, 1] - box[0, 1]:.1f} µm (T x R), porosity "
                    f"{geometry.porosity:.3f}, mean lumen area {geometry.lumen_areas.mean():.1f} µm², "
                    f"mean wall thickness {geometry.wall_thicknesses.mean():.2f} µm")
        logger.info(f"wrote {path} and {picture}")
        logger.info("structure (docs/tissue.md, \"Structure\"): grown against the real tissue"
                    + (" — the ring has no single reference, its cells are compared with earlywood's"
                       if args.ring else ""))
        rows = descriptors.compare(descriptors.describe_geometry(geometry),
                                   descriptors.TABLE_REFERENCE[args.tissue or "EW"], descriptors.IMAGE_REFERENCE)
        for line in descriptors.comparison_lines(rows):
            logger.info("  " + line)
    return 0
