"""The increment follows the current tangent: element tangents against dolfinx's assembled tangent,
the drift margin on sampled states, and the increment against dense and Lanczos eigenvalues of
M⁻¹K in crushed states (it must never be above the true critical one)."""
from __future__ import annotations

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat, p2_element
from dolfdens.micromechanics import plane_strain_stiffness_table, rotate_plane_strain
from dolfdens.model import materials
from dolfdens.model.mass import cell_areas
from dolfdens.solvers import stable
from dolfdens.solvers.element_tangent import ElementTangents, relative_change
from dolfdens.solvers.explicit import ExplicitSettings, ExplicitSolver
from dolfdens.solvers.problem import Body

from tests.mechanics_util import (RHO_TEST, curved_square, dense_array, dense_damped_critical,
                                  orthotropic_wall_stiffness, rectangle)

#: The walls' stiffness range of the micromechanics table: dry and wet, intact and delignified,
#: thin and thick walls (MPa).
WALLS = [plane_strain_stiffness_table(np.array([w]), moisture, red)[0]
         for w in (1.0, 8.0) for moisture in (0.0, 0.3) for red in (0.2, 1.0)]


def deformed(V, squash: float, seed: int = 0) -> np.ndarray:
    """A radial squash by ``squash`` with a shear and a wiggle (µm): distorted, nowhere inverted."""
    x = V.tabulate_dof_coordinates()[:, :2]
    u = np.column_stack([0.15 * x[:, 1] + 0.05 * np.sin(1.7 * x[:, 1] + seed),
                         -squash * x[:, 1] + 0.05 * np.sin(1.3 * x[:, 0] + seed)])
    return u.ravel()


def wall_square(kernel: str):
    """The curved square with the wall's stiffness along x: (mesh, V, owned cells, stiffness, u, cell
    nodes); skips the native kernel's cases where cffi is missing."""
    if kernel == "native":
        pytest.importorskip("cffi")
    mesh = curved_square(MPI.COMM_SELF)
    V = _compat.vector_function_space(mesh)
    n = mesh.topology.index_map(2).size_local
    stiffness = materials.stiffness_function(mesh, rotate_plane_strain(orthotropic_wall_stiffness(), np.zeros(n)))
    return mesh, V, n, stiffness, dolfinx.fem.Function(V), _compat.dofmap_array(V)


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_element_tangents_assemble_to_the_tangent_of_the_internal_force(law):
    """Σ_e K_e of the element tangents (A = ∂²W/∂F² from UFL, reference gradients) equals dolfinx's
    assembly of the derivative of ∫ P : ∇w dX at a crushed, sheared state (round-off)."""
    mesh = curved_square(MPI.COMM_SELF)
    V = _compat.vector_function_space(mesh)
    angles = np.linspace(0, np.pi, mesh.topology.index_map(2).size_local)
    stiffness = materials.stiffness_function(mesh, rotate_plane_strain(orthotropic_wall_stiffness(), angles))
    model = materials.MaterialModel(law, barrier_j0=None)
    u = dolfinx.fem.Function(V)
    u.x.array[:] = deformed(V, 0.4)
    nodes = _compat.dofmap_array(V)
    n = len(nodes)
    tangents = ElementTangents(u, stiffness, model, nodes, V.tabulate_dof_coordinates()[:, :2], n)
    K_e = np.zeros((n, 12, 12))
    for gradients, weights, expression in tangents._rules:
        from dolfdens.solvers.element_tangent import element_stiffness

        A = _compat.eval_expression(expression, mesh, np.arange(n, dtype=np.int32)).reshape(n, -1, 16)
        K_e += element_stiffness(gradients, weights, A)
    dofs = (2 * nodes[:, :, None] + np.arange(2)).reshape(n, 12)
    ours = np.zeros((2 * V.dofmap.index_map.size_local,) * 2)
    for e in range(n):
        ours[np.ix_(dofs[e], dofs[e])] += K_e[e]
    w, du = ufl.TestFunction(V), ufl.TrialFunction(V)
    residual = materials.internal_force_form(u, w, stiffness, model, materials.measure(mesh, model))
    K = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(ufl.derivative(residual, u, du)))
    K.assemble()
    reference = dense_array(K)
    assert np.abs(reference - reference.T).max() < 1e-9 * np.abs(reference).max()
    np.testing.assert_allclose(ours, reference, rtol=0, atol=1e-10 * np.abs(reference).max())


