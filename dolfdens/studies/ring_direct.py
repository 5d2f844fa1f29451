"""The series model of a growth ring (:mod:`dolfdens.studies.ring`) against the same ring crushed
directly: its zones found in the ring's own geometry, and the strain each zone takes in the direct
run at the pressures the model is asked about (docs/studies.md, "Growth rings").

**Zones of a grown ring.** A ring grown by ``dolfdens grow --ring`` carries no tissue label per cell
(its cell sizes follow the position-in-ring trend), so each tracheid is classed by Mork's index from
its lumen area, wall thickness and file width, as the calibration classes the measured cells
(:func:`dolfdens.tissue.morphometry.mork_index`: EW below 0.5, TW up to 1, LW from 1). Along each
radial file, cells sorted from the earlywood side, the file is split into three consecutive runs
EW, TW, LW (any may be empty) that disagree with the fewest cells' own classes; where two runs meet,
the level is the wall between the last cell of one and the first of the next. The ring's zone
bounds are the medians of those levels over the files: the zones are bands of the undeformed
section, the same for every file.

**Strain of a slab in the direct run.** In a deformed frame a level Y of the undeformed section has
moved by ū(Y): the radial displacement of the mesh nodes within ``band_um`` of Y (at least
``MIN_NODES`` of them: the nearest, when the band holds fewer) fitted by a straight line in their
undeformed height and taken at Y — the plain mean where they all lie at one height. The fit keeps
the levels at the section's bottom and top, whose bands reach to one side only, from being taken
at the band's middle. A slab between levels Y_a < Y_b has
the radial strain ε = (ū(Y_a) − ū(Y_b)) / (Y_b − Y_a), compression positive as in the loading
curves. Each zone is one slab, and for the profile it is also cut into thinner slabs of about one
cell.

**At a pressure.** The direct run carries pressure P at the first time its plate stress reaches it
(the same first-crossing rule as :meth:`dolfdens.studies.ring.TissueCurve.strain_at`); the slabs'
strains are interpolated linearly in time between the frames around that time. The ring's overall
strain is the plates' strain then.

Units: lengths µm, stress MPa, time s, strain a fraction.
"""
from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from dolfdens.errors import InputError
from dolfdens.outputs import run_folder
from dolfdens.studies.ring import Composition, TissueCurve, first_crossing, ring_profile
from dolfdens.studies.runs import run_geometry_path
from dolfdens.tissue import morphometry
from dolfdens.tissue.geometry import TissueGeometry

#: Half-height of the band of nodes whose mean displacement is a level's, µm.
DEFAULT_BAND_UM = 2.0
#: Fewest nodes a level's mean is taken over.
MIN_NODES = 8
#: Target thickness of the profile's slabs, µm (about one earlywood cell).
DEFAULT_SLAB_UM = 30.0
#: The two tables of a comparison (written and read as :mod:`dolfdens.studies.study_table` does a
#: study's), side by side; its figure is drawn from them alone.
COMPARISON_TABLE = "ring_direct.csv"
CURVES_TABLE = "ring_direct_curves.csv"
#: The cells of each zone of the ring beside those of the section each zone's curve came from.
CELLS_TABLE = "ring_direct_cells.csv"


@dataclasses.dataclass(frozen=True)
class RingZones:
    """Zones of a ring section found by Mork's index (module docstring).

    ``composition`` holds the zones (undeformed bounds, µm); ``classes`` each tracheid's own class
    (0, 1, 2 = EW, TW, LW, in the order of ``ids``); ``disagreement`` the fraction of tracheids
    whose own class differs from their zone's tissue.
    """

    composition: Composition
    ids: np.ndarray
    classes: np.ndarray
    disagreement: float


def file_widths(tracheids) -> np.ndarray:
    """Each tracheid's radial-file width (µm), which Mork's index needs: the grower's
    ``file_width_um`` attribute where it is recorded, else the tracheid's outer tangential extent."""
    return np.array([float(t.attributes.get("file_width_um", np.ptp(t.outer[:, 0]))) for t in tracheids])


