"""The cell-wall figure: the wall's stiffness against moisture for several lignin factors.

The figure to look at before trusting the numbers of ``dolfdens cellwall``: the S2 constants, the
CML and the plane-strain stiffness of a thin and a thick wall, ω from 0 to 30 %, one colour per
``red`` (drawn with :func:`dolfdens.plotting.pyplot`).
"""
from __future__ import annotations

import pathlib

import numpy as np

from dolfdens.micromechanics.cellwall import cml_engineering_constants, layer_engineering_constants
from dolfdens.micromechanics.parameters import CellWallParameters
from dolfdens.micromechanics.table import plane_strain_stiffness_table
from dolfdens.units import MOISTURE_MAX, mpa_to_gpa

#: ``red`` values drawn by :func:`plot_cellwall`.
PLOT_REDS = (1.0, 0.8, 0.6, 0.4, 0.2)
#: Wall thicknesses (µm) whose plane-strain stiffness :func:`plot_cellwall` draws.
PLOT_WALLS_UM = (2.0, 5.0)


def plot_cellwall(path: str | pathlib.Path, params: CellWallParameters, reds=PLOT_REDS, walls_um=PLOT_WALLS_UM,
                  n_moisture: int = 31) -> pathlib.Path:
    """Draw S2 constants, the CML and the plane-strain stiffness of ``walls_um`` against ω (0–30 %).

    Written to ``path`` (PNG, parent folders made); returns the path.
    """
    from dolfdens.plotting import pyplot

    plt = pyplot()
    path = pathlib.Path(path)
    omega = np.linspace(0.0, MOISTURE_MAX, n_moisture)
    s2_keys = ("E_par", "E_perp", "G_par", "G_perp", "nu_par", "nu_perp")
    fig, axes = plt.subplots(3, 4, figsize=(15, 10), sharex=True)
    colours = plt.cm.viridis(np.linspace(0.0, 0.85, len(reds)))
    for red, colour in zip(reds, colours):
        s2 = [layer_engineering_constants("S2", w, red, params) for w in omega]
        cml = [cml_engineering_constants(w, red, params) for w in omega]
        for ax, key in zip(axes.flat[:6], s2_keys):
            values = np.array([c[key] for c in s2])
            ax.plot(100 * omega, mpa_to_gpa(values) if key[0] in "EG" else values, color=colour,
                    label=f"red = {red:g}")
        axes[1, 2].plot(100 * omega, mpa_to_gpa(np.array([c["E"] for c in cml])), color=colour)
        axes[1, 3].plot(100 * omega, [c["nu"] for c in cml], color=colour)
        for wall, style in zip(walls_um, ("-", "--", ":", "-.")):
            C = np.array([plane_strain_stiffness_table([wall], w, red, params)[0] for w in omega])
            for ax, (i, j) in zip(axes[2], ((0, 0), (1, 1), (0, 1), (2, 2))):
                ax.plot(100 * omega, mpa_to_gpa(C[:, i, j]), style, color=colour)
    titles = ["S2  E_∥", "S2  E_⊥", "S2  G_∥", "S2  G_⊥", "S2  ν_∥", "S2  ν_⊥", "CML  E", "CML  ν",
              "plane strain  C11 (tangent)", "plane strain  C22 (normal)", "plane strain  C12",
              "plane strain  C66 (shear)"]
    for ax, title in zip(axes.flat, titles):
        ax.set_title(title)
        ax.grid(alpha=0.3)
        is_ratio = "ν" in title
        ax.set_ylabel("–" if is_ratio else "GPa")
        ax.ticklabel_format(axis="y", useOffset=False)
        if is_ratio:
            # Poisson ratios barely move: show at least ±0.01 so a constant does not look like noise
            lo, hi = ax.get_ylim()
            middle = 0.5 * (lo + hi)
            ax.set_ylim(min(lo, middle - 0.01), max(hi, middle + 0.01))
        else:
            ax.set_ylim(bottom=0.0)
    for ax in axes[2]:
        ax.set_xlabel("moisture content ω (%)")
    axes[0, 0].legend(fontsize=8)
    for wall, style in zip(walls_um, ("-", "--", ":", "-.")):
        axes[2, 0].plot([], [], style, color="k", label=f"wall {wall:g} µm")
    axes[2, 0].legend(fontsize=8)
    fig.suptitle(f"Cell-wall micromechanics (docs/theory.md §2), moisture model '{params.moisture_model}'")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