def test_relative_change_is_the_change_of_the_squared_stretches():
    C0 = np.array([[0.01, 1.0, 0.0]])  # squashed to λ = 0.1 along x
    assert relative_change(C0, C0 * 1.02) == pytest.approx(0.02, rel=1e-12)
    assert relative_change(C0, np.array([[0.0102, 1.0, 0.0]])) == pytest.approx(0.02, rel=1e-9)  # the small one
    sheared = np.array([[1.0, 2.0, 1.0]])  # FᵀF of a simple shear by 1
    assert relative_change(sheared, sheared) == pytest.approx(0.0, abs=1e-14)
    assert relative_change(sheared, 1.05 * sheared) == pytest.approx(0.05, rel=1e-12)


@pytest.mark.parametrize("kernel", ["numpy", "native"])
def test_cauchy_green_and_drift_equal_the_ufl_deformation_gradient(kernel):
    """FᵀF at the rules' points from the nodal displacements equals UFL's F = I + ∇u evaluated by
    dolfinx (round-off) on a crushed, sheared, wiggled curved square; the drift from an earlier
    state equals relative_change of the two, and a NaN displacement gives that cell a NaN drift."""
    mesh, V, n, stiffness, u, nodes = wall_square(kernel)
    tangents = ElementTangents(u, stiffness, materials.MaterialModel("hencky"), nodes,
                               V.tabulate_dof_coordinates()[:, :2], n, kernel=kernel)
    model = tangents.model
    assert materials.has_barrier(model)  # both rules' points: the law's and the barrier's
    points = np.vstack([p2_element.quadrature(degree)[0] for degree in (model.quadrature_degree, model.barrier_rule)])
    F = materials.deformation_gradient(u)
    C_ufl = F.T * F
    expression = dolfinx.fem.Expression(ufl.as_vector([C_ufl[0, 0], C_ufl[1, 1], C_ufl[0, 1]]), points)
    cells = np.arange(n, dtype=np.int32)
    u.x.array[:] = deformed(V, 0.3, seed=1)
    C_before = tangents.cauchy_green()
    tangents.evaluated_at = C_before
    u.x.array[:] = deformed(V, 0.45, seed=2)
    C, drift = tangents.drift()
    reference = _compat.eval_expression(expression, mesh, cells).reshape(n, -1, 3)
    np.testing.assert_allclose(C, reference, rtol=0, atol=1e-13 * np.abs(reference).max())
    np.testing.assert_allclose(drift, relative_change(C_before, reference).max(axis=1), rtol=1e-11, atol=1e-14)
    assert drift.min() > 0.05  # the two states differ everywhere: the comparison is not of zeros
    u.x.array[2 * nodes[3, 0]] = np.nan
    _, drift = tangents.drift()
    assert np.isnan(drift[np.any(nodes == nodes[3, 0], axis=1)]).all() and np.isfinite(drift[~np.any(nodes == nodes[3, 0], axis=1)]).all()


