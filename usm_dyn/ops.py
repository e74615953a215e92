"""The operations a law is written against, so that it is written once.

Every model term and control law that the compiled backend also evaluates
(the drag formulas, the tracking errors, the controllers, the projection, the
outer loops, the contact and the sensor) takes an ``ops`` argument and uses
only these operations on its arrays. :data:`NUMPY` evaluates them with numpy;
:data:`usm_dyn.codegen.symbolic.CASADI` with casadi expressions, from which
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
    atan2 = staticmethod(np.arctan2)
    fmin = staticmethod(np.fmin)
    fmax = staticmethod(np.fmax)
    dot = staticmethod(np.dot)
    norm = staticmethod(np.linalg.norm)
    solve = staticmethod(np.linalg.solve)

    @staticmethod
    def where(condition, a, b):
        return np.where(condition, a, b)

    @staticmethod
    def cross(a, b):
        """Cross product of two 3-vectors."""
        return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])

    @staticmethod
    def concat(parts):
        return np.concatenate([np.atleast_1d(p) for p in parts])

    @staticmethod
    def matrix(rows):
        """A matrix from rows of scalars (or expressions)."""
        return np.array(rows, dtype=float)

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
