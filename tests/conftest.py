"""Shared fixtures: the repository root, and the real data shipped as package data (dolfdens/data)."""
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
