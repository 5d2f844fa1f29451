"""Uniaxial compression of a cell wall under each law of dolfdens and under ABAQUS/Explicit's.

Writes docs/images/law_uniaxial_compression.png (and its table as a CSV beside it): the first
Piola and the Cauchy stress across a dry, intact 2 µm wall compressed in uniaxial strain (the
lateral stretch held at 1, as in a densification) from λ = 1 to 0.1, for

* the linear law, σ = C₂₂ (λ − 1);
* Saint Venant–Kirchhoff with the inversion barrier (the previous default);
* Hencky, bare and with the barrier (the default);
* ABAQUS/Explicit's linear elastic walls with NLGEOM: a hypo-elastic law integrated in the
  corotational (Green–Naghdi) frame, σ̇ = C : D. With no rotation D₂₂ = λ̇/λ, so σ₂₂ = C₂₂ ln λ and,
  with J = λ, P₂₂ = J σ₂₂ / λ = σ₂₂.

dolfdens's laws are evaluated through their UFL forms (the code's own definition). Run with the
project's venv: ``.venv/bin/python tools/law_compression_figure.py``.
"""
from __future__ import annotations

import csv
import pathlib

import numpy as np
from mpi4py import MPI

import dolfinx
import dolfinx.fem
import dolfinx.mesh
from dolfdens import _compat
from dolfdens.micromechanics import plane_strain_stiffness_table
from dolfdens.model import materials
from dolfdens.plotting import pyplot

OUT = pathlib.Path(__file__).resolve().parents[1] / "docs" / "images" / "law_uniaxial_compression.png"


def uniaxial_strain_stress(C: np.ndarray, model: materials.MaterialModel, stretches: np.ndarray):
    """(P₂₂, σ₂₂) of F = diag(1, λ) for each λ (MPa), from the law's UFL forms."""
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_SELF, 1, 1, dolfinx.mesh.CellType.triangle)
    V = _compat.vector_function_space(mesh)
    X = V.tabulate_dof_coordinates()[:, :2]
    u = dolfinx.fem.Function(V)
    stiffness = materials.stiffness_function(mesh, C)
    centre = np.array([[1 / 3, 1 / 3]])
    P = dolfinx.fem.Expression(materials.stress(u, stiffness, model)[1, 1], centre)
    sigma = dolfinx.fem.Expression(materials.cauchy_stress(u, stiffness, model)[1, 1], centre)
    cell = np.array([0], dtype=np.int32)
    values = []
    for lam in stretches:
        u.x.array[:] = np.column_stack([np.zeros(len(X)), (lam - 1.0) * X[:, 1]]).ravel()
        values.append((float(_compat.eval_expression(P, mesh, cell).ravel()[0]),
                       float(_compat.eval_expression(sigma, mesh, cell).ravel()[0])))
    return np.array(values)


def main() -> None:
    C = plane_strain_stiffness_table(np.array([2.0]), 0.0, 1.0)[0]  # wall axes: 2 = across the wall
    stretches = np.linspace(1.0, 0.1, 91)
    curves = {
        "linear": uniaxial_strain_stress(C, materials.MaterialModel("linear"), stretches),
        "SVK + barrier": uniaxial_strain_stress(C, materials.MaterialModel("svk"), stretches),
        "Hencky": uniaxial_strain_stress(C, materials.MaterialModel("hencky", barrier_j0=None), stretches),
        "Hencky + barrier (default)": uniaxial_strain_stress(C, materials.MaterialModel("hencky"), stretches),
    }
    hypo = C[1, 1] * np.log(stretches)
    curves["ABAQUS/Explicit (hypo-elastic, GN)"] = np.column_stack([hypo, hypo])
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for name, values in curves.items():
        style = dict(ls="--", color="k") if name.startswith("ABAQUS") else {}
        for k, ax in enumerate(axes):
            ax.plot(stretches, values[:, k] / 1e3, label=name, **style)
    for ax, title in zip(axes, ("first Piola stress P₂₂", "Cauchy stress σ₂₂")):
        ax.set_xlabel("stretch across the wall λ (uniaxial strain)")
        ax.set_ylabel(f"{title} (GPa)")
        ax.set_xlim(1.0, 0.1)
        ax.set_ylim(-25, 1)
        ax.grid(alpha=0.3)
        ax.set_title(title, fontsize=10)
    axes[0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"dry intact 2 µm wall, C₂₂ = {C[1, 1] / 1e3:.2f} GPa: compression across the wall", fontsize=10)
    fig.tight_layout()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=130)
    with open(OUT.with_suffix(".csv"), "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["stretch"] + [f"{name} {kind} (MPa)" for name in curves for kind in ("P22", "sigma22")])
        for i, lam in enumerate(stretches):
            writer.writerow([f"{lam:.4f}"] + [f"{curves[name][i, k]:.6g}" for name in curves for k in range(2)])
    print(f"wrote {OUT} and {OUT.with_suffix('.csv')}")


if __name__ == "__main__":
    main()
