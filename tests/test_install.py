"""dolfdens installed as a user installs it: a wheel of the repository, in a fresh venv made from the
system Python with its site packages (where Debian's FEniCSx lives), run from outside the
repository with an empty kernel cache. It must find its package data, and its compiled kernels
must build from the wheel's C sources and load — not fall back to the slower paths."""
from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

from tests.paths import REPO

SYSTEM_PYTHON = pathlib.Path("/usr/bin/python3")
#: Every compiled kernel of the explicit step and of contact.
KERNELS = ("internal_force", "central_difference", "self_contact", "element_tangent", "kinematics")


def run(command: list, cwd: pathlib.Path, env: dict, timeout: float = 600) -> subprocess.CompletedProcess:
    done = subprocess.run([str(c) for c in command], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, f"{' '.join(map(str, command))} failed:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[pathlib.Path, dict, pathlib.Path]:
    """(the venv's dolfdens command, its environment, a work folder outside the repository)."""
    if not SYSTEM_PYTHON.is_file():
        pytest.skip("no /usr/bin/python3 (the system Python the project's venvs are made from)")
    root = tmp_path_factory.mktemp("install")
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["DOLFDENS_CACHE_DIR"] = str(root / "cache")
    env["MPLBACKEND"] = "Agg"
    run([sys.executable, "-m", "pip", "wheel", REPO, "--no-deps", "--no-build-isolation", "-q", "-w", root / "wheel"],
        root, env)
    wheel = next((root / "wheel").glob("dolfdens-*.whl"))
    run([SYSTEM_PYTHON, "-m", "venv", "--system-site-packages", root / "venv"], root, env)
    run([root / "venv" / "bin" / "python", "-m", "pip", "install", "--no-deps", "--no-index", "-q", wheel], root, env)
    work = root / "work"
    work.mkdir()
    return root / "venv" / "bin" / "dolfdens", env, work


def test_the_wheel_runs_from_a_fresh_venv_with_its_data_and_compiled_kernels(installed):
    dolfdens, env, work = installed
    # the package imported is the installed one, not the repository's
    where = run([dolfdens.parent / "python", "-c", "import dolfdens, dolfdens.data as d; "
                 "print(dolfdens.__file__); print(d.data_path(d.MORPHOMETRY))"], work, env).stdout.split()
    assert str(REPO) not in where[0] and "site-packages" in where[0]
    assert pathlib.Path(where[1]).is_file()

    wall = json.loads(run([dolfdens, "cellwall", "--json"], work, env).stdout)
    assert {"S2", "CML", "ESL", "plane_strain"} <= set(wall) and wall["plane_strain"]["C22"] > 0

    run([dolfdens, "grow", "--tissue", "EW", "--cells", "2x2", "--seed", "1", "--out", work / "tissue"], work, env)
    run([dolfdens, "mesh", work / "tissue" / "geometry.json", "--size", "3", "--out", work / "mesh" / "ew"], work, env)
    (work / "run.toml").write_text(
        '[tissue]\nmesh = "mesh/ew"\n\n[protocol]\nname = "P1"\nstrain = 0.02\n\n'
        '[numerics]\nstep_time = "0.01 s"\noutputs = 4\ntarget_time_increment = "6e-5 s"\n\n'
        '[output]\nfield_frames = 2\nsnapshot_strains = []\nplots = false\n')
    run([dolfdens, "run", work / "run.toml", "--out", work / "result"], work, env)
    summary = json.loads((work / "result" / "summary.json").read_text())
    assert summary["status"] == "finished"
    assert summary["kernels"] == {"internal_force": "native", "update": "native", "contact": "native",
                                  "element_tangents": "native"}
    # built in the fresh cache from the wheel's sources
    cached = [path.name for path in pathlib.Path(env["DOLFDENS_CACHE_DIR"]).glob("_dolfdens_*")]
    for kernel in KERNELS:
        assert any(name.startswith(f"_dolfdens_{kernel}_") for name in cached), (kernel, cached)
    shutil.rmtree(work / "result")
