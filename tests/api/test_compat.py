"""The import paths before the layer folders still work for one release, and warn."""

from __future__ import annotations

import subprocess
import sys

import pytest

import usm_dyn
from usm_dyn._compat import MOVED


@pytest.mark.parametrize("old", ["usm_dyn.model", "usm_dyn.controllers.aidc", "usm_dyn.sweep.task"])
def test_an_old_path_is_the_new_module_and_warns(old):
    """Run in a fresh interpreter: the old name binds the new module object."""
    new = MOVED[old]
    code = (
        f"import warnings; warnings.simplefilter('error')\n"
        f"import importlib, usm_dyn\n"
        f"try:\n    importlib.import_module({old!r})\nexcept DeprecationWarning as w:\n    print('warned', w)\n"
        f"warnings.simplefilter('ignore')\n"
        f"print(importlib.import_module({old!r}) is importlib.import_module({new!r}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0].startswith("warned") and "has moved to usm_dyn." in out[0] and out[1] == "True"


def test_a_split_module_finds_each_name_in_its_new_home():
    with pytest.warns(DeprecationWarning, match="usm_dyn.experiments.registry"):
        import usm_dyn.scenarios as old
    assert old.state_with_ee_at is usm_dyn.state_with_ee_at
    assert old.SCENARIOS is __import__("usm_dyn.experiments.registry", fromlist=["SCENARIOS"]).SCENARIOS
    with pytest.raises(AttributeError, match="no_such_name"):
        old.no_such_name


def test_old_names_of_the_simulation_and_backends_modules_warn():
    with pytest.warns(DeprecationWarning, match="usm_dyn.simulation.integrators.integrate"):
        from usm_dyn.simulation import integrate
    assert callable(integrate)
    with pytest.warns(DeprecationWarning, match="usm_dyn.load"):
        from usm_dyn.backends import load
    assert load is usm_dyn.load


def test_every_old_path_names_an_existing_module():
    import importlib.util

    for new in MOVED.values():
        for target in (new,) if isinstance(new, str) else new:
            assert importlib.util.find_spec(target) is not None, target
