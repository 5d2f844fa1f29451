"""The benchmark commands run and report the keys users and the closing notes rely on (timings are
not tested: they belong to the benchmark, not the suite)."""
from __future__ import annotations

import json

from dolfdens.cli import main

from tests.paths import MESHES


def test_bench_step_reports_rates(capsys):
    assert main(["bench", "step", "--mesh", str(MESHES / "lw_small"), "--steps", "3", "--no-akantu", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("elements", "ranks", "linear_elem_steps_per_s", "svk_elem_steps_per_s", "akantu_elem_steps_per_s",
                "ratio_linear", "ratio_svk"):
        assert key in result
    assert result["elements"] > 1000 and result["ranks"] == 1
    assert result["linear_elem_steps_per_s"] > 0 and result["svk_elem_steps_per_s"] > 0
    assert result["akantu_elem_steps_per_s"] is None and result["ratio_svk"] is None
    assert result["force_kernel"] == "native" and result["repeat"] == 3


def test_bench_step_times_the_ufl_kernel_on_request(capsys):
    assert main(["bench", "step", "--mesh", str(MESHES / "lw_small"), "--steps", "2", "--repeat", "1",
                 "--kernel", "ufl", "--no-akantu", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["force_kernel"] == "ufl" and result["svk_elem_steps_per_s"] > 0


def test_bench_step_refuses_zero_repeats(capsys):
    assert main(["bench", "step", "--mesh", str(MESHES / "lw_small"), "--repeat", "0"]) != 0
    assert "--repeat 0" in capsys.readouterr().err


def test_bench_contact_reports_overhead(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "contact", "--mesh", str(MESHES / "lw_small"), "--steps", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("step_s_without_contact", "step_s_with_contact", "overhead", "candidate_pairs"):
        assert key in result
    assert result["step_s_with_contact"] > 0 and result["candidate_pairs"] > 0
