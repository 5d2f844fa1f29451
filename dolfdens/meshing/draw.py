"""A picture of a tissue mesh coloured by tag (matplotlib, headless)."""
from __future__ import annotations

import pathlib

import numpy as np

from dolfdens import _compat
from dolfdens.meshing import tags as tagging


def draw_mesh(mesh, cell_tags, path: str | pathlib.Path, dpi: int = 150, title: str | None = None) -> pathlib.Path:
    """Save the local cells of ``mesh`` (straight-sided corner triangles) coloured by tag: the CML
    grey, each tracheid wall its own colour, element edges thin. Axes in µm. Returns the path."""
    import matplotlib
    import matplotlib.tri as mtri

    from dolfdens.plotting import label_section_axes, pyplot, save_figure

    plt = pyplot()

    x = mesh.geometry.x[:, :2]
    corners = _compat.geometry_dofmap(mesh)[:, :3]
    values = np.zeros(len(corners), dtype=np.int64)
    values[np.asarray(cell_tags.indices)] = np.asarray(cell_tags.values)
    ids = tagging.tracheid_id(values)
    # a colour per tracheid that differs between neighbours (ids are numbered row by row)
    shade = np.where(ids > 0, 0.15 + 0.7 * ((ids * 0.618034) % 1.0), np.nan)
    triangulation = mtri.Triangulation(x[:, 0], x[:, 1], corners)
    size = x.max(axis=0) - x.min(axis=0)
    scale = 8.0 / max(size.max(), 1e-9)
    fig, ax = plt.subplots(figsize=(max(size[0] * scale, 3.0) + 1.0, max(size[1] * scale, 3.0) + 0.8))
    cmap = matplotlib.colormaps["tab20b"] if hasattr(matplotlib, "colormaps") else plt.get_cmap("tab20b")
    cmap = cmap.copy() if hasattr(cmap, "copy") else cmap
    cmap.set_bad("0.6")
    ax.tripcolor(triangulation, facecolors=np.ma.masked_invalid(shade), cmap=cmap, vmin=0, vmax=1,
                 edgecolors="0.15", linewidth=0.05)
    label_section_axes(ax, title)
    return save_figure(fig, path, dpi)
