"""Stiffness matrices and 4th-order tensors: one Voigt order, Mandel form, rotations, orientation average.

Conventions (used everywhere in :mod:`dolfdens.micromechanics`)
----------------------------------------------------------------
* **3-D Voigt order** ``[11, 22, 33, 23, 13, 12]`` with *engineering* shear strains
  ``ε = [ε11, ε22, ε33, 2ε23, 2ε13, 2ε12]``, so ``σ = C ε`` and the entries of the 6 × 6 stiffness
  ``C`` *are* tensor components: ``C[3, 3] = C_2323``, ``C[0, 5] = C_1112``. This is the order of
  docs/theory.md §2's constituent vectors ``[C11, C22, C33, C44, C55, C66, C12, C13, C23]`` and of ABAQUS'
  ``*ELASTIC, TYPE=ANISOTROPIC`` apart from ABAQUS' shear order (12, 13, 23).
* **2-D Voigt order** ``[11, 22, 12]``, engineering shear, for plane-strain blocks.
* **Mandel form** multiplies shear rows and columns by √2 (shear–shear entries by 2); in it a
  rotation is an orthogonal 6 × 6 matrix and the eigenvalues are those of the 4th-order tensor,
  which is what positive definiteness means.
* **Rotations are active**: a material whose local axis ``e_i`` is carried to ``R e_i`` has, in the
  fixed axes, ``C'_ijkl = R_ip R_jq R_kr R_ls C_pqrs``. Rotations are built on the full tensor, never
  on ad-hoc 6 × 6 matrices, so a rotated stiffness keeps every symmetry of the original.

Units: whatever the stiffness is in (the library uses MPa); angles in radians.
"""
from __future__ import annotations

import numpy as np

from dolfdens.errors import InputError

#: Index pairs (i, j) of the 3-D Voigt order [11, 22, 33, 23, 13, 12], zero-based.
VOIGT_PAIRS_3D = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
#: Index pairs (i, j) of the 2-D Voigt order [11, 22, 12], zero-based.
VOIGT_PAIRS_2D = ((0, 0), (1, 1), (0, 1))


def _voigt_index(dim: int) -> np.ndarray:
    """``(dim, dim)`` table: tensor index pair (i, j) → Voigt index (symmetric in i, j)."""
    pairs = VOIGT_PAIRS_3D if dim == 3 else VOIGT_PAIRS_2D
    index = np.empty((dim, dim), dtype=int)
    for a, (i, j) in enumerate(pairs):
        index[i, j] = index[j, i] = a
    return index


def _mandel_scale(size: int) -> np.ndarray:
    """Row/column factors (1 for normal, √2 for shear) of the Mandel form of a ``size`` × ``size`` matrix."""
    n_normal = 3 if size == 6 else 2
    scale = np.ones(size)
    scale[n_normal:] = np.sqrt(2.0)
    return scale


def _check_square(C: np.ndarray, sizes=(3, 6)) -> np.ndarray:
    C = np.asarray(C, dtype=float)
    if C.ndim < 2 or C.shape[-1] != C.shape[-2] or C.shape[-1] not in sizes:
        raise InputError(f"expected stiffness matrices of shape (..., n, n) with n in {sizes}, got {C.shape}")
    return C


def stiffness_from_vector(vector) -> np.ndarray:
    """6 × 6 stiffness from docs/theory.md §2's vector ``[C11, C22, C33, C44, C55, C66, C12, C13, C23]``.

    Parameters
    ----------
    vector
        Nine numbers (any stiffness unit; docs/theory.md §2 writes them in GPa); the shape may have leading
        batch dimensions ``(..., 9)``.

    Returns
    -------
    numpy.ndarray
        ``(..., 6, 6)`` orthotropic stiffness in the 3-D Voigt order, same unit.
    """
    v = np.asarray(vector, dtype=float)
    if v.shape[-1:] != (9,):
        raise InputError(f"a stiffness vector has 9 entries [C11, C22, C33, C44, C55, C66, C12, C13, C23], "
                         f"got shape {v.shape}")
    C = np.zeros(v.shape[:-1] + (6, 6))
    for a in range(6):
        C[..., a, a] = v[..., a]
    for value, (a, b) in zip(range(6, 9), ((0, 1), (0, 2), (1, 2))):
        C[..., a, b] = C[..., b, a] = v[..., value]
    return C


