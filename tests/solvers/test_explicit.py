"""Explicit central-difference dynamics (docs/theory.md §4): waves, energy, stability, buckling, health
checks, restart and MPI — each against an independent reference named in its docstring."""
from __future__ import annotations

import re

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx
from dolfdens import _compat
from dolfdens.errors import InputError, RunawayMotion, SimulationAborted
from dolfdens.meshing import tags
from dolfdens.micromechanics import rotate_plane_strain
from dolfdens.model import materials
from dolfdens.solvers import amplitudes
from dolfdens.solvers.explicit import ExplicitSettings, ExplicitSolver
from dolfdens.solvers.increment import round_increment
from dolfdens.solvers.problem import Body, PrescribedMotion

from tests.mechanics_util import (E_TEST, NU_TEST, RHO_TEST, component_dofs, isotropic_stiffness,
                            orthotropic_wall_stiffness, rectangle)

#: mass-scaled density used by the dynamic tests, as in the study's set-up (factor 1e12)
RHO = RHO_TEST * 1e12


def clamp(V, marker, name="clamp"):
    dofs = np.concatenate([component_dofs(V, 0, marker), component_dofs(V, 1, marker)])
    return PrescribedMotion(name, dofs, lambda t: 0.0)


def test_plane_wave_arrives_at_the_speed_of_sound():
    """A smooth compressive front in a strip on rollers (u_x = 0 on both sides: a plane wave) travels
    at c = sqrt(C22/ρ) (1-D wave equation). The half-amplitude point of the front is timed at two
    probes; tolerance 2 %."""
    width, length = 2.0, 200.0
    mesh = rectangle(MPI.COMM_SELF, width, length, 1, 100)
    V = _compat.vector_function_space(mesh)
    C = orthotropic_wall_stiffness()  # C22 = 5000 MPa along y
    body = Body(V, materials.stiffness_function(mesh, C), RHO)
    rise = 20.0 / np.sqrt(C[1, 1] / RHO)  # front 20 µm wide
    rollers = np.concatenate([component_dofs(V, 0, lambda x: np.isclose(x[0], 0.0)),
                              component_dofs(V, 0, lambda x: np.isclose(x[0], width))])
    driver = component_dofs(V, 1, lambda x: np.isclose(x[1], 0.0))
    motions = [PrescribedMotion("rollers", rollers, lambda t: 0.0),
               PrescribedMotion("driver", driver, lambda t: 0.01 * amplitudes.smooth_step(t, 0.0, rise))]
    solver = ExplicitSolver(body, motions)
    x = V.tabulate_dof_coordinates()[:, :2]
    probes = [int(np.argmin(np.linalg.norm(x - [0.0, y], axis=1))) for y in (60.0, 140.0)]
    times, values = [], []

    def record(s, _):
        times.append(s.time)
        values.append(s.u.x.array[[2 * p + 1 for p in probes]].copy())

    c = np.sqrt(C[1, 1] / RHO)
    solver.run(t_end=(150.0 + 20.0) / c + rise, output_every=1, callback=record)
    times, values = np.array(times), np.array(values) / 0.01
    arrival = [np.interp(0.5, values[:, k], times) for k in range(2)]  # u rises monotonically at a probe
    measured = (x[probes[1], 1] - x[probes[0], 1]) / (arrival[1] - arrival[0])
    assert measured == pytest.approx(c, rel=0.02)


def cantilever(nx=20, ny=2, length=40.0, height=4.0):
    mesh = rectangle(MPI.COMM_SELF, length, height, nx, ny)
    V = _compat.vector_function_space(mesh)
    body = Body(V, materials.stiffness_function(mesh, isotropic_stiffness()), RHO)
    return body, [clamp(V, lambda x: np.isclose(x[0], 0.0))]


def test_free_vibration_conserves_energy():
    """Undamped free vibration of a cantilever released with a bending velocity: KE + IE stays at its
    initial value within 0.1 % over thousands of steps (the central-difference scheme is symplectic;
    no external work, no dissipation)."""
    body, motions = cantilever()
    solver = ExplicitSolver(body, motions, settings=ExplicitSettings(energy_balance_tolerance=None))
    x = body.V.tabulate_dof_coordinates()[:, :2]
    solver.v.x.array[1::2] = 2.0 * (x[:, 0] / 40.0) ** 2  # µm/s, first-mode-like
    records = solver.run(n_steps=4000, output_every=50)
    totals = np.array([r.kinetic + r.internal for r in records])
    assert solver.step == 4000
    assert max(r.internal for r in records) > 0.5 * totals[0]  # energy really sloshes between KE and IE
    assert np.abs(totals / totals[0] - 1).max() < 1e-3


