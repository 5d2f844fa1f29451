"""Meshing of tissue geometry (gmsh), wall orientation and the tissue-mesh loader.

References: the polygon areas of the geometry (the mesh must reproduce them within 1 %), the
tag conventions of dolfdens.meshing.tags, closed-form tangents of a circle and a rectangle, and
the committed meshes in meshes/ (loaded, and one regenerated).
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx.fem
from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.meshing import gmsh_tissue
from dolfdens.meshing import tags as tagging
from dolfdens.meshing.gmsh_tissue import (MAX_EDGE_BULGE, MIN_SCALED_JACOBIAN, count_inverted, distorted_cells, mesh_tissue,
                                          scaled_jacobians)
from dolfdens.meshing.load import load_tissue_mesh
from dolfdens.meshing.orientation import orientation_function, wall_orientation
from dolfdens.tissue.geometry import TissueGeometry, Tracheid
from dolfdens.tissue.grow import grow_tissue

from tests.paths import REPO
COMMITTED = ["ew_small", "tw_small", "lw_small", "ew", "tw", "lw"]  # meshes/ring is made on first use


def circle(radius, center=(0.0, 0.0), spacing=0.05):
    n = int(np.ceil(2 * np.pi * radius / spacing))
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)])


def rectangle(width, height, center=(0.0, 0.0), spacing=0.5):
    """Corners and points every ~spacing µm along the edges, counter-clockwise."""
    cx, cy = center
    corners = np.array([[-width / 2, -height / 2], [width / 2, -height / 2], [width / 2, height / 2],
                        [-width / 2, height / 2]]) + [cx, cy]
    points = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        points.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False)[:, None])
    return np.vstack(points)


def integrate(mesh, form_integrand, measure) -> float:
    local = dolfinx.fem.assemble_scalar(dolfinx.fem.form(form_integrand * measure))
    return mesh.comm.allreduce(local, op=MPI.SUM)


def tagged_areas(mesh, cell_tags, facet_tags, ids):
    """Areas from the mesh: each wall ∫dx, the CML ∫dx, each lumen −½∮x·n ds (n points into it)."""
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=cell_tags)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=facet_tags)
    one = dolfinx.fem.Constant(mesh, _compat.ScalarType(1.0))
    x, n = ufl.SpatialCoordinate(mesh), ufl.FacetNormal(mesh)
    walls = {i: integrate(mesh, one, dx(int(tagging.tracheid_tag(i)))) for i in ids}
    lumens = {i: integrate(mesh, -0.5 * ufl.dot(x, n), ds(int(tagging.tracheid_tag(i)))) for i in ids}
    return walls, integrate(mesh, one, dx(tagging.CML_TAG)), lumens


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    geometry = grow_tissue("EW", (2, 2), 4)
    stem = tmp_path_factory.mktemp("mesh") / "ew"
    report = mesh_tissue(geometry, 3.0, out=stem, comm=MPI.COMM_SELF)
    return geometry, report, stem


# --------------------------------------------------------------------------------------------
# the mesh


def test_areas_match_the_geometry(small):
    geometry, report, _ = small
    walls, cml, lumens = tagged_areas(report.mesh, report.cell_tags, report.facet_tags, geometry.ids)
    for t in geometry.tracheids:
        assert walls[t.id] == pytest.approx(t.wall_area, rel=0.01)
        assert lumens[t.id] == pytest.approx(t.lumen_area, rel=0.01)
    material = sum(walls.values()) + cml
    assert material == pytest.approx(geometry.section_area - geometry.lumen_areas.sum(), rel=0.01)
    assert sum(lumens.values()) == pytest.approx(geometry.lumen_areas.sum(), rel=0.01)
    # CML of the geometry: outline minus outer perimeters
    assert cml == pytest.approx(geometry.section_area - sum(t.outer_area for t in geometry.tracheids), rel=0.01)
    # the report's own figures agree with this independent assembly
    assert report.material_area_mesh == pytest.approx(material, rel=1e-10)
    assert report.porosity == pytest.approx(sum(lumens.values()) / (material + sum(lumens.values())), rel=1e-10)
    assert report.area_error < 0.01 and report.lumen_area_error < 0.01


def test_every_tracheid_is_tagged_and_elements_are_6_node_triangles(small):
    geometry, report, _ = small
    assert _compat.geometry_dofmap(report.mesh).shape[1] == 6
    cell_values = set(np.unique(report.cell_tags.values).tolist())
    facet_values = set(np.unique(report.facet_tags.values).tolist())
    expected = {int(tagging.tracheid_tag(i)) for i in geometry.ids}
    assert cell_values == expected | {tagging.CML_TAG}
    assert facet_values == expected | {tagging.OUTER_BOUNDARY_TAG}
    assert len(report.cell_tags.indices) == report.mesh.topology.index_map(2).size_local
    assert report.inverted_elements == 0 and count_inverted(
        report.mesh.geometry.x[:, :2][_compat.geometry_dofmap(report.mesh)]) == 0
    assert report.min_scaled_jacobian >= MIN_SCALED_JACOBIAN
    assert distorted_cells(report.mesh) == (0, report.min_scaled_jacobian)


def test_each_lumen_is_one_closed_loop(small):
    geometry, report, _ = small
    mesh = report.mesh
    mesh.topology.create_connectivity(1, 0)
    facet_vertices = mesh.topology.connectivity(1, 0)
    for tid in geometry.ids:
        facets = _compat.tag_indices(report.facet_tags, int(tagging.tracheid_tag(tid)))
        edges = np.array([facet_vertices.links(f) for f in facets])
        vertices, degree = np.unique(edges, return_counts=True)
        assert np.all(degree == 2), f"lumen {tid}: vertex degrees {np.unique(degree)}"
        # walk the cycle: it must visit every facet once and come back
        neighbours = {v: [] for v in vertices.tolist()}
        for a, b in edges.tolist():
            neighbours[a].append(b)
            neighbours[b].append(a)
        start = previous = int(edges[0, 0])
        current, steps = int(edges[0, 1]), 1
        while current != start:
            following = [v for v in neighbours[current] if v != previous][0]
            previous, current, steps = current, following, steps + 1
        assert steps == len(facets)


def test_elements_across_walls_follow_the_size():
    """A square tracheid with 3 µm walls (outer 40 µm, lumen 34 µm): at the default size (half
    the wall) the rays see at least two elements across (docs/theory.md §3); at twice the wall, fewer (near
    the outline the thin outer CML skin is meshed finer, so this single-cell wall keeps ~1.5)."""
    cell = Tracheid(1, rectangle(40, 40), rectangle(34, 34), wall_thickness=3.35)
    geometry = TissueGeometry([cell], rectangle(40.7, 40.7))
    fine = mesh_tissue(geometry, comm=MPI.COMM_SELF)
    assert fine.size_um == pytest.approx(1.5, rel=1e-3)
    assert fine.min_elements_across >= 2.0
    coarse = mesh_tissue(geometry, 6.0, 6.0, comm=MPI.COMM_SELF)
    assert coarse.min_elements_across < min(1.6, fine.min_elements_across)
    assert coarse.elements < fine.elements


def test_count_inverted_on_hand_made_triangles():
    # DOLFINx order: corners, then mid-side nodes of edges (1,2), (0,2), (0,1)
    straight = np.array([[[0, 0], [1, 0], [0, 1], [0.5, 0.5], [0, 0.5], [0.5, 0]]], dtype=float)
    assert count_inverted(straight) == 0
    assert count_inverted(straight[:, [0, 2, 1, 3, 5, 4]]) == 0  # clockwise but straight: fine
    bent = straight.copy()
    bent[0, 5] = [0.5, 0.6]  # mid-node of edge (0,1) pushed past the centre: folds the element
    assert count_inverted(bent) == 1


@pytest.mark.parametrize("turning", [0.0, np.pi / 4, np.pi / 2, np.pi])
def test_edge_bulge_of_a_circular_arc(turning):
    """An edge whose mid-side node lies on a circular arc through its ends turning through θ
    bulges by its sagitta: tan(θ/4)/2 chords (0.5 for a half circle)."""
    cell = np.array([[[0, 0], [1, 0], [0, 1], [0.5, 0.5], [0, 0.5], [0.5, 0]]], dtype=float)
    cell[0, 5, 1] = -0.5 * np.tan(turning / 4)  # edge (0, 1) of chord 1 bowed outwards
    np.testing.assert_allclose(gmsh_tissue.edge_bulges(cell), [0.5 * np.tan(turning / 4)], rtol=1e-12)


def test_a_misplaced_mid_side_node_is_caught_though_the_element_is_valid():
    """A 6-node triangle of the first grown growth-ring mesh: gmsh put the mid-side node of a
    0.31 µm lumen edge 8 µm off it. Its Jacobian is positive everywhere (the scaled-Jacobian check
    passes it), but the edge loops into the lumen; the bulge check refuses it."""
    cell = np.array([[[84.9, 733.14], [84.87, 732.83], [86.94, 733.58], [85.62, 733.11], [85.67, 733.3],
                      [76.91, 730.66]]])
    assert count_inverted(cell) == 0 and scaled_jacobians(cell)[0] > MIN_SCALED_JACOBIAN
    assert gmsh_tissue.edge_bulges(cell)[0] > 20 * MAX_EDGE_BULGE


def test_the_mesher_straightens_a_bulging_edge():
    """_untangle moves a mid-side node pushed far off its edge back to the chord's middle."""
    with _compat.gmsh_session() as gmsh:
        gmsh.model.add("bulge")
        gmsh.model.occ.addRectangle(0, 0, 0, 4, 4)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 1.0)
        gmsh.model.mesh.generate(2)
        gmsh.model.mesh.setOrder(2)
        cells, x, bad = gmsh_tissue._gmsh_triangles(gmsh)
        assert not bad.any()
        mid = int(cells[0, 5])  # the mid-side node of edge (0, 1) of some element
        gmsh.model.mesh.setNode(mid, [float(x[mid, 0]) + 3.0, float(x[mid, 1]) + 3.0, 0.0], [])
        assert gmsh_tissue._gmsh_triangles(gmsh)[2].sum() >= 1
        assert gmsh_tissue._untangle(gmsh, optimise=False) == 0
        cells, x, bad = gmsh_tissue._gmsh_triangles(gmsh)
        assert gmsh_tissue.edge_bulges(x[cells]).max() <= MAX_EDGE_BULGE
        gmsh.model.remove()


