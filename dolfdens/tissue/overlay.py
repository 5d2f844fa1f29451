"""Pictures of a segmentation for the user to check it against the micrograph (matplotlib, headless)."""
from __future__ import annotations

import pathlib

import numpy as np

from dolfdens.tissue import image as im

#: Marker colour per drop reason in the overlay.
REASON_COLORS = {"small": "0.45", "border": "tab:orange", "mask": "tab:purple", "ray": "tab:red",
                 "no_lumen": "tab:brown", "rebuild": "black"}


def save_overlay(result, image: np.ndarray, path: str | pathlib.Path, dpi: int = 150) -> pathlib.Path:
    """Draw a :class:`~dolfdens.tissue.segment.SegmentationResult` over its micrograph and save it (PNG).

    Shows the tissue outlines (white), each tracheid's outer perimeter (cyan) and lumen perimeter
    (yellow) with its id, holes (magenta, dashed), and a marker with the reason at each dropped
    region (border, ray, mask, small, ...). Axes are image pixels of the input image.

    Parameters
    ----------
    result
        The segmentation.
    image
        The micrograph it was made from (array as read, RGB or grey).
    path
        Output PNG.
    """
    from dolfdens.plotting import pyplot

    plt = pyplot()

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    shape, px = result.image_shape, result.pixel_size_um
    image = np.asarray(image)
    height, width = shape
    fig, ax = plt.subplots(figsize=(8, 8 * height / width + 0.6))
    ax.imshow(image, cmap=None if image.ndim == 3 else "gray",
              extent=(-0.5, width - 0.5, height - 0.5, -0.5), interpolation="nearest")

    def draw(curve, **style):
        rc = im.tissue_to_pixel(np.vstack([curve, curve[:1]]), shape, px)
        ax.plot(rc[:, 1], rc[:, 0], **style)

    geometry = result.geometry
    for outline in geometry.outlines:
        draw(outline, color="white", lw=1.2)
    for hole in geometry.holes:
        draw(hole, color="magenta", lw=1.0, ls="--")
    for tracheid in geometry.tracheids:
        draw(tracheid.outer, color="cyan", lw=0.7)
        draw(tracheid.lumen, color="yellow", lw=0.7)
        r, c = im.tissue_to_pixel(tracheid.centroid, shape, px)
        ax.text(c, r, str(tracheid.id), color="black", fontsize=7, ha="center", va="center",
                bbox=dict(boxstyle="round,pad=0.15", fc="yellow", ec="none", alpha=0.8))
    for cell in result.dropped:
        r, c = im.tissue_to_pixel(np.array(cell.centroid), shape, px)
        color = REASON_COLORS.get(cell.reason, "black")
        if cell.reason == "small":
            ax.plot(c, r, "x", color=color, ms=3, mew=0.8)
        else:
            ax.text(c, r, cell.reason, color="white", fontsize=6, ha="center", va="center",
                    bbox=dict(boxstyle="round,pad=0.15", fc=color, ec="none", alpha=0.85))
    counts = ", ".join(f"{n} {why}" for why, n in result.dropped_counts.items() if n)
    ax.set_title(f"{result.kept} tracheids kept; dropped: {counts or 'none'}\n"
                 f"porosity {geometry.porosity:.3f}, mean wall thickness "
                 f"{geometry.wall_thicknesses.mean():.2f} µm (x = small region, not a tracheid)", fontsize=8)
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_xlabel("column (px) — tangential")
    ax.set_ylabel("row (px) — radial")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
