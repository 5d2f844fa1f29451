"""Halpin–Tsai estimates of a unidirectional fibre composite, in Hill's moduli (docs/theory.md §2).

``P = P_m (1 + ζ η v_f) / (1 − η v_f)`` with ``η = (P_f/P_m − 1)/(P_f/P_m + ζ)``
(Halpin & Kardos 1976, Polym. Eng. Sci. 16, 344), applied to the transverse Hill moduli with the
reinforcement factors of docs/theory.md §2:

* k (plane-strain bulk): ζ = m_m / k_m — this is exactly Hill's (1964) and Hashin's composite
  cylinder result ``k = k_m + v_f / (1/(k_f − k_m) + v_m/(k_m + m_m))``;
* m (transverse shear G_⊥): ζ = (k_m/m_m) / (k_m/m_m + 2) — this is Hashin's (1965) lower bound
  ``m = m_m + v_f / (1/(m_f − m_m) + (k_m + 2 m_m) v_m / (2 m_m (k_m + m_m)))``;
* p (axial shear G_∥): ζ = 1 — exactly Hashin's composite-cylinder G_∥;
* E_∥ = n − l²/k and ν_∥ = l/(2k) by the rule of mixtures (ζ → ∞);

then ``l = 2 k ν_∥`` and ``n = E_∥ + l²/k`` close the set. Working in Hill's moduli rather than in
(E_⊥, ν_⊥) keeps every result positive definite and monotone in the phase moduli (docs/theory.md §2 explains
why closing with ν_⊥ = E_⊥/(2G_⊥) − 1 does not).
"""
from __future__ import annotations

import numpy as np

from dolfdens.errors import InputError
from dolfdens.micromechanics.constituents import HillModuli


def halpin_tsai(fibre, matrix, volume_fraction, zeta):
    """Halpin–Tsai estimate of one modulus (any unit, arrays broadcast).

    Parameters
    ----------
    fibre, matrix
        The modulus P_f of the fibre and P_m of the matrix (> 0, same unit).
    volume_fraction
        Fibre volume fraction v_f in [0, 1].
    zeta
        Reinforcement factor ζ > 0.

    Returns
    -------
    numpy.ndarray
        ``P_m (1 + ζ η v_f) / (1 − η v_f)``, ``η = (P_f/P_m − 1) / (P_f/P_m + ζ)``; equals P_m at
        v_f = 0 and P_f at v_f = 1.
    """
    fibre, matrix, v, zeta = (np.asarray(x, dtype=float) for x in (fibre, matrix, volume_fraction, zeta))
    ratio = fibre / matrix
    eta = (ratio - 1.0) / (ratio + zeta)
    return matrix * (1.0 + zeta * eta * v) / (1.0 - eta * v)


def unidirectional_composite(fibre: HillModuli, matrix: HillModuli, volume_fraction) -> HillModuli:
    """Hill moduli (MPa) of aligned fibres in a matrix, both transversely isotropic about axis 1.

    Parameters
    ----------
    fibre, matrix
        Hill moduli of the phases (MPa).
    volume_fraction
        Fibre volume fraction v_f in [0, 1].

    Returns
    -------
    HillModuli
        The composite, with the factors ζ of docs/theory.md §2 (module docstring).
    """
    v = np.asarray(volume_fraction, dtype=float)
    if np.any(v < 0.0) or np.any(v > 1.0) or not np.all(np.isfinite(v)):
        raise InputError(f"fibre volume fraction must lie in [0, 1], got {volume_fraction!r}")
    k = halpin_tsai(fibre.k, matrix.k, v, matrix.m / matrix.k)
    ratio = matrix.k / matrix.m
    m = halpin_tsai(fibre.m, matrix.m, v, ratio / (ratio + 2.0))
    p = halpin_tsai(fibre.p, matrix.p, v, 1.0)
    axial_young = v * fibre.axial_young + (1.0 - v) * matrix.axial_young
    axial_poisson = v * fibre.axial_poisson + (1.0 - v) * matrix.axial_poisson
    l = 2.0 * k * axial_poisson
    return HillModuli(n=axial_young + l ** 2 / k, l=l, k=k, m=m, p=p)


def two_step_composite(cellulose: HillModuli, hemicellulose: HillModuli, lignin: HillModuli,
                       fractions) -> HillModuli:
    """The layer composite of docs/theory.md §2: cellulose in hemicellulose, then that aggregate in lignin.

    Parameters
    ----------
    cellulose, hemicellulose, lignin
        Hill moduli of the constituents at the current moisture and ``red`` (MPa).
    fractions
        Volume fractions (C, H, L) as numbers in [0, 1] adding up to 1.

    Returns
    -------
    HillModuli
        Step 1: fibres v_f = C/(C + H) in hemicellulose (the microfibril aggregate); step 2: the
        aggregate, v_f = C + H, in lignin.
    """
    c, h, l = (float(f) for f in fractions)
    if min(c, h, l) < 0 or abs(c + h + l - 1.0) > 1e-9 or c + h <= 0:
        raise InputError(f"volume fractions (C, H, L) = {fractions!r} must be ≥ 0, add up to 1 and have C + H > 0")
    aggregate = unidirectional_composite(cellulose, hemicellulose, c / (c + h))
    return unidirectional_composite(aggregate, lignin, c + h)
