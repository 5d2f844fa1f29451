"""Penalty contact hooks for the explicit stepper: self-contact of a surface and rigid plates (docs/theory.md §5).

Discretisation: node-to-segment over the quadratic facets, applied symmetrically — every node of
a surface is a slave against every (non-neighbouring) segment of the same surface, so both sides
of a closing lumen push each other apart. The penalty of a node is k · (its Simpson share of the
adjacent segments' length), k = factor · C_nn / h_n per unit length (see
:func:`dolfdens.contact.surfaces.contact_surface`). Frictionless and hard in the normal direction up
to the penalty compliance.

Why it neither locks nor chatters: a penalty adds no constraint equations, so there is nothing to
over-constrain (the classic locking of node-to-segment with Lagrange multipliers on quadratic
elements does not arise); the contact force is continuous in the gap (zero at touch, linear in
penetration), the penalty's stiffness enters the stable time increment, and the node's own and
neighbouring segments (within ``exclusion`` segments along the loop) are never masters, so a
sharply folded wall does not contact itself across its own hinge. Nor is a segment the master of a
node that lies just behind it in the undeformed section: that node is on the other face of a thin
strip of solid. And a pair is in contact only when the surfaces face each other: the outward normal
of one of the slave's own segments must point against the master's (angle above
:data:`FACING_ANGLE`). Without such an orientation check (node-to-segment search in explicit codes
has one in some form; Belytschko, Liu & Moran, *Nonlinear Finite Elements for Continua and
Structures*, 2000, ch. 10, treat contact-impact), a node on a flat stretch of boundary next to a corner that a plate has squeezed square
projects onto the corner's other face from behind, within the penetration depth, and receives the
full penalty force of a deep contact at once — an impact that turned an element of a compressed TW
section inside out.

Corners. Behind a corner where the surface turns into the solid — the inside of a fold, the tip
of a collapsed lumen seen from its walls — the strips in front of the two faces leave a wedge
that projects onto neither: node-to-segment contact alone is blind there, and a node of the facing
wall that slides into the wedge is found only when it leaves it, as deep as it got. On the small
LW section crushed wet and delignified such catches came at 0.5 a step, 0.2 µm deep on average,
and releasing their penalty energy was most of the self-contact's work. A node in the wedge is in
contact with the corner vertex (:func:`~dolfdens.contact.projection.corner_projection`): its gap
is minus its distance to the vertex, which joins the faces' gaps continuously at the wedge's
edges, and the vertex takes the whole reaction.

A contact found deep is not kicked out. The depth a node's penalty acts on may grow by at most
twice the node's approach to its master point since the last increment, plus
:data:`ENGAGEMENT_RATE` of the local wall thickness: d = min(penetration, d_previous + growth +
2 max(a, 0) + r min(a, 0)) (and ≥ 0), a = −(Δx_slave − Σ N_j Δx_j) · n, r = 0 except for a hold
caught deep (below). A node that approaches a surface penetrates it by
its approach, a few thousandths of the wall at the speeds of a crush, so the limit does not act on
it; but node-to-segment contact can also find a node already deep, when its projection passes from
one face of a notch onto the other or a face it lies behind turns to face it. The full penalty of
such a depth at once is an impact — a kick of 10⁴ µN on one node of a compressed TW section
inverted its element within a few increments. A contact that begins deeper than its hold allows
(a node without a hold: a new contact, not one passing to another master) is *caught*: its growth
is 0 until the hold has caught up with the penetration, so it is held where it was found and
resists only what it approaches afterwards. Its overlap stays; ramping the hold in instead would
store ½ k d² that no motion paid for, given back when the node is pushed out — at the tips of
closed lumens the same node was caught, pushed out and caught again every 20–80 increments, and the
lumens' contact did net work of the order of the loading work (docs/mechanics.md, "The tips of
closed lumens"). The growth of 1 % of the wall per increment keeps every other contact's hold up
with its penetration as it slides, where the gap changes by more than the approach. A caught
hold also gives back twice the node's retreat (r = 2), so that it follows the node's motion both
ways — d = d_caught + 2 δ, δ the node's approach since it was caught: a spring anchored where the
node was found, which does no net work over a closed path. Without it (r = 0) a caught node pushed
back out of its overlap was pushed at the full force of its hold all the way out, and the wall
carried it back in to be caught again: in the densified LW demo a few nodes at the tips of closed
lumens were caught every 300–800 increments and the lumens' contact did net work of 0.85 × the
plates' while the plates stood nearly still. A caught node out of contact stays caught while its
hold fades. The limit only ever lowers a force, and the
energy reported is the penalty energy of the depth the force acts on. Only the approach counts, not
the nodes' travel: in a fold at a sharp corner of the LW demo's outline two nodes slid past each
other's segments 0.8 µm deep at 10³ µm/s, and a limit grown by their travel let the acting depth
grow by 0.2 µm per increment — each kick made the nodes faster and the next kick larger, until an
element there turned inside out.

Contact damping: while a node is in contact, a viscous normal force c · (approach velocity), with
c = 2 ξ √(m k) a fraction ξ (:data:`CONTACT_DAMPING`, 3 %) of the critical damping of the node's
mass m on its penalty spring k, as ABAQUS/Explicit applies to penalty contact by default
(*Abaqus Analysis User's Guide*, "Contact damping"). It damps the ringing of a node on its penalty
spring, whose period at the penalty cap is about seven increments; it never pulls the surfaces
together (the normal force is max(k d + c a/Δt, 0)). Its work is part of the hook's work in the
energy balance.

Pair search: the segment centres within ``margin + largest segment radius`` of each slave node —
a grid search in C (:meth:`dolfdens.native.contact.CompiledSelfContact.pairs`), or its reference,
a k-d tree query (:meth:`SelfContact._numpy_pairs`), which finds the same pairs in the same order.
It is refreshed whenever some surface node has moved more than ``margin / 2`` since the last
search, so no pair that comes into contact can have been farther apart than the search radius: no
contact is missed at any velocity. Under MPI each rank searches its frame — the segments whose
centres lie within the search radius of the box of its slaves, sent by the ranks whose cells hold
them — and gets the positions of the frame's nodes from their owners each step
(:mod:`dolfdens.contact.halo`): the same pairs as a search of the whole surface. Per step one pass over the candidate pairs: the compiled kernel of :mod:`dolfdens.native.contact`, or its numpy reference
(:meth:`SelfContact._numpy_forces`; the two agree to round-off).

Units: µm, µN, pJ.
"""
from __future__ import annotations

