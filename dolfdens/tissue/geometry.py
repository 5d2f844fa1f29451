"""The one tissue geometry format, shared by micrograph segmentation and in-silico growth (docs/theory.md §3).

A tissue is a set of tracheids inside one or more outlines. Each tracheid has a closed outer perimeter (the
skeleton boundary shrunk inward by the CML thickness) and a closed lumen perimeter, both given as
points sampled densely on closed smooth (periodic cubic spline) curves, counter-clockwise, in µm,
in tissue axes (x = T, y = R). The compound middle lamella (CML) fills the outlines outside the
tracheids' outer perimeters and outside the holes.

``outlines`` are disjoint simple polygons (a section cut in two by a ray that was removed has two);
``holes`` are voids inside them that are not lumens (a masked defect): free surfaces, part of the
outer boundary of the section.

On disk it is one JSON file (``geometry.json``), versioned::

    {"format": "dolfdens-tissue-geometry", "version": 1, "units": "um",
     "cml_thickness_um": 0.35, "pixel_size_um": 0.441 | null,
     "provenance": {...},
     "outlines": [[[x, y], ...], ...], "holes": [[[x, y], ...], ...],
     "tracheids": [{"id": 1, "outer": [[x, y], ...], "lumen": [[x, y], ...],
                    "wall_thickness_um": 2.1, "centroid": [x, y], "lumen_area_um2": 812.3,
                    "attributes": {...}}, ...]}

``wall_thickness_um`` is the skeleton-to-lumen thickness t_wall of docs/theory.md §2 (it includes the
tracheid's share t_CML of the middle lamella); ``lumen_area_um2`` and ``centroid`` are recomputed
from the lumen polygon when written, so they always agree with it.
"""
from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any

import numpy as np

from dolfdens.errors import InputError
from dolfdens.tissue import polygons

FORMAT_NAME = "dolfdens-tissue-geometry"
FORMAT_VERSION = 1
#: CML thickness per tracheid side, µm (docs/theory.md §2 layer table).
DEFAULT_CML_THICKNESS = 0.35


@dataclasses.dataclass
class Tracheid:
    """One tracheid: outer and lumen perimeters (µm, counter-clockwise) and its wall thickness (µm)."""

    id: int
    outer: np.ndarray
    lumen: np.ndarray
    wall_thickness: float
    attributes: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        self.id = int(self.id)
        self.outer = polygons.counter_clockwise(np.asarray(self.outer, dtype=float).reshape(-1, 2))
        self.lumen = polygons.counter_clockwise(np.asarray(self.lumen, dtype=float).reshape(-1, 2))
        self.wall_thickness = float(self.wall_thickness)

    @property
    def lumen_area(self) -> float:
        """Lumen area, µm²."""
        return polygons.area(self.lumen)

    @property
    def outer_area(self) -> float:
        """Area inside the outer perimeter (wall + lumen), µm²."""
        return polygons.area(self.outer)

    @property
    def wall_area(self) -> float:
        """Area of the tracheid's own wall (outer minus lumen), µm²."""
        return self.outer_area - self.lumen_area

    @property
    def centroid(self) -> np.ndarray:
        """Centroid of the lumen, µm (kept for cavities and analytics)."""
        return polygons.centroid(self.lumen)


def _polygon_list(curves) -> list[np.ndarray]:
    """One polygon (n, 2) or a list of them → a list of counter-clockwise (n, 2) arrays."""
    if isinstance(curves, np.ndarray) and curves.ndim == 2:
        curves = [curves]
    return [polygons.counter_clockwise(np.asarray(c, dtype=float).reshape(-1, 2)) for c in curves]


