"""``dolfdens render RUN_DIR``: pictures of the deformed section with pyvista (stills and a GIF)."""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    from dolfdens.outputs.render import FIELDS

    parser = subparsers.add_parser(
        "render", help="render a run's deformed section with pyvista: stills at chosen strains, a GIF of the run",
        description="Read RUN_DIR/fields.xdmf with pyvista (VTK's XDMF reader, off-screen: no display needed) and "
                    "draw the deformed 6-node cells coloured by a field, the lumens and the outline drawn as "
                    "lines: one PNG with a panel per strain (the stored frame nearest to each; its strain is "
                    "written) or, for a P3 run, per temperature, and with --movie an animated GIF with one frame per stored frame. Needs pyvista "
                    "(tools/setup.sh installs it into the project's venv).")
    parser.add_argument("run_dir", type=pathlib.Path, metavar="RUN_DIR", help="a run folder with fields.xdmf")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--strains", nargs="+", default=None,
                       help="radial strains of the stills (0.3 or 30%%; default 0.1 0.3 0.5)")
    which.add_argument("--temperatures", nargs="+", default=None,
                       help="instead of strains, for a P3 run: the temperatures of the stills (°C: 15 or \"15 C\")")
    parser.add_argument("--field", choices=sorted(FIELDS), default="horizontal_displacement",
                        help="colour by the horizontal displacement (µm), the in-plane von Mises stress (MPa) "
                             "or the tracheid (default horizontal_displacement)")
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="PNG of the stills (default RUN_DIR/render_<field>.png)")
    parser.add_argument("--movie", type=pathlib.Path, default=None, metavar="FILE.gif",
                        help="also write an animated GIF of every stored frame")
    parser.add_argument("--width", type=int, default=560, help="width of one still's panel in pixels (default 560)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens import units
    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.outputs import render

    if args.movie is not None and args.movie.suffix.lower() != ".gif":
        raise InputError(f"--movie {args.movie}: the animation is written as a GIF; give a name ending in .gif")
    if args.out is not None and args.out.suffix.lower() != ".png":
        raise InputError(f"--out {args.out}: the stills are written as a PNG; give a name ending in .png")
    if not 100 <= args.width <= 4000:
        raise InputError(f"--width {args.width}: give 100–4000 pixels")
    temperatures = None
    if args.temperatures is not None:
        from dolfdens.protocols.config import parse_quantity

        temperatures = [parse_quantity(float(t) if _is_number(t) else t, "--temperatures", "temperature")
                        for t in args.temperatures]
        strains = []
    else:
        strains = [units.parse_fraction(s, "--strains") for s in (args.strains or ["0.1", "0.3", "0.5"])]
    for strain in strains:
        if not 0.0 <= strain < 1.0:
            raise InputError(f"--strains: {strain:g} is not a radial strain; give fractions in [0, 1) (0.3 or 30%)")
    if MPI.COMM_WORLD.rank != 0:
        return 0
    logger = get_logger("render")
    path = render.render_stills(args.run_dir, strains, field=args.field, out=args.out, panel_width=args.width,
                                temperatures=temperatures)
    logger.info(f"{path}")
    if args.movie is not None:
        path, frames = render.render_movie(args.run_dir, args.movie, field=args.field)
        logger.info(f"{path} ({frames} frames)")
    return 0


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
