"""Named gain sets (spec §9, §11): ``thesis`` and ``realistic``, and the rule that makes ``realistic``.

``thesis`` is spec §5's gains: continuous control and ideal actuators. They
do not survive a lagged thruster or a sampled loop with delay (``K_D = 500
I`` over the light joint modules' inertia is a mode near 2000 1/s). The
``realistic`` set of a controller is derived from what its loop must
survive, its :class:`LoopTiming`: the slowest actuator lag, the sample rate
and the delay.

**The rule** (the inverse-dynamics family: ``id``, ``aidc``, ``aidc-full``).
With ``K_D(q) = k_s M(q)`` (spec §11; :mod:`usm_dyn.controllers.motion.inverse_dynamics`)
every component of ``s`` follows ``s_dot = -k_s s`` whatever the inertia, so
one scalar loop stands for all of them: an integrator ``k_s / p`` behind the
lag ``1 / (1 + p tau)`` and the dead time ``T_d = (d + 1/2) / f`` (``d``
samples of delay and the zero-order hold's half sample at ``f`` Hz). ``k_s``
is the rate where that loop's phase leaves :data:`PHASE_MARGIN_DEG` of margin::

    atan(k_s tau) + k_s T_d = pi/2 - phase margin

(:func:`crossover_rate`): ``k_s`` is the crossover of ``k_s / p`` alone, and the
lag only lowers the loop's gain there, so the true crossover lies below ``k_s``
and the true phase margin is at least the stated one. The pose error follows ``y_dot = -Lambda y + s``
with ``Lambda = k_s / POSE_RATIO`` (a cascade whose inner loop is the
faster), and ``K_P = 0``: a constant stiffness over inertias three decades
apart would bring back the fast joint modes that ``k_s M`` removes, and the
pose error is closed through ``Lambda`` alone (``s -> 0`` gives ``y -> 0`` at
the rate ``Lambda``). The Lyapunov argument of thesis (4.22) holds with
``K_P = 0`` (its ``1/2 y^T K_P y`` drops out, ``V_dot <= -k_s s^T M s``).
The rule is then checked where it matters, on the whole sampled loop
linearised at the start and at the target of thesis-motion
(:func:`~usm_dyn.controllers.loop.linearization.sampled_spectrum`,
``docs/embedded-rate.md``).

**Adaptation** (``aidc``, ``aidc-full``). An update ``K^-1 phi^T s`` is
driven by ``s``, which a derivative gain ``r`` times lower leaves ``r`` times
larger for the same disturbance; for the estimate to stay as slow against the
loop as the thesis's is against its own, its weight grows with ``r^2``:
``K = K_thesis r^2`` with ``r = THESIS_RATE / k_s`` (:func:`adaptation_scale`;
the thesis's ``K_D = 500 I`` on a unit inertia is a rate of 500 1/s). The
adaptation has no linear part at rest, so the eigenvalues do not see it; the
runs of ``docs/embedded-rate.md`` do (a weight of ``K_thesis r`` winds the
estimate up at the first saturation).

**Interaction** (thesis-valve: AIDC inside IC or FC). The rule above scales
the derivative gain by the model's inertia, which knows nothing of the valve:
the gripper's last joint (a few grams of inertia) gets a gain of hundredths of
a newton metre per rad/s against a valve of ``k_mu = 450 N m s/rad``, and
does not turn it (measured: the impedance controller's command winds up by
6 rad while the valve stays at 0). So with a contact the derivative gain also
carries a share ``gamma`` of the contact's damping seen in the generalised
velocities, ``K_D = gamma J_w^T D J_w`` at the start
(:func:`contact_damping_gain`; ``D`` from :meth:`~usm_dyn.plant.contact.Contact.damping`).
It is constant and positive semidefinite, so (4.22)'s ``V_dot <= -s^T (K_D +
k_s M) s`` holds. Along the valve the loop is then the gain ``gamma k_mu``
against the damper ``J s + k_mu``: its magnitude stays below ``gamma`` = 0.3 at
every frequency, so no delay or hold destabilises it (small gain). The outer
loops then sit on an inner loop that crosses over at ``k_s``:

- IC (5.2): ``K_I = IMPEDANCE_RATIO k_s I``, ``K_S = K_I / k_s``, ``K_D = K_I / k_s^2``: an integral
  law below the inner crossover, whose stiffness and damping act from ``k_s`` up (spec §6's
  ``K_S = 30`` is a loop gain of 30 around an inner loop of gain one, unstable behind any lag).
- FC (rate form, spec §6): the force channels keep spec §6's rule on the contact's
  stiffness; the moment channels ``k_mu K_P = 1`` and ``k_mu K_I = k_s / FORCE_RATIO``
  (spec §6's 4.5 /s is faster than the inner loop).

Measured in ``docs/embedded-rate.md`` (the thesis-valve part, with the eigenvalues at rest).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from usm_dyn.errors import ParameterError
from usm_dyn.plant.parameters import positive_number

#: The names a gain set is chosen by (``--gains``), besides a TOML file.
GAIN_SETS: tuple[str, ...] = ("thesis", "realistic")

#: The phase margin of the rule's scalar loop [deg].
PHASE_MARGIN_DEG = 60.0

#: ``k_s / Lambda``: how much faster ``s`` is than the pose error [-].
POSE_RATIO = 4.0

#: The thesis's derivative gain as a rate: ``K_D = 500 I`` on a unit inertia [1/s].
THESIS_RATE = 500.0

#: ``gamma``: the share of a contact's damping the derivative gain carries [-] (:func:`contact_damping_gain`).
CONTACT_DAMPING_RATIO = 0.3

#: Impedance control's integral gain over the inner crossover ``k_s`` [-].
IMPEDANCE_RATIO = 0.5

#: ``k_s`` over the force law's moment integral rate ``k_mu K_I`` [-].
FORCE_RATIO = 3.0


@dataclass(frozen=True)
class LoopTiming:
    """What a loop's gains must survive (spec §9, §11).

    Attributes:
        lag: The slowest actuator's first-order time constant [s] (0: none).
        rate: The controller's sample rate [Hz]; None: continuous control.
        delay_samples: Samples of delay of the command.
    """

    lag: float = 0.0
    rate: float | None = None
    delay_samples: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "lag", positive_number("lag [s]", self.lag, allow_zero=True))
        if self.rate is not None:
            object.__setattr__(self, "rate", positive_number("rate [Hz]", self.rate))
        d = self.delay_samples
        if isinstance(d, bool) or not isinstance(d, int) or d < 0:
            raise ParameterError(f"delay_samples: expected an integer >= 0, got {d!r}")
        if d and self.rate is None:
            raise ParameterError("delay_samples: a delay counts samples, so it needs a rate")

    @classmethod
    def of(cls, actuators, control_rate: float | None = None, delay_samples: int = 0) -> "LoopTiming":
        """The timing of a loop with ``actuators`` (:class:`~usm_dyn.plant.actuators.Actuators`)."""
        spec = actuators.spec
        return cls(max(spec.thrust_time_constant, spec.joint_time_constant), control_rate, int(delay_samples))

    @property
    def dead_time(self) -> float:
        """``(d + 1/2) / f`` [s]: the delay and the hold's half sample (0 when continuous)."""
        return 0.0 if self.rate is None else (self.delay_samples + 0.5) / self.rate

    @property
    def default_set(self) -> str:
        """``thesis`` for ideal actuators and continuous control (spec §9), else ``realistic``."""
        return "thesis" if self.lag == 0 and self.rate is None else "realistic"

    def describe(self) -> dict:
        """JSON-ready timing for result metadata."""
        return {"lag_s": self.lag, "rate_hz": self.rate, "delay_samples": self.delay_samples}


