"""The time increment of the explicit stepper: the mass it is made for, its estimate, its refresh on
the deformed mesh, and variable mass scaling (docs/mechanics.md, "Stable increment").

* :class:`ScaledMass` — the lumped mass the stepper uses and the per-cell densities behind it,
  after mass scaling (a fixed factor, and/or scaling the cells whose increment is below a target).
* :class:`IncrementControl` — the estimate of the critical increment at the start (element by
  element, and a global eigen-solve on M⁻¹K), the damping's lowering of it, and its refresh on
  the deformed mesh every so many steps from each cell's current tangent, with variable mass
  scaling to a target and, now and then, a new global eigen-solve.

The element matrices and the power iteration are the plain functions of :mod:`.stable`.
Units: µm, s, MPa, kg (per µm of depth).
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from mpi4py import MPI

import dolfinx
from dolfdens.model import materials
from dolfdens.model.mass import LumpedMass, lumped_mass
from dolfdens.log import get_logger
from dolfdens.solvers import stable
from dolfdens.solvers.element_tangent import ElementTangents
from dolfdens.solvers.internal_force import Damping, WallForces
from dolfdens.solvers.problem import ForceHook

logger = get_logger("explicit")


def round_increment(dt: float, digits: int = 3) -> float:
    """Δt rounded *down* to ``digits`` significant digits (s).

    The estimate carries round-off that depends on the mesh partition (parallel sums in the power
    iteration); rounding it down makes the increment — and so the whole history — the same on any
    number of ranks, at a cost of at most 0.1 % of the increment.
    """
    if not dt > 0:
        return dt
    exponent = np.floor(np.log10(dt)) - (digits - 1)
    return float(np.floor(dt / 10.0 ** exponent) * 10.0 ** exponent)


def local_values(vec) -> np.ndarray:
    """Owned and ghost values of a ghosted PETSc vector as a plain numpy copy."""
    with vec.localForm() as local:
        return local.array.copy()


class ScaledMass:
    """The lumped (HRZ) mass of the displacement space after mass scaling, and its densities.

    Parameters
    ----------
    V
        The P2 displacement space.
    density
        Density per local cell (owned and ghost) after mass scaling (kg/µm³).
    physical_density
        The unscaled density per local cell, for the added-mass report (kg/µm³).
    areas
        Area of every local cell (µm²).
    """

    def __init__(self, V: dolfinx.fem.FunctionSpace, density: np.ndarray, physical_density: np.ndarray,
                 areas: np.ndarray):
        self.V = V
        self.density = density
        self.physical_density = physical_density
        self.areas = areas
        self.element_mass = density * areas
        self._assemble()
        #: the model's mass at the start, after the fixed factor and the initial target scaling (kg)
        self.initial_total = self.lumped.total_mass

    @property
    def variable_added(self) -> float:
        """Mass added by variable mass scaling during the run (kg, per µm of depth)."""
        return self.lumped.total_mass - self.initial_total

    def report(self) -> dict:
        """The lumped mass's report with what variable mass scaling added to the starting mass."""
        return {**self.lumped.report(), "variable_added_kg": self.variable_added,
                "variable_added_fraction": self.variable_added / self.initial_total}

    def _assemble(self) -> None:
        previous = getattr(self, "lumped", None)
        self.lumped: LumpedMass = lumped_mass(self.V, self.density, self.physical_density, self.areas)
        if previous is not None:
            # replaced at every variable mass scaling (every refresh of a crushed section): the
            # garbage collector does not free these in dolfinx 0.5, and a crushing run grew by
            # tens of MB a minute
            previous.vector.destroy()
            previous.inverse.destroy()
        #: the nodal mass (kg) and its inverse at the local dofs, owned and ghost
        self.m = local_values(self.lumped.vector)
        self.m_inv = local_values(self.lumped.inverse)

    def scale_cells(self, scale: np.ndarray) -> None:
        """Multiply the density of the owned cells by ``scale`` (≥ 1) and assemble the mass again."""
        self.density[: len(scale)] *= scale
        self.element_mass = self.density * self.areas  # recomputed, not scaled: restarts match
        self._assemble()

    def set_density(self, density: np.ndarray) -> None:
        """Take the densities of a saved state (kg/µm³), assembling the mass again if they differ."""
        if not np.array_equal(density, self.density):
            self.density = np.asarray(density, dtype=float).copy()
            self.element_mass = self.density * self.areas
            self._assemble()


