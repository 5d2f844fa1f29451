"""The effective stiffness of a tissue over the study's grid of moisture contents and lignin factors."""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Sequence

import numpy as np

from dolfdens import units
from dolfdens.homogenization.results import STIFFNESS_KEYS, EffectiveStiffness
from dolfdens.homogenization.tissue import check_window_options, estimate_boundary, tissue_homogenizer
from dolfdens.model import materials

#: Moisture contents and lignin factors of the study's table (docs/theory.md §6), for :func:`sweep_tissue`.
STUDY_MOISTURES = (0.0, 0.06, 0.12, 0.18, 0.24, 0.30)
STUDY_REDS = (0.2, 0.4, 0.6, 0.8, 1.0)


@dataclasses.dataclass
class Sweep:
    """Effective stiffness over a grid of moisture contents and lignin factors.

    ``results[i][j]`` is at ``reds[i]``, ``moistures[j]``; ``reference`` is the dry intact state
    (ω = 0, red = 1) every value is normalised by.
    """

    moistures: tuple[float, ...]
    reds: tuple[float, ...]
    results: list[list[EffectiveStiffness]]
    reference: EffectiveStiffness
    name: str = ""

    def values(self, key: str) -> np.ndarray:
        """(n_red, n_moisture) values of a :meth:`EffectiveStiffness.summary` key (GPa for stiffnesses)."""
        return np.array([[r.summary()[key] for r in row] for row in self.results])

    def normalised(self, key: str) -> np.ndarray:
        """:meth:`values` divided by the dry intact value."""
        return self.values(key) / self.reference.summary()[key]

    def summary(self) -> dict:
        keys = (*STIFFNESS_KEYS, "nu_TR", "nu_RT")
        return {"mesh": self.name, "moisture": list(self.moistures), "red": list(self.reds),
                "reference": self.reference.summary(), "unit": "GPa",
                "normalised": {k: self.normalised(k).tolist() for k in keys},
                "values": {k: self.values(k).tolist() for k in keys},
                "porosity": self.reference.porosity}


def sweep_tissue(tissue, moistures: Sequence[float] = STUDY_MOISTURES, reds: Sequence[float] = STUDY_REDS,
                 params=None, progress=None, **options) -> Sweep:
    """Effective stiffness on the grid ``reds`` × ``moistures`` (mass fractions), normalised by dry intact.

    One homogenizer is reused: only the stiffness values change between grid points, so the forms
    are compiled once.
    """
    from dolfdens.model.tissue import cell_stiffness

    moistures, reds = tuple(float(m) for m in moistures), tuple(float(r) for r in reds)
    for m in moistures:
        units.check_moisture(m)
    for r in reds:
        units.check_red(r)
    if options.get("boundary") == "estimate":
        options = dict(options, boundary=estimate_boundary(tissue))
    if options.get("boundary") == "window":
        # the section is framed and meshed once; only its cells' stiffness changes between points
        from dolfdens.homogenization.window import frame_tissue, section_stiffness, window_estimate

        check_window_options(options)
        section = frame_tissue(tissue, 0.0, 1.0, params)

        def at(moisture: float, red: float) -> EffectiveStiffness:
            section.section_stiffness = section_stiffness(section, moisture, red, params)
            return window_estimate(section, linear=options.get("linear"),
                                   area_basis=options.get("area_basis", "section"))
    else:
        homogenizer = tissue_homogenizer(tissue, 0.0, 1.0, params, **options)
        stiffness = homogenizer.stiffness

        def at(moisture: float, red: float) -> EffectiveStiffness:
            materials.assign_stiffness(stiffness, cell_stiffness(tissue, moisture, red, params))
            return homogenizer.compute()

    reference = at(0.0, 1.0)
    results = []
    done = 0
    for red in reds:
        row = []
        for moisture in moistures:
            row.append(reference if (moisture == 0.0 and red == 1.0) else at(moisture, red))
            done += 1
            if progress is not None:
                progress.update(done)
        results.append(row)
    return Sweep(moistures, reds, results, reference, name=pathlib.Path(str(tissue.path)).name)