@pytest.mark.parametrize("kernel", ["numpy", "native"])
def test_tangents_on_the_health_checks_gradients_equal_their_own(kernel):
    """The element tangents read the rules' points of the DeformationProbe's gradient array (which
    holds the nodes after them) instead of computing their own: the same FᵀF, drift and λ_max."""
    from dolfdens.solvers.diagnostics import DeformationProbe

    mesh, V, n, stiffness, u, nodes = wall_square(kernel)
    X = V.tabulate_dof_coordinates()[:, :2]
    model = materials.MaterialModel("hencky")
    probe = DeformationProbe(u, model.quadrature_degree, n, nodes, X, model.barrier_rule, kernel=kernel)
    own = ElementTangents(u, stiffness, model, nodes, X, n, kernel=kernel)
    shared = ElementTangents(u, stiffness, model, nodes, X, n, kernel=kernel,
                             point_gradients=(probe.gradients, probe.reference_det))
    assert shared._point_gradients is probe.gradients and shared.n_points == own.n_points < probe.gradients.shape[1]
    u.x.array[:] = deformed(V, 0.4, seed=3)
    before = own.cauchy_green()
    own.evaluated_at = shared.evaluated_at = 0.5 * (before + np.array([1.0, 1.0, 0.0]))
    for a, b in zip(own.drift(), shared.drift()):
        np.testing.assert_allclose(b, a, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(shared.cauchy_green(), before)
    mass = np.full(n, 2e-12)
    cells = np.arange(n)
    np.testing.assert_allclose(shared.evaluate(cells, mass), own.evaluate(cells, mass), rtol=1e-13)
    with pytest.raises(ValueError, match="point_gradients: expected"):
        ElementTangents(u, stiffness, model, nodes, X, n, kernel=kernel,
                        point_gradients=(probe.gradients[:, :-6], probe.reference_det[:, :-6]))


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_the_drift_margin_covers_the_change_of_the_element_estimate(law):
    """Homogeneous states down to λ = 0.1 with shear, rotated walls of the whole table: a change d
    ≤ DRIFT of FᵀF (in its own frame) changes λ_max(M_e⁻¹K_e) by less than MARGIN_PER_DRIFT · d, and
    a change up to DRIFT_LIMIT by less than the compounded margin (ElementTangents.margin) where det F
    cannot reach the barrier's J₀ (its tangent jumps there) — in the barrier as well as above it."""
    mesh = rectangle(MPI.COMM_SELF, 1.0, 1.0, 1, 1)
    V = _compat.vector_function_space(mesh)
    X = V.tabulate_dof_coordinates()[:, :2]
    nodes = _compat.dofmap_array(V)
    mass = RHO_TEST * cell_areas(mesh)
    rng = np.random.default_rng(3)
    worst, worst_compounded, large = 0.0, 0.0, 0
    model = materials.MaterialModel(law)
    for trial in range(48):  # the second half mostly above the barrier's reach, for the compounded margin
        C = rotate_plane_strain(WALLS[trial % len(WALLS)][None], np.array([rng.uniform(0, np.pi)]))[0]
        u = dolfinx.fem.Function(V)
        tangents = ElementTangents(u, materials.stiffness_function(mesh, C), model, nodes, X, 2)
        stretch = np.exp(rng.uniform(np.log(0.1) if trial < 24 else np.log(0.8), 0.3, 2))
        turn = rng.uniform(0, 2 * np.pi)
        rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
        F = rotation @ np.array([[stretch[0], rng.uniform(-1, 1)], [0.0, stretch[1]]])
        u.x.array[:] = (X @ F.T - X).ravel()
        before, C_before = tangents.evaluate(np.arange(2), mass), tangents.cauchy_green()
        for size in (0.001, 0.003, 0.01, 0.03, 0.1):
            dF = rng.standard_normal((2, 2)) * size * np.abs(F).max()
            u.x.array[:] = (X @ (F + dF).T - X).ravel()
            drift = relative_change(C_before, tangents.cauchy_green()).max(axis=1)
            after = tangents.evaluate(np.arange(2), mass)
            small = (drift <= ElementTangents.DRIFT) & (drift > 0)
            if small.any():
                worst = max(worst, float(((after / before - 1.0) / drift)[small].max()))
            # the barrier's tangent jumps where det F crosses J₀: cells within reach of it are always
            # evaluated again (ElementTangents.near_barrier), so the compounded margin is for the others
            J = np.linalg.det(F)
            clear = model.barrier_j0 is None or not (
                model.barrier_j0 / (1 + ElementTangents.DRIFT_LIMIT) <= J <= model.barrier_j0 / (1 - ElementTangents.DRIFT_LIMIT))
            beyond = (drift > ElementTangents.DRIFT) & (drift <= ElementTangents.DRIFT_LIMIT) & clear
            if beyond.any():
                large += int(beyond.sum())
                worst_compounded = max(worst_compounded, float((after / before / ElementTangents.margin(drift))[beyond].max()))
    assert 0.1 < worst < ElementTangents.MARGIN_PER_DRIFT, worst
    assert large >= 20 and 0.5 < worst_compounded < 1.0, (large, worst_compounded)


def test_a_drifted_cell_far_below_the_stiffest_keeps_its_bound():
    """On a crushed, wiggled curved square: after the state moves, the cells whose bound reaches half
    the largest (or that ``needed`` names) are evaluated again and the others keep last value ×
    margin — which is never below their exact value — and the largest is that of evaluating all."""
    mesh, V, n, stiffness, u, nodes = wall_square("native")
    tangents = ElementTangents(u, stiffness, materials.MaterialModel("hencky"), nodes,
                               V.tabulate_dof_coordinates()[:, :2], n)
    mass = 2e-12 * np.random.default_rng(7).uniform(1, 30, n)  # cells 30 times apart in λ_max
    u.x.array[:] = deformed(V, 0.12, seed=1)  # det F ≈ 0.88: out of the barrier's reach
    tangents.omega2(mass, every_cell=True)
    u.x.array[:] = deformed(V, 0.16, seed=1)
    exact = tangents.evaluate(np.arange(n), mass)
    _, drift = tangents.drift()
    drifted = drift > ElementTangents.DRIFT
    before = tangents.evaluations
    bound = tangents.omega2(mass)
    evaluated = tangents.evaluations - before
    assert np.all(bound >= exact * (1 - 1e-12))
    assert bound.max() == pytest.approx(exact.max(), rel=1e-12)
    kept = drifted & ~np.all(np.isclose(tangents.evaluated_at, tangents.cauchy_green(), rtol=1e-12, atol=0), axis=(1, 2))
    assert 0 < evaluated == drifted.sum() - kept.sum() and kept.sum() > 10  # some drifted cells kept their bounds
    assert np.all(bound[kept] < ElementTangents.RELEVANT * bound.max())
    # a cell named by ``needed`` is evaluated even though it is far below the largest
    chosen = np.nonzero(kept)[0][:1]
    u.x.array[:] = deformed(V, 0.17, seed=1)
    mask = np.zeros(n, dtype=bool)
    mask[chosen] = True
    tangents.omega2(mass, needed=lambda b: mask)
    np.testing.assert_allclose(tangents.evaluated_at[chosen], tangents.cauchy_green()[chosen], rtol=1e-12)
    # within reach of the barrier's J₀ every drifted cell is evaluated again
    u.x.array[:] = deformed(V, 0.45, seed=1)
    tangents.omega2(mass, every_cell=True)
    u.x.array[:] = deformed(V, 0.5, seed=1)
    assert tangents.near_barrier().all()
    drifted = (tangents.drift()[1] > ElementTangents.DRIFT).sum()
    before = tangents.evaluations
    tangents.omega2(mass)
    assert tangents.evaluations - before == drifted > 0.9 * n


def crushed_patch(law: str, comm=MPI.COMM_SELF):
    """A 6 × 4 µm patch of rotated wall material (≤ 3k dofs) with bulk viscosity, squashed by 40 %."""
    mesh = rectangle(comm, 6.0, 4.0, 9, 6, "crossed")
    V = _compat.vector_function_space(mesh)
    n = mesh.topology.index_map(2).size_local + mesh.topology.index_map(2).num_ghosts
    midpoints = dolfinx.mesh.compute_midpoints(mesh, 2, np.arange(n, dtype=np.int32))
    stiffness = materials.stiffness_function(mesh, rotate_plane_strain(WALLS[1], 2.0 * midpoints[:, 0]))
    body = Body(V, stiffness, RHO_TEST * 1e12, materials.MaterialModel(law))
    solver = ExplicitSolver(body, settings=ExplicitSettings(bulk_viscosity=0.06))
    solver.u.x.array[:] = deformed(V, 0.4)
    return solver


def dense_critical(solver) -> float:
    """The critical increment (s) at the current state from dense matrices: the current tangent K,
    the bulk viscosity's C and the mass damping (:func:`tests.mechanics_util.dense_damped_critical`)."""
    K = dense_array(solver.forces.tangent(deformed=True))
    m = solver.scaled_mass.m[: solver.n_owned]
    return dense_damped_critical(K, dense_array(solver.damping.matrix), m, solver.damping.mass_damping)


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_the_increment_in_a_crushed_state_is_below_the_dense_critical_one(law):
    """Squashed by 40 % and sheared: the increment after a refresh is below 2/ω_max of the current
    tangent from a dense eigen-solve; the tangent has stiffened, so the refresh did lower it."""
    solver = crushed_patch(law)
    assert solver.V.dofmap.index_map.size_local * 2 <= 3000
    initial = solver.dt
    solver.refresh_time_increment()
    critical = dense_critical(solver)
    assert solver.dt <= critical
    assert solver.dt >= 0.8 * critical  # and not far below: safety 0.9 and 3-digit rounding
    assert solver.dt < initial


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_the_global_estimate_is_the_dense_largest_eigenvalue(law):
    solver = crushed_patch(law)
    K = solver.forces.tangent(deformed=True)
    found = stable.largest_eigenvalue(K, solver.mass.inverse, solver.increment.start_vector)
    m = solver.scaled_mass.m[: solver.n_owned]
    dense = np.linalg.eigvalsh(dense_array(K) / np.sqrt(np.outer(m, m)))[-1]
    assert found.converged and found.ritz_value == pytest.approx(dense, rel=1e-7)
    assert found.omega2 >= dense * (1 - 1e-12)  # θ + ‖r‖ bounds it from above


def test_the_tangent_matrix_is_reassembled_in_place_and_follows_the_state():
    """The solver's tangent is one matrix assembled again at every call (dolfinx 0.5 never frees
    a matrix made per call): after the state changes it equals a fresh assembly of the derivative
    of ∫ P : ∇w dX at the new state (round-off), not the old values; the reference-state tangent
    is a matrix of its own and does not change."""
    solver = crushed_patch("hencky")
    first = solver.forces.tangent(deformed=True)
    reference = solver.forces.tangent(deformed=False)
    reference_values = dense_array(reference)
    solver.u.x.array[:] = deformed(solver.V, 0.2, seed=3)
    second = solver.forces.tangent(deformed=True)
    assert second is first
    du, w = ufl.TrialFunction(solver.V), ufl.TestFunction(solver.V)
    body = solver.forces.body
    dx = materials.measure(body.mesh, body.model)
    residual = materials.internal_force_form(solver.u, w, body.stiffness, body.model, dx)
    fresh = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(ufl.derivative(residual, solver.u, du)))
    fresh.assemble()
    expected = dense_array(fresh)
    fresh.destroy()
    assert np.abs(dense_array(second) - expected).max() <= 1e-12 * np.abs(expected).max()
    assert np.array_equal(dense_array(solver.forces.tangent(deformed=False)), reference_values)


