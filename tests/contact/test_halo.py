"""The halo exchange of contact (dolfdens.contact.halo) against the replicated surface it replaces:
on ew_small's lumens, closing step by step until their walls overlap, the same pairs and the same
forces at every node on 1 and 2 ranks; a rank's frame is a part of the surface, not all of it; a
restart from either exchange's state goes on as the run would have; runaway motion on one rank
stops every rank."""
from __future__ import annotations

import copy

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens.contact import SelfContact
from dolfdens.errors import RunawayMotion
from dolfdens.solvers.problem import StepState

from tests.paths import MESHES

#: Two summation orders of a few forces per node, relative to the largest force.
RTOL = 1e-12
STEPS = 40


def build(comm, tmp_path):
    from dolfdens.protocols import setup
    from dolfdens.protocols.config import config_from_dict

    config = config_from_dict({"tissue": {"mesh": str(MESHES / "ew_small")}})
    return setup.build(config, tmp_path, comm)


def closing_lumens(dens):
    """Step states in which every lumen of ew_small flattens about its own middle, from open (scale
    0.5 of its height) until its top and bottom walls have passed each other by 0.1–0.3 µm, with a
    sideways wobble that changes from step to step (searches at many steps, contacts made by motion
    and found deep, slaves that change masters)."""
    surface = dens.lumens
    V = dens.body.V
    X = V.tabulate_dof_coordinates()[:, :2].copy()
    index_map = V.dofmap.index_map
    n_local = index_map.size_local + index_map.num_ghosts
    global_nodes = index_map.local_to_global(np.arange(n_local, dtype=np.int32))
    at = np.searchsorted(surface.node_global, global_nodes)
    on_surface = (at < surface.n_nodes) & (surface.node_global[np.minimum(at, surface.n_nodes - 1)] == global_nodes)
    loops = surface.loop[at[on_surface]]
    reference = surface.reference_positions
    middle = np.array([0.5 * (reference[surface.loop == k, 1].min() + reference[surface.loop == k, 1].max())
                       for k in range(len(surface.loop_length))])
    height = np.array([np.ptp(reference[surface.loop == k, 1]) for k in range(len(surface.loop_length))])
    nodes = X[on_surface]

    def state(step: int) -> StepState:
        scale = 0.5 - (0.5 + 0.2 / height[loops]) * step / (STEPS - 1)
        moved = nodes.copy()
        moved[:, 1] = middle[loops] + scale * (nodes[:, 1] - middle[loops])
        moved[:, 0] += 0.05 * np.sin(0.4 * nodes[:, 1] + 0.3 * step)
        u = np.zeros_like(X)
        u[on_surface] = moved - nodes
        return StepState(step, 1e-4 * step, 1e-4, u.ravel(), np.zeros(u.size), X)

    return state


def surface_forces(contact: SelfContact, values: np.ndarray) -> np.ndarray:
    """The forces (n_nodes, 2) at every surface node, all-gathered, from each rank's owned values."""
    return contact.surface.gather_node_values(values.reshape(-1, 2))


def pairs_on_surface(contact: SelfContact) -> np.ndarray:
    """The candidate pairs of the last search as (surface node, surface segment) rows."""
    nodes, segments = contact._candidate_nodes, contact._candidate_segments
    if contact.exchange == "halo":
        nodes = contact.surface.owned_surface_nodes[nodes]
        segments = contact._frame.segment_ids[segments]
    return np.column_stack([nodes, segments])


def run_both(comm, tmp_path, kernel="auto"):
    dens = build(comm, tmp_path)
    state = closing_lumens(dens)
    contacts = {exchange: SelfContact("lumens", dens.lumens, kernel=kernel, exchange=exchange)
                for exchange in ("replicated", "halo")}
    mass = dens.solver.mass
    for contact in contacts.values():
        contact.omega2_bound(mass, 1e10)  # caps the penalties and turns the contact damping on
    return dens, state, contacts


@pytest.mark.parametrize("kernel", ["native", "numpy"])
def test_the_halo_exchange_gives_the_forces_of_the_whole_surface(tmp_path, kernel):
    """On one rank the halo frame numbers nodes and segments its own way; the pairs, the forces at
    every node, the energy and the engagement are those of the whole surface at every step."""
    _compare_exchanges(MPI.COMM_SELF, tmp_path, kernel)


@pytest.mark.mpi(min_size=2)
def test_the_halo_exchange_gives_the_forces_of_the_replicated_surface_on_two_ranks(tmp_path):
    """On 2 ranks, pairs across the partition: each rank's pairs are those of the replicated search,
    in the same order, and the forces at every node agree to round-off at every step."""
    _compare_exchanges(MPI.COMM_WORLD, tmp_path, "auto")


def _compare_exchanges(comm, tmp_path, kernel):
    dens, state, contacts = run_both(comm, tmp_path, kernel)
    replicated, halo = contacts["replicated"], contacts["halo"]
    active, engaging = 0, 0
    for step in range(STEPS):
        values = {name: contact.compute(state(step))[1] for name, contact in contacts.items()}
        assert np.array_equal(pairs_on_surface(halo), pairs_on_surface(replicated))
        forces = {name: surface_forces(contacts[name], v) for name, v in values.items()}
        scale = max(np.abs(forces["replicated"]).max(), 1e-300)
        assert np.abs(forces["halo"] - forces["replicated"]).max() <= RTOL * scale, f"step {step}"
        energy = {name: comm.allreduce(c.stored_energy(), op=MPI.SUM) for name, c in contacts.items()}
        assert energy["halo"] == pytest.approx(energy["replicated"], rel=RTOL, abs=1e-300)
        report = {name: c.report() for name, c in contacts.items()}
        assert report["halo"]["active"] == report["replicated"]["active"]
        assert report["halo"]["engaging"] == report["replicated"]["engaging"]
        active, engaging = max(active, report["halo"]["active"]), max(engaging, report["halo"]["engaging"])
    assert active > 200 and engaging > 0, "the states must close the lumens"
    assert halo.searches == replicated.searches > 5


