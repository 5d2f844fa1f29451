"""Homogenisation of a tissue section: its effective plane-strain stiffness in tissue axes (1 = T, 2 = R).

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
    zero stress. For SVK it is the mean first Piola (nominal) stress.
``"minimal"`` (minimal kinematic; static, Hill's lower bound)
    Only the mean strain ε̄ = (1/A_Γ) ∫_Γ sym(u ⊗ n) ds is prescribed (Mesarovic & Padbidri,
    Phil. Mag. 85, 2005); its Lagrange multiplier is a uniform traction t = σ̄ n on the boundary.
    Being linear, it is computed as three uniform-traction (unit σ̄) solutions, rigid motions held by
    three pinned dofs on which the self-equilibrated loads leave no reaction; their mean strains
    give the compliance, whose inverse is C; the four strain cases follow by superposition. Linear
    law only.

The true stiffness of the section lies between the two (affine ≥ minimal in the sense of
quadratic forms); they approach each other as the section grows.

Normalisation (choose with ``area_basis``)
------------------------------------------
``"bounding_box"`` (default, as the issue asks): A = W · H, the width and height of the
section's bounding box — what force / (width · depth) over a displacement / height on a specimen
gives. ``"section"``: A = A_Γ, the area enclosed by the outer boundary (lumens included): the Hill
average. They differ by the fraction of the bounding box that the section's irregular outline
leaves empty (5–6 % for the grown sections, 34 % for the segmented micrograph).

Engineering constants from the compliance S = C⁻¹ of the symmetrised C, as SPEC §2 does for the
wall: E_T = 1/S11, E_R = 1/S22, G_RT = 1/S66, ν_TR = −S12 E_T, ν_RT = −S12 E_R. They are
*plane-strain* apparent constants (the L direction held, ε_L = 0): for an isotropic solid
E_T = E/(1 − ν²) and ν_TR = ν/(1 − ν).

Units: µm, MPa inside (GPa only in :meth:`EffectiveStiffness.summary`), strain dimensionless,
moisture a mass fraction.
"""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Sequence

import numpy as np
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
from dolfdens import _compat, units
from dolfdens.errors import InputError
from dolfdens.model import materials
from dolfdens.solvers.explicit import PrescribedMotion
from dolfdens.solvers.implicit import (LinearSolverSettings, LinearStaticSolver, NewtonSettings,
                                       QuasiStaticSolver)

BOUNDARY_CONDITIONS = ("affine", "minimal")
AREA_BASES = ("bounding_box", "section")

#: The four elementary strain cases: name → Voigt direction [ε11, ε22, γ12] (times the amplitude).
STRAIN_CASES = {
    "uniaxial_T": np.array([1.0, 0.0, 0.0]),
    "uniaxial_R": np.array([0.0, 1.0, 0.0]),
    "biaxial": np.array([1.0, 1.0, 0.0]),
    "shear_TR": np.array([0.0, 0.0, 1.0]),
}

#: Moisture contents and lignin factors of the study's table (SPEC §6), for :func:`sweep_tissue`.
STUDY_MOISTURES = (0.0, 0.06, 0.12, 0.18, 0.24, 0.30)
STUDY_REDS = (0.2, 0.4, 0.6, 0.8, 1.0)

#: Keys of :meth:`EffectiveStiffness.summary` that are stiffnesses (GPa there).
STIFFNESS_KEYS = ("C11", "C22", "C12", "C66", "E_T", "E_R", "G_RT")


# ------------------------------------------------------------------------------------------
# results


@dataclasses.dataclass
class StrainCase:
    """One elementary case: imposed mean strain and measured effective stress (Voigt, MPa)."""

    name: str
    strain: np.ndarray
    stress: np.ndarray


def engineering_constants(C: np.ndarray) -> dict[str, float]:
    """Plane-strain apparent constants of a 3 × 3 Voigt stiffness (MPa) in tissue axes (1 = T, 2 = R).

    From S = C⁻¹ (SPEC §2's convention): E_T = 1/S11, E_R = 1/S22, G_RT = 1/S66 (MPa),
    ν_TR = −S12 E_T (contraction along R under a T load), ν_RT = −S12 E_R, and the shear
    couplings η_T6 = S16 G_RT, η_R6 = S26 G_RT that rotated orthotropic walls bring.
    """
    C = np.asarray(C, dtype=float)
    if C.shape != (3, 3):
        raise InputError(f"expected a 3 × 3 Voigt stiffness, got shape {C.shape}")
    S = np.linalg.inv(0.5 * (C + C.T))
    E_T, E_R, G = 1.0 / S[0, 0], 1.0 / S[1, 1], 1.0 / S[2, 2]
    return {"E_T": E_T, "E_R": E_R, "G_RT": G, "nu_TR": -S[0, 1] * E_T, "nu_RT": -S[0, 1] * E_R,
            "eta_T6": S[0, 2] * G, "eta_R6": S[1, 2] * G}


