"""A force/torque sensor at the end-effector: ``h_ee_m`` from the true ``h_ee``.

The measurement is the true wrench plus optional white noise, through a
first-order low-pass filter (thesis 5.5: "the forces and moments are smoothed
by a low pass filter")::

    tau_s h_m_dot = h_ee + n(t) - h_m,   h_m(0) = 0

The filter state is integrated with the closed loop. The noise is a
reproducible function of time: independent Gaussian samples of standard
deviation ``noise_std`` at the sensor's sample period, drawn from a seeded
generator and linearly interpolated, so that an adaptive integrator sees a
continuous input and the same seed gives the same run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.errors import ParameterError
from usm_dyn.plant.parameters import positive_number
from usm_dyn.plant.state import as_real_array

#: Noise samples drawn per generator call; block b uses the seed ``(seed, b)``.
_BLOCK = 4096


#: Largest noise a sensor may have [N, N m]: beyond it the noise, not the
#: robot, sets every step of the integration (and 1e300 overflows it).
MAX_NOISE_STD = 1e4


@dataclass(frozen=True)
class SensorParameters:
    """Attributes:
    time_constant: tau_s of the low-pass filter [s]. Default 0.05 s (20 rad/s,
        ten times the force loop's bandwidth in thesis-valve); the thesis
        filters but does not print its constant.
    noise_std: Standard deviation of the white noise, one value for all six
        components or six ``[N, N, N, N m, N m, N m]``; default 0 (none).
    sample_period: Spacing of the noise samples [s]; default 0.01 (100 Hz).
    seed: Seed of the noise generator.
    """

    time_constant: float = 0.05
    noise_std: float | tuple[float, ...] = 0.0
    sample_period: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("time_constant", "sample_period"):
            object.__setattr__(self, name, positive_number(f"sensor {name} [s]", getattr(self, name)))
        std = as_real_array(self.noise_std, "sensor noise_std", "one or six values >= 0 [N, N m]", ParameterError)
        std = np.broadcast_to(std, (6,)) if std.ndim == 0 else std
        if std.shape != (6,) or not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ParameterError(f"sensor noise_std: expected one or six values >= 0 [N, N m], got {self.noise_std!r}")
        if np.any(std > MAX_NOISE_STD):
            raise ParameterError(
                f"sensor noise_std: at most {MAX_NOISE_STD:g} [N, N m] (a sensor far noisier than "
                f"the 6 N m task it measures), got {std.max():g}"
            )
        object.__setattr__(self, "noise_std", tuple(float(v) for v in std))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ParameterError(f"sensor seed: expected an integer >= 0, got {self.seed!r}")


def filter_rate(h_in, h_m, time_constant):
    """``h_m_dot = (h_in - h_m) / tau_s`` of the low-pass filter [N/s, N m/s]
    (``h_in`` the true wrench plus noise), for numpy arrays or casadi expressions."""
    return (h_in - h_m) / time_constant


class ForceTorqueSensor:
    """The sensor of this module; ``n_states = 6`` (the filtered wrench ``h_m``)."""

    n_states = 6

    def __init__(self, params: SensorParameters | None = None):
        self.params = params or SensorParameters()
        self._std = np.array(self.params.noise_std)
        self._noisy = bool(np.any(self._std))
        self._blocks: dict[int, np.ndarray] = {}

    def _samples(self, k: int) -> np.ndarray:
        block, i = divmod(k, _BLOCK)
        if block not in self._blocks:
            rng = np.random.default_rng([self.params.seed, block])
            self._blocks[block] = rng.standard_normal((_BLOCK, 6))
        return self._blocks[block][i]

    def noise(self, t: float) -> np.ndarray:
        """``n(t)`` [N, N m] (6,): the interpolated noise samples (zero without noise)."""
        if not self._noisy:
            return np.zeros(6)
        s = max(t, 0.0) / self.params.sample_period
        k = int(np.floor(s))
        w = s - k
        return self._std * ((1.0 - w) * self._samples(k) + w * self._samples(k + 1))

    @property
    def noisy(self) -> bool:
        """Whether the measurement has noise."""
        return self._noisy

    def rate(self, t: float, h_ee: np.ndarray, h_m: np.ndarray) -> np.ndarray:
        """``h_m_dot`` [N/s, N m/s] from the true wrench ``h_ee`` and the filter state ``h_m``."""
        return filter_rate(h_ee + self.noise(t), h_m, self.params.time_constant)

    def initial_state(self) -> np.ndarray:
        return np.zeros(6)

    def describe(self) -> dict:
        p = self.params
        return {
            "time_constant": p.time_constant,
            "noise_std": list(p.noise_std),
            "sample_period": p.sample_period,
            "seed": p.seed,
        }
