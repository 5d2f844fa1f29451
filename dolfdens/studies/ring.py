"""Growth-ring densification: EW, TW and LW zones in series under one uniform pressure (docs/studies.md).

A growth ring pressed radially is a stack of tissue zones along R; in series every zone carries the
same radial stress, so under a press pressure P each zone i takes the strain ε_i at which its own
loading curve reaches P, and the ring as a whole the thickness-weighted mean

    ε_ring = Σ h_i ε_i / Σ h_i.

**Strain at a pressure.** The loading curve σ(ε) of a tissue (a P1 run's engineering stress against
radial strain) need not be monotone: a collapse peak is followed by a softer plateau. Under a
pressure that rises from zero, a zone sits on its curve until the stress first reaches P, so ε(P)
is the *first crossing*: the smallest strain where σ(ε) ≥ P, interpolated linearly between the
two samples around it. (A pressure above a collapse peak therefore snaps the zone through to the
next rising branch, as a crushed foam does.) A pressure the curve never reaches gives NaN: the run
stopped before that tissue could carry it.

**Density.** A zone of porosity φ₀ (lumen area over section area, the run's initial porosity) has
the density ρ₀ = ρ_wall (1 − φ₀) with ρ_wall the wall density (1500 kg/m³, docs/running.md); compressed
radially at constant tangential width its mass stays and its thickness falls by (1 − ε), so
ρ = ρ₀ / (1 − ε). The ring's mean density is Σ h_i ρ₀,i / Σ h_i (1 − ε_i).

Units: lengths µm, stress MPa, density kg/m³, strain a fraction.
"""
from __future__ import annotations

import csv
import dataclasses
import pathlib

import numpy as np

from dolfdens.errors import InputError
from dolfdens.outputs import run_folder
from dolfdens.studies.runs import run_tissue

#: Wall density when a curve does not say (the run files' default, docs/running.md), kg/m³.
WALL_DENSITY_KG_M3 = 1500.0
#: Ring width used when the composition is given as fractions only, µm.
DEFAULT_RING_WIDTH_UM = 1000.0


@dataclasses.dataclass(frozen=True)
class TissueCurve:
    """A tissue's loading curve: radial strain (fraction), engineering stress (MPa), initial porosity."""

    name: str
    strain: np.ndarray
    stress: np.ndarray
    initial_porosity: float
    wall_density_kg_m3: float = WALL_DENSITY_KG_M3
    source: str = ""

    def __post_init__(self):
        strain = np.asarray(self.strain, dtype=float)
        stress = np.asarray(self.stress, dtype=float)
        if strain.ndim != 1 or strain.shape != stress.shape or len(strain) < 2:
            raise InputError(f"curve {self.name}: strain and stress must be two lists of one length ≥ 2")
        keep = np.isfinite(strain) & np.isfinite(stress)
        strain, stress = strain[keep], stress[keep]
        if np.any(np.diff(strain) < 0):
            raise InputError(f"curve {self.name} ({self.source}): the strain must not decrease along the curve")
        if not 0.0 <= self.initial_porosity < 1.0:
            raise InputError(f"curve {self.name}: initial porosity {self.initial_porosity!r} must lie in [0, 1)")
        object.__setattr__(self, "strain", strain)
        object.__setattr__(self, "stress", stress)

    @property
    def initial_density_kg_m3(self) -> float:
        """ρ₀ = ρ_wall (1 − φ₀), kg/m³."""
        return self.wall_density_kg_m3 * (1.0 - self.initial_porosity)

    @property
    def max_stress(self) -> float:
        return float(self.stress.max())

    def strain_at(self, pressure_mpa: float) -> float:
        """First strain where the curve reaches ``pressure_mpa`` (MPa); 0 for P ≤ 0; NaN if never."""
        if pressure_mpa <= 0.0:
            return 0.0
        return first_crossing(self.strain, self.stress, pressure_mpa)


def first_crossing(x: np.ndarray, y: np.ndarray, level: float) -> float:
    """The first x at which the sampled y(x) reaches ``level`` (linear between the two samples
    around it; x[0] when y starts there); NaN when it never does."""
    reached = np.nonzero(y >= level)[0]
    if len(reached) == 0:
        return float("nan")
    k = int(reached[0])
    if k == 0:
        return float(x[0])
    w = (level - y[k - 1]) / (y[k] - y[k - 1])
    return float(x[k - 1] + w * (x[k] - x[k - 1]))


def curve_from_run(folder: str | pathlib.Path, name: str | None = None) -> TissueCurve:
    """The loading curve of a P1/P2 run folder (history.csv), its initial porosity and wall density
    (summary.json). ``name`` defaults to the tissue of the run's geometry."""
    files = run_folder.RunFolder(folder)
    folder = files.path
    if not files.history.is_file():
        raise FileNotFoundError(f"{folder} has no history.csv (not a run folder?)")
    history = run_folder.read_history(files.history)
    if "stress_MPa" not in history or not np.any(history["stress_MPa"] != 0):
        raise InputError(f"{folder}: the run has no plate stress (a P3 run cannot give a loading curve)")
    summary = run_folder.read_summary(files.summary)
    if summary is None:
        raise FileNotFoundError(f"{folder} has no readable summary.json (the initial porosity comes from it)")
    porosity = float(summary["mesh"]["initial_porosity"])
    density = float(summary.get("inputs", {}).get("material", {}).get("density_kg_m3", WALL_DENSITY_KG_M3))
    if name is None:
        name = run_tissue(folder)
    return TissueCurve(name, history["strain"], history["stress_MPa"], porosity, density, str(folder))


