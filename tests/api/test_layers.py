"""The import graph: layers import downward only, and there is no cycle.

The graph is read from the sources with :mod:`ast` (nothing is imported), so a
lazy import inside a function counts as much as one at the top of a module.
A layer is a set of package prefixes: ``usm_dyn.plant`` holds every module
below ``usm_dyn/plant/``. The guide's layer table (``docs/guide/contributing.md``) is checked against
:data:`LAYERS`.
"""

from __future__ import annotations

import ast
import re

import pytest
from import_graph import MODULES, PACKAGE_DIRS, ROOT, imports_of

CORE = ("usm_dyn.errors", "usm_dyn.version", "usm_dyn.ops", "usm_dyn.storage", "usm_dyn._compat")

#: The layers, lowest first: their package prefixes, and the layers each may
#: import (its own always). ``usm_dyn`` itself is the package's face (its
#: ``__init__``), not a prefix of the others. Nothing may import the CLI.
LAYERS: dict[str, tuple[tuple[str, ...], frozenset[str]]] = {
    "core": (CORE, frozenset()),
    "plant": (("usm_dyn.plant", "usm_dyn.data"), frozenset({"core"})),
    "simulation": (("usm_dyn.simulation",), frozenset({"core", "plant"})),
    "backends": (("usm_dyn.backends",), frozenset({"core", "plant"})),
    "controllers": (("usm_dyn.controllers",), frozenset({"core", "plant", "simulation"})),
    "codegen": (("usm_dyn.codegen",), frozenset({"core", "plant", "simulation", "controllers"})),
    "api": (("usm_dyn.api", "usm_dyn"), frozenset({"core", "plant", "simulation", "backends", "codegen"})),
    "viewer": (("usm_dyn.viewer",), frozenset({"core", "plant", "simulation", "api"})),
    "experiments": (
        ("usm_dyn.experiments",),
        frozenset({"core", "plant", "simulation", "backends", "controllers", "codegen", "api", "viewer"}),
    ),
    "cli": (
        ("usm_dyn.cli", "usm_dyn.__main__"),
        frozenset(
            {"core", "plant", "simulation", "backends", "controllers", "codegen", "api", "viewer", "experiments"}
        ),
    ),
}

#: Imports that run upward on purpose: the deprecated doors that forward to
#: the front one (each a lazy import inside a function).
SHIMS = {("usm_dyn.backends", "usm_dyn.api")}


def layer_of(module: str) -> str:
    """The layer of the longest prefix that holds ``module`` (``usm_dyn`` itself holds only itself)."""
    best, length = None, -1
    for layer, (prefixes, _) in LAYERS.items():
        for p in prefixes:
            if (module == p or (p != "usm_dyn" and module.startswith(p + "."))) and len(p) > length:
                best, length = layer, len(p)
    if best is None:
        raise AssertionError(f"{module} is in no layer of LAYERS: add its package to the table")
    return best


def edges() -> list[tuple[str, str, bool]]:
    return [
        (name, target, lazy)
        for name, path in MODULES.items()
        for target, lazy in imports_of(name, path)
        if target != name
    ]


def test_every_module_has_a_layer_and_subpackages_are_walked():
    for module in MODULES:
        layer_of(module)
    assert "usm_dyn.controllers.motion.aidc" in MODULES and "usm_dyn.experiments.sweep.vary" in MODULES


def test_layers_import_downward_only():
    upward = []
    for source, target, lazy in edges():
        a, b = layer_of(source), layer_of(target)
        if a != b and b not in LAYERS[a][1]:
            upward.append((source, target, lazy))
    assert {(s, t) for s, t, _ in upward} <= SHIMS, "upward imports (source, target, lazy): " + repr(
        [u for u in upward if (u[0], u[1]) not in SHIMS]
    )
    for source, target, lazy in upward:
        assert lazy, f"the shim {source} -> {target} must stay a lazy import inside a function"