@pytest.mark.parametrize("shift", [0.0, 0.1, 0.2, 0.24])
def test_scaled_jacobian_of_a_mid_side_node_slid_towards_a_corner(shift):
    """Sliding the mid-side node of edge (0, 1) by δ towards corner 0 leaves the element straight
    but parametrised unevenly: ∂x/∂ξ at that corner is −3 x₀ − x₁ + 4 x₅ = (1 − 4δ, 0), so the scaled
    Jacobian is 1 − 4δ there (and larger elsewhere), 0 at δ = ¼ — valid by sign up to there."""
    straight = np.array([[[0, 0], [1, 0], [0, 1], [0.5, 0.5], [0, 0.5], [0.5, 0]]], dtype=float)
    slid = straight.copy()
    slid[0, 5, 0] -= shift
    np.testing.assert_allclose(scaled_jacobians(slid), [1.0 - 4.0 * shift], rtol=0, atol=1e-12)
    np.testing.assert_allclose(scaled_jacobians(slid[:, [0, 2, 1, 3, 5, 4]]), [1.0 - 4.0 * shift], atol=1e-12)
    assert count_inverted(slid) == 0


def test_gmsh_is_quiet(capfd):
    geometry = TissueGeometry([Tracheid(1, circle(10, spacing=0.5), circle(7, spacing=0.5), 3.35)],
                              circle(10.35, spacing=0.5))
    mesh_tissue(geometry, 2.0, comm=MPI.COMM_SELF)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


