"""Scenario ``thesis-motion`` (spec §5, thesis 4.5).

The thesis variant starts at rest with its z joints at pi/4 and its
end-effector frame at the origin. At t = 10 s the reference steps to
``[2, 0, 3, 0, 0, -0.5]`` through the reference filter; the run lasts 100 s.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from usm_dyn.api import load
from usm_dyn.controllers.base import Controller
from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.reference import StepReference
from usm_dyn.controllers.motion.aidc import AIDC, AIDCGains
from usm_dyn.controllers.motion.nrac import NRAC, NRACGains
from usm_dyn.controllers.projection import ParameterBox
from usm_dyn.controllers.registry import MOTION_CONTROLLERS
from usm_dyn.errors import ParameterError, VariantError
from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.model_error import ModelMismatch
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints
from usm_dyn.simulation.result import SimulationResult

#: Final reference of spec §5 [m, rad].
THESIS_TARGET = (2.0, 0.0, 3.0, 0.0, 0.0, -0.5)
#: Step time of spec §5 [s].
THESIS_STEP_TIME = 10.0

CONTROLLERS = ("id", "aidc", "sta", "nrac", "aidc-full")


@dataclass(frozen=True)
class SolverChoice:
    """Default integrator per controller. ID and AIDC are stiff (K_D = 500
    against the smallest inertia): BDF, as the thesis's ode15s. NRAC is
    smooth thanks to the thresholds of (4.79) but its gains grow large: BDF
    too (an explicit 5 ms step goes unstable near t = 17 s). STA switches
    (sgn): an adaptive step collapses at the sliding surface (measured: about
    6e5 evaluations per simulated second with RK45), so it runs at a fixed
    5 ms step, as a sampled controller would. The implicit runs resolve the
    plant velocities to ``atol_velocity`` (see :meth:`ClosedLoop.run`).

    On a compiled loop the implicit runs use ``compiled_method``: CVODES, the
    same variable-order BDF family, stepping in C over the generated loop
    (:mod:`usm_dyn.simulation.native`) at the same ``rtol`` and ``atol`` (one
    tolerance for every state there: ``atol``)."""

    method: str
    rtol: float
    atol: float
    fixed_step: float | None = None
    atol_velocity: float | None = None
    compiled_method: str | None = None


SOLVERS = {
    "id": SolverChoice("BDF", 1e-6, 1e-8, atol_velocity=1e-6, compiled_method="CVODES"),
    "aidc": SolverChoice("BDF", 1e-6, 1e-8, atol_velocity=1e-6, compiled_method="CVODES"),
    "sta": SolverChoice("RK23", 1e-4, 1e-6, fixed_step=5e-3),
    "nrac": SolverChoice("BDF", 1e-4, 1e-6, compiled_method="CVODES"),
    "aidc-full": SolverChoice("BDF", 1e-6, 1e-8, atol_velocity=1e-6, compiled_method="CVODES"),
}


def plant_and_model(usm, model_error: ModelMismatch | None, current=None):
    """``(plant, the controller's model)``: ``usm`` twice, or spec §10's pair.

    Args:
        usm: The model, without a current.
        model_error: Spec §10's model error, or None.
        current: Water velocity in the inertial frame [m/s] that the plant
            meets and the controller's model lacks (None: still water).
    """
    if model_error is not None and not isinstance(model_error, ModelMismatch):
        raise ParameterError(f"model_error: expected a ModelMismatch, got {type(model_error).__name__}")
    model = usm if model_error is None else model_error.controller_model(usm)
    plant = usm if current is None else usm.replace(current=current)
    return (plant if model_error is None else model_error.plant(plant)), model


def thesis_gains(controller: str, overrides=None, usm: UsmModel | None = None):
    """The thesis gains of a thesis-motion controller (spec §5), with the
    fields in ``overrides`` replaced.

    Args:
        controller: A name of :data:`CONTROLLERS`.
        overrides: Field name to value (a matrix field takes a matrix: scale
            the thesis's, ``thesis_gains("aidc").K_D``).
        usm: The model the gains are for (default: the thesis variant, loaded).

    Raises:
        ParameterError: an unknown controller or field, or a value the gains refuse.
    """
    import dataclasses

    if controller not in MOTION_CONTROLLERS:
        raise VariantError(f"unknown controller {controller!r}; expected one of {list(CONTROLLERS)}")
    gains = MOTION_CONTROLLERS[controller].with_thesis_gains(usm or load("thesis")).gains
    fields = [f.name for f in dataclasses.fields(gains)]
    unknown = sorted(set(overrides or {}) - set(fields))
    if unknown:
        raise ParameterError(f"gains of {controller}: unknown {unknown}; expected some of {fields}")
    return dataclasses.replace(gains, **dict(overrides or {}))


def make_controller(name: str, usm: UsmModel, theta0=None, projection: ParameterBox | None = None) -> Controller:
    """A controller of spec §5 with the thesis's gains.

    Args:
        name: ``id``, ``aidc``, ``sta`` or ``nrac``.
        usm: Model the controller knows.
        theta0: Initial estimate: 4 values for AIDC, 5 for NRAC; default zeros.
        projection: Box of AIDC's update (default none, as the thesis; spec
            §6's is :data:`~usm_dyn.controllers.motion.aidc.DRAG_BOX`).
    """
    n = usm.n_joints
    if theta0 is not None and name not in ("aidc", "nrac"):
        raise ParameterError(f"--theta0 applies to aidc and nrac only, not {name!r}")
    if projection is not None and name != "aidc":
        raise ParameterError(f"projection applies to aidc only, not {name!r}")
    if name == "aidc" and (theta0 is not None or projection is not None):
        return AIDC(
            usm, AIDCGains.thesis(n, theta_hat0=(0.0,) * 4 if theta0 is None else theta0, projection=projection)
        )
    if name == "nrac" and theta0 is not None:
        return NRAC(usm, NRACGains(theta_hat0=theta0))
    if name in MOTION_CONTROLLERS:
        return MOTION_CONTROLLERS[name].with_thesis_gains(usm)
    raise VariantError(f"unknown controller {name!r}; expected one of {list(CONTROLLERS)}")


def thesis_motion(
    controller: str = "aidc",
    theta=None,
    theta0=None,
    t_final: float = 100.0,
    method: str | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    dt_out: float = 0.05,
    fixed_step: float | None = None,
    max_step: float = np.inf,
    backend: str = "numpy",
    projection: ParameterBox | None = None,
    actuation: Actuation | None = None,
    model_error: ModelMismatch | None = None,
    gains=None,
    current=None,
    progress: bool = False,
    observers: tuple = (),
) -> SimulationResult:
    """Run spec §5 with one controller.

    Args:
        controller: ``id``, ``aidc``, ``sta`` or ``nrac``.
        theta: The plant's true drag coefficients (default spec §3).
        theta0: Initial estimate for AIDC (4) or NRAC (5).
        t_final: Duration [s].
        method, rtol, atol, fixed_step: Integrator; default :data:`SOLVERS`.
        max_step: Largest adaptive step [s].
        dt_out: Output spacing [s].
        backend: ``"numpy"`` or ``"compiled"`` (see :func:`usm_dyn.load`),
            for the plant and the controller's model alike.
        projection: Box of AIDC's update (default none, the thesis's update).
        actuation: Actuators, allocation and sampled control (default: the
            thesis's ideal actuators, ``pinv``, continuous control).
        model_error: The controller's model differs from the plant (spec §10,
            :class:`~usm_dyn.plant.model_error.ModelMismatch`); default none, as the thesis.
        gains: The controller's gains dataclass (e.g. :class:`~usm_dyn.controllers.motion.aidc.AIDCGains`),
            instead of the thesis's, or a mapping of fields that replace the thesis's
            (:func:`thesis_gains`); ``theta0`` and ``projection`` are then the gains' own.
        current: Constant water velocity in the inertial frame [m/s] (default
            none, as spec §5); the plant meets it, the controller's model does not know it.
        progress: Show a progress bar on a terminal.
        observers: Watch the run as it integrates (:mod:`usm_dyn.simulation.observers`).
    """
    plant, model = plant_and_model(load("thesis", theta=theta, backend=backend), model_error, current)
    if gains is None:
        ctrl = make_controller(controller, model, theta0, projection)
    elif theta0 is not None or projection is not None:
        raise ParameterError("gains: give theta0 and projection in the gains, not beside them")
    elif controller not in MOTION_CONTROLLERS:
        raise VariantError(f"unknown controller {controller!r}; expected one of {list(CONTROLLERS)}")
    else:
        if isinstance(gains, Mapping):
            gains = thesis_gains(controller, gains, model)
        ctrl = MOTION_CONTROLLERS[controller](model, gains)
    solver = SOLVERS[controller]
    loop = ClosedLoop(
        plant, ctrl, StepReference(THESIS_TARGET, THESIS_STEP_TIME), **(actuation or Actuation()).loop_options(plant)
    )
    x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
    explicit = method is not None or rtol is not None or atol is not None
    default_method = solver.compiled_method if loop.compiled and solver.compiled_method else solver.method
    result = loop.run(
        x0,
        t_final,
        method=default_method if method is None else method,
        rtol=solver.rtol if rtol is None else rtol,
        atol=solver.atol if atol is None else atol,
        dt_out=dt_out,
        max_step=max_step,
        fixed_step=fixed_step if (fixed_step is not None or explicit) else solver.fixed_step,
        atol_velocity=None if explicit else solver.atol_velocity,
        progress=progress,
        observers=observers,
    )
    meta = {
        **result.meta,
        "scenario": "thesis-motion",
        "current": plant.current.tolist(),
        "model_error": None if model_error is None else model_error.describe(),
    }
    return SimulationResult(result.t, result.x, result.layout, meta, result.signals)
