"""The options of one scenario run: :class:`RunOptions`, each field declared once with its :class:`Option`.

Each option is declared once, as an :class:`Option`: its owner (what it
configures), unit, default, help, the scenarios (and controllers) it applies
to, its bounds, and how ``usm sweep --vary`` samples it. Everything else is
derived from that one declaration:

- the fields of :class:`RunOptions` (the names that ``sweep.json`` stores);
- the flags of ``usm simulate`` and ``usm sweep``, with the defaults in their
  help (:func:`usm_dyn.cli.parser.add_run_options`);
- the ``--vary`` table (:data:`usm_dyn.experiments.sweep.vary.PARAMETERS`);
- the check that an option applies to a scenario, and that its value is in
  bounds, before anything runs (:meth:`RunOptions.check_for`).

``None`` always means "the scenario's default", so that a run records what
its caller chose and nothing more.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from usm_dyn.errors import ParameterError, UsmError

#: The scenarios a closed-loop option applies to.
CLOSED_LOOP = ("thesis-motion", "thesis-valve")
#: Every scenario.
ALL = ("passive", *CLOSED_LOOP)


@dataclass(frozen=True)
class Option:
    """One option of a run (see the module docstring).

    Attributes:
        kind: ``float``, ``int``, ``bool`` (a flag, off by default), ``toggle``
            (on, off or the scenario's), ``str``, ``vector`` (comma-separated
            numbers) or ``mapping`` (no flag: the Python API's).
        help: What it does, for ``--help`` (the default is appended).
        owner: What it configures: ``plant``, ``controller``, ``task``,
            ``actuation``, ``solver`` or ``run``.
        default: The default, as the help states it.
        unit: Its unit, ``""`` where it has none.
        scenarios: The scenarios it applies to.
        controllers: The controllers it applies to within them (None: all).
        choices: The values it may take (None: any of its kind).
        size: The number of entries of a ``vector`` (None: the scenario checks).
        low, high: Bounds of a number (None: unbounded); ``low_open`` and
            ``high_open`` make them exclusive.
        vary: Its ``--vary`` name (None: it does not vary).
        vary_columns: The component names of a varied vector (its table columns).
        flag: Its command-line flag (default ``--`` + the name with ``-``).
        metavar: The value's placeholder in ``--help``.
    """

    kind: str
    help: str
    owner: str
    default: str = "the scenario's"
    unit: str = ""
    scenarios: tuple[str, ...] = ALL
    controllers: tuple[str, ...] | None = None
    choices: tuple | None = None
    size: int | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    vary: str | None = None
    vary_columns: tuple[str, ...] = ()
    flag: str | None = None
    metavar: str | None = None

    def flag_of(self, name: str) -> str:
        return self.flag or "--" + name.replace("_", "-")

    def check_value(self, name: str, value) -> None:
        """Raise :class:`~usm_dyn.errors.ParameterError` unless ``value`` is in bounds and among the choices."""
        flag = self.flag_of(name)
        if self.choices is not None and value not in self.choices:
            raise ParameterError(f"{flag}: expected one of {list(self.choices)}, got {value!r}")
        values = value if self.kind == "vector" else (value,) if self.kind in ("float", "int") else ()
        if self.kind == "vector" and self.size is not None and len(values) != self.size:
            raise ParameterError(f"{flag}: expected {self.size} numbers, got {len(values)}")
        for v in values:
            if not math.isfinite(v):
                raise ParameterError(f"{flag}: expected finite numbers, got {value!r}")
            if self.low is not None and (v < self.low or (self.low_open and v == self.low)):
                relation = ">" if self.low_open else ">="
                raise ParameterError(f"{flag}: expected a value {relation} {self.low:g}{_unit(self)}, got {v:g}")
            if self.high is not None and (v > self.high or (self.high_open and v == self.high)):
                relation = "<" if self.high_open else "<="
                raise ParameterError(f"{flag}: expected a value {relation} {self.high:g}{_unit(self)}, got {v:g}")


def _unit(option: Option) -> str:
    return f" {option.unit}" if option.unit and option.unit != "-" else ""


def option(value, kind: str, help: str, owner: str, **declared):
    """A :class:`RunOptions` field of default ``value`` with its :class:`Option`: the one declaration of the option."""
    return field(default=value, metadata={"option": Option(kind, help, owner, **declared)})


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _numeric(value) -> bool:
    try:
        return np.asarray(value).dtype.kind in "iuf"
    except (TypeError, ValueError):
        return False


def _normalised(name: str, option: Option, value):
    """``value`` in its canonical type (20 and 20.0 are one run, and one sample id), or a ParameterError."""
    if value is None:
        return None
    kind, flag = option.kind, option.flag_of(name)
    if kind == "vector":
        if not _numeric(value) or np.ndim(value) > 1:
            raise ParameterError(f"{flag}: expected a list of numbers, got {value!r}")
        return tuple(np.asarray(value, dtype=float).reshape(-1).tolist())
    if kind == "float":
        if not _is_number(value):
            raise ParameterError(f"{flag}: expected a number, got {value!r}")
        return float(value)
    if kind == "int":
        if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool)):
            raise ParameterError(f"{flag}: expected an integer, got {value!r}")
        return int(value)
    if kind in ("bool", "toggle"):
        if not isinstance(value, (bool, np.bool_)):
            raise ParameterError(f"{flag}: expected true or false, got {value!r}")
        return bool(value)
    if kind == "str":
        if not isinstance(value, str):
            raise ParameterError(f"{flag}: expected a name, got {value!r}")
        return value
    if not isinstance(value, Mapping):
        raise ParameterError(f"{name}: expected a mapping of gain names to values, got {value!r}")
    return value


@dataclass(frozen=True)
class RunOptions:
    """The options of one scenario run, as ``usm simulate`` names them.

    Each field is declared once, with its :class:`Option` (owner, unit,
    default, help, the scenarios it applies to, bounds, ``--vary``); see
    :data:`OPTIONS`. ``None`` means the scenario's default. Every value is
    checked against its option when the object is made: its type, its
    bounds, its choices. :meth:`check_for` then checks that the options
    apply to a scenario and its controller. ``gains`` (the Python API's)
    holds fields of the controller's gains dataclass that replace those of
    its gain set (``gain_set``, ``--gains``), e.g. ``{"K_D": 250 * I}`` or ``{"lambda_": 10.0}``.
    """

    controller: str | None = option(
        None,
        "str",
        "controller of a closed-loop scenario",
        "controller",
        scenarios=CLOSED_LOOP,
        vary="controller",
        metavar="NAME",
    )
    theta0: tuple[float, ...] | None = option(
        None,
        "vector",
        "initial drag estimate: 4 values (aidc) or 5 (nrac)",
        "controller",
        default="zeros",
        unit="-",
        scenarios=("thesis-motion",),
        controllers=("aidc", "nrac"),
        metavar="C,...",
    )
    t_final: float | None = option(
        None, "float", "duration", "run", unit="s", low=0.0, low_open=True, high=1000000.0, metavar="SECONDS"
    )
    theta: tuple[float, ...] | None = option(
        None,
        "vector",
        "the plant's true drag coefficients C_d1, C_d4, C_dC, C_dL",
        "plant",
        default="spec 3",
        unit="-",
        size=4,
        low=0.0,
        high=1000.0,
        vary="theta",
        vary_columns=("C_d1", "C_d4", "C_dC", "C_dL"),
        metavar="C_d1,C_d4,C_dC,C_dL",
    )
    current: tuple[float, ...] | None = option(
        None,
        "vector",
        "water velocity in the inertial frame; in closed loop the controller does not know it",
        "plant",
        default="none",
        unit="m/s",
        size=3,
        low=-10.0,
        high=10.0,
        vary="current",
        vary_columns=("x", "y", "z"),
        metavar="VX,VY,VZ",
    )
    method: str | None = option(
        None,
        "str",
        "scipy.integrate solver, or CVODES for a compiled closed loop",
        "solver",
        default="RK45; per controller and backend in closed loop",
        choices=("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA", "CVODES"),
    )
    rtol: float | None = option(
        None,
        "float",
        "relative tolerance",
        "solver",
        default="1e-6; per controller in closed loop",
        low=1e-13,
        high=1.0,
        metavar="TOL",
    )
    atol: float | None = option(
        None,
        "float",
        "absolute tolerance",
        "solver",
        default="1e-8; per controller in closed loop",
        low=0.0,
        low_open=True,
        high=1.0,
        metavar="TOL",
    )
    max_step: float | None = option(
        None, "float", "largest step", "solver", default="none", unit="s", low=0.0, low_open=True, metavar="SECONDS"
    )
    fixed_step: float | None = option(
        None,
        "float",
        "constant step of an explicit method",
        "solver",
        default="1 ms for sta",
        unit="s",
        scenarios=("thesis-motion",),
        low=0.0,
        low_open=True,
        high=1.0,
        metavar="SECONDS",
    )
    dt_out: float | None = option(
        None,
        "float",
        "output sample spacing",
        "run",
        default="0.01; 0.05 in closed loop",
        unit="s",
        low=0.0,
        low_open=True,
        high=1000.0,
        metavar="SECONDS",
    )
    stuck: bool = option(
        False,
        "bool",
        "the valve's shaft locks elastically from t = 30 s (k_lock = 1000 N m/rad)",
        "task",
        default="off",
        scenarios=("thesis-valve",),
        vary="stuck",
    )
    without_valve: bool = option(
        False,
        "bool",
        "drop the valve and the wall (the runs of thesis figs. 5.6-5.7)",
        "task",
        default="off",
        scenarios=("thesis-valve",),
    )
    grasp: str | None = option(
        None,
        "str",
        "the grip: the thesis's, which never slips or lets go (and the wall), or spec 12's, a valve body held by "
        "a grip that slips at 10 N m and opens 3 cm off the handle",
        "task",
        default="ideal",
        scenarios=("thesis-valve",),
        choices=("ideal", "realistic"),
        vary="grasp",
    )
    grip_fault: bool = option(
        False,
        "bool",
        "the gripper opens at t = 40 s whatever the controller does, and may close again from 41 s (spec 12)",
        "task",
        default="off",
        scenarios=("thesis-valve",),
    )
    without_supervisor: bool = option(
        False,
        "bool",
        "with --grasp realistic, IC and FC run without spec 12's supervisor (which detects a grip that let go "
        "or slips, holds at the handle and resumes)",
        "controller",
        default="off",
        scenarios=("thesis-valve",),
        controllers=("ic", "fc"),
    )
    gust: bool = option(
        False,
        "bool",
        "a current gust of 0.6 m/s along inertial -x from t = 40 s to 46 s, unknown to the controller (spec 12)",
        "task",
        default="off",
        scenarios=("thesis-valve",),
    )
    fc_law: str | None = option(
        None,
        "str",
        "the force law: the rate form of spec 6, or the pose form (5.5) with the gains (5.8), unstable on this valve",
        "controller",
        default="rate",
        scenarios=("thesis-valve",),
        controllers=("fc",),
        choices=("rate", "position"),
        vary="fc_law",
    )
    fc_channels: str | None = option(
        None,
        "str",
        "where the force law acts: in all six channels (spec 6), or only where the contact pushes back (the wall's "
        "force and the valve's moment; the grip's forces and moment), so that the sensor's noise in a free channel "
        "does not drift the pose",
        "controller",
        default="contact with --grasp realistic, else all",
        scenarios=("thesis-valve",),
        controllers=("fc",),
        choices=("all", "contact"),
        vary="fc_channels",
    )
    adapt_valve: bool = option(
        False,
        "bool",
        "put the valve in AIDC's model (its inertia known, its viscosity adapted as a fifth parameter)",
        "controller",
        default="off, as spec 6",
        scenarios=("thesis-valve",),
    )
    projection: bool | None = option(
        None,
        "toggle",
        "project AIDC's drag estimate onto 0 <= theta_hat_i <= 1.2, or not",
        "controller",
        default="on in thesis-valve, off in thesis-motion, as the thesis",
        scenarios=CLOSED_LOOP,
        controllers=("aidc", "ic", "fc"),
        vary="projection",
    )
    reference_limit: bool = option(
        False,
        "bool",
        "limit the filtered reference's acceleration (spec 11: 0.07 m/s^2, 0.03 rad/s^2) so that the thrusters "
        "can follow it",
        "task",
        default="off, as the thesis",
        scenarios=("thesis-motion",),
    )
    sensor_noise: float | None = option(
        None,
        "float",
        "white noise on the force/torque sensor, standard deviation",
        "plant",
        default="0",
        unit="N, N m",
        scenarios=("thesis-valve",),
        low=0.0,
        high=10000.0,
        vary="sensor_noise",
        metavar="SIGMA",
    )
    seed: int | None = option(
        None,
        "int",
        "seed of the sensor noise and of --model-error's draws",
        "run",
        default="0",
        scenarios=CLOSED_LOOP,
        low=0,
        high=2**63 - 1,
        vary="run_seed",
        metavar="N",
    )
    model_error: float | None = option(
        None,
        "float",
        "the controller's model differs from the plant (spec 10): an unknown 2 kg payload at the end-effector, "
        "and each link's mass, inertia and added mass scaled by factors drawn from U(1-E, 1+E), its centre of "
        "gravity shifted by U(-E r, E r), buoyancy true; drawn from the seed",
        "plant",
        default="none, the thesis's exact model",
        unit="-",
        scenarios=CLOSED_LOOP,
        low=0.0,
        high=1.0,
        high_open=True,
        vary="model_error",
        metavar="E",
    )
    actuators: str | None = option(
        None,
        "str",
        "actuator set of spec 9: ideal (the thesis: instant, unlimited) or t200 (T200 thrusters at 16 V: limits, "
        "dead band, lag; joint motors)",
        "actuation",
        default="ideal",
        scenarios=CLOSED_LOOP,
        choices=("ideal", "t200"),
        vary="actuators",
        metavar="SET",
    )
    allocation: str | None = option(
        None,
        "str",
        "thrust allocation: the pseudo-inverse (4.3) or the QP of spec 9 within the thrust limits (DAQP)",
        "actuation",
        default="pinv",
        scenarios=CLOSED_LOOP,
        choices=("pinv", "qp"),
        vary="allocation",
    )
    control_rate: float | None = option(
        None,
        "float",
        "run the controller and the allocation at this rate with a zero-order hold",
        "actuation",
        default="continuous",
        unit="Hz",
        scenarios=CLOSED_LOOP,
        low=0.0,
        low_open=True,
        high=100000.0,
        vary="control_rate",
        metavar="HZ",
    )
    delay_samples: int | None = option(
        None,
        "int",
        "with --control-rate: samples of computational delay",
        "actuation",
        default="0",
        scenarios=CLOSED_LOOP,
        low=0,
        high=1000,
        vary="delay_samples",
        metavar="N",
    )
    controller_on: str | None = option(
        None,
        "str",
        "with --control-rate, where the generated controller step runs: host (this process: the Python loop, or "
        "on --backend compiled the compiled sampled loop), sil (the SIL program: the step against the generated "
        "robot in C) or qemu (the step on an emulated Cortex-M7 against the robot simulated here, over its serial "
        "port: processor in the loop)",
        "actuation",
        default="host",
        scenarios=("thesis-motion",),
        choices=("host", "sil", "qemu"),
        metavar="WHERE",
    )
    backend: str = option(
        "numpy",
        "str",
        "model evaluation: numpy, or generated C compiled on first use",
        "run",
        default="numpy",
        choices=("numpy", "compiled"),
    )
    gain_set: str | None = option(
        None,
        "str",
        "the controller's gains: thesis (spec 5, 6), realistic (spec 11's rule for the run's actuator lags, rate "
        "and delay; id, aidc, aidc-full, and AIDC inside thesis-valve's loops) or, in thesis-motion, FILE.toml "
        "(gain fields; its key `set` names the set they replace fields of)",
        "controller",
        default="thesis with ideal actuators and continuous control, else realistic where the controller has it",
        scenarios=("thesis-motion", "thesis-valve"),
        flag="--gains",
        metavar="SET|FILE.toml",
    )
    gains: Mapping[str, Any] | None = option(
        None,
        "mapping",
        "fields of the controller's gains dataclass that replace those of its gain set",
        "controller",
        default="none",
        scenarios=("thesis-motion",),
    )

    def __post_init__(self) -> None:
        for name, option in OPTIONS.items():
            value = getattr(self, name)
            if name == "max_step" and value == math.inf:  # the old files' "no largest step"
                value = None
            value = _normalised(name, option, value)
            if value is not None and option.kind != "mapping":
                option.check_value(name, value)
            object.__setattr__(self, name, value)
        if self.controller_on not in (None, "host") and self.control_rate is None:
            raise ParameterError(
                f"--controller-on {self.controller_on}: a controller step runs at a rate, so it needs --control-rate"
            )
        if self.delay_samples and self.control_rate is None:
            raise ParameterError(
                "--delay-samples: a delay counts samples of the controller, so it needs --control-rate"
            )

    @classmethod
    def from_mapping(cls, options: Mapping[str, Any]) -> "RunOptions":
        """The options from a mapping of option names (``t_final`` or ``t-final``).

        Raises:
            ParameterError: an unknown option (with the closest names).
        """
        known = set(OPTIONS)
        clean = {str(k).replace("-", "_"): v for k, v in options.items()}
        unknown = sorted(set(clean) - known)
        if unknown:
            hints = {u: difflib.get_close_matches(u, known, n=1) for u in unknown}
            said = ", ".join(f"{u!r}" + (f" (did you mean {h[0]!r}?)" if h else "") for u, h in hints.items())
            raise ParameterError(f"unknown run option {said}; expected some of {sorted(known)}")
        return cls(**clean)

    def solver_max_step(self) -> float:
        """``max_step`` for the integrators [s]: ``inf`` where none is given."""
        return math.inf if self.max_step is None else self.max_step

    def to_dict(self) -> dict:
        """The options as JSON-ready values (vectors as lists, gains' arrays as nested lists)."""
        out = {}
        for name in OPTIONS:
            value = getattr(self, name)
            out[name] = list(value) if isinstance(value, tuple) else value
        if self.gains is not None:
            try:
                out["gains"] = {k: np.asarray(v, dtype=float).tolist() for k, v in sorted(self.gains.items())}
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"gains: expected numbers or arrays of numbers, got {self.gains!r}") from exc
        return out

    def given(self) -> dict[str, Any]:
        """The options given (those that differ from their defaults), by name."""
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        return {n: getattr(self, n) for n in OPTIONS if getattr(self, n) != defaults[n]}

    def replace(self, **changes) -> "RunOptions":
        """A copy with ``changes`` (checked like the original)."""
        return dataclasses.replace(self, **changes)

    def check_for(self, scenario: str, controller: str | None) -> None:
        """Raise :class:`~usm_dyn.errors.UsmError` for a given option that does not apply to
        ``scenario`` (or to its ``controller``), naming the flags."""
        given = self.given()
        elsewhere = [n for n in given if scenario not in OPTIONS[n].scenarios]
        if elsewhere:
            where = list(dict.fromkeys(s for n in elsewhere for s in OPTIONS[n].scenarios))
            raise UsmError(f"{_flags(elsewhere)}: for {', '.join(where)} only, not {scenario!r}")
        other = [n for n in given if OPTIONS[n].controllers is not None and controller not in OPTIONS[n].controllers]
        if other:
            allowed = list(dict.fromkeys(c for n in other for c in OPTIONS[n].controllers))
            raise UsmError(f"{_flags(other)}: applies to {', '.join(allowed)}, not {controller!r}")


def _flags(names) -> str:
    return ", ".join(OPTIONS[n].flag_of(n) if OPTIONS[n].kind != "mapping" else n for n in names)


#: Every option of a run by its :class:`RunOptions` field name, in the order of ``usm simulate --help``.
OPTIONS: dict[str, Option] = {f.name: f.metadata["option"] for f in dataclasses.fields(RunOptions)}