# --------------------------------------------------------------------------------------------
# geometry errors


def test_geometry_errors_name_the_tracheid():
    bow_tie = np.array([[-3, -3], [3, 3], [3, -3], [-3, 3]], dtype=float)
    crossed = TissueGeometry([Tracheid(1, rectangle(20, 20), rectangle(14, 14), 3.35),
                              Tracheid(2, rectangle(20, 20, (30, 0)), bow_tie + [30, 0], 3.35)],
                             rectangle(60, 21, (15, 0)))
    with pytest.raises(InputError, match="tracheid 2: lumen perimeter intersects itself"):
        mesh_tissue(crossed, 2.0, comm=MPI.COMM_SELF)
    overlapping = TissueGeometry([Tracheid(1, rectangle(20, 20), rectangle(14, 14), 3.35),
                                  Tracheid(2, rectangle(20, 20, (15, 0)), rectangle(14, 14, (15, 0)), 3.35)],
                                 rectangle(50, 21, (7.5, 0)))
    with pytest.raises(InputError, match="tracheids 1 and 2 overlap"):
        mesh_tissue(overlapping, 2.0, comm=MPI.COMM_SELF)
    thin = TissueGeometry([Tracheid(1, circle(10, spacing=0.2), circle(9.7, spacing=0.2), 0.65)],
                          circle(10.35, spacing=0.2))
    with pytest.raises(InputError, match=r"tracheid 1: wall is 0\.3\d* µm thin .* below the 1 µm"):
        mesh_tissue(thin, 2.0, comm=MPI.COMM_SELF)
    with pytest.raises(InputError, match="element size"):
        mesh_tissue(thin, -1.0, comm=MPI.COMM_SELF)


