"""The internal and damping forces of the walls in the explicit step, behind one small interface.

Two paths compute the same forces (they agree to round-off; the tests check it):

* :class:`CompiledForces` (``force_kernel="native"``, the default): the compiled total-Lagrangian
  kernel of :mod:`dolfdens.native.forces` over the owned cells — the wall law and the bulk
  viscosity in one pass, the inversion barrier over its watched cells;
* :class:`AssembledForces` (``force_kernel="ufl"``): dolfinx assembly of the UFL forms of
  :mod:`dolfdens.model.materials` (K u with K assembled once for the linear law), the damping from
  its assembled matrix.

A step asks a path for two things, on either side of the reverse ghost exchange of the force
vector: :meth:`WallForces.subtract_local` (contributions to owned and ghost dofs, summed over ranks
by the exchange) and :meth:`WallForces.subtract_owned` (contributions to owned dofs only). The
path also owns what depends on the law: the strain-energy form, the cells that carry the inversion
barrier, and the tangent stiffness for the stable increment.

Damping (docs/mechanics.md, "Central-difference stepper"): mass-proportional f = −α M v and a linear bulk viscosity
f = −∫ η div v div w dX with η = b₁ ρ c_d L_e (as ABAQUS/Explicit's linear bulk viscosity), lowered in
badly shaped cells so that none is damped more than twice as strongly, relative to its critical
damping, as a regular cell.

Units: µm, s, MPa, µN, kg, pJ (per µm of depth).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat
from dolfdens.log import get_logger
from dolfdens.model import materials
from dolfdens.model.dofs import node_dofs
from dolfdens.native import forces as native_forces
from dolfdens.native.loader import on_every_rank
from dolfdens.solvers.problem import Body

logger = get_logger("explicit")

#: Cells whose smallest det F is below J₀ plus this margin carry the barrier's integral.
BARRIER_WATCH_MARGIN = 0.25


@dataclasses.dataclass
class Damping:
    """The damping of the step.

    Attributes
    ----------
    mass_damping
        α of mass-proportional damping (1/s); 0 switches it off.
    viscosity
        η of the bulk viscosity per local cell (µN·s/µm²), or None when it is off.
    matrix
        C_bv of the bulk viscosity, f = −C_bv v, assembled on the displacement space (None when
        off): the ``ufl`` path applies it, the stable increment bounds its effect with it.
    limited_cells
        How many cells (over all ranks) had η lowered for their shape (:func:`limit_damping_ratios`).
    """

    mass_damping: float = 0.0
    viscosity: np.ndarray | None = None
    matrix: PETSc.Mat | None = None
    limited_cells: int = 0

    @property
    def active(self) -> bool:
        return self.mass_damping > 0 or self.matrix is not None


def bulk_viscosity_coefficient(b1: float, stiffness: np.ndarray, density: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """η = b₁ ρ c_d L_e per cell (µN·s/µm²): c_d from the mean of C11 and C22 (MPa) over the
    density ρ (kg/µm³), L_e = √(2 A_e) from the cell area A_e (µm²)."""
    speed = np.sqrt(0.5 * (stiffness[:, 0, 0] + stiffness[:, 1, 1]) / density)
    length = np.sqrt(2.0 * areas)
    return b1 * density * speed * length


#: The largest damping ratio the bulk viscosity may give an element's stiffest mode, as a multiple
#: of the ratio it gives a regular (equilateral) element of the same area and stiffness.
MAX_DAMPING_RATIO_FACTOR = 2.0


def equilateral_nodes(areas: np.ndarray) -> np.ndarray:
    """(n, 6, 2) P2 node positions (µm) of equilateral triangles of the given areas (µm²)."""
    side = np.sqrt(4.0 * np.asarray(areas, dtype=float) / np.sqrt(3.0))
    vertices = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.5 * np.sqrt(3.0)]])
    # DOLFINx P2 order: the vertices, then the midpoint of the edge opposite each vertex
    nodes = np.vstack([vertices, 0.5 * (vertices[[1, 0, 0]] + vertices[[2, 2, 1]])])
    return nodes[None] * side[:, None, None]


def element_damping_ratios(node_positions: np.ndarray, stiffness: np.ndarray, viscosity: np.ndarray,
                           element_mass: np.ndarray, quadrature_degree: int = 2) -> np.ndarray:
    """ξ_e = λ_max(M_e⁻¹C_e) / (2 √λ_max(M_e⁻¹K_e)) of every element alone: the damping ratio that the
    bulk viscosity η (µN·s/µm²) gives its stiffest mode (the one that sets its stable increment).

    ``node_positions`` (n, 6, 2) µm, ``stiffness`` (n, 3, 3) Voigt MPa, ``element_mass`` ρ_e A_e (kg).
    It does not depend on the density: η ∝ ρ c_d ∝ √ρ, λ(M⁻¹C) ∝ 1/√ρ and ω ∝ 1/√ρ.
    """
    from dolfdens.solvers import stable

    divergence = np.zeros((len(viscosity), 3, 3))
    divergence[:, :2, :2] = np.asarray(viscosity)[:, None, None]  # η div u div w as a "stiffness"
    gamma = stable.element_omega2(node_positions, divergence, element_mass, quadrature_degree)
    omega2 = stable.element_omega2(node_positions, stiffness, element_mass, quadrature_degree)
    return gamma / (2.0 * np.sqrt(omega2))


def limit_damping_ratios(viscosity: np.ndarray, node_positions: np.ndarray, stiffness: np.ndarray,
                         element_mass: np.ndarray, areas: np.ndarray, factor: float = MAX_DAMPING_RATIO_FACTOR,
                         quadrature_degree: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Lower η where a cell's shape makes its bulk viscosity much stronger than a regular cell's.

    b₁ sets the damping of a cell's stiffest mode relative to critical. On the P2 triangles of the
    tissue meshes that ratio ξ_e is 0.21 for an equilateral cell and 1.1–1.7 times that for almost
    every cell; a badly shaped one (a flat, cap-like triangle) can reach several times it, and the
    stable increment of the whole model falls by √(1 + ξ²) − ξ of its stiffest, most damped mode —
    one such cell of the growth-ring section (ξ_e = 1.84, 8.8 times the regular value) cut its
    increment to 0.36 of the undamped one. Where ξ_e is above ``factor`` times the ξ of an
    equilateral cell of the same area and stiffness, η is scaled down to make it exactly that
    (docs/mechanics.md, "Central-difference stepper"); every other cell keeps its η to the bit.

    Parameters
    ----------
    viscosity
        η per cell (µN·s/µm²).
    node_positions, stiffness, element_mass, areas
        (n, 6, 2) µm, (n, 3, 3) Voigt MPa, ρ_e A_e (kg), A_e (µm²) of the same cells.

    Returns
    -------
    (η, limited)
        The new η and a boolean mask of the cells whose η was lowered.
    """
    viscosity = np.asarray(viscosity, dtype=float)
    ratio = element_damping_ratios(node_positions, stiffness, viscosity, element_mass, quadrature_degree)
    regular = element_damping_ratios(equilateral_nodes(areas), stiffness, viscosity, element_mass, quadrature_degree)
    limit = factor * regular
    limited = ratio > limit
    return np.where(limited, viscosity * limit / np.where(limited, ratio, 1.0), viscosity), limited