@pytest.mark.mpi(min_size=2)
def test_a_rank_works_on_part_of_the_surface(tmp_path):
    """A rank's frame (its slaves and the nodes near them) holds a part of the lumen surface, and
    some of it comes from the other rank (lumens cut by the partition)."""
    comm = MPI.COMM_WORLD
    dens = build(comm, tmp_path)
    contact = SelfContact("lumens", dens.lumens)
    assert contact.exchange == "halo"
    contact.compute(closing_lumens(dens)(STEPS - 1))
    frame = contact._frame
    assert frame.n_halo > 0 and comm.allreduce(frame.n_halo, op=MPI.SUM) > 50
    assert comm.allreduce(frame.n_nodes, op=MPI.MAX) < 0.75 * dens.lumens.n_nodes
    # the forces come back with one row per node and rank (summed by plain indexed addition)
    assert all(len(np.unique(indices)) == len(indices) for _, indices in frame.send)
    assert len(np.unique(frame.node_ids)) == frame.n_nodes


@pytest.mark.parametrize("comm", [MPI.COMM_SELF, pytest.param(MPI.COMM_WORLD, marks=pytest.mark.mpi(min_size=2))],
                         ids=["1 rank", "2 ranks"])
def test_a_restart_goes_on_as_the_run_would_have(tmp_path, comm):
    """Each exchange's state, taken after step 25 of the closing lumens, loaded into a fresh contact
    of the same exchange gives at step 26 the forces of the run that went on (exactly, with as many
    searches); loaded into the other exchange — a checkpoint of a version that replicated the
    surface, resumed by one with the halo — the same forces to round-off."""
    dens, state, contacts = run_both(comm, tmp_path)
    for step in range(26):
        for contact in contacts.values():
            contact.compute(state(step))
    # copies, as the stepper takes them: a contact updates its arrays in place
    saved = {name: copy.deepcopy(contact.state_dict()) for name, contact in contacts.items()}
    searches = {name: contact.searches for name, contact in contacts.items()}
    expected = {name: surface_forces(contact, contact.compute(state(26))[1]) for name, contact in contacts.items()}
    scale = np.abs(expected["replicated"]).max()
    assert scale > 0
    for saved_by in ("replicated", "halo"):
        for resumed_by in ("replicated", "halo"):
            fresh = SelfContact("lumens", dens.lumens, exchange=resumed_by)
            fresh.omega2_bound(dens.solver.mass, 1e10)
            fresh.load_state_dict(saved[saved_by])
            forces = surface_forces(fresh, fresh.compute(state(26))[1])
            if saved_by == resumed_by:
                assert np.array_equal(forces, expected[saved_by])
                assert fresh.searches == contacts[saved_by].searches - searches[saved_by]
            else:
                assert np.abs(forces - expected[resumed_by]).max() <= RTOL * scale


def test_a_checkpoint_of_whole_surface_arrays_is_taken_up(tmp_path):
    """Checkpoints written before the halo exchange held the contact's arrays for the whole surface
    and no ``slave_rows`` entry; a resume takes the slaves' rows of them."""
    dens, state, contacts = run_both(MPI.COMM_SELF, tmp_path)
    contact = contacts["replicated"]
    for step in range(26):
        contact.compute(state(step))
    saved = copy.deepcopy(contact.state_dict())
    order = np.argsort(contact.surface.owned_surface_nodes)  # whole-surface rows: by surface node
    old = {key: (value[order] if key in ("engaged", "caught", "damping_coefficient", "previous_positions",
                                         "search_positions") else value)
           for key, value in saved.items() if key != "slave_rows"}
    expected = surface_forces(contact, contact.compute(state(26))[1])
    for exchange in ("replicated", "halo"):
        fresh = SelfContact("lumens", dens.lumens, exchange=exchange)
        fresh.omega2_bound(dens.solver.mass, 1e10)
        fresh.load_state_dict(old)
        forces = surface_forces(fresh, fresh.compute(state(26))[1])
        assert np.abs(forces - expected).max() <= RTOL * np.abs(expected).max()


@pytest.mark.mpi(min_size=2)
def test_runaway_motion_on_one_rank_stops_every_rank(tmp_path):
    """A NaN on one rank's surface raises RunawayMotion on every rank (the stepper retries or aborts
    on all of them; a rank left waiting in the next exchange would hang the run)."""
    comm = MPI.COMM_WORLD
    dens = build(comm, tmp_path)
    contact = SelfContact("lumens", dens.lumens)
    good = closing_lumens(dens)(0)
    contact.compute(good)
    u = good.displacement.copy()
    if comm.rank == 1:
        u[2 * contact.surface.owned_local_nodes[0]] = np.nan
    contact.request_search()
    with pytest.raises(RunawayMotion):
        contact.compute(StepState(1, 1e-4, 1e-4, u, np.zeros(u.size), good._reference))