def tracheid_classes(geometry: TissueGeometry) -> np.ndarray:
    """Mork class (0 = EW, 1 = TW, 2 = LW) of each tracheid, in the order of ``geometry.tracheids``
    (file widths from :func:`file_widths`)."""
    index = morphometry.mork_index(geometry.lumen_areas, geometry.wall_thicknesses, file_widths(geometry.tracheids))
    return morphometry.classify_mork(index)


def split_file(classes: np.ndarray) -> tuple[int, int, int]:
    """The split (i, j) of a file's classes (ordered from the earlywood side) into EW = [:i],
    TW = [i:j], LW = [j:] that disagrees with the fewest cells; returns (i, j, disagreeing cells).
    Ties go to the earliest split."""
    classes = np.asarray(classes, dtype=int)
    n = len(classes)
    # cells of class c among the first k, for k = 0..n
    before = np.vstack([np.concatenate([[0], np.cumsum(classes == c)]) for c in range(3)])
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    agree = before[0][i] + (before[1][j] - before[1][i]) + (before[2][n] - before[2][j])
    agree = np.where(j >= i, agree, -1)
    best = int(np.argmax(agree))  # first maximum in row-major order: the earliest split
    i_best, j_best = divmod(best, n + 1)
    return i_best, j_best, int(n - agree.flat[best])


def ring_zones(geometry: TissueGeometry) -> RingZones:
    """EW, TW and LW zones of a ring section from its tracheids' Mork classes (module docstring).

    Needs each tracheid's radial file (the ``file`` attribute a grown geometry records).
    """
    tracheids = geometry.tracheids
    if any("file" not in t.attributes for t in tracheids):
        missing = next(t.id for t in tracheids if "file" not in t.attributes)
        raise InputError(f"tracheid {missing} has no radial file (the 'file' attribute a grown geometry records): "
                         "the ring's zones are found file by file")
    classes = tracheid_classes(geometry)
    files = np.array([int(t.attributes["file"]) for t in tracheids])
    centre_y = np.array([t.centroid[1] for t in tracheids])
    bottom = np.array([t.outer[:, 1].min() for t in tracheids])
    top = np.array([t.outer[:, 1].max() for t in tracheids])
    box = geometry.bounding_box
    levels, disagreeing = [], 0
    for file in np.unique(files):
        cells = np.nonzero(files == file)[0]
        cells = cells[np.argsort(centre_y[cells])]
        i, j, wrong = split_file(classes[cells])
        disagreeing += wrong

        def meet(k: int) -> float:  # the wall between cell k-1 and cell k of the file
            if k == 0:
                return float(box[0, 1])
            if k == len(cells):
                return float(box[1, 1])
            return 0.5 * (top[cells[k - 1]] + bottom[cells[k]])

        levels.append((meet(i), meet(j)))
    first, second = np.median(np.array(levels), axis=0)
    bounds = np.array([box[0, 1], first, second, box[1, 1]])
    keep = np.diff(bounds) > 0
    composition = Composition(tuple(n for n, k in zip(morphometry.TISSUES, keep) if k), bounds[:-1][keep],
                              bounds[1:][keep])
    return RingZones(composition, geometry.ids, classes, disagreeing / len(tracheids))


