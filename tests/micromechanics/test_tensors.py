"""Voigt/Mandel conversions, rotations of stiffness tensors and the isotropic orientation average.

References: the transformed stiffness of an orthotropic lamina (Jones, *Mechanics of Composite
Materials*, 2nd ed., eq. 2.84), the invariance of the Mandel eigenvalues under rotation, and Hill's
(1952) closed form of the Voigt average in Voigt-notation entries.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dolfdens.errors import InputError
from dolfdens.micromechanics import tensors

#: An orthotropic stiffness with all nine constants distinct (MPa), so swaps are visible.
ORTHOTROPIC = tensors.stiffness_from_vector([100.0, 40.0, 20.0, 7.0, 5.0, 3.0, 11.0, 9.0, 6.0])


def random_spd_stiffness(rng: np.random.Generator) -> np.ndarray:
    """A fully anisotropic SPD Voigt stiffness (21 independent constants), built in Mandel form."""
    A = rng.normal(size=(6, 6))
    return tensors.mandel_to_voigt(A @ A.T + 6.0 * np.eye(6))


def test_voigt_tensor_round_trip_and_minor_symmetries():
    C = random_spd_stiffness(np.random.default_rng(1))
    T = tensors.voigt_to_tensor(C)
    np.testing.assert_array_equal(tensors.tensor_to_voigt(T), C)
    np.testing.assert_array_equal(T, np.swapaxes(T, 0, 1))        # C_ijkl = C_jikl
    np.testing.assert_array_equal(T, np.swapaxes(T, 2, 3))        # C_ijkl = C_ijlk
    np.testing.assert_array_equal(T, np.transpose(T, (2, 3, 0, 1)))  # major symmetry
    # engineering shear: C[3, 3] is C_2323 and C[0, 5] is C_1112, with no factor
    assert T[1, 2, 1, 2] == C[3, 3] and T[0, 0, 0, 1] == C[0, 5]


def test_mandel_form_gives_the_energy_of_the_tensor():
    """ε:C:ε from the full tensor equals the Mandel quadratic form with √2-scaled shears."""
    rng = np.random.default_rng(2)
    C = random_spd_stiffness(rng)
    eps = rng.normal(size=(3, 3))
    eps = eps + eps.T
    energy_tensor = np.einsum("ij,ijkl,kl", eps, tensors.voigt_to_tensor(C), eps)
    s2 = np.sqrt(2.0)
    eps_mandel = np.array([eps[0, 0], eps[1, 1], eps[2, 2], s2 * eps[1, 2], s2 * eps[0, 2], s2 * eps[0, 1]])
    energy_mandel = eps_mandel @ tensors.voigt_to_mandel(C) @ eps_mandel
    assert energy_mandel == pytest.approx(energy_tensor, rel=1e-12)
    np.testing.assert_allclose(tensors.mandel_to_voigt(tensors.voigt_to_mandel(C)), C, rtol=1e-14)


@pytest.mark.parametrize("axis, swaps", [
    # 90° about z: 1 ↔ 2, so C11↔C22, C13↔C23, C44↔C55
    # (Voigt 0-based: (0,0)↔(1,1), (0,2)↔(1,2), (3,3)↔(4,4))
    (2, [((0, 0), (1, 1)), ((0, 2), (1, 2)), ((3, 3), (4, 4))]),
    # about x: 2 ↔ 3
    (0, [((1, 1), (2, 2)), ((0, 1), (0, 2)), ((4, 4), (5, 5))]),
    # about y: 1 ↔ 3
    (1, [((0, 0), (2, 2)), ((0, 1), (1, 2)), ((3, 3), (5, 5))]),
])
def test_quarter_turn_swaps_the_right_components(axis, swaps):
    rotated = tensors.rotate_stiffness(ORTHOTROPIC, tensors.rotation_matrix(axis, np.pi / 2))
    moved = set()
    for a, b in swaps:
        assert rotated[a] == pytest.approx(ORTHOTROPIC[b], abs=1e-12)
        assert rotated[b] == pytest.approx(ORTHOTROPIC[a], abs=1e-12)
        moved |= {a, b, a[::-1], b[::-1]}
    for index in np.ndindex(6, 6):
        if index not in moved:
            assert rotated[index] == pytest.approx(ORTHOTROPIC[index], abs=1e-12), index


def test_rotation_about_z_matches_the_classical_lamina_transformation():
    """Jones eq. 2.84: fibres at +θ from x give C̄11, C̄22, C̄12, C̄66, C̄16, C̄26 in closed form."""
    C11, C22, C12, C66 = ORTHOTROPIC[0, 0], ORTHOTROPIC[1, 1], ORTHOTROPIC[0, 1], ORTHOTROPIC[5, 5]
    for theta in np.deg2rad([0.0, 15.0, 37.0, 60.0, -60.0, 90.0, 130.0]):
        c, s = np.cos(theta), np.sin(theta)
        expected = {
            (0, 0): C11 * c**4 + 2 * (C12 + 2 * C66) * s**2 * c**2 + C22 * s**4,
            (1, 1): C11 * s**4 + 2 * (C12 + 2 * C66) * s**2 * c**2 + C22 * c**4,
            (0, 1): (C11 + C22 - 4 * C66) * s**2 * c**2 + C12 * (s**4 + c**4),
            (5, 5): (C11 + C22 - 2 * C12 - 2 * C66) * s**2 * c**2 + C66 * (s**4 + c**4),
            (0, 5): (C11 - C12 - 2 * C66) * s * c**3 + (C12 - C22 + 2 * C66) * s**3 * c,
            (1, 5): (C11 - C12 - 2 * C66) * s**3 * c + (C12 - C22 + 2 * C66) * s * c**3,
        }
        rotated = tensors.rotate_stiffness(ORTHOTROPIC, tensors.rotation_matrix(2, theta))
        for index, value in expected.items():
            assert rotated[index] == pytest.approx(value, abs=1e-10), (np.rad2deg(theta), index)


def test_rotation_there_and_back_is_the_identity_and_keeps_symmetry_and_eigenvalues():
    rng = np.random.default_rng(3)
    C = random_spd_stiffness(rng)
    for _ in range(5):
        axis, angle = rng.normal(size=3), rng.uniform(-np.pi, np.pi)
        R = tensors.rotation_matrix(axis, angle)
        rotated = tensors.rotate_stiffness(C, R)
        np.testing.assert_allclose(rotated, rotated.T, atol=1e-12 * np.abs(C).max())
        # a rotation is orthogonal on Mandel vectors: the tensor's eigenvalues do not change
        np.testing.assert_allclose(np.linalg.eigvalsh(tensors.voigt_to_mandel(rotated)),
                                   np.linalg.eigvalsh(tensors.voigt_to_mandel(C)), rtol=1e-12)
        back = tensors.rotate_stiffness(rotated, tensors.rotation_matrix(axis, -angle))
        np.testing.assert_allclose(back, C, atol=1e-12 * np.abs(C).max())


def test_rotation_matrix_is_right_handed():
    R = tensors.rotation_matrix(2, np.pi / 2)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(tensors.rotation_matrix([0, 0, 3.0], 0.3), tensors.rotation_matrix(2, 0.3))
    np.testing.assert_allclose(tensors.rotation_matrix_2d(0.3), tensors.rotation_matrix(2, 0.3)[:2, :2])
    with pytest.raises(InputError):
        tensors.rotate_stiffness(ORTHOTROPIC, 2.0 * np.eye(3))


def test_isotropic_average_of_isotropic_is_itself():
    C = tensors.isotropic_stiffness(5000.0, 2000.0)
    np.testing.assert_allclose(tensors.isotropic_average(C), C, rtol=1e-14)
    K, G = tensors.isotropic_voigt_moduli(C)
    assert (K, G) == (pytest.approx(5000.0, rel=1e-14), pytest.approx(2000.0, rel=1e-14))


def test_voigt_average_matches_hills_formula_and_a_monte_carlo_average():
    C = random_spd_stiffness(np.random.default_rng(4))
    K, G = tensors.isotropic_voigt_moduli(C)
    d, off, shear = np.trace(C[:3, :3]), C[0, 1] + C[0, 2] + C[1, 2], np.trace(C[3:, 3:])
    # Hill (1952) with engineering-shear Voigt entries
    assert K == pytest.approx((d + 2 * off) / 9.0, rel=1e-13)
    assert G == pytest.approx((d - off + 3 * shear) / 15.0, rel=1e-13)
    # mean over 20000 uniformly random orientations; Monte Carlo error ~ 1/√N of the anisotropy
    # normalised Gaussian quaternions are uniform on SO(3) (Shoemake 1992)
    R = Rotation.from_quat(np.random.default_rng(5).normal(size=(20000, 4))).as_matrix()
    mean = tensors.rotate_stiffness(np.broadcast_to(C, (len(R), 6, 6)), R).mean(axis=0)
    np.testing.assert_allclose(mean, tensors.isotropic_average(C), atol=0.02 * np.abs(C).max())


def test_spd_check_refuses_indefinite_and_asymmetric():
    assert tensors.is_symmetric_positive_definite(ORTHOTROPIC)
    bad = ORTHOTROPIC.copy()
    bad[0, 1] = bad[1, 0] = 1000.0
    assert not tensors.is_symmetric_positive_definite(bad)
    skew = ORTHOTROPIC.copy()
    skew[0, 1] += 1.0
    assert not tensors.is_symmetric_positive_definite(skew)
    with pytest.raises(InputError, match="9 entries"):
        tensors.stiffness_from_vector([1.0, 2.0])
