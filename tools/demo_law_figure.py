"""The shipped P1 demos under the previous wall law (SVK) and the default one (Hencky), in one figure.

Writes docs/images/demo_laws_stress_strain.png and its table (``.csv`` beside it: tissue, law,
status, strain, stress in MPa, every run's history thinned to at most 400 rows) from run folders
of ``dolfdens run demos/p1_<tissue>.toml``, one per tissue and law::

    .venv/bin/python tools/demo_law_figure.py \\
        --run ew:svk=results/demo_svk_ew --run ew:hencky=results/demo_hencky_ew ...

A run that aborted ends in a cross at the strain where it stopped, with the reason in the legend.
"""
from __future__ import annotations

import argparse
import csv
import pathlib

import numpy as np

from dolfdens.outputs import run_folder
from dolfdens.plotting import pyplot, save_figure

OUT = pathlib.Path(__file__).resolve().parents[1] / "docs" / "images" / "demo_laws_stress_strain.png"
TISSUES = {"ew": "earlywood (meshes/ew)", "tw": "transition wood (meshes/tw)", "lw": "latewood (meshes/lw)"}
STYLES = {"svk": dict(color="tab:red", ls="--"), "hencky": dict(color="tab:blue", ls="-")}
LAW_NAMES = {"svk": "SVK + barrier (previous default)", "hencky": "Hencky + barrier (default)"}


def parse_run(text: str) -> tuple[str, str, pathlib.Path]:
    """``TISSUE:LAW=FOLDER`` → (tissue, law, folder)."""
    try:
        key, folder = text.split("=", 1)
        tissue, law = key.split(":")
    except ValueError:
        raise argparse.ArgumentTypeError(f"--run {text!r}: expected TISSUE:LAW=FOLDER, e.g. tw:hencky=results/x")
    if tissue not in TISSUES or law not in STYLES:
        raise argparse.ArgumentTypeError(f"--run {text!r}: tissue must be one of {sorted(TISSUES)}, "
                                         f"law one of {sorted(STYLES)}")
    return tissue, law, pathlib.Path(folder)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=parse_run, action="append", required=True, metavar="TISSUE:LAW=FOLDER")
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    args = parser.parse_args()

    tissues = [t for t in TISSUES if any(run[0] == t for run in args.run)]
    plt = pyplot()
    fig, axes = plt.subplots(1, len(tissues), figsize=(4.2 * len(tissues), 3.8), squeeze=False)
    rows = []
    for ax, tissue in zip(axes[0], tissues):
        for _, law, folder in (run for run in args.run if run[0] == tissue):
            history = run_folder.run_history(folder)
            status, reason = run_folder.run_status(folder)
            if not history or not len(history.get("strain", [])):
                raise SystemExit(f"{folder}: no history.csv to plot")
            strain = np.asarray(history["strain"])
            stress = np.asarray(history["stress_MPa"])
            label = f"{LAW_NAMES[law]}: {status}"
            if status != "finished":
                label += f" at {100 * strain[-1]:.0f} %"
            ax.plot(100 * strain, stress, label=label, **STYLES[law])
            if status != "finished":
                ax.plot(100 * strain[-1], stress[-1], "x", color=STYLES[law]["color"], ms=9, mew=2)
            keep = np.unique(np.linspace(0, len(strain) - 1, min(400, len(strain))).astype(int))
            rows += [dict(tissue=tissue, law=law, status=status, reason=reason or "",
                          strain=f"{strain[k]:.6g}", stress_MPa=f"{stress[k]:.6g}") for k in keep]
        ax.set_title(TISSUES[tissue], fontsize=10)
        ax.set_xlabel("radial strain (%)")
        ax.set_xlim(0, 50)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("plate stress (MPa)")
    fig.suptitle("shipped P1 demos (2 ranks, default settings): previous and default wall law", fontsize=10)
    save_figure(fig, args.out)
    with open(args.out.with_suffix(".csv"), "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {args.out} and {args.out.with_suffix('.csv')}")


if __name__ == "__main__":
    main()
