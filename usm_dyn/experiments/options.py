"""The options of one scenario run, as ``usm simulate`` names them: :class:`RunOptions`."""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from usm_dyn.errors import ParameterError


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
        for name in (
            "t_final",
            "rtol",
            "atol",
            "max_step",
            "fixed_step",
            "dt_out",
            "sensor_noise",
            "model_error",
            "control_rate",
        ):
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
        out["theta"], out["current"], out["theta0"] = (
            None if v is None else list(v) for v in (self.theta, self.current, self.theta0)
        )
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
