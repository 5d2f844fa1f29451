"""The numbers of docs/homogenization.md, "Results for the study's sections", from the committed meshes.

Homogenises meshes/ew, tw, lw, ew_small and conifer_earlywood (linear law, red = 1) under the
affine and minimal-kinematic conditions, on both area bases, dry, at ω = 12 % and at ω = 24 %, and
with the window method (section basis) where it is asked for; writes every result to
docs/images/homogenization_tables.csv and prints the tables of the docs in Markdown.
Run with the project's venv on one rank: ``.venv/bin/python tools/homogenization_tables.py``
(``--window`` adds the window estimate of every section, the slow part — the committed table has it
for every section, from ``--window --only ew_small conifer_earlywood`` and ``--window --only ew tw lw``
merged; ``--only NAME`` for one section; ``--out`` to write the rows elsewhere).
"""
from __future__ import annotations

import argparse
import csv
import pathlib
import time

from mpi4py import MPI

from dolfdens.homogenization.tissue import homogenize_tissue
from dolfdens.meshing.load import load_tissue_mesh

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "images" / "homogenization_tables.csv"
SECTIONS = ("ew", "tw", "lw", "conifer_earlywood", "ew_small")
MOISTURES = (0.0, 0.12, 0.24)
BOUNDS = ("affine", "minimal")
BASES = ("bounding_box", "section")
KEYS = ("porosity", "C11", "C22", "C12", "C66", "E_T", "E_R", "G_RT", "nu_TR", "nu_RT", "C16", "C26")


def compute(sections, window: bool) -> list[dict]:
    rows = []
    for name in sections:
        tissue = load_tissue_mesh(ROOT / "meshes" / name, MPI.COMM_SELF)
        cases = [(b, a) for b in BOUNDS for a in BASES] + ([("window", "section")] if window else [])
        for moisture in MOISTURES:
            for boundary, basis in cases:
                start = time.perf_counter()
                if boundary == "window":
                    result = homogenize_tissue(tissue, moisture, 1.0, boundary="window", area_basis=basis)
                else:
                    result = homogenize_tissue(tissue, moisture, 1.0, boundary=boundary, area_basis=basis)
                summary = result.summary()
                rows.append({"section": name, "moisture": moisture, "boundary": boundary, "basis": basis,
                             **{key: summary[key] for key in KEYS},
                             "wall_time_s": round(time.perf_counter() - start, 1)})
                print(f"{name} ω={moisture:.2f} {boundary}/{basis}: C11 {summary['C11']:.3f} C22 {summary['C22']:.3f} "
                      f"C66 {summary['C66']:.3f} GPa ({rows[-1]['wall_time_s']} s)", flush=True)
    return rows


def pick(rows, section, moisture, boundary, basis) -> dict | None:
    for row in rows:
        if (row["section"], row["moisture"], row["boundary"], row["basis"]) == (section, moisture, boundary, basis):
            return row
    return None


def tables(rows: list[dict]) -> str:
    names = {"ew": "EW", "tw": "TW", "lw": "LW", "conifer_earlywood": "micrograph (EW)", "ew_small": "ew_small"}
    out = ["Affine, bounding box, linear, red 1 (GPa):", "",
           "| section | porosity | ω | C11 | C22 | C12 | C66 | E_T | E_R | G_RT |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name in ("ew", "tw", "lw", "conifer_earlywood"):
        for moisture in (0.0, 0.24):
            row = pick(rows, name, moisture, "affine", "bounding_box")
            if row is None:
                continue
            head = f"| {names[name]} | {row['porosity']:.3f} | 0 |" if moisture == 0 else "|  |  | 24 % |"
            out.append(head + " " + " | ".join(f"{row[k]:.3f}" for k in ("C11", "C22", "C12", "C66", "E_T", "E_R", "G_RT"))
                       + " |")
    out += ["", "Section basis over bounding box (affine, dry, C22); minimal dry (bounding box) C11, C22, C66; "
            "Poisson ratios (affine, dry):", ""]
    for name in ("ew", "tw", "lw", "conifer_earlywood"):
        box, section = pick(rows, name, 0.0, "affine", "bounding_box"), pick(rows, name, 0.0, "affine", "section")
        minimal = pick(rows, name, 0.0, "minimal", "bounding_box")
        if box and section and minimal:
            out.append(f"- {names[name]}: section/box {section['C22'] / box['C22'] - 1:+.0%}; minimal "
                       f"{minimal['C11']:.3f}, {minimal['C22']:.3f}, {minimal['C66']:.3f}; ν_TR, ν_RT = "
                       f"{box['nu_TR']:.2f}, {box['nu_RT']:.2f}")
    out += ["", "ω = 12 %: E_T, E_R (box), E_T, E_R (section):", "",
            "| section | boundary | E_T (box) | E_R (box) | E_T (section) | E_R (section) |", "|---|---|---|---|---|---|"]
    for name in ("ew", "tw", "lw", "conifer_earlywood"):
        for boundary in BOUNDS:
            box, section = pick(rows, name, 0.12, boundary, "bounding_box"), pick(rows, name, 0.12, boundary, "section")
            if box and section:
                out.append(f"| {names[name].split(' ')[0]} | {boundary} | {box['E_T']:.2f} | {box['E_R']:.2f} | "
                           f"{section['E_T']:.2f} | {section['E_R']:.2f} |")
    out += ["", "All estimates, section basis (GPa): section, ω, estimate, C11, C22, C66, E_T, E_R:", "",
            "| section | ω | estimate | C11 | C22 | C66 | E_T | E_R |", "|---|---|---|---|---|---|---|---|"]
    for name in SECTIONS:
        for moisture in MOISTURES:
            for boundary in ("window", *BOUNDS):
                row = pick(rows, name, moisture, boundary, "section")
                if row:
                    out.append(f"| {name} | {moisture:.0%} | {boundary} | " + " | ".join(
                        f"{row[k]:.3f}" for k in ("C11", "C22", "C66", "E_T", "E_R")) + " |")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", action="store_true", help="add the window estimate of every section")
    parser.add_argument("--only", nargs="*", default=None, help="only these sections (default: all)")
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    args = parser.parse_args()
    rows = compute(args.only or SECTIONS, args.window)
    with open(args.out, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(tables(rows))


if __name__ == "__main__":
    main()