def test_mass_damping_dissipation_closes_the_balance():
    """With mass-proportional damping the energy lost by KE + IE is what the damping forces dissipated."""
    body, motions = cantilever(nx=10, ny=1)
    solver = ExplicitSolver(body, motions, settings=ExplicitSettings(mass_damping=20.0, bulk_viscosity=0.06))
    x = body.V.tabulate_dof_coordinates()[:, :2]
    solver.v.x.array[1::2] = 2.0 * (x[:, 0] / 40.0) ** 2
    records = solver.run(n_steps=3000, output_every=100)
    first, last = records[0], records[-1]
    assert last.kinetic + last.internal < 0.5 * (first.kinetic + first.internal)
    assert last.dissipated > 0
    assert abs(last.balance_error) < 0.01 * first.total_energy


@pytest.mark.parametrize("factor, stable", [(0.9, True), (1.2, False)])
def test_stability_limit_is_the_power_iteration_estimate(factor, stable):
    """Δt = 0.9 Δt_crit (global, power iteration) stays bounded; 1.2 Δt_crit blows up. Rough initial
    velocities excite the highest mode, whose amplification factor exceeds 1 beyond Δt_crit."""
    mesh = rectangle(MPI.COMM_SELF, 12.0, 6.0, 6, 3, "crossed")
    V = _compat.vector_function_space(mesh)
    C = rotate_plane_strain(orthotropic_wall_stiffness(), 0.5)
    body = Body(V, materials.stiffness_function(mesh, C), RHO, materials.MaterialModel("linear"))
    probe = ExplicitSolver(body, [clamp(V, lambda x: np.isclose(x[0], 0.0))])
    assert probe.estimate["element"] <= probe.estimate["global"] * (1 + 1e-12)
    dt = factor * probe.estimate["global"]
    solver = ExplicitSolver(body, [clamp(V, lambda x: np.isclose(x[0], 0.0))],
                            settings=ExplicitSettings(time_increment=dt, energy_balance_tolerance=None, health_interval=50))
    solver.v.x.array[:] = np.random.default_rng(0).standard_normal(solver.v.x.array.size) * 1e-3
    if stable:
        records = solver.run(n_steps=3000, output_every=500)
        energies = np.array([r.kinetic + r.internal for r in records])
        # bounded: no growth from the first outputs to the last (KE of v_n oscillates for modes near
        # the limit, so the measure itself fluctuates by a factor of a few)
        assert energies[-3:].max() < 2.0 * energies[:3].max()
    else:
        with pytest.raises(SimulationAborted, match="NaN/Inf|inverted"):
            solver.run(n_steps=3000)


def test_slender_column_buckles_at_the_euler_load():
    """A clamped–clamped plane-strain column (L/h = 30) under slow displacement loading carries
    P_cr = 4π² E' I / L² (E' = E/(1 − ν²), I = h³/12 per µm of depth) on its post-buckling plateau
    within 5 % and deflects sideways; before buckling its axial stiffness is E' h / L within 2 %.
    A geometric imperfection of 1 % of h in the first mode triggers the buckling; mass damping keeps
    the loading quasi-static."""
    length, h = 60.0, 2.0
    mesh = rectangle(MPI.COMM_SELF, h, length, 1, 30, "crossed")
    geometry = mesh.geometry.x
    geometry[:, 0] += 0.01 * h * 0.5 * (1 - np.cos(2 * np.pi * geometry[:, 1] / length))
    V = _compat.vector_function_space(mesh)
    body = Body(V, materials.stiffness_function(mesh, isotropic_stiffness()), RHO)
    E_plane = E_TEST / (1 - NU_TEST ** 2)
    P_cr = 4 * np.pi ** 2 * E_plane * h ** 3 / 12 / length ** 2
    shortening_cr = P_cr / (E_plane * h) * length
    end_time, shortening = 6.0, 2.0 * shortening_cr
    motions = [clamp(V, lambda x: np.isclose(x[1], 0.0), "bottom"),
               PrescribedMotion("top_x", component_dofs(V, 0, lambda x: np.isclose(x[1], length)), lambda t: 0.0),
               PrescribedMotion("top_y", component_dofs(V, 1, lambda x: np.isclose(x[1], length)),
                                lambda t: -shortening * amplitudes.smooth_step(t, 0.0, end_time))]
    solver = ExplicitSolver(body, motions, settings=ExplicitSettings(mass_damping=6.0))
    x = V.tabulate_dof_coordinates()[:, :2]
    middle = int(np.argmin(np.abs(x[:, 1] - length / 2) + np.abs(x[:, 0] - x[:, 0].max())))
    history = []
    solver.run(t_end=end_time, output_every=100, callback=lambda s, r: history.append(
        (shortening * amplitudes.smooth_step(r.time, 0.0, end_time), -r.reactions["top_y"][1], s.u.x.array[2 * middle])))
    d, force, deflection = np.array(history).T
    pre = (d > 0.2 * shortening_cr) & (d < 0.5 * shortening_cr)
    assert np.median(force[pre] / d[pre]) == pytest.approx(E_plane * h / length, rel=0.02)
    plateau = d >= 1.8 * shortening_cr
    assert force[plateau].mean() == pytest.approx(P_cr, rel=0.05)
    assert abs(deflection[-1]) > h / 2


