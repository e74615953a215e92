"""Nonlinear model predictive control on the whole model (thesis 6.2; ``docs/nmpc.md``).

The thesis's controllers go through the differential IK first and meet the
actuators' limits only after the fact. This one plans the commands
``u = [u_T, u_J]`` themselves, over a horizon, on the controller's model of the
robot, with the limits as hard constraints: one controller, not a kinematic
and a dynamic part.

- **Prediction** (:class:`UsmPrediction`): the state is the robot's ``x`` (thesis
  2.48 with the quaternion's norm feedback 2.19), integrated over each interval
  ``h`` (the sample period, so that the warm start's shift is exact) by one
  classical Runge-Kutta step, with the inputs held (the zero-order hold of the
  sampled loop). Its Jacobians are exact: the chain rule through the four
  stages of the model's exact ``x_dot`` Jacobian
  (:meth:`~usm_dyn.plant.model.UsmModel.state_derivative_jacobian_unchecked`).
  It is the controller's model, so spec §10's model error applies.
- **Cost** (:mod:`~usm_dyn.controllers.predictive.shooting`): the end-effector's
  pose ``eta_ee`` and its rate ``eta_ee_dot`` against the filtered reference (3.1)
  predicted over the horizon from the filter's state with ``r`` held, the
  velocity ``zeta`` against zero (the redundant chain's null space is damped,
  not left free), the commands and their change from one interval to the next.
- **Constraints**: the run's actuator limits on every planned thrust and torque
  (spec §9), and optionally a largest thrust change per second.
- **Solvers**: ``rti`` (one Gauss-Newton SQP step per sample, HPIPM), ``sqp``
  (the same iterated to convergence) or ``ipopt`` (the NLP to convergence).

The weights follow Bryson's rule (Bryson and Ho 1975, sec. 5.4): each term is
divided by the square of the deviation one accepts in it, so that the weights
are tolerances the user can read. :meth:`NMPCGains.rule` gives them from the
task's tolerances and the actuators' limits, and it is the one rule of both
named sets (``thesis`` and ``realistic``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from usm_dyn.controllers.base import Controller, SolverChoice
from usm_dyn.controllers.loop.reference import filter_acceleration
from usm_dyn.controllers.predictive.shooting import MultipleShooting, ShootingCost, ShootingSolution, rk4_step
from usm_dyn.errors import ParameterError, UsmError
from usm_dyn.plant.model import QUATERNION_GAIN, UsmModel

#: The solvers of :attr:`NMPCGains.mode`.
MODES = ("rti", "sqp", "ipopt")
#: The rule's most intervals: 40, twice the 20 whose real-time iteration takes 21 ms of the 50 ms
#: period at 20 Hz (``benchmarks/nmpc.md``).
MAX_RULE_HORIZON = 40


class UsmPrediction:
    """The :class:`~usm_dyn.controllers.predictive.shooting.PredictionModel` of a
    :class:`~usm_dyn.plant.model.UsmModel`: one RK4 step of ``x_dot`` per interval ``h`` [s]
    (the module docstring), the end-effector output of
    :meth:`~usm_dyn.plant.model.UsmModel.ee_tracking_output`.

    Args:
        usm: The controller's model.
        h: The interval [s].
        gamma: The quaternion's norm feedback of thesis (2.19) [1/s].
    """

    def __init__(self, usm: UsmModel, h: float, gamma: float = QUATERNION_GAIN):
        self.usm, self.h, self.gamma = usm, float(h), float(gamma)
        self.n_T = usm.n_thrusters
        self.n_x = usm.layout.size
        self.n_u = usm.n_thrusters + usm.n_joints
        self.n_y = 12 + usm.nv

    def step(self, x, u, sensitivities: bool = True):
        """``(x_next, dx_next/dx, dx_next/du)``: one RK4 step from ``x`` with ``u`` [N, N m] held,
        exactly differentiated (without ``sensitivities``: ``(x_next, None, None)``)."""
        usm, m, gamma = self.usm, self.n_T, self.gamma
        u_T, u_J = u[:m], u[m:]

        def rate(s):
            return usm.state_derivative_unchecked(s, u_T, u_J, None, gamma)

        if not sensitivities:
            return rk4_step(rate, x, self.h), None, None
        return rk4_step(rate, x, self.h, lambda s: usm.state_derivative_jacobian_unchecked(s, u_T, u_J, gamma))

    def output(self, x):
        """``(y, dy/dx)`` of :meth:`~usm_dyn.plant.model.UsmModel.ee_tracking_output_unchecked`."""
        return self.usm.ee_tracking_output_unchecked(x)

    def symbolic_step(self, x, u):
        """:meth:`step`'s ``x_next`` on casadi symbols (the model's generated ``state_derivative``)."""
        f = self.usm.generated_functions("model")["state_derivative"]
        m, theta, current = self.n_T, self.usm.theta, self.usm.current
        return rk4_step(lambda s: f(s, u[:m], u[m:], np.zeros(6), self.gamma, theta, current), x, self.h)

    def symbolic_output(self, x):
        """:meth:`output`'s ``y`` on casadi symbols (the generated ``ee_output``)."""
        return self.usm.generated_functions("derivatives")["ee_output"](x)[0]


