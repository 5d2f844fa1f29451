"""The command line, the import guard, rank-aware logging and the progress display."""
from __future__ import annotations

import io
import json
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

from dolfdens import __version__, log
from dolfdens.cli import main
from tests.mpirun_util import child_mpirun_env


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert __version__ in capsys.readouterr().out


def test_info_json_has_the_stack(capsys):
    assert main(["info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    for key in ("dolfinx", "petsc", "mpi", "gmsh", "ranks"):
        assert info[key]
    assert info["ranks"] == 1


def test_console_script_runs(repo_root):
    script = shutil.which("dolfdens", path=os.path.dirname(sys.executable))
    assert script, "the dolfdens console script is not installed next to this Python"
    out = subprocess.run([script, "info"], capture_output=True, text=True, check=True).stdout
    assert "dolfinx" in out and "ranks" in out


def pythons_without_dolfinx():
    """The system Python without site packages, and the first python3 on PATH if it lacks dolfinx."""
    candidates = [["/usr/bin/python3", "-S"]]
    first = shutil.which("python3", path=os.environ.get("PATH", "").replace(os.path.dirname(sys.executable), ""))
    # find_spec, not an import: importing dolfinx would start MPI in a child of an MPI rank
    probe = "import importlib.util, sys; sys.exit(importlib.util.find_spec('dolfinx') is None)"
    if first and subprocess.run([first, "-c", probe], capture_output=True).returncode == 1:
        candidates.append([first])
    return candidates


@pytest.mark.parametrize("python", pythons_without_dolfinx(), ids=lambda p: " ".join(p))
def test_import_without_dolfinx_names_the_right_python(python, repo_root):
    result = subprocess.run(python + ["-c", "import dolfdens"], cwd=repo_root, capture_output=True, text=True)
    assert result.returncode != 0
    message = result.stderr.strip().splitlines()[-1]
    assert message.startswith("ImportError: dolfdens needs FEniCSx")
    assert "/usr/bin/python3" in message and ".venv" in message
    # the guard raises from the package's own __init__, not from deep inside an import chain
    assert "dolfinx/" not in result.stderr


def test_logger_prints_on_rank_zero_only():
    stream = io.StringIO()
    log.configure(stream=stream, all_ranks=False)
    log.get_logger("test").info("hello")
    assert stream.getvalue() == "hello\n"
    log.configure()


def test_progress_prints_first_last_and_rate_limited():
    stream = io.StringIO()
    progress = log.Progress(1000, label="steps", interval_s=3600, stream=stream)
    printed = [progress.update(i) for i in range(1, 1001)]
    lines = stream.getvalue().splitlines()
    assert sum(printed) == 2 and len(lines) == 2  # the first and the last, nothing in between
    assert lines[0].startswith("steps   0.1 %") and lines[-1].startswith("steps 100.0 %")


def test_progress_of_a_resumed_run_estimates_from_its_own_rate(monkeypatch):
    """A run resumed at 140 of 200 outputs: the time left is the 60 outputs still to do at the
    rate of this segment, not at the rate of 140 outputs done in a few seconds."""
    now = [0.0]
    monkeypatch.setattr(log.time, "perf_counter", lambda: now[0])
    progress = log.Progress(200, done_before=140, stream=io.StringIO())
    now[0] = 100.0
    assert progress.eta(150) == pytest.approx(100.0 * 50 / 10)  # 10 outputs in 100 s, 50 left
    assert progress.eta(140) != progress.eta(140)  # nothing done yet in this segment: unknown
    with pytest.raises(ValueError, match="done_before = 201"):
        log.Progress(200, done_before=201)


@pytest.mark.parametrize("seconds, text", [(5, "5s"), (65, "1m05s"), (3725, "1h02m05s"), (float("nan"), "?")])
def test_format_seconds(seconds, text):
    assert log.format_seconds(seconds) == text


@pytest.mark.mpi(min_size=2)
def test_only_rank_zero_speaks_under_mpi():
    from mpi4py import MPI

    stream = io.StringIO()
    log.configure(stream=stream, all_ranks=False)
    log.get_logger().info("once")
    progress = log.Progress(10, stream=stream)
    progress.update(10)
    lines = stream.getvalue().splitlines()
    assert len(lines) == (2 if MPI.COMM_WORLD.rank == 0 else 0)
    log.configure()


def test_an_unexpected_error_on_one_rank_aborts_every_rank(tmp_path):
    """Under mpirun, an error that is not a dolfdens error on one rank alone (a bug, a library
    failure) must end the job: without the collective abort the other rank waits in its next
    collective for ever. Rank 1 raises, rank 0 waits in a barrier; the job must end within the
    timeout, non-zero, with the error printed."""
    from mpi4py import MPI

    if MPI.COMM_WORLD.size > 1 or shutil.which("mpirun") is None:
        pytest.skip("starts mpirun itself: serial pass only, with Open MPI's mpirun")
    script = tmp_path / "one_rank_fails.py"
    script.write_text(
        "from mpi4py import MPI\n"
        "import dolfdens.cli, dolfdens.cli.info\n"
        "def failing(args):\n"
        "    if MPI.COMM_WORLD.rank == 1:\n"
        "        raise RuntimeError('a failure on rank 1 only')\n"
        "    MPI.COMM_WORLD.barrier()\n"
        "    return 0\n"
        "dolfdens.cli.info.run = failing\n"
        "raise SystemExit(dolfdens.cli.main(['info']))\n")
    env = child_mpirun_env()
    result = subprocess.run([shutil.which("mpirun"), "--oversubscribe", "-n", "2", sys.executable, str(script)],
                            env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "a failure on rank 1 only" in result.stderr and "aborting all ranks" in result.stderr


def test_the_source_revision_names_the_commit_and_local_changes(tmp_path):
    """A run's summary names the code that made it: the checkout's HEAD (from git itself), with
    "+modified" exactly when a tracked file under dolfdens/ differs from it; None for a copy of
    the package outside any repository."""
    import dolfdens
    from dolfdens import versions

    root = pathlib.Path(dolfdens.__file__).resolve().parents[1]
    if not (root / ".git").exists() or shutil.which("git") is None:
        pytest.skip("dolfdens is not run from a git checkout here, or git is missing")
    found = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True)
    if found.returncode != 0:  # e.g. a checkout owned by another user, which git refuses to read
        versions.source_revision.cache_clear()
        assert versions.source_revision() is None
        return
    head = found.stdout.strip()
    dirty = subprocess.run(["git", "-C", str(root), "diff", "--quiet", "HEAD", "--", "dolfdens"]).returncode != 0
    versions.source_revision.cache_clear()
    assert versions.source_revision() == head + ("+modified" if dirty else "")
    # the same module in a plain folder: no repository, no revision
    copy = tmp_path / "dolfdens"
    copy.mkdir()
    shutil.copy(versions.__file__, copy / "versions.py")
    probe = ("import importlib.util, sys; spec = importlib.util.spec_from_file_location('v', sys.argv[1]); "
             "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m); print(m.source_revision())")
    out = subprocess.run([sys.executable, "-c", probe, str(copy / "versions.py")], capture_output=True, text=True,
                         check=True, cwd=tmp_path).stdout.strip()
    assert out == "None"
