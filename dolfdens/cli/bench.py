"""``dolfdens bench step|contact``: performance of the explicit step and of contact (benchmarks, not tests).

``bench step`` times the explicit step (internal force + update) with the linear, the SVK and the Hencky law
on a tissue mesh and reports element-steps per second per core, with Akantu's explicit solver on
the same mesh and the ratios when Akantu is installed (the ``bench`` extra); each code is timed
``--repeat`` times over ``--steps`` steps and its median reported; ``--kernel ufl`` times dolfinx
assembly of the UFL form instead of the compiled kernel. ``bench contact`` times a step with and
without the contact hooks on a densified EW section. The benchmarks: :mod:`dolfdens.benchmarks`.
"""
from __future__ import annotations

import argparse
import json
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="benchmark the explicit step and contact")
    sub = parser.add_subparsers(dest="bench", metavar="WHAT", required=True)
    step = sub.add_parser("step", help="element-steps per second per core, linear, SVK and Hencky (and Akantu)")
    step.add_argument("--mesh", type=pathlib.Path, default=None,
                      help="tissue mesh (stem); default: a generated ~50k-element EW section")
    step.add_argument("--steps", type=int, default=200, help="steps to time (default 200)")
    step.add_argument("--repeat", type=int, default=3,
                      help="time the steps this many times and report the median (default 3)")
    step.add_argument("--kernel", choices=("native", "ufl"), default="native",
                      help="internal force: compiled kernel (default) or dolfinx assembly of the UFL form")
    step.add_argument("--json", action="store_true", help="print one JSON object")
    step.add_argument("--no-akantu", action="store_true", help="skip the Akantu comparison")
    step.set_defaults(func=run_step)
    contact = sub.add_parser("contact", help="time per step with and without contact on a densified section")
    contact.add_argument("--mesh", type=pathlib.Path, default=pathlib.Path("meshes/ew"), help="tissue mesh (stem)")
    contact.add_argument("--run", type=pathlib.Path, default=None,
                         help="a P1 run folder: time from the state of its last checkpoint (same number of ranks)")
    contact.add_argument("--squash", type=float, default=0.6,
                         help="without --run: radial strain of an affine squash that flattens the lumens (default 0.6)")
    contact.add_argument("--steps", type=int, default=100, help="steps to time (default 100)")
    contact.add_argument("--json", action="store_true", help="print one JSON object")
    contact.set_defaults(func=run_contact)


def _report(result: dict, as_json: bool, comm) -> None:
    """Rank 0 prints the result: one JSON object, or one aligned line per figure."""
    from dolfdens.log import get_logger

    if comm.rank != 0:
        return
    if as_json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            get_logger("bench").info(f"{key:28s} {value}")


def run_step(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.benchmarks import step_benchmark
    from dolfdens.errors import InputError

    if args.steps < 1 or args.repeat < 1:
        raise InputError(f"--steps {args.steps} and --repeat {args.repeat} must be ≥ 1")
    comm = MPI.COMM_WORLD
    result = step_benchmark(args.mesh, args.steps, args.repeat, args.kernel, akantu=not args.no_akantu, comm=comm)
    _report(result, args.json, comm)
    return 0


def run_contact(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.benchmarks import contact_benchmark

    comm = MPI.COMM_WORLD
    result = contact_benchmark(args.mesh, args.run, args.squash, args.steps, comm=comm)
    _report(result, args.json, comm)
    return 0
