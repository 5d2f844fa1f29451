"""What a study reads off one run's history: work, stress and porosity at a strain, the plateau.

All functions take plain arrays of the run's history (``history.csv``, docs/running.md): radial strain ε_R
(fraction), engineering stress σ_R (MPa), external work (pJ per µm of depth), porosity (fraction).

Plateau (the definition written down in docs/studies.md)
--------------------------------------------------------
A crushed cellular solid shows an elastic rise, often a collapse peak, a collapse plateau and
densification stiffening (Gibson & Ashby, *Cellular Solids*, 2nd ed., §5.3). From the stress–strain
curve, after removing dynamic ripple with a running median:

1. **Collapse** ε_c, σ_c: the first local stress maximum that the stress then falls below by more
   than ``drop`` (default 2 %) of it — the first cells buckling. Without such a peak: the first strain
   where the tangent modulus falls below ``knee`` (default 10 %) of its largest value up to that
   strain (a knee, as when walls yield gradually); the densification that follows may be stiffer
   than the elastic rise, and a curve that never softens that much has no collapse.
2. **Plateau start** ε_y: after a collapse peak, the bottom of the drop that follows it (the lowest
   stress before the curve rises again by ``drop`` of the peak stress), so that the overshoot of the peak is not counted in the plateau;
   after a knee, the knee itself.
3. **Densification onset** ε_d: the strain where the energy-absorption efficiency
   η(ε) = ∫₀^ε σ dε / σ(ε) is largest beyond ε_y (Avalle, Belingardi & Montanini, Int. J. Impact
   Eng. 25, 2001; Li, Mines & Birch, Int. J. Solids Struct. 43, 2006). While the stress stays flat η
   grows; once the stress rises faster than the absorbed energy η falls. If the run ends before
   that, ε_d is the last strain and ``densified`` is False.
4. **Plateau stress** σ_pl = ∫_{ε_y}^{ε_d} σ dε / (ε_d − ε_y), the mean stress over the plateau.
5. There **is** a plateau when it spans at least ``min_width`` of strain (default 0.05) and the
   stress on it stays within ±``band`` (default 25 %) of its median; otherwise no plateau stress
   is reported (NaN), while ε_c, σ_c, ε_y and ε_d still are.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from dolfdens.errors import InputError
from dolfdens.protocols.config import reaches_strain


def _reachable_target(strain: np.ndarray, target: float) -> float | None:
    """``target``, or the run's last strain when it ends a trace short of it; None if not reached."""
    last = float(strain.max())
    if target <= last:
        return target
    return last if reaches_strain(last, target) else None


def value_at_strain(strain: np.ndarray, values: np.ndarray, target: float) -> float:
    """Linear interpolation of ``values`` at radial strain ``target`` (fraction).

    The strain history must be non-decreasing where it is used (P1, P2: the plates close). NaN when
    the run did not reach ``target`` (it ended or aborted earlier) or ``target`` is below its start.
    """
    strain = np.asarray(strain, dtype=float)
    values = np.asarray(values, dtype=float)
    if strain.shape != values.shape:
        raise InputError(f"strain and values differ in length ({len(strain)} and {len(values)})")
    if len(strain) == 0 or not strain[0] <= target:
        return float("nan")
    target = _reachable_target(strain, target)
    if target is None:
        return float("nan")
    # the first pass of the target: beyond it a P3 strain may wander back
    k = int(np.argmax(strain >= target))
    if k == 0 or strain[k] == target:
        return float(values[k])
    s0, s1 = strain[k - 1], strain[k]
    w = (target - s0) / (s1 - s0)
    return float((1 - w) * values[k - 1] + w * values[k])


def work_to_strain(strain: np.ndarray, work: np.ndarray, target: float) -> float:
    """External work (pJ per µm of depth) done up to radial strain ``target``; NaN if not reached."""
    return value_at_strain(strain, work, target)


