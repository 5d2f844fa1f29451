"""``dolfdens cellwall``: the cell-wall stiffness at one moisture, lignin factor and wall thickness (docs/theory.md §2).

Prints the S2 layer's engineering constants, the isotropic CML, the equivalent single layer C^S and
its plane-strain block — what each element of a mesh gets — as a table or one JSON object (GPa):
:mod:`dolfdens.micromechanics.report`. ``--plot FILE.png`` draws the same against moisture for
several ``red`` (:func:`dolfdens.micromechanics.plots.plot_cellwall`): the figures to look at
before trusting the numbers.
"""
from __future__ import annotations

import argparse
import json
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "cellwall", help="cell-wall stiffness from constituents, moisture and lignin content (docs/theory.md §2)",
        description="Cell-wall micromechanics (docs/theory.md §2): S2 constants, CML, equivalent single layer and "
                    "its plane-strain block, in GPa.")
    parser.add_argument("--moisture", default="0.12",
                        help="moisture content ω, 0.12 or 12%% (0–30 %%; default 0.12)")
    parser.add_argument("--red", type=float, default=1.0,
                        help="lignin reduction factor, 0 < red ≤ 1 "
                             "(1 = intact, 0.2 = strongly delignified; default 1)")
    parser.add_argument("--wall-thickness", type=float, default=2.0, metavar="UM",
                        help="cell-wall thickness t_wall in µm (default 2.0); t_S2 = t_wall − 0.635 µm by default")
    parser.add_argument("--moisture-model", choices=("sites", "literal"), default=None,
                        help="sites held by water: u = ω_b/b ('sites', default) or u = ω_b^i ('literal')")
    parser.add_argument("--config", type=pathlib.Path, default=None, metavar="FILE",
                        help="JSON or TOML table overriding cell-wall parameters (see docs/micromechanics.md)")
    parser.add_argument("--json", action="store_true", help="print one JSON object (stiffness in GPa)")
    parser.add_argument("--plot", type=pathlib.Path, default=None, metavar="FILE.png",
                        help="draw the S2 constants and the plane-strain stiffness of a 2 and a 5 µm wall "
                             "against moisture 0–30 %% for several red")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.micromechanics import cellwall_summary, cellwall_table, load_parameters, plot_cellwall
    from dolfdens.micromechanics.constituents import check_red
    from dolfdens.units import parse_moisture

    try:
        moisture = parse_moisture(args.moisture)
    except ValueError as error:
        raise InputError(str(error)) from None
    red = check_red(args.red)
    params = load_parameters(args.config, args.moisture_model)
    report = cellwall_summary(moisture, red, args.wall_thickness, params)  # validates the thickness too
    rank0 = MPI.COMM_WORLD.rank == 0
    if rank0:
        if args.json:
            print(json.dumps(report), flush=True)
        else:
            print(cellwall_table(moisture, red, args.wall_thickness, params), flush=True)
        if args.plot is not None:
            plot_cellwall(args.plot, params)
            if not args.json:
                get_logger("cellwall").info(f"figure written to {args.plot}")
    return 0