# --------------------------------------------------------------------------------------------
# orientation


def wrapped(angle):
    """An axis angle difference brought into (−π/2, π/2]."""
    return (np.asarray(angle) + np.pi / 2) % np.pi - np.pi / 2


def test_orientation_of_a_circular_cell_is_tangential():
    """Tangent of a circle at polar angle φ: φ + π/2 (mod π). Tolerance 0.02 rad: the lumen is a
    polygon with 0.05 µm sides on a 7 µm radius and is resampled every 0.1 µm, which puts the
    nearest tangent within about 0.01 rad."""
    cell = Tracheid(1, circle(10), circle(7), wall_thickness=3.35)
    geometry = TissueGeometry([cell], circle(10.35))
    report = mesh_tissue(geometry, 1.0, comm=MPI.COMM_SELF)
    from dolfdens.meshing.load import cell_values

    ids = tagging.tracheid_id(cell_values(report.mesh, report.cell_tags))
    theta = orientation_function(report.mesh, ids, geometry)
    dofs = _compat.dofmap_array(theta.function_space)[:, 0]
    x = report.mesh.geometry.x[_compat.geometry_dofmap(report.mesh)[:, :3], :2].mean(axis=1)
    phi = np.arctan2(x[:, 1], x[:, 0])
    error = wrapped(theta.x.array[dofs] - (phi + np.pi / 2))
    assert np.abs(error[ids == 1]).max() < 0.02
    assert np.abs(error[ids == 0]).max() < 0.02  # CML follows the outer perimeter
    assert np.all(theta.x.array > -np.pi / 2) and np.all(theta.x.array <= np.pi / 2)


def test_orientation_of_a_rectangular_cell():
    """0 next to the horizontal walls, π/2 next to the vertical ones (away from the corners)."""
    cell = Tracheid(1, rectangle(40, 30), rectangle(34, 24), wall_thickness=3.35)
    geometry = TissueGeometry([cell], rectangle(40.7, 30.7))
    report = mesh_tissue(geometry, 1.5, comm=MPI.COMM_SELF)
    x = report.mesh.geometry.x[_compat.geometry_dofmap(report.mesh)[:, :3], :2].mean(axis=1)
    from dolfdens.meshing.load import cell_values

    ids = tagging.tracheid_id(cell_values(report.mesh, report.cell_tags))
    theta = wall_orientation(geometry, x, ids)
    horizontal = (np.abs(x[:, 0]) < 12) & (np.abs(x[:, 1]) > 12)
    vertical = (np.abs(x[:, 1]) < 7) & (np.abs(x[:, 0]) > 17)
    assert horizontal.sum() > 20 and vertical.sum() > 20
    assert np.abs(theta[horizontal]).max() < 1e-9
    assert np.abs(theta[vertical] - np.pi / 2).max() < 1e-9


def test_orientation_refuses_unknown_tracheids():
    geometry = TissueGeometry([Tracheid(1, circle(10, spacing=0.5), circle(7, spacing=0.5), 3.35)],
                              circle(10.35, spacing=0.5))
    with pytest.raises(InputError, match="not in the geometry"):
        wall_orientation(geometry, np.zeros((2, 2)), [1, 5])


