"""What a solver is given: the body, the prescribed motions, the force hooks, and the state a hook sees.

Plain data shared by the explicit stepper (:mod:`.explicit`), the implicit solvers
(:mod:`.implicit`) and what builds on them (contact, cavities, homogenization, protocols).
Units: µm, s, MPa, µN, kg (per µm of depth).
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Protocol

import numpy as np

import dolfinx
import dolfinx.fem
from dolfdens.model import materials
from dolfdens.model.mass import LumpedMass


@dataclasses.dataclass
class Body:
    """What is being moved: displacement space, per-cell stiffness and density, material model.

    Attributes
    ----------
    V
        P2 vector displacement space (6-node triangles).
    stiffness
        DG0 tensor Function of shape (3, 3): Voigt stiffness per cell in tissue axes (MPa).
    density
        Physical density per local cell (owned and ghost) or one value (kg/µm³).
    model
        Constitutive choices (wall law, inversion barrier, quadrature degree).
    cell_tags
        Optional cell tags, used to name the tracheid in health-check messages.
    """

    V: dolfinx.fem.FunctionSpace
    stiffness: dolfinx.fem.Function
    density: np.ndarray | float
    model: materials.MaterialModel = dataclasses.field(default_factory=materials.MaterialModel)
    cell_tags: object | None = None

    @property
    def mesh(self) -> dolfinx.mesh.Mesh:
        return self.V.mesh


@dataclasses.dataclass
class PrescribedMotion:
    """A displacement prescribed on a set of dofs (a node set, one or both components).

    Attributes
    ----------
    name
        Label in reports (e.g. ``"top_x"``).
    dofs
        Local dof indices into the flat displacement array (node · 2 + component), owned and ghost,
        as ``dolfinx.fem.locate_dofs_topological`` on a sub-space gives them.
    displacement
        t (s) → displacement of those dofs (µm): a scalar for all, or an array aligned with ``dofs``.
    """

    name: str
    dofs: np.ndarray
    displacement: Callable[[float], np.ndarray | float]


class StepState:
    """What a hook sees at step n: time, displacement u_n, velocity v_{n-½}, current positions.

    ``displacement`` and ``velocity`` are the solver's own arrays (owned and ghost entries), not
    copies: hooks read them and must not write to them. ``positions`` (X + u_n per local node, µm)
    is computed on first access.
    """

    def __init__(self, step: int, time: float, time_increment: float, displacement: np.ndarray,
                 velocity: np.ndarray, reference_positions: np.ndarray):
        self.step = step
        self.time = time
        self.time_increment = time_increment
        self.displacement = displacement
        self.velocity = velocity
        self._reference = reference_positions
        self._positions = None

    @property
    def positions(self) -> np.ndarray:
        if self._positions is None:
            self._positions = self._reference + self.displacement.reshape(-1, 2)
        return self._positions


class ForceHook(Protocol):
    """Something that adds forces into the stepper's force vector: contact, cavities, loads.

    ``compute`` returns local dof indices (owned and ghost, each at most once) and force values
    (µN) — partial contributions, which the stepper sums over ranks; ``stored_energy`` is the
    hook's local share of an energy it stores (penalty energy), ``omega2_bound(mass, ω²_material)``
    its contribution to ω²_max for the stable increment (a penalty hook may cap its stiffness
    against ω²_material). ``state_dict``/``load_state_dict`` make it restartable; ``report`` gives
    per-output figures (collective). A hook whose forces act between parts of the body (a
    self-contact) sets ``internal = True``: its net work — the work of its forces plus what it
    stores — is then what the contact scheme put in or took out, not work of the loading
    (:attr:`dolfdens.solvers.energies.EnergyRecord.loading_work`); a hook without the attribute
    loads the body.
    """

    name: str

    def compute(self, state: StepState) -> tuple[np.ndarray, np.ndarray]: ...

    def stored_energy(self) -> float: ...

    def omega2_bound(self, mass: LumpedMass, omega2_material: float) -> float: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...

    def report(self) -> dict: ...
