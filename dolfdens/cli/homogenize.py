"""``dolfdens homogenize``: effective plane-strain stiffness of a tissue section (GPa).

``dolfdens homogenize MESH --moisture 12% --red 1 --json`` prints one JSON object with C11, C22,
C12, C66, E_T, E_R, G_RT (GPa), nu_TR, nu_RT and the porosity (a fraction), plus C16, C26, the
boundary condition and area basis used and the details of the computation; by default that is the
estimate between Hill's bounds (periodic on a tile, the window method on a section), with the
affine and minimal bounds under ``"bounds"``; ``--sweep`` does the same over the study's grid of moisture contents
and lignin factors, normalised by the dry intact values, and ``--plot FILE.png`` draws it. Tissue
axes: 1 = T (x), 2 = R (y). The method: :mod:`dolfdens.homogenization` and ``docs/homogenization.md``.
"""
from __future__ import annotations

import argparse
import json
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "homogenize", help="effective stiffness C11, C22, C12, C66, E_T, E_R, G_RT of a tissue section (GPa)",
        description="Homogenise a tissue mesh: four strain cases (uniaxial T, uniaxial R, biaxial, shear) on its "
                    "outer boundary give its effective plane-strain stiffness in tissue axes (1 = T, 2 = R), GPa.")
    parser.add_argument("mesh", type=pathlib.Path, metavar="MESH",
                        help="a tissue mesh: its stem or any of its files (STEM.xdmf, STEM.msh; STEM.geometry.json "
                             "must be beside it)")
    parser.add_argument("--moisture", default="0.12", help="moisture content ω, 0.12 or 12%% (0–30 %%; default 0.12)")
    parser.add_argument("--red", default="1", help="lignin reduction factor, 0 < red ≤ 1 (1 = intact; default 1)")
    parser.add_argument("--boundary", choices=("estimate", "affine", "minimal", "periodic", "window"),
                        default="estimate",
                        help="estimate (default): the periodic estimate on a tile grown with --periodic, the window "
                             "method on any other section, with Hill's bounds computed beside it; or one condition "
                             "alone: affine displacement on the outer boundary (upper bound), the minimal kinematic "
                             "condition (uniform traction; lower bound), periodic (tiles; one rank) or window (the "
                             "section meshed again inside a frame of its own effective medium)")
    parser.add_argument("--area", choices=("section", "bounding-box"), default="section",
                        help="normalise the stress by the area the outer boundary encloses (default; Hill's "
                             "average) or by the bounding box W·H (force per width, as the explicit runs report)")
    parser.add_argument("--law", choices=("linear", "hencky", "svk"), default="linear",
                        help="small-strain stiffness (default) or the secant stiffness of the Hencky or SVK law "
                             "at --strain")
    parser.add_argument("--strain", type=float, default=1e-3,
                        help="amplitude of the strain cases (default 1e-3; matters for --law hencky/svk only)")
    parser.add_argument("--solver", choices=("auto", "direct", "cg"), default="auto",
                        help="linear solver: LU (MUMPS), CG + algebraic multigrid, or auto (direct up to 400k dofs)")
    parser.add_argument("--config", type=pathlib.Path, default=None, metavar="FILE",
                        help="JSON or TOML table overriding cell-wall parameters (as dolfdens cellwall)")
    parser.add_argument("--moisture-model", choices=("sites", "literal"), default=None,
                        help="sites held by water: u = ω_b/b ('sites', default) or u = ω_b^i ('literal')")
    parser.add_argument("--sweep", action="store_true",
                        help="compute over ω ∈ --moistures and red ∈ --reds, normalised by dry intact (ω = 0, red = 1)")
    parser.add_argument("--moistures", default="0,6,12,18,24,30",
                        help="moisture contents of --sweep in %% (comma-separated; default 0,6,12,18,24,30)")
    parser.add_argument("--reds", default="0.2,0.4,0.6,0.8,1",
                        help="lignin factors of --sweep (comma-separated; default 0.2,0.4,0.6,0.8,1)")
    parser.add_argument("--plot", type=pathlib.Path, default=None, metavar="FILE.png",
                        help="with --sweep: draw the normalised stiffness against ω, one line per red")
    parser.add_argument("--json", action="store_true", help="print one JSON object (stiffness in GPa)")
    parser.set_defaults(func=run)


def _parse_list(text: str, name: str, percent: bool) -> list[float]:
    from dolfdens.errors import InputError

    values = []
    for item in str(text).split(","):
        item = item.strip()
        if not item:
            continue
        try:
            value = float(item.rstrip("%"))
        except ValueError:
            raise InputError(f"--{name}: cannot read {item!r} in {text!r}; give comma-separated numbers") from None
        values.append(value / 100.0 if percent else value)
    if not values:
        raise InputError(f"--{name}: no values in {text!r}")
    return values