def cell_statistics(geometry: TissueGeometry, cells: np.ndarray | None = None) -> dict:
    """What the series model takes for granted about a zone — that its cells are those of the
    section its curve came from — in numbers: of the tracheids ``cells`` (a boolean mask over
    ``geometry.tracheids``; all when None) the count, mean lumen area (µm²), mean wall thickness
    (µm), their lumen fraction Σ lumen area / Σ outer area (the CML between them left out, so that a
    band of a ring and a whole section are measured alike) and the median of Mork's index."""
    tracheids = geometry.tracheids
    chosen = np.ones(len(tracheids), dtype=bool) if cells is None else np.asarray(cells, dtype=bool)
    if chosen.shape != (len(tracheids),):
        raise ValueError(f"a mask of {chosen.shape} for {len(tracheids)} tracheids")
    picked = [t for t, keep in zip(tracheids, chosen) if keep]
    if not picked:
        nan = float("nan")
        return {"tracheids": 0, "lumen_area_um2": nan, "wall_thickness_um": nan, "lumen_fraction": nan,
                "mork_index": nan}
    lumen = np.array([t.lumen_area for t in picked])
    wall = np.array([t.wall_thickness for t in picked])
    return {"tracheids": len(picked), "lumen_area_um2": float(lumen.mean()), "wall_thickness_um": float(wall.mean()),
            "lumen_fraction": float(lumen.sum() / sum(t.outer_area for t in picked)),
            "mork_index": float(np.median(morphometry.mork_index(lumen, wall, file_widths(picked))))}


def zone_cells(geometry: TissueGeometry, composition: Composition, curves: dict[str, TissueCurve]) -> list[dict]:
    """Rows of :data:`CELLS_TABLE`: for each zone the :func:`cell_statistics` of the ring's tracheids
    whose lumen centre lies in it (``source`` = ring), and of the section its tissue's curve was
    run on (``source`` = curve; its geometry found through the run folder, and the row left out for
    a curve read from a CSV file)."""
    centre_y = np.array([t.centroid[1] for t in geometry.tracheids])
    # each tracheid in the zone its lumen centre lies in; those beyond the zones' ends (a given
    # composition need not span the section) in the first or the last zone
    zone_of = np.clip(np.searchsorted(np.asarray(composition.end_um), centre_y, side="right"),
                      0, len(composition.tissue) - 1)
    rows = []
    for k, tissue in enumerate(composition.tissue):
        start, end = composition.start_um[k], composition.end_um[k]
        inside = zone_of == k
        rows.append({"tissue": tissue, "source": "ring", "start_um": start, "end_um": end,
                     **cell_statistics(geometry, inside)})
        curve = curves.get(tissue)
        path = pathlib.Path(curve.source) if curve is not None and curve.source else None
        if path is not None and path.is_dir():
            try:
                section = TissueGeometry.load(run_geometry_path(path))
            except (OSError, InputError, ValueError):
                continue  # the curve's run folder no longer finds its tissue
            rows.append({"tissue": tissue, "source": "curve", "start_um": float("nan"), "end_um": float("nan"),
                         **cell_statistics(section)})
    return rows


def slab_levels(composition: Composition, slab_um: float = DEFAULT_SLAB_UM) -> tuple[np.ndarray, np.ndarray]:
    """Each zone cut into equal slabs of about ``slab_um`` (µm, at least one a zone): their bounds
    (levels, increasing) and the zone of each slab."""
    if not slab_um > 0:
        raise InputError(f"slab thickness {slab_um!r} µm must be positive")
    levels, zone = [composition.start_um[0]], []
    for k, (start, end) in enumerate(zip(composition.start_um, composition.end_um)):
        n = max(int(round((end - start) / slab_um)), 1)
        levels.extend(np.linspace(start, end, n + 1)[1:])
        zone.extend([k] * n)
    return np.array(levels), np.array(zone)


def level_nodes(reference_y: np.ndarray, levels: np.ndarray, band_um: float = DEFAULT_BAND_UM) -> list[np.ndarray]:
    """The nodes (indices) whose mean radial displacement stands for each level: those within
    ``band_um`` of it, or the ``MIN_NODES`` nearest when fewer lie there."""
    if not band_um > 0:
        raise InputError(f"band half-height {band_um!r} µm must be positive")
    reference_y = np.asarray(reference_y, dtype=float)
    if len(reference_y) < MIN_NODES:
        raise InputError(f"a ring section of {len(reference_y)} nodes is too small to measure slabs on")
    chosen = []
    for level in levels:
        distance = np.abs(reference_y - level)
        inside = np.nonzero(distance <= band_um)[0]
        chosen.append(inside if len(inside) >= MIN_NODES else np.argsort(distance, kind="stable")[:MIN_NODES])
    return chosen


