"""A closed loop as generated functions: the wiring of :mod:`usm_dyn.controllers.loop.wiring` in C.

codegen generates, for every controller the registry marks ``generated``
inside every outer loop and contact (:data:`usm_dyn.codegen.generators.groups.INTERACTION_LOOPS`),
``<loop>_rhs(z, <time inputs>, <constants>) -> z_dot``, ``<loop>_signals``
and, on request, ``<loop>_jacobian``, from the same wiring the numpy loop
runs (:mod:`usm_dyn.codegen.generators.closed_loop`). :func:`applies` says,
without building anything, whether a :class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop`
is one of them; :class:`CompiledLoop` builds it (on first use, then from
the cache) and evaluates it, binding every constant input once. The inputs
that depend on time (the reference, a desired wrench, what a contact
latched, the sensor's noise) are evaluated at each call.
"""

from __future__ import annotations

import sys
import time

import casadi as ca
import numpy as np

from usm_dyn.controllers.base import parameter_shape
from usm_dyn.controllers.loop.allocation import achieved_force
from usm_dyn.controllers.loop.wiring import time_inputs
from usm_dyn.controllers.registry import CONTACTS, OUTER_LOOPS
from usm_dyn.errors import ParameterError
from usm_dyn.plant.actuators import Actuators
from usm_dyn.plant.parameters import ActuatorSet
from usm_dyn.simulation.integrators import forward_difference_jacobian


def compose_loop_name(
    controller_loop: str, outer_key: str | None = None, contact_key: str | None = None, actuated: str | None = None
) -> str:
    """``aidc_loop`` + ``ic`` + ``valve_wall`` -> ``aidc_ic_valve_wall_loop``:
    the name of a generated loop from its parts (no parts: the motion loop's own);
    ``actuated``: with lagged, limited actuators and that allocation (``"pinv"``:
    ``aidc_actuated_loop``, ``"qp"``: ``aidc_qp_actuated_loop``)."""
    tail = {None: None, "pinv": "actuated", "qp": "qp_actuated"}[actuated]
    parts = [controller_loop.removesuffix("_loop"), outer_key, contact_key, tail]
    return "_".join(p for p in parts if p) + "_loop"


def loop_name(controller, outer=None, contact=None, actuators=None, allocation=None) -> str | None:
    """The generated loop of a controller inside an outer loop, with a contact,
    and with the run's ``actuators`` and ``allocation`` (an actuated loop unless
    the actuators are ideal; None: the controller has none)."""
    if controller.loop is None:
        return None
    actuated = None
    if actuators is not None and not actuators.ideal:
        actuated = "pinv" if allocation is None else allocation.method
    return compose_loop_name(
        controller.loop, None if outer is None else outer.key, None if contact is None else contact.key, actuated
    )


