"""Calibration of the grower on the real spruce morphometry (dolfdens.tissue.morphometry).

The reference is the CSV itself: the class split and the fitted means are recomputed here with
plain numpy (brute-force neighbour search, no KD-tree, no dolfdens code) and must agree with
what the module computes; the grower's frozen defaults must be what the module computes.
"""
from __future__ import annotations

import csv

import numpy as np
import pytest

from dolfdens.errors import InputError
from dolfdens.tissue import grow, morphometry


@pytest.fixture(scope="module")
def csv_path(real_data):
    return real_data / "spruce_tracheid_morphometry.csv"


@pytest.fixture(scope="module")
def calibration(csv_path):
    return morphometry.calibrate(csv_path)


def plain_numpy_classes(path):
    """Mork classes and local file widths of every cell, from scratch with dense distance matrices."""
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["CWTALL"] not in ("", "NA") and float(r["CA"]) > 0]
    year = np.array([int(r["YEAR"]) for r in rows])
    area = np.array([float(r["CA"]) for r in rows])
    wall = np.array([float(r["CWTALL"]) for r in rows])
    x = np.array([float(r["XCAL"]) for r in rows])
    y = np.array([float(r["YCAL"]) for r in rows])
    local = np.empty(len(rows))
    for ring in np.unique(year):
        idx = np.nonzero(year == ring)[0]
        dx = np.abs(x[idx][None, :] - x[idx][:, None])
        dy = np.abs(y[idx][None, :] - y[idx][:, None])
        # nearest tangential neighbour: within 35 % radially of the tangential distance, 10–80 µm
        # (the 13 nearest candidates within 80 µm, as the module's search considers)
        dist = np.hypot(dx, dy)
        candidate_rank = np.argsort(np.argsort(dist, axis=1, kind="stable"), axis=1, kind="stable")
        good = (dy < 0.35 * dx) & (dx > 10) & (dist <= 80) & (candidate_rank < 13)
        nearest = np.where(good, dx, np.inf).min(axis=1)
        nearest[~np.isfinite(nearest)] = np.nan
        # local width: median over the cell and its 8 nearest cells
        order = np.argsort(dist, axis=1, kind="stable")[:, :9]
        local[idx] = np.nanmedian(nearest[order], axis=1)
    lumen_t = np.maximum(local - 2 * wall, 1.0)
    mork = 4 * wall / (area / lumen_t)
    classes = np.where(mork >= 1, 2, np.where(mork >= 0.5, 1, 0))
    return classes, area, wall, local


def test_class_split_and_means_are_what_the_csv_gives(csv_path, calibration):
    classes, area, wall, local = plain_numpy_classes(csv_path)
    counts = np.bincount(classes, minlength=3)
    got = np.array([calibration.tissues[t].count for t in morphometry.TISSUES])
    # ties between equally distant neighbours (integer coordinates) may be broken differently by
    # the KD-tree; allow a handful of the 11,684 cells to fall the other way
    assert np.abs(got - counts).max() <= 5, (got, counts)
    assert got.sum() == len(classes) == 11684  # one of the 11,685 rows has no wall thickness
    for k, name in enumerate(morphometry.TISSUES):
        stats = calibration.tissues[name]
        rows = classes == k
        assert stats.lumen_area_mean == pytest.approx(area[rows].mean(), rel=2e-3)
        assert stats.wall_thickness_mean == pytest.approx(wall[rows].mean(), rel=2e-3)
        assert stats.file_width_mean == pytest.approx(local[rows].mean(), rel=2e-3)
        radial = area[rows] / np.maximum(local[rows] - 2 * wall[rows], 1.0)
        assert stats.radial_lumen_width_mean == pytest.approx(radial.mean(), rel=5e-3)
    # Mork's criterion orders the types: EW has the largest lumens and thinnest walls
    means = [calibration.tissues[t].lumen_area_mean for t in morphometry.TISSUES]
    walls = [calibration.tissues[t].wall_thickness_mean for t in morphometry.TISSUES]
    assert means[0] > means[1] > means[2] and walls[0] < walls[1] < walls[2]


