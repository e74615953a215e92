"""Backends: where a model's terms are evaluated, one :class:`~usm_dyn.plant.model.UsmModel` subclass each.

- ``"numpy"``: :class:`~usm_dyn.backends.numpy_model.NumpyUsmModel`, Pinocchio
  and numpy (its derivatives in casadi's virtual machine);
- ``"compiled"``: :class:`~usm_dyn.backends.compiled_model.CompiledUsmModel`,
  generated C compiled on first use.

Layer: imports the core (``errors``, ``ops``, ``storage``) and the plant.
Codegen sits above it: :func:`usm_dyn.load` hands a backend its generator.
"""

from __future__ import annotations

from usm_dyn.backends.compiled_model import CompiledUsmModel
from usm_dyn.backends.numpy_model import NumpyUsmModel
from usm_dyn.plant.model import UsmModel

#: Backend name -> model class.
BACKENDS: dict[str, type[UsmModel]] = {"numpy": NumpyUsmModel, "compiled": CompiledUsmModel}

__all__ = ["BACKENDS", "CompiledUsmModel", "NumpyUsmModel"]


def __getattr__(name: str):
    if name in ("load", "from_chain", "variants"):  # the old module usm_dyn.backends held the front door
        from usm_dyn import api  # the deprecated door forwards to the front one
        from usm_dyn._compat import warn_moved

        warn_moved(f"usm_dyn.backends.{name}", f"usm_dyn.{name}")
        return getattr(api, name)
    raise AttributeError(f"module 'usm_dyn.backends' has no attribute {name!r}")
