"""The orthotropic wall laws in UFL (docs/mechanics.md): patch test, objectivity, small-strain
limit, the inversion barrier — each against closed-form continuum mechanics computed in numpy
(Hencky's through an eigen-decomposition, independent of the closed form of the code) — and the
Hencky law's behaviour in heavy compression."""
from __future__ import annotations

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat
from dolfdens.micromechanics import rotate_plane_strain
from dolfdens.model import materials

from tests.mechanics_util import curved_square, orthotropic_wall_stiffness, rectangle

THETA = np.deg2rad(30.0)


def exact_first_piola(F: np.ndarray, C: np.ndarray, law: str = "svk") -> np.ndarray:
    """P = F S of the law in numpy — what the UFL must reproduce.

    SVK: S = C : E in Voigt notation. Hencky: in the eigenbasis of FᵀF = Σ c_i e_i ⊗ e_i,
    H = Σ ½ ln c_i e_i ⊗ e_i, T = C : H, and S = ∂W/∂E = Σ_ij f_ij (e_i·T e_j) e_i ⊗ e_j with the
    divided differences f_ij = (ln c_i − ln c_j)/(c_i − c_j) (1/c_i when c_i = c_j) of the
    logarithm (Daleckii–Krein).
    """
    if law == "svk":
        E = 0.5 * (F.T @ F - np.eye(2))
        s = C @ np.array([E[0, 0], E[1, 1], 2 * E[0, 1]])
        return F @ np.array([[s[0], s[2]], [s[2], s[1]]])
    G = F - np.eye(2)  # FᵀF − I = G + Gᵀ + GᵀG without the cancellation of FᵀF − I near F = I
    c_minus_1, e = np.linalg.eigh(G + G.T + G.T @ G)
    c, log_c = 1.0 + c_minus_1, np.log1p(c_minus_1)
    H = e @ np.diag(0.5 * log_c) @ e.T
    t = C @ np.array([H[0, 0], H[1, 1], 2 * H[0, 1]])
    T = e.T @ np.array([[t[0], t[2]], [t[2], t[1]]]) @ e
    f = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            close = abs(c[i] - c[j]) <= 1e-12 * c[i]
            f[i, j] = 1.0 / c[i] if close else (log_c[i] - log_c[j]) / (c_minus_1[i] - c_minus_1[j])
    return F @ (e @ (f * T) @ e.T)


def internal_force(u, stiffness, model):
    V = u.function_space
    dx = materials.measure(V.mesh, model)
    form = dolfinx.fem.form(materials.internal_force_form(u, ufl.TestFunction(V), stiffness, model, dx))
    vec = dolfinx.fem.petsc.assemble_vector(form)
    vec.ghostUpdate(addv=1, mode=1)  # ADD, REVERSE
    return vec


def energy(u, stiffness, model):
    dx = materials.measure(u.function_space.mesh, model)
    local = dolfinx.fem.assemble_scalar(dolfinx.fem.form(materials.strain_energy_density(u, stiffness, model) * dx))
    return u.function_space.mesh.comm.allreduce(local, op=MPI.SUM)


