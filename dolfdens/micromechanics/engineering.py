"""Engineering constants (E, G, ν) from stiffness matrices, through the compliance (docs/theory.md §2).

Voigt order 11, 22, 33, 23, 13, 12 with engineering shear (see :mod:`.tensors`), so with
``S = C⁻¹``: ``E_i = 1/S_ii``, ``G_23 = 1/S_44``, ``G_13 = 1/S_55``, ``G_12 = 1/S_66`` and
``ν_ij = −S_ij E_i`` (the contraction along j under a stress along i). For a stiffness that is not
orthotropic in the axes given (a laminate with an unbalanced S2) these are the *apparent*
constants: what a uniaxial or pure-shear stress test along those axes would measure.
"""
from __future__ import annotations

import numpy as np

from dolfdens.errors import InputError
from dolfdens.micromechanics.tensors import compliance

_SHEAR_INDEX = {"G23": 3, "G13": 4, "G12": 5}


def engineering_constants_orthotropic(C: np.ndarray) -> dict[str, float]:
    """Apparent orthotropic constants of a 6 × 6 stiffness in its own axes, from its compliance.

    Parameters
    ----------
    C
        ``(6, 6)`` symmetric positive definite stiffness, Voigt order 11, 22, 33, 23, 13, 12 (MPa,
        or any unit: moduli come out in it).

    Returns
    -------
    dict
        ``E1, E2, E3, G23, G13, G12`` (unit of C) and ``nu12, nu13, nu23, nu21, nu31, nu32``
        (ν_ij = −S_ij E_i: strain along j over strain along i under a stress along i).
    """
    C = np.asarray(C, dtype=float)
    if C.shape != (6, 6):
        raise InputError(f"expected one 6x6 stiffness, got shape {C.shape}")
    S = compliance(C)
    out = {f"E{i + 1}": 1.0 / S[i, i] for i in range(3)}
    out.update({name: 1.0 / S[a, a] for name, a in _SHEAR_INDEX.items()})
    for i, j in ((0, 1), (0, 2), (1, 2), (1, 0), (2, 0), (2, 1)):
        out[f"nu{i + 1}{j + 1}"] = -S[i, j] / S[i, i]
    return {key: float(value) for key, value in out.items()}


def engineering_constants_transversely_isotropic(C: np.ndarray, rtol: float = 1e-8) -> dict[str, float]:
    """E_∥, E_⊥, G_∥, G_⊥, ν_∥, ν_⊥ of a stiffness transversely isotropic about axis 1 (the fibre).

    Parameters
    ----------
    C
        ``(6, 6)`` stiffness in its material axes (1 = fibre), Voigt order 11, 22, 33, 23, 13, 12
        (MPa, or any unit: moduli come out in it).
    rtol
        Tolerance, relative to the largest entry, of the check that C is transversely isotropic.

    Returns
    -------
    dict
        ``E_par = E1``, ``E_perp = E2``, ``G_par = G12``, ``G_perp = G23``, ``nu_par = ν12`` and
        ``nu_perp = ν23`` (from the compliance; G_⊥ = E_⊥ / (2(1 + ν_⊥)) holds).

    Raises
    ------
    InputError
        When C is not transversely isotropic about axis 1 (naming the broken relation).
    """
    C = np.asarray(C, dtype=float)
    if C.shape != (6, 6):
        raise InputError(f"expected one 6x6 stiffness, got shape {C.shape}")
    tol = rtol * np.max(np.abs(C))
    relations = {
        "C22 = C33": C[1, 1] - C[2, 2], "C12 = C13": C[0, 1] - C[0, 2], "C55 = C66": C[4, 4] - C[5, 5],
        "C44 = (C22 − C23)/2": C[3, 3] - (C[1, 1] - C[1, 2]) / 2.0,
    }
    for label, gap in relations.items():
        if abs(gap) > tol:
            raise InputError(f"stiffness is not transversely isotropic about axis 1: {label} fails by {gap:g}")
    coupled = np.abs(C[:3, 3:]).max(initial=0.0), np.abs(C[3:, 3:] - np.diag(np.diag(C[3:, 3:]))).max()
    if max(coupled) > tol:
        raise InputError("stiffness is not transversely isotropic about axis 1: it couples normal and shear "
                         "terms or shears between themselves")
    constants = engineering_constants_orthotropic(C)
    return {"E_par": constants["E1"], "E_perp": constants["E2"], "G_par": constants["G12"],
            "G_perp": constants["G23"], "nu_par": constants["nu12"], "nu_perp": constants["nu23"]}


def isotropic_engineering_constants(bulk, shear) -> dict[str, float]:
    """Young's modulus and Poisson's ratio from bulk and shear moduli: E = 9KG/(3K + G), ν = (3K − 2G)/(6K + 2G)."""
    bulk, shear = float(bulk), float(shear)
    return {"E": 9.0 * bulk * shear / (3.0 * bulk + shear),
            "nu": (3.0 * bulk - 2.0 * shear) / (2.0 * (3.0 * bulk + shear))}
