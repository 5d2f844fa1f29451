"""``dolfdens export``: the ABAQUS/Explicit deck of a tissue mesh read back with a reader of our own
(and its node and element blocks with meshio's), against the dolfinx mesh and the micromechanics:
element count and orientation, one set and material per tracheid with its own wall's stiffness,
the wall orientation of every element, the lumen and outer surfaces; and the VTU round trip."""
from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI
from scipy.spatial import cKDTree

from dolfdens.cli import main
from dolfdens.meshing import tags as tagging


def read_deck(path) -> list[tuple[str, dict, list[list[str]]]]:
    """(keyword, parameters, data lines split at commas) of every keyword block of a deck."""
    blocks = []
    for line in path.read_text().splitlines():
        if line.startswith("**") or not line.strip():
            continue
        if line.startswith("*"):
            head, *options = [part.strip() for part in line[1:].split(",")]
            params = dict((o.split("=", 1) + [""])[:2] for o in options)
            blocks.append((head.upper(), {k.upper(): v for k, v in params.items()}, []))
        else:
            blocks[-1][2].append([v.strip() for v in line.split(",")])
    return blocks


@pytest.fixture(scope="module")
def deck(tmp_path_factory, repo_root):
    stem = repo_root / "meshes" / "ew_small"
    out = tmp_path_factory.mktemp("export") / "ew_small.inp"
    assert main(["export", str(stem), "--out", str(out), "--moisture", "24%", "--red", "0.8"]) == 0
    return out, read_deck(out), stem


def test_the_deck_has_the_mesh_sets_materials_orientations_and_surfaces(deck):
    from dolfdens import _compat
    from dolfdens.meshing.load import load_tissue_mesh
    from dolfdens.micromechanics.cellwall import cml_engineering_constants, equivalent_single_layer

    path, blocks, stem = deck
    tissue = load_tissue_mesh(stem, MPI.COMM_SELF)
    by = lambda name: [b for b in blocks if b[0] == name]  # noqa: E731
    nodes = np.array([[float(v) for v in row[1:3]] for row in by("NODE")[0][2]])
    (element_block,) = by("ELEMENT")
    assert element_block[1]["TYPE"] == "CPE6M"
    elements = np.array([[int(v) for v in row] for row in element_block[2]])
    n_cells = tissue.mesh.topology.index_map(2).size_local
    assert len(elements) == n_cells and np.array_equal(elements[:, 0], np.arange(1, n_cells + 1))
    corners = nodes[elements[:, 1:4] - 1]
    area = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    assert area.min() > 0  # every element counter-clockwise
    # the mid-side nodes are those of edges 1-2, 2-3, 3-1 (straight-sided elements sit at the middle)
    middles = nodes[elements[:, 4:7] - 1]
    ends = np.stack([corners[:, [0, 1]].mean(1), corners[:, [1, 2]].mean(1), corners[:, [2, 0]].mean(1)], axis=1)
    edge = np.linalg.norm(corners[:, 1] - corners[:, 0], axis=1)
    assert np.median(np.linalg.norm(middles - ends, axis=2).max(axis=1) / edge) < 0.05

    # one set per tracheid and one for the CML, partitioning the elements, matched to dolfinx's cells
    sets = {b[1]["ELSET"]: np.array([int(v) for row in b[2] for v in row if v]) for b in by("ELSET")}
    names = {f"T{i}" for i in tissue.tracheid_ids} | {"CML"}
    assert set(sets) == names
    assert np.array_equal(np.sort(np.concatenate([sets[n] for n in names])), np.arange(1, n_cells + 1))
    midpoint = corners.mean(axis=1)
    dolfinx_midpoint = tissue.mesh.geometry.x[_compat.geometry_dofmap(tissue.mesh)[:, :3], :2].mean(axis=1)
    distance, match = cKDTree(dolfinx_midpoint).query(midpoint)
    assert distance.max() < 1e-9
    element_ids = np.zeros(n_cells, dtype=np.int64)
    for name, members in sets.items():
        element_ids[members - 1] = 0 if name == "CML" else int(name[1:])
    assert np.array_equal(element_ids, tissue.cell_tracheid_ids[match])

    # materials: each tracheid's own wall at ω = 24 %, red = 0.8 (local 1 = t, 2 = n, 3 = L)
    materials = {}
    for k, block in enumerate(blocks):
        if block[0] == "MATERIAL":
            materials[block[1]["NAME"]] = blocks[k + 1]
    for tracheid, thickness in zip(tissue.tracheid_ids, tissue.wall_thickness):
        C = equivalent_single_layer(thickness, 0.24, 0.8)
        elastic = materials[f"WALL_T{tracheid}"]
        assert elastic[1]["TYPE"] == "ORTHOTROPIC"
        D = [float(v) for row in elastic[2] for v in row if v]
        expected = [C[1, 1], C[1, 2], C[2, 2], C[1, 0], C[2, 0], C[0, 0], C[3, 3], C[5, 5], C[4, 4]]
        assert np.allclose(D, expected, rtol=1e-9)
    cml = cml_engineering_constants(0.24, 0.8)
    assert [float(v) for v in materials["CML"][2][0]] == pytest.approx([cml["E"], cml["nu"]], rel=1e-9)
    densities = [float(b[2][0][0]) for b in by("DENSITY")]
    assert densities == pytest.approx([1500 * 1e-18 * 1e12] * len(densities), rel=1e-12)

    # orientation: local axis 1 of every wall element along dolfinx's wall orientation (mod π)
    (distribution,) = by("DISTRIBUTION")
    axes = {int(row[0]): (float(row[1]), float(row[2])) for row in distribution[2] if row[0]}
    angle = np.array([np.arctan2(axes[e][1], axes[e][0]) for e in range(1, n_cells + 1)])
    Q = tissue.orientation.function_space
    reference = tissue.orientation.x.array[_compat.dofmap_array(Q)[:, 0]][match]
    walls = element_ids > 0
    difference = np.mod(angle[walls] - reference[walls] + np.pi / 2, np.pi) - np.pi / 2
    assert np.abs(difference).max() < 1e-9
    sections = by("SOLID SECTION")
    assert all(s[1].get("ORIENTATION") == "WALL_ORIENTATION" for s in sections if s[1]["ELSET"] != "CML")

    # surfaces: a lumen surface per tracheid and the outer boundary, as many faces as tagged facets,
    # each face's end nodes on the tagged facets
    surfaces = {b[1]["NAME"]: [(int(r[0]), int(r[1][1])) for r in b[2]] for b in by("SURFACE")}
    assert set(surfaces) == {f"LUMEN_{i}" for i in tissue.tracheid_ids} | {"OUTER"}
    facets = tissue.facet_tags
    counts = {int(tag): int(np.sum(facets.values == tag)) for tag in np.unique(facets.values)}
    assert len(surfaces["OUTER"]) == counts[tagging.OUTER_BOUNDARY_TAG]
    for tracheid in tissue.tracheid_ids:
        faces = surfaces[f"LUMEN_{tracheid}"]
        assert len(faces) == counts[int(tagging.tracheid_tag(tracheid))]
        lumen = tissue.geometry.tracheids[list(tissue.geometry.ids).index(tracheid)].lumen
        corner_index = {1: (0, 1), 2: (1, 2), 3: (2, 0)}
        ends = np.array([nodes[elements[e - 1, 1 + np.array(corner_index[f])] - 1] for e, f in faces]).reshape(-1, 2)
        assert cKDTree(lumen).query(ends)[0].max() < 0.5  # on the lumen's perimeter (spline sampled)


