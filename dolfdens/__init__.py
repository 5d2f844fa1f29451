"""dolfdens — cell-scale simulation of wood densification on FEniCSx.

Units everywhere (docs/theory.md §1): length µm, time s, stress MPa, force µN, energy pJ;
see :mod:`dolfdens.units`. Tissue axes: x = 1 = tangential (T), y = 2 = radial (R).

The pipeline is laid out as sub-packages, in the order data flows through them (imports only
point down it): ``micromechanics`` / ``tissue`` → ``meshing`` → ``model`` → ``solvers`` →
``contact`` → ``cavities`` → ``outputs`` → ``protocols`` → ``homogenization`` / ``studies`` /
``benchmarks`` → ``cli``, on a foundation of ``errors``, ``log``, ``units``, ``_compat``,
``versions``, ``plotting``, ``p2_element`` and ``native``.
"""
from __future__ import annotations

import importlib.util as _importlib_util
import sys as _sys

__version__ = "0.1.0"


def _require_fenicsx() -> None:
    """Fail early, and clearly, when this Python cannot see Debian's FEniCSx stack."""
    missing = [name for name in ("dolfinx", "petsc4py", "mpi4py", "ufl")
               if _importlib_util.find_spec(name) is None]
    if missing:
        raise ImportError(
            f"dolfdens needs FEniCSx ({', '.join(missing)} not found) and this Python "
            f"({_sys.executable}, {_sys.version.split()[0]}) does not have it. "
            "dolfinx comes from Debian's python3-dolfinx and lives in the system Python "
            "/usr/bin/python3. Run `make test` or `make demo` once from the repository root: "
            "it installs the Debian packages and creates the project venv .venv "
            "(/usr/bin/python3 -m venv --system-site-packages .venv); then use "
            ".venv/bin/python or .venv/bin/dolfdens.") from None


_require_fenicsx()

# Mesh partitions must be the same every time a mesh is read on the same number of ranks: a
# checkpoint stores each rank's part, and histories are compared across runs. dolfinx partitions
# with PT-Scotch, whose threaded strategies differ from run to run; one thread makes them repeat.
import os as _os

_os.environ.setdefault("SCOTCH_PTHREAD_NUMBER", "1")
