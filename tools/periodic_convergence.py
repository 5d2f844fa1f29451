"""Section-size convergence of the periodic estimate of grown earlywood, beside Hill's bounds.

Grows periodic EW tiles of 4 × 4, 8 × 8 and 12 × 12 cells (two seeds each), meshes them at the
study meshes' element sizes (2.5 µm in the walls, 2.2 µm in the CML; 2.0 / 1.75 µm where a curved
element would stay folded) and homogenises each at
ω = 12 %, red = 1 under periodic, affine and minimal-kinematic conditions (linear law, stress over
the tile W·H). Writes docs/images/periodic_convergence.png and its table (.csv beside it).
Run with the project's venv on one rank: ``.venv/bin/python tools/periodic_convergence.py``.
"""
from __future__ import annotations

import csv
import pathlib
import tempfile
import time

import numpy as np
from mpi4py import MPI

from dolfdens.errors import InputError
from dolfdens.homogenization.results import engineering_constants
from dolfdens.homogenization.tissue import homogenize_tissue
from dolfdens.meshing.gmsh_tissue import mesh_tissue
from dolfdens.meshing.load import load_tissue_mesh
from dolfdens.plotting import pyplot, save_figure
from dolfdens.tissue.grow import grow_tissue

OUT = pathlib.Path(__file__).resolve().parents[1] / "docs" / "images" / "periodic_convergence.png"
SIZES = (4, 8, 12)
SEEDS = (1, 2)
BOUNDARIES = ("periodic", "affine", "minimal")


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for n in SIZES:
            for seed in SEEDS:
                start = time.perf_counter()
                geometry = grow_tissue("EW", (n, n), seed, periodic=True)
                stem = pathlib.Path(folder) / f"ew_{n}_{seed}"
                for size, cml_size in ((2.5, 2.2), (2.0, 1.75)):  # finer where a curved element stays folded
                    try:
                        report = mesh_tissue(geometry, size, cml_size, out=stem, comm=MPI.COMM_SELF)
                        break
                    except InputError as error:
                        print(f"{n}x{n} seed {seed}: {error}; meshing finer", flush=True)
                else:
                    raise SystemExit(f"{n}x{n} seed {seed}: no valid mesh")
                tissue = load_tissue_mesh(stem, MPI.COMM_SELF)
                for boundary in BOUNDARIES:
                    result = homogenize_tissue(tissue, 0.12, 1.0, boundary=boundary, area_basis="section")
                    C = 0.5 * (result.stiffness + result.stiffness.T) / 1e3
                    constants = engineering_constants(C)
                    rows.append(dict(cells=f"{n}x{n}", seed=seed, boundary=boundary, elements=report.elements,
                                     size_um=report.size_um,
                                     porosity=round(report.porosity, 4), C11_GPa=round(C[0, 0], 4),
                                     C22_GPa=round(C[1, 1], 4), C12_GPa=round(C[0, 1], 4),
                                     C66_GPa=round(C[2, 2], 4), E_T_GPa=round(constants["E_T"], 4),
                                     E_R_GPa=round(constants["E_R"], 4)))
                print(f"{n}x{n} seed {seed}: {report.elements} elements, {time.perf_counter() - start:.0f} s", flush=True)
    with open(OUT.with_suffix(".csv"), "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    styles = {"periodic": dict(color="k", marker="o"), "affine": dict(color="tab:red", marker="^", ls="--"),
              "minimal": dict(color="tab:blue", marker="v", ls="--")}
    for ax, key, title in zip(axes, ("C11_GPa", "C22_GPa", "C66_GPa"), ("C11 (T)", "C22 (R)", "C66 (shear)")):
        for boundary in BOUNDARIES:
            means = [np.mean([r[key] for r in rows if r["boundary"] == boundary and r["cells"] == f"{n}x{n}"])
                     for n in SIZES]
            ax.plot(SIZES, means, label=boundary, **styles[boundary])
            for n in SIZES:
                values = [r[key] for r in rows if r["boundary"] == boundary and r["cells"] == f"{n}x{n}"]
                ax.plot([n] * len(values), values, ".", color=styles[boundary]["color"], alpha=0.5)
        ax.set_xlabel("tile size (cells per side)")
        ax.set_ylabel(f"{title} (GPa)")
        ax.set_xticks(SIZES)
        ax.grid(alpha=0.3)
        ax.set_title(title, fontsize=10)
    axes[0].legend(fontsize=8)
    fig.suptitle("grown earlywood, periodic tiles, ω = 12 %, red = 1: periodic estimate and Hill's bounds "
                 "(mean of two seeds, dots each seed)", fontsize=9)
    save_figure(fig, OUT)
    print(f"wrote {OUT} and {OUT.with_suffix('.csv')}")


if __name__ == "__main__":
    main()