def generated_actuators(n_thrusters: int, n_joints: int):
    """The actuators an actuated loop is generated for: lagged thrusters and joint motors
    with limits and a dead band (spec §9). Their numbers are the loop's inputs; only
    which lags exist is fixed, so a run's set fits the loop if it lags both (:func:`applies`)."""
    spec = ActuatorSet("generated", 1.0, -1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    return Actuators(spec, n_thrusters, n_joints)


def parameter_shapes(values: dict) -> dict:
    """The shapes of named parameters (:func:`~usm_dyn.controllers.base.parameter_shape`): what a
    generated function fixes of them."""
    return {k: parameter_shape(v) for k, v in values.items()}


def _same_model(ctrl, plant) -> bool:
    """Whether the generated loop of ``plant`` computes ``ctrl``'s law: its model
    is the plant, or it has the plant's structure and differs at most
    in what the loop takes as inputs: its masses, inertias, added masses and
    restoring terms (``pi_model``; spec §10's model error), its drag and current
    (``theta_model``, ``current_model``). The structure is the chain, the
    hydrodynamics switch, the URDF and the parameter file (geometry, thrusters,
    hydrodynamic coefficients), and the layout of the parameter vector. A law
    that reads its model's values only from its own state
    (``model_values_in_state``, the complete AIDC) needs the chain alone."""
    model = ctrl.usm
    if model is plant:
        return True
    if model.chain != plant.chain or model.hydrodynamics != plant.hydrodynamics:
        return False
    return ctrl.model_values_in_state or (
        model.urdf_source == plant.urdf_source
        and model.params.digest() == plant.params.digest()
        and model.parameter_layout.names == plant.parameter_layout.names
    )


def _law_generated(loop) -> bool:
    """Whether ``loop``'s controller is one codegen generates, for the plant's structure and
    the parameter shapes it was generated for (the registry's defaults), with the IK at
    the desired configuration."""
    plant, ctrl = loop.plant, loop.controller
    if ctrl.loop is None or loop.ik_at != "desired" or not _same_model(ctrl, plant):
        return False
    return parameter_shapes(ctrl.parameters) == parameter_shapes(type(ctrl).with_thesis_gains(ctrl.usm).parameters)


def applies(loop) -> bool:
    """Whether ``loop`` runs as a generated loop (see
    :attr:`ClosedLoop.compiled <usm_dyn.controllers.loop.closed_loop.ClosedLoop.compiled>`).
    Its laws' parameters must have the shapes of those the loop was generated
    for (the registry's defaults), so that one library serves every gain."""
    plant, actuators = loop.plant, loop.actuators
    if not hasattr(plant, "library_of") or loop.control_rate is not None or not _law_generated(loop):
        return False
    # Lagged actuators are generated for both lags; the QP's DAQP call has no derivative, so
    # its loop has no exact Jacobian (forward differences serve the implicit solvers).
    if not actuators.ideal and (
        parameter_shapes(actuators.parameters())
        != parameter_shapes(generated_actuators(actuators.n_thrusters, actuators.n_joints).parameters())
        or (loop.allocation.method == "qp" and loop.exact_jacobian)
    ):
        return False
    if loop_name(loop.controller, loop.outer, loop.contact, actuators, loop.allocation) not in plant.function_groups():
        return False
    if loop.outer is not None and parameter_shapes(loop.outer.parameters()) != parameter_shapes(
        OUTER_LOOPS[loop.outer.key]().parameters()
    ):
        return False
    return loop.contact is None or parameter_shapes(loop.contact.parameters()) == parameter_shapes(
        CONTACTS[loop.contact.key]().parameters()
    )


def sampled_applies(loop) -> bool:
    """Whether ``loop`` runs as the compiled sampled loop, the whole run in C
    (:mod:`usm_dyn.codegen.sil`): the compiled backend, sampled control, a generated law
    and a robot that :func:`sil_unsupported` accepts; any actuators, either allocation, any delay."""
    return (
        hasattr(loop.plant, "sampled_run")
        and loop.control_rate is not None
        and _law_generated(loop)
        and sil_unsupported(loop) is None
    )


def sil_unsupported(loop) -> str | None:
    """Why ``loop``'s robot cannot be generated for software in the loop, or None when it can."""
    contact = loop.contact
    if loop.gust is not None:
        return "a current gust changes the water during the run"
    if contact is None:
        return None
    if contact.switches:
        return f"the contact {contact.key!r} switches (its events are located by scipy's solvers)"
    if contact.breakpoints:
        return f"the contact {contact.key!r} changes at {list(contact.breakpoints)} s (a valve that sticks)"
    if loop.sensor.noisy:
        return "the sensor is noisy (its noise is a function of time)"
    if loop.outer is not None and loop.outer.supervisor is not None:
        return "the outer loop is supervised (spec §12's supervisor runs with continuous control)"
    return None


class CompiledLoop:
    """The generated ``<loop>_rhs``, ``<loop>_signals`` and (with
    ``loop.exact_jacobian``) ``<loop>_jacobian`` of a loop, built on first use,
    with every constant input bound once.

    Args:
        loop: A :class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop` that :func:`applies`.
        progress: Say on standard error when a library is compiled (it can take minutes).
    """

    def __init__(self, loop, progress: bool = True):
        self.loop = loop
        plant, ctrl = loop.plant, loop.controller
        self.name = loop_name(ctrl, loop.outer, loop.contact, loop.actuators, loop.allocation)
        self._lib = self._library(plant, self.name, progress)
        values = {
            "theta": plant.theta,
            "current": plant.current,
            "theta_model": ctrl.usm.theta,
            "current_model": ctrl.usm.current,
            "pi_model": ctrl.usm.dynamic_parameters(),
            **loop.constants,
            **loop.actuators.parameters(),
            "q_s": loop.allocation.slack_weight,
            **ctrl.parameters,
        }
        self._time_names = list(time_inputs(loop, 0.0, loop.contact.new_state() if loop.contact else None))
        generated = [n for n, _, _ in self._lib.function(self.name + "_rhs").inputs[1 + len(self._time_names) :]]
        self._constants = tuple(values[n] for n in generated)
        self._rhs = self._lib.function(self.name + "_rhs").bind(*self._constants)
        self._signals = self._lib.function(self.name + "_signals").bind(*self._constants)
        # In a gust the plant's current is another constant: the same functions, bound to it.
        self._gust = None
        if loop.gust is not None:
            gusty = tuple(loop.plant_at(loop.gust.t_start).current if n == "current" else values[n] for n in generated)
            self._gust = (
                self._lib.function(self.name + "_rhs").bind(*gusty),
                self._lib.function(self.name + "_signals").bind(*gusty),
            )
        self.has_jacobian = loop.exact_jacobian
        self._jac = None
        if self.has_jacobian:
            if loop.gust is not None:
                raise ParameterError("exact_jacobian: not with a gust (the Jacobian is bound to one current)")
            jac_lib = self._library(plant, self.name + "_jacobian", progress)
            self._jac = jac_lib.function(self.name + "_jacobian").bind(*self._constants)
        self._names = [n for n, _, _ in self._signals.outputs]
        self._scalars = [n for n, r, c in self._signals.outputs if (r, c) == (1, 1)]  # recorded as floats
        self._sizes = [int(np.size(v)) for v in self._time_inputs(0.0, None)]
        #: Whether the time-dependent inputs are constant between breakpoints,
        #: so that a native stepper may hold them there (:mod:`usm_dyn.simulation.native`).
        self.piecewise_constant = (
            getattr(loop.reference, "piecewise_constant", False)
            and (loop.outer is None or loop.outer.piecewise_constant_inputs)
            and (loop.sensor is None or not loop.sensor.noisy)
        )

    @staticmethod
    def _library(plant, group: str, progress: bool):
        if progress and not plant.library_built(group):
            print(
                f"compiling the generated loop {group} (its first use; cached afterwards) ...",
                file=sys.stderr,
                flush=True,
            )
            start = time.perf_counter()
            lib = plant.library_of(group)
            print(f"compiled {group} in {time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
            return lib
        return plant.library_of(group)

    def _time_inputs(self, t: float, contact_state) -> list:
        return list(time_inputs(self.loop, t, contact_state).values())

    def time_parameter(self, t: float, contact_state=None) -> np.ndarray:
        """The time-dependent inputs at ``t`` [s], flattened into one vector (the ``p`` of :meth:`ode_function`)."""
        return np.concatenate([np.ravel(v) for v in self._time_inputs(t, contact_state)])

    def _bound(self, t: float):
        """``(rhs, signals)`` bound to the plant's current at ``t`` (the gust's in its window)."""
        gust = self.loop.gust
        return self._gust if gust is not None and gust.active(t) else (self._rhs, self._signals)

    def rhs(self, t: float, z: np.ndarray, contact_state=None) -> np.ndarray:
        return self._bound(t)[0](z, *self._time_inputs(t, contact_state))[0]

    def ode_function(self) -> ca.Function:
        """``(z, p) -> z_dot`` with ``p`` the :meth:`time_parameter`: the
        generated right-hand side as a casadi Function calling the library in C,
        for CVODES (:mod:`usm_dyn.simulation.native`). Its Jacobian is casadi's
        forward differences, in C."""
        ext = ca.external(
            self._lib.manifest["prefix"] + self.name + "_rhs",
            self._lib.path,
            {"enable_fd": True, "fd_method": "forward"},
        )
        z, p = ca.MX.sym("z", self.loop.layout.size), ca.MX.sym("p", sum(self._sizes))
        parts = ca.vertsplit(p, np.cumsum([0, *self._sizes]).tolist())
        constants = [ca.DM(np.asarray(c, dtype=float)) for c in self._constants]
        return ca.Function("loop_ode", [z, p], [ext(z, *parts, *constants)])

    def jacobian(self, t: float, z: np.ndarray, contact_state=None) -> np.ndarray:
        inputs = self._time_inputs(t, contact_state)
        J = self._jac(z, *inputs)[0]
        if np.all(np.isfinite(J)):
            return J
        # A law's norm at exactly zero (NRAC's |s| at rest) has no derivative
        # there: forward differences of the generated right-hand side instead.
        return self.difference_jacobian(t, z, contact_state)

    def difference_jacobian(self, t: float, z: np.ndarray, contact_state=None) -> np.ndarray:
        """``d z_dot / d z`` by forward differences of the generated right-hand side
        (:func:`~usm_dyn.simulation.integrators.forward_difference_jacobian`), its time-dependent
        inputs evaluated once for all the columns: what an implicit method without the exact
        Jacobian steps with."""
        inputs, rhs = self._time_inputs(t, contact_state), self._bound(t)[0]
        return forward_difference_jacobian(lambda _t, zk: rhs(zk, *inputs)[0])(t, z)

    def signals(self, t: float, z: np.ndarray, contact_state=None) -> dict:
        """The recorded signals at ``t`` [s], with the allocation's records as the numpy
        loop makes them (:meth:`ClosedLoop.record
        <usm_dyn.controllers.loop.closed_loop.ClosedLoop.record>`): the achieved wrench of
        the commands clipped to the actuators' limits, its slack, which commands are at a limit."""
        out = dict(zip(self._names, self._bound(t)[1](z, *self._time_inputs(t, contact_state)), strict=True))
        for k in self._scalars:
            out[k] = float(out[k][0])
        sv = np.linalg.svd(out.pop("B_b"), compute_uv=False)
        out["cond_B_b"] = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
        actuators = self.loop.actuators
        u_T_cmd, u_J_cmd = out.pop("u_T_cmd", out["u_T"]).copy(), out.pop("u_J_cmd", out["u_J"]).copy()
        clipped = actuators.clip(u_T_cmd, u_J_cmd) if actuators.limited else (u_T_cmd, u_J_cmd)
        achieved = achieved_force(self.loop.plant.thrust_matrix(self.loop.plant_state(z)), *clipped)
        out.update(
            u_T_cmd=u_T_cmd,
            u_J_cmd=u_J_cmd,
            tau_achieved=achieved,
            allocation_slack=achieved[:6] - out["tau_c"][:6],
            saturated=actuators.saturated(u_T_cmd, u_J_cmd)
            if actuators.limited
            else np.zeros(u_T_cmd.size + u_J_cmd.size, bool),
        )
        return out
