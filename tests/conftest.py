"""Shared fixtures: the repository root, and the real data shipped as package data (dolfdens/data);
the ``long`` tier of full-length verification runs, which runs only with ``--long``."""
from __future__ import annotations

import pathlib

import pytest

from tests.paths import REPO


@pytest.fixture(scope="session")
def repo_root() -> pathlib.Path:
    return REPO


@pytest.fixture(scope="session")
def real_data() -> pathlib.Path:
    """The folder of the real micrograph and tracheid measurements (package data, :mod:`dolfdens.data`)."""
    from dolfdens.data import FILES, data_path

    folder = data_path(FILES[0]).parent
    missing = [name for name in FILES if not (folder / name).is_file()]
    assert not missing, f"package data missing from {folder}: {missing}"
    return folder


def pytest_addoption(parser):
    parser.addoption("--long", action="store_true", default=False,
                     help="also run the full-length verification runs (marked long; make test-long)")


def pytest_collection_modifyitems(config, items):
    # the suite (make test) stays within its time budget; the full-length runs — a P1 densification to
    # 50 %, the same protocol on two ranks to the collapse — run with --long (make test-long)
    if config.getoption("--long"):
        return
    skip = pytest.mark.skip(reason="a full-length verification run: pytest --long (make test-long)")
    for item in items:
        if "long" in item.keywords:
            item.add_marker(skip)
