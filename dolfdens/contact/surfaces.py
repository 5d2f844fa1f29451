"""Contact surfaces from facet tags: quadratic segments, their loops, and the MPI bookkeeping (docs/theory.md §5).

A contact surface is a set of tagged boundary facets of the 6-node triangle mesh. Each facet is a
3-node quadratic segment (end A, end B, mid-side node M) of the displacement space, oriented so
that the solid lies on its left going from A to B: its outward normal (out of the solid, into the
lumen or the surroundings) is the tangent turned clockwise.

Every rank holds the surface's topology (all segments, in a global numbering of the surface
nodes, with their loops, penalties and thicknesses), built once at set-up. Each rank treats the
surface nodes it owns as slaves. On one rank the contact works on the whole surface; under MPI,
each rank works on its frame (:mod:`dolfdens.contact.halo`): the segments near its slaves and
their nodes, whose positions their owners send it each step — nothing per step grows with the
whole surface. (:meth:`ContactSurface.gather_positions` all-gathers the whole surface: for
set-up, tests and pictures, not for the step.)

Units: µm.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from mpi4py import MPI
from scipy.spatial import cKDTree

import dolfinx
from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.meshing import tags
from dolfdens.model import materials

#: Local nodes of facet i of a 6-node triangle (DOLFINx order): the two vertices, then the mid-side node.
_FACET_NODES = np.array([[1, 2, 3], [0, 2, 4], [0, 1, 5]])


@dataclasses.dataclass
class ContactSurface:
    """The quadratic segments of one or more tagged boundaries, replicated on every rank.

    Attributes
    ----------
    segments
        (n_segments, 3) surface-node indices (A, B, M) of each segment, solid on the left of A→B.
    segment_tags
        Facet tag of each segment.
    segment_cells_owner
        Rank that owns the cell of each segment.
    node_global
        Global (index-map) number of each surface node, sorted.
    owned_local_nodes
        Local node indices (into the displacement space) of the surface nodes this rank owns.
    owned_surface_nodes
        Their surface-node indices.
    gather_order
        Surface-node index of each entry of the all-gathered owned-node arrays (rank by rank).
    counts
        Number of owned surface nodes of each rank.
    loop
        Loop id of each surface node (each closed boundary curve is one loop).
    loop_position
        Position of each node along its loop, in half-segments (ends even, mid-side nodes odd).
    loop_length
        Length of each loop in half-segments.
    space
        The displacement space the surface lies on. Held because ``comm`` is its mesh's
        communicator, which the mesh frees with itself: a surface that outlived its mesh would
        call MPI on a freed communicator (a segmentation fault, not an error).
    """

    segments: np.ndarray
    segment_tags: np.ndarray
    node_global: np.ndarray
    owned_local_nodes: np.ndarray
    owned_surface_nodes: np.ndarray
    gather_order: np.ndarray
    counts: np.ndarray
    loop: np.ndarray
    loop_position: np.ndarray
    loop_length: np.ndarray
    comm: MPI.Comm
    reference_positions: np.ndarray
    segment_penalty: np.ndarray
    segment_thickness: np.ndarray
    space: object = dataclasses.field(default=None, repr=False)
    #: the segments of this rank's own cells: their rows [start, stop) of :attr:`segments`, and their
    #: nodes as local node indices of the displacement space (owned and ghost)
    own_segment_range: tuple[int, int] = (0, 0)
    own_segment_nodes: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    _flat_orders: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    @property
    def n_nodes(self) -> int:
        return len(self.node_global)

    @property
    def n_segments(self) -> int:
        return len(self.segments)

    def gather_positions(self, local_positions: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Current positions (n_nodes, 2) of all surface nodes, from each rank's local node positions."""
        # np.take of rows, not fancy indexing: several times faster per step on numpy ≤ 1.24
        mine = np.take(np.asarray(local_positions, dtype=np.float64), self.owned_local_nodes, axis=0)
        return self.gather_node_values(mine, out)

    def gather_node_values(self, owned_values: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """All-gather per-node values (owned nodes of each rank, (n_owned, k)) into surface order."""
        owned_values = np.ascontiguousarray(owned_values, dtype=np.float64).reshape(len(self.owned_surface_nodes), -1)
        width = owned_values.shape[1]
        if self.comm.size == 1:
            gathered = owned_values
        else:
            gathered = np.empty((self.n_nodes, width))
            counts = self.counts * width
            displacements = np.concatenate([[0], np.cumsum(counts)[:-1]])
            self.comm.Allgatherv(owned_values, [gathered, counts, displacements, MPI.DOUBLE])
        if out is None:
            out = np.empty((self.n_nodes, width))
        out.reshape(-1)[self._flat_order(width)] = gathered.reshape(-1)
        return out

    def _flat_order(self, width: int) -> np.ndarray:
        """:attr:`gather_order` as flat indices of an (n_nodes, width) array (flat indexing is
        several times faster than indexing rows)."""
        order = self._flat_orders.get(width)
        if order is None:
            order = (self.gather_order[:, None] * width + np.arange(width)).ravel()
            self._flat_orders[width] = order
        return order

    def loop_distance(self, nodes: np.ndarray, segments: np.ndarray) -> np.ndarray:
        """Distance along the loop (half-segments) from each node to the mid-side node of each segment;
        ``inf`` for a node and a segment on different loops."""
        return loop_distance(self.loop, self.loop_position, self.loop_length, self.segments, nodes, segments)

    def loop_polygons(self, positions: np.ndarray) -> list[np.ndarray]:
        """The closed polygon of each loop through all its nodes (ends and mid-side), in loop order.

        ``positions`` are the surface nodes' positions (n_nodes, 2), e.g. from :meth:`gather_positions`.
        """
        polygons = []
        for loop_id in range(len(self.loop_length)):
            nodes = np.nonzero(self.loop == loop_id)[0]
            polygons.append(positions[nodes[np.argsort(self.loop_position[nodes])]])
        return polygons

    def enclosed_areas(self, positions: np.ndarray) -> np.ndarray:
        """Area enclosed by each loop (µm²) on its quadratic segments (exact for the quadratic curves).

        Segments run with the solid on their left; around a void (a lumen) that is clockwise, so
        the area is minus the signed boundary integral; around a solid (the outer boundary) plus.
        Returned as a positive area either way.
        """
        signed = np.bincount(self.segment_loop, quadratic_segment_areas(positions, self.segments),
                             minlength=len(self.loop_length))
        return np.abs(signed)

    @property
    def segment_loop(self) -> np.ndarray:
        """Loop id of each segment."""
        return self.loop[self.segments[:, 2]]

    @property
    def own_segment_loop(self) -> np.ndarray:
        """Loop id of each of this rank's own segments (:attr:`own_segment_nodes`)."""
        start, stop = self.own_segment_range
        return self.loop[self.segments[start:stop, 2]]

    def local_enclosed_areas(self, local_positions: np.ndarray) -> np.ndarray:
        """:meth:`enclosed_areas` from each rank's own segments: ``local_positions`` are the positions
        (µm) of this rank's local nodes (owned and ghost, e.g. a step's positions); each rank sums
        the boundary integral over the segments of its cells and one all-reduce of a number per
        loop adds them up — nothing that grows with the whole surface is exchanged. Collective."""
        partial = np.bincount(self.own_segment_loop, quadratic_segment_areas(local_positions, self.own_segment_nodes),
                              minlength=len(self.loop_length))
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, partial, op=MPI.SUM)
        return np.abs(partial)

    def loop_tags(self) -> np.ndarray:
        """The facet tag of each loop (its segments all share one tag when loops are single lumens)."""
        tags = np.zeros(len(self.loop_length), dtype=np.int64)
        tags[self.segment_loop] = self.segment_tags
        return tags

    def reference_lengths(self) -> np.ndarray:
        """Length of each segment's chord in the reference configuration (µm)."""
        x = self.reference_positions
        return np.linalg.norm(x[self.segments[:, 1]] - x[self.segments[:, 0]], axis=1)

    def node_penalty(self) -> np.ndarray:
        """Penalty stiffness of each surface node (µN/µm): k_seg · L_seg shared by Simpson's weights.

        Simpson's rule (1/6, 1/6, 4/6 of the segment to A, B, M) integrates a contact pressure that
        varies quadratically along the segment exactly, so a uniform pressure gives the nodal forces
        of the quadratic element's consistent load vector.
        """
        share = self.segment_penalty * self.reference_lengths()
        k = np.bincount(self.segments[:, 0], share / 6, self.n_nodes)
        k += np.bincount(self.segments[:, 1], share / 6, self.n_nodes)
        k += np.bincount(self.segments[:, 2], share * 4 / 6, self.n_nodes)
        return k

    def node_faces(self) -> tuple[np.ndarray, np.ndarray]:
        """The two segments that meet at each surface node and the node's ξ on each, (n_nodes, 2).

        An end node is the B end (ξ = +1) of one segment and the A end (ξ = −1) of the next; a
        mid-side node (ξ = 0) has its own segment twice.
        """
        faces = np.empty((self.n_nodes, 2), dtype=np.int64)
        xi = np.empty((self.n_nodes, 2))
        index = np.arange(self.n_segments)
        faces[self.segments[:, 1], 0], xi[self.segments[:, 1], 0] = index, 1.0
        faces[self.segments[:, 0], 1], xi[self.segments[:, 0], 1] = index, -1.0
        faces[self.segments[:, 2]], xi[self.segments[:, 2]] = index[:, None], 0.0
        return faces, xi

    def node_thickness(self) -> np.ndarray:
        """The thinnest local wall thickness (µm) of the segments at each node (for reports)."""
        t = np.full(self.n_nodes, np.inf)
        for column in range(3):
            np.minimum.at(t, self.segments[:, column], self.segment_thickness)
        return t


