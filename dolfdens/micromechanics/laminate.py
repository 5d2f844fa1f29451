"""3-D laminate theory: the equivalent single layer of plies stacked along axis 3 (docs/theory.md §2).

Chou, Carleone & Hsu (1972), J. Composite Materials 6, 80–93: in a stack of perfectly bonded
plies normal to x3, the in-plane strains ``ε_A = (ε11, ε22, γ12)`` are the same in every ply
(compatibility) and so are the out-of-plane stresses ``σ_B = (σ33, σ23, σ13)`` (equilibrium); the
other halves, ``σ_A`` and ``ε_B``, are thickness averages. Written in these mixed variables each
ply's law is linear,

    [σ_A]   [ C_AA − C_AB C_BB⁻¹ C_BA    C_AB C_BB⁻¹ ] [ε_A]
    [ε_B] = [ −C_BB⁻¹ C_BA               C_BB⁻¹      ] [σ_B],

so the laminate's mixed matrix is the thickness-weighted mean of the plies', and the effective
stiffness follows by undoing the partial inversion. For isotropic plies this is Backus' (1962)
long-wave average of a layered medium.
"""
from __future__ import annotations

import numpy as np

from dolfdens.errors import InputError

#: Voigt indices (order 11, 22, 33, 23, 13, 12) of the in-plane strains, equal in every ply.
IN_PLANE = np.array([0, 1, 5])
#: Voigt indices of the out-of-plane stresses, equal in every ply (plies stacked along 3).
OUT_OF_PLANE = np.array([2, 3, 4])


def mixed_matrix(C: np.ndarray) -> np.ndarray:
    """The ply law ``[σ_A, ε_B] = M [ε_A, σ_B]`` for stiffnesses ``(..., 6, 6)``; rows/cols ordered A then B."""
    C = np.asarray(C, dtype=float)
    A, B = IN_PLANE, OUT_OF_PLANE
    C_AA = C[..., A[:, None], A]
    C_AB = C[..., A[:, None], B]
    C_BA = C[..., B[:, None], A]
    C_BB_inv = np.linalg.inv(C[..., B[:, None], B])
    top = np.concatenate([C_AA - C_AB @ C_BB_inv @ C_BA, C_AB @ C_BB_inv], axis=-1)
    bottom = np.concatenate([-C_BB_inv @ C_BA, C_BB_inv], axis=-1)
    return np.concatenate([top, bottom], axis=-2)


def stiffness_from_mixed(M: np.ndarray) -> np.ndarray:
    """Undo :func:`mixed_matrix`: the Voigt stiffness ``(..., 6, 6)`` of a mixed matrix ``(..., 6, 6)``."""
    M = np.asarray(M, dtype=float)
    P, Q = M[..., :3, :3], M[..., :3, 3:]
    R, T = M[..., 3:, :3], M[..., 3:, 3:]
    T_inv = np.linalg.inv(T)
    A, B = IN_PLANE, OUT_OF_PLANE
    C = np.empty(M.shape[:-2] + (6, 6))
    C[..., A[:, None], A] = P - Q @ T_inv @ R
    C[..., A[:, None], B] = Q @ T_inv
    C[..., B[:, None], A] = -T_inv @ R
    C[..., B[:, None], B] = T_inv
    return C


def laminate_stiffness(ply_stiffness: np.ndarray, thickness) -> np.ndarray:
    """Equivalent single layer of plies stacked along axis 3 (Chou, Carleone & Hsu 1972).

    Parameters
    ----------
    ply_stiffness
        ``(m, 6, 6)`` stiffness of each ply in the laminate axes (3 = stacking direction), any unit.
    thickness
        ``(m,)`` ply thicknesses (µm), or ``(n, m)`` for n laminates made of the same plies with
        different thicknesses (vectorised: the plies are inverted once). Only ratios matter.

    Returns
    -------
    numpy.ndarray
        ``(6, 6)`` or ``(n, 6, 6)`` effective stiffness, unit of ``ply_stiffness``, Voigt order
        11, 22, 33, 23, 13, 12. It is symmetric to rounding (the mixed matrix has the structure
        ``R = −Qᵀ`` that the average keeps).
    """
    C = np.asarray(ply_stiffness, dtype=float)
    t = np.asarray(thickness, dtype=float)
    if C.ndim != 3 or C.shape[1:] != (6, 6):
        raise InputError(f"ply stiffnesses must have shape (m, 6, 6), got {C.shape}")
    if t.shape[-1:] != (C.shape[0],) or t.ndim > 2:
        raise InputError(f"need one thickness per ply ({C.shape[0]}), got shape {t.shape}")
    if np.any(t < 0) or not np.all(np.isfinite(t)) or np.any(t.sum(axis=-1) <= 0):
        raise InputError(f"ply thicknesses must be ≥ 0 µm with a positive total, got {t!r}")
    weights = t / t.sum(axis=-1, keepdims=True)
    mean = np.einsum("...m,mij->...ij", weights, mixed_matrix(C))
    return stiffness_from_mixed(mean)
