"""Whether two runs of one configuration agree: the same run on different numbers of MPI ranks, say.

    .venv/bin/python tools/compare_runs.py results/p1_ring results/p1_ring_4ranks [--until collapse|0.05]
        [--tolerance 1e-8]

Reads both run folders' history.csv and prints, per column (strain, stress, work, energies,
porosity, plate gap), the largest difference over the output steps up to the first run's collapse
(its first stress peak, the first snap-through; dolfdens.studies.metrics.history_difference) or up
to a strain, relative to the column's largest value there. Exits 1 when a column differs by more
than --tolerance. After a snap-through the runs may part: round-off in the order of the ranks'
sums grows through an instability like any perturbation.
"""
from __future__ import annotations

import argparse
import pathlib
import sys

from dolfdens.outputs import run_folder
from dolfdens.studies import metrics


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("first", type=pathlib.Path)
    parser.add_argument("second", type=pathlib.Path)
    parser.add_argument("--until", default="collapse", help="'collapse' (default) or a radial strain")
    parser.add_argument("--tolerance", type=float, default=1e-8)
    args = parser.parse_args(argv)
    histories = [run_folder.run_history(folder) for folder in (args.first, args.second)]
    for folder, history in zip((args.first, args.second), histories):
        if not history:
            print(f"{folder}: no history.csv", file=sys.stderr)
            return 2
    steps, differences = metrics.history_difference(*histories, until=args.until)
    strain = histories[0]["strain"][steps - 1]
    print(f"{steps} output steps compared (to strain {strain:.4f}; until {args.until})")
    worst = 0.0
    for column, value in differences.items():
        print(f"  {column:<16} {value:.3e}")
        worst = max(worst, value)
    verdict = "agree" if worst <= args.tolerance else "differ"
    print(f"the runs {verdict} to {worst:.2e} (tolerance {args.tolerance:g})")
    return 0 if worst <= args.tolerance else 1


if __name__ == "__main__":
    sys.exit(main())
