"""Regenerate the committed tissue meshes from fixed seeds (``make meshes``).

Writes, for each mesh NAME below, ``meshes/NAME.msh``, ``NAME.xdmf`` + ``NAME.h5`` and
``NAME.geometry.json``, and the table ``meshes/README.md``; the meshes of :data:`RECIPES` are made from
their committed ``NAME.recipe.toml`` and not committed themselves. The small meshes (about 4 × 4
tracheids, a few thousand elements) are for tests; the study meshes (9 × 9 to 10 × 10 tracheids) for the
runs of the study, at element sizes chosen to stay under 50,000 elements and about 5 MB a file (the study
set-up of docs/theory.md §6 used about 2 µm in the walls and 1.5 µm in the CML). When the segmentation of the real
micrograph has left ``meshes/conifer_earlywood.geometry.json``, it is meshed too.

Run from the repository root: ``.venv/bin/python meshes/regenerate.py [NAME ...]``.
"""
from __future__ import annotations

import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent

#: name: (tissue, (n_tangential, n_radial), seed, size µm, CML size µm)
GROWN = {
    "ew_small": ("EW", (4, 4), 1, 3.0, 2.25),
    "tw_small": ("TW", (4, 4), 2, 3.0, 2.25),
    "lw_small": ("LW", (4, 4), 3, 3.0, 2.25),
    "ew": ("EW", (9, 9), 11, 2.5, 2.2),
    "tw": ("TW", (10, 9), 12, 2.5, 2.3),
    "lw": ("LW", (10, 10), 13, 2.5, 2.2),
}
#: sections kept as their recipe ``NAME.recipe.toml`` (:mod:`dolfdens.meshing.recipes`), not
#: committed; this script or their first use makes them. "ring" (its files would pass 5 MB) is a
#: strip across one growth ring, earlywood at the bottom to latewood at the top (``grow --ring``);
#: "ew_small_seed4" and "ew_small_fine" are ew_small grown from another seed and meshed finer, for the
#: scatter study (demos/studies/p1_scatter_small.toml)
RECIPES = ("ring", "ew_small_seed4", "ew_small_fine")
#: pictures of the grown study tissues for the documentation (docs/images/)
PICTURES = {"ew": "grown_ew.png", "tw": "grown_tw.png", "lw": "grown_lw.png", "ring": "grown_ring.png"}
#: the segmented micrograph, meshed at the study's sizes when its geometry is there
MICROGRAPH = ("conifer_earlywood", 2.0, 1.5)


def _size(path: pathlib.Path) -> str:
    return f"{path.stat().st_size / 1e6:.2f}"


def main(names: list[str]) -> int:
    from mpi4py import MPI

    from dolfdens.meshing import recipes
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue.geometry import TissueGeometry
    from dolfdens.tissue.grow import grow_tissue

    comm = MPI.COMM_SELF
    rows = []
    selected = names or [*GROWN, *RECIPES, MICROGRAPH[0]]
    for name in selected:
        stem = HERE / name
        start = time.perf_counter()
        if name in GROWN:
            tissue, cells, seed, size, cml_size = GROWN[name]
            geometry = grow_tissue(tissue, cells, seed)
            report = mesh_tissue(geometry, size, cml_size, out=stem, comm=comm)
            label, cells_text, seed_text = tissue, f"{cells[0]}x{cells[1]}", str(seed)
        elif name in RECIPES:
            recipe = recipes.load_recipe(recipes.recipe_path(stem))
            report = recipes.build(recipe, stem)
            geometry = TissueGeometry.load(stem.with_name(stem.name + ".geometry.json"))
            size, cml_size, cells, seed = recipe.size_um, recipe.cml_size_um, recipe.cells, recipe.seed
            label = "ring (EW → LW), made on first use" if recipe.ring else f"{recipe.tissue}, made on first use"
            cells_text, seed_text = f"{cells[0]}x{cells[1]}", str(seed)
        elif name == MICROGRAPH[0]:
            source = HERE / f"{name}.geometry.json"
            if not source.is_file():
                print(f"{name}: skipped, {source.relative_to(HERE.parent)} is absent "
                      "(the segmentation of the micrograph writes it)")
                continue
            geometry = TissueGeometry.load(source)
            _, size, cml_size = MICROGRAPH
            report = mesh_tissue(geometry, size, cml_size, out=stem, comm=comm, write_geometry=False)
            label, cells_text, seed_text = "EW (micrograph)", f"{len(geometry.tracheids)} cells", "–"
        else:
            print(f"unknown mesh {name!r}; known: {', '.join([*GROWN, *RECIPES, MICROGRAPH[0]])}", file=sys.stderr)
            return 2
        elapsed = time.perf_counter() - start
        files = {suffix: _size(stem.parent / (stem.name + suffix)) for suffix in (".msh", ".h5", ".geometry.json")}
        print(f"{name}: {report.elements} elements, {report.nodes} nodes, {report.tracheids} tracheids, "
              f"min {report.min_elements_across:.2f} elements across a wall, porosity {report.porosity:.4f}, "
              f"area error {100 * report.area_error:.2f} %, lumen area error {100 * report.lumen_area_error:.2f} %, "
              f"{elapsed:.1f} s; MB: " + ", ".join(f"{k} {v}" for k, v in files.items()))
        rows.append((name, label, cells_text, seed_text, f"{size:g} / {cml_size:g}", report, files, elapsed))
        if name in PICTURES:
            from dolfdens.tissue.draw import draw_tissue

            picture = draw_tissue(geometry, HERE.parent / "docs" / "images" / PICTURES[name],
                                  title=f"grown {label}, {cells_text} cells, seed {seed_text} (meshes/{name})")
            print(f"{name}: picture {picture.relative_to(HERE.parent)}")
        if name == "ew_small":
            from dolfdens.meshing.draw import draw_mesh

            draw_mesh(report.mesh, report.cell_tags, HERE.parent / "docs" / "images" / "mesh_ew_small.png",
                      title=f"meshes/ew_small: {report.elements} six-node triangles")
    if names:
        _update_readme_rows(rows)
    else:
        _write_readme(rows)
    return 0


