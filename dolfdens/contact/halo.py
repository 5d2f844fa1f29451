"""The part of a contact surface one MPI rank works on, and the exchange of its nodes with their owners (docs/theory.md §5).

Each rank treats the surface nodes it owns as slaves. Their masters are the segments whose
centres lie within the search radius of them, on whatever rank those segments' cells live. At
each pair search a rank collects only those: the ranks exchange the bounding boxes of their
slaves grown by the search radius (four numbers a rank), every rank sends each other rank the
segments of its own cells whose centres lie in that rank's box, and the rank takes the nodes of
the segments it received (and of its own) as its frame. Between searches, every step, the owners
of the frame's other nodes (its halo) send their positions and displacements, and the contact
forces the rank computed on them go back: point-to-point messages with the ranks whose surfaces
come within the search radius, sized by the halo, not by the whole surface.

A :class:`SurfaceHalo` has the attributes the pair search and the force pass read of a surface
(``segments``, ``reference_positions``, ``loop``, ``loop_position``, ``loop_length``,
``segment_thickness``, :meth:`SurfaceHalo.loop_distance`), in its own numbering: the rank's owned
surface nodes first, in the order of :attr:`ContactSurface.owned_surface_nodes`, then the halo,
grouped by owning rank; its segments in ascending order of their numbers on the whole surface, so
that a search in the frame finds the pairs of a search of the whole surface in the same order.

Units: µm.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from mpi4py import MPI

from dolfdens.contact.surfaces import ContactSurface, loop_distance

#: Message tags of the per-step exchanges (positions out to the halo, forces back to the owners).
_FORWARD_TAG, _REVERSE_TAG = 7301, 7302


def node_owners(surface: ContactSurface) -> np.ndarray:
    """The rank that owns each surface node."""
    owners = np.empty(surface.n_nodes, dtype=np.int64)
    owners[surface.gather_order] = np.repeat(np.arange(len(surface.counts)), surface.counts)
    return owners


def alltoallv(comm: MPI.Comm, blocks: list[np.ndarray]) -> list[np.ndarray]:
    """Send ``blocks[q]`` (1-D int64) to rank q; returns the block each rank sent here. Collective."""
    send_counts = np.array([len(b) for b in blocks], dtype=np.int32)
    recv_counts = np.empty(comm.size, dtype=np.int32)
    comm.Alltoall(send_counts, recv_counts)
    send = np.concatenate(blocks).astype(np.int64) if blocks else np.zeros(0, dtype=np.int64)
    received = np.empty(int(recv_counts.sum()), dtype=np.int64)
    send_offsets = np.concatenate([[0], np.cumsum(send_counts)[:-1]]).astype(np.int32)
    recv_offsets = np.concatenate([[0], np.cumsum(recv_counts)[:-1]]).astype(np.int32)
    comm.Alltoallv([send, send_counts, send_offsets, MPI.INT64_T], [received, recv_counts, recv_offsets, MPI.INT64_T])
    return np.split(received, np.cumsum(recv_counts)[:-1])


def segments_near(surface: ContactSurface, own_centres: np.ndarray, slave_positions: np.ndarray,
                  radius: float) -> np.ndarray:
    """The segments (numbers on the whole surface, ascending) whose centres lie within ``radius`` (µm)
    of this rank's box of ``slave_positions`` (n, 2), from the segments of every rank's own cells.

    ``own_centres`` (µm) are the current centres (the mean of the three nodes) of this rank's own
    segments, :attr:`ContactSurface.own_segment_nodes`. Collective; exchanges four numbers a rank
    and the segment numbers each rank needs.
    """
    comm = surface.comm
    if len(slave_positions):
        box = np.concatenate([slave_positions.min(axis=0) - radius, slave_positions.max(axis=0) + radius])
    else:  # no slaves: a box nothing lies in
        box = np.array([np.inf, np.inf, -np.inf, -np.inf])
    boxes = np.empty((comm.size, 4))
    comm.Allgather(box, boxes)
    centres = own_centres
    first = surface.own_segment_range[0]
    blocks = []
    for low_x, low_y, high_x, high_y in boxes:
        inside = (centres[:, 0] >= low_x) & (centres[:, 0] <= high_x) & \
                 (centres[:, 1] >= low_y) & (centres[:, 1] <= high_y)
        blocks.append(first + np.flatnonzero(inside).astype(np.int64))
    return np.unique(np.concatenate(alltoallv(comm, blocks)))


@dataclasses.dataclass
class SurfaceHalo:
    """The frame of one rank: the segments near its slaves, their nodes, and who sends what.

    Attributes
    ----------
    segment_ids
        Numbers on the whole surface of the frame's segments, ascending.
    node_ids
        Surface-node numbers of the frame's nodes: the rank's owned nodes first, then the halo,
        grouped by owning rank (ascending numbers within a group).
    n_owned
        How many of them this rank owns (the slaves).
    segments
        (n_segments, 3) frame node indices of each segment (A, B, M).
    send
        (rank, indices of owned nodes) for each rank whose halo holds nodes of this one.
    receive
        (rank, first row, row past the last) of the halo block each rank sends here.
    """

    comm: MPI.Comm
    segment_ids: np.ndarray
    node_ids: np.ndarray
    n_owned: int
    segments: np.ndarray
    reference_positions: np.ndarray
    loop: np.ndarray
    loop_position: np.ndarray
    loop_length: np.ndarray
    segment_thickness: np.ndarray
    send: list[tuple[int, np.ndarray]]
    receive: list[tuple[int, int, int]]

    @property
    def n_nodes(self) -> int:
        return len(self.node_ids)

    @property
    def n_segments(self) -> int:
        return len(self.segment_ids)

    @property
    def n_halo(self) -> int:
        return self.n_nodes - self.n_owned

    def loop_distance(self, nodes: np.ndarray, segs: np.ndarray) -> np.ndarray:
        """:meth:`ContactSurface.loop_distance` in frame numbering."""
        return loop_distance(self.loop, self.loop_position, self.loop_length, self.segments, nodes, segs)

    def forward(self, owned_values: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Fill ``out`` (n_nodes, k) with per-node values: this rank's rows from ``owned_values``
        (n_owned, k), the halo's from their owners. Collective among the ranks that exchange."""
        out[: self.n_owned] = owned_values
        sent = [np.ascontiguousarray(owned_values[indices]) for _, indices in self.send]
        requests = [self.comm.Irecv(out[start:stop], source=rank, tag=_FORWARD_TAG)
                    for rank, start, stop in self.receive]
        requests += [self.comm.Isend(block, dest=rank, tag=_FORWARD_TAG)
                     for (rank, _), block in zip(self.send, sent)]
        MPI.Request.Waitall(requests)
        return out

    def reverse(self, values: np.ndarray) -> np.ndarray:
        """The owned rows (n_owned, k) of per-node ``values`` (n_nodes, k) with what other ranks
        computed on these nodes as their halo added in: the reverse of :meth:`forward`."""
        width = values.shape[1]
        received = [np.empty((len(indices), width)) for _, indices in self.send]
        requests = [self.comm.Irecv(block, source=rank, tag=_REVERSE_TAG)
                    for (rank, _), block in zip(self.send, received)]
        requests += [self.comm.Isend(np.ascontiguousarray(values[start:stop]), dest=rank, tag=_REVERSE_TAG)
                     for rank, start, stop in self.receive]
        MPI.Request.Waitall(requests)
        owned = values[: self.n_owned].copy()
        for (_, indices), block in zip(self.send, received):
            owned[indices] += block  # a rank asks for each node once: no repeated index in a block
        return owned