def tagged_block(comm=MPI.COMM_SELF):
    mesh = rectangle(comm, 4.0, 2.0, 2, 1)
    n_cells = mesh.topology.index_map(2).size_local
    midpoints = dolfinx.mesh.compute_midpoints(mesh, 2, np.arange(n_cells, dtype=np.int32))
    values = np.where(midpoints[:, 0] < 2.0, tags.tracheid_tag(7), tags.CML_TAG)
    cell_tags = _compat.meshtags(mesh, 2, np.arange(n_cells), values)
    V = _compat.vector_function_space(mesh)
    return Body(V, materials.stiffness_function(mesh, isotropic_stiffness()), RHO, cell_tags=cell_tags)


def test_inverted_element_stops_the_run_naming_the_tracheid_and_saves_the_last_good_state(tmp_path):
    body = tagged_block()
    solver = ExplicitSolver(body, failure_dir=tmp_path / "failed")
    x = body.V.tabulate_dof_coordinates()[:, :2]
    good = solver.u.x.array.copy()
    # fold the left half (tracheid 7) through itself: x → −x there
    left = x[:, 0] < 1.9
    solver.u.x.array.reshape(-1, 2)[left, 0] = -2 * x[left, 0] + 0.5
    with pytest.raises(SimulationAborted, match=r"step 0, t = 0 s: element inverted .* in tracheid 7 at"):
        solver.check_health()
    restored = ExplicitSolver(body)
    restored.load_checkpoint(tmp_path / "failed")
    assert np.array_equal(restored.u.x.array, good)


def test_nan_stops_the_run_with_a_clear_message():
    body = tagged_block()
    solver = ExplicitSolver(body)
    solver.v.x.array[3] = np.nan
    with pytest.raises(SimulationAborted, match="NaN/Inf in the displacement or velocity near"):
        solver.check_health()


def test_nan_met_by_the_increment_refresh_stops_the_run_the_same_way():
    """A motion that blows up between health checks may reach the refresh of the increment first:
    it stops the run with the health check's message, not with an error about eigenvalues."""
    solver = compression_solver(MPI.COMM_SELF)
    solver.u.x.array[5] = np.inf
    with pytest.raises(SimulationAborted, match="NaN/Inf in the displacement or velocity near"):
        solver.refresh_time_increment()


def compression_solver(comm, dt=None, law="hencky"):
    mesh = rectangle(comm, 8.0, 8.0, 4, 4, "crossed")
    V = _compat.vector_function_space(mesh)
    C = rotate_plane_strain(orthotropic_wall_stiffness(), 0.3)
    body = Body(V, materials.stiffness_function(mesh, C), RHO, materials.MaterialModel(law))
    motions = [clamp(V, lambda x: np.isclose(x[1], 0.0), "bottom"),
               PrescribedMotion("top", component_dofs(V, 1, lambda x: np.isclose(x[1], 8.0)),
                                lambda t: -0.8 * amplitudes.smooth_step(t, 0.0, 0.05))]
    return ExplicitSolver(body, motions, settings=ExplicitSettings(time_increment=dt))


def test_restart_continues_bit_for_bit(tmp_path):
    straight = compression_solver(MPI.COMM_SELF)
    straight.run(n_steps=400, output_every=100)
    halves = compression_solver(MPI.COMM_SELF)
    halves.run(n_steps=200, output_every=100)
    halves.save_checkpoint(tmp_path / "ck")
    resumed = compression_solver(MPI.COMM_SELF)
    resumed.load_checkpoint(tmp_path / "ck")
    records = resumed.run(n_steps=200, output_every=100)
    assert resumed.step == straight.step == 400
    assert np.array_equal(resumed.u.x.array, straight.u.x.array)
    assert np.array_equal(resumed.v.x.array, straight.v.x.array)
    final = straight.energy()
    assert records[-1].motion_work == pytest.approx(straight.energy().motion_work, rel=1e-12)
    assert final.internal > 0


