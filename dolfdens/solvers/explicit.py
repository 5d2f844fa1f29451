"""Explicit central-difference dynamics on PETSc vectors (docs/mechanics.md) — the hot path of dolfdens.

Algorithm (half-step velocities, as ABAQUS/Explicit), one call of :meth:`ExplicitSolver.advance`::

    f_n       = hooks(u_n, v_{n-½}) − f_int(u_n) − α M v_{n-½} − C_bv v_{n-½}
    v_{n+½}   = v_{n-½} + Δt_n M⁻¹ f_n          (prescribed dofs: (u_D(t_{n+1}) − u_n)/Δt)
    u_{n+1}   = u_n + Δt v_{n+½}                 (prescribed dofs: exactly u_D(t_{n+1}))

with Δt_n the mean of the half-step increments around t_n. The parts live beside this module:

* the internal and damping forces — a force path of :mod:`.internal_force` (the compiled kernel,
  or dolfinx assembly of the UFL forms; the two agree to round-off);
* ``hooks`` — contact and cavity forces that add into the same force vector
  (:class:`~dolfdens.solvers.problem.ForceHook`);
* the increment — estimated at the start and refreshed on the deformed mesh every so many steps,
  with variable mass scaling (:mod:`.increment`);
* the energy bookkeeping (:mod:`.energies`) and the health checks (:mod:`.diagnostics`).

One step costs one pass of the force kernel, two ghost exchanges (reverse add, then forward) of
the force vector and a compiled update (or a handful of whole-array numpy operations) — no Python
loop over nodes. :meth:`ExplicitSolver.run` is the loop: refresh the increment when due, step,
check health every ``health_interval`` steps and at outputs, record energies at outputs.

Units: µm, s, MPa, µN, pJ, kg.
"""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Callable, Sequence

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
from dolfdens import _compat
from dolfdens.errors import InputError, RunawayMotion, SimulationAborted
from dolfdens.log import get_logger
from dolfdens.model import materials
from dolfdens.model.mass import LumpedMass, cell_areas
from dolfdens.native.loader import on_every_rank
from dolfdens.native.update import CompiledUpdate
from dolfdens.solvers import checkpoint, diagnostics, stable
from dolfdens.solvers.energies import EnergyAccounts, EnergyRecord
from dolfdens.solvers.increment import IncrementControl, ScaledMass, initial_density, round_increment, start_vector
from dolfdens.solvers.internal_force import damping, wall_forces
from dolfdens.solvers.problem import Body, ForceHook, PrescribedMotion, StepState

logger = get_logger("explicit")

__all__ = ["ExplicitSettings", "ExplicitSolver", "StopRequested"]


@dataclasses.dataclass
class ExplicitSettings:
    """Numerical settings of the explicit stepper.

    Attributes
    ----------
    time_increment
        Fixed Δt (s); ``None`` takes ``safety`` times the estimated critical increment.
    safety
        Factor on the critical increment when ``time_increment`` is None.
    estimate
        ``"global"`` (power iteration, sharper) or ``"element"`` (element by element, cheaper, safer).
    mass_scaling_factor
        Fixed mass-scaling factor on the whole model (≥ 1; the study uses 1e12).
    target_time_increment
        Scale, in addition, only the elements whose stable increment is below this (s).
    mass_damping
        α of mass-proportional damping, f = −α M v (1/s).
    bulk_viscosity
        b₁ of a linear bulk-viscosity-like damping (ABAQUS's default is 0.06); 0 switches it off.
    health_interval
        Steps between health checks (NaN/Inf, inverted elements).
    min_jacobian
        An element with det F ≤ this at a quadrature point or node aborts the run.
    warn_jacobian
        det F below this is reported once as near-inverted.
    energy_balance_tolerance
        Abort when |balance error| exceeds this fraction of the largest energy (None: never).
    energy_floor
        Energies below this (pJ) are too small to judge the balance.
    reestimate_interval
        Every so many steps the increment is re-estimated on the deformed mesh
        (:meth:`ExplicitSolver.refresh_time_increment`: element by element for distorted cells,
        scaled by the initial ratio of the global to the element estimate; with a target
        increment, variable mass scaling); compacted elements are stiffer and need a smaller
        increment. ``None`` keeps the increment fixed (also when ``time_increment`` is given).
    energy_check_after
        The balance is not judged in the first steps, where the start-up of prescribed motions
        leaves an O(Δt) error on energies that are still tiny; it is judged against the largest
        energy seen so far.
    force_kernel
        How the internal force is evaluated each step: ``"native"`` (default; the compiled
        total-Lagrangian kernel of :mod:`dolfdens.native.forces`, falling back to ``"ufl"``
        with a warning if it cannot be compiled) or ``"ufl"`` (dolfinx assembly of the UFL form).
    retries
        How many times in one episode of trouble — from a first cut of the increment until it is
        back at the full estimate — an inverted element or a non-finite motion sends the stepper
        back to the last good state with half the increment (:meth:`ExplicitSolver.check_health`)
        instead of aborting; 0 aborts at the first. Only with an estimated increment. (A lifetime
        budget would end a long densification that recovers from a retry every few thousand
        steps: the LW demo had used 4 of 20 by ε = 0.49.)
    """

    time_increment: float | None = None
    safety: float = stable.DEFAULT_SAFETY
    estimate: str = "global"
    mass_scaling_factor: float = 1.0
    target_time_increment: float | None = None
    mass_damping: float = 0.0
    bulk_viscosity: float = 0.0
    health_interval: int = 100
    min_jacobian: float = 0.0
    warn_jacobian: float = 0.05
    energy_balance_tolerance: float | None = 0.05
    energy_floor: float = 1e-12
    energy_check_after: int = 2000
    reestimate_interval: int | None = 100
    force_kernel: str = "native"
    retries: int = 20

    def __post_init__(self):
        if self.time_increment is not None and not self.time_increment > 0:
            raise InputError(f"time_increment = {self.time_increment!r} must be positive (s)")
        if not 0 < self.safety <= 1:
            raise InputError(f"safety = {self.safety!r} must lie in (0, 1]")
        if self.estimate not in ("global", "element"):
            raise InputError(f"estimate = {self.estimate!r}: use 'global' or 'element'")
        if self.mass_damping < 0 or self.bulk_viscosity < 0:
            raise InputError("mass_damping and bulk_viscosity must be ≥ 0")
        if self.health_interval < 1:
            raise InputError(f"health_interval = {self.health_interval!r} must be ≥ 1")
        if self.force_kernel not in ("native", "ufl"):
            raise InputError(f"force_kernel = {self.force_kernel!r}: use 'native' or 'ufl'")
        if self.retries < 0:
            raise InputError(f"retries = {self.retries!r} must be ≥ 0")



