"""The numpy backend: :class:`~usm_dyn.plant.model.UsmModel` on Pinocchio and numpy.

Its exact derivatives, regressor and rollout steps are evaluated by casadi's
virtual machine from the same generated expressions as the compiled
backend's, so it needs no C compiler. :func:`usm_dyn.load` hands it the code
generator (:class:`usm_dyn.codegen.generator.Generator`) that builds them.
"""

from __future__ import annotations

import numpy as np

from usm_dyn.plant.model import UsmModel


class NumpyUsmModel(UsmModel):
    """The numpy backend (see the module docstring).

    Args:
        generator: What builds the generated expressions
            (:class:`usm_dyn.codegen.generator.Generator`); without it the
            methods that need them raise :class:`~usm_dyn.errors.ModelError`.
        Other arguments: as :class:`~usm_dyn.plant.model.UsmModel`.
    """

    def __init__(self, *args, generator=None, **kwargs):
        super().__init__(*args, **kwargs)
        self._generator = generator

    def _backend_options(self) -> dict:
        return {"generator": self._generator}

    def generated_functions(self, group: str) -> dict:
        if self._generator is None:
            return super().generated_functions(group)
        cache = self.__dict__.setdefault("_vm_functions", {})
        if group not in cache:
            cache[group] = self._generator.functions(self, group)
        return cache[group]

    def _generated_function(self, group, name, *constants):
        f = self.generated_functions(group)[name]

        def call(*args):
            return tuple(np.array(out) for out in f.call([*args, *constants]))

        return call
