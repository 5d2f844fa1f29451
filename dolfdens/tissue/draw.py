"""Pictures of a tissue geometry for people to look at (matplotlib, headless)."""
from __future__ import annotations

import pathlib

import numpy as np

from dolfdens.tissue.geometry import TissueGeometry

WALL_COLOR = "#8c4a2f"
CML_COLOR = "#d9b38c"


def draw_tissue(geometry: TissueGeometry, path: str | pathlib.Path, ids: bool = True, dpi: int = 150,
                title: str | None = None) -> pathlib.Path:
    """Save a picture of ``geometry``: CML (light), walls (dark) and lumens (white), with tracheid ids.

    Axes are tissue axes in µm (x = T, y = R). Returns the path of the PNG.
    """
    from dolfdens.plotting import label_section_axes, pyplot, save_figure

    plt = pyplot()

    box = geometry.bounding_box
    size = box[1] - box[0]
    scale = 8.0 / max(size.max(), 1e-9)
    fig, ax = plt.subplots(figsize=(max(size[0] * scale, 3.0) + 1.0, max(size[1] * scale, 3.0) + 0.8))
    for outline in geometry.outlines:
        ax.fill(*outline.T, color=CML_COLOR, lw=0)
    for hole in geometry.holes:
        ax.fill(*hole.T, color="white", lw=0)
    font = float(np.clip(200.0 / np.sqrt(max(len(geometry.tracheids), 1)), 4, 10))
    for t in geometry.tracheids:
        ax.fill(*t.outer.T, color=WALL_COLOR, lw=0)
        ax.fill(*t.lumen.T, color="white", lw=0)
        if ids:
            ax.text(*t.centroid, str(t.id), ha="center", va="center", fontsize=font, color="0.25")
    ax.set_xlim(box[0, 0] - 0.02 * size[0], box[1, 0] + 0.02 * size[0])
    ax.set_ylim(box[0, 1] - 0.02 * size[1], box[1, 1] + 0.02 * size[1])
    label_section_axes(ax, title)
    return save_figure(fig, path, dpi)