def loop_distance(loop: np.ndarray, loop_position: np.ndarray, loop_length: np.ndarray, segments: np.ndarray,
                  nodes: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Distance along the loop (half-segments) from each node to the mid-side node of each segment;
    ``inf`` for a node and a segment on different loops (the arrays of one numbering of the nodes:
    a whole surface's, or a rank's frame of it)."""
    mid = segments[segs, 2]
    length = loop_length[loop[nodes]]
    raw = np.abs(loop_position[nodes] - loop_position[mid])
    distance = np.minimum(raw, length - raw).astype(float)
    distance[loop[nodes] != loop[mid]] = np.inf
    return distance


#: 3-point Gauss rule on [−1, 1] (exact to degree 5).
GAUSS_3 = (np.array([-np.sqrt(3 / 5), 0.0, np.sqrt(3 / 5)]), np.array([5 / 9, 8 / 9, 5 / 9]))


def quadratic_segment_areas(positions: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """½ ∫ (x dy − y dx) along each quadratic segment (A, B, M), exact (the integrand is cubic in ξ)."""
    xi, weights = GAUSS_3
    A, B, M = positions[segments[:, 0]], positions[segments[:, 1]], positions[segments[:, 2]]
    total = np.zeros(len(segments))
    for q, w in zip(xi, weights):
        x = A * (0.5 * q * (q - 1)) + B * (0.5 * q * (q + 1)) + M * (1 - q * q)
        dx = A * (q - 0.5) + B * (q + 0.5) - 2 * M * q
        total += w * 0.5 * (x[:, 0] * dx[:, 1] - x[:, 1] * dx[:, 0])
    return total


def _owned_cell_count(mesh) -> int:
    return mesh.topology.index_map(mesh.topology.dim).size_local


def local_tagged_segments(V: dolfinx.fem.FunctionSpace, facet_tags, tag_values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segments on this rank: local nodes (n, 3) oriented solid-on-the-left, their tags and cells.

    Only facets whose (single) cell this rank owns are taken, so each boundary facet appears on
    exactly one rank.
    """
    mesh = V.mesh
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    mesh.topology.create_connectivity(tdim, tdim - 1)
    tags = np.asarray(facet_tags.values)
    facets = np.asarray(facet_tags.indices)[np.isin(tags, np.asarray(tag_values))]
    tags = tags[np.isin(tags, np.asarray(tag_values))]
    f_to_c = mesh.topology.connectivity(tdim - 1, tdim)
    c_to_f = mesh.topology.connectivity(tdim, tdim - 1)
    f2c_array, f2c_offsets = _compat.adjacency_links(f_to_c)
    c2f_array, c2f_offsets = _compat.adjacency_links(c_to_f)
    n_cells_of_facet = f2c_offsets[facets + 1] - f2c_offsets[facets]
    if np.any(n_cells_of_facet != 1):
        bad = facets[n_cells_of_facet != 1][0]
        raise InputError(f"contact facet {bad} is not on the boundary (it has {n_cells_of_facet.max()} cells)")
    cells = f2c_array[f2c_offsets[facets]]
    keep = cells < _owned_cell_count(mesh)
    facets, tags, cells = facets[keep], tags[keep], cells[keep]
    cell_facets = c2f_array.reshape(-1, 3)[cells]  # triangles: 3 facets per cell
    local_index = np.argmax(cell_facets == facets[:, None], axis=1)
    dofmap = _compat.dofmap_array(V)
    if dofmap.shape[1] != 6:
        raise InputError("contact needs the P2 displacement space of 6-node triangles")
    cell_nodes = dofmap[cells]
    nodes = np.take_along_axis(cell_nodes, _FACET_NODES[local_index], axis=1)
    opposite = cell_nodes[np.arange(len(cells)), local_index]
    x = V.tabulate_dof_coordinates()[:, :2]
    a, b, c = x[nodes[:, 0]], x[nodes[:, 1]], x[opposite]
    left = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    swap = left < 0
    nodes[swap, 0], nodes[swap, 1] = nodes[swap, 1].copy(), nodes[swap, 0].copy()
    return nodes.astype(np.int64), tags.astype(np.int32), cells.astype(np.int32)


def _loops(segments: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Order the segments into closed loops; returns (loop id, position, loop lengths) per node.

    Walks each loop once (a Python loop over loops and their segments happens only at set-up).
    """
    next_segment = {}
    for k, (a, _, _) in enumerate(segments):
        if a in next_segment:
            raise InputError("a contact surface node starts two segments: the surface is not a set of "
                             "simple closed curves (check the facet tags)")
        next_segment[int(a)] = k
    loop = np.full(n_nodes, -1, dtype=np.int64)
    position = np.zeros(n_nodes, dtype=np.int64)
    lengths = []
    visited = np.zeros(len(segments), dtype=bool)
    for start in range(len(segments)):
        if visited[start]:
            continue
        loop_id = len(lengths)
        k, step = start, 0
        while not visited[k]:
            visited[k] = True
            a, b, m = segments[k]
            loop[a], position[a] = loop_id, step
            loop[m], position[m] = loop_id, step + 1
            step += 2
            nxt = next_segment.get(int(b))
            if nxt is None:
                raise InputError("a contact surface is not closed (a segment end has no successor)")
            k = nxt
        lengths.append(step)
    return loop, position, np.array(lengths, dtype=np.int64)


def normal_stiffness(stiffness: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(n⊗n) : C : (n⊗n) for Voigt stiffnesses (n, 3, 3) and unit normals (n, 2), MPa."""
    strain = np.column_stack([normal[:, 0] ** 2, normal[:, 1] ** 2, 2 * normal[:, 0] * normal[:, 1]])
    return np.einsum("ni,nij,nj->n", strain, stiffness, strain)


def contact_surface(V: dolfinx.fem.FunctionSpace, facet_tags, tag_values, stiffness: dolfinx.fem.Function,
                    penalty_factor: float = 5.0, thickness_by_tag: dict[int, float] | None = None) -> ContactSurface:
    """Build the replicated :class:`ContactSurface` of the facets tagged with any of ``tag_values``.

    Parameters
    ----------
    V
        P2 vector displacement space.
    facet_tags
        Facet tags of the mesh.
    tag_values
        Tags whose facets form the surface.
    stiffness
        DG0 (3, 3) Voigt stiffness per cell (MPa): the penalty follows the underlying element.
    penalty_factor
        Penalty per unit length k = factor · C_nn / h_n (MPa/µm), with C_nn the cell's stiffness
        normal to the facet and h_n = 2 A_cell / L_facet its height over the facet: ``factor`` times
        the normal stiffness of the element layer under the surface.
    thickness_by_tag
        Local wall thickness (µm) of each tag, used to report penetration as a fraction of it;
        defaults to h_n.
    """
    if not penalty_factor > 0:
        raise InputError(f"penalty_factor = {penalty_factor!r} must be positive")
    comm = V.mesh.comm
    nodes_local, tags, cells = local_tagged_segments(V, facet_tags, tag_values)
    x = V.tabulate_dof_coordinates()[:, :2]
    chord = x[nodes_local[:, 1]] - x[nodes_local[:, 0]]
    length = np.linalg.norm(chord, axis=1)
    normal = np.column_stack([chord[:, 1], -chord[:, 0]]) / np.maximum(length, 1e-300)[:, None]
    from dolfdens.model.mass import cell_areas

    height = 2.0 * cell_areas(V.mesh)[cells] / np.maximum(length, 1e-300)
    penalty = penalty_factor * normal_stiffness(materials.stiffness_values(stiffness)[cells], normal) / height
    thickness = height.copy()
    if thickness_by_tag:
        for tag, value in thickness_by_tag.items():
            thickness[tags == tag] = value
    index_map = V.dofmap.index_map
    nodes_global_local = index_map.local_to_global(nodes_local.ravel().astype(np.int32)).reshape(-1, 3)

    def gather(a):
        return np.concatenate(comm.allgather(a)) if comm.size > 1 else a

    all_segments = np.vstack(comm.allgather(nodes_global_local)) if comm.size > 1 else nodes_global_local
    all_tags, all_penalty, all_thickness = gather(tags), gather(penalty), gather(thickness)
    if len(all_segments) == 0:
        raise InputError(f"no facets carry the contact tags {sorted(set(np.atleast_1d(tag_values).tolist()))}")
    node_global, segments = np.unique(all_segments, return_inverse=True)
    segments = segments.reshape(-1, 3)
    owned_all = np.arange(index_map.size_local, dtype=np.int32)
    owned = owned_all[np.isin(index_map.local_to_global(owned_all), node_global)]
    owned_surface = np.searchsorted(node_global, index_map.local_to_global(owned.astype(np.int32)))
    counts = np.array(comm.allgather(len(owned)), dtype=np.int64)
    gather_order = gather(owned_surface)
    if len(gather_order) != len(node_global) or len(np.unique(gather_order)) != len(node_global):
        raise RuntimeError("contact surface nodes are not owned exactly once across ranks")
    loop, position, lengths = _loops(segments, len(node_global))
    # rank r's segments are block r of the all-gathered list
    own_start = int(np.sum(comm.allgather(len(nodes_local))[: comm.rank])) if comm.size > 1 else 0
    surface = ContactSurface(segments, all_tags, node_global, owned.astype(np.int64), owned_surface.astype(np.int64),
                             gather_order.astype(np.int64), counts, loop, position, lengths, comm,
                             np.zeros((len(node_global), 2)), all_penalty, all_thickness, V,
                             (own_start, own_start + len(nodes_local)), nodes_local.astype(np.int64))
    surface.reference_positions = surface.gather_positions(x)
    check_surface(surface)
    return surface


def boundary_name(tag: int) -> str:
    """'the lumen of tracheid 12' or 'the outer boundary' for a facet tag."""
    if tags.is_tracheid_tag(tag):
        return f"the lumen of tracheid {tags.tracheid_id(tag)}"
    return "the outer boundary" if tag == tags.OUTER_BOUNDARY_TAG else f"the boundary tagged {tag}"


def check_surface(surface: ContactSurface, relative_tolerance: float = 1e-9) -> None:
    """Refuse a surface contact cannot work on, naming the boundary: a segment of zero length
    (its ends coincide: a degenerate facet) or two surface nodes at one position (a duplicate node
    the mesher did not merge: each would be a slave behind the other's segments). Distances below
    ``relative_tolerance`` × the surface's extent count as zero (µm).

    Raises
    ------
    dolfdens.errors.InputError
        Naming the tracheid (or the outer boundary) and the position, µm.
    """
    X = surface.reference_positions
    if not len(X):
        return
    tolerance = relative_tolerance * max(float(np.ptp(X, axis=0).max()), 1e-300)
    chord = np.linalg.norm(X[surface.segments[:, 1]] - X[surface.segments[:, 0]], axis=1)
    short = np.nonzero(chord <= tolerance)[0]
    if len(short):
        k = short[0]
        at = X[surface.segments[k, 0]]
        raise InputError(f"{boundary_name(int(surface.segment_tags[k]))} has a segment of zero length at "
                         f"({at[0]:.3f}, {at[1]:.3f}) µm ({len(short)} such segment(s) on the contact surfaces): "
                         "a degenerate facet in the mesh; mesh the section again")
    pairs = cKDTree(X).query_pairs(tolerance, output_type="ndarray")
    if len(pairs):
        a, b = pairs[0]
        node_tag = np.empty(len(X), dtype=np.int64)
        node_tag[surface.segments.ravel()] = np.repeat(surface.segment_tags, 3)
        names = sorted({boundary_name(int(node_tag[a])), boundary_name(int(node_tag[b]))})
        raise InputError(f"{' and '.join(names)}: two surface nodes at one position ({X[a, 0]:.3f}, "
                         f"{X[a, 1]:.3f}) µm ({len(pairs)} such pair(s)): a duplicate node the mesh did "
                         "not merge; mesh the section again (gmsh: Coherence) or merge its nodes")
