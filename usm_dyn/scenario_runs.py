"""One run of a named scenario from the options of ``usm simulate``.

:class:`RunOptions` holds everything that defines a run (the scenario's
options of ``usm simulate``, plus controller gains); :func:`run_scenario`
runs it and :func:`summary_metrics` gives the one-row summary that ``usm
simulate --plot`` writes as CSV. The command line and the sweeps
(:mod:`usm_dyn.sweep`) both run through here, so a sample of a sweep is
exactly the ``usm simulate`` run with the same options.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from usm_dyn.errors import ParameterError, UsmError
from usm_dyn.simulation import SimulationResult

#: Output spacing of the passive scenario [s] (closed loop: 0.05 s).
PASSIVE_DT_OUT = 0.01


@dataclass(frozen=True)
class RunOptions:
    """The options of one scenario run, as ``usm simulate`` names them.

    ``None`` means the scenario's default. Units: times in s, drag
    coefficients dimensionless, current in m/s (inertial frame), sensor noise
    in N and N m, control rate in Hz.

    Attributes:
        controller: Controller of a closed-loop scenario (default: the scenario's).
        theta: The plant's true drag coefficients ``[C_d1, C_d4, C_dC, C_dL]`` (spec §3).
        current: Constant water velocity in the inertial frame [m/s]. In the
            closed-loop scenarios the controller does not know it: it is a
            disturbance its model lacks.
        theta0: Initial drag estimate (4 values for aidc, 5 for nrac).
        t_final: Duration [s].
        method, rtol, atol, max_step, fixed_step, dt_out: Integrator and output spacing.
        stuck, fc_law, adapt_valve, sensor_noise: thesis-valve options (spec §6).
        projection: AIDC's box projection on or off (None: the scenario's).
        seed: Seed of the valve's sensor noise and of the model-error draws.
        model_error: Spec §10's model error ``e`` (None: the exact model).
        actuators, allocation, control_rate, delay_samples: Spec §9.
        backend: ``numpy`` or ``compiled``.
        gains: thesis-motion: fields of the controller's gains dataclass that
            replace the thesis's, e.g. ``{"K_D": 250 * I}`` or ``{"lambda_": 10.0}``.
    """

    controller: str | None = None
    theta: tuple[float, ...] | None = None
    current: tuple[float, ...] | None = None
    theta0: tuple[float, ...] | None = None
    t_final: float | None = None
    method: str | None = None
    rtol: float | None = None
    atol: float | None = None
    max_step: float = math.inf
    fixed_step: float | None = None
    dt_out: float | None = None
    stuck: bool = False
    fc_law: str | None = None
    adapt_valve: bool = False
    projection: bool | None = None
    sensor_noise: float | None = None
    seed: int | None = None
    model_error: float | None = None
    actuators: str | None = None
    allocation: str | None = None
    control_rate: float | None = None
    delay_samples: int | None = None
    backend: str = "numpy"
    gains: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        for name in ("theta", "current", "theta0"):
            value = getattr(self, name)
            if value is not None:
                vec = np.asarray(value, dtype=float).reshape(-1) if _numeric(value) else None
                if vec is None:
                    raise ParameterError(f"{name}: expected a list of numbers, got {value!r}")
                object.__setattr__(self, name, tuple(vec.tolist()))
        for name in ("t_final", "rtol", "atol", "max_step", "fixed_step", "dt_out", "sensor_noise", "model_error",
                     "control_rate"):
            value = getattr(self, name)
            if value is not None and not _is_number(value):
                raise ParameterError(f"{name}: expected a number, got {value!r}")
            if value is not None:  # 20 and 20.0 are one run (and one sample id)
                object.__setattr__(self, name, float(value))
        for name in ("seed", "delay_samples"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, np.integer)) and not isinstance(value, bool)):
                raise ParameterError(f"{name}: expected an integer, got {value!r}")
            if value is not None:
                object.__setattr__(self, name, int(value))
        for name in ("stuck", "adapt_valve"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParameterError(f"{name}: expected true or false, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        if self.projection is not None:
            if not isinstance(self.projection, (bool, np.bool_)):
                raise ParameterError(f"projection: expected true, false or None, got {self.projection!r}")
            object.__setattr__(self, "projection", bool(self.projection))
        for name in ("controller", "method", "fc_law", "actuators", "allocation", "backend"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, str):
                raise ParameterError(f"{name}: expected a name, got {value!r}")
        if self.gains is not None and not isinstance(self.gains, Mapping):
            raise ParameterError(f"gains: expected a mapping of gain names to values, got {self.gains!r}")

    @classmethod
    def from_mapping(cls, options: Mapping[str, Any]) -> "RunOptions":
        """The options from a mapping of option names (``t_final`` or ``t-final``).

        Raises:
            ParameterError: an unknown option (with the closest names).
        """
        known = {f.name for f in dataclasses.fields(cls)}
        clean = {str(k).replace("-", "_"): v for k, v in options.items()}
        unknown = sorted(set(clean) - known)
        if unknown:
            hints = {u: difflib.get_close_matches(u, known, n=1) for u in unknown}
            said = ", ".join(f"{u!r}" + (f" (did you mean {h[0]!r}?)" if h else "") for u, h in hints.items())
            raise ParameterError(f"unknown run option {said}; expected some of {sorted(known)}")
        return cls(**clean)

    def to_dict(self) -> dict:
        """The options as JSON-ready values (gains' arrays as nested lists)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["theta"], out["current"], out["theta0"] = (None if v is None else list(v)
                                                        for v in (self.theta, self.current, self.theta0))
        if self.gains is not None:
            try:
                out["gains"] = {k: np.asarray(v, dtype=float).tolist() for k, v in sorted(self.gains.items())}
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"gains: expected numbers or arrays of numbers, got {self.gains!r}") from exc
        return out


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _numeric(value) -> bool:
    try:
        return np.asarray(value).dtype.kind in "iuf"
    except (TypeError, ValueError):
        return False


