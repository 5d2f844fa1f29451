"""Energy bookkeeping of the explicit stepper (docs/mechanics.md, "Central-difference stepper").

At the integer step n, with v_n = (v_{n-½} + v_{n+½})/2: kinetic ½ vₙᵀMvₙ; internal ∫ W(uₙ) dX
(assembled exactly by the force path); the work of each prescribed motion, of each hook and of the
damping forces accumulated as the trapezoidal sum Σ Δt fₙ · vₙ; the balance error
KE + IE + dissipation − (work of motions + work of hooks). The work of the loading (motions, plates,
fluid) is told apart from the net work of the hooks internal to the body (self-contact). Every
figure is in pJ per µm of depth, accumulated as this rank's partial sums and summed over ranks
when a record is made.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
from mpi4py import MPI


@dataclasses.dataclass
class EnergyRecord:
    """Energies at one output step (pJ per µm of depth; summed over ranks)."""

    step: int
    time: float
    kinetic: float
    internal: float
    dissipated: float
    motion_work: dict[str, float]
    hook_work: dict[str, float]
    hook_energy: dict[str, float]
    reactions: dict[str, np.ndarray]  # per motion: summed force (µN) on its dofs, per component
    initial_energy: float = 0.0  # KE + IE + stored energy at step 0 (the reference of the balance)
    internal_hooks: tuple[str, ...] = ()  # hooks acting between parts of the body (self-contact)

    @property
    def external_work(self) -> float:
        """Work done on the body by prescribed motions and hooks, plus what hooks store (pJ)."""
        return sum(self.motion_work.values()) + sum(self.hook_work.values()) + sum(self.hook_energy.values())

    @property
    def loading_work(self) -> float:
        """Work of the loading (pJ): prescribed motions, and hooks that load the body from outside
        (plates — with what their penalty stores —, fluid cavities); the work of densification."""
        return (sum(self.motion_work.values())
                + sum(self.hook_work[name] + self.hook_energy[name] for name in self.hook_work
                      if name not in self.internal_hooks))

    @property
    def contact_work(self) -> float:
        """Net work of the hooks internal to the body (pJ): the work of the self-contact forces plus
        what their penalties store. Zero for an exactly conservative contact; a node-to-segment
        penalty contact whose acting depth is ramped in (an engaging node) or dropped (a node past
        the wall) is not, and this is the energy it put in (taken out by the damping)."""
        return sum(self.hook_work[name] + self.hook_energy[name] for name in self.internal_hooks)

    @property
    def total_energy(self) -> float:
        """KE + IE + dissipation + stored hook energy − external work (pJ); constant when exact."""
        return (self.kinetic + self.internal + self.dissipated + sum(self.hook_energy.values())
                - self.external_work)

    @property
    def balance_error(self) -> float:
        """Change of :attr:`total_energy` since step 0 (pJ); zero for exact bookkeeping."""
        return self.total_energy - self.initial_energy

    @property
    def scale(self) -> float:
        """The largest energy in play (pJ), against which the balance error is judged."""
        return max(abs(self.kinetic), abs(self.internal), abs(self.external_work), abs(self.dissipated),
                   abs(self.initial_energy))


class EnergyAccounts:
    """This rank's running work sums and the reactions of the last step.

    ``motion_work`` and ``hook_work`` (one entry per motion and hook), ``dissipated`` and
    ``initial_energy`` (set by the first record, the reference of the balance) are what a
    checkpoint keeps (:meth:`state`).
    """

    def __init__(self, motion_names: Sequence[str], hook_names: Sequence[str],
                 internal_hooks: Sequence[str] = ()):
        self.motion_names = list(motion_names)
        self.hook_names = list(hook_names)
        self.internal_hooks = tuple(internal_hooks)
        self.motion_work = np.zeros(len(self.motion_names))
        self.hook_work = np.zeros(len(self.hook_names))
        self.dissipated = 0.0
        self.initial_energy: float | None = None
        self.reactions = [np.zeros(2) for _ in self.motion_names]

    def accumulate(self, weight: float, motion_power: np.ndarray, hook_power: np.ndarray,
                   dissipation_power: float) -> None:
        """Add ``weight`` (s) times this step's powers (µN·µm/s) to the work sums."""
        self.motion_work += weight * motion_power
        self.hook_work += weight * hook_power
        self.dissipated += weight * dissipation_power

    def record(self, comm: MPI.Comm, step: int, time: float, kinetic_local: float, internal: float,
               hook_energy_local: Sequence[float], motion_work: np.ndarray | None = None,
               hook_work: np.ndarray | None = None, dissipated: float | None = None) -> EnergyRecord:
        """The :class:`EnergyRecord` of this state (collective): local shares summed over ranks.

        ``internal`` is already summed; the work sums default to the accumulated ones (a record
        in the middle of a step passes them without the step's second half).
        """
        motion_work = self.motion_work if motion_work is None else motion_work
        hook_work = self.hook_work if hook_work is None else hook_work
        dissipated = self.dissipated if dissipated is None else dissipated
        local = np.concatenate([[kinetic_local, dissipated], motion_work, hook_work, hook_energy_local,
                                *self.reactions])
        sums = comm.allreduce(local, op=MPI.SUM)
        kinetic, dissipated = sums[0], sums[1]
        i = 2
        motion = {name: float(sums[i + k]) for k, name in enumerate(self.motion_names)}
        i += len(self.motion_names)
        hook = {name: float(sums[i + k]) for k, name in enumerate(self.hook_names)}
        i += len(self.hook_names)
        stored = {name: float(sums[i + k]) for k, name in enumerate(self.hook_names)}
        i += len(self.hook_names)
        reactions = {name: sums[i + 2 * k: i + 2 * k + 2].copy() for k, name in enumerate(self.motion_names)}
        record = EnergyRecord(step, time, float(kinetic), float(internal), float(dissipated), motion, hook, stored,
                              reactions, internal_hooks=self.internal_hooks)
        if self.initial_energy is None:
            self.initial_energy = record.total_energy
        record.initial_energy = self.initial_energy
        return record

    def state(self) -> np.ndarray:
        """[dissipated, initial energy (NaN before the first record), motion work…, hook work…]."""
        initial = np.nan if self.initial_energy is None else self.initial_energy
        return np.concatenate([[self.dissipated, initial], self.motion_work, self.hook_work])

    def load_state(self, accumulators: np.ndarray) -> None:
        """Restore what :meth:`state` gave."""
        acc = np.asarray(accumulators, dtype=float)
        self.dissipated = float(acc[0])
        self.initial_energy = None if np.isnan(acc[1]) else float(acc[1])
        self.motion_work[:] = acc[2:2 + len(self.motion_names)]
        self.hook_work[:] = acc[2 + len(self.motion_names):]
