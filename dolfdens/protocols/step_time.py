"""The step time of a quasi-static run from the section's lowest natural period (docs/running.md, "Step time").

An explicit run is quasi-static when its loading is slow against the section's slowest vibration:
a smooth-step ramp over a step time of many lowest periods T₁ excites the lowest mode only a little,
and the kinetic energy stays a small fraction of the internal energy. T₁ grows with the section's
height H and falls with its stiffness: held at its top and bottom, a section's lowest mode is its
shear (sway) mode — the tissue is far softer in shear than in radial compression —, for a wide layer
T₁ = 2H/c with c = √(G/ρ), so the step time that keeps a 4 × 4 tracheid section quasi-static is far
too short for a growth ring ten times as tall.

:func:`lowest_period` finds T₁ = 2π/ω₁ of K φ = ω² M φ — K the section's small-strain stiffness,
M the lumped mass of the run (mass scaling included) — with the node rows the plates hold at the
start fixed (both components), by inverse iteration (:func:`dolfdens.solvers.implicit.lowest_angular_frequency`).
:func:`automatic_step_time` takes :data:`LOWEST_PERIODS_PER_STEP` of them.

Units: s, µm, MPa, kg.
"""
from __future__ import annotations

import dataclasses

import numpy as np

import dolfinx
from dolfdens.errors import InputError
from dolfdens.model.dofs import node_dofs
from dolfdens.model.mass import lumped_mass
from dolfdens.solvers import implicit
from dolfdens.solvers.problem import Body, PrescribedMotion

#: Step time in lowest periods T₁ of the section held at its plate rows (docs/running.md: the
#: demos' 3 s is 1.1–14.5 T₁ of their sections, all quasi-static; at 3 the small sections' runs
#: keep KE/IE at 1.4–2.5 % after the ramp, docs/studies.md).
LOWEST_PERIODS_PER_STEP = 3.0
#: The held rows: the outline's nodes within this fraction of the height of its top and bottom
#: (T₁ of the shipped sections changes by < 2 % between 0.5 % and 5 %).
HELD_ROW_BAND = 0.02
#: Relative residual of the eigen-solve for T₁ (a step time needs T₁ to a few per mille).
PERIOD_RTOL = 1e-4
#: Up to this many dofs T₁'s solves use a factorisation of K (CG + GAMG above).
PERIOD_DIRECT_MAX_DOFS = 4_000_000


@dataclasses.dataclass(frozen=True)
class StepTimeChoice:
    """How a run's step time was chosen: T₁ (s), the factor, and the step time (s) = factor × T₁."""

    lowest_period_s: float
    periods_per_step: float
    step_time_s: float

    def to_dict(self) -> dict:
        return {"lowest_period_s": self.lowest_period_s, "periods_per_step": self.periods_per_step,
                "step_time_s": self.step_time_s}


def held_row_dofs(V: dolfinx.fem.FunctionSpace, outer_nodes: np.ndarray, heights: tuple[float, ...],
                  depth: float) -> np.ndarray:
    """Both dofs of each of ``outer_nodes`` (local node indices) within ``depth`` (µm) of one of the
    ``heights`` y (µm) in the reference configuration: the node rows the plates hold at the start."""
    y = V.tabulate_dof_coordinates()[outer_nodes, 1]
    near = np.zeros(len(outer_nodes), dtype=bool)
    for height in heights:
        near |= np.abs(y - height) <= depth
    nodes = np.asarray(outer_nodes)[near]
    return node_dofs(nodes).astype(np.int32)


def lowest_period(body: Body, mass_scaling: float, held_dofs: np.ndarray, rtol: float = PERIOD_RTOL) -> float:
    """T₁ = 2π/ω₁ (s) of the section ``body`` with ``held_dofs`` (local dof indices) fixed.

    The mass is the lumped (HRZ) mass of the wall density times ``mass_scaling``, as the explicit
    run starts with (variable mass scaling adds to it during a run; it only lengthens T₁). Collective.
    """
    comm = body.V.mesh.comm
    if comm.allreduce(len(held_dofs)) == 0:
        raise InputError("the lowest period needs some held dofs: a free section has rigid-body modes (T₁ = ∞)")
    motion = PrescribedMotion("held rows", np.asarray(held_dofs, dtype=np.int32), lambda t: 0.0)
    # each Lanczos iteration solves with K once: factorise it once (a 2-D section of a million
    # dofs factorises in seconds to a minute) rather than run CG to round-off at every iteration
    settings = implicit.LinearSolverSettings(method="auto", direct_max_dofs=PERIOD_DIRECT_MAX_DOFS)
    solver = implicit.LinearStaticSolver(body.V, body.stiffness, [motion], body.model, settings)
    mass = lumped_mass(body.V, body.density * mass_scaling)
    try:
        omega = implicit.lowest_angular_frequency(solver, mass.vector, rtol=rtol)
    finally:
        mass.vector.destroy()
        mass.inverse.destroy()
        solver.destroy()
    return float(2.0 * np.pi / omega)


def automatic_step_time(body: Body, mass_scaling: float, held_dofs: np.ndarray,
                        periods_per_step: float = LOWEST_PERIODS_PER_STEP) -> StepTimeChoice:
    """The step time (s) of ``periods_per_step`` lowest periods (:func:`lowest_period`; by default
    :data:`LOWEST_PERIODS_PER_STEP`, what ``step_time = "auto"`` takes)."""
    period = lowest_period(body, mass_scaling, held_dofs)
    return StepTimeChoice(period, float(periods_per_step), float(periods_per_step * period))
