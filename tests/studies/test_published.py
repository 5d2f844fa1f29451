"""A study's results without its runs: study.csv and curves.csv hold everything its figures are
drawn from, each figure carries the SHA-256 of the two tables, and the results committed in
docs/studies/ are checked to belong to their tables and to be made again from them alone (by hash:
pixels differ between platforms, hashes do not)."""
from __future__ import annotations

import csv
import pathlib
import re
import shutil

import pytest
from mpi4py import MPI

from dolfdens.cli import main
from dolfdens.errors import InputError
from dolfdens.studies import figures, folding, ring_direct, study_table, sweep

from tests.paths import REPO
from tests.studies.conftest import base_tables

PUBLISHED = REPO / "docs" / "studies"


def published_folders() -> list[pathlib.Path]:
    return sorted(p.parent for p in PUBLISHED.glob("*/" + study_table.STUDY_TABLE))


def pngs(folder: pathlib.Path) -> set[str]:
    return {p.name for p in folder.glob("*.png")}


def test_a_sweep_draws_its_figures_from_its_tables_and_publishes_them(tiny_mesh, tmp_path):
    data = {"study": {"strains": [0.01, 0.02]}, "base": base_tables(tiny_mesh),
            "grid": {"material.moisture": ["0%", "30%"]}}
    study = sweep.study_from_dict(data, tmp_path, "tiny", out=tmp_path / "study")
    result = sweep.run_sweep(study, MPI.COMM_SELF)
    assert set(result.statuses.values()) == {"finished"}
    tables = [study.out / study_table.STUDY_TABLE, study.out / study_table.STUDY_CURVES]
    digest = figures.tables_digest(tables)
    assert pngs(study.out) == {"work_vs_moisture.png", "stress_strain.png"}
    for name in pngs(study.out):
        assert figures.figure_tables(study.out / name) == digest
    # curves.csv holds each run's history at its output steps; study.csv its tissue and relative folder
    curves = study_table.read_curves(tables[1])
    for point in study.points:
        with open(study.folder(point) / "history.csv") as handle:
            history = list(csv.DictReader(handle))
        assert len(curves[point.name]["strain"]) == len(history) == 11
        assert curves[point.name]["stress_MPa"][-1] == float(history[-1]["stress_MPa"])
    rows = study_table.read_table(tables[0])
    assert [r["folder"] for r in rows] == [p.name for p in study.points] and {r["tissue"] for r in rows} == {"EW"}

    # published: the tables copied and the figures drawn from the copies; the runs are not needed
    published = tmp_path / "published"
    written = sweep.publish(study, published)
    assert {p.relative_to(published).as_posix() for p in written if p.parent == published} == {
        "study.csv", "curves.csv", "work_vs_moisture.png", "stress_strain.png"}
    # and the record of each run (dolfdens.studies.records), with nothing else
    assert {p.relative_to(published).parts[:2] for p in written if p.parent != published} == {
        ("runs", point.name) for point in study.points}
    shutil.rmtree(study.out)
    made = figures.table_figures(study, published, tmp_path / "again")
    assert {p.name for p in made} == pngs(published)
    for path in made:
        assert figures.figure_tables(path) == figures.tables_digest([published / "study.csv", published / "curves.csv"])
    # a table changed after its figures were drawn no longer matches them
    with open(published / "curves.csv", "a") as handle:
        handle.write(f"{study.points[0].name},0.5,1.0,0.1\n")
    assert figures.figure_tables(published / "stress_strain.png") != figures.tables_digest(
        [published / "study.csv", published / "curves.csv"])


def test_figures_from_tables_need_both_tables(tiny_mesh, tmp_path):
    study = sweep.study_from_dict({"base": base_tables(tiny_mesh), "grid": {"material.red": [0.5]}}, tmp_path, "s",
                                  out=tmp_path / "empty")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="study.csv is missing"):
        figures.table_figures(study)
    with pytest.raises(InputError, match="run the sweep"):
        sweep.publish(study, tmp_path / "out")


@pytest.mark.parametrize("folder", published_folders(), ids=lambda p: p.name)
def test_committed_study_figures_belong_to_their_tables(folder, tmp_path):
    """Each folder of docs/studies/ comes from the study file of its name in demos/studies/; its
    figures carry the hashes of its committed tables, and the same figures are made from them."""
    source = REPO / "demos" / "studies" / f"{folder.name}.toml"
    assert source.is_file(), f"{folder} has no study file {source.name} in demos/studies"
    study = sweep.load_study(source, out=folder)
    digest = figures.tables_digest([folder / study_table.STUDY_TABLE, folder / study_table.STUDY_CURVES])
    committed = pngs(folder)
    assert committed, f"{folder} has tables but no figures"
    for name in committed:
        assert figures.figure_tables(folder / name) == digest, f"{folder / name} was not drawn from these tables"
    made = figures.table_figures(study, folder, tmp_path)
    assert {p.name for p in made} == committed
    assert all(figures.figure_tables(p) == digest for p in made)
    rows = study_table.read_table(folder / study_table.STUDY_TABLE)
    assert [r["name"] for r in rows] == [p.name for p in study.points]


