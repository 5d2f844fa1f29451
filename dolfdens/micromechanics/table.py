"""Per-tracheid material table: the plane-strain wall stiffness of many tracheids at once (docs/theory.md §2).

Every tracheid gets its own C^S from its own wall thickness (through t_S2); moisture and ``red``
are the same for the whole tissue. The plies' stiffnesses do not depend on the thickness, so they
are computed once and only the thickness-weighted laminate average is done per tracheid — as one
array operation over the distinct thicknesses (thicknesses equal to 1e-9 µm share one result).
"""
from __future__ import annotations

import numpy as np

from dolfdens.errors import InputError
from dolfdens.micromechanics.cellwall import check_wall_thickness, cml_stiffness, equivalent_single_layer
from dolfdens.micromechanics.parameters import CellWallParameters
from dolfdens.micromechanics.plane_strain import plane_strain_block

#: Thicknesses closer than this (µm) share one laminate computation.
THICKNESS_RESOLUTION_UM = 1e-9


def plane_strain_stiffness_table(wall_thickness_um, moisture: float, red: float,
                                 params: CellWallParameters | None = None) -> np.ndarray:
    """Plane-strain wall stiffness (MPa) of each tracheid, in wall axes.

    Parameters
    ----------
    wall_thickness_um
        ``(n,)`` wall thickness t_wall of each tracheid, µm; each must exceed
        t_CML + t_S1 + t_S3 (0.635 µm by default).
    moisture
        ω, mass fraction, 0–0.30 (the same for all tracheids).
    red
        Lignin reduction factor, 0 < red ≤ 1.
    params
        Cell-wall parameters (docs/theory.md §2 defaults).

    Returns
    -------
    numpy.ndarray
        ``(n, 3, 3)``, MPa, wall axes (1 = wall tangent, 2 = wall normal), 2-D Voigt order
        [11, 22, 12] with engineering shear: [[C11, C12, C16], [C12, C22, C26], [C16, C26, C66]].
        C16 = C26 = 0 for plies rotated about the wall normal, but the true block is returned.
        Rotate into tissue axes per element with
        :func:`dolfdens.micromechanics.rotate_plane_strain`.

    Raises
    ------
    InputError
        For a wall too thin (naming its thickness), ω outside 0–30 % or ``red`` outside (0, 1].
    """
    t = np.asarray(wall_thickness_um, dtype=float)
    if t.ndim != 1:
        raise InputError(f"wall thicknesses must be a 1-D array (one per tracheid), got shape {t.shape}")
    if t.size == 0:
        return np.zeros((0, 3, 3))
    check_wall_thickness(t, params)  # names the first too-thin wall of the whole table
    # round to the resolution only to find repeats; each group is computed at its first member's value
    keys = np.round(t / THICKNESS_RESOLUTION_UM)
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    esl = equivalent_single_layer(t[first], moisture, red, params)
    return plane_strain_block(esl)[inverse.reshape(-1)]


def cml_plane_strain_stiffness(moisture: float, red: float, params: CellWallParameters | None = None) -> np.ndarray:
    """``(3, 3)`` plane-strain stiffness (MPa) of the isotropic compound middle lamella, Voigt [11, 22, 12].

    Parameters
    ----------
    moisture
        ω, mass fraction, 0–0.30.
    red
        Lignin reduction factor, 0 < red ≤ 1.
    """
    return plane_strain_block(cml_stiffness(moisture, red, params))
