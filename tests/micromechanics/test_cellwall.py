"""Layers, CML, equivalent single layer and engineering constants of the cell wall (docs/theory.md §2)."""
from __future__ import annotations

import numpy as np
import pytest

from dolfdens.errors import InputError
from dolfdens.micromechanics import (CellWallParameters, cml_engineering_constants, cml_stiffness,
                                     engineering_constants_orthotropic,
                                     engineering_constants_transversely_isotropic, equivalent_single_layer,
                                     laminate_stiffness, layer_engineering_constants, layer_stiffness,
                                     ply_stiffness_wall_axes, wall_ply_thicknesses)
from dolfdens.micromechanics.tensors import compliance, isotropic_average


def compliance_from_constants(E, G, nu):
    """Orthotropic Voigt compliance from E1..3, G23, G13, G12 and ν12, ν13, ν23 (textbook form)."""
    S = np.zeros((6, 6))
    S[0, 0], S[1, 1], S[2, 2] = 1 / E[0], 1 / E[1], 1 / E[2]
    S[0, 1] = S[1, 0] = -nu[0] / E[0]
    S[0, 2] = S[2, 0] = -nu[1] / E[0]
    S[1, 2] = S[2, 1] = -nu[2] / E[1]
    S[3, 3], S[4, 4], S[5, 5] = 1 / G[0], 1 / G[1], 1 / G[2]
    return S


def test_orthotropic_constants_recover_what_built_the_compliance():
    E, G, nu = (30e3, 10e3, 7e3), (2.2e3, 2.3e3, 4e3), (0.4, 0.3, 0.41)
    constants = engineering_constants_orthotropic(np.linalg.inv(compliance_from_constants(E, G, nu)))
    for key, value in zip(("E1", "E2", "E3", "G23", "G13", "G12", "nu12", "nu13", "nu23"), E + G + nu):
        assert constants[key] == pytest.approx(value, rel=1e-12), key
    # reciprocity ν_ij / E_i = ν_ji / E_j
    assert constants["nu21"] == pytest.approx(0.4 * E[1] / E[0], rel=1e-12)


def test_layer_constants_are_those_of_a_transversely_isotropic_solid():
    for name in ("S1+", "S2", "S3", "CML"):
        c = layer_engineering_constants(name, 0.12, 0.6)
        # isotropy in the transverse plane: G_⊥ = E_⊥ / (2 (1 + ν_⊥))
        assert c["G_perp"] == pytest.approx(c["E_perp"] / (2 * (1 + c["nu_perp"])), rel=1e-12)
        assert c["E_par"] > c["E_perp"] > 0
    rotated = ply_stiffness_wall_axes("S2", 0.12, 1.0)
    with pytest.raises(InputError, match="not transversely isotropic"):
        engineering_constants_transversely_isotropic(rotated)


def test_positive_mfa_turns_the_fibres_towards_the_positive_tangent():
    """The documented sign: the S1(+60°) ply is stiffest along (cos 60°, sin 60°, 0) in (L, t, n)."""
    S = compliance(ply_stiffness_wall_axes("S1+", 0.12, 1.0))
    phi = np.deg2rad(np.arange(-90.0, 90.5, 0.5))
    d = np.stack([np.cos(phi), np.sin(phi), 0 * phi], -1)
    # directional Young's modulus 1 / (d⊗d : S : d⊗d), with engineering shear in Voigt form
    dd = np.stack([d[:, 0] ** 2, d[:, 1] ** 2, d[:, 2] ** 2, 2 * d[:, 1] * d[:, 2], 2 * d[:, 0] * d[:, 2],
                   2 * d[:, 0] * d[:, 1]], -1) / np.array([1, 1, 1, 2, 2, 2])
    young = 1.0 / np.einsum("ni,ij,nj->n", dd, S, dd)
    assert np.rad2deg(phi[np.argmax(young)]) == pytest.approx(60.0, abs=0.5)
    assert young.max() == pytest.approx(layer_engineering_constants("S1+", 0.12, 1.0)["E_par"], rel=1e-6)


def test_s1_pair_is_balanced():
    plies = np.stack([ply_stiffness_wall_axes(name, 0.12, 1.0) for name in ("S1+", "S1-")])
    s1 = laminate_stiffness(plies, [0.125, 0.125])
    for index in ((0, 5), (1, 5), (2, 5), (3, 4)):
        assert abs(s1[index]) <= 1e-12 * np.abs(s1).max()


def test_cml_is_the_isotropic_average_of_its_composite():
    C = cml_stiffness(0.12, 1.0)
    np.testing.assert_allclose(C, isotropic_average(layer_stiffness("CML", 0.12, 1.0)), rtol=1e-14)
    c = cml_engineering_constants(0.12, 1.0)
    assert C[0, 0] == pytest.approx(c["E"] * (1 - c["nu"]) / ((1 + c["nu"]) * (1 - 2 * c["nu"])), rel=1e-12)
    assert C[3, 3] == pytest.approx(c["E"] / (2 * (1 + c["nu"])), rel=1e-12)


def test_esl_ply_thicknesses_and_limits():
    params = CellWallParameters()
    t = wall_ply_thicknesses([2.0, 5.0], params)
    np.testing.assert_allclose(t, [[0.125, 0.125, 2.0 - 0.635, 0.035], [0.125, 0.125, 5.0 - 0.635, 0.035]])
    # a very thick wall is all S2
    thick = equivalent_single_layer(1e5, 0.12, 1.0)
    np.testing.assert_allclose(thick, ply_stiffness_wall_axes("S2", 0.12, 1.0), atol=1e-4 * np.abs(thick).max())
    # all wall plies identical → the ESL is that ply, whatever the thicknesses
    same = {name: {"mfa_deg": 15.0, "cellulose_pct": 50, "hemicellulose_pct": 27, "lignin_pct": 23}
            for name in ("S1+", "S1-", "S3")}
    uniform = CellWallParameters.from_dict({"layers": same})
    np.testing.assert_allclose(equivalent_single_layer(2.0, 0.12, 1.0, uniform),
                               ply_stiffness_wall_axes("S2", 0.12, 1.0), atol=1e-10 * np.abs(thick).max())


@pytest.mark.parametrize("thickness", [0.635, 0.5, 0.0, -1.0, float("nan")])
def test_too_thin_wall_is_refused_naming_its_thickness(thickness):
    with pytest.raises(InputError, match=rf"wall thickness {thickness:g} µm is too thin.*0.635 µm"):
        equivalent_single_layer(thickness, 0.12, 1.0)


def test_too_thin_wall_in_an_array_is_named_and_counted():
    with pytest.raises(InputError, match=r"0.6 µm is too thin \(2 of 4 walls\)"):
        equivalent_single_layer([2.0, 0.6, 3.0, 0.1], 0.12, 1.0)
