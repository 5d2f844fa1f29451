"""Halpin–Tsai in Hill's moduli (docs/theory.md §2): limits, and the exact composite-cylinder results it reproduces.

References: Hill (1964) J. Mech. Phys. Solids 12, 199 and Hashin (1979) J. Appl. Mech. 46, 543:
for aligned fibres ``k = k_m + v_f / (1/(k_f − k_m) + v_m/(k_m + m_m))`` (exact for the composite
cylinder assemblage, = Halpin–Tsai with ζ = m_m/k_m) and
``p = p_m (p_m v_m + p_f (1 + v_f)) / (p_m (1 + v_f) + p_f v_m)`` (= Halpin–Tsai with ζ = 1);
Hashin (1965) J. Mech. Phys. Solids 13, 119 for the transverse-shear lower bound.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dolfdens.errors import InputError
from dolfdens.micromechanics import HillModuli, halpin_tsai, two_step_composite, unidirectional_composite
from dolfdens.micromechanics.constituents import constituent_moduli

FIBRE = HillModuli(n=137e3, l=14e3, k=20.5e3, m=6.5e3, p=6.6e3)   # dry cellulose, MPa
MATRIX = HillModuli(n=8e3, l=2e3, k=3e3, m=1e3, p=1e3)             # hemicellulose, MPa


def as_tuple(h: HillModuli):
    return tuple(float(v) for v in dataclasses.astuple(h))


def test_limits_give_the_phases():
    assert as_tuple(unidirectional_composite(FIBRE, MATRIX, 0.0)) == pytest.approx(as_tuple(MATRIX), rel=1e-14)
    assert as_tuple(unidirectional_composite(FIBRE, MATRIX, 1.0)) == pytest.approx(as_tuple(FIBRE), rel=1e-14)
    for v in (0.0, 0.3, 0.77, 1.0):
        assert as_tuple(unidirectional_composite(MATRIX, MATRIX, v)) == pytest.approx(as_tuple(MATRIX), rel=1e-14)
    assert halpin_tsai(5.0, 2.0, 0.0, 1.3) == pytest.approx(2.0)
    assert halpin_tsai(5.0, 2.0, 1.0, 1.3) == pytest.approx(5.0)


def test_plane_strain_bulk_modulus_is_hills_exact_result():
    v = np.linspace(0.0, 1.0, 11)
    composite = unidirectional_composite(FIBRE, MATRIX, v)
    exact = MATRIX.k + v / (1.0 / (FIBRE.k - MATRIX.k) + (1.0 - v) / (MATRIX.k + MATRIX.m))
    np.testing.assert_allclose(composite.k, exact, rtol=1e-12)


def test_axial_shear_modulus_is_hashins_composite_cylinder():
    v = np.linspace(0.0, 1.0, 11)
    composite = unidirectional_composite(FIBRE, MATRIX, v)
    pm, pf = MATRIX.p, FIBRE.p
    exact = pm * (pm * (1 - v) + pf * (1 + v)) / (pm * (1 + v) + pf * (1 - v))
    np.testing.assert_allclose(composite.p, exact, rtol=1e-12)


def test_axial_modulus_and_poisson_follow_the_rule_of_mixtures():
    v = np.linspace(0.0, 1.0, 11)
    composite = unidirectional_composite(FIBRE, MATRIX, v)
    np.testing.assert_allclose(composite.axial_young, v * FIBRE.axial_young + (1 - v) * MATRIX.axial_young,
                               rtol=1e-12)
    np.testing.assert_allclose(composite.axial_poisson,
                               v * FIBRE.axial_poisson + (1 - v) * MATRIX.axial_poisson, rtol=1e-12)


def test_transverse_shear_is_hashins_lower_bound_and_lies_between_reuss_and_voigt():
    """m with ζ = (k_m/m_m)/(k_m/m_m + 2) is Hashin's (1965) lower bound for stiffer fibres:
    ``m = m_m + v_f / (1/(m_f − m_m) + (k_m + 2 m_m) v_m / (2 m_m (k_m + m_m)))``."""
    v = np.linspace(0.0, 1.0, 21)
    m = unidirectional_composite(FIBRE, MATRIX, v).m
    km, mm = MATRIX.k, MATRIX.m
    hashin = mm + v / (1.0 / (FIBRE.m - mm) + (km + 2 * mm) * (1 - v) / (2 * mm * (km + mm)))
    np.testing.assert_allclose(m, hashin, rtol=1e-12)
    reuss = 1.0 / (v / FIBRE.m + (1 - v) / MATRIX.m)
    voigt = v * FIBRE.m + (1 - v) * MATRIX.m
    assert np.all(m >= reuss * (1 - 1e-12)) and np.all(m <= voigt * (1 + 1e-12))
    assert np.all(np.diff(m) > 0)


def test_two_steps_with_lignin_free_layer_is_the_aggregate():
    phases = constituent_moduli(0.12, 1.0)
    aggregate = unidirectional_composite(phases["cellulose"], phases["hemicellulose"], 0.6)
    two_step = two_step_composite(phases["cellulose"], phases["hemicellulose"], phases["lignin"], (0.6, 0.4, 0.0))
    assert as_tuple(two_step) == pytest.approx(as_tuple(aggregate), rel=1e-14)
    with pytest.raises(InputError, match="add up to 1"):
        two_step_composite(phases["cellulose"], phases["hemicellulose"], phases["lignin"], (0.5, 0.4, 0.2))
    with pytest.raises(InputError, match="volume fraction"):
        unidirectional_composite(FIBRE, MATRIX, 1.2)
