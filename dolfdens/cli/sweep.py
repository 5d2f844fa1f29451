"""``dolfdens sweep STUDY.toml [--ranks-per-run N]``: a grid of runs on MPI sub-communicators (docs/studies.md).

    mpirun -n 8 dolfdens sweep demos/studies/p1_moisture_red.toml --ranks-per-run 2   # 4 runs at a time
    srun -n 8 dolfdens sweep demos/studies/p1_moisture_red.toml --ranks-per-run 2     # the same on Slurm
    dolfdens sweep demos/studies/p1_moisture_red.toml                                 # one after another
"""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep", help="run a study: a base configuration over a grid of parameters, spread over MPI ranks",
        description="Run every point of a study file (a base run configuration and a grid of its keys; see "
                    "docs/studies.md and demos/studies/). The MPI ranks are split into groups of --ranks-per-run; "
                    "each group runs its share of the points one after another. Started again, the sweep skips "
                    "finished runs, keeps aborted ones (unless --retry-aborted) and resumes interrupted ones. "
                    "At the end rank 0 writes study.csv, curves.csv and the study's figures (drawn from those two "
                    "tables) into the study folder.")
    parser.add_argument("study", type=pathlib.Path, help="study file (TOML)")
    parser.add_argument("--ranks-per-run", type=int, default=1, metavar="N",
                        help="MPI ranks of each run (the number of ranks must be a multiple of it; default 1)")
    parser.add_argument("--out", type=pathlib.Path, help="study folder (default: [study] out, else results/<name>)")
    parser.add_argument("--retry-aborted", action="store_true", help="run the aborted points again")
    parser.add_argument("--table-only", action="store_true",
                        help="run nothing: rewrite study.csv and the figures from the run folders")
    parser.add_argument("--from-tables", action="store_true",
                        help="run nothing and read no run folder: draw the figures from study.csv and curves.csv "
                             "in the study folder (--out), e.g. a published copy without its runs")
    parser.add_argument("--publish", type=pathlib.Path, metavar="DIR",
                        help="after the sweep (or with --table-only), copy study.csv and curves.csv to DIR and draw "
                             "the figures there from the copies (results to commit, without the run folders); "
                             "DIR/runs/ keeps each run's record as soon as it ends, and a sweep started again "
                             "puts the recorded runs back into study folders that lost them")
    parser.add_argument("--no-figures", action="store_true", help="write study.csv and curves.csv only")
    parser.add_argument("--dry-run", action="store_true", help="validate the study and list its points")
    parser.add_argument("--stop-after-runs", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--stop-after-outputs", type=int, default=None, help=argparse.SUPPRESS)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.studies import study_table, sweep

    logger = get_logger("sweep")
    comm = MPI.COMM_WORLD
    study = sweep.load_study(args.study, args.out)
    if args.dry_run:
        pending, skipped, statuses = sweep.plan(study, args.retry_aborted)
        if args.publish is not None:  # what a sweep would put back (without doing it)
            from dolfdens.studies import records

            for point in pending:
                if records.restorable(args.publish / records.RECORDS / point.name, point.config, study.folder(point)):
                    statuses[point.name] = "recorded"
        logger.info(f"study {study.name}: {len(study.points)} runs into {study.out}/ "
                    f"({len(pending)} to run, {len(skipped)} kept)")
        for point in study.points:
            values = ", ".join(f"{k} = {v}" for k, v in point.parameters.items())
            logger.info(f"  {point.name:<40} {statuses[point.name]:<12} {values}")
        return 0
    if args.from_tables:
        if args.table_only or args.publish:
            raise InputError("--from-tables draws the figures of existing tables: it goes with neither "
                             "--table-only nor --publish")
        if comm.rank == 0:
            from dolfdens.studies import figures

            for path in figures.table_figures(study):
                logger.info(f"figure {path}")
        return 0
    if args.table_only:
        if args.publish is not None and comm.rank == 0:
            from dolfdens.studies import records

            records.restore_records(study, args.publish)
        rows, table = sweep.write_results(study, comm, not args.no_figures)
        if comm.rank == 0:
            logger.info(f"{table} ({len(rows)} runs)")
        _publish(study, args.publish, comm, logger)
        return 0
    result = sweep.run_sweep(study, comm, args.ranks_per_run, args.retry_aborted, not args.no_figures,
                             args.stop_after_runs, args.stop_after_outputs, records=args.publish)
    counts = comm.bcast(study_table.status_counts(result.rows) if comm.rank == 0 else None, root=0)
    logger.info(f"study {study.name}: " + ", ".join(f"{n} {s}" for s, n in counts.items() if n) +
                f"; table {study.out / study_table.STUDY_TABLE}")
    _publish(study, args.publish, comm, logger)
    return 0 if counts["interrupted"] == 0 and counts["pending"] == 0 else 130


def _publish(study, destination, comm, logger) -> None:
    if destination is None or comm.rank != 0:
        return
    from dolfdens.studies import sweep

    for path in sweep.publish(study, destination):
        logger.info(f"published {path}")
