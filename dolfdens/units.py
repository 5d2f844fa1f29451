"""The one unit system of dolfdens (docs/theory.md §1) and the conversions into it.

Internal units
--------------
======================  =================  ==========================================
quantity                unit               why
======================  =================  ==========================================
length                  µm                 cell walls are a few µm thick
time                    s
stress, stiffness       MPa                = µN/µm²
force                   µN                 MPa · µm²
energy, work            pJ                 µN · µm
mass                    kg                 µN · s²/µm = 1e-6 N s² / 1e-6 m = 1 kg
density                 kg/µm³             1 kg/m³ = 1e-18 kg/µm³
temperature             °C
moisture content ω      mass fraction      0.24 means 24 %
======================  =================  ==========================================

The model is plane strain with a unit out-of-plane thickness of 1 µm: every force is in µN
and every energy in pJ *per µm of depth*.

Users enter density in kg/m³ and stiffness in GPa, as they write them; they are converted
once, at the boundary, with the functions below.
"""
from __future__ import annotations

import re

from dolfdens.errors import InputError

LENGTH = "µm"
TIME = "s"
STRESS = "MPa"
FORCE = "µN"
ENERGY = "pJ"
MASS = "kg"
DENSITY = "kg/µm³"
TEMPERATURE = "°C"

#: Out-of-plane thickness of the plane-strain model, µm (docs/theory.md §1).
OUT_OF_PLANE_THICKNESS_UM = 1.0

#: Density conversion factor: kg/m³ → kg/µm³.
KG_PER_M3_TO_INTERNAL = 1.0e-18
#: Stress conversion factor: GPa → MPa.
GPA_TO_MPA = 1.0e3
#: Stress conversion factor: kPa → MPa.
KPA_TO_MPA = 1.0e-3


def density_to_internal(density_kg_per_m3: float) -> float:
    """Convert a density from kg/m³ (as users write it) to the internal kg/µm³.

    >>> density_to_internal(1500.0)
    1.5e-15
    """
    if not density_kg_per_m3 > 0.0:
        raise InputError(f"density must be positive (kg/m³), got {density_kg_per_m3!r}")
    return float(density_kg_per_m3) * KG_PER_M3_TO_INTERNAL


def density_from_internal(density_internal: float) -> float:
    """Convert a density from kg/µm³ back to kg/m³."""
    return float(density_internal) / KG_PER_M3_TO_INTERNAL


def gpa_to_mpa(value):
    """Stiffness or stress from GPa to the internal MPa (works on numbers and arrays)."""
    return value * GPA_TO_MPA


def mpa_to_gpa(value):
    """Stiffness or stress from the internal MPa to GPa (works on numbers and arrays)."""
    return value / GPA_TO_MPA


_FRACTION_RE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(%?)\s*$")


def parse_fraction(text: str | float | int, name: str = "value") -> float:
    """Read a fraction written either as ``0.24`` or as ``24%``.

    Parameters
    ----------
    text
        The user's input: a number (taken as a fraction) or a string, optionally ending in ``%``.
    name
        The name of the quantity, for the error message.

    Returns
    -------
    float
        The fraction (``"24%"`` → 0.24).

    Raises
    ------
    InputError
        When the input is not a number or a percentage (a ``ValueError``).
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        return float(text)
    match = _FRACTION_RE.match(str(text))
    if match is None:
        raise InputError(f"{name}: cannot read {text!r}; write a fraction such as 0.24 or a percentage such as 24%")
    number = float(match.group(1))
    return number / 100.0 if match.group(2) == "%" else number


#: Fibre saturation point of the moisture model (docs/theory.md §2): the largest moisture content accepted.
MOISTURE_MAX = 0.30


def parse_moisture(text: str | float | int) -> float:
    """Read a moisture content ω (``0.12`` or ``12%``) and check it lies in 0–30 % (docs/theory.md §2).

    Returns
    -------
    float
        ω as a mass fraction.
    """
    omega = parse_fraction(text, "moisture")
    check_moisture(omega)
    return omega


def check_moisture(omega: float) -> None:
    """Refuse a moisture content outside 0 ≤ ω ≤ 0.30 (the fibre saturation point), naming it."""
    if not (0.0 <= omega <= MOISTURE_MAX + 1e-12):
        raise InputError(
            f"moisture content ω = {omega!r} ({100 * omega:g} %) is outside the model's range "
            f"0–{100 * MOISTURE_MAX:g} % (0 to the fibre saturation point, docs/theory.md §2)")


def check_red(red: float) -> None:
    """Refuse a lignin reduction factor outside 0 < red ≤ 1 (1 = intact, 0.2 = strongly delignified)."""
    if not (0.0 < red <= 1.0):
        raise InputError(f"lignin reduction factor red = {red!r} must lie in (0, 1] (1 = intact lignin)")
