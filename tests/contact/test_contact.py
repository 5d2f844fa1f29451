"""Penalty contact (docs/theory.md §5): plate on block, ring crush, folding without interpenetration, energy in
an elastic impact, and the same reactions on 1 and 2 ranks. References are stated per test."""
from __future__ import annotations

import numpy as np
import pytest
import ufl
from mpi4py import MPI

import dolfinx
import dolfinx.fem
from dolfdens import _compat
from dolfdens.contact import RigidPlate, SelfContact, contact_surface
from dolfdens.contact.projection import project
from dolfdens.errors import InputError
from dolfdens.model import materials
from dolfdens.solvers import amplitudes
from dolfdens.solvers.explicit import ExplicitSettings, ExplicitSolver
from dolfdens.solvers.problem import Body, PrescribedMotion
from dolfdens.tissue import polygons

from tests.mechanics_util import (E_TEST, NU_TEST, RHO_TEST, block_geometry, component_dofs, gmsh_mesh,
                            hollow_square_geometry, isotropic_stiffness, ring_geometry)

RHO = RHO_TEST * 1e12


def test_projection_on_a_curved_segment():
    """A quarter circle as one quadratic segment: the closest point of a point on the radius through
    ξ is found by Newton; the outward normal of a solid on the left points away from the centre."""
    A, B, M = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]]), np.array([[np.sqrt(0.5), np.sqrt(0.5)]])
    # solid on the left of A→B (counter-clockwise about the origin) is the disc: normal points outward
    points = np.array([[0.8 * np.sqrt(0.5), 0.8 * np.sqrt(0.5)], [1.3 * np.sqrt(0.5), 1.3 * np.sqrt(0.5)]])
    p = project(points, np.repeat(A, 2, 0), np.repeat(B, 2, 0), np.repeat(M, 2, 0))
    assert np.allclose(p.xi, 0.0, atol=1e-12)
    assert np.allclose(p.normal, np.sqrt(0.5), atol=1e-12)
    assert p.gap == pytest.approx([-0.2, 0.3], abs=1e-12)
    far = project(np.array([[2.0, -1.0]]), A, B, M)
    assert not far.inside[0]  # beyond the end A: not in front of this segment


def stepped_block_geometry(gmsh):
    """A 10 × 6 block whose bottom edge has a step: flat from x = 0 to 5, a slanted face up to
    (5.4, 0.9), flat again to x = 10. Cells and the whole boundary tagged 1."""
    points = [(0, 0), (5, 0), (5.4, 0.9), (10, 0.9), (10, 6), (0, 6)]
    tags = [gmsh.model.occ.addPoint(x, y, 0) for x, y in points]
    lines = [gmsh.model.occ.addLine(tags[i], tags[(i + 1) % len(tags)]) for i in range(len(tags))]
    surface = gmsh.model.occ.addPlaneSurface([gmsh.model.occ.addCurveLoop(lines)])
    gmsh.model.occ.synchronize()
    gmsh.model.addPhysicalGroup(2, [surface], 1)
    gmsh.model.addPhysicalGroup(1, lines, 1)


def stepped_block_contact(comm):
    """The stepped block's outer self-contact with a thick wall (penetration depth 1.5 µm) and a
    wide search (margin 2 µm), so that pairs near the step are candidates: the surface, the
    contact and the dof coordinates."""
    mesh, _, facet_tags = gmsh_mesh(comm, stepped_block_geometry, 1.0)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    surface = contact_surface(V, facet_tags, [1], stiffness, thickness_by_tag={1: 3.0})
    return surface, SelfContact("outer", surface, margin=2.0), V.tabulate_dof_coordinates()[:, :2]


def test_a_node_beside_a_squared_corner_is_not_in_contact_with_the_corner_face():
    """The stepped block sheared so that its slanted face stands upright, as a plate squares such a
    step of a section's outline: the bottom-edge nodes next to the corner now lie within the
    penetration depth behind the upright face and project onto its end — but nothing touches
    anything, so there must be no contact force. Without the check that contact surfaces face each
    other the old search put 1 µm of penetration (the distance to the corner) and 2.6e4 µN there,
    the kick that inverted an element of a compressed TW section."""
    from dolfdens.solvers.problem import StepState

    comm = MPI.COMM_WORLD
    surface, contact, x = stepped_block_contact(comm)
    u = np.zeros_like(x)
    u[:, 0] = -0.4 / 0.9 * np.minimum(x[:, 1], 0.9)  # a shear of the bottom layer: the face stands upright
    state = StepState(0, 0.0, 1e-6, u.ravel(), np.zeros(u.size), x)
    dofs, values = contact.compute(state)
    report = contact.report()
    assert report["candidate_pairs"] > 0
    assert report["active"] == 0 and report["energy_pJ"] == 0.0
    assert comm.allreduce(float(np.abs(values).max(initial=0.0)), op=MPI.MAX) == 0.0


