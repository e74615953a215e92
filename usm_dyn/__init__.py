"""usm-dyn: model, simulate and control underwater swimming manipulators.

Quick start::

    import usm_dyn
    usm = usm_dyn.load("thesis")
    result = usm_dyn.simulate(usm, x0, t_final=10.0)

Conventions (state layout, quaternion order, frames, signs) are in ``docs/concepts.md``
and in ``shared/spec/usm-model.md``, which this package implements.
Heavy optional parts (meshcat viewer, plotting) are imported on use only.
"""

from usm_dyn import _compat
from usm_dyn.api import from_chain, load, variants
from usm_dyn.backends import BACKENDS
from usm_dyn.errors import (
    CodegenError,
    ModelError,
    NonFiniteError,
    ParameterError,
    ResultFileError,
    StateError,
    UsmError,
    VariantError,
    ViewerError,
)
from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.parameters import THETA_NAMES, ChainSpec, HydroParams, load_parameters
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints
from usm_dyn.plant.state import StateLayout
from usm_dyn.simulation.open_loop import simulate
from usm_dyn.simulation.result import SimulationResult, load_result
from usm_dyn.simulation.rollout import rollout
from usm_dyn.version import __version__

_compat.install()

__all__ = [
    "BACKENDS",
    "CodegenError",
    "ChainSpec",
    "HydroParams",
    "ModelError",
    "NonFiniteError",
    "ParameterError",
    "ResultFileError",
    "SimulationResult",
    "StateError",
    "StateLayout",
    "THETA_NAMES",
    "UsmError",
    "UsmModel",
    "VariantError",
    "ViewerError",
    "__version__",
    "from_chain",
    "load",
    "load_parameters",
    "load_result",
    "rollout",
    "simulate",
    "state_with_ee_at",
    "thesis_initial_joints",
    "variants",
]