def _given(value, default):
    """The option's value when given (0 included), else the default."""
    return default if value is None else value


def check_run(scenario: str, options: RunOptions | None = None):
    """Check that every option applies to the scenario, before anything runs.

    Returns:
        ``(scenario, controller)``: the :class:`~usm_dyn.scenarios.Scenario`
        and the controller's name (None in ``passive``).

    Raises:
        UsmError: an unknown scenario or controller, or an option that does not apply.
    """
    from usm_dyn.scenarios import get_scenario

    sc = get_scenario(scenario)
    o = options or RunOptions()
    if not isinstance(o, RunOptions):
        raise ParameterError(f"options: expected RunOptions, got {type(o).__name__}")
    valve_only = [flag for flag, value in (("--stuck", o.stuck), ("--sensor-noise", o.sensor_noise),
                                           ("--seed", None if o.model_error is not None else o.seed),
                                           ("--fc-law", o.fc_law), ("--adapt-valve", o.adapt_valve))
                  if value not in (None, False)]
    if valve_only and sc.name != "thesis-valve":
        raise UsmError(f"{', '.join(valve_only)}: for thesis-valve only, not {sc.name!r}")
    if not sc.controllers:
        if o.controller is not None or o.theta0 is not None or o.fixed_step is not None or o.gains:
            raise UsmError(f"scenario {sc.name!r} has no controller; --controller, --theta0, --fixed-step and "
                           "gains do not apply")
        actuation = [flag for flag, value in (("--actuators", o.actuators), ("--allocation", o.allocation),
                                              ("--control-rate", o.control_rate),
                                              ("--delay-samples", o.delay_samples)) if value is not None]
        if actuation:
            raise UsmError(f"scenario {sc.name!r} commands no actuators; {', '.join(actuation)} do not apply")
        if o.model_error is not None:
            raise UsmError(f"scenario {sc.name!r} has no controller whose model could be wrong; "
                           "--model-error does not apply")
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


