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


def label_section_axes(ax, title: str | None = None) -> None:
    """Equal aspect and the tissue axes' labels (x = T, y = R, µm) on a picture of a section."""
    ax.set_aspect("equal")
    ax.set_xlabel("x = T (µm)")
    ax.set_ylabel("y = R (µm)")
    if title:
        ax.set_title(title, fontsize=9)


def save_figure(fig, path, dpi: int = 150):
    """Lay ``fig`` out, write it to ``path`` (its folder made if needed), close it; returns the path."""
    import pathlib

    fig.tight_layout()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
