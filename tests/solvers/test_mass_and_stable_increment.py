"""Lumped HRZ mass, mass scaling and the stable-increment estimates (docs/theory.md §4).

References: the HRZ split of a straight 6-node triangle (1/19 per corner, 16/57 per mid-side node,
Hinton, Rock & Zienkiewicz 1976); the element stiffness assembled by dolfinx from the same UFL
law; the exact largest generalised eigenvalue of (K, M) from a dense solver; Irons' theorem
(element-by-element estimate ≤ global)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.micromechanics import rotate_plane_strain
from dolfdens.model import materials
from dolfdens.model.mass import cell_areas, lumped_mass, scaled_density
from dolfdens.p2_element import HRZ_CORNER, HRZ_MIDSIDE
from dolfdens.solvers import stable

from tests.mechanics_util import (RHO_TEST, curved_square, dense_array, isotropic_stiffness, orthotropic_wall_stiffness,
                                  rectangle)


def total_area(mesh):
    return mesh.comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        dolfinx.fem.Constant(mesh, 1.0) * ufl.dx)), op=MPI.SUM)


def test_hrz_split_of_one_straight_triangle():
    assert 3 * HRZ_CORNER + 3 * HRZ_MIDSIDE == pytest.approx(1.0, rel=1e-15)
    mesh = _compat.create_mesh(MPI.COMM_SELF, np.array([[0, 1, 2]]), np.array([[0, 0], [3, 0], [0, 2]], float), degree=1)
    V = _compat.vector_function_space(mesh)
    mass = lumped_mass(V, 2.0)
    nodal = mass.vector.array.reshape(-1, 2)[:, 0]
    element_mass = 2.0 * 3.0
    x = V.tabulate_dof_coordinates()[:, :2]
    corner = np.isin(np.round(x, 12).tolist(), [[0, 0], [3, 0], [0, 2]]).all(1)
    assert np.allclose(nodal[corner], element_mass / 19)
    assert np.allclose(nodal[~corner], element_mass * 16 / 57)


@pytest.mark.parametrize("curved", [False, True])
def test_total_mass_is_density_times_area(curved):
    mesh = curved_square(MPI.COMM_SELF) if curved else rectangle(MPI.COMM_SELF, 10, 4, 5, 2)
    V = _compat.vector_function_space(mesh)
    mass = lumped_mass(V, RHO_TEST)
    assert mass.vector.min()[1] > 0
    assert mass.vector.sum() / 2 == pytest.approx(RHO_TEST * total_area(mesh), rel=1e-12)
    assert mass.physical_mass == pytest.approx(RHO_TEST * total_area(mesh), rel=1e-12)
    assert mass.added_mass == 0.0


def test_fixed_and_targeted_mass_scaling():
    density = np.full(4, RHO_TEST)
    assert np.allclose(scaled_density(density, factor=1e12), RHO_TEST * 1e12)
    element_dt = np.array([1e-6, 2e-6, 4e-6, 8e-6])
    scaled = scaled_density(density, element_dt, target_dt=3e-6)
    # dt ∝ sqrt(ρ): the first two reach exactly the target, the others are untouched
    assert np.allclose(element_dt * np.sqrt(scaled / density), [3e-6, 3e-6, 4e-6, 8e-6])
    with pytest.raises(InputError, match="0.5"):
        scaled_density(density, factor=0.5)


def test_targeted_mass_scaling_reports_added_mass():
    mesh = rectangle(MPI.COMM_SELF, 10, 2, 20, 2)
    V = _compat.vector_function_space(mesh)
    areas = cell_areas(mesh)
    C = np.broadcast_to(isotropic_stiffness(), (len(areas), 3, 3))
    nodes = V.tabulate_dof_coordinates()[:, :2][_compat.dofmap_array(V)]
    dt = stable.element_time_increments(nodes, C, RHO_TEST * areas)
    density = scaled_density(np.full(len(areas), RHO_TEST), dt, target_dt=1.5 * dt.min())
    mass = lumped_mass(V, density, RHO_TEST)
    assert mass.added_mass > 0
    assert mass.total_mass == pytest.approx(np.sum(density * areas), rel=1e-12)
    assert stable.element_time_increments(nodes, C, density * areas).min() == pytest.approx(1.5 * dt.min(), rel=1e-9)


@pytest.mark.parametrize("curved", [False, True])
def test_numpy_element_stiffness_equals_dolfinx_assembly(curved):
    """Σ_e u_eᵀ K_e u_e (numpy) = uᵀ K u (dolfinx, same law) for a random u."""
    mesh = curved_square(MPI.COMM_SELF) if curved else rectangle(MPI.COMM_SELF, 6, 4, 3, 2)
    V = _compat.vector_function_space(mesh)
    C = rotate_plane_strain(orthotropic_wall_stiffness(), 0.4)
    stiffness = materials.stiffness_function(mesh, C)
    model = materials.MaterialModel("linear")
    du, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    K = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(
        materials.internal_force_form(du, w, stiffness, model, materials.measure(mesh, model))))
    K.assemble()
    u = dolfinx.fem.Function(V)
    u.x.array[:] = np.random.default_rng(1).standard_normal(u.x.array.size)
    Ku = K.createVecLeft()
    K.mult(_compat.petsc_vec(u), Ku)
    dofmap = _compat.dofmap_array(V)
    nodes = V.tabulate_dof_coordinates()[:, :2][dofmap]
    Ke = stable.element_stiffness(nodes, np.broadcast_to(C, (len(dofmap), 3, 3)), model.quadrature_degree)
    ue = u.x.array.reshape(-1, 2)[dofmap].reshape(len(dofmap), 12)
    assert np.einsum("ei,eij,ej->", ue, Ke, ue) == pytest.approx(Ku.dot(_compat.petsc_vec(u)), rel=1e-10)


def dense_omega2_max(mesh, C, density):
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, C)
    model = materials.MaterialModel("linear")
    du, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    K = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(
        materials.internal_force_form(du, w, stiffness, model, materials.measure(mesh, model))))
    K.assemble()
    mass = lumped_mass(V, density)
    dense = dense_array(K)
    m = mass.vector.array
    return scipy.linalg.eigh(dense, np.diag(m), eigvals_only=True)[-1], K, mass, V


@pytest.mark.parametrize("curved", [False, True])
def test_power_iteration_finds_the_largest_eigenvalue_and_element_bound_is_safe(curved):
    mesh = curved_square(MPI.COMM_SELF, h=3.0) if curved else rectangle(MPI.COMM_SELF, 8, 3, 6, 3, "crossed")
    C = rotate_plane_strain(orthotropic_wall_stiffness(), 0.3)
    exact, K, mass, V = dense_omega2_max(mesh, C, RHO_TEST)
    power = stable.power_iteration_omega2(K, mass.inverse, rtol=1e-9, max_iterations=5000)
    assert power.omega2 <= exact * (1 + 1e-9)  # a Rayleigh quotient never exceeds λ_max
    assert power.omega2 == pytest.approx(exact, rel=2e-3)
    areas = cell_areas(mesh)
    nodes = V.tabulate_dof_coordinates()[:, :2][_compat.dofmap_array(V)]
    element = stable.element_omega2(nodes, np.broadcast_to(C, (len(areas), 3, 3)), RHO_TEST * areas).max()
    assert element >= exact  # Irons: the element bound is on the safe side
    assert element < 4 * exact  # and not uselessly pessimistic


def _refresh_schedule(safety: float = 0.9):
    """An increment control with only what the refresh schedule reads (one rank, a given safety)."""
    from types import SimpleNamespace

    from dolfdens.solvers.increment import IncrementControl

    control = IncrementControl.__new__(IncrementControl)
    control.comm = MPI.COMM_SELF
    control.settings = SimpleNamespace(safety=safety)
    control.omega2_previous, control.previous_refresh_step = None, 0
    return control


def test_the_next_refresh_comes_before_a_fast_stiffening_cell_outgrows_the_increment():
    """A cell at a tenth of the stiffest cell's λ_max that stiffened four-fold in the last 20
    steps (a crushed corner under the barrier) passes the stiffest within a few steps more. At the
    compound rate it has, it reaches the stable limit (1/0.9² × the stiffest) after
    ln(1.2346/0.4)/(ln 4/20) = 16.9 steps: the next refresh must come before (and after about
    half of its room, ln(1.117/0.4)/(ln 4/20) = 14.8 steps). With only cells near the stiffest
    looked at, it would come after the whole interval."""
    control = _refresh_schedule()
    assert control._steps_until_due(0, np.array([1.0, 0.1, 0.5]), 20) == 20  # no history yet
    steps = control._steps_until_due(20, np.array([1.0, 0.4, 0.5]), 20)
    limit = np.log((1 / 0.9 ** 2) / 0.4) / (np.log(4.0) / 20)
    assert 10 <= steps < limit
    assert steps == int(np.floor(np.log((1 + 0.5 * (1 / 0.81 - 1)) / 0.4) / (np.log(4.0) / 20)))


def test_the_refresh_interval_stays_when_nothing_stiffens_and_is_never_below_a_twentieth():
    control = _refresh_schedule()
    control._steps_until_due(0, np.array([1.0, 0.5]), 100)
    assert control._steps_until_due(10, np.array([0.9, 0.5]), 100) == 100  # softening: the interval
    # the stiffest cell doubles per step: the refresh is due at once, but not sooner than 100 // 20
    assert control._steps_until_due(11, np.array([1.8, 0.5]), 100) == 5


def test_scaling_cells_assembles_the_mass_again_and_frees_the_replaced_vectors():
    """Variable mass scaling multiplies a cell's density and assembles the lumped mass again: the
    cell's nodes gain its added mass (HRZ shares), the total grows by exactly the cell's added
    mass, and the vectors of the replaced mass are destroyed (dolfinx 0.5's garbage collector
    never freed them: a crushing run, which scales at every refresh, grew by tens of MB a minute)."""
    from dolfdens.solvers.increment import ScaledMass

    mesh = rectangle(MPI.COMM_SELF, 4.0, 2.0, 4, 2, "crossed")
    V = _compat.vector_function_space(mesh)
    areas = cell_areas(mesh)
    density = np.full(len(areas), RHO_TEST)
    mass = ScaledMass(V, density.copy(), density.copy(), areas)
    before, total = mass.lumped, mass.lumped.total_mass
    m_before = mass.m.copy()
    scale = np.ones(len(areas))
    scale[3] = 5.0
    mass.scale_cells(scale)
    assert mass.lumped.total_mass == pytest.approx(total + 4.0 * RHO_TEST * areas[3], rel=1e-12)
    gained = (mass.m - m_before).reshape(-1, 2)[:, 0]
    nodes = _compat.dofmap_array(V)[3]
    assert np.all(gained[nodes] > 0) and np.count_nonzero(gained) == 6
    assert gained.sum() == pytest.approx(4.0 * RHO_TEST * areas[3], rel=1e-12)
    assert before.vector.handle == 0 and before.inverse.handle == 0  # destroyed
    assert mass.lumped.vector.handle != 0