def run_scenario(scenario: str, options: RunOptions | None = None, *, progress: bool = False,
                 observers: tuple = ()) -> SimulationResult:
    """Run a named scenario (``usm scenarios``) with ``options``, as ``usm simulate`` does.

    Args:
        scenario: ``passive``, ``thesis-motion`` or ``thesis-valve``.
        options: The run's options (default: the scenario's defaults).
        progress: Show a progress bar on a terminal.
        observers: Watch the run as it integrates (:mod:`usm_dyn.observer`).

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
            usm, sc.initial_state(usm), t_final,
            method=_given(o.method, "RK45"), rtol=_given(o.rtol, 1e-6), atol=_given(o.atol, 1e-8),
            max_step=o.max_step, dt_out=_given(o.dt_out, PASSIVE_DT_OUT), progress=progress, observers=observers,
        )
        return SimulationResult(result.t, result.x, result.layout, {**result.meta, "scenario": sc.name},
                                result.signals)
    from usm_dyn.controllers.actuation import Actuation
    from usm_dyn.controllers.aidc import DRAG_BOX
    from usm_dyn.model_error import ModelMismatch

    solver = dict(
        method=o.method, rtol=o.rtol, atol=o.atol, dt_out=_given(o.dt_out, 0.05), max_step=o.max_step,
        backend=o.backend, progress=progress, observers=observers, current=o.current,
        actuation=Actuation(o.actuators or "ideal", o.allocation or "pinv", o.control_rate, o.delay_samples or 0),
        model_error=None if o.model_error is None else ModelMismatch(o.model_error, o.seed or 0),
    )
    if sc.name == "thesis-valve":
        from usm_dyn.controllers.valve import ValveTask, thesis_valve

        return thesis_valve(controller, task=ValveTask(fc_law=o.fc_law or "rate"), stuck=o.stuck,
                            sensor_noise=o.sensor_noise or 0.0, seed=o.seed or 0, t_final=t_final,
                            theta=o.theta, projection=None if o.projection is False else DRAG_BOX,
                            adapt_valve=o.adapt_valve, **solver)
    from usm_dyn.controllers.scenario import thesis_motion

    return thesis_motion(controller, theta=o.theta, theta0=o.theta0, t_final=t_final, fixed_step=o.fixed_step,
                         projection=DRAG_BOX if o.projection else None, gains=o.gains or None, **solver)


def summary_metrics(scenario: str, label: str, result: SimulationResult):
    """The one-row summary of a closed-loop run that ``usm simulate --plot``
    writes as ``<tag>_summary.csv`` (:class:`~usm_dyn.controllers.metrics.RunMetrics`
    for thesis-motion, :class:`~usm_dyn.controllers.metrics.ValveMetrics` for thesis-valve).

    Raises:
        UsmError: a scenario without a summary table (``passive``).
    """
    if scenario == "thesis-valve":
        from usm_dyn.controllers.metrics import valve_metrics

        return valve_metrics(label, result)
    if scenario == "thesis-motion":
        from usm_dyn.controllers.metrics import run_metrics

        return run_metrics(label, result)
    raise UsmError(f"scenario {scenario!r} has no summary metrics; expected thesis-motion or thesis-valve")


def metric_names(scenario: str) -> list[str]:
    """The columns of :func:`summary_metrics`'s row, without its label."""
    from usm_dyn.controllers.metrics import RunMetrics, ValveMetrics

    cls = {"thesis-motion": RunMetrics, "thesis-valve": ValveMetrics}.get(scenario)
    if cls is None:
        raise UsmError(f"scenario {scenario!r} has no summary metrics; expected thesis-motion or thesis-valve")
    return [f.name for f in dataclasses.fields(cls) if f.name != "label"]
