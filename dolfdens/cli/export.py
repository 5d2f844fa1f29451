"""``dolfdens export``: a tissue mesh as an ABAQUS/Explicit deck (.inp), or as .vtu/.msh via meshio."""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "export", help="write a tissue mesh as an ABAQUS/Explicit input deck (CPE6M, per-tracheid orthotropic "
                       "walls with their orientation, lumen and outer surfaces) or as VTU/gmsh files",
        description="Export MESH (a stem, or any of its files; MESH.msh and MESH.geometry.json must exist). "
                    "--format inp writes the model in µm, s, MPa (force µN, mass kg) with the wall stiffness at "
                    "--moisture and --red and the density times --mass-scaling; vtu and msh write the triangles "
                    "with their tags through meshio.")
    parser.add_argument("mesh", type=pathlib.Path, metavar="MESH", help="a tissue mesh (stem or file)")
    parser.add_argument("--format", choices=("inp", "vtu", "msh"), default="inp", help="output format (default inp)")
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="output file (default: MESH.<format> beside the mesh; msh: MESH.gmsh22.msh)")
    parser.add_argument("--moisture", default="0.12", help="moisture content ω for the deck's walls (default 12%%)")
    parser.add_argument("--red", default="1", help="lignin factor for the deck's walls (default 1)")
    parser.add_argument("--mass-scaling", type=float, default=1e12,
                        help="factor on the density in the deck (default 1e12, the study's fixed mass scaling)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dolfdens import units
    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.meshing.load import mesh_files
    from dolfdens.outputs import abaqus
    from dolfdens.tissue.geometry import TissueGeometry

    logger = get_logger("export")
    files = mesh_files(args.mesh)
    for kind in ("msh", "geometry"):
        if not files[kind].is_file():
            raise InputError(f"{args.mesh}: {files[kind]} does not exist (export needs the mesh's .msh and "
                             f".geometry.json, as dolfdens mesh writes them)")
    stem = files["msh"].with_suffix("")
    default = {"inp": stem.with_suffix(".inp"), "vtu": stem.with_suffix(".vtu"),
               "msh": stem.with_name(stem.name + ".gmsh22.msh")}[args.format]
    out = args.out or default
    model = abaqus.read_section(files["msh"])
    if args.format == "inp":
        moisture = units.parse_moisture(args.moisture)
        red = units.parse_fraction(args.red, "red")
        path = abaqus.write_inp(model, TissueGeometry.load(files["geometry"]), out, moisture, red,
                                mass_scaling=args.mass_scaling, title=stem.name)
    else:
        path = abaqus.write_meshio(model, out)
    logger.info(f"wrote {path} ({len(model.cells)} elements, {len(model.points)} nodes)")
    return 0
