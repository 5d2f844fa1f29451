"""The step time from the section's lowest natural period (dolfdens.protocols.step_time).

References: the lowest mode of a wide layer held at its top and bottom is its shear mode,
ω₁ = (π/H) √(C66/ρ) (a fixed–fixed shear beam); and two exact scalings that hold for any section
(dimensional analysis of K φ = ω² M φ): T₁ ∝ √(mass) and T₁ ∝ size at a fixed shape and stiffness."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from mpi4py import MPI

from dolfdens import _compat
from dolfdens.errors import InputError
from dolfdens.model import materials
from dolfdens.outputs import run_folder
from dolfdens.protocols import runner, step_time
from dolfdens.protocols.config import config_from_dict, load_config, step_time_periods, to_toml
from dolfdens.solvers.problem import Body

from tests.mechanics_util import RHO_TEST, isotropic_stiffness, rectangle


def held_layer(width: float, height: float, nx: int, ny: int, scale: float = 1.0):
    """A [0, width] × [0, height] layer (times ``scale``) and the dofs of its top and bottom rows."""
    mesh = rectangle(MPI.COMM_SELF, width * scale, height * scale, nx, ny)
    V = _compat.vector_function_space(mesh)
    C = isotropic_stiffness()
    body = Body(V, materials.stiffness_function(mesh, C), RHO_TEST)
    nodes = np.arange(V.dofmap.index_map.size_local)
    held = step_time.held_row_dofs(V, nodes, (0.0, height * scale), 1e-9 * scale)
    return body, held, C


def test_a_wide_layer_held_at_top_and_bottom_has_the_shear_period():
    """A layer 40 × 1 µm (P2, 2 elements through its height) held at both faces: T₁ = 2π/ω₁ of its
    shear mode, ω₁ = (π/H) √(C66/ρ) — to 2 %: the free ends of a finite layer carry no shear, which
    softens it by about H/W."""
    body, held, C = held_layer(40.0, 1.0, 160, 2)
    period = step_time.lowest_period(body, 1.0, held)
    expected = 2.0 * np.pi / (np.pi / 1.0 * np.sqrt(C[2, 2] / RHO_TEST))
    assert period == pytest.approx(expected, rel=0.02)
    assert period >= expected * (1 - 1e-6)  # free ends only soften it


def test_the_period_scales_with_the_root_of_the_mass_and_with_the_size():
    """T₁ × √2 for twice the mass scaling, × 3 for the section three times the size (same mesh shape):
    exact up to the iteration's tolerance (1e-4 in ω² → 5e-5 in T)."""
    body, held, _ = held_layer(4.0, 2.0, 8, 4)
    base = step_time.lowest_period(body, 1.0, held)
    assert step_time.lowest_period(body, 2.0, held) == pytest.approx(np.sqrt(2.0) * base, rel=2e-4)
    larger, held_larger, _ = held_layer(4.0, 2.0, 8, 4, scale=3.0)
    assert step_time.lowest_period(larger, 1.0, held_larger) == pytest.approx(3.0 * base, rel=2e-4)
    choice = step_time.automatic_step_time(body, 1.0, held)
    assert choice.step_time_s == pytest.approx(step_time.LOWEST_PERIODS_PER_STEP * base, rel=2e-4)


def test_a_free_section_is_refused():
    body, _, _ = held_layer(4.0, 2.0, 8, 4)
    with pytest.raises(InputError, match="rigid-body modes"):
        step_time.lowest_period(body, 1.0, np.zeros(0, dtype=np.int32))


def test_step_time_auto_is_read_written_and_checked():
    from tests.paths import MESHES

    def numerics(value):
        return config_from_dict({"tissue": {"mesh": str(MESHES / "ew_small")}, "numerics": {"step_time": value}})

    assert numerics("auto").numerics.step_time_s == "auto"
    assert 'step_time = "auto"' in to_toml(numerics("auto"))
    assert numerics("2 s").numerics.step_time_s == 2.0
    for bad in ("fast", "-1 s", 0, "periods", "6 Periods"):
        with pytest.raises(InputError, match="step_time.*auto"):
            numerics(bad)
    # N lowest periods, written back in one spelling and without rounding
    assert numerics("6 periods").numerics.step_time_s == "6 periods"
    assert numerics(" 1.5 period").numerics.step_time_s == "1.5 periods"
    assert numerics("5. periods").numerics.step_time_s == "5 periods"
    assert numerics("1.23456789 periods").numerics.step_time_s == "1.23456789 periods"
    assert 'step_time = "6 periods"' in to_toml(numerics("6 periods"))
    assert step_time_periods("6 periods") == 6.0 and step_time_periods("auto") is None and step_time_periods(3.0) is None
    for bad in ("0 periods", "-2 periods", "1e400 periods"):
        with pytest.raises(InputError, match="positive, finite"):
            numerics(bad)


