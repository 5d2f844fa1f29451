"""Homogenisation of tissue sections: the effective plane-strain stiffness against a homogeneous
section (exact), the thin-wall square-cell lattice of Gibson & Ashby, Hill's bounds, the symmetry
and superposition of the strain cases, Hill's average-stress theorem, and MPI invariance."""
from __future__ import annotations

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx
from dolfdens import _compat
from dolfdens import homogenization as hz
from dolfdens.errors import InputError
from dolfdens.micromechanics import rotate_plane_strain
from dolfdens.model import materials

from tests.mechanics_util import (E_TEST, NU_TEST, block_geometry, gmsh_mesh, isotropic_stiffness,
                            orthotropic_wall_stiffness)


def disc_geometry(radius: float):
    """A disc: cells tagged 1, its (curved, P2) boundary tagged 1."""
    def build(gmsh):
        surface = gmsh.model.occ.addDisk(0.0, 0.0, 0.0, radius, radius)
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(2, [surface], 1)
        curves = [abs(t) for _, t in gmsh.model.getBoundary([(2, surface)], oriented=False)]
        gmsh.model.addPhysicalGroup(1, curves, 1)
    return build


def square_lattice_geometry(n: int, period: float, wall: float):
    """n × n square cells of period ``period`` with walls ``wall`` thick, cut through the middle of
    the outer walls (so the block is exactly n periods wide); outer boundary tagged 1, lumens 1001."""
    def build(gmsh):
        occ = gmsh.model.occ
        block = occ.addRectangle(0.0, 0.0, 0.0, n * period, n * period)
        lumens = [(2, occ.addRectangle(i * period + wall / 2, j * period + wall / 2, 0.0, period - wall, period - wall))
                  for i in range(n) for j in range(n)]
        (surface,), _ = occ.cut([(2, block)], lumens)
        occ.synchronize()
        gmsh.model.addPhysicalGroup(2, [surface[1]], 1)
        curves = [abs(c) for _, c in gmsh.model.getBoundary([surface], oriented=False)]
        outer = []
        for c in curves:
            x0, y0, _, x1, y1, _ = gmsh.model.getBoundingBox(1, c)
            if min(x0, y0) < 1e-9 or max(x1, y1) > n * period - 1e-9:
                outer.append(c)
        gmsh.model.addPhysicalGroup(1, outer, 1)
        gmsh.model.addPhysicalGroup(1, [c for c in curves if c not in outer], 1001)
    return build


@pytest.fixture(scope="module")
def ew_small(repo_root):
    from dolfdens.meshing.load import load_tissue_mesh

    if not (repo_root / "meshes" / "ew_small.xdmf").is_file():
        pytest.skip("meshes/ew_small is not there (meshes/regenerate.py makes it)")
    return load_tissue_mesh(repo_root / "meshes" / "ew_small", MPI.COMM_SELF)


#: The two boundary conditions that bound the stiffness and take any section; the periodic one
#: needs a periodic tile and has its own tests (test_periodic.py).
BOUNDS = tuple(boundary for boundary in hz.BOUNDARY_CONDITIONS if boundary != "periodic")


# ------------------------------------------------------------------------------------------
# homogeneous sections


@pytest.mark.parametrize("boundary", BOUNDS)
def test_homogeneous_block_returns_its_material_stiffness(boundary):
    """A section of one material with no lumens returns that material's plane-strain C — all nine
    entries, C16 and C26 included (a rotated orthotropic wall) — within 0.5 % (the asked
    tolerance; the affine field is exact in P2, so the error is round-off)."""
    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, block_geometry(12.0, 8.0), 1.5)
    C = rotate_plane_strain(orthotropic_wall_stiffness(), 0.35)
    result = hz.homogenize(materials.stiffness_function(mesh, C), _compat.tag_indices(facet_tags, 1),
                           boundary=boundary)
    assert result.area == pytest.approx(96.0, rel=1e-12) and result.porosity == pytest.approx(0.0, abs=1e-12)
    assert np.abs(result.stiffness - C).max() <= 5e-3 * np.abs(C).max()
    assert np.allclose(result.stiffness, C, rtol=5e-3, atol=5e-3 * np.abs(C[0, 2]))


