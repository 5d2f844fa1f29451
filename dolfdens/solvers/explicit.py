"""Explicit central-difference dynamics on PETSc vectors (SPEC §4) — the hot path of dolfdens.

Algorithm (constant increment Δt, half-step velocities, as ABAQUS/Explicit)::

    f_n       = hooks(u_n, v_{n-½}) − f_int(u_n) − α M v_{n-½} − C_bv v_{n-½}
    v_{n+½}   = v_{n-½} + Δt M⁻¹ f_n            (prescribed dofs: (u_D(t_{n+1}) − u_n)/Δt)
    u_{n+1}   = u_n + Δt v_{n+½}                 (prescribed dofs: exactly u_D(t_{n+1}))

``f_int`` is ∫ P(u) : ∇w dX, by default from the compiled kernels of
:mod:`dolfdens.model.native_forces` (SVK or linear law with the bulk viscosity in one pass over the
owned cells, the inversion barrier over its watched cells), or with ``force_kernel="ufl"`` the
assembled UFL form (K u with K assembled once for the linear model); the two agree to round-off.
``hooks`` are contact and cavity forces that add into the same force vector through
:class:`ForceHook`. One step costs one pass of the kernel and two ghost exchanges (reverse add, then
forward) of the force vector, and a handful of whole-array numpy operations — no Python loop over
nodes.

Energies (SPEC §4), all in pJ per µm of depth, at the integer step n with v_n = (v_{n-½} + v_{n+½})/2:
kinetic ½ vₙᵀMvₙ; internal ∫ W(uₙ) dX (assembled exactly); work of each prescribed motion, of each
hook and of the damping forces accumulated as Σ Δt fₙ · vₙ; the balance error
KE + IE + dissipation − (work of motions + work of hooks).

Units: µm, s, MPa, µN, pJ, kg.
"""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Callable, Protocol, Sequence

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat, p2_element
from dolfdens.native import forces as native_forces
from dolfdens.native.update import CompiledUpdate
from dolfdens.errors import InputError, RunawayMotion, SimulationAborted
from dolfdens.log import get_logger
from dolfdens.model import materials
from dolfdens.model.mass import LumpedMass, cell_areas, lumped_mass, scaled_density
from dolfdens.solvers import stable

logger = get_logger("explicit")


# ------------------------------------------------------------------------------------------
# inputs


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
        Constitutive choices (SVK or linear, inversion barrier, quadrature degree).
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


class ForceHook(Protocol):
    """Something that adds forces into the stepper's force vector: contact, cavities, loads.

    ``compute`` returns local dof indices (owned and ghost, each at most once) and force values
    (µN) — partial contributions, which the stepper sums over ranks; ``stored_energy`` is the hook's local share of
    an energy it stores (penalty energy), ``omega2_bound(mass, ω²_material)`` its contribution to
    ω²_max for the stable increment (a penalty hook may cap its stiffness against ω²_material). ``state_dict``/``load_state_dict`` make it restartable; ``report`` gives per-output
    figures (collective).
    """

    name: str

    def compute(self, state: "StepState") -> tuple[np.ndarray, np.ndarray]: ...

    def stored_energy(self) -> float: ...

    def omega2_bound(self, mass: LumpedMass, omega2_material: float) -> float: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...

    def report(self) -> dict: ...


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
        total-Lagrangian kernel of :mod:`dolfdens.model.native_forces`, falling back to ``"ufl"``
        with a warning if it cannot be compiled) or ``"ufl"`` (dolfinx assembly of the UFL form).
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

    @property
    def external_work(self) -> float:
        """Work done on the body by prescribed motions and hooks, plus what hooks store (pJ)."""
        return sum(self.motion_work.values()) + sum(self.hook_work.values()) + sum(self.hook_energy.values())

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


# ------------------------------------------------------------------------------------------
# the stepper


