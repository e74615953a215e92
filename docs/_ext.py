"""The site's own Sphinx extension: the pages made from the code at build time.

- ``api/<namespace>.md``: one entry per name of the namespace's ``__all__``
  (:data:`API`), the directive chosen by what the name is (class, exception,
  function, constant);
- ``api/equations.md``: every "thesis (x.y)" that a module, class or function
  cites in its docstring, with where it is cited;
- ``cli.md``: every command of ``usm`` and its options, as ``--help`` prints them;
- ``api/index.md``: the list of the API pages.

The pages are written before Sphinx reads the sources and are not
committed (``docs/api/`` and ``docs/cli.md`` are in ``.gitignore``).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import pkgutil
import re
from collections import defaultdict
from pathlib import Path

#: A citation: "thesis (4.10)", "thesis (4.39)-(4.44)", "thesis (2.47), (2.48)".
_CITATION = re.compile(r"thesis\s*((?:\(\d+\.\d+\)(?:\s*(?:-|–|,|and|or)\s*)?)+)")
_EQUATION = re.compile(r"\((\d+)\.(\d+)\)")

#: The public namespaces and their pages' titles: each one's ``__all__`` is its API reference.
API = {
    "usm_dyn": "The model, the simulation and the results",
    "usm_dyn.controllers": "Controllers, the closed loop and the gain sets",
    "usm_dyn.codegen": "Generated C: entry points",
    "usm_dyn.experiments.sweep": "Sweeps and batches",
}

#: The packages whose docstrings the equation map reads.
PACKAGES = ("usm_dyn", "usm_dyn.controllers", "usm_dyn.codegen")


def _directive(obj) -> str:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    return "autofunction" if inspect.isroutine(obj) else "autodata"


def public_names(namespace: str) -> list[str]:
    """The documented names of ``namespace``: its ``__all__`` without dunders."""
    module = importlib.import_module(namespace)
    return [n for n in module.__all__ if not (n.startswith("__") and n.endswith("__"))]


def data_doc(namespace: str, name: str) -> str | None:
    """The ``#:`` comment of a constant where it is assigned: the first module (the namespace
    itself, then those of :data:`PACKAGES`) that assigns ``name`` with one (a constant
    carries no docstring of its own)."""
    from sphinx.pycode import ModuleAnalyzer

    modules = [importlib.import_module(namespace), *(m for package in PACKAGES for m in _modules(package))]
    for module in modules:
        try:
            docs = ModuleAnalyzer.for_module(module.__name__).find_attr_docs()
        except Exception:  # a module without source (built-in, compiled)
            continue
        text = docs.get(("", name))
        if text and module.__dict__.get(name) is getattr(importlib.import_module(namespace), name):
            return "\n".join(text).strip()
    return None


def _data_entry(namespace: str, name: str, obj) -> list[str]:
    doc = data_doc(namespace, name) or ""
    entry = [f".. py:data:: {name}"]
    if len(repr(obj)) <= 120:
        entry.append(f"   :value: {obj!r}")
    return [*entry, "", *(f"   {line}" for line in doc.splitlines()), ""]


def api_page(namespace: str, title: str) -> str:
    module = importlib.import_module(namespace)
    lines = [f"# `{namespace}`: {title}", ""]
    summary = inspect.getdoc(module) or ""
    lines += [summary.split("\n\n")[0], "", "```{eval-rst}", f".. currentmodule:: {namespace}", ""]
    for name in public_names(namespace):
        obj = getattr(module, name)
        directive = _directive(obj)
        if directive == "autodata":
            lines += _data_entry(namespace, name, obj)
        else:
            lines += [f".. {directive}:: {name}", ""]
    lines.append("```")
    return "\n".join(lines) + "\n"


@functools.cache
def _modules(package: str) -> tuple:
    return tuple(_walk(package))


def _walk(package: str):
    root = importlib.import_module(package)
    yield root
    for info in pkgutil.walk_packages(root.__path__, package + "."):
        if info.name.rsplit(".", 1)[-1].startswith("_") or ".data" in info.name:
            continue
        try:
            yield importlib.import_module(info.name)
        except ImportError:  # an optional heavy import (mujoco, dask) that this build lacks
            continue


def _documented(module):
    """``(qualified name, docstring)`` of the module, its classes, their methods and its functions."""
    yield module.__name__, inspect.getdoc(module) or ""
    for name, obj in vars(module).items():
        if getattr(obj, "__module__", None) != module.__name__ or name.startswith("_"):
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj):
            yield f"{module.__name__}.{name}", inspect.getdoc(obj) or ""
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if inspect.isfunction(member) and not attr.startswith("_"):
                    yield f"{module.__name__}.{name}.{attr}", inspect.getdoc(member) or ""


def equation_map() -> dict[tuple[int, int], list[str]]:
    """Thesis equation -> the objects whose docstrings cite it, sorted."""
    cited: dict[tuple[int, int], set[str]] = defaultdict(set)
    for package in PACKAGES:
        for module in _walk(package):
            for where, doc in _documented(module):
                for match in _CITATION.finditer(doc):
                    for chapter, number in _EQUATION.findall(match.group(1)):
                        cited[(int(chapter), int(number))].add(where)
    return {eq: sorted(cited[eq]) for eq in sorted(cited)}


def equations_page() -> str:
    lines = [
        "# Where each thesis equation lives in the code",
        "",
        "Collected at build time from the docstrings: every module, class and function that cites",
        '"thesis (x.y)". An equation cited by nothing here is not implemented as such',
        "(spec §8 says where the project departs from the thesis).",
        "",
        "| thesis equation | cited by |",
        "|---|---|",
    ]
    for (chapter, number), where in equation_map().items():
        lines.append(f"| ({chapter}.{number}) | " + "<br>".join(f"`{w}`" for w in where) + " |")
    return "\n".join(lines) + "\n"


def cli_page() -> str:
    """Every command of ``usm`` with its ``--help``, as the parser prints it."""
    import argparse

    from usm_dyn.cli.parser import build_parser

    parser = build_parser()
    lines = [
        "# The command line: `usm`",
        "",
        "Generated from the parser that `usm` runs (`usm_dyn.cli.parser.build_parser`): each",
        "section is what `usm COMMAND --help` prints.",
        "",
        "```text",
        parser.format_help().rstrip(),
        "```",
        "",
    ]
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in commands.choices.items():
        lines += [f"## `usm {name}`", "", "```text", sub.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


def write_pages(app) -> None:
    out = Path(app.srcdir) / "api"
    out.mkdir(exist_ok=True)
    api = app.config.usm_api
    pages = {f"{ns}.md": api_page(ns, title) for ns, title in api.items()}
    pages["equations.md"] = equations_page()
    toc = "\n".join(p.removesuffix(".md") for p in pages)
    pages["index.md"] = (
        "# API reference\n\nGenerated from the docstrings of the public namespaces (their `__all__`).\n"
        f"Units are stated on every argument.\n\n```{{toctree}}\n:maxdepth: 1\n\n{toc}\n```\n"
    )
    pages = {f"api/{name}": text for name, text in pages.items()}
    pages["cli.md"] = cli_page()
    for name, text in pages.items():
        path = Path(app.srcdir) / name
        if not path.exists() or path.read_text() != text:  # unchanged pages keep Sphinx's cache valid
            path.write_text(text)


def setup(app):
    app.add_config_value("usm_api", {}, "env")
    app.connect("builder-inited", write_pages)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