def test_mork_classes_by_hand():
    # cells in a 40 µm wide file: L_T = 40 − 2t, L_R = CA / L_T, M = 4t / L_R = 4t·L_T / CA
    # = 0.41 (EW), 0.68 (TW), 12 (LW)
    area = np.array([1000.0, 600.0, 50.0])
    wall = np.array([3.0, 3.0, 5.0])
    index = morphometry.mork_index(area, wall, 40.0)
    assert index == pytest.approx(4 * wall * (40 - 2 * wall) / area)
    assert morphometry.classify_mork(index).tolist() == [0, 1, 2]
    assert morphometry.classify_mork([0.4999, 0.5, 0.9999, 1.0]).tolist() == [0, 1, 1, 2]


def test_file_width_agrees_with_the_radial_spacing(calibration):
    """Independent check of the width estimate: the radial cell size it implies, L_R + 2·t_wall,
    must match the measured distance to the radial neighbour (within 3 µm in EW and LW, 6 µm in
    TW, whose cells vary most along a file)."""
    for name, tolerance in (("EW", 3.0), ("TW", 6.0), ("LW", 3.0)):
        s = calibration.tissues[name]
        assert abs(s.radial_lumen_width_mean + 2 * s.wall_thickness_mean - s.radial_pitch) < tolerance


def test_grower_defaults_are_the_calibration(calibration):
    for name in morphometry.TISSUES:
        stats = calibration.tissues[name]
        frozen = grow.CALIBRATED[name]
        along_file = dict(zip(("lumen_width_file_correlation", "wall_thickness_file_correlation"),
                              calibration.file_correlations[name]))
        for key, value in frozen.items():
            decimals = 3 if key in ("wall_thickness_mean", "wall_thickness_sd", "log_correlation") or key in along_file \
                else 2
            computed = along_file[key] if key in along_file else getattr(stats, key)
            assert value == pytest.approx(round(computed, decimals), abs=1.01 * 10.0 ** -decimals), key
        assert grow.default_parameters(name).radial_lumen_width_mean == frozen["radial_lumen_width_mean"]
    for row, stats in zip(grow.RING_TREND, calibration.ring):
        expected = [getattr(stats, key) for key in grow.RING_COLUMNS]
        assert row == pytest.approx(expected, abs=0.0101)
    mean_correlations = np.mean([calibration.file_correlations[name] for name in morphometry.TISSUES], axis=0)
    assert grow.RING_FILE_CORRELATION == pytest.approx(tuple(mean_correlations), abs=0.00101)
    assert grow.RING_FILE_WIDTH == pytest.approx((calibration.pooled.file_width_mean, calibration.pooled.file_width_sd),
                                                 abs=0.0101)


def test_ring_trend_runs_from_earlywood_to_latewood(calibration):
    radial = np.array([s.radial_lumen_width_mean for s in calibration.ring])
    wall = np.array([s.wall_thickness_mean for s in calibration.ring])
    assert np.all(np.diff(radial[3:]) < 0) and radial[:3].mean() > radial[-3:].mean() * 2
    assert np.all(np.diff(wall[2:]) > 0) and wall[-1] > 1.5 * wall[0]
    fractions = calibration.ring_fractions
    assert fractions.sum(axis=1) == pytest.approx(np.ones(len(fractions)))
    assert fractions[0, 0] > 0.5 and fractions[-1, 2] > 0.9
    assert sum(s.count for s in calibration.ring) == calibration.pooled.count


def test_ring_position_is_relative_to_each_ring(csv_path):
    m = morphometry.read_morphometry(csv_path)
    p = morphometry.ring_position(m)
    assert p.min() == 0.0 and p.max() == 1.0
    for year in np.unique(m.year):
        rows = m.year == year
        # within a ring, position grows with y (rank correlation close to 1)
        rank_y = np.argsort(np.argsort(m.y[rows]))
        rank_p = np.argsort(np.argsort(p[rows]))
        assert np.corrcoef(rank_y, rank_p)[0, 1] > 0.9