def curves_from_folder(folder: str | pathlib.Path) -> dict[str, TissueCurve]:
    """The loading curves of the finished runs in a study folder (or of the run folder itself), by
    tissue type (:func:`dolfdens.studies.runs.run_tissue`).

    Runs that cannot give a curve (P3 runs without plate stress) are passed over.

    Raises
    ------
    InputError
        When two finished runs have the same tissue type, or no finished run gives a curve.
    """
    folder = pathlib.Path(folder)
    found: dict[str, list] = {}
    for run in run_folder.find_runs(folder):
        if run_folder.run_status(run)[0] != run_folder.FINISHED:
            continue
        try:
            curve = curve_from_run(run)
        except InputError:
            continue
        found.setdefault(curve.name, []).append(curve)
    curves = {}
    for name, options in found.items():
        if len(options) > 1:
            raise InputError(f"{folder} has {len(options)} finished {name} runs ({', '.join(c.source for c in options)}): "
                             f"name one per tissue with --curves {name}=RUN_DIR")
        curves[name] = options[0]
    if not curves:
        raise InputError(f"{folder}: no finished run with a stress–strain curve")
    return curves


def curve_from_csv(path: str | pathlib.Path, name: str, initial_porosity: float,
                   wall_density_kg_m3: float = WALL_DENSITY_KG_M3) -> TissueCurve:
    """A curve from a CSV with the columns ``strain`` and ``stress_MPa`` (a history.csv will do)."""
    data = run_folder.read_history(path)
    if "strain" not in data or "stress_MPa" not in data:
        raise InputError(f"{path}: a curve file needs the columns strain and stress_MPa, has {', '.join(data)}")
    return TissueCurve(name, data["strain"], data["stress_MPa"], initial_porosity, wall_density_kg_m3, str(path))


@dataclasses.dataclass(frozen=True)
class Composition:
    """Zones across the ring from its inner (earlywood) side, each of one tissue: names and bounds (µm)."""

    tissue: tuple[str, ...]
    start_um: np.ndarray
    end_um: np.ndarray

    def __post_init__(self):
        start = np.asarray(self.start_um, dtype=float)
        end = np.asarray(self.end_um, dtype=float)
        if len(self.tissue) == 0 or start.shape != (len(self.tissue),) or end.shape != start.shape:
            raise InputError("a ring composition needs at least one zone, each with a tissue, a start and an end")
        if np.any(~(end > start)):
            k = int(np.argmax(~(end > start)))
            raise InputError(f"ring zone {k} ({self.tissue[k]}) ends at {end[k]:g} µm, not after its start {start[k]:g} µm")
        object.__setattr__(self, "start_um", start)
        object.__setattr__(self, "end_um", end)

    @property
    def thickness_um(self) -> np.ndarray:
        return self.end_um - self.start_um

    @classmethod
    def from_fractions(cls, fractions: dict[str, float], width_um: float = DEFAULT_RING_WIDTH_UM) -> "Composition":
        """Zones in the order given (EW, TW, LW as a ring grows), thickness fraction × ring width (µm)."""
        if not fractions:
            raise InputError("a ring composition needs at least one tissue fraction")
        values = np.array([float(v) for v in fractions.values()])
        if np.any(values < 0) or not abs(values.sum() - 1.0) <= 1e-6:
            raise InputError(f"ring fractions {fractions} must be ≥ 0 and add up to 1 (they add up to {values.sum():g})")
        if not width_um > 0:
            raise InputError(f"ring width {width_um!r} µm must be positive")
        keep = values > 0
        names = tuple(n for n, k in zip(fractions, keep) if k)
        edges = np.concatenate([[0.0], np.cumsum(values[keep])]) * width_um
        return cls(names, edges[:-1], edges[1:])

    @classmethod
    def from_profile(cls, positions_um: np.ndarray, fractions: dict[str, np.ndarray]) -> "Composition":
        """A sampled radial profile: at each position (µm, increasing) the local fraction of each tissue.

        Each sample stands for the slab between the midpoints to its neighbours (the first and the
        last reach as far out as their inner neighbour's midpoint is in); inside a slab the tissues
        are again in series, split in the order given in proportion to their fractions.
        """
        x = np.asarray(positions_um, dtype=float)
        if x.ndim != 1 or len(x) < 2 or np.any(np.diff(x) <= 0):
            raise InputError("a ring profile needs at least two strictly increasing positions")
        table = np.column_stack([np.asarray(v, dtype=float) for v in fractions.values()])
        if table.shape[0] != len(x):
            raise InputError("every tissue column of a ring profile needs one value per position")
        if np.any(table < 0) or np.any(np.abs(table.sum(axis=1) - 1.0) > 1e-6):
            bad = int(np.argmax(np.any(table < 0, axis=1) | (np.abs(table.sum(axis=1) - 1.0) > 1e-6)))
            raise InputError(f"ring profile at {x[bad]:g} µm: fractions {table[bad].tolist()} must be ≥ 0 and add up to 1")
        mid = 0.5 * (x[1:] + x[:-1])
        edges = np.concatenate([[x[0] - (mid[0] - x[0])], mid, [x[-1] + (x[-1] - mid[-1])]])
        names, starts, ends = [], [], []
        for k in range(len(x)):
            position = edges[k]
            for name, fraction in zip(fractions, table[k]):
                if fraction <= 0:
                    continue
                size = fraction * (edges[k + 1] - edges[k])
                names.append(name)
                starts.append(position)
                ends.append(position + size)
                position += size
        return cls(tuple(names), np.array(starts), np.array(ends))