@pytest.mark.parametrize("boundary", BOUNDS)
def test_homogeneous_disc_with_section_area(boundary):
    """A disc (curved boundary) of one isotropic material, stress over the enclosed area: C within
    0.5 %; the enclosed area ½∮x·n ds equals πr² to the P2 geometry error (1e-4)."""
    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, disc_geometry(5.0), 1.0)
    C = isotropic_stiffness()
    result = hz.homogenize(materials.stiffness_function(mesh, C), _compat.tag_indices(facet_tags, 1),
                           boundary=boundary, area_basis="section")
    assert result.enclosed_area == pytest.approx(np.pi * 25.0, rel=1e-4)
    assert np.abs(result.stiffness - C).max() <= 5e-3 * C[0, 0]


def test_engineering_constants_of_an_isotropic_solid():
    """Plane-strain apparent constants of an isotropic solid: E_T = E_R = E/(1 − ν²),
    ν_TR = ν_RT = ν/(1 − ν), G = E/(2(1 + ν)) (closed forms; round-off tolerance)."""
    constants = hz.engineering_constants(materials.isotropic_plane_strain(E_TEST, NU_TEST))
    assert constants["E_T"] == pytest.approx(E_TEST / (1 - NU_TEST ** 2), rel=1e-12)
    assert constants["E_R"] == pytest.approx(E_TEST / (1 - NU_TEST ** 2), rel=1e-12)
    assert constants["nu_TR"] == pytest.approx(NU_TEST / (1 - NU_TEST), rel=1e-12)
    assert constants["nu_RT"] == pytest.approx(NU_TEST / (1 - NU_TEST), rel=1e-12)
    assert constants["G_RT"] == pytest.approx(E_TEST / (2 * (1 + NU_TEST)), rel=1e-12)
    assert constants["eta_T6"] == pytest.approx(0.0, abs=1e-12)


# ------------------------------------------------------------------------------------------
# the thin-wall square-cell lattice


def lattice_stiffness(ratio: float, elements_across: float, boundary: str = "affine", n: int = 4):
    period = 10.0
    wall = ratio * period
    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, square_lattice_geometry(n, period, wall), wall / elements_across)
    result = hz.homogenize(materials.stiffness_function(mesh, isotropic_stiffness()),
                           _compat.tag_indices(facet_tags, 1), boundary=boundary)
    return result.symmetric


def test_square_lattice_against_gibson_ashby():
    """Square cells of wall t and period l (Gibson & Ashby, Cellular Solids, 2nd ed. 1997, §4.3;
    Wang & McDowell, J. Eng. Mater. Technol. 126, 2004): along the walls the lattice is
    stretch-dominated, C11* = C22* = E_s' t/l with E_s' = E/(1 − ν²) the wall's plane-strain modulus
    (walls with free faces), and C12* → 0; in shear it bends, G* = (E_s'/2)(t/l)³.

    - Mesh convergence at t/l = 0.1 (1, 2, 4 elements across the wall): successive changes of C11
      shrink, and the finest value is within 0.5·(t/l) of the thin-wall value. The tolerance is the
      first-order term of the thin-wall expansion: the joints hold the walls' Poisson contraction
      over a length ≈ t, stiffening them there by (1 − ν)²/(1 − 2ν) (×1.23 for ν = 0.3), which
      gives ≈ 0.2 t/l; the affine boundary adds a little more.
    - Convergence in t/l: halving t/l (0.1 → 0.05) halves the deviation (ratio 0.35–0.65), as a
      first-order correction must; C12/C11 shrinks with it and stays below t/l.
    - Shear is bending-dominated, so the boundary layers of a 4 × 4-cell sample dominate it: the
      thin-wall G* lies between the minimal-kinematic (lower bound) and affine (upper bound) values.
    """
    thin_wall = E_TEST / (1 - NU_TEST ** 2) * 0.1
    coarse, medium, fine = (lattice_stiffness(0.1, d) for d in (1, 2, 4))
    changes = abs(medium[0, 0] - coarse[0, 0]), abs(fine[0, 0] - medium[0, 0])
    assert changes[1] < changes[0]
    deviation = fine[0, 0] / thin_wall - 1.0
    assert 0.0 < deviation <= 0.5 * 0.1
    assert fine[1, 1] == pytest.approx(fine[0, 0], rel=1e-3)  # the square's symmetry
    assert 0.0 < fine[0, 1] / fine[0, 0] <= 0.1
    thinner = lattice_stiffness(0.05, 2)
    deviation_thinner = thinner[0, 0] / (0.5 * thin_wall) - 1.0
    assert 0.35 <= deviation_thinner / (medium[0, 0] / thin_wall - 1.0) <= 0.65
    assert thinner[0, 1] / thinner[0, 0] < medium[0, 1] / medium[0, 0]
    shear_thin_wall = 0.5 * E_TEST / (1 - NU_TEST ** 2) * 0.1 ** 3
    lower = lattice_stiffness(0.1, 2, "minimal")
    assert lower[2, 2] < shear_thin_wall < medium[2, 2]