def test_the_faces_of_a_convex_corner_are_never_in_contact_and_those_of_a_concave_one_may_be():
    """The stepped block's step has a convex corner at (5, 0) and a concave one at (5.4, 0.9). The
    nodes of the bottom face next to the convex corner lie behind the line of the slanted face from
    the start (they are in the solid beside it): they are never candidates of that face — a ledge
    of the LW demo's outline flattened by a plate brought such nodes within the penetration depth
    of the ledge's face, and the pair pulled the ledge's two corners together. The nodes of the
    upper flat next to the concave corner lie in front of the face's line and stay candidates (a
    concave corner closes, and its faces then do touch)."""
    surface, contact, _ = stepped_block_contact(MPI.COMM_SELF)
    X = surface.reference_positions
    contact.search(X)
    mids = X[surface.segments[:, 2]]
    slanted = np.nonzero(np.linalg.norm(mids - [5.2, 0.45], axis=1) < 0.3)[0]
    assert len(slanted) == 1
    pairs = set(zip(contact._candidate_nodes.tolist(), contact._candidate_segments.tolist()))
    near = lambda corner: np.nonzero((np.linalg.norm(X - corner, axis=1) < 1.2)  # noqa: E731
                                     & (np.linalg.norm(X - corner, axis=1) > 0.3)
                                     & (np.abs(X[:, 1] - corner[1]) < 1e-9))[0]
    below, above = near(np.array([5.0, 0.0])), near(np.array([5.4, 0.9]))
    assert len(below) >= 2 and len(above) >= 2
    assert not any((int(n), int(slanted[0])) in pairs for n in below)
    assert any((int(n), int(slanted[0])) in pairs for n in above)


def test_the_corner_projection_is_the_signed_distance_to_the_vertex_in_the_wedge():
    """A lumen's sharp corner seen from the solid: the bottom face runs from (1, 0) to V = (0, 0),
    the left face on from V to (0, 1), the solid on the far side of both (x < 0 or y < 0).
    Behind V in the wedge x < 0, y < 0 the closest point is V: gap −|p|, normal towards V. At the
    wedge's edges (p − V along an end normal) the gap is that segment's, so the gap is continuous
    (reference: the signed distance to the polyline, by hand)."""
    from dolfdens.contact.projection import corner_projection

    points = np.array([[-0.3, -0.4], [-1e-9, -0.5], [-0.5, -1e-9], [0.2, -0.3], [-0.3, 0.2], [0.1, 0.1]])
    n = len(points)
    vertex = np.zeros((n, 2))
    bottom_normal, left_normal = np.tile([0.0, 1.0], (n, 1)), np.tile([1.0, 0.0], (n, 1))
    wedge, normal, gap = corner_projection(points, vertex, bottom_normal, left_normal, np.ones(n))
    assert wedge.tolist() == [True, True, True, False, False, False]
    assert gap[0] == pytest.approx(-0.5, rel=1e-15)
    assert np.allclose(normal[0], [0.6, 0.8], rtol=0, atol=1e-15)
    assert gap[1] == pytest.approx(points[1] @ bottom_normal[1], abs=1e-9)  # the bottom face's gap
    assert gap[2] == pytest.approx(points[2] @ left_normal[2], abs=1e-9)  # the left face's
    # a convex corner, the solid in x > 0, y > 0 (a face down to V, then one along to (1, 0)):
    # behind it the two faces' strips overlap, and no point lies beyond both ends
    convex, _, _ = corner_projection(points, vertex, -left_normal, -bottom_normal, np.ones(n))
    assert not convex.any()


def test_a_node_in_the_wedge_behind_a_lumen_corner_is_in_contact_with_the_corner(monkeypatch):
    """The top half of a square tube with a sharp lumen moved down into the bottom wall and to
    the left, so that the end of its lumen face lies in the wedge behind the lumen's corner at
    (1, 1): node-to-segment contact alone is blind there (such nodes project onto neither face;
    on the small LW section crushed wet, 0.5 a step were found 0.2 µm deep as they left it, and
    their release was most of the self-contact's work). The wedge's nodes are in contact with the
    corner vertex, at the gap −|x − V|; without the corner none of them is."""
    from dolfdens.solvers.problem import StepState
    from tests.native.test_contact_kernel import corner_fold

    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, hollow_square_geometry(10.0, 1.0, 0.0), 0.5)
    V = _compat.vector_function_space(mesh)
    surface = contact_surface(V, facet_tags, [1001], materials.stiffness_function(mesh, isotropic_stiffness()))
    x = V.tabulate_dof_coordinates()[:, :2]
    u = corner_fold(x)
    contact = SelfContact("lumen", surface, engagement_rate=np.inf)
    dofs, values = contact.compute(StepState(0, 0.0, 1e-6, u.ravel(), np.zeros(u.size), x))
    positions = contact._positions
    active, gaps = contact._active, contact._gaps
    corner = np.array([1.0, 1.0])
    in_wedge = (positions[active, 0] < 1.0 - 1e-9) & (positions[active, 1] < 1.0 - 1e-9)
    assert in_wedge.any(), "no node of the moved face lies in the corner's wedge: the test proves nothing"
    distance = np.linalg.norm(positions[active[in_wedge]] - corner, axis=1)
    assert np.allclose(gaps[in_wedge], -distance, rtol=1e-12, atol=0.0)
    # node-to-segment contact alone finds none of them
    blind = SelfContact("lumen", surface, engagement_rate=np.inf, kernel="numpy")
    monkeypatch.setattr(blind, "_corner_contacts", lambda *args: None)
    blind.compute(StepState(0, 0.0, 1e-6, u.ravel(), np.zeros(u.size), x))
    assert not set(active[in_wedge].tolist()) & set(blind._active.tolist())


def stepped_block_on_a_plate(comm, **tie):
    """The stepped block's outer surface, a bottom plate at y = 0 pushed 1 µm up that ties the
    nodes it touches (``tie``: RigidPlate's tie options), and the dof coordinates."""
    mesh, _, facet_tags = gmsh_mesh(comm, stepped_block_geometry, 1.0)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    surface = contact_surface(V, facet_tags, [1], stiffness)
    plate = RigidPlate("bottom", surface, 0.0, "bottom", lambda t: (0.0, 1.0), tie_tangential=True, **tie)
    return surface, plate, V.tabulate_dof_coordinates()[:, :2]