def test_a_checkpoint_of_another_law_is_refused_by_name(tmp_path):
    """A state written with the SVK law cannot continue under the Hencky law (or the reverse)."""
    svk = compression_solver(MPI.COMM_SELF, law="svk")
    svk.run(n_steps=20)
    svk.save_checkpoint(tmp_path / "ck")
    hencky = compression_solver(MPI.COMM_SELF)
    with pytest.raises(InputError, match="written with the wall law 'svk'; this run uses 'hencky'"):
        hencky.load_checkpoint(tmp_path / "ck")


def test_last_good_state_continues_exactly_when_a_refresh_falls_on_it():
    """The last good state (saved by the health check, what a failed run leaves behind) taken at a
    step where the increment is also due to be refreshed (and it changes there) continues bit for
    bit as the run itself did: the refresh belongs to the next step, not to the saved one."""
    straight = compression_solver(MPI.COMM_SELF)
    straight.run(n_steps=100)
    for _ in range(20):  # the first refresh that changes the increment
        if straight.increment.next_refresh <= straight.step:
            straight.run(n_steps=1)  # the refresh due now
        straight.run(n_steps=straight.increment.next_refresh - straight.step)
        good = straight.last_good_state
        assert good["step"] == straight.step == straight.increment.next_refresh
        dt_before = straight.dt
        straight.run(n_steps=50)
        if straight.dt != dt_before:
            break
    assert straight.dt != dt_before  # a refresh did change the increment right after the saved step
    resumed = compression_solver(MPI.COMM_SELF)
    resumed.load_state(good)
    resumed.run(n_steps=50)
    assert resumed.step == straight.step == good["step"] + 50
    assert np.array_equal(resumed.u.x.array, straight.u.x.array)
    assert np.array_equal(resumed.v.x.array, straight.v.x.array)


@pytest.mark.mpi(min_size=2)
def test_two_ranks_give_the_serial_displacement_history():
    """Same problem on all ranks and on each rank alone: displacements agree to 1e-10 relative.

    Both choose their increment and refresh it on the deformed mesh (every 200 steps here): the
    estimate is rounded to 3 digits, so it is the same on any partition, and so is the history."""
    comm = MPI.COMM_WORLD
    serial = compression_solver(MPI.COMM_SELF)
    parallel = compression_solver(comm)
    assert parallel.dt == serial.dt
    from scipy.spatial import cKDTree

    x_par = parallel.V.tabulate_dof_coordinates()[:, :2]
    x_ser = serial.V.tabulate_dof_coordinates()[:, :2]
    distance, match = cKDTree(x_ser).query(x_par)
    assert distance.max() < 1e-12
    scale = 0.0
    for _ in range(3):
        parallel.run(n_steps=150)
        serial.run(n_steps=150)
        u_par = parallel.u.x.array.reshape(-1, 2)
        u_ser = serial.u.x.array.reshape(-1, 2)[match]
        scale = max(scale, np.abs(u_ser).max())
        assert np.abs(u_par - u_ser).max() <= 1e-10 * scale
        assert parallel.dt == serial.dt
    assert scale > 0.1


@pytest.mark.mpi(min_size=2)
def test_restart_on_two_ranks_is_bit_for_bit(tmp_path_factory):
    comm = MPI.COMM_WORLD
    directory = comm.bcast(str(tmp_path_factory.mktemp("ck")) if comm.rank == 0 else None, root=0)
    straight = compression_solver(comm)
    straight.run(n_steps=200)
    first = compression_solver(comm)
    first.run(n_steps=100)
    first.save_checkpoint(directory)
    resumed = compression_solver(comm)
    resumed.load_checkpoint(directory)
    resumed.run(n_steps=100)
    assert np.array_equal(resumed.u.x.array, straight.u.x.array)


