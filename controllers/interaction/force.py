"""PI force control with impedance control (FC), thesis (5.5) (Cataldi and Antonelli 2015), in two forms.

Both drive the measured wrench ``h_ee_m`` (the sensor's output) to the
desired one, ``h_tilde = h_ee_d - h_ee_m``, and hand a desired pose
``eta*_ee_d`` and its rate to the impedance controller (5.2), which supplies
the damping (:class:`~usm_dyn.controllers.interaction.impedance.ImpedanceControl`).

- **Rate form** (default, spec §6 revised 2026-12-16), :class:`RateForceControl`:
  ``d/dt eta*_ee_d = K_P h_tilde + K_I int h_tilde dt`` from the initial
  pose. The valve's moment ``k_mu w`` is proportional to a rate, so a law
  for the pose's rate serves it as a PI law serves a static load: the
  integral drives the moment error to zero at a constant turning rate, and
  the loop gain ``k_mu K_P`` stays flat with frequency. The rate the
  impedance controller needs is the law's own output, exact.
- **Pose form**, thesis (5.5) as printed, :class:`PositionForceControl`:
  ``eta*_ee_d = K_P h_tilde + K_I int h_tilde dt``. On a viscous valve its
  loop gain ``k_mu K_P s`` rises with frequency, and with the gains (5.8)
  the loop is unstable (``docs/thesis-valve.md``). Its rate for the impedance
  controller is ``K_P h_d_dot + K_I h_tilde``, without the measurement's own
  rate ``-K_P h_m_dot``, because, as thesis 5.4.1 says, the derivative of a
  noisy force measurement is useless; it is also harmful, since the measured
  moment of a gripped valve contains ``J_v w_dot``.

:data:`FC_LAWS` maps the command-line names (``--fc-law``) to the classes.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from usm_dyn.controllers.gain_sets import FORCE_RATIO, LoopTiming, crossover_rate
from usm_dyn.controllers.gains import positive_definite
from usm_dyn.controllers.interaction.impedance import ImpedanceControl
from usm_dyn.controllers.interaction.supervisor import ContactSupervisor
from usm_dyn.errors import ParameterError
from usm_dyn.plant.parameters import positive_number


@dataclass(frozen=True, eq=False)
class ForceGains:
    """Gains of a PI force law, each 6x6 positive definite (a vector means a
    diagonal), for the force channels (3) and the moment channels (3).

    Attributes:
        K_P: Proportional gain: pose form [m/N, rad/(N m)], rate form
            [m/(N s), rad/(N m s)].
        K_I: Integral gain: pose form [m/(N s), rad/(N m s)], rate form
            [m/(N s^2), rad/(N m s^2)].
        channels: The wrench components ``[f (3), m (3)]`` the law acts in (six booleans;
            default all, spec §6). In a channel left out the desired pose is the impedance
            controller's alone: where nothing pushes back (the wall's tangent, a free
            rotation), the measured wrench there is the sensor's noise, which the law would
            otherwise integrate into a drifting pose (``--fc-channels contact``,
            :meth:`~usm_dyn.plant.contact.Contact.wrench_channels`).
    """

    K_P: np.ndarray
    K_I: np.ndarray
    channels: tuple[bool, ...] = (True,) * 6

    def __post_init__(self) -> None:
        for name in ("K_P", "K_I"):
            object.__setattr__(self, name, positive_definite(name, getattr(self, name), 6))
        channels = tuple(self.channels)
        if len(channels) != 6 or not all(isinstance(c, (bool, np.bool_)) for c in channels) or not any(channels):
            raise ParameterError(f"force gains channels: expected six booleans, at least one true, got {channels!r}")
        object.__setattr__(self, "channels", tuple(bool(c) for c in channels))

    def selected(self, K: np.ndarray) -> np.ndarray:
        """``K`` with the rows of the channels left out at zero."""
        return np.asarray(self.channels, dtype=float)[:, None] * K

    @classmethod
    def thesis(cls) -> "ForceGains":
        """Thesis (5.8), for the pose form: ``K_P = diag(0.77 I3, 0.15 I3)``,
        ``K_I = diag(0.48 I3, 0.29 I3)``."""
        return cls(K_P=(0.77,) * 3 + (0.15,) * 3, K_I=(0.48,) * 3 + (0.29,) * 3)

    def scaled(self, factor: float) -> "ForceGains":
        """Both gains times ``factor`` (> 0)."""
        factor = positive_number("force gain factor", factor)
        return ForceGains(K_P=factor * self.K_P, K_I=factor * self.K_I)


@dataclass(frozen=True)
class WrenchProfile:
    """A desired wrench that rises smoothly to a plateau and returns to zero:
    ``h_d(t) = peak * shape(t)`` with half-cosine ramps (C1), thesis 5.5.2.

    Attributes:
        peak: Plateau wrench ``[f (3) N, mu (3) N m]`` (inertial frame).
        t_rise: Start of the rise [s].
        rise_time: Duration of the rise [s].
        t_fall: Start of the fall [s], >= ``t_rise + rise_time``.
        fall_time: Duration of the fall [s].
    """

    peak: tuple[float, ...]
    t_rise: float
    rise_time: float
    t_fall: float
    fall_time: float

    def __post_init__(self) -> None:
        v = np.asarray(self.peak, dtype=float).reshape(-1)
        if v.size != 6 or not np.all(np.isfinite(v)):
            raise ParameterError(f"wrench profile peak: expected 6 finite values [N, N m], got {self.peak!r}")
        object.__setattr__(self, "peak", tuple(v.tolist()))
        times = (self.t_rise, self.rise_time, self.t_fall, self.fall_time)
        if (
            not all(np.isfinite(x) for x in times)
            or self.t_rise < 0
            or self.rise_time <= 0
            or self.fall_time <= 0
            or self.t_fall < self.t_rise + self.rise_time
        ):
            raise ParameterError(
                "wrench profile: expected t_rise >= 0, rise_time > 0, fall_time > 0 "
                "and t_fall >= t_rise + rise_time [s], "
                f"got {times}"
            )

    def _shape(self, t: float) -> tuple[float, float]:
        """``(shape, shape_dot)`` at ``t``."""
        if self.t_rise < t < self.t_rise + self.rise_time:
            a = np.pi / self.rise_time
            s = a * (t - self.t_rise)
            return 0.5 * (1.0 - np.cos(s)), 0.5 * a * np.sin(s)
        if self.t_fall < t < self.t_fall + self.fall_time:
            a = np.pi / self.fall_time
            s = a * (t - self.t_fall)
            return 0.5 * (1.0 + np.cos(s)), -0.5 * a * np.sin(s)
        return (1.0 if self.t_rise + self.rise_time <= t <= self.t_fall else 0.0), 0.0

    #: h_d moves between breakpoints.
    piecewise_constant: ClassVar[bool] = False

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(h_d, h_d_dot)`` [N, N m; N/s, N m/s]."""
        s, s_dot = self._shape(t)
        peak = np.array(self.peak)
        return s * peak, s_dot * peak

    def impulse(self) -> np.ndarray:
        """``int h_d dt`` over the whole profile [N s, N m s]."""
        plateau = self.t_fall - self.t_rise - self.rise_time
        return np.array(self.peak) * (0.5 * self.rise_time + plateau + 0.5 * self.fall_time)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """The profile's four kinks [s]: the ramp up starts and ends, the ramp down starts and ends."""
        r, f = self.t_rise, self.t_fall
        return (r, r + self.rise_time, f, f + self.fall_time)

    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        return {
            "peak": list(self.peak),
            "t_rise": self.t_rise,
            "rise_time": self.rise_time,
            "t_fall": self.t_fall,
            "fall_time": self.fall_time,
        }


