"""``dolfdens demo``: the main job on the embedded default — P1 on the default EW section (what ``make demo`` runs)."""
from __future__ import annotations

import argparse
import pathlib

import dolfdens

DEMOS = pathlib.Path(dolfdens.__file__).resolve().parents[1] / "demos"


def register(subparsers) -> None:
    parser = subparsers.add_parser("demo", help="run the main job: P1 densification of the default EW section")
    parser.add_argument("--config", type=pathlib.Path, default=DEMOS / "p1_ew.toml",
                        help="run configuration (default demos/p1_ew.toml)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/demo"),
                        help="output folder (default results/demo)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dolfdens.cli import run as run_command

    if not args.config.is_file():
        from dolfdens.errors import InputError

        raise InputError(f"demo configuration {str(args.config)!r} not found (the demos ship with the repository)")
    return run_command.run(argparse.Namespace(config=args.config, out=args.out, resume=None, stop_after_outputs=None))