# ------------------------------------------------------------------------------------------
# tissue sections


def test_tissue_stiffness_is_symmetric_and_superposes(ew_small):
    """On the EW test section (rotated orthotropic walls, CML): C12 from the R case equals C21 from
    the T case within 1 % (the asked tolerance; Betti's theorem makes them equal to round-off),
    the biaxial case is the sum of the two uniaxial ones (linear law, 1e-8), and the rotated walls
    bring small but non-zero C16, C26."""
    for boundary in BOUNDS:
        result = hz.homogenize_tissue(ew_small, 0.12, 1.0, boundary=boundary)
        C = result.stiffness
        assert C[0, 1] > 0.05 * C[0, 0]
        assert result.symmetry_error < 0.01
        assert result.asymmetry < 1e-8
        assert result.superposition_error < 1e-8
        assert 0 < abs(C[0, 2]) < 0.2 * C[0, 0]
        assert np.all(np.linalg.eigvalsh(result.symmetric) > 0)


def test_reaction_stress_is_the_area_average_of_the_stress(ew_small):
    """Hill's average-stress theorem: for the affine condition σ̄ from the reactions,
    (1/A) Σ_n R_n ⊗ x_n, equals (1/A) ∫ σ dA over the solid, computed independently from the
    displacement field of each case; relative 1e-8 (the linear solver's tolerance)."""
    homogenizer = hz.tissue_homogenizer(ew_small, 0.12, 1.0)
    result = homogenizer.compute()
    model = materials.MaterialModel(law="linear")
    mesh = ew_small.mesh
    for case in result.cases:
        sigma = materials.stress(homogenizer.displacements[case.name], homogenizer.stiffness, model)
        average = np.array([dolfinx.fem.assemble_scalar(dolfinx.fem.form(component * ufl.dx(domain=mesh)))
                            for component in (sigma[0, 0], sigma[1, 1], sigma[0, 1])]) / result.area
        assert case.stress == pytest.approx(average, rel=1e-8, abs=1e-8 * np.abs(average).max())


def test_affine_bounds_minimal_kinematic(ew_small):
    """Hill's bounds: the affine (kinematic) stiffness exceeds the minimal-kinematic (static) one in
    the sense of quadratic forms — C_affine − C_minimal is positive semi-definite."""
    affine = hz.homogenize_tissue(ew_small, 0.12, 1.0, boundary="affine").symmetric
    minimal = hz.homogenize_tissue(ew_small, 0.12, 1.0, boundary="minimal").symmetric
    assert np.linalg.eigvalsh(affine - minimal).min() > -1e-9 * np.abs(affine).max()


def test_moisture_and_delignification_soften_the_tissue(ew_small):
    """The wall stiffness falls as ω rises and red falls (docs/theory.md §2) and the homogenised stiffness is
    monotone in it, so C(dry, intact) − C(24 %, red 0.6) is positive definite; the SVK secant
    stiffness at a strain of 1e-4 equals the small-strain one within 1e-3 (SVK linearises to it)."""
    homogenizer = hz.tissue_homogenizer(ew_small, 0.0, 1.0)
    dry = homogenizer.compute().symmetric
    wet = hz.homogenize_tissue(ew_small, 0.24, 0.6).symmetric
    assert np.linalg.eigvalsh(dry - wet).min() > 0
    svk = hz.homogenize_tissue(ew_small, 0.0, 1.0, model=materials.MaterialModel("svk"), strain=1e-4).symmetric
    assert np.abs(svk - dry).max() <= 1e-3 * np.abs(dry).max()


