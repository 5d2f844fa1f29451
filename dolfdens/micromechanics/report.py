"""The cell-wall stiffness at one moisture, lignin factor and wall thickness, as a report (GPa).

What ``dolfdens cellwall`` prints: the S2 layer's engineering constants, the isotropic CML, the
equivalent single layer C^S and its plane-strain block — what each element of a mesh gets — as
one JSON-ready dict (:func:`cellwall_summary`) or a readable table (:func:`cellwall_table`). The
library computes in MPa; the report is in GPa, Poisson ratios unscaled.
"""
from __future__ import annotations

from dolfdens.micromechanics.cellwall import (cml_engineering_constants, equivalent_single_layer,
                                              layer_engineering_constants)
from dolfdens.micromechanics.engineering import engineering_constants_orthotropic
from dolfdens.micromechanics.parameters import CellWallParameters
from dolfdens.micromechanics.plane_strain import plane_strain_block
from dolfdens.micromechanics.table import cml_plane_strain_stiffness
from dolfdens.units import mpa_to_gpa


def cellwall_summary(moisture: float, red: float, wall_thickness_um: float,
                     params: CellWallParameters | None = None) -> dict:
    """The S2 constants, the CML, C^S and its plane-strain block (GPa) as plain numbers.

    Keys ``"S2"`` (E_par, E_perp, G_par, G_perp, nu_par, nu_perp), ``"CML"`` (E, nu), ``"ESL"``
    (6 × 6 list) and ``"plane_strain"`` (C11, C22, C12, C66 in wall axes). Raises
    :class:`~dolfdens.errors.InputError` for a wall too thin for its fixed layers.
    """
    s2 = layer_engineering_constants("S2", moisture, red, params)
    cml = cml_engineering_constants(moisture, red, params)
    esl = equivalent_single_layer(wall_thickness_um, moisture, red, params)
    plane = plane_strain_block(esl)
    return {
        "S2": {key: (float(mpa_to_gpa(value)) if key.startswith(("E", "G")) else float(value))
               for key, value in s2.items()},
        "CML": {"E": float(mpa_to_gpa(cml["E"])), "nu": float(cml["nu"])},
        "ESL": mpa_to_gpa(esl).tolist(),
        "plane_strain": {"C11": float(mpa_to_gpa(plane[0, 0])), "C22": float(mpa_to_gpa(plane[1, 1])),
                         "C12": float(mpa_to_gpa(plane[0, 1])), "C66": float(mpa_to_gpa(plane[2, 2]))},
    }


def cellwall_table(moisture: float, red: float, wall_thickness_um: float, params: CellWallParameters) -> str:
    """The readable report: every layer, the CML, C^S with its apparent constants, the plane-strain block."""
    lines = [f"cell wall at moisture {100 * moisture:g} %, red = {red:g}, wall {wall_thickness_um:g} µm "
             f"(t_S2 = {wall_thickness_um - params.fixed_thickness_um:g} µm), moisture model "
             f"'{params.moisture_model}'; stiffness in GPa", "",
             f"{'layer':<6} {'MFA °':>7} {'t µm':>7} {'E_par':>8} {'E_perp':>8} {'G_par':>8} {'G_perp':>8} "
             f"{'nu_par':>7} {'nu_perp':>7}"]
    for layer in params.layers:
        c = layer_engineering_constants(layer.name, moisture, red, params)
        mfa = "random" if layer.is_random else f"{layer.mfa_deg:+g}"
        thickness = wall_thickness_um - params.fixed_thickness_um if layer.thickness_um is None else layer.thickness_um
        note = "  (aligned composite, before averaging)" if layer.is_random else ""
        lines.append(f"{layer.name:<6} {mfa:>7} {thickness:>7.3f} " + " ".join(
            f"{mpa_to_gpa(c[k]):8.3f}" for k in ("E_par", "E_perp", "G_par", "G_perp"))
            + f" {c['nu_par']:7.3f} {c['nu_perp']:7.3f}{note}")
    cml = cml_engineering_constants(moisture, red, params)
    lines += ["", f"CML, isotropic (orientation average): E = {mpa_to_gpa(cml['E']):.3f}, nu = {cml['nu']:.3f}"]
    esl = equivalent_single_layer(wall_thickness_um, moisture, red, params)
    lines += ["", "equivalent single layer C^S (Voigt 11, 22, 33, 23, 13, 12; 1 = L, 2 = wall tangent, "
                  "3 = wall normal):"]
    lines += ["  " + " ".join(f"{value:8.3f}" for value in row) for row in mpa_to_gpa(esl)]
    apparent = engineering_constants_orthotropic(esl)
    lines.append("  apparent: " + ", ".join(
        f"{k} = {mpa_to_gpa(v):.3f}" if k[0] in "EG" else f"{k} = {v:.3f}"
        for k, v in apparent.items() if k not in ("nu21", "nu31", "nu32")))
    plane = mpa_to_gpa(plane_strain_block(esl))
    lines += ["", "plane strain, wall axes (1 = wall tangent, 2 = wall normal):",
              f"  C11 = {plane[0, 0]:.3f}, C22 = {plane[1, 1]:.3f}, C12 = {plane[0, 1]:.3f}, "
              f"C66 = {plane[2, 2]:.3f}, C16 = {plane[0, 2]:.3g}, C26 = {plane[1, 2]:.3g}"]
    cml_plane = mpa_to_gpa(cml_plane_strain_stiffness(moisture, red, params))
    lines.append(f"plane strain, CML: C11 = C22 = {cml_plane[0, 0]:.3f}, C12 = {cml_plane[0, 1]:.3f}, "
                 f"C66 = {cml_plane[2, 2]:.3f}")
    return "\n".join(lines)
