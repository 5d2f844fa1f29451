"""Implicit static solvers (docs/theory.md §4): linear KSP solve and SNES Newton on the shared material forms,
each checked against something independent — exact polynomial solutions, closed-form SVK stresses,
frame indifference, the convergence order of Newton, a bar's natural frequency — and the explicit
stepper against the implicit static solve on a real EW section."""
from __future__ import annotations

import time

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.micromechanics import rotate_plane_strain
from dolfdens.model import materials
from dolfdens.model.mass import lumped_mass
from dolfdens.solvers import amplitudes, implicit
from dolfdens.solvers.explicit import ExplicitSettings, ExplicitSolver
from dolfdens.solvers.problem import Body, PrescribedMotion

from tests.mechanics_util import (RHO_TEST, block_geometry, component_dofs, gmsh_mesh,
                            isotropic_stiffness, orthotropic_wall_stiffness, rectangle, ring_geometry)


def boundary_dofs(V, facets) -> np.ndarray:
    """Both components of every dof on ``facets`` (flat indices node · 2 + component)."""
    V.mesh.topology.create_connectivity(1, 2)
    blocks = dolfinx.fem.locate_dofs_topological(V, 1, facets)
    return np.sort(np.concatenate([2 * blocks, 2 * blocks + 1])).astype(np.int32)


def affine_motion(V, dofs, gradient, name="boundary"):
    """u = t · H x on ``dofs`` (H a 2 × 2 displacement gradient)."""
    x = V.tabulate_dof_coordinates()[:, :2]
    values = (x @ np.asarray(gradient).T).ravel()[dofs]
    return PrescribedMotion(name, dofs, lambda t: t * values)


@pytest.fixture(scope="module")
def block():
    """A 10 × 6 µm block of curved-free P2 triangles, whole boundary tagged 1."""
    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, block_geometry(10.0, 6.0), 1.5)
    return mesh, _compat.tag_indices(facet_tags, 1)


@pytest.fixture(scope="module")
def ring():
    """An annulus r = 7–10 µm (a single tracheid-like wall); outer boundary tagged 1, lumen free."""
    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, ring_geometry(10.0, 7.0), 1.0)
    return mesh, _compat.tag_indices(facet_tags, 1)


# ------------------------------------------------------------------------------------------
# linear


@pytest.mark.parametrize("method", ["direct", "cg"])
def test_linear_patch_test_is_exact(block, method):
    """Patch test: an affine displacement on the whole boundary of a block of one (rotated,
    orthotropic) material is reproduced exactly inside, and the reactions give the exact uniform
    stress: Σ_n R_n ⊗ x_n = σ · area (P2 reproduces linear fields). Tolerance 1e-9 relative."""
    mesh, facets = block
    V = _compat.vector_function_space(mesh)
    C = rotate_plane_strain(orthotropic_wall_stiffness(), 0.3)
    H = np.array([[1e-3, 4e-4], [-1e-4, -6e-4]])
    dofs = boundary_dofs(V, facets)
    solver = implicit.LinearStaticSolver(V, materials.stiffness_function(mesh, C), [affine_motion(V, dofs, H)],
                                         settings=implicit.LinearSolverSettings(method=method))
    solution = solver.solve()
    assert solution.method == method
    x = V.tabulate_dof_coordinates()[:, :2]
    exact = (x @ H.T).ravel()
    assert np.abs(solution.u.x.array - exact).max() <= 1e-9 * np.abs(exact).max()
    strain = np.array([H[0, 0], H[1, 1], H[0, 1] + H[1, 0]])
    sigma = C @ strain
    R = solution.reaction.x.array
    moment = np.array([[np.sum(R[0::2] * x[:, 0]), np.sum(R[0::2] * x[:, 1])],
                       [np.sum(R[1::2] * x[:, 0]), np.sum(R[1::2] * x[:, 1])]]) / 60.0
    assert moment == pytest.approx(np.array([[sigma[0], sigma[2]], [sigma[2], sigma[1]]]), rel=1e-9, abs=1e-9)