def work_from_stress(strain: np.ndarray, stress: np.ndarray, width_um: float, height_um: float,
                     target: float) -> float:
    """Work of the plate force up to ``target`` from the stress curve: w·h·∫σ dε (pJ per µm of depth).

    σ_R = F / w and ε_R = gap change / h, so F d(gap) = w h σ dε (width w, height h in µm, σ in MPa).
    A check on the solver's external work, which also counts the tangential tie of the plates.
    """
    strain = np.asarray(strain, dtype=float)
    stress = np.asarray(stress, dtype=float)
    target = _reachable_target(strain, target) if len(strain) else None
    if target is None:
        return float("nan")
    k = int(np.argmax(strain >= target))
    s = np.append(strain[:k], target)
    y = np.append(stress[:k], value_at_strain(strain, stress, target))
    return float(width_um * height_um * np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(s)))


def running_median(values: np.ndarray, window: int) -> np.ndarray:
    """Median over a centred window of ``window`` samples (odd; shrinks at the ends)."""
    values = np.asarray(values, dtype=float)
    half = max(int(window) // 2, 0)
    if half == 0 or len(values) < 3:
        return values.copy()
    padded = np.pad(values, half, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return np.median(windows, axis=1)


@dataclasses.dataclass(frozen=True)
class Plateau:
    """Result of :func:`plateau` (strains are fractions, stresses MPa; module docstring).

    ``found`` says whether the curve has a plateau; ``stress`` is NaN when it has none.
    ``collapse_strain``/``collapse_stress`` and ``collapse_kind`` ("peak" or "knee") locate the
    collapse, ``start`` and ``end`` the plateau (ε_y, ε_d); they are reported whenever a collapse
    exists. ``densified`` says whether the curve reached densification (the efficiency had its
    maximum before the last point); ``spread`` is the largest |σ − median| / median on the plateau.
    """

    found: bool
    stress: float
    collapse_strain: float
    collapse_stress: float
    collapse_kind: str
    start: float
    end: float
    densified: bool
    spread: float


NO_PLATEAU = Plateau(False, float("nan"), float("nan"), float("nan"), "", float("nan"), float("nan"), False,
                     float("nan"))


def collapse_onset(strain: np.ndarray, stress: np.ndarray, drop: float = 0.02, knee: float = 0.1) -> tuple[int, str]:
    """Index of the collapse and how it was found ("peak", "knee"); (-1, "") when none."""
    n = len(stress)
    if n < 3:
        return -1, ""
    peak = 0
    for k in range(1, n):
        if stress[k] > stress[peak]:
            peak = k
        elif stress[peak] > 0 and stress[k] < (1.0 - drop) * stress[peak]:
            return peak, "peak"
    tangent = np.gradient(stress, strain)
    # against the stiffest tangent so far, not over the whole curve: the densification at the end
    # can be stiffer than the elastic rise, and the knee lies before it
    stiffest_so_far = np.maximum.accumulate(tangent)
    soft = np.nonzero((stiffest_so_far > 0) & (tangent < knee * stiffest_so_far))[0]
    if len(soft) == 0:
        return -1, ""
    return int(soft[0]), "knee"


def _trough_after(stress: np.ndarray, peak: int, drop: float) -> int:
    """The bottom of the drop after ``peak``: the lowest stress before the curve has risen again by
    ``drop`` of the peak stress above it (so that ripple on the way down does not end the drop)."""
    low = peak
    for k in range(peak + 1, len(stress)):
        if stress[k] < stress[low]:
            low = k
        elif stress[k] > stress[low] + drop * stress[peak]:
            break
    return low


def plateau(strain: np.ndarray, stress: np.ndarray, drop: float = 0.02, knee: float = 0.1, band: float = 0.25,
            min_width: float = 0.05, smoothing: int = 5) -> Plateau:
    """Collapse and plateau of a stress–strain curve (module docstring gives the definition).

    Parameters
    ----------
    strain, stress
        Radial strain (fraction, increasing) and engineering stress (MPa).
    drop
        Relative stress drop after a maximum that marks it as the collapse peak.
    knee
        Tangent-modulus fraction below which a curve without a peak has yielded.
    band
        Largest relative deviation from the median stress on a plateau.
    min_width
        Smallest strain span of a plateau.
    smoothing
        Samples of the running median that removes the dynamic ripple first.
    """
    strain = np.asarray(strain, dtype=float)
    stress = np.asarray(stress, dtype=float)
    if strain.shape != stress.shape:
        raise InputError(f"strain and stress differ in length ({len(strain)} and {len(stress)})")
    keep = np.isfinite(strain) & np.isfinite(stress)
    strain, stress = strain[keep], stress[keep]
    if len(strain) < 5:
        return NO_PLATEAU
    order = np.argsort(strain, kind="stable")
    strain, stress = strain[order], running_median(stress[order], smoothing)
    collapse, kind = collapse_onset(strain, stress, drop, knee)
    if collapse < 0:
        return NO_PLATEAU
    start = _trough_after(stress, collapse, drop) if kind == "peak" else collapse
    absorbed = np.concatenate([[0.0], np.cumsum(0.5 * (stress[1:] + stress[:-1]) * np.diff(strain))])
    after = np.arange(start, len(strain))
    positive = stress[after] > 0
    common = dict(collapse_strain=float(strain[collapse]), collapse_stress=float(stress[collapse]), collapse_kind=kind)
    if not positive.any():
        return Plateau(False, float("nan"), start=float(strain[start]), end=float("nan"), densified=False,
                       spread=float("nan"), **common)
    efficiency = np.where(positive, absorbed[after] / np.where(positive, stress[after], 1.0), -np.inf)
    end = int(after[np.argmax(efficiency)])
    densified = end < len(strain) - 1
    if end <= start:
        return Plateau(False, float("nan"), start=float(strain[start]), end=float(strain[end]), densified=densified,
                       spread=float("nan"), **common)
    width = strain[end] - strain[start]
    segment = stress[start:end + 1]
    median = float(np.median(segment))
    spread = float(np.max(np.abs(segment - median)) / median) if median > 0 else float("inf")
    mean = float((absorbed[end] - absorbed[start]) / width)
    found = bool(width >= min_width and spread <= band)
    return Plateau(found, mean if found else float("nan"), start=float(strain[start]), end=float(strain[end]),
                   densified=densified, spread=spread, **common)


def plateau_columns(found: Plateau) -> dict[str, float]:
    """A :class:`Plateau` as the study table's columns (strains as fractions, stresses in MPa)."""
    return dict(collapse_strain=found.collapse_strain, collapse_stress_MPa=found.collapse_stress,
                plateau_stress_MPa=found.stress, plateau_start_strain=found.start, plateau_end_strain=found.end,
                densified=float(found.densified) if found.collapse_kind else float("nan"))


def run_metrics(history: dict[str, np.ndarray], strains, section_area_um2: float | None = None) -> dict[str, float]:
    """The study-table figures of one run from its history columns.

    ``history`` maps column names of ``history.csv`` to arrays. Per strain s of ``strains``:
    ``work_pJ@s`` (pJ per µm of depth), ``work_density_MJ_m3@s`` (the work per section volume;
    pJ/µm³ = MJ/m³), ``stress_MPa@s`` and ``porosity@s`` — NaN where the run did not reach s. Then
    the plateau (:func:`plateau`), the final strain, stress and porosity, and for P3 the final
    temperature and mean cavity pressure.
    """
    strain = np.asarray(history.get("strain", []), dtype=float)
    out: dict[str, float] = {}
    has_plates = "stress_MPa" in history and np.any(np.asarray(history["stress_MPa"], dtype=float) != 0)
    for s in strains:
        key = f"{s:g}"
        work = work_to_strain(strain, history["work_pJ"], s) if "work_pJ" in history else float("nan")
        out[f"work_pJ@{key}"] = work
        out[f"work_density_MJ_m3@{key}"] = work / section_area_um2 if section_area_um2 else float("nan")
        out[f"stress_MPa@{key}"] = (value_at_strain(strain, history["stress_MPa"], s) if has_plates
                                    else float("nan"))
        out[f"porosity@{key}"] = value_at_strain(strain, history["porosity"], s) if "porosity" in history else float("nan")
    out.update(plateau_columns(plateau(strain, history["stress_MPa"]) if has_plates else NO_PLATEAU))
    last = {k: float(np.asarray(v, dtype=float)[-1]) if len(v) else float("nan") for k, v in history.items()}
    out.update(final_strain=last.get("strain", float("nan")), final_stress_MPa=last.get("stress_MPa", float("nan")),
               final_porosity=last.get("porosity", float("nan")), final_work_pJ=last.get("work_pJ", float("nan")))
    if "temperature_C" in history:
        out.update(final_temperature_C=last["temperature_C"],
                   final_cavity_pressure_MPa=last.get("cavity_pressure_mean_MPa", float("nan")),
                   final_cavity_pressure_scaffold_MPa=last.get("cavity_pressure_scaffold_mean_MPa", float("nan")))
    return out


def interpolate_missing(x: np.ndarray, y: np.ndarray, values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Fill ``values`` where ``known`` is False from the known points of the (x, y) plane.

    Linear interpolation on the Delaunay triangulation of the known points
    (``scipy.interpolate.griddata``), nearest known value outside their convex hull. Both axes are
    scaled to [0, 1] first, so that a grid of Hz against µm is not triangulated by its units. Used
    for the aborted points of the P2 (frequency, amplitude) map (docs/studies.md); the caller marks them.
    """
    from scipy.interpolate import griddata

    x, y, values = (np.asarray(a, dtype=float).ravel() for a in (x, y, values))
    known = np.asarray(known, dtype=bool).ravel() & np.isfinite(values)
    if not known.any():
        raise InputError("no known point to interpolate from (every point of the grid is missing)")
    filled = values.copy()
    missing = ~known
    if not missing.any():
        return filled

    def scaled(a):
        span = np.ptp(a)
        return (a - a.min()) / span if span > 0 else np.zeros_like(a)

    points = np.column_stack([scaled(x), scaled(y)])
    nearest = griddata(points[known], values[known], points[missing], method="nearest")
    try:
        linear = griddata(points[known], values[known], points[missing], method="linear")
    except Exception:  # fewer than three known points, or all on a line: Qhull cannot triangulate
        linear = np.full(missing.sum(), np.nan)
    filled[missing] = np.where(np.isfinite(linear), linear, nearest)
    return filled


#: History columns :func:`history_difference` compares by default: the loading, the energies, the
#: porosity and the contacts — what a run on another number of ranks must reproduce.
COMPARED_COLUMNS = ("strain", "stress_MPa", "work_pJ", "kinetic_pJ", "internal_pJ", "contact_pJ", "porosity",
                    "plate_gap_um")


def history_difference(first: dict[str, np.ndarray], second: dict[str, np.ndarray], columns=COMPARED_COLUMNS,
                       until: str | float = "collapse") -> tuple[int, dict[str, float]]:
    """How far two runs' histories (the same run on different numbers of ranks, say) part, up to a
    point: per column, max |a − b| over those output steps divided by the column's largest |a|
    there (a relative difference that a column passing through zero does not blow up).

    ``until`` is ``"collapse"`` — the first run's collapse (:func:`collapse_onset`: the first stress
    peak it then drops from, the first snap-through), or the last common output step when it has
    none — or a radial strain (fraction). Returns (number of output steps compared, differences).
    Columns missing from either history are skipped.
    """
    count = min(len(first.get("strain", [])), len(second.get("strain", [])))
    if count == 0:
        raise InputError("the histories have no common output step to compare")
    strain = np.asarray(first["strain"][:count], dtype=float)
    if until == "collapse":
        index, _ = collapse_onset(strain, np.asarray(first["stress_MPa"][:count], dtype=float))
        end = count if index < 0 else index + 1
    else:
        try:
            target = float(until)
        except (TypeError, ValueError):
            raise InputError(f"compare until {until!r}: 'collapse' or a radial strain") from None
        end = int(np.searchsorted(strain, target, side="right"))
    if end == 0:
        raise InputError(f"no output step before {until!r} to compare")
    differences = {}
    for column in columns:
        if column not in first or column not in second:
            continue
        a = np.asarray(first[column][:end], dtype=float)
        b = np.asarray(second[column][:end], dtype=float)
        scale = float(np.max(np.abs(a)))
        gap = float(np.max(np.abs(a - b)))
        differences[column] = gap / scale if scale > 0 else gap
    return end, differences
