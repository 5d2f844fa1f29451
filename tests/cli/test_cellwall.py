"""``dolfdens cellwall``: the JSON a user and the checks rely on, the table, errors, config and the plot."""
from __future__ import annotations

import json

import numpy as np
import pytest

from dolfdens import micromechanics as mm
from dolfdens.cli import main

ARGS = ["cellwall", "--moisture", "0.12", "--red", "1.0", "--wall-thickness", "2.0"]


def run_json(capsys, argv):
    assert main(argv + ["--json"]) == 0
    out = capsys.readouterr().out
    return json.loads(out)  # the whole of stdout is one JSON object


def test_json_has_exactly_the_documented_keys(capsys):
    report = run_json(capsys, ARGS)
    assert set(report) == {"S2", "CML", "ESL", "plane_strain"}
    assert set(report["S2"]) == {"E_par", "E_perp", "G_par", "G_perp", "nu_par", "nu_perp"}
    assert set(report["CML"]) == {"E", "nu"}
    assert set(report["plane_strain"]) == {"C11", "C22", "C12", "C66"}
    assert np.shape(report["ESL"]) == (6, 6)


def test_json_is_the_library_in_gpa(capsys):
    report = run_json(capsys, ARGS)
    esl = mm.equivalent_single_layer(2.0, 0.12, 1.0)
    np.testing.assert_allclose(report["ESL"], esl / 1000.0, rtol=1e-14)
    plane = mm.plane_strain_stiffness_table([2.0], 0.12, 1.0)[0] / 1000.0
    assert report["plane_strain"] == pytest.approx(
        {"C11": plane[0, 0], "C22": plane[1, 1], "C12": plane[0, 1], "C66": plane[2, 2]}, rel=1e-14)
    s2 = mm.layer_engineering_constants("S2", 0.12, 1.0)
    assert report["S2"]["E_par"] == pytest.approx(s2["E_par"] / 1000.0, rel=1e-14)
    assert report["S2"]["nu_perp"] == pytest.approx(s2["nu_perp"], rel=1e-14)  # ratios are not scaled
    assert report["CML"]["nu"] == pytest.approx(mm.cml_engineering_constants(0.12, 1.0)["nu"], rel=1e-14)


def test_moisture_as_percentage(capsys):
    as_fraction = run_json(capsys, ARGS)
    as_percent = run_json(capsys, ["cellwall", "--moisture", "12%", "--red", "1.0", "--wall-thickness", "2.0"])
    assert as_percent == as_fraction


def test_readable_table(capsys):
    assert main(ARGS) == 0
    out = capsys.readouterr().out
    for text in ("S1+", "S1-", "S2", "S3", "CML", "equivalent single layer", "plane strain", "GPa"):
        assert text in out


@pytest.mark.parametrize("argv, message", [
    (["--moisture", "35%"], "35 %"),
    (["--moisture", "wet"], "cannot read 'wet'"),
    (["--red", "0"], "red = 0.0"),
    (["--wall-thickness", "0.6"], "wall thickness 0.6 µm is too thin"),
])
def test_bad_input_is_a_clean_error(capsys, argv, message):
    assert main(["cellwall"] + argv) == 2
    captured = capsys.readouterr()
    assert message in captured.err and "Traceback" not in captured.err
    assert captured.out == ""


def test_config_file_and_moisture_model(capsys, tmp_path):
    config = tmp_path / "wall.toml"
    config.write_text('[layers.S2]\ncellulose_pct = 60\nhemicellulose_pct = 20\nlignin_pct = 20\n')
    default = run_json(capsys, ARGS)
    changed = run_json(capsys, ARGS + ["--config", str(config)])
    params = mm.CellWallParameters.from_dict(
        {"layers": {"S2": {"cellulose_pct": 60, "hemicellulose_pct": 20, "lignin_pct": 20}}})
    expected = mm.layer_engineering_constants("S2", 0.12, 1.0, params)["E_par"] / 1000.0
    assert changed["S2"]["E_par"] == pytest.approx(expected, rel=1e-14)
    assert changed["S2"]["E_par"] > default["S2"]["E_par"]
    literal = run_json(capsys, ARGS + ["--moisture-model", "literal"])
    assert literal["plane_strain"]["C22"] > default["plane_strain"]["C22"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"mfa": 10}))
    assert main(ARGS + ["--config", str(bad)]) == 2
    assert "unknown cell-wall parameter 'mfa'" in capsys.readouterr().err


def test_plot_writes_a_png(capsys, tmp_path):
    path = tmp_path / "cellwall.png"
    assert main(["cellwall", "--plot", str(path)]) == 0
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
