"""The cost of contact: time per explicit step with and without the contact hooks on a densified section.

The section is densified either by an affine radial squash of the default P1 set-up, which flattens
the lumens towards their walls meeting (the steps are then taken from that one frozen state,
:func:`~dolfdens.benchmarks.timing.timed_frozen_steps`), or by the last checkpoint of a real P1
run, which is stepped on.
"""
from __future__ import annotations

import pathlib

from mpi4py import MPI

from dolfdens.benchmarks.timing import timed_frozen_steps, timed_steps
from dolfdens.outputs import run_folder

#: In the squash mode the pair search is forced every so many steps: a moving state searches again
#: once a surface node has moved half the search margin, which at the P1 demos' plate speeds is far
#: rarer than this; 20 is a deliberately pessimistic stand-in.
SEARCH_EVERY = 20

def contact_benchmark(mesh: str | pathlib.Path = "meshes/ew", run: str | pathlib.Path | None = None,
                      squash: float = 0.6, steps: int = 100, comm=MPI.COMM_WORLD,
                      out: str | pathlib.Path = "results/bench/contact") -> dict:
    """Time ``steps`` explicit steps with the contact hooks and without any force hook.

    ``run`` is a P1 run folder whose last checkpoint gives the state (same number of ranks; then
    ``mesh`` and ``squash`` are not used); without it the default P1 set-up of the tissue mesh
    ``mesh`` is squashed radially by the strain ``squash``. The set-up writes to ``out``. Returns
    the mesh, the state, ranks, steps, elements, the step time without and with contact (s), the
    overhead (a fraction) — with the compiled contact kernel and, timed on the same state before it,
    with its numpy reference —, candidate pairs, active lumen contacts, lumen surface nodes, the largest frame of a rank,
    searches, the surface nodes of both surfaces (``surface_nodes_total``), the surface nodes a
    rank receives from the others per search (``surface_nodes_exchanged_per_rank``, mean over the
    ranks; the whole rest of the surface under the replicated exchange), and the wall time per
    step of the pair search and of the force pass (``search_s``, ``kernel_s``, s; the slowest
    rank's, both surfaces).
    """
    from dolfdens.protocols import setup
    from dolfdens.protocols.config import config_from_dict

    out = pathlib.Path(out)
    if run is not None:
        from dolfdens.protocols.config import load_config

        files = run_folder.RunFolder(run)
        dens = setup.build(load_config(files.config), out, comm)
        dens.solver.load_checkpoint(files.checkpoint)
        source = f"state of {run}/checkpoint (t = {dens.solver.time:.4g} s, strain {dens.strain(dens.solver.time):.3f})"
    else:
        config = config_from_dict({"tissue": {"mesh": str(mesh)}, "numerics": {"target_time_increment": "6e-5 s"}})
        dens = setup.build(config, out, comm)
        # an affine radial squash about the mid-height: lumens flatten towards their walls meeting
        y = dens.solver.reference_positions[:, 1]
        middle = 0.5 * (dens.tissue.bounding_box[0, 1] + dens.tissue.bounding_box[1, 1])
        dens.solver.u.x.array.reshape(-1, 2)[:, 1] = -squash * (y - middle)
        for plate, sign in ((dens.plates["top"], -1), (dens.plates["bottom"], 1)):
            plate.position += sign * squash * 0.5 * dens.tissue.height
        source = f"affine squash of {squash:.0%}"
    solver = dens.solver
    solver.settings.energy_balance_tolerance = None
    solver.settings.reestimate_interval = None  # no re-estimate of the increment while timing

    def timed(contacts) -> float:
        if run is not None:  # a real state: step on from it
            return timed_steps(solver, steps)
        return timed_frozen_steps(solver, steps, contacts, SEARCH_EVERY)

    contacts = [dens.lumen_contact, dens.outer_contact]
    kernel = dens.lumen_contact.kernel
    numpy_path = None
    if kernel == "native":  # the numpy reference on the same state, for the kernel's gain
        for contact in contacts:
            contact.use_kernel("numpy")
        state = solver.state()
        numpy_path = timed(contacts)
        solver.load_state(state)
        for contact in contacts:
            contact.use_kernel("native")
    searches_before = [contact.searches for contact in contacts]
    for contact in contacts:
        contact.timing = dict.fromkeys(contact.timing, 0)
    with_contact = timed(contacts)
    report = dens.lumen_contact.report()
    outer = dens.outer_contact.report()
    searches = dens.lumen_contact.searches
    # per step, summed over both surfaces; the slowest rank's, which the step waits for
    search_s = comm.allreduce(sum(c.timing["search_s"] for c in contacts), op=MPI.MAX) / steps
    kernel_s = comm.allreduce(sum(c.timing["forces_s"] for c in contacts), op=MPI.MAX) / steps
    searched = [c.searches - before for c, before in zip(contacts, searches_before)]
    # surface nodes another rank sent this one, per search of each surface, mean over the ranks
    exchanged = sum(c.timing["exchanged_nodes"] / max(n, 1) for c, n in zip(contacts, searched))
    exchanged = comm.allreduce(exchanged, op=MPI.SUM) / comm.size
    hooks = list(solver.hooks)
    solver.replace_hooks([])
    without = timed([])
    solver.replace_hooks(hooks)
    return {"mesh": str(dens.tissue.path), "state": source, "ranks": comm.size, "steps": steps,
            "elements": comm.allreduce(solver.n_cells, op=MPI.SUM),
            "step_s_without_contact": without / steps, "step_s_with_contact": with_contact / steps,
            "overhead": with_contact / without - 1.0, "contact_kernel": kernel,
            "step_s_with_contact_numpy": None if numpy_path is None else numpy_path / steps,
            "overhead_numpy": None if numpy_path is None else numpy_path / without - 1.0,
            "candidate_pairs": report["candidate_pairs"] + outer["candidate_pairs"],
            "active_lumen_contacts": report["active"], "lumen_surface_nodes": dens.lumens.n_nodes,
            # the most lumen-surface nodes one rank works on (its frame: owned nodes and their halo)
            "lumen_frame_nodes_max": comm.allreduce(dens.lumen_contact.frame_nodes, op=MPI.MAX),
            "searches": searches,
            "surface_nodes_total": dens.lumens.n_nodes + dens.outer_contact.surface.n_nodes,
            "surface_nodes_exchanged_per_rank": exchanged, "search_s": search_s, "kernel_s": kernel_s}