def damping(body: Body, mass_damping: float, bulk_viscosity: float, density: np.ndarray,
            areas: np.ndarray, node_positions: np.ndarray | None = None) -> Damping:
    """The :class:`Damping` of a body: α (1/s), b₁ (0: off), the scaled density per local cell
    (kg/µm³), the cell areas (µm²) and the cells' (n, 6, 2) reference node positions (µm; given,
    η is limited in badly shaped cells, :func:`limit_damping_ratios`)."""
    if not bulk_viscosity > 0:
        return Damping(mass_damping)
    mesh = body.mesh
    stiffness = materials.stiffness_values(body.stiffness)
    eta = bulk_viscosity_coefficient(bulk_viscosity, stiffness, density, areas)
    limited_cells = 0
    if node_positions is not None:
        eta, limited = limit_damping_ratios(eta, node_positions, stiffness, density * areas, areas,
                                            quadrature_degree=body.model.quadrature_degree)
        owned = mesh.topology.index_map(mesh.topology.dim).size_local
        limited_cells = mesh.comm.allreduce(int(limited[:owned].sum()), op=MPI.SUM)
        if limited_cells:
            logger.info(f"bulk viscosity lowered in {limited_cells} badly shaped cell(s), to "
                        f"{MAX_DAMPING_RATIO_FACTOR:g}× the damping ratio of a regular cell")
    Q = _compat.function_space(mesh, "DG", 0)
    coefficient = dolfinx.fem.Function(Q)
    coefficient.x.array[:] = eta
    du, w = ufl.TrialFunction(body.V), ufl.TestFunction(body.V)
    dx = materials.measure(mesh, body.model)
    C = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(coefficient * ufl.div(du) * ufl.div(w) * dx))
    C.assemble()
    return Damping(mass_damping, eta, C, limited_cells)