@dataclasses.dataclass
class EffectiveStiffness:
    """The effective plane-strain stiffness of a section and how it was obtained.

    Attributes
    ----------
    stiffness
        Raw 3 × 3 Voigt stiffness (MPa): column j is the stress of case j (T, R, shear) over its
        strain, not symmetrised.
    cases
        The four :class:`StrainCase` results.
    boundary, area_basis, model_kind
        The choices made (see the module docstring).
    strain
        Amplitude of the strain cases.
    area
        The area the stress is normalised by (µm²).
    width, height
        Bounding box of the section (µm).
    enclosed_area
        Area enclosed by the loaded outer boundary, lumens and holes included (µm²).
    solid_area
        Area of the mesh (cell walls and CML), µm².
    section_area
        Area of the section with holes left out, lumens included (µm²; SPEC §6).
    solver
        Details of the solves (method, dofs, iterations).
    """

    stiffness: np.ndarray
    cases: list[StrainCase]
    boundary: str
    area_basis: str
    model_kind: str
    strain: float
    area: float
    width: float
    height: float
    enclosed_area: float
    solid_area: float
    section_area: float
    solver: dict = dataclasses.field(default_factory=dict)

    @property
    def porosity(self) -> float:
        """Σ lumen areas / section area = 1 − solid area / section area (SPEC §6)."""
        return 1.0 - self.solid_area / self.section_area

    @property
    def symmetric(self) -> np.ndarray:
        """(C + Cᵀ)/2, MPa."""
        return 0.5 * (self.stiffness + self.stiffness.T)

    @property
    def symmetry_error(self) -> float:
        """|C12 − C21| / max(|C12|, |C21|): C12 from the R case against C21 from the T case."""
        C = self.stiffness
        return float(abs(C[0, 1] - C[1, 0]) / max(abs(C[0, 1]), abs(C[1, 0]), 1e-300))

    @property
    def asymmetry(self) -> float:
        """‖C − Cᵀ‖ / ‖C‖ (Frobenius), all off-diagonal pairs at once."""
        C = self.stiffness
        return float(np.linalg.norm(C - C.T) / np.linalg.norm(C))

    @property
    def superposition_error(self) -> float:
        """‖σ(biaxial) − σ(T) − σ(R)‖ / ‖σ(biaxial)‖: zero for the linear law."""
        s = {c.name: c.stress for c in self.cases}
        return float(np.linalg.norm(s["biaxial"] - s["uniaxial_T"] - s["uniaxial_R"]) / np.linalg.norm(s["biaxial"]))

    def engineering_constants(self) -> dict[str, float]:
        """E_T, E_R, G_RT (MPa), ν_TR, ν_RT, η_T6, η_R6 of the symmetrised C (:func:`engineering_constants`)."""
        return engineering_constants(self.stiffness)

    def summary(self) -> dict:
        """Everything as plain numbers, stiffnesses in **GPa** (the CLI's JSON).

        Required keys: C11, C22, C12, C66, E_T, E_R, G_RT, nu_TR, nu_RT, porosity; C12 and the
        shear couplings C16, C26 are taken from the symmetrised C; the raw C21 is also given.
        """
        C = self.symmetric
        gpa = units.mpa_to_gpa
        engineering = self.engineering_constants()
        return {
            "C11": float(gpa(C[0, 0])), "C22": float(gpa(C[1, 1])), "C12": float(gpa(C[0, 1])),
            "C66": float(gpa(C[2, 2])),
            "E_T": float(gpa(engineering["E_T"])), "E_R": float(gpa(engineering["E_R"])),
            "G_RT": float(gpa(engineering["G_RT"])),
            "nu_TR": float(engineering["nu_TR"]), "nu_RT": float(engineering["nu_RT"]),
            "porosity": float(self.porosity),
            "C16": float(gpa(C[0, 2])), "C26": float(gpa(C[1, 2])),
            "C12_from_R_case": float(gpa(self.stiffness[0, 1])), "C21_from_T_case": float(gpa(self.stiffness[1, 0])),
            "symmetry_error": self.symmetry_error, "superposition_error": self.superposition_error,
            "boundary": self.boundary, "area_basis": self.area_basis, "model": self.model_kind,
            "strain": self.strain, "area_um2": self.area, "width_um": self.width, "height_um": self.height,
            "section_area_um2": self.section_area, "unit": "GPa",
        }


