"""The public API is documented: every name of each public namespace's ``__all__`` (the
namespaces the site's API reference is made of, ``docs/_ext.py``) resolves, has a docstring,
and so does every public method of its classes; every constant has its ``#:`` comment."""

from __future__ import annotations

import importlib
import importlib.util
import inspect
from pathlib import Path

import pytest

EXT = Path(__file__).resolve().parents[2] / "docs" / "_ext.py"


@pytest.fixture(scope="module")
def ext():
    spec = importlib.util.spec_from_file_location("usm_docs_ext", EXT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _undocumented_methods(cls) -> list[str]:
    out = []
    for attr, member in vars(cls).items():
        function = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
        if not attr.startswith("_") and inspect.isfunction(function):
            if not (inspect.getdoc(getattr(cls, attr)) or "").strip():  # an override may inherit its doc
                out.append(f"{cls.__name__}.{attr}")
    return out


def test_every_public_name_resolves_and_is_documented(ext):
    missing, count = [], 0
    for namespace in ext.API:
        module = importlib.import_module(namespace)
        for name in ext.public_names(namespace):
            obj = getattr(module, name)  # a lazy export must resolve
            count += 1
            if inspect.isclass(obj) or inspect.isroutine(obj):
                if not (obj.__doc__ or "").strip():
                    missing.append(f"{namespace}.{name}")
                if inspect.isclass(obj):
                    missing += [f"{namespace}.{m}" for m in _undocumented_methods(obj)]
            elif not ext.data_doc(namespace, name):
                missing.append(f"{namespace}.{name} (a constant without its #: comment)")
    assert count > 80
    assert missing == []


def test_an_undocumented_method_is_found(ext):
    class Bare:
        def visible(self):
            pass

        def _hidden(self):
            pass

    assert _undocumented_methods(Bare) == ["Bare.visible"]


def test_the_equation_map_finds_the_laws_citations(ext):
    """(4.39) is STA's law: its module cites "thesis (4.33)-(4.44)" and its class "(4.39)-(4.44)"."""
    found = ext.equation_map()
    assert "usm_dyn.controllers.motion.sta.STA" in found[(4, 39)]
    assert any(w.startswith("usm_dyn.plant") for w in found[(2, 48)])