@pytest.mark.mpi(min_size=2)
def test_a_checkpoint_with_barrier_cells_on_one_rank_resumes_on_two(tmp_path_factory):
    """The barrier's watched cells of a checkpoint on rank 0 only (a state where one rank's cells
    came near inversion): the resume rebuilds the forms on every rank together and continues with
    the history of the run that was not interrupted (found resuming the LW demo, whose rank 0 alone
    compiled, and rank 1's next collective was paired with the compiler's)."""
    comm = MPI.COMM_WORLD
    directory = comm.bcast(str(tmp_path_factory.mktemp("ckw")) if comm.rank == 0 else None, root=0)
    first = compression_solver(comm)
    first.run(n_steps=50)
    watched = np.zeros(first.n_cells, dtype=bool)
    if comm.rank == 0:
        watched[:3] = True
    first.forces.set_watched(watched)
    first.save_checkpoint(directory)
    straight = compression_solver(comm)
    straight.run(n_steps=50)
    straight.forces.set_watched(watched)
    straight.run(n_steps=50)
    resumed = compression_solver(comm)
    resumed.load_checkpoint(directory)
    assert np.array_equal(resumed.forces.watched, watched)
    resumed.run(n_steps=50)
    assert np.array_equal(resumed.u.x.array, straight.u.x.array)


class _PushNode:
    """A force hook pushing one dof with a ramped force (µN)."""

    name = "push"

    def __init__(self, dof: int, force):
        self.dof, self.force = np.array([dof]), force

    def compute(self, state):
        return self.dof, np.array([self.force(state.time)])

    def stored_energy(self):
        return 0.0

    def omega2_bound(self, mass, omega2_material):
        return 0.0

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass

    def report(self):
        return {}


@pytest.mark.parametrize("barrier, force, holds", [(None, 3e4, False), (4, 3e5, False), ("nodal", 3e5, True)],
                         ids=["Hencky alone", "barrier on 6 points", "barrier on the nodes"])
def test_the_barrier_keeps_a_pushed_mid_side_node_from_inverting_its_element(barrier, force, holds):
    """Two triangles with every node held but the mid-side node of their shared diagonal, pushed
    by a force ramped at ``force`` per second (E·µm/s) up to t = 1 s: with the Hencky law alone
    the node goes through at 3e4 and the element next to it inverts (at its nodes, while its three
    quadrature points still see J ≈ 0.4); the barrier on the 6-point rule of degree 4 holds that
    push (the barrier's earlier rule) but not a push ten times as fast (det F turns negative at a
    node, between its points, at about 3.5e4); on the nodal rule, which sees det F at every node,
    it holds the fast push to 6e4."""
    mesh = rectangle(MPI.COMM_SELF, 1.0, 1.0, 1, 1)
    V = _compat.vector_function_space(mesh)
    x = V.tabulate_dof_coordinates()[:, :2]
    stiffness = materials.stiffness_function(mesh, materials.isotropic_plane_strain(1e4, 0.3))
    model = materials.MaterialModel("hencky", barrier_j0=None if barrier is None else "default",
                                    barrier_rule=barrier or "nodal")
    inside = np.nonzero(((x > 1e-9) & (x < 1 - 1e-9)).all(axis=1))[0]
    assert len(inside) == 1
    held = np.setdiff1d(np.arange(len(x)), inside)
    motions = [PrescribedMotion("held", np.concatenate([2 * held, 2 * held + 1]), lambda t: 0.0)]
    push = _PushNode(2 * int(inside[0]), lambda t: -force * min(t, 1.0))
    solver = ExplicitSolver(Body(V, stiffness, RHO_TEST * 1e12, model), motions, [push],
                            ExplicitSettings(mass_damping=200.0, energy_balance_tolerance=None))
    t_end = 1.5 if force < 1e5 else 0.2  # 3e4 and 6e4 E·µm at the end
    if holds:
        solver.run(t_end=t_end)
        assert solver.probe.jacobians().min() > 0.0
    else:
        with pytest.raises(SimulationAborted, match="element inverted"):
            solver.run(t_end=t_end)


def _two_free_triangles():
    """The unit square in two Hencky triangles (E = 1e4, ν = 0.3), nothing held: the solver and the
    index of the one node inside the square (the mid-side node of the diagonal)."""
    mesh = rectangle(MPI.COMM_SELF, 1.0, 1.0, 1, 1)
    V = _compat.vector_function_space(mesh)
    x = V.tabulate_dof_coordinates()[:, :2]
    stiffness = materials.stiffness_function(mesh, materials.isotropic_plane_strain(1e4, 0.3))
    solver = ExplicitSolver(Body(V, stiffness, RHO_TEST * 1e12, materials.MaterialModel("hencky")),
                            settings=ExplicitSettings(energy_balance_tolerance=None))
    return solver, np.nonzero(((x > 1e-9) & (x < 1 - 1e-9)).all(axis=1))[0]


