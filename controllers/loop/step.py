"""The discrete-time controller of a closed loop, as an embedded controller sees it (spec §11).

:class:`ControllerStep` is one sample of the controller of a
:class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop` with sampled
control, with the interface of the generated C step
(:mod:`usm_dyn.codegen.embedded`)::

    (measurement, reference, state, params) -> (u_T, u_J, state_next)

- ``measurement``: the plant's state ``x`` (spec §1: ``[eta1, p, q, zeta]``,
  the navigation estimate), then with an outer loop the sensor's wrench
  ``h_ee_m`` [N, N m] (6).
- ``reference``: the end-effector reference ``r`` [m, rad] (6), then the outer
  loop's time-dependent inputs (force control: ``h_d`` [N, N m] and
  ``h_d_dot`` [N/s, N m/s]).
- ``state``: the controller's states ``[eta_f, eta_f_dot, q_d, xc, outer]``
  (:attr:`LoopLayout.controller <usm_dyn.controllers.loop.wiring.LoopLayout.controller>`).
- ``params``: every number the step reads, packed column-major in the order
  of :attr:`ControllerStep.parameter_layout`.

What it computes is :func:`~usm_dyn.controllers.loop.wiring.controller_update`,
the update the Python sampled loop holds at each sample: the generated step
evaluates that same function with casadi, so there is no second copy of any
law. The command is applied by whoever calls the step, at the next sample on a
real controller (one sample of delay, :attr:`ClosedLoop.delay_samples`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from usm_dyn.controllers.base import parameter_shape
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.errors import ParameterError, StateError


@dataclass(frozen=True)
class PackedEntry:
    """One named entry of a packed vector: its rows and columns (column-major) and its offset."""

    name: str
    rows: int
    cols: int
    offset: int

    @property
    def size(self) -> int:
        return self.rows * self.cols


def pack_layout(values: dict) -> tuple[PackedEntry, ...]:
    """The entries of ``values`` packed one after the other, by their shapes
    (:func:`~usm_dyn.controllers.base.parameter_shape`)."""
    out, offset = [], 0
    for name, value in values.items():
        rows, cols = parameter_shape(value)
        out.append(PackedEntry(name, rows, cols, offset))
        offset += rows * cols
    return tuple(out)


def pack(layout: tuple[PackedEntry, ...], values: dict) -> np.ndarray:
    """``values`` as one float vector in the order of ``layout``, each entry column-major."""
    parts = []
    for e in layout:
        v = np.asarray(values[e.name], dtype=float)
        if v.size != e.size:
            raise ParameterError(f"{e.name}: expected {e.size} numbers ({e.rows} x {e.cols}), got {v.size}")
        parts.append(v.reshape(e.rows, e.cols).ravel(order="F"))
    return np.concatenate(parts) if parts else np.zeros(0)


def unpack(layout: tuple[PackedEntry, ...], vector) -> dict:
    """The entries of a packed vector by name (vectors as (n,), matrices as (rows, cols), scalars as floats)."""
    out = {}
    for e in layout:
        v = vector[e.offset : e.offset + e.size]
        out[e.name] = v.reshape(e.rows, e.cols, order="F") if e.cols > 1 else (v[0] if e.size == 1 else v)
    return out


@dataclass(frozen=True, eq=False)
class StepOutput:
    """What one step gives.

    Attributes:
        u_T: Thruster commands [N] (m,).
        u_J: Joint torque commands [N m] (n,).
        state_next: The controller's states at the next sample.
        signals: What the sample records (the Python step only).
    """

    u_T: np.ndarray
    u_J: np.ndarray
    state_next: np.ndarray
    signals: dict


@dataclass(frozen=True, eq=False)
class ControllerStep:
    """The discrete-time controller of ``loop`` at its ``control_rate`` (see the module docstring).

    Args:
        loop: A closed loop with sampled control. Its controller, outer loop,
            reference filter, IK and allocation (with the actuators' limits
            for ``qp``) make the step; its plant, contact and sensor do not
            enter it.
    """

    loop: ClosedLoop

    def __post_init__(self) -> None:
        if not isinstance(self.loop, ClosedLoop):
            raise ParameterError(f"ControllerStep: expected a ClosedLoop, got {type(self.loop).__name__}")
        if self.loop.control_rate is None:
            raise ParameterError("ControllerStep: the loop needs a control_rate [Hz] (sampled control)")
        if self.loop.ik_at != "desired":
            raise ParameterError("ControllerStep: the embedded step evaluates the IK at the desired configuration")

    # ------------------------------------------------------------ the interface
    @property
    def rate(self) -> float:
        """The sample rate [Hz]."""
        return self.loop.control_rate

    @property
    def qp(self) -> bool:
        """Whether the allocation is spec §9's QP within the actuators' limits."""
        return self.loop.allocation.method == "qp" and self.loop.actuators.limited

    @cached_property
    def measurement_layout(self) -> tuple[PackedEntry, ...]:
        """``x``, then ``h_m`` (6) with an outer loop."""
        values = {"x": np.zeros(self.loop.plant.layout.size)}
        if self.loop.outer is not None:
            values["h_m"] = np.zeros(6)
        return pack_layout(values)

    @cached_property
    def reference_layout(self) -> tuple[PackedEntry, ...]:
        """``r`` (6), then the outer loop's exogenous inputs (``outer_<name>``)."""
        outer = self.loop.outer
        values = {"r": np.zeros(6)}
        if outer is not None:
            values.update({"outer_" + k: v for k, v in outer.exogenous(0.0).items()})
        return pack_layout(values)

    @cached_property
    def state_layout(self) -> tuple[PackedEntry, ...]:
        """The controller's states by part."""
        L = self.loop.layout
        sizes = dict(zip(("eta_f", "eta_f_dot"), (6, 6)))
        sizes.update(q_d=L.plant.nq, xc=L.n_controller, outer=L.n_outer)
        return pack_layout({k: np.zeros(v) for k, v in sizes.items() if v})

    @cached_property
    def parameters(self) -> dict:
        """Every number the step reads, by name: the controller's model
        (``theta_model`` (4), ``current_model`` [m/s] (3), ``pi_model``), the
        wiring's constants (``gamma``, ``A_f``, ``B_f``, ``a_max``, ``w_inv``, ``mu``, the
        outer loop's ``outer_<name>``), the law's parameters, with limited
        actuators their limits ``thrust_min``, ``thrust_max`` [N] (m),
        ``torque_max`` [N m] (n) (the QP's bounds, and what stops the law's
        states at a limit, spec §11) and with the QP the slack weight ``q_s``."""
        loop = self.loop
        model = loop.controller.usm
        contact = {} if loop.contact is None else {**loop.contact.parameters(), "tau_s": None}
        out = {
            "theta_model": model.theta,
            "current_model": model.current,
            "pi_model": model.dynamic_parameters(),
            **{k: v for k, v in loop.constants.items() if k not in contact},
            **loop.controller.parameters,
        }
        act = loop.actuators
        if act.limited:  # the QP's bounds, and what stops the law's states at a limit (spec §11)
            out.update(thrust_min=act.thrust_min, thrust_max=act.thrust_max, torque_max=act.torque_max)
        if self.qp:
            out["q_s"] = np.array(loop.allocation.slack_weight)
        return out

    @cached_property
    def parameter_layout(self) -> tuple[PackedEntry, ...]:
        return pack_layout(self.parameters)

    def packed_parameters(self) -> np.ndarray:
        """:attr:`parameters` packed (the generated step's ``params``)."""
        return pack(self.parameter_layout, self.parameters)

    @staticmethod
    def size_of(layout: tuple[PackedEntry, ...]) -> int:
        return sum(e.size for e in layout)

    # ------------------------------------------------------------ the values
    def initial_state(self, x0: np.ndarray) -> np.ndarray:
        """The controller's states at the start (:meth:`ClosedLoop.initial_state`)."""
        return self.loop.initial_state(x0)[self.loop.layout.controller]

    def measurement(self, z: np.ndarray) -> np.ndarray:
        """What the controller measures in the loop's state ``z``."""
        parts = self.loop.layout.split(z)
        return np.concatenate([parts.x, parts.h_m]) if self.loop.outer is not None else parts.x.copy()

    def reference(self, t: float) -> np.ndarray:
        """The reference inputs at ``t`` [s], packed."""
        u = self.loop.time_inputs(t)
        return pack(self.reference_layout, {e.name: u[e.name] for e in self.reference_layout})

    def _vector(self, name: str, value, layout) -> np.ndarray:
        v = np.asarray(value, dtype=float)
        n = self.size_of(layout)
        if v.shape != (n,):
            raise ParameterError(f"controller step: {name}: expected shape ({n},), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise StateError(f"controller step: {name} is not finite at entries {np.flatnonzero(~np.isfinite(v))}")
        return v

    def step(self, measurement, reference, state) -> StepOutput:
        """One sample: the commands and the next states (the module docstring).

        Args:
            measurement: :attr:`measurement_layout`, packed.
            reference: :attr:`reference_layout`, packed.
            state: The controller's states (:attr:`state_layout`).
        """
        loop = self.loop
        y = self._vector("measurement", measurement, self.measurement_layout)
        ref = self._vector("reference", reference, self.reference_layout)
        s = self._vector("state", state, self.state_layout)
        meas = unpack(self.measurement_layout, y)
        u = unpack(self.reference_layout, ref)
        L = loop.layout
        z = np.concatenate([meas["x"], s, meas.get("h_m", np.zeros(L.n_sensor)), np.zeros(L.n_actuators)])
        sample, state_next, signals = loop.controller_update(0.0, z, u)
        u_T, u_J = sample.command
        return StepOutput(np.asarray(u_T, float), np.asarray(u_J, float), np.asarray(state_next, float), signals)
