"""Assemble a densification run from its configuration: tissue, materials, contact, protocol (docs/theory.md §6).

P1  rigid plates above and below the section move towards each other under smooth-step
    displacement control to the target radial strain; the nodes touching a plate are tied to it
    horizontally (held) — with ``tie_row_depth`` only the top and bottom node rows (outer-boundary
    nodes within it of a plate's start), every later contact then frictionless. A tie holds up to
    ``tie_friction`` × the node's normal force; beyond it the node slides (Coulomb).
P2  P1 plus u_T = amp · sin(2π · freq · t) on both plates, transmitted through the same tie.
P3  no plates; a fluid cavity in every lumen contracts as the temperature ramps (smooth step).

All protocols have lumen self-contact and outer-boundary self-contact. Units: µm, s, MPa.
"""
from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
from mpi4py import MPI

from dolfdens import _compat
from dolfdens.cavities.fluid import FluidCavities, HydraulicFluid
from dolfdens.contact import RigidPlate, SelfContact, contact_surface
from dolfdens.contact.surfaces import ContactSurface
from dolfdens.errors import InputError
from dolfdens.log import get_logger
from dolfdens.meshing import tags
from dolfdens.meshing.load import TissueMesh, load_tissue_mesh
from dolfdens.micromechanics import CellWallParameters
from dolfdens.model import materials
from dolfdens.model.tissue import tissue_stiffness, wall_density
from dolfdens.outputs import run_folder
from dolfdens.protocols import step_time
from dolfdens.protocols.config import AUTO, RunConfig, step_time_periods
from dolfdens.solvers import amplitudes
from dolfdens.solvers.explicit import ExplicitSettings, ExplicitSolver
from dolfdens.solvers.problem import Body

logger = get_logger("protocols")


@dataclasses.dataclass
class Densification:
    """Everything a run needs, built from a :class:`RunConfig`."""

    config: RunConfig
    tissue: TissueMesh
    body: Body
    outer: ContactSurface
    lumens: ContactSurface
    plates: dict[str, RigidPlate]
    lumen_contact: SelfContact
    outer_contact: SelfContact
    cavities: FluidCavities | None
    solver: ExplicitSolver
    lumen_ids: np.ndarray  # tracheid id of each lumen loop
    initial_lumen_areas: np.ndarray
    #: how ``numerics.step_time = "auto"`` (or ``"N periods"``) was resolved (None for a step time in seconds);
    #: ``config`` holds the resolved step time either way
    step_time_choice: step_time.StepTimeChoice | None = None

    @property
    def hooks(self):
        return self.solver.hooks

    def plate_gap(self, time: float) -> float:
        """Distance between the plates (µm) at ``time``; the initial section height for P3."""
        if not self.plates:
            return self.tissue.height
        return self.plates["top"].plate_position(time)[1] - self.plates["bottom"].plate_position(time)[1]

    def strain(self, time: float) -> float:
        """Radial strain: 1 − plate gap / initial height (P1, P2) — the protocol's strain times its
        smooth step, so exactly the configured strain at the end of the step —; 1 − current height /
        initial height (P3)."""
        if self.plates:
            protocol = self.config.protocol
            return protocol.strain * amplitudes.smooth_step(time, 0.0, self.config.numerics.step_time_s)
        y = self.solver.positions()[:, 1]
        n = self.solver.n_owned // 2
        comm = self.solver.comm
        top = comm.allreduce(float(y[:n].max()) if n else -np.inf, op=MPI.MAX)
        bottom = comm.allreduce(float(y[:n].min()) if n else np.inf, op=MPI.MIN)
        return 1.0 - (top - bottom) / self.tissue.height

    def lumen_areas(self) -> np.ndarray:
        """Current area of each lumen (µm²), in the order of :attr:`lumen_ids`."""
        return self.lumens.local_enclosed_areas(self.solver.positions())

    def porosity(self, areas: np.ndarray | None = None) -> float:
        """Σ current lumen areas / initial section area (docs/theory.md §6)."""
        areas = self.lumen_areas() if areas is None else areas
        return float(areas.sum() / self.tissue.section_area)