@dataclasses.dataclass(frozen=True)
class RingProfile:
    """Zones of a ring under one pressure: strain, density before and after, deformed bounds (µm)."""

    pressure_mpa: float
    tissue: tuple[str, ...]
    start_um: np.ndarray
    end_um: np.ndarray
    strain: np.ndarray
    initial_density_kg_m3: np.ndarray
    density_kg_m3: np.ndarray
    deformed_start_um: np.ndarray
    deformed_end_um: np.ndarray
    overall_strain: float
    initial_mean_density_kg_m3: float
    mean_density_kg_m3: float
    unreached: tuple[str, ...]  # tissues whose curve never reaches the pressure

    def rows(self) -> list[dict]:
        return [{"pressure_MPa": self.pressure_mpa, "zone": k, "tissue": t, "start_um": self.start_um[k],
                 "end_um": self.end_um[k], "strain": self.strain[k],
                 "initial_density_kg_m3": self.initial_density_kg_m3[k], "density_kg_m3": self.density_kg_m3[k],
                 "deformed_start_um": self.deformed_start_um[k], "deformed_end_um": self.deformed_end_um[k]}
                for k, t in enumerate(self.tissue)]


def ring_profile(curves: dict[str, TissueCurve], composition: Composition, pressure_mpa: float) -> RingProfile:
    """The zones of ``composition`` in series under ``pressure_mpa`` (MPa); see the module docstring."""
    missing = sorted(set(composition.tissue) - set(curves))
    if missing:
        raise InputError(f"the ring has zones of {', '.join(missing)} but no curve for them (curves: {', '.join(curves)})")
    h = composition.thickness_um
    per_tissue = {name: curves[name].strain_at(pressure_mpa) for name in set(composition.tissue)}
    strain = np.array([per_tissue[t] for t in composition.tissue])
    rho0 = np.array([curves[t].initial_density_kg_m3 for t in composition.tissue])
    rho = rho0 / (1.0 - strain)
    deformed = h * (1.0 - strain)
    ends = composition.start_um[0] + np.cumsum(deformed)
    starts = np.concatenate([[composition.start_um[0]], ends[:-1]])
    overall = float(np.sum(h * strain) / np.sum(h))
    unreached = tuple(sorted(t for t, s in per_tissue.items() if not np.isfinite(s)))
    return RingProfile(pressure_mpa=float(pressure_mpa), tissue=composition.tissue, start_um=composition.start_um,
                       end_um=composition.end_um, strain=strain, initial_density_kg_m3=rho0, density_kg_m3=rho,
                       deformed_start_um=starts, deformed_end_um=ends, overall_strain=overall,
                       initial_mean_density_kg_m3=float(np.sum(h * rho0) / np.sum(h)),
                       mean_density_kg_m3=float(np.sum(h * rho0) / np.sum(deformed)), unreached=unreached)


def read_composition(path: str | pathlib.Path) -> Composition:
    """A composition CSV: either zones (``start_um, end_um, tissue``) or a sampled profile
    (``position_um`` and one fraction column per tissue, e.g. ``EW, TW, LW``)."""
    path = pathlib.Path(path)
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise InputError(f"{path}: no rows")
    columns = list(rows[0])
    try:
        if {"start_um", "end_um", "tissue"} <= set(columns):
            return Composition(tuple(r["tissue"].strip() for r in rows), np.array([float(r["start_um"]) for r in rows]),
                               np.array([float(r["end_um"]) for r in rows]))
        if "position_um" in columns:
            tissues = [c for c in columns if c != "position_um"]
            return Composition.from_profile(np.array([float(r["position_um"]) for r in rows]),
                                            {t: np.array([float(r[t]) for r in rows]) for t in tissues})
    except ValueError as error:
        raise InputError(f"{path}: {error}") from None
    raise InputError(f"{path}: expected the columns start_um, end_um, tissue (zones) or position_um and one "
                     f"fraction column per tissue (profile); got {', '.join(columns)}")


def write_profiles(profiles: list[RingProfile], path: str | pathlib.Path) -> pathlib.Path:
    """All zones of all pressures as one CSV."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = [row for p in profiles for row in p.rows()]
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path
