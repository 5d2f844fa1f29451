"""Fluid cavities (docs/theory.md §6): the hydraulic-fluid law, exact cavity volumes on quadratic boundaries,
and pressure loads that are in equilibrium and do the work p dV."""
from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens import _compat
from dolfdens.cavities.fluid import (SCAFFOLD_PRESSURE_SCALE, FluidCavities, HydraulicFluid,
                                     segment_pressure_loads)
from dolfdens.contact.surfaces import contact_surface
from dolfdens.model import materials
from dolfdens.solvers.problem import StepState

from tests.mechanics_util import gmsh_mesh, isotropic_stiffness, ring_geometry


def test_fluid_law_values():
    fluid = HydraulicFluid()
    assert fluid.bulk_modulus == pytest.approx(1e-3)  # 1e-6 GPa = 1 kPa
    # rigid walls (V = V0): p = 3 K α (T − T0) = 3 · 1e-3 · (−1000) · 15 = −45 MPa
    assert fluid.pressure(2.0, 2.0, 15.0, 0.0) == pytest.approx(-45.0)
    # at T0 the pressure only follows the volume: p = −K ln(V/V0)
    assert fluid.pressure(0.5, 1.0, 0.0, 0.0) == pytest.approx(1e-3 * np.log(2))
    assert SCAFFOLD_PRESSURE_SCALE == pytest.approx(54.5 / 10000)


def ring_cavity(comm=MPI.COMM_SELF, inner=3.0, tags=(1001,)):
    mesh, cell_tags, facet_tags = gmsh_mesh(comm, ring_geometry(4.0, inner), 0.5)
    V = _compat.vector_function_space(mesh)
    stiffness = materials.stiffness_function(mesh, isotropic_stiffness())
    surface = contact_surface(V, facet_tags, list(tags), stiffness)
    return V, surface


def test_cavity_volume_is_the_enclosed_area_of_the_curved_boundary():
    V, surface = ring_cavity()
    cavities = FluidCavities("lumen", surface, HydraulicFluid(), lambda t: 0.0)
    # quadratic segments on a circle of radius 3: the enclosed area is π r² to within the
    # interpolation error of the quadratic arcs, far below 1e-4 relative at this segment size
    assert cavities.initial_volumes[0] == pytest.approx(np.pi * 9.0, rel=1e-4)


def test_pressure_loads_balance_and_do_the_work_p_dV():
    V, surface = ring_cavity()
    x = surface.reference_positions
    pressure = np.full(surface.n_segments, 2.5)
    loads = segment_pressure_loads(x, surface.segments, pressure)
    forces = np.zeros((surface.n_nodes, 2))
    for j in range(3):
        np.add.at(forces, surface.segments[:, j], loads[:, j])
    assert np.abs(forces.sum(axis=0)).max() < 1e-10 * np.abs(forces).max()  # a closed loop: no net force
    cavities = FluidCavities("lumen", surface, HydraulicFluid(), lambda t: 0.0)
    volume = cavities.volumes(V.tabulate_dof_coordinates()[:, :2])[0]
    # a dilation δx = ε x about the centre changes V by 2 V ε; the pressure's work is p · 2 V ε
    assert np.sum(forces * x) == pytest.approx(2.5 * 2 * volume, rel=1e-10)
    # pressure pushes the wall out of the lumen: every node's force points away from the centre
    radial = np.sum(forces * x, axis=1)
    assert np.all(radial > 0)


def test_rigid_walls_follow_the_fluid_law_exactly():
    """With the walls held (no motion), the cavity pressure is 3Kα(T − T0) at every temperature."""
    V, surface = ring_cavity()
    fluid = HydraulicFluid()
    cavities = FluidCavities("lumen", surface, fluid, lambda t: 15.0 * t)
    x = V.tabulate_dof_coordinates()[:, :2]
    for t in (0.0, 0.3, 1.0):
        cavities.compute(StepState(0, t, 1e-6, np.zeros(x.size), np.zeros(x.size), x))
        assert cavities.report()["pressure_mean_MPa"] == pytest.approx(3 * fluid.bulk_modulus * fluid.thermal_expansion * 15.0 * t,
                                                                        abs=1e-12)


@pytest.mark.mpi(min_size=2)
def test_cavities_on_two_ranks_need_only_their_own_segments():
    """The ring's lumen and outline (two loops, of different areas and pressures) split over the
    ranks, the ring squeezed unevenly: the volumes summed from each rank's own segments equal the
    enclosed areas of the whole gathered boundaries, and the pressure loads each rank adds at its
    local nodes, summed into the owners, are the loads of the whole boundaries at the owned nodes
    (1e-12)."""
    comm = MPI.COMM_WORLD
    V, surface = ring_cavity(comm, tags=(1, 1001))
    assert len(surface.loop_length) == 2
    assert comm.allreduce(surface.own_segment_nodes.shape[0]) == surface.n_segments
    assert comm.allgather(len(surface.own_segment_nodes) > 0) == [True] * comm.size
    x = V.tabulate_dof_coordinates()[:, :2]
    u = np.column_stack([0.1 * x[:, 0] * x[:, 1], -0.05 * x[:, 0] ** 2]) / 16.0
    positions = x + u
    gathered = surface.gather_positions(positions)
    whole = surface.enclosed_areas(gathered)
    assert surface.local_enclosed_areas(positions) == pytest.approx(whole, rel=1e-12)
    cavities = FluidCavities("lumen", surface, HydraulicFluid(), lambda t: 10.0)
    assert not np.isclose(cavities.initial_volumes[0], cavities.initial_volumes[1])
    dofs, values = cavities.compute(StepState(0, 0.0, 1e-6, u.ravel(), np.zeros(x.size), x))
    assert cavities.current_volumes == pytest.approx(whole, rel=1e-12)
    import dolfinx

    summed = dolfinx.fem.Function(V)
    np.add.at(summed.x.array, dofs, values)
    _compat.scatter_reverse_add(summed.x)
    loads = segment_pressure_loads(gathered, surface.segments, cavities.pressures[surface.segment_loop])
    reference = np.zeros((surface.n_nodes, 2))
    for j in range(3):
        np.add.at(reference, surface.segments[:, j], loads[:, j])
    owned = summed.x.array.reshape(-1, 2)[surface.owned_local_nodes]
    scale = np.abs(reference).max()
    assert np.abs(owned - reference[surface.owned_surface_nodes]).max() <= 1e-12 * scale