def crossover_rate(timing: LoopTiming, phase_margin_deg: float = PHASE_MARGIN_DEG) -> float | None:
    """``k_s`` [1/s] of the rule (the module docstring): the rate where ``k_s / p`` behind
    ``timing``'s lag and dead time has the phase ``-180 deg + phase_margin_deg`` (a phase
    margin of at least that); None when nothing bounds it (no lag, continuous control)."""
    tau, T_d = timing.lag, timing.dead_time
    if tau == 0 and T_d == 0:
        return None
    budget = math.pi / 2 - math.radians(phase_margin_deg)
    if budget <= 0:
        raise ParameterError(f"phase margin: expected less than 90 deg, got {phase_margin_deg:g}")

    def excess(k):
        return math.atan(k * tau) + k * T_d - budget

    high = 1.0
    while excess(high) < 0:
        high *= 2
    return brentq(excess, 0.0, high, xtol=1e-12, rtol=1e-12)


def contact_damping_gain(usm, x, damping, ratio: float = CONTACT_DAMPING_RATIO) -> np.ndarray:
    """``gamma J_w(q)^T D J_w(q)`` (nv x nv) [N m s/rad and kin]: the constant derivative gain a
    contact adds (the module docstring), at the state ``x`` (the run's start).

    Args:
        usm: The controller's model (its world Jacobian of the end-effector, ``[v; w]`` rows).
        x: The state where the contact is met (spec §1).
        damping: ``D`` (6x6) [N s/m, N m s/rad], :meth:`~usm_dyn.plant.contact.Contact.damping`.
        ratio: ``gamma`` [-], in [0, 1).
    """
    D = np.asarray(damping, dtype=float)
    if D.shape != (6, 6) or not np.all(np.isfinite(D)):
        raise ParameterError(f"contact damping: expected a finite 6x6 matrix [N s/m, N m s/rad], got shape {D.shape}")
    if not 0.0 <= ratio < 1.0:
        raise ParameterError(f"contact damping ratio: expected a number in [0, 1), got {ratio!r}")
    J = usm.ee_jacobian_world(x)
    K = ratio * J.T @ (0.5 * (D + D.T)) @ J
    return 0.5 * (K + K.T)


