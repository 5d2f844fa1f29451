"""The deformation of the P2 triangle at given points in C (``kinematics.c``).

Every few steps of a crushed section the health checks need det F at the quadrature points and the
nodes of every cell, and every refresh of the increment needs FᵀF at the quadrature points of
every cell and how far it moved since each cell's last evaluation
(:class:`dolfdens.solvers.element_tangent.ElementTangents`). Both come from the nodal
displacements and the reference gradients of the shape functions, which never change: F = I +
Σ_a u_a ⊗ ∂N_a/∂X. A dolfinx Expression of UFL's ``det(I + grad u)`` evaluates the same (the
tests compare them) but tabulates the element at every call. The numpy code in
:mod:`dolfdens.solvers.diagnostics` and :mod:`dolfdens.solvers.element_tangent` stays the
reference and the fallback. Units: µm.
"""
from __future__ import annotations

import numpy as np

from dolfdens.native.loader import NativeKernelUnavailable, checked_pointer, load

#: The kernel's name: ``kinematics.c`` with its declarations in ``kinematics.h``.
KERNEL = "kinematics"


class CompiledKinematics:
    """det F and FᵀF of the P2 triangle at given points from the nodal displacements, compiled."""

    def __init__(self, module):
        self._lib, self._ffi = module.lib, module.ffi

    @classmethod
    def load(cls) -> "CompiledKinematics":
        """The compiled kernel; raises :class:`NativeKernelUnavailable` if it cannot be built."""
        return cls(load(KERNEL))

    def jacobians(self, gradients: np.ndarray, displacement: np.ndarray) -> np.ndarray:
        """det F (n, q) at the points of ∂N/∂X ``gradients`` (n, q, 6, 2) for the cells' nodal
        ``displacement`` (n, 6, 2) (µm)."""
        n, q = gradients.shape[:2]
        out = np.empty((n, q))
        ffi = self._ffi
        self._lib.deformation_jacobians(
            n, q, checked_pointer(ffi, gradients, np.float64, (n, q, 6, 2), "gradients"),
            checked_pointer(ffi, displacement, np.float64, (n, 6, 2), "displacement"),
            checked_pointer(ffi, out, np.float64, (n, q), "jacobians"))
        return out

    def cauchy_green_drift(self, gradients: np.ndarray, displacement: np.ndarray, before: np.ndarray,
                           after: np.ndarray) -> np.ndarray:
        """FᵀF into ``after`` (n, q, 3) as [C11, C22, C12], F = I + Σ_a u_a ⊗ ∂N_a/∂X from ∂N/∂X
        ``gradients`` (n, ≥ q, 6, 2; the first q points of each cell are read) and the cells' nodal
        ``displacement`` (n, 6, 2) (µm); returns each cell's largest
        :func:`~dolfdens.solvers.element_tangent.relative_change` from ``before`` (n, q, 3) over
        its points — NaN if a point has one."""
        n, q = before.shape[:2]
        stride = gradients.shape[1] if gradients.ndim == 4 else -1
        if stride < q:
            raise TypeError(f"gradients: expected (n, ≥ {q}, 6, 2) for {q} points a cell, got shape {gradients.shape}")
        drift = np.empty(n)
        ffi = self._ffi
        self._lib.cauchy_green_drift(
            n, q, stride, checked_pointer(ffi, gradients, np.float64, (n, stride, 6, 2), "gradients"),
            checked_pointer(ffi, displacement, np.float64, (n, 6, 2), "displacement"),
            checked_pointer(ffi, before, np.float64, (n, q, 3), "before"),
            checked_pointer(ffi, after, np.float64, (n, q, 3), "after"),
            checked_pointer(ffi, drift, np.float64, (n,), "drift"))
        return drift


__all__ = ["CompiledKinematics", "NativeKernelUnavailable"]
