"""Penalty self-contact in C (``self_contact.c``): projection, gap, force and its scatter in one pass.

:class:`dolfdens.contact.penalty.SelfContact` does per step, over its candidate (slave node,
segment) pairs, a closest-point projection on the quadratic segments, the contact conditions, the
choice of one master per slave and the scatter of the penalty forces to the slave and the
segment's nodes. In numpy that is some twenty whole-array passes and a sort; this kernel does it
in one loop over the pairs, in the same arithmetic order, so the two agree to round-off (the tests
compare them on overlapping states). The numpy code stays the reference and the fallback.
Units: µm, µN/µm, µN, pJ.
"""
from __future__ import annotations

import numpy as np

from dolfdens.native.loader import NativeKernelUnavailable, load

#: The kernel's name: ``self_contact.c`` with its declarations in ``self_contact.h``.
KERNEL = "self_contact"


def _check(array: np.ndarray, dtype, shape: tuple, name: str) -> None:
    if array.dtype != dtype or not array.flags.c_contiguous or array.shape != shape:
        raise TypeError(f"{name}: expected a contiguous {np.dtype(dtype).name} array of shape {shape}, "
                        f"got {array.dtype} {array.shape}")


class CompiledSelfContact:
    """The per-step work of self-contact, compiled (:func:`load` builds it)."""

    def __init__(self, module):
        self._lib, self._ffi = module.lib, module.ffi

    @classmethod
    def load(cls) -> "CompiledSelfContact":
        """The compiled kernel; raises :class:`NativeKernelUnavailable` if it cannot be built."""
        return cls(load(KERNEL))

    def forces(self, pair_nodes: np.ndarray, pair_segments: np.ndarray, segments: np.ndarray, positions: np.ndarray,
               penalty: np.ndarray, depth: np.ndarray, node_faces: np.ndarray, node_face_xi: np.ndarray,
               facing_cosine: float, end_tolerance: float, iterations: int, engaged: np.ndarray,
               engagement_step: np.ndarray, displacement: np.ndarray, damping: np.ndarray, inverse_dt: float,
               forces: np.ndarray, engaged_out: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, int]:
        """Add the contact forces (µN) of the candidate pairs into ``forces`` (n_nodes, 2).

        ``pair_nodes`` must list each slave's pairs consecutively. With a the slave's approach to
        its master point since the last call (from ``displacement``, each node's (n_nodes, 2)
        displacement since then, µm), the depth a slave's force acts on is min(−gap, ``engaged`` +
        ``engagement_step`` + 2 max(a, 0)) (µm); it is written into ``engaged_out`` (entries of
        slaves without contact are left as they come). The normal force is max(k d + c a Δt⁻¹, 0)
        with ``damping`` c per node (µN·s/µm) and ``inverse_dt`` 1/Δt of the last increment (1/s).
        Returns the active slaves, their gaps (µm, negative), the penalty energy ½ Σ k d² (pJ) and
        how many slaves' depths were held back.
        """
        n_nodes, n_pairs = len(positions), len(pair_nodes)
        _check(pair_nodes, np.int64, (n_pairs,), "pair_nodes")
        _check(pair_segments, np.int64, (n_pairs,), "pair_segments")
        _check(segments, np.int64, (len(segments), 3), "segments")
        _check(positions, np.float64, (n_nodes, 2), "positions")
        _check(penalty, np.float64, (n_nodes,), "penalty")
        _check(depth, np.float64, (len(segments),), "depth")
        _check(node_faces, np.int64, (n_nodes, 2), "node_faces")
        _check(node_face_xi, np.float64, (n_nodes, 2), "node_face_xi")
        _check(engaged, np.float64, (n_nodes,), "engaged")
        _check(engagement_step, np.float64, (n_nodes,), "engagement_step")
        _check(displacement, np.float64, (n_nodes, 2), "displacement")
        _check(damping, np.float64, (n_nodes,), "damping")
        _check(forces, np.float64, (n_nodes, 2), "forces")
        _check(engaged_out, np.float64, (n_nodes,), "engaged_out")
        active_nodes = np.empty(n_pairs, dtype=np.int64)
        active_gaps = np.empty(n_pairs)
        energy = np.zeros(1)
        engaging = np.zeros(1, dtype=np.int64)
        ffi = self._ffi
        cast = lambda kind, a: ffi.cast(kind, a.ctypes.data)  # noqa: E731
        n_active = self._lib.self_contact_forces(
            n_pairs, cast("int64_t *", pair_nodes), cast("int64_t *", pair_segments), cast("int64_t *", segments),
            cast("double *", positions), cast("double *", penalty), cast("double *", depth),
            cast("int64_t *", node_faces), cast("double *", node_face_xi), float(facing_cosine), float(end_tolerance),
            int(iterations), cast("double *", engaged), cast("double *", engagement_step),
            cast("double *", displacement), cast("double *", damping), float(inverse_dt), cast("double *", forces),
            cast("double *", engaged_out), cast("int64_t *", active_nodes), cast("double *", active_gaps),
            cast("double *", energy), cast("int64_t *", engaging))
        return active_nodes[:n_active].copy(), active_gaps[:n_active].copy(), float(energy[0]), int(engaging[0])


__all__ = ["CompiledSelfContact", "NativeKernelUnavailable"]
