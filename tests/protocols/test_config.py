"""Run configuration: defaults of the study, quantities with units, and one refusal per class of error."""
from __future__ import annotations


import pytest

from dolfdens.errors import InputError
from dolfdens.protocols.config import config_from_dict, load_config, parse_quantity, to_toml

from tests.paths import MESHES

MESH = MESHES / "ew_small"


def config(**tables):
    data = {"tissue": {"mesh": str(MESH)}}
    for table, values in tables.items():
        data.setdefault(table, {}).update(values)
    return config_from_dict(data)


def test_defaults_reproduce_the_study_set_up():
    c = config()
    assert c.numerics.step_time_s == "auto" and c.numerics.mass_scaling == 1e12 and c.numerics.outputs == 1000
    assert c.protocol.name == "P1" and c.protocol.strain == 0.5
    assert c.material.density_kg_m3 == 1500.0


@pytest.mark.parametrize("text, kind, value", [("2 s", "time", 2.0), ("500 ms", "time", 0.5), (3, "time", 3.0),
                                                ("1500 kg/m3", "density", 1500.0), ("1.5 g/cm3", "density", 1500.0),
                                                ("2 mm", "length", 2000.0), ("5 Hz", "frequency", 5.0),
                                                ("1 GPa", "stress", 1000.0), ("15 C", "temperature", 15.0)])
def test_quantities_with_units(text, kind, value):
    assert parse_quantity(text, "key", kind) == pytest.approx(value)


def test_moisture_as_percent_or_fraction():
    assert config(material={"moisture": "24%"}).material.moisture == pytest.approx(0.24)
    assert config(material={"moisture": 0.24}).material.moisture == pytest.approx(0.24)


@pytest.mark.parametrize("tables, message", [
    ({"numerics": {"mass_scalling": 1e12}}, r"unknown key 'mass_scalling' in \[numerics\]; allowed: .*mass_scaling"),
    ({"extras": {"a": 1}}, r"unknown table \[extras\]"),
    ({"numerics": {"step_time": "2 kg"}}, r"\[numerics\] step_time = '2 kg': unit 'kg' is not a unit of time; allowed: .*ms"),
    ({"protocol": {"amplitude": "3 s", "name": "P2"}}, r"unit 's' is not a unit of length"),
    ({"material": {"moisture": "35%"}}, r"35 %.*0–30 %"),
    ({"material": {"red": 0}}, r"red = 0.0 must lie in \(0, 1\]"),
    ({"protocol": {"strain": 1.2}}, r"strain = 1.2: .* plates would meet"),
    ({"protocol": {"strain": "100%"}}, r"plates would meet"),
    ({"material": {"cellwall": {"layers": {"S3": {"thickness_um": -0.1}}}}}, r"-0.1"),
    ({"numerics": {"step_time": -1}}, r"step_time = -1: must be positive"),
    ({"protocol": {"name": "P4"}}, r"name = 'P4': choose one of 'P1', 'P2', 'P3'"),
    ({"protocol": {"amplitude": "2 um"}}, r"amplitude applies to P2 only, not P1"),
    ({"protocol": {"name": "P3", "strain": 0.3}}, r"strain applies to P1 and P2 only, not P3"),
    ({"numerics": {"outputs": 10.5}}, r"outputs = 10.5: expected a whole number"),
    ({"numerics": {"retries": -1}}, r"retries = -1"),
    ({"numerics": {"retries": 2.5}}, r"retries = 2.5: expected a whole number"),
    ({"protocol": {"tie_friction": 0}}, r"tie_friction = 0: a friction coefficient must be positive"),
    ({"protocol": {"tie_friction": "rough"}}, r"tie_friction = 'rough': expected a number"),
    ({"protocol": {"name": "P3", "tie_friction": 0.5}}, r"tie_friction applies to P1 and P2 only, not P3"),
])
def test_bad_configs_are_refused_naming_key_value_and_what_is_allowed(tables, message):
    with pytest.raises(InputError, match=message):
        config(**tables)


def test_tissue_source_is_checked(tmp_path):
    with pytest.raises(InputError, match="exactly one of mesh, geometry or image"):
        config_from_dict({"tissue": {}})
    with pytest.raises(InputError, match=r"\[tissue\] mesh = '.*nothing' does not exist \(neither its \.xdmf"):
        config_from_dict({"tissue": {"mesh": str(tmp_path / "nothing")}})
    # a mesh kept as its recipe (made on first use) is a mesh
    (tmp_path / "kept.recipe.toml").write_text("[grow]\n")
    assert config_from_dict({"tissue": {"mesh": str(tmp_path / "kept")}}).tissue.mesh == tmp_path / "kept"
    with pytest.raises(InputError, match="needs its pixel_size"):
        config_from_dict({"tissue": {"image": str(MESH.with_suffix(".xdmf"))}})
    with pytest.raises(InputError, match=r"mesh_size = '-1 um': must be positive"):
        config_from_dict({"tissue": {"geometry": str(MESH) + ".geometry.json", "mesh_size": "-1 um"}})


def test_the_plate_tie_is_coulomb_limited_by_default_and_unlimited_with_inf(tmp_path):
    assert config().protocol.tie_friction == 0.5
    unlimited = config(protocol={"tie_friction": float("inf")})
    path = tmp_path / "unlimited.toml"
    path.write_text(to_toml(unlimited))
    assert load_config(path).protocol.tie_friction == float("inf")


def test_toml_round_trip_with_absolute_paths(tmp_path):
    original = config(material={"moisture": "6%", "red": 0.4}, protocol={"name": "P2", "amplitude": "3 um",
                                                                          "frequency": "5 Hz"},
                      output={"snapshot_strains": [0.2, 0.4]})
    path = tmp_path / "sub" / "copy.toml"
    path.parent.mkdir()
    path.write_text(to_toml(original))
    again = load_config(path)
    assert again.to_dict() == original.to_dict()
    with pytest.raises(InputError, match="not valid TOML"):
        bad = tmp_path / "bad.toml"
        bad.write_text("[tissue\nmesh = 1")
        load_config(bad)


def test_the_wall_law_is_chosen_and_validated():
    assert config().material.law == "hencky"  # the default
    assert config(material={"law": "svk"}).material.law == "svk"
    with pytest.raises(InputError, match=r"\[material\] law = 'neo-hooke': choose one of 'hencky', 'svk', 'linear'"):
        config(material={"law": "neo-hooke"})
    with pytest.raises(InputError, match=r"\[material\] model is now called law"):
        config(material={"model": "svk"})
    assert config(material={"law": "linear"}).to_dict()["material"]["law"] == "linear"
