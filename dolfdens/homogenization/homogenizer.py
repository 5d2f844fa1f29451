"""The homogeniser of a section: its effective plane-strain stiffness in tissue axes (1 = T, 2 = R).

Four elementary strain cases are imposed on the section's outer boundary — uniaxial T, uniaxial R,
biaxial and T–R shear, each of amplitude ``strain`` (Voigt ``[ε11, ε22, γ12]``, engineering
shear) — and the effective stress of each is measured. Cases 1, 2 and 4 give the columns of the
effective stiffness C (3 × 3, MPa, Voigt [11, 22, 12]); case 3 checks superposition
(σ(biaxial) = σ(T) + σ(R) for the linear law) and the symmetry C12 (case 2) = C21 (case 1) checks
the whole chain. Lumens (and masked holes) are free surfaces.

Boundary conditions (choose with ``boundary``)
------------------------------------------------
``"affine"`` (default; kinematic, Hill's upper bound)
    u = ε̄ · (x − x_c) on every node of the outer boundary (x_c the bounding-box centre). The
    effective stress comes from the reaction forces R_n at those nodes::

        σ̄ = (1 / A) Σ_n R_n ⊗ (x_n − x_c)        (symmetrised; MPa)

    — for the linear law Σ_n R_n ⊗ x_n = ∫ σ dA over the solid exactly (the P2 interpolation
    reproduces x), so σ̄ is the area average of the stress over the section, lumens counted with
    zero stress. For the large-strain laws it is the mean first Piola (nominal) stress.
``"minimal"`` (minimal kinematic; static, Hill's lower bound)
    Only the mean strain ε̄ = (1/A_Γ) ∫_Γ sym(u ⊗ n) ds is prescribed (Mesarovic & Padbidri,
    Phil. Mag. 85, 2005); its Lagrange multiplier is a uniform traction t = σ̄ n on the boundary.
    Being linear, it is computed as three uniform-traction (unit σ̄) solutions, rigid motions held by
    three pinned dofs on which the self-equilibrated loads leave no reaction; their mean strains
    give the compliance, whose inverse is C; the four strain cases follow by superposition. Linear
    law only.

``"periodic"`` (a tile of a periodic tissue, :mod:`.periodic`)
    u(x⁺) = u(x⁻) + ε̄ · L on every pair of outline nodes one lattice vector L apart; the
    effective stress is the tile average σ̄ = (1/(W H)) ∫ σ dA. Needs ``period`` = (W, H) (µm;
    ``dolfdens grow --periodic`` records it). Linear law, one rank.

The true stiffness of the section lies between the first two (affine ≥ minimal in the sense of
quadratic forms); they approach each other as the section grows. On a periodic tile the
periodic estimate lies between them.

Normalisation (choose with ``area_basis``)
------------------------------------------
``"bounding_box"`` (this class's default; the command line defaults to ``"section"``): A = W · H, the width and height of the
section's bounding box — what force / (width · depth) over a displacement / height on a specimen
gives. ``"section"``: A = A_Γ, the area enclosed by the outer boundary (lumens included): the Hill
average. They differ by the fraction of the bounding box that the section's irregular outline
leaves empty (5–6 % for the grown sections, 34 % for the segmented micrograph).

Engineering constants of the result: :mod:`dolfdens.homogenization.results`. Units: µm, MPa,
strain dimensionless.
"""
from __future__ import annotations

import numpy as np
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.homogenization.results import EffectiveStiffness, StrainCase
from dolfdens.homogenization.section import boundary_measure, enclosed_area, integrate, mesh_extent
from dolfdens.model import materials
from dolfdens.solvers.implicit import (LinearSolverSettings, LinearStaticSolver, NewtonSettings,
                                       QuasiStaticSolver)
from dolfdens.solvers.problem import PrescribedMotion

BOUNDARY_CONDITIONS = ("affine", "minimal", "periodic")
AREA_BASES = ("bounding_box", "section")