def adaptation_scale(k_s: float) -> float:
    """``r^2 = (THESIS_RATE / k_s)^2`` [-]: the factor on an adaptation's weight ``K``
    (the module docstring)."""
    return (THESIS_RATE / k_s) ** 2


def read_gain_file(path) -> tuple[str | None, dict]:
    """``(set, fields)`` of a gains file (``--gains FILE.toml``)::

        set = "realistic"      # optional: the set the fields replace fields of
        k_s = 4.0              # a number
        Lambda = [1.0, 1.0]    # a matrix gain's diagonal (a number: that times I)
        mode = "sqp"           # a choice, or a switch (true, false)

    Raises:
        ParameterError: a missing or unreadable file, a set not in :data:`GAIN_SETS`,
            or a value that is none of a number, a list of numbers, a word and a boolean.
    """
    path = Path(path)
    if path.suffix != ".toml":
        raise ParameterError(f"--gains: expected one of {list(GAIN_SETS)} or a .toml file, got {str(path)!r}")
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ParameterError(f"--gains {path}: cannot read it ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"--gains {path}: not valid TOML ({exc})") from None
    name = data.pop("set", None)
    if name is not None and name not in GAIN_SETS:
        raise ParameterError(f"--gains {path}: set = {name!r}; expected one of {list(GAIN_SETS)}")
    for key, value in data.items():
        if isinstance(value, (str, bool)):  # a choice or a switch (the NMPC's mode = "sqp"), checked by the gains
            continue
        flat = value if isinstance(value, list) else [value]
        if not flat or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in flat):
            raise ParameterError(
                f"--gains {path}: {key} = {value!r}; expected a number, a list of numbers, a word or a boolean"
            )
    return name, {
        k: v if isinstance(v, (str, bool)) else tuple(float(x) for x in v) if isinstance(v, list) else float(v)
        for k, v in data.items()
    }
