"""Penalty self-contact in C (``self_contact.c``): the pair search, and projection, gap, force and its scatter in one pass.

:class:`dolfdens.contact.penalty.SelfContact` does per step, over its candidate (slave node,
segment) pairs, a closest-point projection on the quadratic segments, the contact conditions, the
choice of one master per slave and the scatter of the penalty forces to the slave and the
segment's nodes. In numpy that is some twenty whole-array passes and a sort; this kernel does it
in one loop over the pairs, in the same arithmetic order, so the two agree to round-off (the tests
compare them on overlapping states). The numpy code stays the reference and the fallback.

The pair search (:meth:`CompiledSelfContact.pairs`) bins the segment centres on a uniform grid
(:func:`centre_grid`) and looks in the 3 × 3 cells around each slave, with the loop-distance and
reference-gap filters of :meth:`dolfdens.contact.penalty.SelfContact.search` in the same pass; its
reference there is a k-d tree query (scipy) and numpy filters, which give the same pairs in the
same order.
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


#: A search grid has at most this many cells per segment (its cells grow beyond the search radius
#: when the radius is small against the spread of the segments).
GRID_CELLS_PER_SEGMENT = 4


def centre_grid(centres: np.ndarray, radius: float) -> tuple[float, float, float, int, int, np.ndarray, np.ndarray]:
    """A uniform grid over the segment ``centres`` (n, 2) with cells no smaller than ``radius`` (µm).

    Returns the grid's origin (x₀, y₀), cell size, cells along x and y, and the segments binned:
    the cell of ``cell_segments[cell_start[c]:cell_start[c + 1]]`` is c = i_y n_x + i_x, with
    i = ⌊(x − x₀)/cell⌋ — the same floor the kernel takes for the slaves.
    """
    n_segments = len(centres)
    low = centres.min(axis=0) if n_segments else np.zeros(2)
    span = (centres.max(axis=0) - low) if n_segments else np.zeros(2)
    cell = max(float(radius), float(np.sqrt(span[0] * span[1] / max(GRID_CELLS_PER_SEGMENT * n_segments, 1))),
               float(span.max()) * 1e-9, 1e-300)
    nx, ny = (int(np.floor(extent / cell)) + 1 for extent in span)
    index = np.floor((centres - low) / cell).astype(np.int64)
    np.clip(index[:, 0], 0, nx - 1, out=index[:, 0])
    np.clip(index[:, 1], 0, ny - 1, out=index[:, 1])
    key = index[:, 1] * nx + index[:, 0]
    cell_segments = np.argsort(key, kind="stable").astype(np.int64)
    cell_start = np.zeros(nx * ny + 1, dtype=np.int64)
    np.cumsum(np.bincount(key, minlength=nx * ny), out=cell_start[1:])
    return float(low[0]), float(low[1]), cell, nx, ny, cell_start, cell_segments


class CompiledSelfContact:
    """The per-step work of self-contact, compiled (:func:`load` builds it)."""

    def __init__(self, module):
        self._lib, self._ffi = module.lib, module.ffi
        self._pair_capacity = 1024  # room for the pairs of a search, grown to the last search's need

    @classmethod
    def load(cls) -> "CompiledSelfContact":
        """The compiled kernel; raises :class:`NativeKernelUnavailable` if it cannot be built."""
        return cls(load(KERNEL))

    def pairs(self, slaves: np.ndarray, positions: np.ndarray, centres: np.ndarray, reference: np.ndarray,
              segments: np.ndarray, radius: float, loop: np.ndarray, loop_position: np.ndarray,
              loop_length: np.ndarray, exclusion: float, thickness: np.ndarray, iterations: int,
              end_tolerance: float) -> tuple[np.ndarray, np.ndarray]:
        """The candidate (slave node, segment) pairs: centres within ``radius`` (µm) of the slave, filtered.

        ``positions`` and ``reference`` are the surface nodes' current and reference positions
        (n_nodes, 2), µm, ``centres`` the segments' centres (the mean of their three nodes); ``loop``, ``loop_position``, ``loop_length`` the surface's loops (in
        half-segments); pairs within 2 ``exclusion`` half-segments along a loop are left out, and so
        are pairs whose node lies just behind the segment in the reference (gap in (−2 ``thickness``,
        0), µm). Returns the pairs' nodes and segments, grouped by slave in the order of ``slaves``,
        each slave's segments ascending.
        """
        n_nodes, n_segments = len(positions), len(segments)
        _check(slaves, np.int64, (len(slaves),), "slaves")
        _check(positions, np.float64, (n_nodes, 2), "positions")
        _check(reference, np.float64, (n_nodes, 2), "reference")
        _check(segments, np.int64, (n_segments, 3), "segments")
        _check(loop, np.int64, (n_nodes,), "loop")
        _check(loop_position, np.int64, (n_nodes,), "loop_position")
        _check(loop_length, np.int64, (len(loop_length),), "loop_length")
        _check(thickness, np.float64, (n_segments,), "thickness")
        _check(centres, np.float64, (n_segments, 2), "centres")
        x0, y0, cell, nx, ny, cell_start, cell_segments = centre_grid(centres, radius)
        ffi = self._ffi
        cast = lambda kind, a: ffi.cast(kind, a.ctypes.data)  # noqa: E731
        capacity = self._pair_capacity
        while True:
            pair_nodes = np.empty(capacity, dtype=np.int64)
            pair_segments = np.empty(capacity, dtype=np.int64)
            count = self._lib.self_contact_pairs(
                len(slaves), cast("int64_t *", slaves), cast("double *", positions), cast("double *", reference),
                cast("int64_t *", segments), cast("double *", centres), float(radius), x0, y0, cell, nx, ny,
                cast("int64_t *", cell_start), cast("int64_t *", cell_segments), cast("int64_t *", loop),
                cast("int64_t *", loop_position), cast("int64_t *", loop_length), float(exclusion),
                cast("double *", thickness), int(iterations), float(end_tolerance), capacity,
                cast("int64_t *", pair_nodes), cast("int64_t *", pair_segments))
            if count <= capacity:
                break
            capacity = int(1.5 * count) + 1024
        self._pair_capacity = max(capacity, 1024)
        return pair_nodes[:count].copy(), pair_segments[:count].copy()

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
