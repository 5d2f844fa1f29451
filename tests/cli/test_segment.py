"""``dolfdens segment``: outputs, their format, the summary, and clean errors."""
from __future__ import annotations

import csv
import io as stdio

import numpy as np
import pytest
from skimage import io

from dolfdens import log
from dolfdens.cli import main
from dolfdens.tissue.geometry import TissueGeometry

PIXEL_SIZE = "0.441014"  # µm/px = 1 / 2.2675 px/µm


@pytest.fixture
def captured_log():
    stream = stdio.StringIO()
    log.configure(stream=stream, all_ranks=False)
    yield stream
    log.configure()


def test_segment_writes_geometry_table_lumens_and_overlay(real_data, tmp_path, captured_log):
    image = real_data / "conifer_earlywood_section.png"
    out = tmp_path / "seg"
    assert main(["segment", str(image), "--pixel-size", PIXEL_SIZE, "--out", str(out)]) == 0
    for name in ("geometry.json", "cells.csv", "lumens.png", "overlay.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name

    geometry = TissueGeometry.load(out / "geometry.json")
    geometry.check()
    with open(out / "cells.csv", newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["id", "centroid_x", "centroid_y", "lumen_area_um2", "wall_thickness_um"]
    table = np.array(rows[1:], dtype=float)
    assert len(table) == len(geometry.tracheids)
    assert table[:, 0].tolist() == geometry.ids.tolist()
    assert table[:, 3] == pytest.approx(geometry.lumen_areas, rel=1e-5)
    assert table[:, 4] == pytest.approx(geometry.wall_thicknesses, rel=1e-5)
    assert table[:, 1:3] == pytest.approx(np.array([t.centroid for t in geometry.tracheids]), abs=1e-3)

    picture = io.imread(str(image))
    lumens = io.imread(str(out / "lumens.png"))
    assert lumens.shape == picture.shape[:2]
    assert set(np.unique(lumens).tolist()) == {0, 255}
    # white pixels ≈ the tracheids' lumen area (µm² → px with the pixel size)
    assert (lumens == 255).sum() * float(PIXEL_SIZE) ** 2 == pytest.approx(geometry.lumen_areas.sum(), rel=0.02)
    assert io.imread(str(out / "overlay.png")).ndim == 3

    summary = captured_log.getvalue()
    assert f"{len(geometry.tracheids)} tracheids kept" in summary
    assert "dropped:" in summary and "border" in summary and "ray" in summary
    assert f"porosity {geometry.porosity:.4f}" in summary
    assert f"mean wall thickness {geometry.wall_thicknesses.mean():.3f} µm" in summary


def test_segment_reports_bad_input_cleanly(real_data, tmp_path, capsys):
    image = str(real_data / "conifer_earlywood_section.png")
    assert main(["segment", image, "--pixel-size", "0", "--out", str(tmp_path)]) == 2
    assert "--pixel-size must be a positive number" in capsys.readouterr().err
    assert main(["segment", str(tmp_path / "missing.png"), "--pixel-size", PIXEL_SIZE, "--out", str(tmp_path)]) == 2
    assert "missing.png" in capsys.readouterr().err
    text = tmp_path / "notes.txt"
    text.write_text("no pixels here")
    assert main(["segment", str(text), "--pixel-size", PIXEL_SIZE, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "cannot be read as an image" in err and "Traceback" not in err
    mask = tmp_path / "mask.png"
    io.imsave(str(mask), np.zeros((50, 50), dtype=np.uint8), check_contrast=False)
    assert main(["segment", image, "--pixel-size", PIXEL_SIZE, "--out", str(tmp_path), "--mask", str(mask)]) == 2
    assert "mask is 50×50 px but the image is 500×500 px" in capsys.readouterr().err