@pytest.mark.parametrize("tie_depth", [0.5, None])
def test_only_the_starting_node_row_is_tied_to_a_plate(tie_depth):
    """A bottom plate at the stepped block's lowest edge (y = 0), pushed 1 µm up so that it touches
    both the row it starts on and the step's row at y = 0.9, then the block moved 0.1 µm sideways:
    with tie_depth = 0.5 µm only the starting row is held back (a tangential force −k · 0.1 on each
    of its touching nodes), the step's row slides freely; with tie_depth = None both rows are held."""
    from dolfdens.solvers.problem import StepState

    comm = MPI.COMM_WORLD
    surface, plate, x = stepped_block_on_a_plate(comm, tie_depth=tie_depth)
    u = np.zeros_like(x)
    plate.compute(StepState(0, 0.0, 1e-6, u.ravel(), np.zeros(u.size), x))  # first touch: the anchors
    u[:, 0] = 0.1
    dofs, values = plate.compute(StepState(1, 1e-6, 1e-6, u.ravel(), np.zeros(u.size), x))
    force = values.reshape(-1, 2)
    y = surface.reference_positions[surface.owned_surface_nodes, 1]
    k = plate.penalty
    start_row, step_row = np.abs(y) < 1e-9, np.abs(y - 0.9) < 1e-9
    assert comm.allreduce(int(start_row.sum()), op=MPI.SUM) > 3 and comm.allreduce(int(step_row.sum()), op=MPI.SUM) > 3
    assert np.allclose(force[start_row, 0], -k[start_row] * 0.1, rtol=1e-12)
    expected_step = 0.0 if tie_depth is not None else -k[step_row] * 0.1
    assert np.allclose(force[step_row, 0], expected_step, rtol=1e-12, atol=0.0)
    with pytest.raises(InputError, match="tie depth"):
        RigidPlate("bottom", surface, 0.0, "bottom", lambda t: (0.0, 0.0), tie_tangential=True, tie_depth=-1.0)


def test_a_tie_holds_up_to_its_friction_limit_then_slides():
    """The bottom plate pushed 1 µm into the stepped block: its starting row is 1 µm deep, the
    step's row 0.1 µm. With μ = 0.5 the tie holds a node up to 0.5 × its normal force k g (Coulomb).
    The block moved 0.1 µm sideways: the starting row holds (pull k · 0.1 < 0.5 k · 1), the step's
    row slides with the pull at its limit, 0.5 k · 0.1 = k · 0.05, its anchors following by 0.05 µm
    and dissipating k · 0.05 · 0.05 each; moved back, the step's row is pulled the other way by
    k · 0.05 (the anchors stayed where the sliding left them), the starting row is free again."""
    from dolfdens.solvers.problem import StepState

    comm = MPI.COMM_WORLD
    surface, plate, x = stepped_block_on_a_plate(comm, tie_friction=0.5)
    u = np.zeros_like(x)
    plate.compute(StepState(0, 0.0, 1e-6, u.ravel(), np.zeros(u.size), x))
    y = surface.reference_positions[surface.owned_surface_nodes, 1]
    k = plate.penalty
    start_row, step_row = np.abs(y) < 1e-9, np.abs(y - 0.9) < 1e-9
    assert comm.allreduce(int(step_row.sum()), op=MPI.SUM) > 3
    u[:, 0] = 0.1
    force = plate.compute(StepState(1, 1e-6, 1e-6, u.ravel(), np.zeros(u.size), x))[1].reshape(-1, 2)
    assert np.allclose(force[start_row, 0], -k[start_row] * 0.1, rtol=1e-12)
    assert np.allclose(force[step_row, 0], -k[step_row] * 0.05, rtol=1e-12)
    # the normal force is untouched by the tie
    assert np.allclose(force[step_row, 1], k[step_row] * 0.1, rtol=1e-12)
    report = plate.report()
    assert report["sliding"] == comm.allreduce(int(step_row.sum()), op=MPI.SUM)
    assert report["friction_pJ"] == pytest.approx(comm.allreduce(float(np.sum(k[step_row] * 0.05 * 0.05)),
                                                                 op=MPI.SUM), rel=1e-12)
    u[:, 0] = 0.0
    force = plate.compute(StepState(2, 2e-6, 1e-6, u.ravel(), np.zeros(u.size), x))[1].reshape(-1, 2)
    assert np.allclose(force[step_row, 0], k[step_row] * 0.05, rtol=1e-12)
    assert np.allclose(force[start_row, 0], 0.0, atol=1e-12 * k.max())
    with pytest.raises(InputError, match="friction coefficient"):
        RigidPlate("bottom", surface, 0.0, "bottom", lambda t: (0.0, 0.0), tie_tangential=True, tie_friction=0.0)


def block(comm, width=10.0, height=10.0, h=1.0):
    mesh, cell_tags, facet_tags = gmsh_mesh(comm, block_geometry(width, height), h)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    return mesh, V, stiffness, facet_tags