def test_a_run_with_step_time_auto_records_its_choice_and_resumes_with_it(tiny_ew, tmp_path, monkeypatch):
    """A P1 run on the tiny EW section with step_time = "auto", stopped after 1 of 200 outputs and
    resumed for one more: summary.json gives the lowest period, the factor and the step time (their
    product); the run folder's configuration keeps "auto"; the resumed run goes on with the same
    step time (its second output at 2/200 of it), kept in its checkpoint, not chosen again."""
    config = config_from_dict({"tissue": {"mesh": str(tiny_ew)},
                               "numerics": {"step_time": "auto", "outputs": 200, "target_time_increment": "6e-5 s"},
                               "output": {"field_frames": 0, "snapshot_strains": [], "plots": False}})
    out = tmp_path / "run"
    first = runner.run(config, out, MPI.COMM_SELF, stop_after_outputs=1)
    assert first.status == "interrupted"
    chosen = first.summary["step_time"]
    assert chosen["setting"] == "auto"
    assert chosen["periods_per_step"] == step_time.LOWEST_PERIODS_PER_STEP
    assert chosen["step_time_s"] == pytest.approx(chosen["periods_per_step"] * chosen["lowest_period_s"], rel=1e-12)
    assert 0.01 < chosen["lowest_period_s"] < 10.0
    assert load_config(out / "config.toml").numerics.step_time_s == "auto"
    # the checkpoint keeps the choice: the resumed run takes it and does not solve for T₁ again
    kept = run_folder.read_checkpoint_state(out)["step_time_choice"]
    assert kept["step_time_s"] == chosen["step_time_s"]
    solve = step_time.automatic_step_time
    monkeypatch.setattr(step_time, "automatic_step_time",
                        lambda *args: pytest.fail("a resumed run chose its step time again"))
    second = runner.resume(out, MPI.COMM_SELF, stop_after_outputs=2)  # outputs counted from the start
    monkeypatch.setattr(step_time, "automatic_step_time", solve)
    assert second.summary["step_time"]["step_time_s"] == chosen["step_time_s"]
    # outputs fall on the first step at or after each output time
    assert 0.0 <= second.summary["time_s"] - 2 * chosen["step_time_s"] / 200 <= second.summary["time_increment_s"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["step_time"]["lowest_period_s"] == chosen["lowest_period_s"]
    # the setting edited before a resume: refused, naming the change, not run at the old choice
    path = out / "config.toml"
    original = path.read_text()
    assert 'step_time = "auto"' in original
    path.write_text(original.replace('step_time = "auto"', 'step_time = "6 periods"'))
    with pytest.raises(InputError, match=r"numerics.step_time.*auto.*6 periods"):
        runner.resume(out, MPI.COMM_SELF)
    path.write_text(original)
    # the same section at "6 periods": the same lowest period, twice the step time
    slower = dataclasses.replace(config, numerics=dataclasses.replace(config.numerics, step_time_s="6 periods"))
    six = runner.run(slower, tmp_path / "six", MPI.COMM_SELF, stop_after_outputs=1).summary["step_time"]
    assert six["setting"] == "6 periods" and six["periods_per_step"] == 6.0
    assert six["lowest_period_s"] == pytest.approx(chosen["lowest_period_s"], rel=1e-12)
    assert six["step_time_s"] == pytest.approx(2.0 * chosen["step_time_s"], rel=1e-12)
    # a configuration built in code with any other string is refused, not run at some step time
    wrong = dataclasses.replace(config, numerics=dataclasses.replace(config.numerics, step_time_s="3 s"))
    with pytest.raises(InputError, match="step_time = '3 s'"):
        runner.run(wrong, tmp_path / "wrong", MPI.COMM_SELF, stop_after_outputs=1)
