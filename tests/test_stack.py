"""The FEniCSx stack works, serially and under MPI: a P2 Poisson problem solved to round-off.

Reference: u = 1 + x² + 2y² solves -Δu = -6 with u = u_exact on the boundary; it lies in the P2
space, so the Galerkin solution equals it up to solver round-off (the classic dolfinx demo check).
"""
from __future__ import annotations

import numpy as np
import pytest
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem.petsc
from dolfdens import _compat


def solve_poisson(comm: MPI.Comm, n: int = 8) -> tuple[float, float]:
    """Returns (max nodal error, integral of u) for the exact-in-P2 Poisson problem."""
    mesh = dolfinx.mesh.create_unit_square(comm, n, n)
    V = _compat.function_space(mesh, "Lagrange", 2)
    u_exact = dolfinx.fem.Function(V)
    u_exact.interpolate(lambda x: 1 + x[0] ** 2 + 2 * x[1] ** 2)
    mesh.topology.create_connectivity(1, 2)
    boundary = dolfinx.mesh.exterior_facet_indices(mesh.topology)
    dofs = dolfinx.fem.locate_dofs_topological(V, 1, boundary)
    bc = dolfinx.fem.dirichletbc(u_exact, dofs)
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    f = dolfinx.fem.Constant(mesh, PETSc.ScalarType(-6.0))
    problem = dolfinx.fem.petsc.LinearProblem(
        ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx, f * v * ufl.dx, bcs=[bc],
        petsc_options={"ksp_type": "preonly", "pc_type": "lu"})
    uh = problem.solve()
    n_owned = V.dofmap.index_map.size_local
    local_error = np.max(np.abs(uh.x.array[:n_owned] - u_exact.x.array[:n_owned]), initial=0.0)
    error = comm.allreduce(local_error, op=MPI.MAX)
    integral = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(uh * ufl.dx)), op=MPI.SUM)
    return error, integral


# ∫_0^1∫_0^1 (1 + x² + 2y²) dx dy = 1 + 1/3 + 2/3 = 2
EXACT_INTEGRAL = 2.0


def test_poisson_serial_exact():
    error, integral = solve_poisson(MPI.COMM_SELF)
    assert error < 1e-10
    assert integral == pytest.approx(EXACT_INTEGRAL, rel=1e-12)


@pytest.mark.mpi(min_size=2)
def test_poisson_parallel_exact_and_equal_to_serial():
    comm = MPI.COMM_WORLD
    error, integral = solve_poisson(comm)
    assert error < 1e-10
    assert integral == pytest.approx(EXACT_INTEGRAL, rel=1e-12)
    serial_error, serial_integral = solve_poisson(MPI.COMM_SELF)
    assert integral == pytest.approx(serial_integral, rel=1e-12)


@pytest.mark.mpi(min_size=2)
def test_mesh_is_really_distributed():
    comm = MPI.COMM_WORLD
    mesh = dolfinx.mesh.create_unit_square(comm, 8, 8)
    local_cells = mesh.topology.index_map(2).size_local
    assert comm.allreduce(local_cells, op=MPI.SUM) == 2 * 8 * 8
    assert comm.allreduce(int(local_cells > 0), op=MPI.SUM) == comm.size
