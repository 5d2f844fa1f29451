"""``dolfdens mesh``: mesh a tissue geometry with conforming 6-node triangles (docs/theory.md §3)."""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "mesh", help="mesh a tissue geometry (6-node triangles, tags per tracheid, lumen and CML)",
        description="Mesh DIR/geometry.json and write PATH.msh, PATH.xdmf + PATH.h5, PATH.geometry.json "
                    "and a picture PATH.png. Sizes in µm.")
    parser.add_argument("geometry", type=pathlib.Path, help="a tissue geometry JSON (from grow or segment)")
    parser.add_argument("--size", type=float, default=None,
                        help="element size in the walls, µm (default: two elements across the thinnest wall)")
    parser.add_argument("--cml-size", type=float, default=None,
                        help="element size in the CML, µm (default 0.75 × --size, the study's 1.5/2)")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="path stem of the mesh files")
    parser.add_argument("--no-picture", action="store_true", help="do not draw PATH.png")
    parser.add_argument("--verbose", action="store_true", help="let gmsh print its progress")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.log import get_logger
    from dolfdens.meshing.gmsh_tissue import mesh_tissue
    from dolfdens.tissue.geometry import TissueGeometry

    logger = get_logger("mesh")
    geometry = TissueGeometry.load(args.geometry)
    stem = args.out.with_suffix("") if args.out.suffix in (".msh", ".xdmf", ".h5") else args.out
    report = mesh_tissue(geometry, args.size, args.cml_size, out=stem, comm=MPI.COMM_WORLD, verbose=args.verbose)
    if MPI.COMM_WORLD.size == 1 and not args.no_picture:
        from dolfdens.meshing.draw import draw_mesh

        picture = draw_mesh(report.mesh, report.cell_tags, stem.parent / (stem.name + ".png"),
                            title=f"{stem.name}: {report.elements} elements, {report.tracheids} tracheids")
        report.files["png"] = str(picture)
    for line in report.summary().splitlines():
        logger.info(line)
    logger.info("wrote " + ", ".join(report.files.values()))
    return 0
