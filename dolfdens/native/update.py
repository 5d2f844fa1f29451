"""The central-difference update in C (``central_difference.c``).

One pass per array instead of numpy's six and two, the same element-wise operations in the same
order, so the same bits as the numpy form of :mod:`dolfdens.solvers.explicit` (the tests compare
them). Units: µm, s, µN, kg.
"""
from __future__ import annotations

import numpy as np

from dolfdens.native.loader import NativeKernelUnavailable, double_pointers, load

#: The kernel's name: ``central_difference.c`` with its declarations in ``central_difference.h``.
KERNEL = "central_difference"


class CompiledUpdate:
    """The velocity and position updates of the central-difference step, compiled."""

    def __init__(self, module):
        self._lib, self._ffi = module.lib, module.ffi

    @classmethod
    def load(cls) -> "CompiledUpdate":
        """The compiled update; raises :class:`NativeKernelUnavailable` if it cannot be built."""
        return cls(load(KERNEL))

    def velocity(self, force: np.ndarray, inverse_mass: np.ndarray, half_increment: float, velocity: np.ndarray,
                 velocity_mid: np.ndarray) -> None:
        """v_mid = f m⁻¹ h + v and v ← 2 v_mid − v (as (−v + v_mid) + v_mid), in place (h in s)."""
        f, m, v, v_mid = double_pointers(self._ffi, force, inverse_mass, velocity, velocity_mid)
        self._lib.velocity_update(velocity.size, f, m, float(half_increment), v, v_mid)

    def position(self, velocity: np.ndarray, increment: float, displacement: np.ndarray) -> None:
        """u ← u + v Δt in place (Δt in s)."""
        v, u = double_pointers(self._ffi, velocity, displacement)
        self._lib.position_update(displacement.size, v, float(increment), u)


__all__ = ["CompiledUpdate", "NativeKernelUnavailable"]
