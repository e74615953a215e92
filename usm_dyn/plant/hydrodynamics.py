"""Per-link hydrodynamic wrenches: drag (linear in theta) and added mass.

Every function here works on K links at once: velocities are ``(K, 6)``
arrays of link twists ``nu = [u, v, w, p, q, r]`` in each link's own frame
[m/s, rad/s], and the returned wrenches ``[f; m]`` (about the link frame
origin, in the link frame) [N, N m] enter the **left-hand side** of the
equations of motion (spec §1, §3). The model maps them to generalized
forces with ``J_i^T``.

Drag is linear in ``theta = [C_d1, C_d4, C_dC, C_dL]`` (thesis 4.17): each
:class:`DragTerm` gives its regressor column, the wrench per unit
coefficient, so ``D(q, zeta) zeta_r = phi(q, zeta, zeta_r) theta``
(thesis 4.18-4.21) holds by construction, not by a second implementation.
Magnitudes ``|.|`` come from ``nu_mag`` (the link velocity relative to the
water) and everything else from ``nu_r`` (spec §3).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from usm_dyn.ops import NUMPY, Ops
from usm_dyn.plant.parameters import THETA_NAMES, HydroParams


class DragTerm(ABC):
    """One drag contribution, multiplied by one entry of ``theta``.

    Args:
        lengths: Link lengths l [m], shape (K,).
        radii: Link radii r [m], shape (K,).
        rho: Water density [kg/m^3].
        hydro: Coefficients other than theta (v_ref, ratios, quadrature).
    """

    #: Entry of ``theta`` this term is proportional to.
    theta_index: int

    def __init__(self, lengths: np.ndarray, radii: np.ndarray, rho: float, hydro: HydroParams):
        self.lengths = np.asarray(lengths, dtype=float)
        self.radii = np.asarray(radii, dtype=float)
        self.rho = float(rho)
        self.hydro = hydro
        #: Per-link constants of the formula, each (K,) or (K, N).
        self.constants = self._constants()
        self._columns = {k: v[:, None] if v.ndim == 1 else v for k, v in self.constants.items()}

    @property
    def coefficient(self) -> str:
        return THETA_NAMES[self.theta_index]

    @abstractmethod
    def _constants(self) -> dict[str, np.ndarray]:
        """The per-link constants :meth:`components` uses."""

    @abstractmethod
    def components(self, ops: Ops, c: dict, nu_mag, nu_r) -> list:
        """The six wrench components per unit coefficient (``None`` for zero).

        Args:
            ops: Array operations (:class:`usm_dyn.ops.Ops`).
            c: Constants from :attr:`constants`, for the links evaluated.
            nu_mag, nu_r: Six velocity components each, relative to the water
                [m/s, rad/s].
        """

    def link_constants(self, k: int, column=np.asarray) -> dict:
        """Constants of link ``k`` alone: floats, and stations through ``column``."""
        return {name: float(v[k]) if v.ndim == 1 else column(v[k]) for name, v in self.constants.items()}

    def regressor(self, nu_mag: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
        """Wrench per unit coefficient of all K links, shape (K, 6) [N, N m per unit C]."""
        out = np.zeros_like(nu_r)
        self._fill(out, _components(nu_mag), _components(nu_r))
        return out

    def _fill(self, out: np.ndarray, mag, rel) -> None:
        """Write the components into ``out[:, i]`` (a (K, 6) view)."""
        for i, col in enumerate(self.components(NUMPY, self._columns, mag, rel)):
            if col is not None:
                out[:, i] = col[:, 0]

    def wrench(self, theta: np.ndarray, nu_mag: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
        """This term's drag wrench for coefficients ``theta`` (4,), shape (K, 6)."""
        return theta[self.theta_index] * self.regressor(nu_mag, nu_r)


class SurgeDrag(DragTerm):
    """Nonlinear surge drag ``1/2 rho pi r^2 C_d1 |u| u`` (thesis 2.36, spec §3)."""

    theta_index = 0

    def _constants(self):
        return {"k": 0.5 * self.rho * np.pi * self.radii**2}

    def components(self, ops, c, nu_mag, nu_r):
        return [c["k"] * ops.abs(nu_mag[0]) * nu_r[0], None, None, None, None, None]


