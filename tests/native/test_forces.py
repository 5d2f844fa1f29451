"""The compiled internal force (dolfdens.native.forces) against two independent references:
the assembled UFL form of materials.py (dolfinx + FFCx, its own geometry and quadrature code) and,
for the linear law, the numpy element stiffness of dolfdens.solvers.stable (f = −K_e u_e)."""
from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx
from dolfdens import _compat
from dolfdens.micromechanics import rotate_plane_strain
from dolfdens.model import materials
from dolfdens.native import forces as native_forces
from dolfdens.solvers import stable
from dolfdens.solvers.explicit import ExplicitSettings, ExplicitSolver
from dolfdens.solvers.problem import Body

from tests.mechanics_util import RHO_TEST, curved_square, orthotropic_wall_stiffness, rectangle

#: Round-off of two summation orders over ~10² terms of mixed sign, relative to the largest force.
RTOL = 1e-10


def body_with_rotated_walls(mesh, kind="svk", degree=2, seed=0, barrier=True, barrier_rule="nodal"):
    """A different wall orientation in every cell: a mix-up of cells or of C's rows shows. The angle
    is a function of the cell's midpoint, so every partition of the mesh gets the same material."""
    n_cells = mesh.topology.index_map(2).size_local + mesh.topology.index_map(2).num_ghosts
    midpoints = dolfinx.mesh.compute_midpoints(mesh, 2, np.arange(n_cells, dtype=np.int32))
    angles = np.mod(np.sin(7.3 * midpoints[:, 0] + 3.1 * midpoints[:, 1] + seed) * 1e3, np.pi)
    stiffness = materials.stiffness_function(mesh, rotate_plane_strain(orthotropic_wall_stiffness(), angles))
    model = materials.MaterialModel(kind, quadrature_degree=degree, barrier_j0=0.7 if barrier else None,
                                    barrier_rule=barrier_rule)
    return Body(_compat.vector_function_space(mesh), stiffness, RHO_TEST * 1e12, model)


