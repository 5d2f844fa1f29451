"""``dolfdens info``: versions of the stack and the MPI layout — the first thing to paste in a bug report."""
from __future__ import annotations

import argparse
import json
import platform


def register(subparsers) -> None:
    parser = subparsers.add_parser("info", help="print versions of dolfinx, PETSc, MPI, gmsh and the MPI ranks")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def stack_versions() -> dict:
    """Versions of everything a result depends on, and the number of MPI ranks."""
    import dolfinx
    import gmsh
    import numpy
    import ufl
    from mpi4py import MPI
    from petsc4py import PETSc

    from dolfdens import __version__
    from dolfdens._compat import DOLFINX_VERSION

    try:
        debian = open("/etc/debian_version").read().strip()
    except OSError:
        debian = None
    major, minor, sub = PETSc.Sys.getVersion()
    return {
        "dolfdens": __version__,
        "dolfinx": ".".join(map(str, DOLFINX_VERSION)),
        "ufl": ufl.__version__,
        "petsc": f"{major}.{minor}.{sub}",
        "petsc_scalar": str(numpy.dtype(PETSc.ScalarType)),
        "mpi": MPI.Get_library_version().splitlines()[0].strip().strip("\x00"),
        "mpi4py": __import__("mpi4py").__version__,
        "gmsh": gmsh.__version__,
        "numpy": numpy.__version__,
        "python": platform.python_version(),
        "debian": debian,
        "ranks": MPI.COMM_WORLD.size,
    }


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    versions = stack_versions()
    if MPI.COMM_WORLD.rank == 0:
        if args.json:
            print(json.dumps(versions))
        else:
            width = max(map(len, versions))
            for key, value in versions.items():
                print(f"{key:<{width}}  {value}")
    return 0
