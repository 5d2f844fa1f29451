"""Homogenisation of tissue sections: the effective plane-strain stiffness in tissue axes (1 = T, 2 = R).

Four elementary strain cases (uniaxial T, uniaxial R, biaxial, T–R shear) imposed on a section's
outer boundary give its effective 3 × 3 Voigt stiffness; the method, its two boundary conditions
(affine and minimal kinematic: Hill's bounds) and the area the stress is normalised by are
described in :mod:`.homogenizer` and ``docs/homogenization.md``.

Modules, in the order they build on each other:

* :mod:`.results` — :class:`StrainCase`, :class:`EffectiveStiffness` and the plane-strain
  :func:`engineering_constants`;
* :mod:`.section` — geometry of a section on its mesh: :func:`enclosed_area`, :func:`outline_facets`;
* :mod:`.homogenizer` — :class:`SectionHomogenizer` and :func:`homogenize` (any stiffness field);
* :mod:`.tissue` — :func:`tissue_homogenizer` and :func:`homogenize_tissue` (a tissue mesh at a
  moisture and lignin factor);
* :mod:`.sweep` — :class:`Sweep` and :func:`sweep_tissue` over the study's grid
  (:data:`STUDY_MOISTURES` × :data:`STUDY_REDS`);
* :mod:`.figures` — :func:`plot_sweep`.

Units: µm, MPa inside (GPa only in the summaries), strain dimensionless, moisture a mass fraction.
"""
from dolfdens.homogenization.figures import plot_sweep
from dolfdens.homogenization.homogenizer import (AREA_BASES, BOUNDARY_CONDITIONS, STRAIN_CASES, SectionHomogenizer,
                                                 homogenize)
from dolfdens.homogenization.results import STIFFNESS_KEYS, EffectiveStiffness, StrainCase, engineering_constants
from dolfdens.homogenization.section import enclosed_area, outline_facets
from dolfdens.homogenization.sweep import STUDY_MOISTURES, STUDY_REDS, Sweep, sweep_tissue
from dolfdens.homogenization.tissue import homogenize_tissue, tissue_homogenizer

__all__ = [
    "AREA_BASES", "BOUNDARY_CONDITIONS", "EffectiveStiffness", "STIFFNESS_KEYS", "STRAIN_CASES", "STUDY_MOISTURES",
    "STUDY_REDS", "SectionHomogenizer", "StrainCase", "Sweep", "enclosed_area", "engineering_constants",
    "homogenize", "homogenize_tissue", "outline_facets", "plot_sweep", "sweep_tissue", "tissue_homogenizer",
]
