"""The time increment of the explicit stepper: the mass it is made for, its estimate, its refresh on
the deformed mesh, and variable mass scaling (docs/mechanics.md, "Stable increment").

* :class:`ScaledMass` — the lumped mass the stepper uses and the per-cell densities behind it,
  after mass scaling (a fixed factor, and/or scaling the cells whose increment is below a target).
* :class:`IncrementControl` — the estimate of the critical increment at the start (element by
  element, and a global power iteration on M⁻¹K), the damping's lowering of it, and the cheap
  refresh on the deformed mesh every so many steps, with variable mass scaling to a target.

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
from dolfdens.solvers import stable
from dolfdens.solvers.internal_force import Damping, WallForces
from dolfdens.solvers.problem import ForceHook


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

    def _assemble(self) -> None:
        self.lumped: LumpedMass = lumped_mass(self.V, self.density, self.physical_density)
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
        A rough vector over the owned dofs for the power iterations (the same on any partition).
    """

    #: Cells distorted beyond these get their element estimate recomputed at a refresh.
    DISTORTED_JACOBIAN = 0.85
    DISTORTED_STRETCH2 = 1.3

    def __init__(self, settings, forces: WallForces, mass: ScaledMass, damping: Damping,
                 hooks: Sequence[ForceHook], cell_positions: Callable[[bool], np.ndarray], start_vector: np.ndarray):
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
        self.ratio: float | None = None  # initial global / element estimate
        self.next_refresh = settings.reestimate_interval or 0

    # ---------------------------------------------------------------- element estimates
    def effective_stiffness(self, stiffness: np.ndarray, J_min: np.ndarray, lam2: np.ndarray) -> np.ndarray:
        """Per-cell stiffness that bounds the current tangent, for the element estimate on a deformed mesh.

        SVK's tangent grows like λ²_max C in stretched material (λ the largest principal stretch);
        below J₀ the inversion barrier adds a volumetric tangent κ_b (1 − ln(J/J₀)) (its bulk
        modulus in the current configuration). Both use the extreme value over the cell's points.
        """
        effective = stiffness * np.maximum(lam2, 1.0)[:, None, None]
        model = self.model
        if model.barrier_j0 is not None and model.barrier_factor > 0:
            kappa = self.forces.barrier_modulus(stiffness)
            extra = np.where(J_min < model.barrier_j0, kappa * (1.0 - np.log(J_min / model.barrier_j0)), 0.0)
            volumetric = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
            effective = effective + extra[:, None, None] * volumetric
        return effective

    def element_omega2(self, element_mass: np.ndarray, deformed: bool = False, include_ghosts: bool = False,
                       distortion: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None) -> np.ndarray:
        """λ_max(M_e⁻¹ K_e) of the owned (and with ``include_ghosts`` the ghost) cells (1/s²).

        On the deformed mesh the stiffness bounds the current tangent (``distortion()`` gives each
        cell's smallest det F and largest λ²).
        """
        positions = self.cell_positions(deformed)
        n = len(positions) if include_ghosts else self.n_cells
        stiffness = materials.stiffness_values(self.forces.body.stiffness)[:n]
        if deformed and not include_ghosts and not self.forces.linear:
            J_min, lam2 = distortion()
            stiffness = self.effective_stiffness(stiffness, J_min, lam2)
        return stable.element_omega2(positions[:n], stiffness, element_mass[:n], self.model.quadrature_degree)

    def hooks_omega2(self, omega2_material: float) -> float:
        """The largest ω² bound of the force hooks (collective)."""
        local = max([h.omega2_bound(self.mass.lumped, omega2_material) for h in self.hooks], default=0.0)
        return self.comm.allreduce(local, op=MPI.MAX)

    # ---------------------------------------------------------------- the estimate
    def estimate_critical(self, deformed: bool = False, distortion=None) -> dict:
        """Estimate the critical increment (s) by elements and, if chosen, globally.

        With ``deformed`` the element estimate uses the current node positions and the global one
        the current tangent stiffness. Returns a dict with ``element``, ``global`` (or None),
        ``hooks_omega2``, ``critical``, ``power_iterations``, ``damping_ratio_bound`` and
        ``damping_factor``.
        """
        cell_omega2 = self.element_omega2(self.mass.element_mass, deformed, distortion=distortion)
        if not deformed:
            self.omega2_reference = cell_omega2
        omega2_element = stable.global_max(self.comm, cell_omega2)
        hooks_omega2 = self.hooks_omega2(omega2_element)
        result = {"element": stable.critical_time_increment(omega2_element, hooks_omega2),
                  "global": None, "hooks_omega2": hooks_omega2, "power_iterations": None}
        omega2 = omega2_element
        if self.settings.estimate == "global":
            power = stable.power_iteration_omega2(self.forces.tangent(deformed), self.mass.lumped.inverse,
                                                  self.start_vector)
            result["global"] = stable.critical_time_increment(power.omega2, hooks_omega2)
            result["power_iterations"] = power.iterations
            result["critical"] = result["global"]
            omega2 = power.omega2
        else:
            result["critical"] = result["element"]
        # damping lowers the limit: Δt = (2/ω)(sqrt(1 + ξ²) − ξ) with ξ ≤ γ/(2ω), γ = λ_max(M⁻¹C)
        gamma = self.settings.mass_damping
        if self.damping.matrix is not None:
            gamma += stable.power_iteration_omega2(self.damping.matrix, self.mass.lumped.inverse, self.start_vector,
                                                   rtol=1e-4).omega2
        xi = gamma / (2.0 * np.sqrt(omega2 + hooks_omega2))
        result["damping_ratio_bound"] = xi
        factor = np.sqrt(1.0 + xi ** 2) - xi
        result["damping_factor"] = factor
        for key in ("element", "global", "critical"):
            if result[key] is not None:
                result[key] *= factor
        return result

    def initial(self) -> float:
        """The first estimate; returns ``safety`` × the critical increment, rounded down (s)."""
        self.estimate = self.estimate_critical()
        self.ratio = self.estimate["critical"] / self.estimate["element"]
        return round_increment(self.settings.safety * self.estimate["critical"])

    def reestimate(self, distortion) -> float:
        """A full estimate on the deformed configuration; returns the new Δt (s)."""
        self.estimate = self.estimate_critical(deformed=True, distortion=distortion)
        return round_increment(self.settings.safety * self.estimate["critical"])

    # ---------------------------------------------------------------- the refresh
    def refresh(self, step: int, J_min: np.ndarray, lam2: np.ndarray) -> float:
        """Cheap re-estimate on the deformed mesh, and variable mass scaling to the target increment.

        ``J_min`` and ``lam2`` are each owned cell's smallest det F and largest λ². Cells that are
        distorted (det F < 0.85 or λ² > 1.3) get their element estimate recomputed on the current
        geometry with a tangent-bounding stiffness; the others scale their initial estimate by λ².
        With a target increment, any cell whose increment fell below it gets its density raised to
        restore it (ABAQUS's variable mass scaling; mass is only ever added, and the added mass is
        reported). The result is scaled by the initial ratio of the global to the element estimate.
        Returns the new Δt (s).
        """
        # crushed cells stiffen fast (the barrier): look again sooner while any is below J = 0.5
        crushed = self.comm.allreduce(bool(len(J_min) and J_min.min() < 0.5), op=MPI.LOR)
        interval = self.settings.reestimate_interval
        self.next_refresh = step + (max(interval // 5, 1) if crushed else interval)
        omega2 = self.omega2_reference * np.maximum(lam2, 1.0)
        distorted = np.nonzero((J_min < self.DISTORTED_JACOBIAN) | (lam2 > self.DISTORTED_STRETCH2))[0]
        if len(distorted):
            positions = self.cell_positions(True)[distorted]
            stiffness = self.effective_stiffness(materials.stiffness_values(self.forces.body.stiffness)[distorted],
                                                 J_min[distorted], lam2[distorted])
            omega2[distorted] = stable.element_omega2(positions, stiffness, self.mass.element_mass[distorted],
                                                      self.model.quadrature_degree)
        target = self.settings.target_time_increment
        if target is not None:
            dt_cell = 2.0 / np.sqrt(omega2)
            low = dt_cell < target
            if self.comm.allreduce(bool(low.any()), op=MPI.LOR):
                scale = np.where(low, (target / dt_cell) ** 2, 1.0)
                self.mass.scale_cells(scale)
                self.omega2_reference /= scale
                omega2 /= scale
        omega2_max = stable.global_max(self.comm, omega2)
        hooks = self.hooks_omega2(omega2_max)
        ratio = self.ratio if self.ratio is not None else 1.0
        element = stable.critical_time_increment(omega2_max, hooks) * self.estimate.get("damping_factor", 1.0)
        self.estimate = dict(self.estimate, critical=element * ratio, element=element)
        return round_increment(self.settings.safety * self.estimate["critical"])

    # ---------------------------------------------------------------- state
    def state(self) -> dict:
        return {"next_refresh": self.next_refresh,
                "omega2_reference": np.zeros(0) if self.omega2_reference is None else self.omega2_reference.copy()}

    def load_state(self, state: dict) -> None:
        self.next_refresh = int(state.get("next_refresh", self.next_refresh))
        if "omega2_reference" in state and len(state["omega2_reference"]):
            self.omega2_reference = np.asarray(state["omega2_reference"], dtype=float).copy()


def start_vector(reference_positions: np.ndarray, n_owned_nodes: int) -> np.ndarray:
    """The power iterations' start vector over the owned dofs (:func:`stable.rough_start_vector`)."""
    return stable.rough_start_vector(reference_positions[:n_owned_nodes], 2)


