"""A tissue mesh as an ABAQUS/Explicit input deck, and as VTU or gmsh files through meshio.

The deck is the same model dolfdens runs, so that a user can run it in ABAQUS/Explicit and
compare:

* ``*NODE`` and ``*ELEMENT, TYPE=CPE6M`` — the 6-node triangles (plane strain, modified: the
  element ABAQUS/Explicit offers for second-order triangles; gmsh's node order is ABAQUS's:
  corners, then the mid-side nodes of edges 1–2, 2–3, 3–1), one ``*ELSET`` per tracheid
  (``T<id>``) and one for the compound middle lamella (``CML``);
* one ``*MATERIAL`` per tracheid with ``*ELASTIC, TYPE=ORTHOTROPIC`` from the wall's 3-D
  equivalent-single-layer stiffness C^S of its own thickness (docs/theory.md §2) in the local axes
  1 = wall tangent, 2 = wall normal, 3 = L (out of plane), and ``*DENSITY``; the CML's isotropic
  ``*ELASTIC``. ORTHOTROPIC leaves out the couplings of the monoclinic C^S that involve the shears
  with L (γ_tL, γ_nL), which plane strain holds at zero, so the in-plane response is the one
  dolfdens computes, the out-of-plane stress too;
* the wall orientation of every element as a ``*DISTRIBUTION, LOCATION=ELEMENT`` of local 1- and
  2-axis points behind one ``*ORIENTATION``, used by every tracheid's ``*SOLID SECTION``;
* the lumen surfaces (``LUMEN_<id>``) and the outer boundary (``OUTER``) as element-based
  ``*SURFACE``s (element, face S1/S2/S3), for self-contact and the plates.

Units of the deck: µm, s, MPa, so force µN, energy pJ and mass kg (µN·s²/µm); the density is
written in kg/µm³ times the mass-scaling factor, which the header states (docs/theory.md §1).
The deck has the model only — no step, no plates: those are the user's ABAQUS set-up.
"""
from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from dolfdens import units
from dolfdens.errors import InputError
from dolfdens.meshing import tags as tagging

#: Faces of a 6-node triangle in ABAQUS's numbering: S1 = nodes 1–2, S2 = 2–3, S3 = 3–1 (0-based corners).
FACES = {1: (0, 1), 2: (1, 2), 3: (2, 0)}
#: Export formats: the deck, and meshio's writers.
FORMATS = ("inp", "vtu", "msh")


@dataclasses.dataclass
class SectionModel:
    """A tissue mesh read from its gmsh file (serial, plain arrays, ids 0-based).

    ``points`` (n, 2) µm; ``cells`` (m, 6) in gmsh's = ABAQUS's node order; ``cell_tags`` (m,);
    ``facets`` (k, 3) quadratic boundary segments and ``facet_tags`` (k,).
    """

    points: np.ndarray
    cells: np.ndarray
    cell_tags: np.ndarray
    facets: np.ndarray
    facet_tags: np.ndarray


def read_section(msh: str | pathlib.Path) -> SectionModel:
    """The 6-node triangles, 3-node boundary segments and their physical tags of a ``.msh`` file."""
    import meshio

    mesh = meshio.read(str(msh))
    tags = mesh.cell_data_dict.get("gmsh:physical")
    if tags is None or "triangle6" not in tags:
        raise InputError(f"{msh}: no tagged 6-node triangles (write the mesh with dolfdens mesh)")
    cells = mesh.cells_dict["triangle6"].astype(np.int64)
    facets = mesh.cells_dict.get("line3", np.zeros((0, 3), dtype=np.int64)).astype(np.int64)
    facet_tags = tags.get("line3", np.zeros(0, dtype=np.int64)).astype(np.int64)
    return SectionModel(mesh.points[:, :2].astype(float), cells, tags["triangle6"].astype(np.int64), facets,
                        facet_tags)


