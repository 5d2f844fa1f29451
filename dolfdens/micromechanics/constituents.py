"""Constituents of the cell wall and how moisture and delignification soften them (docs/theory.md §2).

Cellulose, hemicelluloses and lignin are transversely isotropic about their fibre axis (1), and
are handled through Hill's moduli (Hill 1964, J. Mech. Phys. Solids 12, 199):
``n = C11``, ``l = C12``, ``k = (C22 + C23)/2`` (plane-strain bulk), ``m = (C22 − C23)/2``
(transverse shear), ``p = C55 = C66`` (axial shear). A stiffness rebuilt from them has
``C44 = m``, so cellulose's listed C44 = 6.6 GPa becomes 6.5 GPa (docs/theory.md §2).

Moisture (Cave 1978, after docs/theory.md §2): bound water
``ω_b(ω) = b (1 − exp(−k ω / b)) / (1 − exp(−0.3 k / b))``, shared as ω_b^L = ω_b/3.6 and
ω_b^H = 2.6 ω_b/3.6; the sites occupied are u = ω_b/b for both polymers (``"sites"``, default) or
u_b^i = ω_b^i (``"literal"``); then C^H(ω) = α^H(u_H) C^H and C^L(ω) = red · α^L(u_L) C^L with
``α^H(u) = h (0.1 + 0.9 (1 − u)) / (1 + a)`` and ``α^L(u) = (1 + 2 (1 − u)) / (1 + a)``.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from dolfdens import units
from dolfdens.errors import InputError
from dolfdens.micromechanics.parameters import CellWallParameters


@dataclasses.dataclass(frozen=True)
class HillModuli:
    """Hill's moduli of a solid transversely isotropic about axis 1 (MPa, arrays broadcast).

    Attributes
    ----------
    n
        ``C11``, axial modulus in uniaxial strain.
    l
        ``C12 = C13``, axial–transverse coupling.
    k
        ``(C22 + C23)/2``, plane-strain bulk modulus for transverse dilatation.
    m
        ``(C22 − C23)/2 = C44``, transverse shear modulus G_⊥.
    p
        ``C55 = C66``, axial shear modulus G_∥.
    """

    n: np.ndarray
    l: np.ndarray
    k: np.ndarray
    m: np.ndarray
    p: np.ndarray

    @property
    def axial_young(self):
        """E_∥ = n − l²/k (MPa)."""
        return self.n - self.l ** 2 / self.k

    @property
    def axial_poisson(self):
        """ν_∥ = ν_12 = ν_13 = l / (2k)."""
        return self.l / (2.0 * self.k)

    def scaled(self, factor) -> "HillModuli":
        """All moduli times ``factor`` (a moisture or delignification factor)."""
        return HillModuli(*(factor * getattr(self, f.name) for f in dataclasses.fields(self)))

    def stiffness(self) -> np.ndarray:
        """6 × 6 stiffness (MPa, Voigt 11, 22, 33, 23, 13, 12; 1 = fibre) rebuilt from (n, l, k, m, p)."""
        shape = np.broadcast(self.n, self.l, self.k, self.m, self.p).shape
        C = np.zeros(shape + (6, 6))
        C[..., 0, 0] = self.n
        C[..., 1, 1] = C[..., 2, 2] = self.k + self.m
        C[..., 1, 2] = C[..., 2, 1] = self.k - self.m
        C[..., 0, 1] = C[..., 1, 0] = C[..., 0, 2] = C[..., 2, 0] = self.l
        C[..., 3, 3] = self.m
        C[..., 4, 4] = C[..., 5, 5] = self.p
        return C

    @classmethod
    def from_stiffness(cls, C: np.ndarray) -> "HillModuli":
        """Hill moduli of a stiffness ``(..., 6, 6)`` transversely isotropic about axis 1 (C44 is not read)."""
        C = np.asarray(C, dtype=float)
        return cls(n=C[..., 0, 0], l=C[..., 0, 1], k=(C[..., 1, 1] + C[..., 1, 2]) / 2.0,
                   m=(C[..., 1, 1] - C[..., 1, 2]) / 2.0, p=C[..., 4, 4])


def check_moisture(omega) -> float:
    """ω as a float, or InputError naming it when outside 0–30 % (docs/theory.md §2)."""
    try:
        omega = float(omega)
        units.check_moisture(omega)
    except (TypeError, ValueError) as error:
        raise InputError(str(error)) from None
    return omega


def check_red(red) -> float:
    """``red`` as a float, or InputError naming it when outside (0, 1]."""
    try:
        red = float(red)
        units.check_red(red)
    except (TypeError, ValueError) as error:
        raise InputError(str(error)) from None
    return red


def bound_water(omega, params: CellWallParameters | None = None):
    """Bound water ω_b(ω) (mass fraction) after Cave, docs/theory.md §2: ω_b(0) = 0, ω_b(ω_FSP = 0.30) = b.

    Parameters
    ----------
    omega
        Moisture content ω, mass fraction (0.12 = 12 %), scalar or array, 0 ≤ ω ≤ 0.30.
    """
    p = params or CellWallParameters()
    omega = np.asarray(omega, dtype=float)
    b, k = p.bound_water_b, p.bound_water_k
    return b * (1.0 - np.exp(-k * omega / b)) / (1.0 - np.exp(-units.MOISTURE_MAX * k / b))


def bound_water_shares(omega, params: CellWallParameters | None = None):
    """``(ω_b^H, ω_b^L)``: bound water held by hemicelluloses (2.6/3.6) and lignin (1/3.6), mass fractions."""
    p = params or CellWallParameters()
    total = p.water_parts_hemicellulose + p.water_parts_lignin
    wb = bound_water(omega, p)
    return wb * p.water_parts_hemicellulose / total, wb * p.water_parts_lignin / total


def sites_occupied(omega, params: CellWallParameters | None = None):
    """``(u_H, u_L)``: the portion of each polymer's water-responsive sites that hold water.

    ``"sites"`` (default): u_b^i = ω_b^i(ω)/ω_b^i(ω_FSP) = ω_b/b, from 0 (dry) to 1 (fibre
    saturation). ``"literal"``: u_b^i = ω_b^i (the source read literally; at most 2.6·b/3.6 ≈ 0.14).

    Parameters
    ----------
    omega
        Moisture content, mass fraction, 0 ≤ ω ≤ 0.30.
    """
    p = params or CellWallParameters()
    if p.moisture_model == "literal":
        return bound_water_shares(omega, p)
    u = bound_water(omega, p) / p.bound_water_b
    return u, u


def cave_factor_hemicellulose(u, params: CellWallParameters | None = None):
    """α^H(u) = h (0.1 + 0.9 (1 − u)) / (1 + a): 3 dry and 0.3 saturated with the default h = 6, a = 1."""
    p = params or CellWallParameters()
    return p.cave_h * (0.1 + 0.9 * (1.0 - np.asarray(u, dtype=float))) / (1.0 + p.cave_a)


def cave_factor_lignin(u, params: CellWallParameters | None = None):
    """α^L(u) = (1 + 2 (1 − u)) / (1 + a): 1.5 dry and 0.5 saturated with the default a = 1."""
    p = params or CellWallParameters()
    return (1.0 + 2.0 * (1.0 - np.asarray(u, dtype=float))) / (1.0 + p.cave_a)


def constituent_moduli(moisture: float, red: float, params: CellWallParameters | None = None
                       ) -> dict[str, HillModuli]:
    """Hill moduli (MPa) of cellulose, hemicellulose and lignin at moisture ω and lignin factor ``red``.

    Parameters
    ----------
    moisture
        ω, mass fraction, 0–0.30. Cellulose does not take up water (docs/theory.md §2).
    red
        Lignin reduction factor, 0 < red ≤ 1 (1 = intact, 0.2 = strongly delignified); it
        multiplies the lignin stiffness.

    Returns
    -------
    dict
        ``{"cellulose": HillModuli, "hemicellulose": ..., "lignin": ...}``.
    """
    p = params or CellWallParameters()
    omega = check_moisture(moisture)
    red = check_red(red)
    u_h, u_l = sites_occupied(omega, p)
    dry = {name: HillModuli.from_stiffness(p.constituent_stiffness_mpa(name))
           for name in ("cellulose", "hemicellulose", "lignin")}
    return {"cellulose": dry["cellulose"],
            "hemicellulose": dry["hemicellulose"].scaled(float(cave_factor_hemicellulose(u_h, p))),
            "lignin": dry["lignin"].scaled(red * float(cave_factor_lignin(u_l, p)))}


def constituent_stiffness(name: str, moisture: float, red: float,
                          params: CellWallParameters | None = None) -> np.ndarray:
    """6 × 6 stiffness (MPa, Voigt 11, 22, 33, 23, 13, 12; 1 = fibre) of one constituent at ω and ``red``.

    Rebuilt from Hill's moduli, so C44 = m (6.5 GPa for dry cellulose, not the listed 6.6).

    Parameters
    ----------
    name
        ``"cellulose"``, ``"hemicellulose"`` or ``"lignin"``.
    moisture
        ω, mass fraction, 0–0.30.
    red
        Lignin reduction factor, 0 < red ≤ 1.
    """
    moduli = constituent_moduli(moisture, red, params)
    if name not in moduli:
        raise InputError(f"unknown constituent {name!r}; allowed: {', '.join(moduli)}")
    return moduli[name].stiffness()
