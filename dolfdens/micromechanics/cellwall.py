"""The cell wall: layer stiffnesses, the isotropic CML and the equivalent single layer C^S (docs/theory.md §2).

Axes
----
* Layer (material) axes: 1 = microfibril direction, 2 = in-plane transverse, 3 = wall normal.
* Cell-wall axes: x_cw = 1 = L (fibre axis of the tracheid), y_cw = 2 = wall tangent in the
  transverse section, z_cw = 3 = wall normal; (L, tangent, normal) is right-handed.
* A layer with microfibril angle φ is its material stiffness rotated by +φ about the wall normal
  (:func:`dolfdens.micromechanics.tensors.rotation_matrix` about axis 2): its fibres point along
  ``(cos φ, sin φ, 0)`` in cell-wall axes, i.e. positive MFA turns them from L towards +tangent.
  S1(+60°) and S1(−60°) are mirror images (a balanced pair). The sign of φ (S- or Z-helix) and
  the sense of the normal do not change the plane-strain block used by the mesh, which is
  even in both.

Units: stiffness MPa, thickness µm, moisture ω as a mass fraction.
"""
from __future__ import annotations

import numpy as np

from dolfdens.errors import InputError
from dolfdens.micromechanics.constituents import HillModuli, constituent_moduli
from dolfdens.micromechanics.engineering import (engineering_constants_transversely_isotropic,
                                                  isotropic_engineering_constants)
from dolfdens.micromechanics.halpin_tsai import two_step_composite
from dolfdens.micromechanics.laminate import laminate_stiffness
from dolfdens.micromechanics.parameters import CellWallParameters
from dolfdens.micromechanics.tensors import (isotropic_stiffness, isotropic_voigt_moduli, rotate_stiffness,
                                             rotation_matrix)

#: Axis of the MFA rotation in cell-wall axes (zero-based): the wall normal z_cw.
WALL_NORMAL_AXIS = 2


def layer_moduli(layer_name: str, moisture: float, red: float,
                 params: CellWallParameters | None = None) -> HillModuli:
    """Hill moduli (MPa) of a layer's unidirectional composite (two Halpin–Tsai steps, docs/theory.md §2).

    Parameters
    ----------
    layer_name
        A layer of the table (``"CML"``, ``"S1+"``, ``"S1-"``, ``"S2"``, ``"S3"`` by default);
        for the CML this is the composite *before* orientation averaging.
    moisture
        ω, mass fraction, 0–0.30.
    red
        Lignin reduction factor, 0 < red ≤ 1.
    """
    p = params or CellWallParameters()
    layer = p.layer(layer_name)
    phases = constituent_moduli(moisture, red, p)
    return two_step_composite(phases["cellulose"], phases["hemicellulose"], phases["lignin"], layer.fractions())


def layer_stiffness(layer_name: str, moisture: float, red: float,
                    params: CellWallParameters | None = None) -> np.ndarray:
    """6 × 6 stiffness (MPa) of a layer in its material axes (1 = fibre), transversely isotropic.

    Voigt order 11, 22, 33, 23, 13, 12. For ``"CML"`` this is the aligned composite of the CML
    fractions; the CML the mesh gets is its orientation average, :func:`cml_stiffness`.

    Parameters
    ----------
    layer_name
        Name in the layer table.
    moisture
        ω, mass fraction, 0–0.30.
    red
        Lignin reduction factor, 0 < red ≤ 1.
    """
    return layer_moduli(layer_name, moisture, red, params).stiffness()


def layer_engineering_constants(layer_name: str, moisture: float, red: float,
                                params: CellWallParameters | None = None) -> dict[str, float]:
    """E_par, E_perp, G_par, G_perp (MPa), nu_par, nu_perp of a layer in its material axes."""
    return engineering_constants_transversely_isotropic(layer_stiffness(layer_name, moisture, red, params))


def cml_moduli(moisture: float, red: float, params: CellWallParameters | None = None) -> tuple[float, float]:
    """Bulk and shear moduli ``(K, G)`` (MPa) of the compound middle lamella.

    The CML composite (fractions of the ``"CML"`` layer) averaged over uniformly distributed
    orientations in the Voigt sense (uniform strain), docs/theory.md §2.
    """
    bulk, shear = isotropic_voigt_moduli(layer_stiffness("CML", moisture, red, params))
    return float(bulk), float(shear)


def cml_stiffness(moisture: float, red: float, params: CellWallParameters | None = None) -> np.ndarray:
    """6 × 6 isotropic stiffness (MPa) of the compound middle lamella at ω and ``red``."""
    return isotropic_stiffness(*cml_moduli(moisture, red, params))


