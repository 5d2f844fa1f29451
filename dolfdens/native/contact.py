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

from dolfdens.native.loader import NativeKernelUnavailable, checked_pointer, load

#: The kernel's name: ``self_contact.c`` with its declarations in ``self_contact.h``.
KERNEL = "self_contact"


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
        ffi, i64, f64 = self._ffi, np.int64, np.float64
        slaves_p = checked_pointer(ffi, slaves, i64, (len(slaves),), "slaves")
        positions_p = checked_pointer(ffi, positions, f64, (n_nodes, 2), "positions")
        reference_p = checked_pointer(ffi, reference, f64, (n_nodes, 2), "reference")
        segments_p = checked_pointer(ffi, segments, i64, (n_segments, 3), "segments")
        loop_p = checked_pointer(ffi, loop, i64, (n_nodes,), "loop")
        loop_position_p = checked_pointer(ffi, loop_position, i64, (n_nodes,), "loop_position")
        loop_length_p = checked_pointer(ffi, loop_length, i64, (len(loop_length),), "loop_length")
        thickness_p = checked_pointer(ffi, thickness, f64, (n_segments,), "thickness")
        centres_p = checked_pointer(ffi, centres, f64, (n_segments, 2), "centres")
        x0, y0, cell, nx, ny, cell_start, cell_segments = centre_grid(centres, radius)
        cell_start_p = checked_pointer(ffi, cell_start, i64, cell_start.shape, "cell_start")
        cell_segments_p = checked_pointer(ffi, cell_segments, i64, cell_segments.shape, "cell_segments")
        capacity = self._pair_capacity
        while True:
            pair_nodes = np.empty(capacity, dtype=np.int64)
            pair_segments = np.empty(capacity, dtype=np.int64)
            count = self._lib.self_contact_pairs(
                len(slaves), slaves_p, positions_p, reference_p, segments_p, centres_p, float(radius),
                x0, y0, cell, nx, ny, cell_start_p, cell_segments_p, loop_p, loop_position_p, loop_length_p,
                float(exclusion), thickness_p, int(iterations), float(end_tolerance), capacity,
                checked_pointer(ffi, pair_nodes, i64, (capacity,), "pair_nodes"),
                checked_pointer(ffi, pair_segments, i64, (capacity,), "pair_segments"))
            if count <= capacity:
                break
            capacity = int(1.5 * count) + 1024
        self._pair_capacity = max(capacity, 1024)
        return pair_nodes[:count].copy(), pair_segments[:count].copy()

    def forces(self, pair_nodes: np.ndarray, pair_segments: np.ndarray, segments: np.ndarray,
               segment_next: np.ndarray, segment_previous: np.ndarray, positions: np.ndarray,
               penalty: np.ndarray, depth: np.ndarray, node_faces: np.ndarray, node_face_xi: np.ndarray,
               facing_cosine: float, end_tolerance: float, iterations: int, engaged: np.ndarray,
               engagement_step: np.ndarray, retreat_factor: np.ndarray, displacement: np.ndarray,
               damping: np.ndarray, inverse_dt: float,
               forces: np.ndarray, engaged_out: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, int]:
        """Add the contact forces (µN) of the candidate pairs into ``forces`` (n_nodes, 2).

        ``pair_nodes`` must list each slave's pairs consecutively; ``segment_next`` and
        ``segment_previous`` are each segment's neighbours at its B and A ends (−1: none), for the
        contacts with a corner (:func:`dolfdens.contact.projection.corner_projection`). With a the slave's approach to
        its master point since the last call (from ``displacement``, each node's (n_nodes, 2)
        displacement since then, µm), the depth a slave's force acts on is max(min(−gap, ``engaged``
        + ``engagement_step`` + 2 max(a, 0) + ``retreat_factor`` min(a, 0)), 0) (µm;
        ``engagement_step`` per node, the growth its hold may take at this call; ``retreat_factor``
        per node, how many times a retreat its hold gives back); it is written into ``engaged_out`` (entries of
        slaves without contact are left as they come). The normal force is max(k d + c a Δt⁻¹, 0)
        with ``damping`` c per node (µN·s/µm) and ``inverse_dt`` 1/Δt of the last increment (1/s).
        Returns the active slaves, their gaps (µm, negative), the penalty energy ½ Σ k d² (pJ) and
        how many slaves' depths were held back.
        """
        n_nodes, n_pairs, n_segments = len(positions), len(pair_nodes), len(segments)
        ffi, i64, f64 = self._ffi, np.int64, np.float64
        active_nodes = np.empty(n_pairs, dtype=np.int64)
        active_gaps = np.empty(n_pairs)
        energy = np.zeros(1)
        engaging = np.zeros(1, dtype=np.int64)
        n_active = self._lib.self_contact_forces(
            n_pairs, checked_pointer(ffi, pair_nodes, i64, (n_pairs,), "pair_nodes"),
            checked_pointer(ffi, pair_segments, i64, (n_pairs,), "pair_segments"),
            checked_pointer(ffi, segments, i64, (n_segments, 3), "segments"),
            checked_pointer(ffi, segment_next, i64, (n_segments,), "segment_next"),
            checked_pointer(ffi, segment_previous, i64, (n_segments,), "segment_previous"),
            checked_pointer(ffi, positions, f64, (n_nodes, 2), "positions"),
            checked_pointer(ffi, penalty, f64, (n_nodes,), "penalty"),
            checked_pointer(ffi, depth, f64, (n_segments,), "depth"),
            checked_pointer(ffi, node_faces, i64, (n_nodes, 2), "node_faces"),
            checked_pointer(ffi, node_face_xi, f64, (n_nodes, 2), "node_face_xi"),
            float(facing_cosine), float(end_tolerance), int(iterations),
            checked_pointer(ffi, engaged, f64, (n_nodes,), "engaged"),
            checked_pointer(ffi, engagement_step, f64, (n_nodes,), "engagement_step"),
            checked_pointer(ffi, retreat_factor, f64, (n_nodes,), "retreat_factor"),
            checked_pointer(ffi, displacement, f64, (n_nodes, 2), "displacement"),
            checked_pointer(ffi, damping, f64, (n_nodes,), "damping"), float(inverse_dt),
            checked_pointer(ffi, forces, f64, (n_nodes, 2), "forces"),
            checked_pointer(ffi, engaged_out, f64, (n_nodes,), "engaged_out"),
            checked_pointer(ffi, active_nodes, i64, (n_pairs,), "active_nodes"),
            checked_pointer(ffi, active_gaps, f64, (n_pairs,), "active_gaps"),
            checked_pointer(ffi, energy, f64, (1,), "energy"),
            checked_pointer(ffi, engaging, i64, (1,), "engaging"))
        return active_nodes[:n_active].copy(), active_gaps[:n_active].copy(), float(energy[0]), int(engaging[0])


__all__ = ["CompiledSelfContact", "NativeKernelUnavailable"]
