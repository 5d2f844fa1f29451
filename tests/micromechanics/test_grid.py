"""docs/theory.md §2's two global properties over the whole grid of states a study uses.

ω ∈ {0, 6, 12, 18, 24, 30} %, red ∈ {0.2, 0.4, 0.6, 0.8, 1} and walls from 1 to 8 µm:
every stiffness produced is symmetric positive definite, and none stiffens when ω rises or red
falls — checked on the engineering moduli (layers: E_∥, E_⊥, G_∥, G_⊥; C^S: apparent E_i, G_ij),
on the plane-strain diagonal (C11, C22, C66), and, stronger, in the Loewner order
(C(wetter) ≤ C(drier) as quadratic forms) for C^S, the plane-strain block and the CML.
"""
from __future__ import annotations

import numpy as np
import pytest

from dolfdens.micromechanics import (CellWallParameters, cml_stiffness, engineering_constants_orthotropic,
                                     equivalent_single_layer, is_symmetric_positive_definite,
                                     layer_engineering_constants, layer_stiffness, plane_strain_block,
                                     voigt_to_mandel)

OMEGA = np.array([0.0, 0.06, 0.12, 0.18, 0.24, 0.30])
RED = np.array([0.2, 0.4, 0.6, 0.8, 1.0])
WALLS_UM = np.linspace(1.0, 8.0, 15)
LAYER_MODULI = ("E_par", "E_perp", "G_par", "G_perp")
ESL_MODULI = ("E1", "E2", "E3", "G23", "G13", "G12")
#: Relative slack for "does not rise": rounding only.
RTOL = 1e-12


def grid(params: CellWallParameters):
    """Everything computed over (ω, red): layer moduli, CML, C^S and plane-strain blocks per wall."""
    layers = [layer.name for layer in params.layers]
    out = {"layer": np.empty((len(OMEGA), len(RED), len(layers), len(LAYER_MODULI))),
           "esl_moduli": np.empty((len(OMEGA), len(RED), len(WALLS_UM), len(ESL_MODULI))),
           "esl": np.empty((len(OMEGA), len(RED), len(WALLS_UM), 6, 6)),
           "cml": np.empty((len(OMEGA), len(RED), 6, 6)),
           "layer_C": np.empty((len(OMEGA), len(RED), len(layers), 6, 6))}
    for i, omega in enumerate(OMEGA):
        for j, red in enumerate(RED):
            for k, name in enumerate(layers):
                c = layer_engineering_constants(name, omega, red, params)
                out["layer"][i, j, k] = [c[key] for key in LAYER_MODULI]
                out["layer_C"][i, j, k] = layer_stiffness(name, omega, red, params)
            esl = equivalent_single_layer(WALLS_UM, omega, red, params)
            out["esl"][i, j] = esl
            for w, C in enumerate(esl):
                c = engineering_constants_orthotropic(C)
                out["esl_moduli"][i, j, w] = [c[key] for key in ESL_MODULI]
            out["cml"][i, j] = cml_stiffness(omega, red, params)
    out["plane"] = plane_strain_block(out["esl"])
    return out


@pytest.fixture(scope="module", params=["sites", "literal"])
def results(request):
    return grid(CellWallParameters(moisture_model=request.param))


def test_every_stiffness_is_symmetric_positive_definite(results):
    for key in ("layer_C", "esl", "cml", "plane"):
        C = results[key]
        assert is_symmetric_positive_definite(C.reshape((-1,) + C.shape[-2:])), key


def assert_not_rising_with_moisture_nor_falling_red(values: np.ndarray, label: str):
    """values[ω, red, ...]: non-increasing along ω (axis 0) and non-decreasing along red (axis 1)."""
    scale = np.abs(values).max(axis=(0, 1), keepdims=True)
    wetter = np.diff(values, axis=0)
    assert np.all(wetter <= RTOL * scale), f"{label} rises with moisture by up to {wetter.max():g}"
    more_lignin = np.diff(values, axis=1)
    assert np.all(more_lignin >= -RTOL * scale), f"{label} rises when red falls by up to {-more_lignin.min():g}"


def test_moduli_never_rise_with_moisture_or_delignification(results):
    assert_not_rising_with_moisture_nor_falling_red(results["layer"], "a layer modulus")
    assert_not_rising_with_moisture_nor_falling_red(results["esl_moduli"], "an apparent modulus of C^S")
    diagonal = results["plane"][..., [0, 1, 2], [0, 1, 2]]
    assert_not_rising_with_moisture_nor_falling_red(diagonal, "a plane-strain diagonal entry")
    # and the effect is real: across the wall (normal and shear; the tangent keeps the S1's cellulose)
    # a saturated, delignified wall has less than half the stiffness of a dry intact one
    assert np.all(diagonal[-1, 0, :, 1:] < 0.5 * diagonal[0, -1, :, 1:])


def assert_loewner_decreasing(C: np.ndarray, axis: int, label: str):
    """C[...] ⪰ C[next along axis] as quadratic forms (Mandel eigenvalues of the difference ≥ 0)."""
    C = np.moveaxis(C, axis, 0)
    difference = voigt_to_mandel(C[:-1] - C[1:])
    smallest = np.linalg.eigvalsh(difference)[..., 0]
    assert np.all(smallest >= -RTOL * np.abs(C).max()), f"{label}: min eigenvalue {smallest.min():g}"


def test_stiffness_decreases_as_a_quadratic_form(results):
    for key in ("esl", "plane", "cml", "layer_C"):
        assert_loewner_decreasing(results[key], 0, f"{key} with rising moisture")
        assert_loewner_decreasing(results[key][:, ::-1], 1, f"{key} with falling red")
