"""Fixed-step rollouts of many robots at once: the API for learning and sampling-based planners.

:func:`rollout` integrates ``N`` robots over ``T`` steps of ``dt`` with the
inputs held over each step, with one of two generated steps
(:mod:`usm_dyn.codegen.generators.derivatives`):

- ``"rk4"``: the classical Runge-Kutta step of ``x_dot`` (with the norm
  feedback of thesis 2.19), four dynamics evaluations a step, fourth order;
- ``"euler"``: semi-implicit (symplectic) Euler, the velocity first and the
  configuration with the new velocity (the base orientation by the exact
  exponential map), one evaluation a step, first order, as MuJoCo's default.

On the compiled backend the whole loop over robots and steps runs in C (the
binding's ``rollout``, with the interpreter lock released). On the numpy
backend the same generated step runs in casadi's virtual machine, mapped over
the robots, one Python call a step: correct, and slow.
"""

from __future__ import annotations

import os

import numpy as np

from usm_dyn.errors import NonFiniteError, ParameterError, StateError
from usm_dyn.plant.model import QUATERNION_GAIN, UsmModel, check_quaternion_gain
from usm_dyn.plant.parameters import positive_number
from usm_dyn.plant.state import as_real_array

#: The fixed-step schemes by name.
METHODS = ("rk4", "euler")
#: The share of the machine's available memory that a rollout's states and inputs may take.
MEMORY_SHARE = 0.5


def available_memory() -> int:
    """The machine's available physical memory [bytes] (Linux's ``MemAvailable``; else the free pages)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def rollout(
    usm: UsmModel, x0, inputs, dt: float, steps: int | None = None, method: str = "rk4", gamma: float = QUATERNION_GAIN
) -> np.ndarray:
    """States of ``N`` robots over ``T`` fixed steps, inputs held over each step.

    Args:
        usm: The model (its drag coefficients and current hold for every robot).
        x0: Initial states (N, nx) (spec §1), or one state (nx,) for N = 1.
        inputs: ``u = [u_T (m), u_J (n)]`` [N, N m] per robot and step (N, T, m + n);
            or per robot, held for every step (N, m + n); or one for all (m + n,).
        dt: Step [s].
        steps: T; needed when ``inputs`` has no step axis, else it must agree.
        method: ``"rk4"`` or ``"euler"`` (see the module docstring).
        gamma: Norm feedback gain of thesis (2.19) for ``"rk4"`` [1/s] (the
            Euler step keeps the quaternion unit by construction).

    Returns:
        ``X`` (N, T + 1, nx): ``X[:, 0] = x0`` and the state after every step,
        quaternions normalised as in :func:`usm_dyn.simulate`.

    Raises:
        StateError: a bad initial state or input (naming the robot).
        ParameterError: bad ``dt``, ``steps``, ``method`` or ``gamma``.
        NonFiniteError: a state went non-finite (naming the robot and the step).
    """
    if not isinstance(usm, UsmModel):
        raise ParameterError(f"usm: expected a UsmModel (usm_dyn.load), got {type(usm).__name__}")
    if method not in METHODS:
        raise ParameterError(f"method: expected one of {list(METHODS)}, got {method!r}")
    dt = positive_number("dt [s]", dt)
    gamma = check_quaternion_gain(gamma)
    L, nu = usm.layout, usm.n_thrusters + usm.n_joints
    X0 = as_real_array(x0, "x0", f"states (N, {L.size})")
    X0 = X0[None, :] if X0.ndim == 1 else X0
    if X0.ndim != 2 or X0.shape[1] != L.size:
        raise StateError(f"x0: expected states of shape (N, {L.size}), got {np.shape(x0)}")
    for r, x in enumerate(X0):
        try:
            L.check(x, "x0")
        except StateError as exc:
            raise StateError(f"robot {r}: {exc}") from None
    N = X0.shape[0]
    if N == 0:
        raise StateError(f"x0: expected at least one robot's state (N, {L.size}), got none")
    U = _inputs(inputs, N, nu, steps, L.size)
    constants = (dt, gamma) if method == "rk4" else (dt,)
    if usm.backend == "compiled":
        X = _compiled(usm, method, constants, X0, U)
    else:
        X = _virtual_machine(usm, method, constants, X0, U)
    X[..., L.p] /= np.linalg.norm(X[..., L.p], axis=-1, keepdims=True)
    return X


def _inputs(inputs, N: int, nu: int, steps, nx: int) -> np.ndarray:
    """The inputs as a contiguous (N, T, nu) array, after checking that the run fits in memory."""
    U = as_real_array(inputs, "inputs", f"inputs u = [u_T, u_J] ({nu} per robot and step)")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1):
        raise ParameterError(f"steps: expected an integer >= 1, got {steps!r}")
    if U.ndim == 1:
        U = np.broadcast_to(U, (N, U.shape[0]))
    if U.ndim == 2:
        if steps is None:
            raise ParameterError("steps: needed when the inputs have no step axis")
        U = np.broadcast_to(U[:, None, :], (U.shape[0], int(steps), U.shape[1]))  # a view: nothing allocated yet
    if U.ndim != 3 or U.shape[0] != N or U.shape[2] != nu:
        raise StateError(f"inputs: expected shape ({N}, T, {nu}) (or ({N}, {nu}), or ({nu},)), got {np.shape(inputs)}")
    if steps is not None and U.shape[1] != steps:
        raise ParameterError(f"steps = {steps} but the inputs hold {U.shape[1]} steps")
    if U.shape[1] < 1:
        raise ParameterError("steps: a rollout needs at least one step")
    T = U.shape[1]
    needed = 8 * (N * (T + 1) * nx + N * T * nu)  # the states it returns and the inputs it reads [bytes]
    room = MEMORY_SHARE * available_memory()
    if needed > room:
        raise ParameterError(
            f"{N} robots x {T} steps need {needed / 2**30:.3g} GiB for the states and inputs; this machine has "
            f"{room / 2**30:.3g} GiB to spare ({MEMORY_SHARE:.0%} of what is available): fewer robots or steps"
        )
    bad = np.argwhere(~np.isfinite(U))
    if bad.size:
        r, s, k = bad[0]
        raise StateError(f"inputs: robot {r}, step {s}, entry {k} is not finite")
    return np.ascontiguousarray(U, dtype=float)


def _compiled(usm: UsmModel, method: str, constants: tuple, X0, U) -> np.ndarray:
    step = usm.library_of("steps").function(f"{method}_step").bind(*constants, usm.theta, usm.current)
    try:
        return step.rollout(X0, U)
    except FloatingPointError as exc:
        _, robot, at = exc.args
        raise _non_finite(robot, at, constants[0]) from None


def _virtual_machine(usm: UsmModel, method: str, constants: tuple, X0, U) -> np.ndarray:
    N, T = U.shape[:2]
    f = usm.generated_functions("steps")[f"{method}_step"].map(N)
    X = np.empty((N, T + 1, X0.shape[1]))
    X[:, 0] = X0
    for s in range(T):
        X[:, s + 1] = np.array(f(X[:, s].T, U[:, s].T, *constants, usm.theta, usm.current)).T
        bad = np.flatnonzero(~np.all(np.isfinite(X[:, s + 1]), axis=1))
        if bad.size:
            raise _non_finite(int(bad[0]), s, constants[0])
    return X


def _non_finite(robot: int, step: int, dt: float) -> NonFiniteError:
    t = (step + 1) * dt
    return NonFiniteError(f"rollout: robot {robot} went non-finite at step {step} (t = {t:g} s)", t, "x")
