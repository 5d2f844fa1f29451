"""Cell-wall micromechanics (docs/theory.md §2): from constituents, moisture and lignin content to the wall stiffness.

Pipeline: constituents (cellulose, hemicelluloses, lignin; Cave's moisture factors, ``red``) →
two-step Halpin–Tsai composite of each layer, in Hill's moduli → layers rotated by their MFA into
cell-wall axes → 3-D laminate (Chou, Carleone & Hsu 1972) → equivalent single layer C^S →
plane-strain block in wall axes → rotated into tissue axes (T, R) per element. The CML is the
orientation (Voigt) average of its composite.

Units: stiffness MPa (constituents written in GPa as in docs/theory.md §2 and converted once), thickness µm,
moisture a mass fraction, angles radians unless a name says ``_deg``. Voigt order 11, 22, 33, 23,
13, 12 (2-D: 11, 22, 12) with engineering shear; see :mod:`.tensors`. The physics as implemented
and every choice made where the model leaves one open: ``docs/micromechanics.md``. Parameters come from
:func:`load_parameters` (a JSON/TOML file); :mod:`.report` and :mod:`.plots` give the report and
the figure of ``dolfdens cellwall``.
"""
from dolfdens.micromechanics.cellwall import (check_wall_thickness, cml_engineering_constants, cml_moduli,
                                              cml_stiffness, equivalent_single_layer,
                                              layer_engineering_constants, layer_moduli, layer_stiffness,
                                              ply_stiffness_wall_axes, wall_ply_thicknesses)
from dolfdens.micromechanics.constituents import (HillModuli, bound_water, bound_water_shares,
                                                  cave_factor_hemicellulose, cave_factor_lignin,
                                                  constituent_moduli, constituent_stiffness, sites_occupied)
from dolfdens.micromechanics.engineering import (engineering_constants_orthotropic,
                                                 engineering_constants_transversely_isotropic,
                                                 isotropic_engineering_constants)
from dolfdens.micromechanics.halpin_tsai import halpin_tsai, two_step_composite, unidirectional_composite
from dolfdens.micromechanics.laminate import laminate_stiffness
from dolfdens.micromechanics.parameters import DEFAULT_LAYERS, CellWallParameters, Layer, load_parameters
from dolfdens.micromechanics.plane_strain import plane_strain_block, rotate_plane_strain
from dolfdens.micromechanics.plots import plot_cellwall
from dolfdens.micromechanics.report import cellwall_summary, cellwall_table
from dolfdens.micromechanics.table import cml_plane_strain_stiffness, plane_strain_stiffness_table
from dolfdens.micromechanics.tensors import (isotropic_average, isotropic_stiffness, isotropic_voigt_moduli,
                                             is_symmetric_positive_definite, mandel_to_voigt, rotate_stiffness,
                                             rotation_matrix, rotation_matrix_2d, stiffness_from_vector,
                                             tensor_to_voigt, voigt_to_mandel, voigt_to_tensor)

__all__ = [
    "CellWallParameters", "DEFAULT_LAYERS", "HillModuli", "Layer",
    "bound_water", "bound_water_shares", "cave_factor_hemicellulose", "cave_factor_lignin", "cellwall_summary",
    "cellwall_table", "check_wall_thickness", "cml_engineering_constants", "cml_moduli",
    "cml_plane_strain_stiffness", "cml_stiffness", "constituent_moduli", "constituent_stiffness",
    "engineering_constants_orthotropic", "engineering_constants_transversely_isotropic",
    "equivalent_single_layer", "halpin_tsai", "is_symmetric_positive_definite", "isotropic_average",
    "isotropic_engineering_constants", "isotropic_stiffness", "isotropic_voigt_moduli", "laminate_stiffness",
    "layer_engineering_constants", "layer_moduli", "layer_stiffness", "load_parameters", "mandel_to_voigt",
    "plane_strain_block", "plane_strain_stiffness_table", "plot_cellwall", "ply_stiffness_wall_axes",
    "rotate_plane_strain", "rotate_stiffness", "rotation_matrix", "rotation_matrix_2d", "sites_occupied",
    "stiffness_from_vector", "tensor_to_voigt", "two_step_composite", "unidirectional_composite",
    "voigt_to_mandel", "voigt_to_tensor", "wall_ply_thicknesses",
]