def level_displacement(reference_y: np.ndarray, displacement_y: np.ndarray, level: float) -> float:
    """ū at ``level`` from the nodes given (undeformed heights and radial displacements, µm): their
    least-squares line taken at the level, or their mean when they lie at one height."""
    offset = reference_y - level
    spread = offset - offset.mean()
    variance = float(np.dot(spread, spread))
    if variance <= 1e-24 * max(1.0, level * level) * len(offset):
        return float(np.mean(displacement_y))
    slope = float(np.dot(spread, displacement_y - displacement_y.mean())) / variance
    return float(displacement_y.mean() - slope * offset.mean())


def slab_strains(reference_y: np.ndarray, displacement_y: np.ndarray, levels: np.ndarray,
                 nodes: list[np.ndarray]) -> np.ndarray:
    """Radial strain of each slab between consecutive ``levels`` (µm) for one frame's radial
    displacement (µm per node; undeformed heights ``reference_y``), the levels' ``nodes`` from
    :func:`level_nodes`; compression positive."""
    moved = np.array([level_displacement(reference_y[n], displacement_y[n], level) for n, level in zip(nodes, levels)])
    return (moved[:-1] - moved[1:]) / np.diff(levels)


@dataclasses.dataclass(frozen=True)
class DirectRun:
    """A direct ring run: its history (time s, plate strain, plate stress MPa) and the strain of
    each slab between ``levels`` (µm) in each deformed frame (frames × slabs)."""

    folder: pathlib.Path
    time_s: np.ndarray
    strain: np.ndarray
    stress_mpa: np.ndarray
    frame_time_s: np.ndarray
    levels: np.ndarray
    slab_strain: np.ndarray

    def time_at(self, pressure_mpa: float) -> float:
        """First time (s) the plate stress reaches ``pressure_mpa`` (MPa), NaN if it never does."""
        return first_crossing(self.time_s, self.stress_mpa, pressure_mpa)

    def at(self, pressure_mpa: float) -> tuple[float, float, np.ndarray]:
        """(time s, plates' strain, each slab's strain) at the first time the run carries the pressure;
        NaN when it never does or the frames do not reach that time."""
        time = self.time_at(pressure_mpa)
        if not np.isfinite(time) or time > self.frame_time_s[-1] * (1 + 1e-12):
            return time, float("nan"), np.full(self.slab_strain.shape[1], np.nan)
        slabs = np.array([np.interp(time, self.frame_time_s, column) for column in self.slab_strain.T])
        return time, float(np.interp(time, self.time_s, self.strain)), slabs


def read_direct_run(folder: str | pathlib.Path, levels: np.ndarray, band_um: float = DEFAULT_BAND_UM) -> DirectRun:
    """Slab strains between ``levels`` (µm, undeformed) in every frame of a P1 run folder's
    ``fields.h5``, with its history."""
    import h5py

    files = run_folder.RunFolder(folder)
    history = run_folder.run_history(files.path)
    if len(history.get("time_s", [])) < 2 or "stress_MPa" not in history:
        raise InputError(f"{files.path}: no history with the plate stress (a P1 ring run writes history.csv)")
    if not files.fields_data.is_file():
        raise InputError(f"{files.path} has no {files.fields_data.name}: the direct ring needs its deformed frames")
    with h5py.File(files.fields_data, "r") as h5:
        names = sorted(k for k in h5 if k.startswith("frame"))
        if len(names) < 2:
            raise InputError(f"{files.fields_data} holds {len(names)} frame(s); at least two are needed")
        first = h5[names[0]]
        reference_y = first["geometry"][()][:, 1] - first["displacement"][()][:, 1]
        nodes = level_nodes(reference_y, levels, band_um)
        times, strains = [], []
        for name in names:
            times.append(float(h5[name].attrs["time"]))
            strains.append(slab_strains(reference_y, h5[name]["displacement"][()][:, 1], levels, nodes))
    return DirectRun(files.path, history["time_s"], history["strain"], history["stress_MPa"], np.array(times),
                     np.asarray(levels, dtype=float), np.array(strains))


