"""``dolfdens cellwall``: the cell-wall stiffness at one moisture, lignin factor and wall thickness (SPEC §2).

Prints the S2 layer's engineering constants, the isotropic CML, the equivalent single layer C^S and
its plane-strain block — what each element of a mesh gets — as a table or one JSON object (GPa).
``--plot FILE.png`` draws the same against moisture for several ``red``: the figures to look at
before trusting the numbers.
"""
from __future__ import annotations

import argparse
import json
import pathlib

#: ``red`` values drawn by ``--plot``.
PLOT_REDS = (1.0, 0.8, 0.6, 0.4, 0.2)
#: Wall thicknesses (µm) whose plane-strain stiffness ``--plot`` draws.
PLOT_WALLS_UM = (2.0, 5.0)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "cellwall", help="cell-wall stiffness from constituents, moisture and lignin content (SPEC §2)",
        description="Cell-wall micromechanics (SPEC §2): S2 constants, CML, equivalent single layer and "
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


def load_parameters(config: pathlib.Path | None, moisture_model: str | None):
    """CellWallParameters from a JSON/TOML file (or SPEC defaults) and the ``--moisture-model`` option."""
    from dolfdens.errors import InputError
    from dolfdens.micromechanics import CellWallParameters

    table = {}
    if config is not None:
        text = config.read_text()  # FileNotFoundError is reported cleanly by the CLI
        try:
            if config.suffix.lower() == ".toml":
                import tomllib

                table = tomllib.loads(text)
            else:
                table = json.loads(text)
        except ValueError as error:
            raise InputError(f"cannot read cell-wall configuration {config}: {error}") from None
        if isinstance(table, dict) and "cellwall" in table and len(table) == 1:
            table = table["cellwall"]  # allow a [cellwall] section
    if moisture_model is not None:
        table = {**table, "moisture_model": moisture_model}
    return CellWallParameters.from_dict(table)


def summary(moisture: float, red: float, wall_thickness_um: float, params) -> dict:
    """The JSON object of ``dolfdens cellwall --json`` (GPa), from the library in MPa."""
    from dolfdens import micromechanics as mm
    from dolfdens.units import mpa_to_gpa

    s2 = mm.layer_engineering_constants("S2", moisture, red, params)
    cml = mm.cml_engineering_constants(moisture, red, params)
    esl = mm.equivalent_single_layer(wall_thickness_um, moisture, red, params)
    plane = mm.plane_strain_block(esl)
    return {
        "S2": {key: (float(mpa_to_gpa(value)) if key.startswith(("E", "G")) else float(value))
               for key, value in s2.items()},
        "CML": {"E": float(mpa_to_gpa(cml["E"])), "nu": float(cml["nu"])},
        "ESL": mpa_to_gpa(esl).tolist(),
        "plane_strain": {"C11": float(mpa_to_gpa(plane[0, 0])), "C22": float(mpa_to_gpa(plane[1, 1])),
                         "C12": float(mpa_to_gpa(plane[0, 1])), "C66": float(mpa_to_gpa(plane[2, 2]))},
    }


def format_table(moisture: float, red: float, wall_thickness_um: float, params) -> str:
    """The readable report: every layer, the CML, C^S with its apparent constants, the plane-strain block."""
    from dolfdens import micromechanics as mm
    from dolfdens.units import mpa_to_gpa

    lines = [f"cell wall at moisture {100 * moisture:g} %, red = {red:g}, wall {wall_thickness_um:g} µm "
             f"(t_S2 = {wall_thickness_um - params.fixed_thickness_um:g} µm), moisture model "
             f"'{params.moisture_model}'; stiffness in GPa", "",
             f"{'layer':<6} {'MFA °':>7} {'t µm':>7} {'E_par':>8} {'E_perp':>8} {'G_par':>8} {'G_perp':>8} "
             f"{'nu_par':>7} {'nu_perp':>7}"]
    for layer in params.layers:
        c = mm.layer_engineering_constants(layer.name, moisture, red, params)
        mfa = "random" if layer.is_random else f"{layer.mfa_deg:+g}"
        thickness = wall_thickness_um - params.fixed_thickness_um if layer.thickness_um is None else layer.thickness_um
        note = "  (aligned composite, before averaging)" if layer.is_random else ""
        lines.append(f"{layer.name:<6} {mfa:>7} {thickness:>7.3f} " + " ".join(
            f"{mpa_to_gpa(c[k]):8.3f}" for k in ("E_par", "E_perp", "G_par", "G_perp"))
            + f" {c['nu_par']:7.3f} {c['nu_perp']:7.3f}{note}")
    cml = mm.cml_engineering_constants(moisture, red, params)
    lines += ["", f"CML, isotropic (orientation average): E = {mpa_to_gpa(cml['E']):.3f}, nu = {cml['nu']:.3f}"]
    esl = mm.equivalent_single_layer(wall_thickness_um, moisture, red, params)
    lines += ["", "equivalent single layer C^S (Voigt 11, 22, 33, 23, 13, 12; 1 = L, 2 = wall tangent, "
                  "3 = wall normal):"]
    lines += ["  " + " ".join(f"{value:8.3f}" for value in row) for row in mpa_to_gpa(esl)]
    apparent = mm.engineering_constants_orthotropic(esl)
    lines.append("  apparent: " + ", ".join(
        f"{k} = {mpa_to_gpa(v):.3f}" if k[0] in "EG" else f"{k} = {v:.3f}"
        for k, v in apparent.items() if k not in ("nu21", "nu31", "nu32")))
    plane = mpa_to_gpa(mm.plane_strain_block(esl))
    lines += ["", "plane strain, wall axes (1 = wall tangent, 2 = wall normal):",
              f"  C11 = {plane[0, 0]:.3f}, C22 = {plane[1, 1]:.3f}, C12 = {plane[0, 1]:.3f}, "
              f"C66 = {plane[2, 2]:.3f}, C16 = {plane[0, 2]:.3g}, C26 = {plane[1, 2]:.3g}"]
    cml_plane = mpa_to_gpa(mm.cml_plane_strain_stiffness(moisture, red, params))
    lines.append(f"plane strain, CML: C11 = C22 = {cml_plane[0, 0]:.3f}, C12 = {cml_plane[0, 1]:.3f}, "
                 f"C66 = {cml_plane[2, 2]:.3f}")
    return "\n".join(lines)