@pytest.mark.parametrize("law", ["hencky", "svk"])
def test_plate_on_block_gives_the_reaction_of_the_block_stiffness(law):
    """A frictionless rigid plate compresses a block on rollers by 1 %: the reaction equals the
    homogeneous solution — SVK: F = W E' λ(1 − λ²)/2; Hencky (isotropic, τ = E' ln λ in uniaxial
    plane-strain stress, P = τ/λ): F = W E' (−ln λ)/λ — with λ = 1 − (δ − g)/H (plane strain, free
    sides, E' = E/(1 − ν²), g the penetration) within 0.5 %, and g < 1 % of the element size."""
    width = height = 10.0
    h = 1.0
    mesh, V, stiffness, facet_tags = block(MPI.COMM_SELF, width, height, h)
    surface = contact_surface(V, facet_tags, [1], stiffness)
    delta, ramp = 0.1, 0.3
    plate = RigidPlate("top", surface, height, "top", lambda t: (0.0, -delta * amplitudes.smooth_step(t, 0.0, ramp)))
    motions = [PrescribedMotion("rollers", component_dofs(V, 1, lambda x: np.isclose(x[1], 0.0)), lambda t: 0.0),
               PrescribedMotion("pin", component_dofs(V, 0, lambda x: np.isclose(x[1], 0.0) & np.isclose(x[0], 0.0)),
                                lambda t: 0.0)]
    solver = ExplicitSolver(Body(V, stiffness, RHO, materials.MaterialModel(law)), motions, [plate],
                            ExplicitSettings(mass_damping=30.0))
    solver.run(t_end=1.5 * ramp, output_every=500)
    report = plate.report()
    stretch = 1.0 - (delta - report["max_penetration_um"]) / height
    E_plane = E_TEST / (1 - NU_TEST ** 2)
    if law == "svk":
        expected = width * E_plane * stretch * (1 - stretch ** 2) / 2
    else:
        expected = width * E_plane * -np.log(stretch) / stretch
    assert report["force_y_uN"] == pytest.approx(expected, rel=5e-3)
    assert 0 < report["max_penetration_um"] < 0.01 * h
    assert report["active"] > 5


def ring_crush(comm, ramp=0.4, travel_fraction=0.95, time_increment=None, run=True, bulk_viscosity=0.0,
               ramp_fraction=1.05):
    radius, wall, h = 4.0, 0.8, 0.4
    mesh, cell_tags, facet_tags = gmsh_mesh(comm, ring_geometry(radius, radius - wall), h)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    outer = contact_surface(V, facet_tags, [1], stiffness)
    lumen_surface = contact_surface(V, facet_tags, [1001], stiffness, thickness_by_tag={1001: wall})
    travel = radius - travel_fraction * wall  # each plate: the walls end up pressed together
    top = RigidPlate("top", outer, radius, "top",
                     lambda t: (0.0, -travel * amplitudes.smooth_step(t, 0.0, ramp)), tie_tangential=True)
    bottom = RigidPlate("bottom", outer, -radius, "bottom",
                        lambda t: (0.0, travel * amplitudes.smooth_step(t, 0.0, ramp)), tie_tangential=True)
    lumen = SelfContact("lumen", lumen_surface)
    solver = ExplicitSolver(Body(V, stiffness, RHO, cell_tags=cell_tags), [], [top, bottom, lumen],
                            ExplicitSettings(mass_damping=40.0, time_increment=time_increment,
                                             bulk_viscosity=bulk_viscosity))
    history = []
    if not run:
        return history, solver

    def callback(s, r):
        positions = lumen_surface.gather_positions(s.positions())
        history.append({"d": travel * amplitudes.smooth_step(r.time, 0.0, ramp), "force": top.report()["force_y_uN"],
                        "lumen": lumen.report(), "area": lumen_surface.enclosed_areas(positions)[0],
                        "crossing": polygons.self_intersection_depth(lumen_surface.loop_polygons(positions)[0]),
                        "kinetic": r.kinetic, "internal": r.internal})
    solver.run(t_end=ramp * ramp_fraction, output_every=250, callback=callback)
    return history, solver


def test_ring_squeezed_flat_closes_with_walls_carrying_load():
    """A thin ring (R/t = 5) between two plates closes: opposite lumen walls touch and carry the load,
    penetration stays under 2 % of the wall thickness — measured by the contact and, independently,
    as the depth of any crossing of the deformed lumen polygon — and the plate force stiffens steeply
    once the walls meet (the slope after contact ≫ the bending slope)."""
    history, solver = ring_crush(MPI.COMM_SELF)
    wall = 0.8
    initial_area = history[0]["area"]
    final = history[-1]
    assert final["area"] < 0.03 * initial_area
    assert final["lumen"]["active"] > 30
    assert max(h["lumen"]["max_penetration_fraction"] for h in history) < 0.02
    assert max(h["crossing"] for h in history) < 0.02 * wall
    d = np.array([h["d"] for h in history])
    force = np.array([h["force"] for h in history])
    touched = np.array([h["lumen"]["active"] > 0 for h in history])
    first_contact = np.argmax(touched)
    before = np.polyfit(d[first_contact - 6:first_contact - 1], force[first_contact - 6:first_contact - 1], 1)[0]
    after = (force[-1] - force[first_contact]) / (d[-1] - d[first_contact])
    assert after > 5 * before
    # the work of densification is the plates' (with what their penalties store); the lumen's
    # self-contact is conservative here: its net work, apart from the loading's, is 5e-5 of it
    # (measured: −0.12 pJ against 2369 pJ, the lumen storing 4.0 pJ)
    record = solver.energy()
    assert record.internal_hooks == ("lumen",)
    plates = sum(record.hook_work[name] + record.hook_energy[name] for name in ("top", "bottom"))
    assert record.loading_work == pytest.approx(plates, rel=1e-14)
    assert record.loading_work + record.contact_work == pytest.approx(record.external_work, rel=1e-12)
    assert abs(record.contact_work) < 1e-3 * record.loading_work
    assert record.hook_energy["lumen"] > 0.1 * abs(record.contact_work)


