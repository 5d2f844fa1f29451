"""matplotlib without a screen: the one place that chooses its backend.

Every picture dolfdens draws (run plots, study figures, tissue and mesh drawings, the cell-wall
plot) goes to a file, on machines that often have no display (clusters, CI), so the non-interactive
Agg backend is selected before pyplot is first imported. Modules that draw call :func:`pyplot`
instead of importing ``matplotlib.pyplot`` themselves.
"""
from __future__ import annotations


def pyplot():
    """``matplotlib.pyplot`` on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