def format_report(result, mesh: pathlib.Path, moisture: float, red: float) -> str:
    """The readable report of one homogenisation (GPa)."""
    s = result.summary()
    C = result.symmetric / 1e3
    lines = [f"{mesh}: moisture {100 * moisture:g} %, red = {red:g}; {s['boundary']} boundary condition, stress over "
             f"the {s['area_basis'].replace('_', ' ')} ({s['area_um2']:.1f} µm²; W × H = {s['width_um']:.1f} × "
             f"{s['height_um']:.1f} µm), {s['model']} law",
             f"porosity {s['porosity']:.4f}",
             "",
             "effective plane-strain stiffness, tissue axes (1 = T, 2 = R), GPa:"]
    lines += ["  " + " ".join(f"{v:9.4f}" for v in row) for row in C]
    lines += ["",
              f"C11 = {s['C11']:.4f}   C22 = {s['C22']:.4f}   C12 = {s['C12']:.4f}   C66 = {s['C66']:.4f}   "
              f"C16 = {s['C16']:.4f}   C26 = {s['C26']:.4f}",
              f"E_T = {s['E_T']:.4f}   E_R = {s['E_R']:.4f}   G_RT = {s['G_RT']:.4f}   nu_TR = {s['nu_TR']:.4f}   "
              f"nu_RT = {s['nu_RT']:.4f}   (plane-strain apparent constants)",
              f"checks: |C12 − C21| / C12 = {s['symmetry_error']:.2e}, superposition error {s['superposition_error']:.2e}"]
    return "\n".join(lines)


#: The keys of a bound in the JSON and the readable report (GPa).
BOUND_KEYS = ("C11", "C22", "C12", "C66", "E_T", "E_R", "G_RT")


def compute_bounds(tissue, moisture: float, red: float, params, options: dict) -> dict:
    """Hill's affine (upper) and minimal-kinematic (lower) bounds beside an estimate: name →
    :class:`~dolfdens.homogenization.EffectiveStiffness`, or the reason it was skipped (str)."""
    from dolfdens import homogenization as hz

    bounds = {}
    for name in ("affine", "minimal"):
        if name == "minimal" and len(tissue.geometry.outlines) > 1:
            bounds[name] = (f"the section has {len(tissue.geometry.outlines)} separate outlines; the minimal "
                            "condition needs one connected section")
            continue
        bounds[name] = hz.homogenize_tissue(tissue, moisture, red, params, **dict(options, boundary=name))
    return bounds


def bound_summary(result) -> dict:
    s = result.summary()
    return {key: s[key] for key in (*BOUND_KEYS, "boundary", "area_basis")}


def format_bounds(bounds: dict) -> str:
    lines = ["", "Hill's bounds on the same section and basis (GPa):"]
    for name, result in bounds.items():
        if isinstance(result, str):
            lines.append(f"  {name:8s} skipped: {result}")
            continue
        s = result.summary()
        lines.append(f"  {name:8s} " + "   ".join(f"{key} = {s[key]:.4f}" for key in BOUND_KEYS))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens import homogenization as hz
    from dolfdens import units
    from dolfdens.errors import InputError
    from dolfdens.log import Progress, get_logger
    from dolfdens.meshing.load import load_tissue_mesh
    from dolfdens.micromechanics import load_parameters
    from dolfdens.model.materials import MaterialModel
    from dolfdens.solvers.implicit import LinearSolverSettings

    logger = get_logger("homogenize")
    comm = MPI.COMM_WORLD
    moisture = units.parse_moisture(args.moisture)
    red = units.parse_fraction(args.red, "red")
    units.check_red(red)
    if args.plot is not None and not args.sweep:
        raise InputError("--plot draws the --sweep; add --sweep")
    params = load_parameters(args.config, args.moisture_model)
    options = {"boundary": args.boundary, "area_basis": args.area.replace("-", "_"), "strain": args.strain,
               "model": MaterialModel(law=args.law), "linear": LinearSolverSettings(method=args.solver)}
    tissue = load_tissue_mesh(args.mesh, comm)
    rank0 = comm.rank == 0
    if args.boundary == "estimate" and args.law != "linear":
        raise InputError(f"the estimates between the bounds are linear; --law {args.law} needs --boundary affine "
                         "or minimal")
    if not args.sweep:
        result = hz.homogenize_tissue(tissue, moisture, red, params, **options)
        bounds = compute_bounds(tissue, moisture, red, params, options) if args.boundary == "estimate" else None
        if rank0:
            if args.json:
                record = {"mesh": str(args.mesh), "moisture": moisture, "red": red, **result.summary()}
                if bounds is not None:
                    record["bounds"] = {name: (bound_summary(b) if not isinstance(b, str) else {"skipped": b})
                                        for name, b in bounds.items()}
                print(json.dumps(record), flush=True)
            else:
                print(format_report(result, args.mesh, moisture, red), flush=True)
                if bounds is not None:
                    print(format_bounds(bounds), flush=True)
        return 0
    moistures = _parse_list(args.moistures, "moistures", percent=True)
    reds = _parse_list(args.reds, "reds", percent=False)
    progress = None if args.json else Progress(len(moistures) * len(reds), label="homogenize sweep", comm=comm)
    sweep = hz.sweep_tissue(tissue, moistures, reds, params, progress=progress, **options)
    if rank0:
        if args.json:
            print(json.dumps(sweep.summary()), flush=True)
        else:
            reference = sweep.reference.summary()
            print(f"{args.mesh}: dry intact C11 = {reference['C11']:.4f}, C22 = {reference['C22']:.4f}, "
                  f"C66 = {reference['C66']:.4f}, E_T = {reference['E_T']:.4f}, E_R = {reference['E_R']:.4f}, "
                  f"G_RT = {reference['G_RT']:.4f} GPa; normalised values:")
            for key in ("C11", "C22", "E_T", "E_R", "G_RT"):
                print(f"  {key}  " + "  ".join(f"{100 * m:g}%" for m in moistures))
                for r, row in zip(reds, sweep.normalised(key)):
                    print(f"    red = {r:<4g} " + " ".join(f"{v:6.3f}" for v in row))
        if args.plot is not None:
            hz.plot_sweep(sweep, args.plot, title=str(args.mesh))
            if not args.json:
                logger.info(f"figure written to {args.plot}")
    return 0
