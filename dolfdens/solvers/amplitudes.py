"""Time amplitudes for prescribed motions (docs/theory.md §4: loading follows smooth ramps, no shock).

Each is a plain function of time (s) returning a factor; ``smooth_step`` is ABAQUS's SMOOTH STEP.
"""
from __future__ import annotations

import numpy as np


def smooth_step(t, t_start: float = 0.0, t_end: float = 1.0):
    """ABAQUS smooth step: 0 before ``t_start``, 1 after ``t_end``, ξ³(10 − 15ξ + 6ξ²) between.

    Its first and second derivatives vanish at both ends, so velocity and acceleration start and
    stop at zero. Times in s; works on scalars and arrays.
    """
    if not t_end > t_start:
        raise ValueError(f"smooth_step needs t_end > t_start, got {t_start} and {t_end}")
    if isinstance(t, (int, float)):  # the per-step scalar call: plain arithmetic, no array overhead
        xi = min(max((t - t_start) / (t_end - t_start), 0.0), 1.0)
        return xi ** 3 * (10.0 - 15.0 * xi + 6.0 * xi ** 2)
    xi = np.clip((np.asarray(t, dtype=float) - t_start) / (t_end - t_start), 0.0, 1.0)
    value = xi ** 3 * (10.0 - 15.0 * xi + 6.0 * xi ** 2)
    return float(value) if np.ndim(value) == 0 else value


def smooth_step_rate(t, t_start: float = 0.0, t_end: float = 1.0):
    """Time derivative of :func:`smooth_step` (1/s)."""
    xi = np.clip((np.asarray(t, dtype=float) - t_start) / (t_end - t_start), 0.0, 1.0)
    value = 30.0 * xi ** 2 * (1.0 - xi) ** 2 / (t_end - t_start)
    return float(value) if np.ndim(value) == 0 else value


def ramp(t, t_start: float = 0.0, t_end: float = 1.0):
    """Linear ramp from 0 at ``t_start`` to 1 at ``t_end`` (s); constant outside."""
    xi = np.clip((np.asarray(t, dtype=float) - t_start) / (t_end - t_start), 0.0, 1.0)
    return float(xi) if np.ndim(xi) == 0 else xi