class WallForces:
    """What both paths share: the strain-energy form, the barrier's watched cells, the tangents.

    Parameters
    ----------
    body
        Displacement space, stiffness field and material model.
    u, v, force
        The stepper's displacement, velocity (v_{n-½}) and force Functions.
    cell_nodes
        (local cells, 6) node indices of every local cell.
    reference_positions
        (local nodes, 2) reference positions (µm).
    damping
        The step's damping.
    """

    kernel = ""

    def __init__(self, body: Body, u: dolfinx.fem.Function, v: dolfinx.fem.Function, force: dolfinx.fem.Function,
                 cell_nodes: np.ndarray, reference_positions: np.ndarray, damping: Damping):
        self.body, self.model, self.V, self.mesh = body, body.model, body.V, body.mesh
        self.comm = self.mesh.comm
        self.u, self.v, self.force = u, v, force
        self.force_vec = _compat.petsc_vec(force)
        self.u_vec, self.v_vec = _compat.petsc_vec(u), _compat.petsc_vec(v)
        self.cell_nodes = cell_nodes
        self.reference_positions = reference_positions
        self.n_cells = self.mesh.topology.index_map(self.mesh.topology.dim).size_local
        self.n_owned = self.V.dofmap.index_map.size_local * 2
        self.damping = damping
        self.linear = self.model.linear
        #: owned cells that carry the inversion barrier's integral (see :meth:`watch_barrier`)
        self.watched = np.zeros(self.n_cells, dtype=bool)
        self._K = None
        self._tangents: dict[bool, tuple] = {}  # deformed? -> (form, its matrix), see tangent()
        self.energy_form = None

    # ---------------------------------------------------------------- the step
    def subtract_local(self) -> None:
        """force −= this rank's unassembled share of the internal (and bulk-viscosity) force."""
        raise NotImplementedError

    def subtract_owned(self, mass: np.ndarray) -> None:
        """force −= what is applied on owned dofs after the exchange (``mass``: the lumped mass of
        the local dofs, kg, for the mass-proportional damping)."""
        raise NotImplementedError

    def dissipation_power(self, v_mid: np.ndarray) -> float:
        """This rank's share of the damping forces' power at v_mid (local dofs; µN·µm/s)."""
        raise NotImplementedError

    def internal_energy(self) -> float:
        """This rank's share of ∫ W(u) dX (pJ)."""
        if self.energy_form is None:
            self.energy_form = self._energy_form()
        return dolfinx.fem.assemble_scalar(self.energy_form)

    # ---------------------------------------------------------------- the barrier
    def watch_barrier(self, J_min: np.ndarray) -> None:
        """Update the cells that carry the barrier from each owned cell's smallest det F (collective).

        A cell is watched while its det F is within :data:`BARRIER_WATCH_MARGIN` of J₀; the
        barrier is zero above J₀ and costs a 6-point rule, so the other cells pay for the wall
        law alone. Called at every health check and increment refresh.
        """
        if not materials.has_barrier(self.model):
            return
        watched = J_min < self.model.barrier_j0 + BARRIER_WATCH_MARGIN
        if self.comm.allreduce(not np.array_equal(watched, self.watched), op=MPI.LOR):
            self.watched = watched
            self._build()

    def set_watched(self, watched: np.ndarray) -> None:
        """Restore the watched cells of a saved state (collective: building the forms compiles
        them on every rank together, so every rank rebuilds when any rank's cells changed — a
        checkpoint with watched cells on one rank only made that rank compile alone, and the next
        collective of the other rank was paired with the compiler's)."""
        if self.linear:
            return
        watched = np.asarray(watched, dtype=bool)
        if self.comm.allreduce(not np.array_equal(watched, self.watched), op=MPI.LOR):
            self.watched = watched
            self._build()

    def _barrier_measures(self):
        """The cell measure and the barrier's measure over the watched cells."""
        tags = _compat.meshtags(self.mesh, self.mesh.topology.dim, np.arange(self.n_cells),
                                self.watched.astype(np.int32))
        # every cell integral of a form must carry the same subdomain data (dolfinx ≥ 0.8 asserts it)
        dx = materials.measure(self.mesh, self.model, subdomain_data=tags)
        return dx, materials.barrier_measure(self.mesh, self.model, tags, 1)

    def _build(self) -> None:
        """(Re)build what depends on the watched cells: the path's force; the energy form is made
        again when next asked for (:meth:`internal_energy`) — in a crushed section the watched
        cells change at almost every refresh, far more often than the energies are recorded."""
        self.energy_form = None

    def _energy_form(self) -> dolfinx.fem.Form:
        """The form of ∫ W(u) dX over the owned cells, with the barrier over the watched cells."""
        if self.linear:
            dx = materials.measure(self.mesh, self.model)
            return dolfinx.fem.form(materials.strain_energy(self.u, self.body.stiffness, self.model, dx))
        dx, barrier_dx = self._barrier_measures()
        return dolfinx.fem.form(materials.strain_energy(self.u, self.body.stiffness, self.model, dx, barrier_dx))

    def barrier_modulus(self, stiffness: np.ndarray) -> np.ndarray:
        """κ of the inversion barrier per cell (MPa): the factor times the plane bulk modulus of (n, 3, 3) C."""
        return self.model.barrier_factor * materials.bulk_modulus(np.moveaxis(stiffness, 0, -1))

    # ---------------------------------------------------------------- tangents
    def linear_stiffness(self) -> PETSc.Mat:
        """K of the linear law, assembled on first use (the ``ufl`` path's step, the global estimate)."""
        if self._K is None:
            du, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
            dx = materials.measure(self.mesh, self.model)
            K = dolfinx.fem.petsc.assemble_matrix(
                dolfinx.fem.form(materials.internal_force_form(du, w, self.body.stiffness, self.model, dx)))
            K.assemble()
            # 2 × 2 block storage: the same numbers, and K·u a third faster (a quarter of the indices)
            # (in place: the same Mat object)
            self._K = K.convert("baij") if K.getBlockSize() == 2 else K
        return self._K

    def tangent(self, deformed: bool = True) -> PETSc.Mat:
        """Tangent stiffness of the internal force at the current state, or of the linearised law
        at the reference state (linear law: K).

        The matrix belongs to this object and is assembled again in place at each call: use it
        before the next call and do not destroy it. (A matrix made by ``assemble_matrix`` on a
        form is not freed by the garbage collector in dolfinx 0.5; one made at every increment
        refresh cost ~10 MB a refresh on the small EW section, and a densification run grew by
        gigabytes.)
        """
        if self.linear:
            return self.linear_stiffness()
        key = bool(deformed)
        if key not in self._tangents:
            du, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
            dx = materials.measure(self.mesh, self.model)
            if deformed:
                residual = materials.internal_force_form(self.u, w, self.body.stiffness, self.model, dx)
                tangent = ufl.derivative(residual, self.u, du)
            else:
                linear_model = dataclasses.replace(self.model, law="linear")
                tangent = materials.internal_force_form(du, w, self.body.stiffness, linear_model, dx)
            form = dolfinx.fem.form(tangent)
            self._tangents[key] = (form, dolfinx.fem.petsc.create_matrix(form))
        form, K = self._tangents[key]
        K.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(K, form)
        K.assemble()
        return K