def test_direct_and_cg_agree_on_a_ring(ring):
    """CG + GAMG (rtol 1e-12) and LU solve the same constrained system: displacements agree to 1e-8
    relative (an independent check of the near-null-space set-up and of the symmetric lifting)."""
    mesh, facets = ring
    V = _compat.vector_function_space(mesh)
    k = materials.stiffness_function(mesh, rotate_plane_strain(orthotropic_wall_stiffness(), 0.7))
    motion = affine_motion(V, boundary_dofs(V, facets), [[2e-3, 0.0], [0.0, -5e-3]])
    solutions = [implicit.LinearStaticSolver(V, k, [motion], settings=implicit.LinearSolverSettings(method=m)).solve()
                 for m in ("direct", "cg")]
    u_direct, u_cg = (s.u.x.array for s in solutions)
    assert solutions[1].iterations > 1
    assert np.abs(u_cg - u_direct).max() <= 1e-8 * np.abs(u_direct).max()


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_small_strain_stiffness_is_the_tangent_at_rest(ring, law):
    """K of the linear solver equals ∂f_int/∂u of the large-strain form (inversion barrier on) at
    u = 0 — both laws linearise exactly to the linear orthotropic law (materials docstring);
    relative 1e-12."""
    mesh, facets = ring
    V = _compat.vector_function_space(mesh)
    k = materials.stiffness_function(mesh, rotate_plane_strain(orthotropic_wall_stiffness(), 0.4))
    solver = implicit.LinearStaticSolver(V, k)
    u, w, du = dolfinx.fem.Function(V), ufl.TestFunction(V), ufl.TrialFunction(V)
    model = materials.MaterialModel(law)
    residual = materials.internal_force_form(u, w, k, model, materials.measure(mesh, model))
    tangent = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(ufl.derivative(residual, u, du)))
    tangent.assemble()
    tangent.axpy(-1.0, solver.K)
    assert tangent.norm() <= 1e-12 * solver.K.norm()


def test_lowest_frequency_of_a_bar_between_fixed_ends():
    """A strip with u_x held everywhere and u_y held at both ends is a 1-D bar: its lowest natural
    frequency is ω₁ = (π/L)·sqrt(C22/ρ) (fixed–fixed bar). Inverse iteration with the lumped (HRZ)
    mass of the explicit solver; P2 with 60 elements along: tolerance 0.3 %."""
    length, width = 60.0, 2.0
    mesh = rectangle(MPI.COMM_SELF, width, length, 1, 60)
    V = _compat.vector_function_space(mesh)
    C = orthotropic_wall_stiffness()
    k = materials.stiffness_function(mesh, C)
    all_x = np.arange(0, 2 * V.dofmap.index_map.size_local, 2, dtype=np.int32)
    ends = np.concatenate([component_dofs(V, 1, lambda x: np.isclose(x[1], 0.0)),
                           component_dofs(V, 1, lambda x: np.isclose(x[1], length))])
    motions = [PrescribedMotion("x", all_x, lambda t: 0.0), PrescribedMotion("ends", ends, lambda t: 0.0)]
    solver = implicit.LinearStaticSolver(V, k, motions)
    mass = lumped_mass(V, RHO_TEST, RHO_TEST)
    omega = implicit.lowest_angular_frequency(solver, mass.vector)
    assert omega == pytest.approx(np.pi / length * np.sqrt(C[1, 1] / RHO_TEST), rel=3e-3)


def test_settings_refuse_bad_values():
    with pytest.raises(InputError, match="method"):
        implicit.LinearSolverSettings(method="gmres")
    with pytest.raises(InputError, match="line_search"):
        implicit.NewtonSettings(line_search="wolfe")
    with pytest.raises(InputError, match="outside the local range"):
        mesh = rectangle(MPI.COMM_SELF, 1.0, 1.0, 1, 1)
        V = _compat.vector_function_space(mesh)
        implicit.LinearStaticSolver(V, materials.stiffness_function(mesh, isotropic_stiffness()),
                                    [PrescribedMotion("bad", np.array([10 ** 6]), lambda t: 0.0)])


# ------------------------------------------------------------------------------------------
# non-linear


