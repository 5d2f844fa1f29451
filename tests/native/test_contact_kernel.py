"""The compiled self-contact kernel (dolfdens.native.contact) against its numpy reference
(SelfContact's own numpy path), on states where many pairs overlap: the same forces at every
surface node and the same penalty energy to round-off, the same active slaves and gaps, the same
answer where positions are NaN; and the collective choice of the kernel."""
from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens import _compat
from dolfdens.contact import SelfContact, contact_surface
from dolfdens.contact.penalty import choose_kernel
from dolfdens.errors import InputError, RunawayMotion
from dolfdens.model import materials
from dolfdens.solvers.problem import StepState

from tests.mechanics_util import gmsh_mesh, hollow_square_geometry, isotropic_stiffness, ring_geometry

#: Two summation orders of a few forces per node, relative to the largest force.
RTOL = 1e-12


def squeezed(build, h: float, squeeze, tags, comm=MPI.COMM_SELF, then=None):
    """Both paths' contact on the mesh of ``build`` with the displacement ``squeeze(x)`` (and, if
    given, at a second state ``then(x)`` with the pairs of the first search)."""
    mesh, _, facet_tags = gmsh_mesh(comm, build, h)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    surface = contact_surface(V, facet_tags, tags, stiffness)
    x = V.tabulate_dof_coordinates()[:, :2]
    state = StepState(0, 0.0, 1e-6, squeeze(x).ravel(), np.zeros(x.size), x)
    results = {}
    for kernel in ("native", "numpy"):
        contact = SelfContact("lumen", surface, kernel=kernel)
        dofs, values = contact.compute(state)
        if then is not None:
            dofs, values = contact.compute(StepState(1, 1e-6, 1e-6, then(x).ravel(), np.zeros(x.size), x))
        results[kernel] = (values, contact.stored_energy(), contact._active.copy(), contact._gaps.copy(),
                           contact.candidate_pairs)
    return results


def ring_squeeze(x):
    """The middle of a ring pushed together until its lumen walls overlap by about 0.1 µm."""
    u = np.zeros_like(x)
    weight = np.clip((3.0 - np.abs(x[:, 0])) / 0.5, 0.0, 1.0)
    u[:, 1] = -np.sign(x[:, 1]) * 3.25 * weight
    return u


def square_fold(x):
    """The top half of a hollow square (lumen from 1 to 9 µm) moved down by 8.1 µm with a wiggle and
    a sideways shift: its lumen walls overlap by 0.05–0.15 µm along their length, at varying angles."""
    u = np.zeros_like(x)
    t = np.clip(x[:, 1] - 4.5, 0.0, 1.0)
    weight = t * t * (3.0 - 2.0 * t)
    u[:, 1] = -weight * (8.1 + 0.05 * np.sin(1.3 * x[:, 0]))
    u[:, 0] = 0.2 * weight
    return u


def corner_fold(x):
    """The top half of a square tube with a sharp lumen (from 1 to 9 µm) moved down by 8.15 µm and
    left by 0.3 µm: its lumen face lies 0.15 µm behind the bottom one, and its left end in the
    wedge behind the lumen's corner at (1, 1), where only the corner vertex is close."""
    u = np.zeros_like(x)
    t = np.clip(x[:, 1] - 4.5, 0.0, 1.0)
    weight = t * t * (3.0 - 2.0 * t)
    u[:, 1] = -8.15 * weight
    u[:, 0] = -0.3 * weight
    return u


