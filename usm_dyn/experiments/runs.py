"""One run of a named scenario from the options of ``usm simulate``.

:class:`RunOptions` holds everything that defines a run (the scenario's
options of ``usm simulate``, plus controller gains); :func:`run_scenario`
runs it and :func:`summary_metrics` gives the one-row summary that ``usm
simulate --plot`` writes as CSV. The command line and the sweeps
(:mod:`usm_dyn.experiments.sweep`) both run through here, so a sample of a sweep is
exactly the ``usm simulate`` run with the same options.
"""

from __future__ import annotations

import dataclasses

from usm_dyn.errors import ParameterError, UsmError
from usm_dyn.experiments.options import RunOptions
from usm_dyn.simulation.result import SimulationResult

#: Output spacing of the passive scenario [s] (closed loop: 0.05 s).
PASSIVE_DT_OUT = 0.01


def _given(value, default):
    """The option's value when given (0 included), else the default."""
    return default if value is None else value


def check_run(scenario: str, options: RunOptions | None = None):
    """Check that every option applies to the scenario, before anything runs.

    Returns:
        ``(scenario, controller)``: the :class:`~usm_dyn.experiments.scenarios.Scenario`
        and the controller's name (None in ``passive``).

    Raises:
        UsmError: an unknown scenario or controller, or an option that does not apply.
    """
    from usm_dyn.experiments.scenarios import get_scenario

    sc = get_scenario(scenario)
    o = options or RunOptions()
    if not isinstance(o, RunOptions):
        raise ParameterError(f"options: expected RunOptions, got {type(o).__name__}")
    valve_only = [
        flag
        for flag, value in (
            ("--stuck", o.stuck),
            ("--sensor-noise", o.sensor_noise),
            ("--seed", None if o.model_error is not None else o.seed),
            ("--fc-law", o.fc_law),
            ("--adapt-valve", o.adapt_valve),
        )
        if value not in (None, False)
    ]
    if valve_only and sc.name != "thesis-valve":
        raise UsmError(f"{', '.join(valve_only)}: for thesis-valve only, not {sc.name!r}")
    if not sc.controllers:
        if o.controller is not None or o.theta0 is not None or o.fixed_step is not None or o.gains:
            raise UsmError(
                f"scenario {sc.name!r} has no controller; --controller, --theta0, --fixed-step and gains do not apply"
            )
        actuation = [
            flag
            for flag, value in (
                ("--actuators", o.actuators),
                ("--allocation", o.allocation),
                ("--control-rate", o.control_rate),
                ("--delay-samples", o.delay_samples),
            )
            if value is not None
        ]
        if actuation:
            raise UsmError(f"scenario {sc.name!r} commands no actuators; {', '.join(actuation)} do not apply")
        if o.model_error is not None:
            raise UsmError(
                f"scenario {sc.name!r} has no controller whose model could be wrong; --model-error does not apply"
            )
        return sc, None
    controller = o.controller or sc.default_controller
    if controller not in sc.controllers:
        raise UsmError(f"unknown controller {controller!r} for {sc.name}; expected one of {list(sc.controllers)}")
    if sc.name == "thesis-valve":
        if o.theta0 is not None or o.fixed_step is not None:
            raise UsmError("--theta0 and --fixed-step do not apply to thesis-valve")
        if o.gains:
            raise UsmError("gains apply to thesis-motion; thesis-valve runs the gains of spec 6")
        if o.fc_law is not None and controller != "fc":
            raise UsmError(f"--fc-law applies to the fc controller, not {controller!r}")
    else:
        if o.projection and controller != "aidc":
            raise UsmError(f"--projection applies to aidc, not {controller!r}")
        if o.gains and (o.theta0 is not None or o.projection):
            raise UsmError("gains: give theta_hat0 and projection among the gains, not as --theta0 or --projection")
    return sc, controller