def test_porosity_and_areas_match_the_geometry(ew_small):
    """The porosity from the mesh (1 − solid / section area) matches the geometry's Σ lumen / section
    (docs/theory.md §6) within 0.005 — the mesher's spline-to-P2 error; the bounding box is the mesh's."""
    result = hz.homogenize_tissue(ew_small, 0.12, 1.0)
    assert result.porosity == pytest.approx(ew_small.geometry.porosity, abs=5e-3)
    assert result.section_area == pytest.approx(ew_small.section_area, rel=5e-3)
    assert result.area == pytest.approx(ew_small.width * ew_small.height, rel=1e-12)


def test_masked_holes_are_free_surfaces(repo_root):
    """The segmented micrograph has a masked hole tagged like the outer boundary; outline_facets
    leaves it out, so the area enclosed by the loaded facets is the outline's polygon area and the
    section area (holes excluded) the geometry's, within 0.5 %."""
    from dolfdens.meshing.load import load_tissue_mesh
    from dolfdens.meshing import tags as tagging
    from dolfdens.tissue import polygons

    stem = repo_root / "meshes" / "conifer_earlywood"
    if not (repo_root / "meshes" / "conifer_earlywood.xdmf").is_file():
        pytest.skip("meshes/conifer_earlywood is not there")
    tissue = load_tissue_mesh(stem, MPI.COMM_SELF)
    assert tissue.geometry.holes
    outline = hz.outline_facets(tissue)
    every = _compat.tag_indices(tissue.facet_tags, tagging.OUTER_BOUNDARY_TAG)
    assert 0 < len(outline) < len(every)
    outline_area = sum(polygons.area(o) for o in tissue.geometry.outlines)
    assert hz.enclosed_area(tissue.mesh, outline) == pytest.approx(outline_area, rel=5e-3)
    assert hz.enclosed_area(tissue.mesh, every) == pytest.approx(tissue.section_area, rel=5e-3)


def test_bad_options_are_refused(ew_small):
    with pytest.raises(InputError, match="boundary condition"):
        hz.tissue_homogenizer(ew_small, 0.12, 1.0, boundary="periodic")
    with pytest.raises(InputError, match="area basis"):
        hz.tissue_homogenizer(ew_small, 0.12, 1.0, area_basis="box")
    with pytest.raises(InputError, match="linear law only"):
        hz.tissue_homogenizer(ew_small, 0.12, 1.0, boundary="minimal", model=materials.MaterialModel())
    with pytest.raises(InputError, match="moisture"):
        hz.homogenize_tissue(ew_small, 0.4, 1.0)
    with pytest.raises(InputError, match="red"):
        hz.homogenize_tissue(ew_small, 0.1, 0.0)


def test_sweep_is_normalised_by_dry_intact(ew_small, tmp_path):
    """The sweep's reference is the dry intact state: its normalised value is 1 and every other
    grid point, wetter or less lignified, is below it; the plot is written."""
    sweep = hz.sweep_tissue(ew_small, moistures=(0.0, 0.24), reds=(0.6, 1.0))
    for key in hz.STIFFNESS_KEYS:
        values = sweep.normalised(key)
        assert values[1, 0] == pytest.approx(1.0, rel=1e-12)
        assert np.all(values[[0, 0, 1], [0, 1, 1]] < 1.0)
    assert sweep.values("C22")[1, 0] == pytest.approx(hz.homogenize_tissue(ew_small, 0.0, 1.0).summary()["C22"],
                                                      rel=1e-10)
    path = hz.plot_sweep(sweep, tmp_path / "sweep.png")
    assert path.stat().st_size > 10_000


# ------------------------------------------------------------------------------------------
# MPI


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("boundary", BOUNDS)
def test_same_stiffness_on_one_and_several_ranks(repo_root, boundary):
    """The EW test section homogenised on all ranks (partitioned mesh, ghosted vectors, parallel LU)
    and on each rank alone gives the same C within 1e-8 relative (the asked tolerance)."""
    from dolfdens.meshing.load import load_tissue_mesh

    stem = repo_root / "meshes" / "ew_small"
    parallel = hz.homogenize_tissue(load_tissue_mesh(stem, MPI.COMM_WORLD), 0.24, 0.8, boundary=boundary)
    serial = hz.homogenize_tissue(load_tissue_mesh(stem, MPI.COMM_SELF), 0.24, 0.8, boundary=boundary)
    assert np.abs(parallel.stiffness - serial.stiffness).max() <= 1e-8 * np.abs(serial.stiffness).max()
    assert parallel.porosity == pytest.approx(serial.porosity, rel=1e-10)
