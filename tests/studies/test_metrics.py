"""Study metrics (dolfdens.studies.metrics): values at a strain, work, the plateau definition and the
interpolation of missing grid points, each against a hand-computed or closed-form reference."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from dolfdens.errors import InputError
from dolfdens.studies import figures, metrics


def test_value_at_strain_interpolates_linearly_and_is_nan_beyond_the_run():
    strain = np.array([0.0, 0.1, 0.2, 0.4])
    values = 3.0 * strain + 1.0  # linear, so interpolation must be exact
    assert metrics.value_at_strain(strain, values, 0.3) == pytest.approx(1.9, abs=1e-14)
    assert metrics.value_at_strain(strain, values, 0.1) == pytest.approx(1.3, abs=1e-14)
    assert np.isnan(metrics.value_at_strain(strain, values, 0.5))  # an aborted run did not get there
    # a finished run ends exactly at its target strain (its last step lands on the step time)
    assert metrics.value_at_strain(strain, values, 0.4) == pytest.approx(2.2, rel=1e-12)
    assert np.isnan(metrics.value_at_strain(strain, values, 0.4 * (1 + 1e-9)))  # any shortfall is one


def test_work_from_stress_of_a_linear_spring_is_half_k_squared():
    """σ = E ε on a w × h section: W(ε) = w h E ε²/2; the trapezoid rule is exact for a linear integrand."""
    E, w, h = 12.0, 150.0, 180.0
    strain = np.linspace(0, 0.5, 51)
    work = metrics.work_from_stress(strain, E * strain, w, h, 0.33)
    assert work == pytest.approx(w * h * E * 0.33 ** 2 / 2, rel=1e-12)


def cellular_curve(n=601, peak=None, k=40.0):
    """Elastic to (0.05, 1 MPa) [optionally a peak of ``peak`` MPa at 0.05 dropping to 1 by 0.06],
    flat at 1 MPa to 0.4, then σ = 1 + k (ε − 0.4)² (densification) up to 0.6."""
    eps = np.linspace(0.0, 0.6, n)
    sigma = np.where(eps < 0.05, eps / 0.05, 1.0) + np.where(eps > 0.4, k * (eps - 0.4) ** 2, 0.0)
    if peak is not None:
        rise = eps <= 0.05
        sigma[rise] = peak * eps[rise] / 0.05
        fall = (eps > 0.05) & (eps < 0.06)
        sigma[fall] = peak + (1.0 - peak) * (eps[fall] - 0.05) / 0.01
    return eps, sigma


def analytic_densification(k=40.0):
    """Maximum of η = W/σ beyond 0.4: dη/dε = 0 ⇔ σ² = W dσ/dε, with W = 0.025 + (ε − 0.05) + k(ε − 0.4)³/3."""
    def condition(e):
        sigma = 1 + k * (e - 0.4) ** 2
        work = 0.025 + (e - 0.05) + k * (e - 0.4) ** 3 / 3
        return sigma ** 2 - work * 2 * k * (e - 0.4)
    return brentq(condition, 0.41, 0.6)


def test_plateau_of_an_ideal_cellular_curve_matches_the_closed_form():
    eps, sigma = cellular_curve()
    found = metrics.plateau(eps, sigma, smoothing=1)
    e_d = analytic_densification()
    assert found.found and found.collapse_kind == "knee" and found.densified
    assert found.collapse_strain == found.start == pytest.approx(0.05, abs=1.5e-3)  # the knee, ± one sample
    assert found.collapse_stress == pytest.approx(1.0)
    assert found.end == pytest.approx(e_d, abs=1e-3)  # within one sample spacing (0.001)
    # mean stress over [ε_y, ε_d] of the closed form
    expected = ((0.4 - 0.05) + (e_d - 0.4) + 40.0 * (e_d - 0.4) ** 3 / 3) / (e_d - 0.05)
    assert found.stress == pytest.approx(expected, rel=2e-3)


def test_the_knee_is_found_before_a_densification_stiffer_than_the_elastic_rise():
    """σ = 1 + 200 (ε − 0.4)² beyond 0.4: at 0.6 its tangent (80 MPa) is four times the elastic one
    (20 MPa), and the knee at 0.05 is still the collapse; a curve that only softens to 40 % of its
    first slope before it densifies (a latewood section's) has no collapse at all."""
    eps, sigma = cellular_curve(k=200.0)
    index, kind = metrics.collapse_onset(eps, sigma)
    assert kind == "knee" and eps[index] == pytest.approx(0.05, abs=1.5e-3)
    found = metrics.plateau(eps, sigma, smoothing=1)
    assert found.found and found.collapse_strain == pytest.approx(0.05, abs=1.5e-3)
    softening = np.where(eps < 0.1, 20 * eps, 2 + 8 * (eps - 0.1)) + np.where(eps > 0.3, 400 * (eps - 0.3) ** 2, 0)
    assert metrics.collapse_onset(eps, softening) == (-1, "")
    assert not metrics.plateau(eps, softening, smoothing=1).found
    assert np.isnan(metrics.plateau(eps, softening, smoothing=1).collapse_strain)


def test_a_collapse_peak_is_reported_and_left_out_of_the_plateau():
    """Peak of 1.3 MPa at 0.05 falling to 1 MPa at 0.06: collapse at the peak, plateau from the bottom of
    the drop (0.06), so the 30 % overshoot does not spoil the ±25 % band."""
    eps, sigma = cellular_curve(peak=1.3)
    found = metrics.plateau(eps, sigma, smoothing=1)
    assert found.collapse_kind == "peak" and found.collapse_strain == pytest.approx(0.05, abs=1e-12)
    assert found.collapse_stress == pytest.approx(1.3)
    assert found.start == pytest.approx(0.06, abs=1e-12) and found.found
    e_d = found.end
    expected = ((0.4 - 0.06) + 40.0 * (e_d - 0.4) ** 3 / 3 + (e_d - 0.4)) / (e_d - 0.06)
    assert found.stress == pytest.approx(expected, rel=2e-3)
    # by ε_d the stress has risen to 1 + 40 (ε_d − 0.4)² ≈ 1.044: a ±3 % band refuses the plateau
    assert found.spread == pytest.approx(40 * (e_d - 0.4) ** 2, rel=1e-9)
    assert not metrics.plateau(eps, sigma, smoothing=1, band=0.03).found


def test_no_plateau_on_a_stiffening_curve_or_a_short_run():
    eps = np.linspace(0, 0.5, 101)
    assert not metrics.plateau(eps, 10 * eps + 50 * eps ** 2).found  # never softens: no onset
    eps, sigma = cellular_curve()
    short = eps <= 0.07  # the run ended just after the knee: narrower than min_width
    assert not metrics.plateau(eps[short], sigma[short]).found


def test_running_median_removes_a_spike_and_keeps_a_line():
    values = np.linspace(0, 1, 11)
    assert np.allclose(metrics.running_median(values, 5), values)
    spiky = values.copy()
    spiky[5] = 10.0
    # the window around the spike holds 0.3, 0.4, 10, 0.6, 0.7: its median is 0.6
    assert metrics.running_median(spiky, 5)[5] == pytest.approx(0.6)


def test_run_metrics_columns_of_a_synthetic_history():
    strain = np.linspace(0, 0.4, 81)
    history = {"strain": strain, "stress_MPa": 5 * strain, "work_pJ": 100 * strain ** 2, "porosity": 0.6 - strain}
    out = metrics.run_metrics(history, (0.3, 0.5), section_area_um2=50.0)
    assert out["work_pJ@0.3"] == pytest.approx(9.0, rel=1e-3)  # 100 ε², linear interpolation of a fine grid
    assert out["work_density_MJ_m3@0.3"] == pytest.approx(out["work_pJ@0.3"] / 50.0)
    assert out["porosity@0.3"] == pytest.approx(0.3, abs=1e-12)
    assert np.isnan(out["work_pJ@0.5"]) and np.isnan(out["stress_MPa@0.5"])  # not reached
    assert out["final_porosity"] == pytest.approx(0.2)


def test_interpolate_missing_recovers_a_linear_field_and_takes_the_nearest_outside():
    """f(x, y) = 2x + 3y + 1 on a 4 × 4 grid (x in Hz, y in µm): linear interpolation on a triangulation
    reproduces a linear field exactly inside the hull of the known points; outside it the value of the
    nearest known point (in the scaled plane) is used."""
    x, y = np.meshgrid([0.0, 3.0, 6.0, 9.0], [0.0, 2.0, 4.0, 9.0])
    f = 2 * x + 3 * y + 1
    known = np.ones_like(f, dtype=bool)
    known[1, 1] = known[2, 2] = known[1, 2] = False  # interior holes
    known[3, 3] = False  # a corner: outside the hull of the rest
    values = np.where(known, f, np.nan)
    filled = metrics.interpolate_missing(x, y, values, known).reshape(f.shape)
    for i, j in ((1, 1), (2, 2), (1, 2)):
        assert filled[i, j] == pytest.approx(f[i, j], abs=1e-12)
    sx, sy = x / 9.0, y / 9.0
    d = np.where(known, (sx - sx[3, 3]) ** 2 + (sy - sy[3, 3]) ** 2, np.inf)
    nearest = np.unravel_index(np.argmin(d), d.shape)
    assert filled[3, 3] == f[nearest]
    assert np.all(filled[known] == f[known])  # known values untouched
    with pytest.raises(InputError):
        metrics.interpolate_missing(x, y, values, np.zeros_like(known))


def test_p2_increase_grid_fills_aborted_points_and_flags_them():
    """W = W1 (1 + 0.01 f + 0.02 a) against a given W1: the increase W/W1 − 1 is linear in (f, a), so the
    aborted interior point is recovered exactly by the interpolation, and flagged."""
    w1 = 250.0
    rows = []
    for f in (0.0, 3.0, 6.0, 9.0):
        for a in (0.0, 3.0, 6.0):
            aborted = (f, a) == (3.0, 3.0)
            rows.append({"protocol.frequency": f, "protocol.amplitude": a,
                         "status": "aborted" if aborted else "finished",
                         "work_pJ@0.3": np.nan if aborted else w1 * (1 + 0.01 * f + 0.02 * a)})
    freqs, amps, increase, interpolated, baseline = figures.p2_increase_grid(rows, w1, 0.3)
    assert list(freqs) == [0, 3, 6, 9] and list(amps) == [0, 3, 6]
    assert interpolated.sum() == 1 and interpolated[1, 1]
    assert increase[1, 1] == pytest.approx(0.01 * 3 + 0.02 * 3, abs=1e-12)
    assert increase[2, 3] == pytest.approx(0.01 * 9 + 0.02 * 6, abs=1e-12)


def test_p2_map_from_one_p1_run_and_the_vibrated_points():
    """The study of 9 vibrated points and one P1 run (frequency and amplitude 0): the zero row and
    column are P1 by definition (0, not interpolated); an aborted vibrated point is still flagged."""
    w1 = 200.0
    rows = [{"protocol.frequency": 0.0, "protocol.amplitude": 0.0, "status": "finished", "work_pJ@0.3": w1}]
    for f in (3.0, 6.0, 9.0):
        for a in (3.0, 6.0, 9.0):
            aborted = (f, a) == (6.0, 6.0)
            rows.append({"protocol.frequency": f, "protocol.amplitude": a, "status": "aborted" if aborted else "finished",
                         "work_pJ@0.3": np.nan if aborted else w1 * (1 + 0.01 * f * a)})
    freqs, amps, increase, interpolated, baseline = figures.p2_increase_grid(rows, None, 0.3)
    assert baseline == w1 and list(freqs) == [0, 3, 6, 9] and list(amps) == [0, 3, 6, 9]
    assert np.all(increase[0, :] == 0) and np.all(increase[:, 0] == 0)
    assert interpolated.sum() == 1 and interpolated[2, 2]
    assert increase[3, 1] == pytest.approx(0.01 * 3 * 9, abs=1e-12)


def test_p2_reference_is_the_mean_of_the_points_without_vibration():
    rows = [{"protocol.frequency": 0.0, "protocol.amplitude": 3.0, "status": "finished", "work_pJ@0.3": 100.0},
            {"protocol.frequency": 5.0, "protocol.amplitude": 0.0, "status": "finished", "work_pJ@0.3": 102.0},
            {"protocol.frequency": 5.0, "protocol.amplitude": 3.0, "status": "finished", "work_pJ@0.3": 121.2},
            {"protocol.frequency": 0.0, "protocol.amplitude": 0.0, "status": "aborted", "work_pJ@0.3": np.nan}]
    freqs, amps, increase, interpolated, baseline = figures.p2_increase_grid(rows, None, 0.3)
    assert baseline == pytest.approx(101.0)  # aborted still point left out
    assert increase[1, 1] == pytest.approx(121.2 / 101.0 - 1, rel=1e-12)
    assert interpolated[0, 0] and not interpolated[1, 1]
    with pytest.raises(InputError, match="no P1 reference"):
        figures.p2_increase_grid([rows[2]], None, 0.3)


def test_history_difference_compares_up_to_the_first_snap_through():
    """Two histories equal to 1e-12 until the stress peak at output 30 and parting after it: the
    comparison until the collapse sees the 1e-12, until the end it sees the parting."""
    strain = np.linspace(0.0, 0.2, 81)
    stress = np.where(strain < 0.075, 100 * strain, 7.5 - 40 * (strain - 0.075))  # peak at output 30
    first = {"strain": strain, "stress_MPa": stress, "work_pJ": np.cumsum(stress), "porosity": 0.6 - strain}
    second = {k: v.copy() for k, v in first.items()}
    second["work_pJ"] = second["work_pJ"] * (1 + 1e-12)
    second["stress_MPa"][40:] += 0.5  # after the snap-through
    steps, difference = metrics.history_difference(first, second)
    assert steps == 31
    assert difference["work_pJ"] == pytest.approx(1e-12, rel=1e-3)
    assert difference["stress_MPa"] == 0.0 and difference["porosity"] == 0.0
    assert "kinetic_pJ" not in difference  # columns the histories lack are skipped
    steps, difference = metrics.history_difference(first, second, until=1.0)
    assert steps == 81 and difference["stress_MPa"] == pytest.approx(0.5 / 7.5)
    steps, _ = metrics.history_difference(first, second, until=0.05)
    assert steps == 21
    with pytest.raises(InputError, match="'collapse' or a radial strain"):
        metrics.history_difference(first, second, until="snap")
