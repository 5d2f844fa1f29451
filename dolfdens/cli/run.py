"""``dolfdens run CONFIG.toml [--out DIR]`` and ``dolfdens run --resume DIR``: the main job (docs/running.md)."""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "run", help="run a densification protocol (P1, P2, P3) from a TOML configuration",
        description="Run a densification protocol from a TOML configuration (see docs/running.md and demos/). "
                    "Under mpirun every rank takes part; rank 0 prints progress and writes the files.")
    parser.add_argument("config", nargs="?", type=pathlib.Path, help="run configuration (TOML)")
    parser.add_argument("--out", type=pathlib.Path, help="run folder (default results/<config name>)")
    parser.add_argument("--resume", type=pathlib.Path, metavar="DIR", help="continue the run in DIR from its checkpoint")
    parser.add_argument("--stop-after-outputs", type=int, default=None, help=argparse.SUPPRESS)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.outputs import run_folder
    from dolfdens.protocols import runner
    from dolfdens.protocols.config import load_config

    logger = get_logger("run")
    if args.resume is not None:
        if args.config is not None:
            raise InputError("give either a configuration or --resume DIR, not both")
        result = runner.resume(args.resume, MPI.COMM_WORLD, args.stop_after_outputs)
    else:
        if args.config is None:
            raise InputError("give a run configuration (TOML) or --resume DIR")
        config = load_config(args.config)
        out = args.out or pathlib.Path("results") / args.config.stem
        logger.info(f"dolfdens run {args.config} → {out}/ on {MPI.COMM_WORLD.size} rank(s)")
        result = runner.run(config, out, MPI.COMM_WORLD, args.stop_after_outputs)
    summary = result.summary
    logger.info(f"{summary['status']}: {summary['steps']} steps, Δt = {summary['time_increment_s']:.3g} s, "
                f"wall time {summary['wall_time_s']:.1f} s" + (f" — {summary['reason']}" if summary["reason"] else ""))
    logger.info(f"results in {result.out}/: {run_folder.HISTORY}, {run_folder.LUMENS}, {run_folder.FIELDS} (ParaView), "
                f"{run_folder.SUMMARY}, {run_folder.STRESS_STRAIN_PLOT}, {run_folder.POROSITY_PLOT}, "
                f"{run_folder.ENERGIES_PLOT}, snapshot_*.png")
    if "resume" in summary:
        logger.info(f"to continue: {summary['resume']}")
    return {run_folder.FINISHED: 0, run_folder.INTERRUPTED: 130, run_folder.ABORTED: 3}[summary["status"]]
