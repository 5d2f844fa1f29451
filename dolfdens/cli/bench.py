"""``dolfdens bench step|contact``: performance of the explicit step and of contact (benchmarks, not tests).

``bench step`` times the explicit step (internal force + update) with the linear and the SVK law
on a tissue mesh and reports element-steps per second per core; when Akantu is installed (the
``bench`` extra) it times Akantu's explicit lumped-mass solver on the same gmsh mesh with the same
isotropic linear material and the same number of steps, in the same invocation (on rank 0 only:
Akantu's Python module runs serially here), and reports the ratios. Each code is timed ``--repeat``
times over ``--steps`` steps and its median is reported: at a few milliseconds per step, one
sample is at the mercy of whatever else the machine does. ``--kernel ufl`` times dolfdens with
dolfinx assembly of the UFL form instead of the compiled kernel (the default).

``bench contact`` times a step with and without the contact hooks on a densified EW section.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import time

#: The isotropic material of the comparison: E = 10 GPa, ν = 0.3, 1500 kg/m³ (×1e12 mass scaling).
E_MPA, NU, RHO_KG_M3, MASS_SCALING = 1.0e4, 0.3, 1500.0, 1.0e12


def register(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="benchmark the explicit step and contact")
    sub = parser.add_subparsers(dest="bench", metavar="WHAT", required=True)
    step = sub.add_parser("step", help="element-steps per second per core, linear and SVK (and Akantu)")
    step.add_argument("--mesh", type=pathlib.Path, default=None,
                      help="tissue mesh (stem); default: a generated ~50k-element EW section")
    step.add_argument("--steps", type=int, default=200, help="steps to time (default 200)")
    step.add_argument("--repeat", type=int, default=3,
                      help="time the steps this many times and report the median (default 3)")
    step.add_argument("--kernel", choices=("native", "ufl"), default="native",
                      help="internal force: compiled kernel (default) or dolfinx assembly of the UFL form")
    step.add_argument("--json", action="store_true", help="print one JSON object")
    step.add_argument("--no-akantu", action="store_true", help="skip the Akantu comparison")
    step.set_defaults(func=run_step)
    contact = sub.add_parser("contact", help="time per step with and without contact on a densified section")
    contact.add_argument("--mesh", type=pathlib.Path, default=pathlib.Path("meshes/ew"), help="tissue mesh (stem)")
    contact.add_argument("--run", type=pathlib.Path, default=None,
                         help="a P1 run folder: time from the state of its last checkpoint (same number of ranks)")
    contact.add_argument("--squash", type=float, default=0.6,
                         help="without --run: radial strain of an affine squash that flattens the lumens (default 0.6)")
    contact.add_argument("--steps", type=int, default=100, help="steps to time (default 100)")
    contact.add_argument("--json", action="store_true", help="print one JSON object")
    contact.set_defaults(func=run_contact)


def _default_mesh(comm) -> pathlib.Path:
    """A grown EW section of about 50k elements, made once under results/bench/."""
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue.grow import grow_tissue

    stem = pathlib.Path("results/bench/ew_50k")
    if comm.rank == 0:
        stem.parent.mkdir(parents=True, exist_ok=True)
    exists = comm.bcast(stem.with_suffix(".xdmf").is_file() if comm.rank == 0 else None, root=0)
    if not exists:
        mesh_tissue(grow_tissue("EW", (12, 12), seed=21), 2.5, 2.2, out=stem, comm=comm)
    return stem


def _report(result: dict, as_json: bool, comm) -> None:
    """Rank 0 prints the result: one JSON object, or one aligned line per figure."""
    from dolfdens.log import get_logger

    if comm.rank != 0:
        return
    if as_json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            get_logger("bench").info(f"{key:28s} {value}")


def _timed_steps(solver, steps: int, repeat: int = 1) -> float:
    """Median wall time (s) of ``repeat`` runs of ``steps`` steps, after a warm-up (the slowest rank's)."""
    from mpi4py import MPI

    solver.run(n_steps=5)  # warm-up (JIT, caches)
    samples = []
    for _ in range(repeat):
        solver.comm.barrier()
        start = time.perf_counter()
        solver.run(n_steps=steps)
        solver.comm.barrier()
        samples.append(solver.comm.allreduce(time.perf_counter() - start, op=MPI.MAX))
    return statistics.median(samples)


def _timed_frozen_steps(solver, steps: int, contacts, search_every: int) -> float:
    """Time ``steps`` explicit steps taken from one fixed state (u, v reset after each step).

    A forced state (the affine squash) is far from equilibrium: stepped on, it would blow up within
    tens of steps. Resetting keeps the work of every step that of this state; the pair search,
    which a moving state triggers every so often, is forced every ``search_every`` steps.
    """
    u, v = solver.u.x.array, solver.v.x.array
    u0, v0 = u.copy(), v.copy()

    def one(i):
        if contacts and search_every and i % search_every == 0:
            for contact in contacts:
                contact._search_positions = None
        solver.advance()
        u[:] = u0
        v[:] = v0

    for i in range(3):  # warm-up (JIT, caches)
        one(i)
    solver.comm.barrier()
    start = time.perf_counter()
    for i in range(steps):
        one(i)
    solver.comm.barrier()
    return time.perf_counter() - start


def _solver(tissue, kind: str, dt: float | None, kernel: str = "native"):
    import numpy as np

    from dolfdens import _compat, units
    from dolfdens.model import materials
    from dolfdens.solvers.explicit import Body, ExplicitSettings, ExplicitSolver

    V = _compat.vector_function_space(tissue.mesh)
    stiffness = materials.stiffness_function(tissue.mesh, materials.isotropic_plane_strain(E_MPA, NU))
    body = Body(V, stiffness, units.density_to_internal(RHO_KG_M3) * MASS_SCALING, materials.MaterialModel(kind))
    settings = ExplicitSettings(time_increment=dt, health_interval=10 ** 9, energy_balance_tolerance=None,
                                reestimate_interval=None, force_kernel=kernel)
    solver = ExplicitSolver(body, settings=settings)
    rng = np.random.default_rng(0)
    solver.v.x.array[:] = rng.standard_normal(solver.v.x.array.size) * 1e-3  # a little motion
    return solver


def _akantu_rate(msh: pathlib.Path, steps: int, dt: float, repeat: int = 1) -> tuple[float | None, int | None, str | None]:
    """Element-steps per second of Akantu's explicit solver on the same mesh (serial; median of ``repeat``)."""
    try:
        import akantu as aka
    except ImportError:
        return None, None, "akantu is not installed (pip install '.[bench]')"
    import tempfile

    from dolfdens import _compat

    with tempfile.TemporaryDirectory() as scratch:
        scratch = pathlib.Path(scratch)
        material = scratch / "material.dat"
        material.write_text(f"material elastic [\n name = wall\n rho = {RHO_KG_M3 * 1e-18 * MASS_SCALING!r}\n"
                            f" E = {E_MPA!r}\n nu = {NU!r}\n Plane_Stress = false\n]\n")
        mesh_file = scratch / "mesh.msh"
        with _compat.gmsh_session() as gmsh:  # Akantu reads msh 2.2
            gmsh.merge(str(msh))
            gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
            gmsh.option.setNumber("Mesh.Binary", 0)
            gmsh.write(str(mesh_file))
            gmsh.model.remove()
        aka.parseInput(str(material))
        mesh = aka.Mesh(2)
        mesh.read(str(mesh_file))
        model = aka.SolidMechanicsModel(mesh)
        model.initFull(_analysis_method=aka._explicit_lumped_mass)
        model.setTimeStep(dt)
        velocity = model.getVelocity()
        velocity[:] = 1e-3
        for _ in range(5):
            model.solveStep()
        samples = []
        for _ in range(repeat):
            start = time.perf_counter()
            for _ in range(steps):
                model.solveStep()
            samples.append(time.perf_counter() - start)
        elements = mesh.getNbElement(type=aka._triangle_6)
    return elements * steps / statistics.median(samples), elements, None


def run_step(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.meshing.load import load_tissue_mesh, mesh_files

    from dolfdens.errors import InputError

    if args.steps < 1 or args.repeat < 1:
        raise InputError(f"--steps {args.steps} and --repeat {args.repeat} must be ≥ 1")
    comm = MPI.COMM_WORLD
    stem = args.mesh or _default_mesh(comm)
    tissue = load_tissue_mesh(stem, comm)
    elements = comm.allreduce(tissue.mesh.topology.index_map(2).size_local, op=MPI.SUM)
    result = {"mesh": str(stem), "elements": elements, "ranks": comm.size, "steps": args.steps,
              "repeat": args.repeat}
    svk = _solver(tissue, "svk", None, args.kernel)
    dt = svk.dt
    linear = _solver(tissue, "linear", dt, args.kernel)
    # what actually ran: "ufl" also when the kernel could not be compiled (the solver warned)
    result["force_kernel"] = "native" if svk._native is not None else "ufl"
    for name, solver in (("linear", linear), ("svk", svk)):
        elapsed = _timed_steps(solver, args.steps, args.repeat)
        result[f"{name}_step_ms"] = 1e3 * elapsed / args.steps
        result[f"{name}_elem_steps_per_s"] = elements * args.steps / elapsed / comm.size
    akantu, akantu_elements, note = None, None, "skipped (--no-akantu)"
    if not args.no_akantu:
        if comm.rank == 0:
            akantu, akantu_elements, note = _akantu_rate(mesh_files(stem)["msh"], args.steps, dt, args.repeat)
        akantu, akantu_elements, note = comm.bcast((akantu, akantu_elements, note), root=0)
    result.update(akantu_elem_steps_per_s=akantu, akantu_elements=akantu_elements, akantu_note=note,
                  ratio_linear=(result["linear_elem_steps_per_s"] / akantu) if akantu else None,
                  ratio_svk=(result["svk_elem_steps_per_s"] / akantu) if akantu else None,
                  time_increment_s=dt)
    _report(result, args.json, comm)
    return 0


#: In the squash mode the pair search is forced every so many steps: a moving state searches again
#: once a surface node has moved half the search margin, which at the P1 demos' plate speeds is far
#: rarer than this; 20 is a deliberately pessimistic stand-in.
SEARCH_EVERY = 20


def run_contact(args: argparse.Namespace) -> int:
    import numpy as np
    from mpi4py import MPI

    from dolfdens.protocols import setup
    from dolfdens.protocols.config import config_from_dict

    comm = MPI.COMM_WORLD
    out = pathlib.Path("results/bench/contact")
    if args.run is not None:
        from dolfdens.protocols.config import load_config

        dens = setup.build(load_config(args.run / "config.toml"), out, comm)
        dens.solver.load_checkpoint(args.run / "checkpoint")
        source = f"state of {args.run}/checkpoint (t = {dens.solver.time:.4g} s, strain {dens.strain(dens.solver.time):.3f})"
    else:
        config = config_from_dict({"tissue": {"mesh": str(args.mesh)}, "numerics": {"target_time_increment": "6e-5 s"}})
        dens = setup.build(config, out, comm)
        # an affine radial squash about the mid-height: lumens flatten towards their walls meeting
        y = dens.solver.reference_positions[:, 1]
        middle = 0.5 * (dens.tissue.bounding_box[0, 1] + dens.tissue.bounding_box[1, 1])
        dens.solver.u.x.array.reshape(-1, 2)[:, 1] = -args.squash * (y - middle)
        for plate, sign in ((dens.plates["top"], -1), (dens.plates["bottom"], 1)):
            plate.position += sign * args.squash * 0.5 * dens.tissue.height
        source = f"affine squash of {args.squash:.0%}"
    solver = dens.solver
    solver.settings.energy_balance_tolerance = None
    solver._next_refresh = 10 ** 12

    def timed(contacts) -> float:
        if args.run is not None:  # a real state: step on from it
            return _timed_steps(solver, args.steps)
        return _timed_frozen_steps(solver, args.steps, contacts, SEARCH_EVERY)

    with_contact = timed([dens.lumen_contact, dens.outer_contact])
    report = dens.lumen_contact.report()
    outer = dens.outer_contact.report()
    searches = dens.lumen_contact.searches
    hooks = list(solver.hooks)
    solver.hooks = []
    solver._hook_work = np.zeros(0)
    without = timed([])
    solver.hooks = hooks
    result = {"mesh": str(dens.tissue.path), "state": source, "ranks": comm.size, "steps": args.steps,
              "elements": comm.allreduce(solver.n_cells, op=MPI.SUM),
              "step_s_without_contact": without / args.steps, "step_s_with_contact": with_contact / args.steps,
              "overhead": with_contact / without - 1.0,
              "candidate_pairs": report["candidate_pairs"] + outer["candidate_pairs"],
              "active_lumen_contacts": report["active"], "lumen_surface_nodes": dens.lumens.n_nodes,
              "searches": searches}
    _report(result, args.json, comm)
    return 0