@pytest.mark.slow
def test_ring_crushed_flat_folds_its_hinges_without_inverting():
    """The thin ring pressed until its walls are squeezed to half their double thickness, with
    the default (Hencky) law and the runs' bulk viscosity: the fold hinges at its ends reach a
    principal stretch below 0.25 (measured 0.218; 0.187 before the far wall's nodes met the inner
    corner of the fold, which now holds four of them; the barrier at the nodes holds the hinges
    stiffer than one on interior points did), no element inverts, and the energy balance closes to
    1e-3 of the largest energy (measured 4.7e-4)."""
    _, solver = ring_crush(MPI.COMM_SELF, travel_fraction=0.5, bulk_viscosity=0.06)
    assert solver.time >= 0.4  # the ramp is over: the plates have arrived
    F = ufl.Identity(2) + ufl.grad(solver.u)
    C = F.T * F
    points = dolfinx.fem.Expression(ufl.as_vector([C[0, 0], C[1, 1], C[0, 1]]), solver.probe.points)
    values = _compat.eval_expression(points, solver.mesh, np.arange(solver.n_cells, dtype=np.int32))
    values = values.reshape(solver.n_cells, -1, 3)
    mean = 0.5 * (values[..., 0] + values[..., 1])
    spread = np.sqrt(0.25 * (values[..., 0] - values[..., 1]) ** 2 + values[..., 2] ** 2)
    assert np.sqrt(mean - spread).min() < 0.25
    assert solver.probe.jacobians().min() > 0.0
    record = solver.energy()
    assert abs(record.balance_error) < 1e-3 * record.scale


def test_folding_hollow_square_never_interpenetrates():
    """A square tube with slightly inward-curved side walls, crushed to 35 % of its height, folds
    both side walls into the lumen until they meet, and folds its outer surface onto itself. At every
    output step neither the deformed lumen polygon nor the outer boundary polygon has a crossing
    deeper than 2 % of the wall (a wall passing through another would cross by about an element
    size; penalty contact leaves only its small penetration); lumen and outer self-contact are both
    active in the end."""
    size, wall = 10.0, 0.8
    mesh, cell_tags, facet_tags = gmsh_mesh(MPI.COMM_SELF, hollow_square_geometry(size, wall, 1.0), 0.5)
    geometry = mesh.geometry.x
    bulge = 0.4 * np.sin(np.pi * np.clip(geometry[:, 1] / size, 0, 1))
    geometry[:, 0] += np.where(geometry[:, 0] < size / 2, bulge * (1 - geometry[:, 0] / (size / 2)),
                               -bulge * (geometry[:, 0] - size / 2) / (size / 2))
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    outer_surface = contact_surface(V, facet_tags, [1], stiffness)
    lumen_surface = contact_surface(V, facet_tags, [1001], stiffness, thickness_by_tag={1001: wall})
    ramp, travel = 0.25, 0.65 * size
    top = RigidPlate("top", outer_surface, size, "top",
                     lambda t: (0.0, -travel * amplitudes.smooth_step(t, 0.0, ramp)), tie_tangential=True)
    bottom = RigidPlate("bottom", outer_surface, 0.0, "bottom", lambda t: (0.0, 0.0), tie_tangential=True)
    lumen = SelfContact("lumen", lumen_surface)
    outer = SelfContact("outer", outer_surface)
    # with the runs' bulk viscosity: without it the Hencky fold rings at its corners, where this
    # node-to-segment contact is not conservative, and gains ~10 % energy by t = 0.19 s (docs/mechanics.md)
    solver = ExplicitSolver(Body(V, stiffness, RHO, cell_tags=cell_tags), [], [top, bottom, lumen, outer],
                            ExplicitSettings(mass_damping=40.0, bulk_viscosity=0.06))
    crossings, active = [], []

    def callback(s, r):
        for surface in (lumen_surface, outer_surface):
            loop = surface.loop_polygons(surface.gather_positions(s.positions()))[0]
            crossings.append(polygons.self_intersection_depth(loop))
        active.append((lumen.report()["active"], outer.report()["active"]))
    solver.run(t_end=ramp * 1.05, output_every=200, callback=callback)
    assert max(crossings) < 0.02 * wall
    assert active[-1][0] > 0 and active[-1][1] > 0


def test_elastic_impact_on_a_plate_conserves_energy():
    """A block thrown at a fixed frictionless plate bounces back; without damping, KE + IE + penalty
    energy stays within 2 % of the initial kinetic energy (penalty contact is conservative up to the
    time discretisation of contact onset)."""
    mesh, V, stiffness, facet_tags = block(MPI.COMM_SELF, 4.0, 4.0, 0.8)
    surface = contact_surface(V, facet_tags, [1], stiffness)
    plate = RigidPlate("wall", surface, 4.2, "top", lambda t: (0.0, 0.0))
    solver = ExplicitSolver(Body(V, stiffness, RHO), [], [plate], ExplicitSettings(energy_balance_tolerance=None))
    speed = 20.0  # µm/s towards the plate
    solver.v.x.array[1::2] = speed
    records = solver.run(t_end=0.03, output_every=20)
    initial = records[0].kinetic
    totals = np.array([r.kinetic + r.internal + r.hook_energy["wall"] for r in records])
    assert max(r.hook_energy["wall"] for r in records) > 0.01 * initial  # it did hit
    assert np.mean(solver.v.x.array[1::2]) < 0  # and bounced back
    assert np.abs(totals / initial - 1).max() < 0.02


def squashed_ring_contact(comm):
    """A ring whose middle part is moved analytically so that the top and bottom lumen walls overlap by
    about 0.1 µm; returns the self-contact forces at every lumen node (by position), the penalty
    energy and the report."""
    from dolfdens.solvers.problem import StepState

    radius, wall = 4.0, 0.8
    mesh, cell_tags, facet_tags = gmsh_mesh(comm, ring_geometry(radius, radius - wall), 0.4)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    surface = contact_surface(V, facet_tags, [1001], stiffness)
    contact = SelfContact("lumen", surface)
    x = V.tabulate_dof_coordinates()[:, :2]
    u = np.zeros_like(x)
    weight = np.clip((3.0 - np.abs(x[:, 0])) / 0.5, 0.0, 1.0)  # the middle |x| < 2.5, fading out by |x| = 3
    u[:, 1] = -np.sign(x[:, 1]) * 3.25 * weight
    state = StepState(0, 0.0, 1e-6, u.ravel(), np.zeros(u.size), x)
    dofs, values = contact.compute(state)
    forces = surface.gather_node_values(values.reshape(-1, 2))
    positions = surface.reference_positions
    energy = comm.allreduce(contact.stored_energy(), op=MPI.SUM)
    return positions, forces, energy, contact.report()


