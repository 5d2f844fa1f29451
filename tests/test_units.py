"""The unit system of docs/theory.md §1 and its conversions."""
import pytest

from dolfdens import units


def test_density_conversion_is_kg_per_um3():
    # 1 m³ = 1e18 µm³
    assert units.density_to_internal(1500.0) == pytest.approx(1.5e-15, rel=1e-15)
    assert units.density_from_internal(units.density_to_internal(500.0)) == pytest.approx(500.0)


def test_mass_unit_is_consistent_with_force_and_acceleration():
    # F = m a in internal units: 1 µN = 1 kg * 1 µm/s²  <=>  1e-6 N = 1 kg * 1e-6 m/s²
    force_N, mass_kg, acceleration_m_s2 = 1e-6, 1.0, 1e-6
    assert force_N == pytest.approx(mass_kg * acceleration_m_s2)
    # wave speed sqrt(E/rho) of 10 GPa at 1500 kg/m³ is about 2582 m/s = 2.582e9 µm/s
    speed = (units.gpa_to_mpa(10.0) / units.density_to_internal(1500.0)) ** 0.5
    assert speed == pytest.approx(2.582e9, rel=1e-3)


def test_stress_conversions():
    assert units.gpa_to_mpa(1.5) == 1500.0
    assert units.mpa_to_gpa(2500.0) == 2.5


@pytest.mark.parametrize("text, value", [("0.24", 0.24), ("24%", 0.24), (" 12 % ", 0.12), (0.3, 0.3), ("1e-1", 0.1)])
def test_parse_fraction(text, value):
    assert units.parse_fraction(text) == pytest.approx(value)


@pytest.mark.parametrize("text", ["abc", "12%%", "", "%"])
def test_parse_fraction_refuses_garbage(text):
    with pytest.raises(ValueError, match="cannot read"):
        units.parse_fraction(text, "moisture")


def test_moisture_range_is_enforced_with_the_value_named():
    assert units.parse_moisture("30%") == pytest.approx(0.30)
    with pytest.raises(ValueError, match=r"35 %.*0–30 %"):
        units.parse_moisture("35%")
    with pytest.raises(ValueError, match="-0.01"):
        units.parse_moisture(-0.01)


def test_red_range():
    units.check_red(0.2)
    with pytest.raises(ValueError, match="red = 0"):
        units.check_red(0)
