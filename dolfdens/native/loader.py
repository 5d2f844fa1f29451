"""Compiling and loading the C kernels (cffi, as FFCx compiles its kernels).

Each kernel is a pair of package files, ``NAME.c`` and ``NAME.h``: the header holds the
declarations, which the C source includes and cffi parses for the binding, so they are written
once. A kernel is compiled on first use into ``$DOLFDENS_CACHE_DIR`` (default
``~/.cache/dolfdens``) under a name keyed by both files, the compiler flags and the Python
version, and loaded from there afterwards. Flags are portable: ``-O3`` without ``-march=native``
(a cache in a shared home may serve different machines; the sources ask for their AVX2 variants
themselves, chosen at run time) and without ``-ffast-math`` (NaN must stay NaN for the health
checks, and sums keep their order).

One process compiles, the others wait: whoever first creates ``TARGET.lock`` in the cache (an
exclusive create, atomic on local and network file systems alike) builds the kernel, the others
poll until the shared object is there, so the ranks of a node — of every node that shares a
cache — compile once instead of once each. A lock older than :data:`STALE_LOCK_S` (a process
killed while compiling) is taken over; if the holder's compile fails, the waiters try themselves
and report their own error.

Under MPI, :func:`on_every_rank` goes further: the first rank of each node (each shared-memory
communicator) builds the kernel while the node's other ranks wait at a barrier, then they load it
from the cache — one compile per node even where a cache is node-local or cannot hold a lock —, and
whether to take a kernel at all is decided for all ranks together: a kernel that one rank cannot
build (a compiler missing on one node) is taken by none, so no two ranks take different paths into
the collectives of a step.

Anything that keeps a kernel from loading — no compiler, no cffi, a source missing from an
installation — raises :class:`NativeKernelUnavailable`, on which callers fall back to their
numpy or dolfinx path.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.resources
import importlib.util
import os
import pathlib
import sys
import sysconfig
import tempfile
import time
from typing import Callable, TypeVar

import numpy as np

from dolfdens.errors import InputError
from dolfdens.log import get_logger

T = TypeVar("T")

COMPILE_ARGS = ("-O3", "-std=c99")
#: Seconds after which another process's compile lock counts as abandoned.
STALE_LOCK_S = 300.0
#: Seconds between two looks for a kernel another process is compiling.
POLL_S = 0.1


class NativeKernelUnavailable(RuntimeError):
    """A C kernel could not be compiled or loaded (no C compiler, no cffi, a missing source)."""


def cache_directory() -> pathlib.Path:
    """Where compiled kernels are kept: ``$DOLFDENS_CACHE_DIR`` or ``~/.cache/dolfdens``."""
    root = os.environ.get("DOLFDENS_CACHE_DIR")
    return pathlib.Path(root) if root else pathlib.Path.home() / ".cache" / "dolfdens"


def double_pointers(ffi, *arrays):
    """``double *`` for each flat float64 array of one size (None → NULL), for a kernel's arguments.

    A kernel reads and writes the arrays' memory directly: a wrong type, a strided view or a short
    array would be silent garbage, so each is checked first.
    """
    size = next(a.size for a in arrays if a is not None)
    for array in arrays:
        if array is not None and (array.dtype != np.float64 or not array.flags.c_contiguous or array.size != size):
            raise TypeError("the arrays must be contiguous float64 arrays of one size")
    return [ffi.NULL if a is None else ffi.cast("double *", a.ctypes.data) for a in arrays]


_C_TYPES = {np.dtype(np.float64): "double *", np.dtype(np.int64): "int64_t *"}


def checked_pointer(ffi, array: np.ndarray, dtype, shape: tuple, name: str):
    """A ``double *`` or ``int64_t *`` to ``array`` after checking it is C-contiguous, of ``dtype``
    and of exactly ``shape``; a kernel would read a wrong array's memory as silent garbage.

    Raises
    ------
    TypeError
        Naming the argument, the array expected and the array given.
    """
    dtype = np.dtype(dtype)
    if array.dtype != dtype or not array.flags.c_contiguous or array.shape != tuple(shape):
        raise TypeError(f"{name}: expected a contiguous {dtype.name} array of shape {tuple(shape)}, "
                        f"got {'a non-contiguous ' if not array.flags.c_contiguous else ''}{array.dtype} {array.shape}")
    return ffi.cast(_C_TYPES[dtype], array.ctypes.data)


def kernel_sources(name: str) -> tuple[str, str]:
    """The C source and the header of kernel ``name`` (package data of :mod:`dolfdens.native`)."""
    package = importlib.resources.files("dolfdens.native")
    return (package / f"{name}.c").read_text(), (package / f"{name}.h").read_text()


@functools.lru_cache(maxsize=None)
def load(name: str):
    """The compiled module (``.lib``, ``.ffi``) of kernel ``name``; compiled on first use, then cached.

    Of several processes that need it at once one compiles (the holder of the cache's lock file)
    and the others wait for the shared object; each build happens in a scratch directory of its
    own and moves into place atomically.
    """
    try:
        import cffi

        source, header = kernel_sources(name)
    except (ImportError, OSError) as error:  # no cffi, or an installation without the C files
        raise NativeKernelUnavailable(f"kernel {name!r} cannot be built: {error}") from error
    key = hashlib.sha256("\n".join([source, header, *COMPILE_ARGS, sys.version]).encode()).hexdigest()[:16]
    module_name = f"_dolfdens_{name}_{key}"
    directory = cache_directory()
    target = directory / (module_name + sysconfig.get_config_var("EXT_SUFFIX"))
    if not target.exists():
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise NativeKernelUnavailable(f"cannot create the kernel cache {directory}: {error}") from error
        lock = target.with_name(target.name + ".lock")
        held = _take_lock(lock)
        if not held:
            _wait_while_locked(lock, target)
            held = not target.exists() and _take_lock(lock)  # the holder failed: compile ourselves
        try:
            if not target.exists():
                # even without the lock (a waiter that lost the race again) the build is safe: it
                # happens in a scratch directory of its own and lands atomically
                _compile(name, module_name, source, header, directory, target)
        finally:
            if held:
                _release_lock(lock)
    spec = importlib.util.spec_from_file_location(module_name, target)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def on_every_rank(build: Callable[[], T], comm) -> tuple[T | None, str]:
    """``build()`` (a kernel's loader) on every rank of ``comm``, the first rank of each node first.

    Returns its result on every rank if it succeeded on all, else ``(None, reason)`` on every rank,
    with the reason this rank's :class:`NativeKernelUnavailable` gave (empty where only another
    rank failed). Collective over ``comm``.
    """
    from mpi4py import MPI

    def attempt() -> tuple[T | None, str]:
        try:
            return build(), ""
        except NativeKernelUnavailable as error:
            return None, str(error)

    node = comm.Split_type(MPI.COMM_TYPE_SHARED) if comm.size > 1 else None
    try:
        if node is None or node.rank == 0:
            result, reason = attempt()
        if node is not None:
            node.Barrier()  # the node's first rank has compiled into the cache (or failed)
            if node.rank != 0:
                result, reason = attempt()
    finally:
        if node is not None:
            node.Free()
    if comm.allreduce(result is not None, op=MPI.LAND):
        return result, ""
    return None, reason


def _compile(name: str, module_name: str, source: str, header: str, directory: pathlib.Path,
             target: pathlib.Path) -> None:
    import cffi

    try:
        with tempfile.TemporaryDirectory(dir=directory) as scratch:
            # the header sits beside the source in the scratch directory, for its #include
            pathlib.Path(scratch, f"{name}.h").write_text(header)
            ffi = cffi.FFI()
            ffi.cdef(header)
            ffi.set_source(module_name, source, extra_compile_args=list(COMPILE_ARGS), libraries=["m"],
                           include_dirs=[scratch])
            built = pathlib.Path(ffi.compile(tmpdir=scratch))
            os.replace(built, target)  # atomic: a reader sees no object or the whole one
    except Exception as error:  # compiler missing or failing: say so, the caller may fall back
        raise NativeKernelUnavailable(f"compiling {name}.c failed: {error}") from error


def _take_lock(lock: pathlib.Path) -> bool:
    """Create ``lock`` exclusively (True), or find another process's (False); an abandoned one is taken over."""
    for _ in range(2):
        try:
            os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            return True
        except FileExistsError:
            try:
                age = time.time() - lock.stat().st_mtime
            except FileNotFoundError:
                continue  # released just now: try again
            if age < STALE_LOCK_S:
                return False
            lock.unlink(missing_ok=True)  # abandoned
        except OSError:
            return True  # a cache that cannot hold a lock: compile without one, as before
    return False


def _wait_while_locked(lock: pathlib.Path, target: pathlib.Path) -> None:
    """Wait until ``target`` exists, or ``lock`` is released or abandoned."""
    while not target.exists() and lock.exists():
        try:
            if time.time() - lock.stat().st_mtime >= STALE_LOCK_S:
                return
        except FileNotFoundError:
            return
        time.sleep(POLL_S)


def _release_lock(lock: pathlib.Path) -> None:
    lock.unlink(missing_ok=True)


def choose_compiled(load_kernel: Callable[[], T], kernel: str, comm, what: str) -> T | None:
    """The compiled kernel ``load_kernel()`` for ``kernel`` = ``"auto"`` or ``"native"``, None for
    ``"numpy"`` (the reference path) — the same choice on every rank of ``comm`` (collective), so
    that a rank without a compiler cannot leave the others on another path.

    ``"auto"`` falls back to numpy with a warning when a rank cannot build the kernel; ``"native"``
    raises :class:`NativeKernelUnavailable`. ``what`` names the kernel in both messages (e.g.
    ``"self-contact"``).

    Raises
    ------
    dolfdens.errors.InputError
        For a ``kernel`` other than the three.
    """
    if kernel not in ("auto", "native", "numpy"):
        raise InputError(f"{what} kernel {kernel!r}: choose 'auto', 'native' or 'numpy'")
    if kernel == "numpy":
        return None
    compiled, reason = on_every_rank(load_kernel, comm)
    if compiled is None:
        reason = reason or "another rank failed to build it"
        if kernel == "native":
            raise NativeKernelUnavailable(f"the compiled {what} kernel is not available on every rank: {reason}")
        get_logger("native").warning(f"the {what} kernel runs in numpy: {reason}")
    return compiled