def resolve_tissue(config: RunConfig, out: pathlib.Path, comm: MPI.Comm) -> TissueMesh:
    """Load the mesh, or mesh the geometry, or segment the image and mesh it (into ``out``)."""
    tissue = config.tissue
    if tissue.mesh is not None:
        return load_tissue_mesh(tissue.mesh, comm)
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue.geometry import TissueGeometry

    stem = run_folder.RunFolder(out).mesh_stem
    if tissue.geometry is not None:
        geometry = TissueGeometry.load(tissue.geometry)
    else:
        from dolfdens.tissue.segment import segment_image

        geometry = None
        if comm.rank == 0:
            logger.info(f"segmenting {tissue.image} at {tissue.pixel_size_um} µm/px")
            geometry = segment_image(tissue.image, tissue.pixel_size_um).geometry
        geometry = comm.bcast(geometry, root=0)
    if comm.rank == 0:
        stem.parent.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    logger.info(f"meshing {len(geometry.tracheids)} tracheids into {stem}")
    mesh_tissue(geometry, tissue.mesh_size_um, out=stem, comm=comm)
    return load_tissue_mesh(stem, comm)


def _lumen_tags(tissue: TissueMesh) -> np.ndarray:
    return tags.tracheid_tag(tissue.tracheid_ids)


