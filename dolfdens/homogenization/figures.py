"""The figure of a homogenisation sweep (matplotlib through :func:`dolfdens.plotting.pyplot`)."""
from __future__ import annotations

import pathlib

import numpy as np

from dolfdens.homogenization.sweep import Sweep


def plot_sweep(sweep: Sweep, path: str | pathlib.Path, title: str | None = None) -> pathlib.Path:
    """One figure per tissue: C11, C22, C66, E_T, E_R, G_RT normalised by dry intact, vs ω, one line per red.

    Written to ``path`` (PNG) with matplotlib's Agg backend; the y axes of all panels and all
    tissues share the range 0–1.05 so that figures of different tissues compare at a glance.
    """
    from dolfdens.plotting import pyplot

    plt = pyplot()

    path = pathlib.Path(path)
    keys = ("C11", "C22", "C66", "E_T", "E_R", "G_RT")
    labels = {"C11": "C11 (T)", "C22": "C22 (R)", "C66": "C66 (RT shear)", "E_T": "E_T", "E_R": "E_R",
              "G_RT": "G_RT"}
    reference = sweep.reference.summary()
    fig, axes = plt.subplots(2, 3, figsize=(11, 6.5), sharex=True, sharey=True)
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(sweep.reds)))
    omega = 100 * np.asarray(sweep.moistures)
    for ax, key in zip(axes.ravel(), keys):
        values = sweep.normalised(key)
        for i, red in enumerate(sweep.reds):
            ax.plot(omega, values[i], "o-", color=colours[i], ms=3.5, lw=1.3, label=f"red = {red:g}")
        ax.set_title(f"{labels[key]}   (dry intact {reference[key]:.3g} GPa)", fontsize=9.5)
        ax.grid(alpha=0.3)
        ax.set_ylim(0.0, 1.05)
    for ax in axes[1]:
        ax.set_xlabel("moisture content ω (%)")
    for ax in axes[:, 0]:
        ax.set_ylabel("normalised by dry intact")
    axes[0, 0].legend(fontsize=8, loc="lower left")
    name = title or sweep.name
    fig.suptitle(f"{name}: effective plane-strain stiffness vs moisture and lignin factor "
                 f"(porosity {sweep.reference.porosity:.3f}; {sweep.reference.boundary} boundary, "
                 f"area {sweep.reference.area_basis.replace('_', ' ')})", fontsize=10.5)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
