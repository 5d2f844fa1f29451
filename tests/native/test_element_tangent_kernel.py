"""The compiled element estimate of the increment (dolfdens/native/element_tangent.c) against its
numpy reference (dolfdens.solvers.element_tangent): K_e of the P2 triangle to round-off, and λ_max
of the mass-scaled K_e never below LAPACK's (numpy.linalg.eigvalsh) and within the bisection's
bracket above it — on random matrices (definite, indefinite, rank-deficient, zero) and on the
element tangents of a crushed, sheared mesh with both laws."""
from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx
from dolfdens import _compat
from dolfdens.micromechanics import rotate_plane_strain
from dolfdens.model import materials
from dolfdens.native.element_tangent import CompiledElementTangent, NativeKernelUnavailable
from dolfdens.solvers.element_tangent import (ElementTangents, element_stiffness, inverse_sqrt_dof_mass,
                                              largest_element_eigenvalue)

from tests.mechanics_util import curved_square, orthotropic_wall_stiffness

#: the kernel's bracket is 1e-12 of λ_max wide (RELATIVE_WIDTH in element_tangent.c); both it and
#: LAPACK's value carry round-off of a few ulps of the matrix's norm
ABOVE, BELOW = 2e-12, 1e-14


@pytest.fixture(scope="module")
def kernel():
    try:
        return CompiledElementTangent.load()
    except NativeKernelUnavailable as error:  # pragma: no cover - a machine without a C compiler
        pytest.skip(str(error))


def check_largest(kernel, K, element_mass):
    ours = kernel.largest(K, np.ascontiguousarray(inverse_sqrt_dof_mass(element_mass)))
    reference = largest_element_eigenvalue(K, element_mass)
    # round-off is relative to the matrix (its largest |eigenvalue|), not to λ_max, which may be small
    s = inverse_sqrt_dof_mass(element_mass)
    A = 0.5 * (K + K.transpose(0, 2, 1)) * s[:, :, None] * s[:, None, :]
    scale = np.maximum(np.abs(np.linalg.eigvalsh(A)).max(axis=1), 1e-300)
    assert np.all(ours >= reference - BELOW * scale), "below the largest eigenvalue"
    assert np.all(ours <= reference + ABOVE * scale)
    return ours


def test_element_stiffness_equals_the_numpy_assembly(kernel):
    rng = np.random.default_rng(1)
    n, q = 200, 7
    gradients, weights = rng.normal(size=(n, q, 6, 2)), rng.uniform(0.1, 1.0, size=(n, q))
    elasticity = rng.normal(size=(n, q, 16))  # not even symmetric: the index order must be right
    K = np.full((n, 12, 12), 0.5)  # adds to what is there
    kernel.stiffness_add(gradients, weights, elasticity, K)
    reference = 0.5 + element_stiffness(gradients, weights, elasticity)
    np.testing.assert_allclose(K, reference, rtol=0, atol=1e-13 * np.abs(reference).max())


def test_largest_eigenvalue_on_definite_indefinite_singular_and_zero_matrices(kernel):
    rng = np.random.default_rng(2)
    n = 400
    X = rng.normal(size=(n, 12, 12))
    definite = X @ X.transpose(0, 2, 1) + 1e-3 * np.eye(12)
    indefinite = X + X.transpose(0, 2, 1)
    low_rank = X[:, :, :3] @ X[:, :, :3].transpose(0, 2, 1)  # rank 3, like a K_e with rigid modes
    spread = definite * np.logspace(-6, 6, 12)[None, :, None] * np.logspace(-6, 6, 12)[None, None, :]
    mass = rng.uniform(0.2, 5.0, n)
    for K in (definite, indefinite, low_rank, spread, -definite):
        check_largest(kernel, np.ascontiguousarray(K), mass)
    assert np.all(kernel.largest(np.zeros((3, 12, 12)), np.ones((3, 12))) == pytest.approx(0.0, abs=1e-300))


def test_a_nan_stays_nan_in_its_own_cell(kernel):
    rng = np.random.default_rng(3)
    X = rng.normal(size=(3, 12, 12))
    K = np.ascontiguousarray(X @ X.transpose(0, 2, 1))
    K[1, 4, 7] = np.nan
    largest = kernel.largest(K, np.ones((3, 12)))
    assert np.isnan(largest[1]) and np.all(np.isfinite(largest[[0, 2]]))


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_element_tangents_native_and_numpy_agree_on_a_crushed_mesh(law, kernel):
    """ElementTangents.evaluate with either path, on a squashed (40 %), sheared, wiggled curved
    square with rotated orthotropic walls and the inversion barrier acting."""
    mesh = curved_square(MPI.COMM_SELF)
    V = _compat.vector_function_space(mesh)
    n = mesh.topology.index_map(2).size_local
    stiffness = materials.stiffness_function(mesh, rotate_plane_strain(orthotropic_wall_stiffness(),
                                                                        np.linspace(0, np.pi, n)))
    u = dolfinx.fem.Function(V)
    x = V.tabulate_dof_coordinates()[:, :2]
    u.x.array[:] = np.column_stack([0.15 * x[:, 1] + 0.05 * np.sin(1.7 * x[:, 1]),
                                    -0.4 * x[:, 1] + 0.05 * np.sin(1.3 * x[:, 0])]).ravel()
    model = materials.MaterialModel(law)
    nodes = _compat.dofmap_array(V)
    cells = np.arange(n)
    mass = np.random.default_rng(4).uniform(1e-12, 3e-12, n)
    values = {kind: ElementTangents(u, stiffness, model, nodes, x, n, kernel=kind).evaluate(cells, mass)
              for kind in ("native", "numpy")}
    assert np.all(values["native"] >= values["numpy"] * (1 - BELOW))
    np.testing.assert_allclose(values["native"], values["numpy"], rtol=ABOVE)
    with pytest.raises(Exception, match="choose 'auto', 'native' or 'numpy'"):
        ElementTangents(u, stiffness, model, nodes, x, n, kernel="fortran")
