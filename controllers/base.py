"""The controller family: one abstract base, shared context and output.

A controller maps the :class:`ControlContext` (state, desired state, tracking
errors) and its own internal state ``xc`` to a desired generalized force
``tau`` and ``xc_dot``; the closed loop integrates ``xc`` with the plant and
allocates ``tau`` to thrusters and joints (thesis figure 3.4).

Each controller writes its law once, in :meth:`Controller.law`, against the
operations of :mod:`usm_dyn.ops` and a *model* that offers the terms the law
may use (``inverse_dynamics``, ``damping``, ``drag_regressor``,
``ee_jacobian_world``, ``ee_jacobian_world_derivative``, as
:class:`~usm_dyn.UsmModel`). :meth:`Controller.control` evaluates it with
numpy on the controller's model; :mod:`usm_dyn.codegen.generators.closed_loop` evaluates
the same method on casadi symbols, with :meth:`Controller.law_parameters` as
inputs, to generate the compiled closed loop.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar

import numpy as np

from usm_dyn.controllers.gain_sets import GAIN_SETS
from usm_dyn.controllers.loop.tracking import TrackingErrors
from usm_dyn.errors import ParameterError
from usm_dyn.ops import NUMPY, Ops
from usm_dyn.plant.model import UsmModel


@dataclass(frozen=True, eq=False)
class ControlContext:
    """What every controller sees at one instant.

    Attributes:
        t: Time [s].
        x: Plant state.
        x_d: Desired state ``[eta1_d, p_d, q_d, zeta_d]`` (thesis 4.1.1).
        zeta_d_dot: Time derivative of ``zeta_d``.
        errors: Tracking errors with their derivatives.
    """

    t: float
    x: np.ndarray
    x_d: np.ndarray
    zeta_d_dot: np.ndarray
    errors: TrackingErrors


@dataclass(frozen=True, eq=False)
class ControlOutput:
    """What a control law returns at one instant.

    Attributes:
        tau: Desired generalized force, the bracket of thesis (4.7)-(4.72) before
            ``B_tot^+`` [N, N m].
        xc_dot: Derivative of the controller's internal state.
        s: The controller's error variable or sliding surface.
        signals: Further named values to record (time is prepended).
    """

    tau: np.ndarray
    xc_dot: np.ndarray
    s: np.ndarray
    signals: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SolverChoice:
    """A controller's default integrator (:attr:`Controller.solver`), with its reasons in the class's docstring.

    The implicit runs resolve the plant velocities to ``atol_velocity``
    (see :meth:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop.run`). On a
    compiled loop they use ``compiled_method``: CVODES, the same
    variable-order BDF family, stepping in C over the generated loop
    (:mod:`usm_dyn.simulation.native`) at the same ``rtol`` and ``atol`` (one
    tolerance for every state there: ``atol``).

    Attributes:
        method: A :data:`usm_dyn.simulation.integrators.METHODS` name.
        rtol, atol: Tolerances.
        fixed_step: Constant step [s] of an explicit method (None: adaptive).
        atol_velocity: Absolute tolerance of the velocities [m/s, rad/s] (None: ``atol``).
        compiled_method: The method on a compiled loop (None: ``method``).
    """

    method: str
    rtol: float
    atol: float
    fixed_step: float | None = None
    atol_velocity: float | None = None
    compiled_method: str | None = None


def parameter_shape(value) -> tuple[int, int]:
    """``(rows, cols)`` of a law parameter (a float is (1, 1), a vector (n, 1)):
    the shape of its input in the generated functions."""
    shape = np.shape(value)
    return tuple(shape + (1,) * (2 - len(shape)))


class Controller(ABC):
    """A dynamic motion controller (thesis ch. 4).

    Args:
        usm: The model the controller knows. Only the terms its design
            assumes known are used (e.g. AIDC never calls ``damping``).
        gains: The controller's frozen gains dataclass.
    """

    #: Command-line name.
    name: ClassVar[str]
    #: Human-readable name.
    label: ClassVar[str]

    def __init__(self, usm: UsmModel, gains):
        self.usm = usm
        self.gains = gains
        gains.check_for(usm.nv)

    @classmethod
    def with_thesis_gains(cls, usm: UsmModel) -> "Controller":
        """The controller with the gains of thesis (4.90)-(4.92) / spec §5 for ``usm``."""
        raise NotImplementedError(f"{cls.__name__} has no thesis gains")

    def state_box(self, p: dict):
        """``(lower, upper)`` the law's states must stay within (a projection's box, from the
        law's parameters ``p``, numpy or casadi), or None: a sampled update is clipped to it
        (spec §11: the box is never left in discrete time, not even by a boundary layer)."""
        return None

    @classmethod
    def realistic_gains(cls, usm: UsmModel, timing):
        """The ``realistic`` gains for ``usm`` and a :class:`~usm_dyn.controllers.gain_sets.LoopTiming`
        (spec §11's rule, :mod:`usm_dyn.controllers.gain_sets`)."""
        raise ParameterError(
            f"--gains realistic: {cls.name} has no realistic set yet (spec §11's rule is derived for id, "
            "aidc and aidc-full); give its gains with --gain or a file"
        )

    @classmethod
    def has_realistic_gains(cls) -> bool:
        """Whether the class derives a ``realistic`` set (:meth:`realistic_gains`)."""
        return cls.realistic_gains.__func__ is not Controller.realistic_gains.__func__

    @classmethod
    def gain_set(cls, name: str, usm: UsmModel, timing):
        """The gains of the set ``name`` for ``usm`` and ``timing``
        (:data:`~usm_dyn.controllers.gain_sets.GAIN_SETS`: ``thesis`` or ``realistic``)."""
        if name == "thesis":
            return cls.with_thesis_gains(usm).gains
        if name == "realistic":
            return cls.realistic_gains(usm, timing)
        raise ParameterError(f"--gains: expected one of {list(GAIN_SETS)} or a .toml file, got {name!r}")

    @property
    def n_states(self) -> int:
        """Size of the controller's internal state (:meth:`initial_state`)."""
        return self.initial_state().size

    def initial_state(self) -> np.ndarray:
        """Initial internal state (adaptive estimates, integrators)."""
        return np.zeros(0)

    def new_memory(self):
        """A planning controller's memory of one run (:attr:`plans`; None for a law)."""
        return None

    #: Whether the controller plans its commands at its samples instead of evaluating a law
    #: (:mod:`usm_dyn.controllers.predictive.nmpc`): a sampled controller only, with numpy only.
    plans: ClassVar[bool] = False
    #: A planning controller's rate when a run gives none [Hz] (None: continuous control).
    default_control_rate: ClassVar[float | None] = None

    #: Whether codegen generates this law's closed loops; its loop is then
    #: called :attr:`loop` (``<name>_loop``, ``-`` as ``_``).
    generated: ClassVar[bool] = False
    #: Name of the generated closed loop of this law, None: none (derived from :attr:`generated`).
    loop: ClassVar[str | None] = None
    #: The default integrator of this law's closed loop.
    solver: ClassVar[SolverChoice]

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            cls.loop = cls.name.replace("-", "_") + "_loop" if cls.generated else None

    #: Whether the law reads its model's values only from its own state (its
    #: estimate) and the model's structure otherwise, so that the plant's
    #: generated loop serves it even when its model is not the plant's.
    model_values_in_state: ClassVar[bool] = False

    def law_parameters(self) -> dict[str, np.ndarray]:
        """The numbers :meth:`law` reads from ``p``: gains and bounds, by name
        (scalars as floats, vectors and matrices as arrays). The generated
        closed loop takes them as inputs, so one library serves every gain."""
        return {}

    @cached_property
    def parameters(self) -> dict[str, np.ndarray]:
        """:meth:`law_parameters`, evaluated once (the gains are frozen)."""
        return self.law_parameters()

    @abstractmethod
    def law(self, model, x, errors: TrackingErrors, xc, p: dict, ops: Ops) -> ControlOutput:
        """The control law, written once for numpy and casadi.

        Args:
            model: The model terms (a :class:`~usm_dyn.UsmModel`, or the
                symbolic model of :mod:`usm_dyn.codegen.generators.closed_loop`).
            x: Plant state, unit quaternion.
            errors: Tracking errors (:func:`~usm_dyn.controllers.loop.tracking.tracking_errors`).
            xc: The controller's internal state.
            p: :meth:`law_parameters` (numbers or symbols).
            ops: :data:`usm_dyn.ops.NUMPY` or ``usm_dyn.codegen.generators.symbolic.CASADI``.

        Returns:
            ``tau`` [N, N m], ``xc_dot``, ``s`` and the signals to record.
        """

    def control(self, ctx: ControlContext, xc: np.ndarray) -> ControlOutput:
        """Desired generalized force and internal-state derivative: :meth:`law` with numpy."""
        return self.law(self.usm, ctx.x, ctx.errors, xc, self.parameters, NUMPY)

    def describe(self) -> dict:
        """JSON-ready gains for result metadata."""
        out = {}
        for key, value in vars(self.gains).items():
            out[key] = (
                value.describe()
                if hasattr(value, "describe")
                else None
                if value is None
                else np.asarray(value).tolist()
            )
        return {"name": self.name, "label": self.label, "gains": out}
