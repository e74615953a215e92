"""The USM equations of motion as casadi expressions, read off the Pinocchio model.

Pinocchio's PyPI wheel has no casadi scalar type, so the rigid-body
recursions are written here on casadi ``SX`` with the data of the
``pin.Model`` that :class:`usm_dyn.UsmModel` loads from the URDF: joint
placements, joint axes, spatial inertias and the end-effector frame. The URDF
stays the one source of truth, and the tests hold every expression to
Pinocchio and to the numpy backend at random states.

Conventions are Pinocchio's (spec §1): twists and wrenches are ``[linear;
angular]`` in each link's own frame, and ``X_i`` is the 6x6 motion transform
from the parent link's frame to link i's. All recursions are O(n) passes over
the chain (Featherstone 2008, ch. 5 and 7), so the expression graphs grow
linearly with the number of links, except where a dense (nv, nv) output is
asked for.

Drag formulas are not repeated here: :class:`usm_dyn.plant.hydrodynamics.DragTerm`
writes each once against an :class:`~usm_dyn.ops.Ops`, which
this module evaluates with casadi operations, link by link.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from usm_dyn.errors import ModelError
from usm_dyn.ops import Ops, euler_xyz
from usm_dyn.plant.dynamic_parameters import parameter_layout
from usm_dyn.plant.model import UsmModel

_AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


class CasadiOps(Ops):
    """:class:`usm_dyn.ops.Ops` on casadi expressions (a drag formula: one link,
    stations as a column): the generated code evaluates the laws written against it."""

    abs = staticmethod(ca.fabs)
    sqrt = staticmethod(ca.sqrt)
    sign = staticmethod(ca.sign)
    sin = staticmethod(ca.sin)
    cos = staticmethod(ca.cos)
    asin = staticmethod(ca.asin)
    atan2 = staticmethod(ca.atan2)
    fmin = staticmethod(ca.fmin)
    fmax = staticmethod(ca.fmax)
    dot = staticmethod(ca.dot)
    norm = staticmethod(ca.norm_2)
    cross = staticmethod(ca.cross)
    sum_stations = staticmethod(ca.sum1)

    @staticmethod
    def largest(a):
        return ca.mmax(a) if a.numel() else ca.SX(0)

    @staticmethod
    def solve(A, b):
        return ca.solve(A, b)

    @staticmethod
    def hypot(a, b):
        # sqrt of a positive stand-in at the origin, times 0 there: the value is the
        # norm's, and its derivative at the origin is 0 instead of 0/0.
        squared = a * a + b * b
        inside = squared > 0
        return ca.sqrt(ca.if_else(inside, squared, 1.0)) * inside

    @staticmethod
    def where(condition, a, b):
        return ca.if_else(condition, a, b)

    @staticmethod
    def concat(parts):
        return ca.vertcat(*parts)

    @staticmethod
    def outer(a, b):
        return a @ b.T

    @staticmethod
    def concat_rows(blocks):
        return ca.vertcat(*blocks)

    @staticmethod
    def scale_columns(A, w):
        return A @ ca.diag(w)

    @staticmethod
    def eye(n):
        return ca.SX.eye(n)

    @staticmethod
    def matrix(rows):
        return ca.vertcat(*[ca.horzcat(*row) for row in rows])

    @staticmethod
    def columns(*cols):
        return ca.horzcat(*cols)

    @staticmethod
    def empty():
        return ca.SX(0, 1)

    @staticmethod
    def zeros(n: int):
        return ca.SX.zeros(n)

    @staticmethod
    def rotation(p):
        return quaternion_rotation(p)


CASADI = CasadiOps()


# ------------------------------------------------------------ spatial algebra
def skew(a) -> ca.SX:
    """``S(a)`` with ``S(a) b = a x b`` (thesis 2.16)."""
    return ca.vertcat(
        ca.horzcat(0, -a[2], a[1]),
        ca.horzcat(a[2], 0, -a[0]),
        ca.horzcat(-a[1], a[0], 0),
    )


def motion_cross(v, m) -> ca.SX:
    """Spatial motion cross product ``v x m`` of twists ``[lin; ang]``."""
    return ca.vertcat(ca.cross(v[3:], m[:3]) + ca.cross(v[:3], m[3:]), ca.cross(v[3:], m[3:]))


def force_cross(v, f) -> ca.SX:
    """Dual cross product ``v x* f`` of a twist and a wrench."""
    return ca.vertcat(ca.cross(v[3:], f[:3]), ca.cross(v[:3], f[:3]) + ca.cross(v[3:], f[3:]))


def motion_transform(R, p) -> ca.SX:
    """6x6 ``X`` taking twists from the parent's frame to the child's, for a
    child frame at ``p`` with rotation ``R`` (child -> parent) in the parent."""
    Rt = R.T
    return ca.vertcat(ca.horzcat(Rt, -Rt @ skew(p)), ca.horzcat(ca.SX.zeros(3, 3), Rt))


def spatial_inertia(pi) -> ca.SX:
    """The 6 x 6 spatial inertia ``[[m I, -S(h)], [S(h), I_o]]`` ([linear;
    angular], Pinocchio's ``Inertia.matrix()``) of Pinocchio's dynamic
    parameters ``pi = [m, h = m c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` (10,),
    the inertia ``I_o`` about the frame's origin; linear in ``pi``."""
    m, h = pi[0], pi[1:4]
    I_o = ca.vertcat(ca.horzcat(pi[4], pi[5], pi[7]), ca.horzcat(pi[5], pi[6], pi[8]), ca.horzcat(pi[7], pi[8], pi[9]))
    return ca.vertcat(ca.horzcat(m * ca.SX.eye(3), -skew(h)), ca.horzcat(skew(h), I_o))


def symmetric_from_entries(values, entries) -> ca.SX:
    """The symmetric 6 x 6 matrix with ``values`` at the upper-triangle
    ``entries`` (and their mirrors), zero elsewhere."""
    A = ca.SX.zeros(6, 6)
    for k, (r, c) in enumerate(entries):
        A[r, c] = values[k]
        if r != c:
            A[c, r] = values[k]
    return A


def axis_rotation(axis: int, angle) -> ca.SX:
    """Rotation by ``angle`` [rad] about the x, y or z axis (0, 1, 2)."""
    c, s = ca.cos(angle), ca.sin(angle)
    rows = {
        0: [[1, 0, 0], [0, c, -s], [0, s, c]],
        1: [[c, 0, s], [0, 1, 0], [-s, 0, c]],
        2: [[c, -s, 0], [s, c, 0], [0, 0, 1]],
    }[axis]
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


def quaternion_rotation(p) -> ca.SX:
    """Rotation (base -> inertial) of a scalar-first quaternion, normalised
    first as :meth:`usm_dyn.plant.state.StateLayout.to_pinocchio` does."""
    w, x, y, z = ca.vertsplit(p / ca.norm_2(p))
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quaternion_rate(p, omega_body, gamma) -> ca.SX:
    """Thesis (2.17) with the norm feedback (2.19), as :func:`usm_dyn.plant.state.quaternion_rate`."""
    eta, eps = p[0], p[1:]
    return 0.5 * ca.vertcat(-ca.dot(eps, omega_body), eta * omega_body + ca.cross(eps, omega_body)) + (
        0.5 * gamma * (1 - ca.dot(p, p)) * p
    )


def solve_spd(A, b) -> ca.SX:
    """``A^-1 b`` for a small symmetric positive definite ``A`` by an
    unpivoted LDL^T factorisation (no square roots, no pivoting branches)."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        d[j] = A[j, j] - sum((L[j][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0))) / d[j]
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))
    z = [y[i] / d[i] for i in range(n)]
    out = [None] * n
    for i in reversed(range(n)):
        out[i] = z[i] - sum((L[k][i] * out[k] for k in range(i + 1, n)), ca.SX(0))
    return ca.vertcat(*out)


# ---------------------------------------------------------------- the model
@dataclass(frozen=True)
class _Link:
    """Constant data of one link, from the Pinocchio model."""

    parent: int  # link index, -1 for the base
    R0: np.ndarray  # joint placement in the parent link's frame
    p0: np.ndarray
    axis: int | None  # 0, 1, 2 for RX, RY, RZ; None for the free-flyer base
    iq: int  # index of the joint angle in x (revolute only)
    iv: int  # first index of the link's velocities in zeta
    inertia: np.ndarray  # rigid spatial inertia (6, 6) in the link frame
    added: np.ndarray | None  # added-mass matrix (6, 6), or None
    hydro: int | None  # index among the hydrodynamic links
    weight: tuple[float, np.ndarray]  # (mass [kg], centre of gravity [m])
    buoyancy: tuple[float, np.ndarray]  # (rho V [kg], centre of buoyancy [m])


@dataclass
class Kinematics:
    """Link rotations (link -> inertial), motion transforms and twists at one state."""

    R: list
    pos: list
    X: list
    nu: list
    zeta: ca.SX


class SymbolicUsm:
    """Casadi expressions of a :class:`~usm_dyn.UsmModel`'s dynamics.

    Symbols (spec §1): ``x`` the public state (13 + 2n), ``zeta_r`` and
    ``zeta_r_dot`` a generalized velocity and its rate (6 + n), ``theta`` the
    drag coefficients (4), ``current`` the water velocity in the inertial
    frame (3) [m/s], ``u_T`` (m) [N], ``u_J`` (n) [N m], ``h_ee`` (6) the
    end-effector wrench on the environment in the inertial frame [N, N m].
    ``theta`` and ``current`` stay inputs, so one compiled library serves
    every drag hypothesis; the other parameters are constants.

    Args:
        usm: The model. Its joints must be a free-flyer base and revolute
            joints about the x, y or z axis of their frame.
    """

    def __init__(self, usm: UsmModel):
        self.usm = usm
        model = usm.pin_model
        self.nx, self.nv = usm.layout.size, usm.nv
        self.nq = usm.layout.nq
        joint_ids = [int(j) for j in usm.link_joint_ids]
        link_of_joint = {j: i for i, j in enumerate(joint_ids)}
        hydro_index = {int(i): k for k, i in enumerate(usm.hydro_links)}
        added = usm.added_mass.matrices
        links = []
        for i, jid in enumerate(joint_ids):
            kind = model.joints[jid].shortname()
            placement = model.jointPlacements[jid]
            if i == 0:
                if kind != "JointModelFreeFlyer" or not placement.isIdentity(1e-12):
                    raise ModelError(f"link_0 must hang from a free-flyer at the origin, got {kind}")
                axis = None
            elif kind in _AXES:
                axis = _AXES[kind]
            else:
                raise ModelError(f"joint of link_{i}: the symbolic model supports RX/RY/RZ joints, got {kind}")
            parent_joint = model.parents[jid]
            if i > 0 and parent_joint not in link_of_joint:
                raise ModelError(f"link_{i}: parent joint {parent_joint} is not a link of the chain")
            buoy = usm.buoyancy_model.inertias[jid]
            links.append(
                _Link(
                    parent=-1 if i == 0 else link_of_joint[parent_joint],
                    R0=placement.rotation.copy(),
                    p0=placement.translation.copy(),
                    axis=axis,
                    iq=model.idx_qs[jid] if i > 0 else -1,  # Pinocchio q has the 7 base entries first, as x
                    iv=model.idx_vs[jid],
                    inertia=model.inertias[jid].matrix(),
                    added=added[hydro_index[i]] if i in hydro_index else None,
                    hydro=hydro_index.get(i),
                    weight=(model.inertias[jid].mass, model.inertias[jid].lever.copy()),
                    buoyancy=(buoy.mass, buoy.lever.copy()),
                )
            )
        self.links = links
        self.gravity = np.array(usm.pin_model.gravity.linear)
        ee = model.frames[usm.ee_frame_id]
        self.ee_link = link_of_joint[int(ee.parentJoint)]
        self.ee_R, self.ee_p = ee.placement.rotation.copy(), ee.placement.translation.copy()
        self.thrusters = [(int(i), w) for i, w in zip(usm.thruster_links, usm.thruster_wrenches)]
        self.drag_terms = usm.drag_model.terms
        #: The parameter vector's layout (:mod:`usm_dyn.plant.dynamic_parameters`).
        self.parameters = parameter_layout(usm)

    # ------------------------------------------------------------ symbols
    def symbols(self) -> dict[str, ca.SX]:
        """Fresh input symbols, by name."""
        u = self.usm
        sizes = {
            "x": self.nx,
            "zeta_r": self.nv,
            "zeta_r_dot": self.nv,
            "theta": 4,
            "current": 3,
            "u_T": u.n_thrusters,
            "u_J": u.n_joints,
            "h_ee": 6,
        }
        return {name: ca.SX.sym(name, n) for name, n in sizes.items()}

    def _S(self, link: _Link) -> np.ndarray:
        S = np.zeros((6, 1))
        S[3 + link.axis, 0] = 1.0
        return S

    # ------------------------------------------------------------- passes
    def kinematics(self, x) -> Kinematics:
        """Rotations, transforms and twists of every link (Pinocchio's
        forward kinematics, ``data.oMi[i].rotation``, ``data.v[i]``)."""
        zeta = x[self.nq :]
        R, pos, X, nu = [], [], [], []
        for link in self.links:
            if link.parent < 0:
                R.append(quaternion_rotation(x[3:7]))
                pos.append(x[:3])
                X.append(None)
                nu.append(zeta[:6])
                continue
            R_rel = ca.DM(link.R0) @ axis_rotation(link.axis, x[link.iq])
            Xi = motion_transform(R_rel, ca.DM(link.p0))
            pos.append(pos[link.parent] + R[link.parent] @ ca.DM(link.p0))
            R.append(R[link.parent] @ R_rel)
            X.append(Xi)
            nu.append(Xi @ nu[link.parent] + self._S(link) * zeta[link.iv])
        return Kinematics(R, pos, X, nu, zeta)

    def ee_pose_jacobian(self, kin: Kinematics):
        """End-effector position [m], rotation (ee -> inertial) and ``J_w`` of
        thesis (2.26), (6, nv): Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian."""
        J = []
        for i, link in enumerate(self.links):
            if link.parent < 0:
                J.append(ca.horzcat(ca.SX.eye(6), ca.SX.zeros(6, self.nv - 6)))
                continue
            S = np.zeros((6, self.nv))
            S[3 + link.axis, link.iv] = 1.0
            J.append(kin.X[i] @ J[link.parent] + ca.DM(S))
        i = self.ee_link
        R_ee = kin.R[i] @ ca.DM(self.ee_R)
        J_ee = motion_transform(ca.DM(self.ee_R), ca.DM(self.ee_p)) @ J[i]
        J_w = ca.vertcat(R_ee @ J_ee[:3, :], R_ee @ J_ee[3:, :])
        return kin.pos[i] + kin.R[i] @ ca.DM(self.ee_p), R_ee, J_w

    def link_motion(self, kin: Kinematics, w):
        """Link twists ``J_i w`` of a generalized velocity ``w`` (nv,), and
        ``J_dot_i w`` with ``J_dot_i`` the time derivative of the LOCAL body
        Jacobian along ``zeta`` (Pinocchio's ``getJointJacobianTimeVariation``).
        ``J_i = [X_i J_parent, S_i]`` and ``X_i_dot = -(S_i qdot_i) x X_i`` give
        ``J_dot_i w = X_i J_dot_parent w - (S_i qdot_i) x (X_i J_parent w)``."""
        zeta = kin.zeta
        W, A = [], []
        for i, link in enumerate(self.links):
            if link.parent < 0:
                W.append(w[:6])
                A.append(ca.SX.zeros(6))  # the base's body Jacobian is the identity
                continue
            XW = kin.X[i] @ W[link.parent]
            W.append(XW + self._S(link) * w[link.iv])
            A.append(kin.X[i] @ A[link.parent] - motion_cross(self._S(link) * zeta[link.iv], XW))
        return W, A

    def generalized_force(self, kin: Kinematics, wrenches: dict, k: int | None = None):
        """``sum_i J_i^T f_i`` of link wrenches ``{link: (6, k)}``, (nv, k):
        the backward pass of RNEA (thesis 2.32, 2.41). ``k`` is needed only
        when there is no wrench (a model without hydrodynamics has no drag)."""
        if not wrenches:
            return ca.SX.zeros(self.nv, 1 if k is None else k)
        k = next(iter(wrenches.values())).shape[1]
        acc = [wrenches.get(i, ca.SX.zeros(6, k)) for i in range(len(self.links))]
        rows = [None] * len(self.links)
        for i in reversed(range(len(self.links))):
            link = self.links[i]
            if link.parent < 0:
                rows[i] = acc[i]
                continue
            rows[i] = acc[i][3 + link.axis, :]
            acc[link.parent] = acc[link.parent] + kin.X[i].T @ acc[i]
        order = sorted(range(len(self.links)), key=lambda i: self.links[i].iv)
        return ca.vertcat(*[rows[i] for i in order])

    # ------------------------------------------------------------- wrenches
    def _restoring_wrench(self, kin: Kinematics, i: int, p=None):
        """Weight plus buoyancy on link i as an applied wrench in its frame
        (spec §2): ``[w g_b; mr x g_b]`` with ``g_b`` gravity in the link frame and
        ``p = [w, mr] = [m - rho V, m r_g - rho V r_b]`` (default the link's own)."""
        link = self.links[i]
        g_link = kin.R[i].T @ ca.DM(self.gravity)
        if p is None:
            (m, r_g), (m_b, r_b) = link.weight, link.buoyancy
            p = ca.DM(np.r_[m - m_b, m * r_g - m_b * r_b])
        return ca.vertcat(p[0] * g_link, ca.cross(p[1:4], g_link))

    def _water_twist(self, kin: Kinematics, i: int, current):
        """Twist of the water in link i's frame, ``[R_i^T v_c; 0]``."""
        return ca.vertcat(kin.R[i].T @ current, ca.SX.zeros(3))

    def _drag_regressor_link(self, i: int, nu_mag, nu_r) -> ca.SX:
        """Regressor (6, 4) of link i (thesis 4.18-4.21), from the drag terms' own formulas."""
        k = self.links[i].hydro
        cols = [None] * 4
        mag, rel = ca.vertsplit(nu_mag), ca.vertsplit(nu_r)
        for term in self.drag_terms:
            comps = term.components(CASADI, term.link_constants(k, ca.DM), mag, rel)
            cols[term.theta_index] = ca.vertcat(*[ca.SX(0) if c is None else c for c in comps])
        return ca.horzcat(*cols)

    def _drag_regressors(self, kin, W, current) -> dict:
        out = {}
        for i, link in enumerate(self.links):
            if link.hydro is not None:
                water = self._water_twist(kin, i, current)
                out[i] = self._drag_regressor_link(i, kin.nu[i] - water, W[i] - water)
        return out

    # ------------------------------------------------------- expressions
    def drag_regressor(self, x, zeta_r, current) -> ca.SX:
        """``phi(q, zeta, zeta_r)``, (nv, 4), thesis (4.18)-(4.21)."""
        kin = self.kinematics(x)
        W, _ = self.link_motion(kin, zeta_r)
        return self.generalized_force(kin, self._drag_regressors(kin, W, current), k=4)

    def inverse_dynamics(self, x, zeta_r, zeta_r_dot, pi=None) -> ca.SX:
        """``M zeta_r_dot + C(q, zeta) zeta_r + g`` without drag, (nv,).

        ``C`` is Pinocchio's ``computeCoriolisMatrix`` for the rigid part,
        ``sum J_i^T (Y J_dot_i + B_i(nu_i) J_i)`` with
        ``B(v) = 1/2 (v x* Y + Y v x + (Y v) xbar*)``, plus the added mass's
        ``J_i^T (M_A J_dot_i + C_A(nu_i) J_i)`` (spec §3), as
        :meth:`UsmModel.coriolis_matrix`. ``(f xbar*) v = v x* f``.

        Args:
            pi: The parameter vector (:mod:`usm_dyn.plant.dynamic_parameters`),
                e.g. a symbol; default the model's own values, as constants.
        """
        kin = self.kinematics(x)
        W, A = self.link_motion(kin, zeta_r)
        acc_extra, _ = self.link_motion(kin, zeta_r_dot)
        blocks = self.parameters.blocks
        wrenches = {}
        for i, link in enumerate(self.links):
            a = acc_extra[i] + A[i]  # J_i zeta_r_dot + J_dot_i zeta_r
            b = blocks[i]
            Y = ca.DM(link.inertia) if pi is None else spatial_inertia(pi[b.rigid])
            nu, w = kin.nu[i], W[i]
            f = Y @ a + 0.5 * (force_cross(nu, Y @ w) + Y @ motion_cross(nu, w) + force_cross(w, Y @ nu))
            if link.added is not None:
                MA = (
                    ca.DM(link.added)
                    if pi is None
                    else symmetric_from_entries(pi[b.added], self.parameters.added_entries)
                )
                f += MA @ a + force_cross(w, MA @ nu)
            wrenches[i] = f - self._restoring_wrench(kin, i, None if pi is None else pi[b.restoring])
        return self.generalized_force(kin, wrenches)

    def dynamics_regressor(self, x, zeta_r, zeta_r_dot, current) -> ca.SX:
        """``Y`` (nv, P) with ``Y pi = M zeta_r_dot + C(q, zeta) zeta_r +
        D(q, zeta) zeta_r + g`` for every parameter vector ``pi``
        (:mod:`usm_dyn.plant.dynamic_parameters`): the Jacobian of that sum with
        respect to ``pi``, exact since it is linear in ``pi``. Drag with each
        link's own ``theta``; ``current`` (3) the water velocity [m/s]."""
        pi = ca.SX.sym("pi", self.parameters.size)
        kin = self.kinematics(x)
        W, _ = self.link_motion(kin, zeta_r)
        drag = {
            i: phi @ pi[self.parameters.blocks[i].drag] for i, phi in self._drag_regressors(kin, W, current).items()
        }
        tau = self.inverse_dynamics(x, zeta_r, zeta_r_dot, pi) + self.generalized_force(kin, drag, k=1)
        return ca.jacobian(tau, pi)

    def thrust_matrix(self, x) -> ca.SX:
        """``B(q)``, (nv, m), thesis (2.30)-(2.33)."""
        kin = self.kinematics(x)
        m = len(self.thrusters)
        wrenches = {}
        for t, (i, w) in enumerate(self.thrusters):
            col = np.zeros((6, m))
            col[:, t] = w
            wrenches[i] = wrenches.get(i, ca.SX.zeros(6, m)) + ca.DM(col)
        return self.generalized_force(kin, wrenches)

    def _ee_wrench(self, kin: Kinematics, h_ee):
        """``h_ee`` (inertial ``[f; mu]``) as a wrench on the end-effector's
        link in its frame, so that its generalized force is ``J_w^T h_ee`` (2.26)."""
        R = kin.R[self.ee_link]
        f, mu = R.T @ h_ee[:3], R.T @ h_ee[3:]
        return ca.vertcat(f, ca.cross(ca.DM(self.ee_p), f) + mu)

    def forward_dynamics(self, x, u_T, u_J, h_ee, theta, current, ee_inertia=None, ee_acceleration=False):
        """``zeta_dot`` of thesis (2.48) by the articulated-body algorithm
        (Featherstone 2008, table 7.1) with added mass in each link's
        inertia and every other term as an external wrench: O(n), no M^-1.

        Args:
            ee_inertia: A rotational inertia ``Lambda_o`` (3x3, inertial
                frame) [kg m^2] that the end-effector carries (a gripped
                valve, :mod:`usm_dyn.plant.contact`): its moment ``Lambda_o
                omega_ee_dot`` joins ``h_ee``. It enters the end-effector
                link's articulated inertia as ``R^T Lambda_o R`` on the
                angular block, which is ``J_w^T blockdiag(0, Lambda_o) J_w``
                in the mass matrix, as :meth:`UsmModel.forward_dynamics
                <usm_dyn.plant.model.UsmModel.forward_dynamics>` puts it.
            ee_acceleration: Also return ``omega_ee_dot``, the end-effector's
                angular acceleration in the inertial frame [rad/s^2].
        """
        kin = self.kinematics(x)
        zeta = x[self.nq :]
        n = len(self.links)
        applied = {i: self._restoring_wrench(kin, i) for i in range(n)}
        for t, (i, w) in enumerate(self.thrusters):
            applied[i] = applied[i] + ca.DM(w) * u_T[t]
        applied[self.ee_link] = applied[self.ee_link] - self._ee_wrench(kin, h_ee)
        drag = self._drag_regressors(kin, kin.nu, current)

        IA, pA, c = [], [], []
        for i, link in enumerate(self.links):
            Y = link.inertia + (0 if link.added is None else link.added)
            nu = kin.nu[i]
            p = force_cross(nu, ca.DM(Y) @ nu) - applied[i]
            if i in drag:
                p += drag[i] @ theta
            IA.append(ca.SX(ca.DM(Y)))
            if ee_inertia is not None and i == self.ee_link:
                IA[i][3:, 3:] = IA[i][3:, 3:] + kin.R[i].T @ ee_inertia @ kin.R[i]
            pA.append(p)
            c.append(None if link.parent < 0 else motion_cross(nu, self._S(link) * zeta[link.iv]))
        U, D, u = [None] * n, [None] * n, [None] * n
        for i in reversed(range(1, n)):
            link = self.links[i]
            j = 3 + link.axis
            U[i] = IA[i][:, j]
            D[i] = U[i][j]
            u[i] = u_J[link.iv - 6] - pA[i][j]
            Ia = IA[i] - U[i] @ U[i].T / D[i]
            pa = pA[i] + Ia @ c[i] + U[i] * (u[i] / D[i])
            X = kin.X[i]
            IA[link.parent] = IA[link.parent] + X.T @ Ia @ X
            pA[link.parent] = pA[link.parent] + X.T @ pa
        a = [None] * n
        a[0] = solve_spd(IA[0], -pA[0])
        zeta_dot = [None] * self.nv
        zeta_dot[:6] = ca.vertsplit(a[0])
        for i in range(1, n):
            link = self.links[i]
            ai = kin.X[i] @ a[link.parent] + c[i]
            qdd = (u[i] - ca.dot(U[i], ai)) / D[i]
            a[i] = ai + self._S(link) * qdd
            zeta_dot[link.iv] = qdd
        if ee_acceleration:
            # The angular part of a body's spatial acceleration in its own frame is its omega_dot.
            return ca.vertcat(*zeta_dot), kin.R[self.ee_link] @ a[self.ee_link][3:]
        return ca.vertcat(*zeta_dot)

    @functools.cache
    def ee_jacobian_world_derivative_function(self) -> ca.Function:
        """``(q, zeta) -> d/dt J_w``: ``jtimes`` of :meth:`ee_pose_jacobian`'s ``J_w``
        along the configuration rate of ``zeta`` (2.3, 2.17; no norm feedback)."""
        q, zeta = ca.SX.sym("q", self.nq), ca.SX.sym("zeta", self.nv)
        _, _, J_w = self.ee_pose_jacobian(self.kinematics(ca.vertcat(q, zeta)))
        rate = self.configuration_rate(ca.vertcat(q, zeta), 0.0)
        return ca.Function("ee_jacobian_world_derivative", [q, zeta], [ca.jtimes(J_w, q, rate)])

    def configuration_rate(self, x, gamma) -> ca.SX:
        """``[R nu1, p_dot, q_dot]``, thesis (2.3), (2.19), as
        :meth:`UsmModel.configuration_rate_unchecked`."""
        zeta = x[self.nq :]
        R = quaternion_rotation(x[3:7])
        return ca.vertcat(R @ zeta[:3], quaternion_rate(x[3:7], zeta[3:6], gamma), zeta[6:])


class SymbolicModel:
    """The model terms a control law may use (see :mod:`usm_dyn.controllers.base`),
    as casadi expressions, for drag coefficients ``theta`` (4) and a current (3)
    [m/s] that are symbols: the controller's model, or the plant's.

    ``pi``: the parameter vector (:mod:`usm_dyn.plant.dynamic_parameters`) of
    the masses, inertias, added masses and restoring terms, e.g. a symbol, so
    that a controller's model that differs from the plant (spec §10) is an
    input of the generated function, not a constant of it; default the
    symbolic model's own values, as constants."""

    def __init__(self, sym: SymbolicUsm, theta, current, pi=None):
        self.sym, self.theta, self.current, self.pi = sym, theta, current, pi

    def inverse_dynamics(self, x, zeta_r, zeta_r_dot):
        return self.sym.inverse_dynamics(x, zeta_r, zeta_r_dot, self.pi)

    def drag_regressor(self, x, zeta_r):
        return self.sym.drag_regressor(x, zeta_r, self.current)

    def dynamics_regressor(self, x, zeta_r, zeta_r_dot):
        return self.sym.dynamics_regressor(x, zeta_r, zeta_r_dot, self.current), self.sym.parameters.names

    def damping(self, x, zeta_r):
        return self.drag_regressor(x, zeta_r) @ self.theta

    def ee_pose(self, x):
        pos, R_ee, _ = self.sym.ee_pose_jacobian(self.sym.kinematics(x))
        return ca.vertcat(pos, euler_xyz(R_ee, CASADI))

    def ee_jacobian_world(self, x):
        return self.sym.ee_pose_jacobian(self.sym.kinematics(x))[2]

    def ee_jacobian_world_derivative(self, x):
        """``d/dt J_w`` along the ``zeta`` of ``x`` (Pinocchio's LOCAL_WORLD_ALIGNED
        frame Jacobian time variation): the directional derivative of ``J_w(q)``
        along the configuration rate, on the unit quaternion."""
        return self.sym.ee_jacobian_world_derivative_function()(x[: self.sym.nq], x[self.sym.nq :])
