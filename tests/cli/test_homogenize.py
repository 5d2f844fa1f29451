"""``dolfdens homogenize``: the JSON it prints is the library's result in GPa, the sweep is
normalised by dry intact, and bad input ends with a one-line error and exit status 2."""
from __future__ import annotations

import json

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens import homogenization as hz
from dolfdens.cli import main

REQUIRED = ("C11", "C22", "C12", "C66", "E_T", "E_R", "G_RT", "nu_TR", "nu_RT", "porosity")


@pytest.fixture(scope="module")
def ew_small(repo_root):
    if not (repo_root / "meshes" / "ew_small.xdmf").is_file():
        pytest.skip("meshes/ew_small is not there (meshes/regenerate.py makes it)")
    return repo_root / "meshes" / "ew_small"


def run_json(capsys, *argv) -> dict:
    assert main(["homogenize", *map(str, argv), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_is_the_library_result_in_gpa(capsys, ew_small):
    """Every required key is there; stiffnesses are the library's MPa values / 1000 and the
    porosity a fraction; '24%' and '0.24' are the same moisture."""
    from dolfdens.meshing.load import load_tissue_mesh

    printed = run_json(capsys, ew_small, "--moisture", "24%", "--red", "0.8", "--boundary", "affine")
    assert set(REQUIRED) <= set(printed) and {"C16", "C26"} <= set(printed)
    assert (printed["boundary"], printed["area_basis"]) == ("affine", "section") and "bounds" not in printed
    result = hz.homogenize_tissue(load_tissue_mesh(ew_small, MPI.COMM_SELF), 0.24, 0.8, boundary="affine",
                                  area_basis="section")
    C = result.symmetric
    assert printed["C11"] == pytest.approx(C[0, 0] / 1e3, rel=1e-10)
    assert printed["C22"] == pytest.approx(C[1, 1] / 1e3, rel=1e-10)
    assert printed["C12"] == pytest.approx(C[0, 1] / 1e3, rel=1e-10)
    assert printed["C66"] == pytest.approx(C[2, 2] / 1e3, rel=1e-10)
    assert printed["E_R"] == pytest.approx(result.engineering_constants()["E_R"] / 1e3, rel=1e-10)
    assert 0.5 < printed["porosity"] < 0.8
    assert printed["nu_TR"] / printed["E_T"] == pytest.approx(printed["nu_RT"] / printed["E_R"], rel=1e-10)
    again = run_json(capsys, ew_small, "--moisture", "0.24", "--red", "0.8", "--boundary", "affine")
    assert again["C22"] == pytest.approx(printed["C22"], rel=1e-12)


def test_readable_report_and_options(capsys, ew_small):
    """The table names the stiffness entries; --boundary minimal gives a softer section (Hill's
    lower bound) and the section basis a stiffer number than the bounding box (smaller area)."""
    assert main(["homogenize", str(ew_small), "--boundary", "affine"]) == 0
    text = capsys.readouterr().out
    assert "C11 =" in text and "E_R =" in text and "porosity" in text and "affine boundary condition" in text
    box = run_json(capsys, ew_small, "--boundary", "affine", "--area", "bounding-box")
    minimal = run_json(capsys, ew_small, "--boundary", "minimal", "--area", "bounding-box")
    section = run_json(capsys, ew_small, "--boundary", "affine")
    assert minimal["C22"] < box["C22"] < section["C22"]
    assert section["C22"] / box["C22"] == pytest.approx(box["area_um2"] / section["area_um2"], rel=1e-10)
    assert (box["area_basis"], section["area_basis"]) == ("bounding_box", "section")


def test_the_default_is_the_window_estimate_with_hills_bounds_beside_it(capsys, ew_small):
    """On a section (not a periodic tile) the default is the window method on the section basis;
    the JSON names both and carries the affine and minimal bounds, which are the single-condition
    runs' numbers and ordered (minimal < affine); the readable report lists them too."""
    printed = run_json(capsys, ew_small)
    assert (printed["boundary"], printed["area_basis"]) == ("window", "section")
    assert set(REQUIRED) <= set(printed) and 0.5 < printed["porosity"] < 0.8
    bounds = printed["bounds"]
    assert (bounds["affine"]["boundary"], bounds["minimal"]["boundary"]) == ("affine", "minimal")
    affine = run_json(capsys, ew_small, "--boundary", "affine")
    assert bounds["affine"]["C22"] == pytest.approx(affine["C22"], rel=1e-10)
    for key in ("C11", "C22", "C66"):
        assert bounds["minimal"][key] < bounds["affine"][key]
    assert main(["homogenize", str(ew_small), "--law", "hencky"]) == 2
    assert "linear" in capsys.readouterr().err


def test_sweep_json_and_plot(capsys, ew_small, tmp_path):
    """--sweep on a 2 × 2 grid: the dry intact point normalises to 1, the others lie below; --plot
    writes the figure."""
    figure = tmp_path / "ew_small_sweep.png"
    printed = run_json(capsys, ew_small, "--sweep", "--moistures", "0,24", "--reds", "0.6,1", "--plot", figure,
                       "--boundary", "affine")
    assert printed["moisture"] == pytest.approx([0.0, 0.24]) and printed["red"] == pytest.approx([0.6, 1.0])
    assert set(REQUIRED) <= set(printed["reference"])
    for key in ("C11", "C22", "E_T", "E_R", "G_RT"):
        values = np.asarray(printed["normalised"][key])
        assert values[1, 0] == pytest.approx(1.0, rel=1e-12)
        assert values[0, 0] < 1.0 and values[0, 1] < 1.0 and values[1, 1] < 1.0
    assert figure.is_file() and figure.stat().st_size > 10_000


@pytest.mark.parametrize("argv, message", [
    (["--moisture", "40%"], "moisture"),
    (["--red", "1.5"], "red"),
    (["--plot", "x.png"], "--sweep"),
    (["--sweep", "--moistures", "0,abc"], "--moistures"),
])
def test_bad_input_is_a_one_line_error(capsys, ew_small, argv, message):
    assert main(["homogenize", str(ew_small), *argv]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("dolfdens homogenize: error:") and message in error and "\n" not in error


def test_missing_mesh_is_reported(capsys, tmp_path):
    assert main(["homogenize", str(tmp_path / "nothing")]) == 2
    assert "no tissue mesh" in capsys.readouterr().err