#: The four elementary strain cases: name → Voigt direction [ε11, ε22, γ12] (times the amplitude).
STRAIN_CASES = {
    "uniaxial_T": np.array([1.0, 0.0, 0.0]),
    "uniaxial_R": np.array([0.0, 1.0, 0.0]),
    "biaxial": np.array([1.0, 1.0, 0.0]),
    "shear_TR": np.array([0.0, 0.0, 1.0]),
}


def strain_tensor_of_voigt(voigt: np.ndarray) -> np.ndarray:
    """The 2 × 2 strain tensor of a Voigt strain ``[e11, e22, 2 e12]`` (engineering shear)."""
    return np.array([[voigt[0], 0.5 * voigt[2]], [0.5 * voigt[2], voigt[1]]])


class SectionHomogenizer:
    """Effective stiffness of a section; reusable when only the stiffness field's values change.

    Parameters
    ----------
    stiffness
        DG0 (3, 3) stiffness field (MPa, tissue axes) on the section's mesh (6-node triangles).
    boundary_facets
        Local indices of the outer-boundary facets the strain is imposed on (tag 1 of a tissue
        mesh, without masked holes: :func:`outline_facets`).
    section_facets
        Facets whose enclosed area is the section area (default ``boundary_facets``; a tissue passes
        all tag-1 facets so that holes are left out of the section, as docs/theory.md §6 counts porosity).
    boundary
        ``"affine"`` or ``"minimal"`` (module docstring).
    area_basis
        ``"bounding_box"`` or ``"section"`` (module docstring).
    strain
        Amplitude of the strain cases (dimensionless); irrelevant for the linear law, the secant
        amplitude for the large-strain laws.
    model
        Material model: ``law="linear"`` (default; the small-strain stiffness), ``"hencky"`` or
        ``"svk"`` (the same forms as the explicit solver, solved by Newton in ``n_steps`` load steps).
    linear, newton
        Solver settings.
    """

    def __init__(self, stiffness: dolfinx.fem.Function, boundary_facets: np.ndarray,
                 section_facets: np.ndarray | None = None, *, boundary: str = "affine",
                 area_basis: str = "bounding_box", strain: float = 1e-3,
                 model: materials.MaterialModel | None = None, linear: LinearSolverSettings | None = None,
                 newton: NewtonSettings | None = None, n_steps: int = 2,
                 period: tuple[float, float] | None = None):
        if boundary not in BOUNDARY_CONDITIONS:
            raise InputError(f"boundary condition {boundary!r} is not known; use 'affine', 'minimal' or 'periodic'")
        if area_basis not in AREA_BASES:
            raise InputError(f"area basis {area_basis!r} is not known; use 'bounding_box' or 'section'")
        if not 0 < abs(strain) < 0.2:
            raise InputError(f"strain amplitude {strain!r} must be non-zero and below 0.2 in magnitude")
        self.model = model or materials.MaterialModel(law="linear")
        if boundary in ("minimal", "periodic") and not self.model.linear:
            raise InputError(f"the {boundary} boundary condition is implemented for the linear law only; "
                             "use the law 'linear' or the 'affine' boundary condition")
        if boundary == "periodic":
            if period is None:
                raise InputError("the periodic boundary condition needs the tile's period (W, H) in µm: a section "
                                 "grown with --periodic records it")
            if stiffness.function_space.mesh.comm.size > 1:
                raise InputError("the periodic boundary condition runs on one rank (tiles are small); run "
                                 "without mpirun")
            period = tuple(float(p) for p in period)
            if len(period) != 2 or not all(p > 0 for p in period):
                raise InputError(f"period {period!r} must be two positive lengths (W, H) in µm")
        self.period = period
        self.stiffness = stiffness
        self.mesh = mesh = stiffness.function_space.mesh
        self.comm = mesh.comm
        mesh.topology.create_connectivity(mesh.topology.dim - 1, mesh.topology.dim)
        self.V = _compat.vector_function_space(mesh)
        self.boundary = boundary
        self.area_basis = area_basis
        self.strain = float(strain)
        self.linear_settings = linear or LinearSolverSettings()
        self.newton_settings = newton or NewtonSettings(linear=self.linear_settings)
        self.n_steps = n_steps
        self.facets = np.asarray(boundary_facets, dtype=np.int32)
        if self.comm.allreduce(len(self.facets), op=MPI.SUM) == 0:
            raise InputError("the section has no outer-boundary facets to impose the strain on")
        low, high = mesh_extent(mesh)
        self.centre = 0.5 * (low + high)
        self.width, self.height = float(high[0] - low[0]), float(high[1] - low[1])
        self.enclosed_area = enclosed_area(mesh, self.facets)
        self.section_area = (self.enclosed_area if section_facets is None
                             else enclosed_area(mesh, np.asarray(section_facets, dtype=np.int32)))
        self.solid_area = integrate(mesh, dolfinx.fem.Constant(mesh, _compat.ScalarType(1.0)) * ufl.dx(domain=mesh))
        self.area = self.width * self.height if area_basis == "bounding_box" else self.enclosed_area
        if boundary == "periodic":
            # a tile's outline encloses exactly one period: both bases are W·H
            tile = period[0] * period[1]
            if abs(self.enclosed_area / tile - 1) > 1e-6:
                raise InputError(f"the outline encloses {self.enclosed_area:.6g} µm², not the period's "
                                 f"{tile:.6g} µm²: the mesh is not a tile of period {period}")
            self.area = tile
        blocks = dolfinx.fem.locate_dofs_topological(self.V, mesh.topology.dim - 1, self.facets)
        self.boundary_dofs = np.sort(np.concatenate([2 * blocks, 2 * blocks + 1])).astype(np.int32)
        self.positions = self.V.tabulate_dof_coordinates()[:, :2] - self.centre
        self._linear_solver = None
        self._boundary_values = np.zeros(len(self.boundary_dofs))
        #: displacement (µm) of each strain case of the last :meth:`compute` (affine boundary), or of
        #: each unit-traction case "traction_11", "traction_22", "traction_12" (minimal)
        self.displacements: dict[str, dolfinx.fem.Function] = {}

    # ---------------------------------------------------------------- affine
    def _affine_values(self, direction: np.ndarray) -> np.ndarray:
        """u = ε̄ (x − x_c) at the boundary dofs (µm) for the strain ``strain · direction``."""
        gradient = self.strain * strain_tensor_of_voigt(direction)
        return (self.positions @ gradient.T).ravel()[self.boundary_dofs]

    def _affine_motion(self, direction: np.ndarray) -> PrescribedMotion:
        values = self._affine_values(direction)
        return PrescribedMotion("outer boundary", self.boundary_dofs, lambda t: t * values)

    def _mean_stress(self, reaction: dolfinx.fem.Function) -> np.ndarray:
        """σ̄ = (1/A) Σ_n R_n ⊗ (x_n − x_c) over the owned constrained dofs, symmetrised, Voigt (MPa)."""
        n_owned = self.V.dofmap.index_map.size_local * 2
        dofs = self.boundary_dofs[self.boundary_dofs < n_owned]
        nodes, components = dofs // 2, dofs % 2
        R = reaction.x.array[dofs]
        local = np.zeros((2, 2))
        np.add.at(local, (components, 0), R * self.positions[nodes, 0])
        np.add.at(local, (components, 1), R * self.positions[nodes, 1])
        sigma = np.asarray(self.comm.allreduce(local, op=MPI.SUM)) / self.area
        return np.array([sigma[0, 0], sigma[1, 1], 0.5 * (sigma[0, 1] + sigma[1, 0])])

    def _affine_cases(self) -> tuple[list[StrainCase], dict]:
        cases, info = [], {}
        if self.model.linear:
            # one solver, one factorisation: the four cases differ only in the prescribed values
            if self._linear_solver is None:
                motion = PrescribedMotion("outer boundary", self.boundary_dofs,
                                          lambda t: t * self._boundary_values)
                self._linear_solver = LinearStaticSolver(self.V, self.stiffness, [motion], self.model,
                                                         self.linear_settings)
            else:
                self._linear_solver.update_stiffness()
            solver = self._linear_solver
            iterations = []
            for name, direction in STRAIN_CASES.items():
                self._boundary_values = self._affine_values(direction)
                solution = solver.solve(1.0)
                self.displacements[name] = solution.u
                iterations.append(solution.iterations)
                cases.append(StrainCase(name, self.strain * direction, self._mean_stress(solution.reaction)))
            info = {"method": solver.method, "iterations": iterations}
        else:
            newton_iterations = []
            for name, direction in STRAIN_CASES.items():
                solver = QuasiStaticSolver(self.V, self.stiffness, [self._affine_motion(direction)], self.model,
                                           settings=self.newton_settings)
                steps = solver.solve(self.n_steps)
                self.displacements[name] = solver.u
                newton_iterations.append([s.iterations for s in steps])
                cases.append(StrainCase(name, self.strain * direction, self._mean_stress(solver.reaction())))
            info = {"method": "newton", "newton_iterations": newton_iterations}
        return cases, info

    # ---------------------------------------------------------------- minimal kinematic
    def _pins(self) -> list[PrescribedMotion]:
        """Three dofs that hold the rigid motions: both components of the boundary node with the
        smallest x (then y), the y component of the one with the largest x."""
        n_owned_nodes = self.V.dofmap.index_map.size_local
        nodes = np.unique(self.boundary_dofs // 2)
        nodes = nodes[nodes < n_owned_nodes]
        x = self.positions[nodes]
        big = np.inf
        first = (x[np.lexsort((x[:, 1], x[:, 0]))[0]] if len(x) else np.array([big, big]))
        last = (x[np.lexsort((-x[:, 1], -x[:, 0]))[0]] if len(x) else np.array([-big, -big]))
        all_first = self.comm.allgather(tuple(first))
        all_last = self.comm.allgather(tuple(last))
        rank_first = min(range(self.comm.size), key=lambda r: all_first[r])
        rank_last = max(range(self.comm.size), key=lambda r: all_last[r])
        dofs_a, dofs_b = np.zeros(0, dtype=np.int32), np.zeros(0, dtype=np.int32)
        if self.comm.rank == rank_first:
            node = nodes[np.lexsort((x[:, 1], x[:, 0]))[0]]
            dofs_a = np.array([2 * node, 2 * node + 1], dtype=np.int32)
        if self.comm.rank == rank_last:
            node = nodes[np.lexsort((-x[:, 1], -x[:, 0]))[0]]
            dofs_b = np.array([2 * node + 1], dtype=np.int32)
        return [PrescribedMotion("pin", dofs_a, lambda t: 0.0), PrescribedMotion("pin_y", dofs_b, lambda t: 0.0)]

    def _minimal_cases(self) -> tuple[list[StrainCase], dict]:
        mesh = self.mesh
        if self._linear_solver is None:
            self._linear_solver = LinearStaticSolver(self.V, self.stiffness, self._pins(), self.model,
                                                     self.linear_settings)
        else:
            self._linear_solver.update_stiffness()
        solver = self._linear_solver
        n = ufl.FacetNormal(mesh)
        ds = boundary_measure(mesh, self.facets, self.model)
        w = ufl.TestFunction(self.V)
        u = dolfinx.fem.Function(self.V)
        # mean-strain functionals (1/A_Γ) ∫_Γ sym(u ⊗ n) ds, Voigt with engineering shear
        strain_forms = [dolfinx.fem.form(u[0] * n[0] * ds), dolfinx.fem.form(u[1] * n[1] * ds),
                        dolfinx.fem.form((u[0] * n[1] + u[1] * n[0]) * ds)]
        compliance = np.zeros((3, 3))
        pin_reaction = 0.0
        load_norm = 0.0
        for j, unit in enumerate((np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [0.0, 1.0]]),
                                  np.array([[0.0, 1.0], [1.0, 0.0]]))):
            traction = ufl.dot(ufl.as_matrix(unit.tolist()), n)
            load = solver.assemble_load(ufl.dot(traction, w) * ds)
            solution = solver.solve(1.0, load=load, out=u)
            self.displacements[("traction_11", "traction_22", "traction_12")[j]] = u.copy()
            compliance[:, j] = [self.comm.allreduce(dolfinx.fem.assemble_scalar(f), op=MPI.SUM)
                                for f in strain_forms]
            pin_reaction = max(pin_reaction, _pinned_reaction(solution.reaction, solver))
            load_norm = max(load_norm, load.norm())
            load.destroy()
        compliance /= self.enclosed_area
        C_hill = np.linalg.inv(compliance)
        C = C_hill * self.enclosed_area / self.area
        cases = [StrainCase(name, self.strain * d, C @ (self.strain * d)) for name, d in STRAIN_CASES.items()]
        info = {"method": solver.method, "compliance_hill_per_mpa": compliance.tolist(),
                "pin_reaction_over_load": pin_reaction / load_norm if load_norm else 0.0}
        return cases, info

    # ---------------------------------------------------------------- periodic
    def _periodic_cases(self) -> tuple[list[StrainCase], dict]:
        from dolfdens.homogenization.periodic import PeriodicSystem, csr_from_petsc

        dx = materials.measure(self.mesh, self.model)
        du, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        K = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(materials.internal_force_form(
            du, w, self.stiffness, self.model, dx)))
        K.assemble()
        nodes = np.unique(self.boundary_dofs // 2)
        system = PeriodicSystem(csr_from_petsc(K), nodes, self.positions, self.period)
        K.destroy()
        u = dolfinx.fem.Function(self.V)
        sigma = materials.linear_stress(u, self.stiffness)
        stress_forms = [dolfinx.fem.form(component * dx) for component in (sigma[0, 0], sigma[1, 1], sigma[0, 1])]
        cases, imbalance = [], 0.0
        for name, direction in STRAIN_CASES.items():
            values, balance = system.solve(self.strain * strain_tensor_of_voigt(direction))
            u.x.array[:] = values
            u.x.scatter_forward()
            imbalance = max(imbalance, balance)
            self.displacements[name] = u.copy()
            mean = np.array([dolfinx.fem.assemble_scalar(f) for f in stress_forms]) / self.area
            cases.append(StrainCase(name, self.strain * direction, mean))
        info = {"method": "scipy splu (periodic elimination)", "periodic_groups": system.n_groups,
                "traction_imbalance": imbalance, "period_um": list(self.period)}
        return cases, info

    # ---------------------------------------------------------------- result
    def compute(self) -> EffectiveStiffness:
        """Solve the strain cases with the current stiffness values; collective."""
        cases, info = {"affine": self._affine_cases, "minimal": self._minimal_cases,
                       "periodic": self._periodic_cases}[self.boundary]()
        by_name = {c.name: c for c in cases}
        C = np.column_stack([by_name[n].stress / self.strain for n in ("uniaxial_T", "uniaxial_R", "shear_TR")])
        info["dofs"] = self.V.dofmap.index_map.size_global * 2
        return EffectiveStiffness(C, cases, self.boundary, self.area_basis, self.model.law, self.strain, self.area,
                                  self.width, self.height, self.enclosed_area, self.solid_area, self.section_area, info)


def _pinned_reaction(reaction: dolfinx.fem.Function, solver: LinearStaticSolver) -> float:
    """Largest |reaction| on the pinned dofs (µN, over ranks): zero for self-equilibrated loads."""
    values = reaction.x.array[solver.rows.owned]
    return solver.comm.allreduce(float(np.abs(values).max()) if len(values) else 0.0, op=MPI.MAX)


def homogenize(stiffness: dolfinx.fem.Function, boundary_facets: np.ndarray, **options) -> EffectiveStiffness:
    """Effective stiffness (MPa) of the section meshed under ``stiffness`` (DG0 (3, 3), MPa).

    ``boundary_facets`` are the local outer-boundary facets the strain is imposed on; ``options``
    are those of :class:`SectionHomogenizer` (boundary, area_basis, strain, model, solvers).
    """
    return SectionHomogenizer(stiffness, boundary_facets, **options).compute()