def voigt_to_tensor(C: np.ndarray) -> np.ndarray:
    """Full 4th-order tensor ``C_ijkl`` from a Voigt stiffness (engineering shear, so no factors).

    Parameters
    ----------
    C
        ``(..., 6, 6)`` (3-D) or ``(..., 3, 3)`` (2-D) stiffness.

    Returns
    -------
    numpy.ndarray
        ``(..., 3, 3, 3, 3)`` or ``(..., 2, 2, 2, 2)``, with the minor symmetries by construction.
    """
    C = _check_square(C)
    dim = 3 if C.shape[-1] == 6 else 2
    index = _voigt_index(dim)
    return C[..., index[:, :, None, None], index[None, None, :, :]]


def tensor_to_voigt(T: np.ndarray) -> np.ndarray:
    """Voigt stiffness (engineering shear) from a 4th-order tensor ``(..., d, d, d, d)``, d = 2 or 3."""
    T = np.asarray(T, dtype=float)
    dim = T.shape[-1]
    if T.shape[-4:] != (dim,) * 4 or dim not in (2, 3):
        raise InputError(f"expected 4th-order tensors of shape (..., d, d, d, d) with d = 2 or 3, got {T.shape}")
    pairs = np.array(VOIGT_PAIRS_3D if dim == 3 else VOIGT_PAIRS_2D)
    i, j = pairs[:, 0], pairs[:, 1]
    return T[..., i[:, None], j[:, None], i[None, :], j[None, :]]


def voigt_to_mandel(C: np.ndarray) -> np.ndarray:
    """Mandel form (shear rows/columns × √2) of a Voigt stiffness ``(..., 6, 6)`` or ``(..., 3, 3)``."""
    C = _check_square(C)
    scale = _mandel_scale(C.shape[-1])
    return C * scale[:, None] * scale[None, :]


def mandel_to_voigt(M: np.ndarray) -> np.ndarray:
    """Voigt stiffness (engineering shear) from its Mandel form; inverse of :func:`voigt_to_mandel`."""
    M = _check_square(M)
    scale = _mandel_scale(M.shape[-1])
    return M / (scale[:, None] * scale[None, :])


def is_symmetric_positive_definite(C: np.ndarray, rtol: float = 1e-10) -> bool:
    """True when every Voigt stiffness in ``C (..., n, n)`` is symmetric and positive definite.

    Symmetry is checked to ``rtol`` times the largest entry; positive definiteness on the Mandel
    form (the eigenvalues of the tensor), smallest eigenvalue > ``rtol`` times the largest.
    """
    C = _check_square(C)
    scale = np.max(np.abs(C), axis=(-2, -1), keepdims=True)
    if not np.all(np.abs(C - np.swapaxes(C, -1, -2)) <= rtol * scale):
        return False
    eig = np.linalg.eigvalsh(voigt_to_mandel(C))
    return bool(np.all(eig[..., 0] > rtol * eig[..., -1]))


def rotation_matrix(axis, angle_rad) -> np.ndarray:
    """Active rotation matrix by ``angle_rad`` (right-handed) about ``axis`` (Rodrigues' formula).

    Parameters
    ----------
    axis
        0, 1 or 2 for the coordinate axes, or a 3-vector (normalised here).
    angle_rad
        Angle in radians; an array of angles gives a stack of matrices ``(..., 3, 3)``.

    Returns
    -------
    numpy.ndarray
        ``R`` with ``R @ v`` the vector ``v`` turned by the angle, counter-clockwise seen from the
        tip of the axis.
    """
    if np.ndim(axis) == 0:
        if axis not in (0, 1, 2):
            raise InputError(f"rotation axis {axis!r} must be 0, 1, 2 or a 3-vector")
        a = np.eye(3)[int(axis)]
    else:
        a = np.asarray(axis, dtype=float)
        norm = np.linalg.norm(a)
        if a.shape != (3,) or not norm > 0:
            raise InputError(f"rotation axis {axis!r} must be a non-zero 3-vector")
        a = a / norm
    theta = np.asarray(angle_rad, dtype=float)[..., None, None]
    cross = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.cos(theta) * np.eye(3) + np.sin(theta) * cross + (1.0 - np.cos(theta)) * np.outer(a, a)


