"""``dolfdens grow`` and ``dolfdens mesh`` on the command line."""
from __future__ import annotations

import numpy as np
import pytest

from dolfdens.cli import main
from dolfdens.cli.grow import parse_cells
from dolfdens.errors import InputError
from dolfdens.meshing.load import load_tissue_mesh
from dolfdens.tissue.geometry import TissueGeometry


@pytest.mark.parametrize("text, cells", [("4x4", (4, 4)), (" 10 X 3 ", (10, 3)), ("2×5", (2, 5))])
def test_cells_are_parsed(text, cells):
    assert parse_cells(text) == cells


@pytest.mark.parametrize("text", ["4", "4x", "x4", "0x3", "3x0", "axb", "4x4x4", "-2x3", "2.5x3", ""])
def test_nonsense_cells_are_refused(text):
    with pytest.raises(InputError, match="cells"):
        parse_cells(text)


def test_grow_then_mesh(tmp_path, capsys):
    out = tmp_path / "ew"
    assert main(["grow", "--tissue", "ew", "--cells", "2x3", "--seed", "5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "grew 6 tracheids" in printed and "porosity" in printed
    # the structure descriptors beside the real tissue's (docs/tissue.md, "Structure")
    assert "radial-wall tilt" in printed and "tracheid table" in printed and "micrograph" in printed
    geometry = TissueGeometry.load(out / "geometry.json")
    assert geometry.provenance["seed"] == 5 and geometry.provenance["cells"] == [2, 3]
    assert (out / "tissue.png").stat().st_size > 10_000
    stem = tmp_path / "meshes" / "ew"
    assert main(["mesh", str(out / "geometry.json"), "--size", "3", "--out", str(stem)]) == 0
    printed = capsys.readouterr().out
    for word in ("elements", "nodes", "tracheids 6", "minimum elements across a wall", "mesh porosity"):
        assert word in printed
    for suffix in (".msh", ".xdmf", ".h5", ".geometry.json", ".png"):
        assert (stem.parent / (stem.name + suffix)).is_file()
    tissue = load_tissue_mesh(stem)
    elements = int(printed.split("elements ")[1].split()[0])
    assert tissue.mesh.topology.index_map(2).size_global == elements
    porosity = float(printed.split("mesh porosity ")[1].split()[0])
    assert porosity == pytest.approx(geometry.porosity, abs=0.01)


def test_grow_ring_needs_no_tissue(tmp_path):
    assert main(["grow", "--ring", "--cells", "2x6", "--seed", "1", "--out", str(tmp_path / "ring")]) == 0
    geometry = TissueGeometry.load(tmp_path / "ring" / "geometry.json")
    assert geometry.provenance["tissue"] == "ring"
    rows = np.array([t.attributes["row"] for t in geometry.tracheids])
    assert geometry.lumen_areas[rows == 5].mean() < geometry.lumen_areas[rows == 0].mean()


@pytest.mark.parametrize("argv, message", [
    (["grow", "--cells", "4x4", "--seed", "1", "--out", "x"], "--tissue"),
    (["grow", "--tissue", "EW", "--cells", "four", "--seed", "1", "--out", "x"], "--cells"),
    (["grow", "--tissue", "EW", "--cells", "2x2", "--seed", "-3", "--out", "x"], "--seed"),
    (["mesh", "nowhere/geometry.json", "--out", "x"], "does not exist"),
])
def test_bad_arguments_exit_with_status_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_mesh_refuses_a_bad_size(tmp_path, capsys):
    main(["grow", "--tissue", "LW", "--cells", "2x2", "--seed", "1", "--out", str(tmp_path)])
    assert main(["mesh", str(tmp_path / "geometry.json"), "--size", "0", "--out", str(tmp_path / "m")]) == 2
    assert "element size" in capsys.readouterr().err
    # a size far beyond the walls: refused before meshing, naming a tracheid
    assert main(["mesh", str(tmp_path / "geometry.json"), "--size", "40", "--out", str(tmp_path / "m")]) == 2
    assert "tracheid" in capsys.readouterr().err