@pytest.mark.parametrize("case", ["ring", "square", "corner"])
def test_the_kernel_gives_the_numpy_forces_on_overlapping_walls(case):
    if case == "ring":
        results = squeezed(ring_geometry(4.0, 3.2), 0.4, ring_squeeze, [1001])
    elif case == "square":
        results = squeezed(hollow_square_geometry(10.0, 1.0, 1.0), 0.5, square_fold, [1001])
    else:
        results = squeezed(hollow_square_geometry(10.0, 1.0, 0.0), 0.5, corner_fold, [1001])
    native, reference = results["native"], results["numpy"]
    assert native[4] == reference[4] > 0  # the same candidates
    assert len(reference[2]) > 5, "the state must have contacts to compare"
    scale = np.abs(reference[0]).max()
    assert np.abs(native[0] - reference[0]).max() <= RTOL * scale
    assert native[1] == pytest.approx(reference[1], rel=RTOL)
    order_native, order_reference = np.argsort(native[2]), np.argsort(reference[2])
    assert np.array_equal(native[2][order_native], reference[2][order_reference])
    assert np.allclose(native[3][order_native], reference[3][order_reference], rtol=RTOL, atol=0.0)


def test_the_kernel_and_numpy_take_hold_of_a_deep_contact_alike():
    """The ring's walls found overlapping by 0.1–0.33 µm at once, with the engagement limit at
    0.008 µm per call, then pressed on by 0.008 µm a call: the holds caught deep grow by twice the
    approach only, so the shallow contacts catch up with their penetration before the deep ones;
    then drawn back by 0.004 µm a call, the caught holds giving back twice the retreat, down to
    nothing for some after 30 calls — both paths agree at every call on the forces, the energy, how many contacts
    are still held back and which are caught."""
    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, ring_geometry(4.0, 3.2), 0.4)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    surface = contact_surface(V, facet_tags, [1001], stiffness, thickness_by_tag={1001: 0.8})
    x = V.tabulate_dof_coordinates()[:, :2]
    contacts = {kernel: SelfContact("lumen", surface, kernel=kernel) for kernel in ("native", "numpy")}
    engaging = []
    for call in range(45):
        factor = 1.0 + min(call, 14) * 0.004 / 3.25 - max(call - 14, 0) * 0.002 / 3.25
        u = ring_squeeze(x) * factor
        state = StepState(call, call * 1e-6, 1e-6, u.ravel(), np.zeros(x.size), x)
        values = {kernel: contact.compute(state)[1].copy() for kernel, contact in contacts.items()}
        native, reference = contacts["native"], contacts["numpy"]
        assert np.abs(values["native"] - values["numpy"]).max() <= RTOL * np.abs(values["numpy"]).max()
        assert native.stored_energy() == pytest.approx(reference.stored_energy(), rel=RTOL)
        assert native.engaging == reference.engaging
        assert np.array_equal(native._caught, reference._caught)
        engaging.append((reference.engaging, len(reference._active)))
        if call == 14:
            pressed, caught_pressed = reference._engaged.copy(), reference._caught.copy()
        if call == 24:
            drawn_back, caught_drawn_back = reference._engaged.copy(), reference._caught.copy()
    assert engaging[0][0] == engaging[0][1] > 5  # at first every contact is held back
    assert 0 < engaging[14][0] < engaging[14][1]  # the shallow ones have caught up, the deep not yet
    caught = caught_pressed & caught_drawn_back
    # each wall drawn back by 0.02 µm: a retreat of up to 0.04 µm, of which twice is given back
    given_back = pressed[caught] - drawn_back[caught]
    assert np.count_nonzero(given_back > 0.078) >= 8 and given_back.max() <= 0.08 + 1e-12
    assert (reference._engaged[reference._active] == 0.0).any()  # by the end some down to nothing