def test_the_increment_on_a_squashed_tissue_section_is_below_the_lanczos_critical_one(tmp_path):
    """ew_small with delignified walls (red 0.2) and the run defaults (Hencky, bulk viscosity,
    contact and plates), its lower 30 % squashed by 60 % (det F 0.4: under the barrier) and the
    rest by 20 %: after a refresh the increment is below 2/ω_max of the current M⁻¹K from a
    converged Lanczos solve (residual-checked), with the contact penalties and the damping counted
    as the solver counts them; the squashed cells that fell below the target increment got their
    mass raised (variable mass scaling), except those the barrier watches, which got none."""
    from dolfdens.protocols import setup
    from dolfdens.protocols.config import config_from_dict
    from tests.paths import MESHES

    config = config_from_dict({"tissue": {"mesh": str(MESHES / "ew_small")}, "material": {"red": 0.2},
                               "numerics": {"target_time_increment": "6e-5 s"}})
    dens = setup.build(config, tmp_path, MPI.COMM_SELF)
    solver = dens.solver
    y = solver.reference_positions[:, 1]
    bottom, top = dens.tissue.bounding_box[0, 1], dens.tissue.bounding_box[1, 1]
    band_top = bottom + 0.3 * (top - bottom)
    solver.u.x.array.reshape(-1, 2)[:, 1] = np.where(y < band_top, -0.6, -0.2) * (y - band_top)
    initial_density = solver.scaled_mass.density.copy()
    solver.refresh_time_increment()
    found = stable.largest_eigenvalue(solver.forces.tangent(deformed=True), solver.mass.inverse,
                                      solver.increment.start_vector)
    assert found.converged and found.residual < 1e-6 * found.ritz_value
    hooks = solver.increment.hooks_omega2(found.omega2)
    critical = stable.critical_time_increment(found.omega2, hooks) * solver.estimate["damping_factor"]
    assert solver.dt <= critical
    gained = solver.scaled_mass.density > initial_density
    watched = solver.forces.watched
    assert watched.sum() > 1000 and (~watched).sum() > 1000  # both bands are there
    assert gained.any() and not (gained & watched).any()