class ExplicitSolver:
    """Central-difference stepper for a :class:`~dolfdens.solvers.problem.Body` with prescribed
    motions and force hooks.

    Parameters
    ----------
    body
        Displacement space, stiffness field, density and material model.
    motions
        Prescribed displacements (Dirichlet conditions on node sets).
    hooks
        Force contributions added into the same force vector (contact, cavities, loads).
    settings
        Numerical settings.
    failure_dir
        Where the last good state is saved when a health check fails (None: not saved).
    """

    def __init__(self, body: Body, motions: Sequence[PrescribedMotion] = (), hooks: Sequence[ForceHook] = (),
                 settings: ExplicitSettings | None = None, failure_dir: str | pathlib.Path | None = None):
        self.body = body
        self.settings = settings = settings or ExplicitSettings()
        self.motions = list(motions)
        self.hooks = list(hooks)
        self.failure_dir = pathlib.Path(failure_dir) if failure_dir is not None else None
        self.V = V = body.V
        self.mesh = body.mesh
        self.comm = self.mesh.comm
        if V.dofmap.index_map_bs != 2:
            raise InputError("the explicit solver needs a 2-D vector displacement space")
        self.n_owned = V.dofmap.index_map.size_local * 2
        self.n_local = (V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts) * 2
        self.n_cells = self.mesh.topology.index_map(self.mesh.topology.dim).size_local
        for motion in self.motions:
            if np.any(motion.dofs >= self.n_local) or np.any(motion.dofs < 0):
                raise InputError(f"prescribed motion {motion.name!r} has dofs outside the local range")

        self.u = dolfinx.fem.Function(V, name="displacement")
        self.v = dolfinx.fem.Function(V, name="velocity")  # v_{n-1/2}
        self.force = dolfinx.fem.Function(V, name="force")
        self._force_vec = _compat.petsc_vec(self.force)
        self.reference_positions = V.tabulate_dof_coordinates()[:, :2].copy()
        self.cell_nodes = _compat.dofmap_array(V)
        self.time = 0.0
        self.step = 0

        # mass (with mass scaling), damping, the force path, the increment
        areas = cell_areas(self.mesh)
        density, physical = initial_density(body.density, areas, settings.mass_scaling_factor,
                                            settings.target_time_increment, self._reference_element_omega2)
        self.scaled_mass = ScaledMass(V, density, physical, areas)
        self.damping = damping(body, settings.mass_damping, settings.bulk_viscosity, density, areas,
                               self._cell_node_positions(False))
        self.forces = wall_forces(settings.force_kernel, body, self.u, self.v, self.force, self.cell_nodes,
                                  self.reference_positions, self.damping)
        #: the compiled central-difference update (None: numpy does it, to the same bits)
        self.compiled_update = _compiled_update(self.comm) if self.forces.kernel == "native" else None
        #: smallest det F of each cell under the barrier at the last refresh (inf: not under it)
        self._collapse_reference = np.full(self.n_cells, np.inf)
        self.probe = diagnostics.DeformationProbe(
            self.u, body.model.quadrature_degree, self.n_cells, self.cell_nodes, self.reference_positions,
            body.model.barrier_rule if materials.has_barrier(body.model) else None)
        self.locator = diagnostics.CellLocator(self.cell_nodes, self.reference_positions, body.cell_tags)
        self.increment = IncrementControl(settings, self.forces, self.scaled_mass, self.damping, self.hooks,
                                          self._cell_node_positions,
                                          start_vector(self.reference_positions, self.n_owned // 2),
                                          (self.probe.gradients, self.probe.reference_det))

        self.energies = _accounts(self.motions, self.hooks)
        self._largest_energy = 0.0
        self._motion_owned = [m.dofs[m.dofs < self.n_owned] for m in self.motions]
        self._motion_owned_pos = [np.nonzero(m.dofs < self.n_owned)[0] for m in self.motions]
        self._buffers = {"a": np.empty(self.n_local), "v_mid": np.empty(self.n_local)}
        self._warned_near_inversion = False
        #: the good states of the last health checks since the last output, oldest first (at most
        #: :attr:`REWIND_DEPTH`); the newest is what a retry goes back to first
        self._good_states: list[dict] = []
        self._last_retry_back_to: int | None = None
        #: the retries of this run: where it failed, the state it went back to and the cutback
        self.retries: list[dict] = []
        self._retry_count = 0  # with those of the runs it was resumed from
        self._episode_retries = 0  # since the increment was last at its full estimate
        #: factor on the estimated increment after a retry (1: none) and the step it is held to
        self._cutback, self._cutback_until = 1.0, 0
        dt = settings.time_increment
        if dt is None:
            dt = self.increment.initial()
        self.dt = float(dt)
        self._dt_previous = self.dt  # Δt_{n-1/2}; differs from Δt_{n+1/2} after a re-estimate
        self._apply_motions(self.u.x.array, 0.0)
        self._save_good_state()

    # ---------------------------------------------------------------- what others read
    @property
    def mass(self) -> LumpedMass:
        """The lumped mass in use (after mass scaling)."""
        return self.scaled_mass.lumped

    @property
    def estimate(self) -> dict | None:
        """The last estimate of the critical increment (see :meth:`IncrementControl.estimate_critical`)."""
        return self.increment.estimate

    @property
    def force_kernel(self) -> str:
        """The force path that runs: ``"native"`` or ``"ufl"`` (after any fallback)."""
        return self.forces.kernel

    def positions(self) -> np.ndarray:
        """Current node positions X + u (local nodes, owned and ghost), µm."""
        return self.reference_positions + self.u.x.array.reshape(-1, 2)

    def _cell_node_positions(self, deformed: bool) -> np.ndarray:
        x = self.reference_positions
        if deformed:
            x = x + self.u.x.array.reshape(-1, 2)
        return x[self.cell_nodes]

    def _reference_element_omega2(self, element_mass: np.ndarray) -> np.ndarray:
        """ω² of every local cell alone on the undeformed mesh (1/s²), for the initial mass scaling."""
        from dolfdens.model import materials

        return stable.element_omega2(self._cell_node_positions(False), materials.stiffness_values(self.body.stiffness),
                                     element_mass, self.body.model.quadrature_degree)

    def replace_hooks(self, hooks: Sequence[ForceHook]) -> None:
        """Step with other force hooks from now on; their work sums start again from zero."""
        accounts = _accounts(self.motions, hooks)
        accounts.motion_work[:] = self.energies.motion_work
        accounts.dissipated, accounts.initial_energy = self.energies.dissipated, self.energies.initial_energy
        self.hooks[:] = list(hooks)
        self.energies = accounts

    # ---------------------------------------------------------------- the increment
    #: The most the increment may grow in a step (a fall is taken at once).
    GROWTH = 1.02

    def refresh_time_increment(self) -> float:
        """Cheap re-estimate of Δt on the deformed mesh (:meth:`IncrementControl.refresh`) after a
        check that the motion is still finite; the cells that carry the barrier are updated on the
        way. Returns the new Δt (s).

        The increment may grow by at most :attr:`GROWTH` a step since the last refresh (as
        hydrocodes limit the growth of their step), while it falls at once. A cell the
        inversion barrier holds can ring at the highest frequency the increment resolves, its det F
        swinging between steps, and the barrier's stiffness with it (like 1/J²): an estimate
        made where the swing is high is several times the stable increment where it is low. On
        the small LW section crushed wet and delignified, a wall cell's det F dipped to 0.31 and was
        back at 0.43 the next increment, where the estimate doubled; seven increments later, still at
        that estimate, it fell to 0.09 in one, the barrier flung a mid-side node at 200 times the plate's speed,
        and 13 increments later the cell turned inside out. Held down for the
        tens of steps it needs to grow back, the increment stays near the smallest of the swing's
        estimates."""
        if not self.comm.allreduce(bool(np.isfinite(self.u.x.array).all()), op=MPI.LAND):
            # the motion blew up since the last check: retry from the last good state, or abort
            if self.check_health():
                return self.refresh_time_increment()
        J = self.probe.jacobians()
        J_min = J.min(axis=1) if len(J) else np.zeros(0)
        # the tangent of an inverted element is not finite (ln J): abort here, naming it, rather
        # than in the eigenvalues of its tangent
        inverted = bool(len(J_min) and J_min.min() <= self.settings.min_jacobian)
        if self.comm.allreduce(inverted, op=MPI.LOR) and self.check_health():
            return self.refresh_time_increment()
        self.forces.watch_barrier(J_min)
        held = self.step - self.increment.previous_refresh_step  # steps the increment in use was held
        if self._cutback < 1.0 and self.step >= self._cutback_until:
            self._cutback = min(1.0, 2.0 * self._cutback)
            self._cutback_until = self.step + self.CUTBACK_HOLD
            if self._cutback == 1.0:  # the trouble is over: the next one has the whole budget
                self._episode_retries = 0
        dt = self.increment.refresh(self.step, J_min)
        if self._cutback < 1.0:
            dt = round_increment(self._cutback * dt)
        if held > 0 and dt > self.dt:
            dt = min(dt, round_increment(self.dt * self.GROWTH ** held))
        self.dt = dt
        # the cells under the barrier and their smallest det F now (the others: inf)
        if materials.has_barrier(self.body.model):
            self._collapse_reference = np.where(J_min < self.body.model.barrier_j0, J_min, np.inf)
        return self.dt

    #: A cell under the barrier whose smallest det F has fallen below this fraction of its value at
    #: the last refresh brings the next refresh forward to the next step (:meth:`_follow_collapses`).
    COLLAPSE_REFRESH = 0.95

    def _follow_collapses(self) -> None:
        """Bring the next refresh forward to the next step when a cell the barrier holds collapses
        (:meth:`_collapsing_cells`). Collective.

        Evaluating only the collapsing cells' tangents and lowering the increment from them, without
        the full refresh, was tried (docs/mechanics.md, "Stable increment"): it is several times
        cheaper in a densified section, but on the small LW section crushed dry and delignified it
        needed five times the retries, the full refresh also catching the cells that stiffen around a
        collapsing one."""
        cells, _ = self._collapsing_cells()
        if self.comm.allreduce(bool(len(cells)), op=MPI.LOR):
            self.increment.next_refresh = self.step

    def _collapsing_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """This rank's cells under the barrier whose smallest det F has fallen below
        :attr:`COLLAPSE_REFRESH` × its value at the last refresh, and that det F now.

        The barrier's stiffness grows like 1/J²: a fall of J by 5 % raises the cell's λ_max by about
        11 %, half the room between the increment in use and the stable one, which is what the
        schedule plans for; a crushed corner can use it within a few increments, faster than its
        growth since the last refresh foretold (in the LW demo a CML element's stable increment fell
        to 0.54 × the one in use between two refreshes, and it inverted)."""
        cells = np.nonzero(np.isfinite(self._collapse_reference))[0]
        if not len(cells):
            return cells, np.zeros(0)
        J_now = self.probe.jacobians(cells).min(axis=1)
        falling = J_now < self.COLLAPSE_REFRESH * self._collapse_reference[cells]
        return cells[falling], J_now[falling]

    def reestimate_time_increment(self) -> float:
        """A full estimate on the deformed configuration (the element estimate on the current
        geometry, the global one on the current tangent); returns the new Δt (s)."""
        self.dt = self.increment.reestimate()
        return self.dt

    # ---------------------------------------------------------------- one step
    def _apply_motions(self, u: np.ndarray, t: float) -> None:
        for motion in self.motions:
            u[motion.dofs] = motion.displacement(t)

    def assemble_forces(self, state: StepState | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """f_n into :attr:`force` (owned and ghost entries, µN); returns each hook's (dofs, values).

        ``state`` is what the hooks see (default: the current one).
        """
        if state is None:
            state = StepState(self.step, self.time, self.dt, self.u.x.array, self.v.x.array, self.reference_positions)
        f = self.force.x.array
        f[:] = 0.0
        self.forces.subtract_local()
        contributions = []
        for hook in self.hooks:
            try:
                dofs, values = hook.compute(state)
            except RunawayMotion as error:
                # contact decides runaway motion on all ranks at once, so every rank gets here
                problem = f"NaN/Inf or runaway displacement ({error}; the increment may be unstable)"
                if self._retry(problem):
                    raise _SteppedBack from None
                self._abort(problem + self._why_no_retry())
            contributions.append((dofs, values))
            if len(dofs):
                f[dofs] += values  # dofs are unique within a hook
        self._force_vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self.forces.subtract_owned(self.scaled_mass.m)
        self._force_vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        return contributions

    def advance(self, record_energy: bool = False, land_on: float | None = None) -> EnergyRecord | None:
        """One central-difference step from t_n to t_{n+1}; the energy record of step n if asked.

        ``land_on`` (s, at most one increment ahead) makes this step shorter so that it ends
        exactly there — a run's last step lands on its step time.
        """
        dt = self.dt if land_on is None else land_on - self.time
        if not 0.0 < dt <= self.dt:
            raise ValueError(f"land_on = {land_on!r} s is not within one increment after t = {self.time!r} s")
        # Δt_n for the velocity update: the mean of the half-step increments around t_n
        dt_velocity = 0.5 * (self._dt_previous + dt)
        u = self.u.x.array
        v = self.v.x.array
        m, m_inv = self.scaled_mass.m, self.scaled_mass.m_inv
        state = StepState(self.step, self.time, dt, u, v, self.reference_positions)
        contributions = self.assemble_forces(state)
        f = self.force.x.array
        buffers = self._buffers
        acceleration, v_mid = buffers["a"], buffers["v_mid"]
        v_old_prescribed = [v[m_.dofs] for m_ in self.motions]
        # v_mid = v_{n-1/2} + Δt_n/2 a;  v_{n+1/2} = 2 v_mid − v_{n-1/2}
        if self.compiled_update is not None:
            self.compiled_update.velocity(f, m_inv, 0.5 * dt_velocity, v, v_mid)
        else:
            np.multiply(f, m_inv, out=acceleration)
            np.multiply(acceleration, 0.5 * dt_velocity, out=v_mid)
            v_mid += v
            v *= -1.0
            v += v_mid
            v += v_mid
        t_next = self.time + dt if land_on is None else land_on
        u_next_prescribed = []
        for motion, v_old_m in zip(self.motions, v_old_prescribed):
            target = np.broadcast_to(np.asarray(motion.displacement(t_next), dtype=float), motion.dofs.shape)
            v[motion.dofs] = (target - u[motion.dofs]) / dt
            v_mid[motion.dofs] = 0.5 * (v_old_m + v[motion.dofs])
            u_next_prescribed.append(target)
        # power of each force at step n (local partial sums); work is its trapezoidal integral in time
        motion_power = np.zeros(len(self.motions))
        for k, (owned, v_old_m) in enumerate(zip(self._motion_owned, v_old_prescribed)):
            # v_mid − v_{n-1/2} = dt/2 · (true acceleration) on prescribed dofs too
            reaction = m[owned] * 2.0 * (v_mid[owned] - v_old_m[self._motion_owned_pos[k]]) / dt_velocity - f[owned]
            motion_power[k] = float(np.dot(reaction, v_mid[owned]))
            comp = owned % 2
            self.energies.reactions[k] = np.array([reaction[comp == 0].sum(), reaction[comp == 1].sum()])
        hook_power = np.array([float(np.dot(values, v_mid[dofs])) if len(dofs) else 0.0
                               for dofs, values in contributions])
        dissipation_power = self.forces.dissipation_power(v_mid)
        # trapezoid: the first step counts half, and a record at step n leaves out the half of
        # step n that lies after t_n
        weight = 0.5 * dt if self.step == 0 else dt_velocity
        energies = self.energies
        energies.accumulate(weight, motion_power, hook_power, dissipation_power)
        record = None
        if record_energy:
            half = 0.5 * dt
            record = self._energy_record(v_mid, energies.motion_work - half * motion_power,
                                         energies.hook_work - half * hook_power,
                                         energies.dissipated - half * dissipation_power)
        if self.compiled_update is not None:
            self.compiled_update.position(v, dt, u)
        else:
            np.multiply(v, dt, out=acceleration)  # reuse the buffer: dt · v_{n+1/2}
            u += acceleration
        for motion, target in zip(self.motions, u_next_prescribed):
            u[motion.dofs] = target
        self.time = t_next
        self.step += 1
        self._dt_previous = dt
        return record

    # ---------------------------------------------------------------- energies
    def _energy_record(self, v_mid: np.ndarray, motion_work: np.ndarray | None = None,
                       hook_work: np.ndarray | None = None, dissipated: float | None = None) -> EnergyRecord:
        owned = slice(0, self.n_owned)
        kinetic_local = 0.5 * float(np.dot(self.scaled_mass.m[owned] * v_mid[owned], v_mid[owned]))
        internal = self.comm.allreduce(self.forces.internal_energy(), op=MPI.SUM)
        return self.energies.record(self.comm, self.step, self.time, kinetic_local, internal,
                                    [h.stored_energy() for h in self.hooks], motion_work, hook_work, dissipated)

    def energy(self) -> EnergyRecord:
        """Energies at the current state without stepping (velocity taken as v_{n-½})."""
        return self._energy_record(self.v.x.array)

    # ---------------------------------------------------------------- health
    def describe_cell(self, cell: int) -> str:
        """'tracheid 12 at (x, y) µm' or 'the CML at ...' for a local cell (positions are current)."""
        return self.locator.describe(cell, self.u.x.array)

    def check_health(self, output: bool = False) -> bool:
        """Check for NaN/Inf and inverted elements (collective); True if the run went back.

        A passed check saves the state as the last good one (``output``: the state is an output's,
        which a retry must never go back past — what was written of it stays written). On a
        failure with an estimated increment the stepper goes back to a good state and halves the
        increment (:meth:`_retry`); otherwise, or when the retries are used up, the last good state
        is saved to ``failure_dir`` (if set) and :class:`SimulationAborted` is raised on every rank,
        naming step, time and place.
        """
        u, v = self.u.x.array, self.v.x.array
        problem = diagnostics.non_finite_problem(self.comm, u, v, self.locator, self.n_cells)
        if problem is None:
            J = self.probe.jacobians()
            J_min_cell = J.min(axis=1) if len(J) else np.zeros(0)
            self.forces.watch_barrier(J_min_cell)
            problem, warning = diagnostics.inversion_problem(
                self.comm, J_min_cell, self.settings.min_jacobian, self.settings.warn_jacobian, self.describe_cell,
                warn=not self._warned_near_inversion)
            if warning is not None:
                logger.warning(f"step {self.step}, t = {self.time:.6g} s: {warning}")
                self._warned_near_inversion = True
        if problem is not None:
            if self._retry(problem):
                return True
            self._abort(problem + self._why_no_retry())
        self._save_good_state(keep_older=not output)
        return False

    #: Steps (at least) that a cut increment is held after a retry; then every refresh doubles it
    #: back towards the estimate, holding each step up for as long again.
    CUTBACK_HOLD = 1000
    #: The smallest factor on the estimated increment: a failure that would need less aborts.
    SMALLEST_CUTBACK = 1.0 / 16.0
    #: Good states kept for the retries: the last health checks' since the last output.
    REWIND_DEPTH = 4

    def _retry(self, problem: str) -> bool:
        """Go back to a good state with half the increment; False if not allowed.

        An element that inverts, or a motion that blows up, while the increment is *estimated*
        may mean that the estimate fell behind a cell stiffening faster than the refreshes
        foresee (a crushed cell under the barrier can): the central-difference scheme is stable
        for every smaller increment, so the same motion is tried again from the last good state
        (at most ``health_interval`` steps back) with half of the estimated increment, held for
        :attr:`CUTBACK_HOLD` steps or four times the lost ones, then doubled back at each refresh.

        When the run fails again before it has passed a health check, the trouble began before
        the state it went back to, and that state carries it: on the small LW section crushed wet
        and delignified, a wall node that the inversion barrier had flung at 200 times the plate's
        speed 10 increments before a health check turned its element inside out 2 increments
        after it, under every cut. The retry then goes one health check further back, dropping
        the state it went back to last time, as far as :attr:`REWIND_DEPTH` checks but never past
        the last output (what was written stays written). The physics is unchanged; the retries
        are logged, counted in the checkpoints and reported. An element that the motion itself
        turns inside out inverts again at the same time under every cut, and the run aborts after
        the cuts. A fixed increment is the user's choice and is never cut.
        """
        estimated = self.settings.time_increment is None and bool(self.settings.reestimate_interval)
        cutback = 0.5 * self._cutback
        states = self._good_states
        if (not estimated or not states or states[-1]["step"] >= self.step
                or self._episode_retries >= self.settings.retries or cutback < self.SMALLEST_CUTBACK):
            return False
        if len(states) > 1 and states[-1]["step"] == self._last_retry_back_to:
            states.pop()  # the state the last retry went back to failed again: one check further
        good = states[-1]
        failed_step, failed_time = self.step, self.time
        count, episode = self._retry_count + 1, self._episode_retries + 1
        self.load_state(good, as_good_state=False)
        self._last_retry_back_to = self.step
        self._retry_count, self._episode_retries = count, episode
        self._cutback, self._cutback_until = cutback, self.step + max(self.CUTBACK_HOLD, 4 * (failed_step - self.step))
        self.increment.next_refresh = self.step  # the increment is cut at the next step
        self.retries.append({"step": failed_step, "time_s": failed_time, "problem": problem,
                             "back_to_step": self.step, "cutback": cutback})
        logger.warning(f"step {failed_step}, t = {failed_time:.6g} s: {problem}; going back to the last good "
                       f"state (step {self.step}, t = {self.time:.6g} s) with {cutback:g} × the estimated "
                       f"increment (retry {episode} of at most {self.settings.retries} until the increment is back "
                       f"at its estimate; {count} in the run)")
        return True

    def _why_no_retry(self) -> str:
        """What to add to an abort's reason when the run had gone back before ('' if it had not)."""
        if not self._episode_retries:
            return ""
        if self._episode_retries >= self.settings.retries:
            return (f" (the run had gone back with a cut increment {self._episode_retries} times before the "
                    "increment was back at its estimate, all that `retries` allows)")
        return (f" (with the increment already cut to {self._cutback:g} × the estimate, the smallest "
                "a retry allows)")

    @property
    def retry_count(self) -> int:
        """Retries made so far, with those of the runs this one was resumed from."""
        return self._retry_count

    def check_energy(self, record: EnergyRecord) -> None:
        """Abort when the energy balance error exceeds the tolerance of the largest energy so far."""
        self._largest_energy = max(self._largest_energy, record.scale)
        problem = diagnostics.energy_balance_problem(record, self._largest_energy, self.settings.energy_balance_tolerance,
                                                     self.settings.energy_floor, self.settings.energy_check_after)
        if problem is not None:
            self._abort(problem)

    def _abort(self, problem: str) -> None:
        message = f"step {self.step}, t = {self.time:.6g} s: {problem}"
        good = self.last_good_state
        if self.failure_dir is not None and good is not None:
            self.save_checkpoint(self.failure_dir, state=good)
            message += f"; last good state (step {good['step']}, t = {good['time']:.6g} s) saved to {self.failure_dir}"
        raise SimulationAborted(message, step=self.step, time=self.time)

    # ---------------------------------------------------------------- state, checkpoints
    def state(self) -> dict:
        """A copy of everything needed to continue bit-for-bit (this rank's part)."""
        return {"step": self.step, "time": self.time, "dt": self.dt, "dt_previous": self._dt_previous,
                "law": self.body.model.law, **self.increment.state(),
                "watched": self.forces.watched.astype(np.float64),
                "collapse_reference": self._collapse_reference.copy(),
                "u": self.u.x.array.copy(), "v": self.v.x.array.copy(),
                "positions": self.reference_positions,  # identifies this rank's part of the mesh
                "density": self.scaled_mass.density.copy(),
                "accumulators": self.energies.state(),
                "retries": np.array([self._cutback, self._cutback_until, self._retry_count, self._episode_retries],
                                    dtype=float),
                # copies: a hook updates its arrays in place, and a saved good state must not follow
                "hooks": [_copied(h.state_dict()) for h in self.hooks]}

    def load_state(self, state: dict, as_good_state: bool = True) -> None:
        """Continue from :meth:`state` (collective: the partition is checked on every rank).

        The state becomes the only good state (``as_good_state``; a retry, going back to one of
        the good states, keeps them).
        """
        same = state["u"].shape == self.u.x.array.shape
        if same and "positions" in state:
            same = np.array_equal(np.asarray(state["positions"]), self.reference_positions)
        if not self.comm.allreduce(same, op=MPI.LAND):
            raise InputError("the checkpoint does not match this mesh partition: it was written for other "
                             "nodes on some rank (another mesh, or the mesh partitioned differently)")
        # checkpoints written before the law was recorded are SVK's (or the linear law's)
        law = state.get("law") or ("linear" if self.body.model.linear else "svk")
        if law != self.body.model.law:
            raise InputError(f"the checkpoint was written with the wall law {law!r}; this run uses "
                             f"{self.body.model.law!r} — resume it with law = {law!r} in [material]")
        self.step, self.time, self.dt = int(state["step"]), float(state["time"]), float(state["dt"])
        self._dt_previous = float(state.get("dt_previous", self.dt))
        self.increment.load_state(state)
        if "watched" in state:
            self.forces.set_watched(np.asarray(state["watched"]) > 0.5)
        reference = state.get("collapse_reference")
        self._collapse_reference = np.full(self.n_cells, np.inf) if reference is None \
            else np.array(reference, dtype=float)
        self.u.x.array[:] = state["u"]
        self.v.x.array[:] = state["v"]
        if "density" in state:
            self.scaled_mass.set_density(state["density"])
        self.energies.load_state(state["accumulators"])
        for hook, hook_state in zip(self.hooks, state["hooks"]):
            hook.load_state_dict(_copied(hook_state))
        if "retries" in state:
            values = np.asarray(state["retries"], dtype=float)
            cutback, until, count = values[:3]
            self._cutback, self._cutback_until, self._retry_count = float(cutback), int(until), int(count)
            # checkpoints written before the budget was per episode: their retries since the last full increment
            self._episode_retries = int(values[3]) if len(values) > 3 else (int(count) if cutback < 1.0 else 0)
        if as_good_state:
            self._save_good_state()

    def _save_good_state(self, keep_older: bool = False) -> None:
        """Save the state as the newest good one; the older ones are dropped unless ``keep_older``
        (then the newest :attr:`REWIND_DEPTH` are kept)."""
        state = self.state()
        self._good_states = (self._good_states[-(self.REWIND_DEPTH - 1):] if keep_older else []) + [state]
        self._last_retry_back_to = None

    @property
    def last_good_state(self) -> dict | None:
        """The state saved at the last passed health check (what an abort writes to ``failure_dir``)."""
        return self._good_states[-1] if self._good_states else None

    def save_checkpoint(self, directory: str | pathlib.Path, state: dict | None = None) -> pathlib.Path:
        """Write the state (this one, or ``state``) to ``directory`` (collective); see :mod:`.checkpoint`."""
        return checkpoint.write(directory, self.comm, state if state is not None else self.state())

    def load_checkpoint(self, directory: str | pathlib.Path) -> None:
        """Continue from a checkpoint written on the same number of ranks (collective)."""
        self.load_state(checkpoint.read(directory, self.comm, n_hooks=len(self.hooks)))

    # ---------------------------------------------------------------- driving
    def run(self, n_steps: int | None = None, t_end: float | None = None, output_every: int | None = None,
            callback: Callable[["ExplicitSolver", EnergyRecord], None] | None = None,
            progress=None, land_on_end: bool = False,
            stop: Callable[[], bool] | None = None) -> list[EnergyRecord]:
        """Advance ``n_steps`` steps or until ``t_end`` (s); returns the energy records of output steps.

        Output steps (every ``output_every`` steps, and the last) compute energies, check the
        energy balance and call ``callback(solver, record)``; health checks run every
        ``settings.health_interval`` steps and at outputs. With ``land_on_end`` the last step is
        shortened so that the run ends exactly at ``t_end`` (otherwise within one increment of it).
        ``stop`` is asked after every passed health check short of the end (collective: if it is
        true on any rank, every rank raises :class:`StopRequested` at that step, whose state is a
        good one to checkpoint and resume from).
        """
        if land_on_end and t_end is None:
            raise InputError("land_on_end needs t_end")
        if n_steps is None and t_end is None:
            raise InputError("run needs n_steps or t_end")
        records = []
        interval = self.settings.health_interval
        last = self.step + n_steps if n_steps is not None else None

        def remaining() -> int:
            """Steps left: counted for n_steps; for t_end re-counted with the current increment,
            which a refresh may have changed."""
            if last is not None:
                return last - self.step
            if land_on_end:
                return int(np.ceil((t_end - self.time) / self.dt)) if t_end > self.time else 0
            return max(int(np.ceil((t_end - self.time) / self.dt - 1e-9)), 0)

        while remaining() > 0:
            # the refresh comes first in a step, so that a state saved after a step (a checkpoint, or
            # the last good state of a health check) continues exactly as the run would have
            if (self.settings.reestimate_interval and self.settings.time_increment is None
                    and self.step >= self.increment.next_refresh):
                self.refresh_time_increment()
                if remaining() <= 0:
                    break
            output = ((output_every is not None and self.step % output_every == 0) or remaining() == 1
                      or self.energies.initial_energy is None)
            land_on = t_end if land_on_end and self.time + self.dt >= t_end else None
            try:
                record = self.advance(record_energy=output, land_on=land_on)
            except _SteppedBack:
                continue  # a runaway motion sent the stepper back to the last good state
            if self.settings.reestimate_interval and self.settings.time_increment is None:
                self._follow_collapses()
            if (self.step % interval == 0 or record is not None) and self.check_health(output=record is not None):
                continue  # back at a good state: this step's record is void
            if record is not None:
                records.append(record)
                self.check_energy(record)
                if callback is not None:
                    callback(self, record)
            if progress is not None:
                progress.update(self.step)
            if (stop is not None and self.step % interval == 0 and remaining() > 0
                    and self.comm.allreduce(bool(stop()), op=MPI.LOR)):
                raise StopRequested(self.step, records)
        return records


class StopRequested(Exception):
    """Raised by :meth:`ExplicitSolver.run` when its ``stop`` asked for it, on every rank at the
    same step (just after a passed health check); ``records`` are the run's records so far."""

    def __init__(self, step: int, records: list):
        super().__init__(f"stop requested at step {step}")
        self.step = step
        self.records = records


class _SteppedBack(Exception):
    """Raised inside a step that sent the stepper back to the last good state (:meth:`ExplicitSolver._retry`)."""


def _accounts(motions, hooks) -> EnergyAccounts:
    """Work accounts for these motions and hooks (the internal hooks named, :class:`ForceHook`)."""
    return EnergyAccounts([m.name for m in motions], [h.name for h in hooks],
                          [h.name for h in hooks if getattr(h, "internal", False)])


def _copied(state: dict) -> dict:
    """A hook's state with its arrays copied."""
    return {key: value.copy() if isinstance(value, np.ndarray) else value for key, value in state.items()}


def _compiled_update(comm: MPI.Comm) -> CompiledUpdate | None:
    """The compiled update, or None (numpy does it, to the same bits) if it cannot be compiled on
    every rank (a collective choice, like the force path's)."""
    update, reason = on_every_rank(CompiledUpdate.load, comm)
    if update is not None:
        return update
    logger.warning(f"{reason or 'the update kernel cannot be built on another rank'}; the central-difference "
                   "update runs in numpy")
    return None