def test_nan_positions_are_treated_alike():
    """A state in which some lumen nodes are NaN (a run blowing up between two health checks), on the
    pairs of the last search: no pair with a NaN node is a contact in either path, and the rest
    agrees — the kernel does not turn NaN into a finite position by clamping. The step itself
    refuses such a state at once, on every rank (RunawayMotion: the stepper retries)."""
    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, ring_geometry(4.0, 3.2), 0.4)
    V = _compat.vector_function_space(mesh)
    surface = contact_surface(V, facet_tags, [1001], materials.stiffness_function(mesh, isotropic_stiffness()))
    x = V.tabulate_dof_coordinates()[:, :2]
    squeezed_x = x + ring_squeeze(x)
    broken = squeezed_x.copy()
    broken[(x[:, 0] > 0.15) & (x[:, 0] < 0.4)] = np.nan
    results = {}
    for kernel in ("native", "numpy"):
        contact = SelfContact("lumen", surface, kernel=kernel)
        contact.compute(StepState(0, 0.0, 1e-6, ring_squeeze(x).ravel(), np.zeros(x.size), x))
        positions = surface.gather_positions(broken)
        nan_nodes = np.isnan(positions[:, 0])
        pair_nodes = np.column_stack([contact._candidate_nodes, surface.segments[contact._candidate_segments]])
        assert nan_nodes[pair_nodes].any(axis=1).sum() > 10, "some pairs of the search must have NaN nodes"
        forces = contact.pair_forces(positions, 0.0).copy()
        results[kernel] = (forces, contact._active.copy())
        with pytest.raises(RunawayMotion, match="NaN"):
            contact.compute(StepState(1, 1e-6, 1e-6, (broken - x).ravel(), np.zeros(x.size), x))
    (native, native_active), (reference, reference_active) = results["native"], results["numpy"]
    assert np.isfinite(native).all() and np.isfinite(reference).all()
    assert not nan_nodes[native_active].any() and not nan_nodes[reference_active].any()
    assert np.abs(native - reference).max() <= RTOL * np.abs(reference).max()
    assert np.array_equal(np.sort(native_active), np.sort(reference_active)) and len(reference_active) > 0


def test_the_kernel_choice_is_checked_and_collective():
    assert choose_kernel("numpy", MPI.COMM_WORLD) is None
    assert choose_kernel("auto", MPI.COMM_WORLD) is not None  # the machine has a compiler
    with pytest.raises(InputError, match="contact kernel"):
        choose_kernel("fast", MPI.COMM_WORLD)


@pytest.mark.mpi(min_size=2)
def test_a_rank_without_the_kernels_takes_every_rank_off_them(monkeypatch):
    """Rank 1 cannot build any kernel (a missing compiler on one node): every rank then assembles
    the internal force from UFL, updates in numpy and does contact in numpy — no rank is left on a
    path the others do not take, which would hang the collectives of a step."""
    from dolfdens.contact import penalty
    from dolfdens.native import forces as native_forces
    from dolfdens.native.element_tangent import CompiledElementTangent
    from dolfdens.native.kinematics import CompiledKinematics
    from dolfdens.native.loader import NativeKernelUnavailable
    from dolfdens.solvers import explicit
    from dolfdens.solvers.explicit import ExplicitSettings, ExplicitSolver
    from dolfdens.solvers.problem import Body

    from tests.mechanics_util import RHO_TEST, rectangle

    comm = MPI.COMM_WORLD

    def unavailable(*args, **kwargs):
        raise NativeKernelUnavailable("no C compiler on this node (test)")

    if comm.rank == 1:
        monkeypatch.setattr(native_forces, "library", unavailable)
        monkeypatch.setattr(explicit.CompiledUpdate, "load", classmethod(lambda cls: unavailable()))
        monkeypatch.setattr(penalty.CompiledSelfContact, "load", classmethod(lambda cls: unavailable()))
        monkeypatch.setattr(CompiledKinematics, "load", classmethod(lambda cls: unavailable()))
        monkeypatch.setattr(CompiledElementTangent, "load", classmethod(lambda cls: unavailable()))
    mesh = rectangle(comm, 4.0, 2.0, 4, 2)
    body = Body(_compat.vector_function_space(mesh), materials.stiffness_function(mesh, isotropic_stiffness()),
                RHO_TEST * 1e12, materials.MaterialModel("hencky"))
    solver = ExplicitSolver(body, settings=ExplicitSettings(time_increment=1e-6))
    assert comm.allgather(solver.force_kernel) == ["ufl"] * comm.size
    assert comm.allgather(solver.compiled_update is None) == [True] * comm.size
    assert comm.allgather(solver.probe.compiled is None) == [True] * comm.size
    tangents = solver.increment.tangents
    assert comm.allgather((tangents.native, tangents.kinematics)) == [(None, None)] * comm.size
    assert comm.allgather(choose_kernel("auto", comm) is None) == [True] * comm.size
    with pytest.raises(Exception, match="not available on every rank"):
        choose_kernel("native", comm)


