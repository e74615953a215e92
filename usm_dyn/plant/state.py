"""State layout, validation, and conversions at the Pinocchio boundary.

Public state (spec §1)::

    x = [eta1 (3), p (4), q (n), zeta (6 + n)]

- ``eta1``: base position in the inertial frame [m];
- ``p = [eta, eps1, eps2, eps3]``: unit quaternion, **scalar first**, rotation
  base -> inertial (thesis 2.11);
- ``q``: joint angles [rad];
- ``zeta = [nu1, nu2, qdot]``: base linear and angular velocity in the base
  frame [m/s, rad/s], then joint rates [rad/s] (thesis 2.20); this is
  Pinocchio's LOCAL free-flyer velocity.

Pinocchio stores the quaternion as ``(x, y, z, w)``; this module is the only
place that converts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from usm_dyn import ops
from usm_dyn.errors import StateError, summarize

#: Largest accepted ``| |p| - 1 |`` of a quaternion given at a public interface.
QUATERNION_TOL = 1e-6

#: Largest state magnitudes a public method accepts: base position [m], joint
#: angle [rad], velocity [m/s, rad/s]. Far past anything physical (the robot is
#: 4 m long and its thrusters give it about 1 m/s); the bound keeps every term
#: finite on both backends (a velocity of 1e160 would square to infinity).
STATE_BOUNDS = {"eta1": 1e6, "q": 1e6, "zeta": 1e4}


@dataclass(frozen=True)
class StateLayout:
    """Index layout of ``x`` for a USM with ``n_joints`` joints."""

    n_joints: int

    def __post_init__(self) -> None:
        if not isinstance(self.n_joints, int) or self.n_joints < 0:
            raise StateError(f"n_joints: expected an integer >= 0, got {self.n_joints!r}")

    @property
    def nq(self) -> int:
        """Configuration size ``3 + 4 + n``."""
        return 7 + self.n_joints

    @property
    def nv(self) -> int:
        """Generalized velocity size ``6 + n``."""
        return 6 + self.n_joints

    @property
    def size(self) -> int:
        """State size ``13 + 2n``."""
        return self.nq + self.nv

    @property
    def eta1(self) -> slice:
        """The base's position in the inertial frame [m] (3)."""
        return slice(0, 3)

    @property
    def p(self) -> slice:
        """The unit quaternion base -> inertial, scalar first (4; thesis (2.11))."""
        return slice(3, 7)

    @property
    def q(self) -> slice:
        """The joint angles [rad] (n)."""
        return slice(7, self.nq)

    @property
    def zeta(self) -> slice:
        """The velocities: the base's linear [m/s] and angular [rad/s] in the base frame, then
        the joint rates [rad/s] (6 + n; thesis (2.20))."""
        return slice(self.nq, self.size)

    def check(self, x, name: str = "x") -> np.ndarray:
        """Validate a state and return it as a float64 array.

        Raises:
            StateError: wrong length, a non-finite entry, an entry beyond
                :data:`STATE_BOUNDS`, or ``|p|`` further than
                :data:`QUATERNION_TOL` from 1.
        """
        x = as_vector(
            x,
            self.size,
            name,
            what=f"a state of {self.size} numbers [eta1(3), p(4), q({self.n_joints}), zeta({self.nv})]",
        )
        for part, bound in STATE_BOUNDS.items():
            values = x[getattr(self, part)]
            if values.size and np.abs(values).max() > bound:
                i = int(np.argmax(np.abs(values)))
                raise StateError(
                    f"{name}: {part}[{i}] = {values[i]:.6g} is beyond the largest accepted magnitude "
                    f"{bound:g} (units of spec §1)"
                )
        norm = np.linalg.norm(x[self.p])
        if abs(norm - 1.0) > QUATERNION_TOL:
            raise StateError(
                f"{name}: quaternion p = x[3:7] must have unit norm (within {QUATERNION_TOL:g}), got |p| = {norm:.9g}"
            )
        return x

    def pack(self, eta1, p, q, zeta) -> np.ndarray:
        """Assemble ``x`` from its parts (each validated for length)."""
        return np.concatenate(
            [
                as_vector(eta1, 3, "eta1"),
                as_vector(p, 4, "p"),
                as_vector(q, self.n_joints, "q"),
                as_vector(zeta, self.nv, "zeta"),
            ]
        )

    def to_pinocchio(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q_pin, v)`` for Pinocchio. The quaternion is normalised here, so
        that slightly non-unit integrator iterates still give a rotation."""
        p = x[self.p]
        p = p / np.linalg.norm(p)
        q_pin = np.concatenate([x[self.eta1], p[1:], p[:1], x[self.q]])
        return q_pin, x[self.zeta]

    def from_pinocchio(self, q_pin: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``x`` from Pinocchio's configuration and velocity."""
        return np.concatenate([q_pin[:3], q_pin[6:7], q_pin[3:6], q_pin[7:], v])