class RollDrag(DragTerm):
    """Nonlinear roll drag ``1/2 rho pi r^4 l C_d4 |p| p`` (thesis 2.37, spec §3)."""

    theta_index = 1

    def _constants(self):
        return {"k": 0.5 * self.rho * np.pi * self.radii**4 * self.lengths}

    def components(self, ops, c, nu_mag, nu_r):
        return [None, None, None, c["k"] * ops.abs(nu_mag[3]) * nu_r[3], None, None]


class CrossflowDrag(DragTerm):
    """Nonlinear crossflow drag by strip theory (spec §3, McMillan et al. 1995).

    The normal velocity at station ``x in [0, l]`` is
    ``w_n(x) = (v + x r, w - x q)`` and the force per length is
    ``rho r C_dC |w_n| w_n``; the integrals over the link use Gauss-Legendre
    quadrature with ``hydro.quadrature_nodes`` nodes.
    """

    theta_index = 2

    def _constants(self):
        nodes, weights = np.polynomial.legendre.leggauss(self.hydro.quadrature_nodes)
        half = self.lengths[:, None] / 2
        return {
            "k": self.rho * self.radii,
            "x": half * (nodes[None, :] + 1.0),  # stations (K, N) [m]
            "w": half * weights[None, :],  # quadrature weights (K, N) [m]
        }

    def components(self, ops, c, nu_mag, nu_r):
        x, k = c["x"], c["k"]
        my, mz = nu_mag[1] + x * nu_mag[5], nu_mag[2] - x * nu_mag[4]
        ry, rz = nu_r[1] + x * nu_r[5], nu_r[2] - x * nu_r[4]
        speed_w = ops.hypot(my, mz) * c["w"]  # |w_n| times quadrature weight (differentiable |w_n| w_n at rest)
        return [
            None,
            k * ops.sum_stations(speed_w * ry),
            k * ops.sum_stations(speed_w * rz),
            None,
            -k * ops.sum_stations(speed_w * x * rz),
            k * ops.sum_stations(speed_w * x * ry),
        ]


class LinearDrag(DragTerm):
    """Linear drag ``D_L nu`` with ``D_L`` of thesis (2.35), spec §3::

    D_L = rho pi r l v_ref [[alpha_L, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, l/2],
          [0, 0, 1, 0, -l/2, 0], [0, 0, 0, gamma_L r^2, 0, 0],
          [0, 0, -l/2, 0, l^2/3, 0], [0, l/2, 0, 0, 0, l^2/3]]
    """

    theta_index = 3

    def _constants(self):
        l, r, h = self.lengths, self.radii, self.hydro
        k = self.rho * np.pi * r * l * h.v_ref
        # The non-zero entries of k D_L, grouped so that each component is one or two products.
        return {
            "k": k,
            "k_surge": k * h.alpha_L,
            "k_roll": k * h.gamma_L * r**2,
            "k_half": k * l / 2,
            "k_third": k * l**2 / 3,
        }

    def components(self, ops, c, nu_mag, nu_r):
        u, v, w, p, q, r = nu_r
        k, half, third = c["k"], c["k_half"], c["k_third"]
        return [
            c["k_surge"] * u,
            k * v + half * r,
            k * w - half * q,
            c["k_roll"] * p,
            third * q - half * w,
            half * v + third * r,
        ]