@pytest.mark.parametrize("law", ["hencky", "svk"])
@pytest.mark.parametrize("curved", [False, True], ids=["straight", "curved-P2-geometry"])
def test_patch_homogeneous_deformation_gives_exact_stress_and_no_interior_force(curved, law):
    comm = MPI.COMM_SELF
    mesh = curved_square(comm) if curved else rectangle(comm, 10.0, 10.0, 5, 5)
    C = rotate_plane_strain(orthotropic_wall_stiffness(), THETA)
    stiffness = materials.stiffness_function(mesh, C)
    model = materials.MaterialModel(law)
    F = np.array([[0.97, 0.08], [-0.05, 1.04]])  # large enough for the non-linearity to matter
    V = _compat.vector_function_space(mesh)
    u = dolfinx.fem.Function(V)
    u.interpolate(lambda x: (F - np.eye(2)) @ x[:2])
    # stress at quadrature points equals the closed form in every element
    points = np.array([[1 / 6, 1 / 6], [2 / 3, 1 / 6], [1 / 6, 2 / 3], [1 / 3, 1 / 3]])
    expression = dolfinx.fem.Expression(materials.first_piola(u, stiffness, model), points)
    n_cells = mesh.topology.index_map(2).size_local
    values = _compat.eval_expression(expression, mesh, np.arange(n_cells)).reshape(n_cells, len(points), 2, 2)
    assert np.abs(values - exact_first_piola(F, C, law)).max() < 1e-9 * np.abs(exact_first_piola(F, C, law)).max()
    # equilibrium: the nodal force vanishes away from the boundary
    f = internal_force(u, stiffness, model).array.reshape(-1, 2)
    x = V.tabulate_dof_coordinates()[: len(f), :2]
    on_boundary = (np.isclose(x, 0).any(1) | np.isclose(x, 10).any(1)
                   | (np.abs(np.linalg.norm(x - 5.0, axis=1) - 2.0) < 1e-6 if curved else False))
    assert np.abs(f[~on_boundary]).max() < 1e-9 * np.abs(f).max()
    # virtual work with the linear fields w = x_j e_i (in the space): Σ f·w = ∫ P : ∇w = P_ij · area
    area = mesh.comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        dolfinx.fem.Constant(mesh, 1.0) * ufl.dx)), op=MPI.SUM)
    P = exact_first_piola(F, C, law)
    virtual_work = np.array([[f[:, i] @ x[:, j] for j in range(2)] for i in range(2)])
    assert np.allclose(virtual_work, P * area, rtol=1e-10, atol=1e-9 * np.abs(P).max() * area)


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_objectivity_under_rigid_rotation(law):
    """A rigid rotation Q of a deformed body keeps the energy and S, and turns P into Q P."""
    comm = MPI.COMM_SELF
    mesh = rectangle(comm, 20.0, 4.0, 10, 2)
    C = rotate_plane_strain(orthotropic_wall_stiffness(), THETA)
    stiffness = materials.stiffness_function(mesh, C)
    model = materials.MaterialModel(law)
    V = _compat.vector_function_space(mesh)

    def bent(x):  # a bending plus stretching deformation, clearly non-homogeneous
        return np.stack([0.02 * x[0] - 0.01 * x[0] * x[1], 0.003 * x[0] ** 2 + 0.01 * x[1]])

    Q = np.array([[0.0, -1.0], [1.0, 0.0]])  # 90°
    u1 = dolfinx.fem.Function(V)
    u1.interpolate(bent)
    u2 = dolfinx.fem.Function(V)
    u2.interpolate(lambda x: Q @ (x[:2] + bent(x)) - x[:2])
    e1, e2 = energy(u1, stiffness, model), energy(u2, stiffness, model)
    assert e1 > 0
    assert e2 == pytest.approx(e1, rel=1e-10)
    points = np.array([[1 / 3, 1 / 3]])
    S1 = dolfinx.fem.Expression(materials.second_piola(u1, stiffness, law), points)
    S2 = dolfinx.fem.Expression(materials.second_piola(u2, stiffness, law), points)
    cells = np.arange(mesh.topology.index_map(2).size_local)
    s1 = _compat.eval_expression(S1, mesh, cells)
    s2 = _compat.eval_expression(S2, mesh, cells)
    assert np.abs(s2 - s1).max() < 1e-8 * np.abs(s1).max()


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_small_strain_limit_matches_linear_law_to_first_order(law):
    """f(εũ) − K εũ = O(ε²): the relative difference falls by 10× when ε does."""
    comm = MPI.COMM_SELF
    mesh = rectangle(comm, 10.0, 10.0, 4, 4)
    stiffness = materials.stiffness_function(mesh, rotate_plane_strain(orthotropic_wall_stiffness(), THETA))
    V = _compat.vector_function_space(mesh)
    differences = []
    for eps in (1e-3, 1e-4):
        u = dolfinx.fem.Function(V)
        u.interpolate(lambda x: eps * np.stack([np.sin(x[1] / 3) * x[0], np.cos(x[0] / 4) * x[1]]))
        large = internal_force(u, stiffness, materials.MaterialModel(law))
        lin = internal_force(u, stiffness, materials.MaterialModel("linear"))
        differences.append((large - lin).norm() / lin.norm())
    assert differences[1] < 1e-3  # |∇u| reaches ~4ε here
    assert 8.0 < differences[0] / differences[1] < 12.0


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_inversion_barrier_is_zero_above_j0_and_grows_below(law):
    comm = MPI.COMM_SELF
    mesh = rectangle(comm, 1.0, 1.0, 1, 1)
    C = orthotropic_wall_stiffness()
    stiffness = materials.stiffness_function(mesh, C)
    V = _compat.vector_function_space(mesh)
    with_barrier = materials.MaterialModel(law, barrier_j0=0.5, barrier_factor=1.0)
    without = materials.MaterialModel(law, barrier_j0=None)
    kappa = (C[0, 0] + C[1, 1] + 2 * C[0, 1]) / 4
    for stretch in (0.9, 0.75, 0.6, 0.3, 0.1):
        u = dolfinx.fem.Function(V)
        u.interpolate(lambda x: (stretch - 1.0) * x[:2])
        J = stretch ** 2
        expected_extra = 0.5 * kappa * np.log(J / 0.5) ** 2 if J < 0.5 else 0.0
        extra = energy(u, stiffness, with_barrier) - energy(u, stiffness, without)
        assert extra == pytest.approx(expected_extra, rel=1e-10, abs=1e-9)
    if law == "svk":  # the barrier makes the energy grow without bound as J → 0, where SVK alone goes back down
        u = dolfinx.fem.Function(V)
        u.interpolate(lambda x: (0.05 - 1.0) * x[:2])
        assert energy(u, stiffness, with_barrier) > 10 * energy(u, stiffness, without)


def test_bad_model_choices_are_refused():
    from dolfdens.errors import InputError

    with pytest.raises(InputError, match="'plastic'"):
        materials.MaterialModel("plastic")
    with pytest.raises(InputError, match="barrier_j0"):
        materials.MaterialModel(barrier_j0=1.5)