def random_state(layout: StateLayout, rng: np.random.Generator, speed: float = 0.5) -> np.ndarray:
    """A random state for tests, benchmarks and reference data: any
    orientation, position and velocities of order 1 and ``speed``
    [m, m/s, rad/s], joints within +-1 rad. Draws from ``rng`` in a fixed
    order, so a seeded generator gives the same states everywhere."""
    p = rng.normal(size=4)
    p /= np.linalg.norm(p)
    return layout.pack(rng.normal(size=3), p, rng.uniform(-1, 1, layout.n_joints), speed * rng.normal(size=layout.nv))


def as_real_array(value, name: str, what: str, error=StateError) -> np.ndarray:
    """``value`` as a float64 array of real numbers (ints or floats), or ``error``:
    complex numbers, strings, booleans and other objects are refused rather
    than converted (numpy would drop an imaginary part, or parse "1.5")."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: expected {what}, got {summarize(value)}") from exc
    if raw.dtype.kind not in "iuf":
        kind = {"c": "complex numbers", "U": "strings", "S": "bytes", "b": "booleans"}.get(raw.dtype.kind, "objects")
        raise error(f"{name}: expected {what} (real numbers), got {kind}: {summarize(value)}")
    return raw.astype(np.float64)


def as_vector(value, size: int, name: str, what: str | None = None) -> np.ndarray:
    """``value`` as a finite float64 vector of length ``size``, or a StateError."""
    arr = as_real_array(value, name, what or f"{size} numbers")
    if arr.ndim != 1 or arr.size != size:
        raise StateError(f"{name}: expected {what or f'a vector of length {size}'}, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise StateError(f"{name}: expected finite values, got {summarize(arr[bad])} at indices {bad.tolist()[:8]}")
    return arr.copy()


def quaternion_to_rotation(p: np.ndarray) -> np.ndarray:
    """Rotation matrix R (base -> inertial) of a scalar-first quaternion."""
    w, x, y, z = p / np.linalg.norm(p)
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternion of a rotation matrix, with ``eta >= 0``
    (thesis 2.12: the rotation angle is taken in [-pi, pi])."""
    c = pin.Quaternion(np.asarray(R, dtype=float)).coeffs()  # x, y, z, w
    p = np.array([c[3], c[0], c[1], c[2]])
    return -p if p[0] < 0 else p


def quaternion_rate(p: np.ndarray, omega_body: np.ndarray, gamma: float) -> np.ndarray:
    """Quaternion propagation with norm feedback, thesis (2.17) and (2.19).

    Args:
        p: Scalar-first quaternion (need not be exactly unit) [-].
        omega_body: Angular velocity nu2 in the body frame [rad/s].
        gamma: Norm feedback gain gamma >= 0 [1/s].

    Returns:
        ``p_dot = J_k,oq(p) nu2 + gamma/2 (1 - p^T p) p`` [1/s].
    """
    eta, e1, e2, e3 = p
    J = 0.5 * np.array([[-e1, -e2, -e3], [eta, -e3, e2], [e3, eta, -e1], [-e2, e1, eta]])
    return J @ omega_body + 0.5 * gamma * (1.0 - p @ p) * p


def euler_xyz(R: np.ndarray) -> np.ndarray:
    """Euler angles ``[phi, theta, psi]`` with ``R = Rx(phi) Ry(theta) Rz(psi)``,
    the XYZ convention of thesis (2.5)-(2.6) [rad], theta in [-pi/2, pi/2].

    Closed form (``R[0, 2] = sin theta``; :func:`usm_dyn.ops.euler_xyz`, which the
    generated code evaluates too): ``Rotation.as_euler("XYZ")`` gives the same
    angles (tested) but costs ~300 us a call on this hot path.
    """
    return ops.euler_xyz(R)


def rotation_from_euler_xyz(angles) -> np.ndarray:
    """Inverse of :func:`euler_xyz` (:func:`usm_dyn.ops.rotation_xyz`, which the generated code evaluates too)."""
    return ops.rotation_xyz(as_vector(angles, 3, "euler angles"))


def quaternion_from_euler_xyz(angles) -> np.ndarray:
    """Scalar-first unit quaternion of :func:`rotation_from_euler_xyz`, with
    ``eta >= 0``: the product ``q_x(phi) q_y(theta) q_z(psi)`` in closed form
    (scipy's ``Rotation.from_euler`` gives the same, tested, at ~50 times the cost)."""
    phi, theta, psi = 0.5 * as_vector(angles, 3, "euler angles")
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    a0, a1, a2, a3 = cf * ct, sf * ct, cf * st, sf * st  # q_x q_y
    p = np.array([a0 * cp - a3 * sp, a1 * cp + a2 * sp, a2 * cp - a1 * sp, a3 * cp + a0 * sp])
    return -p if p[0] < 0 else p