def _row(name, label, cells, seed, size, report, files, _=None) -> str:
    return (f"| {name} | {label} | {cells} | {seed} | {size} | {report.elements} | {report.nodes} | "
            f"{report.porosity:.4f} | {report.min_elements_across:.2f} | {100 * report.area_error:.2f} | "
            f"{files['.msh']} | {files['.h5']} | {files['.geometry.json']} |")


def _update_readme_rows(rows) -> None:
    """After regenerating some meshes only: their rows of the table in meshes/README.md (replaced,
    or added before the micrograph's) and the same in docs/tissue.md; the rest is left as it is."""
    readme = HERE / "README.md"
    if not readme.is_file():
        return
    lines = readme.read_text().split("\n")
    for row in rows:
        new, prefix = _row(*row), f"| {row[0]} |"
        at = [i for i, line in enumerate(lines) if line.startswith(prefix)]
        if at:
            lines[at[0]] = new
        else:
            table = [i for i, line in enumerate(lines) if line.startswith("|")]
            micrograph = [i for i in table if lines[i].startswith(f"| {MICROGRAPH[0]} |")]
            lines.insert(micrograph[0] if micrograph else table[-1] + 1, new)
    readme.write_text("\n".join(lines))
    _copy_table_to_docs(lines)


def _write_readme(rows) -> None:
    lines = [
        "# Committed tissue meshes",
        "",
        "Regenerated by `make meshes` (`.venv/bin/python meshes/regenerate.py`) from fixed seeds; each mesh is",
        "`NAME.msh` (binary msh 4.1), `NAME.xdmf` + `NAME.h5` (mesh, cell tags, facet tags; open the `.xdmf` in",
        "ParaView) and `NAME.geometry.json` (the geometry it was made from). Load one with",
        "`dolfdens.meshing.load.load_tissue_mesh(\"meshes/NAME\")`.",
        "",
        "Second-order 6-node triangles; cell tags: 1 = CML, 1000 + i = wall of tracheid i; facet tags: 1 = outer",
        "boundary, 1000 + i = lumen of tracheid i (`dolfdens/meshing/tags.py`). Sizes are the element sizes in the",
        "walls / in the CML (µm). *Min across* is the smallest number of elements across a wall, measured on the",
        "mesh (rays across each wall; wall thickness over the longest piece inside one element); porosity is",
        "Σ lumen areas / section area from integrals over the mesh. The `_small` meshes are for tests.",
        "",
        "A mesh *made on first use* is kept as its recipe `NAME.recipe.toml` (tissue, cells, seed, element",
        "sizes; `dolfdens/meshing/recipes.py`) because its files would pass 5 MB (ring) or only one study uses",
        "it (the two variants of ew_small, another seed and a finer mesh, for the scatter of a result): `make",
        "meshes`, or the first run or `load_tissue_mesh` that needs it, grows and meshes it here (seconds to",
        "minutes on one core). Its row is",
        "from the machine that made this table; another gmsh version may place a few elements differently.",
        "",
        "| name | tissue | cells | seed | size µm | elements | nodes | porosity | min across | area error % "
        "| msh MB | h5 MB | json MB |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [_row(*row) for row in rows]
    lines += ["", f"Meshing time of all of them on 2 cores: {sum(r[-1] for r in rows):.0f} s (gmsh, conversion, "
              "XDMF, checks).", ""]
    (HERE / "README.md").write_text("\n".join(lines))
    _copy_table_to_docs(lines)


def _copy_table_to_docs(lines: list[str]) -> None:
    """The mesh table of meshes/README.md in docs/tissue.md, between its markers."""
    docs = HERE.parent / "docs" / "tissue.md"
    if docs.is_file():
        table = "\n".join(line for line in lines if line.startswith("|"))
        text = docs.read_text()
        begin, end = "<!-- mesh table: written by meshes/regenerate.py -->", "<!-- end of mesh table -->"
        if begin in text and end in text:
            head, rest = text.split(begin, 1)
            docs.write_text(head + begin + "\n" + table + "\n" + end + rest.split(end, 1)[1])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
