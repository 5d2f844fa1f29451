"""Where the tests find the repository's files, wherever in tests/ a test module sits."""
from __future__ import annotations

import pathlib

#: The repository root.
REPO = pathlib.Path(__file__).resolve().parents[1]
#: The package source, the committed meshes.
PACKAGE = REPO / "dolfdens"
MESHES = REPO / "meshes"
#: Real data nobody here made (a conifer micrograph, tracheid measurements), shipped as package data.
PACKAGE_DATA = PACKAGE / "data"
