"""Growth-ring profile (dolfdens.studies.ring, dolfdens ring-profile) against the series solution of
linear springs, computed by hand: σ = E_i ε gives ε_i = P / E_i and the ring strain Σ f_i P / E_i."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from dolfdens.cli import main
from dolfdens.errors import InputError
from dolfdens.studies import ring

MODULI = {"EW": 10.0, "TW": 20.0, "LW": 40.0}  # MPa
POROSITY = {"EW": 0.7, "TW": 0.55, "LW": 0.3}


def spring(name, to_strain=0.6):
    strain = np.linspace(0.0, to_strain, 61)
    return ring.TissueCurve(name, strain, MODULI[name] * strain, POROSITY[name])


def test_linear_springs_in_series_match_the_hand_solution():
    curves = {name: spring(name) for name in MODULI}
    composition = ring.Composition.from_fractions({"EW": 0.5, "TW": 0.2, "LW": 0.3}, width_um=2000.0)
    profile = ring.ring_profile(curves, composition, 2.0)
    # by hand: ε = 2/10, 2/20, 2/40 = 0.2, 0.1, 0.05; ring 0.5·0.2 + 0.2·0.1 + 0.3·0.05 = 0.135
    assert np.allclose(profile.strain, [0.2, 0.1, 0.05], rtol=1e-12)
    assert profile.overall_strain == pytest.approx(0.135, rel=1e-12)
    # zones: EW 0–1000, TW 1000–1400, LW 1400–2000 µm; after: 800, 360, 570 µm thick
    assert np.allclose(profile.start_um, [0, 1000, 1400]) and np.allclose(profile.end_um, [1000, 1400, 2000])
    assert np.allclose(profile.deformed_end_um, [800, 1160, 1730], rtol=1e-12)
    # densities: ρ0 = 1500 (1 − φ0) = 450, 675, 1050 kg/m³; ρ = ρ0 / (1 − ε) = 562.5, 750, 1105.26…
    assert np.allclose(profile.initial_density_kg_m3, [450, 675, 1050], rtol=1e-12)
    assert np.allclose(profile.density_kg_m3, [562.5, 750.0, 1050 / 0.95], rtol=1e-12)
    # mean density: mass (1000·450 + 400·675 + 600·1050) over the pressed thickness 1730 µm
    assert profile.mean_density_kg_m3 == pytest.approx((450e3 + 270e3 + 630e3) / 1730, rel=1e-12)
    assert profile.initial_mean_density_kg_m3 == pytest.approx(1350e3 / 2000, rel=1e-12)


def test_first_crossing_on_a_curve_with_a_collapse_peak_and_pressures_beyond_it():
    strain = np.array([0.0, 0.05, 0.1, 0.3, 0.5])
    stress = np.array([0.0, 2.0, 1.5, 1.6, 6.0])  # peak 2 MPa, plateau 1.5–1.6, densification
    curve = ring.TissueCurve("EW", strain, stress, 0.6)
    assert curve.strain_at(1.0) == pytest.approx(0.025)  # on the elastic rise
    # 1.8 MPa: first reached on the rise (0.045), not on the later branch
    assert curve.strain_at(1.8) == pytest.approx(0.045)
    # 3 MPa is above the peak: the zone snaps through to the densification branch
    assert curve.strain_at(3.0) == pytest.approx(0.3 + 0.2 * (3.0 - 1.6) / (6.0 - 1.6))
    assert np.isnan(curve.strain_at(7.0)) and curve.strain_at(0.0) == 0.0
    profile = ring.ring_profile({"EW": curve}, ring.Composition.from_fractions({"EW": 1.0}), 7.0)
    assert profile.unreached == ("EW",) and np.isnan(profile.overall_strain)


def test_profile_composition_splits_slabs_in_series():
    """Positions 0, 100, 200 µm with EW/LW fractions (1, 0), (0.5, 0.5), (0, 1): slabs −50–50, 50–150,
    150–250 µm; the middle one split in half. The ring strain is then the mean of the two springs."""
    composition = ring.Composition.from_profile(np.array([0.0, 100.0, 200.0]),
                                                {"EW": np.array([1.0, 0.5, 0.0]), "LW": np.array([0.0, 0.5, 1.0])})
    assert composition.tissue == ("EW", "EW", "LW", "LW")
    assert np.allclose(composition.start_um, [-50, 50, 100, 150]) and np.allclose(composition.end_um, [50, 100, 150, 250])
    profile = ring.ring_profile({n: spring(n) for n in ("EW", "LW")}, composition, 4.0)
    assert profile.overall_strain == pytest.approx(0.5 * 0.4 + 0.5 * 0.1, rel=1e-12)
    with pytest.raises(InputError, match="add up to 1"):
        ring.Composition.from_fractions({"EW": 0.5, "LW": 0.4})
    with pytest.raises(InputError, match="no curve"):
        ring.ring_profile({"EW": spring("EW")}, composition, 1.0)


def fake_run(folder, name, porosity):
    folder.mkdir(parents=True)
    strain = np.linspace(0, 0.5, 51)
    with open(folder / "history.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["step", "time_s", "strain", "stress_MPa", "porosity"])
        for k, s in enumerate(strain):
            writer.writerow([k, k * 0.01, s, MODULI[name] * s, porosity * (1 - s)])
    (folder / "summary.json").write_text(json.dumps({
        "status": "finished", "mesh": {"initial_porosity": porosity, "path": str(folder / "nomesh")},
        "inputs": {"material": {"density_kg_m3": 1500.0}}}))


def test_ring_profile_command_prints_and_draws_the_series_solution(tmp_path):
    import io

    from dolfdens import log

    for name in MODULI:
        fake_run(tmp_path / name.lower(), name, POROSITY[name])
    out = tmp_path / "ring.png"
    stream = io.StringIO()
    log.configure(stream=stream, all_ranks=False)
    try:
        status = main(["ring-profile", "--curves", *(f"{n}={tmp_path / n.lower()}" for n in MODULI),
                       "--composition", "EW=50%,TW=20%,LW=30%", "--pressure", "1:2:2", "--out", str(out)])
    finally:
        log.configure()
    assert status == 0
    text = stream.getvalue()
    assert "densification 0.1350" in text and "densification 0.0675" in text  # P = 2 and 1 MPa
    assert out.stat().st_size > 10_000
    with open(out.with_suffix(".csv")) as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 6 and float(rows[3]["strain"]) == pytest.approx(0.2)
    assert main(["ring-profile", "--curves", f"EW={tmp_path / 'ew'}", "--composition", "EW=1",
                 "--pressure", "-1", "--out", str(out)]) == 2