class LinkDrag:
    """All drag terms of the hydrodynamic links, stacked as a regressor."""

    TERMS = (SurgeDrag, RollDrag, CrossflowDrag, LinearDrag)

    def __init__(self, lengths, radii, rho: float, hydro: HydroParams):
        self.terms = [cls(lengths, radii, rho, hydro) for cls in self.TERMS]
        assert sorted(t.theta_index for t in self.terms) == list(range(len(THETA_NAMES)))

    def regressor(self, nu_mag: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
        """Per-link regressor, shape (K, 6, 4): column k is the wrench per unit theta_k."""
        phi = np.zeros(nu_r.shape + (len(THETA_NAMES),))
        mag, rel = _components(nu_mag), _components(nu_r)
        for term in self.terms:
            term._fill(phi[:, :, term.theta_index], mag, rel)
        return phi

    def wrench(self, theta: np.ndarray, nu_mag: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
        """Drag wrench of every link, shape (K, 6)."""
        return self.regressor(nu_mag, nu_r) @ theta


def _components(nu: np.ndarray) -> np.ndarray:
    """(K, 6) twists as six (K, 1) component columns, without copying."""
    return nu.T[:, :, None]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (K, 3) arrays (``np.cross`` costs ~30 us a call)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def spatial_cross_force(nu: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Dual spatial cross product ``nu x* f`` for (K, 6) twists and wrenches:
    ``[w x f_lin; v x f_lin + w x f_ang]`` with ``nu = [v; w]``."""
    v, w = nu[:, :3], nu[:, 3:]
    fl, fa = f[:, :3], f[:, 3:]
    return np.concatenate([cross(w, fl), cross(v, fl) + cross(w, fa)], axis=1)


def skew(a: np.ndarray) -> np.ndarray:
    """Batched skew-symmetric matrices S(a) with ``S(a) b = a x b`` (thesis 2.16), (K, 3, 3)."""
    S = np.zeros(a.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -a[..., 2], a[..., 1]
    S[..., 1, 0], S[..., 1, 2] = a[..., 2], -a[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -a[..., 1], a[..., 0]
    return S


class AddedMass:
    """Slender-body added mass about the link frame origin (spec §3).

    ``M_A = rho pi r^2 C_a [[alpha_A l, 0, 0, 0, 0, 0], [0, l, 0, 0, 0, l^2/2],
    [0, 0, l, 0, -l^2/2, 0], [0]*6, [0, 0, -l^2/2, 0, l^3/3, 0],
    [0, l^2/2, 0, 0, 0, l^3/3]]``. Its wrench has the Kirchhoff form of a
    rigid body, ``M_A a + nu x* (M_A nu)`` (Fossen's C_A(nu), with the Munk
    moment).

    Args:
        lengths: Link lengths l [m], shape (K,).
        radii: Link radii r [m], shape (K,).
        rho: Water density [kg/m^3].
        C_a: Added mass coefficient of the cross-section [-].
        alpha_A: Added mass ratio in surge [-].
    """

    def __init__(self, lengths, radii, rho: float, C_a: float, alpha_A: float):
        l = np.asarray(lengths, dtype=float)
        r = np.asarray(radii, dtype=float)
        A = np.zeros((l.size, 6, 6))
        A[:, 0, 0] = alpha_A * l
        A[:, 1, 1] = A[:, 2, 2] = l
        A[:, 1, 5] = A[:, 5, 1] = l**2 / 2
        A[:, 2, 4] = A[:, 4, 2] = -(l**2) / 2
        A[:, 4, 4] = A[:, 5, 5] = l**3 / 3
        self.matrices = (rho * np.pi * r**2 * C_a)[:, None, None] * A  # (K, 6, 6) [kg, kg m, kg m^2]

    def momentum(self, nu: np.ndarray) -> np.ndarray:
        """Added-mass momentum ``M_A nu`` of every link, (K, 6)."""
        return (self.matrices @ nu[:, :, None])[:, :, 0]

    def bias_wrench(self, nu: np.ndarray, a_bias: np.ndarray) -> np.ndarray:
        """``M_A a_bias + nu x* (M_A nu)``: the velocity-dependent part of the
        added-mass wrench, with ``a_bias = J_dot zeta`` the link's acceleration
        at ``zeta_dot = 0``. Shape (K, 6)."""
        return self.momentum(a_bias) + spatial_cross_force(nu, self.momentum(nu))

    def coriolis_matrices(self, nu: np.ndarray) -> np.ndarray:
        """Skew-symmetric ``C_A(nu)`` per link with ``C_A(nu) nu = nu x* (M_A nu)``
        (Fossen 2011, eq. 6.43), shape (K, 6, 6)."""
        h = self.momentum(nu)
        S_lin, S_ang = skew(h[:, :3]), skew(h[:, 3:])
        C = np.zeros(nu.shape[:1] + (6, 6))
        C[:, :3, 3:] = -S_lin
        C[:, 3:, :3] = -S_lin
        C[:, 3:, 3:] = -S_ang
        return C
