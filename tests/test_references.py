"""The repository stands on its own: every document it refers to is in it.

Greps the package, the tests, the docs, the demos, the meshes' files, the tools, the README and the
Makefile for references to documents outside the repository (a brief, an issue tracker, a folder
beside the checkout) and checks that every page, section and link the project refers to exists:
``docs/NAME.md`` paths, ``docs/theory.md §N`` sections, and the relative links and anchors of the
Markdown pages. A test on deliberate offenders shows the checker finds each kind.
"""
from __future__ import annotations

import pathlib
import re

from tests.paths import REPO

#: What is searched: text files of these folders and these top-level files.
FOLDERS = ("dolfdens", "tests", "docs", "demos", "meshes", "tools", ".ci")
TOP_FILES = ("README.md", "Makefile", "pyproject.toml")
SUFFIXES = {".py", ".md", ".toml", ".c", ".h", ".json", ".sh", ".txt", ""}

#: References to documents that are not part of the repository.
FOREIGN = [
    (re.compile(r"\bSPEC\b"), "a brief that is not in the repository"),
    (re.compile(r"\.\./shared\b|\bshared/(data|tools)\b"), "a folder outside the repository"),
    (re.compile(r"\bthe issue\b|\bissue'?s\b|\bissue \d+|\bissues? #\d+", re.IGNORECASE), "an issue tracker"),
]
DOC_PATH = re.compile(r"\bdocs/([A-Za-z0-9_./-]+\.md)")
THEORY_SECTION = re.compile(r"theory(?:\.md)? §(\d+)")
MD_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def repository_files(root: pathlib.Path = REPO) -> list[pathlib.Path]:
    files = [root / name for name in TOP_FILES if (root / name).is_file()]
    for folder in FOLDERS:
        for path in sorted((root / folder).rglob("*")):
            if path.is_file() and path.suffix in SUFFIXES and "__pycache__" not in path.parts:
                files.append(path)
    return files


def anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def headings(page: pathlib.Path) -> set[str]:
    found, fenced = set(), False
    for line in page.read_text().splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and line.startswith("#"):
            found.add(anchor(line.lstrip("#")))
    return found


def problems(root: pathlib.Path = REPO, files: list[pathlib.Path] | None = None) -> list[str]:
    """Every reference to a missing or outside document, as 'file:line: what'."""
    theory = root / "docs" / "theory.md"
    sections = set(re.findall(r"^## (\d+)\.", theory.read_text(), re.MULTILINE)) if theory.is_file() else set()
    found = []
    for path in files if files is not None else repository_files(root):
        if path.resolve() == pathlib.Path(__file__).resolve():
            continue  # this file names the patterns it looks for
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        where = path.relative_to(root)
        for number, line in enumerate(text.splitlines(), start=1):
            for pattern, what in FOREIGN:
                if pattern.search(line):
                    found.append(f"{where}:{number}: refers to {what}: {line.strip()[:100]}")
            for page in DOC_PATH.findall(line):
                if not (root / "docs" / page).is_file():
                    found.append(f"{where}:{number}: docs/{page} does not exist")
            for section in THEORY_SECTION.findall(line):
                if section not in sections:
                    found.append(f"{where}:{number}: docs/theory.md has no section {section}")
            if path.suffix == ".md":
                for target in MD_LINK.findall(line):
                    if re.match(r"[a-z]+:", target):
                        continue  # a URL
                    file_part, _, fragment = target.partition("#")
                    linked = (path.parent / file_part).resolve() if file_part else path
                    if not linked.exists():
                        found.append(f"{where}:{number}: link to {target}: no such file")
                    elif fragment and linked.suffix == ".md" and fragment not in headings(linked):
                        found.append(f"{where}:{number}: link to {target}: no such heading")
    return found


def test_every_reference_is_to_a_document_in_the_repository():
    found = problems()
    assert not found, f"{len(found)} reference(s) to documents that are not in the repository:\n" + "\n".join(found)


def test_the_checker_finds_each_kind_of_reference(tmp_path):
    """A small repository with one offender of each kind, and a page whose references are all fine."""
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "theory.md").write_text("# Theory\n\n## 1. Units and axes\n\n## 2. Walls\n")
    (tmp_path / "docs" / "good.md").write_text("See [units](theory.md#1-units-and-axes), theory §2 and docs/theory.md.\n")
    bad = tmp_path / "docs" / "bad.md"
    bad.write_text("\n".join([
        "as SPEC §2 says",                      # a brief
        "data in ../shared/data",               # outside folder
        "the tolerance of the issue",           # an issue
        "see docs/nowhere.md",                  # missing page
        "see docs/theory.md §9",                # missing section
        "[a link](missing.md)",                 # missing file
        "[an anchor](theory.md#3-contact)",     # missing heading
    ]) + "\n")
    files = [tmp_path / "docs" / name for name in ("theory.md", "good.md", "bad.md")]
    found = problems(tmp_path, files)
    assert all("bad.md" in line for line in found)
    assert [int(line.split(":")[1]) for line in found] == [1, 2, 3, 4, 5, 6, 7]
