"""Periodic homogenisation of tiles (dolfdens.homogenization.periodic): a one-cell square lattice
against Gibson & Ashby's thin-wall values, Hill's bounds on grown periodic tiles, the pairing of
boundary nodes, and what is refused."""
from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens import _compat
from dolfdens import homogenization as hz
from dolfdens.errors import InputError
from dolfdens.homogenization.periodic import node_groups
from dolfdens.meshing import tags as tagging
from dolfdens.meshing.gmsh_tissue import mesh_tissue
from dolfdens.model import materials
from dolfdens.tissue.geometry import TissueGeometry, Tracheid
from dolfdens.tissue.grow import grow_tissue

from tests.mechanics_util import E_TEST, NU_TEST, isotropic_stiffness


def square(x0: float, y0: float, x1: float, y1: float, spacing: float = 0.25) -> np.ndarray:
    """A counter-clockwise square sampled every ~``spacing`` µm."""
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
    pieces = []
    for a, b in zip(corners[:-1], corners[1:]):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        pieces.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False)[:, None])
    return np.vstack(pieces)


def square_cell_tile(period: float, wall: float) -> TissueGeometry:
    """One square cell of a square lattice of period l with walls t thick between lumens, cut
    through the middle of its walls: the tile [0, l]² with a square lumen of side l − t."""
    cml = 0.35
    tracheid = Tracheid(1, square(cml, cml, period - cml, period - cml),
                        square(wall / 2, wall / 2, period - wall / 2, period - wall / 2), wall / 2)
    return TissueGeometry([tracheid], [square(0, 0, period, period)], [], cml, None,
                          {"source": "test", "periodic": {"period_um": [period, period], "split_points_um": []}})


def tile_stiffness(geometry: TissueGeometry, stiffness, size: float, boundaries=("periodic", "affine", "minimal")):
    """Effective stiffness (MPa, Voigt, section basis) of a tile under each boundary condition."""
    report = mesh_tissue(geometry, size, size, comm=MPI.COMM_SELF)
    field = materials.stiffness_function(report.mesh, stiffness)
    facets = _compat.tag_indices(report.facet_tags, tagging.OUTER_BOUNDARY_TAG)
    period = tuple(geometry.provenance["periodic"]["period_um"])
    results = {}
    for boundary in boundaries:
        options = dict(boundary=boundary, area_basis="section")
        if boundary == "periodic":
            options["period"] = period
        results[boundary] = hz.homogenize(field, facets, **options)
    return results


def test_one_cell_square_lattice_is_gibson_and_ashbys():
    """Periodic conditions on one square cell give the infinite lattice (Gibson & Ashby, Cellular
    Solids, 2nd ed. 1997, §4.3): stretching along the walls C11* = E' t/l at first order in t/l
    and bending in shear G* = (E'/2)(t/l)³ at third order (E' = E/(1 − ν²), walls with free faces).

    Measured (4 elements across the wall): C11*/(E' t/l) − 1 = 0.18 t/l at t/l = 0.1 and 0.17 t/l at
    0.05; G*/((E'/2)(t/l)³) − 1 = 1.06 t/l and 0.98 t/l — both corrections first order in t/l, as
    the joints (≈ t long) make them. The test takes 0.3 t/l and 1.5 t/l. Also: the tractions on
    opposite sides are anti-periodic (round-off), C is symmetric with C11 = C22, and periodic lies
    between the minimal-kinematic and affine bounds of the same tile as quadratic forms."""
    modulus = E_TEST / (1 - NU_TEST ** 2)
    for ratio in (0.1, 0.05):
        period = 40.0
        results = tile_stiffness(square_cell_tile(period, ratio * period), isotropic_stiffness(), ratio * period / 4)
        C = results["periodic"].stiffness
        assert abs(C[0, 0] / (modulus * ratio) - 1) < 0.3 * ratio
        assert C[1, 1] == pytest.approx(C[0, 0], rel=1e-6)
        assert C[0, 1] == pytest.approx(C[1, 0], rel=1e-6)
        assert abs(C[2, 2] / (0.5 * modulus * ratio ** 3) - 1) < 1.5 * ratio
        assert results["periodic"].solver["traction_imbalance"] < 1e-9
        assert np.linalg.eigvalsh(results["affine"].stiffness - C).min() > 0
        assert np.linalg.eigvalsh(C - results["minimal"].stiffness).min() > 0


def test_a_grown_periodic_tile_lies_between_the_bounds(tmp_path):
    """An earlywood tile of 3 × 3 cells with the tissue's own orthotropic, oriented walls: the
    periodic stiffness lies between the minimal and affine bounds as quadratic forms."""
    from dolfdens.homogenization.tissue import homogenize_tissue
    from dolfdens.meshing.load import load_tissue_mesh

    geometry = grow_tissue("EW", (3, 3), 1, periodic=True)
    stem = tmp_path / "tile"
    mesh_tissue(geometry, 3.0, 2.25, out=stem, comm=MPI.COMM_SELF)
    tissue = load_tissue_mesh(stem, MPI.COMM_SELF)
    results = {boundary: homogenize_tissue(tissue, 0.12, 1.0, boundary=boundary, area_basis="section")
               for boundary in ("periodic", "affine", "minimal")}
    C = results["periodic"].stiffness
    W, H = geometry.provenance["periodic"]["period_um"]
    assert results["periodic"].area == pytest.approx(W * H)
    assert results["periodic"].solver["traction_imbalance"] < 1e-9
    assert np.linalg.eigvalsh(results["affine"].stiffness - 0.5 * (C + C.T)).min() > 0
    assert np.linalg.eigvalsh(0.5 * (C + C.T) - results["minimal"].stiffness).min() > 0
    assert abs(C[0, 1] - C[1, 0]) < 1e-6 * C[1, 1]  # the periodic problem is symmetric, like its energy


def test_node_groups_pair_translates_and_refuse_a_lonely_node():
    """Corners of a 2 × 1 tile form one group of four; edge nodes pairs; a node without an image is refused."""
    W, H = 2.0, 1.0
    points = np.array([[0, 0], [W, 0], [W, H], [0, H], [1.0, 0], [1.0, H], [0, 0.5], [W, 0.5]])
    root, shift = node_groups(points, (W, H))
    assert np.all(root[:4] == 0) and root[5] == 4 and root[7] == 6
    assert np.allclose(points, points[root] + shift)
    with pytest.raises(InputError, match="no image one period"):
        node_groups(np.vstack([points, [[0.3, 0.0]]]), (W, H))


def test_periodic_needs_a_period_a_tile_and_the_linear_law():
    geometry = square_cell_tile(40.0, 4.0)
    report = mesh_tissue(geometry, 1.5, 1.5, comm=MPI.COMM_SELF)
    field = materials.stiffness_function(report.mesh, isotropic_stiffness())
    facets = _compat.tag_indices(report.facet_tags, tagging.OUTER_BOUNDARY_TAG)
    with pytest.raises(InputError, match="needs the tile's period"):
        hz.homogenize(field, facets, boundary="periodic")
    with pytest.raises(InputError, match="not a tile of period"):
        hz.homogenize(field, facets, boundary="periodic", period=(40.0, 41.0))
    with pytest.raises(InputError, match="linear law only"):
        hz.homogenize(field, facets, boundary="periodic", period=(40.0, 40.0),
                      model=materials.MaterialModel("hencky"))
