"""The element estimate of the stable increment in C (``element_tangent.c``).

At a refresh of the increment in a crushed section thousands of cells a rank have drifted and
need their λ_max(M_e⁻¹ K_e) again (:class:`dolfdens.solvers.element_tangent.ElementTangents`). In
numpy that is a batched assembly of K_e = Σ_q w_q B_qᵀ A_q B_q through a dense B with half its
entries zero, and LAPACK's full eigen-decomposition of each 12 × 12 matrix for its largest
eigenvalue — 37 ms per 1000 cells. This kernel assembles K_e without the zeros and finds only the
largest eigenvalue: a Householder reduction to tridiagonal form and bisection on its Sturm sequence,
which returns the upper end of a bracket 10⁻¹² of λ_max wide, so the value is never below the
largest eigenvalue, to the round-off of the reduction (a few ulps of the matrix's norm): the
increment errs on the safe side. The numpy code stays the reference and the
fallback; the tests compare the two. Units: µm, MPa, kg, 1/s².
"""
from __future__ import annotations

import numpy as np

from dolfdens.native.loader import NativeKernelUnavailable, checked_pointer, load

#: The kernel's name: ``element_tangent.c`` with its declarations in ``element_tangent.h``.
KERNEL = "element_tangent"


class CompiledElementTangent:
    """K_e of the P2 triangle and the largest eigenvalue of the mass-scaled K_e, compiled."""

    def __init__(self, module):
        self._lib, self._ffi = module.lib, module.ffi

    @classmethod
    def load(cls) -> "CompiledElementTangent":
        """The compiled kernel; raises :class:`NativeKernelUnavailable` if it cannot be built."""
        return cls(load(KERNEL))

    def stiffness_add(self, gradients: np.ndarray, weights: np.ndarray, elasticity: np.ndarray,
                      stiffness: np.ndarray) -> None:
        """``stiffness`` (n, 12, 12) += Σ_q w_q B_qᵀ A_q B_q, from ∂N/∂X ``gradients`` (n, q, 6, 2),
        ``weights`` (n, q) and A_iJkL ``elasticity`` (n, q, 16) — what
        :func:`dolfdens.solvers.element_tangent.element_stiffness` returns."""
        n, q = weights.shape
        ffi = self._ffi
        self._lib.element_stiffness_add(
            n, q, checked_pointer(ffi, gradients, np.float64, (n, q, 6, 2), "gradients"),
            checked_pointer(ffi, weights, np.float64, (n, q), "weights"),
            checked_pointer(ffi, elasticity, np.float64, (n, q, 16), "elasticity"),
            checked_pointer(ffi, stiffness, np.float64, (n, 12, 12), "stiffness"))

    def largest(self, stiffness: np.ndarray, inverse_sqrt_mass: np.ndarray) -> np.ndarray:
        """λ_max of D (K + Kᵀ)/2 D per cell, D = diag(``inverse_sqrt_mass``) (n, 12), never below it
        but by round-off (1/s² for K in µN/µm and masses in kg); NaN for a cell with a NaN."""
        n = len(stiffness)
        out = np.empty(n)
        ffi = self._ffi
        self._lib.largest_scaled_eigenvalue(
            n, checked_pointer(ffi, stiffness, np.float64, (n, 12, 12), "stiffness"),
            checked_pointer(ffi, inverse_sqrt_mass, np.float64, (n, 12), "inverse_sqrt_mass"),
            checked_pointer(ffi, out, np.float64, (n,), "largest"))
        return out


__all__ = ["CompiledElementTangent", "NativeKernelUnavailable"]
