"""The package is a picture of the pipeline: imports only point down it (README, "Layout").

Every import of a dolfdens module — at the top of a file or inside a function — is checked against
the order of the layers below. A module may import from a lower layer, or from its own folder
(without a circle there); never from a higher layer, never from another folder of its own layer,
and never a private (``_name``) attribute of another module. The checker runs on the real package
and, in a test of its own, on a small package with deliberate violations.
"""
from __future__ import annotations

import ast
import pathlib

import pytest

#: From the bottom. A unit is a top-level module or a sub-package of dolfdens; the package root
#: itself (``__version__``) is below everything.
LAYERS = [
    ["dolfdens"],
    ["errors", "data"],
    ["log", "units"],
    ["_compat"],
    ["versions", "plotting", "p2_element"],
    ["native"],
    ["micromechanics", "tissue"],
    ["meshing"],
    ["model"],
    ["solvers"],
    ["contact"],
    ["cavities"],
    ["outputs"],
    ["protocols"],
    ["homogenization", "studies", "benchmarks"],
    ["cli"],
    ["__main__"],
]

from tests.paths import PACKAGE

#: Units that may touch private attributes of other objects: the compatibility module's job is to
#: reach into dolfinx's objects where their public API differs between versions.
PRIVATE_ALLOWED = {"_compat"}


def _module_name(path: pathlib.Path, root: pathlib.Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _imports(tree: ast.AST, module: str, is_package: bool) -> list[tuple[str, int, list[str]]]:
    """(imported module, line, names taken from it) for every import in a module's tree."""
    package_root = module.split(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno, []) for alias in node.names if alias.name.split(".")[0] == package_root]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import: resolve against this module's package
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == package_root:
                found.append((target, node.lineno, [alias.name for alias in node.names]))
    return found


def _foreign_names(tree: ast.AST, package: str) -> set[str]:
    """Names a module binds to other libraries' modules (``import akantu as aka``): their
    underscored names are those libraries' own API, not this package's private state."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.asname or alias.name.split(".")[0] for alias in node.names
                      if alias.name.split(".")[0] != package}
        elif isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").split(".")[0] != package:
            names |= {alias.asname or alias.name for alias in node.names}
    return names


def _private_attributes(tree: ast.AST, package: str) -> list[tuple[str, int]]:
    """``obj._name`` uses where obj is not ``self``, ``cls``, ``super()`` or another library's
    module: reaching into another object's or module's private state."""
    used = []
    foreign = _foreign_names(tree, package)
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")):
            continue
        owner = node.value
        if isinstance(owner, ast.Name) and (owner.id in ("self", "cls") or owner.id in foreign):
            continue
        if isinstance(owner, ast.Call) and isinstance(owner.func, ast.Name) and owner.func.id == "super":
            continue
        used.append((ast.unparse(node), node.lineno))
    return used


def layer_violations(root: pathlib.Path, layers: list[list[str]] = LAYERS) -> list[str]:
    """Every import of the package at ``root`` that breaks the layering, as readable lines."""
    rank = {unit: level for level, units in enumerate(layers) for unit in units}
    modules = {}
    for path in sorted(root.rglob("*.py")):
        name = _module_name(path, root)
        modules[name] = (path, ast.parse(path.read_text(), filename=str(path)))
    problems = []
    edges: dict[str, set[str]] = {name: set() for name in modules}
    for name, (path, tree) in modules.items():
        is_package = path.name == "__init__.py"
        unit = _unit(name)
        if unit not in rank:
            problems.append(f"{name}: the unit {unit!r} has no place in the layers")
            continue
        for target, line, names in _imports(tree, name, is_package):
            # `from dolfdens.solvers import stable` imports the module stable, not only the package
            submodules = [f"{target}.{n}" for n in names if f"{target}.{n}" in modules]
            targets = submodules + ([target] if len(submodules) < len(names) or not names else [])
            for imported in targets:
                other = _unit(imported)
                where = f"{path.relative_to(root.parent)}:{line}"
                if other not in rank:
                    problems.append(f"{where}: imports {imported}, whose unit {other!r} has no place in the layers")
                elif other != unit and rank[other] >= rank[unit]:
                    kind = "a higher layer" if rank[other] > rank[unit] else "another unit of its own layer"
                    problems.append(f"{where}: {name} imports {imported} from {kind} ({other} above or beside {unit})")
                if imported in modules and imported != name:
                    edges[name].add(imported)
            for n in names:
                if n.startswith("_") and not n.startswith("__") and f"{target}.{n}" not in modules:
                    problems.append(f"{path.relative_to(root.parent)}:{line}: imports the private name {n} of {target}")
        if unit not in PRIVATE_ALLOWED:
            for attribute, line in _private_attributes(tree, root.name):
                problems.append(f"{path.relative_to(root.parent)}:{line}: reaches into the private attribute {attribute}")
    problems += [f"import circle: {' → '.join(cycle)}" for cycle in _cycles(edges)]
    return problems


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected group of modules that import each other (Tarjan)."""
    index, low, stack, on_stack, groups = {}, {}, [], set(), []
    counter = [0]

    def visit(node):
        index[node] = low[node] = counter[0]
        counter[0] += 1
        stack.append(node)
        on_stack.add(node)
        for nxt in edges.get(node, ()):
            # a package's __init__ importing its own modules is how packages are made, not a circle
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            group = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.append(member)
                if member == node:
                    break
            if len(group) > 1:
                groups.append(sorted(group) + [sorted(group)[0]])

    for node in edges:
        if node not in index:
            visit(node)
    return groups


