"""The kernel loader: one process compiles, the others wait for its shared object; an abandoned
lock is taken over; a holder that fails leaves the waiters to compile themselves."""
from __future__ import annotations

import os
import sysconfig
import threading
import time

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
