"""Constituents, Cave's moisture model and the parameter table (docs/theory.md §2).

The reference values are docs/theory.md §2's own closed forms evaluated by hand: ω_b(0) = 0, ω_b(0.3) = b,
α^H(0) = h/(1 + a) = 3, α^H(1) = 0.1 h/(1 + a) = 0.3, α^L(0) = 3/(1 + a) = 1.5, α^L(1) = 0.5.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dolfdens.errors import InputError
from dolfdens.micromechanics import (CellWallParameters, HillModuli, bound_water, bound_water_shares,
                                     cave_factor_hemicellulose, cave_factor_lignin, constituent_moduli,
                                     constituent_stiffness, sites_occupied)

DEFAULTS = CellWallParameters()
OMEGA = np.linspace(0.0, 0.30, 61)


def test_bound_water_ends_and_shape():
    assert bound_water(0.0) == 0.0
    assert bound_water(0.30) == pytest.approx(DEFAULTS.bound_water_b, rel=1e-14)
    wb = bound_water(OMEGA)
    assert np.all(np.diff(wb) > 0) and np.all(np.diff(wb, 2) < 0)  # rising, saturating
    # initial slope k / (1 − exp(−0.3 k / b)) from the derivative of the bound-water formula (docs/theory.md §2) at ω = 0
    b, k = DEFAULTS.bound_water_b, DEFAULTS.bound_water_k
    slope = (bound_water(1e-7) - bound_water(0.0)) / 1e-7
    assert slope == pytest.approx(k / (1 - np.exp(-0.3 * k / b)), rel=1e-5)
    h, l = bound_water_shares(OMEGA)
    np.testing.assert_allclose(h + l, wb, rtol=1e-14)
    np.testing.assert_allclose(l, wb / 3.6, rtol=1e-14)


def test_sites_occupied_run_from_zero_to_one():
    u_h, u_l = sites_occupied(OMEGA)
    assert u_h[0] == 0.0 and u_l[0] == 0.0
    assert u_h[-1] == pytest.approx(1.0, rel=1e-14) and u_l[-1] == pytest.approx(1.0, rel=1e-14)
    assert np.all(np.diff(u_h) > 0)


def test_literal_reading_never_exceeds_the_bound_water_shares():
    literal = CellWallParameters(moisture_model="literal")
    u_h, u_l = sites_occupied(OMEGA, literal)
    # docs/theory.md §2: read literally, u never exceeds 0.15 (2.6 b / 3.6 = 0.144 at the FSP)
    assert u_h.max() == pytest.approx(2.6 * 0.2 / 3.6, rel=1e-12) and u_h.max() < 0.15
    assert u_l.max() == pytest.approx(0.2 / 3.6, rel=1e-12)
    # so the literal wall stays much stiffer at fibre saturation than the default one
    wet_literal = constituent_moduli(0.30, 1.0, literal)["hemicellulose"].m
    wet_sites = constituent_moduli(0.30, 1.0)["hemicellulose"].m
    assert wet_literal > 5 * wet_sites


def test_cave_factors_at_dry_and_saturated():
    assert cave_factor_hemicellulose(0.0) == pytest.approx(3.0)
    assert cave_factor_hemicellulose(1.0) == pytest.approx(0.3)
    assert cave_factor_lignin(0.0) == pytest.approx(1.5)
    assert cave_factor_lignin(1.0) == pytest.approx(0.5)


def test_constituents_rebuilt_from_hill_moduli():
    cellulose = constituent_stiffness("cellulose", 0.12, 1.0)
    # docs/theory.md §2: m = (C22 − C23)/2 = 6.5 GPa for cellulose, and the rebuilt C44 is m, not the listed 6.6
    assert cellulose[3, 3] == pytest.approx(6500.0, rel=1e-14)
    assert cellulose[0, 0] == pytest.approx(137e3) and cellulose[1, 2] == pytest.approx(14e3)
    assert cellulose[4, 4] == pytest.approx(6600.0)
    # cellulose takes up no water; hemicellulose and lignin scale by α and red
    dry = constituent_moduli(0.0, 1.0)
    wet = constituent_moduli(0.30, 0.2)
    assert wet["cellulose"] == dry["cellulose"]
    assert wet["hemicellulose"].k / dry["hemicellulose"].k == pytest.approx(0.3 / 3.0, rel=1e-12)
    assert wet["lignin"].p / dry["lignin"].p == pytest.approx(0.2 * 0.5 / 1.5, rel=1e-12)
    # Hill's moduli → C → Hill's moduli round trip
    hill = HillModuli(n=9.0, l=2.0, k=4.0, m=1.5, p=1.2)
    back = HillModuli.from_stiffness(hill.stiffness())
    assert dataclasses.astuple(back) == pytest.approx(dataclasses.astuple(hill))
    assert hill.axial_young == pytest.approx(1.0 / np.linalg.inv(hill.stiffness())[0, 0], rel=1e-12)


@pytest.mark.parametrize("moisture, red, match", [(0.31, 1.0, "31 %"), (-0.01, 1.0, "moisture"),
                                                  (0.1, 0.0, "red"), (0.1, 1.2, "red")])
def test_out_of_range_moisture_and_red_are_refused(moisture, red, match):
    with pytest.raises(InputError, match=match):
        constituent_moduli(moisture, red)


# -- parameters -----------------------------------------------------------------------------


def test_parameters_round_trip_and_override():
    assert CellWallParameters.from_dict(DEFAULTS.to_dict()) == DEFAULTS
    assert CellWallParameters.from_dict({}) == DEFAULTS
    changed = CellWallParameters.from_dict({
        "cave_h": 5, "moisture_model": "literal",
        "layers": {"S2": {"mfa_deg": 20, "cellulose_pct": 55, "hemicellulose_pct": 25, "lignin_pct": 20},
                   "S1+": {"thickness_um": 0.1}}})
    assert changed.cave_h == 5.0 and changed.moisture_model == "literal"
    assert changed.layer("S2").mfa_deg == 20.0 and changed.layer("S2").thickness_um is None
    assert changed.layer("S1+").thickness_um == 0.1 and changed.layer("S1-").thickness_um == 0.125
    assert changed.fixed_thickness_um == pytest.approx(0.35 + 0.1 + 0.125 + 0.035)
    assert CellWallParameters.from_dict(changed.to_dict()) == changed
    assert DEFAULTS.fixed_thickness_um == pytest.approx(0.635)


def test_a_layer_table_can_be_replaced():
    table = [{"name": "CML", "mfa_deg": "random", "thickness_um": 0.3, "cellulose_pct": 10,
              "hemicellulose_pct": 30, "lignin_pct": 60},
             {"name": "S2", "mfa_deg": 10, "thickness_um": "rest", "cellulose_pct": 50,
              "hemicellulose_pct": 30, "lignin_pct": 20}]
    params = CellWallParameters.from_dict({"layers": table})
    assert [layer.name for layer in params.wall_layers] == ["S2"]
    assert params.fixed_thickness_um == pytest.approx(0.3)


@pytest.mark.parametrize("config, match", [
    ({"cave_hh": 6}, r"unknown cell-wall parameter 'cave_hh'; allowed: .*cave_h"),
    ({"cave_h": "six"}, "cave_h must be a finite number"),
    ({"cave_h": True}, "cave_h must be a finite number"),
    ({"bound_water_b": -0.2}, "bound_water_b .* must be positive"),
    ({"moisture_model": "wet"}, "allowed: sites, literal"),
    ({"lignin_gpa": [4, 4, 4]}, "9 stiffnesses"),
    ({"lignin_gpa": [4, 4, 3, 1, 1, 1, 2, 2, 2]}, "not transversely isotropic"),
    ({"lignin_gpa": [4, 1, 1, 1, 1, 1, 2, 2, 2]}, "not positive definite"),
    ({"layers": {"S3": {"thickness_um": -0.035}}}, "S3.*thickness_um = -0.035 µm must be positive"),
    ({"layers": {"S2": {"lignin_pct": 30}}}, "50 \\+ 27 \\+ 30 = 107 %, must be 100 %"),
    ({"layers": {"S2": {"mfa": 10}}}, "unknown key 'mfa' in layers.S2; allowed: mfa_deg"),
    ({"layers": {"S4": {"mfa_deg": 10}}}, "new layer 'S4' needs every key"),
    ({"layers": {"S2": {"thickness_um": 1.0}}}, "exactly one layer, 'S2', takes the rest"),
    ({"layers": {"S3": {"mfa_deg": "random"}}}, "only the CML is randomly oriented"),
    ({"layers": "S2"}, "layers must be a table"),
])
def test_bad_configuration_is_refused_by_name(config, match):
    with pytest.raises(InputError, match=match):
        CellWallParameters.from_dict(config)
