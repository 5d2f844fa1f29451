"""``dolfdens info``: versions of the stack and the MPI layout — the first thing to paste in a bug report."""
from __future__ import annotations

import argparse
import json


def register(subparsers) -> None:
    parser = subparsers.add_parser("info", help="print versions of dolfinx, PETSc, MPI, gmsh and the MPI ranks")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.versions import stack_versions

    versions = stack_versions()
    if MPI.COMM_WORLD.rank == 0:
        if args.json:
            print(json.dumps(versions))
        else:
            width = max(map(len, versions))
            for key, value in versions.items():
                print(f"{key:<{width}}  {value}")
    return 0
