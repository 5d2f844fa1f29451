"""``dolfdens ring-profile``: densification and density across a growth ring under a uniform pressure.

    dolfdens ring-profile --curves EW=results/p1_ew TW=results/p1_tw LW=results/p1_lw \\
        --composition EW=0.6,TW=0.15,LW=0.25 --pressure "2 MPa"
    dolfdens ring-profile --curves results/p1_tissues_small --composition ring.csv --pressure 0.5:5:10
    dolfdens ring-profile --curves results/p1_tissues --direct results/p1_ring --pressure 1,3,10 --out cmp/ring.png
    dolfdens ring-profile --from-tables cmp

With ``--direct`` the same ring crushed in a P1 run is measured zone by zone and set against the
model (dolfdens.studies.ring_direct); the zones come from the run's geometry unless
``--composition`` gives them.

The tissues act in series (dolfdens.studies.ring; docs/studies.md). Units: µm, MPa, kg/m³.
"""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "ring-profile", help="strain and density across a growth ring whose EW/TW/LW zones act in series",
        description="Predict how a growth ring densifies under a uniform radial pressure from the stress–strain "
                    "curves of its tissues (P1 run folders, a study folder, or CSV files with strain and "
                    "stress_MPa columns) and its composition (fractions or a CSV profile). Each zone takes the "
                    "strain at which its curve first reaches the pressure; the ring's strain is the thickness-"
                    "weighted mean. Prints a table and draws the profile. With --direct, the same ring crushed "
                    "in a P1 run is measured zone by zone at the same pressures and compared with the model "
                    "(ring_direct.csv, ring_direct_curves.csv and ring_direct.png beside --out).")
    parser.add_argument("--curves", nargs="+", metavar="NAME=SOURCE",
                        help="NAME=RUN_DIR or NAME=CURVE.csv per tissue, or one study folder (its finished runs, "
                             "one per tissue type)")
    parser.add_argument("--composition",
                        help="fractions such as EW=0.6,TW=0.15,LW=0.25 (or 60%%), in ring order; or a CSV "
                             "(start_um,end_um,tissue zones, or position_um plus a fraction column per tissue); "
                             "with --direct, default: the zones found in the run's geometry by Mork's index")
    parser.add_argument("--pressure",
                        help="MPa: one value (\"2\", \"2 MPa\", \"500 kPa\"), a list (\"1,2,4\") or a range "
                             "START:STOP:COUNT (\"0.5:5:10\")")
    parser.add_argument("--ring-width", default=None, help="ring width for fractions (default 1000 um)")
    parser.add_argument("--porosity", action="append", default=[], metavar="NAME=PHI",
                        help="initial porosity of a tissue given as a CSV curve (repeat per tissue)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("ring_profile.png"),
                        help="figure (PNG); the table goes next to it as .csv (default ring_profile.png)")
    parser.add_argument("--direct", type=pathlib.Path, default=None, metavar="RUN_DIR",
                        help="a P1 run folder of the ring itself (with its deformed frames): compare its "
                             "zones' strains with the model's")
    parser.add_argument("--band", default=None,
                        help="with --direct: half-height of the node band that gives a level's displacement "
                             "(default 2 um)")
    parser.add_argument("--slab", default=None,
                        help="with --direct: thickness of the profile's slabs (default 30 um, about one cell)")
    parser.add_argument("--from-tables", type=pathlib.Path, default=None, metavar="DIR",
                        help="run nothing: draw ring_direct.png again from the two tables in DIR")
    parser.set_defaults(func=run)


def parse_pressures(text: str) -> list[float]:
    """"2", "2 MPa", "1,2,4", "0.5:5:10" (START:STOP:COUNT, a unit after STOP applies to both) → MPa."""
    import numpy as np

    from dolfdens.errors import InputError
    from dolfdens.protocols.config import parse_quantity

    text = str(text).strip()
    if text.count(":") == 2:
        start, stop, count = (part.strip() for part in text.split(":"))
        try:
            n = int(count)
        except ValueError:
            raise InputError(f"--pressure {text!r}: COUNT {count!r} must be a whole number") from None
        if n < 1:
            raise InputError(f"--pressure {text!r}: COUNT must be ≥ 1")
        unit = "".join(c for c in stop if c.isalpha())
        if unit and not any(c.isalpha() for c in start):
            start = f"{start} {unit}"
        return list(np.linspace(parse_quantity(start, "--pressure", "stress"),
                                parse_quantity(stop, "--pressure", "stress"), n))
    values = [parse_quantity(part.strip(), "--pressure", "stress") for part in text.split(",") if part.strip()]
    if not values:
        raise InputError(f"--pressure {text!r}: give a pressure such as 2 MPa")
    if any(v < 0 for v in values):
        raise InputError(f"--pressure {text!r}: a press pressure must not be negative")
    return values


