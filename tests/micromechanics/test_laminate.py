"""3-D laminate theory (Chou, Carleone & Hsu 1972) for plies stacked along axis 3.

Reference for isotropic plies: Backus (1962), J. Geophys. Res. 67, 4427 — the exact long-wave
stiffness of finely layered isotropic media, derived here from σ33, σ23, σ13 and ε11, ε22, γ12
being uniform across the layers. With M = λ + 2μ and ⟨·⟩ the thickness average:

    C33 = ⟨1/M⟩⁻¹,                 C13 = C23 = ⟨λ/M⟩ ⟨1/M⟩⁻¹,
    C11 = C22 = ⟨4μ(λ+μ)/M⟩ + ⟨λ/M⟩² ⟨1/M⟩⁻¹,
    C12 = ⟨2μλ/M⟩ + ⟨λ/M⟩² ⟨1/M⟩⁻¹,
    C44 = C55 = ⟨1/μ⟩⁻¹,            C66 = ⟨μ⟩.
"""
from __future__ import annotations

import numpy as np
import pytest

from dolfdens.errors import InputError
from dolfdens.micromechanics import laminate_stiffness, rotate_stiffness, rotation_matrix, voigt_to_mandel
from dolfdens.micromechanics.constituents import HillModuli
from dolfdens.micromechanics.tensors import isotropic_stiffness

#: A transversely isotropic ply (fibre along 1), MPa: the S2 of docs/theory.md §2 at 12 % moisture, rounded.
PLY = HillModuli(n=68e3, l=4.4e3, k=6.5e3, m=2.3e3, p=2.5e3).stiffness()


def lame_to_stiffness(lam: float, mu: float) -> np.ndarray:
    return isotropic_stiffness(lam + 2.0 * mu / 3.0, mu)


def test_identical_plies_give_the_ply():
    rotated = rotate_stiffness(PLY, rotation_matrix(2, np.deg2rad(15.0)))
    result = laminate_stiffness(np.stack([rotated] * 3), [0.2, 1.0, 0.05])
    np.testing.assert_allclose(result, rotated, atol=1e-10 * np.abs(PLY).max())


def test_isotropic_plies_agree_with_backus():
    lam = np.array([2000.0, 6000.0, 500.0])
    mu = np.array([1000.0, 4000.0, 300.0])
    t = np.array([0.3, 1.2, 0.5])
    w = t / t.sum()
    avg = lambda x: np.sum(w * x)  # noqa: E731 - thickness average
    M = lam + 2 * mu
    inv_M = 1.0 / avg(1.0 / M)
    expected = np.zeros((6, 6))
    expected[2, 2] = inv_M
    expected[0, 2] = expected[2, 0] = expected[1, 2] = expected[2, 1] = avg(lam / M) * inv_M
    expected[0, 0] = expected[1, 1] = avg(4 * mu * (lam + mu) / M) + avg(lam / M) ** 2 * inv_M
    expected[0, 1] = expected[1, 0] = avg(2 * mu * lam / M) + avg(lam / M) ** 2 * inv_M
    expected[3, 3] = expected[4, 4] = 1.0 / avg(1.0 / mu)
    expected[5, 5] = avg(mu)
    plies = np.stack([lame_to_stiffness(a, b) for a, b in zip(lam, mu)])
    np.testing.assert_allclose(laminate_stiffness(plies, t), expected, atol=1e-10 * expected.max())


@pytest.mark.parametrize("theta_deg", [15.0, 45.0, 60.0, 75.0])
def test_balanced_angle_plies_are_orthotropic(theta_deg):
    plus = rotate_stiffness(PLY, rotation_matrix(2, np.deg2rad(theta_deg)))
    minus = rotate_stiffness(PLY, rotation_matrix(2, -np.deg2rad(theta_deg)))
    assert abs(plus[0, 5]) > 0.01 * PLY[0, 0]  # each ply alone couples ε11 and γ12 ...
    result = laminate_stiffness(np.stack([plus, minus]), [0.125, 0.125])
    # ... the ±θ pair does not: C16, C26, C36, C45 (Voigt 11,22,33,23,13,12) vanish
    for index in ((0, 5), (1, 5), (2, 5), (3, 4)):
        assert abs(result[index]) <= 1e-12 * np.abs(PLY).max(), index
    # and the zeros that rotation about the stacking axis keeps (C14, C15, ...) stay zero
    assert np.abs(result[:3, 3:5]).max() <= 1e-12 * np.abs(PLY).max()


def test_laminate_is_symmetric_and_lies_between_reuss_and_voigt():
    """Energy bounds (Hill 1952): C_Reuss ≤ C_laminate ≤ C_Voigt in the Loewner order."""
    angles = np.deg2rad([60.0, -60.0, 15.0, 75.0])
    plies = rotate_stiffness(np.broadcast_to(PLY, (4, 6, 6)), rotation_matrix(2, angles))
    t = np.array([0.125, 0.125, 1.4, 0.035])
    w = (t / t.sum())[:, None, None]
    result = laminate_stiffness(plies, t)
    scale = np.abs(result).max()
    np.testing.assert_allclose(result, result.T, atol=1e-12 * scale)
    voigt = np.sum(w * plies, axis=0)
    reuss = np.linalg.inv(np.sum(w * np.linalg.inv(plies), axis=0))
    assert np.linalg.eigvalsh(voigt_to_mandel(voigt - result)).min() >= -1e-9 * scale
    assert np.linalg.eigvalsh(voigt_to_mandel(result - reuss)).min() >= -1e-9 * scale
    assert np.linalg.eigvalsh(voigt_to_mandel(result)).min() > 0


def test_vectorised_over_thicknesses():
    angles = np.deg2rad([60.0, -60.0, 15.0])
    plies = rotate_stiffness(np.broadcast_to(PLY, (3, 6, 6)), rotation_matrix(2, angles))
    t = np.array([[0.1, 0.1, 1.0], [0.1, 0.1, 4.0], [0.2, 0.2, 2.0]])
    many = laminate_stiffness(plies, t)
    assert many.shape == (3, 6, 6)
    for row, result in zip(t, many):
        np.testing.assert_allclose(result, laminate_stiffness(plies, row), rtol=1e-13)
    np.testing.assert_allclose(many[0], many[2], rtol=1e-12)  # only ratios matter
    with pytest.raises(InputError, match="one thickness per ply"):
        laminate_stiffness(plies, [1.0, 2.0])
    with pytest.raises(InputError, match="thicknesses must be ≥ 0"):
        laminate_stiffness(plies, [1.0, -2.0, 1.0])