class CompiledForces(WallForces):
    """The compiled kernels of :mod:`dolfdens.native.forces` over the owned cells.

    The bulk viscosity rides along in the kernel's pass; its unassembled share (and the mass
    damping's, on owned dofs) is kept in :attr:`damping_local` for the dissipation power, which
    summed over ranks is the power of the assembled damping force. Raises
    :class:`dolfdens.native.NativeKernelUnavailable` when the kernel cannot be built.
    """

    kernel = "native"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        nodes = self.cell_nodes[: self.n_cells]
        viscosity = None if self.damping.viscosity is None else self.damping.viscosity[: self.n_cells]
        self.stiffness_values = materials.stiffness_values(self.body.stiffness)
        self._kernel = native_forces.internal_force(nodes, self.reference_positions[nodes],
                                                    self.stiffness_values[: self.n_cells],
                                                    self.model.quadrature_degree, self.model.law, viscosity)
        self._barrier = None  # the compiled barrier over the watched cells (None while none is watched)
        # the barrier's cells and their records, kept for the next build: in a crushed section the
        # watched cells change at almost every refresh, a few at a time
        self._barrier_cells, self._barrier_records = np.zeros(0, dtype=np.int64), None
        self.damping_local = np.zeros(self.u.x.array.size) if self.damping.active else None
        self._build()

    @property
    def has_compiled_barrier(self) -> bool:
        """Whether this rank integrates the barrier on some watched cells."""
        return self._barrier is not None

    def _build(self) -> None:
        super()._build()
        self._barrier = None
        if not self.linear and self.watched.any() and materials.has_barrier(self.model):
            cells = np.nonzero(self.watched)[0]
            records = self._barrier_rows(cells)
            self._barrier = native_forces.barrier_force(self.cell_nodes[cells], records, self.model.barrier_j0)

    def _barrier_rows(self, cells: np.ndarray) -> np.ndarray:
        """The barrier records of ``cells`` (sorted), made only for those the last build did not have."""
        known = self._barrier_cells
        at = np.minimum(np.searchsorted(known, cells), max(len(known) - 1, 0))
        have = known[at] == cells if len(known) else np.zeros(len(cells), dtype=bool)
        if have.all():
            records = self._barrier_records[at]
        else:
            new = cells[~have]
            nodes = self.cell_nodes[new]
            made = native_forces.barrier_records(self.reference_positions[nodes],
                                                 self.barrier_modulus(self.stiffness_values[new]),
                                                 self.model.barrier_rule)
            records = np.empty((len(cells), made.shape[1]))
            records[~have] = made
            if have.any():
                records[have] = self._barrier_records[at[have]]
        self._barrier_cells, self._barrier_records = cells, records
        return records

    def subtract_local(self) -> None:
        u, f = self.u.x.array, self.force.x.array
        if self.damping.matrix is not None:  # internal and bulk-viscosity forces in one pass over the cells
            self.damping_local[:] = 0.0
            self._kernel.subtract(u, f, self.v.x.array, self.damping_local)
        else:
            self._kernel.subtract(u, f)
        if self._barrier is not None:  # over the watched cells only
            self._barrier.subtract(u, f)

    def subtract_owned(self, mass: np.ndarray) -> None:
        # the bulk viscosity is in the force already (and its local share in damping_local)
        alpha = self.damping.mass_damping
        if alpha > 0:
            owned = slice(0, self.n_owned)
            mass_damping = alpha * mass[owned] * self.v.x.array[owned]
            if self.damping.matrix is None:
                self.damping_local[:] = 0.0
            self.damping_local[owned] += mass_damping
            self.force.x.array[owned] -= mass_damping

    def dissipation_power(self, v_mid: np.ndarray) -> float:
        if not self.damping.active:
            return 0.0
        # unassembled shares on owned and ghost dofs: their sum over ranks is the power
        return float(np.dot(self.damping_local, v_mid))


