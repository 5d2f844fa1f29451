"""Plane-strain stiffness of the wall in the transverse section, and its rotation into tissue axes (docs/theory.md §2).

The section is the (tangent, normal) plane of the cell-wall axes with L out of plane. Plane strain
means ε_LL = γ_Lt = γ_Ln = 0, so the in-plane stresses are given by the (2, 3, 4) block of C^S
(Voigt 22, 33, 23 in cell-wall axes) — a sub-matrix, not a condensation. It is stored in the 2-D
Voigt order [11, 22, 12] (engineering shear) of the wall axes 1 = tangent, 2 = normal:

    [[C_tt, C_tn, C_t,s],          C_tt = C^S_22, C_nn = C^S_33, C_tn = C^S_23,
     [C_tn, C_nn, C_n,s],          C_shear = C^S_44, C_t,s = C^S_24, C_n,s = C^S_34
     [C_t,s, C_n,s, C_shear]]      (the last two vanish for plies rotated about the normal).

Units: MPa; angles in radians.
"""
from __future__ import annotations

import numpy as np

from dolfdens.errors import InputError
from dolfdens.micromechanics.tensors import rotate_tensor, rotation_matrix_2d, tensor_to_voigt, voigt_to_tensor

#: Voigt indices (3-D, cell-wall axes) of the plane-strain block: ε_tt, ε_nn, γ_tn.
PLANE_STRAIN_INDICES = np.array([1, 2, 3])


def plane_strain_block(C: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` plane-strain stiffness in wall axes (1 = tangent, 2 = normal) from C^S ``(..., 6, 6)``.

    Parameters
    ----------
    C
        Stiffness in cell-wall axes (1 = L, 2 = tangent, 3 = normal), Voigt 11, 22, 33, 23, 13, 12,
        MPa.

    Returns
    -------
    numpy.ndarray
        2-D Voigt order [11, 22, 12] with engineering shear, MPa.
    """
    C = np.asarray(C, dtype=float)
    if C.shape[-2:] != (6, 6):
        raise InputError(f"expected 6x6 stiffnesses, got shape {C.shape}")
    i = PLANE_STRAIN_INDICES
    return C[..., i[:, None], i]


def rotate_plane_strain(C: np.ndarray, angle_rad) -> np.ndarray:
    """The plane-strain stiffness of a wall, expressed in tissue axes (x = T, y = R).

    Parameters
    ----------
    C
        ``(..., 3, 3)`` stiffness in wall axes (1 = tangent, 2 = normal), 2-D Voigt order
        [11, 22, 12], engineering shear, MPa.
    angle_rad
        ``(...)`` angle θ (radians, counter-clockwise) from the x axis (T) to the wall tangent:
        tangent t = (cos θ, sin θ), normal n = (−sin θ, cos θ). Broadcasts against ``C``'s batch
        shape, so one C and one angle per element works.

    Returns
    -------
    numpy.ndarray
        ``(..., 3, 3)`` in tissue axes, [[C11, C12, C16], [C12, C22, C26], [C16, C26, C66]], MPa.
        θ = 0 is the identity; θ = 90° gives C11 ↔ C22, C16 → −C26, C26 → −C16. Computed on the
        full 2-D tensor (``C'_ijkl = R_ip R_jq R_kr R_ls C_pqrs``), so the strain energy of a strain
        field rotated with the material is unchanged.
    """
    C = np.asarray(C, dtype=float)
    if C.shape[-2:] != (3, 3):
        raise InputError(f"expected plane-strain stiffnesses of shape (..., 3, 3), got {C.shape}")
    R = rotation_matrix_2d(angle_rad)
    return tensor_to_voigt(rotate_tensor(voigt_to_tensor(C), R))