@dataclasses.dataclass
class TissueGeometry:
    """Tracheids inside outlines; the CML is the outlines minus the tracheids and the holes.

    ``outlines`` accepts one polygon or a list of them; it is stored as a list.
    """

    tracheids: list[Tracheid]
    outlines: list[np.ndarray]
    holes: list[np.ndarray] = dataclasses.field(default_factory=list)
    cml_thickness: float = DEFAULT_CML_THICKNESS
    pixel_size_um: float | None = None
    provenance: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        self.outlines = _polygon_list(self.outlines)
        self.holes = _polygon_list(self.holes)

    # ---------------------------------------------------------------- measures
    @property
    def ids(self) -> np.ndarray:
        return np.array([t.id for t in self.tracheids], dtype=int)

    @property
    def section_area(self) -> float:
        """Area inside the outlines less the holes, µm² (lumens included)."""
        return sum(map(polygons.area, self.outlines)) - sum(map(polygons.area, self.holes))

    @property
    def bounding_box(self) -> np.ndarray:
        """``[[x_min, y_min], [x_max, y_max]]`` of the outlines, µm."""
        points = np.vstack(self.outlines)
        return np.array([points.min(axis=0), points.max(axis=0)])

    @property
    def lumen_areas(self) -> np.ndarray:
        return np.array([t.lumen_area for t in self.tracheids])

    @property
    def wall_thicknesses(self) -> np.ndarray:
        return np.array([t.wall_thickness for t in self.tracheids])

    @property
    def porosity(self) -> float:
        """Σ lumen areas / section area (docs/theory.md §6)."""
        return float(self.lumen_areas.sum() / self.section_area)

    def tracheid(self, tracheid_id: int) -> Tracheid:
        for t in self.tracheids:
            if t.id == tracheid_id:
                return t
        raise KeyError(f"no tracheid with id {tracheid_id}")

    # ---------------------------------------------------------------- checks
    def check(self, min_wall_um: float = 0.0) -> None:
        """Fail loudly on geometry the mesher cannot use, naming the tracheid.

        Checks: unique positive ids; each outer and lumen curve is a simple closed polygon; the lumen
        lies inside the outer perimeter without touching it; no two tracheids overlap; every
        tracheid lies inside one outline and outside every hole; outlines are simple and disjoint;
        every wall is at least ``min_wall_um`` thick (µm).
        """
        ids = self.ids
        if len(ids) == 0:
            raise InputError("tissue geometry has no tracheids")
        if np.any(ids < 1) or len(set(ids.tolist())) != len(ids):
            raise InputError(f"tracheid ids must be unique and ≥ 1, got {sorted(ids.tolist())}")
        if not self.outlines:
            raise InputError("tissue geometry has no outline")
        for k, outline in enumerate(self.outlines):
            if not polygons.is_simple(outline):
                raise InputError(f"tissue outline {k} intersects itself")
            for m in range(k + 1, len(self.outlines)):
                other = self.outlines[m]
                if (polygons.curves_cross(outline, other) or polygons.contains_points(outline, other[:1]).any()
                        or polygons.contains_points(other, outline[:1]).any()):
                    raise InputError(f"tissue outlines {k} and {m} overlap")
        for k, hole in enumerate(self.holes):
            if not polygons.is_simple(hole) or not any(polygons.contains_points(o, hole).all() for o in self.outlines):
                raise InputError(f"hole {k} is not a simple polygon inside an outline")
        for t in self.tracheids:
            for name, curve in (("outer perimeter", t.outer), ("lumen perimeter", t.lumen)):
                if len(curve) < 3:
                    raise InputError(f"tracheid {t.id}: {name} has {len(curve)} points, a closed curve needs ≥ 3")
                if not polygons.is_simple(curve):
                    raise InputError(f"tracheid {t.id}: {name} intersects itself")
            if polygons.curves_cross(t.outer, t.lumen) or not polygons.contains_points(t.outer, t.lumen).all():
                raise InputError(f"tracheid {t.id}: lumen is not inside its outer perimeter")
            gap = polygons.distance_to_polygon(t.outer, t.lumen).min()
            if gap < min_wall_um:
                raise InputError(f"tracheid {t.id}: wall is {gap:.3g} µm thin at its thinnest, "
                                 f"below the {min_wall_um:.3g} µm the mesh can resolve")
            if not any(polygons.contains_points(o, t.outer).all() and not polygons.curves_cross(o, t.outer)
                       for o in self.outlines):
                raise InputError(f"tracheid {t.id}: outer perimeter is not inside a tissue outline")
            for k, hole in enumerate(self.holes):
                if polygons.curves_cross(hole, t.outer) or polygons.contains_points(t.outer, hole[:1]).any():
                    raise InputError(f"tracheid {t.id} overlaps hole {k}")
        boxes = np.array([[*t.outer.min(0), *t.outer.max(0)] for t in self.tracheids])
        for i, a in enumerate(self.tracheids):
            near = np.nonzero((boxes[i + 1:, 0] < boxes[i, 2]) & (boxes[i + 1:, 2] > boxes[i, 0])
                              & (boxes[i + 1:, 1] < boxes[i, 3]) & (boxes[i + 1:, 3] > boxes[i, 1]))[0] + i + 1
            for j in near:
                b = self.tracheids[j]
                if (polygons.curves_cross(a.outer, b.outer) or polygons.contains_points(a.outer, b.outer[:1]).any()
                        or polygons.contains_points(b.outer, a.outer[:1]).any()):
                    raise InputError(f"tracheids {a.id} and {b.id} overlap")

    # ---------------------------------------------------------------- I/O
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "units": "um",
            "cml_thickness_um": self.cml_thickness,
            "pixel_size_um": self.pixel_size_um,
            "provenance": self.provenance,
            "outlines": [np.round(o, 6).tolist() for o in self.outlines],
            "holes": [np.round(h, 6).tolist() for h in self.holes],
            "tracheids": [
                {"id": t.id, "outer": np.round(t.outer, 6).tolist(), "lumen": np.round(t.lumen, 6).tolist(),
                 "wall_thickness_um": t.wall_thickness, "centroid": t.centroid.round(6).tolist(),
                 "lumen_area_um2": round(t.lumen_area, 6), "attributes": t.attributes}
                for t in self.tracheids],
        }

    def save(self, path: str | pathlib.Path) -> pathlib.Path:
        """Write the geometry as JSON (``.json``); returns the path."""
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), indent=1))
        return path

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "geometry") -> "TissueGeometry":
        if data.get("format") != FORMAT_NAME:
            raise InputError(f"{source}: not a dolfdens tissue geometry (format {data.get('format')!r}, "
                             f"expected {FORMAT_NAME!r})")
        if data.get("version") != FORMAT_VERSION:
            raise InputError(f"{source}: geometry format version {data.get('version')!r} is not supported "
                             f"(this dolfdens reads version {FORMAT_VERSION})")
        try:
            tracheids = [Tracheid(t["id"], t["outer"], t["lumen"], t["wall_thickness_um"], t.get("attributes", {}))
                         for t in data["tracheids"]]
            return cls(tracheids, [np.asarray(o, dtype=float) for o in data["outlines"]],
                       [np.asarray(h, dtype=float) for h in data.get("holes", [])],
                       float(data.get("cml_thickness_um", DEFAULT_CML_THICKNESS)),
                       data.get("pixel_size_um"), data.get("provenance", {}))
        except (KeyError, TypeError, ValueError) as error:
            raise InputError(f"{source}: malformed tissue geometry ({error!r})") from None

    @classmethod
    def load(cls, path: str | pathlib.Path) -> "TissueGeometry":
        """Read a geometry written by :meth:`save`."""
        path = pathlib.Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"geometry file {str(path)!r} does not exist")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise InputError(f"{path}: not valid JSON ({error})") from None
        return cls.from_dict(data, str(path))