def plot(path: pathlib.Path, params, reds=PLOT_REDS, walls_um=PLOT_WALLS_UM, n_moisture: int = 31) -> None:
    """Draw S2 constants, the CML and the plane-strain stiffness of ``walls_um`` against ω (0–30 %)."""
    from dolfdens.plotting import pyplot

    plt = pyplot()
    import numpy as np

    from dolfdens import micromechanics as mm
    from dolfdens.units import MOISTURE_MAX, mpa_to_gpa

    omega = np.linspace(0.0, MOISTURE_MAX, n_moisture)
    s2_keys = ("E_par", "E_perp", "G_par", "G_perp", "nu_par", "nu_perp")
    fig, axes = plt.subplots(3, 4, figsize=(15, 10), sharex=True)
    colours = plt.cm.viridis(np.linspace(0.0, 0.85, len(reds)))
    for red, colour in zip(reds, colours):
        s2 = [mm.layer_engineering_constants("S2", w, red, params) for w in omega]
        cml = [mm.cml_engineering_constants(w, red, params) for w in omega]
        for ax, key in zip(axes.flat[:6], s2_keys):
            values = np.array([c[key] for c in s2])
            ax.plot(100 * omega, mpa_to_gpa(values) if key[0] in "EG" else values, color=colour,
                    label=f"red = {red:g}")
        axes[1, 2].plot(100 * omega, mpa_to_gpa(np.array([c["E"] for c in cml])), color=colour)
        axes[1, 3].plot(100 * omega, [c["nu"] for c in cml], color=colour)
        for wall, style in zip(walls_um, ("-", "--", ":", "-.")):
            C = np.array([mm.plane_strain_stiffness_table([wall], w, red, params)[0] for w in omega])
            for ax, (i, j) in zip(axes[2], ((0, 0), (1, 1), (0, 1), (2, 2))):
                ax.plot(100 * omega, mpa_to_gpa(C[:, i, j]), style, color=colour)
    titles = ["S2  E_∥", "S2  E_⊥", "S2  G_∥", "S2  G_⊥", "S2  ν_∥", "S2  ν_⊥", "CML  E", "CML  ν",
              "plane strain  C11 (tangent)", "plane strain  C22 (normal)", "plane strain  C12",
              "plane strain  C66 (shear)"]
    for ax, title in zip(axes.flat, titles):
        ax.set_title(title)
        ax.grid(alpha=0.3)
        is_ratio = "ν" in title
        ax.set_ylabel("–" if is_ratio else "GPa")
        ax.ticklabel_format(axis="y", useOffset=False)
        if is_ratio:
            # Poisson ratios barely move: show at least ±0.01 so a constant does not look like noise
            lo, hi = ax.get_ylim()
            middle = 0.5 * (lo + hi)
            ax.set_ylim(min(lo, middle - 0.01), max(hi, middle + 0.01))
        else:
            ax.set_ylim(bottom=0.0)
    for ax in axes[2]:
        ax.set_xlabel("moisture content ω (%)")
    axes[0, 0].legend(fontsize=8)
    for wall, style in zip(walls_um, ("-", "--", ":", "-.")):
        axes[2, 0].plot([], [], style, color="k", label=f"wall {wall:g} µm")
    axes[2, 0].legend(fontsize=8)
    fig.suptitle(f"Cell-wall micromechanics (SPEC §2), moisture model '{params.moisture_model}'")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.micromechanics.constituents import check_red
    from dolfdens.units import parse_moisture

    try:
        moisture = parse_moisture(args.moisture)
    except ValueError as error:
        raise InputError(str(error)) from None
    red = check_red(args.red)
    params = load_parameters(args.config, args.moisture_model)
    report = summary(moisture, red, args.wall_thickness, params)  # validates the thickness too
    rank0 = MPI.COMM_WORLD.rank == 0
    if rank0:
        if args.json:
            print(json.dumps(report), flush=True)
        else:
            print(format_table(moisture, red, args.wall_thickness, params), flush=True)
        if args.plot is not None:
            plot(args.plot, params)
            if not args.json:
                get_logger("cellwall").info(f"figure written to {args.plot}")
    return 0