# --------------------------------------------------------------------------------------------
# files and loading


def test_files_are_written_and_load_back(small):
    geometry, report, stem = small
    for suffix in (".msh", ".xdmf", ".h5", ".geometry.json"):
        assert (stem.parent / (stem.name + suffix)).is_file()
    assert report.files["xdmf"].endswith(".xdmf")
    walls_written, cml_written, _ = tagged_areas(report.mesh, report.cell_tags, report.facet_tags, geometry.ids)
    for path in (stem, stem.with_suffix(".xdmf"), stem.with_suffix(".msh"), stem.parent / "ew.geometry.json"):
        tissue = load_tissue_mesh(path, MPI.COMM_SELF)
        assert tissue.mesh.topology.index_map(2).size_global == report.elements
        assert tissue.tracheid_ids.tolist() == sorted(geometry.ids.tolist())
        thickness = [geometry.tracheid(i).wall_thickness for i in tissue.tracheid_ids]
        assert tissue.wall_thickness == pytest.approx(thickness)
        assert _compat.geometry_dofmap(tissue.mesh).shape[1] == 6
        walls, cml, lumens = tagged_areas(tissue.mesh, tissue.cell_tags, tissue.facet_tags, tissue.tracheid_ids)
        assert walls == pytest.approx(walls_written, rel=1e-10) and cml == pytest.approx(cml_written, rel=1e-10)
        # per-cell tracheid ids agree with the cell tags
        values = np.zeros(len(tissue.cell_tracheid_ids), dtype=int)
        values[tissue.cell_tags.indices] = tissue.cell_tags.values
        assert np.array_equal(tissue.cell_tracheid_ids, tagging.tracheid_id(values))
        box = geometry.bounding_box
        assert tissue.width == pytest.approx(box[1, 0] - box[0, 0], abs=0.05)
        assert tissue.height == pytest.approx(box[1, 1] - box[0, 1], abs=0.05)
        assert tissue.section_area == pytest.approx(geometry.section_area)
        assert len(tissue.orientation.x.array) >= len(tissue.cell_tracheid_ids)


def test_missing_and_mismatched_files_are_refused(small, tmp_path):
    geometry, report, stem = small
    with pytest.raises(FileNotFoundError, match="no tissue mesh"):
        load_tissue_mesh(tmp_path / "nothing", MPI.COMM_SELF)
    with pytest.raises(FileNotFoundError):
        load_tissue_mesh(tmp_path / "nothing.xdmf", MPI.COMM_SELF)
    lonely = tmp_path / "lonely"
    shutil.copy(stem.with_suffix(".msh"), lonely.with_suffix(".msh"))
    with pytest.raises(FileNotFoundError, match="geometry"):
        load_tissue_mesh(lonely, MPI.COMM_SELF)
    stranger = tmp_path / "stranger"
    shutil.copy(stem.with_suffix(".msh"), stranger.with_suffix(".msh"))
    grow_tissue("EW", (3, 2), 5).save(tmp_path / "stranger.geometry.json")
    with pytest.raises(InputError, match="do not match"):
        load_tissue_mesh(stranger, MPI.COMM_SELF)
    shifted = TissueGeometry.load(stem.parent / "ew.geometry.json")
    for t in shifted.tracheids:
        t.outer, t.lumen = t.outer + 50.0, t.lumen + 50.0
    shifted.outlines = [o + 50.0 for o in shifted.outlines]
    shifted.save(tmp_path / "stranger.geometry.json")
    with pytest.raises(InputError, match="spans"):
        load_tissue_mesh(stranger, MPI.COMM_SELF)


# --------------------------------------------------------------------------------------------
# the committed meshes