def test_the_import_graph_has_no_cycle():
    """Depth-first search over every import, lazy ones included."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for source, target, _ in edges():
        if (source, target) not in SHIMS:  # a deprecated door runs only when it is called
            graph[source].add(target)
    state: dict[str, int] = {}  # 1 on the stack, 2 done

    def visit(node, stack):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt) :] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def test_every_subpackage_says_what_its_layer_is_and_may_import():
    """Each ``__init__`` opens with a docstring that names its layer and what it may import."""
    for module, path in MODULES.items():
        if path.name != "__init__.py" or module in ("usm_dyn", "usm_dyn.data"):
            continue
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        assert re.search(r"^Layer:", doc, re.M), f"{path.relative_to(ROOT)}: no 'Layer:' line in its docstring"
        assert "import" in doc.split("Layer:", 1)[1], f"{path.relative_to(ROOT)}: say what the layer may import"


def test_the_guides_layer_table_is_this_table():
    text = (ROOT / "docs" / "guide" / "contributing.md").read_text()
    rows = re.findall(r"^\| `(\w+)` \| ([^|]+) \| ([^|]+) \|$", text, re.M)
    table = {
        name: (
            {p.strip("` ") for p in prefixes.split(",")},
            {m.strip("` ") for m in may.split(",") if m.strip() not in ("", "nothing")},
        )
        for name, prefixes, may in rows
    }
    expected = {name: (set(prefixes), set(may)) for name, (prefixes, may) in LAYERS.items()}
    assert table == expected, "docs/guide/contributing.md's layer table differs from LAYERS here"


def test_module_docstrings_cite_no_issue_numbers():
    """Users cannot see the issues: a module cites the spec section or a doc page."""
    offenders = [
        str(path.relative_to(ROOT))
        for path in MODULES.values()
        if re.search(r"\b[Ii]ssues? #?\d+", ast.get_docstring(ast.parse(path.read_text())) or "")
    ]
    assert not offenders


def test_nothing_imports_the_repository_folders_as_top_level_packages():
    """``controllers`` and ``codegen`` are installed as ``usm_dyn.controllers`` and
    ``usm_dyn.codegen``; a bare ``import controllers`` works only from the
    repository root, and would load a second copy of every module."""
    offenders = []
    folders = [*PACKAGE_DIRS.values(), "benchmarks", "tests"]
    for path in sorted(p for folder in folders for p in (ROOT / folder).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module]
                if isinstance(node, ast.ImportFrom) and not node.level and node.module
                else []
            )
            offenders += [
                f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] in ("controllers", "codegen")
            ]
    assert not offenders


def test_the_layer_test_sees_an_upward_import(tmp_path, monkeypatch):
    """The checker itself: a plant module importing the viewer is reported."""
    fake = tmp_path / "model.py"
    fake.write_text("import numpy\n\ndef f():\n    from usm_dyn.viewer import replay\n")
    assert imports_of("usm_dyn.plant.model", fake) == [("usm_dyn.viewer", True)]
    monkeypatch.setitem(MODULES, "usm_dyn.plant.model", fake)
    with pytest.raises(AssertionError, match="usm_dyn.viewer"):
        test_layers_import_downward_only()


def test_every_name_the_benchmarks_and_the_tests_import_from_the_project_exists():
    """Each ``from usm_dyn... import name`` in benchmarks/ and tests/, lazy ones inside
    functions included, names something that exists: a moved or renamed module or name
    fails here, not in a benchmark that runs only on request."""
    import importlib

    missing = []
    for path in sorted([*(ROOT / "benchmarks").glob("*.py"), *(ROOT / "tests").rglob("*.py")]):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.ImportFrom) or not (node.module or "").startswith("usm_dyn") or node.level:
                continue
            module = importlib.import_module(node.module)
            for alias in node.names:
                if not hasattr(module, alias.name):
                    try:
                        importlib.import_module(f"{node.module}.{alias.name}")
                    except ImportError:
                        missing.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.module}.{alias.name}")
    assert not missing, "\n".join(missing)