import time

import numpy as np
from mpi4py import MPI
from scipy.spatial import cKDTree

from dolfdens.contact.projection import (END_TOLERANCE, NEWTON_ITERATIONS, corner_projection, project,
                                         segment_neighbours, segment_normals, shape_functions)
from dolfdens.contact.halo import build_halo, node_owners, segments_near
from dolfdens.contact.surfaces import ContactSurface
from dolfdens.errors import InputError, RunawayMotion
from dolfdens.log import get_logger
from dolfdens.model.dofs import node_dofs
from dolfdens.native.contact import CompiledSelfContact
from dolfdens.native.loader import choose_compiled

logger = get_logger("contact")

_RUNAWAY = 100.0  # node travel, in section sizes, beyond which the motion has clearly blown up


def _owned_node_masses(surface: ContactSurface, mass) -> np.ndarray:
    """The (lumped, scaled) masses of this rank's owned surface nodes, in the order of its slaves."""
    with mass.vector.localForm() as local:
        return local.array.reshape(-1, 2)[surface.owned_local_nodes, 0].copy()


#: A slave node and its master segment are in contact only if the outward normal of one of the
#: slave's own segments makes more than this angle with the master's outward normal (surfaces that
#: touch face each other, normals opposed: 180°; a node beside a corner, seen from behind one of
#: the corner's faces: about 90°).
FACING_ANGLE = 120.0  # degrees
#: Growth of a contact's acting depth per increment, as a fraction of the local wall thickness.
ENGAGEMENT_RATE = 0.01
#: Normal viscous damping of a node in contact, as a fraction of the critical damping of its mass on
#: its penalty spring (ABAQUS/Explicit's default for penalty contact).
CONTACT_DAMPING = 0.03


def facing(slave_normals: np.ndarray, master_normals: np.ndarray) -> np.ndarray:
    """Whether each slave faces its master: ``slave_normals`` (n, k, 2) are the outward normals of the
    slave's own segments at the node, ``master_normals`` (n, 2) the master's (:data:`FACING_ANGLE`)."""
    cosine = np.einsum("nkj,nj->nk", slave_normals, master_normals)
    return cosine.min(axis=1) < np.cos(np.radians(FACING_ANGLE))


#: A node's penalty is capped at this fraction of m_i ω²_material, so that contact raises ω²_max
#: by at most 2 × this fraction (the slave's and the master's side): Δt falls by ≤ 1/sqrt(1.5).
DEFAULT_PENALTY_CAP = 0.25


def cap_penalty(penalty: np.ndarray, masses: np.ndarray, omega2_material: float, cap: float) -> tuple[np.ndarray, int]:
    """Penalties (µN/µm) capped at ``cap · m_i · ω²_material``; returns them and how many were capped.

    On small, stiff elements the element-based penalty would make contact the fastest mode of the
    model and halve the stable increment; capping there keeps the increment while the penetration
    stays small (the cap is of the order of the element's own stiffness).
    """
    limit = cap * masses * omega2_material
    capped = penalty > limit
    return np.where(capped, limit, penalty), int(capped.sum())


#: How the ranks share a surface: ``"halo"`` — each rank works on the segments near its slaves and
#: exchanges their nodes with the owners (:mod:`dolfdens.contact.halo`); ``"replicated"`` — each
#: rank all-gathers the whole surface every step and the forces are summed with one all-reduce
#: (the reference of the halo exchange, and what one rank does); ``"auto"`` — halo under MPI.
EXCHANGES = ("auto", "halo", "replicated")


def choose_kernel(kernel: str, comm: MPI.Comm):
    """The compiled self-contact kernel, or None for the numpy path; the same choice on every rank."""
    return choose_compiled(CompiledSelfContact.load, kernel, comm, "self-contact")