# ------------------------------------------------------------------------------------------
# geometry of a section


def _allreduce_extent(mesh) -> tuple[np.ndarray, np.ndarray]:
    x = mesh.geometry.x[:, :2]
    low, high = np.empty(2), np.empty(2)
    mesh.comm.Allreduce(x.min(axis=0) if len(x) else np.full(2, np.inf), low, op=MPI.MIN)
    mesh.comm.Allreduce(x.max(axis=0) if len(x) else np.full(2, -np.inf), high, op=MPI.MAX)
    return low, high


def _boundary_measure(mesh, facets: np.ndarray, model: materials.MaterialModel):
    tags = _compat.meshtags(mesh, mesh.topology.dim - 1, facets, 1)
    return ufl.Measure("ds", domain=mesh, subdomain_data=tags,
                       metadata={"quadrature_degree": max(model.quadrature_degree, 3)})(1)


def _integrate(mesh, integrand) -> float:
    return mesh.comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(integrand)), op=MPI.SUM)


def enclosed_area(mesh, facets: np.ndarray) -> float:
    """½ ∮ x · n ds over ``facets`` (µm²): the area enclosed by a closed boundary, holes subtracted.

    n is the outward normal of the mesh, so the facets of an inner hole count negatively.
    """
    x = ufl.SpatialCoordinate(mesh)
    ds = _boundary_measure(mesh, facets, materials.MaterialModel())
    return 0.5 * _integrate(mesh, ufl.dot(x, ufl.FacetNormal(mesh)) * ds)


def outline_facets(tissue) -> np.ndarray:
    """Local facets of a tissue mesh's outer outline(s): tag-1 facets that do not lie on a masked hole.

    The mesher tags outlines and holes alike as outer boundary (SPEC §3); a hole is an internal
    free surface like a lumen, so the homogenisation loads the outlines only. A facet belongs to
    the curve (outline or hole polygon of the geometry) whose points lie nearest its midpoint.
    """
    from scipy.spatial import cKDTree

    from dolfdens.meshing import tags as tagging

    mesh = tissue.mesh
    facets = _compat.tag_indices(tissue.facet_tags, tagging.OUTER_BOUNDARY_TAG)
    holes = tissue.geometry.holes
    if not holes or not len(facets):
        return facets
    midpoints = dolfinx.mesh.compute_midpoints(mesh, mesh.topology.dim - 1, facets)[:, :2]
    to_outline = cKDTree(np.vstack(tissue.geometry.outlines)).query(midpoints)[0]
    to_hole = cKDTree(np.vstack(holes)).query(midpoints)[0]
    return facets[to_outline <= to_hole]


# ------------------------------------------------------------------------------------------
# the homogenisation