def ring_overlap():
    """The ring's lumen surface and ``state(factor, slide=0)``: the step state whose middle is moved
    together by ``factor`` × 3.25 µm (1: the lumen walls overlap by 0.1–0.33 µm) and whose two walls
    are slid past each other by ``slide`` µm."""
    from dolfdens.solvers.problem import StepState

    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, ring_geometry(4.0, 3.2), 0.4)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    surface = contact_surface(V, facet_tags, [1001], stiffness, thickness_by_tag={1001: 0.8})
    x = V.tabulate_dof_coordinates()[:, :2]

    def state(factor, slide=0.0):
        u = np.zeros_like(x)
        weight = np.clip((3.0 - np.abs(x[:, 0])) / 0.5, 0.0, 1.0)
        u[:, 1] = -np.sign(x[:, 1]) * 3.25 * factor * weight
        u[:, 0] = np.sign(x[:, 1]) * 0.5 * slide * weight  # the walls slid past each other by ``slide``
        return StepState(0, 0.0, 1e-6, u.ravel(), np.zeros(u.size), x)

    return surface, state


def test_a_contact_found_deep_is_held_by_its_approach_only():
    """Walls found overlapping by up to 0.33 µm at once (0.4 of the 0.8 µm wall). At the first
    increment every contact acts on at most 1 % of the wall, 0.008 µm: the penalty energy is
    ½ Σ k min(d, 0.008 µm)² over the contacts (d their penetration, k their penalty — the same
    pairs as the unlimited penalty finds), and those deeper are caught. A caught hold does not grow
    while the walls stand still — ramping it in would store ½ k d² that no motion paid for, which
    the node gets back as it is pushed out (docs/mechanics.md, "The tips of closed lumens") — and
    grows by twice the node's approach when they move on: 0.01 µm of approach adds 0.02 µm to
    every caught hold. Moved apart until no contact is left and its hold has faded, then together
    again gradually, the contacts are made by motion and act on their whole penetration."""
    surface, state = ring_overlap()
    limited = SelfContact("lumen", surface)
    unlimited = SelfContact("lumen", surface, engagement_rate=np.inf)
    unlimited.compute(state(1.0))
    depth = -unlimited._gaps
    k = unlimited.penalty[unlimited._active]
    step = 0.01 * 0.8
    assert depth.max() > 0.3 and unlimited.engaging == 0 and not unlimited._caught.any()
    _, first = limited.compute(state(1.0))
    held = np.minimum(depth, step)
    assert limited.stored_energy() == pytest.approx(0.5 * np.sum(k * held**2), rel=1e-12)
    assert np.array_equal(np.sort(limited._active), np.sort(unlimited._active))
    caught = set(limited._active[depth > step])
    assert len(caught) > 5 and set(np.nonzero(limited._caught)[0]) == caught
    for _ in range(20):
        _, values = limited.compute(state(1.0))
        assert np.array_equal(values, first) and limited.engaging == len(caught)
    # the middle moved on together by 0.01 µm (each wall 0.005 µm towards the other); the walls'
    # normals there are within asin(1/3.2) of the motion, so each approach is 0.0095–0.01 µm
    middle = limited._active[(np.abs(limited._positions[limited._active, 0]) < 1.0)
                             & limited._caught[limited._active]]
    before = limited._engaged[middle].copy()
    limited.compute(state(1.0 + 0.005 / 3.25))
    grown = limited._engaged[middle] - before
    assert len(middle) >= 10 and np.all(limited._caught[middle])
    assert np.all((grown > 0.02 * np.cos(np.arcsin(1.0 / 3.2))) & (grown <= 0.02 + 1e-12))
    for factor in np.linspace(1.0, 0.5, 100):  # apart: every contact ends, its hold fades
        limited.compute(state(factor))
    assert len(limited._active) == 0 and not limited._caught.any() and not limited._engaged.any()
    for factor in np.linspace(0.5, 1.0, 1000):
        limited.compute(state(factor))
    active, depth = limited._active, -limited._gaps
    middle = np.abs(limited._positions[active, 0]) < 2.0
    assert np.count_nonzero(middle) >= 10
    assert np.array_equal(limited._engaged[active[middle]], depth[middle])
    assert not limited._caught[active[middle]].any()


