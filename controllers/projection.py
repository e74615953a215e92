"""Box projection of a gradient adaptation law (Ioannou and Sun 1996, sec. 4.11.3 and 8.5.1).

An update ``theta_hat_dot = Gamma tau`` (AIDC's (4.11): ``Gamma = K_theta^-1``,
``tau = phi^T s``) is projected onto the box ``lower <= theta_hat <= upper``
by stopping every component that has reached a face of the box and points
out of it. The stop is made continuous across a thin boundary layer of width
``eps`` outside each face, as in the smooth projection of Ioannou and Sun::

    u = Gamma tau
    theta_hat_dot_i = (1 - c_i) u_i   with
    c_i = clip((theta_hat_i - upper_i) / eps_i, 0, 1)   if u_i > 0,
    c_i = clip((lower_i - theta_hat_i) / eps_i, 0, 1)   if u_i < 0.

Inside the box nothing changes; at ``eps`` past a face the outward component
is gone, so the estimate never leaves ``[lower - eps, upper + eps]``. A plain
on/off switch at the face makes the right-hand side discontinuous, and an
implicit integrator then crawls along a face (measured: BDF at about 3000
steps per simulated second in a 100 s valve run where C_dC_hat sat on its
lower face); the boundary layer keeps it Lipschitz.

With a diagonal ``Gamma`` this keeps the Lyapunov derivative of (4.22)
non-positive whenever the true parameters lie in the box: the removed part
adds ``theta_tilde_i K_theta,ii c_i u_i`` to it, and past the upper face
``theta_tilde_i = theta_i - theta_hat_i < 0`` while ``u_i > 0`` (the lower
face likewise), so each addition is <= 0. A non-diagonal ``Gamma`` would
need the projection in its own metric; :class:`ParameterBox` users require
a diagonal.

:func:`project_update` is written against :mod:`usm_dyn.ops`, so the same
definition evaluates numpy arrays and the generated AIDC step and closed loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usm_dyn.errors import ParameterError, summarize
from usm_dyn.ops import NUMPY, Ops


def project_update(theta_hat, update, lower, upper, width, ops: Ops = NUMPY):
    """``update`` with its outward components faded out past the box's faces.

    Args:
        theta_hat: Current estimate (k,).
        update: Unprojected ``theta_hat_dot`` (k,).
        lower, upper: Bounds (k,), ``lower < upper``; +-inf for an open side.
        width: Boundary layer ``eps`` (k,) > 0, in the parameters' units.
        ops: :mod:`usm_dyn.ops` (numpy by default, or casadi's).

    Returns:
        The projected ``theta_hat_dot`` (k,), numpy or casadi like the inputs.
    """

    def ramp(distance):  # 0 inside the face, rising to 1 at eps past it
        return ops.fmin(1.0, ops.fmax(0.0, distance / width))

    faded = (update > 0) * ramp(theta_hat - upper) + (update < 0) * ramp(lower - theta_hat)
    return update * (1 - faded)


@dataclass(frozen=True)
class ParameterBox:
    """Bounds of an adapted parameter vector, ``lower <= theta_hat <= upper``.

    Attributes:
        lower: Lower bounds (k,); ``-inf`` leaves a side open.
        upper: Upper bounds (k,), each above its lower bound; ``inf`` leaves
            a side open.
        layer: Width of the boundary layer as a fraction of each finite span
            ``upper - lower`` (an open side's layer is 1 unit: it never acts).
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    layer: float = 1e-3

    def __post_init__(self) -> None:
        lo, up = (np.asarray(v, dtype=float).reshape(-1) for v in (self.lower, self.upper))
        if lo.size != up.size or lo.size == 0:
            raise ParameterError(
                f"parameter box: lower and upper need the same number of bounds, got {lo.size} and {up.size}"
            )
        if np.any(np.isnan(lo)) or np.any(np.isnan(up)):
            raise ParameterError("parameter box: bounds may be infinite but not nan")
        bad = np.flatnonzero(~(lo < up))
        if bad.size:
            i = int(bad[0])
            raise ParameterError(
                f"parameter box: lower bound {lo[i]:g} is not below upper bound {up[i]:g} (parameter {i})"
            )
        object.__setattr__(self, "lower", tuple(lo.tolist()))
        object.__setattr__(self, "upper", tuple(up.tolist()))
        if not (isinstance(self.layer, (int, float)) and 0 < self.layer <= 0.1):
            raise ParameterError(f"parameter box layer: expected a fraction in (0, 0.1], got {self.layer!r}")

    @property
    def width(self) -> np.ndarray:
        """Boundary layer ``eps`` of every parameter (k,), in its units."""
        span = np.array(self.upper) - np.array(self.lower)
        return np.where(np.isfinite(span), self.layer * span, 1.0)

    @staticmethod
    def open_bounds(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lower, upper, width)`` of no projection at all."""
        return np.full(size, -np.inf), np.full(size, np.inf), np.ones(size)

    @classmethod
    def uniform(cls, lower: float, upper: float, size: int) -> "ParameterBox":
        """The same bounds for every one of ``size`` parameters."""
        return cls((float(lower),) * size, (float(upper),) * size)

    @property
    def size(self) -> int:
        """Number of bounded parameters."""
        return len(self.lower)

    def contains(self, theta, tol: float = 0.0) -> bool:
        """Whether every entry of ``theta`` lies within the box (to ``tol``;
        the projection keeps estimates within one boundary layer of it)."""
        th = np.asarray(theta, dtype=float)
        return bool(np.all(th >= np.array(self.lower) - tol) and np.all(th <= np.array(self.upper) + tol))

    def check(self, name: str, theta) -> None:
        """Raise a ParameterError naming ``name`` unless ``theta`` is in the box."""
        if np.size(theta) != self.size:
            raise ParameterError(f"{name}: expected {self.size} values for the parameter box, got {np.size(theta)}")
        if not self.contains(theta):
            raise ParameterError(
                f"{name}: {summarize(theta)} lies outside the parameter box [{list(self.lower)}, {list(self.upper)}]"
            )

    def describe(self) -> dict:
        """JSON-ready box for result metadata."""
        return {"lower": list(self.lower), "upper": list(self.upper), "layer": self.layer}
