"""Run a densification: step, record, write, checkpoint, resume (docs/running.md).

What a run writes into its folder, and the formats of its tables, are
:mod:`dolfdens.outputs.run_folder`'s.

Units: µm, s, MPa, µN, pJ (per µm of depth).
"""
from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil
import subprocess
import time as _time

import numpy as np
import ufl
from mpi4py import MPI

import dolfinx
from dolfdens import _compat
from dolfdens.errors import InputError, SimulationAborted
from dolfdens.log import Progress, get_logger
from dolfdens.model import materials
from dolfdens.outputs import pictures, render, run_folder
from dolfdens.outputs.xdmf import DeformedSeries
from dolfdens.protocols import setup, step_time
from dolfdens.protocols.config import MODEL_TABLES, RunConfig, load_config, reaches_strain, to_toml
from dolfdens.solvers import checkpoint
from dolfdens.solvers.explicit import StopRequested
from dolfdens.versions import stack_versions

logger = get_logger("run")

#: KE/IE above this after the initial ramp means the run is not quasi-static (docs/running.md).
QUASI_STATIC_LIMIT = 0.05
#: Fraction of the step after which the kinetic-to-internal energy ratio is judged (the start of a
#: smooth step, where the internal energy is still tiny, is the "initial ramp").
RAMP_FRACTION = 0.2


@dataclasses.dataclass
class RunResult:
    status: str
    out: pathlib.Path
    summary: dict
    history: list[dict]


def _stress_expression(dens: setup.Densification):
    body = dens.body
    sigma = materials.cauchy_stress(dens.solver.u, body.stiffness, body.model)
    return dolfinx.fem.Expression(materials.von_mises_in_plane(sigma), np.array([[1 / 3, 1 / 3]]))


def _log_strain_expression(dens: setup.Densification):
    """LE at each cell's centre as [LE11, LE22, LE12]: the logarithmic strain in the current axes."""
    LE = materials.logarithmic_strain(dens.solver.u, dens.body.model)
    return dolfinx.fem.Expression(ufl.as_vector([LE[0, 0], LE[1, 1], LE[0, 1]]), np.array([[1 / 3, 1 / 3]]))


def snapshot_pictures(out: pathlib.Path, snapshot_strains, history_strains, protocol: str,
                      use_pyvista: bool | None = None) -> list[pathlib.Path]:
    """``snapshot_strain_XX.X.png`` in run folder ``out`` for each of ``snapshot_strains`` (fractions),
    from the frame written where the run first reached it (``history_strains``: the strain of each
    history row): rendered with pyvista when it is installed and can render here (``use_pyvista``
    None: find out), else drawn with matplotlib. Returns the pictures written."""
    files = run_folder.RunFolder(out)
    use_pyvista = render.available() if use_pyvista is None else use_pyvista
    strains = np.asarray(history_strains, dtype=float)
    written = []
    for strain in snapshot_strains:
        path = files.snapshot(strain)
        written.append(path)
        # the frame written where the strain was first reached (not a nearer, earlier one)
        reached = [k for k, value in enumerate(strains) if reaches_strain(value, strain)]
        target = float(strains[reached[0]]) if reached else float(strain)
        if use_pyvista:
            try:  # in a fresh process: VTK and this process's gmsh/FEniCSx libraries do not mix
                render.render_in_subprocess(out, [target], out=path)
                continue
            except (RuntimeError, OSError, subprocess.SubprocessError) as error:  # e.g. no off-screen GL here
                logger.warning(f"pyvista could not render {path.name} ({error}); drawing the snapshots "
                               "with matplotlib")
                use_pyvista = False
        frame_name, actual = run_folder.nearest_frames(out, [target])[0]
        frame = run_folder.read_frame(out, frame_name)
        pictures.snapshot(path, frame["positions"], frame["topology"], frame["horizontal_displacement"],
                          f"{protocol}, radial strain {actual:.1%} (t = {frame['time']:.3g} s)")
    return written