@pytest.mark.parametrize("kernel", ["native", "numpy"])
def test_a_caught_hold_follows_its_node_both_ways_and_does_no_net_work(kernel):
    """The ring's walls found overlapping by up to 0.33 µm (the contacts deeper than the 0.008 µm
    of the first increment are caught), then rung in and out three times, each wall by ±0.0015 µm
    (approach ±0.003 µm) in 40 increments a cycle. A caught hold gives back twice the retreat as it
    grows by twice the approach, so it is a function of where its node is: after every cycle each
    hold, every force and the penalty energy are those of the start, and the forces' work over the
    cycles (the trapezoidal sum, as the stepper's accounts) is nil — up to what the approach, taken
    along the master's normal of each increment, is not an exact differential of (measured:
    holds 7.7·10⁻⁸ µm off after a cycle, the net work 6·10⁻¹⁰ of the gross). A hold that kept its
    growth on the way back (the rule before) ratchets up by 0.012 µm a cycle and its forces do
    positive work, 2.4·10⁻⁶ of the gross a cycle here; docs/mechanics.md, "The tips of closed
    lumens", has what that did in the LW demo."""
    surface, state = ring_overlap()
    contact = SelfContact("lumen", surface, kernel=kernel)
    dofs, start = contact.compute(state(1.0))
    start = start.copy()
    caught = contact._caught.copy()
    holds, energy = contact._engaged.copy(), contact.stored_energy()
    assert np.count_nonzero(caught) > 5
    u_previous, f_previous = state(1.0).displacement[dofs], start
    work, gross = 0.0, 0.0
    for cycle in range(3):
        for i in range(1, 41):
            rung = state(1.0 + 0.0015 / 3.25 * np.sin(2.0 * np.pi * i / 40))
            u = rung.displacement
            _, values = contact.compute(rung)
            step_work = 0.5 * np.dot(f_previous + values, u[dofs] - u_previous)
            work, gross = work + step_work, gross + abs(step_work)
            u_previous, f_previous = u[dofs], values.copy()
            assert np.array_equal(contact._caught, caught)  # no hold caught up, none let go
        assert np.abs(contact._engaged - holds).max() <= 1e-6  # µm
        assert np.abs(values - start).max() <= 1e-4 * np.abs(start).max()
        assert contact.stored_energy() == pytest.approx(energy, rel=1e-4)
    assert gross > 0 and abs(work) <= 1e-8 * gross


def test_the_engagement_limit_leaves_a_contact_made_by_motion_alone():
    """The same walls moved together gradually from apart, each side by 3.25 µm × a factor that
    grows from 0.5 to 1 in 1000 increments. In the middle (|x| < 2 µm) the walls translate towards
    each other: an overlap there grows by at most 6.5 µm × the increment, 0.0033 µm, less than half
    the limit, and every contact there acts on its whole penetration at every increment. Where
    the squeeze fades out (|x| 2.2–2.7 µm) the walls slide past each other obliquely and pairs do
    become valid 0.05–0.17 µm deep — the case the limit is for — and are held back. A restart from
    the contact's state goes on as the run would have, where a fresh contact would start over."""
    surface, state = ring_overlap()
    limited = SelfContact("lumen", surface)
    factors = np.linspace(0.5, 1.0, 1000)
    assert 6.5 * np.diff(factors).max() < 0.5 * 0.008
    middle = np.abs(surface.reference_positions[:, 0]) < 2.0
    touched, held_back = set(), set()
    for i, factor in enumerate(factors):
        limited.compute(state(factor))
        if i == 0:
            assert len(limited._active) == 0  # the walls start apart
        active, depth = limited._active, -limited._gaps
        acting = limited._engaged[active]
        touched |= set(active[middle[active]])
        held_back |= set(active[acting < depth])
        assert np.array_equal(acting[middle[active]], depth[middle[active]])
        if i == 900:
            restarted = SelfContact("lumen", surface)
            restarted.load_state_dict(limited.state_dict())
    assert len(touched) > 20 and held_back and not middle[list(held_back)].any()
    _, resumed = restarted.compute(state(factors[901]))
    _, fresh = SelfContact("lumen", surface).compute(state(factors[901]))
    reference = SelfContact("lumen", surface)
    for factor in factors[:902]:
        _, expected = reference.compute(state(factor))
    assert np.array_equal(resumed, expected)
    assert not np.array_equal(fresh, expected)  # without the state the contact would start over


@pytest.mark.parametrize("kernel", ["native", "numpy"])
def test_a_sliding_contact_keeps_its_grip(kernel):
    """The ring's lumen walls pressed together gradually over 500 increments (contacts made by
    motion), then slid past each other by 1.5 µm over 1500 increments, the overlap changing along
    the curved walls: pairs turn valid behind their new masters and are held back for a while, but
    at the end every contact in the middle (|x| < 1 µm) that stayed in contact throughout acts on
    its whole penetration again (a hold that only followed each node's approach once, without the
    growth of its own, left them 3·10⁻⁷ of it behind: the approach and the change of the gap differ
    as a contact slides, and such a hold never catches up). The slide carries some walls through
    each other to half their thickness, where the other side of the wall begins; nodes coming back
    from there are new contacts found deep, and are caught (held by their approach only)."""
    surface, state = ring_overlap()
    contact = SelfContact("lumen", surface, kernel=kernel)
    for factor in np.linspace(0.5, 1.0, 500):
        contact.compute(state(factor))
    held_back, ever_caught = 0, np.zeros(len(contact._caught), dtype=bool)
    for slide in np.linspace(0.0, 1.5, 1500):
        contact.compute(state(1.0, slide))
        held_back = max(held_back, contact.engaging)
        ever_caught |= contact._caught
    active, depth = contact._active, -contact._gaps
    middle = np.abs(contact._positions[active, 0]) < 1.0
    kept = middle & ~ever_caught[active]
    assert held_back > 0 and np.count_nonzero(kept) >= 10
    assert np.array_equal(contact._engaged[active[kept]], depth[kept])
    caught = contact._caught[active]
    assert np.all(contact._engaged[active[caught]] < depth[caught])


