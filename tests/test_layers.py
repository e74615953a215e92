"""The import graph: layers import downward only, and there is no cycle.

The graph is read from the sources with :mod:`ast` (nothing is imported), so a
lazy import inside a function counts as much as one at the top of a module.
"""

from __future__ import annotations

import ast
import fnmatch
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Where each installed package lives in the repository (pyproject's package-dir).
PACKAGE_DIRS = {"usm_dyn": "usm_dyn", "usm_dyn.controllers": "controllers", "usm_dyn.codegen": "codegen",
                "usm_dyn.data": "urdf", "usm_dyn.sweep": "usm_dyn/sweep"}

#: The layers, lowest first: the modules in each, and the layers each may import
#: (its own always). Nothing may import the CLI.
LAYERS: dict[str, tuple[tuple[str, ...], frozenset[str]]] = {
    "model": (("usm_dyn.errors", "usm_dyn.version", "usm_dyn.data", "usm_dyn.ops", "usm_dyn.parameters",
               "usm_dyn.state",
               "usm_dyn.storage", "usm_dyn.hydrodynamics", "usm_dyn.urdf", "usm_dyn.model", "usm_dyn.observer",
               "usm_dyn.progress", "usm_dyn.simulation", "usm_dyn.native_integration", "usm_dyn.contact",
               "usm_dyn.sensor", "usm_dyn.scenarios", "usm_dyn.actuators", "usm_dyn.dynamic_parameters",
               "usm_dyn.model_error"),
              frozenset()),
    "backends": (("usm_dyn.compiled", "usm_dyn.backends", "usm_dyn.rollout", "usm_dyn"), frozenset({"model"})),
    "figures": (("usm_dyn.plotting",), frozenset({"model"})),
    "peers": (("usm_dyn.mujoco_peer",), frozenset({"model"})),
    "controllers": (("usm_dyn.controllers", "usm_dyn.controllers.*"), frozenset({"model", "backends", "figures"})),
    "codegen": (("usm_dyn.codegen", "usm_dyn.codegen.*"), frozenset({"model", "backends", "controllers"})),
    "viewer": (("usm_dyn.scene", "usm_dyn.viewer", "usm_dyn.screenshot"), frozenset({"model", "backends"})),
    "runs": (("usm_dyn.scenario_runs", "usm_dyn.sweep", "usm_dyn.sweep.*"),
             frozenset({"model", "backends", "figures", "controllers"})),
    "cli": (("usm_dyn.cli", "usm_dyn.__main__"),
            frozenset({"model", "backends", "figures", "controllers", "codegen", "viewer", "runs"})),
}

#: The one upward import: the backends reach codegen's build, lazily, in
#: ``usm_dyn.compiled._codegen`` alone.
SEAMS = {("usm_dyn.compiled", "usm_dyn.codegen.build")}


def project_modules() -> dict[str, Path]:
    """Every module of the installed package, by its import name."""
    modules = {}
    for package, folder in PACKAGE_DIRS.items():
        for path in sorted((ROOT / folder).glob("*.py")):
            modules[package if path.stem == "__init__" else f"{package}.{path.stem}"] = path
    return modules


MODULES = project_modules()


def imports_of(name: str, path: Path) -> list[tuple[str, bool]]:
    """``(imported project module, lazy)`` for every import in ``path``; lazy
    means inside a function. ``from pkg import sub`` names the submodule."""
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(), str(path))
    found = []

    def visit(node, lazy):
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((alias.name, inner) for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = name if is_package else name.rpartition(".")[0]
                    for _ in range(child.level - 1):
                        base = base.rpartition(".")[0]
                    module = f"{base}.{child.module}" if child.module else base
                else:
                    module = child.module
                for alias in child.names:
                    sub = f"{module}.{alias.name}"
                    found.append((sub if sub in MODULES else module, inner))
            visit(child, inner)

    visit(tree, False)
    # Only the project's own modules are layered (third-party imports are free).
    out = []
    for module, lazy in found:
        while module and module not in MODULES:
            module = module.rpartition(".")[0]
        if module and module.split(".")[0] == "usm_dyn":
            out.append((module, lazy))
    return out


def layer_of(module: str) -> str:
    for layer, (patterns, _) in LAYERS.items():
        if any(fnmatch.fnmatchcase(module, p) for p in patterns):
            return layer
    raise AssertionError(f"{module} is in no layer of LAYERS: add it to the table")


def edges() -> list[tuple[str, str, bool]]:
    return [(name, target, lazy) for name, path in MODULES.items() for target, lazy in imports_of(name, path)
            if target != name]


def test_every_module_has_a_layer():
    for module in MODULES:
        layer_of(module)


def test_layers_import_downward_only():
    upward = []
    for source, target, lazy in edges():
        a, b = layer_of(source), layer_of(target)
        if a != b and b not in LAYERS[a][1]:
            upward.append((source, target, lazy))
    seams = {(s, t) for s, t, _ in upward} & SEAMS
    assert {(s, t) for s, t, _ in upward} == seams, (
        "upward imports (source, target, lazy): " + repr([u for u in upward if (u[0], u[1]) not in SEAMS]))
    for source, target, lazy in upward:
        assert lazy, f"the seam {source} -> {target} must stay a lazy import inside a function"


def test_the_compiled_backend_reaches_codegen_only_through_its_seam():
    """One import of codegen from below it, in one function."""
    crossings = [(s, t) for s, t, _ in edges()
                 if layer_of(t) == "codegen" and layer_of(s) not in ("codegen", "cli")]
    assert crossings == sorted(SEAMS)  # one import statement, not one per use


def test_the_import_graph_has_no_cycle():
    """Depth-first search over every import, lazy ones included."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for source, target, _ in edges():
        graph[source].add(target)
    state: dict[str, int] = {}  # 1 on the stack, 2 done

    def visit(node, stack):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def test_nothing_imports_the_repository_folders_as_top_level_packages():
    """``controllers`` and ``codegen`` are installed as ``usm_dyn.controllers`` and
    ``usm_dyn.codegen``; a bare ``import controllers`` works only from the
    repository root, and would load a second copy of every module."""
    offenders = []
    folders = [*PACKAGE_DIRS.values(), "benchmarks", "tests"]
    for path in sorted(p for folder in folders for p in (ROOT / folder).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module] if isinstance(node, ast.ImportFrom) and not node.level and node.module
                     else [])
            offenders += [
                f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] in ("controllers", "codegen")
            ]
    assert not offenders


def test_the_layer_test_sees_an_upward_import(tmp_path, monkeypatch):
    """The checker itself: a model module importing the viewer is reported."""
    fake = tmp_path / "model.py"
    fake.write_text("import numpy\n\ndef f():\n    from usm_dyn.viewer import replay\n")
    assert imports_of("usm_dyn.model", fake) == [("usm_dyn.viewer", True)]
    monkeypatch.setitem(MODULES, "usm_dyn.model", fake)
    with pytest.raises(AssertionError, match="usm_dyn.viewer"):
        test_layers_import_downward_only()
