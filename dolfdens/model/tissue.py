"""Materials of a tissue mesh: every tracheid's wall stiffness in its own wall axes (docs/theory.md §2, §4).

Each tracheid gets the plane-strain stiffness of its own wall thickness from the micromechanics
table, each element rotates it by the local wall orientation (the DG0 field of the tissue mesh)
into tissue axes; CML elements get the isotropic CML stiffness. The result is the DG0 (3, 3)
stiffness field (MPa) that the explicit and the implicit solvers share.
"""
from __future__ import annotations

import numpy as np

import dolfinx
from dolfdens import _compat, units
from dolfdens.micromechanics import (CellWallParameters, cml_plane_strain_stiffness,
                                     plane_strain_stiffness_table, rotate_plane_strain)
from dolfdens.model import materials

#: Cell-wall density of docs/theory.md §4, kg/m³ (the same for all walls and moisture states).
WALL_DENSITY_KG_M3 = 1500.0


def cell_stiffness(tissue, moisture: float, red: float, params: CellWallParameters | None = None) -> np.ndarray:
    """Voigt stiffness (MPa) in tissue axes of every local cell (owned and ghost), (n, 3, 3).

    Parameters
    ----------
    tissue
        A :class:`dolfdens.meshing.load.TissueMesh`.
    moisture
        Moisture content ω (mass fraction, 0–0.30).
    red
        Lignin reduction factor (0 < red ≤ 1).
    params
        Cell-wall parameters (docs/theory.md §2 defaults).
    """
    wall = plane_strain_stiffness_table(tissue.wall_thickness, moisture, red, params)
    cml = cml_plane_strain_stiffness(moisture, red, params)
    ids = np.asarray(tissue.cell_tracheid_ids)
    is_wall = ids > 0
    stiffness = np.broadcast_to(cml, (len(ids), 3, 3)).copy()
    stiffness[is_wall] = wall[np.searchsorted(tissue.tracheid_ids, ids[is_wall])]
    Q = tissue.orientation.function_space
    angle = tissue.orientation.x.array[_compat.dofmap_array(Q)[:, 0]]
    stiffness[is_wall] = rotate_plane_strain(stiffness[is_wall], angle[is_wall])
    return stiffness


def tissue_stiffness(tissue, moisture: float, red: float, params: CellWallParameters | None = None) -> dolfinx.fem.Function:
    """The DG0 (3, 3) stiffness field (MPa, tissue axes) of a tissue mesh at moisture ω and ``red``."""
    return materials.stiffness_function(tissue.mesh, cell_stiffness(tissue, moisture, red, params))


def wall_density(density_kg_m3: float = WALL_DENSITY_KG_M3) -> float:
    """Cell-wall density in internal units (kg/µm³) from kg/m³ (docs/theory.md §1, §4)."""
    return units.density_to_internal(density_kg_m3)
