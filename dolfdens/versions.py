"""Versions of everything a result depends on — written into every run summary and printed by
``dolfdens info`` (the first thing to paste in a bug report)."""
from __future__ import annotations

import platform


def stack_versions(comm=None) -> dict:
    """Versions of dolfdens, dolfinx, UFL, PETSc, MPI, gmsh, numpy, Python and Debian, and the
    number of MPI ranks of ``comm`` (default ``MPI.COMM_WORLD``) — a run's own communicator, which
    in a sweep is one group's, not the world's."""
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
        "ranks": (MPI.COMM_WORLD if comm is None else comm).size,
    }
