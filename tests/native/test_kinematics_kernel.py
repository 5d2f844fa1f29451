"""det F and FᵀF from the nodal displacements (dolfdens.native.kinematics and its numpy reference)
against UFL's F = I + ∇u evaluated by dolfinx, on a crushed, sheared curved square."""
from __future__ import annotations

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
from dolfdens import _compat, p2_element
from dolfdens.model import materials
from dolfdens.solvers.diagnostics import DeformationProbe

from tests.mechanics_util import curved_square

#: Round-off of F = I + Σ u_a ⊗ ∇N_a summed in another order than dolfinx's tabulation (relative
#: to the largest |det F|).
ROUND_OFF = 1e-13


def crushed(V, seed: int) -> np.ndarray:
    """A radial squash by 45 % with a shear and a wiggle (µm), one node pushed towards inversion."""
    x = V.tabulate_dof_coordinates()[:, :2]
    u = np.column_stack([0.2 * x[:, 1] + 0.05 * np.sin(1.7 * x[:, 1] + seed),
                         -0.45 * x[:, 1] + 0.05 * np.sin(1.3 * x[:, 0] + seed)])
    return u.ravel()


@pytest.mark.parametrize("kernel", ["numpy", "native"])
def test_jacobians_equal_the_ufl_determinant_at_points_and_nodes(kernel):
    mesh = curved_square(MPI.COMM_SELF)
    V = _compat.vector_function_space(mesh)
    n = mesh.topology.index_map(2).size_local
    nodes = _compat.dofmap_array(V)
    u = dolfinx.fem.Function(V)
    probe = DeformationProbe(u, 2, n, nodes, V.tabulate_dof_coordinates()[:, :2], barrier_degree=4, kernel=kernel)
    assert (probe.compiled is not None) == (kernel == "native")
    assert len(probe.points) == len(p2_element.quadrature(2)[0]) + len(p2_element.quadrature(4)[0]) + 6
    expression = dolfinx.fem.Expression(ufl.det(materials.deformation_gradient(u)), probe.points)
    u.x.array[:] = crushed(V, 0)
    u.x.array[2 * nodes[5, 4] + 1] += 0.8  # a mid-side node pushed towards (or past) its edge
    reference = _compat.eval_expression(expression, mesh, np.arange(n, dtype=np.int32)).reshape(n, -1)
    J = probe.jacobians()
    assert J.shape == reference.shape and np.ptp(reference) > 0.3  # varied: not a comparison of constants
    np.testing.assert_allclose(J, reference, rtol=0, atol=ROUND_OFF * np.abs(reference).max())
    some = np.array([7, 2, 5])
    np.testing.assert_allclose(probe.jacobians(some), reference[some], rtol=0, atol=ROUND_OFF * np.abs(reference).max())
    assert probe.jacobians(np.zeros(0, dtype=int)).shape == (0, len(probe.points))
    u.x.array[2 * nodes[3, 0]] = np.nan
    J = probe.jacobians()
    touched = np.any(nodes[:n] == nodes[3, 0], axis=1)
    assert np.isnan(J[touched]).any(axis=1).all() and np.isfinite(J[~touched]).all()


def test_the_kinematics_kernel_refuses_a_wrong_array():
    from dolfdens.native.kinematics import CompiledKinematics

    pytest.importorskip("cffi")
    kernel = CompiledKinematics.load()
    with pytest.raises(TypeError, match="displacement: expected a contiguous float64 array of shape \\(2, 6, 2\\)"):
        kernel.jacobians(np.zeros((2, 3, 6, 2)), np.zeros((2, 6, 2), dtype=np.float32))
    with pytest.raises(TypeError, match="gradients: expected \\(n, ≥ 3, 6, 2\\)"):
        kernel.cauchy_green_drift(np.zeros((2, 2, 6, 2)), np.zeros((2, 6, 2)), np.ones((2, 3, 3)), np.zeros((2, 3, 3)))


def test_cauchy_green_reads_the_first_points_of_a_longer_gradient_array():
    """With gradients of more points a cell than asked for, FᵀF and the drift are those of the
    first points: the tangents read the health checks' array (their points, then the nodes)."""
    from dolfdens.native.kinematics import CompiledKinematics

    pytest.importorskip("cffi")
    kernel = CompiledKinematics.load()
    rng = np.random.default_rng(4)
    gradients = rng.normal(size=(5, 7, 6, 2))
    displacement = 0.1 * rng.normal(size=(5, 6, 2))
    before = np.tile([1.0, 1.0, 0.0], (5, 3, 1))
    long, first = np.empty((5, 3, 3)), np.empty((5, 3, 3))
    drift_long = kernel.cauchy_green_drift(gradients, displacement, before, long)
    drift_first = kernel.cauchy_green_drift(np.ascontiguousarray(gradients[:, :3]), displacement, before, first)
    np.testing.assert_array_equal(long, first)
    np.testing.assert_array_equal(drift_long, drift_first)
    F = p2_element.deformation_gradients(gradients[:, :3], displacement)
    np.testing.assert_allclose(long[..., 0], F[..., 0, 0] ** 2 + F[..., 1, 0] ** 2, rtol=1e-14)
