"""The benchmark commands run and report the keys users and the closing notes rely on (timings are
not tested: they belong to the benchmark, not the suite)."""
from __future__ import annotations

import json

import pytest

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
    # lw_small: 16 lumens and the outer boundary; one rank receives nothing from others
    assert result["surface_nodes_total"] > result["lumen_surface_nodes"] > 0
    assert result["surface_nodes_exchanged_per_rank"] == 0
    # the squash mode searches at the first step: both parts of the contact were timed, and
    # neither is more than the whole step with contact
    assert 0 < result["search_s"] < result["step_s_with_contact"]
    assert 0 < result["kernel_s"] < result["step_s_with_contact"]


@pytest.mark.mpi(min_size=2)
def test_bench_contact_counts_the_nodes_a_rank_receives(capsys, tmp_path, monkeypatch):
    """Under MPI the halo exchange sends each rank the surface nodes near its slaves: some, and
    far fewer than the whole surface of the other rank."""
    from mpi4py import MPI

    monkeypatch.chdir(MPI.COMM_WORLD.bcast(str(tmp_path) if MPI.COMM_WORLD.rank == 0 else None))
    assert main(["bench", "contact", "--mesh", str(MESHES / "lw_small"), "--steps", "3", "--json"]) == 0
    if MPI.COMM_WORLD.rank == 0:
        result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert 0 < result["surface_nodes_exchanged_per_rank"] < 0.5 * result["surface_nodes_total"]