def _voigt_strain_tensor(voigt: np.ndarray) -> np.ndarray:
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
        all tag-1 facets so that holes are left out of the section, as SPEC §6 counts porosity).
    boundary
        ``"affine"`` or ``"minimal"`` (module docstring).
    area_basis
        ``"bounding_box"`` or ``"section"`` (module docstring).
    strain
        Amplitude of the strain cases (dimensionless); irrelevant for the linear law, the secant
        amplitude for SVK.
    model
        Material model: ``kind="linear"`` (default; the small-strain stiffness) or ``"svk"`` (the
        same SVK forms as the explicit solver, solved by Newton in ``n_steps`` load steps).
    linear, newton
        Solver settings.
    """

    def __init__(self, stiffness: dolfinx.fem.Function, boundary_facets: np.ndarray,
                 section_facets: np.ndarray | None = None, *, boundary: str = "affine",
                 area_basis: str = "bounding_box", strain: float = 1e-3,
                 model: materials.MaterialModel | None = None, linear: LinearSolverSettings | None = None,
                 newton: NewtonSettings | None = None, n_steps: int = 2):
        if boundary not in BOUNDARY_CONDITIONS:
            raise InputError(f"boundary condition {boundary!r} is not known; use 'affine' or 'minimal'")
        if area_basis not in AREA_BASES:
            raise InputError(f"area basis {area_basis!r} is not known; use 'bounding_box' or 'section'")
        if not 0 < abs(strain) < 0.2:
            raise InputError(f"strain amplitude {strain!r} must be non-zero and below 0.2 in magnitude")
        self.model = model or materials.MaterialModel(kind="linear")
        if boundary == "minimal" and self.model.kind != "linear":
            raise InputError("the minimal-kinematic boundary condition is implemented for the linear law only; "
                             "use model kind 'linear' or the 'affine' boundary condition")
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
        low, high = _allreduce_extent(mesh)
        self.centre = 0.5 * (low + high)
        self.width, self.height = float(high[0] - low[0]), float(high[1] - low[1])
        self.enclosed_area = enclosed_area(mesh, self.facets)
        self.section_area = (self.enclosed_area if section_facets is None
                             else enclosed_area(mesh, np.asarray(section_facets, dtype=np.int32)))
        self.solid_area = _integrate(mesh, dolfinx.fem.Constant(mesh, _compat.ScalarType(1.0)) * ufl.dx(domain=mesh))
        self.area = self.width * self.height if area_basis == "bounding_box" else self.enclosed_area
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
        gradient = self.strain * _voigt_strain_tensor(direction)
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
        if self.model.kind == "linear":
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
        ds = _boundary_measure(mesh, self.facets, self.model)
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

    # ---------------------------------------------------------------- result
    def compute(self) -> EffectiveStiffness:
        """Solve the strain cases with the current stiffness values; collective."""
        cases, info = self._affine_cases() if self.boundary == "affine" else self._minimal_cases()
        by_name = {c.name: c for c in cases}
        C = np.column_stack([by_name[n].stress / self.strain for n in ("uniaxial_T", "uniaxial_R", "shear_TR")])
        info["dofs"] = self.V.dofmap.index_map.size_global * 2
        return EffectiveStiffness(C, cases, self.boundary, self.area_basis, self.model.kind, self.strain, self.area,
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


# ------------------------------------------------------------------------------------------
# tissue meshes


def tissue_homogenizer(tissue, moisture: float, red: float, params=None, **options) -> SectionHomogenizer:
    """A :class:`SectionHomogenizer` for a :class:`~dolfdens.meshing.load.TissueMesh` at ω and ``red``.

    ``moisture`` ω is a mass fraction (0–0.30), ``red`` the lignin factor (0 < red ≤ 1); walls get
    the micromechanics stiffness of their own thickness rotated by the wall orientation, the CML
    its isotropic stiffness (:func:`dolfdens.model.tissue.tissue_stiffness`). The strain is imposed
    on the outlines; masked holes stay free and are left out of the section area.
    """
    from dolfdens.meshing import tags as tagging
    from dolfdens.model.tissue import tissue_stiffness

    units.check_moisture(moisture)
    units.check_red(red)
    stiffness = tissue_stiffness(tissue, moisture, red, params)
    all_outer = _compat.tag_indices(tissue.facet_tags, tagging.OUTER_BOUNDARY_TAG)
    if options.get("boundary") == "minimal" and len(tissue.geometry.outlines) > 1:
        raise InputError(f"{tissue.path}: the section has {len(tissue.geometry.outlines)} separate outlines; "
                         "the minimal-kinematic condition needs one connected section (use 'affine')")
    return SectionHomogenizer(stiffness, outline_facets(tissue), all_outer, **options)


def homogenize_tissue(tissue, moisture: float, red: float, params=None, **options) -> EffectiveStiffness:
    """Effective stiffness (MPa) of a tissue mesh at moisture ω (mass fraction) and lignin factor ``red``."""
    return tissue_homogenizer(tissue, moisture, red, params, **options).compute()


@dataclasses.dataclass
class Sweep:
    """Effective stiffness over a grid of moisture contents and lignin factors.

    ``results[i][j]`` is at ``reds[i]``, ``moistures[j]``; ``reference`` is the dry intact state
    (ω = 0, red = 1) every value is normalised by.
    """

    moistures: tuple[float, ...]
    reds: tuple[float, ...]
    results: list[list[EffectiveStiffness]]
    reference: EffectiveStiffness
    name: str = ""

    def values(self, key: str) -> np.ndarray:
        """(n_red, n_moisture) values of a :meth:`EffectiveStiffness.summary` key (GPa for stiffnesses)."""
        return np.array([[r.summary()[key] for r in row] for row in self.results])

    def normalised(self, key: str) -> np.ndarray:
        """:meth:`values` divided by the dry intact value."""
        return self.values(key) / self.reference.summary()[key]

    def summary(self) -> dict:
        keys = (*STIFFNESS_KEYS, "nu_TR", "nu_RT")
        return {"mesh": self.name, "moisture": list(self.moistures), "red": list(self.reds),
                "reference": self.reference.summary(), "unit": "GPa",
                "normalised": {k: self.normalised(k).tolist() for k in keys},
                "values": {k: self.values(k).tolist() for k in keys},
                "porosity": self.reference.porosity}


def sweep_tissue(tissue, moistures: Sequence[float] = STUDY_MOISTURES, reds: Sequence[float] = STUDY_REDS,
                 params=None, progress=None, **options) -> Sweep:
    """Effective stiffness on the grid ``reds`` × ``moistures`` (mass fractions), normalised by dry intact.

    One homogenizer is reused: only the stiffness values change between grid points, so the forms
    are compiled once.
    """
    from dolfdens.model.tissue import cell_stiffness

    moistures, reds = tuple(float(m) for m in moistures), tuple(float(r) for r in reds)
    for m in moistures:
        units.check_moisture(m)
    for r in reds:
        units.check_red(r)
    homogenizer = tissue_homogenizer(tissue, 0.0, 1.0, params, **options)
    stiffness = homogenizer.stiffness

    def at(moisture: float, red: float) -> EffectiveStiffness:
        materials.assign_stiffness(stiffness, cell_stiffness(tissue, moisture, red, params))
        return homogenizer.compute()

    reference = at(0.0, 1.0)
    results = []
    done = 0
    for red in reds:
        row = []
        for moisture in moistures:
            row.append(reference if (moisture == 0.0 and red == 1.0) else at(moisture, red))
            done += 1
            if progress is not None:
                progress.update(done)
        results.append(row)
    return Sweep(moistures, reds, results, reference, name=pathlib.Path(str(tissue.path)).name)


def plot_sweep(sweep: Sweep, path: str | pathlib.Path, title: str | None = None) -> pathlib.Path:
    """One figure per tissue: C11, C22, C66, E_T, E_R, G_RT normalised by dry intact, vs ω, one line per red.

    Written to ``path`` (PNG) with matplotlib's Agg backend; the y axes of all panels and all
    tissues share the range 0–1.05 so that figures of different tissues compare at a glance.
    """
    from dolfdens.plotting import pyplot

    plt = pyplot()

    path = pathlib.Path(path)
    keys = ("C11", "C22", "C66", "E_T", "E_R", "G_RT")
    labels = {"C11": "C11 (T)", "C22": "C22 (R)", "C66": "C66 (RT shear)", "E_T": "E_T", "E_R": "E_R",
              "G_RT": "G_RT"}
    reference = sweep.reference.summary()
    fig, axes = plt.subplots(2, 3, figsize=(11, 6.5), sharex=True, sharey=True)
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(sweep.reds)))
    omega = 100 * np.asarray(sweep.moistures)
    for ax, key in zip(axes.ravel(), keys):
        values = sweep.normalised(key)
        for i, red in enumerate(sweep.reds):
            ax.plot(omega, values[i], "o-", color=colours[i], ms=3.5, lw=1.3, label=f"red = {red:g}")
        ax.set_title(f"{labels[key]}   (dry intact {reference[key]:.3g} GPa)", fontsize=9.5)
        ax.grid(alpha=0.3)
        ax.set_ylim(0.0, 1.05)
    for ax in axes[1]:
        ax.set_xlabel("moisture content ω (%)")
    for ax in axes[:, 0]:
        ax.set_ylabel("normalised by dry intact")
    axes[0, 0].legend(fontsize=8, loc="lower left")
    name = title or sweep.name
    fig.suptitle(f"{name}: effective plane-strain stiffness vs moisture and lignin factor "
                 f"(porosity {sweep.reference.porosity:.3f}; {sweep.reference.boundary} boundary, "
                 f"area {sweep.reference.area_basis.replace('_', ' ')})", fontsize=10.5)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
