"""The bulk viscosity's damping ratio per element, its limit in badly shaped cells, and the stable
increment it leaves: checked against dense solves of the assembled matrices and against the
spectral radius of the scheme's own step."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from mpi4py import MPI

from dolfdens import _compat, p2_element
from dolfdens.model import materials
from dolfdens.solvers import stable
from dolfdens.solvers.explicit import ExplicitSettings, ExplicitSolver
from dolfdens.solvers.internal_force import (MAX_DAMPING_RATIO_FACTOR, bulk_viscosity_coefficient, damping,
                                              element_damping_ratios, equilateral_nodes, limit_damping_ratios)
from dolfdens.solvers.problem import Body

from tests.mechanics_util import (RHO_TEST, amplification_radius, dense_array, dense_damped_critical,
                                  orthotropic_wall_stiffness)

RHO = RHO_TEST * 1e12


def p2_nodes(vertices) -> np.ndarray:
    """(1, 6, 2) P2 nodes of a straight-sided triangle in DOLFINx order."""
    v = np.asarray(vertices, dtype=float)
    return np.vstack([v, 0.5 * (v[[1, 0, 0]] + v[[2, 2, 1]])])[None]


def triangle_area(nodes: np.ndarray) -> np.ndarray:
    a, b, c = nodes[:, 0], nodes[:, 1], nodes[:, 2]
    return 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))


def test_equilateral_nodes_are_an_equilateral_triangle_of_that_area_in_p2_order():
    nodes = equilateral_nodes(np.array([3.0]))[0]
    sides = np.linalg.norm(nodes[[1, 2, 0]] - nodes[[0, 1, 2]], axis=1)
    assert np.allclose(sides, sides[0], rtol=1e-14)
    assert triangle_area(nodes[None])[0] == pytest.approx(3.0, rel=1e-14)
    for k, (i, j) in enumerate([(1, 2), (0, 2), (0, 1)]):  # midside node 3 + k is opposite vertex k
        assert np.allclose(nodes[3 + k], 0.5 * (nodes[i] + nodes[j]))


def test_the_element_damping_ratio_is_the_generalised_eigenvalue_ratio_of_the_element_matrices():
    """ξ_e against scipy's generalised eigenvalues of the element's K_e and C_e with its HRZ mass,
    on a regular and a flat cell; it does not depend on the density (η ∝ √ρ)."""
    stiffness = orthotropic_wall_stiffness()
    cells = np.vstack([equilateral_nodes(np.array([2.0])), p2_nodes([[0, 0], [2.0, 0], [1.0, 0.1]])])
    areas = triangle_area(cells)
    C = np.repeat(stiffness[None], 2, axis=0)
    eta = bulk_viscosity_coefficient(0.06, C, np.full(2, RHO), areas)
    mass = RHO * areas
    ratios = element_damping_ratios(cells, C, eta, mass)
    for k in range(2):
        M = np.diag(np.repeat(mass[k] * p2_element.hrz_weights(), 2))
        K_e = stable.element_stiffness(cells[k:k + 1], C[k:k + 1])[0]
        divergence = np.zeros((1, 3, 3))
        divergence[0, :2, :2] = eta[k]
        C_e = stable.element_stiffness(cells[k:k + 1], divergence)[0]
        omega2 = scipy.linalg.eigh(K_e, M, eigvals_only=True)[-1]
        gamma = scipy.linalg.eigh(C_e, M, eigvals_only=True)[-1]
        assert ratios[k] == pytest.approx(gamma / (2 * np.sqrt(omega2)), rel=1e-10)
    heavier = element_damping_ratios(cells, C, eta * 3.0, mass * 9.0)  # ρ × 9: η × 3
    assert np.allclose(heavier, ratios, rtol=1e-12)
    # b₁ = 0.06 gives a regular P2 cell ξ ≈ 0.21 (its stiffest mode is stiffer than the wave over √(2A))
    assert 0.15 < ratios[0] < 0.3
    assert ratios[1] > MAX_DAMPING_RATIO_FACTOR * ratios[0]


def test_only_badly_shaped_cells_get_their_viscosity_lowered_to_the_limit():
    """A regular and a mildly skewed cell keep η to the bit; a flat, cap-like one gets it lowered so
    that its damping ratio is exactly twice that of a regular cell of its area and stiffness."""
    stiffness = orthotropic_wall_stiffness()
    cells = np.vstack([equilateral_nodes(np.array([1.5])), p2_nodes([[0, 0], [2.0, 0], [0.6, 1.1]]),
                       p2_nodes([[0, 0], [3.0, 0], [1.4, 0.12]])])
    areas = triangle_area(cells)
    C = np.repeat(stiffness[None], 3, axis=0)
    density = np.full(3, RHO)
    eta = bulk_viscosity_coefficient(0.06, C, density, areas)
    limited_eta, limited = limit_damping_ratios(eta, cells, C, density * areas, areas)
    assert limited.tolist() == [False, False, True]
    assert np.array_equal(limited_eta[:2], eta[:2])
    assert limited_eta[2] < eta[2]
    # the regular cell's ratio with the η the formula gives: what the cap is brought down to
    regular = element_damping_ratios(equilateral_nodes(areas[2:]), C[2:], eta[2:], (density * areas)[2:])
    after = element_damping_ratios(cells[2:], C[2:], limited_eta[2:], (density * areas)[2:])
    assert after[0] == pytest.approx(MAX_DAMPING_RATIO_FACTOR * regular[0], rel=1e-12)


def cap_mesh():
    """A 2 × 1 µm block of four triangles, one of them a flat cap (height 0.08 µm) along its bottom."""
    points = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 0.08], [0.0, 1.0], [2.0, 1.0]])
    cells = np.array([[0, 1, 2], [0, 2, 3], [2, 4, 3], [2, 1, 4]])
    return _compat.create_mesh(MPI.COMM_SELF, cells, points, degree=1)


def test_the_increment_with_the_bulk_viscosity_is_below_the_damped_critical_one():
    """On a block with a cap-shaped cell, with the bulk viscosity (b₁ = 0.06) and light mass damping:
    the cap's viscosity is lowered (one cell); the solver's increment is below the critical one of
    the damped system from a dense solve, and not far below it; the reference itself is checked on
    the scheme's step: its spectral radius is ≤ 1 just below it and > 1 just above. Without the
    limit the increment would be lower (the cap's damping would set it)."""
    mesh = cap_mesh()
    V = _compat.vector_function_space(mesh)
    body = Body(V, materials.stiffness_function(mesh, orthotropic_wall_stiffness()), RHO,
                materials.MaterialModel("linear"))
    settings = ExplicitSettings(bulk_viscosity=0.06, mass_damping=5.0)
    solver = ExplicitSolver(body, settings=settings)
    assert solver.damping.limited_cells == 1
    K = dense_array(solver.forces.tangent(deformed=False))
    C = dense_array(solver.damping.matrix)
    m = solver.scaled_mass.m
    critical = dense_damped_critical(K, C, m, settings.mass_damping)
    assert amplification_radius(K, C, m, 0.999 * critical, settings.mass_damping) <= 1.0 + 1e-9
    assert amplification_radius(K, C, m, 1.01 * critical, settings.mass_damping) > 1.0 + 1e-6
    assert solver.estimate["critical"] <= critical * (1 + 1e-9)
    assert solver.dt <= settings.safety * critical
    assert solver.dt >= 0.8 * settings.safety * critical
    # the same block with the cap's η as the formula gives it: a lower critical increment
    unlimited = damping(body, settings.mass_damping, settings.bulk_viscosity, solver.scaled_mass.density,
                        solver.scaled_mass.areas)
    assert unlimited.limited_cells == 0 and unlimited.viscosity[solver.damping.viscosity < unlimited.viscosity].size == 1
    lower = dense_damped_critical(K, dense_array(unlimited.matrix), m, settings.mass_damping)
    assert lower < 0.97 * critical
