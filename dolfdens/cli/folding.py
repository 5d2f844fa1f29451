"""``dolfdens folding RUN_DIR``: lumen collapse, compaction bands and localisation of a run (docs/studies.md)."""
from __future__ import annotations

import argparse
import pathlib


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "folding", help="folding-pattern analytics of a run: collapse strains (or temperatures) and order, compaction bands",
        description="From a run folder's lumens.csv and its tissue geometry: each lumen's area ratio over the "
                    "strain and the strain at which it collapses (ratio below --threshold), the order of the "
                    "collapses, compaction bands (rows in which --fraction of the cells collapse within a strain "
                    "--window) and the localisation index (coefficient of variation of the per-row strain). "
                    "Writes folding_*.csv, folding.json and, drawn from them, collapse_map.png and "
                    "folding_localisation.png into the run folder (or --out).")
    parser.add_argument("runs", nargs="*", type=pathlib.Path, help="run folder(s)")
    parser.add_argument("--threshold", type=float, default=0.3, help="lumen area ratio of a collapse (default 0.3)")
    parser.add_argument("--window", type=float, default=None,
                        help="window of a band: strain (default 0.05), or °C with --against temperature (default "
                             "a tenth of the run's temperature range)")
    parser.add_argument("--against", choices=("strain", "temperature"), default="strain",
                        help="measure the collapses against the radial strain (default) or, for a P3 run, the "
                             "temperature")
    parser.add_argument("--fraction", type=float, default=0.5, help="share of a row's cells in a band (default 0.5)")
    parser.add_argument("--out", type=pathlib.Path, help="folder for the tables and the map (default: the run folder)")
    parser.add_argument("--from-tables", type=pathlib.Path, default=None, metavar="DIR",
                        help="run nothing: draw the figures again from the folding tables in DIR (e.g. a "
                             "published copy without its run)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    from dolfdens.errors import InputError
    from dolfdens.log import get_logger
    from dolfdens.studies import figures, folding

    logger = get_logger("folding")
    if MPI.COMM_WORLD.rank != 0:
        return 0
    if args.from_tables is not None:
        if args.runs:
            raise InputError("--from-tables draws from tables alone: give no run folder with it")
        for path in figures.folding_figures(args.from_tables):
            logger.info(f"figure {path}")
        return 0
    if not args.runs:
        raise InputError("give at least one run folder (or --from-tables DIR)")
    for folder in args.runs:
        window = args.window if args.window is not None else folding.default_window(folder, args.against)
        settings = folding.FoldingSettings(args.threshold, window, args.fraction)
        out = args.out / folder.name if args.out and len(args.runs) > 1 else (args.out or folder)
        analysis, path = figures.folding_report(folder, settings, out, against=args.against)
        done = folding.summary_figures(analysis)
        at = figures.measure_value
        logger.info(f"{folder}: {done['collapsed_cells']}/{len(analysis.ids)} lumens collapsed (ratio < "
                    f"{settings.threshold:g}), first at {at(analysis.measure, done[f'first_collapse_{analysis.measure.column}'])} (tracheid "
                    f"{done['first_collapse_id']}); rows {analysis.n_rows} ({analysis.row_source}); "
                    f"localisation index up to {done['localisation_max']:.3g}")
        for k, band in enumerate(analysis.bands):
            logger.info(f"  band {k + 1}: row {band.row} at y = {band.position_y_um:.1f} µm, {len(band.cells)}/"
                        f"{band.row_cells} cells, formed at {at(analysis.measure, band.formation_strain)}, orientation "
                        f"{band.orientation_deg:.1f}° from T")
        logger.info(f"  {out}/folding_tracheids.csv, folding_bands.csv, folding_rows.csv, folding_ratios.csv, "
                    f"folding.json, {path.name}, {figures.LOCALISATION}")
    return 0
