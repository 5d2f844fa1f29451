"""Real data shipped with dolfdens: a conifer micrograph and spruce tracheid measurements.

Nobody on this project made them; ``README.md`` in this folder gives each file's provenance and
licence. The defaults, tests and demos read them through :func:`data_path`, so an installed
package finds them as well as a source checkout.
"""
from __future__ import annotations

import pathlib
from importlib import resources

#: A transverse light-microscopy section of conifer earlywood, 500 × 500 px RGB, 2.2675 px/µm.
MICROGRAPH = "conifer_earlywood_section.png"
#: 11 685 Norway spruce tracheids measured with ROXAS (lumen area, wall thickness, position).
MORPHOMETRY = "spruce_tracheid_morphometry.csv"
#: Pixel size of :data:`MICROGRAPH` (µm/px), from its source's metadata.
MICROGRAPH_PIXEL_SIZE_UM = 1 / 2.2675

FILES = (MICROGRAPH, MORPHOMETRY)


def data_path(name: str) -> pathlib.Path:
    """The file ``name`` (one of :data:`FILES`) of the package data, as a path on disk."""
    if name not in FILES:
        raise ValueError(f"no package data file {name!r}; there are {', '.join(FILES)}")
    # the package is installed as files (never zipped), so its resources are paths on disk
    return pathlib.Path(str(resources.files(__name__).joinpath(name)))