def counter_clockwise(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """The cells with every triangle numbered counter-clockwise (ABAQUS requires a positive area):
    a clockwise one has its corners 2 and 3 and its mid-side nodes 4 and 6 swapped."""
    a, b, c = (points[cells[:, k]] for k in range(3))
    signed = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    cells = cells.copy()
    flip = signed < 0
    cells[flip] = cells[flip][:, [0, 2, 1, 5, 4, 3]]
    return cells


def element_faces(cells: np.ndarray, facets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each boundary segment (A, B, M), the element (0-based) it bounds and the face (1–3)."""
    lookup = {}
    for face, (i, j) in FACES.items():
        for element, (p, q) in enumerate(zip(cells[:, i], cells[:, j])):
            lookup[(min(p, q), max(p, q))] = (element, face)
    found = [lookup.get((min(a, b), max(a, b))) for a, b in facets[:, :2]]
    if any(f is None for f in found):
        raise InputError("a boundary segment is not the edge of any element: the mesh file is inconsistent")
    return np.array([f[0] for f in found]), np.array([f[1] for f in found])


def orthotropic_constants(C: np.ndarray) -> dict[str, float]:
    """ABAQUS's D1111 … D2323 (MPa) of a cell-wall stiffness C^S (Voigt 11, 22, 33, 23, 13, 12 in
    L, wall tangent t, wall normal n) in the local axes 1 = t, 2 = n, 3 = L."""
    return {"D1111": C[1, 1], "D1122": C[1, 2], "D2222": C[2, 2], "D1133": C[1, 0], "D2233": C[2, 0],
            "D3333": C[0, 0], "D1212": C[3, 3], "D1313": C[5, 5], "D2323": C[4, 4]}


def _lines(values, per_line: int = 8) -> list[str]:
    values = list(values)
    return [", ".join(str(v) for v in values[k:k + per_line]) for k in range(0, len(values), per_line)]


def write_inp(model: SectionModel, geometry, out: str | pathlib.Path, moisture: float, red: float,
              params=None, mass_scaling: float = 1e12, density_kg_m3: float = 1500.0,
              title: str = "") -> pathlib.Path:
    """Write the ABAQUS/Explicit deck of a section (see the module docstring); returns its path.

    ``moisture`` ω (mass fraction, 0–0.30) and ``red`` (0 < red ≤ 1) set the wall and CML stiffness
    (MPa); ``mass_scaling`` multiplies the density (kg/m³ as written, converted to kg/µm³).
    """
    from dolfdens.meshing.orientation import wall_orientation
    from dolfdens.micromechanics.cellwall import cml_engineering_constants, equivalent_single_layer

    units.check_moisture(moisture)
    units.check_red(red)
    if not mass_scaling >= 1.0:
        raise InputError(f"mass scaling {mass_scaling!r} must be ≥ 1")
    out = pathlib.Path(out)
    cells = counter_clockwise(model.points, model.cells)
    ids = tagging.tracheid_id(model.cell_tags)
    midpoints = model.points[cells[:, :3]].mean(axis=1)
    angle = wall_orientation(geometry, midpoints, ids)
    thickness = {t.id: t.wall_thickness for t in geometry.tracheids}
    present = np.unique(ids[ids > 0])
    C = equivalent_single_layer(np.array([thickness[i] for i in present]), moisture, red, params)
    cml = cml_engineering_constants(moisture, red, params)
    density = units.density_to_internal(density_kg_m3) * mass_scaling
    faces_element, faces_face = element_faces(cells, model.facets)

    lines = ["*HEADING",
             f"dolfdens section {title}: {len(cells)} CPE6M, "
             f"{len(present)} tracheids, moisture {moisture:g}, red {red:g}",
             f"** units: length um, time s, stress MPa, force uN, energy pJ, mass kg; density = "
             f"{density_kg_m3:g} kg/m3 x mass scaling {mass_scaling:g} = {density:.6g} kg/um3",
             "** plane strain, 1 um out-of-plane thickness; axes x = T (tangential), y = R (radial)",
             "*NODE"]
    lines += [f"{k + 1}, {x:.12g}, {y:.12g}" for k, (x, y) in enumerate(model.points)]
    lines.append("*ELEMENT, TYPE=CPE6M, ELSET=SECTION")
    lines += [f"{e + 1}, " + ", ".join(str(n + 1) for n in cell) for e, cell in enumerate(cells)]
    for tracheid in present:
        lines.append(f"*ELSET, ELSET=T{tracheid}")
        lines += _lines(np.nonzero(ids == tracheid)[0] + 1, 16)
    lines.append("*ELSET, ELSET=CML")
    lines += _lines(np.nonzero(ids == 0)[0] + 1, 16)
    # local axis 1 along the wall tangent, axis 2 along its normal, both in the section's plane
    lines += ["*DISTRIBUTION TABLE, NAME=WALL_AXES_TABLE", "COORD3D, COORD3D",
              "*DISTRIBUTION, NAME=WALL_AXES, LOCATION=ELEMENT, TABLE=WALL_AXES_TABLE",
              ", 1.0, 0.0, 0.0, 0.0, 1.0, 0.0"]
    lines += [f"{e + 1}, {np.cos(a):.12g}, {np.sin(a):.12g}, 0.0, {-np.sin(a):.12g}, {np.cos(a):.12g}, 0.0"
              for e, a in enumerate(angle)]
    lines += ["*ORIENTATION, NAME=WALL_ORIENTATION, DEFINITION=COORDINATES, SYSTEM=RECTANGULAR", "WALL_AXES",
              "3, 0.0"]
    for tracheid, stiffness in zip(present, C):
        D = orthotropic_constants(stiffness)
        lines += [f"*MATERIAL, NAME=WALL_T{tracheid}", "*ELASTIC, TYPE=ORTHOTROPIC",
                  ", ".join(f"{D[k]:.10g}" for k in ("D1111", "D1122", "D2222", "D1133", "D2233", "D3333",
                                                      "D1212", "D1313")),
                  f"{D['D2323']:.10g}", "*DENSITY", f"{density:.10g}",
                  f"*SOLID SECTION, ELSET=T{tracheid}, MATERIAL=WALL_T{tracheid}, ORIENTATION=WALL_ORIENTATION",
                  "1.0"]
    lines += ["*MATERIAL, NAME=CML", "*ELASTIC", f"{cml['E']:.10g}, {cml['nu']:.10g}", "*DENSITY", f"{density:.10g}",
              "*SOLID SECTION, ELSET=CML, MATERIAL=CML", "1.0"]
    for tag in np.unique(model.facet_tags):
        name = "OUTER" if tag == tagging.OUTER_BOUNDARY_TAG else f"LUMEN_{int(tagging.tracheid_id(tag))}"
        lines.append(f"*SURFACE, TYPE=ELEMENT, NAME={name}")
        chosen = model.facet_tags == tag
        lines += [f"{e + 1}, S{f}" for e, f in zip(faces_element[chosen], faces_face[chosen])]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out


def write_meshio(model: SectionModel, out: str | pathlib.Path) -> pathlib.Path:
    """Write the section's triangles (with ``tag`` and ``tracheid`` cell data) through meshio (.vtu, .msh)."""
    import meshio

    out = pathlib.Path(out)
    points = np.column_stack([model.points, np.zeros(len(model.points))])
    mesh = meshio.Mesh(points, [("triangle6", model.cells)],
                       cell_data={"tag": [model.cell_tags], "tracheid": [tagging.tracheid_id(model.cell_tags)]})
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".msh":
        mesh.cell_data = {"gmsh:physical": [model.cell_tags], "gmsh:geometrical": [model.cell_tags]}
        meshio.write(str(out), mesh, file_format="gmsh22", binary=False)
    else:
        meshio.write(str(out), mesh)
    return out
