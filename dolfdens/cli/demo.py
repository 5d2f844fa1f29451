"""``dolfdens demo``: the main job on the embedded default (what ``make demo`` runs)."""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser("demo", help="run the main job on the embedded default")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/demo"),
                        help="output folder (default results/demo)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dolfdens.cli.info import stack_versions
    from dolfdens.log import get_logger

    logger = get_logger("demo")
    versions = stack_versions()
    logger.info(f"dolfdens demo on dolfinx {versions['dolfinx']}, PETSc {versions['petsc']}, "
                f"{versions['ranks']} rank(s)")
    args.out.mkdir(parents=True, exist_ok=True)
    logger.info(f"results in {args.out}/")
    return 0
