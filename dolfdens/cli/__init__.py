"""The ``dolfdens`` command: one entry point, one sub-command per task.

Each sub-command lives in its own module of this package and provides ``register(subparsers)``;
heavy imports happen inside the command, so ``dolfdens --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import sys
import traceback

from dolfdens import __version__
from dolfdens.errors import InputError, SimulationAborted

#: Sub-commands listed first in ``--help``, in pipeline order; any other module of this package
#: with a ``register`` function is added after them, alphabetically.
PIPELINE_ORDER = ["info", "cellwall", "segment", "grow", "mesh", "homogenize", "run", "render", "sweep",
                  "ring_profile", "bench", "demo"]


def command_modules() -> list[str]:
    """Names of the sub-command modules of :mod:`dolfdens.cli`."""
    import pkgutil

    found = [m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")]
    return [n for n in PIPELINE_ORDER if n in found] + sorted(n for n in found if n not in PIPELINE_ORDER)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dolfdens",
        description="Cell-scale simulation of wood densification (units: µm, s, MPa; docs/theory.md §1).")
    parser.add_argument("--version", action="version", version=f"dolfdens {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in command_modules():
        module = importlib.import_module(f"dolfdens.cli.{name}")
        if hasattr(module, "register"):
            module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (InputError, FileNotFoundError) as error:
        _report(f"dolfdens {args.command}: error: {error}")
        return 2
    except SimulationAborted as error:
        _report(f"dolfdens {args.command}: aborted: {error.reason}")
        return 3
    except KeyboardInterrupt:
        _report(f"dolfdens {args.command}: interrupted")
        return 130
    except Exception:
        _abort_other_ranks()
        raise


def _abort_other_ranks() -> None:
    """An unexpected error on one rank of several: print it and abort the whole job.

    The other ranks would otherwise wait in their next collective for ever (mpirun does not stop
    them while the failing rank's MPI finalisation waits for them too).
    """
    from mpi4py import MPI

    if MPI.COMM_WORLD.size > 1:
        traceback.print_exc()
        print(f"dolfdens: unexpected error on rank {MPI.COMM_WORLD.rank}; aborting all ranks", file=sys.stderr,
              flush=True)
        MPI.COMM_WORLD.Abort(1)


def _report(message: str) -> None:
    from mpi4py import MPI

    if MPI.COMM_WORLD.rank == 0:
        print(message, file=sys.stderr, flush=True)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
