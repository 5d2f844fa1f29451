"""Timed loops of explicit steps: the median of repeats, each the wall time of the slowest rank."""
from __future__ import annotations

import statistics
import time

from mpi4py import MPI


def timed_steps(solver, steps: int, repeat: int = 1) -> float:
    """Median wall time (s) of ``repeat`` runs of ``steps`` steps, after a warm-up (the slowest rank's)."""
    solver.run(n_steps=5)  # warm-up (JIT, caches)
    samples = []
    for _ in range(repeat):
        solver.comm.barrier()
        start = time.perf_counter()
        solver.run(n_steps=steps)
        solver.comm.barrier()
        samples.append(solver.comm.allreduce(time.perf_counter() - start, op=MPI.MAX))
    return statistics.median(samples)


def timed_frozen_steps(solver, steps: int, contacts, search_every: int) -> float:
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
                contact.request_search()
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