class Recorder:
    """Collects a history row at each output step and writes the run's files (rank 0)."""

    def __init__(self, dens: setup.Densification, out: pathlib.Path, resume_time: float | None = None):
        self.dens = dens
        self.out = out
        self.files = run_folder.RunFolder(out)
        self.comm = dens.solver.comm
        self.rows: list[dict] = []
        self.lumen_rows: list[list[float]] = []
        self.snapshots_done: list[float] = []
        self.frames_written = 0
        self._stress = _stress_expression(dens)
        self._log_strain = _log_strain_expression(dens)
        self.series = DeformedSeries(self.files.fields, dens.body.V,
                                     {"tracheid": dens.tissue.cell_tracheid_ids}, resume_time)
        self.max_ke_ie_after_ramp = 0.0
        self.ke_integral = self.ie_integral = 0.0
        self._last_after_ramp = None

    def row(self, record) -> dict:
        dens = self.dens
        t = record.time
        width = dens.tissue.width
        areas = dens.lumen_areas()
        row = {"step": record.step, "time_s": t, "strain": dens.strain(t)}
        if dens.plates:
            top, bottom = dens.plates["top"].report(), dens.plates["bottom"].report()
            row.update(force_top_uN=top["force_y_uN"], force_bottom_uN=-bottom["force_y_uN"],
                       stress_top_MPa=top["force_y_uN"] / width, stress_bottom_MPa=-bottom["force_y_uN"] / width,
                       stress_MPa=0.5 * (top["force_y_uN"] - bottom["force_y_uN"]) / width,
                       plate_gap_um=dens.plate_gap(t),
                       plate_x_um=dens.plates["top"].plate_position(t)[0],
                       plate_penetration_um=max(top["max_penetration_um"], bottom["max_penetration_um"]))
        else:
            row.update(force_top_uN=0.0, force_bottom_uN=0.0, stress_top_MPa=0.0, stress_bottom_MPa=0.0,
                       stress_MPa=0.0, plate_gap_um=dens.plate_gap(t), plate_x_um=0.0, plate_penetration_um=0.0)
        lumen, outer = dens.lumen_contact.report(), dens.outer_contact.report()
        row.update(porosity=dens.porosity(areas), work_pJ=record.loading_work, contact_work_pJ=record.contact_work,
                   kinetic_pJ=record.kinetic,
                   internal_pJ=record.internal, contact_pJ=sum(record.hook_energy.values()),
                   dissipated_pJ=record.dissipated,
                   fluid_work_pJ=record.hook_work.get("fluid_cavities", 0.0),
                   balance_error_pJ=record.balance_error,
                   active_contacts=lumen["active"] + outer["active"] +
                   sum(p.report()["active"] for p in dens.plates.values()),
                   lumen_contacts=lumen["active"], outer_contacts=outer["active"],
                   max_penetration_um=max(lumen["max_penetration_um"], outer["max_penetration_um"],
                                          row["plate_penetration_um"]),
                   max_penetration_fraction=max(lumen["max_penetration_fraction"], outer["max_penetration_fraction"]),
                   time_increment_s=dens.solver.dt)
        if dens.cavities is not None:
            cav = dens.cavities.report()
            row.update(temperature_C=cav["temperature_C"], cavity_pressure_mean_MPa=cav["pressure_mean_MPa"],
                       cavity_pressure_scaffold_mean_MPa=cav["pressure_scaffold_mean_MPa"],
                       cavity_volume_total_um3=cav["volume_total_um3"])
            for k, tracheid in enumerate(dens.lumen_ids):
                row[f"cavity_{tracheid}_volume_um3"] = float(cav["volumes_um3"][k])
                row[f"cavity_{tracheid}_pressure_MPa"] = float(cav["pressures_MPa"][k])
        if t > RAMP_FRACTION * dens.config.numerics.step_time_s and record.internal > 0:
            self.max_ke_ie_after_ramp = max(self.max_ke_ie_after_ramp, record.kinetic / record.internal)
            if self._last_after_ramp is not None:  # trapezoidal ∫KE dt and ∫IE dt after the ramp
                t0, ke0, ie0 = self._last_after_ramp
                self.ke_integral += 0.5 * (ke0 + record.kinetic) * (t - t0)
                self.ie_integral += 0.5 * (ie0 + record.internal) * (t - t0)
            self._last_after_ramp = (t, record.kinetic, record.internal)
        self.rows.append(row)
        self.lumen_rows.append([t, row["strain"], *areas.tolist()])
        return row

    def cell_stress(self) -> np.ndarray:
        n = self.dens.solver.n_cells
        return _compat.eval_expression(self._stress, self.dens.tissue.mesh, np.arange(n, dtype=np.int32)).reshape(n)

    def cell_log_strain(self) -> np.ndarray:
        n = self.dens.solver.n_cells
        return _compat.eval_expression(self._log_strain, self.dens.tissue.mesh,
                                       np.arange(n, dtype=np.int32)).reshape(n, 3)

    def frame(self, time: float) -> None:
        u = self.dens.solver.u.x.array
        self.series.write(time, u, self.cell_stress(), cell_tensors={"LE": self.cell_log_strain()})
        self.frames_written += 1

    def snapshot(self, strain: float, time: float) -> None:
        """Mark a snapshot strain as reached: the frame of this moment goes into ``fields.xdmf`` (if
        the output step did not write one already), and its picture is drawn after the run
        (:meth:`snapshot_pictures`) — not here, inside the time loop of every rank."""
        if not self.series.frames or abs(self.series.frames[-1][0] - time) > 1e-12 * max(time, 1.0):
            self.frame(time)
        self.snapshots_done.append(strain)

    def snapshot_pictures(self) -> None:
        """The pictures of the snapshot strains the run reached (rank 0): :func:`snapshot_pictures`."""
        if self.comm.rank == 0 and self.snapshots_done:
            snapshot_pictures(self.out, self.snapshots_done, [row["strain"] for row in self.rows],
                              self.dens.config.protocol.name)

    def write_tables(self) -> None:
        if self.comm.rank != 0 or not self.rows:
            return
        run_folder.write_history(self.files.history, self.rows)
        run_folder.write_lumens(self.files.lumens, self.dens.lumen_ids, self.lumen_rows)

    def plots(self) -> None:
        if self.comm.rank != 0 or len(self.rows) < 2:
            return
        column = {key: np.array([r.get(key, np.nan) for r in self.rows]) for key in self.rows[-1]}
        name = self.dens.config.protocol.name
        if self.dens.plates:
            pictures.stress_strain(self.out / run_folder.STRESS_STRAIN_PLOT, column["strain"], column["stress_MPa"],
                                   f"{name}: engineering stress against radial strain")
            pictures.porosity(self.out / run_folder.POROSITY_PLOT, column["strain"], column["porosity"],
                              title=f"{name}: porosity")
        else:
            pictures.porosity(self.out / run_folder.POROSITY_PLOT, column["temperature_C"], column["porosity"],
                              xlabel="temperature (°C)", title=f"{name}: porosity against temperature")
            pictures.stress_strain(self.out / run_folder.STRESS_STRAIN_PLOT, column["strain"],
                                   column["cavity_pressure_mean_MPa"], f"{name}: mean cavity pressure (MPa) against strain")
        pictures.energies(self.out / run_folder.ENERGIES_PLOT, column["time_s"],
                          {"kinetic": column["kinetic_pJ"], "internal": column["internal_pJ"],
                           "work of the loading": column["work_pJ"], "contact (penalty)": column["contact_pJ"],
                           "net work of self-contact": column["contact_work_pJ"],
                           "dissipated": column["dissipated_pJ"], "balance error": column["balance_error_pJ"]})

    @property
    def mean_ke_ie_after_ramp(self) -> float:
        """∫KE dt / ∫IE dt after the ramp: how large the kinetic energy is against the internal one."""
        return self.ke_integral / self.ie_integral if self.ie_integral > 0 else 0.0

    def state(self) -> dict:
        """What a checkpoint keeps of the recorder (plain data; :meth:`restore` takes it back)."""
        return {"snapshots_done": self.snapshots_done, "frames_written": self.frames_written,
                "max_ke_ie_after_ramp": self.max_ke_ie_after_ramp, "ke_integral": self.ke_integral,
                "ie_integral": self.ie_integral, "last_after_ramp": self._last_after_ramp}

    def restore(self, state: dict) -> None:
        """Continue from a checkpoint: :meth:`state` as it was, and the tables up to the checkpoint's
        ``step`` read back from the run folder."""
        self.snapshots_done = list(state["snapshots_done"])
        self.max_ke_ie_after_ramp = state["max_ke_ie_after_ramp"]
        self.ke_integral = state["ke_integral"]
        self.ie_integral = state["ie_integral"]
        self._last_after_ramp = tuple(state["last_after_ramp"]) if state["last_after_ramp"] else None
        self.rows = run_folder.read_history_rows(self.files.history, state["step"])
        time, strain, areas, _ = run_folder.read_lumens(self.files.lumens)
        self.lumen_rows = np.column_stack([time, strain, areas]).tolist()[: len(self.rows)]
        self.frames_written = state["frames_written"]