def large_deformation(V, seed=0):
    """Rotation by 50°, stretch 1.3 / 0.75 with shear, and a wiggle of a tenth of the size (µm)."""
    x = V.tabulate_dof_coordinates()[:, :2]
    angle = np.deg2rad(50.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    y = x @ (rotation @ np.array([[1.3, 0.2], [0.0, 0.75]])).T + 0.4 * np.sin(x[:, ::-1] * 1.3 + seed)
    return (y - x).ravel()


def internal_force(body, u, kernel):
    solver = ExplicitSolver(body, settings=ExplicitSettings(time_increment=1e-9, force_kernel=kernel,
                                                            reestimate_interval=None))
    assert (solver.force_kernel == "native") == (kernel == "native")
    solver.u.x.array[:] = u
    solver.assemble_forces()
    return solver.force.x.array.copy(), solver


@pytest.mark.parametrize("kind", ["hencky", "svk", "linear"])
@pytest.mark.parametrize("degree", [1, 2, 4])
def test_kernel_matches_the_ufl_form_on_curved_elements(kind, degree):
    """Curved 6-node triangles (gmsh, P2 geometry), a rotated orthotropic C per cell, a large
    deformation: the force vector equals dolfinx's assembly of ∫ P : ∇w dX to round-off."""
    mesh = curved_square(MPI.COMM_SELF)
    body = body_with_rotated_walls(mesh, kind, degree)
    u = large_deformation(body.V)
    reference, _ = internal_force(body, u, "ufl")
    native, _ = internal_force(body, u, "native")
    assert np.abs(reference).max() > 1.0
    np.testing.assert_allclose(native, reference, rtol=0, atol=RTOL * np.abs(reference).max())


@pytest.mark.parametrize("rule", ["nodal", 4])
def test_barrier_kernel_on_watched_cells_matches_the_ufl_form(rule):
    """A squash to J = 0.53 of the left half with the barrier watched there: the SVK kernel plus the
    barrier kernel (on the nodal rule, FFCx's custom rule in the form, or on degree 4; watched cells
    only) equal the whole UFL form (which carries both)."""
    mesh = rectangle(MPI.COMM_SELF, 6.0, 3.0, 6, 3, "crossed")
    body = body_with_rotated_walls(mesh, barrier_rule=rule)
    x = body.V.tabulate_dof_coordinates()[:, :2]
    # stretch 0.55 along x left of x = 3 (a grid line), and a shear everywhere: F = [[0.55, 0.2], [0.1, 1]]
    # on the left (J = 0.53), [[1, 0.2], [0.1, 1]] on the right (J = 0.98)
    u = np.column_stack([-0.45 * np.minimum(x[:, 0], 3.0) + 0.2 * x[:, 1], 0.1 * x[:, 0]]).ravel()
    forces = {}
    for kernel in ("ufl", "native"):
        solver = ExplicitSolver(body, settings=ExplicitSettings(time_increment=1e-9, force_kernel=kernel,
                                                                reestimate_interval=None))
        solver.u.x.array[:] = u
        J_min = solver.probe.jacobians().min(axis=1)
        assert J_min.min() < 0.6 and (J_min > 0.95).any()
        solver.forces.watch_barrier(J_min)
        assert 0 < solver.forces.watched.sum() < solver.n_cells
        assert getattr(solver.forces, "has_compiled_barrier", False) == (kernel == "native")
        solver.assemble_forces()
        forces[kernel] = solver.force.x.array.copy()
    # the barrier matters here: without it the force differs by far more than the tolerance
    no_barrier, _ = internal_force(body_with_rotated_walls(mesh, barrier=False), u, "native")
    scale = np.abs(forces["ufl"]).max()
    assert np.abs(no_barrier - forces["ufl"]).max() > 0.1 * scale
    np.testing.assert_allclose(forces["native"], forces["ufl"], rtol=0, atol=RTOL * scale)


def test_barrier_rows_kept_from_the_last_build_give_the_force_of_a_fresh_build():
    """The compiled barrier is built again whenever the watched cells change, from the rows of the
    last build where it has them: watching a first set and then an overlapping second set gives
    bit for bit the force of watching the second set from the start (a row taken from the wrong
    cell would put another cell's geometry and κ under the barrier)."""
    mesh = rectangle(MPI.COMM_SELF, 6.0, 3.0, 6, 3, "crossed")
    body = body_with_rotated_walls(mesh)
    x = body.V.tabulate_dof_coordinates()[:, :2]
    u = np.column_stack([-0.45 * x[:, 0] + 0.2 * x[:, 1], 0.1 * x[:, 0]]).ravel()  # J = 0.53 everywhere
    forces = []
    for sets in (((0.0, 0.5), (0.25, 1.0)), ((0.25, 1.0),)):
        solver = ExplicitSolver(body, settings=ExplicitSettings(time_increment=1e-9, force_kernel="native",
                                                                reestimate_interval=None))
        n = solver.n_cells
        for first, last in sets:
            watched = np.zeros(n, dtype=bool)
            watched[int(first * n):int(last * n)] = True
            solver.forces.set_watched(watched)
        solver.u.x.array[:] = u
        solver.assemble_forces()
        forces.append(solver.force.x.array.copy())
    assert np.abs(forces[1]).max() > 0
    assert np.array_equal(forces[0], forces[1])


@pytest.mark.parametrize("n_cells", [1, 3, 4, 5, 9])
def test_linear_kernel_is_minus_the_element_stiffness_times_u(n_cells):
    """Cells chained so that neighbours share a node within a batch of the kernel, counts that do and
    do not fill whole batches: f equals −Σ_e K_e u_e with K_e from the numpy element stiffness.
    (An algebraic check of gather, integration and scatter: each cell has its own node positions.)"""
    rng = np.random.default_rng(n_cells)
    # a triangle with its mid-side nodes moved a little (a curved element), shifted and scaled per cell
    corners = np.array([[0.0, 0.0], [2.0, 0.2], [0.3, 1.7]])
    mids = 0.5 * (corners[[1, 0, 0]] + corners[[2, 2, 1]])
    positions = np.array([np.vstack([corners, mids + rng.uniform(-0.05, 0.05, (3, 2))]) * (1 + 0.1 * e) + [1.5 * e, 0.0]
                          for e in range(n_cells)])
    nodes = np.arange(6 * n_cells).reshape(n_cells, 6)
    nodes[1:, 0] = nodes[:-1, 1]  # vertex 0 of cell e is vertex 1 of cell e − 1
    n_nodes = 6 * n_cells
    stiffness = rotate_plane_strain(orthotropic_wall_stiffness(), rng.uniform(0, np.pi, n_cells))
    u = rng.standard_normal(2 * n_nodes)
    kernel = native_forces.internal_force(nodes, positions, stiffness, 2, law="linear")
    force = np.zeros_like(u)
    kernel.subtract(u, force)
    K = stable.element_stiffness(positions, stiffness, 2)
    dofs = (2 * nodes[:, :, None] + np.arange(2)).reshape(n_cells, 12)
    expected = np.zeros_like(u)
    np.add.at(expected, dofs, -np.einsum("eij,ej->ei", K, u[dofs]))
    np.testing.assert_allclose(force, expected, rtol=0, atol=RTOL * np.abs(expected).max())


def test_nan_stays_in_the_cells_that_touch_it():
    """A NaN in u shows in the force of the cells around that node and nowhere else (the padding of
    the last batch repeats the last cell but never writes)."""
    mesh = rectangle(MPI.COMM_SELF, 5.0, 1.0, 5, 1)
    body = body_with_rotated_walls(mesh)
    solver = ExplicitSolver(body, settings=ExplicitSettings(time_increment=1e-9, reestimate_interval=None))
    nodes = solver.cell_nodes[: solver.n_cells]
    last = nodes[-1]
    node = int(last[0])
    solver.u.x.array[2 * node] = np.nan
    solver.assemble_forces()
    bad_nodes = np.unique(np.nonzero(~np.isfinite(solver.force.x.array))[0] // 2)
    touching = np.unique(nodes[(nodes == node).any(axis=1)])
    assert np.array_equal(bad_nodes, touching)


def test_an_unavailable_compiler_falls_back_to_ufl_with_a_warning(monkeypatch, caplog):
    def broken():
        raise native_forces.NativeKernelUnavailable("compiling internal_force.c failed: no compiler")

    monkeypatch.setattr(native_forces, "library", broken)
    mesh = rectangle(MPI.COMM_SELF, 2.0, 1.0, 2, 1)
    body = body_with_rotated_walls(mesh)
    with caplog.at_level("WARNING"):
        solver = ExplicitSolver(body, settings=ExplicitSettings(time_increment=1e-9))
    assert solver.force_kernel == "ufl"
    assert "assembled from UFL instead" in caplog.text
    solver.run(n_steps=3)


def test_kernel_compiles_into_the_cache_directory(tmp_path, monkeypatch):
    from dolfdens import native

    monkeypatch.setenv("DOLFDENS_CACHE_DIR", str(tmp_path / "cache"))
    module = native.load.__wrapped__(native_forces.KERNEL)
    built = list((tmp_path / "cache").glob("_dolfdens_internal_force_*"))
    assert len(built) == 1 and built[0].is_file()
    assert module.lib.native_lanes() >= 1
    assert not [p for p in (tmp_path / "cache").iterdir() if p.is_dir()]  # the scratch build is gone
    stamp = built[0].stat().st_mtime_ns
    again = native.load.__wrapped__(native_forces.KERNEL)  # loaded, not rebuilt
    assert again.lib.native_lanes() == module.lib.native_lanes()
    assert built[0].stat().st_mtime_ns == stamp


def test_compiled_update_gives_the_numpy_bits():
    """The C central-difference update against the numpy form of the stepper, bit for bit."""
    from dolfdens.native.update import CompiledUpdate

    rng = np.random.default_rng(5)
    n = 1001
    f, inverse_mass, v, u = rng.standard_normal(n), rng.uniform(0.5, 2.0, n), rng.standard_normal(n), rng.standard_normal(n)
    h, dt = 0.37e-5, 0.71e-5
    expected_mid = f * inverse_mass * h + v
    expected_v = (-v + expected_mid) + expected_mid
    expected_u = u + expected_v * dt
    update = CompiledUpdate.load()
    v_mid = np.empty(n)
    update.velocity(f, inverse_mass, h, v, v_mid)
    update.position(v, dt, u)
    assert np.array_equal(v_mid, expected_mid) and np.array_equal(v, expected_v) and np.array_equal(u, expected_u)
    with pytest.raises(TypeError, match="contiguous float64"):
        update.position(v[::2], dt, u[::2].copy())


def test_bad_records_are_refused():
    with pytest.raises(ValueError, match="nodes must be"):
        native_forces.InternalForce(np.zeros((2, 5)), np.zeros((2, 49)), 3, "svk")
    with pytest.raises(ValueError, match="do not match"):
        native_forces.InternalForce(np.zeros((2, 6)), np.zeros((2, 48)), 3, "svk")
    with pytest.raises(ValueError, match="degenerate"):
        native_forces.element_records(np.zeros((1, 6, 2)), np.eye(3)[None], 2)


def test_settings_refuse_an_unknown_kernel():
    from dolfdens.errors import InputError

    with pytest.raises(InputError, match="force_kernel = 'fast'"):
        ExplicitSettings(force_kernel="fast")


@pytest.mark.parametrize("mass_damping", [0.0, 20.0])
def test_bulk_viscosity_in_the_kernel_gives_the_matrix_history_and_dissipation(mass_damping):
    """The kernel's bulk viscosity (cell by cell, in the pass of the internal force) against the
    assembled matrix C_bv of ∫ η div v div w dX: the same displacements and the same dissipated
    energy after 200 steps of a body set in rough motion, to round-off."""
    mesh = curved_square(MPI.COMM_SELF)
    body = body_with_rotated_walls(mesh)
    start = np.random.default_rng(3).standard_normal(2 * len(body.V.tabulate_dof_coordinates())) * 1e-2
    runs = {}
    for kernel in ("ufl", "native"):
        settings = ExplicitSettings(bulk_viscosity=0.06, mass_damping=mass_damping, force_kernel=kernel,
                                    reestimate_interval=None, energy_balance_tolerance=None)
        solver = ExplicitSolver(body, settings=settings)
        solver.v.x.array[:] = start
        records = solver.run(n_steps=200, output_every=50)
        runs[kernel] = (solver.u.x.array.copy(), records[-1])
    u_ufl, last_ufl = runs["ufl"]
    u_native, last_native = runs["native"]
    assert last_ufl.dissipated > 0.1 * last_ufl.kinetic  # the viscosity did real work
    np.testing.assert_allclose(u_native, u_ufl, rtol=0, atol=1e-10 * np.abs(u_ufl).max())
    assert last_native.dissipated == pytest.approx(last_ufl.dissipated, rel=1e-9)
    # the bookkeeping's own O(Δt) balance error (rough motion, strong damping) is the same in both
    assert last_native.balance_error == pytest.approx(last_ufl.balance_error, rel=1e-6)


def damped_compression(comm):
    from dolfdens.solvers import amplitudes
    from dolfdens.solvers.problem import PrescribedMotion

    from tests.mechanics_util import component_dofs

    mesh = rectangle(comm, 8.0, 8.0, 4, 4, "crossed")
    body = body_with_rotated_walls(mesh)
    bottom = np.concatenate([component_dofs(body.V, k, lambda x: np.isclose(x[1], 0.0)) for k in (0, 1)])
    motions = [PrescribedMotion("bottom", bottom, lambda t: 0.0),
               PrescribedMotion("top", component_dofs(body.V, 1, lambda x: np.isclose(x[1], 8.0)),
                                lambda t: -0.8 * amplitudes.smooth_step(t, 0.0, 0.05))]
    settings = ExplicitSettings(bulk_viscosity=0.06, mass_damping=20.0, time_increment=2e-5, energy_balance_tolerance=None)
    return ExplicitSolver(body, motions, settings=settings)


@pytest.mark.mpi(min_size=2)
def test_damped_run_on_two_ranks_gives_the_serial_history_and_dissipation():
    """The kernel's damping shares on ghost dofs are summed over ranks exactly once: on 2 ranks the
    displacements (1e-10 relative) and the dissipated energy (1e-9) are those of the serial run."""
    from scipy.spatial import cKDTree

    serial, parallel = damped_compression(MPI.COMM_SELF), damped_compression(MPI.COMM_WORLD)
    assert serial.force_kernel == "native" and parallel.force_kernel == "native"
    records_serial = serial.run(n_steps=300, output_every=100)
    records_parallel = parallel.run(n_steps=300, output_every=100)
    _, match = cKDTree(serial.V.tabulate_dof_coordinates()[:, :2]).query(parallel.V.tabulate_dof_coordinates()[:, :2])
    u_serial = serial.u.x.array.reshape(-1, 2)[match]
    assert np.abs(parallel.u.x.array.reshape(-1, 2) - u_serial).max() <= 1e-10 * np.abs(u_serial).max()
    assert records_serial[-1].dissipated > 0.01 * records_serial[-1].internal
    assert records_parallel[-1].dissipated == pytest.approx(records_serial[-1].dissipated, rel=1e-9)


def test_a_run_with_the_compiled_update_is_bit_for_bit_the_numpy_run():
    """200 damped steps of a compressed body with prescribed motions: the same bits either way."""
    with_c, with_numpy = damped_compression(MPI.COMM_SELF), damped_compression(MPI.COMM_SELF)
    assert with_c.compiled_update is not None
    with_numpy.compiled_update = None
    with_c.run(n_steps=200)
    with_numpy.run(n_steps=200)
    assert np.abs(with_c.u.x.array).max() > 1e-3  # the top has moved (0.8 µm at the end of the ramp)
    assert np.array_equal(with_c.u.x.array, with_numpy.u.x.array)
    assert np.array_equal(with_c.v.x.array, with_numpy.v.x.array)