def build_halo(surface: ContactSurface, segment_ids: np.ndarray, owners: np.ndarray) -> SurfaceHalo:
    """The frame of ``segment_ids`` (numbers on the whole surface) and this rank's owned nodes, with
    the exchange pattern to the owners of its other nodes (``owners``: :func:`node_owners`).
    Collective; the same ``segment_ids`` give the same frame."""
    comm = surface.comm
    segment_ids = np.unique(np.asarray(segment_ids, dtype=np.int64))
    owned = surface.owned_surface_nodes
    needed = np.unique(surface.segments[segment_ids].ravel())
    halo = needed[owners[needed] != comm.rank]
    halo = halo[np.argsort(owners[halo], kind="stable")]  # grouped by owner, ascending within a group
    node_ids = np.concatenate([owned, halo]).astype(np.int64)
    # frame index of every node: owned nodes and the halo are each sorted for a searchsorted lookup
    order = np.argsort(node_ids, kind="stable")
    sorted_ids = node_ids[order]
    segments = order[np.searchsorted(sorted_ids, surface.segments[segment_ids])].reshape(-1, 3)
    halo_owners = owners[halo]
    ranks, starts = np.unique(halo_owners, return_index=True)
    stops = np.append(starts[1:], len(halo)).astype(np.int64)
    receive = [(int(r), len(owned) + int(a), len(owned) + int(b)) for r, a, b in zip(ranks, starts, stops)]
    requests = [np.zeros(0, dtype=np.int64)] * comm.size
    for rank, start, stop in receive:
        requests[rank] = node_ids[start:stop]
    asked = alltoallv(comm, requests)
    owned_order = np.argsort(owned, kind="stable")
    send = []
    for rank, ids in enumerate(asked):
        if len(ids):
            send.append((rank, owned_order[np.searchsorted(owned[owned_order], ids)].astype(np.int64)))
    return SurfaceHalo(comm, segment_ids, node_ids, len(owned), np.ascontiguousarray(segments, dtype=np.int64),
                       np.ascontiguousarray(surface.reference_positions[node_ids]),
                       np.ascontiguousarray(surface.loop[node_ids]),
                       np.ascontiguousarray(surface.loop_position[node_ids]), surface.loop_length,
                       np.ascontiguousarray(surface.segment_thickness[segment_ids]), send, receive)