def _weights(name: str, value, size: int) -> tuple[float, ...]:
    """A weight vector of ``size`` non-negative finite values (a number: each the same)."""
    arr = np.broadcast_to(np.asarray(value, dtype=float), (size,)) if np.ndim(value) == 0 else np.asarray(value, float)
    if arr.shape != (size,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ParameterError(f"nmpc {name}: expected a number or {size} finite values >= 0, got {value!r}")
    return tuple(arr.tolist())


@dataclass(frozen=True)
class NMPCGains:
    """The NMPC's horizon, weights, limits and solver (the module docstring; ``docs/nmpc.md``).

    Attributes:
        horizon: ``N``, shooting intervals of one sample period each (>= 1).
        pose_weight: On ``eta_ee - eta_d`` (6) [1/m^2 (3), 1/rad^2 (3)].
        rate_weight: On ``eta_ee_dot - eta_d_dot`` (6) [s^2/m^2, s^2/rad^2].
        velocity_weight: On ``zeta`` (nv, or a number) [s^2/m^2, s^2/rad^2].
        thrust_weight: On each thrust [1/N^2].
        torque_weight: On each joint torque [1/(N m)^2].
        thrust_rate_weight: On each thrust's change over one interval [1/N^2].
        torque_rate_weight: On each torque's change over one interval [1/(N m)^2].
        terminal_factor: ``Q_N = terminal_factor Q`` (>= 0).
        limit_thrust_rate: Limit each planned thrust's change to what the thruster's lag can
            follow, the span of its limits per time constant [N/s] (no constraint on
            actuators without a lag or without finite limits).
        mode: ``rti``, ``sqp`` or ``ipopt`` (:data:`MODES`).
        max_iterations: SQP steps at most in ``sqp`` mode (>= 1).
        fail_on_overrun: Raise when a solve takes longer than the sample period, instead of
            recording it (``nmpc_overrun``) and going on.
    """

    horizon: int = 20
    pose_weight: tuple = (1e4,) * 6
    rate_weight: tuple = (4.0,) * 6
    velocity_weight: tuple | float = 1.0
    thrust_weight: float = 4e-4
    torque_weight: float = 2.8e-4
    thrust_rate_weight: float = 1e-2
    torque_rate_weight: float = 1e-2
    terminal_factor: float = 10.0
    limit_thrust_rate: bool = False
    mode: str = "rti"
    max_iterations: int = 20
    fail_on_overrun: bool = False

    def __post_init__(self) -> None:
        for name in ("horizon", "max_iterations"):
            value = getattr(self, name)
            if isinstance(value, float) and value.is_integer():  # --gain horizon=10 reads a number
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ParameterError(f"nmpc {name}: expected a whole number >= 1, got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("limit_thrust_rate", "fail_on_overrun"):
            if getattr(self, name) in (0.0, 1.0):  # --gain fail_on_overrun=1
                object.__setattr__(self, name, bool(getattr(self, name)))
        object.__setattr__(self, "pose_weight", _weights("pose_weight", self.pose_weight, 6))
        object.__setattr__(self, "rate_weight", _weights("rate_weight", self.rate_weight, 6))
        if np.ndim(self.velocity_weight) == 0:
            object.__setattr__(self, "velocity_weight", _weights("velocity_weight", self.velocity_weight, 1)[0])
        else:
            size = np.size(self.velocity_weight)
            object.__setattr__(self, "velocity_weight", _weights("velocity_weight", self.velocity_weight, size))
        for name in (
            "thrust_weight",
            "torque_weight",
            "thrust_rate_weight",
            "torque_rate_weight",
            "terminal_factor",
        ):
            object.__setattr__(self, name, _weights(name, getattr(self, name), 1)[0])
        if self.mode not in MODES:
            raise ParameterError(f"nmpc mode: expected one of {list(MODES)}, got {self.mode!r}")
        for name in ("limit_thrust_rate", "fail_on_overrun"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParameterError(f"nmpc {name}: expected true or false, got {getattr(self, name)!r}")

    def check_for(self, nv: int) -> None:
        """Raise unless the velocity weight fits a robot of ``nv`` velocities."""
        if not isinstance(self.velocity_weight, float) and len(self.velocity_weight) != nv:
            raise ParameterError(
                f"nmpc velocity_weight: expected a number or {nv} values for this robot, "
                f"got {len(self.velocity_weight)}"
            )

    @classmethod
    def rule(
        cls,
        rate: float,
        lagged: bool = False,
        position_tolerance: float = 0.01,
        angle_tolerance: float = 0.01,
        horizon_time: float = 1.0,
        thrust_scale: float = 50.0,
        torque_scale: float = 60.0,
    ) -> "NMPCGains":
        """The gains by the rule of ``docs/nmpc.md`` (Bryson's: weight = 1 / accepted deviation^2).

        - pose: ``1/position_tolerance^2``, ``1/angle_tolerance^2`` (the task's 1 cm, 0.01 rad);
          rates: ``1/(0.5 m/s)^2``, ``1/(0.5 rad/s)^2`` (a tenth of that, 0.05, drove the thrusts to
          700 N at rest under spec §10's model error: the velocity loop's gain too high for a 30 %
          wrong inertia at 20 Hz, ``docs/nmpc.md``); the velocity ``zeta``: ``1/(1 m/s, rad/s)^2``
          (a damping of the null space);
        - a command's change over one interval: ``1 / (10 N, 10 N m)^2``; the command itself
          ``1 / (thrust_scale, torque_scale)^2``, the T200 class's 50 N and 60 N m. Without it
          (``1e-8``: a weight on the change only) the thrusts that cancel in ``B_b`` (10 thrusters,
          6 base directions) drifted freely: 5 times the energy on ``t200``, and under spec
          §10's model error a growth to divergence at 78 s (``docs/nmpc.md``);
        - the terminal weight 10 times the stage's; the horizon ``horizon_time`` [s] (1 s: a
          third of the reference filter's fastest time constant, 2.8 s) in whole samples, at most
          :data:`MAX_RULE_HORIZON` of them (the solve grows with their number: at a fast rate
          the horizon is shorter);
        - with ``lagged`` actuators (the ``realistic`` set), the thrust's change limited to what
          the lag follows (:attr:`limit_thrust_rate`).

        Args:
            rate: The control rate [Hz].
            lagged: Whether the run's actuators have a lag (:class:`~usm_dyn.controllers.gain_sets.LoopTiming`).
            position_tolerance, angle_tolerance: The accepted pose error [m, rad].
            horizon_time: The horizon [s].
            thrust_scale, torque_scale: The command one accepts [N, N m]: the thrust and torque of
                the class of actuator the robot carries (also with ideal actuators, which have none).
        """
        return cls(
            horizon=min(MAX_RULE_HORIZON, max(1, int(round(horizon_time * rate)))),
            pose_weight=(position_tolerance**-2,) * 3 + (angle_tolerance**-2,) * 3,
            rate_weight=(0.5**-2,) * 6,
            velocity_weight=1.0,
            thrust_rate_weight=10.0**-2,
            torque_rate_weight=10.0**-2,
            thrust_weight=thrust_scale**-2,
            torque_weight=torque_scale**-2,
            terminal_factor=10.0,
            limit_thrust_rate=bool(lagged),
        )


@dataclass
class NMPCMemory:
    """One run's memory of the NMPC (never shared between runs): the last solution (the next
    sample's warm start) and the last command; each solve's statistics are the run's records."""

    solution: ShootingSolution | None = None
    command: np.ndarray | None = None


class NMPC(Controller):
    """Nonlinear model predictive control on the whole model (the module docstring).

    A sampled controller only: it plans at its samples (:meth:`plan`), and has no law to
    evaluate continuously or in generated code. The default rate is
    :attr:`default_control_rate`.

    Args:
        usm: The controller's model (spec §10's model error applies to it).
        gains: :class:`NMPCGains`.

    The limits the plan keeps are the run's actuators' (the closed loop passes them to :meth:`plan`).
    """

    name = "nmpc"
    label = "NMPC (whole model)"
    #: It plans the commands at its samples (the closed loop calls :meth:`plan`, not a law).
    plans: ClassVar[bool] = True
    #: The rate a run gets without ``--control-rate`` [Hz].
    default_control_rate: ClassVar[float] = 20.0
    # The plant between samples: RK45 meets the held commands' steps at the sample times
    # (breakpoints), and BDF would restart its order at each of them.
    solver = SolverChoice("RK45", 1e-6, 1e-8)

    def __init__(self, usm: UsmModel, gains: NMPCGains):
        if not isinstance(gains, NMPCGains):
            raise ParameterError(f"nmpc gains: expected NMPCGains, got {type(gains).__name__}")
        super().__init__(usm, gains)
        self._problems: dict[tuple, MultipleShooting] = {}

    @classmethod
    def with_thesis_gains(cls, usm: UsmModel) -> "NMPC":
        """The NMPC is not the thesis's: its ``thesis`` set is :meth:`NMPCGains.rule` for the
        thesis's ideal actuators at :attr:`default_control_rate`."""
        return cls(usm, NMPCGains.rule(cls.default_control_rate))

    @classmethod
    def realistic_gains(cls, usm: UsmModel, timing) -> NMPCGains:
        """:meth:`NMPCGains.rule` for the run's rate and lags (a :class:`~usm_dyn.controllers.gain_sets.LoopTiming`)."""
        return NMPCGains.rule(timing.rate or cls.default_control_rate, timing.lag > 0)

    def law(self, model, x, errors, xc, p, ops):
        raise UsmError("nmpc plans at its samples (NMPC.plan): it has no law to evaluate continuously")

    # ----------------------------------------------------------------- planning
    def problem(self, period: float, actuators) -> MultipleShooting:
        """The shooting problem at the sample ``period`` [s] within the limits of ``actuators``
        (:class:`~usm_dyn.plant.actuators.Actuators`), built on first use."""
        key = (period, actuators.name)
        if key not in self._problems:
            g, usm = self.gains, self.usm
            model = UsmPrediction(usm, period)
            n_T, n_J = usm.n_thrusters, usm.n_joints
            velocity = np.broadcast_to(np.asarray(g.velocity_weight, float), (usm.nv,))
            Q = np.diag([*g.pose_weight, *g.rate_weight, *velocity])
            R = np.diag([g.thrust_weight] * n_T + [g.torque_weight] * n_J)
            S = np.diag([g.thrust_rate_weight] * n_T + [g.torque_rate_weight] * n_J)
            act = actuators.spec
            lower = np.r_[np.full(n_T, act.thrust_min), np.full(n_J, -act.joint_torque_max)]
            upper = np.r_[np.full(n_T, act.thrust_max), np.full(n_J, act.joint_torque_max)]
            du = None
            slew = (act.thrust_max - act.thrust_min) / act.thrust_time_constant if act.thrust_time_constant else np.inf
            if g.limit_thrust_rate and np.isfinite(slew):
                du = np.r_[np.full(n_T, slew * period), np.full(n_J, np.inf)]
            cost = ShootingCost(g.horizon, Q, R, S, g.terminal_factor * Q, lower, upper, du)
            problem = MultipleShooting(model, cost)
            # The model's derivative functions are generated (and on the compiled backend, built)
            # on first use: here, so that no sample's solve time holds a build.
            at_rest = np.zeros(model.n_x)
            at_rest[usm.layout.p] = (1.0, 0.0, 0.0, 0.0)
            model.step(at_rest, np.zeros(model.n_u))
            model.output(at_rest)
            self._problems[key] = problem
        return self._problems[key]

    def new_memory(self) -> NMPCMemory:
        """A run's own memory (:class:`NMPCMemory`)."""
        return NMPCMemory()

    def sample(
        self, memory: NMPCMemory, x, filter_state, r, filter_constants: dict, period: float, actuators, pending=()
    ):
        """One sample of the closed loop (:func:`~usm_dyn.controllers.loop.wiring.planner_update`):
        the reference filter predicted over the horizon (:func:`predicted_references`), the plan
        (:meth:`plan`), and what the run records of it.

        Args:
            memory: The run's :class:`NMPCMemory`.
            x: The measured state (unit quaternion).
            filter_state: The reference filter's state ``(eta_f, eta_f_dot)`` (12,).
            r: The reference pose at the sample (6,) [m, rad].
            filter_constants: The filter's ``A_f``, ``B_f``, ``a_max``.
            period: The sample period [s].
            actuators: The run's actuators.
            pending: The commands issued and not yet applied.

        Returns:
            ``(u, signals)``: the commands ``[u_T, u_J]`` [N, N m] and ``nmpc_solve_time`` [s],
            ``nmpc_iterations``, ``nmpc_failed``, ``nmpc_overrun`` (1 or 0).
        """
        references = predicted_references(filter_state, r, filter_constants, period, self.gains.horizon)
        solution = self.plan(memory, x, references, period, actuators, pending)
        return solution.u, {
            "nmpc_solve_time": solution.solve_time,
            "nmpc_iterations": float(solution.iterations),
            "nmpc_failed": float(bool(solution.status)),
            "nmpc_overrun": float(solution.solve_time > period),
        }

    def plan(
        self, memory: NMPCMemory, x: np.ndarray, references: np.ndarray, period: float, actuators, pending=()
    ) -> ShootingSolution:
        """The plan from the measured state ``x`` at one sample.

        Args:
            memory: The run's :class:`NMPCMemory` (updated: the solution and the command).
            x: The measured state (unit quaternion).
            references: ``[eta_d, eta_d_dot]`` at the horizon's nodes (N + 1, 12) [m, rad; m/s, rad/s]
                (:func:`predicted_references`).
            period: The sample period [s].
            actuators: The run's :class:`~usm_dyn.plant.actuators.Actuators`: their limits bound the plan.
            pending: The commands issued but not applied yet (a computational delay of that many
                samples): the plan starts from ``x`` moved on by them through the model.

        Raises:
            UsmError: with ``fail_on_overrun``, a solve longer than ``period``; a QP or NLP
                that fails on the first sample (later, the last plan shifted is applied instead).
        """
        ms = self.problem(period, actuators)
        model, g = ms.model, self.gains
        u_prev = np.zeros(model.n_u) if memory.command is None else memory.command
        x0 = np.array(x, dtype=float)
        for command in pending:
            x0 = model.step(x0, np.asarray(command, dtype=float), sensitivities=False)[0]
        y_ref = np.hstack([references, np.zeros((references.shape[0], self.usm.nv))])
        guess = ms.cold_start(x0, u_prev) if memory.solution is None else ms.shifted(memory.solution.w)
        if g.mode == "ipopt":
            solution = ms.ipopt(guess, x0, u_prev, y_ref)
        else:
            solution = ms.sqp(guess, x0, u_prev, y_ref, 1 if g.mode == "rti" else g.max_iterations)
        if solution.status:
            if memory.solution is None:
                raise UsmError(
                    f"nmpc: the first solve failed ({solution.status}); try other weights or a longer horizon"
                )
            # keep going on the last plan, shifted: what a real-time controller does on a failed solve
            fallback = ms.shifted(memory.solution.w)
            solution = dataclasses.replace(
                solution, u=ms.inputs(fallback)[0], x=ms.states(fallback), inputs=ms.inputs(fallback), w=fallback
            )
        if g.fail_on_overrun and solution.solve_time > period:
            raise UsmError(
                f"nmpc: a solve took {solution.solve_time * 1e3:.3g} ms, over the sample period of "
                f"{period * 1e3:.3g} ms (fail_on_overrun); lower the rate or the horizon, or use mode rti"
            )
        memory.solution, memory.command = solution, solution.u
        return solution


def predicted_references(f: np.ndarray, r: np.ndarray, p: dict, period: float, horizon: int) -> np.ndarray:
    """``[eta_d, eta_d_dot]`` (N + 1, 12) at the horizon's nodes: the reference filter (3.1) from
    its state ``f = (eta_f, eta_f_dot)`` with the reference ``r`` held, one RK4 step per
    interval (the filter's time constants are seconds, the intervals tens of milliseconds).

    Args:
        f: The filter's state (12,).
        r: The reference pose at the sample (6,) [m, rad].
        p: The loop's constant inputs with the filter's ``A_f``, ``B_f``, ``a_max``.
        period: The interval [s].
        horizon: ``N``.
    """

    def rate(s):
        return np.concatenate([s[6:], filter_acceleration(p["A_f"], p["B_f"], s[:6], s[6:], r, p["a_max"])])

    out = [np.array(f, dtype=float)]
    for _ in range(horizon):
        out.append(rk4_step(rate, out[-1], period))
    return np.stack(out)
