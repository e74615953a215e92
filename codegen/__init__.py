"""Generated C: casadi expressions of the model and the controllers, their C code, the compiled libraries.

- :mod:`~usm_dyn.codegen.generators`: the expressions (the symbolic model read
  off Pinocchio, the derivatives, the AIDC step, the closed loops) and the
  groups they are compiled in;
- :mod:`~usm_dyn.codegen.compiler`: the C compiler, the cache and the binding;
- :mod:`~usm_dyn.codegen.build`: the entry points, :func:`generate` (the C
  sources of a group, for an embedded project) and :func:`load_library`
  (the compiled library, through the cache), and the generator that
  :func:`usm_dyn.load` hands the backends.

The entry points are attributes of this package (imported on first use).
``codegen/README.md`` documents the functions, memory and thread safety.

Layer: codegen may import the core, the plant, simulation and the
controllers (it compiles their laws); the backends never import it.
"""

from __future__ import annotations

import importlib

#: Each entry point and the module that defines it.
_EXPORTS = {
    "generate": "usm_dyn.codegen.build",
    "load_library": "usm_dyn.codegen.build",
    "GROUPS": "usm_dyn.codegen.generators.groups",
    "Generator": "usm_dyn.codegen.generator",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'usm_dyn.codegen' has no attribute {name!r}")


__all__ = list(_EXPORTS)