def initial_density(body_density, areas: np.ndarray, mass_scaling_factor: float,
                    target_time_increment: float | None, element_omega2: Callable[[np.ndarray], np.ndarray]):
    """(scaled, physical) density per local cell (kg/µm³): the body's density times the fixed
    factor, and raised where a cell's increment (from ``element_omega2(element masses)``, 1/s²)
    is below the target (s)."""
    from dolfdens.model.mass import scaled_density

    physical = np.broadcast_to(np.asarray(body_density, dtype=float), areas.shape).copy()
    element_dt = None
    if target_time_increment is not None:
        element_dt = 2.0 / np.sqrt(element_omega2(physical * areas))
    return scaled_density(physical, element_dt, mass_scaling_factor, target_time_increment), physical


class IncrementControl:
    """Estimates, refreshes and rounds the stepper's increment (collective methods).

    The increment is ``safety`` × the critical one, Δt_crit = 2/√(ω²_max + ω²_hooks) lowered by
    the damping. ω²_max comes from the element estimates — at the start on the undeformed mesh,
    at every refresh from each cell's current tangent (:class:`~.element_tangent.ElementTangents`)
    — times the ratio of the global to the element estimate found by the last global eigen-solve
    (:func:`~.stable.largest_eigenvalue` on the current tangent), which is solved again whenever
    the element estimate has moved by more than :attr:`GLOBAL_DRIFT` since, and at least every
    :attr:`GLOBAL_EVERY` refreshes — but not within :attr:`GLOBAL_MIN_STEPS` steps of the last
    solve: until then the ratio is 1, the element estimate alone, which is never above the critical
    increment.

    Parameters
    ----------
    settings
        The stepper's :class:`~dolfdens.solvers.explicit.ExplicitSettings`.
    forces
        The force path (tangents, the barrier modulus, the watched cells).
    mass
        The scaled mass (variable mass scaling changes it).
    damping
        The step's damping (it lowers the critical increment).
    hooks
        Force hooks, whose penalties add to ω²_max.
    cell_positions
        ``cell_positions(deformed)`` → (local cells, 6, 2) node positions (µm).
    start_vector
        A rough vector over the owned dofs for the eigen-solves (the same on any partition).
    point_gradients
        The reference gradients the element tangents read (:class:`~.element_tangent.ElementTangents`;
        the health checks' :class:`~.diagnostics.DeformationProbe` holds them), or None.
    """

    #: A relative change of the element estimate since the last global eigen-solve beyond which it is solved again.
    GLOBAL_DRIFT = 0.05
    #: Refreshes after which the global eigen-solve is repeated anyway. Counted in refreshes, not
    #: steps: a crushed section refreshes at almost every step, and there the ratio can fall while
    #: the element estimate stands still (the neighbours of the stiffest cell stiffen around it), and
    #: a stale ratio above the true one makes the increment too large by as much.
    GLOBAL_EVERY = 20
    #: Steps within which the global eigen-solve is not repeated (the ratio is 1 meanwhile). A
    #: crushed section refreshes every 5–20 steps and its element estimate drifts at nearly every
    #: refresh: at the end of the LW demo (ε = 0.49) a global solve at every refresh made an
    #: increment cost 13 times as much as without.
    GLOBAL_MIN_STEPS = 200

    def __init__(self, settings, forces: WallForces, mass: ScaledMass, damping: Damping,
                 hooks: Sequence[ForceHook], cell_positions: Callable[[bool], np.ndarray], start_vector: np.ndarray,
                 point_gradients: tuple[np.ndarray, np.ndarray] | None = None):
        self.settings = settings
        self.forces = forces
        self.model = forces.model
        self.comm = forces.comm
        self.n_cells = forces.n_cells
        self.mass = mass
        self.damping = damping
        self.hooks = hooks
        self.cell_positions = cell_positions
        self.start_vector = start_vector
        self.estimate: dict | None = None
        self.omega2_reference: np.ndarray | None = None  # ω² of every owned cell on the undeformed mesh
        self.tangents = None if self.model.linear else ElementTangents(
            forces.u, forces.body.stiffness, self.model, forces.cell_nodes, forces.reference_positions, self.n_cells,
            point_gradients=point_gradients)
        self.ratio = 1.0  # global / element estimate of the critical increment at the last global solve
        self.element_at_global = None  # the element estimate (s) at the last global solve
        self.refreshes_since_global = 0
        self.global_step = None  # the step of the last global solve of a refresh (None: none yet)
        self.next_refresh = settings.reestimate_interval or 0
        #: every owned cell's λ_max at the last refresh and that refresh's step (the stiffening rate)
        self.omega2_previous: np.ndarray | None = None
        self.previous_refresh_step = 0

    # ---------------------------------------------------------------- element estimates
    def reference_omega2(self, element_mass: np.ndarray) -> np.ndarray:
        """λ_max(M_e⁻¹ K_e) of the owned cells on the undeformed mesh, where every law's tangent is
        the linear one (1/s²)."""
        positions = self.cell_positions(False)[: self.n_cells]
        stiffness = materials.stiffness_values(self.forces.body.stiffness)[: self.n_cells]
        return stable.element_omega2(positions, stiffness, element_mass[: self.n_cells], self.model.quadrature_degree)

    def current_omega2(self, every_cell: bool = False) -> np.ndarray:
        """λ_max(M_e⁻¹ K_e) of the owned cells at the current state, or a bound of it where it
        cannot matter (:meth:`~.element_tangent.ElementTangents.omega2`) (1/s², collective). With a
        target increment every drifted cell that variable mass scaling would act on is exact."""
        if self.tangents is None:  # the linear law: the tangent never changes
            return self.omega2_reference.copy()
        target = self.settings.target_time_increment
        needed = None
        if target is not None:  # the mass a cell below the target gets follows its exact value
            watched = self.forces.watched
            needed = lambda bound: (bound > (2.0 / target) ** 2) & ~watched  # noqa: E731
        return self.tangents.omega2(self.mass.element_mass, every_cell, needed)

    def hooks_omega2(self, omega2_material: float) -> float:
        """The largest ω² bound of the force hooks (collective)."""
        local = max([h.omega2_bound(self.mass.lumped, omega2_material) for h in self.hooks], default=0.0)
        return self.comm.allreduce(local, op=MPI.MAX)

    def _largest(self, operator) -> stable.EigenEstimate:
        return stable.largest_eigenvalue(operator, self.mass.lumped.inverse, self.start_vector)

    # ---------------------------------------------------------------- the estimate
    def estimate_critical(self, deformed: bool = False) -> dict:
        """Estimate the critical increment (s) by elements and, if chosen, globally.

        With ``deformed`` both use the current tangent (every cell's element estimate evaluated
        again). Returns a dict with ``element``, ``global`` (or None), ``hooks_omega2``,
        ``critical``, ``eigen_iterations``, ``eigen_residual``, ``damping_ratio_bound`` and
        ``damping_factor``.
        """
        if deformed:
            cell_omega2 = self.current_omega2(every_cell=True)
        else:
            cell_omega2 = self.reference_omega2(self.mass.element_mass)
            self.omega2_reference = cell_omega2
            if self.tangents is not None:
                self.tangents.initialise(cell_omega2, self.mass.element_mass)
        omega2_element = stable.global_max(self.comm, cell_omega2)
        hooks_omega2 = self.hooks_omega2(omega2_element)
        result = {"element": stable.critical_time_increment(omega2_element, hooks_omega2),
                  "global": None, "hooks_omega2": hooks_omega2, "eigen_iterations": None, "eigen_residual": None}
        omega2 = omega2_element
        if self.settings.estimate == "global":
            found = self._largest(self.forces.tangent(deformed))
            if found.converged:
                result["global"] = stable.critical_time_increment(found.omega2, hooks_omega2)
                result["eigen_iterations"], result["eigen_residual"] = found.iterations, found.residual
                omega2 = found.omega2
            else:
                logger.warning("the global eigen-solve for the stable increment did not converge; "
                               "the element estimate is used")
        result["critical"] = result["global"] if result["global"] is not None else result["element"]
        # damping lowers the limit: Δt = (2/ω)(sqrt(1 + ξ²) − ξ) with ξ ≤ γ/(2ω), γ = λ_max(M⁻¹C)
        gamma = self.settings.mass_damping
        if self.damping.matrix is not None:
            found = self._largest(self.damping.matrix)
            gamma += found.omega2 if found.converged else stable.power_iteration_omega2(
                self.damping.matrix, self.mass.lumped.inverse, self.start_vector, rtol=1e-4).omega2 * 1.01
        xi = gamma / (2.0 * np.sqrt(omega2 + hooks_omega2))
        result["damping_ratio_bound"] = xi
        factor = np.sqrt(1.0 + xi ** 2) - xi
        result["damping_factor"] = factor
        for key in ("element", "global", "critical"):
            if result[key] is not None:
                result[key] *= factor
        self.ratio = result["critical"] / result["element"]
        self.element_at_global = result["element"]
        self.refreshes_since_global = 0
        return result

    def initial(self) -> float:
        """The first estimate; returns ``safety`` × the critical increment, rounded down (s)."""
        self.estimate = self.estimate_critical()
        return round_increment(self.settings.safety * self.estimate["critical"])

    def reestimate(self) -> float:
        """A full estimate on the deformed configuration; returns the new Δt (s)."""
        self.estimate = self.estimate_critical(deformed=True)
        return round_increment(self.settings.safety * self.estimate["critical"])

    # ---------------------------------------------------------------- the refresh
    def refresh(self, step: int, J_min: np.ndarray) -> float:
        """Re-estimate on the deformed mesh, with variable mass scaling to the target increment.

        ``J_min`` is each owned cell's smallest det F. Every cell's element estimate follows its
        current tangent (:meth:`current_omega2`). With a target increment, any cell whose
        increment fell below it gets its density raised to restore it (ABAQUS's variable mass
        scaling; mass is only ever added, and the added mass is reported) — except the cells the
        inversion barrier watches: a collapsing cell stiffens like 1/J², and mass added to keep
        its increment made it heavy enough that its inertia carried it through the barrier (the
        LW demo's stop, docs/mechanics.md), so there the increment falls instead. The element estimate is
        scaled by the ratio of the last global eigen-solve, which is repeated when the element
        estimate has drifted (:attr:`GLOBAL_DRIFT`, :attr:`GLOBAL_EVERY`). Returns the new Δt (s).
        """
        # crushed cells stiffen fast: look again sooner while any is below J = 0.5
        crushed = self.comm.allreduce(bool(len(J_min) and J_min.min() < 0.5), op=MPI.LOR)
        interval = self.settings.reestimate_interval
        interval = max(interval // 5, 1) if crushed else interval
        omega2 = self.current_omega2()
        self.next_refresh = step + self._steps_until_due(step, omega2, interval)
        target = self.settings.target_time_increment
        if target is not None:
            dt_cell = 2.0 / np.sqrt(omega2)
            low = (dt_cell < target) & ~self.forces.watched
            if self.comm.allreduce(bool(low.any()), op=MPI.LOR):
                scale = np.where(low, (target / dt_cell) ** 2, 1.0)
                first = self.mass.variable_added == 0.0
                self.mass.scale_cells(scale)
                self.omega2_reference /= scale
                omega2 /= scale
                self.omega2_previous = omega2.copy()  # the next refresh's growth from the new masses
                cells = self.comm.allreduce(int(low.sum()), op=MPI.SUM)
                message = (f"step {step}: variable mass scaling of {cells} cell(s) below the target increment "
                           f"{target:.3g} s; added so far {self.mass.report()['variable_added_fraction']:.3%} "
                           "of the model's mass")
                (logger.info if first else logger.debug)(message)
        omega2_max = stable.global_max(self.comm, omega2)
        hooks = self.hooks_omega2(omega2_max)
        element = stable.critical_time_increment(omega2_max, hooks) * self.estimate.get("damping_factor", 1.0)
        self.refreshes_since_global += 1
        drifted = abs(element / self.element_at_global - 1.0) > self.GLOBAL_DRIFT if self.element_at_global else True
        stale = drifted or self.refreshes_since_global >= self.GLOBAL_EVERY
        ratio = self.ratio
        if self.settings.estimate != "global":
            ratio = self.ratio = 1.0
        elif stale and (self.global_step is None or step - self.global_step >= self.GLOBAL_MIN_STEPS):
            found = self._largest(self.forces.tangent(deformed=not self.model.linear))
            self.ratio = 1.0
            if found.converged:
                dt_global = stable.critical_time_increment(found.omega2, hooks) * self.estimate.get("damping_factor", 1.0)
                self.ratio = dt_global / element
            ratio = self.ratio
            self.element_at_global = element
            self.refreshes_since_global = 0
            self.global_step = step
        elif stale:  # too soon for another global solve: the element estimate alone, a bound, this time
            ratio = 1.0
        self.estimate = dict(self.estimate, critical=element * ratio, element=element)
        return round_increment(self.settings.safety * self.estimate["critical"])

    def _steps_until_due(self, step: int, omega2: np.ndarray, interval: int) -> int:
        """Steps to the next refresh: ``interval``, or fewer while cells stiffen fast.

        Between refreshes the increment stays ``safety`` × the critical one of the last refresh,
        which the stiffest cell allows; a cell may stiffen until its λ_max(M_e⁻¹K_e) reaches
        1/safety² (23 % more at 0.9) times the stiffest's before the increment is too large for it.
        Each cell's growth per step since the last refresh, extrapolated as a compound rate (a
        cell held by the inversion barrier stiffens like 1/J², faster than linearly), sets the next
        refresh to come when the first cell has used half of its room — a cell below the stiffest
        has more room, but one that stiffens fast uses it within a few steps. Not sooner than a
        twentieth of ``interval`` (collective).
        """
        previous, since = self.omega2_previous, step - self.previous_refresh_step
        self.omega2_previous, self.previous_refresh_step = omega2.copy(), step
        if previous is None or since <= 0 or len(previous) != len(omega2):
            return interval
        largest = stable.global_max(self.comm, omega2)
        stiffening = omega2 > previous
        rate = np.log(omega2[stiffening] / previous[stiffening]) / since  # ln of the growth factor per step
        room = 1.0 / self.settings.safety ** 2 - 1.0
        # half of each stiffening cell's room, as ln of the growth factor it may still make
        allowed = np.log(largest * (1.0 + 0.5 * room) / omega2[stiffening])
        steps = self.comm.allreduce(float(np.min(allowed / rate, initial=np.inf)), op=MPI.MIN)
        if not np.isfinite(steps):
            return interval
        # at least every twentieth of the interval: a cell rung by contact swings faster than it stiffens
        return int(min(interval, max(max(interval // 20, 1), np.floor(steps))))

    # ---------------------------------------------------------------- state
    def state(self) -> dict:
        state = {"next_refresh": self.next_refresh,
                 "omega2_reference": np.zeros(0) if self.omega2_reference is None else self.omega2_reference.copy(),
                 "increment": np.array([self.ratio, np.nan if self.element_at_global is None else self.element_at_global,
                                        self.refreshes_since_global, self.previous_refresh_step,
                                        np.nan if self.global_step is None else self.global_step], dtype=float),
                 "omega2_previous": np.zeros(0) if self.omega2_previous is None else self.omega2_previous.copy()}
        if self.tangents is not None:
            state.update(self.tangents.state())
        return state

    def load_state(self, state: dict) -> None:
        self.next_refresh = int(state.get("next_refresh", self.next_refresh))
        if "omega2_reference" in state and len(state["omega2_reference"]):
            self.omega2_reference = np.asarray(state["omega2_reference"], dtype=float).copy()
        if "increment" in state:
            values = np.asarray(state["increment"], dtype=float)
            ratio, element, since, previous_step = values[:4]
            # a checkpoint from before the spacing of the global solves: the next may come at once
            self.global_step = None if len(values) < 5 or np.isnan(values[4]) else int(values[4])
            self.ratio = float(ratio)
            self.element_at_global = None if np.isnan(element) else float(element)
            self.refreshes_since_global = int(since)
            self.previous_refresh_step = int(previous_step)
        if "omega2_previous" in state and len(state["omega2_previous"]):
            self.omega2_previous = np.asarray(state["omega2_previous"], dtype=float).copy()
        if self.tangents is not None:
            self.tangents.load_state(state)


def start_vector(reference_positions: np.ndarray, n_owned_nodes: int) -> np.ndarray:
    """The eigen-solves' start vector over the owned dofs (:func:`stable.rough_start_vector`)."""
    return stable.rough_start_vector(reference_positions[:n_owned_nodes], 2)