@dataclass(frozen=True)
class ConstantWrench:
    """A desired wrench held from t = 0: the step command of the gain rule of spec §6.

    Attributes:
        value: The wrench ``[f (3) N, mu (3) N m]`` (inertial frame).
    """

    value: tuple[float, ...]

    def __post_init__(self) -> None:
        v = np.asarray(self.value, dtype=float).reshape(-1)
        if v.size != 6 or not np.all(np.isfinite(v)):
            raise ParameterError(f"constant wrench: expected 6 finite values [N, N m], got {self.value!r}")
        object.__setattr__(self, "value", tuple(v.tolist()))

    piecewise_constant: ClassVar[bool] = True

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.value), np.zeros(6)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return ()

    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        return {"constant": list(self.value)}


class ForceImpedanceControl(ImpedanceControl):
    """PI force control around impedance control (5.2), thesis fig. 5.3: the
    shared part of the two forms (the desired wrench, the gains, metadata).

    Args:
        wrench: The desired wrench ``h_ee_d(t)``.
        gains: Force gains (default: the form's :meth:`default_gains`).
        impedance: Impedance gains (default (5.7)).
        command_filter: Command filter gains.
    """

    name = "fc"
    label = "PI force control with impedance control (FC)"
    #: The ``--fc-law`` name of the form.
    law_name: ClassVar[str]

    def __init__(
        self,
        wrench: WrenchProfile,
        gains: ForceGains | None = None,
        impedance=None,
        command_filter=None,
        supervisor=None,
    ):
        super().__init__(impedance, command_filter, supervisor)
        self.wrench = wrench
        self.force_gains = gains or self.default_gains()
        if self.law_name == "position" and not all(self.force_gains.channels):
            # its desired pose is the law's output itself: a channel left out would have none
            raise ParameterError("force gains channels: the pose form (5.5) acts in all six; use the rate form")

    @classmethod
    @abstractmethod
    def default_gains(cls) -> ForceGains:
        """The gains this form runs with unless given others."""

    @classmethod
    def with_default_gains(cls, supervised: bool = False) -> "ForceImpedanceControl":
        # The desired wrench is a time-dependent input of the generated loop: any profile gives its shape.
        wrench = WrenchProfile((0.0, 0.0, 0.0, 1.0, 0.0, 0.0), 0.0, 1.0, 1.0, 1.0)
        return cls(wrench, supervisor=ContactSupervisor() if supervised else None)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times [s] where the commanded wrench has a kink; the integrator restarts there."""
        return self.wrench.breakpoints

    @property
    def piecewise_constant_inputs(self) -> bool:
        return self.wrench.piecewise_constant

    def law_parameters(self) -> dict:
        """The impedance gains, and the force gains as ``F_P``, ``F_I`` (the rows of the channels
        left out at zero, :meth:`ForceGains.selected`)."""
        g = self.force_gains
        return {**super().law_parameters(), "F_P": g.selected(g.K_P), "F_I": g.selected(g.K_I)}

    def law_exogenous(self, t: float) -> dict:
        h_d, h_d_dot = self.wrench(t)
        return {"h_d": h_d, "h_d_dot": h_d_dot}

    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        out = super().describe()
        out["force"] = {k: getattr(self.force_gains, k).tolist() for k in ("K_P", "K_I")}
        out["force_law"] = self.law_name
        out["wrench_profile"] = self.wrench.describe()
        return out


#: Spec §6's moment integral rate ``k_mu K_I`` of the rate form [1/s].
MOMENT_INTEGRAL_RATE = 4.5


def rate_form_gains(stiffness: float, k_mu: float, timing: LoopTiming | None = None) -> ForceGains:
    """Spec §6's rule for the rate-form gains (``docs/thesis-valve.md`` gives it and its eigenvalues).

    Moment channels: ``k_mu K_P = 1`` (the loop gain the sensor and command filter leave a gain
    margin of about 4 above) and ``k_mu K_I = 4.5 /s`` (the ramp of the desired moment tracked
    within 10 %); force channels on a contact of stiffness ``k``: ``k K_I = 1 /s^2``,
    ``k K_P = 1.4 /s`` (damping 0.7). With a ``timing`` that bounds the gains (the ``realistic``
    set, :mod:`usm_dyn.controllers.gain_sets`) the moment's integral rate is at most
    ``k_s / FORCE_RATIO``, below the inner loop's crossover ``k_s``.

    Args:
        stiffness: ``k``, what the end-effector pushes against [N/m]: the wall's 20 (spec §6), or
            the realistic grasp's 2000 (spec §12), whose force loop the wall's gains make unstable
            (+26 +- 62j 1/s at rest).
        k_mu: The valve's viscous friction [N m s/rad] (spec §6: 450).
        timing: The loop's lags, rate and delay (default: none, spec §6's set).
    """
    k, k_mu = positive_number("stiffness [N/m]", stiffness), positive_number("k_mu [N m s/rad]", k_mu)
    k_s = None if timing is None else crossover_rate(timing)
    rate = MOMENT_INTEGRAL_RATE if k_s is None else min(MOMENT_INTEGRAL_RATE, k_s / FORCE_RATIO)
    return ForceGains(K_P=(1.4 / k,) * 3 + (1.0 / k_mu,) * 3, K_I=(1.0 / k,) * 3 + (rate / k_mu,) * 3)


#: Rate-form gains of thesis-valve on spec §6's 20 N/m wall (:func:`rate_form_gains`).
RATE_FORM_GAINS = rate_form_gains(20.0, 450.0)


class RateForceControl(ForceImpedanceControl):
    """The rate form ``d/dt eta*_ee_d = K_P h_tilde + K_I int h_tilde dt``
    (spec §6). Law state: ``[int eta_tilde dt (6), eta*_ee_d (6), int h_tilde dt (6)]``,
    with ``eta*_ee_d(0)`` the end-effector's initial pose and the integral at zero."""

    law_name = "rate"
    n_law_states = 18

    @classmethod
    def default_gains(cls) -> ForceGains:
        return RATE_FORM_GAINS

    def initial_law_state(self, eta_ee0):
        return np.concatenate([super().initial_law_state(eta_ee0), eta_ee0, np.zeros(6)])

    @classmethod
    def target(cls, p, state, ref, fb, exo, ops):
        h_d = exo["h_d"]
        h_tilde = h_d - fb.h_m
        eta_star, h_int = state[:6], state[6:]
        eta_star_dot = p["F_P"] @ h_tilde + p["F_I"] @ h_int
        return eta_star, eta_star_dot, ops.concat([eta_star_dot, h_tilde]), {"h_ee_d": h_d}