def test_a_refresh_of_the_increment_on_an_inverted_element_aborts_naming_it():
    """The increment's refresh evaluates every drifted cell's tangent, whose barrier term holds
    ln J: on an element inverted since the last health check it must stop the run as the health
    check does ("element inverted", with the place), not fail in the eigenvalues of a NaN tangent."""
    solver, inside = _two_free_triangles()
    solver.u.x.array[2 * inside] = -0.9  # the diagonal's mid-side node pushed through its edge
    assert solver.probe.jacobians().min() < 0
    with pytest.raises(SimulationAborted, match="element inverted"):
        solver.refresh_time_increment()


def test_a_cell_collapsing_under_the_barrier_brings_the_refresh_forward():
    """Two triangles, the mid-side node of their diagonal pushed in until the cell next to it is
    under the barrier (det F < J₀ = 0.5 at a node). After a refresh, the same push 2 % further
    leaves the schedule as it is; pushed so that the cell's smallest det F falls by more than 5 %,
    the next step refreshes (the barrier's stiffness grows like 1/J², and a fall of 5 % uses half
    of the room the schedule plans for); pushed through its edge, that refresh names it."""
    solver, inside = _two_free_triangles()

    def push(depth):
        solver.u.x.array[2 * inside] = -depth
        return solver.probe.jacobians().min()

    J_start = push(0.15)
    assert 0.0 < J_start < 0.5
    solver.refresh_time_increment()
    due = solver.increment.next_refresh
    assert due > solver.step
    depth = 0.15
    while push(depth) > 0.98 * J_start:  # 2 % less det F
        depth += 0.0005
    solver._follow_collapses()
    assert solver.increment.next_refresh == due
    while push(depth) > 0.94 * J_start:  # 6 % less
        depth += 0.0005
    assert len(solver._collapsing_cells()[0]) == 1
    solver._follow_collapses()
    assert solver.increment.next_refresh == solver.step
    solver.refresh_time_increment()  # the new reference
    assert len(solver._collapsing_cells()[0]) == 0
    push(0.9)
    with pytest.raises(SimulationAborted, match="element inverted"):
        solver.refresh_time_increment()


def _overestimating(solver, factor, steps):
    """Make the solver's increment refresh return ``factor`` × its estimate at the refreshes that
    fall on ``steps``: an estimate that lags behind a stiffening cell, as in a crushed section."""
    refresh = solver.increment.refresh

    def lagging(step, J_min):
        dt = refresh(step, J_min)
        return dt * factor if step in steps else dt
    solver.increment.refresh = lagging
    return solver


def test_the_increment_falls_at_once_and_grows_back_by_at_most_two_percent_a_step():
    """An estimate that dips to half for one refresh (as the barrier's at the low point of a
    ringing cell) is taken at once; refreshed at every step after it, the increment climbs back
    by ``GROWTH`` a step, not in one jump, and reaches the estimate again."""
    solver = compression_solver(MPI.COMM_SELF)
    # about the growth limit only: the refreshes keep the global solve's ratio (60 of them within
    # 200 steps would otherwise fall back to the element estimate after 20, IncrementControl)
    solver.increment.GLOBAL_EVERY = 10**6
    solver.run(n_steps=50)
    full = solver.refresh_time_increment()
    solver.advance()
    _overestimating(solver, 0.5, [solver.step])
    dips = [solver.refresh_time_increment()]
    assert dips[0] == pytest.approx(0.5 * full, rel=0.02)
    for _ in range(60):
        solver.advance()
        dips.append(solver.refresh_time_increment())
    growth = np.array(dips[1:]) / np.array(dips[:-1])
    assert growth.max() <= ExplicitSolver.GROWTH * (1 + 5e-3)  # the rounding to three digits
    assert 30 <= int(np.argmax(np.array(dips) >= 0.99 * dips[-1])) <= 40  # 1.02^35 = 2
    assert dips[-1] == pytest.approx(full, rel=0.02)


