"""Scenario ``thesis-motion`` (spec §5, thesis 4.5).

The thesis variant starts at rest with its z joints at pi/4 and its
end-effector frame at the origin. At t = 10 s the reference steps to
``[2, 0, 3, 0, 0, -0.5]`` through the reference filter; the run lasts 100 s.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping

import numpy as np

from usm_dyn.api import load
from usm_dyn.controllers.base import Controller
from usm_dyn.controllers.gain_sets import GAIN_SETS, LoopTiming, read_gain_file
from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.reference import (
    THRUSTER_FOLLOWABLE,
    ReferenceFilter,
    ReferenceFilterGains,
    StepReference,
)
from usm_dyn.controllers.motion.aidc import AIDC, AIDCGains
from usm_dyn.controllers.motion.nrac import NRAC, NRACGains
from usm_dyn.controllers.projection import ParameterBox
from usm_dyn.controllers.registry import MOTION_CONTROLLERS, motion_controller
from usm_dyn.errors import ParameterError, UsmError
from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.scenario import ClosedLoopScenario, run_closed_loop
from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.model_error import ModelMismatch
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints
from usm_dyn.simulation.result import SimulationResult

#: Final reference of spec §5 [m, rad].
THESIS_TARGET = (2.0, 0.0, 3.0, 0.0, 0.0, -0.5)
#: Step time of spec §5 [s].
THESIS_STEP_TIME = 10.0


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


@functools.lru_cache(maxsize=64)
def _named_set(controller: str, gain_set: str, usm: UsmModel, timing: LoopTiming):
    """A named set, made once per (controller, set, model, timing): a sweep checks
    the gains of every sample it draws, and the set's rule is the same for each.
    Safe to share: the gains are frozen and their matrices read-only."""
    return motion_controller(controller).gain_set(gain_set, usm, timing)


def controller_gains(
    controller: str,
    overrides=None,
    usm: UsmModel | None = None,
    gain_set: str = "thesis",
    timing: LoopTiming | None = None,
):
    """The gains of a thesis-motion controller: the set ``gain_set`` (spec §5's
    ``thesis``, or ``realistic`` for ``timing``: :mod:`usm_dyn.controllers.gain_sets`),
    with the fields in ``overrides`` replaced.

    Args:
        controller: A name of :data:`~usm_dyn.controllers.registry.MOTION_CONTROLLERS`.
        overrides: Field name to value. A matrix field (``K_D``) takes a
            matrix, its diagonal (a vector) or a number (that many times the
            identity).
        usm: The model the gains are for (default: the thesis variant, loaded).
        gain_set: ``thesis`` or ``realistic``.
        timing: What the loop must survive (default: continuous, ideal actuators).

    Raises:
        ParameterError: an unknown controller, set or field, or a value the gains refuse.
    """
    import dataclasses

    gains = _named_set(controller, gain_set, usm or load("thesis"), timing or LoopTiming())
    fields = [f.name for f in dataclasses.fields(gains)]
    unknown = sorted(set(overrides or {}) - set(fields))
    if unknown:
        raise ParameterError(f"gains of {controller}: unknown {unknown}; expected some of {fields}")
    values = {}
    for name, value in dict(overrides or {}).items():
        base = getattr(gains, name)
        if isinstance(base, np.ndarray) and base.ndim == 2 and np.ndim(value) < 2:
            from usm_dyn.controllers.gains import as_matrix

            value = as_matrix(name, value, base.shape[0])  # a number is that times I, a vector the diagonal
        values[name] = value
    return dataclasses.replace(gains, **values) if values else gains


def default_gain_set(controller: str, timing: LoopTiming) -> str:
    """The set a run gets without ``--gains`` (spec §9): ``thesis`` with ideal actuators and
    continuous control, else ``realistic`` where the controller derives one (``thesis`` otherwise)."""
    if timing.default_set == "realistic" and motion_controller(controller).has_realistic_gains():
        return "realistic"
    return "thesis"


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
    return motion_controller(name).with_thesis_gains(usm)


def run_actuation(controller: str, actuation: Actuation | None) -> Actuation:
    """The actuation a run of ``controller`` gets (default :class:`Actuation`'s): a controller that
    plans at its samples (the NMPC) runs at its own ``default_control_rate`` unless told another."""
    actuation = actuation or Actuation()
    cls = motion_controller(controller)
    if cls.plans and actuation.control_rate is None:
        actuation = dataclasses.replace(actuation, control_rate=cls.default_control_rate)
    return actuation


def thesis_motion_loop(
    controller: str = "aidc",
    theta=None,
    theta0=None,
    backend: str = "numpy",
    projection: ParameterBox | None = None,
    actuation: Actuation | None = None,
    model_error: ModelMismatch | None = None,
    gains=None,
    current=None,
    gain_set: str | None = None,
    reference_limit: bool = False,
):
    """The closed loop of spec §5 and its initial state ``x0``, as :func:`thesis_motion` runs them
    (the arguments are its own)."""
    actuation = run_actuation(controller, actuation)
    plant, model = plant_and_model(load("thesis", theta=theta, backend=backend), model_error, current)
    timing = actuation.timing(plant)
    gain_set = gain_set or default_gain_set(controller, timing)
    if gains is None and gain_set == "thesis":
        ctrl = make_controller(controller, model, theta0, projection)
    elif gains is None or isinstance(gains, Mapping):
        overrides = dict(gains or {})  # theta0 and projection are fields of the gains too
        if theta0 is not None:
            overrides["theta_hat0"] = tuple(theta0)
        if projection is not None:
            overrides["projection"] = projection
        ctrl = motion_controller(controller)(model, controller_gains(controller, overrides, model, gain_set, timing))
    elif theta0 is not None or projection is not None:
        raise ParameterError("gains: give theta0 and projection in the gains dataclass, not beside it")
    else:
        ctrl = motion_controller(controller)(model, gains)
    limit = THRUSTER_FOLLOWABLE if reference_limit else (np.inf,) * 6
    loop = ClosedLoop(
        plant,
        ctrl,
        StepReference(THESIS_TARGET, THESIS_STEP_TIME),
        ref_filter=ReferenceFilter(ReferenceFilterGains(acceleration_limit=limit)),
        **actuation.loop_options(plant),
    )
    x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
    return loop, x0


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
    gain_set: str | None = None,
    reference_limit: bool = False,
    controller_on: str = "host",
    progress: bool = False,
    observers: tuple = (),
) -> SimulationResult:
    """Run spec §5 with one controller.

    Args:
        controller: A name of :data:`~usm_dyn.controllers.registry.MOTION_CONTROLLERS`.
        theta: The plant's true drag coefficients (default spec §3).
        theta0: Initial estimate for AIDC (4) or NRAC (5).
        t_final: Duration [s].
        method, rtol, atol, fixed_step: Integrator; default the controller's ``solver``
            (:func:`~usm_dyn.experiments.scenario.run_closed_loop`).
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
            (:func:`thesis_gains`), with ``theta0`` and ``projection`` among them
            (a dataclass holds its own).
        current: Constant water velocity in the inertial frame [m/s] (default
            none, as spec §5); the plant meets it, the controller's model does not know it.
        gain_set: ``thesis`` or ``realistic`` (:mod:`usm_dyn.controllers.gain_sets`), the set
            ``gains`` replaces fields of; default :func:`default_gain_set` (spec §9).
        reference_limit: Limit the filtered reference's acceleration to
            :data:`~usm_dyn.controllers.loop.reference.THRUSTER_FOLLOWABLE` (spec §11; the metadata's
            ``reference_limit``); default off, as the thesis.
        controller_on: With sampled control, where the generated controller step runs:
            ``host`` (this process), ``sil`` or ``qemu``
            (:func:`~usm_dyn.experiments.in_the_loop.run_in_the_loop`).
        progress: Show a progress bar on a terminal.
        observers: Watch the run as it integrates (:mod:`usm_dyn.simulation.observers`).
    """
    loop, x0 = thesis_motion_loop(
        controller,
        theta,
        theta0,
        backend,
        projection,
        actuation,
        model_error,
        gains,
        current,
        gain_set,
        reference_limit,
    )
    ctrl = loop.controller
    if controller_on != "host":
        from usm_dyn.experiments.in_the_loop import run_in_the_loop

        result = run_in_the_loop(loop, x0, t_final, controller_on, dt_out, fixed_step)
    else:
        result = run_closed_loop(
            loop,
            x0,
            t_final,
            ctrl.solver,
            method=method,
            rtol=rtol,
            atol=atol,
            dt_out=dt_out,
            max_step=max_step,
            fixed_step=fixed_step,
            progress=progress,
            observers=observers,
        )
    meta = {
        **result.meta,
        "scenario": "thesis-motion",
        "current": loop.plant.current.tolist(),
        "model_error": None if model_error is None else model_error.describe(),
        "gain_set": gain_set or default_gain_set(controller, run_actuation(controller, actuation).timing(loop.plant)),
        "gain_overrides": sorted(gains) if isinstance(gains, Mapping) else [],
        "reference_limit": list(THRUSTER_FOLLOWABLE) if reference_limit else None,
    }
    return SimulationResult(result.t, result.x, result.layout, meta, result.signals)


@functools.cache
def _thesis_model():
    """The thesis variant on numpy, loaded once: the shapes and defaults of the gains come from it."""
    return load("thesis")


class ThesisMotion(ClosedLoopScenario):
    """Spec §5 (thesis 4.5): an end-effector step to ``[2, 0, 3, 0, 0, -0.5]`` at 10 s, every motion controller."""

    name = "thesis-motion"
    summary = "spec 5 / thesis 4.5: end-effector step to [2, 0, 3, 0, 0, -0.5] at t = 10 s, 100 s"
    variant = "thesis"
    t_final = 100.0
    controllers = tuple(MOTION_CONTROLLERS)
    default_controller = "aidc"
    main_metrics = (
        "rms_position_error_m",
        "max_position_error_m",
        "rms_orientation_error_rad",
        "max_abs_u_T_N",
        "energy_J",
        "settling_time_s",
    )

    def initial_state(self, usm: UsmModel) -> np.ndarray:
        return state_with_ee_at(usm, thesis_initial_joints(usm))

    def check_own(self, options, controller) -> None:
        if options.controller_on not in (None, "host") and motion_controller(controller).plans:
            raise UsmError(
                f"--controller-on {options.controller_on}: runs the generated controller step, and {controller} "
                "has none (it plans in Python at its samples); run it on the host"
            )
        if options.theta0 is not None:
            size = len(motion_controller(controller).with_thesis_gains(_thesis_model()).initial_state())
            if len(options.theta0) != size:
                raise UsmError(f"--theta0: expected {size} values for {controller}, got {len(options.theta0)}")
        self.default_gains(controller, options)  # the values the gains refuse, before anything runs

    def gain_choice(self, controller: str, options) -> tuple[str, dict]:
        """``(set, overrides)`` of a run: ``--gains`` (a set, or a file's set and fields) and ``--gain`` on top."""
        timing = self.actuation(options).timing(_thesis_model())
        name, overrides = options.gain_set, {}
        if name is not None and name not in GAIN_SETS:
            name, overrides = read_gain_file(name)
        overrides.update(options.gains or {})
        return name or default_gain_set(controller, timing), overrides

    def default_gains(self, controller: str, options=None):
        options = options or RunOptions()
        name, overrides = self.gain_choice(controller, options)
        timing = self.actuation(options).timing(_thesis_model())
        return controller_gains(controller, overrides, _thesis_model(), name, timing)

    def run(self, options, *, progress: bool = False, observers: tuple = ()) -> SimulationResult:
        from usm_dyn.controllers.motion.aidc import DRAG_BOX

        controller = options.controller or self.default_controller
        gain_set, overrides = self.gain_choice(controller, options)
        result = thesis_motion(
            controller,
            theta=options.theta,
            theta0=options.theta0,
            t_final=self.duration(options),
            fixed_step=options.fixed_step,
            projection=DRAG_BOX if options.projection else None,
            gains=overrides or None,
            gain_set=gain_set,
            reference_limit=bool(options.reference_limit),
            controller_on=options.controller_on or "host",
            progress=progress,
            observers=observers,
            **self.solver_options(options),
        )
        if options.gain_set is not None and options.gain_set not in GAIN_SETS:
            result.meta["gain_file"] = options.gain_set
        return result

    @property
    def metrics_type(self):
        from usm_dyn.experiments.metrics import RunMetrics

        return RunMetrics

    def metrics_function(self, label, result):
        from usm_dyn.experiments.metrics import run_metrics

        return run_metrics(label, result, t_step=THESIS_STEP_TIME)

    def figures(self, result, out_dir, tag):
        from usm_dyn.experiments.figures.motion import plot_run

        return plot_run(result, out_dir)

    def write_tables(self, rows, out_dir, stem):
        from usm_dyn.experiments.metrics import write_tables

        return write_tables(rows, out_dir, stem=stem)

    def markdown(self, rows):
        from usm_dyn.experiments.metrics import markdown_table

        return markdown_table(rows)