def test_imports_only_point_down_the_pipeline():
    problems = layer_violations(PACKAGE)
    assert not problems, "layering broken:\n" + "\n".join(problems)


def _write(root: pathlib.Path, files: dict[str, str]) -> pathlib.Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_the_checker_finds_every_kind_of_violation(tmp_path):
    """A small package with one violation of each kind: the checker names them all."""
    layers = [["pkg"], ["low"], ["middle"], ["high", "side"]]
    root = _write(tmp_path / "pkg", {
        "__init__.py": "",
        "low.py": "from pkg.middle import thing\n",                       # points up
        "middle/__init__.py": "",
        "middle/a.py": "from pkg.middle import b\n",                      # a ↔ b in one folder
        "middle/b.py": "def f():\n    from pkg.middle import a\n",         # (lazy import counts)
        "high.py": "from pkg import side\nfrom pkg.low import _secret\n",  # beside; private name
        "side.py": "import numpy as np\nimport pkg.middle.a as a\nx = a._hidden\ny = np._NoValue\n",  # private attribute
        "stray.py": "",                                                   # not in any layer
    })
    problems = "\n".join(layer_violations(root, layers))
    assert "pkg.low imports pkg.middle from a higher layer" in problems
    assert "pkg.high imports pkg.side from another unit of its own layer" in problems
    assert "imports the private name _secret of pkg.low" in problems
    assert "reaches into the private attribute a._hidden" in problems
    assert "np._NoValue" not in problems  # another library's names are its own business
    assert "import circle: pkg.middle.a → pkg.middle.b → pkg.middle.a" in problems
    assert "the unit 'stray' has no place in the layers" in problems


def test_the_checker_passes_a_clean_package(tmp_path):
    layers = [["pkg"], ["low"], ["high"]]
    root = _write(tmp_path / "pkg", {"__init__.py": "__version__ = '1'\n", "low.py": "from pkg import __version__\n",
                                     "high/__init__.py": "from pkg.high.part import f\n",
                                     "high/part.py": "from pkg.low import __version__\ndef f():\n    pass\n"})
    assert layer_violations(root, layers) == []


@pytest.mark.parametrize("unit", [u for level in LAYERS for u in level if u not in ("dolfdens", "__main__")])
def test_every_layer_exists(unit):
    """The list names real modules and packages (a renamed folder must be renamed here too)."""
    assert (PACKAGE / f"{unit}.py").is_file() or (PACKAGE / unit / "__init__.py").is_file()