class SelfContact:
    """Frictionless penalty self-contact of one surface (a lumen, or the outer boundary).

    Its forces act between parts of the body (``internal``): their net work is reported apart
    from the loading's (:attr:`dolfdens.solvers.energies.EnergyRecord.contact_work`).

    Parameters
    ----------
    name
        Label in reports.
    surface
        The contact surface (from :func:`dolfdens.contact.surfaces.contact_surface`).
    margin
        Search margin (µm); default half the shortest segment.
    exclusion
        Segments within this many segments along the loop from a node are never its masters.
    max_penetration
        A node further than this fraction of the segment's local wall thickness behind a segment is
        on the other side of the wall, not in contact with it.
    penalty_cap
        Cap of a node's penalty as a fraction of m_i ω²_material (:func:`cap_penalty`).
    engagement_rate
        Growth of the depth a node's force acts on per increment, as a fraction of the local wall
        thickness (:data:`ENGAGEMENT_RATE`; none for a contact caught deep); ``inf`` applies the
        full penalty of any depth at once.
    damping
        Normal contact damping as a fraction of critical (:data:`CONTACT_DAMPING`; 0 for none). Its
        coefficients follow the nodes' masses, which :meth:`omega2_bound` gives at every refresh of
        the increment; before the first it is off.
    kernel
        ``"native"`` (the compiled kernel of :mod:`dolfdens.native.contact`; an error if it cannot be
        built), ``"numpy"`` (the reference) or ``"auto"`` (native where every rank can build it,
        else numpy on all ranks — the choice is collective, so the ranks never take different
        paths).
    exchange
        How the ranks share the surface (:data:`EXCHANGES`): ``"auto"`` (the halo exchange under
        MPI, the whole surface on one rank), ``"halo"`` or ``"replicated"``. Both give the same
        pairs, in the same order, and the same forces up to the order of summation.
    """

    #: its forces act between parts of the body: their net work is not the loading's (ForceHook)
    internal = True

    def __init__(self, name: str, surface: ContactSurface, margin: float | None = None, exclusion: float = 1.0,
                 max_penetration: float = 0.5, penalty_cap: float = DEFAULT_PENALTY_CAP,
                 engagement_rate: float = ENGAGEMENT_RATE, damping: float = CONTACT_DAMPING, kernel: str = "auto",
                 exchange: str = "auto"):
        self.name = name
        self.surface = surface
        lengths = surface.reference_lengths()
        self.margin = float(0.5 * lengths.min()) if margin is None else float(margin)
        if not self.margin > 0:
            raise InputError(f"contact search margin {self.margin!r} must be positive (µm)")
        if exchange not in EXCHANGES:
            raise InputError(f"contact exchange {exchange!r}: choose one of {', '.join(map(repr, EXCHANGES))}")
        self.exchange = ("halo" if surface.comm.size > 1 else "replicated") if exchange == "auto" else exchange
        self.exclusion = float(exclusion)
        self.max_penetration = float(max_penetration)
        self.penalty_cap = float(penalty_cap)
        self.capped_nodes = 0
        self._capped = False
        self._native = choose_kernel(kernel, surface.comm)
        X = surface.reference_positions
        self._extent = float(np.ptp(X, axis=0).max()) if len(X) else 1.0
        self._owned_dofs = node_dofs(surface.owned_local_nodes)
        if not engagement_rate > 0:
            raise InputError(f"contact engagement rate {engagement_rate!r} must be positive (a fraction of the "
                             f"wall thickness per increment; inf for none)")
        self.engagement_rate = float(engagement_rate)
        if not 0.0 <= damping < 1.0:
            raise InputError(f"contact damping {damping!r} must lie in [0, 1) (a fraction of critical damping)")
        self.damping = float(damping)
        # the slaves' static data (the owned surface nodes, in their order)
        slaves = surface.owned_surface_nodes
        faces, xi = surface.node_faces()
        self._slave_penalty = surface.node_penalty()[slaves]
        self._slave_thickness = surface.node_thickness()[slaves]
        self._slave_faces, self._slave_face_xi = faces[slaves], xi[slaves]
        self._search_positions = None  # the slaves' positions at the last search
        self._candidate_nodes = np.zeros(0, dtype=np.int64)
        self._candidate_segments = np.zeros(0, dtype=np.int64)
        self.searches = 0
        #: wall time in the pair search and in the per-step force pass (s), and the surface nodes
        #: another rank sent this one over the searches (its halo; the rest of the surface under
        #: the replicated exchange): cost figures for the contact benchmark
        self.timing = {"search_s": 0.0, "forces_s": 0.0, "exchanged_nodes": 0}
        self._energy = 0.0
        self._active = np.zeros(0, dtype=np.int64)
        self._gaps = np.zeros(0)
        # per slave: the depth its force acted on at the last step (0 without contact), and
        # c = 2 ξ √(m k) (µN·s/µm) from the masses of the last refresh of the increment
        self._engaged = np.zeros(len(slaves))
        # per slave: whether its contact was found deep and its hold has not caught up with its
        # penetration since (such a hold follows the approach only; module docstring)
        self._caught = np.zeros(len(slaves), dtype=bool)
        self._damping_coefficient = np.zeros(len(slaves))
        self._previous = None  # the slaves' positions at the last step
        self._previous_time = None
        self.engaging = 0
        self._frame = None
        # each segment's neighbours on the whole surface: a frame holds those of its segments too
        self._surface_next, self._surface_previous = segment_neighbours(surface.segments, surface.n_nodes)
        if self.exchange == "halo":
            self._owners = node_owners(surface)
            self._set_frame(build_halo(surface, self._frame_segments(np.zeros(0, dtype=np.int64)), self._owners))
        else:
            self._set_frame(surface)

    # ---------------------------------------------------------------- the frame
    def _set_frame(self, frame) -> None:
        """Work on ``frame`` from now on: the whole surface (it never changes), or this rank's
        :class:`~dolfdens.contact.halo.SurfaceHalo`. Per-node arrays are in its numbering; the
        slaves' state carries over (a halo numbers the slaves first, in their order)."""
        engaged = None if self._engaged is None else self._slave_values(self._engaged)
        damping = self._slave_values(self._damping_coefficient)
        caught = self._slave_values(self._caught)
        self._frame = frame
        n = frame.n_nodes
        if frame is self.surface:
            self._slaves = self.surface.owned_surface_nodes
            self._node_faces = self._spread(self._slave_faces)
        else:
            self._slaves = np.arange(len(self.surface.owned_surface_nodes), dtype=np.int64)
            self._node_faces = self._spread(np.searchsorted(frame.segment_ids, self._slave_faces))
        self._node_face_xi = self._spread(self._slave_face_xi)
        self.penalty = self._spread(self._slave_penalty)
        self.thickness = self._spread(self._slave_thickness, np.inf)
        self._engagement_step = self.engagement_rate * self.thickness
        self._depth = self.max_penetration * frame.segment_thickness
        self._segment_next, self._segment_previous = segment_neighbours(frame.segments, n)
        self._engaged = None if engaged is None else self._spread(engaged)
        self._engaged_next = np.zeros(n)
        self._caught = self._spread(caught)
        self._damping_coefficient = self._spread(damping)
        self._positions = np.empty((n, 2))
        self._displacement = np.zeros((n, 2))
        self._forces = np.zeros((n, 2))
        # what the owners send each step (positions and displacements): the halo exchange only
        self._exchanged = None if frame is self.surface else np.empty((n, 4))

    def _spread(self, slave_values: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """A per-node array of the frame with the slaves' ``slave_values`` and ``fill`` elsewhere."""
        slave_values = np.asarray(slave_values)
        out = np.full((self._frame.n_nodes,) + slave_values.shape[1:], fill, dtype=slave_values.dtype)
        out[self._slaves] = slave_values
        return out

    def _slave_values(self, values: np.ndarray) -> np.ndarray:
        """The slaves' entries of a per-node array of the frame (the array itself before there is one)."""
        return values if self._frame is None else values[self._slaves]

    @property
    def frame_nodes(self) -> int:
        """Surface nodes this rank works on: the whole surface (replicated exchange), or its owned
        nodes and their halo."""
        return self._frame.n_nodes

    # ---------------------------------------------------------------- search
    def _check_motion(self, slave_positions: np.ndarray) -> None:
        # an unstable increment makes positions grow without bound before they turn NaN; the grid
        # cannot be built on them, and no contact means anything there. Decided on all ranks at once
        travel = np.abs(slave_positions - self.surface.reference_positions[self.surface.owned_surface_nodes])
        runaway = not np.all(np.isfinite(travel)) or travel.max(initial=0.0) > _RUNAWAY * self._extent
        if self.surface.comm.size > 1:
            runaway = self.surface.comm.allreduce(runaway, op=MPI.LOR)
        if runaway:
            raise RunawayMotion(f"contact search: surface nodes are NaN/Inf or have moved more than "
                                f"{_RUNAWAY:g} times the section size ({self._extent:.3g} µm)")

    def search(self, positions: np.ndarray) -> None:
        """Find the candidate (slave node, segment) pairs around the current positions.

        ``positions``: the current positions (µm) of the nodes of the frame — the whole surface
        (replicated exchange), or, with the halo exchange, of this rank's local mesh nodes (owned
        and ghost), from which the frame is made anew. Collective under MPI.
        """
        if self.exchange == "halo":
            positions = self._halo_search_positions(positions)
        else:
            self._check_motion(positions[self._slaves])
        frame = self._frame
        segments = frame.segments
        ends = [positions[segments[:, j]] for j in range(3)]
        centres = (ends[0] + ends[1] + ends[2]) / 3.0
        radius = self._radius if self.exchange == "halo" else \
            np.sqrt(max((np.square(end - centres).sum(axis=1).max(initial=0.0) for end in ends)))
        if self._native is not None:
            self._candidate_nodes, self._candidate_segments = self._native.pairs(
                self._slaves, positions, centres, frame.reference_positions, segments, self.margin + radius,
                frame.loop, frame.loop_position, frame.loop_length, self.exclusion,
                frame.segment_thickness, NEWTON_ITERATIONS, END_TOLERANCE)
        else:
            self._candidate_nodes, self._candidate_segments = self._numpy_pairs(positions, centres,
                                                                                self.margin + radius)
        self._search_positions = positions[self._slaves].copy()
        self.searches += 1

    def _halo_search_positions(self, local_positions: np.ndarray) -> np.ndarray:
        """Make this rank's frame anew around its slaves; returns the frame's current positions."""
        surface, comm = self.surface, self.surface.comm
        slave_positions = np.take(local_positions, surface.owned_local_nodes, axis=0)
        self._check_motion(slave_positions)
        own = surface.own_segment_nodes
        ends = [np.take(local_positions, own[:, j], axis=0) for j in range(3)]
        centres = (ends[0] + ends[1] + ends[2]) / 3.0
        # the largest segment radius of the whole surface, as a search of the whole surface takes it
        squared = max((np.square(end - centres).sum(axis=1).max(initial=0.0) for end in ends))
        self._radius = float(np.sqrt(comm.allreduce(squared, op=MPI.MAX)))
        wanted = segments_near(surface, centres, slave_positions, self.margin + self._radius)
        self._set_frame(build_halo(surface, self._frame_segments(wanted), self._owners))
        return self._frame.forward(slave_positions, np.empty((self._frame.n_nodes, 2)))

    def _frame_segments(self, segments: np.ndarray) -> np.ndarray:
        """The segments of a frame (whole-surface numbers, ascending): ``segments``, the slaves' own,
        and the neighbours of all of them at both ends — a contact with a corner needs the segment
        beyond the vertex, on every rank that has the segment before it."""
        wanted = np.union1d(segments, self._slave_faces.ravel())
        neighbours = np.concatenate([self._surface_next[wanted], self._surface_previous[wanted]])
        return np.union1d(wanted, neighbours[neighbours >= 0])

    def _numpy_pairs(self, positions: np.ndarray, centres: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """The reference of the compiled search: the (slave, segment) pairs whose segment centre lies
        within ``radius`` (µm) of the slave, less those no contact can join, grouped by slave in the
        order of the slaves, each slave's segments ascending (frame numbering)."""
        frame = self._frame
        tree = cKDTree(centres)
        hits = tree.query_ball_point(positions[self._slaves], r=radius, return_sorted=True)
        counts = np.fromiter((len(h) for h in hits), dtype=np.int64, count=len(hits))
        nodes = np.repeat(self._slaves, counts)
        segs = np.fromiter((s for h in hits for s in h), dtype=np.int64, count=int(counts.sum()))
        keep = frame.loop_distance(nodes, segs) > 2 * self.exclusion
        nodes, segs = nodes[keep], segs[keep]
        # a node that lies just behind a segment in the undeformed section is on the other face of a
        # thin strip of solid (a CML skin between the outline and a hole, a thin wall), not in front
        # of it: such a pair can never touch, and would otherwise push the strip apart from the start
        X = frame.reference_positions
        segment_nodes = frame.segments[segs]
        ref = project(X[nodes], X[segment_nodes[:, 0]], X[segment_nodes[:, 1]], X[segment_nodes[:, 2]])
        # so is a node behind the line of a segment across one corner from it (within two segments
        # along the loop): at a convex corner the two faces' nodes lie behind each other's lines
        # from the start and can never touch — a ledge of an outline flattened by a plate brought
        # them within the penetration depth of each other, and the pair pulled the ledge's two
        # corners together across its CML element (at a concave corner they lie in front, kept)
        beside = frame.loop_distance(nodes, segs) <= 4
        across = (ref.inside | beside) & (ref.gap < 0.0) & (ref.gap > -2.0 * frame.segment_thickness[segs])
        # grouped by slave, in the order of the slaves (the compiled force kernel relies on it)
        return nodes[~across], segs[~across]

    @property
    def kernel(self) -> str:
        """``"native"`` or ``"numpy"``: the path the per-step work takes."""
        return "numpy" if self._native is None else "native"

    def use_kernel(self, kernel: str) -> None:
        """Take the per-step work on ``kernel`` (as the constructor's argument) from now on; collective."""
        self._native = choose_kernel(kernel, self.surface.comm)

    def request_search(self) -> None:
        """Search for pairs again at the next step, whatever the motion since the last search
        (benchmarks time the search this way; the refresh rule alone never misses a contact)."""
        self._search_positions = None

    @property
    def candidate_pairs(self) -> int:
        """Candidate pairs on this rank after the last search."""
        return len(self._candidate_nodes)

    # ---------------------------------------------------------------- forces
    def compute(self, state) -> tuple[np.ndarray, np.ndarray]:
        surface = self.surface
        if self.exchange == "halo":
            slave_positions = np.take(state.positions, surface.owned_local_nodes, axis=0)
        else:
            positions = surface.gather_positions(state.positions, out=self._positions)
            slave_positions = positions[self._slaves]
        # search again once some surface node has moved more than half the margin (on any rank)
        moved = np.inf if self._search_positions is None else \
            np.max(np.abs(slave_positions - self._search_positions), initial=0.0)
        if not np.isfinite(moved):  # NaN: search, which stops the run on every rank
            moved = np.inf
        if surface.comm.size > 1:
            moved = surface.comm.allreduce(moved, op=MPI.MAX)
        if moved * 2.0 > self.margin:
            started = time.perf_counter()
            self.search(state.positions if self.exchange == "halo" else positions)
            self.timing["search_s"] += time.perf_counter() - started
            self.timing["exchanged_nodes"] += self._frame.n_nodes - len(surface.owned_surface_nodes)
        # the displacement of every frame node since the last step (its owner's difference)
        if self._previous is None:
            self._previous = slave_positions.copy()
        slave_displacement = slave_positions - self._previous
        self._previous[:] = slave_positions
        if self.exchange == "halo":
            exchanged = self._frame.forward(np.hstack([slave_positions, slave_displacement]), self._exchanged)
            positions = self._positions
            positions[:] = exchanged[:, :2]
            self._displacement[:] = exchanged[:, 2:]
        else:
            self._displacement[self._slaves] = slave_displacement
            # the other ranks' nodes: their displacements are all-gathered with the positions
            self._gather_displacement(slave_displacement)
        elapsed = None if self._previous_time is None else state.time - self._previous_time
        inverse_dt = 1.0 / elapsed if elapsed is not None and elapsed > 0.0 else 0.0
        self._previous_time = state.time
        started = time.perf_counter()
        forces = self.pair_forces(positions, inverse_dt)
        self.timing["forces_s"] += time.perf_counter() - started
        if self.exchange == "halo":
            return self._owned_dofs, self._frame.reverse(forces).ravel()
        if surface.comm.size > 1:
            surface.comm.Allreduce(MPI.IN_PLACE, forces, op=MPI.SUM)
        return self._owned_dofs, np.take(forces, self._slaves, axis=0).ravel()

    def pair_forces(self, positions: np.ndarray, inverse_dt: float) -> np.ndarray:
        """The forces (µN, (frame nodes, 2), this rank's pairs only) of the candidate pairs of the
        last search at the frame's ``positions`` (µm), with the nodes' displacements since the last
        step in ``self._displacement`` and ``inverse_dt`` = 1/Δt of the last increment (1/s; 0: no
        damping force). The per-step pass of :meth:`compute`, without the exchange and the search;
        NaN positions give NaN forces on their pairs only."""
        forces = self._forces
        forces[:] = 0.0
        # a contact that lapses for an increment (its slave passing to another master, a pair turning
        # invalid for a step in a tight fold) keeps its hold, which fades at the rate it grows
        engaged = self._engaged_next
        if self._engaged is None:  # resumed from a checkpoint without holds: its contacts hold as they are
            self._engaged = np.full(self._frame.n_nodes, np.inf)
            engaged[:] = 0.0
        else:
            np.subtract(self._engaged, self._engagement_step, out=engaged)
            np.maximum(engaged, 0.0, out=engaged)
        # a hold caught deep grows by its node's approach only, and gives its retreat back alike
        growth = np.where(self._caught, 0.0, self._engagement_step)
        retreat_factor = np.where(self._caught, 2.0, 0.0)
        if self._native is not None:
            self._active, self._gaps, self._energy, self.engaging = self._native.forces(
                self._candidate_nodes, self._candidate_segments, self._frame.segments, self._segment_next,
                self._segment_previous, positions, self.penalty,
                self._depth, self._node_faces, self._node_face_xi, np.cos(np.radians(FACING_ANGLE)), END_TOLERANCE,
                NEWTON_ITERATIONS, self._engaged, growth, retreat_factor, self._displacement,
                self._damping_coefficient, inverse_dt, forces, engaged)
        else:
            self._active, self._gaps, self._energy, self.engaging = self._numpy_forces(
                positions, forces, engaged, growth, retreat_factor, inverse_dt)
        self._caught = self._caught_next(engaged)
        self._engaged, self._engaged_next = engaged, self._engaged
        return forces

    def _caught_next(self, engaged: np.ndarray) -> np.ndarray:
        """Which nodes' holds are caught deep after this step (``engaged``: the holds it leaves;
        ``self._engaged``: those of the step before): a contact that begins with its node deeper than
        the hold allows (no hold before it: a new contact, not one passing to another master), and
        one caught before whose hold is still behind its penetration. A caught node out of contact
        stays caught while its hold fades, so that slipping out for a few increments and back does
        not start the growth again."""
        caught = self._caught & (engaged > 0.0)
        active = self._active
        if len(active):
            behind = engaged[active] < -self._gaps  # NaN: not behind (the health check stops the run)
            new = self._engaged[active] == 0.0
            caught[active] = (self._caught[active] | new) & behind
        return caught

    def _gather_displacement(self, slave_displacement: np.ndarray) -> None:
        """The whole surface's displacements since the last step, all-gathered (replicated exchange)."""
        if self.surface.comm.size > 1:
            self.surface.gather_node_values(slave_displacement, out=self._displacement)

    def _numpy_forces(self, positions: np.ndarray, forces: np.ndarray, engaged: np.ndarray, growth: np.ndarray,
                      retreat_factor: np.ndarray, inverse_dt: float) -> tuple[np.ndarray, np.ndarray, float, int]:
        """The reference of the compiled kernel: add the candidate pairs' forces into ``forces`` and
        the depths they act on into ``engaged`` (``growth``: per node, by how much its hold may grow
        beyond twice its approach, µm; ``retreat_factor``: per node, how many times a retreat its
        hold gives back; ``inverse_dt``: 1/Δt of the last increment, for the
        damping; the nodes' displacements since then are ``self._displacement``); returns the
        active slaves, their gaps, the penalty energy and how many slaves' depths the engagement
        limit held back (frame numbering)."""
        nodes, segs = self._candidate_nodes, self._candidate_segments
        none = (np.zeros(0, dtype=np.int64), np.zeros(0), 0.0, 0)
        if not len(nodes):
            return none
        segment_nodes = self._frame.segments[segs]
        p = project(positions[nodes], positions[segment_nodes[:, 0]], positions[segment_nodes[:, 1]],
                    positions[segment_nodes[:, 2]])
        valid = p.inside & (p.gap < 0.0) & (p.gap > -self._depth[segs])
        self._corner_contacts(positions, nodes, segs, segment_nodes, p, valid)
        if np.any(valid):
            behind = np.nonzero(valid)[0]
            valid[behind] = facing(self._slave_face_normals(positions, nodes[behind]), p.normal[behind])
        if not np.any(valid):
            return none
        index = np.nonzero(valid)[0]
        # one master per slave: the segment with the least penetration
        order = np.lexsort((-p.gap[index], nodes[index]))
        index = index[order]
        first = np.concatenate([[True], nodes[index][1:] != nodes[index][:-1]])
        index = index[first]
        slave = nodes[index]
        gap = p.gap[index]
        k = self.penalty[slave]
        masters = segment_nodes[index]
        weights = shape_functions(p.xi[index])
        normal = p.normal[index]
        d = self._displacement
        relative = d[slave] - (weights[:, 0, None] * d[masters[:, 0]] + weights[:, 1, None] * d[masters[:, 1]]
                               + weights[:, 2, None] * d[masters[:, 2]])
        approach = -(relative[:, 0] * normal[:, 0] + relative[:, 1] * normal[:, 1])
        limit = (self._engaged[slave] + growth[slave] + 2.0 * np.maximum(approach, 0.0)
                 + retreat_factor[slave] * np.minimum(approach, 0.0))
        limited = -gap > limit
        held = np.maximum(np.minimum(-gap, limit), 0.0)
        engaged[slave] = held
        magnitude = np.maximum(k * held + self._damping_coefficient[slave] * approach * inverse_dt, 0.0)
        force = magnitude[:, None] * normal
        n = self._frame.n_nodes
        for c in range(2):
            forces[:, c] += np.bincount(slave, force[:, c], n)
            for j in range(3):
                forces[:, c] -= np.bincount(masters[:, j], force[:, c] * weights[:, j], n)
        return slave, gap, float(0.5 * np.sum(k * held * held)), int(limited.sum())

    def _corner_contacts(self, positions: np.ndarray, nodes: np.ndarray, segs: np.ndarray, segment_nodes: np.ndarray,
                         p, valid: np.ndarray) -> None:
        """Make the pairs whose slave lies in the wedge behind its segment's corner with the
        neighbouring segment (:func:`~dolfdens.contact.projection.corner_projection`) contacts with
        the corner vertex: their gap and normal in ``p`` and ``valid`` are set in place (the
        closest point stays clamped at the vertex, which takes the whole reaction)."""
        end_b = p.xi > 0.0
        neighbour = np.where(end_b, self._segment_next[segs], self._segment_previous[segs])
        outside = np.nonzero(~p.inside & (p.gap < 0.0) & (neighbour >= 0))[0]
        if not len(outside):
            return
        ends = segment_nodes[outside]
        vertex = np.where(end_b[outside, None], positions[ends[:, 1]], positions[ends[:, 0]])
        other = self._frame.segments[neighbour[outside]]
        other_xi = np.where(end_b[outside], -1.0, 1.0)  # the vertex is the neighbour's other end
        other_normal = segment_normals(other_xi, positions[other[:, 0]], positions[other[:, 1]], positions[other[:, 2]])
        wedge, normal, gap = corner_projection(positions[nodes[outside]], vertex, p.normal[outside], other_normal,
                                               np.where(end_b[outside], 1.0, -1.0))
        depth = np.minimum(self._depth[segs[outside]], self._depth[neighbour[outside]])
        wedge &= gap > -depth
        corner = outside[wedge]
        p.normal[corner], p.gap[corner] = normal[wedge], gap[wedge]
        valid[corner] = True

    def _slave_face_normals(self, positions: np.ndarray, slaves: np.ndarray) -> np.ndarray:
        """Outward normals (n, 2, 2) of the two segments at each slave node, at the node."""
        faces, xi = self._node_faces[slaves].ravel(), self._node_face_xi[slaves].ravel()
        ends = self._frame.segments[faces]
        normals = segment_normals(xi, positions[ends[:, 0]], positions[ends[:, 1]], positions[ends[:, 2]])
        return normals.reshape(len(slaves), 2, 2)

    def stored_energy(self) -> float:
        """This rank's share of the penalty energy ½ Σ k g² (pJ)."""
        return self._energy

    def omega2_bound(self, mass, omega2_material: float) -> float:
        """The ω² a penalty spring adds: k (1/m_slave + Σ N_j²/m_j) ≈ 2 max_i k_i/m_i (masters taken as
        heavy as slaves). On the first call the penalties are capped (:func:`cap_penalty`). Collective."""
        masses = _owned_node_masses(self.surface, mass)
        comm = self.surface.comm
        if not self._capped:
            self._slave_penalty, capped = cap_penalty(self._slave_penalty, masses, omega2_material, self.penalty_cap)
            self.capped_nodes = comm.allreduce(capped, op=MPI.SUM)
            self.penalty[self._slaves] = self._slave_penalty
            self._capped = True
        self._damping_coefficient[self._slaves] = 2.0 * self.damping * np.sqrt(masses * self._slave_penalty)
        local = float(np.max(self._slave_penalty / masses)) if len(masses) else 0.0
        return 2.0 * comm.allreduce(local, op=MPI.MAX)

    def report(self) -> dict:
        """Active contacts, deepest penetration (µm and fraction of the local wall), candidate pairs and
        contacts whose acting depth the engagement limit held back (``engaging``), on all ranks."""
        comm = self.surface.comm
        active = comm.allreduce(len(self._active), op=MPI.SUM)
        depth = float(-self._gaps.min()) if len(self._gaps) else 0.0
        relative = float(np.max(-self._gaps / self.thickness[self._active])) if len(self._gaps) else 0.0
        return {"active": active, "max_penetration_um": comm.allreduce(depth, op=MPI.MAX),
                "max_penetration_fraction": comm.allreduce(relative, op=MPI.MAX),
                "energy_pJ": comm.allreduce(self._energy, op=MPI.SUM),
                "candidate_pairs": comm.allreduce(self.candidate_pairs, op=MPI.SUM),
                "engaging": comm.allreduce(self.engaging, op=MPI.SUM)}

    # ---------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """This rank's contact state: the slaves' holds, damping and last positions, and the pairs of
        the last search (in frame numbering, with the frame's segments under the halo exchange)."""
        # "slave_rows" marks per-slave arrays (checkpoints hold numbers and arrays only)
        held = {"slave_rows": 1, "damping_coefficient": self._slave_values(self._damping_coefficient)}
        if self._engaged is not None:
            held["engaged"] = self._slave_values(self._engaged)
            held["caught"] = self._slave_values(self._caught).astype(float)
        if self._previous is not None:
            held["previous_positions"] = self._previous
            if self._previous_time is not None:
                held["previous_time"] = float(self._previous_time)
        if self._search_positions is None:
            return held
        held.update(search_positions=self._search_positions, candidate_nodes=self._candidate_nodes,
                    candidate_segments=self._candidate_segments)
        if self.exchange == "halo":
            held["frame_segments"] = self._frame.segment_ids
        return held

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict` — of either exchange, or of a version that kept whole-surface
        arrays (its checkpoints have no ``slave_rows``). Collective under the halo exchange."""
        surface = self.surface
        whole = "slave_rows" not in state  # per-node arrays of the whole surface
        saved_frame = np.asarray(state["frame_segments"], dtype=np.int64) if "frame_segments" in state else None

        def slave_rows(key):
            values = np.array(state[key], dtype=float)
            return values[surface.owned_surface_nodes] if whole else values

        # the pairs of the last search, numbered on the whole surface
        nodes = segments = None
        if "search_positions" in state:
            nodes = np.asarray(state["candidate_nodes"], dtype=np.int64)
            segments = np.asarray(state["candidate_segments"], dtype=np.int64)
            if saved_frame is not None:  # saved by the halo exchange: nodes are slave numbers
                nodes, segments = surface.owned_surface_nodes[nodes], saved_frame[segments]
        if self.exchange == "halo":
            frame_segments = saved_frame if saved_frame is not None else \
                (segments if segments is not None else np.zeros(0, dtype=np.int64))
            self._set_frame(build_halo(surface, self._frame_segments(frame_segments), self._owners))
        # a checkpoint written before the engagement limit existed: its contacts are taken as fully held
        self._engaged = self._spread(slave_rows("engaged")) if "engaged" in state else None
        # a checkpoint written before holds could be caught deep: none is
        self._caught = self._spread(slave_rows("caught") > 0.5) if "caught" in state else \
            np.zeros(self._frame.n_nodes, dtype=bool)
        self._previous = slave_rows("previous_positions") if "previous_positions" in state else None
        self._previous_time = float(state["previous_time"]) if "previous_time" in state else None
        if "damping_coefficient" in state:
            self._damping_coefficient = self._spread(slave_rows("damping_coefficient"))
        if nodes is None:
            self._search_positions = None
            return
        self._search_positions = slave_rows("search_positions")
        if self.exchange == "halo":
            slave_number = np.empty(surface.n_nodes, dtype=np.int64)
            slave_number[surface.owned_surface_nodes] = np.arange(len(surface.owned_surface_nodes))
            nodes, segments = slave_number[nodes], np.searchsorted(self._frame.segment_ids, segments)
        self._candidate_nodes, self._candidate_segments = nodes, segments


class RigidPlate:
    """A rigid straight plate y = y₀ + Δy(t) pressing on a surface from above or below.

    Parameters
    ----------
    name
        Label in reports (``"top"``, ``"bottom"``).
    surface
        The surface it touches (the outer boundary of the section).
    position
        Initial height y₀ of the plate (µm).
    side
        ``"top"`` (the plate is above the section, its normal points down) or ``"bottom"``.
    motion
        t (s) → (Δx, Δy) of the plate (µm).
    tie_tangential
        Couple the horizontal motion of the nodes in contact to the plate's (P1 holds them, P2
        oscillates them): a penalty spring, of the same stiffness as the normal one, to the point
        of the plate where the node first touched it. Otherwise frictionless.
    tie_depth
        With ``tie_tangential``: only the nodes that lie within this distance (µm) of the plate's
        initial position in the undeformed section — the node row the plate starts on — are tied;
        every other node that touches the plate later slides on it without friction. ``None``
        ties every node that touches.
    tie_friction
        With ``tie_tangential``: the tie holds a node up to this many times its normal force
        (a Coulomb coefficient μ); beyond it the node slides, its anchor following so that the
        pull stays at μ × the normal force. ``None``: the tie holds whatever the pull. Without a
        limit a tie is a grip, not friction: on a node that reaches the plate late, at a corner the
        crush has rolled onto it, or a node of the first row that the section spreading beneath
        it drags sideways, the spring's pull exceeds the normal force (2–5 times, at the corners
        of the compressed TW section where elements turned inside out) and shears the corner.
    penalty_cap
        Cap of a node's penalty as a fraction of m_i ω²_material (the normal and the tangential
        spring together stay within 2 × this fraction, as for self-contact).
    """

    def __init__(self, name: str, surface: ContactSurface, position: float, side: str, motion,
                 tie_tangential: bool = False, penalty_cap: float = DEFAULT_PENALTY_CAP,
                 tie_depth: float | None = None, tie_friction: float | None = None):
        if side not in ("top", "bottom"):
            raise InputError(f"plate side {side!r} must be 'top' or 'bottom'")
        if tie_depth is not None and not tie_depth >= 0:
            raise InputError(f"tie depth {tie_depth!r} must be a distance ≥ 0 (µm), or None to tie every node")
        self.name = name
        self.surface = surface
        self.position = float(position)
        self.sign = -1.0 if side == "top" else 1.0  # plate normal, pointing into the section
        self.motion = motion
        self.tie_tangential = tie_tangential
        self.penalty = surface.node_penalty()[surface.owned_surface_nodes]
        self.penalty_cap = float(penalty_cap)
        self.capped_nodes = 0
        self._capped = False
        self.thickness = surface.node_thickness()[surface.owned_surface_nodes]
        self._nodes = surface.owned_local_nodes
        self._dofs = node_dofs(surface.owned_local_nodes)  # (x, y) dof of each node in turn
        self._y_dofs = np.ascontiguousarray(self._dofs[1::2])
        self._anchor = np.full(len(self._nodes), np.nan)  # x of the node relative to the plate at first touch
        start_gap = self.sign * (surface.reference_positions[surface.owned_surface_nodes, 1] - self.position)
        self._tieable = np.ones(len(self._nodes), dtype=bool) if tie_depth is None else start_gap <= tie_depth
        self.tie_depth = tie_depth
        if tie_friction is not None and not tie_friction > 0:
            raise InputError(f"tie friction coefficient {tie_friction!r} must be positive, or None for a tie "
                             f"without a limit")
        self.tie_friction = None if tie_friction is None else float(tie_friction)
        self._friction_work = 0.0  # energy the sliding of tied nodes has dissipated (pJ per µm)
        self._sliding = 0
        self._energy = 0.0
        self._force = np.zeros(2)
        self._active = 0
        self._depth = 0.0
        self._relative_depth = 0.0

    def plate_position(self, t: float) -> tuple[float, float]:
        dx, dy = self.motion(t)
        return float(dx), self.position + float(dy)

    def compute(self, state) -> tuple[np.ndarray, np.ndarray]:
        positions = state.positions.reshape(-1)  # flat (x, y) per node: flat takes are fast, column takes copy
        dx, y_plate = self.plate_position(state.time)
        gap = self.sign * (np.take(positions, self._y_dofs) - y_plate)
        # only the nodes that touch get a force: the rest of the step's work is on them alone
        touching = np.flatnonzero(gap < 0.0)
        gap = gap[touching]
        k = self.penalty[touching]
        values = np.zeros((len(touching), 2))
        values[:, 1] = -k * gap * self.sign
        energy = 0.5 * np.sum(k * gap * gap)
        if self.tie_tangential:
            x = np.take(positions, 2 * np.take(self._nodes, touching))
            tieable = self._tieable[touching]
            anchor = self._anchor[touching]
            new = np.isnan(anchor) & tieable
            anchor[new] = x[new] - dx
            slip = np.where(tieable, x - dx - anchor, 0.0)
            if self.tie_friction is not None:
                # Coulomb: the tie holds up to μ × the normal force; beyond it the node slides and its
                # anchor follows, so that the spring's pull stays at the limit
                limit = self.tie_friction * -gap
                sliding = np.abs(slip) > limit
                if np.any(sliding):
                    held = np.sign(slip[sliding]) * limit[sliding]
                    self._friction_work += float(np.sum(k[sliding] * limit[sliding]
                                                        * np.abs(slip[sliding] - held)))
                    anchor[sliding] += slip[sliding] - held
                    slip[sliding] = held
                self._sliding = int(sliding.sum())
            # a node that leaves the plate lets go of its anchor
            self._anchor.fill(np.nan)
            self._anchor[touching] = anchor
            values[:, 0] = -k * slip
            energy += 0.5 * np.sum(k * slip * slip)
        self._energy = float(energy)
        self._force = -values.sum(axis=0)
        self._active = len(touching)
        self._depth = float(-gap.min()) if self._active else 0.0
        self._relative_depth = float(np.max(-gap / self.thickness[touching])) if self._active else 0.0
        full = np.zeros((len(self._nodes), 2))  # every owned node's force, zero off the plate
        full[touching] = values
        return self._dofs, full.ravel()

    def stored_energy(self) -> float:
        return self._energy

    def omega2_bound(self, mass, omega2_material: float) -> float:
        """k_i/m_i of the stiffest node (a rigid plate has no mass of its own); penalties capped first."""
        masses = _owned_node_masses(self.surface, mass)
        if not self._capped:
            self.penalty, self.capped_nodes = cap_penalty(self.penalty, masses, omega2_material, 2 * self.penalty_cap)
            self._capped = True
        local = float(np.max(self.penalty / masses)) if len(masses) else 0.0
        return self.surface.comm.allreduce(local, op=MPI.MAX)

    def reaction(self) -> np.ndarray:
        """Force (µN per µm of depth) the section exerts on the plate, summed over ranks."""
        return self.surface.comm.allreduce(self._force, op=MPI.SUM)

    def report(self) -> dict:
        comm = self.surface.comm
        force = self.reaction()
        return {"active": comm.allreduce(self._active, op=MPI.SUM), "force_x_uN": float(force[0]),
                "force_y_uN": float(force[1]), "max_penetration_um": comm.allreduce(self._depth, op=MPI.MAX),
                "max_penetration_fraction": comm.allreduce(self._relative_depth, op=MPI.MAX),
                "energy_pJ": comm.allreduce(self._energy, op=MPI.SUM),
                "sliding": comm.allreduce(self._sliding, op=MPI.SUM),
                "friction_pJ": comm.allreduce(self._friction_work, op=MPI.SUM)}

    def state_dict(self) -> dict:
        return {"anchor": self._anchor, "friction_work": self._friction_work}

    def load_state_dict(self, state: dict) -> None:
        if "anchor" in state:
            self._anchor = np.asarray(state["anchor"], dtype=float)
        self._friction_work = float(state.get("friction_work", 0.0))
