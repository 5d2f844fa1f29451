"""Rank-aware logging and a progress display that behaves under ``mpirun``.

Only rank 0 prints, unless ``DOLFDENS_ALL_RANKS=1`` is set (then every rank prints, each line
prefixed with its rank). The level comes from ``DOLFDENS_LOG`` (default ``INFO``).
"""
from __future__ import annotations

import logging
import os
import sys
import time

from mpi4py import MPI

_CONFIGURED = False


def _world_rank() -> int:
    return MPI.COMM_WORLD.rank


class _RankFilter(logging.Filter):
    def __init__(self, all_ranks: bool):
        super().__init__()
        self.all_ranks = all_ranks
        self.rank = _world_rank()

    def filter(self, record: logging.LogRecord) -> bool:
        record.rank = self.rank
        return self.all_ranks or self.rank == 0


class _StdoutHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stdout`` is when a message is emitted, not when logging was set up
    (a redirected or captured stdout, as in pytest or a notebook, would otherwise miss the lines)."""

    def __init__(self):
        super().__init__(sys.stdout)

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stdout
        super().emit(record)


def configure(level: str | int | None = None, all_ranks: bool | None = None, stream=None) -> None:
    """Set up the ``dolfdens`` logger once: rank 0 only by default, one line per message."""
    global _CONFIGURED
    logger = logging.getLogger("dolfdens")
    if all_ranks is None:
        all_ranks = os.environ.get("DOLFDENS_ALL_RANKS", "0") not in ("", "0")
    level = level or os.environ.get("DOLFDENS_LOG", "INFO")
    for handler in list(logger.handlers):
        logger.removeHandler(handler)
    handler = logging.StreamHandler(stream) if stream is not None else _StdoutHandler()
    fmt = "[rank %(rank)d] %(message)s" if all_ranks else "%(message)s"
    handler.setFormatter(logging.Formatter(fmt))
    handler.addFilter(_RankFilter(all_ranks))
    logger.addHandler(handler)
    logger.setLevel(level if isinstance(level, int) else str(level).upper())
    logger.propagate = False
    _CONFIGURED = True


def get_logger(name: str = "dolfdens") -> logging.Logger:
    """The project's logger (child of ``dolfdens``), configured on first use."""
    if not _CONFIGURED:
        configure()
    if name != "dolfdens" and not name.startswith("dolfdens."):
        name = f"dolfdens.{name}"
    return logging.getLogger(name)


def format_seconds(seconds: float) -> str:
    """``3725`` → ``'1h02m05s'``; short and fixed-width enough for a status line."""
    if seconds != seconds or seconds == float("inf"):
        return "?"
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}h{minutes:02d}m{secs:02d}s"
    if minutes:
        return f"{minutes}m{secs:02d}s"
    return f"{secs}s"


class Progress:
    """One status line per interval on rank 0: ``label  42.0 %  step 420/1000  2m10s left  <extra>``.

    Under ``mpirun`` (or with output to a file) a progress bar that redraws itself turns into a
    torrent; this prints a complete line at most every ``interval_s`` seconds, plus the first and
    the last. Every rank may call :meth:`update`; only rank 0 writes.

    Parameters
    ----------
    total
        Number of units of work (steps, runs, ...).
    label
        Short name shown at the start of each line.
    interval_s
        Minimum wall time between two lines, seconds.
    comm
        Communicator whose rank 0 prints (default ``MPI.COMM_WORLD``).
    done_before
        Units already complete when this segment of work starts (a resumed run): they count
        towards the percentage but not towards the rate the time left is estimated from.
    """

    def __init__(self, total: int, label: str = "progress", interval_s: float = 10.0,
                 comm: MPI.Comm | None = None, stream=None, done_before: int = 0):
        self.total = max(int(total), 1)
        if not 0 <= int(done_before) <= self.total:
            raise ValueError(f"done_before = {done_before} must lie in [0, total = {self.total}]")
        self.done_before = int(done_before)
        self.label = label
        self.interval_s = float(interval_s)
        self.rank = (comm or MPI.COMM_WORLD).rank
        self.stream = stream or sys.stdout
        self.start = time.perf_counter()
        self.last_print = -float("inf")
        self.lines_printed = 0

    def eta(self, done: int) -> float:
        """Estimated seconds left, from the average rate of this segment (units past ``done_before``)."""
        elapsed = time.perf_counter() - self.start
        done_here = done - self.done_before
        if done_here <= 0:
            return float("nan")
        return elapsed * (self.total - done) / done_here

    def update(self, done: int, extra: str = "", force: bool = False) -> bool:
        """Report that ``done`` units are complete; prints when the interval has passed.

        Returns True when a line was printed (on rank 0).
        """
        now = time.perf_counter()
        due = force or done >= self.total or self.lines_printed == 0 or now - self.last_print >= self.interval_s
        if not due or self.rank != 0:
            return False
        fraction = min(done / self.total, 1.0)
        line = (f"{self.label} {100 * fraction:5.1f} %  {done}/{self.total}  "
                f"{format_seconds(now - self.start)} elapsed, {format_seconds(self.eta(done))} left")
        if extra:
            line += f"  {extra}"
        print(line, file=self.stream, flush=True)
        self.last_print = now
        self.lines_printed += 1
        return True