class InterruptFlag:
    """While it is installed, SIGINT, SIGTERM and SIGUSR1 set a flag instead of raising.

    A loop checks :attr:`raised` at its safe points (the run loop at every health check and
    output step, after an allreduce, so that all ranks stop together; a sweep between runs) and
    calls :meth:`restore` when done. Installing it off the main thread (where Python refuses
    signal handlers) leaves the handlers as they are and the flag never rises.

    SIGUSR1 is there for ``mpirun``: Open MPI forwards SIGUSR1 to every rank and lets them run on,
    while on SIGINT or SIGTERM it kills the ranks one second after passing the signal on (its
    ``odls_base_sigkill_timeout``), before most runs reach a safe point.

    Attributes
    ----------
    raised : bool
        Whether a signal came.
    name : str or None
        The signal's name (``"SIGINT"``, ``"SIGTERM"``, ``"SIGUSR1"``), None while none came.
    """

    def __init__(self):
        import signal

        self.raised = False
        self.name = None
        self._previous = {}
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass

    def _handle(self, signum, frame):
        import signal

        self.raised = True
        self.name = signal.Signals(signum).name

    def restore(self) -> None:
        import signal

        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


class Run:
    """One densification run in ``out`` (collective on ``comm``)."""

    def __init__(self, config: RunConfig, out: str | pathlib.Path, comm: MPI.Comm = MPI.COMM_WORLD,
                 resume_time: float | None = None, label: str | None = None,
                 step_time_choice: step_time.StepTimeChoice | None = None):
        self.config = config
        #: what the progress lines start with (the protocol's name; a sweep adds the point's)
        self.label = label or config.protocol.name
        self.out = pathlib.Path(out)
        self.files = run_folder.RunFolder(self.out)
        self.comm = comm
        if comm.rank == 0:
            self.out.mkdir(parents=True, exist_ok=True)
            if resume_time is None:
                self.files.config.write_text(to_toml(config))
        comm.barrier()
        self.started = _time.perf_counter()
        #: wall time of the segments this run was resumed from (s; NaN when a checkpoint did not say)
        self.wall_before = 0.0
        self.dens = setup.build(config, self.out, comm, step_time_choice=step_time_choice)
        self.recorder = Recorder(self.dens, self.out, resume_time)
        self.output_index = 0

    # ---------------------------------------------------------------- checkpoints
    def save_checkpoint(self) -> None:
        """Write the checkpoint into ``checkpoint.partial`` and swap it in whole once complete: a run
        killed while writing (a node lost, a job's time limit) keeps its previous checkpoint."""
        partial = self.files.checkpoint_partial
        if self.comm.rank == 0:
            shutil.rmtree(partial, ignore_errors=True)
        self.comm.barrier()
        self.dens.solver.save_checkpoint(partial)
        self.recorder.write_tables()
        if self.comm.rank == 0:
            state = {"output_index": self.output_index, "step": self.dens.solver.step,
                     "wall_time_s": self.wall_time(),
                     "configuration": _model_configuration(self.config), **self.recorder.state()}
            if self.dens.step_time_choice is not None:
                state["step_time_choice"] = self.dens.step_time_choice.to_dict()
            run_folder.write_checkpoint_state(self.out, state, partial)
            run_folder.commit_checkpoint(self.out)
        self.comm.barrier()

    def load_checkpoint(self) -> None:
        run_state = run_folder.read_checkpoint_state(self.out)
        # checkpoints written before the configuration was recorded carry none to compare
        changed = _changed_keys(run_state.get("configuration"), _model_configuration(self.config))
        if changed:
            raise InputError(f"the configuration in {str(self.files.config)!r} differs from the one the checkpoint "
                             f"was written with ({'; '.join(changed)}): a resumed run must go on with the same "
                             f"model and numerics — restore them, or start a new run in another folder")
        self.dens.solver.load_checkpoint(self.files.checkpoint)
        self.output_index = run_state["output_index"]
        self.wall_before = float(run_state.get("wall_time_s", float("nan")))  # older checkpoints: not kept
        self.recorder.restore(run_state)
        logger.info(f"resumed from step {self.dens.solver.step}, t = {self.dens.solver.time:.6g} s "
                    f"(output {self.output_index} of {self.config.numerics.outputs})")

    def wall_time(self) -> float:
        """Wall time of the run so far, over all the segments it was resumed from (s)."""
        return self.wall_before + (_time.perf_counter() - self.started)

    # ---------------------------------------------------------------- the loop
    def execute(self, stop_after_outputs: int | None = None) -> RunResult:
        """Step to the end of the protocol; returns how it ended. ``stop_after_outputs`` stops early
        (with a checkpoint), as an interruption would."""
        numerics = self.dens.config.numerics  # with the step time resolved
        dens, solver, recorder = self.dens, self.dens.solver, self.recorder
        n_outputs = numerics.outputs
        interval = numerics.step_time_s / n_outputs
        field_every = max(1, n_outputs // max(self.config.output.field_frames, 1)) if self.config.output.field_frames else None
        progress = Progress(n_outputs, label=self.label, interval_s=10.0, comm=self.comm,
                            done_before=self.output_index)
        status, reason = run_folder.FINISHED, None
        interrupted = InterruptFlag()
        stop = lambda: interrupted.raised  # noqa: E731 — the solver asks at every health check
        try:
            if self.output_index == 0 and not recorder.rows:
                record = solver.energy()
                recorder.row(record)
                recorder.frame(0.0)
            while self.output_index < n_outputs:
                if stop_after_outputs is not None and self.output_index >= stop_after_outputs:
                    self.save_checkpoint()
                    status, reason = run_folder.INTERRUPTED, f"stopped after output {self.output_index} on request"
                    break
                try:
                    if self.output_index + 1 == n_outputs:
                        # the last step lands exactly on the step time, and the last row is the state
                        # there (a step's record is of its start): the configured strain, exactly
                        solver.run(t_end=numerics.step_time_s, land_on_end=True, stop=stop)
                        records = [solver.energy()]
                    else:
                        # the interval ends at its time, re-counted in steps of the current increment
                        # (a retry's cut or a refresh changes it inside an interval), so an output can
                        # never drift from its time by more than one increment; a run resumed inside
                        # an interval goes on to the same time, step for step
                        records = solver.run(t_end=(self.output_index + 1) * interval, stop=stop) \
                            or [solver.energy()]
                except StopRequested:
                    # inside an output interval (an output can be minutes apart in a crushed
                    # section): every rank stops at the same health check, the checkpoint is consistent
                    self.save_checkpoint()
                    status, reason = run_folder.INTERRUPTED, f"interrupted ({interrupted.name}) at t = {solver.time:.6g} s"
                    break
                self.output_index += 1
                row = recorder.row(records[-1])
                if field_every and self.output_index % field_every == 0:
                    recorder.frame(solver.time)
                for strain in self.config.output.snapshot_strains:
                    if strain not in recorder.snapshots_done and reaches_strain(row["strain"], strain):
                        recorder.snapshot(strain, solver.time)
                if self.output_index % numerics.checkpoint_outputs == 0:
                    self.save_checkpoint()
                if self.comm.allreduce(interrupted.raised, op=MPI.LOR):
                    # every rank stops at the same output step, so the checkpoint is consistent
                    self.save_checkpoint()
                    status, reason = run_folder.INTERRUPTED, f"interrupted ({interrupted.name}) at t = {solver.time:.6g} s"
                    break
                ratio = row["kinetic_pJ"] / row["internal_pJ"] if row["internal_pJ"] > 0 else 0.0
                extra = (f"ε = {row['strain']:.3f}  σ = {row['stress_MPa']:.3g} MPa  φ = {row['porosity']:.3f}  "
                         f"KE/IE = {ratio:.2g}  Δt = {solver.dt:.3g} s")
                if dens.cavities is not None:
                    extra += f"  T = {row['temperature_C']:.1f} °C  p = {row['cavity_pressure_mean_MPa']:.3g} MPa"
                if solver.scaled_mass.variable_added > 0:
                    extra += f"  +m {solver.scaled_mass.report()['variable_added_fraction']:.2%}"
                progress.update(self.output_index, extra)
        except SimulationAborted as error:
            status, reason = run_folder.ABORTED, error.reason
            logger.info(f"run aborted: {error.reason}")
        finally:
            interrupted.restore()
        recorder.write_tables()
        if self.config.output.plots:
            recorder.plots()
            recorder.snapshot_pictures()
        if status == run_folder.FINISHED and self.config.output.field_frames and recorder.frames_written == 0:
            recorder.frame(solver.time)
        summary = self.summary(status, reason)
        return RunResult(status, self.out, summary, recorder.rows)

    def summary(self, status: str, reason: str | None) -> dict:
        dens, solver = self.dens, self.dens.solver
        comm = self.comm
        n_cells = comm.allreduce(solver.n_cells, op=MPI.SUM)
        n_nodes = comm.allreduce(dens.body.V.dofmap.index_map.size_local, op=MPI.SUM)
        warnings = []
        ke_ie = self.recorder.mean_ke_ie_after_ramp
        peak = self.recorder.max_ke_ie_after_ramp
        if ke_ie > QUASI_STATIC_LIMIT:
            warnings.append(f"the kinetic energy is {ke_ie:.1%} of the internal energy after the initial ramp "
                            f"(time average; peak {peak:.0%}), above {QUASI_STATIC_LIMIT:.0%}: the run is not "
                            "quasi-static; lengthen the step time or add mass damping")
        summary = {
            "status": status, "reason": reason,
            "inputs": self.config.to_dict(), "versions": stack_versions(comm),
            # and from the run folder: a study moved with its checkout still finds its tissue
            "mesh": {"path": str(dens.tissue.path), "path_from_run": run_folder.path_from(self.out, dens.tissue.path),
                     "cells": n_cells, "nodes": n_nodes,
                     "tracheids": int(len(dens.tissue.tracheid_ids)), "width_um": dens.tissue.width,
                     "height_um": dens.tissue.height, "section_area_um2": dens.tissue.section_area,
                     "initial_porosity": dens.porosity(dens.initial_lumen_areas)},
            "law": dens.body.model.law,
            "step_time": {"setting": self.config.numerics.step_time_s,
                          "step_time_s": dens.config.numerics.step_time_s,
                          **(dens.step_time_choice.to_dict() if dens.step_time_choice else {})},
            "kernels": {"internal_force": solver.force_kernel,
                        "update": "native" if solver.compiled_update is not None else "numpy",
                        "contact": dens.lumen_contact.kernel,
                        "element_tangents": ("none" if solver.increment.tangents is None else
                                             "native" if solver.increment.tangents.native is not None else "numpy")},
            "steps": solver.step, "time_s": solver.time, "time_increment_s": solver.dt,
            "time_increment_estimate": {k: v for k, v in (solver.estimate or {}).items() if not isinstance(v, dict)},
            # cells whose bulk viscosity was lowered for their shape (docs/mechanics.md)
            "bulk_viscosity_limited_cells": solver.damping.limited_cells,
            "mass": solver.scaled_mass.report(), "mass_scaling_factor": self.config.numerics.mass_scaling,
            # went back to a good state with a cut increment: how often in all, and where in this process
            "retries": {"count": solver.retry_count, "since_start_or_resume": solver.retries},
            # all segments of a resumed run (NaN if one was checkpointed without it), and this one
            "outputs": self.output_index, "wall_time_s": self.wall_time(),
            "wall_time_segment_s": _time.perf_counter() - self.started,
            "ranks": comm.size, "kinetic_to_internal_after_ramp": {"time_average": ke_ie, "peak": peak},
            "warnings": warnings,
        }
        if status != run_folder.FINISHED:
            summary["resume"] = (f"dolfdens run --resume {self.out}" if run_folder.resumable(self.out)
                                 else "no checkpoint was written before the run stopped; start it again")
            if status == run_folder.ABORTED and self.files.checkpoint_failed.exists():
                summary["last_good_state"] = str(self.files.checkpoint_failed)
        if comm.rank == 0:
            run_folder.write_summary(self.files.summary, summary)
            for warning in warnings:
                logger.warning(f"warning: {warning}")
        return summary


def run(config: RunConfig, out: str | pathlib.Path, comm: MPI.Comm = MPI.COMM_WORLD,
        stop_after_outputs: int | None = None, label: str | None = None) -> RunResult:
    """Run a configuration into ``out``; see :class:`Run`."""
    return Run(config, out, comm, label=label).execute(stop_after_outputs)


def _model_configuration(config) -> dict:
    """The model's tables as JSON data, file paths absolute: the run folder's config.toml holds
    them absolute, and a run started with a relative path is resumed from that file."""
    data = config.to_dict()
    for table in MODEL_TABLES:
        for key, value in dataclasses.asdict(getattr(config, table)).items():
            if isinstance(value, pathlib.Path):
                data[table][key] = str(value.resolve())
    return json.loads(json.dumps({table: data[table] for table in MODEL_TABLES}))


def _changed_keys(saved: dict | None, current: dict) -> list[str]:
    """``table.key: saved → current`` for every entry that differs (none if nothing was saved).

    A path the checkpoint holds relative (checkpoints written before paths were recorded absolute)
    is taken relative to the working directory — where such a run was started and is resumed from.
    """
    if saved is None:
        return []
    saved = {table: dict(values) for table, values in saved.items()}
    for key, value in saved.get("tissue", {}).items():
        if key in ("mesh", "geometry", "image") and isinstance(value, str):
            saved["tissue"][key] = str(pathlib.Path(value).resolve())
    changed = []
    for table in sorted(set(saved) | set(current)):
        old, new = saved.get(table, {}), current.get(table, {})
        for key in sorted(set(old) | set(new)):
            if old.get(key) != new.get(key):
                changed.append(f"{table}.{key}: {old.get(key)!r} → {new.get(key)!r}")
    return changed


def resume(out: str | pathlib.Path, comm: MPI.Comm = MPI.COMM_WORLD,
           stop_after_outputs: int | None = None, label: str | None = None) -> RunResult:
    """Continue the run in ``out`` from its checkpoint (same number of ranks)."""
    files = run_folder.RunFolder(out)
    if comm.rank == 0:  # a kill in the middle of a checkpoint's swap leaves it to finish
        run_folder.recover_checkpoint(out)
    comm.barrier()
    if not run_folder.resumable(out):
        raise FileNotFoundError(f"no checkpoint to resume in {str(files.path)!r} "
                                f"({run_folder.CHECKPOINT}/{run_folder.CHECKPOINT_STATE} missing)")
    config = load_config(files.config)
    # the solver's own checkpoint file (dolfdens.solvers.checkpoint) says when it was taken
    checkpoint_time = checkpoint.saved_time(files.checkpoint)
    # a step time chosen from the section ("auto") is kept, not chosen again (checkpoints written
    # before it was kept choose it again, from the same section and ranks: the same value)
    choice = comm.bcast(run_folder.read_checkpoint_state(out).get("step_time_choice") if comm.rank == 0 else None)
    choice = None if choice is None else step_time.StepTimeChoice(**choice)
    job = Run(config, out, comm, resume_time=checkpoint_time, label=label, step_time_choice=choice)
    job.load_checkpoint()
    return job.execute(stop_after_outputs)