def run_scenario(
    scenario: str, options: RunOptions | None = None, *, progress: bool = False, observers: tuple = ()
) -> SimulationResult:
    """Run a named scenario (``usm scenarios``) with ``options``, as ``usm simulate`` does.

    Args:
        scenario: ``passive``, ``thesis-motion`` or ``thesis-valve``.
        options: The run's options (default: the scenario's defaults).
        progress: Show a progress bar on a terminal.
        observers: Watch the run as it integrates (:mod:`usm_dyn.simulation.observers`).

    Raises:
        UsmError: an option that does not apply to the scenario (:func:`check_run`), or a bad value.
    """
    sc, controller = check_run(scenario, options)
    o = options or RunOptions()
    t_final = sc.t_final if o.t_final is None else o.t_final
    if controller is None:
        import usm_dyn

        usm = usm_dyn.load(sc.variant, theta=o.theta, current=o.current, backend=o.backend)
        result = usm_dyn.simulate(
            usm,
            sc.initial_state(usm),
            t_final,
            method=_given(o.method, "RK45"),
            rtol=_given(o.rtol, 1e-6),
            atol=_given(o.atol, 1e-8),
            max_step=o.max_step,
            dt_out=_given(o.dt_out, PASSIVE_DT_OUT),
            progress=progress,
            observers=observers,
        )
        return SimulationResult(result.t, result.x, result.layout, {**result.meta, "scenario": sc.name}, result.signals)
    from usm_dyn.controllers.loop.actuation import Actuation
    from usm_dyn.controllers.motion.aidc import DRAG_BOX
    from usm_dyn.plant.model_error import ModelMismatch

    solver = dict(
        method=o.method,
        rtol=o.rtol,
        atol=o.atol,
        dt_out=_given(o.dt_out, 0.05),
        max_step=o.max_step,
        backend=o.backend,
        progress=progress,
        observers=observers,
        current=o.current,
        actuation=Actuation(o.actuators or "ideal", o.allocation or "pinv", o.control_rate, o.delay_samples or 0),
        model_error=None if o.model_error is None else ModelMismatch(o.model_error, o.seed or 0),
    )
    if sc.name == "thesis-valve":
        from usm_dyn.experiments.thesis_valve import ValveTask, thesis_valve

        return thesis_valve(
            controller,
            task=ValveTask(fc_law=o.fc_law or "rate"),
            stuck=o.stuck,
            sensor_noise=o.sensor_noise or 0.0,
            seed=o.seed or 0,
            t_final=t_final,
            theta=o.theta,
            projection=None if o.projection is False else DRAG_BOX,
            adapt_valve=o.adapt_valve,
            **solver,
        )
    from usm_dyn.experiments.thesis_motion import thesis_motion

    return thesis_motion(
        controller,
        theta=o.theta,
        theta0=o.theta0,
        t_final=t_final,
        fixed_step=o.fixed_step,
        projection=DRAG_BOX if o.projection else None,
        gains=o.gains or None,
        **solver,
    )


def summary_metrics(scenario: str, label: str, result: SimulationResult):
    """The one-row summary of a closed-loop run that ``usm simulate --plot``
    writes as ``<tag>_summary.csv`` (:class:`~usm_dyn.experiments.metrics.RunMetrics`
    for thesis-motion, :class:`~usm_dyn.experiments.metrics.ValveMetrics` for thesis-valve).

    Raises:
        UsmError: a scenario without a summary table (``passive``).
    """
    if scenario == "thesis-valve":
        from usm_dyn.experiments.metrics import valve_metrics

        return valve_metrics(label, result)
    if scenario == "thesis-motion":
        from usm_dyn.experiments.metrics import run_metrics

        return run_metrics(label, result)
    raise UsmError(f"scenario {scenario!r} has no summary metrics; expected thesis-motion or thesis-valve")


def metric_names(scenario: str) -> list[str]:
    """The columns of :func:`summary_metrics`'s row, without its label."""
    from usm_dyn.experiments.metrics import RunMetrics, ValveMetrics

    cls = {"thesis-motion": RunMetrics, "thesis-valve": ValveMetrics}.get(scenario)
    if cls is None:
        raise UsmError(f"scenario {scenario!r} has no summary metrics; expected thesis-motion or thesis-valve")
    return [f.name for f in dataclasses.fields(cls) if f.name != "label"]
