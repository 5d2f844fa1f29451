"""Pictures of a run (matplotlib, headless): stress–strain, porosity, energies, deformed snapshots.

All functions take plain arrays and write one PNG; they are called on rank 0 only.
"""
from __future__ import annotations

import pathlib

import matplotlib.tri as mtri
import numpy as np

from dolfdens.plotting import pyplot

plt = pyplot()

#: Each 6-node triangle (XDMF order v0 v1 v2 m01 m12 m20) drawn as four linear triangles.
_SUBDIVISION = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])


def linear_triangles(topology: np.ndarray) -> np.ndarray:
    """(4 n, 3) linear triangles of (n, 6) quadratic ones (XDMF node order)."""
    return topology[:, _SUBDIVISION].reshape(-1, 3)


def snapshot(path: str | pathlib.Path, positions: np.ndarray, topology: np.ndarray, values: np.ndarray,
             title: str, label: str = "horizontal displacement (µm)", limits: tuple[float, float] | None = None) -> None:
    """The deformed section coloured by a nodal field (µm, tissue axes: x = T, y = R)."""
    triangles = mtri.Triangulation(positions[:, 0], positions[:, 1], linear_triangles(topology))
    fig, ax = plt.subplots(figsize=(6, 6 * max(np.ptp(positions[:, 1]) / max(np.ptp(positions[:, 0]), 1e-9), 0.3)))
    if limits is None:
        bound = float(np.max(np.abs(values))) or 1.0
        limits = (-bound, bound)
    image = ax.tripcolor(triangles, values, shading="gouraud", cmap="coolwarm", vmin=limits[0], vmax=limits[1])
    ax.set_aspect("equal")
    ax.set_xlabel("T (µm)")
    ax.set_ylabel("R (µm)")
    ax.set_title(title)
    fig.colorbar(image, ax=ax, label=label, shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def stress_strain(path, strain, stress, title="mechanical densification") -> None:
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.plot(strain, stress, lw=1.5)
    ax.set_xlabel("radial strain ε_R")
    ax.set_ylabel("engineering stress σ_R (MPa)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def porosity(path, x, porosity_values, xlabel="radial strain ε_R", title="porosity") -> None:
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.plot(x, porosity_values, lw=1.5, color="tab:green")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("porosity (Σ lumen area / initial section area)")
    ax.set_title(title)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def energies(path, time, series: dict[str, np.ndarray]) -> None:
    """Energy histories (pJ per µm of depth) against time (s)."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for name, values in series.items():
        ax.plot(time, values, lw=1.3, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("energy (pJ per µm of depth)")
    ax.set_title("energies")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
