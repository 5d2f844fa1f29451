"""Versions of everything a result depends on — written into every run summary and printed by
``dolfdens info`` (the first thing to paste in a bug report)."""
from __future__ import annotations

import functools
import pathlib
import platform
import subprocess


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
        "source": source_revision(),
    }


@functools.lru_cache(maxsize=1)
def source_revision() -> str | None:
    """The git commit of the source tree dolfdens runs from — ``"<commit>"``, or
    ``"<commit>+modified"`` when tracked files under ``dolfdens/`` differ from it — or None when the
    package is not a git checkout's (an installed copy) or git is missing. Looked up once, when the
    package is imported (the call at the bottom of this module), so that a run's summary names the
    code the process loaded, not the checkout's state when the summary is written hours later."""
    package = pathlib.Path(__file__).resolve().parent
    root = package.parent

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()

    try:
        if pathlib.Path(git("rev-parse", "--show-toplevel")).resolve() != root:
            return None  # the package lies inside some other repository
        commit = git("rev-parse", "HEAD")
        modified = bool(git("status", "--porcelain", "--untracked-files=no", "--", "dolfdens"))
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+modified" if modified else "")


# looked up when the package is loaded: a run's summary names the code this process runs, not what
# the checkout holds by the time the summary is written (a run can take hours)
source_revision()
