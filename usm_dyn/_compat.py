"""The import paths of release 0.x before the layer folders, kept for one release: they import and warn.

``import usm_dyn.model`` (and ``from usm_dyn.controllers.aidc import AIDC``,
``python -m usm_dyn.controllers.actuator_study``, Dask's ``--preload
usm_dyn.sweep.task``) finds the module at its new place, emits a
:class:`DeprecationWarning` naming it, and binds the old name to the same
module object, so that both names share one module state. A path whose
module was split (``usm_dyn.scenarios``) gives a module that looks each
name up in the new ones.

:func:`install` puts the finder first on :data:`sys.meta_path` (``import
usm_dyn`` does it): it answers for the old names alone, and it must come
before the path finder, which would otherwise load ``usm_dyn.sweep.task``
a second time from the aliased package's folder.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types
import warnings

#: Old module -> its new module, or the new modules its names went to.
MOVED: dict[str, str | tuple[str, ...]] = {
    "usm_dyn.actuators": "usm_dyn.plant.actuators",
    "usm_dyn.codegen.aidc_step": "usm_dyn.codegen.generators.aidc_step",
    "usm_dyn.codegen.binding": "usm_dyn.codegen.compiler.binding",
    "usm_dyn.codegen.closed_loop": "usm_dyn.codegen.generators.closed_loop",
    "usm_dyn.codegen.derivatives": "usm_dyn.codegen.generators.derivatives",
    "usm_dyn.codegen.reference": "usm_dyn.experiments.c_example",
    "usm_dyn.codegen.symbolic": "usm_dyn.codegen.generators.symbolic",
    "usm_dyn.codegen.toolchain": "usm_dyn.codegen.compiler.toolchain",
    "usm_dyn.compiled": "usm_dyn.backends.compiled_model",
    "usm_dyn.contact": "usm_dyn.plant.contact",
    "usm_dyn.controllers.actuation": "usm_dyn.controllers.loop.actuation",
    "usm_dyn.controllers.actuator_study": "usm_dyn.experiments.studies.actuators",
    "usm_dyn.controllers.aidc": "usm_dyn.controllers.motion.aidc",
    "usm_dyn.controllers.aidc_full": "usm_dyn.controllers.motion.aidc_full",
    "usm_dyn.controllers.allocation": "usm_dyn.controllers.loop.allocation",
    "usm_dyn.controllers.closed_loop": "usm_dyn.controllers.loop.closed_loop",
    "usm_dyn.controllers.figures": "usm_dyn.experiments.figures.motion",
    "usm_dyn.controllers.force": "usm_dyn.controllers.interaction.force",
    "usm_dyn.controllers.full_aidc_study": "usm_dyn.experiments.studies.full_aidc",
    "usm_dyn.controllers.impedance": "usm_dyn.controllers.interaction.impedance",
    "usm_dyn.controllers.inverse_dynamics": "usm_dyn.controllers.motion.inverse_dynamics",
    "usm_dyn.controllers.kinematics": "usm_dyn.controllers.loop.kinematics",
    "usm_dyn.controllers.linearization": "usm_dyn.controllers.loop.linearization",
    "usm_dyn.controllers.metrics": "usm_dyn.experiments.metrics",
    "usm_dyn.controllers.nrac": "usm_dyn.controllers.motion.nrac",
    "usm_dyn.controllers.outer_loop": "usm_dyn.controllers.interaction.outer_loop",
    "usm_dyn.controllers.reference": "usm_dyn.controllers.loop.reference",
    "usm_dyn.controllers.report": "usm_dyn.experiments.reports",
    "usm_dyn.controllers.scenario": "usm_dyn.experiments.thesis_motion",
    "usm_dyn.controllers.sta": "usm_dyn.controllers.motion.sta",
    "usm_dyn.controllers.tracking": "usm_dyn.controllers.loop.tracking",
    "usm_dyn.controllers.valve": "usm_dyn.experiments.thesis_valve",
    "usm_dyn.controllers.valve_figures": "usm_dyn.experiments.figures.valve",
    "usm_dyn.dynamic_parameters": "usm_dyn.plant.dynamic_parameters",
    "usm_dyn.hydrodynamics": "usm_dyn.plant.hydrodynamics",
    "usm_dyn.model": "usm_dyn.plant.model",
    "usm_dyn.model_error": "usm_dyn.plant.model_error",
    "usm_dyn.mujoco_peer": "usm_dyn.plant.mujoco_model",
    "usm_dyn.native_integration": "usm_dyn.simulation.native",
    "usm_dyn.observer": "usm_dyn.simulation.observers",
    "usm_dyn.parameters": "usm_dyn.plant.parameters",
    "usm_dyn.plotting": "usm_dyn.experiments.figures.passive",
    "usm_dyn.progress": "usm_dyn.simulation.progress",
    "usm_dyn.scenario_runs": ("usm_dyn.experiments.runs", "usm_dyn.experiments.options"),
    "usm_dyn.scenarios": ("usm_dyn.experiments.registry", "usm_dyn.plant.poses"),
    "usm_dyn.scene": "usm_dyn.viewer.scene",
    "usm_dyn.screenshot": "usm_dyn.viewer.screenshot",
    "usm_dyn.sensor": "usm_dyn.plant.sensor",
    "usm_dyn.state": "usm_dyn.plant.state",
    "usm_dyn.sweep": "usm_dyn.experiments.sweep",
    "usm_dyn.sweep.definition": "usm_dyn.experiments.sweep.definition",
    "usm_dyn.sweep.engines": "usm_dyn.experiments.sweep.engines",
    "usm_dyn.sweep.report": "usm_dyn.experiments.sweep.report",
    "usm_dyn.sweep.runner": "usm_dyn.experiments.sweep.runner",
    "usm_dyn.sweep.table": "usm_dyn.experiments.sweep.table",
    "usm_dyn.sweep.task": "usm_dyn.experiments.sweep.task",
    "usm_dyn.sweep.vary": "usm_dyn.experiments.sweep.vary",
    "usm_dyn.urdf": "usm_dyn.plant.urdf",
}


def warn_moved(old: str, new: str, stacklevel: int = 3) -> None:
    """The one warning of every old path."""
    warnings.warn(
        f"{old} has moved to {new}; the old path goes in the next release", DeprecationWarning, stacklevel=stacklevel
    )


class _Alias(importlib.abc.Loader):
    """Loads an old name as its new module (one target) or as a view of several."""

    def __init__(self, old: str, new: str | tuple[str, ...]):
        self.old, self.new = old, new

    def create_module(self, spec):
        if isinstance(self.new, str):
            return importlib.import_module(self.new)
        view = types.ModuleType(self.old, f"Deprecated: the names of {self.old}, now in {', '.join(self.new)}.")
        targets = self.new

        def __getattr__(name):
            for target in targets:
                module = importlib.import_module(target)
                if hasattr(module, name):
                    return getattr(module, name)
            raise AttributeError(f"module {self.old!r} has no attribute {name!r}")

        view.__getattr__ = __getattr__
        return view

    def exec_module(self, module):
        warn_moved(self.old, self.new if isinstance(self.new, str) else " and ".join(self.new), stacklevel=8)

    def get_code(self, fullname):  # python -m OLD runs the new module's code
        if not isinstance(self.new, str):
            raise ImportError(f"{self.old} was split into {self.new}: run one of them")
        spec = importlib.util.find_spec(self.new)
        warn_moved(self.old, self.new)
        return spec.loader.get_code(self.new)

    def is_package(self, fullname):
        return isinstance(self.new, str) and importlib.util.find_spec(self.new).submodule_search_locations is not None


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        new = MOVED.get(fullname)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Alias(fullname, new))


def install() -> None:
    """Put the finder of the old paths first on :data:`sys.meta_path` (once)."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _MovedFinder())
