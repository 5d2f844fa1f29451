"""The explicit step against Akantu: element-steps per second per core, linear, SVK and Hencky law.

dolfdens's explicit step (internal force + update) is timed with the linear, the SVK and the Hencky law on a
tissue mesh; when Akantu is installed (the ``bench`` extra) its explicit lumped-mass solver is
timed on the same gmsh mesh with the same isotropic linear material and the same number of
steps, in the same invocation (on rank 0 only: Akantu's Python module runs serially here), and
the ratios are reported. Each code is timed ``repeat`` times over ``steps`` steps and its median
is reported: at a few milliseconds per step, one sample is at the mercy of whatever else the
machine does. ``kernel="ufl"`` times dolfdens with dolfinx assembly of the UFL form instead of
the compiled kernel (the default).
"""
from __future__ import annotations

import pathlib
import statistics
import time

import numpy as np
from mpi4py import MPI

from dolfdens import _compat, units
from dolfdens.benchmarks.timing import timed_steps
from dolfdens.model import materials

#: The isotropic material of the comparison: E = 10 GPa, ν = 0.3, 1500 kg/m³ (×1e12 mass scaling).
E_MPA, NU, RHO_KG_M3, MASS_SCALING = 1.0e4, 0.3, 1500.0, 1.0e12


def default_mesh(comm, stem: str | pathlib.Path = "results/bench/ew_50k") -> pathlib.Path:
    """A grown EW section of about 50k elements, meshed once at ``stem`` (collective)."""
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue.grow import grow_tissue

    stem = pathlib.Path(stem)
    if comm.rank == 0:
        stem.parent.mkdir(parents=True, exist_ok=True)
    exists = comm.bcast(stem.with_suffix(".xdmf").is_file() if comm.rank == 0 else None, root=0)
    if not exists:
        mesh_tissue(grow_tissue("EW", (12, 12), seed=21), 2.5, 2.2, out=stem, comm=comm)
    return stem


def explicit_solver(tissue, kind: str, dt: float | None, kernel: str = "native"):
    """An explicit solver on ``tissue`` with the comparison's material and law ``kind``, a little
    random motion and no health or energy checks; ``dt`` None: its own stable increment."""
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


def akantu_rate(msh: pathlib.Path, steps: int, dt: float, repeat: int = 1) -> tuple[float | None, int | None, str | None]:
    """Element-steps per second of Akantu's explicit solver on the same mesh (serial; median of ``repeat``).

    Returns the rate, Akantu's element count and None, or (None, None, why) without Akantu.
    """
    try:
        import akantu as aka
    except ImportError:
        return None, None, "akantu is not installed (pip install '.[bench]')"
    import tempfile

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
        model.initFull(_analysis_method=aka._explicit_lumped_mass)  # Akantu's own names for its enums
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


def step_benchmark(mesh: str | pathlib.Path | None = None, steps: int = 200, repeat: int = 3, kernel: str = "native",
                   akantu: bool = True, comm=MPI.COMM_WORLD) -> dict:
    """Time the explicit step, linear, SVK and Hencky (and Akantu's unless ``akantu`` is False); collective.

    ``mesh`` is a tissue mesh stem (None: :func:`default_mesh`); ``steps`` ≥ 1 steps are timed
    ``repeat`` ≥ 1 times. Returns mesh, elements, ranks, steps, repeat, force_kernel, per law the
    step time (ms) and element-steps per second per core, Akantu's rate, element count and note,
    the ratios to Akantu (None without it) and the time increment (s).
    """
    from dolfdens.meshing.load import load_tissue_mesh, mesh_files

    stem = mesh or default_mesh(comm)
    tissue = load_tissue_mesh(stem, comm)
    elements = comm.allreduce(tissue.mesh.topology.index_map(2).size_local, op=MPI.SUM)
    result = {"mesh": str(stem), "elements": elements, "ranks": comm.size, "steps": steps, "repeat": repeat}
    svk = explicit_solver(tissue, "svk", None, kernel)
    dt = svk.dt
    linear = explicit_solver(tissue, "linear", dt, kernel)
    hencky = explicit_solver(tissue, "hencky", dt, kernel)
    # what actually ran: "ufl" also when the kernel could not be compiled (the solver warned)
    result["force_kernel"] = svk.force_kernel
    for name, solver in (("linear", linear), ("svk", svk), ("hencky", hencky)):
        elapsed = timed_steps(solver, steps, repeat)
        result[f"{name}_step_ms"] = 1e3 * elapsed / steps
        result[f"{name}_elem_steps_per_s"] = elements * steps / elapsed / comm.size
    rate, akantu_elements, note = None, None, "skipped (--no-akantu)"
    if akantu:
        if comm.rank == 0:
            rate, akantu_elements, note = akantu_rate(mesh_files(stem)["msh"], steps, dt, repeat)
        rate, akantu_elements, note = comm.bcast((rate, akantu_elements, note), root=0)
    result.update(akantu_elem_steps_per_s=rate, akantu_elements=akantu_elements, akantu_note=note,
                  ratio_linear=(result["linear_elem_steps_per_s"] / rate) if rate else None,
                  ratio_svk=(result["svk_elem_steps_per_s"] / rate) if rate else None,
                  ratio_hencky=(result["hencky_elem_steps_per_s"] / rate) if rate else None,
                  time_increment_s=dt)
    return result
