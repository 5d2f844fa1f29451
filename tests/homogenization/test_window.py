"""The window method (dolfdens.homogenization.window): exact on a homogeneous section, on either
area basis, and the input it refuses."""
from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens.errors import InputError
from dolfdens.homogenization.window import FramedSection, window_estimate
from dolfdens.meshing import tags as tagging
from dolfdens.meshing.load import cell_values
from dolfdens.micromechanics import rotate_plane_strain

from tests.mechanics_util import gmsh_mesh, orthotropic_wall_stiffness


def framed_block(section: float, frame: float):
    """A square section (cells tagged 1) inside a square frame (cells and outer facets tagged as frames)."""
    def build(gmsh):
        occ = gmsh.model.occ
        outer = occ.addRectangle(-frame, -frame, 0, section + 2 * frame, section + 2 * frame)
        inner = occ.addRectangle(0, 0, 0, section, section)
        pieces, _ = occ.fragment([(2, outer)], [(2, inner)])
        occ.synchronize()
        surfaces = [t for d, t in pieces if d == 2]
        middle = [s for s in surfaces if abs(gmsh.model.occ.getMass(2, s) - section ** 2) < 1e-6 * section ** 2]
        ring = [s for s in surfaces if s not in middle]
        gmsh.model.addPhysicalGroup(2, middle, tagging.CML_TAG)
        gmsh.model.addPhysicalGroup(2, ring, tagging.FRAME_TAG)
        boundary = gmsh.model.getBoundary([(2, s) for s in ring + middle], combined=True, oriented=False)
        gmsh.model.addPhysicalGroup(1, [abs(t) for _, t in boundary], tagging.FRAME_BOUNDARY_TAG)
    return build


def rotated_wall_section(box_height: float):
    """A 20 × 20 window of one rotated orthotropic wall material in a 10 µm frame, its bounding box
    stated as 20 × ``box_height``; returns (section, C)."""
    C = rotate_plane_strain(orthotropic_wall_stiffness(), 0.4)
    mesh, cell_tags, facet_tags = gmsh_mesh(MPI.COMM_SELF, framed_block(20.0, 10.0), 2.0)
    n_cells = len(cell_values(mesh, cell_tags))
    box = np.array([[0.0, 0.0], [20.0, box_height]])
    section = FramedSection(mesh, cell_tags, facet_tags, np.broadcast_to(C, (n_cells, 3, 3)).copy(), 400.0, box,
                            10.0, None)
    return section, C


def test_a_homogeneous_section_gives_its_own_stiffness():
    """A window of the same (anisotropic, rotated) material as its surroundings: the fixed point is
    the material's stiffness, reached from the solid average at once (to 1e-8 relative)."""
    section, C = rotated_wall_section(20.0)
    result = window_estimate(section)
    assert np.abs(result.stiffness - C).max() < 1e-8 * np.abs(C).max()
    assert result.solver["iterations"] <= 2 and result.boundary == "window"
    assert result.porosity == pytest.approx(0.0, abs=1e-12)  # a solid window
    assert (result.width, result.height, result.area) == (20.0, 20.0, 400.0)


def test_the_bounding_box_basis_spreads_the_same_force_over_the_box():
    """A 20 × 20 window whose bounding box is stated as 20 × 40: the stress on the box basis is half
    the window's (the same force over twice the area), as for the other boundary conditions."""
    section, C = rotated_wall_section(40.0)
    result = window_estimate(section, area_basis="bounding_box")
    assert np.abs(result.stiffness - 0.5 * C).max() < 1e-8 * np.abs(C).max()
    assert result.area_basis == "bounding_box" and result.area == 800.0
    with pytest.raises(InputError, match="area basis"):
        window_estimate(section, area_basis="box")


def test_a_section_without_a_frame_is_refused():
    from tests.mechanics_util import block_geometry

    mesh, cell_tags, facet_tags = gmsh_mesh(MPI.COMM_SELF, block_geometry(10.0, 10.0), 2.0)
    n_cells = len(cell_values(mesh, cell_tags))
    section = FramedSection(mesh, cell_tags, facet_tags, np.zeros((n_cells, 3, 3)), 100.0,
                            np.array([[0.0, 0.0], [10.0, 10.0]]), 0.0, None)
    with pytest.raises(InputError, match="no frame cells"):
        window_estimate(section)



@pytest.mark.slow
def test_hills_intervals_of_grown_and_real_earlywood_overlap(repo_root):
    """The calibrated grower's earlywood section (meshes/ew) and the segmented micrograph
    (meshes/conifer_earlywood), ω = 12 %, red = 1, section basis: their intervals [minimal, affine]
    overlap in C11, C22 and C66 — the bounds do not tell them apart. (Their estimates do: see
    docs/homogenization.md, "Grown and real earlywood".)"""
    from dolfdens.homogenization.tissue import homogenize_tissue
    from dolfdens.meshing.load import load_tissue_mesh

    sections = {name: load_tissue_mesh(repo_root / "meshes" / name, MPI.COMM_SELF)
                for name in ("conifer_earlywood", "ew")}
    bounds = {name: {b: homogenize_tissue(t, 0.12, 1.0, boundary=b, area_basis="section").symmetric
                     for b in ("minimal", "affine")} for name, t in sections.items()}
    for k in (0, 1, 2):
        low = max(bounds[name]["minimal"][k, k] for name in bounds)
        high = min(bounds[name]["affine"][k, k] for name in bounds)
        assert low < high, (k, {n: (b["minimal"][k, k], b["affine"][k, k]) for n, b in bounds.items()})