def rotation_matrix_2d(angle_rad) -> np.ndarray:
    """Active 2-D rotation matrices ``(..., 2, 2)`` by ``angle_rad`` (radians, counter-clockwise)."""
    theta = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def rotate_tensor(T: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``T'_ijkl = R_ip R_jq R_kr R_ls T_pqrs`` for tensors ``(..., d, d, d, d)`` and rotations ``(..., d, d)``.

    Batch dimensions broadcast. Done as four single-index contractions, which numpy does fast for
    large batches (the mesh rotates one stiffness per element).
    """
    T = np.asarray(T, dtype=float)
    R = np.asarray(R, dtype=float)
    T = np.einsum("...ip,...pqrs->...iqrs", R, T)
    T = np.einsum("...jq,...iqrs->...ijrs", R, T)
    T = np.einsum("...kr,...ijrs->...ijks", R, T)
    return np.einsum("...ls,...ijks->...ijkl", R, T)


def rotate_stiffness(C: np.ndarray, R: np.ndarray) -> np.ndarray:
    """A Voigt stiffness rotated by the active rotation ``R``, through the full 4th-order tensor.

    Parameters
    ----------
    C
        ``(..., 6, 6)`` stiffness in the material's own axes (any unit).
    R
        ``(..., 3, 3)`` rotation carrying the material axes into the target axes (see
        :func:`rotation_matrix`). For a 2-D stiffness ``(..., 3, 3)`` pass ``(..., 2, 2)``.

    Returns
    -------
    numpy.ndarray
        The same material's stiffness in the target axes, same unit, Voigt order.
    """
    C = _check_square(C)
    R = np.asarray(R, dtype=float)
    dim = 3 if C.shape[-1] == 6 else 2
    if R.shape[-2:] != (dim, dim):
        raise InputError(f"a {C.shape[-1]}x{C.shape[-1]} stiffness needs {dim}x{dim} rotations, got {R.shape}")
    if not np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(dim), atol=1e-10):
        raise InputError("R is not a rotation matrix (R Rᵀ ≠ I)")
    return tensor_to_voigt(rotate_tensor(voigt_to_tensor(C), R))


def isotropic_voigt_moduli(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bulk and shear moduli ``(K_V, G_V)`` of the Voigt average over uniformly distributed orientations.

    Averaging ``C`` over all rotations (uniform on SO(3)) leaves its projection on the two isotropic
    tensors: ``9 K_V = C_iijj`` and ``10 G_V = C_ijij − C_iijj / 3``. In the Voigt notation used here
    (engineering shear) this is ``K_V = (C11+C22+C33 + 2(C12+C13+C23))/9`` and
    ``G_V = (C11+C22+C33 − (C12+C13+C23) + 3(C44+C55+C66))/15`` (Hill 1952); the tensor form
    needs no shear convention.

    Parameters
    ----------
    C
        ``(..., 6, 6)`` stiffness (any unit).

    Returns
    -------
    tuple of numpy.ndarray
        ``K_V``, ``G_V`` in the unit of ``C``.
    """
    C = _check_square(C, sizes=(6,))
    T = voigt_to_tensor(C)
    trace_iijj = np.einsum("...iijj->...", T)
    trace_ijij = np.einsum("...ijij->...", T)
    return trace_iijj / 9.0, (trace_ijij - trace_iijj / 3.0) / 10.0


def isotropic_stiffness(bulk, shear) -> np.ndarray:
    """6 × 6 isotropic stiffness from bulk ``K`` and shear ``G`` moduli (same unit), Voigt order."""
    bulk = np.asarray(bulk, dtype=float)
    shear = np.asarray(shear, dtype=float)
    lam = bulk - 2.0 * shear / 3.0
    C = np.zeros(np.broadcast(bulk, shear).shape + (6, 6))
    C[..., :3, :3] = lam[..., None, None]
    for a in range(3):
        C[..., a, a] = lam + 2.0 * shear
        C[..., a + 3, a + 3] = shear
    return C


def isotropic_average(C: np.ndarray) -> np.ndarray:
    """The Voigt average of ``C (..., 6, 6)`` over uniformly distributed orientations (isotropic, same unit)."""
    return isotropic_stiffness(*isotropic_voigt_moduli(C))


def compliance(C: np.ndarray) -> np.ndarray:
    """Voigt compliance ``S = C⁻¹`` (engineering shear), refusing a singular or indefinite ``C``."""
    C = _check_square(C)
    if not is_symmetric_positive_definite(C):
        raise InputError("the stiffness is not symmetric positive definite; its compliance is meaningless")
    return np.linalg.inv(C)
