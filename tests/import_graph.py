"""The project's import graph, read from its sources with :mod:`ast` (nothing is imported).

Shared by the layer test (``tests/api/test_layers.py``) and the cache key's
check (``tests/codegen/test_codegen.py``), which compares codegen's own
reading of the generators' imports with this one.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Where each installed package tree lives in the repository (pyproject's package-dir).
PACKAGE_DIRS = {
    "usm_dyn": "usm_dyn",
    "usm_dyn.controllers": "controllers",
    "usm_dyn.codegen": "codegen",
    "usm_dyn.data": "urdf",
}


def project_modules() -> dict[str, Path]:
    """Every module of the installed package, by its import name, subpackages included."""
    modules = {}
    for package, folder in PACKAGE_DIRS.items():
        base = ROOT / folder
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if any(p in PACKAGE_DIRS.values() for p in parts[:1]) and package == "usm_dyn":
                continue
            if not all((base.joinpath(*rel.parts[:k]) / "__init__.py").exists() for k in range(1, len(rel.parts))):
                continue  # not inside a package (e.g. codegen/example)
            modules[".".join([package, *parts])] = path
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
