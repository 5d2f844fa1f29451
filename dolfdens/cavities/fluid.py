"""Fluid cavities in the lumens: the hydraulic fluid of docs/theory.md §6 (P3 self-densification).

Each lumen holds a fixed mass of a compressible fluid (ABAQUS "hydraulic" fluid cavity). The
fluid's own volume at pressure p and temperature T is V_fl = V₀ exp(−p/K + 3α(T − T₀)); the cavity
forces V_fl = V, the current lumen volume, so

    p = K (3α (T − T₀) − ln(V / V₀))

— a global volume constraint per lumen. V is the area enclosed by the lumen's current quadratic
boundary times the unit depth (exact for the quadratic segments: Green's theorem with 3-point
Gauss). The pressure acts as a follower load on the current lumen surface: the consistent nodal
forces of p on the curved segments, pointing out of the lumen into the wall (a negative p pulls the
walls inward).

Units: MPa (K, p), °C, 1/°C (α), µm² = µm³ per µm of depth (V), µN.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from dolfdens.contact.surfaces import GAUSS_3, ContactSurface
from dolfdens.errors import InputError
from dolfdens.model.dofs import node_dofs
from dolfdens.units import KPA_TO_MPA

#: docs/theory.md §6 fluid: bulk modulus 1e-6 GPa = 1 kPa (MPa), density 500 kg/m³, linear expansion −1000 /°C.
DEFAULT_BULK_MODULUS_MPA = 1.0 * KPA_TO_MPA
DEFAULT_FLUID_DENSITY_KG_M3 = 500.0
DEFAULT_THERMAL_EXPANSION_PER_C = -1000.0

#: docs/theory.md §6: pressure of the swollen delignified scaffold = p · (54.5 MPa / 10 GPa).
SCAFFOLD_MODULUS_MPA = 54.5
BULK_SPRUCE_MODULUS_MPA = 10.0e3
SCAFFOLD_PRESSURE_SCALE = SCAFFOLD_MODULUS_MPA / BULK_SPRUCE_MODULUS_MPA



@dataclasses.dataclass(frozen=True)
class HydraulicFluid:
    """The fluid law of docs/theory.md §6.

    Attributes
    ----------
    bulk_modulus
        K, MPa (default 1e-3 MPa = 1 kPa, docs/theory.md §6).
    thermal_expansion
        Linear thermal expansion α, 1/°C (default −1000: the fluid contracts on heating; docs/theory.md §6).
    density_kg_m3
        Fluid density, kg/m³ (the fluid's mass is not added to the walls: it is reported only).
    """

    bulk_modulus: float = DEFAULT_BULK_MODULUS_MPA
    thermal_expansion: float = DEFAULT_THERMAL_EXPANSION_PER_C
    density_kg_m3: float = DEFAULT_FLUID_DENSITY_KG_M3

    def __post_init__(self):
        if not self.bulk_modulus > 0:
            raise InputError(f"fluid bulk modulus {self.bulk_modulus!r} must be positive (MPa)")

    def pressure(self, volume, initial_volume, temperature, initial_temperature):
        """p = K (3α (T − T₀) − ln(V/V₀)), MPa (arrays broadcast)."""
        ratio = np.asarray(volume, dtype=float) / np.asarray(initial_volume, dtype=float)
        if np.any(ratio <= 0):
            raise InputError("a lumen volume is not positive: the cavity has turned inside out")
        return self.bulk_modulus * (3.0 * self.thermal_expansion * (temperature - initial_temperature) - np.log(ratio))


def segment_pressure_loads(positions: np.ndarray, segments: np.ndarray, pressure: np.ndarray) -> np.ndarray:
    """Consistent nodal forces (n_segments, 3, 2) of a pressure on each segment (MPa → µN).

    The segments have the solid on their left, so the load p (−dy, dx)·(…) points into the solid
    for p > 0: f_a = −p ∫ N_a (dx_y, −dx_x) dξ (2-point Gauss would do; 3 points are used).
    """
    xi, weights = GAUSS_3
    A, B, M = positions[segments[:, 0]], positions[segments[:, 1]], positions[segments[:, 2]]
    loads = np.zeros((len(segments), 3, 2))
    for q, w in zip(xi, weights):
        dx = A * (q - 0.5) + B * (q + 0.5) - 2 * M * q
        outward = np.column_stack([dx[:, 1], -dx[:, 0]])  # |x'| n, n out of the solid
        N = np.array([0.5 * q * (q - 1), 0.5 * q * (q + 1), 1 - q * q])
        loads -= w * (pressure[:, None, None] * N[None, :, None] * outward[:, None, :])
    return loads


class FluidCavities:
    """One fluid cavity per lumen loop of a surface, as a force hook of the explicit stepper.

    Each rank integrates the cavity volumes over the segments of its own cells and one all-reduce of
    a number per cavity adds them up (:meth:`ContactSurface.local_enclosed_areas`); every rank then
    has every pressure, and loads the segments of its own cells, at their local nodes (owned or
    ghost: the stepper sums them into the owners). Nothing per step grows with the whole surface.

    Parameters
    ----------
    name
        Label in reports.
    surface
        The lumen surfaces (each loop one cavity, the lumen's void on the right of its segments).
    fluid
        The fluid law.
    temperature
        t (s) → T (°C).
    initial_temperature
        T₀ (°C) at which the cavity volumes are the initial lumen volumes.
    """

    def __init__(self, name: str, surface: ContactSurface, fluid: HydraulicFluid,
                 temperature: Callable[[float], float], initial_temperature: float = 0.0):
        self.name = name
        self.surface = surface
        self.fluid = fluid
        self.temperature = temperature
        self.initial_temperature = float(initial_temperature)
        self.initial_volumes = self.volumes(surface.space.tabulate_dof_coordinates()[:, :2])
        if np.any(self.initial_volumes <= 0):
            raise InputError("a lumen encloses no volume; check the lumen facet orientation")
        # the local nodes the own segments load, and each segment node's place among them
        self._nodes, inverse = np.unique(surface.own_segment_nodes, return_inverse=True)
        self._segment_nodes = inverse.reshape(-1, 3)
        self._dofs = node_dofs(self._nodes)
        self._segment_loop = surface.own_segment_loop
        self.pressures = self.fluid.pressure(self.initial_volumes, self.initial_volumes, self.initial_temperature,
                                             self.initial_temperature)
        self.current_volumes = self.initial_volumes.copy()
        self.current_temperature = self.initial_temperature

    def volumes(self, local_positions: np.ndarray) -> np.ndarray:
        """Volume (enclosed area × 1 µm) of each cavity, µm³ per µm of depth, from the positions (µm)
        of this rank's local nodes (owned and ghost). Collective."""
        return self.surface.local_enclosed_areas(local_positions)

    def compute(self, state) -> tuple[np.ndarray, np.ndarray]:
        self.current_volumes = self.volumes(state.positions)
        self.current_temperature = float(self.temperature(state.time))
        self.pressures = self.fluid.pressure(self.current_volumes, self.initial_volumes, self.current_temperature,
                                             self.initial_temperature)
        positions = np.take(state.positions, self._nodes, axis=0)
        loads = segment_pressure_loads(positions, self._segment_nodes, self.pressures[self._segment_loop])
        n = len(self._nodes)
        forces = np.zeros((n, 2))
        for c in range(2):
            for j in range(3):
                forces[:, c] += np.bincount(self._segment_nodes[:, j], loads[:, j, c], n)
        return self._dofs, forces.ravel()

    def stored_energy(self) -> float:
        return 0.0  # the fluid's work is reported as the hook's work (fluid-cavity work)

    def omega2_bound(self, mass, omega2_material: float) -> float:
        return 0.0  # dp/dV = −K/V is negligible next to the walls (K = 1 kPa)

    def report(self) -> dict:
        return {"temperature_C": self.current_temperature,
                "pressure_mean_MPa": float(np.mean(self.pressures)),
                "pressure_scaffold_mean_MPa": float(np.mean(self.pressures) * SCAFFOLD_PRESSURE_SCALE),
                "volume_total_um3": float(self.current_volumes.sum()),
                "volumes_um3": self.current_volumes.copy(), "pressures_MPa": self.pressures.copy()}

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass
