"""Implicit static solvers (docs/theory.md §4): a linear static solve and a Newton quasi-static solve.

Both work on exactly the constitutive forms of :mod:`dolfdens.model.materials` — the internal force
``∫ P(u) : ∇w dX`` (Hencky or SVK, with the inversion barrier) or ``∫ σ(u) : ∇w dX`` (linear) over the DG0
stiffness field — so the explicit stepper, these solvers and the homogenisation share one copy of
the constitutive law.

Prescribed displacements are the explicit stepper's :class:`~dolfdens.solvers.problem.PrescribedMotion`
(flat local dofs ``node · 2 + component`` and a function of "time"); for the static solvers the
time is a load factor ``t`` (the motion's value at ``t = 1`` is the full load). They are imposed
symmetrically on the PETSc matrix (``MatZeroRowsColumns`` with a diagonal of the order of K's)
and lifted into the right-hand side, so the constrained system stays symmetric positive definite
and CG works on it.

Linear solver (:class:`LinearSolverSettings`): ``"direct"`` — LU (MUMPS when PETSc has it, which it
needs on more than one rank); ``"cg"`` — conjugate gradients preconditioned by smoothed-aggregation
algebraic multigrid (GAMG) with the three rigid-body modes as near-null space; ``"auto"`` (default)
— direct up to ``direct_max_dofs`` global dofs, CG + GAMG above.

Non-linear solver (:class:`QuasiStaticSolver`): PETSc SNES Newton with a backtracking line search
(``newtonls`` + ``bt``), consistent tangent ``∂f_int/∂u`` from ``ufl.derivative``, load stepping in
``t`` with a tangent (Euler) predictor at each step and step halving when Newton fails; when the
smallest step still fails, :class:`NewtonFailure` reports the load step, the load factors and the
residual history of every attempt.

Units: µm, MPa, µN (forces and reactions per µm of depth), pJ.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat
from dolfdens.errors import InputError, SimulationAborted
from dolfdens.log import get_logger
from dolfdens.model import materials
from dolfdens.solvers.problem import PrescribedMotion

logger = get_logger("implicit")

LINEAR_METHODS = ("auto", "direct", "cg")


# ------------------------------------------------------------------------------------------
# settings


@dataclasses.dataclass
class LinearSolverSettings:
    """How the linear systems K x = b are solved.

    Attributes
    ----------
    method
        ``"auto"`` (direct up to ``direct_max_dofs`` global dofs, else CG + GAMG), ``"direct"``
        (LU; MUMPS when available) or ``"cg"`` (CG + GAMG with rigid-body near-null space).
    direct_max_dofs
        Largest number of global dofs for which ``"auto"`` chooses the direct solver.
    rtol
        Relative residual tolerance of CG (preconditioned residual norm).
    max_iterations
        Iteration limit of CG.
    petsc_options
        Extra PETSc options (without prefix, e.g. ``{"pc_gamg_threshold": 0.02}``) applied to the KSP
        and its PC after the defaults, for users who know PETSc.
    """

    method: str = "auto"
    direct_max_dofs: int = 400_000
    rtol: float = 1e-12
    max_iterations: int = 10_000
    petsc_options: dict | None = None

    def __post_init__(self):
        if self.method not in LINEAR_METHODS:
            raise InputError(f"linear solver method {self.method!r} is not known; use one of {', '.join(LINEAR_METHODS)}")
        if not 0 < self.rtol < 1:
            raise InputError(f"linear solver rtol = {self.rtol!r} must lie in (0, 1)")
        if self.direct_max_dofs < 0 or self.max_iterations < 1:
            raise InputError("direct_max_dofs must be ≥ 0 and max_iterations ≥ 1")


@dataclasses.dataclass
class NewtonSettings:
    """Newton (PETSc SNES ``newtonls``) with load stepping.

    Attributes
    ----------
    rtol
        Converged when the residual norm (µN) is below ``rtol`` times the norm of the internal-force
        vector at the step's predictor (which includes the reactions), or below ``atol``, or below
        the round-off floor 64 ε_machine · mean(diag K) · ‖u‖ (a rigid rotation has no force to
        compare with).
    atol
        Absolute residual tolerance, µN. The residual of the committed meshes stalls at a
        round-off floor of a few 10⁻¹⁰ µN whatever the load (meshes/ew_small with flat faces:
        1.9·10⁻¹⁰ µN at strains 10⁻⁴ down to 10⁻⁶, where Newton had been asked for 10⁻¹⁰ and
        failed), so the default asks for 10⁻⁸ µN — still 10⁻⁹ of the reaction at 10⁻⁴ strain.
    max_iterations
        Newton iterations allowed per load step.
    line_search
        SNES line search: ``"bt"`` (backtracking, default), ``"basic"`` (full steps), ``"l2"``, ``"cp"``.
    max_cuts
        How many times a load step is halved after a failed Newton solve before giving up.
    predictor
        Start each step from the tangent (Euler) predictor instead of the last converged state
        with only the prescribed dofs moved.
    linear
        Settings of the linear solves inside Newton.
    """

    rtol: float = 1e-10
    atol: float = 1e-8
    max_iterations: int = 25
    line_search: str = "bt"
    max_cuts: int = 6
    predictor: bool = True
    linear: LinearSolverSettings = dataclasses.field(default_factory=LinearSolverSettings)

    def __post_init__(self):
        if self.line_search not in ("bt", "basic", "l2", "cp"):
            raise InputError(f"line_search = {self.line_search!r}: use 'bt', 'basic', 'l2' or 'cp'")
        if self.max_iterations < 1 or self.max_cuts < 0:
            raise InputError("max_iterations must be ≥ 1 and max_cuts ≥ 0")
        if not (self.rtol >= 0 and self.atol >= 0 and self.rtol + self.atol > 0):
            raise InputError(f"Newton tolerances rtol = {self.rtol!r}, atol = {self.atol!r} must be ≥ 0, not both 0")


class NewtonFailure(SimulationAborted):
    """Newton did not converge on a load step, even after halving it ``max_cuts`` times.

    Attributes
    ----------
    step
        Index of the load step that failed (1-based).
    load_factor
        Last converged load factor t.
    attempts
        One dict per attempt: ``target`` (load factor aimed at), ``reason`` (SNES reason name),
        ``iterations`` and ``residuals`` (residual norms, µN, one per Newton iteration).
    """

    def __init__(self, reason: str, step: int, load_factor: float, attempts: list[dict]):
        super().__init__(reason, step=step, time=load_factor)
        self.load_factor = load_factor
        self.attempts = attempts


# ------------------------------------------------------------------------------------------
# building blocks


def _reason_names(enum) -> dict[int, str]:
    return {value: name for name, value in vars(enum).items() if not name.startswith("_") and isinstance(value, int)}


_SNES_REASONS = _reason_names(PETSc.SNES.ConvergedReason)
_KSP_REASONS = _reason_names(PETSc.KSP.ConvergedReason)


def global_dof_count(V: dolfinx.fem.FunctionSpace) -> int:
    """Number of global dofs of a (blocked) space."""
    return V.dofmap.index_map.size_global * V.dofmap.index_map_bs


def rigid_body_modes(V: dolfinx.fem.FunctionSpace) -> list[PETSc.Vec]:
    """The three in-plane rigid-body modes (two translations, one rotation) as orthonormal PETSc vectors.

    Used as the near-null space of algebraic multigrid for elasticity.
    """
    x = V.tabulate_dof_coordinates()[: V.dofmap.index_map.size_local, :2]
    centre = np.asarray(V.mesh.comm.allreduce(x.sum(axis=0), op=MPI.SUM)) / max(
        V.mesh.comm.allreduce(len(x), op=MPI.SUM), 1)
    x = x - centre
    modes = []
    for values in (np.column_stack([np.ones(len(x)), np.zeros(len(x))]),
                   np.column_stack([np.zeros(len(x)), np.ones(len(x))]),
                   np.column_stack([-x[:, 1], x[:, 0]])):
        u = dolfinx.fem.Function(V)
        vec = _compat.petsc_vec(u).copy()  # a plain (ghosted) copy that outlives u
        vec.array[:] = values.ravel()
        modes.append(vec)
    # Gram–Schmidt (the translations are already orthogonal to each other and, about the centre, to the rotation)
    for i, mode in enumerate(modes):
        for previous in modes[:i]:
            mode.axpy(-mode.dot(previous), previous)
        mode.normalize()
    return modes


def create_ksp(A: PETSc.Mat, V: dolfinx.fem.FunctionSpace, settings: LinearSolverSettings,
               ksp: PETSc.KSP | None = None) -> tuple[PETSc.KSP, str]:
    """A KSP for the symmetric positive definite matrix ``A`` of displacement space ``V``.

    Returns the KSP and the method chosen (``"direct"`` or ``"cg"``). Raises :class:`InputError`
    when a direct solve is asked for on several ranks and PETSc has no parallel LU (MUMPS or
    SuperLU_dist).
    """
    comm = V.mesh.comm
    method = settings.method
    if method == "auto":
        method = "direct" if global_dof_count(V) <= settings.direct_max_dofs else "cg"
    if ksp is None:
        ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    pc = ksp.getPC()
    if method == "direct":
        ksp.setType("preonly")
        pc.setType("lu")
        for package in ("mumps", "superlu_dist"):
            if PETSc.Sys.hasExternalPackage(package):
                pc.setFactorSolverType(package)
                break
        else:
            if comm.size > 1:
                raise InputError("a direct solve on several MPI ranks needs PETSc with MUMPS or SuperLU_dist; "
                                 "use the 'cg' linear solver instead")
    else:
        ksp.setType("cg")
        pc.setType("gamg")
        A.setNearNullSpace(PETSc.NullSpace().create(vectors=rigid_body_modes(V), comm=comm))
        ksp.setTolerances(rtol=settings.rtol, atol=0.0, max_it=settings.max_iterations)
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    if settings.petsc_options:
        prefix = f"dolfdens_ksp_{id(ksp)}_"
        ksp.setOptionsPrefix(prefix)
        options = PETSc.Options()
        for key, value in settings.petsc_options.items():
            options[prefix + key] = value
        ksp.setFromOptions()
        for key in settings.petsc_options:
            options.delValue(prefix + key)
    return ksp, method


class DirichletRows:
    """The dofs of a set of prescribed motions, as rows of the global PETSc system.

    A dof listed by a motion on a rank where it is a ghost reaches its owner through a reverse
    scatter, so the owner constrains it whether or not its own list had it; where two motions
    prescribe the same dof, the mean of their values is taken.
    """

    def __init__(self, V: dolfinx.fem.FunctionSpace, motions: Sequence[PrescribedMotion]):
        self.V = V
        self.motions = list(motions)
        bs = V.dofmap.index_map_bs
        self.n_owned = V.dofmap.index_map.size_local * bs
        self.n_local = (V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts) * bs
        for motion in self.motions:
            dofs = np.asarray(motion.dofs)
            if dofs.size and (dofs.min() < 0 or dofs.max() >= self.n_local):
                raise InputError(f"prescribed motion {motion.name!r} has dofs outside the local range 0–{self.n_local - 1}")
        self._work = dolfinx.fem.Function(V)
        counts = self._accumulate([np.ones(len(m.dofs)) for m in self.motions])
        self.owned = np.nonzero(counts[: self.n_owned] > 0)[0].astype(np.int32)
        self._counts = counts[self.owned]
        self.global_rows = (self.owned + V.dofmap.index_map.local_range[0] * bs).astype(PETSc.IntType)

    def _accumulate(self, values_per_motion: list[np.ndarray]) -> np.ndarray:
        array = self._work.x.array
        array[:] = 0.0
        for motion, values in zip(self.motions, values_per_motion):
            np.add.at(array, np.asarray(motion.dofs), values)
        _compat.scatter_reverse_add(self._work.x)
        return array.copy()

    def values(self, t: float) -> np.ndarray:
        """Prescribed displacement (µm) of the owned constrained dofs (aligned with :attr:`owned`) at t."""
        values = [np.broadcast_to(np.asarray(m.displacement(t), dtype=float), np.shape(m.dofs)) for m in self.motions]
        return self._accumulate(values)[self.owned] / self._counts

    @property
    def count(self) -> int:
        """Number of constrained dofs over all ranks."""
        return self.V.mesh.comm.allreduce(len(self.owned), op=MPI.SUM)


def _mean_diagonal(K: PETSc.Mat, comm: MPI.Comm) -> float:
    diagonal = K.getDiagonal()
    value = comm.allreduce(float(np.abs(diagonal.array).sum()), op=MPI.SUM) / max(diagonal.getSize(), 1)
    diagonal.destroy()
    return value if value > 0 else 1.0


def internal_force(u: dolfinx.fem.Function, stiffness: dolfinx.fem.Function,
                   model: materials.MaterialModel, out: dolfinx.fem.Function | None = None) -> dolfinx.fem.Function:
    """The assembled internal force ∫ P(u) : ∇w dX (µN per µm of depth) as a Function of u's space.

    Ghost contributions are added into their owners and the owners' values sent back, so every
    local entry holds the complete nodal force. At an equilibrium without external load this is
    the reaction at the prescribed dofs and zero elsewhere.
    """
    V = u.function_space
    out = out if out is not None else dolfinx.fem.Function(V, name="internal_force")
    form = dolfinx.fem.form(materials.internal_force_form(u, ufl.TestFunction(V), stiffness, model,
                                                         materials.measure(V.mesh, model)))
    _assemble_into(out, form)
    return out


def _assemble_into(out: dolfinx.fem.Function, form) -> None:
    vec = _compat.petsc_vec(out)
    with vec.localForm() as local:
        local.set(0.0)
    dolfinx.fem.petsc.assemble_vector(vec, form)
    vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)


def reaction_sums(force: dolfinx.fem.Function, motions: Sequence[PrescribedMotion]) -> dict[str, np.ndarray]:
    """Summed force (µN, [x, y]) on the dofs of each motion, over all ranks (each dof counted once)."""
    n_owned = force.function_space.dofmap.index_map.size_local * force.function_space.dofmap.index_map_bs
    sums = {}
    for motion in motions:
        dofs = np.unique(np.asarray(motion.dofs))
        dofs = dofs[dofs < n_owned]
        values = force.x.array[dofs]
        local = np.array([values[dofs % 2 == 0].sum(), values[dofs % 2 == 1].sum()])
        sums[motion.name] = np.asarray(force.function_space.mesh.comm.allreduce(local, op=MPI.SUM))
    return sums


# ------------------------------------------------------------------------------------------
# linear static


@dataclasses.dataclass
class LinearSolution:
    """Result of one linear static solve.

    ``u`` displacement (µm); ``reaction`` the internal force minus the external load (µN): the
    reactions at the prescribed dofs, zero elsewhere up to the solver's tolerance.
    """

    u: dolfinx.fem.Function
    reaction: dolfinx.fem.Function
    method: str
    iterations: int
    residual_norm: float


class LinearStaticSolver:
    """K u = f with prescribed displacements, K the small-strain stiffness of the shared material forms.

    K is the linear model's form ``∫ σ(δu) : ∇w dX`` — which is also the tangent of the large-strain
    forms at u = 0 (``materials``: Hencky and SVK linearise exactly to the linear orthotropic law). It is assembled
    once; the constrained matrix is factorised (or preconditioned) once and reused by every
    :meth:`solve` with new prescribed values or loads — the four strain cases of a homogenisation
    cost one factorisation. Call :meth:`update_stiffness` after changing the stiffness field's values.

    Parameters
    ----------
    V
        P2 vector displacement space.
    stiffness
        DG0 (3, 3) stiffness field, MPa, tissue axes.
    motions
        Prescribed displacements; their value at the load factor t passed to :meth:`solve` is imposed.
    model
        Material model; only its quadrature degree is used (K is always the small-strain stiffness).
    settings
        Linear solver settings.
    """

    def __init__(self, V: dolfinx.fem.FunctionSpace, stiffness: dolfinx.fem.Function,
                 motions: Sequence[PrescribedMotion] = (), model: materials.MaterialModel | None = None,
                 settings: LinearSolverSettings | None = None):
        self.V = V
        self.comm = V.mesh.comm
        self.stiffness = stiffness
        self.model = dataclasses.replace(model or materials.MaterialModel(), law="linear")
        self.settings = settings or LinearSolverSettings()
        self.rows = DirichletRows(V, motions)
        self.motions = list(motions)
        dx = materials.measure(V.mesh, self.model)
        du, w = ufl.TrialFunction(V), ufl.TestFunction(V)
        self._bilinear = dolfinx.fem.form(materials.internal_force_form(du, w, stiffness, self.model, dx))
        self.K = dolfinx.fem.petsc.create_matrix(self._bilinear)
        self.A = None
        self.ksp = None
        self.method = None
        self.u = dolfinx.fem.Function(V, name="displacement")
        self._build_operator()

    def _build_operator(self) -> None:
        self.K.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(self.K, self._bilinear)
        self.K.assemble()
        if self.A is None:
            self.A = self.K.duplicate(copy=True)
        else:
            self.K.copy(self.A, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        self.diagonal = _mean_diagonal(self.K, self.comm)
        self.A.zeroRowsColumns(self.rows.global_rows, self.diagonal)
        self.ksp, self.method = create_ksp(self.A, self.V, self.settings, self.ksp)
        self.ksp.setUp()

    def update_stiffness(self) -> None:
        """Re-assemble K and refactorise after the stiffness field's values changed."""
        self._build_operator()

    def destroy(self) -> None:
        """Free the PETSc matrices and the solver (their factorisation is most of the solver's
        memory); the solver cannot solve afterwards. Collective."""
        for handle in (self.ksp, self.A, self.K):
            if handle is not None:
                handle.destroy()
        self.ksp = self.A = self.K = None

    def rhs(self, t: float = 1.0, load: PETSc.Vec | None = None) -> PETSc.Vec:
        """b = f − K g̃ on the free rows and d·g on the prescribed rows (the symmetric lifting)."""
        g = self.K.createVecRight()
        g.setValues(self.rows.global_rows, self.rows.values(t))
        g.assemble()
        b = self.K.createVecLeft()
        self.K.mult(g, b)
        b.scale(-1.0)
        if load is not None:
            b.axpy(1.0, load)
        b.setValues(self.rows.global_rows, self.diagonal * self.rows.values(t))
        b.assemble()
        g.destroy()
        return b

    def solve(self, t: float = 1.0, load: PETSc.Vec | None = None,
              out: dolfinx.fem.Function | None = None) -> LinearSolution:
        """Solve for the prescribed values at load factor ``t`` and the external ``load`` (µN, owned rows).

        The result goes into ``out`` (a new Function if None). Raises :class:`SimulationAborted` when
        the linear solver does not converge.
        """
        u = out if out is not None else dolfinx.fem.Function(self.V, name="displacement")
        b = self.rhs(t, load)
        x = _compat.petsc_vec(u)
        self.ksp.solve(b, x)
        reason = self.ksp.getConvergedReason()
        if reason < 0:
            raise SimulationAborted(f"linear static solve ({self.method}) did not converge: "
                                    f"{_KSP_REASONS.get(reason, reason)} after {self.ksp.getIterationNumber()} iterations")
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        residual = b.duplicate()
        self.A.mult(x, residual)
        residual.axpy(-1.0, b)
        residual_norm = residual.norm()
        reaction = dolfinx.fem.Function(self.V, name="reaction")
        reaction_vec = _compat.petsc_vec(reaction)
        self.K.mult(x, reaction_vec)
        if load is not None:
            reaction_vec.axpy(-1.0, load)
        reaction_vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        b.destroy()
        residual.destroy()
        return LinearSolution(u, reaction, self.method, self.ksp.getIterationNumber(), residual_norm)

    def assemble_load(self, form: ufl.Form) -> PETSc.Vec:
        """Assemble a linear form in the test function of V (µN) into a finalised PETSc vector."""
        vec = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(form))
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return vec