class PositionForceControl(ForceImpedanceControl):
    """The pose form of thesis (5.5), ``eta*_ee_d = K_P h_tilde + K_I int h_tilde dt``,
    with the gains (5.8). Law state: ``[int eta_tilde dt (6), int h_tilde dt (6)]``;
    the second starts at ``K_I^-1 (eta_ee(0) - K_P h_d(0))`` so that ``eta*``
    starts at the end-effector's pose (the sensor starts at zero)."""

    law_name = "position"
    n_law_states = 12

    @classmethod
    def default_gains(cls) -> ForceGains:
        return ForceGains.thesis()

    def initial_law_state(self, eta_ee0):
        g = self.force_gains
        h_d0, _ = self.wrench(0.0)
        return np.concatenate([super().initial_law_state(eta_ee0), np.linalg.solve(g.K_I, eta_ee0 - g.K_P @ h_d0)])

    @classmethod
    def target(cls, p, state, ref, fb, exo, ops):
        h_d, h_d_dot = exo["h_d"], exo["h_d_dot"]
        h_tilde = h_d - fb.h_m
        eta_star = p["F_P"] @ h_tilde + p["F_I"] @ state
        eta_star_dot = p["F_P"] @ h_d_dot + p["F_I"] @ h_tilde  # no h_m_dot: see the module docstring
        return eta_star, eta_star_dot, h_tilde, {"h_ee_d": h_d}


#: ``--fc-law`` name -> force law.
FC_LAWS: dict[str, type[ForceImpedanceControl]] = {"rate": RateForceControl, "position": PositionForceControl}