class ExplicitSolver:
    """Central-difference stepper for a :class:`Body` with prescribed motions and force hooks.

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
        self.settings = settings or ExplicitSettings()
        self.motions = list(motions)
        self.hooks = list(hooks)
        self.failure_dir = pathlib.Path(failure_dir) if failure_dir is not None else None
        V = body.V
        self.V = V
        self.mesh = body.mesh
        self.comm = self.mesh.comm
        if V.dofmap.index_map_bs != 2:
            raise InputError("the explicit solver needs a 2-D vector displacement space")
        self.bs = 2
        self.n_owned = V.dofmap.index_map.size_local * self.bs
        self.n_local = (V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts) * self.bs
        self.n_cells = self.mesh.topology.index_map(self.mesh.topology.dim).size_local

        self.u = dolfinx.fem.Function(V, name="displacement")
        self.v = dolfinx.fem.Function(V, name="velocity")  # v_{n-1/2}
        self.force = dolfinx.fem.Function(V, name="force")
        self._force_vec = _compat.petsc_vec(self.force)
        self._u_vec = _compat.petsc_vec(self.u)
        self._v_vec = _compat.petsc_vec(self.v)
        self.reference_positions = V.tabulate_dof_coordinates()[:, :2].copy()
        self._cell_nodes = _compat.dofmap_array(V)
        self.time = 0.0
        self.step = 0

        dx = materials.measure(self.mesh, body.model)
        model = body.model
        self._linear = model.kind == "linear"
        self._watched = np.zeros(self.n_cells, dtype=bool)  # cells the inversion barrier is integrated on
        self._native = self._build_native_force() if self.settings.force_kernel == "native" else None
        self._native_barrier = None  # the compiled barrier over the watched cells (see _build_forms)
        self._update = _compiled_update() if self._native is not None else None
        self._K = None
        if self._linear:
            self._energy_form = dolfinx.fem.form(materials.strain_energy(self.u, body.stiffness, model, dx))
            self._force_form = None
            if self._native is None:
                self._linear_stiffness()
        else:
            self._build_forms()
        self._Ku = self._force_vec.duplicate() if self._linear and self._native is None else None  # K u (ufl kernel)

        # mass, with mass scaling
        areas = cell_areas(self.mesh)
        physical_density = np.broadcast_to(np.asarray(body.density, dtype=float), areas.shape).copy()
        element_dt = None
        if self.settings.target_time_increment is not None:
            element_dt = 2.0 / np.sqrt(self._element_omega2(physical_density * areas, include_ghosts=True))
        density = scaled_density(physical_density, element_dt, self.settings.mass_scaling_factor,
                                 self.settings.target_time_increment)
        self._density, self._physical_density, self._cell_areas = density, physical_density, areas
        self.mass: LumpedMass = lumped_mass(V, density, physical_density)
        self._m = _compat_array(self.mass.vector, self.n_local)
        self._m_inv = _compat_array(self.mass.inverse, self.n_local)
        self._element_mass = density * areas

        # damping
        self._C_bv = self._bulk_viscosity_matrix(density, areas) if self.settings.bulk_viscosity > 0 else None
        # the damping force: assembled on owned dofs (ufl kernel), or the native kernel's unassembled share
        self._damping_vec = self._force_vec.duplicate() if self._native is None else None
        self._damping_local = np.zeros(self.n_local) if self._native is not None else None
        if self._native is not None and self._C_bv is not None:
            self._native.set_viscosity(self._bulk_viscosity_coefficient(density, areas)[: self.n_cells])

        # accumulated local partial sums (summed over ranks at outputs)
        self._motion_work = np.zeros(len(self.motions))
        self._hook_work = np.zeros(len(self.hooks))
        self._dissipated = 0.0
        self._initial_energy = None  # set by the record of step 0
        self._largest_energy = 0.0
        self._reactions = [np.zeros(2) for _ in self.motions]
        self._owned_mask = np.zeros(self.n_local, dtype=bool)
        self._owned_mask[: self.n_owned] = True
        self._motion_owned = [m.dofs[m.dofs < self.n_owned] for m in self.motions]
        self._motion_owned_pos = [np.nonzero(m.dofs < self.n_owned)[0] for m in self.motions]
        self._buffers = {"a": np.empty(self.n_local), "v_mid": np.empty(self.n_local)}
        for motion in self.motions:
            if np.any(motion.dofs >= self.n_local) or np.any(motion.dofs < 0):
                raise InputError(f"prescribed motion {motion.name!r} has dofs outside the local range")
        self._jacobian_expression = None
        self._stretch_expression = None
        self._omega2_reference = None
        self._next_refresh = self.settings.reestimate_interval or 0
        self._warned_near_inversion = False
        self._last_good = None
        self.estimate = None
        dt = self.settings.time_increment
        if dt is None:
            self.estimate = self.estimate_time_increment()
            dt = round_increment(self.settings.safety * self.estimate["critical"])
        self.dt = float(dt)
        self._dt_previous = self.dt  # Δt_{n-1/2}; differs from Δt_{n+1/2} after a re-estimate
        self._estimate_ratio = (self.estimate["critical"] / self.estimate["element"]) if self.estimate else None
        self._apply_motions(self.u.x.array, 0.0)
        self._save_good_state()

    # ---------------------------------------------------------------- set-up helpers
    #: Cells whose smallest det F is below J₀ plus this margin carry the barrier's integral.
    BARRIER_WATCH_MARGIN = 0.25

    def _build_native_force(self):
        """The compiled internal force over the owned cells (None, with a warning, if unavailable)."""
        nodes = self._cell_nodes[: self.n_cells]
        try:
            return native_forces.internal_force(nodes, self.reference_positions[nodes], self._cell_stiffness()[: self.n_cells],
                                                self.body.model.quadrature_degree, self.body.model.kind)
        except native_forces.NativeKernelUnavailable as error:
            logger.warning(f"{error}; the internal force is assembled from UFL instead (force_kernel='ufl')")
            return None

    def _linear_stiffness(self) -> PETSc.Mat:
        """K of the linear law, assembled on first use (the ``ufl`` kernel's step, the global estimate)."""
        if self._K is None:
            du, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
            dx = materials.measure(self.mesh, self.body.model)
            K = dolfinx.fem.petsc.assemble_matrix(
                dolfinx.fem.form(materials.internal_force_form(du, w, self.body.stiffness, self.body.model, dx)))
            K.assemble()
            # 2 × 2 block storage: the same numbers, and K·u a third faster (a quarter of the indices)
            self._K = K.convert("baij") if K.getBlockSize() == self.bs else K
        return self._K

    def _build_forms(self) -> None:
        """The internal-force and energy forms, with the barrier integrated on the watched cells only.

        The barrier is zero above J₀ and costs a 6-point rule; it is integrated only on cells whose
        det F came within ``BARRIER_WATCH_MARGIN`` of J₀ at the last refresh of the increment
        (every ≤ 100 steps, and sooner while cells are crushed). All other cells pay for SVK alone.
        With the compiled kernel the barrier has a compiled kernel of its own over the watched cells
        (None while no cell of this rank is watched) and there is no force form.
        """
        model, stiffness = self.body.model, self.body.stiffness
        self._watched_here = bool(self._watched.any())
        tags = _compat.meshtags(self.mesh, self.mesh.topology.dim, np.arange(self.n_cells),
                                self._watched.astype(np.int32))
        # every cell integral of a form must carry the same subdomain data (dolfinx ≥ 0.8 asserts it)
        dx = materials.measure(self.mesh, model, subdomain_data=tags)
        w = ufl.TestFunction(self.V)
        barrier_dx = materials.barrier_measure(self.mesh, model, tags, 1)
        self._native_barrier = None
        if self._native is not None:
            self._force_form = None
            if self._watched_here and materials.has_barrier(model):
                cells = np.nonzero(self._watched)[0]
                nodes = self._cell_nodes[cells]
                self._native_barrier = native_forces.barrier_force(
                    nodes, self.reference_positions[nodes], self._barrier_modulus(self._cell_stiffness()[cells]),
                    model.barrier_quadrature_degree, model.barrier_j0)
        else:
            self._force_form = dolfinx.fem.form(materials.internal_force_form(self.u, w, stiffness, model, dx, barrier_dx))
        self._energy_form = dolfinx.fem.form(materials.strain_energy(self.u, stiffness, model, dx, barrier_dx))
        self._prepack_force_form()

    def _watch_barrier(self, J_min: np.ndarray) -> None:
        """Update the cells that carry the barrier (never drops a cell that is still watched below J₀)."""
        model = self.body.model
        if self._linear or model.barrier_j0 is None or model.barrier_factor <= 0:
            return
        watched = J_min < model.barrier_j0 + self.BARRIER_WATCH_MARGIN
        if self.comm.allreduce(not np.array_equal(watched, self._watched), op=MPI.LOR):
            self._watched = watched
            self._build_forms()

    def _prepack_force_form(self) -> None:
        """Pack the force form's coefficients once; each step then only refreshes u's columns.

        dolfinx packs every coefficient on every assembly; the stiffness field never changes, so
        the solver gathers u into its columns with one numpy ``take`` per integral. The gather is
        checked against dolfinx's own packing here, and the solver falls back to dolfinx packing if
        they differ (as they would for an element that needs dof transformations).
        """
        self._u_gathers = None
        if self._force_form is None:
            return
        self._constants = _compat.pack_constants(self._force_form)
        self._coefficients = _compat.pack_coefficients(self._force_form)
        columns = _compat.coefficient_columns(self._force_form, self.u)
        saved = self.u.x.array.copy()
        pattern = np.arange(self.u.x.array.size, dtype=float)  # shows any mix-up of rows or columns
        self.u.x.array[:] = pattern
        probe = _compat.pack_coefficients(self._force_form)
        self.u.x.array[:] = saved
        gathers = []
        for key, array in self._coefficients.items():
            cells = _compat.integration_cells(self._force_form, key)
            if len(cells) != array.shape[0]:
                return
            if len(cells) == 0:  # an integral over no cells on this rank (no watched cells yet)
                continue
            index = (self._cell_nodes[cells, :, None] * self.bs + np.arange(self.bs)).reshape(len(cells), -1)
            if index.shape[1] != columns.stop - columns.start or not np.array_equal(probe[key][:, columns], pattern[index]):
                return
            # write straight into the packed array's columns (mode="clip" lets take fill a strided view)
            gathers.append((index, array[:, columns]))
        self._u_gathers = gathers

    def _cell_stiffness(self) -> np.ndarray:
        Q = self.body.stiffness.function_space
        cell_dofs = _compat.dofmap_array(Q)[:, 0]
        return self.body.stiffness.x.array.reshape(-1, 9)[cell_dofs].reshape(-1, 3, 3)

    def _cell_node_positions(self, deformed: bool) -> np.ndarray:
        x = self.reference_positions
        if deformed:
            x = x + self.u.x.array.reshape(-1, 2)
        return x[self._cell_nodes]

    def _element_omega2(self, element_mass: np.ndarray, deformed: bool = False, include_ghosts: bool = False) -> np.ndarray:
        n = len(self._cell_nodes) if include_ghosts else self.n_cells
        positions = self._cell_node_positions(deformed)[:n]
        stiffness = self._cell_stiffness()[:n]
        if deformed and not include_ghosts and not self._linear:
            J_min, lam2 = self._distortion()
            stiffness = self._effective_stiffness(stiffness, J_min, lam2)
        return stable.element_omega2(positions, stiffness, element_mass[:n], self.body.model.quadrature_degree)

    def _distortion(self) -> tuple[np.ndarray, np.ndarray]:
        """Smallest det F and largest squared principal stretch λ² of every owned cell (over its points)."""
        if self._stretch_expression is None:
            F = materials.deformation_gradient(self.u)
            self._stretch_expression = dolfinx.fem.Expression(ufl.as_vector([ufl.det(F), ufl.tr(F.T * F)]),
                                                              self._evaluation_points())
        cells = np.arange(self.n_cells, dtype=np.int32)
        values = _compat.eval_expression(self._stretch_expression, self.mesh, cells).reshape(self.n_cells, -1, 2)
        J = np.maximum(values[..., 0], 1e-6)
        trace = values[..., 1]
        # largest eigenvalue of FᵀF (2 × 2): tr/2 + sqrt(tr²/4 − J²)
        lam2 = (0.5 * trace + np.sqrt(np.maximum(0.25 * trace ** 2 - J ** 2, 0.0))).max(axis=1)
        return J.min(axis=1), lam2

    def _effective_stiffness(self, stiffness: np.ndarray, J_min: np.ndarray, lam2: np.ndarray) -> np.ndarray:
        """Per-cell stiffness that bounds the current tangent, for the element estimate on a deformed mesh.

        SVK's tangent grows like λ²_max C in stretched material (λ the largest principal stretch);
        below J₀ the inversion barrier adds a volumetric tangent κ_b (1 − ln(J/J₀)) (its bulk
        modulus in the current configuration). Both use the extreme value over the cell's points.
        """
        effective = stiffness * np.maximum(lam2, 1.0)[:, None, None]
        model = self.body.model
        if model.barrier_j0 is not None and model.barrier_factor > 0:
            kappa = self._barrier_modulus(stiffness)
            extra = np.where(J_min < model.barrier_j0, kappa * (1.0 - np.log(J_min / model.barrier_j0)), 0.0)
            volumetric = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
            effective = effective + extra[:, None, None] * volumetric
        return effective

    def _barrier_modulus(self, stiffness: np.ndarray) -> np.ndarray:
        """κ of the inversion barrier per cell (MPa): the factor times the plane bulk modulus of (n, 3, 3) C."""
        return self.body.model.barrier_factor * materials.bulk_modulus(np.moveaxis(stiffness, 0, -1))

    def refresh_time_increment(self) -> float:
        """Cheap re-estimate of Δt on the deformed mesh, and variable mass scaling to the target increment.

        Cells that are distorted (det F < 0.85 or λ² > 1.3) get their element estimate recomputed on
        the current geometry with a tangent-bounding stiffness; the others scale their initial
        estimate by λ². With a target increment, any cell whose increment fell below it gets its
        density raised to restore it (ABAQUS's variable mass scaling; mass is only ever added, and
        the added mass is reported). The result is scaled by the initial ratio of the global to the
        element estimate. Returns the new Δt (s).
        """
        if not self.comm.allreduce(bool(np.isfinite(self.u.x.array).all()), op=MPI.LAND):
            self.check_health()  # the motion blew up since the last check: abort, naming where
        J_min, lam2 = self._distortion()
        self._watch_barrier(J_min)
        # crushed cells stiffen fast (the barrier): look again sooner while any is below J = 0.5
        crushed = self.comm.allreduce(bool(len(J_min) and J_min.min() < 0.5), op=MPI.LOR)
        interval = self.settings.reestimate_interval
        self._next_refresh = self.step + (max(interval // 5, 1) if crushed else interval)
        omega2 = self._omega2_reference * np.maximum(lam2, 1.0)
        distorted = np.nonzero((J_min < 0.85) | (lam2 > 1.3))[0]
        if len(distorted):
            positions = self._cell_node_positions(deformed=True)[distorted]
            stiffness = self._effective_stiffness(self._cell_stiffness()[distorted], J_min[distorted], lam2[distorted])
            omega2[distorted] = stable.element_omega2(positions, stiffness, self._element_mass[distorted],
                                                      self.body.model.quadrature_degree)
        target = self.settings.target_time_increment
        if target is not None:
            dt_cell = 2.0 / np.sqrt(omega2)
            low = dt_cell < target
            if self.comm.allreduce(bool(low.any()), op=MPI.LOR):
                scale = np.where(low, (target / dt_cell) ** 2, 1.0)
                self._density[: self.n_cells] *= scale
                self._element_mass = self._density * self._cell_areas  # recomputed, not scaled: restarts match
                self._omega2_reference /= scale
                omega2 /= scale
                self._rebuild_mass()
        omega2_max = stable.global_max(self.comm, omega2)
        hooks = self._hooks_omega2(omega2_max)
        ratio = self._estimate_ratio if self._estimate_ratio is not None else 1.0
        element = stable.critical_time_increment(omega2_max, hooks) * self.estimate.get("damping_factor", 1.0)
        self.estimate = dict(self.estimate, critical=element * ratio, element=element)
        self.dt = round_increment(self.settings.safety * self.estimate["critical"])
        return self.dt

    def _rebuild_mass(self) -> None:
        self.mass = lumped_mass(self.V, self._density, self._physical_density)
        self._m = _compat_array(self.mass.vector, self.n_local)
        self._m_inv = _compat_array(self.mass.inverse, self.n_local)

    def _evaluation_points(self) -> np.ndarray:
        """Quadrature points and the six nodes of the reference triangle."""
        return p2_element.evaluation_points(self.body.model.quadrature_degree)

    def _bulk_viscosity_coefficient(self, density: np.ndarray, areas: np.ndarray) -> np.ndarray:
        """η = b₁ ρ c_d L_e per local cell (µN·s/µm²): c_d from the mean of C11 and C22, L_e = √(2 A_e)."""
        stiffness = self._cell_stiffness()
        speed = np.sqrt(0.5 * (stiffness[:, 0, 0] + stiffness[:, 1, 1]) / density)
        length = np.sqrt(2.0 * areas)
        return self.settings.bulk_viscosity * density * speed * length

    def _bulk_viscosity_matrix(self, density: np.ndarray, areas: np.ndarray) -> PETSc.Mat:
        """C_bv with f = −C_bv v: ∫ b₁ ρ c_d L_e div(v) div(w) dX (ABAQUS-like linear bulk viscosity).

        The native kernel applies the same form cell by cell; the matrix serves the ``ufl`` kernel
        and the damping bound of the stable increment.
        """
        Q = _compat.function_space(self.mesh, "DG", 0)
        coefficient = dolfinx.fem.Function(Q)
        coefficient.x.array[:] = self._bulk_viscosity_coefficient(density, areas)
        du, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        dx = materials.measure(self.mesh, self.body.model)
        C = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(coefficient * ufl.div(du) * ufl.div(w) * dx))
        C.assemble()
        return C

    def stiffness_matrix(self, deformed: bool = True) -> PETSc.Mat:
        """Tangent stiffness of the internal force at the current state (linear: K)."""
        if self._linear:
            return self._linear_stiffness()
        du, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        dx = materials.measure(self.mesh, self.body.model)
        if deformed:
            residual = materials.internal_force_form(self.u, w, self.body.stiffness, self.body.model, dx)
            tangent = ufl.derivative(residual, self.u, du)
        else:
            linear_model = dataclasses.replace(self.body.model, kind="linear")
            tangent = materials.internal_force_form(du, w, self.body.stiffness, linear_model, dx)
        K = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(tangent))
        K.assemble()
        return K

    def estimate_time_increment(self, deformed: bool = False) -> dict:
        """Estimate the critical increment (s) by elements and, if chosen, globally.

        Call again with ``deformed=True`` when the mesh has deformed a lot: the element estimate
        then uses the current node positions and the global one the current tangent stiffness.
        Returns a dict with ``element``, ``global`` (or None), ``hooks_omega2``, ``critical``.
        """
        cell_omega2 = self._element_omega2(self._element_mass, deformed)
        if not deformed:
            self._omega2_reference = cell_omega2
        omega2_element = stable.global_max(self.comm, cell_omega2)
        hooks_omega2 = self._hooks_omega2(omega2_element)
        result = {"element": stable.critical_time_increment(omega2_element, hooks_omega2),
                  "global": None, "hooks_omega2": hooks_omega2, "power_iterations": None}
        omega2 = omega2_element
        if self.settings.estimate == "global":
            start = stable.rough_start_vector(self.reference_positions[: self.n_owned // self.bs], self.bs)
            power = stable.power_iteration_omega2(self.stiffness_matrix(deformed), self.mass.inverse, start)
            result["global"] = stable.critical_time_increment(power.omega2, hooks_omega2)
            result["power_iterations"] = power.iterations
            result["critical"] = result["global"]
            omega2 = power.omega2
        else:
            result["critical"] = result["element"]
        # damping lowers the limit: Δt = (2/ω)(sqrt(1 + ξ²) − ξ) with ξ ≤ γ/(2ω), γ = λ_max(M⁻¹C)
        gamma = self.settings.mass_damping
        if self._C_bv is not None:
            start = stable.rough_start_vector(self.reference_positions[: self.n_owned // self.bs], self.bs)
            gamma += stable.power_iteration_omega2(self._C_bv, self.mass.inverse, start, rtol=1e-4).omega2
        xi = gamma / (2.0 * np.sqrt(omega2 + hooks_omega2))
        result["damping_ratio_bound"] = xi
        factor = np.sqrt(1.0 + xi ** 2) - xi
        result["damping_factor"] = factor
        for key in ("element", "global", "critical"):
            if result[key] is not None:
                result[key] *= factor
        return result

    def _hooks_omega2(self, omega2_material: float) -> float:
        """The largest ω² bound of the force hooks (collective)."""
        local = max([h.omega2_bound(self.mass, omega2_material) for h in self.hooks], default=0.0)
        return self.comm.allreduce(local, op=MPI.MAX)

    def update_time_increment(self, cheap: bool = False) -> float:
        """Re-estimate on the deformed configuration and take ``safety`` × the new critical increment.

        ``cheap`` uses the element-by-element estimate only, scaled by the initial ratio of the
        global to the element estimate (no power iteration). Returns the new Δt (s).
        """
        if cheap and self._estimate_ratio is not None:
            return self.refresh_time_increment()
        else:
            self.estimate = self.estimate_time_increment(deformed=True)
        self.dt = round_increment(self.settings.safety * self.estimate["critical"])
        return self.dt

    # ---------------------------------------------------------------- one step
    def _apply_motions(self, u: np.ndarray, t: float) -> None:
        for motion in self.motions:
            u[motion.dofs] = motion.displacement(t)

    def positions(self) -> np.ndarray:
        """Current node positions X + u (local nodes, owned and ghost), µm."""
        return self.reference_positions + self.u.x.array.reshape(-1, 2)

    def _assemble_forces(self, state: StepState) -> list[tuple[np.ndarray, np.ndarray]]:
        f = self.force.x.array
        f[:] = 0.0
        if self._native is not None:
            if self._C_bv is not None:  # internal and bulk-viscosity forces in one pass over the cells
                self._damping_local[:] = 0.0
                self._native.subtract(self.u.x.array, f, self.v.x.array, self._damping_local)
            else:
                self._native.subtract(self.u.x.array, f)
            if self._native_barrier is not None:  # over the watched cells only
                self._native_barrier.subtract(self.u.x.array, f)
        elif not self._linear:
            self._assemble_force_form()
            np.negative(f, out=f)
        contributions = []
        for hook in self.hooks:
            try:
                dofs, values = hook.compute(state)
            except RunawayMotion as error:
                # every rank sees the same replicated contact surface, so every rank gets here
                self._abort(f"NaN/Inf or runaway displacement ({error}; the increment may be unstable)")
            contributions.append((dofs, values))
            if len(dofs):
                f[dofs] += values  # dofs are unique within a hook
        self._force_vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self._linear and self._native is None:
            self._K.mult(self._u_vec, self._Ku)
            self._force_vec.axpy(-1.0, self._Ku)
        if self._native is not None:
            # the bulk viscosity is in f already (and its local share in _damping_local)
            if self.settings.mass_damping > 0:
                owned = slice(0, self.n_owned)
                mass_damping = self.settings.mass_damping * self._m[owned] * self.v.x.array[owned]
                if self._C_bv is None:
                    self._damping_local[:] = 0.0
                self._damping_local[owned] += mass_damping
                f[owned] -= mass_damping
        elif self.settings.mass_damping > 0 or self._C_bv is not None:
            damping = self._damping_vec
            if self._C_bv is not None:
                self._C_bv.mult(self._v_vec, damping)
            else:
                damping.zeroEntries()
            if self.settings.mass_damping > 0:
                damping.array[:] += self.settings.mass_damping * self._m[: self.n_owned] * self.v.x.array[: self.n_owned]
            self._force_vec.axpy(-1.0, damping)
        self._force_vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        return contributions

    def _assemble_force_form(self) -> None:
        """Add the assembled force form into the force vector (u gathered into prepacked columns)."""
        if self._u_gathers is not None:
            u = self.u.x.array
            for index, view in self._u_gathers:
                np.take(u, index, out=view, mode="clip")
            dolfinx.fem.petsc.assemble_vector(self._force_vec, self._force_form, self._constants, self._coefficients)
        else:
            dolfinx.fem.petsc.assemble_vector(self._force_vec, self._force_form)

    def advance(self, record_energy: bool = False) -> EnergyRecord | None:
        dt = self.dt
        # Δt_n for the velocity update: the mean of the half-step increments around t_n
        dt_velocity = 0.5 * (self._dt_previous + dt)
        u = self.u.x.array
        v = self.v.x.array
        state = StepState(self.step, self.time, dt, u, v, self.reference_positions)
        contributions = self._assemble_forces(state)
        f = self.force.x.array
        buffers = self._buffers
        acceleration, v_mid = buffers["a"], buffers["v_mid"]
        v_old_prescribed = [v[m.dofs] for m in self.motions]
        # v_mid = v_{n-1/2} + Δt_n/2 a;  v_{n+1/2} = 2 v_mid − v_{n-1/2}
        if self._update is not None:
            self._update.velocity(f, self._m_inv, 0.5 * dt_velocity, v, v_mid)
        else:
            np.multiply(f, self._m_inv, out=acceleration)
            np.multiply(acceleration, 0.5 * dt_velocity, out=v_mid)
            v_mid += v
            v *= -1.0
            v += v_mid
            v += v_mid
        t_next = self.time + dt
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
            reaction = self._m[owned] * 2.0 * (v_mid[owned] - v_old_m[self._motion_owned_pos[k]]) / dt_velocity - f[owned]
            motion_power[k] = float(np.dot(reaction, v_mid[owned]))
            comp = owned % 2
            self._reactions[k] = np.array([reaction[comp == 0].sum(), reaction[comp == 1].sum()])
        hook_power = np.array([float(np.dot(values, v_mid[dofs])) if len(dofs) else 0.0
                               for dofs, values in contributions])
        dissipation_power = 0.0
        if self.settings.mass_damping > 0 or self._C_bv is not None:
            if self._native is not None:
                # unassembled shares on owned and ghost dofs: their sum over ranks is the power
                dissipation_power = float(np.dot(self._damping_local, v_mid))
            else:
                dissipation_power = float(np.dot(self._damping_vec.array, v_mid[: self.n_owned]))
        # trapezoid: the first step counts half, and a record at step n leaves out the half of
        # step n that lies after t_n
        weight = 0.5 * dt if self.step == 0 else dt_velocity
        self._motion_work += weight * motion_power
        self._hook_work += weight * hook_power
        self._dissipated += weight * dissipation_power
        record = None
        if record_energy:
            half = 0.5 * dt
            record = self._energy_record(v_mid, self._motion_work - half * motion_power,
                                         self._hook_work - half * hook_power,
                                         self._dissipated - half * dissipation_power)
        if self._update is not None:
            self._update.position(v, dt, u)
        else:
            np.multiply(v, dt, out=acceleration)  # reuse the buffer: dt · v_{n+1/2}
            u += acceleration
        for motion, target in zip(self.motions, u_next_prescribed):
            u[motion.dofs] = target
        self.time = t_next
        self.step += 1
        self._dt_previous = dt
        return record

    # ---------------------------------------------------------------- energies and checks
    def _energy_record(self, v_mid: np.ndarray, motion_work: np.ndarray | None = None,
                       hook_work: np.ndarray | None = None, dissipated: float | None = None) -> EnergyRecord:
        comm = self.comm
        owned = slice(0, self.n_owned)
        motion_work = self._motion_work if motion_work is None else motion_work
        hook_work = self._hook_work if hook_work is None else hook_work
        dissipated = self._dissipated if dissipated is None else dissipated
        kinetic_local = 0.5 * float(np.dot(self._m[owned] * v_mid[owned], v_mid[owned]))
        internal = comm.allreduce(dolfinx.fem.assemble_scalar(self._energy_form), op=MPI.SUM)
        local = np.concatenate([[kinetic_local, dissipated], motion_work, hook_work,
                                [h.stored_energy() for h in self.hooks], *self._reactions])
        sums = comm.allreduce(local, op=MPI.SUM)
        kinetic, dissipated = sums[0], sums[1]
        i = 2
        motion_work = {m.name: float(sums[i + k]) for k, m in enumerate(self.motions)}
        i += len(self.motions)
        hook_work = {h.name: float(sums[i + k]) for k, h in enumerate(self.hooks)}
        i += len(self.hooks)
        hook_energy = {h.name: float(sums[i + k]) for k, h in enumerate(self.hooks)}
        i += len(self.hooks)
        reactions = {m.name: sums[i + 2 * k: i + 2 * k + 2].copy() for k, m in enumerate(self.motions)}
        record = EnergyRecord(self.step, self.time, float(kinetic), float(internal), float(dissipated),
                              motion_work, hook_work, hook_energy, reactions)
        if self._initial_energy is None:
            self._initial_energy = record.total_energy
        record.initial_energy = self._initial_energy
        return record

    def _jacobian_at_points(self) -> np.ndarray:
        """det F at the quadrature points and the six nodes of every owned cell, (cells, points)."""
        if self._jacobian_expression is None:
            J = ufl.det(materials.deformation_gradient(self.u))
            self._jacobian_expression = dolfinx.fem.Expression(J, self._evaluation_points())
        cells = np.arange(self.n_cells, dtype=np.int32)
        return _compat.eval_expression(self._jacobian_expression, self.mesh, cells).reshape(self.n_cells, -1)

    def describe_cell(self, cell: int) -> str:
        """'tracheid 12 at (x, y) µm' or 'CML at ...' for a local cell (positions are current)."""
        from dolfdens.meshing import tags

        centre = self._cell_node_positions(deformed=True)[cell].mean(axis=0)
        where = f"cell {cell}"
        if self.body.cell_tags is not None:
            tag_values = np.asarray(self.body.cell_tags.values)
            tag_cells = np.asarray(self.body.cell_tags.indices)
            match = np.nonzero(tag_cells == cell)[0]
            if len(match):
                value = int(tag_values[match[0]])
                where = f"tracheid {tags.tracheid_id(value)}" if tags.is_tracheid_tag(value) else "the CML"
        if not np.all(np.isfinite(centre)):  # the motion blew up there: say where it was
            centre = self._cell_node_positions(deformed=False)[cell].mean(axis=0)
            return f"{where} at ({centre[0]:.2f}, {centre[1]:.2f}) µm in the undeformed section"
        return f"{where} at ({centre[0]:.2f}, {centre[1]:.2f}) µm"

    def check_health(self) -> None:
        """Stop the run on NaN/Inf or an inverted element, naming step, time and place.

        The last good state is saved to ``failure_dir`` (if set) before :class:`SimulationAborted`
        is raised on every rank.
        """
        finite = bool(np.isfinite(self.u.x.array).all() and np.isfinite(self.v.x.array).all())
        problem = None
        if finite:
            J = self._jacobian_at_points()
            J_min_cell = J.min(axis=1) if len(J) else np.zeros(0)
            self._watch_barrier(J_min_cell)
            local_min = float(J_min_cell.min()) if len(J_min_cell) else np.inf
            worst = self.comm.allreduce((local_min, self.comm.rank), op=MPI.MINLOC)
            if worst[0] <= self.settings.min_jacobian:
                place = None
                if self.comm.rank == worst[1]:
                    place = self.describe_cell(int(np.argmin(J_min_cell)))
                place = self.comm.bcast(place, root=worst[1])
                problem = (f"element inverted (det F = {worst[0]:.3g} ≤ {self.settings.min_jacobian:g}) "
                           f"in {place}")
            elif worst[0] < self.settings.warn_jacobian and not self._warned_near_inversion:
                place = self.describe_cell(int(np.argmin(J_min_cell))) if self.comm.rank == worst[1] else None
                place = self.comm.bcast(place, root=worst[1])
                logger.warning(f"step {self.step}, t = {self.time:.6g} s: near-inverted element "
                               f"(det F = {worst[0]:.3g}) in {place}")
                self._warned_near_inversion = True
        all_finite = self.comm.allreduce(finite, op=MPI.LAND)
        if not all_finite:
            bad_rank = self.comm.allreduce(self.comm.rank if not finite else self.comm.size, op=MPI.MIN)
            place = None
            if self.comm.rank == bad_rank:
                bad_dof = int(np.nonzero(~np.isfinite(self.u.x.array) | ~np.isfinite(self.v.x.array))[0][0])
                node = bad_dof // 2
                cell = int(np.nonzero((self._cell_nodes == node).any(axis=1))[0][0])
                place = self.describe_cell(cell) if cell < self.n_cells else f"node {node}"
            place = self.comm.bcast(place, root=bad_rank)
            problem = f"NaN/Inf in the displacement or velocity near {place} (the increment may be unstable)"
        if problem is not None:
            self._abort(problem)
        self._save_good_state()

    def check_energy(self, record: EnergyRecord) -> None:
        """Abort when the energy balance error exceeds the tolerance of the largest energy so far."""
        self._largest_energy = max(self._largest_energy, record.scale)
        tolerance = self.settings.energy_balance_tolerance
        scale = self._largest_energy
        if tolerance is None or scale < self.settings.energy_floor or record.step < self.settings.energy_check_after:
            return
        if abs(record.balance_error) > tolerance * scale:
            self._abort(f"energy balance error {record.balance_error:.4g} pJ is {abs(record.balance_error) / scale:.1%} "
                        f"of the largest energy ({scale:.4g} pJ), above the {tolerance:.0%} allowed")

    def _abort(self, problem: str) -> None:
        message = f"step {self.step}, t = {self.time:.6g} s: {problem}"
        if self.failure_dir is not None and self._last_good is not None:
            good = self._last_good
            self.save_checkpoint(self.failure_dir, state=good)
            message += f"; last good state (step {good['step']}, t = {good['time']:.6g} s) saved to {self.failure_dir}"
        raise SimulationAborted(message, step=self.step, time=self.time)

    # ---------------------------------------------------------------- state, checkpoints
    def state(self) -> dict:
        """A copy of everything needed to continue bit-for-bit (this rank's part)."""
        return {"step": self.step, "time": self.time, "dt": self.dt, "dt_previous": self._dt_previous,
                "next_refresh": self._next_refresh,
                "watched": self._watched.astype(np.float64),
                "u": self.u.x.array.copy(), "v": self.v.x.array.copy(),
                "positions": self.reference_positions,  # identifies this rank's part of the mesh
                "density": self._density.copy(),
                "omega2_reference": (np.zeros(0) if self._omega2_reference is None else self._omega2_reference.copy()),
                "accumulators": np.concatenate([[self._dissipated, np.nan if self._initial_energy is None
                                                 else self._initial_energy], self._motion_work, self._hook_work]),
                "hooks": [h.state_dict() for h in self.hooks]}

    def load_state(self, state: dict) -> None:
        same = state["u"].shape == self.u.x.array.shape
        if same and "positions" in state:
            same = np.array_equal(np.asarray(state["positions"]), self.reference_positions)
        if not self.comm.allreduce(same, op=MPI.LAND):
            raise InputError("the checkpoint does not match this mesh partition: it was written for other "
                             "nodes on some rank (another mesh, or the mesh partitioned differently)")
        self.step, self.time, self.dt = int(state["step"]), float(state["time"]), float(state["dt"])
        self._dt_previous = float(state.get("dt_previous", self.dt))
        self._next_refresh = int(state.get("next_refresh", self._next_refresh))
        if "watched" in state and not self._linear:
            watched = np.asarray(state["watched"]) > 0.5
            if not np.array_equal(watched, self._watched):
                self._watched = watched
                self._build_forms()
        self.u.x.array[:] = state["u"]
        self.v.x.array[:] = state["v"]
        if "density" in state and not np.array_equal(state["density"], self._density):
            self._density = np.asarray(state["density"], dtype=float).copy()
            self._element_mass = self._density * self._cell_areas
            self._rebuild_mass()
        if "omega2_reference" in state and len(state["omega2_reference"]):
            self._omega2_reference = np.asarray(state["omega2_reference"], dtype=float).copy()
        acc = np.asarray(state["accumulators"], dtype=float)
        self._dissipated = float(acc[0])
        self._initial_energy = None if np.isnan(acc[1]) else float(acc[1])
        self._motion_work[:] = acc[2:2 + len(self.motions)]
        self._hook_work[:] = acc[2 + len(self.motions):]
        for hook, hook_state in zip(self.hooks, state["hooks"]):
            hook.load_state_dict(hook_state)
        self._save_good_state()

    def _save_good_state(self) -> None:
        self._last_good = self.state()

    def save_checkpoint(self, directory: str | pathlib.Path, state: dict | None = None) -> pathlib.Path:
        """Write the state (this one, or ``state``) to ``directory`` (collective); see :mod:`.checkpoint`."""
        from dolfdens.solvers import checkpoint

        return checkpoint.write(directory, self.comm, state if state is not None else self.state())

    def load_checkpoint(self, directory: str | pathlib.Path) -> None:
        """Continue from a checkpoint written on the same number of ranks (collective)."""
        from dolfdens.solvers import checkpoint

        self.load_state(checkpoint.read(directory, self.comm, n_hooks=len(self.hooks)))

    # ---------------------------------------------------------------- driving
    def run(self, n_steps: int | None = None, t_end: float | None = None, output_every: int | None = None,
            callback: Callable[["ExplicitSolver", EnergyRecord], None] | None = None,
            progress=None) -> list[EnergyRecord]:
        """Advance ``n_steps`` steps or until ``t_end`` (s); returns the energy records of output steps.

        Output steps (every ``output_every`` steps, and the last) compute energies, check the
        energy balance and call ``callback(solver, record)``; health checks run every
        ``settings.health_interval`` steps and at outputs.
        """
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
            return max(int(np.ceil((t_end - self.time) / self.dt - 1e-9)), 0)

        while remaining() > 0:
            # the refresh comes first in a step, so that a state saved after a step (a checkpoint, or
            # the last good state of a health check) continues exactly as the run would have
            if (self.settings.reestimate_interval and self.settings.time_increment is None
                    and self.step >= self._next_refresh):
                self.refresh_time_increment()
                if remaining() <= 0:
                    break
            output = ((output_every is not None and self.step % output_every == 0) or remaining() == 1
                      or self._initial_energy is None)
            record = self.advance(record_energy=output)
            if self.step % interval == 0 or record is not None:
                self.check_health()
            if record is not None:
                records.append(record)
                self.check_energy(record)
                if callback is not None:
                    callback(self, record)
            if progress is not None:
                progress.update(self.step)
        return records

    def energy(self) -> EnergyRecord:
        """Energies at the current state without stepping (velocity taken as v_{n-½})."""
        return self._energy_record(self.v.x.array)


def _compiled_update() -> CompiledUpdate | None:
    """The compiled update, or None (numpy does it) if it cannot be compiled."""
    try:
        return CompiledUpdate.load()
    except native_forces.NativeKernelUnavailable as error:
        logger.warning(f"{error}; the central-difference update runs in numpy")
        return None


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


def _compat_array(vec: PETSc.Vec, n_local: int) -> np.ndarray:
    """Owned and ghost values of a ghosted PETSc vector as a plain numpy copy."""
    with vec.localForm() as local:
        values = local.array.copy()
    if len(values) != n_local:
        raise RuntimeError("ghosted vector has an unexpected local size")
    return values