def test_tables_for_the_docs(calibration):
    text = morphometry.calibration_tables(calibration)
    assert text.count("\n| EW |") == 1 and "| 0.9–1.0 |" in text
    assert f"{calibration.tissues['LW'].radial_lumen_width_mean:.2f}" in text


def test_bad_files_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError):
        morphometry.read_morphometry(tmp_path / "none.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("YEAR,CA\n2007,12\n2008,13\n")
    with pytest.raises(InputError, match="CWTALL"):
        morphometry.read_morphometry(bad)


def test_the_docs_show_the_current_calibration(calibration, repo_root):
    """docs/tissue.md carries the tables computed from the CSV, verbatim."""
    page = (repo_root / "docs" / "tissue.md").read_text()
    for table in morphometry.calibration_tables(calibration).strip().split("\n\n"):
        assert table in page


def test_file_correlations_of_a_synthetic_table():
    """Two straight files. Lumen areas that double from cell to cell step by exactly ln 2: the
    steps do not spread, so ρ_L is its upper clip 0.95; wall thicknesses alternating thin and
    thick correlate by −1 along a file; random steps give ρ_L = 1 − s²/(2 ln(1 + cv²))."""
    rows = np.arange(8)
    x = np.concatenate([np.zeros(8), np.full(8, 30.0)])
    y = np.concatenate([40.0 * rows, 40.0 * rows + 20.0])
    area = np.tile(100.0 * 2.0 ** rows, 2)
    wall = np.tile(np.where(rows % 2, 3.0, 2.0), 2)
    m = morphometry.Morphometry(np.zeros(16, dtype=int), area, wall, x, y)
    rho_width, rho_wall = morphometry.file_correlations(m, np.ones(16, dtype=bool), radial_lumen_width_cv=0.3)
    assert rho_width == pytest.approx(0.95) and rho_wall == pytest.approx(-1.0)
    rng = np.random.default_rng(0)
    steps = rng.normal(0.0, 0.2, (2, 7))
    area = 100.0 * np.exp(np.concatenate([np.r_[0, np.cumsum(s)] for s in steps]))
    m = morphometry.Morphometry(np.zeros(16, dtype=int), area, wall, x, y)
    rho_width, _ = morphometry.file_correlations(m, np.ones(16, dtype=bool), radial_lumen_width_cv=0.3)
    assert rho_width == pytest.approx(1 - steps.ravel().std(ddof=1) ** 2 / (2 * np.log1p(0.09)))
    with pytest.raises(InputError, match="too few"):
        morphometry.file_correlations(m, np.zeros(16, dtype=bool), radial_lumen_width_cv=0.3)


def test_grown_cells_step_along_a_file_as_the_measured_ones(csv_path):
    """The along-file correlations reproduce the data's steps of the lumen area between linked
    cells (sd of ln(A'/A): 0.19 EW, 0.22 TW, 0.51 LW pooled over the rings) within 15 % on grown
    sections of 400 cells, and independent cells (ρ = 0) would step far more (> 1.25×)."""
    import dataclasses

    from dolfdens.tissue import descriptors

    m = morphometry.read_morphometry(csv_path)
    classes = morphometry.classify(m)
    for k, name in enumerate(morphometry.TISSUES):
        steps = []
        for year in np.unique(m.year):
            rows = np.nonzero(m.year == year)[0]
            links = descriptors.link_files(np.column_stack([m.x[rows], m.y[rows]]))
            links = links[(classes[rows][links[:, 0]] == k) & (classes[rows][links[:, 1]] == k)]
            steps.append(descriptors.size_steps(m.lumen_area[rows], links))
        data = np.concatenate(steps).std()
        params = grow.default_parameters(name)
        correlated = descriptors.describe_geometry(grow.grow_tissue(name, (20, 20), 11, params=params))
        independent = descriptors.describe_geometry(grow.grow_tissue(name, (20, 20), 11, params=dataclasses.replace(
            params, lumen_width_file_correlation=0.0, wall_thickness_file_correlation=0.0)))
        assert correlated.size_step_log_sd == pytest.approx(data, rel=0.15), name
        assert independent.size_step_log_sd > 1.25 * data, name
