"""The USM model: equations of motion on Pinocchio with per-link hydrodynamics.

``M(q) zeta_dot + C(q,zeta) zeta + D(q,zeta) zeta + g(q,R)
= B(q) u_T + [0_6; u_J] - J_w(q,R)^T h_ee``  (thesis 2.27, 2.48; spec §1).

Pinocchio supplies every rigid-body quantity (CRBA, nonLinearEffects,
generalized gravity, the Coriolis matrix, LOCAL joint Jacobians and their time
variation). Added mass, drag and buoyancy are per-link wrenches in the link
frame, mapped to generalized forces with ``J_i^T`` (spec §2-3). No rigid-body
algorithm is written here.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import io
import threading
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import yourdfpy

from usm_dyn.errors import ModelError, NonFiniteError, ParameterError, StateError, UsmError, at_time, require_finite
from usm_dyn.plant.dynamic_parameters import BaseParameters, ParameterLayout, base_parameters, parameter_layout
from usm_dyn.plant.hydrodynamics import AddedMass, LinkDrag
from usm_dyn.plant.parameters import (
    ChainSpec,
    InertialOverride,
    LinkKind,
    UsmParameters,
    load_parameters,
    param_vector,
    positive_number,
)
from usm_dyn.plant.state import StateLayout, as_real_array, as_vector, euler_xyz, quaternion_rate
from usm_dyn.plant.urdf import EE_FRAME, link_name, urdf_xml

#: Default gain gamma of the quaternion norm feedback, thesis (2.19) [1/s].
QUATERNION_GAIN = 1.0


def check_quaternion_gain(gamma) -> float:
    """``gamma`` of (2.19) as a float >= 0 [1/s], or a ParameterError."""
    return positive_number("quaternion gain gamma [1/s]", gamma, allow_zero=True)


#: The public methods that take a batch: ``x`` of shape (N, nx), and any other
#: vector argument either shared (its own shape) or per state (N, size). They
#: return their outputs with a leading N. The numpy backend loops over the
#: states; the compiled backend evaluates the batch in one call in C.
BATCHED_METHODS = (
    "mass_matrix",
    "coriolis",
    "coriolis_matrix",
    "damping",
    "drag_regressor",
    "restoring",
    "thrust_matrix",
    "inverse_dynamics",
    "forward_dynamics",
    "state_derivative",
    "forward_dynamics_derivatives",
    "state_derivative_jacobian",
    "kinetic_energy",
    "potential_energy",
)


def _batchable(method):
    """``method`` taking either one state or a batch of them (see :data:`BATCHED_METHODS`)."""
    name = method.__name__
    arg_names = tuple(inspect.signature(method).parameters)[2:]  # after self, x: read once, not per call

    @functools.wraps(method)
    def wrapper(self, x, *args, **kwargs):
        if type(x) is np.ndarray and x.ndim == 2:
            # One validation of a batch's shape for every backend: a (size, 1) column
            # is not 29 states of one entry, and an empty batch has no row to name.
            if x.shape[1] != self.layout.size or x.shape[0] == 0:
                raise StateError(
                    f"x: expected a state of length {self.layout.size} or a batch of them (N, {self.layout.size}) "
                    f"with N >= 1, got shape {x.shape}"
                )
            _check_batch_rows(arg_names, x.shape[0], args, kwargs)
            return self._batch(name, x, args, kwargs)
        return method(self, x, *args, **kwargs)

    wrapper._batchable = True
    return wrapper


def _check_batch_rows(names: tuple[str, ...], n: int, args: tuple, kwargs: dict) -> None:
    """Refuse a per-state argument of a batch of ``n`` states whose rows are not ``n``,
    naming it (``names``: the method's arguments after ``x``), not the first state,
    which is not the culprit."""
    for arg_name, value in [*zip(names, args), *kwargs.items()]:
        if arg_name in ("ee_inertia", "gamma"):  # matrices, not rows
            continue
        if type(value) is np.ndarray and value.ndim == 2 and value.shape[0] != n:
            raise StateError(
                f"{arg_name}: a batch of {n} states takes one row per state ({n}, ...) or one vector for all, "
                f"got shape {value.shape}"
            )


class DynamicsDerivatives(NamedTuple):
    """Jacobians of ``zeta_dot`` (:meth:`UsmModel.forward_dynamics_derivatives`)."""

    d_q: np.ndarray  #: (nv, nv): with respect to the configuration, tangent space
    d_v: np.ndarray  #: (nv, nv): with respect to zeta
    d_u_T: np.ndarray  #: (nv, m): with respect to the thrusts [1/kg...]
    d_u_J: np.ndarray  #: (nv, n): with respect to the joint torques


class StateJacobian(NamedTuple):
    """Jacobians of ``x_dot`` (:meth:`UsmModel.state_derivative_jacobian`)."""

    d_x: np.ndarray  #: (nx, nx): with respect to x, in its own coordinates
    d_u: np.ndarray  #: (nx, m + n): with respect to u = [u_T, u_J]


class TrackedOutput(NamedTuple):
    """What a predictive controller tracks, and its Jacobian (:meth:`UsmModel.ee_tracking_output`)."""

    y: np.ndarray  #: (12 + nv,): eta_ee [m, rad], eta_ee_dot [m/s, rad/s], zeta
    d_x: np.ndarray  #: (12 + nv, nx): with respect to x, in its own coordinates


@dataclass(frozen=True)
class _Terms:
    """Pinocchio results at one state, copied out of ``pin.Data``."""

    q_pin: np.ndarray
    v: np.ndarray
    M_rb: np.ndarray  # rigid-body mass matrix, CRBA
    nle: np.ndarray  # rigid C zeta + weight, nonLinearEffects
    g_weight: np.ndarray  # generalized gravity (weight only)
    g_buoy: np.ndarray  # generalized buoyancy, from the buoyancy model
    J: np.ndarray  # (L, 6, nv) LOCAL body Jacobians of every link
    nu: np.ndarray  # (L, 6) link twists in their own frames, J zeta
    a_bias: np.ndarray  # (K, 6) accelerations of the hydrodynamic links at zeta_dot = 0 (J_dot zeta)
    R_hydro: np.ndarray | None  # (K, 3, 3) link -> inertial rotations, only when there is a current


class UsmModel:
    """An underwater swimming manipulator: a free-floating chain of cylinders.

    Create one with :func:`load` (a named variant) or :meth:`from_chain` (any
    chain of link kinds). Every method takes the public state
    ``x = [eta1, p, q, zeta]`` (spec §1; see :mod:`usm_dyn.plant.state`) and returns
    float64 arrays. Generalized forces are in the ``zeta`` coordinates:
    [N] for base forces, [N m] for base moments and joint torques.

    Args (besides the attributes' own):
        hydrodynamics: False switches added mass, drag and buoyancy off: the
            rigid robot in vacuum under its weight, for checks against rigid-body
            engines (Pinocchio's ABA and its derivatives). Default True.

    Attributes:
        variant: Variant name, or ``"custom"``.
        chain: Link kinds and joint axes.
        n_joints: Number of joints n.
        n_links: Number of links n + 1.
        nv: Number of generalized velocities 6 + n.
        n_thrusters: Number of thrusters m.
        layout: Index layout of the state.
        params: Parameter set in use.
        pin_model: The Pinocchio model (free-flyer root) built from the URDF.
    """

    #: Which implementation evaluates the hydrodynamic terms (``"numpy"`` or ``"compiled"``).
    backend = "numpy"

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        _make_batchable(cls)

    def __init__(
        self,
        urdf_text: str,
        chain: ChainSpec,
        params: UsmParameters,
        *,
        theta=None,
        current=None,
        variant: str = "custom",
        urdf_source: str = "<generated>",
        hydrodynamics: bool = True,
        inertial: InertialOverride | None = None,
    ):
        if not isinstance(hydrodynamics, bool):
            raise ParameterError(f"hydrodynamics: expected True or False, got {hydrodynamics!r}")
        self.hydrodynamics = hydrodynamics
        self.variant = variant
        self.chain = chain
        self.params = params
        self.urdf_text = urdf_text
        self.urdf_source = urdf_source
        self.kinds: list[LinkKind] = params.kinds_of(chain)
        hydro = params.hydro if theta is None else params.hydro.with_theta(theta)
        self.hydro = hydro
        self._theta = hydro.theta
        self._current = np.zeros(3) if current is None else np.array(param_vector("current", current, 3))
        self.n_joints = chain.n_joints
        self.n_links = len(self.kinds)
        self.layout = StateLayout(self.n_joints)
        self.nv = self.layout.nv

        self.pin_model = self._build_pinocchio(urdf_text, urdf_source)
        self.pin_model.gravity = pin.Motion(np.array(params.environment.gravity), np.zeros(3))
        # Pinocchio's Data, the one-state memo of the terms and the end-effector's bias
        # acceleration are scratch: one set per thread, so that one model serves
        # several runs at once (two threads integrating one closed loop).
        self._scratch = threading.local()
        self._check_against_urdf(urdf_text, urdf_source)
        self._joint_ids = np.array([self._link_joint_id(i) for i in range(self.n_links)])
        if inertial is not None and not isinstance(inertial, InertialOverride):
            raise ParameterError(f"inertial: expected an InertialOverride, got {type(inertial).__name__}")
        if inertial is not None and inertial.dynamic_parameters.shape[0] != self.n_links:
            raise ParameterError(
                f"inertial: {inertial.dynamic_parameters.shape[0]} links given, the chain has {self.n_links}"
            )
        self.inertial = inertial
        if inertial is not None:
            for jid, dp in zip(self._joint_ids, inertial.dynamic_parameters):
                self.pin_model.inertias[int(jid)] = pin.Inertia.FromDynamicParameters(dp)
        self._ee_frame = self.pin_model.getFrameId(EE_FRAME, pin.FrameType.BODY)

        rho = params.environment.rho
        # Without hydrodynamics no link has added mass or drag, and buoyancy is off: the rigid robot in vacuum.
        hyd = np.array([k.hydrodynamic and hydrodynamics for k in self.kinds], dtype=bool)
        self._hydro_links = np.flatnonzero(hyd)
        lengths = np.array([k.length for k in self.kinds])
        radii = np.array([k.radius for k in self.kinds])
        self._drag = LinkDrag(lengths[hyd], radii[hyd], rho, hydro)
        self._added = AddedMass(lengths[hyd], radii[hyd], rho, hydro.C_a, hydro.alpha_A)
        if inertial is not None:
            self._added.matrices = self._added.matrices * inertial.added_mass_scale[hyd][:, None, None]

        self._buoyancy_model = self._build_buoyancy_model(rho)

        thr = [(i, t) for i, k in enumerate(self.kinds) for t in k.thrusters]
        self.n_thrusters = len(thr)
        self._thruster_links = np.array([i for i, _ in thr], dtype=int)
        self._thruster_wrench = np.array([t.wrench for _, t in thr]).reshape(-1, 6)

    # ------------------------------------------------------------------ build
    @classmethod
    def from_chain(
        cls, chain: ChainSpec | tuple[str, str], *, theta=None, current=None, params=None, **backend_options
    ) -> "UsmModel":
        """Deprecated: use :func:`usm_dyn.from_chain`, the one door to a model of
        any chain. This one builds the class alone, without the code generator
        that the derivatives, the regressor and the rollouts need."""
        import warnings

        warnings.warn(
            "UsmModel.from_chain is deprecated and gives a model without generated functions; use "
            "usm_dyn.from_chain(chain, backend=...)",
            DeprecationWarning,
            stacklevel=2,
        )
        if not isinstance(chain, ChainSpec):
            if not (isinstance(chain, (tuple, list)) and len(chain) == 2):
                raise ParameterError(f"chain: expected a ChainSpec or (links, joint_axes) strings, got {chain!r}")
            chain = ChainSpec(*chain)
        params = params or load_parameters()
        return cls(urdf_xml(chain, params), chain, params, theta=theta, current=current, **backend_options)

    def replace(self, *, theta=None, current=None) -> "UsmModel":
        """A copy with other drag coefficients or current (``None`` keeps them),
        on the same backend."""
        return self._copy(theta=theta, current=current, inertial=self.inertial)

    def with_inertial(self, inertial: InertialOverride | None) -> "UsmModel":
        """A copy whose links' rigid bodies and added mass are ``inertial``'s
        (None: the URDF's and the parameter file's), on the same backend;
        buoyancy, drag and thrusters stay (spec §10, :mod:`usm_dyn.plant.model_error`)."""
        return self._copy(theta=None, current=None, inertial=inertial)

    def _copy(self, *, theta, current, inertial) -> "UsmModel":
        return type(self)(
            self.urdf_text,
            self.chain,
            self.params,
            theta=self._theta if theta is None else theta,
            current=self._current if current is None else current,
            variant=self.variant,
            urdf_source=self.urdf_source,
            hydrodynamics=self.hydrodynamics,
            inertial=inertial,
            **self._backend_options(),
        )

    def _backend_options(self) -> dict:
        """Constructor arguments of the backend, for :meth:`replace`."""
        return {}

    @staticmethod
    def _build_pinocchio(urdf_text: str, source: str) -> pin.Model:
        try:
            return pin.buildModelFromXML(urdf_text, pin.JointModelFreeFlyer())
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"Pinocchio cannot load URDF {source}: {exc}") from exc

    def _check_against_urdf(self, urdf_text: str, source: str) -> None:
        """The URDF must hold the links the parameters name, with their mass
        and length, joints in chain order, and the end-effector frame."""
        try:
            robot = yourdfpy.URDF.load(io.BytesIO(urdf_text.encode()), load_meshes=False, build_scene_graph=False)
        except Exception as exc:  # yourdfpy raises assorted types on bad XML
            raise ModelError(f"yourdfpy cannot parse URDF {source}: {exc}") from exc
        names = [link_name(i) for i in range(self.n_links)] + [EE_FRAME]
        missing = [n for n in names if n not in robot.link_map]
        if missing:
            raise ModelError(
                f"URDF {source} lacks links {missing} that the parameters name "
                f"(chain {self.chain.links!r} needs link_0..link_{self.n_links - 1} and {EE_FRAME!r})"
            )
        if self.pin_model.nv != self.nv:
            raise ModelError(
                f"URDF {source} has {self.pin_model.nv - 6} joints, chain {self.chain.links!r} needs {self.n_joints}"
            )
        for i, kind in enumerate(self.kinds):
            link = robot.link_map[link_name(i)]
            mass = link.inertial.mass if link.inertial is not None else 0.0
            cyl = link.visuals[0].geometry.cylinder if link.visuals and link.visuals[0].geometry.cylinder else None
            if not np.isclose(mass, kind.mass, rtol=1e-9) or cyl is None or not np.isclose(cyl.length, kind.length):
                raise ModelError(
                    f"URDF {source}: {link_name(i)} should be a kind-{kind.name} link "
                    f"(mass {kind.mass} kg, cylinder length {kind.length} m), "
                    f"got mass {mass} kg, cylinder {None if cyl is None else cyl.length}"
                )

    def _build_buoyancy_model(self, rho: float) -> pin.Model:
        """The same kinematic tree with a point mass rho V at each link's
        centre of buoyancy and gravity reversed: its generalized gravity is
        the buoyancy term of g (spec §2), and its potential energy buoyancy's.
        Every link is displaced by V = m / rho, S links included (spec §2)."""
        model = pin.Model(self.pin_model)
        for i, kind in enumerate(self.kinds):
            volume = kind.mass / rho if self.hydrodynamics else 0.0
            model.inertias[int(self._joint_ids[i])] = pin.Inertia(rho * volume, kind.cob, np.zeros((3, 3)))
        model.gravity = pin.Motion(-self.pin_model.gravity.linear, np.zeros(3))
        return model

    def _link_joint_id(self, i: int) -> int:
        model = self.pin_model
        fid = model.getFrameId(link_name(i), pin.FrameType.BODY)
        frame = model.frames[fid]
        if not frame.placement.isIdentity(1e-12):
            raise ModelError(f"{link_name(i)}: its frame must coincide with its joint frame (spec §1)")
        return frame.parentJoint

    # ------------------------------------------------------------ properties
    @property
    def theta(self) -> np.ndarray:
        """True drag coefficients ``[C_d1, C_d4, C_dC, C_dL]`` (thesis 4.17)."""
        return self._theta.copy()

    @property
    def current(self) -> np.ndarray:
        """Constant water velocity in the inertial frame [m/s]."""
        return self._current.copy()

    # ----------------------------------------------- structure (read-only)
    @property
    def link_joint_ids(self) -> np.ndarray:
        """Pinocchio joint id of every link, tail to head."""
        return self._joint_ids.copy()

    @property
    def hydro_links(self) -> np.ndarray:
        """Indices of the links that carry added mass and drag (spec §2)."""
        return self._hydro_links.copy()

    @property
    def drag_model(self) -> LinkDrag:
        """Drag terms of the hydrodynamic links (in :attr:`hydro_links` order)."""
        return self._drag

    @property
    def added_mass(self) -> AddedMass:
        """Added mass of the hydrodynamic links (in :attr:`hydro_links` order)."""
        return self._added

    @property
    def thruster_links(self) -> np.ndarray:
        """Link index of every thruster, in ``u_T`` order."""
        return self._thruster_links.copy()

    @property
    def thruster_wrenches(self) -> np.ndarray:
        """Wrench ``[beta_t; r_t x beta_t]`` per unit input of every thruster
        in its link's frame, (m, 6) (thesis 2.33)."""
        return self._thruster_wrench.copy()

    @property
    def buoyancy_model(self) -> pin.Model:
        """The buoyancy twin of :attr:`pin_model` (see ``_build_buoyancy_model``)."""
        return self._buoyancy_model

    @property
    def ee_frame_id(self) -> int:
        """Pinocchio frame id of the end-effector frame ``ee``."""
        return self._ee_frame

    # -------------------------------------------------------------- scratch
    def _thread_scratch(self):
        s = self._scratch
        if not hasattr(s, "data"):
            s.data, s.data_aux = self.pin_model.createData(), self.pin_model.createData()
            s.buoyancy_data = self._buoyancy_model.createData()
            s.memo, s.ee_bias = (None, None), (None, None)
        return s

    @property
    def _data(self):
        """This thread's Pinocchio Data of :attr:`pin_model` (the terms of :meth:`_terms`'s last state)."""
        return self._thread_scratch().data

    @property
    def _data_aux(self):
        """This thread's second Data, for the passes that must not disturb :attr:`_data`."""
        return self._thread_scratch().data_aux

    @property
    def _buoyancy_data(self):
        return self._thread_scratch().buoyancy_data

    @property
    def _memo(self) -> tuple:
        """``(state bytes, _Terms)`` of this thread's last :meth:`_terms` call."""
        return self._thread_scratch().memo

    @_memo.setter
    def _memo(self, value: tuple) -> None:
        self._thread_scratch().memo = value

    @property
    def _ee_bias(self) -> tuple:
        return self._thread_scratch().ee_bias

    @_ee_bias.setter
    def _ee_bias(self, value: tuple) -> None:
        self._thread_scratch().ee_bias = value

    # -------------------------------------------------------------- kernels
    def _terms(self, x: np.ndarray) -> _Terms:
        key = x.tobytes()
        memo = self._memo
        if key == memo[0]:
            return memo[1]
        model, data = self.pin_model, self._data
        q_pin, v = self.layout.to_pinocchio(x)
        # One pass gives M, nle, gravity, Jacobians, placements and the bias
        # accelerations data.a (forward kinematics at zeta_dot = 0).
        pin.computeAllTerms(model, data, q_pin, v)
        J = np.array([pin.getJointJacobian(model, data, int(j), pin.ReferenceFrame.LOCAL) for j in self._joint_ids])
        hydro_joints = self._joint_ids[self._hydro_links]
        R_hydro = np.array([data.oMi[int(j)].rotation for j in hydro_joints]) if np.any(self._current) else None
        terms = _Terms(
            q_pin=q_pin,
            v=v.copy(),
            M_rb=data.M.copy(),
            nle=data.nle.copy(),
            g_weight=data.g.copy(),
            g_buoy=pin.computeGeneralizedGravity(self._buoyancy_model, self._buoyancy_data, q_pin).copy(),
            J=J,
            nu=(J @ v).reshape(-1, 6),
            a_bias=np.array([data.a[int(j)].vector for j in hydro_joints]).reshape(-1, 6),
            R_hydro=R_hydro,
        )
        self._memo = (key, terms)
        return terms

    def _check(self, x) -> np.ndarray:
        # The state held in the cache was validated when it entered it.
        if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (self.layout.size,):
            if x.tobytes() == self._memo[0]:
                return x
        return self.layout.check(x)

    def _relative_velocities(self, T: _Terms, zeta_r: np.ndarray | None):
        """(nu_mag, nu_r) of the hydrodynamic links, relative to the water."""
        h = self._hydro_links
        nu = T.nu[h]
        if T.R_hydro is not None:
            nu_c = np.zeros_like(nu)
            nu_c[:, :3] = self._current @ T.R_hydro  # R_i^T v_c for every link
        else:
            nu_c = 0.0
        nu_mag = nu - nu_c
        nu_r = nu_mag if zeta_r is None else T.J[h] @ zeta_r - nu_c
        return nu_mag, nu_r

    def _added_mass_matrix(self, T: _Terms) -> np.ndarray:
        Jh = T.J[self._hydro_links]
        MA = _stacked(Jh).T @ _stacked(self._added.matrices @ Jh)
        return 0.5 * (MA + MA.T)  # exact symmetry; the products differ by rounding

    def _added_mass_bias(self, T: _Terms) -> np.ndarray:
        h = self._hydro_links
        return _map_wrenches(T.J[h], self._added.bias_wrench(T.nu[h], T.a_bias))

    def _damping(self, T: _Terms, zeta_r: np.ndarray | None) -> np.ndarray:
        nu_mag, nu_r = self._relative_velocities(T, zeta_r)
        return _map_wrenches(T.J[self._hydro_links], self._drag.wrench(self._theta, nu_mag, nu_r))

    def _thrust_matrix(self, T: _Terms) -> np.ndarray:
        # Column t is J_{link(t)}^T [beta_t; r_t x beta_t] (thesis 2.33).
        Jt = T.J[self._thruster_links]
        return (np.swapaxes(Jt, 1, 2) @ self._thruster_wrench[:, :, None])[:, :, 0].T

    def _ee_world_jacobian(self, T: _Terms) -> np.ndarray:
        # LOCAL_WORLD_ALIGNED = blockdiag(R_ee, R_ee) J_b: J_w of thesis (2.26).
        return pin.getFrameJacobian(self.pin_model, self._data, self._ee_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)

    # ------------------------------------------------------ public: terms
    def mass_matrix(self, x, ee_inertia=None) -> np.ndarray:
        """Inertia matrix M(q) with added mass, (nv, nv) [kg, kg m, kg m^2]
        (thesis 2.27; spec §3: ``M_RB + sum J_i^T M_A,i J_i``).

        Args:
            x: State.
            ee_inertia: Load carried by the end-effector (see
                :meth:`forward_dynamics`); adds ``J_w^T Lambda J_w``.
        """
        x = self._check(x)
        T = self._terms(x)
        return self._with_ee_load(T, T.M_rb + self._added_mass_matrix(T), self._valid_ee_inertia(ee_inertia))

    def _valid_ee_inertia(self, ee_inertia):
        return None if ee_inertia is None else self._inputs_or_zero(None, None, None, ee_inertia)[3]

    def _with_ee_load(self, T: _Terms, M: np.ndarray, ee_inertia) -> np.ndarray:
        if ee_inertia is None:
            return M
        J_w = self._ee_world_jacobian(T)
        return M + J_w.T @ ee_inertia @ J_w

    def coriolis(self, x) -> np.ndarray:
        """Coriolis and centripetal forces ``C(q, zeta) zeta`` with added mass,
        no gravity (spec §2-3), (nv,)."""
        T = self._terms(self._check(x))
        return T.nle - T.g_weight + self._added_mass_bias(T)

    def coriolis_matrix(self, x) -> np.ndarray:
        """``C(q, zeta)``, (nv, nv), with ``M_dot - 2C`` skew (thesis property 2.2).

        Rigid part from ``pin.computeCoriolisMatrix``; added mass per link as
        ``J_i^T (M_A J_dot_i + C_A(nu_i) J_i)`` with Fossen's skew C_A, so
        that ``M_dot_A - 2 C_A = sum (J_dot^T M_A J - J^T M_A J_dot) - 2 J^T C_A J``
        is skew.
        """
        x = self._check(x)
        T = self._terms(x)
        model, data = self.pin_model, self._data_aux
        C = pin.computeCoriolisMatrix(model, data, T.q_pin, T.v).copy()
        pin.computeJointJacobiansTimeVariation(model, data, T.q_pin, T.v)
        h = self._hydro_links
        dJ = np.array(
            [
                pin.getJointJacobianTimeVariation(model, data, int(j), pin.ReferenceFrame.LOCAL)
                for j in self._joint_ids[h]
            ]
        ).reshape(len(h), 6, self.nv)
        Jh = T.J[h]
        inner = self._added.matrices @ dJ + self._added.coriolis_matrices(T.nu[h]) @ Jh
        return C + _stacked(Jh).T @ _stacked(inner)

    def inverse_dynamics(self, x, zeta_r, zeta_r_dot) -> np.ndarray:
        """``M(q) zeta_r_dot + C(q, zeta) zeta_r + g(q, R)`` (nv,): the known-model
        part of the ID and AIDC laws, thesis (4.7), (4.10) [N, N m].

        Args:
            x: State (``zeta`` sets ``C``).
            zeta_r: Reference velocity (4.14).
            zeta_r_dot: Its time derivative.
        """
        x = self._check(x)
        zeta_r = as_vector(zeta_r, self.nv, "zeta_r")
        zeta_r_dot = as_vector(zeta_r_dot, self.nv, "zeta_r_dot")
        return self.mass_matrix(x) @ zeta_r_dot + self.coriolis_matrix(x) @ zeta_r + self.restoring(x)

    def damping(self, x, zeta_r=None) -> np.ndarray:
        """Hydrodynamic damping ``D(q, zeta) zeta_r``, (nv,) (thesis 2.40-2.41, spec §3).

        Args:
            x: State.
            zeta_r: Generalized velocity the damping matrix is applied to
                (default ``zeta``, giving the drag force). Magnitudes come
                from ``zeta`` (thesis 4.18). With a current, both are taken
                relative to the water, so ``damping(x) == damping(x, zeta)``.
        """
        x = self._check(x)
        zeta_r = None if zeta_r is None else as_vector(zeta_r, self.nv, "zeta_r")
        return self._damping(self._terms(x), zeta_r)

    def drag_regressor(self, x, zeta_r=None) -> np.ndarray:
        """AIDC drag regressor ``phi(q, zeta, zeta_r)``, (nv, 4), with
        ``phi @ theta == damping(x, zeta_r)`` (thesis 4.18-4.21)."""
        x = self._check(x)
        zeta_r = None if zeta_r is None else as_vector(zeta_r, self.nv, "zeta_r")
        T = self._terms(x)
        nu_mag, nu_r = self._relative_velocities(T, zeta_r)
        phi_links = self._drag.regressor(nu_mag, nu_r)  # (K, 6, 4)
        return _stacked(T.J[self._hydro_links]).T @ phi_links.reshape(-1, phi_links.shape[-1])

    def restoring(self, x) -> np.ndarray:
        """Gravity and buoyancy ``g(q, R)``, (nv,) (thesis 2.27; spec §2: weight
        at r_g, buoyancy at r_b of every link)."""
        T = self._terms(self._check(x))
        return T.g_weight + T.g_buoy

    def thrust_matrix(self, x) -> np.ndarray:
        """Thrust configuration matrix ``B(q)``, (nv, m) [N per unit u_T]
        (thesis 2.30-2.33); columns in the thruster order of spec §2."""
        return self._thrust_matrix(self._terms(self._check(x)))

    # ----------------------------------------------------- public: kinematics
    def link_jacobian(self, x, i: int) -> np.ndarray:
        """Body Jacobian ``J_b,i(q)`` of link i in its own frame (LOCAL), (6, nv) (thesis 2.24)."""
        T = self._terms(self._check(x))
        self._check_link_index(i)
        return T.J[i].copy()

    def _check_link_index(self, i) -> None:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.n_links:
            raise StateError(f"link index: expected an integer in 0..{self.n_links - 1}, got {i!r}")

    def link_pose(self, x, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and rotation (link -> inertial) of link i's frame."""
        self._terms(self._check(x))
        self._check_link_index(i)
        placement = self._data.oMi[int(self._joint_ids[i])]
        return placement.translation.copy(), placement.rotation.copy()

    def ee_placement(self, x) -> pin.SE3:
        """End-effector frame placement in the inertial frame."""
        self._terms(self._check(x))
        return pin.updateFramePlacement(self.pin_model, self._data, self._ee_frame).copy()

    def ee_pose(self, x) -> np.ndarray:
        """End-effector pose ``eta_ee = [x, y, z, phi, theta, psi]`` [m, rad],
        Euler angles XYZ as thesis (2.5)-(2.6)."""
        M = self.ee_placement(x)
        return np.concatenate([M.translation, euler_xyz(M.rotation)])

    def ee_jacobian(self, x) -> np.ndarray:
        """Body Jacobian ``J_b(q)`` of the end-effector frame (LOCAL), (6, nv) (thesis 2.23)."""
        self._terms(self._check(x))
        return pin.getFrameJacobian(self.pin_model, self._data, self._ee_frame, pin.ReferenceFrame.LOCAL)

    def ee_jacobian_world(self, x) -> np.ndarray:
        """``J_w(R_ee, q)`` of thesis (2.26): end-effector linear and angular
        velocity in the inertial frame, (6, nv)."""
        return self._ee_world_jacobian(self._terms(self._check(x)))

    def ee_velocity_world(self, x) -> np.ndarray:
        """``J_w zeta``: end-effector linear velocity and angular velocity, both
        in the inertial frame, (6,) [m/s, rad/s] (thesis 2.26)."""
        T = self._terms(self._check(x))
        return self._ee_world_jacobian(T) @ T.v

    def ee_bias_acceleration(self, x) -> np.ndarray:
        """``J_w_dot zeta``: the end-effector's classical acceleration (linear
        acceleration of its origin, angular acceleration; inertial frame) at
        ``zeta_dot = 0``, (6,) [m/s^2, rad/s^2], from Pinocchio's bias
        accelerations."""
        return self._ee_bias_acceleration(self._terms(self._check(x)))

    def _ee_bias_acceleration(self, T: _Terms) -> np.ndarray:
        # Kept per terms object: the forward dynamics with a load and the
        # closed loop's a_ee both need it at the same state.
        if self._ee_bias[0] is not T:
            # _terms ran computeAllTerms, whose data.a are the accelerations at zeta_dot = 0.
            model, data = self.pin_model, self._data
            pin.updateFramePlacement(model, data, self._ee_frame)
            frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            self._ee_bias = (T, pin.getFrameClassicalAcceleration(model, data, self._ee_frame, frame).vector)
        return self._ee_bias[1].copy()

    def ee_jacobian_world_derivative(self, x) -> np.ndarray:
        """Time derivative of ``J_w`` along the motion ``zeta`` of ``x``, (6, nv),
        from ``pin.computeJointJacobiansTimeVariation``."""
        T = self._terms(self._check(x))
        model, data = self.pin_model, self._data_aux
        pin.computeJointJacobiansTimeVariation(model, data, T.q_pin, T.v)
        pin.updateFramePlacement(model, data, self._ee_frame)
        return pin.getFrameJacobianTimeVariation(model, data, self._ee_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)

    # ------------------------------------------------------- public: energy
    def kinetic_energy(self, x) -> float:
        """Kinetic energy of the body and its added mass ``1/2 zeta^T M zeta`` [J]
        (rigid part from ``pin.computeKineticEnergy``)."""
        x = self._check(x)
        T = self._terms(x)
        rigid = pin.computeKineticEnergy(self.pin_model, self._data_aux, T.q_pin, T.v)
        nu = T.nu[self._hydro_links]
        return float(rigid + 0.5 * np.sum(nu * self._added.momentum(nu)))

    def potential_energy(self, x) -> float:
        """Potential energy of weight and buoyancy [J], zero at z = 0."""
        x = self._check(x)
        T = self._terms(x)
        weight = pin.computePotentialEnergy(self.pin_model, self._data_aux, T.q_pin)
        buoyancy = pin.computePotentialEnergy(self._buoyancy_model, self._buoyancy_data, T.q_pin)
        return float(weight + buoyancy)

    # ------------------------------------------------------- public: motion
    def check_inputs(self, u_T, u_J, h_ee=None, ee_inertia=None):
        """Validated ``(u_T, u_J, h_ee, ee_inertia)`` as float64 arrays (``None``
        stays ``None``), or a StateError saying which input is malformed."""
        u_T = as_vector(u_T, self.n_thrusters, "u_T", what=f"{self.n_thrusters} thruster inputs [N]")
        u_J = as_vector(u_J, self.n_joints, "u_J", what=f"{self.n_joints} joint torques [N m]")
        h_ee = (
            None
            if h_ee is None
            else as_vector(h_ee, 6, "h_ee", what="an end-effector wrench of 6 numbers [f (3) N, mu (3) N m]")
        )
        if ee_inertia is not None:
            ee_inertia = as_real_array(ee_inertia, "ee_inertia", "a 6x6 matrix [kg, kg m^2]")
            if ee_inertia.shape != (6, 6) or not np.all(np.isfinite(ee_inertia)):
                raise StateError(f"ee_inertia: expected a finite 6x6 matrix [kg, kg m^2], got shape {ee_inertia.shape}")
            if not np.allclose(ee_inertia, ee_inertia.T) or np.linalg.eigvalsh(ee_inertia).min() < -1e-12:
                raise StateError("ee_inertia: expected a symmetric positive semi-definite matrix")
        return u_T, u_J, h_ee, ee_inertia

    def _inputs_or_zero(self, u_T, u_J, h_ee, ee_inertia):
        return self.check_inputs(
            np.zeros(self.n_thrusters) if u_T is None else u_T,
            np.zeros(self.n_joints) if u_J is None else u_J,
            h_ee,
            ee_inertia,
        )

    def _forward_dynamics(self, x, u_T, u_J, h_ee, t=None, ee_inertia=None) -> np.ndarray:
        T = self._terms(x)
        terms = {
            "rigid-body bias (Coriolis + weight)": T.nle,
            "added-mass bias": self._added_mass_bias(T),
            "damping": self._damping(T, None),
            "buoyancy": T.g_buoy,
        }
        for name, value in terms.items():
            require_finite(value, name, t)
        tau = self._thrust_matrix(T) @ u_T
        tau[6:] += u_J
        # The load's wrench ee_inertia @ (J_w zeta_dot + J_w_dot zeta): its
        # zeta_dot part joins M, so there is no algebraic loop.
        M = self._with_ee_load(T, T.M_rb + self._added_mass_matrix(T), ee_inertia)
        if ee_inertia is not None:
            load = ee_inertia @ self._ee_bias_acceleration(T)
            h_ee = load if h_ee is None else h_ee + load
        if h_ee is not None:
            tau -= self._ee_world_jacobian(T).T @ h_ee
        rhs = tau - sum(terms.values())
        # M is symmetric positive definite by construction (property 2.1); a
        # plain LU solve is cheaper from Python than a Cholesky wrapper.
        try:
            zeta_dot = np.linalg.solve(M, rhs)
        except np.linalg.LinAlgError as exc:
            raise NonFiniteError(f"{at_time(t)}mass matrix is singular: {exc}", t, "mass matrix") from exc
        return require_finite(zeta_dot, "zeta_dot", t)

    def forward_dynamics(self, x, u_T=None, u_J=None, h_ee=None, ee_inertia=None) -> np.ndarray:
        """Generalized acceleration ``zeta_dot`` from thesis (2.48).

        Args:
            x: State.
            u_T: Thruster inputs (m,) [N]; default zero.
            u_J: Joint torques (n,) [N m]; default zero.
            h_ee: Wrench the end-effector exerts on the environment, in the
                inertial frame ``[f; mu]`` [N, N m] (thesis 2.47); default none.
            ee_inertia: Inertia ``Lambda`` (6, 6) of a load the end-effector
                carries (a gripped valve, spec §6), in end-effector coordinates
                aligned with the inertial frame [kg, kg m, kg m^2]. The
                end-effector then also exerts ``Lambda a_ee`` with ``a_ee =
                J_w zeta_dot + J_w_dot zeta`` (:meth:`ee_bias_acceleration`);
                it enters the mass matrix as ``J_w^T Lambda J_w``. Default none.
        """
        x = self._check(x)
        u_T, u_J, h_ee, ee_inertia = self._inputs_or_zero(u_T, u_J, h_ee, ee_inertia)
        return self._forward_dynamics(x, u_T, u_J, h_ee, ee_inertia=ee_inertia)

    def configuration_rate_unchecked(self, x: np.ndarray, gamma: float = QUATERNION_GAIN) -> np.ndarray:
        """``[eta1_dot, p_dot, q_dot]`` (thesis 2.3, 2.19) without validating ``x``:
        the fast path for integrators, whose iterates may have ``|p| != 1``."""
        L = self.layout
        self._terms(x)
        zeta = x[L.zeta]
        R_body_to_world = self._data.oMi[int(self._joint_ids[0])].rotation
        return np.concatenate([R_body_to_world @ zeta[:3], quaternion_rate(x[L.p], zeta[3:6], gamma), zeta[6:]])

    def state_derivative_unchecked(
        self, x, u_T, u_J, h_ee=None, gamma: float = QUATERNION_GAIN, t=None, ee_inertia=None
    ) -> np.ndarray:
        """:meth:`state_derivative` without validating its arguments: the fast
        path for integrators. Pass states with finite entries and inputs from
        :meth:`check_inputs`; ``t`` [s] only labels a NonFiniteError."""
        zeta_dot = self._forward_dynamics(x, u_T, u_J, h_ee, t, ee_inertia)
        return np.concatenate([self.configuration_rate_unchecked(x, gamma), zeta_dot])

    def state_derivative(
        self, x, u_T=None, u_J=None, h_ee=None, ee_inertia=None, *, gamma: float = QUATERNION_GAIN
    ) -> np.ndarray:
        """``x_dot = [R nu1, p_dot, q_dot, zeta_dot]`` (thesis 2.3, 2.19, 2.48).

        Args:
            x, u_T, u_J, h_ee, ee_inertia: As :meth:`forward_dynamics`.
            gamma: Quaternion norm feedback gain of thesis (2.19) [1/s].
        """
        x = self._check(x)
        u_T, u_J, h_ee, ee_inertia = self._inputs_or_zero(u_T, u_J, h_ee, ee_inertia)
        gamma = check_quaternion_gain(gamma)
        return self.state_derivative_unchecked(x, u_T, u_J, h_ee, gamma, ee_inertia=ee_inertia)

    # ------------------------------------------------------ public: derivatives
    def forward_dynamics_derivatives(self, x, u_T=None, u_J=None, h_ee=None) -> DynamicsDerivatives:
        """Exact Jacobians of ``zeta_dot`` (:meth:`forward_dynamics`), for MPC.

        Args:
            x, u_T, u_J, h_ee: As :meth:`forward_dynamics` (no end-effector load).

        Returns:
            :class:`DynamicsDerivatives`: ``d_q`` (nv, nv) with respect to the
            configuration in the tangent space (a perturbation of the base pose
            in its own frame, as Pinocchio's ``integrate`` and
            ``computeABADerivatives``, and of the joints), ``d_v`` (nv, nv) with
            respect to ``zeta``, ``d_u_T`` (nv, m) and ``d_u_J`` (nv, n).
            Exact: casadi's automatic differentiation of the generated dynamics
            (:mod:`usm_dyn.codegen.generators.derivatives`), in C on the compiled backend
            and in casadi's virtual machine on the numpy one.
        """
        x = self._check(x)
        u_T, u_J, h_ee, _ = self._inputs_or_zero(u_T, u_J, h_ee, None)
        f = self._derivative_function("fd_derivatives")
        return DynamicsDerivatives(*f(x, u_T, u_J, np.zeros(6) if h_ee is None else h_ee))

    def state_derivative_jacobian(self, x, u=None, h_ee=None, *, gamma: float = QUATERNION_GAIN) -> StateJacobian:
        """Exact Jacobians of ``x_dot`` (:meth:`state_derivative`) with respect to
        the state, in its own coordinates (the quaternion's four entries), and to
        the inputs ``u = [u_T, u_J]`` (m + n,) [N, N m]: what an implicit
        integrator or a linearisation needs.

        Returns:
            :class:`StateJacobian` ``(d_x (nx, nx), d_u (nx, m + n))``.
        """
        x = self._check(x)
        u = (
            np.zeros(self.n_thrusters + self.n_joints)
            if u is None
            else as_vector(
                u, self.n_thrusters + self.n_joints, "u", what=f"{self.n_thrusters} thrusts and {self.n_joints} torques"
            )
        )
        u_T, u_J, h_ee, _ = self._inputs_or_zero(u[: self.n_thrusters], u[self.n_thrusters :], h_ee, None)
        f = self._derivative_function("xdot_jacobian")
        return StateJacobian(*f(x, u_T, u_J, np.zeros(6) if h_ee is None else h_ee, check_quaternion_gain(gamma)))

    def ee_tracking_output(self, x) -> TrackedOutput:
        """The end-effector's pose ``eta_ee`` (as :meth:`ee_pose`), its rate ``eta_ee_dot =
        [p_ee_dot, J_k,o(Theta_ee)^-1 omega_ee]`` (thesis 2.9, 2.26) and the velocity ``zeta``,
        with their exact Jacobian with respect to ``x`` in its own coordinates (the four
        quaternion entries included): what a predictive controller's cost tracks
        (:mod:`usm_dyn.controllers.predictive`). Defined away from ``theta_ee = +-pi/2``.

        Returns:
            :class:`TrackedOutput` ``(y (12 + nv,), d_x (12 + nv, nx))``.
        """
        return self.ee_tracking_output_unchecked(self._check(x))

    def ee_tracking_output_unchecked(self, x) -> TrackedOutput:
        """:meth:`ee_tracking_output` without validating ``x``, and at a quaternion of any norm (the
        expressions as written): the fast path for a predictive controller's iterates, whose
        quaternions leave the unit sphere between the steps that bring them back."""
        y, d_x = self._generated_function("derivatives", "ee_output")(x)
        return TrackedOutput(np.asarray(y).reshape(-1), np.asarray(d_x))

    def state_derivative_jacobian_unchecked(self, x, u_T, u_J, gamma: float = QUATERNION_GAIN) -> StateJacobian:
        """:meth:`state_derivative_jacobian` without validating its arguments, at a quaternion of
        any norm, with no end-effector wrench: the fast path for integrators and predictive
        controllers (the companion of :meth:`state_derivative_unchecked`)."""
        d_x, d_u = self._derivative_function("xdot_jacobian")(x, u_T, u_J, np.zeros(6), gamma)
        return StateJacobian(np.asarray(d_x), np.asarray(d_u))

    def _derivative_function(self, name: str):
        """The function ``name`` of the ``derivatives`` group, with theta and the current bound."""
        return self._generated_function("derivatives", name, self._theta, self._current)

    def generated_functions(self, group: str) -> dict:
        """The casadi Functions of the generated ``group`` (:data:`usm_dyn.codegen.generators.groups.GROUPS`),
        by short name, for casadi's virtual machine; a backend supplies them (:mod:`usm_dyn.backends`)."""
        raise ModelError(
            f"this {type(self).__name__} has no generated functions: load the model with "
            "usm_dyn.load or usm_dyn.from_chain (either backend)"
        )

    def _generated_function(self, group: str, name: str, *constants):
        """The generated function ``name`` of ``group`` (:data:`usm_dyn.codegen.generators.groups.GROUPS`)
        with its last inputs bound to ``constants``, returning a tuple of arrays;
        a backend supplies it (:mod:`usm_dyn.api`): casadi's virtual
        machine on the numpy backend, the compiled C on the compiled one."""
        raise ModelError(
            f"this {type(self).__name__} has no generated functions: load the model with "
            "usm_dyn.load or usm_dyn.from_chain (either backend)"
        )

    # ------------------------------------------------- public: parameters
    @functools.cached_property
    def parameter_layout(self) -> ParameterLayout:
        """Layout and values of the parameter vector ``pi`` (:mod:`usm_dyn.plant.dynamic_parameters`)."""
        return parameter_layout(self)

    def dynamic_parameters(self) -> np.ndarray:
        """The model's parameter vector ``pi`` (P,): per link its rigid-body,
        added-mass, restoring and drag parameters (:mod:`usm_dyn.plant.dynamic_parameters`;
        names in :attr:`parameter_layout`)."""
        return self.parameter_layout.values.copy()

    def dynamics_regressor(self, x, zeta_r, zeta_r_dot) -> tuple[np.ndarray, tuple[str, ...]]:
        """The regressor ``Y`` (nv, P) of the whole model, with its column names:
        ``Y @ dynamic_parameters() == M zeta_r_dot + C(q, zeta) zeta_r + D(q, zeta) zeta_r + g``
        (thesis 4.10 on every parameter; spec §10), ``C`` the factorisation of
        :meth:`coriolis_matrix` (``M_dot - 2C`` skew) and ``D`` the drag of
        :meth:`damping` with each link's own ``theta``.

        Exact: casadi's Jacobian of the symbolic dynamics with respect to
        ``pi`` (:meth:`usm_dyn.codegen.generators.symbolic.SymbolicUsm.dynamics_regressor`),
        in C on the compiled backend and in casadi's virtual machine on the
        numpy one.

        Args:
            x: State (``zeta`` sets ``C`` and the drag magnitudes).
            zeta_r: Reference velocity (4.14) [m/s, rad/s].
            zeta_r_dot: Its time derivative [m/s^2, rad/s^2].
        """
        x = self._check(x)
        zeta_r = as_vector(zeta_r, self.nv, "zeta_r")
        zeta_r_dot = as_vector(zeta_r_dot, self.nv, "zeta_r_dot")
        Y = self._generated_function("regressor", "dynamics_regressor", self._current)(x, zeta_r, zeta_r_dot)[0]
        return Y, self.parameter_layout.names

    def base_parameters(self) -> BaseParameters:
        """The identifiable combinations of :meth:`dynamic_parameters`
        (:func:`usm_dyn.plant.dynamic_parameters.base_parameters`), found once per model."""
        if "_base_parameters" not in self.__dict__:
            self.__dict__["_base_parameters"] = base_parameters(self)
        return self.__dict__["_base_parameters"]

    # ------------------------------------------------------------ batches
    def _batch(self, name: str, X: np.ndarray, args: tuple, kwargs: dict):
        """A batch of :data:`BATCHED_METHODS` ``name``: one call per state, its
        per-state arguments (a leading N) taken row by row. Backends with a
        batched evaluation override this. Errors name the row."""
        n = X.shape[0]
        method = getattr(type(self), name).__wrapped__
        rows = []
        for i in range(n):
            row_args = [a[i] if _per_state(a, n) else a for a in args]
            row_kwargs = {
                k: (v[i] if k not in ("ee_inertia", "gamma") and _per_state(v, n) else v) for k, v in kwargs.items()
            }
            try:
                rows.append(method(self, X[i], *row_args, **row_kwargs))
            except UsmError as exc:
                exc.args = (f"state {i} of the batch: {exc}", *exc.args[1:])
                raise
        first = rows[0]
        if isinstance(first, tuple):
            return type(first)(*(np.array([r[k] for r in rows]) for k in range(len(first))))
        return np.array(rows)

    # ------------------------------------------------------------ describe
    def describe(self) -> dict:
        """JSON-ready description for result metadata."""
        return {
            "variant": self.variant,
            "backend": self.backend,
            "links": self.chain.links,
            "joint_axes": self.chain.joint_axes,
            "theta": self._theta.tolist(),
            "hydrodynamics": self.hydrodynamics,
            "current": self._current.tolist(),
            "hydro": dataclasses.asdict(self.hydro),
            "environment": dataclasses.asdict(self.params.environment),
            "urdf": self.urdf_source,
            "params_sha256": self.params.digest(),
            "inertial_sha256": None if self.inertial is None else self.inertial.digest(),
        }

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(variant={self.variant!r}, backend={self.backend!r}, links={self.chain.links!r}, "
            f"axes={self.chain.joint_axes!r}, "
            f"nv={self.nv}, n_thrusters={self.n_thrusters}, theta={self._theta.tolist()})"
        )


def _per_state(value, n: int) -> bool:
    """Whether a vector argument of a batch holds one row per state."""
    return type(value) is np.ndarray and value.ndim == 2 and value.shape[0] == n


def _make_batchable(cls) -> None:
    for name in BATCHED_METHODS:
        method = cls.__dict__.get(name)
        if method is not None and not getattr(method, "_batchable", False):
            setattr(cls, name, _batchable(method))


_make_batchable(UsmModel)


def _stacked(A: np.ndarray) -> np.ndarray:
    """(K, 6, c) -> (6K, c): link blocks on top of each other."""
    return A.reshape(-1, A.shape[-1])


def _map_wrenches(J: np.ndarray, wrenches: np.ndarray) -> np.ndarray:
    """Generalized force ``sum_i J_i^T w_i`` of link wrenches (K, 6) through
    link Jacobians (K, 6, nv) (thesis 2.32, 2.41)."""
    return _stacked(J).T @ wrenches.reshape(-1)