@pytest.mark.parametrize("direction", ["closing", "opening"])
def test_the_kernel_and_numpy_damp_a_moving_contact_alike(direction):
    """The ring's walls overlapping and moving towards (or away from) each other by 2 % of the
    squeeze within one increment of 1 µs, with contact damping c = 2 ξ √(m k) at ξ = 3 % (masses
    chosen so that c v is a sizeable part of k d): both paths give the same forces; damping adds to
    the push of a closing contact and takes from that of an opening one."""
    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, ring_geometry(4.0, 3.2), 0.4)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    surface = contact_surface(V, facet_tags, [1001], stiffness)
    x = V.tabulate_dof_coordinates()[:, :2]
    first, second = (0.98, 1.0) if direction == "closing" else (1.0, 0.98)
    states = [StepState(0, 0.0, 1e-6, (first * ring_squeeze(x)).ravel(), np.zeros(x.size), x),
              StepState(1, 1e-6, 1e-6, (second * ring_squeeze(x)).ravel(), np.zeros(x.size), x)]
    values = {}
    for damping in (0.0, 0.03):
        for kernel in ("native", "numpy"):
            contact = SelfContact("lumen", surface, damping=damping, kernel=kernel)
            masses = 6e-11 * contact.penalty  # √(m/k) = 7.7e-6 s
            contact._damping_coefficient = 2.0 * damping * np.sqrt(masses * contact.penalty)
            for state in states:
                _, force = contact.compute(state)
            values[damping, kernel] = force.copy()
            assert len(contact._active) > 5
    scale = np.abs(values[0.0, "numpy"]).max()
    for damping in (0.0, 0.03):
        assert np.abs(values[damping, "native"] - values[damping, "numpy"]).max() <= RTOL * scale
    damped, undamped = np.abs(values[0.03, "numpy"]).sum(), np.abs(values[0.0, "numpy"]).sum()
    if direction == "closing":
        assert damped > 1.05 * undamped
    else:
        assert damped < 0.95 * undamped


def test_contact_damping_is_a_fraction_of_critical_and_checked():
    """c = 2 ξ √(m k) per node from the masses the increment's refresh passes in; a damping outside
    [0, 1) is refused by name."""
    from dolfdens.model.mass import lumped_mass

    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, ring_geometry(4.0, 3.2), 0.4)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    surface = contact_surface(V, facet_tags, [1001], stiffness)
    contact = SelfContact("lumen", surface, damping=0.05)
    mass = lumped_mass(V, 1e-12)
    contact.omega2_bound(mass, omega2_material=1e30)  # a cap that never binds
    with mass.vector.localForm() as local:
        nodal = local.array.reshape(-1, 2)[:, 0]
    m = nodal[surface.owned_local_nodes]
    np.testing.assert_allclose(contact._damping_coefficient, 2 * 0.05 * np.sqrt(m * contact.penalty), rtol=1e-14)
    with pytest.raises(InputError, match="contact damping 1.5"):
        SelfContact("lumen", surface, damping=1.5)


def searched(contact: SelfContact, positions: np.ndarray) -> dict:
    """The candidate pairs each path's search finds at ``positions`` (surface nodes, µm)."""
    pairs = {}
    for kernel in ("native", "numpy"):
        contact.use_kernel(kernel)
        contact.search(positions)
        pairs[kernel] = (contact._candidate_nodes.copy(), contact._candidate_segments.copy())
    return pairs


@pytest.fixture(scope="module")
def tissue_contacts(tmp_path_factory):
    """The lumen and outline contacts of ew_small at the run defaults (an outline of CML skins over
    holes and thin walls: many pairs the reference-gap filter leaves out)."""
    from dolfdens.protocols import setup
    from dolfdens.protocols.config import config_from_dict
    from tests.paths import MESHES

    config = config_from_dict({"tissue": {"mesh": str(MESHES / "ew_small")}})
    dens = setup.build(config, tmp_path_factory.mktemp("search"), MPI.COMM_SELF)
    return dens.lumen_contact, dens.outer_contact


