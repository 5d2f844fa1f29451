"""``dolfdens snapshots RUN_DIR ... --strains 0.1 0.3 0.5``: deformed sections side by side (headless)."""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "snapshots", help="deformed sections of several runs at chosen strains, side by side",
        description="Draw the deformed section of each run (rows) at each strain (columns), coloured by the "
                    "horizontal displacement on one colour scale, from the frames in the runs' fields.h5 (the "
                    "frame nearest to each strain is used and its strain written).")
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="run folders")
    parser.add_argument("--strains", nargs="+", default=["0.1", "0.3", "0.5"], help="radial strains (0.3 or 30%%)")
    parser.add_argument("--labels", nargs="+", help="one label per run (default: the folder names)")
    parser.add_argument("--title", help="figure title")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("snapshots.png"), help="PNG to write")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens import units
    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.studies import figures

    if args.labels and len(args.labels) != len(args.runs):
        raise InputError(f"--labels: {len(args.labels)} labels for {len(args.runs)} runs")
    strains = [units.parse_fraction(s, "--strains") for s in args.strains]
    if MPI.COMM_WORLD.rank == 0:
        path = figures.snapshot_grid(args.out, args.runs, strains, args.labels, args.title)
        get_logger("snapshots").info(f"{path}")
    return 0