class AssembledForces(WallForces):
    """dolfinx assembly of the UFL forms (K u for the linear law), the damping from its matrix."""

    kernel = "ufl"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._force_form = None
        self._u_gathers = None
        if self.linear:
            self.linear_stiffness()
            self._Ku = self.force_vec.duplicate()
        self._damping_vec = self.force_vec.duplicate()  # the damping force on owned dofs
        self._build()

    def _build(self) -> None:
        super()._build()
        if self.linear:
            return
        w = ufl.TestFunction(self.V)
        dx, barrier_dx = self._barrier_measures()
        self._force_form = dolfinx.fem.form(materials.internal_force_form(self.u, w, self.body.stiffness, self.model,
                                                                          dx, barrier_dx))
        self._prepack()

    def _prepack(self) -> None:
        """Pack the force form's coefficients once; each step then only refreshes u's columns.

        dolfinx packs every coefficient on every assembly; the stiffness field never changes, so
        the path gathers u into its columns with one numpy ``take`` per integral. The gather is
        checked against dolfinx's own packing here, and the path falls back to dolfinx packing if
        they differ (as they would for an element that needs dof transformations).
        """
        self._u_gathers = None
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
            index = node_dofs(self.cell_nodes[cells])
            if index.shape[1] != columns.stop - columns.start or not np.array_equal(probe[key][:, columns], pattern[index]):
                return
            # write straight into the packed array's columns (mode="clip" lets take fill a strided view)
            gathers.append((index, array[:, columns]))
        self._u_gathers = gathers

    def subtract_local(self) -> None:
        if self.linear:
            return  # K u is applied on owned dofs, after the exchange
        if self._u_gathers is not None:
            u = self.u.x.array
            for index, view in self._u_gathers:
                np.take(u, index, out=view, mode="clip")
            dolfinx.fem.petsc.assemble_vector(self.force_vec, self._force_form, self._constants, self._coefficients)
        else:
            dolfinx.fem.petsc.assemble_vector(self.force_vec, self._force_form)
        f = self.force.x.array
        np.negative(f, out=f)

    def subtract_owned(self, mass: np.ndarray) -> None:
        if self.linear:
            self._K.mult(self.u_vec, self._Ku)
            self.force_vec.axpy(-1.0, self._Ku)
        if self.damping.active:
            damping = self._damping_vec
            if self.damping.matrix is not None:
                self.damping.matrix.mult(self.v_vec, damping)
            else:
                damping.zeroEntries()
            alpha = self.damping.mass_damping
            if alpha > 0:
                damping.array[:] += alpha * mass[: self.n_owned] * self.v.x.array[: self.n_owned]
            self.force_vec.axpy(-1.0, damping)

    def dissipation_power(self, v_mid: np.ndarray) -> float:
        if not self.damping.active:
            return 0.0
        return float(np.dot(self._damping_vec.array, v_mid[: self.n_owned]))


def wall_forces(kernel: str, body, *args, **kwargs) -> WallForces:
    """The force path ``kernel`` (``"native"`` or ``"ufl"``) for the arguments of :class:`WallForces`;
    ``"native"`` falls back to ``"ufl"`` with a warning when its kernel cannot be built.

    The choice is collective: if the kernel cannot be built on some rank, every rank assembles
    from UFL, so that no two ranks take different paths into the collectives of a step.
    """
    if kernel == "native":
        built, reason = on_every_rank(native_forces.library, body.V.mesh.comm)
        if built is not None:
            return CompiledForces(body, *args, **kwargs)
        logger.warning(f"{reason or 'the force kernel cannot be built on another rank'}; the internal force is "
                       "assembled from UFL instead (force_kernel='ufl')")
    return AssembledForces(body, *args, **kwargs)
