"""The kernel loader: one process compiles, the others wait for its shared object; an abandoned
lock is taken over; a holder that fails leaves the waiters to compile themselves."""
from __future__ import annotations

import os
import sysconfig
import threading
import time

import numpy as np
import pytest

from dolfdens.native import loader


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DOLFDENS_CACHE_DIR", str(tmp_path))
    return tmp_path


def target_and_lock(name: str):
    import hashlib
    import sys

    source, header = loader.kernel_sources(name)
    key = hashlib.sha256("\n".join([source, header, *loader.COMPILE_ARGS, sys.version]).encode()).hexdigest()[:16]
    target = loader.cache_directory() / (f"_dolfdens_{name}_{key}" + sysconfig.get_config_var("EXT_SUFFIX"))
    return target, target.with_name(target.name + ".lock")


def test_a_loader_waits_for_the_process_holding_the_lock(fresh_cache, monkeypatch):
    """Another process holds the lock (a fresh lock file): the load waits instead of compiling.
    When the lock goes away without a kernel (its compile failed), the waiter compiles it itself."""
    target, lock = target_and_lock("central_difference")
    lock.write_text("")
    compiled = []
    real_compile = loader._compile
    monkeypatch.setattr(loader, "_compile", lambda *a: (compiled.append(time.monotonic()), real_compile(*a)))
    released = []

    def release_later():
        time.sleep(0.6)
        released.append(time.monotonic())
        lock.unlink()

    thread = threading.Thread(target=release_later)
    thread.start()
    start = time.monotonic()
    module = loader.load.__wrapped__("central_difference")
    thread.join()
    assert module.lib.velocity_update is not None and target.exists()
    assert compiled and compiled[0] >= released[0] > start  # it compiled only after the holder gave up
    assert not lock.exists()


def test_an_abandoned_lock_is_taken_over(fresh_cache):
    """A lock older than STALE_LOCK_S (a process killed while compiling) does not block the load."""
    target, lock = target_and_lock("central_difference")
    lock.write_text("")
    old = time.time() - 2 * loader.STALE_LOCK_S
    os.utime(lock, (old, old))
    start = time.monotonic()
    loader.load.__wrapped__("central_difference")
    assert target.exists() and not lock.exists()
    assert time.monotonic() - start < loader.STALE_LOCK_S / 10


def test_on_every_rank_gives_the_kernel_or_the_reason():
    """On one rank: the loader's result when it builds, (None, its reason) when it cannot."""
    from mpi4py import MPI

    assert loader.on_every_rank(lambda: "kernel", MPI.COMM_SELF) == ("kernel", "")

    def unavailable():
        raise loader.NativeKernelUnavailable("no C compiler (test)")

    assert loader.on_every_rank(unavailable, MPI.COMM_SELF) == (None, "no C compiler (test)")


@pytest.mark.mpi(min_size=2)
def test_the_first_rank_of_a_node_compiles_and_the_others_load(tmp_path_factory, monkeypatch):
    """Ranks of one node on an empty cache: the node's first rank compiles the kernel, the others start
    loading only once it has finished, and find it built — one compile on the node."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    directory = comm.bcast(str(tmp_path_factory.mktemp("cache")) if comm.rank == 0 else None)
    monkeypatch.setenv("DOLFDENS_CACHE_DIR", directory)
    compiled = []
    real_compile = loader._compile
    monkeypatch.setattr(loader, "_compile", lambda *a: (compiled.append(comm.rank), real_compile(*a)))
    span = {}

    def build():
        span["start"] = time.time()
        module = loader.load("central_difference")
        span["end"] = time.time()
        return module

    loader.load.cache_clear()  # forget the kernel this process loaded from the usual cache
    try:
        module, reason = loader.on_every_rank(build, comm)
    finally:
        loader.load.cache_clear()  # and the one from this temporary cache
    assert module is not None and reason == ""
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    compiles = node.allgather(len(compiled))
    spans = node.allgather((span["start"], span["end"]))
    node.Free()
    assert sum(compiles) == 1 and compiles[0] == 1
    assert all(start >= spans[0][1] for start, _ in spans[1:])


def test_checked_pointer_refuses_what_a_kernel_would_misread():
    """A kernel reads an argument's memory as a C array of one type and shape: a wrong dtype, a
    strided view or a wrong shape must be refused by name before the call, not read as garbage."""
    import cffi

    from dolfdens.native.loader import checked_pointer

    ffi = cffi.FFI()
    good = np.zeros((4, 2))
    pointer = checked_pointer(ffi, good, np.float64, (4, 2), "positions")
    assert int(ffi.cast("uintptr_t", pointer)) == good.ctypes.data
    assert ffi.typeof(checked_pointer(ffi, np.zeros(3, dtype=np.int64), np.int64, (3,), "loop")) == ffi.typeof("int64_t *")
    for bad, match in [(good.astype(np.float32), "positions: expected a contiguous float64 array of shape \\(4, 2\\), got float32"),
                       (np.zeros((4, 4))[:, ::2], "got a non-contiguous float64"),
                       (np.zeros((2, 4)), "got float64 \\(2, 4\\)"),
                       (np.zeros((4, 2), dtype=np.int64), "got int64")]:
        with pytest.raises(TypeError, match=match):
            checked_pointer(ffi, bad, np.float64, (4, 2), "positions")
