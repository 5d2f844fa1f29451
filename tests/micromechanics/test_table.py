"""Plane-strain reduction, rotation into tissue axes and the per-tracheid material table (docs/theory.md §2)."""
from __future__ import annotations

import time

import numpy as np
import pytest

from dolfdens.errors import InputError
from dolfdens.micromechanics import (cml_plane_strain_stiffness, equivalent_single_layer,
                                     plane_strain_stiffness_table, rotate_plane_strain)

#: An anisotropic plane-strain stiffness with couplings (MPa), SPD.
C_WALL = np.array([[13600.0, 4100.0, 900.0], [4100.0, 8500.0, -600.0], [900.0, -600.0, 2200.0]])


def engineering_strain(tensor: np.ndarray) -> np.ndarray:
    return np.stack([tensor[..., 0, 0], tensor[..., 1, 1], 2.0 * tensor[..., 0, 1]], -1)


def test_zero_angle_is_the_identity_and_quarter_turn_swaps():
    np.testing.assert_allclose(rotate_plane_strain(C_WALL, 0.0), C_WALL, rtol=0, atol=1e-12)
    q = rotate_plane_strain(C_WALL, np.pi / 2)
    assert q[0, 0] == pytest.approx(C_WALL[1, 1]) and q[1, 1] == pytest.approx(C_WALL[0, 0])
    assert q[0, 1] == pytest.approx(C_WALL[0, 1]) and q[2, 2] == pytest.approx(C_WALL[2, 2])
    # tangent along y: C16 and C26 trade places and change sign
    assert q[0, 2] == pytest.approx(-C_WALL[1, 2]) and q[1, 2] == pytest.approx(-C_WALL[0, 2])
    np.testing.assert_allclose(rotate_plane_strain(C_WALL, np.pi), C_WALL, atol=1e-9)


def test_strain_energy_is_invariant_when_the_strain_turns_with_the_material():
    """½ ε_xᵀ C_x ε_x = ½ ε_mᵀ C_m ε_m with ε_x = R ε_m Rᵀ (strain rotated as a 2nd-order tensor)."""
    rng = np.random.default_rng(7)
    theta = rng.uniform(-np.pi, np.pi, 200)
    eps_m = rng.normal(size=(200, 2, 2))
    eps_m = eps_m + np.swapaxes(eps_m, 1, 2)
    c, s = np.cos(theta), np.sin(theta)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    eps_x = R @ eps_m @ np.swapaxes(R, 1, 2)
    C_x = rotate_plane_strain(C_WALL, theta)
    e_m, e_x = engineering_strain(eps_m), engineering_strain(eps_x)
    energy_x = np.einsum("ni,nij,nj->n", e_x, C_x, e_x)
    energy_m = np.einsum("ni,ij,nj->n", e_m, C_WALL, e_m)
    np.testing.assert_allclose(energy_x, energy_m, rtol=1e-12)
    np.testing.assert_allclose(C_x, np.swapaxes(C_x, 1, 2), atol=1e-12 * C_WALL.max())


def test_rotation_is_vectorised_over_stiffnesses_and_angles():
    rng = np.random.default_rng(8)
    stack = C_WALL * rng.uniform(0.5, 1.5, size=(50, 1, 1))
    theta = rng.uniform(0, np.pi, 50)
    together = rotate_plane_strain(stack, theta)
    one_by_one = np.stack([rotate_plane_strain(C, a) for C, a in zip(stack, theta)])
    np.testing.assert_allclose(together, one_by_one, rtol=1e-14)
    assert rotate_plane_strain(C_WALL, theta).shape == (50, 3, 3)


def test_table_is_the_plane_strain_block_of_the_esl():
    t = np.array([2.0, 5.0, 2.0, 1.0])
    table = plane_strain_stiffness_table(t, 0.12, 0.6)
    assert table.shape == (4, 3, 3)
    for thickness, C in zip(t, table):
        esl = equivalent_single_layer(thickness, 0.12, 0.6)
        np.testing.assert_array_equal(C, esl[np.ix_([1, 2, 3], [1, 2, 3])])
    # plies rotated about the wall normal leave no tangent/normal–shear coupling
    assert np.abs(table[:, :2, 2]).max() <= 1e-12 * np.abs(table).max()
    np.testing.assert_array_equal(table[0], table[2])


def test_cml_plane_strain_is_isotropic():
    C = cml_plane_strain_stiffness(0.12, 1.0)
    assert C[0, 0] == pytest.approx(C[1, 1], rel=1e-14)
    assert C[2, 2] == pytest.approx((C[0, 0] - C[0, 1]) / 2, rel=1e-12)
    np.testing.assert_allclose(rotate_plane_strain(C, 0.7), C, atol=1e-9 * C.max())


def test_table_refuses_bad_input_by_name():
    with pytest.raises(InputError, match=r"wall thickness 0.3 µm is too thin \(1 of 3 walls\)"):
        plane_strain_stiffness_table([2.0, 0.3, 4.0], 0.12, 1.0)
    with pytest.raises(InputError, match="35 %"):
        plane_strain_stiffness_table([2.0], 0.35, 1.0)
    with pytest.raises(InputError, match="red"):
        plane_strain_stiffness_table([2.0], 0.12, 0.0)
    with pytest.raises(InputError, match="1-D"):
        plane_strain_stiffness_table([[2.0]], 0.12, 1.0)


def test_five_thousand_tracheids_take_well_under_half_a_second():
    t = np.random.default_rng(9).uniform(1.0, 8.0, 5000)
    plane_strain_stiffness_table(t[:10], 0.12, 1.0)  # warm-up (imports, caches of numpy)
    start = time.perf_counter()
    table = plane_strain_stiffness_table(t, 0.12, 1.0)
    elapsed = time.perf_counter() - start
    assert table.shape == (5000, 3, 3)
    assert elapsed < 0.5, f"{elapsed:.3f} s for 5000 tracheids"
    # spot-check against the one-wall path
    np.testing.assert_allclose(table[123], equivalent_single_layer(t[123], 0.12, 1.0)[1:4, 1:4], rtol=1e-13)
