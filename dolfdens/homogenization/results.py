"""What a homogenisation returns: the strain cases, the effective stiffness and its engineering constants.

Engineering constants from the compliance S = C⁻¹ of the symmetrised C, as docs/theory.md §2 does for the
wall: E_T = 1/S11, E_R = 1/S22, G_RT = 1/S66, ν_TR = −S12 E_T, ν_RT = −S12 E_R. They are
*plane-strain* apparent constants (the L direction held, ε_L = 0): for an isotropic solid
E_T = E/(1 − ν²) and ν_TR = ν/(1 − ν).

Units: µm, MPa (GPa only in :meth:`EffectiveStiffness.summary`), strain dimensionless.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from dolfdens import units
from dolfdens.errors import InputError

#: Keys of :meth:`EffectiveStiffness.summary` that are stiffnesses (GPa there).
STIFFNESS_KEYS = ("C11", "C22", "C12", "C66", "E_T", "E_R", "G_RT")


@dataclasses.dataclass
class StrainCase:
    """One elementary case: imposed mean strain and measured effective stress (Voigt, MPa)."""

    name: str
    strain: np.ndarray
    stress: np.ndarray


def engineering_constants(C: np.ndarray) -> dict[str, float]:
    """Plane-strain apparent constants of a 3 × 3 Voigt stiffness (MPa) in tissue axes (1 = T, 2 = R).

    From S = C⁻¹ (docs/theory.md §2's convention): E_T = 1/S11, E_R = 1/S22, G_RT = 1/S66 (MPa),
    ν_TR = −S12 E_T (contraction along R under a T load), ν_RT = −S12 E_R, and the shear
    couplings η_T6 = S16 G_RT, η_R6 = S26 G_RT that rotated orthotropic walls bring.
    """
    C = np.asarray(C, dtype=float)
    if C.shape != (3, 3):
        raise InputError(f"expected a 3 × 3 Voigt stiffness, got shape {C.shape}")
    S = np.linalg.inv(0.5 * (C + C.T))
    E_T, E_R, G = 1.0 / S[0, 0], 1.0 / S[1, 1], 1.0 / S[2, 2]
    return {"E_T": E_T, "E_R": E_R, "G_RT": G, "nu_TR": -S[0, 1] * E_T, "nu_RT": -S[0, 1] * E_R,
            "eta_T6": S[0, 2] * G, "eta_R6": S[1, 2] * G}


@dataclasses.dataclass
class EffectiveStiffness:
    """The effective plane-strain stiffness of a section and how it was obtained.

    Attributes
    ----------
    stiffness
        Raw 3 × 3 Voigt stiffness (MPa): column j is the stress of case j (T, R, shear) over its
        strain, not symmetrised.
    cases
        The four :class:`StrainCase` results.
    boundary, area_basis, model_kind
        The choices made (see :mod:`dolfdens.homogenization.homogenizer`).
    strain
        Amplitude of the strain cases.
    area
        The area the stress is normalised by (µm²).
    width, height
        Bounding box of the section (µm).
    enclosed_area
        Area enclosed by the loaded outer boundary, lumens and holes included (µm²).
    solid_area
        Area of the mesh (cell walls and CML), µm².
    section_area
        Area of the section with holes left out, lumens included (µm²; docs/theory.md §6).
    solver
        Details of the solves (method, dofs, iterations).
    """

    stiffness: np.ndarray
    cases: list[StrainCase]
    boundary: str
    area_basis: str
    model_kind: str
    strain: float
    area: float
    width: float
    height: float
    enclosed_area: float
    solid_area: float
    section_area: float
    solver: dict = dataclasses.field(default_factory=dict)

    @property
    def porosity(self) -> float:
        """Σ lumen areas / section area = 1 − solid area / section area (docs/theory.md §6)."""
        return 1.0 - self.solid_area / self.section_area

    @property
    def symmetric(self) -> np.ndarray:
        """(C + Cᵀ)/2, MPa."""
        return 0.5 * (self.stiffness + self.stiffness.T)

    @property
    def symmetry_error(self) -> float:
        """|C12 − C21| / max(|C12|, |C21|): C12 from the R case against C21 from the T case."""
        C = self.stiffness
        return float(abs(C[0, 1] - C[1, 0]) / max(abs(C[0, 1]), abs(C[1, 0]), 1e-300))

    @property
    def asymmetry(self) -> float:
        """‖C − Cᵀ‖ / ‖C‖ (Frobenius), all off-diagonal pairs at once."""
        C = self.stiffness
        return float(np.linalg.norm(C - C.T) / np.linalg.norm(C))

    @property
    def superposition_error(self) -> float:
        """‖σ(biaxial) − σ(T) − σ(R)‖ / ‖σ(biaxial)‖: zero for the linear law."""
        s = {c.name: c.stress for c in self.cases}
        return float(np.linalg.norm(s["biaxial"] - s["uniaxial_T"] - s["uniaxial_R"]) / np.linalg.norm(s["biaxial"]))

    def engineering_constants(self) -> dict[str, float]:
        """E_T, E_R, G_RT (MPa), ν_TR, ν_RT, η_T6, η_R6 of the symmetrised C (:func:`engineering_constants`)."""
        return engineering_constants(self.stiffness)

    def summary(self) -> dict:
        """Everything as plain numbers, stiffnesses in **GPa** (the CLI's JSON).

        Required keys: C11, C22, C12, C66, E_T, E_R, G_RT, nu_TR, nu_RT, porosity; C12 and the
        shear couplings C16, C26 are taken from the symmetrised C; the raw C21 is also given.
        """
        C = self.symmetric
        gpa = units.mpa_to_gpa
        engineering = self.engineering_constants()
        return {
            "C11": float(gpa(C[0, 0])), "C22": float(gpa(C[1, 1])), "C12": float(gpa(C[0, 1])),
            "C66": float(gpa(C[2, 2])),
            "E_T": float(gpa(engineering["E_T"])), "E_R": float(gpa(engineering["E_R"])),
            "G_RT": float(gpa(engineering["G_RT"])),
            "nu_TR": float(engineering["nu_TR"]), "nu_RT": float(engineering["nu_RT"]),
            "porosity": float(self.porosity),
            "C16": float(gpa(C[0, 2])), "C26": float(gpa(C[1, 2])),
            "C12_from_R_case": float(gpa(self.stiffness[0, 1])), "C21_from_T_case": float(gpa(self.stiffness[1, 0])),
            "symmetry_error": self.symmetry_error, "superposition_error": self.superposition_error,
            "boundary": self.boundary, "area_basis": self.area_basis, "model": self.model_kind,
            "strain": self.strain, "area_um2": self.area, "width_um": self.width, "height_um": self.height,
            "section_area_um2": self.section_area, "unit": "GPa",
        }