def test_an_increment_beyond_the_stable_one_goes_back_to_the_last_good_state_with_half_of_it():
    """An increment 2.5 × the stable one for a while (steps 300–500) blows the block's motion up; the
    run goes back to the state of its last health check, halves the increment until it is stable
    again, and ends where the run with a right increment ends: the central-difference scheme
    converges for every stable increment, so the two histories differ only by the scheme's O(Δt²)
    error, far below the blow-up (reference: the same run with no wrong increment)."""
    t_end = 0.08
    reference = compression_solver(MPI.COMM_SELF)
    reference.run(t_end=t_end, land_on_end=True)
    solver = _overestimating(compression_solver(MPI.COMM_SELF), 2.5, range(300, 500))
    solver.run(t_end=t_end, land_on_end=True)
    assert solver.retries, "the wrong increment did not blow the motion up: the test proves nothing"
    for retry in solver.retries:
        assert retry["back_to_step"] < retry["step"] and retry["back_to_step"] % 100 == 0
        assert re.search("NaN/Inf|inverted", retry["problem"])
    assert [r["cutback"] for r in solver.retries] == [0.5 ** (k + 1) for k in range(len(solver.retries))]
    assert solver.retry_count == len(solver.retries) and solver.time == pytest.approx(t_end, abs=1e-12)
    assert solver.probe.jacobians().min() > 0
    scale = np.abs(reference.u.x.array).max()
    assert np.abs(solver.u.x.array - reference.u.x.array).max() < 1e-3 * scale  # measured 2e-5
    record = solver.energy()
    assert abs(record.balance_error) < 0.05 * record.scale


def test_the_cut_increment_grows_back_after_its_hold():
    """After a retry the increment stays cut for CUTBACK_HOLD steps (at least), then each refresh
    doubles it back towards the estimate until it is the estimate again."""
    solver = _overestimating(compression_solver(MPI.COMM_SELF), 2.5, range(300, 500))
    solver.run(n_steps=600)
    assert solver.retries
    cut, hold_end = solver._cutback, solver._cutback_until
    assert cut < 1 and hold_end >= solver.retries[-1]["back_to_step"] + ExplicitSolver.CUTBACK_HOLD
    solver.run(n_steps=hold_end - solver.step - 1)
    assert solver._cutback == cut
    solver.run(n_steps=6 * ExplicitSolver.CUTBACK_HOLD)
    assert solver._cutback == 1.0
    assert solver._episode_retries == 0 and solver.retry_count == len(solver.retries)  # the episode is over
    solver.refresh_time_increment()
    assert solver.dt == round_increment(solver.settings.safety * solver.increment.estimate["critical"])


def test_the_retry_budget_is_per_episode_of_trouble():
    """With retries = 1, two overestimated stretches far apart each cost one retry: the budget
    counts the returns until the increment is back at its estimate, not over the whole run (a long
    densification recovers from a retry every few thousand steps)."""
    first, second = range(300, 500), range(4300, 4500)
    solver = _overestimating(compression_solver(MPI.COMM_SELF), 1.6, [*first, *second])
    solver.settings.retries = 1
    solver.run(n_steps=6000)
    assert [r["cutback"] for r in solver.retries] == [0.5, 0.5]
    assert first.start <= solver.retries[0]["step"] < second.start <= solver.retries[1]["step"]
    assert solver.retry_count == 2 and solver.step == 6000


@pytest.mark.parametrize("retries, why", [(0, r"element inverted|NaN/Inf"),
                                          (2, r"gone back with a cut increment 2 times before the increment was back at its estimate, "
                                              r"all that `retries` allows"),
                                          (20, r"already cut to 0.0625 × the estimate")])
def test_a_run_that_cannot_be_saved_by_retries_aborts_saying_why(retries, why, tmp_path):
    """A wrong increment at every refresh (20 × the stable one) cannot be cured by halving it four
    times: the run aborts after its retries or at the smallest cut, with the last good state saved."""
    solver = compression_solver(MPI.COMM_SELF)
    solver.settings.retries = retries
    solver.failure_dir = tmp_path / "failed"
    _overestimating(solver, 20.0, range(10 ** 6))
    with pytest.raises(SimulationAborted, match=why):
        solver.run(n_steps=5000)
    assert len(solver.retries) == min(retries, 4)
    assert (tmp_path / "failed" / "state.json").is_file()


class _SeededTrouble(_PushNode):
    """A hook whose trouble is seeded before a health check and shows after it, as a wall node
    flung by a contact shortly before a check turns its element inside out shortly after: stepping
    through the times ``seed`` (s) with an increment above ``threshold`` (s) dooms the run (a flag
    in the hook's state, saved with every good state as a node's momentum is), and a doomed run
    meets a runaway motion from ``t_fail`` (s) on."""

    def __init__(self, seed, threshold, t_fail):
        super().__init__(0, lambda t: 0.0)
        self.seed, self.threshold, self.t_fail = seed, threshold, t_fail
        self.doomed = np.zeros(1)

    def compute(self, state):
        if self.seed[0] <= state.time < self.seed[1] and state.time_increment > self.threshold:
            self.doomed[:] = 1.0
        if self.doomed[0] and state.time >= self.t_fail:
            raise RunawayMotion("a node flung before the last health check")
        return np.zeros(0, dtype=np.int64), np.zeros(0)

    def state_dict(self):
        return {"doomed": self.doomed}

    def load_state_dict(self, state):
        self.doomed[:] = state["doomed"]


