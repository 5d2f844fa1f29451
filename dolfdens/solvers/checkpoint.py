"""Checkpoints of the explicit stepper: restart continues bit-for-bit on the same rank count.

A checkpoint is a folder with one HDF5 file per rank (``rank{r}.h5``: that rank's owned and ghost
entries of u and v_{n-½}, its partial energy sums and its hooks' arrays, all float64 written
exactly) and ``state.json`` from rank 0 (step, time, increment, number of ranks). Restarting on a
different number of ranks is refused, because the mesh partition — and so the meaning of the local
arrays — differs.
"""
from __future__ import annotations

import json
import pathlib

import h5py
import numpy as np
from mpi4py import MPI

from dolfdens.errors import InputError

FORMAT = "dolfdens-explicit-checkpoint"
VERSION = 1

#: The arrays of a rank's state (float64, written exactly).
ARRAYS = ("u", "v", "accumulators", "density", "omega2_reference", "watched", "positions", "increment",
          "tangent_eigenvalue", "tangent_state", "omega2_previous", "collapse_reference", "retries")


def _write_tree(group: h5py.Group, data: dict) -> None:
    for key, value in data.items():
        if isinstance(value, dict):
            _write_tree(group.create_group(key), value)
        else:
            group.create_dataset(key, data=np.asarray(value))


def _read_tree(group: h5py.Group) -> dict:
    out = {}
    for key, item in group.items():
        if isinstance(item, h5py.Group):
            out[key] = _read_tree(item)
        else:
            value = item[()]
            out[key] = value.item() if np.ndim(value) == 0 and not isinstance(value, bytes) else value
    return out


def write(directory: str | pathlib.Path, comm: MPI.Comm, state: dict) -> pathlib.Path:
    """Write ``state`` (the solver's :meth:`state` on every rank) to ``directory``; collective."""
    directory = pathlib.Path(directory)
    if comm.rank == 0:
        directory.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    path = directory / f"rank{comm.rank}.h5"
    with h5py.File(path, "w") as h5:
        h5.attrs["format"] = FORMAT
        h5.attrs["version"] = VERSION
        for key in ARRAYS:
            if key in state:
                h5.create_dataset(key, data=np.asarray(state[key], dtype=np.float64))
        hooks = h5.create_group("hooks")
        for k, hook_state in enumerate(state["hooks"]):
            _write_tree(hooks.create_group(str(k)), hook_state)
    comm.barrier()
    if comm.rank == 0:
        meta = {"format": FORMAT, "version": VERSION, "ranks": comm.size, "step": int(state["step"]),
                "time": float(state["time"]).hex(), "dt": float(state["dt"]).hex(),
                "dt_previous": float(state.get("dt_previous", state["dt"])).hex(),
                "next_refresh": int(state.get("next_refresh", 0)), "law": state.get("law"),
                "time_s": float(state["time"]), "dt_s": float(state["dt"])}
        (directory / "state.json").write_text(json.dumps(meta, indent=1))
    comm.barrier()
    return directory


def saved_time(directory: str | pathlib.Path) -> float:
    """The time (s) of the state a checkpoint holds, from its ``state.json`` (no rank files read)."""
    meta_path = pathlib.Path(directory) / "state.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"no checkpoint in {str(directory)!r} (state.json missing)")
    return float.fromhex(json.loads(meta_path.read_text())["time"])


def read(directory: str | pathlib.Path, comm: MPI.Comm, n_hooks: int) -> dict:
    """Read a checkpoint written by :func:`write` on the same number of ranks; collective."""
    directory = pathlib.Path(directory)
    meta_path = directory / "state.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"no checkpoint in {str(directory)!r} (state.json missing)")
    meta = json.loads(meta_path.read_text())
    if meta.get("format") != FORMAT:
        raise InputError(f"{meta_path}: not a dolfdens explicit checkpoint")
    if meta["ranks"] != comm.size:
        raise InputError(f"checkpoint {str(directory)!r} was written on {meta['ranks']} MPI ranks; "
                         f"restart it on {meta['ranks']} ranks, not {comm.size}")
    with h5py.File(directory / f"rank{comm.rank}.h5", "r") as h5:
        state = {key: h5[key][()] for key in ARRAYS if key in h5}
        hooks = [_read_tree(h5["hooks"][str(k)]) if str(k) in h5["hooks"] else {} for k in range(n_hooks)]
    state.update(step=meta["step"], time=float.fromhex(meta["time"]), dt=float.fromhex(meta["dt"]),
                 dt_previous=float.fromhex(meta.get("dt_previous", meta["dt"])),
                 next_refresh=int(meta.get("next_refresh", 0)), law=meta.get("law"), hooks=hooks)
    return state