def _pairs(text: str, what: str) -> dict[str, str]:
    from dolfdens.errors import InputError

    out = {}
    for part in text.split(","):
        if not part.strip():
            continue
        if "=" not in part:
            raise InputError(f"{what} {part!r}: write NAME=VALUE, e.g. EW=0.6")
        name, value = part.split("=", 1)
        out[name.strip().upper()] = value.strip()
    return out


def load_curves(specs: list[str], porosities: dict[str, float]):
    """Curves by tissue name from NAME=PATH specs, or from one study folder."""
    from dolfdens.errors import InputError
    from dolfdens.studies import ring

    if len(specs) == 1 and "=" not in specs[0]:
        folder = pathlib.Path(specs[0])
        if not folder.is_dir():
            raise FileNotFoundError(f"--curves {specs[0]!r}: not a folder (give NAME=PATH per tissue or a study folder)")
        return ring.curves_from_folder(folder)
    curves = {}
    for spec in specs:
        if "=" not in spec:
            raise InputError(f"--curves {spec!r}: write NAME=RUN_DIR or NAME=CURVE.csv")
        name, path = spec.split("=", 1)
        name, path = name.strip().upper(), pathlib.Path(path)
        if path.is_dir():
            curves[name] = ring.curve_from_run(path, name)
        elif path.is_file():
            if name not in porosities:
                raise InputError(f"--curves {spec}: a CSV curve needs its initial porosity: --porosity {name}=0.6")
            curves[name] = ring.curve_from_csv(path, name, porosities[name])
        else:
            raise FileNotFoundError(f"--curves {spec}: {str(path)!r} does not exist")
    return curves


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens import units
    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.protocols.config import parse_quantity
    from dolfdens.studies import figures, ring

    logger = get_logger("ring")
    if args.from_tables is not None:
        if MPI.COMM_WORLD.rank == 0:
            logger.info(f"figure {figures.ring_direct_from_tables(args.from_tables)}")
        return 0
    for option, value in (("--curves", args.curves), ("--pressure", args.pressure)):
        if not value:
            raise InputError(f"{option} is needed (unless --from-tables redraws a comparison)")
    if args.composition is None and args.direct is None:
        raise InputError("--composition is needed (or --direct, whose run's geometry gives the zones)")
    porosities = {}
    for item in args.porosity:
        for name, value in _pairs(item, "--porosity").items():
            porosities[name] = units.parse_fraction(value, f"--porosity {name}")
    pressures = parse_pressures(args.pressure)
    curves = load_curves(args.curves, porosities)
    width = (parse_quantity(args.ring_width, "--ring-width", "length") if args.ring_width is not None
             else ring.DEFAULT_RING_WIDTH_UM)
    if args.composition is None:
        composition = None
    elif pathlib.Path(args.composition).is_file():
        composition = ring.read_composition(args.composition)
    else:
        fractions = {k: units.parse_fraction(v, f"--composition {k}") for k, v in
                     _pairs(args.composition, "--composition").items()}
        composition = ring.Composition.from_fractions(fractions, width)
    if MPI.COMM_WORLD.rank != 0:
        return 0
    out = pathlib.Path(args.out)
    if out.suffix.lower() != ".png":
        raise InputError(f"--out {str(out)!r}: the figure is a PNG (name it .png)")
    comparison = None
    if args.direct is not None:
        from dolfdens.studies import ring_direct, study_table

        band = (parse_quantity(args.band, "--band", "length") if args.band is not None
                else ring_direct.DEFAULT_BAND_UM)
        slab = (parse_quantity(args.slab, "--slab", "length") if args.slab is not None
                else ring_direct.DEFAULT_SLAB_UM)
        comparison = ring_direct.direct_comparison(args.direct, curves, pressures, composition, band, slab)
        zones = comparison[2]
        if zones is not None:
            composition = zones.composition
            logger.info(f"zones of {args.direct} by Mork's index: "
                        + ", ".join(f"{t} {a:.0f}–{b:.0f} µm" for t, a, b in
                                    zip(composition.tissue, composition.start_um, composition.end_um))
                        + f" ({zones.disagreement:.1%} of the tracheids' own classes differ from their zone's)")
    profiles = [ring.ring_profile(curves, composition, p) for p in pressures]
    for name, curve in sorted(curves.items()):
        logger.info(f"{name}: {curve.source}  φ0 = {curve.initial_porosity:.3f}  ρ0 = {curve.initial_density_kg_m3:.0f} kg/m³"
                    f"  curve to ε = {curve.strain.max():.2f}, σ up to {curve.max_stress:.3g} MPa")
    for profile in profiles:
        logger.info(f"\npressure {profile.pressure_mpa:.4g} MPa")
        logger.info(f"{'zone':>4} {'tissue':>6} {'from µm':>9} {'to µm':>9} {'strain':>8} {'ρ0 kg/m³':>9} {'ρ kg/m³':>9}")
        for row in profile.rows():
            logger.info(f"{row['zone']:>4} {row['tissue']:>6} {row['start_um']:>9.1f} {row['end_um']:>9.1f} "
                        f"{row['strain']:>8.4f} {row['initial_density_kg_m3']:>9.1f} {row['density_kg_m3']:>9.1f}")
        logger.info(f"ring: densification {profile.overall_strain:.4f}, mean density "
                    f"{profile.initial_mean_density_kg_m3:.1f} → {profile.mean_density_kg_m3:.1f} kg/m³"
                    + (f"  (the {', '.join(profile.unreached)} curve never reaches this pressure)"
                       if profile.unreached else ""))
    table = ring.write_profiles(profiles, out.with_suffix(".csv"))
    figures.ring_profile(out, profiles)
    logger.info(f"\nprofile {table}, figure {out}")
    if comparison is not None:
        rows, curve_rows, _, cell_rows = comparison
        study_table.write_table(rows, out.parent / ring_direct.COMPARISON_TABLE)
        study_table.write_table(curve_rows, out.parent / ring_direct.CURVES_TABLE)
        if cell_rows:  # none when the run's tissue is no longer found
            study_table.write_table(cell_rows, out.parent / ring_direct.CELLS_TABLE)
            logger.info("\nthe zones' cells and those of the sections their curves came from")
            logger.info(f"{'tissue':>6} {'cells of':>8} {'tracheids':>9} {'lumen µm²':>9} {'wall µm':>7} "
                        f"{'lumen fraction':>14} {'Mork':>5}")
            for r in cell_rows:
                logger.info(f"{r['tissue']:>6} {r['source']:>8} {r['tracheids']:>9d} {r['lumen_area_um2']:>9.0f} "
                            f"{r['wall_thickness_um']:>7.2f} {r['lumen_fraction']:>14.3f} {r['mork_index']:>5.2f}")
        logger.info(f"\ndirect run {args.direct} against the model (strain, model / direct)")
        logger.info(f"{'P MPa':>8} " + " ".join(f"{r['tissue']:>15}" for r in rows
                                                  if r["kind"] in ("zone", "ring") and r["pressure_MPa"] == pressures[0]))
        for pressure in pressures:
            cells = [f"{r['model_strain']:6.3f} / {r['direct_strain']:6.3f}" for r in rows
                     if r["kind"] in ("zone", "ring") and r["pressure_MPa"] == pressure]
            logger.info(f"{pressure:>8.4g} " + " ".join(f"{c:>15}" for c in cells))
        logger.info(f"comparison {out.parent / ring_direct.COMPARISON_TABLE}"
                    + (f", cells {out.parent / ring_direct.CELLS_TABLE}" if cell_rows else "") + ", "
                    f"figure {figures.ring_direct_from_tables(out.parent)}")
    return 0
