"""Open-loop simulation of the USM: :func:`simulate` from an initial state and an input function.

The quaternion is integrated with the norm feedback of thesis (2.19) and
normalised in what is returned. A non-finite value anywhere stops the run with
a :class:`~usm_dyn.errors.NonFiniteError` naming the time and the term.
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import Callable

import numpy as np

from usm_dyn.errors import ParameterError, StateError, at_time, require_finite
from usm_dyn.plant.model import QUATERNION_GAIN, UsmModel
from usm_dyn.plant.state import as_real_array
from usm_dyn.simulation.integrators import check_solver_options, integrate
from usm_dyn.simulation.observers import RunObserver, check_observers, step_callback
from usm_dyn.simulation.progress import RunProgress
from usm_dyn.simulation.result import SimulationResult, run_metadata

#: ``inputs(t, x)`` returns ``(u_T, u_J)`` or ``(u_T, u_J, h_ee)`` [N, N m].
InputFunction = Callable[[float, np.ndarray], tuple]


def _zero_inputs(usm: UsmModel) -> InputFunction:
    zero = (np.zeros(usm.n_thrusters), np.zeros(usm.n_joints))
    return lambda t, x: zero


def simulate(
    usm: UsmModel,
    x0,
    t_final: float,
    inputs: InputFunction | None = None,
    method: str = "RK45",
    rtol: float = 1e-6,
    atol: float = 1e-8,
    max_step: float = np.inf,
    *,
    dt_out: float = 0.01,
    quaternion_gain: float = QUATERNION_GAIN,
    progress: bool = False,
    observers: tuple[RunObserver, ...] = (),
) -> SimulationResult:
    """Integrate the USM from ``x0`` over ``[0, t_final]``.

    Args:
        usm: The plant.
        x0: Initial state (spec §1).
        t_final: Duration [s], > 0.
        inputs: ``inputs(t, x) -> (u_T, u_J)`` or ``(u_T, u_J, h_ee)``
            [N, N m, (N, N m)]; default zero inputs (a passive robot).
        method: A ``scipy.integrate`` solver: RK45, RK23, DOP853, Radau, BDF, LSODA.
        rtol: Relative tolerance.
        atol: Absolute tolerance.
        max_step: Largest solver step [s].
        dt_out: Spacing of the output times [s]; ``t_final`` is always included.
        quaternion_gain: gamma of the norm feedback, thesis (2.19) [1/s].
        progress: Show a progress bar on a terminal (:mod:`usm_dyn.simulation.progress`).
        observers: Called after every accepted step with the state and the
            signals ``u_T``, ``u_J`` (:mod:`usm_dyn.simulation.observers`; e.g. a live
            :class:`usm_dyn.viewer.meshcat_viewer.LiveView`).

    Returns:
        The sampled run with its provenance in ``meta``.

    Raises:
        StateError: bad ``x0`` or bad inputs at t = 0.
        ParameterError: bad solver options.
        NonFiniteError: a non-finite value appeared during the run.
        UsmError: the solver failed (e.g. step size underflow).
    """
    if not isinstance(usm, UsmModel):
        raise ParameterError(f"usm: expected a UsmModel (usm_dyn.load), got {type(usm).__name__}")
    L = usm.layout
    x0 = L.check(x0, "x0")
    check_solver_options(method, t_final, rtol, atol, max_step, dt_out, quaternion_gain)
    observers = check_observers(observers)
    if inputs is not None and not callable(inputs):
        raise ParameterError(f"inputs: expected a function inputs(t, x) -> (u_T, u_J[, h_ee]), got {inputs!r}")

    inputs = inputs or _zero_inputs(usm)
    _split_inputs(usm, inputs(0.0, x0.copy()), strict=True)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        for part in ("eta1", "p", "q", "zeta"):
            require_finite(x[getattr(L, part)], f"state {part}", t)
        u_T, u_J, h_ee = _split_inputs(usm, inputs(t, x), strict=False, t=t)
        for name, value in (("u_T", u_T), ("u_J", u_J), ("h_ee", h_ee)):
            if value is not None:
                require_finite(value, f"input {name}", t)
        return usm.state_derivative_unchecked(x, u_T, u_J, h_ee, quaternion_gain, t)

    def state_of(z: np.ndarray) -> np.ndarray:
        x = z.copy()
        x[L.p] /= np.linalg.norm(x[L.p])
        return x

    def signals_of(t: float, z: np.ndarray) -> dict:
        u_T, u_J, _ = _split_inputs(usm, inputs(t, z.copy()), strict=False, t=t)
        return {"u_T": u_T, "u_J": u_J}

    with RunProgress(t_final) if progress else nullcontext() as bar:
        on_step = step_callback((bar, *observers), state_of, signals_of)
        t, x, nfev, wall = integrate(rhs, x0, t_final, method, rtol, atol, max_step, dt_out, on_step=on_step)
    x[:, L.p] /= np.linalg.norm(x[:, L.p], axis=1, keepdims=True)
    meta = run_metadata(
        usm,
        t_final,
        wall,
        method=method,
        rtol=rtol,
        atol=atol,
        max_step=max_step,
        dt_out=dt_out,
        quaternion_gain=quaternion_gain,
        nfev=nfev,
    )
    return SimulationResult(t=t, x=x, layout=L, meta=meta)


def _split_inputs(usm: UsmModel, value, strict: bool, t: float = 0.0):
    """``(u_T, u_J, h_ee)`` from what an input function returned. ``strict``
    validates everything (at t = 0); otherwise only the types and shapes, which
    is cheap and keeps a wrong-length input from being broadcast later."""
    if not isinstance(value, (tuple, list)) or len(value) not in (2, 3):
        raise StateError(f"inputs(t, x) must return (u_T, u_J) or (u_T, u_J, h_ee), got {type(value).__name__}")
    u_T, u_J = value[0], value[1]
    h_ee = value[2] if len(value) == 3 else None
    if strict:
        return usm.check_inputs(u_T, u_J, h_ee)[:3]
    out = []
    for name, v, size in (("u_T", u_T, usm.n_thrusters), ("u_J", u_J, usm.n_joints), ("h_ee", h_ee, 6)):
        if v is None:
            out.append(None)
            continue
        if isinstance(v, np.ndarray) and v.dtype == np.float64:
            arr = v
        else:
            arr = as_real_array(v, f"{at_time(t)}inputs(t, x): {name}", f"{size} numbers")
        if arr.shape != (size,):
            raise StateError(f"{at_time(t)}inputs(t, x): {name} must have shape ({size},), got {arr.shape}")
        out.append(arr)
    return tuple(out)