def test_figures_from_tables_on_the_command_line(tiny_mesh, tmp_path, capsys, monkeypatch):
    (tmp_path / "s.toml").write_text(f"""
[study]
strains = [0.01]
[base.tissue]
mesh = "{tiny_mesh}"
[base.protocol]
strain = 0.01
[base.numerics]
step_time = "0.05 s"
outputs = 10
target_time_increment = "6e-5 s"
[base.output]
field_frames = 2
snapshot_strains = []
plots = false
[grid]
"material.moisture" = ["12%"]
""")
    monkeypatch.chdir(tmp_path)
    out = ["--out", "o"]  # relative to the working directory: the table's paths are relative to the table
    assert main(["sweep", str(tmp_path / "s.toml"), *out, "--no-figures"]) == 0
    assert "P1 moisture-12pct  " in capsys.readouterr().out  # a sweep's progress lines name their point
    assert pngs(tmp_path / "o") == set()
    assert main(["sweep", str(tmp_path / "s.toml"), *out, "--from-tables"]) == 0
    assert pngs(tmp_path / "o") == {"work_vs_moisture.png", "stress_strain.png"}
    row = study_table.read_table(tmp_path / "o" / "study.csv")[0]
    assert row["folder"] == "moisture-12pct"
    assert main(["sweep", str(tmp_path / "s.toml"), *out, "--from-tables", "--table-only"]) == 2
    # published with its run's record; the study folder lost: a dry run shows the run as recorded,
    # and --table-only --publish puts it back before writing the table
    assert main(["sweep", str(tmp_path / "s.toml"), *out, "--table-only", "--publish", "pub"]) == 0
    shutil.rmtree(tmp_path / "o")
    capsys.readouterr()
    assert main(["sweep", str(tmp_path / "s.toml"), *out, "--dry-run", "--publish", "pub"]) == 0
    assert re.search(r"moisture-12pct\s+recorded", capsys.readouterr().out)
    assert not (tmp_path / "o" / "moisture-12pct").exists()  # a dry run changes nothing
    assert main(["sweep", str(tmp_path / "s.toml"), *out, "--table-only", "--publish", "pub"]) == 0
    again = study_table.read_table(tmp_path / "o" / "study.csv")[0]
    assert again["status"] == "finished" and again["work_pJ@0.01"] == row["work_pJ@0.01"]


def published_foldings() -> list[pathlib.Path]:
    return sorted(p.parent for p in PUBLISHED.glob("*/" + folding.TABLES[-1]))


def published_ring_comparisons() -> list[pathlib.Path]:
    return sorted(p.parent for p in PUBLISHED.glob("*/" + ring_direct.COMPARISON_TABLE))


@pytest.mark.parametrize("folder", published_foldings(), ids=lambda p: p.name)
def test_committed_folding_figures_belong_to_their_tables(folder, tmp_path):
    """A published folding analysis (dolfdens folding RUN --out docs/studies/NAME): its figures carry
    the hashes of its tables and are made again from them and the committed geometry they name."""
    digest = figures.tables_digest([folder / name for name in folding.TABLES])
    committed = pngs(folder)
    assert committed == {figures.COLLAPSE_MAP, figures.LOCALISATION}
    assert all(figures.figure_tables(folder / name) == digest for name in committed)
    made = figures.folding_figures(folder, out=tmp_path)
    assert {p.name for p in made} == committed and all(figures.figure_tables(p) == digest for p in made)


@pytest.mark.parametrize("folder", published_ring_comparisons(), ids=lambda p: p.name)
def test_committed_ring_comparison_belongs_to_its_tables(folder, tmp_path):
    """A published ring comparison (dolfdens ring-profile --direct): ring_direct.png carries the
    hashes of its two tables and is made again from them alone."""
    digest = figures.tables_digest([folder / ring_direct.COMPARISON_TABLE, folder / ring_direct.CURVES_TABLE])
    assert figures.figure_tables(folder / "ring_direct.png") == digest
    made = figures.ring_direct_from_tables(folder, tmp_path / "ring_direct.png")
    assert figures.figure_tables(made) == digest


def test_the_plateau_columns_are_recomputed_from_the_curves(tmp_path):
    """tools/refresh_study_metrics.py on a copy of a published study: its tables as committed are what
    the current definitions give (nothing changes, byte for byte); a collapse cell edited by hand is
    put back to the value dolfdens.studies.metrics.plateau takes from the run's curve."""
    import importlib.util

    from dolfdens.studies import metrics

    spec = importlib.util.spec_from_file_location("refresh", REPO / "tools" / "refresh_study_metrics.py")
    refresh = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(refresh)
    copy = tmp_path / "p1_corners_lw_small"
    shutil.copytree(PUBLISHED / "p1_corners_lw_small", copy)
    study_file = REPO / "demos" / "studies" / "p1_corners_lw_small.toml"
    committed = (copy / "study.csv").read_bytes()
    assert refresh.refresh(study_file, copy) == []
    assert (copy / "study.csv").read_bytes() == committed
    rows = (copy / "study.csv").read_text().splitlines()
    header = rows[0].split(",")
    cells = rows[1].split(",")
    column = header.index("collapse_strain")
    cells[column] = "0.5"
    (copy / "study.csv").write_text("\n".join([rows[0], ",".join(cells), *rows[2:]]) + "\n")
    name = cells[0]
    assert refresh.refresh(study_file, copy) == [name]
    curve = study_table.read_curves(copy / "curves.csv")[name]
    expected = metrics.plateau(curve["strain"], curve["stress_MPa"]).collapse_strain
    assert study_table.read_table(copy / "study.csv")[0]["collapse_strain"] == expected != 0.5
    digest = figures.tables_digest([copy / "study.csv", copy / "curves.csv"])
    assert all(figures.figure_tables(png) == digest for png in copy.glob("*.png"))  # drawn again