def _seeded_solver(seed_steps, fail_step):
    solver = compression_solver(MPI.COMM_SELF)
    dt = solver.dt
    solver.replace_hooks([_SeededTrouble((seed_steps[0] * dt, seed_steps[1] * dt), 0.7 * dt, fail_step * dt)])
    return solver, dt


def test_a_retry_that_fails_again_goes_back_a_health_check_further():
    """Trouble seeded at steps 350–360, between the health checks of steps 300 and 400, shows at
    step 402: the state of step 400 carries it under every cut (the old rule went back to it four
    times and aborted). The second retry goes back to step 300, steps through the seed with a
    quarter of the increment, and the run ends."""
    solver, dt = _seeded_solver((350, 360), 402)
    solver.run(t_end=600 * dt)
    assert [r["back_to_step"] for r in solver.retries] == [400, 300]
    assert [r["cutback"] for r in solver.retries] == [0.5, 0.25]
    assert solver.time >= 600 * dt - solver.dt and solver.hooks[0].doomed[0] == 0.0


def test_a_retry_never_goes_back_past_the_last_output():
    """With an output at step 300 and the trouble seeded before it (steps 250–260), the retries go
    back to step 400, then to the output's state (step 301, the health check after the step that
    records step 300), never further — what a run wrote of an output stays true — and the run
    aborts at the smallest cut, saying so."""
    solver, dt = _seeded_solver((250, 260), 402)
    with pytest.raises(SimulationAborted, match="already cut to 0.0625"):
        solver.run(t_end=600 * dt, output_every=300)
    back = [r["back_to_step"] for r in solver.retries]
    assert back[:2] == [400, 301] and min(back) == 301 and len(back) == 4


def test_a_fixed_increment_is_never_cut():
    """A user-given increment is the user's choice: a blow-up under it aborts at once."""
    probe = compression_solver(MPI.COMM_SELF)
    solver = compression_solver(MPI.COMM_SELF, dt=4.0 * probe.dt)
    with pytest.raises(SimulationAborted, match=r"NaN/Inf|inverted"):
        solver.run(n_steps=3000)
    assert solver.retries == []


def test_a_checkpoint_after_a_retry_resumes_bit_for_bit(tmp_path):
    """The cut increment, its hold and the number of retries are in the checkpoint: the resumed run
    goes on with the same increments as the run that made it."""
    straight = _overestimating(compression_solver(MPI.COMM_SELF), 2.5, range(300, 500))
    straight.run(n_steps=700)
    assert straight.retries and straight._cutback < 1
    straight.save_checkpoint(tmp_path / "ck")
    straight.run(n_steps=1500)
    resumed = compression_solver(MPI.COMM_SELF)
    resumed.load_checkpoint(tmp_path / "ck")
    assert (resumed.retry_count, resumed._cutback) == (len(straight.retries), straight.retries[-1]["cutback"])
    resumed.run(n_steps=1500)
    assert np.array_equal(resumed.u.x.array, straight.u.x.array)
    assert resumed.dt == straight.dt


class _CountingHook(_PushNode):
    """A hook that updates an array of its state in place every step (as contact does)."""

    def __init__(self, dof):
        super().__init__(dof, lambda t: 0.0)
        self.steps_seen = np.zeros(1)

    def compute(self, state):
        self.steps_seen += 1.0
        return super().compute(state)

    def state_dict(self):
        return {"steps_seen": self.steps_seen}

    def load_state_dict(self, state):
        self.steps_seen[:] = state["steps_seen"]


def test_the_last_good_state_does_not_follow_a_hook_that_updates_its_arrays_in_place():
    """The state saved at a health check (what a retry goes back to and an abort writes) holds
    copies of the hooks' arrays, not the arrays the hooks go on updating."""
    solver = compression_solver(MPI.COMM_SELF)
    hook = _CountingHook(0)
    solver.replace_hooks([hook])
    solver.run(n_steps=100)
    saved = solver.last_good_state["hooks"][0]["steps_seen"][0]
    for _ in range(30):
        solver.advance()  # steps without a health check
    assert hook.steps_seen[0] == saved + 30
    assert solver.last_good_state["hooks"][0]["steps_seen"][0] == saved
    solver.load_state(solver.last_good_state)
    assert hook.steps_seen[0] == saved
