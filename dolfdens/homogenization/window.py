"""The window method: an estimate of a non-periodic section's stiffness between Hill's bounds.

The section (the *window*) is embedded in a frame of a homogeneous material whose stiffness is the
section's own effective one, C*; the affine condition u = ε̄ · x is imposed on the frame's outer
boundary, far from the section, and C* is read off the averages over the window alone::

    ⟨σ⟩_W = C* ⟨ε⟩_W,   ⟨·⟩_W = (1/A_W) ∫_W · dA   (lumens and holes with zero stress)

Since C* is also the frame's stiffness, it is found by fixed-point iteration, starting from the
area average of the solid's stiffness (Temizer, Wu & Wriggers, Int. J. Eng. Sci. 64, 2013, "On
the optimality of the window method in computational homogenization"; Glüge, Weber & Bertram,
Comput. Mater. Sci. 53, 2012). The frame replaces the section's unknown surroundings by the
effective medium, so the outline's cells are neither over-constrained (affine) nor free to
deform into the boundary (minimal kinematic): the boundary layers that make the two bounds
differ mostly disappear.

⟨ε⟩_W is measured without looking inside the lumens: ∫_W ε dA = ∫_solid ε dA + Σ ∮ sym(u ⊗ n_h) ds
over the lumens and holes (n_h the outward normal of the void, the mesh's inward one).

The estimate is not a bound: on a section smaller than a representative element, or with a frame
too thin, it can leave [minimal, affine] (docs/homogenization.md). The section is meshed again
with the frame around it (``frame_fraction`` of its larger side on every side), at the given or
the default element size; linear law.

Units: µm, MPa.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
import dolfinx.mesh
from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.log import get_logger
from dolfdens.homogenization.homogenizer import STRAIN_CASES, strain_tensor_of_voigt
from dolfdens.homogenization.results import EffectiveStiffness, StrainCase
from dolfdens.meshing import tags as tagging
from dolfdens.model import materials
from dolfdens.solvers.implicit import LinearSolverSettings, LinearStaticSolver
from dolfdens.solvers.problem import PrescribedMotion

logger = get_logger("window")

#: Width of the frame on every side, as a fraction of the section's larger side.
FRAME_FRACTION = 0.5
#: Relative change of C* (Frobenius norm) below which the fixed point counts as found.
WINDOW_TOLERANCE = 1e-3
WINDOW_MAX_ITERATIONS = 30


@dataclasses.dataclass
class FramedSection:
    """A section meshed inside its frame: the dolfinx mesh and tags, the section's stiffness on
    every local cell (n, 3, 3; MPa; frame cells ignored), the section's enclosed area (µm²), its
    bounding box ((2, 2) µm) and the framed mesh as a tissue mesh (for the stiffness at another
    moisture or lignin factor: :func:`section_stiffness`)."""

    mesh: object
    cell_tags: object
    facet_tags: object
    section_stiffness: np.ndarray
    window_area: float
    bounding_box: np.ndarray
    frame_um: float
    framed_tissue: object


def section_stiffness(section: FramedSection, moisture: float, red: float, params=None) -> np.ndarray:
    """The framed section's cell stiffness (MPa) at moisture ω (mass fraction) and lignin factor ``red``;
    assign it to ``section.section_stiffness`` to estimate another state on the same framed mesh."""
    from dolfdens.model.tissue import cell_stiffness

    return cell_stiffness(section.framed_tissue, moisture, red, params)


def window_estimate(section: FramedSection, tolerance: float = WINDOW_TOLERANCE,
                    max_iterations: int = WINDOW_MAX_ITERATIONS,
                    linear: LinearSolverSettings | None = None, area_basis: str = "section") -> EffectiveStiffness:
    """The windowed effective stiffness (MPa, Voigt) of a framed section.

    ``area_basis`` ``"section"`` (default) gives the stress averaged over the window, the area its
    outline encloses (Hill's average); ``"bounding_box"`` rescales it to the section's bounding box
    W · H, as the other boundary conditions do on that basis.
    """
    if area_basis not in ("section", "bounding_box"):
        raise InputError(f"area basis {area_basis!r}: choose 'section' or 'bounding_box'")
    from dolfdens.meshing.load import cell_values

    mesh = section.mesh
    comm = mesh.comm
    V = _compat.vector_function_space(mesh)
    tags = cell_values(mesh, section.cell_tags, default=-1)
    in_frame = tags == tagging.FRAME_TAG
    if comm.allreduce(int(in_frame.sum()), op=MPI.SUM) == 0:
        raise InputError("the section has no frame cells: mesh it with mesh_tissue(..., frame_um=...)")
    mesh.topology.create_connectivity(mesh.topology.dim - 1, mesh.topology.dim)
    frame_facets = _compat.tag_indices(section.facet_tags, tagging.FRAME_BOUNDARY_TAG)
    blocks = dolfinx.fem.locate_dofs_topological(V, mesh.topology.dim - 1, frame_facets)
    frame_dofs = np.sort(np.concatenate([2 * blocks, 2 * blocks + 1])).astype(np.int32)
    x = V.tabulate_dof_coordinates()[:, :2]
    centre = 0.5 * (x.min(axis=0) + x.max(axis=0))
    centre = np.array(comm.allreduce(centre, op=MPI.SUM)) / comm.size  # a common origin on every rank
    positions = x - centre

    stiffness = section.section_stiffness.copy()
    dx_all = ufl.Measure("dx", domain=mesh, subdomain_data=section.cell_tags,
                         metadata={"quadrature_degree": 2})
    # start from the area average of the solid's stiffness over the window
    field = materials.stiffness_function(mesh, stiffness)
    window_dx = sum_measures(dx_all, [t for t in np.unique(np.concatenate(comm.allgather(np.unique(tags))))
                                      if t != tagging.FRAME_TAG and t >= 0])
    average = np.array([[comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(field[i, j] * window_dx)),
                                        op=MPI.SUM) for j in range(3)] for i in range(3)]) / section.window_area
    frame_stiffness = 0.5 * (average + average.T)

    values = np.zeros(len(frame_dofs))
    motion = PrescribedMotion("frame boundary", frame_dofs, lambda t: t * values)
    stiffness[in_frame] = frame_stiffness
    field = materials.stiffness_function(mesh, stiffness)
    solver = LinearStaticSolver(V, field, [motion], materials.MaterialModel("linear"), linear)
    u = dolfinx.fem.Function(V, name="displacement")
    sigma = materials.linear_stress(u, field)
    epsilon = materials.small_strain(u)
    n = ufl.FacetNormal(mesh)
    # the voids: exterior facets that are not the frame's (lumens and masked holes; the outline
    # is inside the mesh now)
    exterior = dolfinx.mesh.exterior_facet_indices(mesh.topology)
    outer_frame = _compat.tag_indices(section.facet_tags, tagging.FRAME_BOUNDARY_TAG)
    void_facets = np.setdiff1d(exterior, outer_frame).astype(np.int32)
    voids = ufl.Measure("ds", domain=mesh, subdomain_data=_compat.meshtags(mesh, mesh.topology.dim - 1,
                                                                         void_facets, 1))(1)
    voigt = lambda T: (T[0, 0], T[1, 1], T[0, 1])  # noqa: E731
    stress_forms = [dolfinx.fem.form(c * window_dx) for c in voigt(sigma)]
    void_strain = -0.5 * (ufl.outer(u, n) + ufl.outer(n, u))  # n points into the void: n_h = −n
    strain_forms = [dolfinx.fem.form(a * window_dx + b * voids) for a, b in zip(voigt(epsilon), voigt(void_strain))]
    strain_amplitude = 1e-3
    history = []
    for iteration in range(1, max_iterations + 1):
        stiffness[in_frame] = frame_stiffness
        materials.assign_stiffness(field, stiffness)
        solver.update_stiffness()
        mean_stress, mean_strain, cases = np.zeros((3, 3)), np.zeros((3, 3)), []
        for column, name in enumerate(("uniaxial_T", "uniaxial_R", "shear_TR")):
            gradient = strain_amplitude * strain_tensor_of_voigt(STRAIN_CASES[name])
            values[:] = (positions @ gradient.T).ravel()[frame_dofs]
            solver.solve(1.0, out=u)
            s = [comm.allreduce(dolfinx.fem.assemble_scalar(f), op=MPI.SUM) for f in stress_forms]
            e = [comm.allreduce(dolfinx.fem.assemble_scalar(f), op=MPI.SUM) for f in strain_forms]
            mean_stress[:, column] = np.array(s) / section.window_area
            mean_strain[:, column] = np.array(e) * np.array([1, 1, 2]) / section.window_area  # engineering shear
        C = mean_stress @ np.linalg.inv(mean_strain)
        C = 0.5 * (C + C.T)
        change = np.linalg.norm(C - frame_stiffness) / np.linalg.norm(C)
        history.append(float(change))
        logger.debug(f"window iteration {iteration}: relative change of C* {change:.3g}; mean strain "
                     f"{np.round(mean_strain / strain_amplitude, 4).tolist()}, mean stress "
                     f"{np.round(mean_stress / strain_amplitude, 2).tolist()}")
        frame_stiffness = C
        if change < tolerance:
            break
    else:
        raise InputError(f"the window estimate did not settle in {max_iterations} iterations "
                         f"(last relative change {history[-1]:.2g}); the section may be too small for it")
    low, high = section.bounding_box
    width, height = float(high[0] - low[0]), float(high[1] - low[1])
    area = section.window_area if area_basis == "section" else width * height
    C_basis = C * (section.window_area / area)  # the same force over another area
    cases = [StrainCase(name, strain_amplitude * d, C_basis @ (strain_amplitude * d))
             for name, d in STRAIN_CASES.items()]
    solid_area = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        dolfinx.fem.Constant(mesh, 1.0) * window_dx)), op=MPI.SUM)
    info = {"method": solver.method, "iterations": len(history), "relative_changes": history,
            "frame_stiffness_MPa": C.tolist(), "dofs": V.dofmap.index_map.size_global * 2,
            "frame_um": section.frame_um}
    return EffectiveStiffness(C_basis, cases, "window", area_basis, "linear", strain_amplitude, area,
                              width, height, section.window_area, float(solid_area), section.window_area, info)



def sum_measures(measure, tags):
    """``measure(t₀) + measure(t₁) + …`` over ``tags`` (a measure restricted to several subdomains)."""
    tags = [int(t) for t in tags]
    if not tags:
        raise InputError("no subdomains to integrate over")
    total = measure(tags[0])
    for tag in tags[1:]:
        total = total + measure(tag)
    return total


def frame_tissue(tissue, moisture: float, red: float, params=None, frame_fraction: float = FRAME_FRACTION,
                 size_um: float | None = None, cml_size_um: float | None = None) -> FramedSection:
    """Mesh a :class:`~dolfdens.meshing.load.TissueMesh`'s geometry again inside a frame, with the
    wall and CML stiffness at moisture ω (mass fraction) and lignin factor ``red`` on its cells.

    The element size defaults to the tissue mesh's own (from its mean cell area); the frame is
    ``frame_fraction`` of the section's larger side wide on every side.
    """
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.meshing.load import TissueMesh, cell_values
    from dolfdens.meshing.orientation import orientation_function
    from dolfdens.model.tissue import cell_stiffness

    if not 0 < frame_fraction <= 2:
        raise InputError(f"frame fraction {frame_fraction!r} must lie in (0, 2] (of the section's larger side)")
    geometry = tissue.geometry
    box = geometry.bounding_box
    frame = frame_fraction * float(np.max(box[1] - box[0]))
    if size_um is None:  # the element size of the tissue's own mesh: equilateral triangles of its mean area
        comm = tissue.mesh.comm
        cells = comm.allreduce(tissue.mesh.topology.index_map(2).size_local, op=MPI.SUM)
        solid = geometry.section_area - float(geometry.lumen_areas.sum())
        size_um = float(np.sqrt(4 / np.sqrt(3) * solid / cells))
        cml_size_um = cml_size_um or size_um
    report = mesh_tissue(geometry, size_um, cml_size_um, comm=tissue.mesh.comm, frame_um=frame)
    tags = cell_values(report.mesh, report.cell_tags, default=-1)
    ids = np.where(tags == tagging.FRAME_TAG, 0, tagging.tracheid_id(tags))
    framed = TissueMesh(mesh=report.mesh, cell_tags=report.cell_tags, facet_tags=report.facet_tags,
                        geometry=geometry, orientation=orientation_function(report.mesh, ids, geometry),
                        tracheid_ids=tissue.tracheid_ids, wall_thickness=tissue.wall_thickness,
                        cell_tracheid_ids=ids, bounding_box=tissue.bounding_box, path=tissue.path)
    window_area = sum(abs(float(_signed_area(o))) for o in geometry.outlines)
    return FramedSection(report.mesh, report.cell_tags, report.facet_tags,
                         cell_stiffness(framed, moisture, red, params), window_area, np.asarray(box, dtype=float),
                         frame, framed)


def _signed_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