#: a shear-stiff orthotropic stiffness (MPa): SVK compressed to λ = 0.6 along x stays stable with it
#: (with a wall-like C66 the compressed homogeneous state is a saddle, and Newton may leave it)
SHEAR_STIFF = np.diag([2000.0, 8000.0, 6000.0])


@pytest.mark.parametrize("law", ["hencky", "svk"])
@pytest.mark.parametrize("stretch, C", [(1.3, rotate_plane_strain(orthotropic_wall_stiffness(), 0.5)),
                                        (0.6, SHEAR_STIFF)], ids=["tension", "compression-barrier"])
def test_homogeneous_stretch_matches_closed_form(block, stretch, C, law):
    """Plane-strain stretch F = diag(λ, 1) imposed on the whole boundary: the solution is
    homogeneous, P = F S of the law in closed form (SVK: S = C [E11, 0, 0], E11 = (λ² − 1)/2;
    Hencky: the eigenvector form of tests/model/test_materials.py), plus the barrier
    κ ln(J/J₀) F⁻ᵀ for J = λ < J₀ = 0.7. The reaction on the right face is P · e1 · height. λ = 0.6
    crosses into the barrier branch of the residual and of its tangent (Newton iterates there).
    Tolerance 1e-8."""
    from tests.model.test_materials import exact_first_piola

    mesh, facets = block
    V = _compat.vector_function_space(mesh)
    k = materials.stiffness_function(mesh, C)
    dofs = boundary_dofs(V, facets)
    motion = affine_motion(V, dofs, [[stretch - 1.0, 0.0], [0.0, 0.0]])
    model = materials.MaterialModel(law, barrier_j0=0.7)
    solver = implicit.QuasiStaticSolver(V, k, [motion], model=model)
    solver.solve(n_steps=4)
    x = V.tabulate_dof_coordinates()[:, :2]
    right = dofs[np.isclose(x[dofs // 2, 0], 10.0)]
    right_face = PrescribedMotion("right", right, lambda t: 0.0)
    R = implicit.reaction_sums(solver.reaction(), [right_face])["right"]
    P = exact_first_piola(np.diag([stretch, 1.0]), C, law)
    P11, P21 = P[0, 0], P[1, 0]
    if stretch < model.barrier_j0:
        kappa = model.barrier_factor * (C[0, 0] + C[1, 1] + 2 * C[0, 1]) / 4
        P11 += kappa * np.log(stretch / model.barrier_j0) / stretch
    assert R == pytest.approx(np.array([P11, P21]) * 6.0, rel=1e-8, abs=1e-10 * abs(P11))


def test_svk_rigid_rotation_is_stress_free(ring):
    """Frame indifference: prescribing a rigid rotation of 60° on the outer boundary of a ring
    (lumen free) gives the rigid rotation inside and no reaction — which the linear law cannot do.
    Newton starts without the predictor, so it really iterates. Tolerance 1e-9 of the displacement."""
    mesh, facets = ring
    V = _compat.vector_function_space(mesh)
    k = materials.stiffness_function(mesh, isotropic_stiffness())
    dofs = boundary_dofs(V, facets)
    x = V.tabulate_dof_coordinates()[:, :2]

    def rotation(t):
        a = np.deg2rad(60.0) * t
        return (x @ (np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) - np.eye(2)).T).ravel()

    motion = PrescribedMotion("rotate", dofs, lambda t: rotation(t)[dofs])
    solver = implicit.QuasiStaticSolver(V, k, [motion], settings=implicit.NewtonSettings(predictor=False))
    steps = solver.solve(n_steps=6)
    assert max(s.iterations for s in steps) >= 3
    exact = rotation(1.0)
    assert np.abs(solver.u.x.array - exact).max() <= 1e-9 * np.abs(exact).max()
    reaction = np.abs(solver.reaction().x.array).max()
    linear = implicit.LinearStaticSolver(V, k, [motion]).solve()
    assert reaction <= 1e-9 * np.abs(linear.reaction.x.array).max()


def ring_compression(ring, **settings):
    mesh, facets = ring
    V = _compat.vector_function_space(mesh)
    k = materials.stiffness_function(mesh, isotropic_stiffness())
    motion = affine_motion(V, boundary_dofs(V, facets), [[0.05, 0.0], [0.0, -0.25]])
    return implicit.QuasiStaticSolver(V, k, [motion], settings=implicit.NewtonSettings(**settings))


def test_newton_converges_quadratically(ring):
    """With the consistent tangent (ufl.derivative of the same residual form) Newton converges with
    order 2 near the solution: the observed order log(r_{k+1}/r_k)/log(r_k/r_{k-1}) of the residual
    norms reaches 1.7 on each step (a wrong tangent gives order 1)."""
    solver = ring_compression(ring)
    steps = solver.solve(n_steps=4)
    for step in steps[:3]:
        r = np.asarray(step.residuals)
        usable = r[r > 1e-12 * r[0]]  # above the round-off floor of the force vector
        orders = [np.log(usable[i + 2] / usable[i + 1]) / np.log(usable[i + 1] / usable[i])
                  for i in range(len(usable) - 2)]
        assert max(orders, default=2.0) >= 1.7, step.residuals


def test_failed_step_is_halved_and_path_is_the_same(ring):
    """One step to 25 % compression needs more than 3 Newton iterations; with max_iterations = 3 the
    step is halved and the run still reaches t = 1. The law is hyperelastic and this path has no
    bifurcation, so the end state equals that of 8 small steps (1e-8 of the displacement)."""
    cut = ring_compression(ring, max_iterations=3)
    steps = cut.solve(n_steps=1)
    assert steps[0].cuts >= 1 and steps[-1].load_factor == pytest.approx(1.0)
    fine = ring_compression(ring)
    fine.solve(n_steps=8)
    reference = fine.u.x.array
    assert np.abs(cut.u.x.array - reference).max() <= 1e-8 * np.abs(reference).max()


def test_newton_failure_reports_step_and_residual_history(ring):
    """When even the halved step fails, NewtonFailure names the load step, the last converged load
    factor and every attempt's residual norms."""
    solver = ring_compression(ring, max_iterations=1, max_cuts=1, line_search="basic")
    with pytest.raises(implicit.NewtonFailure) as failure:
        solver.solve(n_steps=1)
    error = failure.value
    assert error.step == 1 and error.load_factor == 0.0
    assert [a["target"] for a in error.attempts] == pytest.approx([1.0, 0.5])
    assert all(len(a["residuals"]) == 2 and a["reason"] == "DIVERGED_MAX_IT" for a in error.attempts)
    message = str(error)
    assert "load step 1" in message and f"{error.attempts[0]['residuals'][0]:.3e}" in message
    assert solver.load_factor == 0.0 and np.abs(solver.u.x.array).max() == 0.0  # last converged state kept


# ------------------------------------------------------------------------------------------
# explicit vs implicit


def test_slow_explicit_compression_matches_implicit_static_solve(repo_root):
    """A slow explicit compression of the EW test section (meshes/ew_small, real wall stiffness at
    ω = 12 %, red = 1) to 1 % radial strain — u = ε(t)·(0, y − y_c) on its outer boundary, ε a
    smooth step over one lowest period, mass damping at the critical value of the lowest mode,
    held for half a period, elements below 3 × the critical increment mass-scaled — gives the same
    plate-like reaction (force on the upper half of the boundary, i.e. σ_R · width) as the SVK
    static solve with Newton, within 2 % (the tolerance asked of the quasi-static solve). Measured: a few 1e-4."""
    from dolfdens.homogenization import outline_facets
    from dolfdens.meshing.load import load_tissue_mesh
    from dolfdens.model.tissue import tissue_stiffness, wall_density

    stem = repo_root / "meshes" / "ew_small"
    if not (repo_root / "meshes" / "ew_small.xdmf").is_file():
        pytest.skip("meshes/ew_small is not there (meshes/regenerate.py makes it)")
    tissue = load_tissue_mesh(stem, MPI.COMM_SELF)
    k = tissue_stiffness(tissue, 0.12, 1.0)
    V = _compat.vector_function_space(tissue.mesh)
    dofs = boundary_dofs(V, outline_facets(tissue))
    x = V.tabulate_dof_coordinates()[:, :2]
    y_c = tissue.bounding_box[:, 1].mean()
    target = np.where(dofs % 2 == 1, -0.01 * (x[dofs // 2, 1] - y_c), 0.0)
    upper = x[dofs // 2, 1] > y_c

    def motions(amplitude):
        return [PrescribedMotion("upper", dofs[upper], lambda t: target[upper] * amplitude(t)),
                PrescribedMotion("lower", dofs[~upper], lambda t: target[~upper] * amplitude(t))]

    static = implicit.QuasiStaticSolver(V, k, motions(lambda t: t))
    static.solve(n_steps=2)
    reference = implicit.reaction_sums(static.reaction(), static.motions)

    body = Body(V, k, wall_density() * 1e12)  # the study's fixed mass-scaling factor
    probe = ExplicitSolver(body, motions(lambda t: 0.0), settings=ExplicitSettings(estimate="element"))
    omega = implicit.lowest_angular_frequency(implicit.LinearStaticSolver(V, k, static.motions), probe.mass.vector)
    period = 2 * np.pi / omega
    ramp = 1.0 * period
    settings = ExplicitSettings(mass_damping=2.0 * omega, target_time_increment=3.0 * probe.dt)
    explicit = ExplicitSolver(body, motions(lambda t: amplitudes.smooth_step(t, 0.0, ramp)), settings=settings)
    start = time.perf_counter()
    record = explicit.run(t_end=ramp + 0.5 * period, output_every=500)[-1]
    wall = time.perf_counter() - start
    assert record.kinetic < 1e-3 * record.internal  # quasi-static
    for name in ("upper", "lower"):
        assert record.reactions[name][1] == pytest.approx(reference[name][1], rel=0.02)
    print(f"explicit {explicit.step} steps in {wall:.1f} s (lowest period {period:.4g} s, Δt {explicit.dt:.3g} s, "
          f"added mass {100 * explicit.mass.added_fraction:.1f} %): upper reaction {record.reactions['upper'][1]:.6g} µN "
          f"vs implicit {reference['upper'][1]:.6g} µN")


# ------------------------------------------------------------------------------------------
# MPI


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("method", ["direct", "cg"])
def test_newton_on_several_ranks_matches_one_rank(method):
    """SVK compression of a ring (rotated orthotropic wall, 15 % radial, 3 load steps) on all ranks and
    on each rank alone: the same strain energy and the same reaction on the upper half of the
    boundary within 1e-8 relative (partitioned mesh, ghosted vectors, parallel LU or CG + GAMG)."""
    C = rotate_plane_strain(orthotropic_wall_stiffness(), 0.6)
    results = []
    for comm in (MPI.COMM_WORLD, MPI.COMM_SELF):
        mesh, _, facet_tags = gmsh_mesh(comm, ring_geometry(10.0, 7.0), 1.0)
        V = _compat.vector_function_space(mesh)
        k = materials.stiffness_function(mesh, C)
        dofs = boundary_dofs(V, _compat.tag_indices(facet_tags, 1))
        x = V.tabulate_dof_coordinates()[:, :2]
        upper = x[dofs // 2, 1] > 0.0
        H = np.array([[0.03, 0.0], [0.0, -0.15]])
        values = (x @ H.T).ravel()
        motions = [PrescribedMotion("upper", dofs[upper], lambda t, d=dofs[upper]: t * values[d]),
                   PrescribedMotion("lower", dofs[~upper], lambda t, d=dofs[~upper]: t * values[d])]
        settings = implicit.NewtonSettings(linear=implicit.LinearSolverSettings(method=method))
        solver = implicit.QuasiStaticSolver(V, k, motions, settings=settings)
        solver.solve(n_steps=3)
        model = materials.MaterialModel()
        energy = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(
            materials.strain_energy_density(solver.u, k, model) * materials.measure(mesh, model))), op=MPI.SUM)
        results.append((energy, implicit.reaction_sums(solver.reaction(), motions)["upper"]))
    (energy_p, reaction_p), (energy_s, reaction_s) = results
    assert energy_p == pytest.approx(energy_s, rel=1e-8)
    assert reaction_p == pytest.approx(reaction_s, rel=1e-8, abs=1e-8 * np.abs(reaction_s).max())