def build(config: RunConfig, out: pathlib.Path, comm: MPI.Comm = MPI.COMM_WORLD,
          tissue: TissueMesh | None = None,
          step_time_choice: step_time.StepTimeChoice | None = None) -> Densification:
    """Build the tissue, its materials, the contact hooks and the protocol's loading.

    ``step_time_choice``: for ``numerics.step_time = "auto"`` or ``"N periods"``, the step time a
    resumed run was started with (its checkpoint keeps it); without it, the step time is chosen
    from the section's lowest period (an eigen-solve)."""
    tissue = tissue or resolve_tissue(config, out, comm)
    material, protocol, numerics = config.material, config.protocol, config.numerics
    params = CellWallParameters.from_dict(material.cellwall) if material.cellwall else None
    stiffness = tissue_stiffness(tissue, material.moisture, material.red, params)
    V = _compat.vector_function_space(tissue.mesh)
    model = materials.MaterialModel(material.law, barrier_j0="default" if material.barrier_j0 is None
                                    else material.barrier_j0, barrier_factor=material.barrier_factor)
    body = Body(V, stiffness, wall_density(material.density_kg_m3), model, cell_tags=tissue.cell_tags)
    thickness = {int(tags.tracheid_tag(i)): float(t) for i, t in zip(tissue.tracheid_ids, tissue.wall_thickness)}
    cml = 2.0 * tissue.geometry.cml_thickness
    outer = contact_surface(V, tissue.facet_tags, [tags.OUTER_BOUNDARY_TAG], stiffness, numerics.penalty_factor,
                            {tags.OUTER_BOUNDARY_TAG: max(cml, min(thickness.values(), default=cml))})
    lumens = contact_surface(V, tissue.facet_tags, _lumen_tags(tissue), stiffness, numerics.penalty_factor, thickness)
    lumen_ids = np.asarray(tags.tracheid_id(lumens.loop_tags()), dtype=np.int64)
    lumen_contact = SelfContact("lumen_contact", lumens)
    outer_contact = SelfContact("outer_contact", outer)
    hooks: list = [lumen_contact, outer_contact]
    plates: dict[str, RigidPlate] = {}
    cavities = None
    choice = None
    if isinstance(numerics.step_time_s, str):  # "auto" or "N periods": from the section's lowest period
        periods = step_time_periods(numerics.step_time_s)
        if periods is None and numerics.step_time_s != AUTO:
            raise InputError(f"[numerics] step_time = {numerics.step_time_s!r}: a time in seconds, \"{AUTO}\" or "
                             "\"N periods\"")
        periods = step_time.LOWEST_PERIODS_PER_STEP if periods is None else periods
        if step_time_choice is not None:
            # a resumed run goes on at the step time it started with, not at a new eigen-solve's (a
            # changed setting is refused by the checkpoint's configuration check, Run.load_checkpoint)
            choice = step_time_choice
        else:
            box = tissue.bounding_box
            held = step_time.held_row_dofs(V, outer.owned_local_nodes, (box[0, 1], box[1, 1]),
                                           step_time.HELD_ROW_BAND * tissue.height)
            choice = step_time.automatic_step_time(body, numerics.mass_scaling, held, periods)
        numerics = dataclasses.replace(numerics, step_time_s=choice.step_time_s)
        config = dataclasses.replace(config, numerics=numerics)
        logger.info(f"step time {choice.step_time_s:.4g} s: {choice.periods_per_step:g} × the lowest period "
                    f"{choice.lowest_period_s:.4g} s of the section held at its top and bottom rows"
                    + (" (as the run was started)" if step_time_choice is not None else ""))
    ramp_end = numerics.step_time_s
    if protocol.name in ("P1", "P2"):
        travel = 0.5 * protocol.strain * tissue.height
        amplitude, frequency = protocol.amplitude_um, protocol.frequency_hz
        if protocol.name == "P1" or amplitude == 0.0 or frequency == 0.0:
            def shake(t):
                return 0.0
        else:
            def shake(t):
                return amplitude * np.sin(2.0 * np.pi * frequency * t)
        top_y, bottom_y = tissue.bounding_box[1, 1], tissue.bounding_box[0, 1]
        friction = None if np.isinf(protocol.tie_friction) else protocol.tie_friction
        plates["top"] = RigidPlate("top", outer, top_y, "top",
                                   lambda t: (shake(t), -travel * amplitudes.smooth_step(t, 0.0, ramp_end)),
                                   tie_tangential=True, tie_depth=protocol.tie_row_depth_um, tie_friction=friction)
        plates["bottom"] = RigidPlate("bottom", outer, bottom_y, "bottom",
                                      lambda t: (shake(t), travel * amplitudes.smooth_step(t, 0.0, ramp_end)),
                                      tie_tangential=True, tie_depth=protocol.tie_row_depth_um, tie_friction=friction)
        hooks = list(plates.values()) + hooks
    elif protocol.name == "P3":
        fluid = HydraulicFluid(protocol.fluid_bulk_modulus_mpa, protocol.fluid_thermal_expansion)
        t0, t1 = protocol.temperature_start_c, protocol.temperature_end_c
        cavities = FluidCavities("fluid_cavities", lumens, fluid,
                                 lambda t: t0 + (t1 - t0) * amplitudes.smooth_step(t, 0.0, ramp_end), t0)
        hooks.append(cavities)
    else:  # pragma: no cover - validated in the config
        raise InputError(f"unknown protocol {protocol.name!r}")
    settings = ExplicitSettings(time_increment=numerics.time_increment_s, safety=numerics.safety,
                                mass_scaling_factor=numerics.mass_scaling,
                                target_time_increment=numerics.target_time_increment_s,
                                mass_damping=numerics.mass_damping_per_s, bulk_viscosity=numerics.bulk_viscosity,
                                health_interval=numerics.health_interval, retries=numerics.retries,
                                energy_balance_tolerance=numerics.energy_tolerance or None)
    solver = ExplicitSolver(body, [], hooks, settings, failure_dir=run_folder.RunFolder(out).checkpoint_failed)
    initial_areas = lumens.enclosed_areas(lumens.reference_positions)
    return Densification(config, tissue, body, outer, lumens, plates, lumen_contact, outer_contact, cavities,
                         solver, lumen_ids, initial_areas, choice)