def test_global_solves_are_spaced_and_the_increment_stays_below_the_critical_one():
    """A crushed patch squashed further at every refresh (40 → 52 %), refreshed at steps 10–50 and
    then 230, 240: the first refresh solves globally; the drifted ones within
    ``GLOBAL_MIN_STEPS`` (200) of it do not and take the element estimate alone (ratio 1); at step
    230 the solve comes again. At every refresh the increment is below 2/ω_max of the current
    tangent from a dense eigen-solve."""
    solver = crushed_patch("hencky")
    control = solver.increment
    assert control.GLOBAL_MIN_STEPS == 200
    solves = []
    largest = control._largest

    def counted(operator):
        solves.append(solver.step)
        return largest(operator)

    control._largest = counted
    steps = [10, 20, 30, 40, 50, 230, 240]
    ratios = []  # the ratio each refresh used: critical / element estimate
    for step, squash in zip(steps, np.linspace(0.40, 0.52, len(steps))):
        solver.u.x.array[:] = deformed(solver.V, squash)
        solver.step = step
        solver.refresh_time_increment()
        assert solver.dt <= dense_critical(solver)
        ratios.append(control.estimate["critical"] / control.estimate["element"])
    assert solves == [10, 230]
    assert ratios[0] > 1.1 and ratios[5] > 1.1  # the global solve buys a larger increment
    assert ratios[2:5] == [1.0, 1.0, 1.0] and ratios[6] == 1.0  # drifted, too soon: the element bound
    assert control.ratio == ratios[5]  # kept for the refreshes that have not drifted
    state = control.state()
    control.global_step = None
    control.load_state(state)
    assert control.global_step == 230