def test_meshio_reads_the_node_and_element_blocks(deck, tmp_path):
    """meshio's ABAQUS reader knows no CPE6M: the node and element blocks, with the element type
    named CPE6, read back as the same points and 6-node triangles."""
    import meshio

    path, blocks, _ = deck
    text = path.read_text()
    start, end = text.index("*NODE"), text.index("*ELSET")
    plain = tmp_path / "blocks.inp"
    plain.write_text(text[start:end].replace("TYPE=CPE6M", "TYPE=CPE6"))
    mesh = meshio.read(str(plain), file_format="abaqus")
    (element_block,) = [b for b in blocks if b[0] == "ELEMENT"]
    assert len(mesh.points) == len([b for b in blocks if b[0] == "NODE"][0][2])
    assert mesh.cells[0].type == "triangle6" and len(mesh.cells[0].data) == len(element_block[2])


def test_vtu_round_trip_and_bad_input(tmp_path, repo_root, capsys):
    import meshio

    out = tmp_path / "ew_small.vtu"
    assert main(["export", str(repo_root / "meshes" / "ew_small"), "--format", "vtu", "--out", str(out)]) == 0
    mesh = meshio.read(str(out))
    assert mesh.cells[0].type == "triangle6" and set(mesh.cell_data) >= {"tag", "tracheid"}
    assert main(["export", str(tmp_path / "nothing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["export", str(repo_root / "meshes" / "ew_small"), "--out", str(tmp_path / "x.inp"),
                 "--moisture", "45%"]) == 2