def compare(curves: dict[str, TissueCurve], composition: Composition, direct: DirectRun, slab_zone: np.ndarray,
            pressures) -> list[dict]:
    """Rows of the comparison table at each pressure (MPa): per zone and per slab the series
    model's strain and the direct run's, and the ring as a whole (``kind`` = zone, slab, ring)."""
    if len(slab_zone) != direct.slab_strain.shape[1]:
        raise InputError("the direct run's slabs do not belong to this composition")
    rows = []
    zone_levels = np.concatenate([[composition.start_um[0]], composition.end_um])
    for pressure in pressures:
        model = ring_profile(curves, composition, pressure)
        time, plates, slabs = direct.at(pressure)
        # a zone's strain from its slabs: thickness-weighted, i.e. the displacement across the zone
        thickness = np.diff(direct.levels)
        for k, tissue in enumerate(composition.tissue):
            mine = slab_zone == k
            rows.append({"pressure_MPa": pressure, "kind": "zone", "index": k, "tissue": tissue,
                         "start_um": zone_levels[k], "end_um": zone_levels[k + 1], "model_strain": model.strain[k],
                         "direct_strain": float(np.sum(slabs[mine] * thickness[mine]) / np.sum(thickness[mine])),
                         "time_s": time})
        for s, k in enumerate(slab_zone):
            rows.append({"pressure_MPa": pressure, "kind": "slab", "index": s, "tissue": composition.tissue[k],
                         "start_um": direct.levels[s], "end_um": direct.levels[s + 1],
                         "model_strain": model.strain[k], "direct_strain": slabs[s], "time_s": time})
        rows.append({"pressure_MPa": pressure, "kind": "ring", "index": 0, "tissue": "ring",
                     "start_um": zone_levels[0], "end_um": zone_levels[-1], "model_strain": model.overall_strain,
                     "direct_strain": plates, "time_s": time})
    return rows


def ring_curves(curves: dict[str, TissueCurve], composition: Composition, direct: DirectRun,
                count: int = 200) -> list[dict]:
    """The ring's loading curve twice: the direct run's history, and the series model's overall
    strain at ``count`` pressures up to the direct run's highest stress (``source`` = direct, model)."""
    rows = [{"source": "direct", "strain": e, "stress_MPa": s} for e, s in zip(direct.strain, direct.stress_mpa)]
    for pressure in np.linspace(0.0, float(np.max(direct.stress_mpa)), count)[1:]:
        rows.append({"source": "model", "strain": ring_profile(curves, composition, pressure).overall_strain,
                     "stress_MPa": pressure})
    return rows


def direct_comparison(folder: str | pathlib.Path, curves: dict[str, TissueCurve], pressures,
                      composition: Composition | None = None, band_um: float = DEFAULT_BAND_UM,
                      slab_um: float = DEFAULT_SLAB_UM) -> tuple[list[dict], list[dict], RingZones | None, list[dict]]:
    """The comparison of a direct ring run folder against the series model of ``curves``: the
    tables' rows (:func:`compare`, :func:`ring_curves`), the zones found in the run's geometry
    (None when ``composition`` is given) and the zones' cells beside the curves' (:func:`zone_cells`)."""
    try:
        geometry = TissueGeometry.load(run_geometry_path(folder))
    except (OSError, InputError, ValueError):
        if composition is None:  # the zones come from the run's tissue
            raise
        geometry = None  # zones given: the cells are compared only if the run's tissue is still found
    zones = None
    if composition is None:
        zones = ring_zones(geometry)
        composition = zones.composition
    levels, slab_zone = slab_levels(composition, slab_um)
    direct = read_direct_run(folder, levels, band_um)
    cells = zone_cells(geometry, composition, curves) if geometry is not None else []
    return (compare(curves, composition, direct, slab_zone, pressures), ring_curves(curves, composition, direct),
            zones, cells)