def cml_engineering_constants(moisture: float, red: float, params: CellWallParameters | None = None
                              ) -> dict[str, float]:
    """``{"E": MPa, "nu": -}`` of the isotropic compound middle lamella."""
    return isotropic_engineering_constants(*cml_moduli(moisture, red, params))


def ply_stiffness_wall_axes(layer_name: str, moisture: float, red: float,
                            params: CellWallParameters | None = None) -> np.ndarray:
    """6 × 6 stiffness (MPa) of an oriented layer in cell-wall axes (L, tangent, normal), rotated by its MFA."""
    p = params or CellWallParameters()
    layer = p.layer(layer_name)
    if layer.is_random:
        raise InputError(f"layer {layer_name!r} is randomly oriented; use cml_stiffness")
    R = rotation_matrix(WALL_NORMAL_AXIS, np.deg2rad(layer.mfa_deg))
    return rotate_stiffness(layer_stiffness(layer_name, moisture, red, p), R)


def check_wall_thickness(wall_thickness_um, params: CellWallParameters | None = None) -> np.ndarray:
    """Wall thicknesses (µm) as a float array, or InputError naming one that leaves no room for the S2.

    A wall must be thicker than t_CML + t_S1 + t_S3 (0.635 µm with the default layer table, docs/theory.md §2) so that
    ``t_S2 = t_wall − (t_CML + t_S1 + t_S3)`` is positive.
    """
    p = params or CellWallParameters()
    t = np.asarray(wall_thickness_um, dtype=float)
    fixed = p.fixed_thickness_um
    bad = ~np.isfinite(t) | (t <= fixed)
    if np.any(bad):
        first = t.reshape(-1)[np.flatnonzero(bad.reshape(-1))[0]]
        count = int(np.count_nonzero(bad))
        others = f" ({count} of {t.size} walls)" if t.size > 1 else ""
        raise InputError(
            f"wall thickness {first:g} µm is too thin{others}: it must exceed t_CML + t_S1 + t_S3 = "
            f"{fixed:g} µm to leave room for the S2 (t_S2 = t_wall − {fixed:g} µm, docs/theory.md §2)")
    return t


def wall_ply_thicknesses(wall_thickness_um, params: CellWallParameters | None = None) -> np.ndarray:
    """``(..., m)`` thickness (µm) of each oriented ply (:attr:`CellWallParameters.wall_layers` order).

    The S2 gets ``t_wall − (t_CML + Σ fixed plies)``; the others their table thickness.
    """
    p = params or CellWallParameters()
    t = check_wall_thickness(wall_thickness_um, p)
    s2 = t - p.fixed_thickness_um
    columns = [s2 if layer.thickness_um is None else np.full_like(t, layer.thickness_um)
               for layer in p.wall_layers]
    return np.stack(columns, axis=-1)


def equivalent_single_layer(wall_thickness_um, moisture: float, red: float,
                            params: CellWallParameters | None = None) -> np.ndarray:
    """C^S: the equivalent single layer of S1(+60°), S1(−60°), S2(15°), S3(75°) (MPa), docs/theory.md §2.

    Each ply is rotated by its MFA into cell-wall axes and the stack (along the wall normal) is
    homogenised by 3-D laminate theory (Chou, Carleone & Hsu 1972), thickness-weighted with
    ``t_S2 = t_wall − (t_CML + t_S1 + t_S3)``.

    Parameters
    ----------
    wall_thickness_um
        Wall thickness t_wall, µm: a number, or an array of shape ``(n,)`` for many walls.
    moisture
        ω, mass fraction, 0–0.30.
    red
        Lignin reduction factor, 0 < red ≤ 1.
    params
        Layer table and constituent data (docs/theory.md §2 defaults).

    Returns
    -------
    numpy.ndarray
        ``(6, 6)`` (or ``(n, 6, 6)``), MPa, Voigt order 11, 22, 33, 23, 13, 12 with
        1 = L, 2 = wall tangent, 3 = wall normal.

    Raises
    ------
    InputError
        For a wall too thin for the fixed layers (naming its thickness), ω outside 0–30 % or
        ``red`` outside (0, 1].
    """
    p = params or CellWallParameters()
    thicknesses = wall_ply_thicknesses(wall_thickness_um, p)
    plies = np.stack([ply_stiffness_wall_axes(layer.name, moisture, red, p) for layer in p.wall_layers])
    return laminate_stiffness(plies, thicknesses)
