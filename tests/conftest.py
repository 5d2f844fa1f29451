"""Shared fixtures. Paths to the real data of ../shared/data are resolved from the repository root."""
from __future__ import annotations

import pathlib

import pytest

from tests.paths import REPO
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def repo_root() -> pathlib.Path:
    return REPO


@pytest.fixture(scope="session")
def shared_data() -> pathlib.Path:
    """``../shared/data`` (real data nobody here made); tests that need it skip loudly without it."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data folder {SHARED_DATA} not found")
    return SHARED_DATA