class _InverseOperator:
    """y = M^{1/2} K⁻¹ M^{1/2} x with the solver's factorised K (a PETSc python-matrix context):
    symmetric, its largest eigenvalue is 1/ω₁² and the held dofs (zero mass) drop out."""

    def __init__(self, solver: "LinearStaticSolver", sqrt_mass: PETSc.Vec):
        self.solver, self.sqrt_mass = solver, sqrt_mass
        self.rhs, self.solution = sqrt_mass.duplicate(), sqrt_mass.duplicate()

    def mult(self, matrix, x: PETSc.Vec, y: PETSc.Vec) -> None:
        self.rhs.pointwiseMult(self.sqrt_mass, x)
        self.solver.ksp.solve(self.rhs, self.solution)
        y.pointwiseMult(self.sqrt_mass, self.solution)

    def destroy(self, matrix) -> None:  # PETSc calls it when the matrix is destroyed
        self.rhs.destroy()
        self.solution.destroy()


def lowest_angular_frequency(solver: LinearStaticSolver, mass: PETSc.Vec, rtol: float = 1e-8,
                             max_iterations: int = 500) -> float:
    """Lowest ω (rad/s) of K φ = ω² M φ with the solver's prescribed dofs held.

    ``mass`` is the diagonal (lumped) mass as a PETSc vector (kg per dof, e.g. the explicit
    solver's ``mass.vector``). The prescribed dofs are excluded (their mass is set to zero), so no
    spurious eigenvalue of the constrained rows enters. 1/ω₁² is the largest eigenvalue of the
    symmetric M^{1/2} K⁻¹ M^{1/2}, found by SLEPc's Krylov–Schur (Lanczos) method with one solve of
    the factorised K per iteration, to a relative residual ``rtol``: where plain inverse iteration
    converges like (ω₁/ω₂)² per solve — slowly in a large section, whose lowest sway modes lie
    close together — Lanczos needs a few tens of solves. Started from a rough vector of the
    coordinates, so the result does not depend on the partition beyond round-off. The lowest
    period 2π/ω tells how slowly a quasi-static explicit run must be loaded.
    """
    from dolfdens.solvers.stable import largest_symmetric_eigensolver, rough_start_vector

    sqrt_mass = mass.copy()
    sqrt_mass.setValues(solver.rows.global_rows, np.zeros(len(solver.rows.global_rows)))
    sqrt_mass.assemble()
    sqrt_mass.sqrtabs()
    context = _InverseOperator(solver, sqrt_mass)
    operator = PETSc.Mat().createPython(solver.K.getSizes(), context=context, comm=solver.K.getComm())
    operator.setUp()
    start = sqrt_mass.duplicate()
    V = solver.V
    start.array[:] = rough_start_vector(V.tabulate_dof_coordinates()[: V.dofmap.index_map.size_local, :2],
                                        V.dofmap.index_map_bs)
    start.pointwiseMult(start, sqrt_mass)  # free dofs only
    eps = largest_symmetric_eigensolver(operator, start, rtol, max_iterations)
    try:
        eps.solve()
        if eps.getConverged() < 1:
            raise RuntimeError(f"the lowest natural frequency did not converge in {eps.getIterationNumber()} "
                               f"Krylov–Schur restarts (rtol {rtol:g})")
        inverse_omega2 = eps.getEigenvalue(0).real
    finally:
        for obj in (eps, operator, start, sqrt_mass):  # the operator frees its context's vectors
            obj.destroy()
    return float(1.0 / np.sqrt(inverse_omega2))


# ------------------------------------------------------------------------------------------
# non-linear quasi-static


@dataclasses.dataclass
class LoadStep:
    """A converged load step: index, load factor reached, Newton iterations, residual norms (µN)."""

    step: int
    load_factor: float
    iterations: int
    residuals: list[float]
    cuts: int
    reason: str


class QuasiStaticSolver:
    """Equilibrium f_int(u) = t·f_ext with prescribed u = u_D(t), for load factors t up to ``t_end``.

    Newton on the shared material forms (Hencky by default) through PETSc SNES (``newtonls``, line
    search per :class:`NewtonSettings`). Each step starts from the tangent predictor (a linear solve
    with the tangent of the last converged state), then iterates; a failed step is halved up to
    ``max_cuts`` times; if the smallest step fails, :class:`NewtonFailure` is raised with the step,
    the load factors and every attempt's residual history. The last converged state is kept in
    :attr:`u` and :attr:`load_factor`.

    Parameters
    ----------
    V
        P2 vector displacement space.
    stiffness
        DG0 (3, 3) stiffness field (MPa, tissue axes).
    motions
        Prescribed displacements (µm) as functions of the load factor.
    model
        Material model (Hencky with the inversion barrier by default; ``law="linear"`` also works and
        converges in one iteration).
    load
        Optional external load: a function of the test function w returning a linear form (µN),
        applied as ``t · load(w)``.
    settings
        Newton settings.
    """

    def __init__(self, V: dolfinx.fem.FunctionSpace, stiffness: dolfinx.fem.Function,
                 motions: Sequence[PrescribedMotion] = (), model: materials.MaterialModel | None = None,
                 load: Callable[[ufl.Argument], ufl.Form] | None = None, settings: NewtonSettings | None = None):
        self.V = V
        self.comm = V.mesh.comm
        self.stiffness = stiffness
        self.model = model or materials.MaterialModel()
        self.settings = settings or NewtonSettings()
        self.motions = list(motions)
        self.rows = DirichletRows(V, motions)
        self.u = dolfinx.fem.Function(V, name="displacement")
        self.load_factor = 0.0
        self.steps: list[LoadStep] = []
        w, du = ufl.TestFunction(V), ufl.TrialFunction(V)
        dx = materials.measure(V.mesh, self.model)
        residual = materials.internal_force_form(self.u, w, stiffness, self.model, dx)
        self._residual_form = dolfinx.fem.form(residual)
        self._tangent_form = dolfinx.fem.form(ufl.derivative(residual, self.u, du))
        self._load_form = dolfinx.fem.form(load(w)) if load is not None else None
        self._load_vec = None
        if self._load_form is not None:
            self._load_vec = dolfinx.fem.petsc.assemble_vector(self._load_form)
            self._load_vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self._u_vec = _compat.petsc_vec(self.u)
        self._J = dolfinx.fem.petsc.create_matrix(self._tangent_form)
        self._assemble_tangent(self._J, constrained=False)
        self.diagonal = _mean_diagonal(self._J, self.comm)
        self._F = self._u_vec.duplicate()
        self._target_t = 0.0
        self._prescribed = np.zeros(len(self.rows.owned))
        self._predictor_ksp = None
        self._snes = self._create_snes()

    # ---------------------------------------------------------------- assembly
    def _assemble_tangent(self, A: PETSc.Mat, constrained: bool) -> None:
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(A, self._tangent_form)
        A.assemble()
        if constrained:
            A.zeroRowsColumns(self.rows.global_rows, self.diagonal)

    def _set_state(self, x: PETSc.Vec) -> None:
        if x.handle != self._u_vec.handle:
            x.copy(self._u_vec)
        self._u_vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)

    def _assemble_residual(self, F: PETSc.Vec, t: float) -> None:
        with F.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(F, self._residual_form)
        F.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self._load_vec is not None:
            F.axpy(-t, self._load_vec)

    def _snes_residual(self, snes, x: PETSc.Vec, F: PETSc.Vec) -> None:
        self._set_state(x)
        self._assemble_residual(F, self._target_t)
        owned = self.rows.owned
        # the prescribed rows carry d·(x − g): zero once the predictor has put g there
        F.array[owned] = self.diagonal * (x.array_r[owned] - self._prescribed)

    def _snes_jacobian(self, snes, x: PETSc.Vec, J: PETSc.Mat, P: PETSc.Mat) -> None:
        self._set_state(x)
        self._assemble_tangent(J, constrained=True)

    def _create_snes(self) -> PETSc.SNES:
        s = self.settings
        snes = PETSc.SNES().create(self.comm)
        snes.setType("newtonls")
        # the line search is set through the options database: petsc4py 3.18 has no getLineSearch()
        prefix = f"dolfdens_snes_{id(self)}_"
        snes.setOptionsPrefix(prefix)
        options = PETSc.Options()
        options[prefix + "snes_linesearch_type"] = s.line_search
        snes.setFromOptions()
        options.delValue(prefix + "snes_linesearch_type")
        snes.setFunction(self._snes_residual, self._F)
        snes.setJacobian(self._snes_jacobian, self._J)
        snes.setTolerances(rtol=0.0, atol=s.atol, stol=0.0, max_it=s.max_iterations)
        snes.setConvergenceHistory(length=s.max_iterations + 1, reset=True)
        snes.setErrorIfNotConverged(False)
        create_ksp(self._J, self.V, s.linear, snes.getKSP())
        snes.getKSP().setErrorIfNotConverged(False)
        return snes

    # ---------------------------------------------------------------- stepping
    def reaction(self) -> dolfinx.fem.Function:
        """f_int(u) − t·f_ext at the current state (µN): the reactions at the prescribed dofs."""
        out = dolfinx.fem.Function(self.V, name="reaction")
        vec = _compat.petsc_vec(out)
        self._assemble_residual(vec, self.load_factor)
        vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        return out

    def _free_residual_norm(self, t: float) -> float:
        """‖f_int(u) − t f_ext‖ over the free rows at the current state (µN); inf when not finite."""
        F = self._F.duplicate()
        self._assemble_residual(F, t)
        F.array[self.rows.owned] = 0.0
        norm = F.norm()
        F.destroy()
        return norm if np.isfinite(norm) else np.inf

    def _predict(self, t_from: float, t_to: float) -> None:
        """Start the step at ``t_to``: the prescribed dofs at their new values, the free ones from the
        tangent predictor when that lowers the residual, else where they were.

        The tangent (Euler) predictor solves K_t δ = Δt·f_ext − K_t[:, c] Δg on the free rows with
        δ_c = Δg. Near a material or structural instability K_t is indefinite or nearly singular and
        δ can be wild, so it is kept only when its residual is finite and below that of the plain
        start.
        """
        g_new = self.rows.values(t_to)
        x = self._u_vec
        delta = None
        if self.settings.predictor:
            K = self._J
            self._set_state(x)
            self._assemble_tangent(K, constrained=False)
            dg = x.duplicate()
            dg.set(0.0)
            dg.setValues(self.rows.global_rows, g_new - x.array_r[self.rows.owned])
            dg.assemble()
            b = x.duplicate()
            K.mult(dg, b)
            b.scale(-1.0)
            if self._load_vec is not None:
                b.axpy(t_to - t_from, self._load_vec)
            b.setValues(self.rows.global_rows, self.diagonal * (g_new - x.array_r[self.rows.owned]))
            b.assemble()
            K.zeroRowsColumns(self.rows.global_rows, self.diagonal)
            if self._predictor_ksp is None:
                self._predictor_ksp, _ = create_ksp(K, self.V, self.settings.linear)
            else:
                self._predictor_ksp.setOperators(K)
            delta = x.duplicate()
            self._predictor_ksp.solve(b, delta)
            if self._predictor_ksp.getConvergedReason() <= 0:
                delta.destroy()
                delta = None
            dg.destroy()
            b.destroy()
        x.array[self.rows.owned] = g_new
        self._set_state(x)
        if delta is not None:
            plain = self._free_residual_norm(t_to)
            delta.array[self.rows.owned] = 0.0
            x.axpy(1.0, delta)
            self._set_state(x)
            if not self._free_residual_norm(t_to) < plain:
                x.axpy(-1.0, delta)
                self._set_state(x)
            delta.destroy()

    def _force_scale(self) -> float:
        F = self._F.duplicate()
        self._assemble_residual(F, 0.0)
        scale = F.norm()
        if self._load_vec is not None:
            scale = max(scale, abs(self._target_t) * self._load_vec.norm())
        F.destroy()
        return scale

    def _newton(self, t_from: float, t_to: float) -> tuple[bool, dict]:
        self._target_t = t_to
        self._predict(t_from, t_to)
        self._prescribed = self.rows.values(t_to)
        s = self.settings
        # the round-off floor of the residual: entries of K (≈ d) times displacements, times ε_machine
        floor = 64.0 * np.finfo(float).eps * self.diagonal * self._u_vec.norm()
        atol = max(s.atol, s.rtol * self._force_scale(), floor)
        snes = self._snes
        snes.setTolerances(rtol=0.0, atol=atol, stol=0.0, max_it=s.max_iterations)
        snes.setConvergenceHistory(length=s.max_iterations + 1, reset=True)
        snes.solve(None, self._u_vec)
        reason = snes.getConvergedReason()
        residuals = [float(r) for r in snes.getConvergenceHistory()[0]]
        finite = bool(np.all(np.isfinite(residuals)))
        attempt = {"target": t_to, "reason": _SNES_REASONS.get(reason, str(reason)),
                   "iterations": snes.getIterationNumber(), "residuals": residuals, "tolerance": atol}
        return reason > 0 and finite, attempt

    def solve(self, n_steps: int = 10, t_end: float = 1.0,
              callback: Callable[["QuasiStaticSolver", LoadStep], None] | None = None) -> list[LoadStep]:
        """Advance from the current load factor to ``t_end`` in ``n_steps`` equal steps.

        A step on which Newton fails is halved (up to ``max_cuts`` times); the steps after it keep
        the smaller increment and double it again, up to the nominal one, whenever Newton needs at
        most half its iteration limit.

        Returns the converged :class:`LoadStep` records of this call; ``callback(solver, step)``
        runs after each. Raises :class:`NewtonFailure` when a step fails ``max_cuts + 1`` times.
        """
        if n_steps < 1:
            raise InputError(f"n_steps = {n_steps!r} must be ≥ 1")
        t = self.load_factor
        nominal = (t_end - t) / n_steps
        increment = nominal
        records = []
        step = len(self.steps)
        while t < t_end - 1e-14 * max(1.0, abs(t_end)):
            step += 1
            increment = min(increment, t_end - t)
            attempts = []
            saved = self._u_vec.copy()
            for cut in range(self.settings.max_cuts + 1):
                target = t + increment
                ok, attempt = self._newton(t, target)
                attempts.append(attempt)
                if ok:
                    break
                saved.copy(self._u_vec)
                self._set_state(self._u_vec)
                logger.debug(f"load step {step}: Newton {attempt['reason']} towards t = {target:.6g}; halving the step")
                increment *= 0.5
            else:
                saved.destroy()
                raise NewtonFailure(_failure_message(step, t, attempts), step, t, attempts)
            saved.destroy()
            t = target
            self.load_factor = t
            record = LoadStep(step, t, attempt["iterations"], attempt["residuals"], len(attempts) - 1, attempt["reason"])
            self.steps.append(record)
            records.append(record)
            # after a cut, grow the increment back (doubling, up to the nominal) once Newton finds it easy
            if attempt["iterations"] <= self.settings.max_iterations // 2:
                increment = min(2.0 * increment, nominal)
            if callback is not None:
                callback(self, record)
        return records


def _failure_message(step: int, t: float, attempts: list[dict]) -> str:
    lines = [f"Newton did not converge at load step {step} (last converged load factor t = {t:.6g}) "
             f"after {len(attempts)} attempt(s) with halved steps:"]
    for a in attempts:
        history = ", ".join(f"{r:.3e}" for r in a["residuals"]) or "none"
        lines.append(f"  towards t = {a['target']:.6g}: {a['reason']} after {a['iterations']} iterations "
                     f"(tolerance {a['tolerance']:.3e} µN); residual norms µN: {history}")
    lines.append("  try more load steps, a larger max_cuts, or check the boundary conditions and the mesh")
    return "\n".join(lines)