@pytest.mark.parametrize("state", ["reference", "squashed"])
@pytest.mark.parametrize("which", ["lumens", "outline"])
def test_the_compiled_search_finds_the_pairs_of_the_reference_search(tissue_contacts, which, state):
    """On ew_small, undeformed and squashed by 40 % with a random jitter of 0.3 µm, with a search
    margin of 3 µm (pairs across the walls and the CML skins, which the reference-gap filter must
    leave out): the grid search in C gives exactly the pairs of the k-d tree search and numpy
    filters, in the same order (the force kernel takes a slave's pairs in order, and its choice
    among equal gaps is the first)."""
    surface = tissue_contacts[0 if which == "lumens" else 1].surface
    contact = SelfContact(which, surface, margin=3.0)
    X = surface.reference_positions
    positions = X.copy()
    if state == "squashed":
        rng = np.random.default_rng(7)
        middle = 0.5 * (X[:, 1].min() + X[:, 1].max())
        positions[:, 1] = middle + 0.6 * (X[:, 1] - middle)
        positions += rng.uniform(-0.3, 0.3, positions.shape)
    pairs = searched(contact, positions)
    assert len(pairs["numpy"][0]) > 1000, "the state must have many candidates to compare"
    for native, reference in zip(pairs["native"], pairs["numpy"]):
        assert np.array_equal(native, reference)


def test_the_compiled_search_finds_the_pairs_on_an_overlapping_fold():
    """The folded hollow square (walls overlapping along their length): the same pairs by both paths,
    and the forces on them as before."""
    results = squeezed(hollow_square_geometry(10.0, 1.0, 1.0), 0.5, square_fold, [1001])
    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, hollow_square_geometry(10.0, 1.0, 1.0), 0.5)
    V = _compat.vector_function_space(mesh)
    surface = contact_surface(V, facet_tags, [1001], materials.stiffness_function(mesh, isotropic_stiffness()))
    x = V.tabulate_dof_coordinates()[:, :2]
    positions = surface.gather_positions(x + square_fold(x))
    pairs = searched(SelfContact("lumen", surface), positions)
    assert len(pairs["numpy"][0]) == results["numpy"][4] > 100
    for native, reference in zip(pairs["native"], pairs["numpy"]):
        assert np.array_equal(native, reference)


def test_the_search_grid_holds_every_centre_once_and_stays_small():
    """The grid of the compiled search: every segment in the cell of its centre, exactly once; cells
    no smaller than the search radius; and no more cells than GRID_CELLS_PER_SEGMENT per segment
    when the radius is tiny against the spread of the centres (a ring-size section)."""
    from dolfdens.native.contact import GRID_CELLS_PER_SEGMENT, centre_grid

    rng = np.random.default_rng(3)
    centres = rng.uniform([-50.0, 10.0], [950.0, 210.0], (5000, 2))
    for radius in (20.0, 1e-3):
        x0, y0, cell, nx, ny, cell_start, cell_segments = centre_grid(centres, radius)
        assert cell >= radius
        assert nx * ny <= GRID_CELLS_PER_SEGMENT * len(centres) + nx + ny + 1
        assert np.array_equal(np.sort(cell_segments), np.arange(len(centres)))
        cell_of = np.repeat(np.arange(nx * ny), np.diff(cell_start))
        ix, iy = cell_of % nx, cell_of // nx
        c = centres[cell_segments]
        assert np.all((x0 + ix * cell <= c[:, 0] + 1e-9) & (c[:, 0] < x0 + (ix + 1) * cell + 1e-9))
        assert np.all((y0 + iy * cell <= c[:, 1] + 1e-9) & (c[:, 1] < y0 + (iy + 1) * cell + 1e-9))