def corner_fold_contact(comm):
    """The square tube's top half moved into its bottom wall, the end of its lumen face in the
    wedge behind the lumen's corner (:func:`tests.native.test_contact_kernel.corner_fold`): the
    self-contact forces at every lumen node (by position), the penalty energy and the report."""
    from dolfdens.solvers.problem import StepState
    from tests.native.test_contact_kernel import corner_fold

    mesh, _, facet_tags = gmsh_mesh(comm, hollow_square_geometry(10.0, 1.0, 0.0), 0.5)
    V = _compat.vector_function_space(mesh)
    surface = contact_surface(V, facet_tags, [1001], materials.stiffness_function(mesh, isotropic_stiffness()))
    contact = SelfContact("lumen", surface, engagement_rate=np.inf)
    x = V.tabulate_dof_coordinates()[:, :2]
    _, values = contact.compute(StepState(0, 0.0, 1e-6, corner_fold(x).ravel(), np.zeros(x.size), x))
    forces = surface.gather_node_values(values.reshape(-1, 2))
    return surface.reference_positions, forces, comm.allreduce(contact.stored_energy(), op=MPI.SUM), contact.report()


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("case", ["ring", "corner"])
def test_self_contact_forces_are_the_same_on_two_ranks(case):
    """Pairs spanning partitions are found and their forces reach the owning ranks: the contact
    force at every lumen node and the penalty energy of an overlapping state agree with one rank to
    1e-12 relative (only the order of summation differs) — also with contacts at a lumen's corner
    (each rank's frame holds the neighbours of its segments, the one beyond a corner's vertex)."""
    from scipy.spatial import cKDTree

    state = squashed_ring_contact if case == "ring" else corner_fold_contact
    x_par, f_par, e_par, report = state(MPI.COMM_WORLD)
    x_ser, f_ser, e_ser, _ = state(MPI.COMM_SELF)
    distance, match = cKDTree(x_ser).query(x_par)
    assert distance.max() < 1e-12
    assert report["active"] > 5 and e_ser > 0
    compared = np.ones(len(x_par), dtype=bool)
    if case == "corner":
        # the side walls, crushed flat between y = 4.5 and 5.5, hold pairs whose gaps tie to
        # round-off, and the partition's numbering of the segments picks among them: compare
        # the faces that meet (the bottom one, and the top one with its end in the corner's wedge)
        compared = (x_par[:, 1] < 1.5) | (x_par[:, 1] > 8.5)
        assert compared.sum() > 40
    else:
        assert e_par == pytest.approx(e_ser, rel=1e-12)
    assert np.abs(f_par[compared] - f_ser[match][compared]).max() <= 1e-12 * np.abs(f_ser).max()


@pytest.mark.mpi(min_size=2)
def test_plate_crush_gives_the_same_reactions_on_two_ranks():
    """The ring crushed by plates on 2 ranks and on 1 with the same increment: the reaction history
    agrees to 1e-8 of its maximum (measured: 1e-11) while the ring flattens against the plates. At
    about 60 % of the travel the flattened walls buckle — a bifurcation, where round-off from the
    other summation order picks the branch — and from there the two histories part by a few % (the
    force jumps by 40 % within one output on either), so the runs stop before it: at 52 % of the
    ramp time the plates have travelled 53 % of their way (measured: 1.8e-12 up to there)."""
    ramp, fraction = 0.2, 1.3
    travel = 4.0 - fraction * 0.8
    dt = ring_crush(MPI.COMM_SELF, ramp, fraction, run=False)[1].dt
    serial, _ = ring_crush(MPI.COMM_SELF, ramp, fraction, time_increment=0.8 * dt, ramp_fraction=0.52)
    parallel, _ = ring_crush(MPI.COMM_WORLD, ramp, fraction, time_increment=0.8 * dt, ramp_fraction=0.52)
    d = np.array([h["d"] for h in serial])
    f_serial = np.array([h["force"] for h in serial])
    f_parallel = np.array([h["force"] for h in parallel])
    assert len(f_serial) == len(f_parallel) > 12
    assert 0.5 * travel < d.max() < 0.56 * travel
    assert np.abs(f_serial - f_parallel).max() <= 1e-8 * np.abs(f_serial).max()



def test_a_surface_with_a_zero_length_segment_or_a_duplicate_node_is_refused_by_name(monkeypatch):
    """A degenerate facet (its ends at one point) and two unmerged nodes at one position are
    refused naming the tracheid whose lumen has them, and where; the real ring's surfaces pass."""
    import dataclasses

    from dolfdens.contact.surfaces import check_surface

    mesh, _, facet_tags = gmsh_mesh(MPI.COMM_SELF, ring_geometry(4.0, 3.2), 0.4)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    lumen = contact_surface(V, facet_tags, [1001], stiffness)  # checked as it is made: no error
    X = lumen.reference_positions
    a, b, _ = lumen.segments[3]
    degenerate = X.copy()
    degenerate[b] = X[a]
    with pytest.raises(InputError, match=r"the lumen of tracheid 1 has a segment of zero length at \("):
        check_surface(dataclasses.replace(lumen, reference_positions=degenerate))
    far = lumen.segments[len(lumen.segments) // 2, 0]  # across the lumen: no segment joins them
    duplicate = X.copy()
    duplicate[far] = X[a]
    with pytest.raises(InputError, match=r"the lumen of tracheid 1: two surface nodes at one position"):
        check_surface(dataclasses.replace(lumen, reference_positions=duplicate))
    outer = contact_surface(V, facet_tags, [1], stiffness)
    moved = outer.reference_positions.copy()
    moved[outer.segments[0, 2]] = moved[outer.segments[5, 0]]
    with pytest.raises(InputError, match="the outer boundary: two surface nodes"):
        check_surface(dataclasses.replace(outer, reference_positions=moved))
    # every surface is checked as it is made, on its reference positions
    from dolfdens.contact import surfaces

    checked = []
    monkeypatch.setattr(surfaces, "check_surface", lambda surface: checked.append(surface.reference_positions.copy()))
    contact_surface(V, facet_tags, [1001], stiffness)
    assert len(checked) == 1 and np.array_equal(checked[0], X)
