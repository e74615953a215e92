"""PI force control with impedance control (FC), thesis (5.5) (Cataldi and Antonelli 2015).

``eta*_ee_d = K_P h_tilde + K_I int h_tilde dt`` with ``h_tilde = h_ee_d - h_ee_m``:
the measured wrench (the sensor's output) is driven to the desired one, and
the resulting pose is the input of the impedance controller (5.2), which
supplies the damping.

The impedance controller also needs the rate of its input (5.4). It gets
``eta*_dot = K_P h_d_dot + K_I h_tilde``: the rate of (5.5) without the
measurement's own rate ``-K_P h_m_dot``, because, as thesis 5.4.1 says, the
derivative of a noisy force measurement is useless. It is also harmful: the
measured moment of a gripped valve contains ``J_v w_dot``, so its rate would
feed the end-effector's angular acceleration, amplified by
``K_D K_P J_v / tau_s`` (1.8 with the defaults), back into the commanded pose
(measured: the closed loop then needs steps about 20 times shorter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.controllers.gains import positive_definite
from usm_dyn.controllers.impedance import ImpedanceControl
from usm_dyn.errors import ParameterError


@dataclass(frozen=True, eq=False)
class ForceGains:
    """Gains of (5.5), each 6x6 positive definite (a vector means a diagonal).

    Attributes:
        K_P: Proportional gain [m/N, rad/(N m)]. Thesis (5.8):
            ``diag(0.77, 0.77, 0.77, 0.15, 0.15, 0.15)``.
        K_I: Integral gain [m/(N s), rad/(N m s)]. Thesis (5.8):
            ``diag(0.48, 0.48, 0.48, 0.29, 0.29, 0.29)``.
    """

    K_P: np.ndarray = (0.77, 0.77, 0.77, 0.15, 0.15, 0.15)
    K_I: np.ndarray = (0.48, 0.48, 0.48, 0.29, 0.29, 0.29)

    def __post_init__(self) -> None:
        for name in ("K_P", "K_I"):
            object.__setattr__(self, name, positive_definite(name, getattr(self, name), 6))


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
        if not all(np.isfinite(x) for x in times) or self.t_rise < 0 or self.rise_time <= 0 or self.fall_time <= 0 \
                or self.t_fall < self.t_rise + self.rise_time:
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
        r, f = self.t_rise, self.t_fall
        return (r, r + self.rise_time, f, f + self.fall_time)

    def describe(self) -> dict:
        return {"peak": list(self.peak), "t_rise": self.t_rise, "rise_time": self.rise_time,
                "t_fall": self.t_fall, "fall_time": self.fall_time}


class ForceImpedanceControl(ImpedanceControl):
    """PI force control (5.5) around impedance control (5.2), thesis fig. 5.3.

    Law state: ``[int eta_tilde dt (6), int h_tilde dt (6)]``; the second
    starts at ``K_I^-1 (eta_ee(0) - K_P h_d(0))`` so that ``eta*`` starts at
    the end-effector's pose (the sensor starts at zero).
    """

    name = "fc"
    label = "PI force control with impedance control (FC)"
    n_law_states = 12

    def __init__(self, wrench: WrenchProfile, gains: ForceGains | None = None, impedance=None, command_filter=None):
        super().__init__(impedance, command_filter)
        self.wrench = wrench
        self.force_gains = gains or ForceGains()

    def initial_law_state(self, eta_ee0):
        g = self.force_gains
        h_d0, _ = self.wrench(0.0)
        return np.concatenate([super().initial_law_state(eta_ee0), np.linalg.solve(g.K_I, eta_ee0 - g.K_P @ h_d0)])

    def target(self, t, state, ref, fb):
        g = self.force_gains
        h_d, h_d_dot = self.wrench(t)
        h_tilde = h_d - fb.h_m
        eta_star = g.K_P @ h_tilde + g.K_I @ state
        eta_star_dot = g.K_P @ h_d_dot + g.K_I @ h_tilde  # no h_m_dot: see the module docstring
        return eta_star, eta_star_dot, h_tilde, {"h_ee_d": h_d}

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return self.wrench.breakpoints

    def describe(self) -> dict:
        out = super().describe()
        out["force"] = {k: getattr(self.force_gains, k).tolist() for k in ("K_P", "K_I")}
        out["wrench_profile"] = self.wrench.describe()
        return out
