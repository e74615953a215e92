"""The operations a law is written against, so that it is written once.

Every model term and control law that the compiled backend also evaluates
(the drag formulas, the tracking errors, the controllers, the projection, the
outer loops, the contact and the sensor) takes an ``ops`` argument and uses
only these operations on its arrays. :data:`NUMPY` evaluates them with numpy;
:data:`usm_dyn.codegen.generators.symbolic.CASADI` with casadi expressions, from which
the C is generated. No law has a second, hand-written copy for the compiled
path.

Conventions: vectors are 1-D numpy arrays or casadi columns; ``where(c, a, b)``
is elementwise; comparisons give numbers (0/1) on both sides.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


class Ops:
    """The operations with numpy (see the module docstring)."""

    abs = staticmethod(np.abs)
    sqrt = staticmethod(np.sqrt)
    sign = staticmethod(np.sign)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    asin = staticmethod(np.arcsin)
    atan2 = staticmethod(np.arctan2)
    fmin = staticmethod(np.fmin)
    fmax = staticmethod(np.fmax)
    dot = staticmethod(np.dot)
    norm = staticmethod(np.linalg.norm)
    solve = staticmethod(np.linalg.solve)

    @staticmethod
    def largest(a):
        """The largest entry of a vector (0 of an empty one: none is set)."""
        return np.max(a, initial=0)

    @staticmethod
    def where(condition, a, b):
        return np.where(condition, a, b)

    @staticmethod
    def hypot(a, b):
        """``sqrt(a^2 + b^2)``, elementwise. Its casadi form has the derivative 0 at the
        origin (where the norm has none), so that ``hypot(a, b) (a, b)``, smooth
        there, is differentiated exactly: derivative 0, not ``0 * inf``."""
        return np.sqrt(a * a + b * b)

    @staticmethod
    def cross(a, b):
        """Cross product of two 3-vectors."""
        return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])

    @staticmethod
    def concat(parts):
        return np.concatenate([np.atleast_1d(p) for p in parts])

    @staticmethod
    def outer(a, b):
        """Outer product ``a b^T`` of two vectors."""
        return np.outer(a, b)

    @staticmethod
    def concat_rows(blocks):
        """Matrices stacked on top of each other."""
        return np.vstack(blocks)

    @staticmethod
    def scale_columns(A, w):
        """``A diag(w)``."""
        return A * w

    @staticmethod
    def eye(n):
        return np.eye(n)

    @staticmethod
    def matrix(rows):
        """A matrix from rows of scalars (or expressions)."""
        return np.array(rows, dtype=float)

    @staticmethod
    def columns(*cols):
        """A matrix from columns (each an (n,) vector or an (n, k) matrix)."""
        return np.column_stack(cols)

    @staticmethod
    def empty():
        """A vector of no entries (the state derivative of a law without states)."""
        return np.zeros(0)

    @staticmethod
    def zeros(n: int):
        """A vector of ``n`` zeros."""
        return np.zeros(n)

    @staticmethod
    def rotation(p):
        """Rotation (base -> inertial) of a scalar-first quaternion, normalised first."""
        w, x, y, z = p / np.linalg.norm(p)
        return pin.Quaternion(w, x, y, z).toRotationMatrix()

    @staticmethod
    def sum_stations(a):
        """Sum over the quadrature stations of a drag integral, keeping a column:
        (K, N) numpy arrays for K links at once (casadi: an (N, 1) column of one link)."""
        return np.sum(a, axis=-1, keepdims=True)


NUMPY = Ops()


# ----------------------------------------------------------------- rotations
# Written once against the operations, for numpy and for the generated code.
def euler_xyz(R, ops: Ops = NUMPY):
    """Euler angles ``[phi, theta, psi]`` with ``R = Rx(phi) Ry(theta) Rz(psi)``,
    the XYZ convention of thesis (2.5)-(2.6) [rad], theta in [-pi/2, pi/2]."""
    theta = ops.asin(ops.fmin(1.0, ops.fmax(-1.0, R[0, 2])))
    return ops.concat([ops.atan2(-R[1, 2], R[2, 2]), theta, ops.atan2(-R[0, 1], R[0, 0])])


def rotation_xyz(angles, ops: Ops = NUMPY):
    """``R = Rx(phi) Ry(theta) Rz(psi)`` of XYZ Euler angles (thesis 2.5) [rad]."""
    cf, sf = ops.cos(angles[0]), ops.sin(angles[0])
    ct, st = ops.cos(angles[1]), ops.sin(angles[1])
    cp, sp = ops.cos(angles[2]), ops.sin(angles[2])
    return ops.matrix(
        [
            [ct * cp, -ct * sp, st],
            [cf * sp + sf * st * cp, cf * cp - sf * st * sp, -sf * ct],
            [sf * sp - cf * st * cp, sf * cp + cf * st * sp, cf * ct],
        ]
    )


def euler_rate_matrix(euler, ops: Ops = NUMPY):
    """``J_k,o(eta_2)`` of thesis (2.9): ``omega_inertial = J_k,o eta_2_dot``."""
    sf, cf, st, ct = ops.sin(euler[0]), ops.cos(euler[0]), ops.sin(euler[1]), ops.cos(euler[1])
    return ops.matrix([[1.0, 0.0, st], [0.0, cf, -ct * sf], [0.0, sf, ct * cf]])


def vee_skew(A, ops: Ops = NUMPY):
    """``vee(A - A^T)`` = ``(A32 - A23, A13 - A31, A21 - A12)``."""
    return ops.concat([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])


def rotation_error_vector(E, ops: Ops = NUMPY):
    """Vector part of the unit quaternion of the rotation ``E``, the one with a
    scalar part >= 0 (the short way round): ``vee(E - E^T) / (2 sqrt(1 + tr E))``.
    Defined for rotations by less than pi."""
    return vee_skew(E, ops) / (2.0 * ops.sqrt(1.0 + E[0, 0] + E[1, 1] + E[2, 2]))