def _expected_tracheids() -> dict[str, int]:
    """Tracheids of each committed grown mesh, from the table meshes/regenerate.py makes them with."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("regenerate", REPO / "meshes" / "regenerate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return {name: cells[0] * cells[1] for name, (_, cells, *_rest) in module.GROWN.items()}


EXPECTED_TRACHEIDS = _expected_tracheids()


@pytest.mark.parametrize("name", COMMITTED)
def test_committed_meshes_load(name):
    stem = REPO / "meshes" / name
    for suffix in (".msh", ".xdmf", ".h5", ".geometry.json"):
        path = stem.parent / (stem.name + suffix)
        assert path.is_file(), f"{path} is missing: run make meshes"
        assert path.stat().st_size < 6e6  # larger sections are kept as their recipe
    tissue = load_tissue_mesh(stem, MPI.COMM_SELF)
    elements = tissue.mesh.topology.index_map(2).size_global
    assert elements < (10_000 if name.endswith("_small") else 50_000)
    assert len(tissue.tracheid_ids) == EXPECTED_TRACHEIDS[name]
    assert _compat.geometry_dofmap(tissue.mesh).shape[1] == 6
    distorted, smallest = distorted_cells(tissue.mesh)
    assert distorted == 0 and smallest >= MIN_SCALED_JACOBIAN
    provenance = tissue.geometry.provenance
    assert provenance["source"] == "grown"
    assert provenance["tissue"] == name.split("_")[0].upper() and not provenance.get("ring")


def test_regenerating_a_small_mesh_gives_the_committed_one(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("regenerate", REPO / "meshes" / "regenerate.py")
    regenerate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(regenerate)
    tissue, cells, seed, size, cml_size = regenerate.GROWN["ew_small"]
    geometry = grow_tissue(tissue, cells, seed)
    committed = TissueGeometry.load(REPO / "meshes" / "ew_small.geometry.json")
    assert len(geometry.tracheids) == len(committed.tracheids)
    for a, b in zip(geometry.tracheids, committed.tracheids):
        assert a.outer == pytest.approx(b.outer, abs=1e-5) and a.lumen == pytest.approx(b.lumen, abs=1e-5)
    report = mesh_tissue(geometry, size, cml_size, comm=MPI.COMM_SELF)
    stored = load_tissue_mesh(REPO / "meshes" / "ew_small", MPI.COMM_SELF)
    # gmsh 4.8 and 4.13 need not place every node alike; the counts agree within 5 %
    assert report.elements == pytest.approx(stored.mesh.topology.index_map(2).size_global, rel=0.05)


# --------------------------------------------------------------------------------------------
# MPI


@pytest.mark.mpi(min_size=2)
def test_committed_small_mesh_partitions_under_mpi():
    comm = MPI.COMM_WORLD
    tissue = load_tissue_mesh(REPO / "meshes" / "ew_small", comm)
    owned = tissue.mesh.topology.index_map(2).size_local
    assert min(comm.allgather(owned)) > 0
    walls, cml, lumens = tagged_areas(tissue.mesh, tissue.cell_tags, tissue.facet_tags, tissue.tracheid_ids)
    serial = load_tissue_mesh(REPO / "meshes" / "ew_small", MPI.COMM_SELF)
    walls_1, cml_1, lumens_1 = tagged_areas(serial.mesh, serial.cell_tags, serial.facet_tags, serial.tracheid_ids)
    assert cml == pytest.approx(cml_1, rel=1e-10)
    for i in tissue.tracheid_ids:
        assert walls[i] == pytest.approx(walls_1[i], rel=1e-10)
        assert lumens[i] == pytest.approx(lumens_1[i], rel=1e-10)
    # the orientation is defined on every local cell, ghosts included
    assert len(tissue.cell_tracheid_ids) == len(_compat.geometry_dofmap(tissue.mesh))
    assert np.all(np.isfinite(tissue.orientation.x.array))


@pytest.mark.mpi(min_size=2)
def test_the_same_mesh_is_partitioned_the_same_way_every_time():
    """A checkpoint holds each rank's part of the mesh, so reading a mesh again on as many ranks must
    give every rank the same cells and nodes (PT-Scotch repeats itself only on one thread, which
    dolfdens sets)."""
    comm = MPI.COMM_WORLD
    first, second = (load_tissue_mesh(REPO / "meshes" / "ew_small", comm) for _ in range(2))
    assert np.array_equal(first.mesh.geometry.x, second.mesh.geometry.x)
    assert np.array_equal(_compat.geometry_dofmap(first.mesh), _compat.geometry_dofmap(second.mesh))
